# IMU error preset "tactical": a tactical-grade IMU.
# Source: a grade's typical values, neither a datasheet nor a fit: the tactical-grade IMU_errors
# of P. D. Groves' MATLAB software for "Principles of GNSS,
# Inertial, and Multisensor Integrated Navigation Systems", 2nd ed. (2013) (the reference sheet
# names its demo 9): biases b_g = (−9, 13, −8) °/h and b_a = (900, −1300, 800) µg, scale factor
# and cross-coupling M_g, M_a in ppm, g-dependent bias G_g in °/h/g, gyro noise 0.01 °/√h,
# accelerometer noise 100 µg/√Hz, quantisation 2e-4 rad/s and 1e-2 m/s² (Groves quantises the
# rate with the residual carried, as here). Converted with 1° = π/180 rad, g = 9.80665 m/s².
# No magnetometer in the source: ideal.
source: "typical values of a grade, neither a datasheet nor a fit: Groves, Principles of GNSS, Inertial, and Multisensor Integrated Navigation Systems, 2nd ed., MATLAB software, tactical-grade IMU_errors"
seed: 0
gyroscope:
  noise_density: 2.908882086657216e-06       # rad/s/√Hz = 0.01 °/√h
  bias: [-4.3633231299858234e-05, 6.302577854423968e-05, -3.878509448876288e-05]  # rad/s
  scale_misalignment: [400.0e-6, -300.0e-6, 250.0e-6,
                       0.0, -300.0e-6, -150.0e-6,
                       0.0, 0.0, -350.0e-6]
  g_sensitivity: [4.449351338108145e-07, -5.438096079909955e-07, -2.96623422540543e-07,
                  -2.471861854504525e-07, 9.393075047117195e-07, -7.909957934414481e-07,
                  1.483117112702715e-07, 5.438096079909955e-07, -6.426840821711765e-07]  # (rad/s)/(m/s²)
  resolution: 2.0e-04                        # rad/s
accelerometer:
  noise_density: 9.80665e-04                 # m/s²/√Hz = 100 µg/√Hz
  bias: [8.825985e-03, -1.2748645e-02, 7.84532e-03]  # m/s²
  scale_misalignment: [500.0e-6, -300.0e-6, 200.0e-6,
                       -150.0e-6, -600.0e-6, 250.0e-6,
                       -250.0e-6, 100.0e-6, 450.0e-6]
  resolution: 1.0e-02                        # m/s²
magnetometer: {}
