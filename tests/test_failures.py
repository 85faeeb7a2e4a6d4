"""Robot failures (issue 12, ``swarm.failure_rate``): both models, against a closed form and
against each other."""
import math
import os

import numpy as np
import pytest

from bee_agent.params import SortieParams, load_params_file
from field_world.scenario import ScenarioError, load_scenario, scenario_from_mapping
from hive_supervisor.macro import MacroModel
from swarm_sim.micro import HAVE_NUMBA, MicroModel

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
LAM, KHOV, KFLY, TS = 0.01, 0.5, 0.2, 60.0


def still_raw(failure_rate=LAM):
    """A field whose only flower row covers the hive: with v = D = 0 every robot stays on flowers."""
    return {"name": "still",
            "field": {"domain": {"width": 48, "height": 40}, "cell_size": 4,
                      "hive": {"center": [6, 20], "size": [4, 8]},
                      "rows": {"count": 1, "first_x": 4, "width": 4, "pitch": 12, "cultivars": [1]}},
            "swarm": {"robots": 300, "k_fly": KFLY, "sortie_duration": TS, "dt": 0.05, "failure_rate": failure_rate},
            "objective": {"metric": "f1", "sorties": 1, "targets": {"uniform": 20}, "shared_k_hov": True,
                          "strategy": "open"},
            "bounds": {"x_B": [-44, 6]}}


STILL = SortieParams(0.0, 0.0, [KHOV], 0.0, 0.0, 1)


def closed_form(n):
    """Two-state chain fly <-> hover (k_hov, k_fly) with loss lambda from both, from n flying:
    fly(t) = e^{-lambda t} n (k_fly + k_hov e^{-k t}) / k, k = k_hov + k_fly; visits made
    int k_hov fly dt; recorded int k_hov fly e^{-lambda (t_s - t)} dt = e^{-lambda t_s} V(lambda=0)."""
    k = KHOV + KFLY
    made = n * KHOV / k * (KFLY * (1 - math.exp(-LAM * TS)) / LAM + KHOV * (1 - math.exp(-(k + LAM) * TS)) / (k + LAM))
    rec = math.exp(-LAM * TS) * n * KHOV / k * (KFLY * TS + KHOV * (1 - math.exp(-k * TS)) / k)
    return made, rec, n * (1 - math.exp(-LAM * TS))


def test_scenario_key_default_and_validation():
    assert load_scenario("wind").swarm.failure_rate == 0.0
    sc = load_scenario("failures")
    assert sc.swarm.failure_rate == pytest.approx(1 / 600) and tuple(sc.wind) == (1.0, -2.0)
    for bad in (-0.1, "fast", 30.0, float("nan")):
        raw = still_raw(bad)
        with pytest.raises(ScenarioError, match=r"^swarm\.failure_rate"):
            scenario_from_mapping(raw)


@pytest.mark.parametrize("integrator,backend,rtol", [("euler", "numpy", 1e-3), ("euler", "numba", 1e-3),
                                                     ("expm", "numpy", 1e-9)])
def test_macro_no_motion_follows_the_two_state_chain_with_loss(integrator, backend, rtol):
    sc = scenario_from_mapping(still_raw())
    m = MacroModel.from_scenario(sc, integrator=integrator, backend=backend)
    assert m.failure_rate == LAM
    r = m.simulate(STILL, 300)
    n = m.initial_fly(300).sum()
    made, rec, failed = closed_form(n)
    assert r.visits.sum() == pytest.approx(made, rel=rtol)
    assert r.recorded_visits.sum() == pytest.approx(rec, rel=rtol)
    assert r.failed == pytest.approx(failed, rel=1e-9)
    assert r.fly.sum() + r.hover.sum() == pytest.approx(n - failed, rel=1e-9)
    # without the loss term the visits are larger, and every one is recorded
    r0 = MacroModel.from_scenario(sc, integrator=integrator, backend=backend, failure_rate=0.0).simulate(STILL, 300)
    assert r0.recorded_visits is r0.visits and r0.failed == 0.0
    assert r0.visits.sum() > 1.2 * r.visits.sum()


def test_micro_no_motion_mean_matches_the_closed_form():
    sc = scenario_from_mapping(still_raw())
    mi = MicroModel.from_scenario(sc)
    n, runs = 2000, 12
    res = [mi.simulate(STILL, n, seed=4, run_index=k) for k in range(runs)]
    made, rec, failed = closed_form(n)
    for got, want in ((np.array([r.visits.sum() for r in res]), made),
                      (np.array([r.recorded_visits.sum() for r in res]), rec),
                      (np.array([r.n_failed for r in res], dtype=float), failed)):
        sem = got.std(ddof=1) / math.sqrt(runs)
        assert abs(got.mean() - want) <= 5 * sem + 5e-3 * want, (got.mean(), want, sem)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")
