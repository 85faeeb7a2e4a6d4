"""Incremental closed-loop planning (Planner(incremental=True), --incremental) and the bounded
caches of visit maps (issue 13 items 3 and 4). Small field (tests/conftest.py), seconds."""

from __future__ import annotations

import time

import numpy as np
import pytest

from conftest import small_scenario

from hive_supervisor.optimize import (AdjointSearch, Evaluator, LibraryCache, Objective, ParamSpace, Planner,
                                      SortieLibrary, quantise_drift, scenario_fingerprint)
from hive_supervisor.optimize.incremental import entry_bytes
from hive_supervisor.planning import build_strategy

@pytest.fixture(scope="module")
def small():
    return small_scenario(sorties=4, strategy="closed")


def vec(plist):
    return [p.to_vector().tolist() for p in plist]


def incremental(small, **kw):
    kw.setdefault("library_size", 48)
    kw.setdefault("refine_budget", 24)
    return Planner(small, optimizer="adjoint", seed=3, robots=300, incremental=True, **kw)


def closed_loop(pl, small, drifts):
    """Plans one sortie after the other, the macro model of the plan standing in for the upload."""
    visits = np.zeros(small.layout.num_cells)
    out, infos = [], []
    for j, d in enumerate(drifts, start=1):
        p = pl.plan(visits, 1, sortie_index=j, drift=d)
        out.append(p[0])
        infos.append(dict(pl.last_info))
        visits = visits + pl.last_maps[0] * 0.9          # a swarm that visits a little less than predicted
    return out, infos


# ------------------------------------------------------------------------------ keys
def test_drift_key_and_scenario_fingerprint(small):
    assert quantise_drift(None) == (0.0, 0.0)
    assert quantise_drift((0.93, -1.86)) == (0.9, -1.9)
    assert quantise_drift((-0.04, 0.049)) == (0.0, 0.0) and str(quantise_drift((-0.04, 0.0))[0]) == "0.0"
    assert quantise_drift((0.93, -1.86), 0.5) == (1.0, -2.0)
    with pytest.raises(ValueError, match="drift_step"):
        quantise_drift((0, 0), 0.0)
    # the fingerprint ignores what the maps do not depend on (targets, wind, sorties), not the field
    f = scenario_fingerprint(small)
    assert f == scenario_fingerprint(small_scenario(sorties=7, strategy="closed", wind=(1, -2), metric="f1",
                                                    targets={"uniform": 50}))
    assert f != scenario_fingerprint(small_scenario(sorties=4, strategy="closed", robots=301))
    assert f != scenario_fingerprint(small_scenario(sorties=4, strategy="closed", t_s=31.0))


# ------------------------------------------------------------------------------ incremental planning
def test_incremental_planning_is_deterministic_for_a_seed(small):
    drifts = [None, (0.51, -0.48), (0.55, -0.5), (0.52, -0.46)]
    a, ia = closed_loop(incremental(small), small, drifts)
    b, ib = closed_loop(incremental(small), small, drifts)
    assert vec(a) == vec(b)
    assert [i["evaluations"] for i in ia] == [i["evaluations"] for i in ib]
    c, _ = closed_loop(Planner(small, optimizer="adjoint", seed=4, robots=300, incremental=True, library_size=48,
                               refine_budget=24), small, drifts)
    assert vec(c) != vec(a)                                   # another seed, another plan


