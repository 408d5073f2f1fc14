# IMU noise parameters for kalibr_calibrate_imu_camera (a MEMS IMU, values from an Allan fit).
# Continuous-time densities, as Kalibr's IMU noise model defines them.

#Accelerometers
accelerometer_noise_density: 2.2e-03   # [ m / s^2 / sqrt(Hz) ]  white noise
accelerometer_random_walk:   3.5e-03   # [ m / s^3 / sqrt(Hz) ]  bias diffusion

#Gyroscopes
gyroscope_noise_density:     1.9e-04   # [ rad / s / sqrt(Hz) ]  white noise
gyroscope_random_walk:       2.8e-05   # [ rad / s^2 / sqrt(Hz) ] bias diffusion

rostopic:                    /imu0      # the IMU's topic in the bag
update_rate:                 200.0      # Hz, the rate Kalibr discretises with
