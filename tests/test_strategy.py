"""Tests of the strategies (hive_supervisor.strategy), the factory (planning) and the
in-process sortie loop (offline), on a small field with short sorties."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import small_scenario

from pollinate.inprocess import run_closed_loop_in_process
from hive_supervisor.planning import build_strategy
from hive_supervisor.strategy import SortieStrategy, UploadError


def closed_scenario(**kw):
    """The small field as a closed loop under a wind (the defaults of these tests)."""
    settings = dict(name="small-wind", strategy="closed", sorties=3, wind=(0.8, -1.2), robots=200, metric="f1",
                    targets={"uniform": 15}, t_s=25.0)
    settings.update(kw)
    return small_scenario(**settings)


@pytest.fixture(scope="module")
def closed_small():
    return closed_scenario()


def test_build_strategy_defaults_and_validation(closed_small):
    s = build_strategy(closed_small, budget=20)
    assert isinstance(s, SortieStrategy)
    assert s.mode == "closed" and s.drift_estimator is None and s.predictor is not None
    s = build_strategy(closed_small, strategy="open", optimizer="metropolis", budget=20)
    assert s.mode == "open"
    with pytest.raises(ValueError, match="optimizer"):
        build_strategy(closed_small, optimizer="nope")
    with pytest.raises(ValueError, match="wind_estimation"):
        build_strategy(closed_small, strategy="open", wind_estimation=True)
    with pytest.raises(ValueError, match="horizon"):
        build_strategy(closed_small, horizon="forever")
    with pytest.raises(ValueError, match="strategy"):
        build_strategy(closed_small, strategy="sideways")


@pytest.mark.parametrize("optimizer,wind_estimation,horizon", [("adjoint", True, "single"),
                                                                ("metropolis", False, "remaining")])
def test_closed_loop_in_process_is_reproducible(closed_small, optimizer, wind_estimation, horizon):
    def once():
        st = build_strategy(closed_small, optimizer=optimizer, budget=40, seed=3, wind_estimation=wind_estimation,
                            horizon=horizon)
        return run_closed_loop_in_process(closed_small, st, seed=11, shard_count=2)

    a, b = once(), once()
    assert len(a["params"]) == 3
    assert [p.to_vector().tolist() for p in a["params"]] == [p.to_vector().tolist() for p in b["params"]]
    np.testing.assert_array_equal(a["uploads"], b["uploads"])
    assert a["final_metrics"] == b["final_metrics"]
    assert a["true_wind"] == [0.8, -1.2]
    # the uploads are what two swarm shards would send (run_sortie per shard, summed)
    from swarm_sim.micro import MicroModel

    sw = closed_small.swarm
    micro = MicroModel(closed_small.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       wind=closed_small.wind)
    j = 2
    # (n_robots is the whole swarm's N; each shard flies its share of it)
    shards = sum(micro.run_sortie(a["params"][j - 1], 200, seed=11, sortie_index=j, shard_index=k, shard_count=2)
                 for k in range(2))
    np.testing.assert_array_equal(shards, a["uploads"][j - 1])
    # recorded metrics grow with the sorties
    f1 = [s["metrics_after"]["f1"] for s in a["sorties"]]
    assert all(y >= x for x, y in zip(f1, f1[1:]))
    if wind_estimation:
        assert a["sorties"][0]["drift_estimate"] is None
        assert all(s["drift_estimate"] is not None for s in a["sorties"][1:])
        assert a["final_drift_estimate"] is not None


def test_closed_loop_plans_from_the_uploads(closed_small):
    """Sortie 2's plan depends on what sortie 1 actually recorded."""
    st1 = build_strategy(closed_small, optimizer="metropolis", budget=20, seed=0)
    st2 = build_strategy(closed_small, optimizer="metropolis", budget=20, seed=0)
    p1 = st1.next_sortie()
    assert st2.next_sortie() == p1
    m = closed_small.layout.num_cells
    st1.record_upload(1, np.zeros(m))
    st2.record_upload(1, closed_small.layout.target_visits_per_cell * 0.95)
    assert st1.next_sortie() != st2.next_sortie()
    assert st1.records[1].extra["sortie_index"] == 2


