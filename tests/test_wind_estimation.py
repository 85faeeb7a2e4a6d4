"""Tests of the wind (drift) estimator (hive_supervisor.wind_estimation)."""

from __future__ import annotations

import numpy as np
import pytest

from bee_agent.params import SortieParams
from field_world.scenario import scenario_from_mapping
from hive_supervisor.macro import MacroModel
from hive_supervisor.wind_estimation import DriftEstimator


def field(*, t_s=40.0, robots=2000):
    return scenario_from_mapping({
        "name": "wind-small",
        "field": {"domain": {"width": 60, "height": 48}, "cell_size": 4,
                  "hive": {"center": [6, 24], "size": [4, 8]},
                  "rows": {"count": 4, "first_x": 16, "width": 8, "pitch": 12, "cultivars": [1, 2, 1, 2]}},
        "swarm": {"robots": robots, "k_fly": 0.2, "sortie_duration": t_s, "dt": 0.05},
        "objective": {"metric": "f1", "sorties": 3, "targets": {"uniform": 50}, "strategy": "closed"},
        "bounds": {"x_B": [-44, 6]},
        "wind": [1.0, -2.0],
    })


PARAMS = [SortieParams(3.0, 3.0, [0.8] * 4, -10.0, 30.0, 3),
          SortieParams(2.5, 3.5, [1.0] * 4, -20.0, 15.0, 2)]


@pytest.fixture(scope="module")
def sc():
    return field()


@pytest.mark.parametrize("true", [(1.0, -2.0), (-1.5, 0.7)])
def test_recovers_drift_from_macro_visits(sc, true):
    sw = sc.swarm
    m = MacroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, drift=true)
    ups = [m.sortie_visits(p, sw.robots) for p in PARAMS]
    est = DriftEstimator(sc, grid=3)
    w = est.estimate(PARAMS, ups)
    assert w == pytest.approx(true, abs=0.02)
    assert est.last_info["evaluations"] <= 2 * 60      # a few dozen macro evaluations per sortie
    # one sortie suffices too
    w1 = est.estimate(PARAMS[:1], ups[:1])
    assert w1 == pytest.approx(true, abs=0.05)


def test_recovers_drift_from_micro_visits(sc):
    """The micro model's visits (the real swarm, true wind (1, -2)): the macro scheme's
    model error biases the fit, the positivity-preserving schemes are close."""
    from swarm_sim.micro import MicroModel

    sw = sc.swarm
    micro = MicroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, wind=sc.wind)
    ups = [micro.run_sortie(p, sw.robots, seed=4, sortie_index=j) for j, p in enumerate(PARAMS, start=1)]
    w = DriftEstimator(sc, scheme="upwind-corrected", grid=3).estimate(PARAMS, ups)
    assert w == pytest.approx(sc.wind, abs=0.5)
    w_paper = DriftEstimator(sc, scheme="paper", grid=3).estimate(PARAMS, ups)
    assert np.hypot(w_paper[0] - 1.0, w_paper[1] + 2.0) < 1.2
    # no wind in the data: the estimate is small
    calm = MicroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt)
    ups0 = [calm.run_sortie(p, sw.robots, seed=4, sortie_index=j) for j, p in enumerate(PARAMS, start=1)]
    w0 = DriftEstimator(sc, scheme="upwind-corrected", grid=3).estimate(PARAMS, ups0)
    assert np.hypot(*w0) < 0.6


def test_estimate_is_deterministic_and_validates_inputs(sc):
    sw = sc.swarm
    m = MacroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, drift=(0.5, 0.5))
    ups = [m.sortie_visits(p, sw.robots) for p in PARAMS]
    est = DriftEstimator(sc, grid=1)
    assert est.estimate(PARAMS, ups) == est.estimate(PARAMS, ups)
    with pytest.raises(ValueError):
        est.estimate(PARAMS, ups[:1])
    with pytest.raises(ValueError):
        est.estimate([], [])
