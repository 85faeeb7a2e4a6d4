# Parameters of swarm_sim_node (swarm_sim/node.py), one simulator shard; defaults = the
# built-in wind scenario. The key /** applies them whatever the node is renamed to
# (scripts/run_experiment.sh names the shards swarm_sim_0, swarm_sim_1, ...).
# k_fly, dt, t_s, N, K and the seed are NOT parameters: they come in each broadcast.
/**:
  ros__parameters:
    shard_index: 0          # k, 0-based index of this shard
    shard_count: 1          # K, number of shards (must equal the hive's shard_count)
    wind_x: 1.0             # wind felt by the robots [ft/s] (the hive never sees it)
    wind_y: -2.0
    backend: auto           # micro model: auto | numpy | numba (bit-identical results)
    boundary: unbounded     # unbounded (the paper) | absorbing
    experiment_id: ""       # follow only this experiment ("" = the first one broadcast)
    layout_timeout: 60.0    # [s] give up (exit 1) if field_world does not answer by then
    autostart: true         # configure + activate at start (false: `ros2 lifecycle set <node> configure|activate`)
    key_file: ""            # the run's signing key (0600 file; the launcher passes DIR/run.key); "" = unsigned
    heartbeat_period: 0.5   # [s] between two "still alive" messages on swarm/heartbeat (0 = none)
    poses_rate: 2.0         # [Hz] live view: robot-position snapshots on ~/poses during a sortie (0 = off)
    poses_max: 500          # live view: at most this many robots per snapshot (a fixed subsample)
    frame_id: field         # frame of the snapshots (the field's, as on field/occupancy)
