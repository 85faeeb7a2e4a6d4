"""ROS 2 graph tests in one process: the three nodes in one executor (own Context and
domain id each) run a small closed-loop experiment to completion, and give exactly the
answer of the in-process closed loop (pollinate.inprocess)."""

import json
import os
import time

import numpy as np
import pytest

from conftest import SMALL, spin_until

pytestmark = pytest.mark.ros

SEED = 11
BUDGET = 60


def make_graph(ctx, tmp_path, *, shards=2, hive=True, swarm_backend="auto", signed=True, scenario=SMALL,
               **hive_params):
    """field_world, ``shards`` shards and (``hive``) the hive in one executor; with ``signed``
    (the default, as the launcher runs them) every node gets the same new key file."""
    import rclpy.executors
    from rclpy.parameter import Parameter

    from field_world.signing import create_key_file

    key_file = ""
    if signed:
        key_file = str(tmp_path / "run.key")
        if not os.path.exists(key_file):
            create_key_file(key_file)

    from field_world.node import FieldWorldNode
    from hive_supervisor.node import HiveSupervisorNode
    from swarm_sim.node import SwarmSimNode

    nodes = {"field": FieldWorldNode(context=ctx, parameter_overrides=[Parameter("scenario", value=scenario)])}
    for k in range(shards):
        nodes[f"swarm_{k}"] = SwarmSimNode(context=ctx, node_name=f"swarm_sim_{k}", parameter_overrides=[
            Parameter("shard_index", value=k), Parameter("shard_count", value=shards),
            Parameter("wind_x", value=1.0), Parameter("wind_y", value=-2.0),
            Parameter("backend", value=swarm_backend), Parameter("key_file", value=key_file)])
    if hive:
        params = dict(scenario=scenario, shard_count=shards, budget=BUDGET, seed=SEED, out_dir=str(tmp_path / "out"),
                      sortie_timeout=30.0, key_file=key_file)
        params.update(hive_params)
        nodes["hive"] = HiveSupervisorNode(context=ctx, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    for n in nodes.values():
        ex.add_node(n)
    return ex, nodes


def destroy(ex, nodes):
    for n in nodes.values():
        if hasattr(n, "stop"):
            n.stop()
        ex.remove_node(n)
        n.destroy_node()
    ex.shutdown(timeout_sec=1.0)


@pytest.mark.system
def test_closed_loop_over_dds_equals_in_process(ros_context, tmp_path):
    from field_world.scenario import load_scenario
    from pollinate.inprocess import run_closed_loop_in_process
    from hive_supervisor.planning import build_strategy
    from swarm_sim.micro import MicroModel

    ex, nodes = make_graph(ros_context, tmp_path, shards=2)
    hive = nodes["hive"]
    status = []
    from bee_interfaces.msg import HiveStatus
    from field_world.topics import STATUS_QOS, STATUS_TOPIC
    watcher = __import__("rclpy").create_node("status_watcher", context=ros_context)
    watcher.create_subscription(HiveStatus, STATUS_TOPIC, status.append, STATUS_QOS)
    ex.add_node(watcher)
    try:
        t0 = time.monotonic()
        assert spin_until(ex, hive.finished.is_set, 90), "the hive did not finish"
        wall_dds = time.monotonic() - t0
        assert hive.exit_code == 0
        spin_until(ex, lambda: status and status[-1].state == "done", 5)
        assert status[-1].state == "done" and status[-1].sortie_index == 2 and status[-1].sortie_count == 2
        node_records = hive.engine.strategy.records
        node_metrics = hive.engine.strategy.metrics_so_far()
        hive_result = hive.result
        assert status[-1].f1 == pytest.approx(node_metrics["f1"])
        shard_uploads = {k: list(nodes[f"swarm_{k}"].flown) for k in range(2)}
        assert hive.engine.rejections == []
    finally:
        ex.remove_node(watcher)
        watcher.destroy_node()
        destroy(ex, nodes)

    # the same closed loop without ROS
    scenario = load_scenario(SMALL)
    t0 = time.monotonic()
    strategy = build_strategy(scenario, strategy="closed", budget=BUDGET, seed=SEED)
    res = run_closed_loop_in_process(scenario, strategy, seed=SEED, shard_count=2)
    wall_inproc = time.monotonic() - t0
    print(f"closed loop: over DDS {wall_dds:.2f} s, in process {wall_inproc:.2f} s")
    assert len(strategy.records) == len(node_records) == 2
    for a, b in zip(strategy.records, node_records):
        assert a.params == b.params
        np.testing.assert_array_equal(a.uploaded_visits, b.uploaded_visits)
    assert strategy.metrics_so_far() == node_metrics
    np.testing.assert_array_equal(res["uploads"], hive_result["uploads"])
    assert res["final_metrics"] == hive_result["final_metrics"]
    assert [e["params"] for e in res["sorties"]] == [e["params"] for e in hive_result["sorties"]]

    # each shard's upload is the micro model's run for that shard's stream, on the field and
    # with the parameters as they cross the wire (SI, back to ft: field_world.units)
    from field_world.units import roundtrip_layout
    sw = scenario.swarm
    model = MicroModel(roundtrip_layout(scenario.layout), k_fly=sw.k_fly, sortie_duration=sw.sortie_duration,
                       dt=sw.dt, wind=scenario.wind)
    for k in range(2):
        assert [j for j, _ in shard_uploads[k]] == [1, 2]
        for (j, visits), rec in zip(shard_uploads[k], node_records):
            from bee_agent.broadcast import Broadcast
            from bee_agent.wire import roundtrip_broadcast
            b = roundtrip_broadcast(Broadcast.from_params(rec.params, experiment_id="x", sortie_index=j, sortie_count=2,
                                                          robot_count=sw.robots, shard_count=2,
                                                          sortie_duration=sw.sortie_duration, time_step=sw.dt,
                                                          k_fly=sw.k_fly, seed=SEED))
            expect = model.run_sortie(b.params(), scenario.swarm.robots, seed=SEED, sortie_index=j,
                                      shard_index=k, shard_count=2)
            np.testing.assert_array_equal(visits, expect)
    np.testing.assert_array_equal(shard_uploads[0][0][1] + shard_uploads[1][0][1], node_records[0].uploaded_visits)

    # result files
    out = tmp_path / "out"
    for name in ("result.json", "params.yaml", "ros_run.json", "sorties.tsv"):
        assert (out / name).is_file(), name
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "done" and len(run["sorties"]) == 2
    json.loads((out / "result.json").read_text())


def test_field_world_serves_layout_and_latched_topics(ros_context, tmp_path):
    import rclpy
    from bee_interfaces.msg import FieldLayout
    from bee_interfaces.srv import GetFieldLayout
    from nav_msgs.msg import OccupancyGrid

    from field_world.topics import LATCHED_QOS, LAYOUT_SERVICE, LAYOUT_TOPIC, OCCUPANCY_TOPIC
    from field_world.ros_convert import layout_from_msg, occupancy_values
    from field_world.scenario import load_scenario

    ex, nodes = make_graph(ros_context, tmp_path, shards=0, hive=False)
    late = rclpy.create_node("late_subscriber", context=ros_context)
    try:
        spin_until(ex, lambda: False, 0.3)        # the layout was published before anyone listened
        got = {}
        late.create_subscription(FieldLayout, LAYOUT_TOPIC, lambda m: got.setdefault("layout", m), LATCHED_QOS)
        late.create_subscription(OccupancyGrid, OCCUPANCY_TOPIC, lambda m: got.setdefault("occ", m), LATCHED_QOS)
        client = late.create_client(GetFieldLayout, LAYOUT_SERVICE)
        ex.add_node(late)
        assert spin_until(ex, client.service_is_ready, 10)
        fut = client.call_async(GetFieldLayout.Request())
        assert spin_until(ex, lambda: fut.done() and "layout" in got and "occ" in got, 10)
        from field_world.units import roundtrip_layout
        expected = load_scenario(SMALL).layout
        assert layout_from_msg(fut.result().layout).same_as(roundtrip_layout(expected))   # m on the wire, ft again
        assert layout_from_msg(got["layout"]).same_as(roundtrip_layout(expected))
        assert fut.result().layout.cell_size == expected.cell_size * 0.3048
        occ = got["occ"]
        assert (occ.info.width, occ.info.height) == (expected.nx, expected.ny)
        assert occ.info.resolution == pytest.approx(expected.cell_size * 0.3048)     # metres (REP 103)
        assert occ.header.frame_id == "field"
        np.testing.assert_array_equal(np.asarray(occ.data, dtype=np.int8), occupancy_values(expected))
    finally:
        ex.remove_node(late)
        late.destroy_node()
        destroy(ex, nodes)


def test_swarm_keeps_answering_during_a_sortie(ros_context, tmp_path):
    """A sortie runs in the shard's worker thread: while it is in flight (held there by an
    event, so its length does not matter) the executor still serves callbacks: a timer
    and a parameter service call."""
    import threading

    import rclpy
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from rcl_interfaces.srv import GetParameters

    from bee_agent.params import SortieParams
    from bee_agent.broadcast import Broadcast
    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from hive_supervisor.ros_convert import broadcast_to_msg

    ex, nodes = make_graph(ros_context, tmp_path, shards=1, hive=False)
    swarm = nodes["swarm_0"]
    probe = rclpy.create_node("probe", context=ros_context)
    ticks, uploads = [], []
    probe.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    pub = probe.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    probe.create_subscription(VisitUpload, UPLOAD_TOPIC, uploads.append, UPLOAD_QOS)
    params_client = probe.create_client(GetParameters, f"/{swarm.get_name()}/get_parameters")
    ex.add_node(probe)
    in_flight, release = threading.Event(), threading.Event()
    try:
        assert spin_until(ex, lambda: swarm.shard is not None, 10)
        fly = swarm.shard.fly_batches

        def held_fly(b, p, **kw):              # the real flight, held in the worker until released
            in_flight.set()
            assert release.wait(30), "never released"
            return fly(b, p, **kw)

        swarm.shard.fly_batches = held_fly
        p = SortieParams(5.0, 3.0, [0.5] * 3, -10.0, 20.0, 2)
        b = Broadcast.from_params(p, experiment_id="busy", sortie_index=1, sortie_count=1, robot_count=300,
                                  shard_count=1, sortie_duration=10.0, time_step=0.05, k_fly=0.2, seed=1)
        from field_world.ros_convert import sign_msg
        from field_world.signing import load_key_file

        pub.publish(sign_msg(broadcast_to_msg(b), load_key_file(str(tmp_path / "run.key"))))   # the run's key
        assert spin_until(ex, in_flight.is_set, 10), "the sortie did not start"
        n0 = len(ticks)
        assert spin_until(ex, params_client.service_is_ready, 10)
        fut = params_client.call_async(GetParameters.Request(names=["wind_x"]))
        assert spin_until(ex, fut.done, 10), "no parameter answer while the sortie is in flight"
        assert fut.result().values[0].double_value == 1.0
        assert spin_until(ex, lambda: len(ticks) - n0 >= 5, 10), "the timer stalled during the sortie"
        assert swarm.busy and not uploads
        release.set()
        assert spin_until(ex, lambda: uploads and not swarm.busy, 30)
    finally:
        release.set()
        ex.remove_node(probe)
        probe.destroy_node()
        destroy(ex, nodes)


def test_hive_refuses_a_layout_that_is_not_its_scenario(ros_context, tmp_path):
    """field_world serves the wind field, the hive is configured with the small scenario: exit 2."""
    import rclpy.executors
    from rclpy.parameter import Parameter

    from field_world.node import FieldWorldNode
    from hive_supervisor.node import EXIT_CONFIG, HiveSupervisorNode

    field = FieldWorldNode(context=ros_context, parameter_overrides=[Parameter("scenario", value="wind")])
    hive = HiveSupervisorNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)])
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    nodes = {"field": field, "hive": hive}
    for n in nodes.values():
        ex.add_node(n)
    try:
        assert spin_until(ex, hive.finished.is_set, 30)
        assert hive.exit_code == EXIT_CONFIG
    finally:
        destroy(ex, nodes)


def test_hive_gives_up_without_field_world(ros_context, tmp_path):
    import rclpy.executors
    from rclpy.parameter import Parameter

    from hive_supervisor.node import EXIT_FAILED, HiveSupervisorNode

    hive = HiveSupervisorNode(context=ros_context, parameter_overrides=[
        Parameter("scenario", value=SMALL), Parameter("layout_timeout", value=1.0)])
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    ex.add_node(hive)
    try:
        t0 = time.monotonic()
        assert spin_until(ex, hive.finished.is_set, 15)
        assert hive.exit_code == EXIT_FAILED and time.monotonic() - t0 < 10
    finally:
        destroy(ex, {"hive": hive})
