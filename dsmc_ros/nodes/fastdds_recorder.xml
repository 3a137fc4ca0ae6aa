<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (rmw_fastrtps_cpp) participant profile of the dsmc_recorder process: deeper receive
  queues than Fast DDS's defaults, so that a burst reaching a busy recorder is queued instead of
  dropped. A dropped sample of a reliable writer is resent only after the writer's next
  heartbeat (3 s by default, at most 256 samples per writer and round), which is after a
  stopping recorder has closed its bag. dsmc_recorder uses this file only when the user has no
  Fast DDS configuration of their own (see dsmc_ros.recorder_node.fastdds_profile_to_use).

  Same transports as Fast DDS's built-in set (shared memory and UDPv4); only the queues differ.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsmc_recorder_shm</transport_id>
        <type>SHM</type>
        <!-- Messages waiting in the recorder's shared-memory port (default 512), one per
             datagram: the port file grows from 52 KiB to 364 KiB. -->
        <port_queue_capacity>16384</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>dsmc_recorder_udp</transport_id>
        <type>UDPv4</type>
        <!-- Socket receive buffer [bytes] (default: the system's, 208 KiB on Linux); the
             kernel caps it at net.core.rmem_max. -->
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dsmc_recorder" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>dsmc_recorder_shm</transport_id>
          <transport_id>dsmc_recorder_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
