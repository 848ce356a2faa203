<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_visualization</name>
  <version>0.2.0</version>
  <description>Live views of the CADENet graph, off by default: overlay_node draws the reported tracks on the camera frame (/cadenet/debug/tracks, visualization_msgs/ImageMarker on /cadenet/debug/track_markers) for RViz and rqt; foxglove_bridge streams the camera, the tracks, both detection streams and the weather to Foxglove (a WebSocket server on 127.0.0.1); the same channels go to an MCAP (render_tracks --mcap).</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>cadenet_msgs</exec_depend>
  <exec_depend>cadenet_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <!-- PyPI foxglove-sdk (MIT), installed by make setup from requirements.txt (pinned there and in
       constraints.txt); named as rosdep names pip packages -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
