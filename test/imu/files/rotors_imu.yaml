# The imu_plugin_macro arguments of a rotors xacro, one per line (SI units).
gyroscope_noise_density: 0.0003394        # rad/s/sqrt(Hz), two-sided
gyroscope_random_walk: 0.000038785        # rad/s^2/sqrt(Hz): drives the bias
gyroscope_bias_correlation_time: 1000.0   # s
gyroscope_turn_on_bias_sigma: 0.0087      # rad/s
accelerometer_noise_density: 0.004        # m/s^2/sqrt(Hz)
accelerometer_random_walk: 0.006          # m/s^3/sqrt(Hz)
accelerometer_bias_correlation_time: 300.0
accelerometer_turn_on_bias_sigma: 0.196   # m/s^2
