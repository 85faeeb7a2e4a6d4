<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pollinate</name>
  <version>0.1.0</version>
  <description>The pollination system composed for offline work: the pollinate CLI (layout, evaluate, compare, optimize, reproduce, bench), the experiment engine's in-process transport (the micro model flies each broadcast) and micro-model validation of plans. Depends on both swarm_sim and hive_supervisor, which never import each other.</description>
  <maintainer email="dev@example.com">Swarm pollination project</maintainer>
  <license>MIT</license>

  <exec_depend>bee_agent</exec_depend>
  <exec_depend>field_world</exec_depend>
  <exec_depend>hive_supervisor</exec_depend>
  <exec_depend>swarm_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
