"""Energy-limited asynchronous return (issue 12, ``swarm.battery``): the micro model exactly per
robot, the macro model's state-independent-hazard approximation against an analytic
deterministic return time and against the micro mean."""
import math
import os

import numpy as np
import pytest

from conftest import small_scenario
from bee_agent.controller import LANDED
from bee_agent.params import load_params_file
from field_world.scenario import ScenarioError, load_scenario, scenario_from_mapping
from hive_supervisor.gradient import SortieAdjoint
from hive_supervisor.macro import MacroModel
from swarm_sim.micro import MicroModel
from test_failures import KFLY, KHOV, STILL, still_raw

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
TAU = 35.0      # capacity 40 s minus margin 5 s at equal drains, return flight ~0 s


def still_battery(**over):
    raw = still_raw(0.0)
    raw["swarm"].pop("failure_rate")
    raw["swarm"]["battery"] = {"capacity": {"mean": 40}, "drain": {"flying": 1.0, "hovering": 1.0},
                               "return_speed": 1e6, "margin": 5, **over}
    return raw


def deterministic_visits(n):
    """Two-state chain from n flying, every robot home at TAU: int_0^TAU k_hov fly dt."""
    k = KHOV + KFLY
    return n * KHOV / k * (KFLY * TAU + KHOV * (1 - math.exp(-k * TAU)) / k)


def test_battery_keys_validated():
    sc = load_scenario("battery")
    b = sc.swarm.battery
    assert (b.capacity_mean, b.capacity_sd, b.capacity_min, b.drain_flying, b.drain_hovering) == (120, 30, 30, 1.0, 0.5)
    assert load_scenario("wind").swarm.battery is None
    for over, key in (({"return_speed": 0}, "swarm.battery.return_speed"),
                      ({"capacity": {"mean": 10, "min": 20}}, "swarm.battery.capacity.min"),
                      ({"drain": {"flying": 1.0}}, "swarm.battery.drain.hovering"),
                      ({"volts": 3}, "swarm.battery.volts"),
                      ({"capacity": {"mean": -1}}, "swarm.battery.capacity.mean")):
        with pytest.raises(ScenarioError, match="^" + key.replace(".", r"\.")):
            scenario_from_mapping(still_battery(**over))


def test_macro_deterministic_return_time_is_exact():
    sc = scenario_from_mapping(still_battery())
    m = MacroModel.from_scenario(sc)
    r = m.simulate(STILL, 300)
    assert r.visits.sum() == pytest.approx(deterministic_visits(m.initial_fly(300).sum()), rel=1e-9)
    assert r.fly.sum() + r.hover.sum() == pytest.approx(0.0, abs=1e-9)   # everybody home
    r0 = MacroModel.from_scenario(sc, battery=None).simulate(STILL, 300)
    assert r0.visits.sum() > 1.5 * r.visits.sum()


def test_micro_deterministic_return_time():
    sc = scenario_from_mapping(still_battery())
    mi = MicroModel.from_scenario(sc)
    assert mi.backend == "numpy"
    res = [mi.simulate(STILL, 2000, seed=1, run_index=j, return_positions=True) for j in range(8)]
    v = np.array([r.visits.sum() for r in res])
    want = deterministic_visits(2000)
    assert abs(v.mean() - want) <= 5 * v.std(ddof=1) / math.sqrt(v.size) + 2e-3 * want
    for r in res:     # the sortie ends when the last robot has landed: 700 steps out, then home
        assert r.n_landed == 2000 and np.all(r.state == LANDED) and r.steps == 702 < mi.steps


def test_micro_battery_reproducible_and_lands_robots():
    sc = load_scenario("battery")
    p = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))[0]
    mi = MicroModel.from_scenario(sc)
    a = mi.simulate(p, 300, seed=3, return_positions=True)
    b = mi.simulate(p, 300, seed=3, return_positions=True)
    assert np.array_equal(a.visits, b.visits) and np.array_equal(a.state, b.state)
    assert a.n_landed > 100
    assert np.allclose(a.x[a.state == LANDED], 6.0) and np.allclose(a.y[a.state == LANDED], 50.0)
    unlimited = MicroModel.from_scenario(sc, battery=None, backend="numpy").simulate(p, 300, seed=3)
    assert a.visits.sum() < unlimited.visits.sum()
    with pytest.raises(ValueError, match="numba"):
        MicroModel.from_scenario(sc, backend="numba")
    with pytest.raises(ValueError, match="battery"):
        SortieAdjoint(MacroModel.from_scenario(sc), 300)


def test_macro_battery_with_failures_records_less():
    raw = small_scenario().raw
    raw["swarm"]["battery"] = {"capacity": {"mean": 20, "sd": 5, "min": 5}, "drain": {"flying": 1.0, "hovering": 0.5},
                               "return_speed": 5, "margin": 2}
    raw["swarm"]["failure_rate"] = 0.02
    sc = scenario_from_mapping(raw)
    p = load_params_file(os.path.join(PARAMS_DIR, "paper-table-2.yaml"))[0]
    r = MacroModel.from_scenario(sc).simulate(p, 300)
    r_nofail = MacroModel.from_scenario(sc, failure_rate=0.0).simulate(p, 300)
    assert 0 < r.recorded_visits.sum() < r.visits.sum() < r_nofail.visits.sum()
    assert r_nofail.recorded_visits is r_nofail.visits
    big = r.visits > 1.0     # (the paper scheme's tiny negative populations aside)
    assert np.all(r.recorded_visits[big] < r.visits[big])


@pytest.mark.system
def test_macro_battery_vs_micro_mean():
    """Table IV's plan on the battery scenario (accurate scheme, wind as drift), cumulative visits,
    6 micro runs (numpy backend, ~0.5 s a sortie): within 4.5 % + the micro mean's noise (the 3 %
    of the faithful model plus the approximation's < 1 %; measured here: 3.9 %, noise 2.0 %;
    3.2 % at 20 runs, README)."""
    sc = load_scenario("battery")
    T = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))
    n, runs, fl = sc.swarm.robots, 6, sc.layout.flower_mask
    mm = MacroModel.from_scenario(sc, scheme="accurate", drift=tuple(sc.wind))
    mV = sum(mm.simulate(p, n).visits for p in T)
    mi = MicroModel.from_scenario(sc)
    V = np.zeros((runs, sc.layout.num_cells))
    for k in range(runs):
        for j, p in enumerate(T):
            V[k] += mi.simulate(p, n, seed=7, sortie_index=j + 1, run_index=k).visits
    err = lambda a, b: float(np.abs(a[fl] - b[fl]).sum() / b[fl].sum())  # noqa: E731
    noise = err(V[: runs // 2].mean(0), V[runs // 2:].mean(0)) / 2
    assert err(mV, V.mean(0)) <= 0.045 + noise
    assert mV.sum() == pytest.approx(V.mean(0).sum(), rel=0.03)
