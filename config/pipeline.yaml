# Node parameters of the qref_ros pipeline for ROS 2 installs:
#   ros2 launch qref_ros qref_pipeline.launch.py            (uses this file and a model file)
#   ros2 run qref_ros gyro_emulator --ros-args --params-file pipeline.yaml \
#       --params-file paper_fig3.yaml
# The model parameters (model, k1, k2, k3, xi, eta, half_angle, coning_rate) live in the model
# files (paper_fig*.yaml). Every key here is a declared parameter of its node (test_launch.py).
gyro_emulator:
  ros__parameters:
    dt: 0.005                 # 200 Hz: a typical IMU rate; the integrator needs no setting
    duration: 0.0             # model seconds to publish; 0 = until Ctrl-C
    clock: realtime           # realtime | fast (fast also needs flow_control_topic)
    rate_factor: 1.0          # realtime: model seconds per wall second (writable at run time)
    frame_id: imu_link        # REP-145 sensor frame
    reference_frame_id: odom  # frame of truth/orientation
    gravity: 9.80665          # m/s², specific force of +g up at rest
    lever_arm: [0.0, 0.0, 0.0]  # m, body axes: where the IMU sits from the rotation centre
    qos_reliability: reliable # reliable also serves best-effort subscribers (imu_tools, EKF)
    qos_depth: 1000
    flow_control_window: 200
    batch: 50

attitude_integrator:
  ros__parameters:
    algorithm: third_order    # Plaksiy (2013) eqs. (9), (10); see `qref eval --help`
    input: delta_angle        # delta_angle | imu (angular_velocity x stamp interval)
    normalize: false
    alignment: truth          # truth (from truth/orientation) | given (initial_orientation)
    initial_orientation: [0.0, 0.0, 0.0, 1.0]   # x, y, z, w; used when alignment: given
    frame_id: odom
    publish_imu: true
    orientation_stddev: 1.0e-6  # rad: imu/data's orientation covariance, the algorithm's part
    qos_reliability: reliable
    qos_depth: 1000

drift_evaluator:
  ros__parameters:
    estimate_topic: attitude/orientation  # or e.g. imu/data of imu_filter_madgwick
    estimate_type: QuaternionStamped      # QuaternionStamped | Imu
    truth_topic: truth/orientation
    frame: inertial                       # inertial | body
    overwrite: false
    compression: none                     # none | zstd | lz4
    flush_period: 1.0
    buffer_limit: 10000
    restart_after: 1.0
    qos_reliability: reliable
    qos_depth: 1000
