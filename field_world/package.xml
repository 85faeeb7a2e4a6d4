<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>field_world</name>
  <version>0.1.0</version>
  <description>The blueberry field of the robotic-bee swarm: scenario YAML files, the grid layout (rows, cultivars, hive, target visits), and a node serving the layout on a latched topic and a GetFieldLayout service.</description>
  <maintainer email="dev@example.com">Swarm pollination project</maintainer>
  <license>MIT</license>

  <depend>rclpy</depend>
  <depend>nav_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rcl_interfaces</depend>
  <depend>bee_interfaces</depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
