# sim_node parameters (ros2 run ctcr_planner sim_node --ros-args --params-file sim.yaml).
# initial_controls: y = [L_1..L_N (m), theta_1..theta_N (rad)], paper section 6.1's y(0).
/**:
  ros__parameters:
    robot_file: robots/table1.yaml        # relative to share/ctcr_planner/config, or absolute
    frame_id: ctcr_base
    rate_hz: 100.0
    visualization_rate_hz: 20.0
    initial_controls: [0.04, 0.06, 0.05, 0.5, 3.64, 3.84]