def test_library_reused_while_the_key_holds_and_rebuilt_when_the_drift_changes(small):
    pl = incremental(small)
    M = small.layout.num_cells
    _, infos = closed_loop(pl, small, [None, None, None])
    assert [i["library_reused"] for i in infos] == [False, True, True]
    assert [i["library_built"] for i in infos] == [48, 0, 0]
    assert pl.library_builds == 1 and len(pl._libraries) == 1
    # the first plan paid the library and the refinement, later ones the refinement only
    assert infos[0]["evaluations"] >= 48 and all(i["evaluations"] <= 24 + 4 for i in infos[1:])
    # ... and the library is exactly the maps of its points, computed once
    (key, entry), = pl._libraries.items()
    lib_params, lib_maps = entry["library"]
    assert vec(lib_params) == vec(pl._library_points(48))
    assert np.array_equal(lib_maps, np.stack([pl.model(key[1]).sortie_visits(p, 300) for p in lib_params]))
    # the maps refined by the earlier plans join as warm starts, bounded
    assert 0 < infos[2]["warm_maps"] <= pl.warm_entries and infos[2]["warm_maps"] > infos[0]["warm_maps"]
    # a drift estimate far from every cached one: a library of its own (smaller), then reused nearby
    visits = np.zeros(M)
    pl.plan(visits, 1, sortie_index=4, drift=(1.0, -2.0))
    assert pl.last_info["library_reused"] is False and pl.last_info["library_built"] == 24
    assert pl.last_info["library_drift"] == [1.0, -2.0] and pl.library_builds == 2
    pl.plan(visits, 1, sortie_index=5, drift=(1.08, -1.93))       # rounds to (1.1, -1.9): within 0.25
    assert pl.last_info["library_reused"] is True and pl.last_info["library_drift"] == [1.0, -2.0]
    assert pl.library_builds == 2
    pl.plan(visits, 1, sortie_index=6, drift=(1.0, -2.0))
    assert pl.last_info["library_reused"] is True
    # with drift_tolerance 0 a nearby estimate builds again
    pl0 = incremental(small, drift_tolerance=0.0)
    pl0.plan(visits, 1, sortie_index=1, drift=(1.0, -2.0))
    pl0.plan(visits, 1, sortie_index=2, drift=(1.1, -1.9))
    assert pl0.last_info["library_reused"] is False and pl0.library_builds == 2


def test_incremental_plan_time_limit_returns_the_best_plan_so_far(small):
    """With a time limit far below what the budget takes, a plan still comes back (the best so
    far: its value is the value of its maps), within the bounds, soon after the limit; later plans
    complete the library the first one could not."""
    pl = incremental(small, library_size=4096, refine_budget=20000, plan_time_limit=0.4)
    M = small.layout.num_cells
    t0 = time.perf_counter()
    out = pl.plan(np.zeros(M), 1, sortie_index=1)
    took = time.perf_counter() - t0
    info = pl.last_info
    assert info["time_limited"] is True and took < 0.4 + 1.5
    assert 0 < info["library_maps"] < 4096 and info["evaluations"] < 20000
    out[0].check(num_rows=3, bounds=small.bounds)
    obj = Objective(small.layout, "f2", "cumulative", 1, np.zeros(M))
    assert info["planned_f"] == pytest.approx(obj.value(pl.last_maps))
    assert info["planned_f"] == pytest.approx(info["best_f"])
    first = info["library_maps"]
    pl.plan(pl.last_maps[0], 1, sortie_index=2)
    assert pl.last_info["library_maps"] > first and pl.last_info["library_reused"] is True


def test_incremental_refinement_improves_on_the_library_choice(small):
    """The plan is at least as good as the best library combination (the refinement only keeps a
    better plan), and a plan refined from the previous one does not lose what the library had."""
    pl = incremental(small)
    _, infos = closed_loop(pl, small, [None, None])
    for i in infos:
        assert i["best_f"] >= i["combination_f"] - 1e-12


def test_incremental_options_are_checked(small):
    with pytest.raises(ValueError, match="incremental"):
        Planner(small, optimizer="metropolis", incremental=True)
    with pytest.raises(ValueError, match="incremental"):
        Planner(small, incremental=True, reuse_library=True)
    for kw, name in (({"library_size": 0}, "library_size"), ({"refine_budget": -1}, "refine_budget"),
                     ({"drift_tolerance": -0.1}, "drift_tolerance"), ({"drift_step": 0}, "drift_step"),
                     ({"drift_library_fraction": 0}, "drift_library_fraction"),
                     ({"library_bytes": 10}, "library_bytes")):
        with pytest.raises(ValueError, match=name):
            Planner(small, incremental=True, **kw)
    with pytest.raises(ValueError, match="incremental"):
        build_strategy(small, strategy="open", incremental=True)
    st = build_strategy(small, strategy="closed", incremental=True, robots=300)
    assert st.settings["incremental"] is True and st.planner.incremental
    assert "incremental" not in build_strategy(small, strategy="closed", robots=300).settings


