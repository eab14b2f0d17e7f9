"""rosbag2-compatible MCAP recording and replay, and plots from a bag."""
