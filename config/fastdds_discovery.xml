<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp, the Jazzy default) participant profile used by the demo and the
  tests for the nodes they start together: FASTRTPS_DEFAULT_PROFILES_FILE=<this file>.

  A new participant announces itself (SPDP) 5 times at 0.1 s, then every 3 s. Participants started
  together find each other only after the later one's announcements reach the earlier ones and the
  earlier ones announce again; Python nodes take 0.3-0.6 s to create theirs, so the last of three
  was regularly discovered only at the first periodic announcement, 2.8 s after the start
  (measured with the demo's readiness check). 20 initial announcements at 0.1 s cover the start-up
  of all nodes: ready in 0.8-1.1 s. Only the start-up phase changes; the period (3 s) and lease
  duration (20 s) stay at their defaults. The ROS settings (domain id, ROS_AUTOMATIC_DISCOVERY_RANGE)
  are applied by the rmw on top of this profile. Other RMW implementations ignore the variable.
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
