"""Tests of the optimisers (hive_supervisor.optimize) and the adjoint gradient (hive_supervisor.gradient).

They run on a small field (12 x 10 cells, 3 rows, 30 s sorties) so that the whole
file takes seconds; the physics is the same as the paper's field.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import small_scenario

from bee_agent.params import SortieParams
from hive_supervisor import metrics
from hive_supervisor.gradient import (SortieAdjoint, continuous_vector, params_from_continuous, surrogate)
from hive_supervisor.macro import MacroModel
from hive_supervisor.optimize import (OPTIMIZERS, AdjointSearch, Evaluator, Metropolis, Objective, ParamSpace,
                                      Planner, sortie_rng, temperature)


@pytest.fixture(scope="module")
def small():
    return small_scenario()


def macro(scenario, **kw):
    sw = scenario.swarm
    return MacroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, **kw)


P0 = SortieParams(4.0, 3.5, [0.9, 0.6, 1.1], -10.0, 25.0, 2)


# ------------------------------------------------------------------------------ gradient
@pytest.mark.parametrize("scheme", ["paper", "upwind-corrected", "fine"])
def test_adjoint_forward_equals_macro_model(small, scheme):
    m = macro(small, scheme=scheme)
    adj = SortieAdjoint(m, 300, shared_k_hov=False)
    np.testing.assert_allclose(adj.visits(P0), m.sortie_visits(P0, 300), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("scheme,shared,metric", [("paper", True, "f2"), ("paper", False, "f3"),
                                                   ("upwind-corrected", False, "f1"), ("upwind", True, "f1"),
                                                   ("fine", False, "f2")])
def test_gradient_matches_finite_differences(small, scheme, shared, metric):
    m = macro(small, scheme=scheme, drift=(0.5, -0.7))
    q = small.layout.num_rows
    p = P0 if not shared else P0.__class__(P0.speed, P0.diffusion, [0.9] * q, P0.beacon_x, P0.beacon_y, 2)
    adj = SortieAdjoint(m, 300, shared_k_hov=shared)
    target = small.layout.target_visits_per_cell
    weight = 1.7   # dL/dV of a weighted slot (paper-eq17 style)

    def L(x):
        v = m.sortie_visits(params_from_continuous(x, p.switch_row, q), 300)
        return surrogate(metric, weight * v, target, width=3.0)[0]

    v0 = m.sortie_visits(p, 300)
    _, dS = surrogate(metric, weight * v0, target, width=3.0)
    v, g = adj.value_and_grad(p, weight * dS)
    np.testing.assert_allclose(v, v0, rtol=1e-12, atol=1e-9)
    x0 = continuous_vector(p, shared)
    assert g.size == x0.size
    for k in range(x0.size):
        h = 1e-4 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        fd = (L(xp) - L(xm)) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=2e-4, abs=1e-7 * (1 + abs(fd))), (k, g[k], fd)
    assert np.any(np.abs(g) > 1e-8)    # not trivially zero


@pytest.mark.parametrize("scheme,shared,metric,checkpoint", [("paper", True, "f2", False), ("paper", False, "f1", 7),
                                                              ("fine", False, "f3", False)])
def test_gradient_with_failures_matches_finite_differences(small, scheme, shared, metric, checkpoint):
    """Robot failures (failure_rate > 0, issue 12): the adjoint of the recursion with the loss
    term gives the visits made (the macro model's) and exact gradients, stored or checkpointed;
    the failures change the visits (the test can fail if the term is ignored)."""
    lam = 1.0 / 40.0
    m = macro(small, scheme=scheme, drift=(0.5, -0.7), failure_rate=lam)
    m0 = macro(small, scheme=scheme, drift=(0.5, -0.7))
    q = small.layout.num_rows
    p = P0 if not shared else P0.__class__(P0.speed, P0.diffusion, [0.9] * q, P0.beacon_x, P0.beacon_y, 2)
    adj = SortieAdjoint(m, 300, shared_k_hov=shared, checkpoint=checkpoint)
    target = small.layout.target_visits_per_cell

    def L(x):
        return surrogate(metric, m.sortie_visits(params_from_continuous(x, p.switch_row, q), 300), target, width=3.0)[0]

    v0 = m.sortie_visits(p, 300)
    assert v0.sum() < 0.9 * m0.sortie_visits(p, 300).sum()
    _, dS = surrogate(metric, v0, target, width=3.0)
    v, g = adj.value_and_grad(p, dS)
    np.testing.assert_allclose(v, v0, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(adj.visits(p), v0, rtol=1e-12, atol=1e-9)
    x0 = continuous_vector(p, shared)
    for k in range(x0.size):
        h = 1e-4 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        fd = (L(xp) - L(xm)) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=2e-4, abs=1e-7 * (1 + abs(fd))), (k, g[k], fd)
    assert np.any(np.abs(g) > 1e-8)


def test_surrogates_tend_to_the_metrics():
    rng = np.random.default_rng(3)
    target = np.r_[np.zeros(5), np.full(40, 100.0), np.full(20, 50.0)]
    v = rng.uniform(0, 200, target.size)
    for name in ("f1", "f2", "f3"):
        exact = metrics.metric(name, v, target)
        approx = surrogate(name, v, target, width=1e-4)[0]
        assert approx == pytest.approx(exact, rel=1e-3, abs=1e-3)
        # gradient of the surrogate vs central differences of its value
        _, g = surrogate(name, v, target, width=5.0)
        k = 7
        e = np.zeros_like(v)
        e[k] = 1e-4
        fd = (surrogate(name, v + e, target, width=5.0)[0] - surrogate(name, v - e, target, width=5.0)[0]) / 2e-4
        assert g[k] == pytest.approx(fd, rel=1e-5, abs=1e-9)
        assert np.all(g[:5] == 0)     # cells without flowers do not count


# ------------------------------------------------------------------------------ objective
def test_objective_weights_follow_the_accounting(small):
    lay = small.layout
    o = Objective(lay, "f1", "paper-eq17", 3, np.ones(lay.num_cells))
    np.testing.assert_allclose(o.weights, [3, 2, 1])
    np.testing.assert_allclose(o.base, 3.0)
    maps = np.random.default_rng(0).uniform(0, 10, (3, lay.num_cells))
    np.testing.assert_allclose(o.total(maps), metrics.objective_visits(maps, "paper-eq17", np.ones(lay.num_cells)))
    o = Objective(lay, "f2", "cumulative", 3)
    np.testing.assert_allclose(o.weights, [1, 1, 1])
    assert o.value(maps) == pytest.approx(float(metrics.f2(maps.sum(0), lay.target_visits_per_cell)))


def test_param_space_round_trip_and_reflection(small):
    sp = ParamSpace(small)
    u, r = sp.from_params(P0.for_rows(3).__class__(5.5, 4.0, [0.65] * 3, -19.0, 50.0, 2))
    assert r == 2 and np.allclose(u, 0.5)
    z = sp.reflect(np.array([-0.2, 1.3, 0.4, 2.6, -1.1]))
    assert np.all((z >= 0) & (z <= 1))
    np.testing.assert_allclose(z, [0.2, 0.7, 0.4, 0.6, 0.9])
    assert [sp.reflect_row(x) for x in (0, 1, 3, 4, 5)] == [2, 1, 3, 2, 1]


@pytest.mark.parametrize("kind", ["geometric", "linear", "constant", "log"])
def test_temperature_schedules(kind):
    ts = [temperature({"kind": kind, "t0": 1.0, "t_end": 0.01}, k, 100, "f2") for k in range(100)]
    assert ts[0] == pytest.approx(1.0)
    assert all(t > 0 for t in ts)
    assert all(b <= a + 1e-15 for a, b in zip(ts, ts[1:]))
    with pytest.raises(ValueError):
        temperature({"kind": "bogus"}, 0, 10, "f2")


# ------------------------------------------------------------------------------ Metropolis
class CheckingEvaluator(Evaluator):
    """Asserts that every evaluated parameter set lies inside the scenario's bounds."""

    def __init__(self, scenario, *a, **kw):
        super().__init__(*a, **kw)
        self.scenario = scenario
        self.seen = 0

    def visits(self, params_list):
        for p in params_list:
            p.check(num_rows=self.scenario.layout.num_rows, bounds=self.scenario.bounds, dt=self.scenario.swarm.dt)
            self.seen += 1
        return super().visits(params_list)


def run_metropolis(scenario, seed, budget=120, **kw):
    sp = ParamSpace(scenario)
    ev = CheckingEvaluator(scenario, macro(scenario), 300)
    obj = Objective(scenario.layout, "f2", "cumulative", 2)
    opt = Metropolis(step=0.25, row_move_prob=0.5, **kw)   # large steps: probe the bounds hard
    res = opt.run(sp, ev, obj, budget, sortie_rng(seed, 1))
    return res, ev


def test_metropolis_is_reproducible_and_stays_in_bounds(small):
    a, ev = run_metropolis(small, 5)
    b, _ = run_metropolis(small, 5)
    c, _ = run_metropolis(small, 6)
    assert ev.seen >= 100 and ev.count <= 120
    assert [p.to_vector().tolist() for p in a["params"]] == [p.to_vector().tolist() for p in b["params"]]
    assert [e["f"] for e in a["trace"]] == [e["f"] for e in b["trace"]]
    assert [p.to_vector().tolist() for p in a["params"]] != [p.to_vector().tolist() for p in c["params"]]
    # the best is monotone and the reported best is the best seen
    best = [e["best"] for e in a["trace"]]
    assert all(y >= x for x, y in zip(best, best[1:]))
    assert a["best_f"] == max(e["f"] for e in a["trace"])
    assert 0 < a["acceptance_rate"] <= 1


def test_metropolis_improves_on_its_start(small):
    res, _ = run_metropolis(small, 0, budget=200)
    assert res["best_f"] > res["trace"][0]["f"]


# ------------------------------------------------------------------------------ adjoint search
def test_adjoint_search_improves_and_beats_its_library(small):
    sp = ParamSpace(small)
    ev = Evaluator(macro(small), 300)
    obj = Objective(small.layout, "f2", "cumulative", 2)
    center = [sp.to_params(*sp.center())] * 2
    f_center = obj.value(ev.visits(center))
    res = AdjointSearch(library_fraction=0.4, restarts=3, refine_top=1, row_rounds=1).run(
        sp, ev, obj, 150, sortie_rng(0, 1))
    assert ev.count <= 150 + 2 * 3      # budget respected (to one gradient call)
    assert res["best_f"] > f_center
    assert res["best_f"] >= res["combination_f"] - 1e-12
    assert res["best_f"] == pytest.approx(obj.value(ev.visits(res["params"])))
    stages = {e["stage"] for e in res["trace"]}
    assert {"combination", "adjoint"} <= stages


def _run_adjoint_search(scenario, budget, seed, **options):
    sp = ParamSpace(scenario)
    ev = Evaluator(macro(scenario), 300)
    obj = Objective(scenario.layout, scenario.objective.metric, "cumulative", 2)
    res = AdjointSearch(library_fraction=0.4, restarts=3, **options).run(sp, ev, obj, budget, sortie_rng(seed, 1))
    return res, ev, obj


def _assert_within_bounds_and_consistent(scenario, res, ev, obj):
    for p in res["params"]:
        p.check(num_rows=scenario.layout.num_rows, bounds=scenario.bounds, dt=scenario.swarm.dt)
    assert res["best_f"] == pytest.approx(obj.value(ev.visits(res["params"])))


@pytest.mark.parametrize("metric", ["f2", "f3"])
def test_adjoint_search_joint_mode_improves_on_its_library_start(metric):
    """mode="joint": all sorties refined together by L-BFGS-B (with r_v moves) from the
    best library combinations; strictly better than that start, within budget and bounds."""
    sc = small_scenario(metric=metric)
    res, ev, obj = _run_adjoint_search(sc, 200, 0, mode="joint", refine_top=2, row_rounds=2)
    assert res["mode"] == "joint"
    assert ev.count <= 200
    assert res["best_f"] > res["combination_f"]
    assert sum(e["stage"] == "adjoint" for e in res["trace"]) >= 2
    _assert_within_bounds_and_consistent(sc, res, ev, obj)


@pytest.mark.parametrize("metric", ["f1", "f3"])
def test_adjoint_search_polish_runs_and_never_makes_the_result_worse(metric):
    """polish > 0 keeps that share of the budget for a final joint L-BFGS-B of all sorties
    after the block cycles: it runs, stays within budget and bounds, and the result is at
    least the best found before it."""
    sc = small_scenario(metric=metric)
    res, ev, obj = _run_adjoint_search(sc, 200, 1, polish=0.4)
    polish = [e for e in res["trace"] if e["stage"] == "polish"]
    assert len(polish) >= 2
    before = max(e["f"] for e in res["trace"] if e["stage"] != "polish")
    assert res["best_f"] >= before
    assert ev.count <= 200
    _assert_within_bounds_and_consistent(sc, res, ev, obj)


def test_combination_search_finds_the_best_pair_of_a_small_library(small):
    """Exhaustive check on a tiny library: coordinate exchange with restarts finds the optimum."""
    lay = small.layout
    rng = np.random.default_rng(1)
    lib = rng.uniform(0, 15, (12, lay.num_cells))
    obj = Objective(lay, "f1", "cumulative", 2)
    res = AdjointSearch(restarts=6).combine(obj, lib, np.random.default_rng(0), width=1.0)
    best = max(obj.value(lib[[i, j]]) for i in range(12) for j in range(12))
    assert obj.value(lib[list(res[0][1])]) == pytest.approx(best)


@pytest.mark.parametrize("optimizer", OPTIMIZERS)
def test_planner_is_deterministic_per_seed_and_sortie(small, optimizer):
    def plan(seed, j, budget=60):
        pl = Planner(small, optimizer=optimizer, budget=budget, seed=seed, robots=300)
        out = pl.plan(np.zeros(small.layout.num_cells), 2, sortie_index=j)
        return [p.to_vector().tolist() for p in out], pl.last_info

    a, info = plan(0, 1)
    b, _ = plan(0, 1)
    c, _ = plan(0, 2)
    assert a == b
    assert a != c
    assert len(a) == 2
    assert info["evaluations"] <= 60 + 8
    assert info["optimizer"] == optimizer
    assert {"evaluations", "wall_time", "trace", "best_f"} <= set(info)
    for row in a:
        SortieParams.from_vector(row).check(num_rows=3, bounds=small.bounds)


def test_planner_per_row_hover_rates_and_f3():
    sc = small_scenario(metric="f3", shared=False, targets={"per_cultivar": {1: 30, 2: 15}})
    pl = Planner(sc, optimizer="adjoint", budget=120, seed=1, robots=300)
    out = pl.plan(np.zeros(sc.layout.num_cells), 2, sortie_index=1)
    assert all(p.hover_rate_per_row.size == 3 for p in out)
    assert not all(np.all(p.hover_rate_per_row == p.hover_rate_per_row[0]) for p in out)
    assert pl.last_info["best_f"] > -1e9
    # improvement over the centre of the box
    sp = ParamSpace(sc)
    obj = Objective(sc.layout, "f3", "cumulative", 2)
    f_center = obj.value(Evaluator(pl.model(), 300).visits([sp.to_params(*sp.center())] * 2))
    assert pl.last_info["best_f"] > f_center


def test_planner_uses_initial_visits_and_drift(small):
    """Closed-loop planning: with most cells already visited the planner scores the total."""
    pl = Planner(small, optimizer="metropolis", budget=30, seed=0, robots=300, metric="f1")
    init = small.layout.target_visits_per_cell * 0.9
    params = pl.plan(init, 1, sortie_index=3, drift=(0.5, -1.0))
    assert pl.last_info["drift"] == [0.5, -1.0]
    assert pl.last_info["best_f"] >= 0.9 - 1e-9
    # the plan was scored with the drifted model (and the model is cached per drift)
    assert pl.model((0.5, -1.0)) is pl.model((0.5, -1.0))
    np.testing.assert_array_equal(pl.last_maps[0], pl.predict(params[0], drift=(0.5, -1.0)))
    assert not np.array_equal(pl.last_maps[0], pl.predict(params[0]))


def test_default_budgets_scale_with_the_sorties_planned(small):
    from hive_supervisor.optimize import DEFAULT_BUDGET, default_budget

    assert default_budget("adjoint", 3) == DEFAULT_BUDGET["adjoint"] == 3000
    assert default_budget("adjoint", 1) == 1000
    assert default_budget("metropolis", 3) == DEFAULT_BUDGET["metropolis"]
    pl = Planner(small, optimizer="metropolis", robots=300)
    assert pl.budget_for(1) == 2000 and pl.budget_for(2) == 4000
    assert Planner(small, optimizer="adjoint", budget=77).budget_for(5) == 77
    with pytest.raises(ValueError, match="optimizer"):
        Planner(small, optimizer="simplex")


# ------------------------------------------------------------------------------ closed-loop reuse, time limit
def test_reuse_library_computes_the_library_once_per_key_and_matches_a_fresh_computation(small):
    """reuse_library: the second plan (another sortie, other visits so far, same drift) reuses the
    library, which is exactly the maps of the stream SeedSequence(seed, (0, 1)) computed afresh;
    a new drift estimate gets a library of its own."""
    from hive_supervisor.optimize import library_points

    pl = Planner(small, optimizer="adjoint", budget=80, seed=2, robots=300, reuse_library=True)
    m = small.layout.num_cells
    p1 = pl.plan(np.zeros(m), 1, sortie_index=1)
    assert pl.last_info["library_reused"] is False and pl.last_info["evaluations"] <= 80 + 8
    (key, entry), = pl._libraries.items()
    lib_params, lib_maps = entry["library"]
    assert len(lib_params) == key[-1] == 20
    sp = ParamSpace(small)
    rng = np.random.default_rng(np.random.SeedSequence(entropy=2, spawn_key=(0, 1)))
    fresh = [sp.to_params(u, r) for u, r in library_points(sp, 20, rng)]
    assert [p.to_vector().tolist() for p in fresh] == [p.to_vector().tolist() for p in lib_params]
    assert np.array_equal(lib_maps, np.stack([pl.model().sortie_visits(p, 300) for p in fresh]))
    assert len(entry["warm"][0]) > 0                       # the refined maps are kept for the next plans
    visits = pl.last_maps[0]
    p2 = pl.plan(visits, 1, sortie_index=2)
    assert pl.last_info["library_reused"] is True
    assert pl.last_info["evaluations"] <= 80 - 20 + 8       # the library's share was not re-spent
    assert p2 != p1
    pl.plan(visits, 1, sortie_index=3, drift=(0.5, -0.5))
    assert pl.last_info["library_reused"] is False and len(pl._libraries) == 2
    # without the option every sortie draws its own library (today's behaviour)
    pl0 = Planner(small, optimizer="adjoint", budget=80, seed=2, robots=300)
    a = pl0.plan(np.zeros(m), 1, sortie_index=1)
    assert not pl0._libraries and "library_reused" not in pl0.last_info
    assert [p.to_vector().tolist() for p in a] == [
        p.to_vector().tolist() for p in Planner(small, optimizer="adjoint", budget=80, seed=2, robots=300)
        .plan(np.zeros(m), 1, sortie_index=1)]


def test_library_cache_is_bounded(small):
    pl = Planner(small, optimizer="adjoint", budget=40, seed=0, robots=300, reuse_library=True,
                 library_cache_size=2, warm_entries=5)
    m = small.layout.num_cells
    for j, d in enumerate([(0.0, 0.0), (0.1, 0.0), (0.2, 0.0), (0.2, 0.0)]):
        pl.plan(np.zeros(m), 1, sortie_index=j + 1, drift=d)
        assert len(pl._libraries) <= 2
        assert all(len(e["warm"][0]) <= 5 and e["warm"][1].shape[0] == len(e["warm"][0])
                   for e in pl._libraries.values())
    assert pl.last_info["library_reused"] is True
    assert [k[0] for k in pl._libraries] == [(0.1, 0.0), (0.2, 0.0)]


@pytest.mark.parametrize("optimizer", OPTIMIZERS)
def test_plan_time_limit_returns_the_best_plan_so_far(small, optimizer):
    """A plan stopped by plan_time_limit is a valid plan within the bounds, after far fewer
    evaluations than its budget (the budget would take a minute)."""
    pl = Planner(small, optimizer=optimizer, budget=40000, seed=0, robots=300, plan_time_limit=0.3)
    out = pl.plan(np.zeros(small.layout.num_cells), 2, sortie_index=1)
    info = pl.last_info
    assert info["time_limited"] is True and info["plan_time_limit"] == 0.3
    assert 0 < info["evaluations"] < 20000
    assert len(out) == 2
    for p in out:
        p.check(num_rows=3, bounds=small.bounds)
    assert info["best_f"] == pytest.approx(Objective(small.layout, "f2", "cumulative", 2).value(pl.last_maps))
    with pytest.raises(ValueError, match="plan_time_limit"):
        Planner(small, plan_time_limit=0)


def test_evaluator_cache_is_bounded_by_its_memory_limit(small):
    """cache_bytes bounds the visit maps kept (LRU); a dropped map is recomputed (and counted),
    bit-identical; within the limit a repeat is free."""
    m = macro(small)
    M = small.layout.num_cells
    ev = Evaluator(m, 300, cache_bytes=3 * 8 * M)
    assert ev.cache_entries == 3
    ps = [SortieParams(2.0 + k, 4.0, [0.5], -10.0, 20.0, 1) for k in range(5)]
    first = ev.visits(ps)
    assert ev.count == 5 and len(ev._cache) == 3
    again = ev.visits(ps[3:])                 # still cached: free
    assert ev.count == 5
    old = ev.visits(ps[:1])                   # dropped: recomputed
    assert ev.count == 6 and len(ev._cache) == 3
    assert np.array_equal(old[0], first[0]) and np.array_equal(again, first[3:])
    assert Evaluator(m, 300).cache_entries == 256 * 2 ** 20 // (8 * M)


# ------------------------------------------------------------------------------ checkpointed adjoint
@pytest.mark.parametrize("segment", [True, 7, 1, 600])
@pytest.mark.parametrize("scheme,shared", [("paper", True), ("fine", False)])
def test_checkpointed_adjoint_equals_stored_and_finite_differences(small, segment, scheme, shared):
    """Checkpointing (states every K steps, segments recomputed backwards) gives exactly the
    stored version's visits and gradient, for segment lengths dividing the steps or not, and
    matches central finite differences of the macro model."""
    m = macro(small, scheme=scheme, drift=(0.5, -0.7))
    q = small.layout.num_rows
    p = P0 if not shared else P0.__class__(P0.speed, P0.diffusion, [0.9] * q, P0.beacon_x, P0.beacon_y, 2)
    target = small.layout.target_visits_per_cell
    stored = SortieAdjoint(m, 300, shared_k_hov=shared, checkpoint=False)
    ck = SortieAdjoint(m, 300, shared_k_hov=shared, checkpoint=segment)
    T = m.steps_per_sortie * m.substeps(p)
    K = ck.segment_length(T)
    assert stored.segment_length(T) == 0 and K == (int(np.ceil(np.sqrt(T))) if segment is True else segment)
    v0 = m.sortie_visits(p, 300)
    _, dS = surrogate("f2", v0, target, width=3.0)
    v_s, g_s = stored.value_and_grad(p, dS)
    v_c, state = ck.forward(p)
    kind, _, CK, K2, _ = state[4]
    assert kind == "checkpoints" and K2 == K and CK.shape[0] == -(-T // K)
    g_c = ck.backward(state, dS)
    assert np.array_equal(v_c, v_s) and np.array_equal(g_c, g_s)
    x0 = continuous_vector(p, shared)
    for k in range(x0.size):
        h = 1e-4 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        L = lambda x: surrogate("f2", m.sortie_visits(params_from_continuous(x, p.switch_row, q), 300), target,
                                width=3.0)[0]
        fd = (L(xp) - L(xm)) / (2 * h)
        assert g_c[k] == pytest.approx(fd, rel=2e-4, abs=1e-7 * (1 + abs(fd))), (k, g_c[k], fd)


def test_checkpoint_auto_memory(small, uniform):
    """'auto' stores at the paper's field (24 MB) and checkpoints when the stored pass passes
    STORE_BYTES; checkpoint state is O(sqrt(T)) grids."""
    from hive_supervisor.gradient import STORE_BYTES
    m = macro(uniform)
    T = m.steps_per_sortie
    assert SortieAdjoint(m, 1500).segment_length(T) == 0
    assert T * 27 * 37 * 8 <= STORE_BYTES
    big = MacroModel.from_scenario(__import__("field_world.scenario", fromlist=["x"]).load_scenario("field-16x"))
    K = SortieAdjoint(big, 24000).segment_length(big.steps_per_sortie)
    assert K == 55                                    # ceil(sqrt(3000))
    grids = 2 * (-(-big.steps_per_sortie // K)) + K    # checkpoints (fly, hover) + one segment
    assert grids < big.steps_per_sortie / 15
    with pytest.raises(ValueError, match="checkpoint"):
        SortieAdjoint(m, 1500, checkpoint="sometimes")
