"""Descriptors of swarm_sim_node's parameters (``ros2 param describe``): type (the default's,
in :data:`swarm_sim.node.DEFAULTS`), description with the unit, range, and which may change."""

from field_world.param_spec import ParamSpec

from .micro import BACKENDS, BOUNDARIES

#: Descriptors (``ros2 param describe``): only the wind may change while the node runs; a new
#: wind takes effect from the next sortie.
SPECS = {
    "shard_index": ParamSpec("k, 0-based index of this shard (< shard_count)", range=(0, 9998)),
    "shard_count": ParamSpec("K, number of shards sharing the robots (the hive's shard_count)", range=(1, 9999)),
    "wind_x": ParamSpec("x component of the wind the robots feel [ft/s]; can change between sorties",
                        range=(-1000.0, 1000.0), read_only=False),
    "wind_y": ParamSpec("y component of the wind the robots feel [ft/s]; can change between sorties",
                        range=(-1000.0, 1000.0), read_only=False),
    "backend": ParamSpec("micro-model kernel (bit-identical results)", choices=BACKENDS),
    "boundary": ParamSpec("micro-model domain boundary", choices=BOUNDARIES),
    "experiment_id": ParamSpec("follow only this experiment (empty: the first one broadcast)"),
    "layout_timeout": ParamSpec("give up (exit 1) when field_world has not answered by then [s]",
                                range=(0.1, 86400.0)),
    "key_file": ParamSpec("the run's signing key (a 0600 file; empty: unsigned messages, docs/SECURITY.md)"),
    "heartbeat_period": ParamSpec("seconds between two 'still alive' messages on swarm/heartbeat (0: none)",
                                  range=(0.0, 60.0)),
    "poses_rate": ParamSpec("live view: robot-position snapshots per second on ~/poses during a sortie "
                            "(geometry_msgs/PoseArray, m) [Hz]; 0: off", range=(0.0, 100.0)),
    "poses_max": ParamSpec("live view: at most this many robots per snapshot (a fixed subsample)", range=(1, 1000000)),
    "frame_id": ParamSpec("frame_id of the snapshots (the field's frame, as on field/occupancy)"),
    "autostart": ParamSpec("configure and activate at start-up (false: wait for `ros2 lifecycle set` or the "
                           "launch file)"),
}
