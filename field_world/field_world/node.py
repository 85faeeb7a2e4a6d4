"""field_world_node: serves the blueberry field's layout to the hive and the swarm, a lifecycle
node: ``configure`` creates the latched publishers, ``activate`` publishes the layout and the
occupancy grid and offers the service, ``deactivate`` withdraws the service (``autostart``,
default true, does configure and activate itself).

Parameters (``field_world/config/field_world_node.yaml``; :mod:`field_world.parameters`):

* ``scenario`` (string, default ``wind``): built-in scenario name or path of a scenario
  YAML; only its ``field`` (and targets) are used; loaded at start-up (a bad one: exit 2);
* ``frame_id`` (string, default ``field``): frame of the occupancy grid;
* ``autostart`` (bool, default true): configure and activate at start-up.

Interfaces (QoS chosen on purpose, see docs/ROS.md; names in :mod:`field_world.topics`):

* service ``field/get_layout`` (``bee_interfaces/srv/GetFieldLayout``): the layout, for
  nodes that need it at start-up (the hive and every swarm shard call it);
* topic ``field/layout`` (``bee_interfaces/msg/FieldLayout``), published once,
  **reliable + transient-local, depth 1** (latched): any later subscriber with a
  transient-local reader gets it;
* topic ``field/occupancy`` (``nav_msgs/msg/OccupancyGrid``), latched the same way:
  0 free, 50 cultivar 1, 75 cultivar 2, 90 other cultivars, 100 hive (see
  :mod:`field_world.ros_convert`); resolution = ``cell_size`` in m (REP 103), frame ``frame_id``.

It runs until SIGINT/SIGTERM (exit 0); a malformed scenario exits 2 with one line.
"""

from __future__ import annotations

import sys

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from .parameters import DEFAULTS, SPECS
from .ros_convert import layout_to_msg, occupancy_grid_msg
from .ros_runtime import Diagnostics, declare_parameters, run_node
from .scenario import load_scenario
from .topics import LATCHED_QOS, LAYOUT_SERVICE, LAYOUT_TOPIC, OCCUPANCY_TOPIC


class FieldWorldNode(LifecycleNode):
    """Loads the scenario's field and serves it (see the module docstring), a managed node."""

    def __init__(self, *, context=None, node_name: str = "field_world_node", parameter_overrides=None, **kw):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [], **kw)
        self.config = declare_parameters(self, DEFAULTS, SPECS)
        self.scenario = load_scenario(self.config["scenario"])     # ScenarioError (a ValueError): exit 2
        self.layout = self.scenario.layout
        self._layout_msg = layout_to_msg(self.layout)
        self.exit_code = None             # never set: serves until shut down
        self.requests_served = 0
        self.layout_pub = self.occupancy_pub = self.service = None
        self.diagnostics = Diagnostics(self, "field", lambda: (
            0 if self.service is not None else 1,
            f"serving {self.scenario.name!r}" if self.service is not None else "not active (ros2 lifecycle set)", {
                "cells": self.layout.num_cells, "rows": self.layout.num_rows,
                "requests_served": self.requests_served}))
        if self.config["autostart"]:
            self.trigger_configure()
            self.trigger_activate()

    def on_configure(self, state):
        """unconfigured -> inactive: the latched publishers of the layout and the occupancy grid."""
        from bee_interfaces.msg import FieldLayout as FieldLayoutMsg
        from nav_msgs.msg import OccupancyGrid

        self.layout_pub = self.create_publisher(FieldLayoutMsg, LAYOUT_TOPIC, LATCHED_QOS)
        self.occupancy_pub = self.create_publisher(OccupancyGrid, OCCUPANCY_TOPIC, LATCHED_QOS)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """inactive -> active: publish the latched topics and offer the layout service."""
        from bee_interfaces.srv import GetFieldLayout

        self.service = self.create_service(GetFieldLayout, LAYOUT_SERVICE, self._on_get_layout)
        self.layout_pub.publish(self._layout_msg)
        self.occupancy_pub.publish(occupancy_grid_msg(self.layout, frame_id=self.config["frame_id"],
                                                      stamp=self.get_clock().now().to_msg()))
        c = self.layout.counts()
        self.get_logger().info(
            f"field of scenario {self.scenario.name!r} ({self.scenario.source}): {c['nx']} x {c['ny']} cells of "
            f"{c['cell_size']} (M={c['M']}, M_F={c['M_F']}, M_H={c['M_H']}, Q={c['Q']}); serving "
            f"{LAYOUT_SERVICE}, latched {LAYOUT_TOPIC} and {OCCUPANCY_TOPIC}")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """active -> inactive: the service is withdrawn (the latched samples stay published)."""
        self.destroy_service(self.service)
        self.service = None
        return TransitionCallbackReturn.SUCCESS

    def _on_get_layout(self, request, response):
        response.layout = self._layout_msg
        self.requests_served += 1
        return response


def main(args=None) -> int:
    return run_node(FieldWorldNode, name="field_world_node", args=args)


if __name__ == "__main__":
    sys.exit(main())
