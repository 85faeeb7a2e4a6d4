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