def test_incremental_strategy_closed_loop(small):
    """Through the strategy (as the CLI and the hive node build it): every sortie planned, the
    library built once without wind estimation."""
    st = build_strategy(small, strategy="closed", incremental=True, robots=300, budget=16, seed=1)
    st.planner.library_size = 40
    while not st.done:
        p = st.next_sortie()
        st.record_upload(st.sortie_index, np.maximum(st.planner.predict(p), 0.0) * 0.8)
    assert len(st.records) == 4 and st.planner.library_builds == 1
    assert [r.extra["library_reused"] for r in st.records] == [False, True, True, True]
    assert all(r.extra["refine_budget"] == 16 for r in st.records)


# ------------------------------------------------------------------------------ bounded caches
def test_library_cache_never_exceeds_its_bounds():
    M = 50
    per = 8 * M
    cache = LibraryCache(max_entries=3, max_bytes=20 * per)
    rng = np.random.default_rng(0)
    for k in range(12):
        n_lib, n_warm = int(rng.integers(1, 15)), int(rng.integers(0, 10))
        entry = {"library": ([object()] * n_lib, np.zeros((n_lib, M))), "warm": ([object()] * n_warm,
                                                                              np.zeros((n_warm, M)))}
        cache.put((("a",), (0.1 * k, 0.0)), entry)
        assert len(cache) <= 3 and cache.nbytes <= 20 * per
        assert all(len(e["library"][0]) == e["library"][1].shape[0] and len(e["warm"][0]) == e["warm"][1].shape[0]
                   for e in cache.values())
    assert cache.evicted > 0
    # an entry bigger than the bound alone is cut: warm entries first, then the library's tail
    big = {"library": (list(range(30)), np.arange(30 * M, dtype=float).reshape(30, M)),
           "warm": (list(range(5)), np.zeros((5, M)))}
    cache.put((("a",), (9.0, 9.0)), big)
    assert len(cache) == 1 and cache.nbytes == entry_bytes(big) <= 20 * per
    assert big["warm"][0] == [] and big["library"][0] == list(range(20))
    assert np.array_equal(big["library"][1], np.arange(20 * M, dtype=float).reshape(20, M))
    # nearest-drift look-up within a tolerance
    assert cache.nearest(("a",), (9.1, 8.9), 0.2)[0] == (("a",), (9.0, 9.0))
    assert cache.nearest(("a",), (9.5, 9.0), 0.2) == (None, None)
    assert cache.nearest(("b",), (9.0, 9.0), 1.0) == (None, None)
    with pytest.raises(ValueError, match="library_bytes"):
        LibraryCache(max_bytes=0)


