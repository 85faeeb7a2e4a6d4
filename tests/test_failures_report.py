"""``pollinate failures-report`` (issue 12) with tiny settings, its numbers checked against a
computation outside the CLI: the macro and micro models called directly on a scenario built
here, and the engine's closed loop (with and without the failure estimate) run here."""
import json
import math

import numpy as np
import pytest

from bee_agent.params import load_params_file
from field_world.scenario import load_scenario, scenario_from_mapping
from pollinate.cli import main

ROBOTS, RUNS, BUDGET, SEED = 60, 2, 4, 3


def built_here(condition):
    """Table IV's scenario (wind) under ``condition``, written out independently of the CLI."""
    raw = load_scenario("wind").raw
    raw = json.loads(json.dumps(raw))
    raw["swarm"]["robots"] = ROBOTS
    if condition in ("failures", "both"):
        raw["swarm"]["failure_rate"] = 1 / 600
    if condition in ("battery", "both"):
        raw["swarm"]["battery"] = {"capacity": {"mean": 120, "sd": 30, "min": 30},
                                   "drain": {"flying": 1.0, "hovering": 0.5}, "return_speed": 5, "margin": 5}
    raw["objective"]["sorties"] = 1
    raw["objective"]["strategy"] = "closed"
    return scenario_from_mapping(raw)


def test_failures_report_numbers(tmp_path, capsys):
    from importlib import resources

    from hive_supervisor.macro import MacroModel
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process
    from swarm_sim.micro import MicroModel

    out = tmp_path / "report.json"
    argv = ["failures-report", "--cases", "IV", "--conditions", "failures,both", "--runs", str(RUNS), "--budget",
            str(BUDGET), "--robots", str(ROBOTS), "--sorties", "1", "--seed", str(SEED), "--scheme", "paper", "--plan-scheme", "paper", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "| IV | lambda = 1/600 s |" in text and "load average" in text
    res = json.loads(out.read_text())
    assert [r["condition"] for r in res["rows"]] == ["failures", "both"]
    plan = load_params_file(str(resources.files("hive_supervisor") / "data" / "params" / "paper-table-4.yaml"))
    for row in res["rows"]:
        sc = built_here(row["condition"])
        plan_q = [p.for_rows(sc.layout.num_rows) for p in plan]
        sw = sc.swarm
        macro = MacroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, scheme="paper",
                           drift=tuple(sc.wind), failure_rate=sw.failure_rate, battery=sw.battery)
        mac = sum(macro.simulate(p, ROBOTS).visits for p in plan_q)
        micro = MicroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, wind=sc.wind,
                           failure_rate=sw.failure_rate, battery=sw.battery)
        runs = np.array([sum(micro.simulate(p, ROBOTS, seed=SEED, sortie_index=j, run_index=r).visits
                             for j, p in enumerate(plan_q, start=1)) for r in range(RUNS)])
        mic = runs.mean(axis=0)
        fl = sc.layout.row_of_cell > 0
        l1 = np.abs(mac - mic)[fl].sum() / mic[fl].sum()
        assert row["agreement"]["l1"] == pytest.approx(l1, rel=1e-9)
        assert row["agreement"]["micro_total"] == pytest.approx(mic[fl].sum(), rel=1e-12)
        for key, estimate in (("closed_known", False), ("closed_estimated", True)):
            st = build_strategy(sc, strategy="closed", budget=BUDGET, seed=SEED, estimate_failures=estimate)
            rec = run_closed_loop_in_process(sc, st, seed=SEED)
            assert row[key]["f1"] == pytest.approx(rec["final_metrics"]["f1"], rel=1e-12)
            assert row[key]["f2"] == pytest.approx(rec["final_metrics"]["f2"], rel=1e-12)
            flown = sum(r.robots_flown for r in st.records)
            back = sum(r.robots_returned for r in st.records)
            assert (row[key]["flown"], row[key]["returned"]) == (flown, back) and flown == ROBOTS
            if estimate and sw.battery is None:
                # the closed form of the binomial MLE, computed here
                assert row[key]["lambda_hat"] == pytest.approx(-math.log(back / flown) / sw.sortie_duration, rel=1e-12)
            elif estimate:
                assert row[key]["lambda_hat"] > 0


@pytest.mark.parametrize("argv,option", [
    (["--runs", "0"], "--runs"), (["--budget", "0"], "--budget"), (["--cases", "V"], "--cases"),
    (["--conditions", "rain"], "--conditions"), (["--robots", "0"], "--robots"), (["--sorties", "0"], "--sorties"),
])
def test_failures_report_bad_options(argv, option, capsys):
    assert main(["failures-report", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0]
