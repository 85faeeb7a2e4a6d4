"""Batched uploads over DDS (issue 12 item 4): field_world, two shards and the hive in one
process (own Context and domain id) fly the small battery scenario with ``upload_period`` > 0 and
``plan_at_landed_fraction`` < 1; the hive plans sortie 2 from the batches up to the landed cut,
records the late ones, and the whole run equals the in-process run bit for bit."""

import json
import os
import time

import numpy as np
import pytest

from conftest import spin_until
from test_ros_graph import BUDGET, SEED, destroy, make_graph

pytestmark = pytest.mark.ros

BATTERY = os.path.join(os.path.dirname(__file__), "data", "ros_small_battery.yaml")
PERIOD = 2.0
FRACTION = 0.5


@pytest.mark.system
def test_batched_closed_loop_over_dds_equals_in_process(ros_context, tmp_path):
    from field_world.scenario import load_scenario
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process

    ex, nodes = make_graph(ros_context, tmp_path, shards=2, scenario=BATTERY, upload_period=PERIOD,
                           plan_at_landed_fraction=FRACTION)
    hive = nodes["hive"]
    try:
        t0 = time.monotonic()
        assert spin_until(ex, hive.finished.is_set, 120), "the hive did not finish"
        wall_dds = time.monotonic() - t0
        assert hive.exit_code == 0, hive.engine.message
        assert hive.engine.rejections == []
        node_result = hive.result
        records = hive.engine.strategy.records
        run_log = json.loads((tmp_path / "out" / "ros_run.json").read_text())
    finally:
        destroy(ex, nodes)

    scenario = load_scenario(BATTERY)
    strategy = build_strategy(scenario, strategy="closed", budget=BUDGET, seed=SEED)
    t0 = time.monotonic()
    res = run_closed_loop_in_process(scenario, strategy, seed=SEED, shard_count=2, upload_period=PERIOD,
                                     plan_at_landed_fraction=FRACTION)
    print(f"batched closed loop: over DDS {wall_dds:.2f} s, in process {time.monotonic() - t0:.2f} s")
    for a, b in zip(strategy.records, records):
        assert a.params == b.params
        np.testing.assert_array_equal(a.uploaded_visits, b.uploaded_visits)
    np.testing.assert_array_equal(res["uploads"], node_result["uploads"])
    assert res["final_metrics"] == node_result["final_metrics"]
    s_dds, s_in = node_result["sorties"][0], res["sorties"][0]
    assert s_dds["cut"] == s_in["cut"] and s_dds["late"] == s_in["late"]     # planned from the same batches
    assert s_in["late"]["batches"], "nothing arrived late: the test would not test the cut"
    assert s_in["cut"]["visits"] < float(res["uploads"][0].sum())
    assert run_log["sorties"][0]["late_batches"] == len(s_in["late"]["batches"])
