<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings of the graph (fwfr-takeoff run and launch/graph.launch.py point
  FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE here unless they are set).

  A reliable writer announces what it holds every heartbeatPeriod, and a reader asks for
  what it lost only then: Fast DDS's default is 3 s. On a busy PC the recorder, on the
  ordinary scheduler beside a CPU-bound process, lost samples of the 500 Hz topics, and the
  lockstep plant, which holds back while the recorder lags by 500 samples, stood still until
  the repair: 3 of 4 lockstep runs beside a hog took 2.75-2.88 s for 2500 samples instead of
  1.6. With 50 ms, 6 of 6 took 1.53-1.73 s (docs, "On a busy PC"). The cost: one small
  submessage per writer every 50 ms.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="fwfr_takeoff_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
