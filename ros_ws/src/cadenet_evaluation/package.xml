<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_evaluation</name>
  <version>0.2.0</version>
  <description>Offline evaluation and benchmarks of CADENet: DAWN C1/C2 evaluation, WEM and weather accuracy, descriptor study, safety / quality / tracker / k-NN benchmarks, reports and panels. Nothing here runs in the graph.</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cadenet_training</exec_depend>
  <exec_depend>cadenet_datasets</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>cadenet_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>cadenet_common</exec_depend>
  <exec_depend>cadenet_safety</exec_depend>
  <exec_depend>cadenet_tracker</exec_depend>
  <exec_depend>cadenet_quality</exec_depend>
  <exec_depend>cadenet_experience</exec_depend>
  <exec_depend>cadenet_bag</exec_depend>
  <exec_depend>cadenet_bringup</exec_depend>
  <exec_depend>cadenet_visualization</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