def test_open_loop_plans_once_and_ignores_uploads():
    sc = closed_scenario(strategy="open", wind=None)
    st = build_strategy(sc, optimizer="metropolis", budget=30, seed=1)
    res = run_closed_loop_in_process(sc, st, seed=0)
    st2 = build_strategy(sc, optimizer="metropolis", budget=30, seed=1)
    plan = st2.planner.plan(np.zeros(sc.layout.num_cells), 3, sortie_index=1)
    assert [p.to_vector().tolist() for p in res["params"]] == [p.to_vector().tolist() for p in plan]
    assert res["sorties"][0]["plan"]["evaluations"] > 0
    assert res["sorties"][1]["plan"] == {}


def test_strategy_rejects_bad_uploads(closed_small):
    st = build_strategy(closed_small, optimizer="metropolis", budget=10, seed=0)
    m = closed_small.layout.num_cells
    with pytest.raises(UploadError, match="not broadcast"):
        st.record_upload(1, np.zeros(m))            # nothing broadcast yet
    st.next_sortie()
    before = st.recorded_visits.copy()
    with pytest.raises(UploadError, match="expected"):
        st.record_upload(1, np.zeros(m - 1))
    with pytest.raises(UploadError, match="negative"):
        st.record_upload(1, -np.ones(m))
    with pytest.raises(UploadError, match="NaN"):
        st.record_upload(1, np.full(m, np.nan))
    with pytest.raises(UploadError, match="not broadcast"):
        st.record_upload(2, np.zeros(m))
    np.testing.assert_array_equal(st.recorded_visits, before)  # nothing changed
    assert st.sortie_index == 1
    up = np.arange(m, dtype=float)
    assert st.record_upload(1, up) is True
    assert st.record_upload(1, up) is False           # duplicate: idempotent
    with pytest.raises(UploadError, match="stale"):
        st.record_upload(1, up + 1)
    assert st.sortie_index == 2
    np.testing.assert_array_equal(st.recorded_visits, up)


def _write_scenario(tmp_path, **kw):
    import yaml

    sc = closed_scenario(**kw)
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(sc.raw))
    return str(path)


def test_cli_optimize_closed_loop_writes_loadable_outputs(tmp_path):
    import json

    from bee_agent.params import load_params_file
    from pollinate.cli import main

    scen = _write_scenario(tmp_path)
    out = tmp_path / "out"
    rc = main(["optimize", "--scenario", scen, "--strategy", "closed", "--optimizer", "adjoint", "--budget", "30",
               "--seed", "2", "--wind-estimation", "--shards", "2", "--validation-runs", "2", "--out", str(out)])
    assert rc == 0
    params = load_params_file(str(out / "params.yaml"))
    assert len(params) == 3
    res = json.loads((out / "result.json").read_text())
    assert res["settings"]["strategy"] == "closed" and res["settings"]["wind_estimation"] is True
    assert {"f1", "f2", "f3"} <= set(res["macro"]) and res["micro_validation"]["runs"] == 2
    assert len(res["closed_loop"]["sorties"]) == 3 and res["closed_loop"]["true_wind"] == [0.8, -1.2]
    assert res["closed_loop"]["sorties"][1]["drift_estimate"] is not None
    assert len(res["trace"]) == 3 and res["evaluations"] > 0
    assert [p.to_mapping() for p in params] == res["params"]
    assert (out / "trace.png").stat().st_size > 0 and (out / "visits.png").stat().st_size > 0
    # bad options are errors (exit status 2), not tracebacks
    assert main(["optimize", "--scenario", scen, "--strategy", "open", "--wind-estimation", "--out", str(out)]) == 2


def test_cli_optimize_open_loop_and_target_margin(tmp_path):
    import json

    from pollinate.cli import main

    scen = _write_scenario(tmp_path, strategy="open", wind=None)
    out = tmp_path / "open"
    rc = main(["optimize", "--scenario", scen, "--optimizer", "metropolis", "--budget", "30", "--validation-runs",
               "0", "--target-margin", "0.1", "--accounting", "paper-eq17", "--no-plots", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "result.json").read_text())
    assert res["settings"]["accounting"] == "paper-eq17" and res["settings"]["target_margin"] == 0.1
    assert "micro_validation" not in res and "closed_loop" not in res
    info = res["optimizer_info"]
    # best_f is scored against the scenario's own targets, planned_f against the raised ones
    assert info["best_f"] == res["macro"][info["metric"]] or abs(info["best_f"] - res["macro"][info["metric"]]) < 1e-9
    assert info["planned_f"] <= info["best_f"] + 1e-12
    assert len(res["trace"]) > 1 and not (out / "trace.png").exists()