def test_planner_library_memory_is_bounded_and_a_big_bound_changes_nothing(small):
    """The maps a planner keeps across plans stay within library_bytes, whatever the drifts and
    budgets; with a bound big enough (the default) results are identical to a planner whose bound
    is far larger."""
    M = small.layout.num_cells
    bound = 30 * 8 * M
    pl = incremental(small, library_size=200, library_bytes=bound, warm_entries=15)
    for j, d in enumerate([None, (1.0, 0.0), (2.0, 0.0), None, (3.0, 1.0)], start=1):
        pl.plan(np.zeros(M), 1, sortie_index=j, drift=d)
        assert pl._libraries.nbytes <= bound
        assert pl.last_info["library_cache_bytes"] <= bound
    ru = Planner(small, optimizer="adjoint", budget=160, seed=0, robots=300, reuse_library=True,
                 library_bytes=bound, warm_entries=20)
    for j, d in enumerate([None, (1.0, 0.0), (2.0, 0.0)], start=1):
        ru.plan(np.zeros(M), 1, sortie_index=j, drift=d)
        assert ru._libraries.nbytes <= bound
    # default (1 GiB) vs a bound a thousand times larger: identical, default path and incremental
    for kw in ({}, {"reuse_library": True}):
        a = Planner(small, optimizer="adjoint", budget=60, seed=5, robots=300, **kw)
        b = Planner(small, optimizer="adjoint", budget=60, seed=5, robots=300, library_bytes=2 ** 40, **kw)
        assert vec(a.plan(np.zeros(M), 2, sortie_index=1)) == vec(b.plan(np.zeros(M), 2, sortie_index=1))
    a, _ = closed_loop(incremental(small), small, [None, (1.0, 0.0)])
    b, _ = closed_loop(incremental(small, library_bytes=2 ** 40), small, [None, (1.0, 0.0)])
    assert vec(a) == vec(b)


def test_one_plan_holds_at_most_library_bytes_of_maps_whatever_the_budget(small):
    """An adjoint plan's quasi-random library and working library stop growing at library_bytes:
    a budget 10x larger gives the same library size (memory no longer grows with the budget)."""
    M = small.layout.num_cells
    sizes = []
    for budget in (50, 500):
        pl = Planner(small, optimizer="adjoint", budget=budget, seed=0, robots=300, library_bytes=30 * 8 * M,
                     optimizer_options={"library_fraction": 0.9, "block_iterations": 2})
        pl.plan(np.zeros(M), 1, sortie_index=1)
        sizes.append(pl.last_info["library_size"])
        assert pl.optimizer._last_library.nbytes <= 30 * 8 * M
        assert len(pl.optimizer._last_library.params) <= 30
        assert pl.last_info["evaluations"] <= budget + 4
    assert sizes[0] == sizes[1] == 30


def test_sortie_library_bound():
    M = 7
    lib = SortieLibrary([0, 1], np.zeros((2, M)), max_maps=5)
    assert [lib.append(k, np.full(M, k)) for k in range(2, 8)] == [True, True, True, False, False, False]
    assert lib.maps.shape == (5, M) and lib.nbytes <= 5 * 8 * M and lib.params == [0, 1, 2, 3, 4]
    free = SortieLibrary([0], np.zeros((1, M)))
    assert all(free.append(k, np.zeros(M)) for k in range(200)) and free.maps.shape == (201, M)


# ------------------------------------------------------------------------------ command line
@pytest.mark.parametrize("args, needle", [
    (["optimize", "--scenario", "wind", "--strategy", "open", "--incremental", "--out", "{tmp}/o"], "--incremental"),
    (["optimize", "--scenario", "wind", "--optimizer", "metropolis", "--incremental", "--out", "{tmp}/o"],
     "--incremental"),
    (["optimize", "--scenario", "wind", "--incremental", "--reuse-library", "--out", "{tmp}/o"], "--incremental"),
    (["bench", "--only-closed-loop", "--seeds", "x-y"], "--seeds"),
])
def test_bad_incremental_cli_options_exit_2_naming_the_option(tmp_path, capsys, args, needle):
    from pollinate.cli import main

    code = main([a.replace("{tmp}", str(tmp_path)) for a in args])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2 and len(err) == 1 and needle in err[0], err


def test_cli_help_names_incremental():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "pollinate.cli", "optimize", "--help"], capture_output=True,
                         text=True, timeout=120).stdout
    assert "--incremental" in out and "incremental planning" in out
    out = subprocess.run([sys.executable, "-m", "pollinate.cli", "bench", "--help"], capture_output=True,
                         text=True, timeout=120).stdout
    assert "--closed-loop" in out and "--seeds" in out


