<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, the Jazzy default) participant profile used by the demo and the
  tests for the nodes they start together: FASTRTPS_DEFAULT_PROFILES_FILE=<this file>.

  A new participant announces itself (SPDP) 5 times at 0.1 s, then every 3 s. With that default,
  the last of three Python nodes started together (each takes 0.3-0.6 s to create its participant)
  was regularly discovered only at the first periodic announcement, 2.8 s after the start
  (measured with the demo's readiness check); with 20 initial announcements at 0.1 s, all were
  ready in 0.8-1.1 s. Only the start-up phase changes: the period (3 s) and the lease duration
  (20 s) stay at their defaults. A node joining a domain where others already run usually hears
  of them within 0.6 s, but now and then only at their next periodic announcement (1 probe in 8
  took 3.1 s), so the demo stays one period on its domain before it sends a request. The ROS
  settings (domain id, ROS_AUTOMATIC_DISCOVERY_RANGE) are applied by the rmw on top of this
  profile. Other RMW implementations ignore the variable.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ctcr_planner_startup_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
