"""The IMU error model: its configuration, its files, its compiled loop, Allan deviation."""
