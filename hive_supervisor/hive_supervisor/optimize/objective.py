"""The objective ``f(P)`` of ``n`` sorties (Section IV, eqs. 17-19).

The hive solves

.. math::

    \\max_P f(P) \\quad \\text{s.t.} \\quad
    \\mu(p_j, t_s) = e^{K(p_j) t_s} \\mu(p_j, 0) \\qquad (19)

with ``P`` in the bounds (20)-(21) (:mod:`hive_supervisor.optimize.space`): ``f`` is
``f1`` (eq. 17), ``f2`` or ``f3`` (eq. 18) of :mod:`hive_supervisor.metrics`
evaluated on the visits ``mu_V(p_j, t_s)`` the macro-continuous model predicts.
With either accounting of :func:`hive_supervisor.metrics.objective_visits` the
scored visit map is ``V = base + sum_j w_j new_j``, a weighted sum of
*independent* single-sortie maps (``w_j = 1`` cumulative, ``beta - j + 1`` for
``paper-eq17``).
"""

from __future__ import annotations

import numpy as np

from .. import metrics


class Objective:
    """``f(P)`` of ``n`` sorties: ``V = base + sum_j w_j new_j`` then the metric.

    ``base`` and ``w`` are read off :func:`metrics.objective_visits` (which is linear
    in the per-sortie maps), so any accounting it implements is honoured.
    """

    def __init__(self, layout, metric: str, accounting: str, n_sorties: int, initial_visits=None,
                 target_scale: float = 1.0):
        if metric not in metrics.METRICS:
            raise ValueError(f"metric: expected one of {', '.join(metrics.METRICS)}, got {metric!r}")
        self.layout = layout
        self.metric = metric
        self.accounting = accounting
        self.n = int(n_sorties)
        m = layout.num_cells
        init = np.zeros(m) if initial_visits is None else np.asarray(initial_visits, dtype=float)
        self.initial = init
        self.base = metrics.objective_visits(np.zeros((self.n, m)), accounting, init)
        eye = np.zeros((self.n, self.n, m))
        for j in range(self.n):
            eye[j, j, :] = 1.0
        self.weights = (metrics.objective_visits(eye, accounting, np.zeros(m)) )[:, 0]
        self.target = layout.target_visits_per_cell * float(target_scale)
        self.true_target = layout.target_visits_per_cell

    def total(self, per_sortie) -> np.ndarray:
        per_sortie = np.asarray(per_sortie, dtype=float)
        return self.base + np.tensordot(self.weights, per_sortie, axes=(0, -2))

    def value_of_total(self, V):
        return metrics.metric(self.metric, V, self.target)

    def value(self, per_sortie) -> float:
        return float(self.value_of_total(self.total(per_sortie)))

    def all_metrics(self, per_sortie) -> dict:
        """f1, f2, f3 against the layout's own targets (not the planning margin)."""
        return metrics.all_metrics(self.total(per_sortie), self.true_target)

    def default_width(self) -> float:
        t = self.target[self.target > 0]
        return 0.05 * float(np.mean(t)) if t.size else 1.0
