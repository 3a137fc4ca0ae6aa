<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of a dsmc node with parameter shared_memory false (the recorder's default;
  the plant's and the controller's in realtime, set by config/realtime.yaml and by dsmc_bringup
  for a realtime plant): UDPv4 on the loopback interface only, no shared memory.

  Why: a Fast DDS shared-memory port is guarded by a mutex that lives in shared memory and is
  taken by the port's readers and its writers alike. A subscriber that is frozen (SIGSTOP,
  Ctrl-Z of a topic echo, a debugger) or throttled while its reception thread holds that mutex
  blocks every writer that sends to it: measured, a 2 s pause of the recorder stalled the
  realtime loop for 2 s, a recorder throttled to 3 % of a core cost the plant 100 ms stalls,
  and a stranger's subscriber on joint_states frozen for 5 s stalled the loop 2 s (zero torque
  after command_timeout). After a 5 s freeze of the recorder Fast DDS did not resume sending
  the controller's topics to its shared-memory port at all. A UDP socket shares nothing: what a
  stalled subscriber cannot take is dropped by the kernel, and resent (within the writer's
  history, parameter publish_history) only if the subscriber is reliable and asks for it.
  Cost: the lockstep loop ran 7 to 18 % slower over UDP (docs/performance.md), and a flood of
  strangers' messages can overflow a socket where a shared-memory port queues 16,384: so
  lockstep keeps shared memory for the plant and the controller.

  As in fastdds_nodes.xml (which says why): writers' heartbeats every 50 ms, and 30
  announcements at 100 ms when the participant starts.

  dsmc_ros.nodes.process.use_transport loads it under ROS_AUTOMATIC_DISCOVERY_RANGE LOCALHOST
  (rmw_fastrtps adds its own shared-memory transport there, so the process runs as SUBNET with
  this loopback-only whitelist and 127.0.0.1 as static peer: nothing leaves the host, as
  LOCALHOST promises).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsmc_nodes_udp_only</transport_id>
        <type>UDPv4</type>
        <!-- Socket receive buffer [bytes]; the kernel caps it at net.core.rmem_max. -->
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <data_writer profile_name="dsmc_nodes_udp_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
    <participant profile_name="dsmc_nodes_udp_only" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
        <userTransports>
          <transport_id>dsmc_nodes_udp_only</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
