"""Failures and batteries over DDS (issue 12): the three nodes in one executor (as
tests/test_ros_graph.py) run a small closed loop whose robots fail (and come home on low
energy) with the hive estimating the failure rate from the robots that come back, and give
exactly the in-process engine's answer: parameters, uploads, returns and estimates."""

import numpy as np
import pytest
import yaml

from conftest import SMALL, spin_until
from test_ros_graph import BUDGET, SEED, destroy, make_graph

pytestmark = pytest.mark.ros


def failing_scenario_file(tmp_path):
    raw = yaml.safe_load(open(SMALL))
    raw["name"] = "ros_small_failures"
    raw["swarm"]["failure_rate"] = 0.02
    raw["swarm"]["battery"] = {"capacity": {"mean": 15, "sd": 3, "min": 5},
                               "drain": {"flying": 1.0, "hovering": 0.5}, "return_speed": 5, "margin": 2}
    raw["objective"]["estimate_failures"] = True
    path = tmp_path / "ros_small_failures.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


@pytest.mark.system
def test_closed_loop_with_failures_over_dds_equals_in_process(ros_context, tmp_path):
    from field_world.scenario import load_scenario
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process

    path = failing_scenario_file(tmp_path)
    ex, nodes = make_graph(ros_context, tmp_path, shards=2, scenario=path)
    hive = nodes["hive"]
    try:
        assert spin_until(ex, hive.finished.is_set, 120), "the hive did not finish"
        assert hive.exit_code == 0, hive.engine.message
        node_records = hive.engine.strategy.records
        hive_result = hive.result
        assert hive.engine.rejections == []
        assert hive.engine.strategy.failure_estimator is not None
    finally:
        destroy(ex, nodes)

    scenario = load_scenario(path)
    strategy = build_strategy(scenario, strategy="closed", budget=BUDGET, seed=SEED)   # estimate from the scenario key
    assert strategy.failure_estimator is not None
    res = run_closed_loop_in_process(scenario, strategy, seed=SEED, shard_count=2)
    assert len(strategy.records) == len(node_records) == 2
    for a, b in zip(strategy.records, node_records):
        assert a.params == b.params
        np.testing.assert_array_equal(a.uploaded_visits, b.uploaded_visits)
        assert (a.robots_flown, a.robots_returned) == (b.robots_flown, b.robots_returned)
        assert a.extra["failure_estimate"] == b.extra["failure_estimate"]
    assert 0 < node_records[0].robots_returned < node_records[0].robots_flown == 300
    est2 = node_records[1].extra["failure_estimate"]
    assert est2["rule"] == "mle" and est2["rate"] > 0 and est2["planned_with"] == est2["rate"]
    np.testing.assert_array_equal(res["uploads"], hive_result["uploads"])
    assert res["final_metrics"] == hive_result["final_metrics"]
    assert res["final_failure_estimate"] == hive_result["final_failure_estimate"]
