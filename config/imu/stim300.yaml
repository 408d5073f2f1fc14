# IMU error preset "stim300": Safran (Sensonor) STIM300 tactical MEMS IMU.
# Source: rwth-irt IMU-Simulator config/stim300.yaml (an Allan-variance fit; x-axis values,
# the file gives one per axis). Its bias instability B with a correlation time is modelled here
# as a first-order Gauss–Markov bias with bias_stability = B (the GM Allan hump peaks at
# 0.62·σ, near the 0.664·B floor of a flicker bias). IMU-Simulator draws the turn-on bias
# uniformly in ±interval; turn_on_bias_sigma is that uniform's σ = interval/√3. Its scale-factor
# (±0.5 % gyro, ±0.2 % accelerometer) and misalignment (±1 mrad) intervals are tolerances, not
# values: set scale_misalignment from a unit's calibration. No magnetometer in the STIM300.
seed: 0
gyroscope:
  noise_density: 2.07479860047933e-04        # rad/s/√Hz (N)
  random_walk: 1.85470342042531e-07          # rad/s²/√Hz (K)
  bias_stability: 8.601448819572e-07         # rad/s (B)
  bias_correlation_time: 1315.9775377824     # s
  turn_on_bias_sigma: 2.7990730929540404e-04 # rad/s (interval 4.848e-4 rad/s = 0.1 °/s)
  measurement_range: 6.98131700797732        # rad/s (400 °/s)
  resolution: 8.32e-07                       # rad/s per LSB
accelerometer:
  noise_density: 1.44813183998857e-03        # m/s²/√Hz (N)
  random_walk: 9.72968195066955e-06          # m/s³/√Hz (K)
  bias_stability: 2.59469978374161e-04       # m/s² (B)
  bias_correlation_time: 44.2425330327468    # s
  turn_on_bias_sigma: 2.830936008674222e-02  # m/s² (interval 0.049 m/s² = 5 mg)
  measurement_range: 49.03325                # m/s² (5 g)
  resolution: 5.8447634e-06                  # m/s² per LSB
magnetometer: {}
