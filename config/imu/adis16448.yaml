# IMU error preset "adis16448": Analog Devices ADIS16448 MEMS IMU.
# Source: the ADIS16448 defaults of rotors_simulator
# (rotors_gazebo_plugins/include/rotors_gazebo_plugins/gazebo_imu_plugin.h, reused by
# gz-sensors' IMU noise example), which are Kalibr-style values:
#   gyroscope  noise 2·35 °/h/√Hz, random walk 2·4 °/h/√s, turn-on σ 0.5 °/s
#   accelerometer noise 2·2e-3 m/s²/√Hz, random walk 2·3e-3 m/s³/√Hz, turn-on σ 20e-3·9.8 m/s²
# rotors drives a Gauss–Markov bias (T_c 1000 s gyro, 300 s accelerometer) with the random-walk
# density; here random_walk is K of a pure random walk (Kalibr's meaning), which agrees with
# rotors' bias for times well below T_c (docs/imu-errors.md, "Kalibr files"). No magnetometer
# values in the source: ideal.
seed: 0
gyroscope:
  noise_density: 3.393695767766752e-04       # rad/s/√Hz
  random_walk: 3.878509448876288e-05         # rad/s²/√Hz
  turn_on_bias_sigma: 8.726646259971648e-03  # rad/s
accelerometer:
  noise_density: 4.0e-03                     # m/s²/√Hz
  random_walk: 6.0e-03                       # m/s³/√Hz
  turn_on_bias_sigma: 0.196                  # m/s²
magnetometer: {}
