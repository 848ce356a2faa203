"""Only the safety stream and the tracker: `ros2 launch cadenet_bringup safety.launch.py`."""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    def config(package, name):
        return os.path.join(get_package_share_directory(package), "config", name)

    camera = LaunchConfiguration("camera_topic")
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("camera_topic", default_value="camera/image_raw"),
        DeclareLaunchArgument("namespace", default_value=""),
        Node(package="cadenet_safety", executable="safety_node", name="safety_node", namespace=namespace,
             parameters=[config("cadenet_safety", "safety.yaml")], remappings=[("camera/image_raw", camera)],
             output="screen"),
        Node(package="cadenet_tracker", executable="tracker_node", name="tracker_node", namespace=namespace,
             parameters=[config("cadenet_tracker", "tracker.yaml")], output="screen"),
    ])
