<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the qref_ros nodes (ros/nodes/common.py's use_dds_profile gives it to
  every node process unless FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE
  is set).

  A reliable writer repairs a lost sample when a heartbeat makes the reader ask for it, and
  a reader delivers in order, so one sample dropped by a full transport queue stops a topic
  until the next heartbeat: 3 s by default, long enough to stall a fast run and, at kHz
  rates, to outgrow the history depth and lose messages. A 10 ms heartbeat bounds the stall
  to about 10 ms.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="qref_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
