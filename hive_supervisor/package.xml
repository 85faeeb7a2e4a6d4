<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hive_supervisor</name>
  <version>0.1.0</version>
  <description>The hive: macroscopic model (eqs. 3-14), metrics f1-f3, optimisers (the paper's Metropolis, adjoint search), open / closed-loop strategies and the experiment engine; hive_supervisor_node is its ROS 2 transport (broadcasts sortie parameters, collects uploads).</description>
  <maintainer email="dev@example.com">Swarm pollination project</maintainer>
  <license>MIT</license>

  <exec_depend>bee_agent</exec_depend>
  <exec_depend>field_world</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <depend>rclpy</depend>
  <depend>bee_interfaces</depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
