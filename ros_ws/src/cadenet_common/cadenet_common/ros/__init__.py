"""
The thin ROS 2 helpers every CADENet node shares: parameters, QoS, topic names, message conversions and node tools.

Everything outside this subpackage imports without rclpy.
"""