@pytest.mark.parametrize("boundary,blocks", [("unbounded", None), ("absorbing", None), ("unbounded", 3)])
def test_micro_backends_bit_identical_with_failures(boundary, blocks):
    sc = load_scenario("failures")
    p = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))[0]
    # 400 robots: the numba kernel's visit log (4 n entries) fills and is grown several times
    out = [MicroModel.from_scenario(sc, backend=b, boundary=boundary, blocks=blocks, sortie_duration=60.0)
           .simulate(p, 400, seed=9, sortie_index=2, return_positions=True) for b in ("numpy", "numba")]
    a, b = out
    for k in ("visits", "recorded_visits", "x", "y", "state"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.n_failed == b.n_failed > 0
    assert a.n_failed + a.n_flying + a.n_hovering + a.n_lost == 400
    assert np.all(a.recorded_visits <= a.visits) and a.recorded_visits.sum() < a.visits.sum()


def test_micro_without_failures_uses_the_old_streams():
    sc = load_scenario("wind")
    p = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))[0]
    a = MicroModel.from_scenario(sc, sortie_duration=30.0).simulate(p, 300, seed=2)
    b = MicroModel.from_scenario(load_scenario("failures"), sortie_duration=30.0).simulate(p, 300, seed=2)
    assert a.recorded_visits is a.visits and a.n_failed == 0
    assert not np.array_equal(a.visits, b.visits)      # the failure draws change the stream


def test_macro_recorded_is_the_survival_weighted_quadrature():
    """R = exp(-lambda t_s) V(lambda = 0) for every scheme; the batch equals the single calls."""
    sc = load_scenario("failures")
    T = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))
    n = sc.swarm.robots
    for scheme in ("paper", "fine"):
        m = MacroModel.from_scenario(sc, scheme=scheme)
        m0 = MacroModel.from_scenario(sc, scheme=scheme, failure_rate=0.0)
        r = m.simulate(T[0], n)
        np.testing.assert_allclose(r.recorded_visits, math.exp(-sc.swarm.failure_rate * 150.0) * m0.sortie_visits(T[0], n),
                                   rtol=1e-12)
        np.testing.assert_allclose(m.sortie_recorded_visits(T[0], n), r.recorded_visits, rtol=1e-12)
        assert r.visits.sum() < m0.sortie_visits(T[0], n).sum()
        np.testing.assert_allclose(m.sortie_visits_batch(T[:3], n), np.stack([m.sortie_visits(p, n) for p in T[:3]]),
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.system
def test_macro_accurate_vs_micro_mean_on_the_failures_scenario():
    """Table IV's plan on the failures scenario (wind known to the macro model as drift): the
    cumulative visits made and recorded of the accurate scheme are within 3 % (+ the micro
    mean's noise) of the mean of 30 micro runs. Measured (README): 2.98 % / 2.89 %."""
    sc = load_scenario("failures")
    T = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))
    n, runs, fl = sc.swarm.robots, 30, sc.layout.flower_mask
    mm = MacroModel.from_scenario(sc, scheme="accurate", drift=tuple(sc.wind))
    res = [mm.simulate(p, n) for p in T]
    mV, mR = sum(r.visits for r in res), sum(r.recorded_visits for r in res)
    mi = MicroModel.from_scenario(sc, blocks=2)
    V = np.zeros((runs, sc.layout.num_cells))
    R = np.zeros_like(V)
    for k in range(runs):
        for j, p in enumerate(T):
            s = mi.simulate(p, n, seed=7, sortie_index=j + 1, run_index=k, threads=2)
            V[k] += s.visits
            R[k] += s.recorded_visits
    err = lambda a, b: float(np.abs(a[fl] - b[fl]).sum() / b[fl].sum())  # noqa: E731
    half = lambda X: err(X[: runs // 2].mean(0), X[runs // 2:].mean(0)) / 2  # noqa: E731
    assert err(mV, V.mean(0)) <= 0.03 + half(V)
    assert err(mR, R.mean(0)) <= 0.03 + half(R)
    # the recorded share (survivors' visits) agrees closely
    assert mR.sum() / mV.sum() == pytest.approx(R.sum() / V.sum(), rel=5e-3)
