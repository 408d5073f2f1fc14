"""Tests of qref_ros.imu: the IMU error model, its files, Allan deviation, its wiring."""
