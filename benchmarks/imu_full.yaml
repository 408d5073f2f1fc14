# Every error term of every sensor on (docs/imu-errors.md), for the benchmarks' "full model":
# benchmarks/realtime_accuracy.py and benchmarks/offline_speed.py run it beside the ideal
# sensor. The values are of a tactical-grade unit's order (config/imu/tactical.yaml) with the
# deterministic terms added; the speed does not depend on them, only on which terms are on.
seed: 1
gyroscope:
  noise_density: 3.39e-4
  random_walk: 3.88e-5
  bias_stability: 1.0e-4
  bias_correlation_time: 1000.0
  turn_on_bias_sigma: 8.7e-3
  bias: [1.0e-3, -1.0e-3, 5.0e-4]
  rate_ramp: 1.0e-7
  scale_misalignment: [4.0e-4, -3.0e-4, 2.5e-4, 0.0, -3.0e-4, -1.5e-4, 0.0, 0.0, -3.5e-4]
  g_sensitivity: [4.0e-7, -5.0e-7, -3.0e-7, -2.0e-7, 9.0e-7, -8.0e-7, 1.0e-7, 5.0e-7, -6.0e-7]
  measurement_range: 6.98
  resolution: 8.32e-7
accelerometer:
  noise_density: 4.0e-3
  random_walk: 6.0e-3
  bias_stability: 1.0e-3
  bias_correlation_time: 300.0
  turn_on_bias_sigma: 0.196
  bias: [0.01, 0.0, -0.01]
  rate_ramp: 1.0e-6
  scale_misalignment: [1.0e-3, 0.0, 0.0, 0.0, 1.0e-3, 0.0, 0.0, 0.0, 1.0e-3]
  measurement_range: 160.0
  resolution: 1.0e-3
magnetometer:
  noise_density: 2.0e-8
  random_walk: 1.0e-10
  bias_stability: 1.0e-8
  bias_correlation_time: 100.0
  turn_on_bias_sigma: 1.0e-7
  bias: [1.0e-6, 0.0, 0.0]
  rate_ramp: 1.0e-12
  scale_misalignment: [1.0e-3, 0.0, 0.0, 0.0, 1.0e-3, 0.0, 0.0, 0.0, 1.0e-3]
  measurement_range: 1.0e-3
  resolution: 1.0e-8
