<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile that heli-sil's supervisor gives every node process of a run, and its own participant
  (FASTRTPS_DEFAULT_PROFILES_FILE, unless you set that variable yourself). It changes two protocol timings,
  nothing a ROS QoS sets:

  heartbeatPeriod 50 ms (Fast DDS default: 3 s). A reliable writer learns that a reader has a sample only
  from the reader's ACKNACK, and a reader sends one in answer to a heartbeat. While samples flow, heartbeats
  ride along with the data; after the LAST sample of a run only the periodic heartbeat asks, so a node that
  waits for its last messages to be acknowledged before it exits (heli_common.ros.wait_for_acks) waited up
  to 3 s, 1.6-2 s measured. 50 ms bounds that wait; it costs 20 small heartbeat messages a second per writer.
  docs/decisions.md#dds-heartbeat

  leaseAnnouncement 100 ms (Fast DDS default: 3 s). A participant that starts announces itself at once, but
  the participants already running answer only with their periodic announcement: a node that started after
  another waited up to 3 s to discover it (0.5-1.4 s measured per pair), and a run starts only when every pair
  has. 100 ms bounds that wait; it costs 10 small announcements a second per participant of the run (on
  localhost). docs/decisions.md#start-up
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="heli_sil_default_participant" is_default_profile="true">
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
  <data_writer profile_name="heli_sil_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
