# IMU error preset "consumer": a consumer-grade MEMS IMU.
# Source: a grade's typical values, neither a datasheet nor a fit: the consumer-grade IMU_errors
# of P. D. Groves' MATLAB software for "Principles of GNSS,
# Inertial, and Multisensor Integrated Navigation Systems", 2nd ed. (2013) (Inertial_Demo_3.m;
# the reference sheet names demo 7): biases b_g = (−180, 260, −160) °/h and
# b_a = (9000, −13000, 8000) µg, scale factor and cross-coupling M_g, M_a in ppm (1–6 %),
# g-dependent bias G_g in °/h/g, gyro noise 1 °/√h, accelerometer noise 1000 µg/√Hz,
# quantisation 2e-3 rad/s and 1e-1 m/s² (with the residual carried, as here). Converted with
# 1° = π/180 rad, g = 9.80665 m/s². No magnetometer in the source: ideal.
source: "typical values of a grade, neither a datasheet nor a fit: Groves, Principles of GNSS, Inertial, and Multisensor Integrated Navigation Systems, 2nd ed., MATLAB software, consumer-grade IMU_errors"
seed: 0
gyroscope:
  noise_density: 2.908882086657216e-04       # rad/s/√Hz = 1 °/√h
  bias: [-8.726646259971648e-04, 1.2605155708847937e-03, -7.757018897752575e-04]  # rad/s
  scale_misalignment: [40000.0e-6, -14000.0e-6, 12500.0e-6,
                       0.0, -30000.0e-6, -7500.0e-6,
                       0.0, 0.0, -17500.0e-6]
  g_sensitivity: [4.449351338108145e-05, -5.438096079909955e-05, -2.96623422540543e-05,
                  -2.471861854504525e-05, 9.393075047117195e-05, -7.90995793441448e-05,
                  1.483117112702715e-05, 5.438096079909955e-05, -6.426840821711765e-05]  # (rad/s)/(m/s²)
  resolution: 2.0e-03                        # rad/s
accelerometer:
  noise_density: 9.80665e-03                 # m/s²/√Hz = 1000 µg/√Hz
  bias: [8.825985e-02, -1.2748645e-01, 7.84532e-02]  # m/s²
  scale_misalignment: [50000.0e-6, -15000.0e-6, 10000.0e-6,
                       -7500.0e-6, -60000.0e-6, 12500.0e-6,
                       -12500.0e-6, 5000.0e-6, 20000.0e-6]
  resolution: 1.0e-01                        # m/s²
magnetometer: {}
