<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bee_agent</name>
  <version>0.1.0</version>
  <description>Model of one robotic bee: the velocity field toward the beacon (eq. 1) and the hover / fly switching of the stochastic strategy. Pure Python, no ROS graph.</description>
  <maintainer email="dev@example.com">Swarm pollination project</maintainer>
  <license>MIT</license>

  <exec_depend>field_world</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
