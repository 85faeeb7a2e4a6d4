<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>swarm_sim</name>
  <version>0.1.0</version>
  <description>Microscopic swarm simulator (eq. 2, with wind): simulates N/K robots of one shard per sortie and uploads per-cell visit counts; node wrapper swarm_sim_node.</description>
  <maintainer email="dev@example.com">Swarm pollination project</maintainer>
  <license>MIT</license>

  <exec_depend>bee_agent</exec_depend>
  <exec_depend>field_world</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <depend>rclpy</depend>
  <depend>bee_interfaces</depend>
  <depend>geometry_msgs</depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
