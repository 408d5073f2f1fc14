# IMU error preset "adis16448": Analog Devices ADIS16448 MEMS IMU.
# Source: a simulator's defaults, neither a datasheet nor a fit as far as the source says: the
# ADIS16448 values of rotors_simulator
# (rotors_gazebo_plugins/include/rotors_gazebo_plugins/gazebo_imu_plugin.h, "default values for
# use with ADIS16448 IMU", reused by gz-sensors' IMU noise example):
#   gyroscope  noise 2·35 °/h/√Hz, random walk 2·4 °/h/√s, turn-on σ 0.5 °/s
#   accelerometer noise 2·2e-3 m/s²/√Hz, random walk 2·3e-3 m/s³/√Hz, turn-on σ 20e-3·9.8 m/s²
# Read here as Kalibr reads such values: random_walk is K of a pure random walk. rotors itself
# drives a Gauss–Markov bias from zero with that density (T_c 1000 s gyroscope, 300 s
# accelerometer), the same for times well below T_c; a rotors plugin block with these values
# (--imu-format rotors) reads in rotors' meaning (docs/imu-errors.md, "Dialects"). No
# magnetometer values in the source: ideal.
source: "simulator defaults: rotors_simulator's ADIS16448 values (gazebo_imu_plugin.h), as Kalibr reads them"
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
