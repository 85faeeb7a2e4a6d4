"""Metrics f1-f3 (eqs. 17-18) and the two multi-sortie accountings, on hand-made maps."""

import numpy as np
import pytest

from field_world.scenario import load_scenario
from hive_supervisor import metrics


@pytest.fixture(scope="module")
def layout():
    return load_scenario("nonuniform").layout


def test_metrics_by_hand():
    target = np.array([0.0, 100.0, 100.0, 50.0, 50.0])   # cell 0 has no flowers
    visits = np.array([999.0, 100.0, 40.0, 75.0, 0.0])
    assert metrics.f1(visits, target) == pytest.approx((1 + 0.4 + 1 + 0) / 4)
    assert metrics.f2(visits, target) == pytest.approx(2 / 4)
    assert metrics.f3(visits, target) == pytest.approx(-(0 + 60 + 25 + 50))
    batch = np.stack([visits, target])
    np.testing.assert_allclose(metrics.f2(batch, target), [0.5, 1.0])
    with pytest.raises(ValueError, match="metric"):
        metrics.metric("f9", visits, target)


def test_accountings():
    new = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 5.0]])   # beta = 3 sorties, M = 2
    np.testing.assert_allclose(metrics.objective_visits(new, "cumulative"), [6.0, 6.0])
    # paper-eq17: C1 + C2 + C3 = [1,0] + [3,1] + [6,6]
    np.testing.assert_allclose(metrics.objective_visits(new, "paper-eq17"), [10.0, 7.0])
    init = np.array([10.0, 0.0])
    np.testing.assert_allclose(metrics.objective_visits(new, "cumulative", initial=init), [16.0, 6.0])
    np.testing.assert_allclose(metrics.objective_visits(new, "paper-eq17", initial=init), [40.0, 7.0])
    with pytest.raises(ValueError, match="accounting"):
        metrics.objective_visits(new, "twice")
    # batched over leading axes
    np.testing.assert_allclose(metrics.objective_visits(np.stack([new, 2 * new]), "cumulative"),
                               [[6.0, 6.0], [12.0, 12.0]])


def test_cultivar_means(layout):
    visits = np.where(layout.cultivar_of_cell == 1, 100.0, 0.0) + np.where(layout.cultivar_of_cell == 2, 50.0, 0.0)
    s = metrics.summary(visits, layout)
    assert s["cultivar_mean_visits"] == {"1": 100.0, "2": 50.0}
    assert s["cultivar_ratio"] == pytest.approx(2.0)
    assert s["f1"] == 1.0 and s["f2"] == 1.0 and s["f3"] == 0.0
