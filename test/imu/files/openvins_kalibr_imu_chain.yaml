%YAML:1.0 # OpenCV FileStorage header, as OpenVINS writes its configs

imu0:
  T_i_b:
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, 1.0, 0.0, 0.0]
    - [0.0, 0.0, 1.0, 0.0]
    - [0.0, 0.0, 0.0, 1.0]
  accelerometer_noise_density: 2.1e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel "white noise" )
  accelerometer_random_walk: 3.1e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
  gyroscope_noise_density: 1.8e-04     # [ rad / s / sqrt(Hz) ]   ( gyro "white noise" )
  gyroscope_random_walk: 2.4e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
  rostopic: /imu0
  time_offset: 0.0
  update_rate: 200.0
  # the intrinsics model: "kalibr" (the same as "calibrated") or "rpng"
  model: "kalibr"
  # from a Kalibr result: Tw = gyroscopes.M, R_IMUtoGYRO = gyroscopes.C_gyro_i,
  # Ta = accelerometers.M, Tg = gyroscopes.A
  Tw:
    - [ 1.0004, 0.0, 0.0 ]
    - [ 0.0006, 0.9993, 0.0 ]
    - [ -0.0002, 0.0005, 1.0011 ]
  R_IMUtoGYRO:
    - [ 1.0, 0.0, 0.0 ]
    - [ 0.0, 1.0, 0.0 ]
    - [ 0.0, 0.0, 1.0 ]
  Ta:
    - [ 0.9989, 0.0, 0.0 ]
    - [ 0.0004, 1.0007, 0.0 ]
    - [ 0.0009, -0.0003, 0.9995 ]
  R_IMUtoACC:
    - [ 1.0, 0.0, 0.0 ]
    - [ 0.0, 1.0, 0.0 ]
    - [ 0.0, 0.0, 1.0 ]
  Tg:
    - [ 1.0e-05, 0.0, 0.0 ]
    - [ 0.0, 1.0e-05, 0.0 ]
    - [ 0.0, 0.0, 1.0e-05 ]
