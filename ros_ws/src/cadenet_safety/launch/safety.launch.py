"""Only the safety stream and the tracker: `ros2 launch cadenet_safety safety.launch.py`."""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory("cadenet_safety"), "config")
    camera = LaunchConfiguration("camera_topic")
    return LaunchDescription([
        DeclareLaunchArgument("camera_topic", default_value="/camera/image_raw"),
        Node(package="cadenet_safety", executable="safety_node", name="safety_node",
             parameters=[os.path.join(config, "safety.yaml")], remappings=[("/camera/image_raw", camera)],
             output="screen"),
        Node(package="cadenet_safety", executable="tracker_node", name="tracker_node",
             parameters=[os.path.join(config, "tracker.yaml")], output="screen"),
    ])
