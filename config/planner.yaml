# planner_node parameters (ros2 run ctcr_planner planner_node --ros-args --params-file planner.yaml).
# Weights of paper section 6.1 (lambda0 = 400, lambda2 = 50, lambda3 = 5) and 6.2 (lambda1 = 400),
# evaluated in the paper's length unit of 0.1 m; lengths in m, angles in rad, times in s.
/**:
  ros__parameters:
    robot_file: robots/table1.yaml        # relative to share/ctcr_planner/config, or absolute
    frame_id: ctcr_base
    lambda0: 400.0
    lambda1: 400.0                        # used by target_path requests only
    lambda2: 50.0
    lambda3: 5.0
    lambda_orientation: 0.0
    volume_measure: ftl_deviation         # ftl_deviation | swept_area
    orientation_mode: none                # none | tangent | full
    intervals: 10
    time_limit: 30.0
    trajectory_duration: 5.0
    reference_controls: [0.04, 0.06, 0.05, 0.5, 3.641592653589793, 3.641592653589793]
    length_unit: 0.1
    position_tolerance: 0.01
