"""rosbag2 tools of CADENet without ros2 bag."""
