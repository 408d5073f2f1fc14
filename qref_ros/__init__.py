"""qref_ros: exact reference rotation models as a synthetic strapdown gyro for ROS 2."""

__version__ = '0.1.0'
