# Every error term of every sensor on (docs/imu-errors.md), for the benchmarks' "full model":
# benchmarks/realtime_accuracy.py and benchmarks/offline_speed.py run it beside the ideal
# sensor. The gyroscope is config/imu/tactical.yaml's with the stochastic terms a tactical unit
# also has; the cost of a tact depends only on which terms are on, but the offline chain's
# pruned second pass works best where φ does not wrap (a realistic bias over the run).
seed: 1
gyroscope:
  noise_density: 2.908882086657216e-06       # rad/s/√Hz = 0.01 °/√h (tactical.yaml)
  random_walk: 1.0e-07                       # rad/s²/√Hz
  bias_stability: 4.84813681109536e-06       # rad/s = 1 °/h, Gauss–Markov σ
  bias_correlation_time: 300.0               # s
  turn_on_bias_sigma: 4.84813681109536e-06   # rad/s = 1 °/h
  bias: [-4.3633231299858234e-05, 6.302577854423968e-05, -3.878509448876288e-05]
  rate_ramp: 1.0e-09                         # rad/s²
  scale_misalignment: [400.0e-6, -300.0e-6, 250.0e-6, 0.0, -300.0e-6, -150.0e-6,
                       0.0, 0.0, -350.0e-6]
  g_sensitivity: [4.449351338108145e-07, -5.438096079909955e-07, -2.96623422540543e-07,
                  -2.471861854504525e-07, 9.393075047117195e-07, -7.909957934414481e-07,
                  1.483117112702715e-07, 5.438096079909955e-07, -6.426840821711765e-07]
  measurement_range: 6.981317007977318      # rad/s = 400 °/s
  resolution: 2.0e-04                        # rad/s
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
