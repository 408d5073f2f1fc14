# IMU error preset "stim300": Safran (Sensonor) STIM300 tactical MEMS IMU, per axis.
# Source: a measured fit. rwth-irt IMU-Simulator's config/stim300.yaml ("an example
# configuration from real data of a STIM300": an Allan-variance fit of one unit, with its
# datasheet's tolerances), read in IMU-Simulator's own meaning, as `--imu-format rwth` reads that
# file (docs/imu-errors.md, "Dialects"):
#   N, K per axis as they are; its B with correlation_time drives a Gauss–Markov bias from zero
#   of steady state σ = B·√(ln2/π)/0.4365 = 1.0761·B; every interval (turn-on bias, scale factor
#   ±0.5 % gyroscope and ±0.2 % accelerometer, misalignment ±1 mrad, non-orthogonality
#   ±0.2 mrad) a draw per run of σ = interval/√3; saturation at ±400 °/s and ±5 g; each sample
#   rounded to the resolution.
# No magnetometer in the STIM300.
source: "measured fit: rwth-irt IMU-Simulator config/stim300.yaml (Allan fit of a STIM300)"
seed: 0
gyroscope:
  noise_density: [0.000207479860047933, 0.000243411420514079, 0.000187943045943727]  # rad/s/√Hz
  random_walk: [1.85470342042531e-07, 1.1738725498127e-07, 2.26095960190654e-07]  # rad/s²/√Hz
  bias_stability: [9.256038570370043e-07, 1.0215782327964608e-06, 9.906792077763546e-07]  # rad/s
  bias_correlation_time: [1315.9775377824, 5263.99037881102, 124.14459722317]  # s
  gauss_markov_start: zero
  turn_on_bias_sigma: 0.00027990730929540404    # rad/s (interval 4.848e-4 rad/s = 0.1 °/s)
  scale_factor_sigma: 0.002886751345948129      # (interval 0.5 %)
  misalignment_sigma: 0.0005773502691896258     # rad (interval 1 mrad)
  non_orthogonality_sigma: 0.00011547005383792517  # rad (interval 0.2 mrad)
  measurement_range: 6.98131700797732           # rad/s (400 °/s)
  resolution: 8.32e-07                          # rad/s per LSB
  round_each_sample: true
accelerometer:
  noise_density: [0.00144813183998857, 0.00144218525538188, 0.00145192879193856]  # m/s²/√Hz
  random_walk: [9.72968195066955e-06, 1.50448806164571e-05, 5.61621872457085e-06]  # m/s³/√Hz
  bias_stability: [0.00027921623183056033, 0.00030600008822940215, 0.0002868587664361575]  # m/s²
  bias_correlation_time: [44.2425330327468, 29.931356998205, 175.918924554171]  # s
  gauss_markov_start: zero
  turn_on_bias_sigma: 0.02830936008674222       # m/s² (interval 0.049 m/s² = 5 mg)
  scale_factor_sigma: 0.0011547005383792516     # (interval 0.2 %)
  misalignment_sigma: 0.0005773502691896258     # rad (interval 1 mrad)
  non_orthogonality_sigma: 0.00011547005383792517  # rad (interval 0.2 mrad)
  measurement_range: 49.03325                   # m/s² (5 g)
  resolution: 5.8447634e-06                     # m/s² per LSB
  round_each_sample: true
magnetometer: {}
