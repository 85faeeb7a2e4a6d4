"""The ``pollinate`` subcommands layout, evaluate, compare and bench, through
``hive_supervisor.cli.main`` (the function behind ``.venv/bin/pollinate``); no ROS.

Each output is checked against a computation made here without the CLI: the paper's
field counts, the metrics recomputed by hand from the written visit maps, and the micro
runs re-flown with :class:`swarm_sim.micro.MicroModel` on the documented random streams.
optimize is covered in test_strategy.py.
"""

import json
import math
import os

import numpy as np
import pytest

from bee_agent.params import load_params_file
from field_world.scenario import load_scenario
from pollinate.cli import main
from swarm_sim.micro import MicroModel

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
SMALL_N = 300          # robots in the micro cases (the scenario's 1500 is not needed here)


def read_json(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def hand_metrics(visits, target):
    """f1, f2, f3 of eqs. (17)-(18) written out over the flower cells."""
    flowers = [i for i, t in enumerate(target) if t > 0]
    f1 = sum(min(visits[i] / target[i], 1.0) for i in flowers) / len(flowers)
    f2 = sum(1 for i in flowers if visits[i] >= target[i]) / len(flowers)
    f3 = -sum(abs(visits[i] - target[i]) for i in flowers)
    return f1, f2, f3


def test_layout_prints_and_writes_the_paper_counts(tmp_path, capsys):
    out = tmp_path / "layout.json"
    assert main(["layout", "--scenario", "uniform", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    grid = [line for line in text.splitlines() if len(line) == 35 and set(line) <= set("H12.")]
    assert len(grid) == 25                                     # 35 x 25 cells, north up
    assert sum(line.count("H") for line in grid) == 3
    assert sum(line.count("1") + line.count("2") for line in grid) == 500
    counts = read_json(out)["counts"]
    # 140 x 100 ft in 4 ft cells; 10 rows of 8 ft x 100 ft = 2 x 25 cells each
    assert (counts["nx"], counts["ny"], counts["M"], counts["M_F"], counts["M_H"]) == (35, 25, 875, 500, 3)
    assert counts["flower_cells_per_row"] == [50] * 10
    assert counts["flower_cells_per_cultivar"] == {"1": 250, "2": 250}


def test_evaluate_macro_json_matches_hand_metrics(tmp_path, uniform):
    out = tmp_path / "macro.json"
    assert main(["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--model", "macro",
                 "--json", str(out)]) == 0
    res = read_json(out)
    m = uniform.layout.num_cells
    assert len(res["visits"]) == m and len(res["per_sortie_visits"]) == 3
    assert all(len(v) == m for v in res["per_sortie_visits"])
    # cumulative accounting: the visits are the sum of the three sorties' new visits
    np.testing.assert_allclose(res["visits"], np.sum(res["per_sortie_visits"], axis=0), rtol=1e-12)
    target = uniform.layout.target_visits_per_cell.tolist()
    f1, f2, f3 = hand_metrics(res["visits"], target)
    assert res["f1"] == pytest.approx(f1, rel=1e-12)
    assert res["f2"] == pytest.approx(f2, rel=1e-12)
    assert res["f3"] == pytest.approx(f3, rel=1e-12)
    cult = uniform.layout.cultivar_of_cell
    for c in ("1", "2"):
        mean = np.mean([v for v, k in zip(res["visits"], cult) if k == int(c)])
        assert res["cultivar_mean_visits"][c] == pytest.approx(mean, rel=1e-12)
    # paper-eq17 counts earlier sorties again: sum of the cumulative maps after each sortie
    out17 = tmp_path / "eq17.json"
    assert main(["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--accounting", "paper-eq17",
                 "--json", str(out17)]) == 0
    s = np.asarray(res["per_sortie_visits"])
    v17 = s[0] * 3 + s[1] * 2 + s[2]
    assert read_json(out17)["f1"] == pytest.approx(hand_metrics(v17.tolist(), target)[0], rel=1e-12)


def test_evaluate_micro_json_is_the_mean_of_the_documented_runs(tmp_path, uniform):
    out, plot = tmp_path / "micro.json", tmp_path / "micro.png"
    argv = ["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--model", "micro", "--runs", "3",
            "--seed", "5", "--robots", str(SMALL_N), "--json", str(out), "--plot", str(plot)]
    assert main(argv) == 0
    res = read_json(out)
    # run r of sortie j flies the random stream (seed, j, r, shard 0)
    model = MicroModel.from_scenario(uniform)
    params = load_params_file(os.path.join(PARAMS_DIR, "paper-table-2.yaml"))
    per_run = np.array([[model.run_sortie(p, SMALL_N, seed=5, sortie_index=j, run_index=r)
                         for j, p in enumerate(params, start=1)] for r in range(3)])     # (runs, beta, M)
    np.testing.assert_array_equal(res["per_sortie_visits"], per_run.mean(axis=0))
    np.testing.assert_allclose(res["visits"], per_run.sum(axis=1).mean(axis=0), rtol=1e-12)
    target = uniform.layout.target_visits_per_cell.tolist()
    assert res["f1"] == pytest.approx(hand_metrics(res["visits"], target)[0], rel=1e-12)
    run_f1 = [hand_metrics(per_run[r].sum(axis=0).tolist(), target)[0] for r in range(3)]
    assert res["per_run"]["f1"]["mean"] == pytest.approx(np.mean(run_f1), rel=1e-12)
    assert res["per_run"]["f1"]["sd"] == pytest.approx(np.std(run_f1, ddof=1), rel=1e-9)
    assert (res["runs"], res["seed"], res["robots"]) == (3, 5, SMALL_N)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same command again gives the same numbers; another seed does not
    again = tmp_path / "again.json"
    assert main(argv[:-4] + ["--json", str(again)]) == 0
    assert read_json(again)["visits"] == res["visits"]
    other = tmp_path / "other.json"
    assert main([a if a != "5" else "6" for a in argv[:-4]] + ["--json", str(other)]) == 0
    assert read_json(other)["visits"] != res["visits"]


def test_evaluate_micro_wind_moves_visits_south(tmp_path):
    """--wind WX WY is felt by the micro robots: a southward wind lowers the mean y of visits."""
    def mean_row(path):
        v = np.asarray(read_json(path)["visits"]).reshape(25, 35)
        return (v.sum(axis=1) * np.arange(25)).sum() / v.sum()

    calm, windy = tmp_path / "calm.json", tmp_path / "windy.json"
    base = ["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--model", "micro", "--runs", "2",
            "--robots", str(SMALL_N)]
    assert main(base + ["--json", str(calm)]) == 0
    assert main(base + ["--wind", "0", "-2", "--json", str(windy)]) == 0
    assert read_json(windy)["wind"] == [0.0, -2.0]
    assert mean_row(windy) < mean_row(calm) - 2.0      # over 150 s the drift is up to 300 ft


def test_compare_rows_match_the_two_evaluations(tmp_path):
    cmp_json, plot = tmp_path / "cmp.json", tmp_path / "cmp.png"
    common = ["--scenario", "uniform", "--params", "paper-table-2", "--robots", str(SMALL_N)]
    assert main(["compare", *common, "--runs", "2", "--seed", "3", "--json", str(cmp_json), "--plot", str(plot)]) == 0
    mac, mic = tmp_path / "mac.json", tmp_path / "mic.json"
    assert main(["evaluate", *common, "--model", "macro", "--json", str(mac)]) == 0
    assert main(["evaluate", *common, "--model", "micro", "--runs", "2", "--seed", "3", "--json", str(mic)]) == 0
    rows = read_json(cmp_json)["rows"]
    a, b = read_json(mac), read_json(mic)
    flowers = load_scenario("uniform").layout.flower_mask
    assert [r["sortie"] for r in rows] == [1, 2, 3, "cumulative"]
    pairs = list(zip(a["per_sortie_visits"], b["per_sortie_visits"])) + [(a["visits"], b["visits"])]
    for r, (x, y) in zip(rows, pairs):
        x, y = np.asarray(x), np.asarray(y)
        assert r["macro_visits"] == pytest.approx(x.sum(), rel=1e-12)
        assert r["micro_visits"] == pytest.approx(y.sum(), rel=1e-12)
        assert r["l1_flower_cells"] == pytest.approx(np.abs(x - y)[flowers].sum(), rel=1e-12)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv,named", [
    (["evaluate", "--scenario", "uniform", "--params", "no-such-table"], "--params"),
    (["evaluate", "--scenario", "no-such-scenario", "--params", "paper-table-2"], "no-such-scenario"),
    (["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--model", "micro", "--runs", "0"], "--runs"),
    (["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--model", "micro", "--wind", "nan", "0"],
     "--wind[0]"),
    (["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--wind", "1", "inf"], "--wind[1]"),
    (["evaluate", "--scenario", "uniform", "--params", "paper-table-2", "--robots", "-5"], "robots"),
    (["evaluate", "--scenario", "nonuniform", "--params", "paper-table-2", "--model", "macro"], None),
    (["compare", "--scenario", "uniform", "--params", "paper-table-2", "--runs", "0"], "--runs"),
])
def test_bad_input_is_an_error_naming_the_option_and_writes_nothing(tmp_path, capsys, argv, named):
    out = tmp_path / "out.json"
    rc = main(argv + ["--json", str(out)])
    err = capsys.readouterr().err
    if named is None:       # a valid combination (Table II's shared k_hov on a per-row scenario)
        assert rc == 0 and out.exists()
        return
    assert rc == 2, err
    assert named in err and "Traceback" not in err
    assert not out.exists()


def test_bad_scenario_file_names_the_key(tmp_path, capsys, uniform):
    import yaml

    raw = json.loads(json.dumps(uniform.raw))
    raw["swarm"]["dt"] = float("nan")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert main(["evaluate", "--scenario", str(path), "--params", "paper-table-2"]) == 2
    assert "swarm.dt" in capsys.readouterr().err


def test_bench_rows_are_consistent_across_backends():
    """The micro benchmark on small N: one row per (backend, N), bit-identical visits
    across backends, and the derived columns computed from the measured ones."""
    from swarm_sim.bench_micro import format_table, growth_by_backend, run_benchmark

    rows = run_benchmark(sizes=(200, 400), repeats=1)
    backends = sorted({r["backend"] for r in rows})
    assert len(rows) == 2 * len(backends)
    by_n = {}
    for r in rows:
        assert r["robot_steps"] == r["n_robots"] * r["steps"] == r["n_robots"] * 3000
        assert r["robot_steps_per_s"] == pytest.approx(r["robot_steps"] / r["wall_s"])
        assert r["peak_mem_mb"] > 0
        by_n.setdefault(r["n_robots"], set()).add(r["total_visits"])
    assert all(len(v) == 1 for v in by_n.values())          # every backend flies the same robots
    assert all(math.isfinite(b) for b in growth_by_backend(rows).values())
    table = format_table(rows)
    assert "cost growth time ~ N^b" in table and "paper Table I" in table


def test_scale_bench_rows_measure_new_and_old_paths_on_the_same_work():
    """The --scale cases on small sizes: every batch row has the old padded path beside the new
    one and the batch equals the single calls bit for bit; the blocked micro sortie gives the
    same visits on every thread count; the planning rows compare the three planner settings."""
    from hive_supervisor.bench_macro import bench_batches, bench_planning, format_scale_tables
    from swarm_sim.bench_micro import bench_blocks, format_blocks_table

    batches = bench_batches(sizes=(1, 3), repeats=1, threads=2)
    assert [r["case"] for r in batches] == ["uniform: batch of 1, per set", "uniform: batch of 3, per set"]
    assert all(r["bit_identical"] and r["old_padded_ms"] > 0 and r["new_ms"] > 0 for r in batches)
    planning = bench_planning(sorties=2, budget=24, time_limit=0.5)
    assert [r["case"].split(", ")[-1] for r in planning] == [
        "today (default)", "reuse_library", "reuse_library + plan_time_limit=0.5"]
    assert all(0 <= r["f2"] <= 1 and r["evaluations"] > 0 for r in planning)
    assert "old pad16" in format_scale_tables(batches, [], planning)
    blocks = bench_blocks(n_robots=3000, steps=20, blocks=3, threads=2)
    assert blocks[-1]["same_as_1_thread"] is True and len(blocks) == 3
    assert "blocks=3, 2 threads" in format_blocks_table(blocks)
