<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_common</name>
  <version>0.2.0</version>
  <description>Shared code of every CADENet package. ROS-free: the box type (Detections), the YOLO detector wrapper with safe model resolution, image conversion, the image statistics both background streams read (dark channel, atmospheric light, WEM features), camera motion, scheduling and the condition / weather-source constants. cadenet_common.ros: the thin ROS helpers (parameters, QoS, topic names, message conversions, node tools).</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>cadenet_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
