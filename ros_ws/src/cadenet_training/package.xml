<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cadenet_training</name>
  <version>0.2.0</version>
  <description>Offline: what the experience stream learns from before it runs. seed_sed seeds the scene database from DAWN (embeddings, labels, each CAPE filter's measured gain with the quality stream's own pipeline) and trains the weather classifier beside it; DAWN's embeddings are cached here for the evaluation too.</description>
  <maintainer email="cadenet@example.org">CADENet developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cadenet_common</exec_depend>
  <exec_depend>cadenet_datasets</exec_depend>
  <exec_depend>cadenet_quality</exec_depend>
  <exec_depend>cadenet_experience</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
