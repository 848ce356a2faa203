<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_bringup</name>
  <version>0.2.0</version>
  <description>Running the CADENet graph: graph.yaml, launch files, the Fast DDS profile, cadenet_launch (a supervisor for machines without ros2 launch) and cadenet_demo.</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>cadenet_msgs</exec_depend>
  <exec_depend>cadenet_common</exec_depend>
  <exec_depend>cadenet_safety</exec_depend>
  <exec_depend>cadenet_tracker</exec_depend>
  <exec_depend>cadenet_quality</exec_depend>
  <exec_depend>cadenet_experience</exec_depend>
  <exec_depend>cadenet_bag</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
