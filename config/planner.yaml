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
    time_limit: 3.0                       # per request, inverse kinematics and fallbacks included
    trajectory_duration: 5.0
    compiled_nlp: false                   # NLP node blocks compiled to C (README, Performance)
    streaming: false                      # streaming replanning of target_pose (README, Streaming)
    streaming_intervals: 2                # m of a streamed plan
    streaming_time_limit: 0.2             # [s] per streamed plan
    streaming_lookahead: 0.2              # [s] a streamed trajectory starts this long after its solve
    # reference_controls: y_FTL of J2 (13), [L (m), theta (rad)]; unset: per request, the
    # follow-the-leader configuration that reaches the target. Paper 6.1's:
    # reference_controls: [0.04, 0.06, 0.05, 0.5, 3.641592653589793, 3.641592653589793]
    length_unit: 0.1
    distance_smoothing: 0.01              # eps of J2's distance (13), in length_unit (paper: 1e-4)
    terminal_mode: constraint             # constraint (reach within the tolerances) | penalty (M1)
    position_tolerance: 0.001             # [m]
    orientation_tolerance: 0.017453292519943295   # [rad], 1 degree
    clearance: 0.001                      # [m] from the robot's surface to the obstacles topic's set
