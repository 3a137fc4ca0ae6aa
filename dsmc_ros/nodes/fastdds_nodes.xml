<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (rmw_fastrtps_cpp) profile of a dsmc node process (plant, controller, recorder)
  started with parameter shared_memory true (the plant's and the controller's default); the
  recorder, and in realtime the plant and the controller, load fastdds_udp.xml (it says why). Either is used only when the user has no Fast DDS configuration of their own (see
  dsmc_ros.nodes.process.fastdds_profile_to_use). The same transports as Fast DDS's built-in set
  (shared memory and UDPv4); what differs:

  - Deeper receive queues, so that a burst reaching a busy process (a recorder on a loaded
    machine) is queued instead of dropped: a dropped sample of a reliable writer is resent
    only when the receiver answers the writer's next heartbeat.
  - A larger shared-memory segment per process (the writer's side of a burst into a stalled
    reader: Fast DDS's 512 KiB are some 2,000 samples of the loop).
  - Writers send a heartbeat every 50 ms instead of every 3 s: a lost sample is resent within
    50 ms, and a node that stops waits at most that long for its subscribers to acknowledge
    its last samples (Publisher.wait_for_all_acked), instead of up to 3 s.
  - A participant announces itself 30 times at 100 ms when it starts instead of 5 times: a node
    learns of one started before it only from that one's announcements, and dsmc_bringup's
    recorder is up some 0.5 s before the plant and the controller, after its 5 announcements,
    so they matched it only at its next periodic one, 3 s later (the loop's start held that
    long in 5 of 6 bringups; docs/performance.md "Discovery at the start").
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsmc_nodes_shm</transport_id>
        <type>SHM</type>
        <!-- Messages waiting in the process's shared-memory port (default 512), one per
             datagram: the port file grows from 52 KiB to 364 KiB. -->
        <port_queue_capacity>16384</port_queue_capacity>
        <!-- The process's own segment, which its writers' samples live in until every reader
             has taken them [bytes] (default 512 KiB). -->
        <segment_size>8388608</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>dsmc_nodes_udp</transport_id>
        <type>UDPv4</type>
        <!-- Socket receive buffer [bytes] (default: the system's, 208 KiB on Linux); the
             kernel caps it at net.core.rmem_max. -->
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <data_writer profile_name="dsmc_nodes_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
    <participant profile_name="dsmc_nodes" is_default_profile="true">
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
          <transport_id>dsmc_nodes_shm</transport_id>
          <transport_id>dsmc_nodes_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
