<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the recorder (parameter shared_memory false, the default): it must never
  hold up the loop it records. UDPv4 on the loopback interface only, no shared memory.

  Why: a Fast DDS shared-memory port is guarded by a mutex that lives in shared memory and is
  taken by the port's readers and its writers alike. A recorder that is frozen (SIGSTOP, a
  debugger) or throttled while its reception thread holds that mutex blocks every writer that
  sends to it, the plant and the controller in the middle of a tick: measured, a 2 s pause of
  the recorder stalled the realtime loop for 2 s, a recorder throttled to 3 % of a core cost
  the plant 100 ms stalls. A UDP socket shares nothing: what a stalled recorder cannot take is
  dropped by the kernel and resent by a reliable writer (lockstep) or counted by the recorder
  and reported (realtime, best effort). And after a 5 s freeze of the recorder Fast DDS did not
  resume sending the controller's topics to its shared-memory port at all.

  dsmc_ros.nodes.process.use_recorder_transport loads it under ROS_AUTOMATIC_DISCOVERY_RANGE
  LOCALHOST (rmw_fastrtps adds its own shared-memory transport there, so the process runs as
  SUBNET with this loopback-only whitelist and 127.0.0.1 as static peer: nothing leaves the
  host, as LOCALHOST promises).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsmc_recorder_udp</transport_id>
        <type>UDPv4</type>
        <!-- Socket receive buffer [bytes]; the kernel caps it at net.core.rmem_max. -->
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <data_writer profile_name="dsmc_recorder_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
    <participant profile_name="dsmc_recorder_udp" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>dsmc_recorder_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
