<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_datasets</name>
  <version>0.2.0</version>
  <description>Offline: the DAWN dataset's reader and its tuning / held-out halves, and detection scoring against ground truth (class-aware greedy matching, the paper's protocol). Used by the bag tools, the training and the evaluation; no stream imports it.</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cadenet_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pil</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
