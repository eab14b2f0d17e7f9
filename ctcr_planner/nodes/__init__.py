"""Thin rclpy nodes: planner_node, sim_node, recorder_node, replay_node (``ros2 run ctcr_planner``)."""
