<?xml version="1.0" encoding="UTF-8" ?>
<!--
  pneutdc's Fast DDS profile (used by every pneutdc node unless you set your own profile
  file in FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE).

  One change to the Fast DDS defaults: a reliable writer announces what it has (the
  heartbeat) every 20 ms instead of every 3 s. A reliable reader delivers in order, so after
  a sample is lost (a reader that stalled under load overflows its transport queue) nothing
  newer is delivered until the loss is repaired, and the repair waits for the writer's next
  heartbeat: 0.5-0.75 s of silence on a 1 kHz loop topic with the default, 10-14 ms with this
  profile (docs/design.md, finding F7; benchmarks/bench_repair.py measures it).
  If you use your own profile, copy this <times> element into its default publisher.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="pneutdc_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>20000000</nanosec>
      </heartbeatPeriod>
    </times>
  </publisher>
</profiles>
