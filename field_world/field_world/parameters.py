"""field_world_node's parameters (``ros2 param describe``): :data:`DEFAULTS` (the type is the
default's) and :data:`SPECS` (description, read-only). Every one is read-only."""

from .param_spec import ParamSpec

DEFAULTS = {"scenario": "wind", "frame_id": "field", "autostart": True}

SPECS = {"scenario": ParamSpec("built-in scenario name (uniform, nonuniform, wind) or scenario YAML path"),
         "frame_id": ParamSpec("frame_id of the nav_msgs/OccupancyGrid on field/occupancy"),
         "autostart": ParamSpec("configure and activate at start-up (false: wait for `ros2 lifecycle set` or the "
                                "launcher)")}