def test_hive_node_settings_and_parameter(small):
    """The hive node's parameter ``incremental`` means the same as the CLI flag: the strategy it
    builds (strategy_from_settings) plans incrementally, with the refinement budget 48 when the
    node's budget is 0 (None), and the journal fingerprint (settings) records it."""
    from hive_supervisor.node import DEFAULTS
    from hive_supervisor.optimize import INCREMENTAL_REFINE
    from hive_supervisor.parameters import SPECS
    from hive_supervisor.planning import strategy_from_settings

    assert DEFAULTS["incremental"] is False and "incremental" in SPECS
    cfg = dict(DEFAULTS, incremental=True, strategy="closed")
    st = strategy_from_settings(small, cfg, budget=None)
    assert st.planner.incremental and st.settings["incremental"] is True
    assert st.planner.budget_for(1) == INCREMENTAL_REFINE == st.settings["budget"]
    off = strategy_from_settings(small, dict(DEFAULTS, strategy="closed"), budget=1500)
    assert not off.planner.incremental and "incremental" not in off.settings and off.settings["budget"] == 1500


def test_drift_fit_warm_start(small):
    """DriftEstimator(warm_start=True) (what --incremental --wind-estimation uses) starts from the
    previous estimate: fewer evaluations, the same estimate to the fit's tolerance, deterministic."""
    from hive_supervisor.wind_estimation import DriftEstimator
    from hive_supervisor.macro import MacroModel

    sc = small_scenario(sorties=4, strategy="closed", robots=300)
    sw = sc.swarm
    truth = MacroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, drift=(0.6, -0.8))
    sp = ParamSpace(sc)
    params = [sp.to_params(np.full(sp.dim, f), 2) for f in (0.3, 0.5, 0.7)]
    ups = [truth.sortie_visits(p, 300) for p in params]
    cold, warm, warm2 = (DriftEstimator(sc, robots=300), DriftEstimator(sc, robots=300, warm_start=True),
                         DriftEstimator(sc, robots=300, warm_start=True))
    for k in (1, 2, 3):
        wc, ew = cold.estimate(params[:k], ups[:k]), warm.estimate(params[:k], ups[:k])
        assert ew == warm2.estimate(params[:k], ups[:k])
        if k > 1:
            assert warm.last_info["evaluations"] < cold.last_info["evaluations"]
            assert np.hypot(wc[0] - ew[0], wc[1] - ew[1]) < 0.05
    assert np.hypot(ew[0] - 0.6, ew[1] + 0.8) < 0.1


def test_the_map_bound_leaves_metropolis_alone(small):
    """library_bytes bounds the adjoint search's maps; the Metropolis search keeps none, so a
    budget above the bound changes nothing for it (identical to the default bound)."""
    M = small.layout.num_cells
    a = Planner(small, optimizer="metropolis", budget=40, seed=0, robots=300, library_bytes=2 * 8 * M)
    b = Planner(small, optimizer="metropolis", budget=40, seed=0, robots=300)
    assert vec(a.plan(np.zeros(M), 1, sortie_index=1)) == vec(b.plan(np.zeros(M), 1, sortie_index=1))


def test_bench_closed_loop_rows_and_table():
    """pollinate bench --closed-loop's rows: default then incremental for each seed, in the same
    process; the table prints the ratio of the mean planning times (tiny settings)."""
    from pollinate.bench_closed_loop import bench_closed_loop, format_table

    lines = []
    rows = bench_closed_loop(seeds=(0,), wind_estimation=(False,), budget=12, robots=300, sorties=2,
                             progress=lines.append)
    assert [r["planner"] for r in rows] == ["default", "incremental"] and len(lines) == 2
    assert all(len(r["plan_s"]) == 2 and 0 <= r["f2"] <= r["f1"] + 1 for r in rows)
    assert rows[0]["evaluations"] <= 2 * (12 + 4)
    text = format_table(rows)
    assert "ratio" in text and "incremental" in text and "default" in text
