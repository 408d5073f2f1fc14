# -*- coding: utf-8 -*-
"""IMU error profile of the test unit for gnss-ins-sim (a mid-grade MEMS)."""
import numpy as np

fs = [100.0, 10.0, 100.0]   # IMU, GPS, magnetometer sample rates (Hz), as Sim takes them

imu_err = {
    # gyro bias, deg/hr
    'gyro_b': np.array([0.0, 0.0, 0.0]),
    # gyro angle random walk, deg/rt-hr
    'gyro_arw': np.array([0.25, 0.25, 0.30]),
    # gyro bias instability, deg/hr
    'gyro_b_stability': np.array([30.0, 30.0, 36.0]),
    # gyro bias instability correlation, sec.
    'gyro_b_corr': np.array([3000.0, 3000.0, 3000.0]),
    # accelerometer bias, m/s^2
    'accel_b': np.array([0.0e-3, 0.0e-3, 0.0e-3]),
    # accelerometer velocity random walk, m/s/rt-hr
    'accel_vrw': np.array([0.03119, 0.03009, 0.04779]),
    # accelerometer bias instability, m/s^2
    'accel_b_stability': np.array([4.29e-3, 5.72e-3, 8.02e-3]),
    # accelerometer bias instability correlation, sec. Similar to gyro_b_corr
    'accel_b_corr': np.array([3000.0, 3000.0, 3000.0]),
    # magnetometer noise std, uT
    'mag_std': np.array([0.2, 0.2, 0.2])
}
