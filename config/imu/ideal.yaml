# IMU error preset "ideal": every term zero, so the sensor topics carry the exact model values
# (bit for bit the output without an error model).
# Source: none needed.
source: "none: every term zero"
seed: 0
gyroscope: {}
accelerometer: {}
magnetometer: {}
