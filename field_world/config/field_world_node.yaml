# Parameters of field_world_node (field_world/node.py); defaults = the built-in wind scenario.
#   .venv/bin/field_world_node --ros-args --params-file field_world/config/field_world_node.yaml
#   ros2 run field_world field_world_node --ros-args --params-file $(ros2 pkg prefix field_world)/share/field_world/config/field_world_node.yaml
field_world_node:
  ros__parameters:
    scenario: wind          # built-in scenario name (uniform, nonuniform, wind) or a scenario YAML path
    frame_id: field         # frame_id of the nav_msgs/OccupancyGrid on field/occupancy
    autostart: true         # configure and activate at start-up (false: `ros2 lifecycle set` drives it)
