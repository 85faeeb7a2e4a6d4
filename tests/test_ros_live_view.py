"""The live view (issue 11, item 6), by subscribing over a real graph: the hive's latched
cumulative visit map (an OccupancyGrid on the field's grid in metres, scaled to the target)
after every sortie, and /diagnostics from every node."""

import numpy as np
import pytest

from conftest import SMALL, spin_until

pytestmark = pytest.mark.ros


def test_visit_map_after_every_sortie_and_diagnostics_from_every_node(ros_context, tmp_path):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid

    from field_world.ros_convert import visit_map_values
    from field_world.scenario import load_scenario
    from field_world.topics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC, VISIT_MAP_QOS, VISIT_MAP_TOPIC
    from test_ros_graph import destroy, make_graph

    ex, nodes = make_graph(ros_context, tmp_path, shards=2, budget=20)
    hive = nodes["hive"]
    maps, diags = [], {}
    watcher = rclpy.create_node("live_view", context=ros_context)
    watcher.create_subscription(OccupancyGrid, VISIT_MAP_TOPIC, maps.append, VISIT_MAP_QOS)
    watcher.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                lambda m: diags.update({s.hardware_id: s for s in m.status}), DIAGNOSTICS_QOS)
    ex.add_node(watcher)
    try:
        assert spin_until(ex, hive.finished.is_set, 90) and hive.exit_code == 0
        sorties = hive.engine.strategy.sortie_count
        assert spin_until(ex, lambda: len(maps) == sorties + 1 and len(diags) >= 4 and int({
            v.key: v.value for v in diags["swarm_sim_0"].values}["last_sortie"]) == sorties and {
            v.key: v.value for v in diags["hive_supervisor_node"].values}["state"] == "done", 10), (
            len(maps), {k: [(v.key, v.value) for v in d.values] for k, d in diags.items()})
        layout = load_scenario(SMALL).layout
        last = maps[-1]
        assert last.header.frame_id == "field" and last.info.resolution == pytest.approx(layout.cell_size * 0.3048)
        assert (last.info.width, last.info.height) == (layout.nx, layout.ny)
        np.testing.assert_array_equal(np.asarray(last.data, dtype=np.int8),
                                      visit_map_values(layout, hive.engine.strategy.recorded_visits))
        assert not np.any(np.asarray(maps[0].data)) and np.any(np.asarray(last.data) > 0)
        shard = diags["swarm_sim_0"]
        kv = {v.key: v.value for v in shard.values}
        assert int(kv["last_sortie"]) == sorties and int(kv["robots"]) == 150 and kv["rejected_messages"] == "0"
        h = {v.key: v.value for v in diags["hive_supervisor_node"].values}
        assert h["state"] == "done" and int(h["sortie"]) == sorties and h["missing_shards"] == ""
        assert set(diags) >= {"field_world_node", "swarm_sim_0", "swarm_sim_1", "hive_supervisor_node"}
    finally:
        ex.remove_node(watcher)
        watcher.destroy_node()
        destroy(ex, nodes)


def test_a_shard_publishes_subsampled_robot_positions_in_metres_during_a_sortie(ros_context, tmp_path):
    """A signed shard flies a signed broadcast: on /<shard>/poses at least the first and the last
    snapshot arrive (geometry_msgs/PoseArray, frame 'field'), each of the same poses_max robots
    (ids divisible by ceil(n / poses_max)); the last one is the sortie's end positions in metres,
    computed here independently by the micro model; the upload equals MicroModel.run_sortie's.
    A shard with poses_rate 0 has no such publisher."""
    import math

    import rclpy
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from geometry_msgs.msg import PoseArray
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile

    from bee_agent.broadcast import Broadcast
    from bee_agent.params import SortieParams
    from field_world.node import FieldWorldNode
    from field_world.ros_convert import sign_msg
    from field_world.scenario import load_scenario
    from field_world.signing import create_key_file
    from field_world.topics import BROADCAST_QOS, POSES_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from hive_supervisor.ros_convert import broadcast_to_msg
    from swarm_sim.micro import MicroModel
    from swarm_sim.node import SwarmSimNode

    key_file = str(tmp_path / "run.key")
    key = create_key_file(key_file)
    field = FieldWorldNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)])
    swarm = SwarmSimNode(context=ros_context, node_name="swarm_sim_lv", parameter_overrides=[
        Parameter("key_file", value=key_file), Parameter("poses_max", value=50), Parameter("wind_x", value=0.5),
        Parameter("wind_y", value=-1.0), Parameter("poses_rate", value=5.0)])
    quiet = SwarmSimNode(context=ros_context, node_name="swarm_sim_quiet", parameter_overrides=[
        Parameter("poses_rate", value=0.0), Parameter("experiment_id", value="not-this-one")])
    probe = rclpy.create_node("probe_lv", context=ros_context)
    poses, uploads = [], []
    reader = QoSProfile(depth=50, reliability=POSES_QOS.reliability, durability=POSES_QOS.durability)
    probe.create_subscription(PoseArray, "/swarm_sim_lv/poses", poses.append, reader)   # keeps every snapshot
    probe.create_subscription(VisitUpload, UPLOAD_TOPIC, uploads.append, UPLOAD_QOS)
    pub = probe.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    nodes = (field, swarm, quiet, probe)
    for n in nodes:
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: swarm.shard is not None and quiet.shard is not None, 20)
        assert spin_until(ex, lambda: probe.count_publishers("/swarm_sim_lv/poses") == 1, 5)
        assert probe.count_publishers("/swarm_sim_quiet/poses") == 0
        p = SortieParams(5.0, 3.0, [0.5] * 3, -10.0, 20.0, 2)
        b = Broadcast.from_params(p, experiment_id="lv", sortie_index=1, sortie_count=1, robot_count=300,
                                  shard_count=1, sortie_duration=5.0, time_step=0.05, k_fly=0.2, seed=4)
        pub.publish(sign_msg(broadcast_to_msg(b), key))
        assert spin_until(ex, lambda: len(uploads) >= 1 and len(poses) >= 2, 60), [(u.experiment_id, u.shard_index, u.sortie_index) for u in uploads]
        spin_until(ex, lambda: False, 0.5)
        layout = load_scenario(SMALL).layout
        model = MicroModel(layout, k_fly=0.2, sortie_duration=5.0, dt=0.05, wind=(0.5, -1.0))
        kw = dict(seed=4, sortie_index=1, run_index=0, shard_index=0, shard_count=1)
        assert len(uploads) == 1 and not quiet.flown
        np.testing.assert_array_equal(np.asarray(uploads[0].visits_per_cell), model.run_sortie(p, 300, **kw))
        end = model.simulate(p, 300, return_positions=True, **kw)
        stride = math.ceil(300 / 50)
        for msg in poses:
            assert msg.header.frame_id == "field" and len(msg.poses) == 50
            assert all(q.position.z == 0.0 and q.orientation.w == 1.0 for q in msg.poses)
        last = poses[-1]
        np.testing.assert_allclose([q.position.x for q in last.poses], end.x[::stride] * 0.3048, rtol=0, atol=1e-12)
        np.testing.assert_allclose([q.position.y for q in last.poses], end.y[::stride] * 0.3048, rtol=0, atol=1e-12)
        assert [q.position.x for q in poses[0].poses] != [q.position.x for q in last.poses]
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)
