"""The field: cells, plant rows, cultivars, hive and visit targets, from a scenario file.

* :mod:`field_world.layout`   -- :class:`FieldLayout`, the discretised field (index conventions).
* :mod:`field_world.scenario` -- scenario YAML files: validation and the built-in scenarios.
* :mod:`field_world.node`     -- the ROS 2 node that serves the layout (needs rclpy).
"""

from .layout import FieldLayout, Rect
from .scenario import Scenario, ScenarioError, load_scenario, scenario_from_mapping, builtin_scenarios

__all__ = ["FieldLayout", "Rect", "Scenario", "ScenarioError", "load_scenario", "scenario_from_mapping",
           "builtin_scenarios"]
