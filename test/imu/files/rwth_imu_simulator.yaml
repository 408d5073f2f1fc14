# IMU-Simulator configuration of a consumer MEMS IMU (values from an Allan variance fit of
# one unit; intervals from its datasheet's tolerances).

imu_simulator:
  # ******************************************************************
  # General Settings
  # ******************************************************************
  general_settings:
    sample_time: 0.005 # (s) sample time of IMU
    seed: 7 # constant seed for random number generator
    use_constant_seed: true # set to true to use constant seed for random number generator
    calc_accel_from_odometry_velocity: false # numerical differentiation (not recommended)

  # ******************************************************************
  # Model Parameter Settings
  # ******************************************************************
  model_parameter_settings:
    # **************** Accelerometer Model Parameters ****************
    accelerometer:
      N: [0.0021, 0.0022, 0.0026] # (m/s^(3/2))
      B: [0.0004, 0.0005, 0.0005] # (m/s^2)
      K: [0.0031, 0.0029, 0.0035] # (m/s^(5/2))
      correlation_time: [500.0, 500.0, 800.0] # (s)
      interval_turn_on_bias: [0.05, 0.05, 0.08] # (m/s^2)
      measurement_range: [156.9, 156.9, 156.9] # (m/s^2)
      interval_scale_factor: [0.3, 0.3, 0.3] # (%)
      interval_misalignment: [1e-3, 1e-3, 1e-3] # (rad)
      interval_non_orthogonality: [5e-04, 5e-04, 5e-04, 5e-04, 5e-04, 5e-04] # (rad)
      resolution: [4.788e-04, 4.788e-04, 4.788e-04] # (m/s^2)

    # ****************** Gyroscope Model Parameters ******************
    gyroscope:
      N: [0.00021, 0.00023, 0.00019] # (rad/s^(1/2))
      B: [2.1e-05, 2.4e-05, 1.9e-05] # (rad/s)
      K: [3.2e-05, 3.6e-05, 2.9e-05] # (rad/s^(3/2))
      correlation_time: [300.0, 350.0, 250.0] # (s)
      interval_turn_on_bias: [
          8.72664625997165e-03,
          8.72664625997165e-03,
          8.72664625997165e-03,
        ] # (rad/s)
      measurement_range: [34.9, 34.9, 34.9] # (rad/s)
      interval_scale_factor: [0.5, 0.5, 0.5] # (%)
      interval_misalignment: [1e-3, 1e-3, 1e-3] # (rad)
      interval_non_orthogonality: [5e-04, 5e-04, 5e-04, 5e-04, 5e-04, 5e-04] # (rad)
      resolution: [1.0653e-06, 1.0653e-06, 1.0653e-06] # (rad/LSB)

  # ******************************************************************
  # Model Enable Settings
  # ******************************************************************
  model_enable_settings:
    # **************** Accelerometer Enable Settings ****************
    accelerometer:
      enable_local_ref_vec: true # enable local gravity vector
      enable_turn_on_bias: true
      enable_scaling: true
      enable_misalignment: true
      enable_stochastic_error: true
      enable_saturation: true
      enable_quantization: true

    # ****************** Gyroscope Enable Settings ******************
    gyroscope:
      enable_local_ref_vec: true # enable local earth rotation vector
      enable_turn_on_bias: true
      enable_scaling: true
      enable_misalignment: true
      enable_stochastic_error: true
      enable_saturation: true
      enable_quantization: true

  # ******************************************************************
  # Environment Settings
  # ******************************************************************
  environmental_settings:
    start_geo_position_llh: [50.78, 6.06, 200.0] # (deg, deg, m)
    start_geo_velocity_ned: [0.0, 0.0, 0.0] # (m/s, m/s, m/s)
