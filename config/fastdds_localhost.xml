<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of gyro_emulator under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  (ros/nodes/common.py's use_udp_only gives it to the emulator's process, unless the user
  chose transports or a profile).

  At LOCALHOST, rmw_fastrtps adds a shared-memory transport to every participant, whatever
  FASTDDS_BUILTIN_TRANSPORTS or a profile say. Fast DDS 2.14's shared memory can block the
  first send to a reader's port for healthy_check_timeout_ms / 3 (333 ms by default) in the
  sending thread: the emulator's publishing thread, and so every reader's stream. This
  profile keeps LOCALHOST's isolation without it: one UDP transport on 127.0.0.1 only,
  discovery by unicast with 127.0.0.1 as the peer (no multicast), while the process runs
  with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, which leaves the profile alone. Nodes
  that discover at LOCALHOST (other qref_ros nodes, the stack under test, ros2 CLI tools)
  find it as they find each other.

  The writers' 10 ms heartbeat is config/fastdds.xml's (why: there).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>qref_ros_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="qref_ros_localhost_udp" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
      </builtin>
      <userTransports>
        <transport_id>qref_ros_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="qref_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
