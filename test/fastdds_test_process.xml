<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the pytest process (loaded by conftest.py; child processes keep theirs).
  Tests publish bursts of 1,000 messages into a recorder process and stop it right after.
  A datagram the transport drops on the way is resent when the receiver answers the writer's
  next heartbeat: with Fast DDS's 3 s period, after the stopped recorder has closed its bag.
  Drops happen on a loaded machine: the receiver's shared-memory port is full (the recorder's
  own profile deepens it, but a port file left by a killed process keeps its old 512-datagram
  size), or the writer's 512 KiB segment is reused before a slow receiver has read it.
  So the test writers hold a whole burst (a 16 MiB segment) and resend within 0.1 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>test_process_shm</transport_id>
        <type>SHM</type>
        <segment_size>16777216</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>test_process_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <data_writer profile_name="dsmc_ros_tests_writer" is_default_profile="true">
      <times>
        <!-- A reliable writer resends what a receiver missed when the receiver answers its
             heartbeat: every 0.1 s here instead of Fast DDS's 3 s. -->
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
    <participant profile_name="dsmc_ros_tests" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>test_process_shm</transport_id>
          <transport_id>test_process_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
