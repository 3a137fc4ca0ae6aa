<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile of the impostors of test/harness/impostors.py: the participant announces
  itself every 100 ms instead of every 3 s, as any attacker may.

  Why: a participant learns of one started before it only from that one's announcements. The
  impostor is up long before dsmc_bringup's nodes, so with Fast DDS's 3 s period they learned
  of it anywhere from at once to 3 s after they started, and the loop of 3,000 samples could
  be over before the impostor heard a state: the tests' premise (an impostor the run's nodes
  know before their loop starts) depended on the phase of its announcements.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="dsmc_test_impostor" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>100000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
