"""The parameter space of the optimisation (Section IV, eqs. 15-16, 20-21).

A sortie is flown with ``p = [v  D  k_hov,1 .. k_hov,Q  x_B  y_B  r_v]^T`` (eq. 15);
a plan of ``beta`` sorties is ``P = [p_1 .. p_beta]`` (eq. 16). The optimisers
search the box ``p_i^min <= P_ij <= p_i^max``, ``i = 1..Q+4`` (eq. 20) for the
continuous entries (the scenario's bounds, one ``k_hov`` shared by all rows if the
scenario says so) and the integer rows ``P_(Q+5),j in {1..Q}`` (eq. 21) for ``r_v``. :class:`ParamSpace` maps that box onto bound-scaled coordinates
``u in [0, 1]^d``, the coordinates the optimisers step and differentiate in.
"""

from __future__ import annotations

import numpy as np

from bee_agent.params import SortieParams

from ..gradient import continuous_names, params_from_continuous


class ParamSpace:
    """The box of eqs. (20)-(21) for one scenario, in bound-scaled coordinates.

    A sortie is ``(u, r)``: ``u`` in ``[0, 1]^d`` maps linearly onto the continuous
    parameters ``[v, D, k_hov (1 shared or Q), x_B, y_B]`` and ``r`` is ``r_v``.
    """

    def __init__(self, scenario):
        self.layout = scenario.layout
        self.num_rows = self.layout.num_rows
        self.shared_k_hov = bool(scenario.objective.shared_k_hov)
        b = scenario.bounds
        self.names = continuous_names(self.num_rows, self.shared_k_hov)
        nk = 1 if self.shared_k_hov else self.num_rows
        lo = [b["v"][0], b["D"][0]] + [b["k_hov"][0]] * nk + [b["x_B"][0], b["y_B"][0]]
        hi = [b["v"][1], b["D"][1]] + [b["k_hov"][1]] * nk + [b["x_B"][1], b["y_B"][1]]
        self.lo = np.array(lo, dtype=float)
        self.hi = np.array(hi, dtype=float)
        self.span = self.hi - self.lo
        self.r_lo, self.r_hi = int(b["r_v"][0]), int(b["r_v"][1])
        self.bounds = dict(b)
        self.dim = self.lo.size

    @property
    def rows(self) -> np.ndarray:
        return np.arange(self.r_lo, self.r_hi + 1)

    def to_params(self, u, r) -> SortieParams:
        x = self.lo + np.clip(np.asarray(u, dtype=float), 0.0, 1.0) * self.span
        x = np.clip(x, self.lo, self.hi)
        return params_from_continuous(x, int(np.clip(r, self.r_lo, self.r_hi)), self.num_rows)

    def from_params(self, p: SortieParams):
        p = p.for_rows(self.num_rows)
        k = p.hover_rate_per_row
        k = k[:1] if self.shared_k_hov else k
        x = np.concatenate([[p.speed, p.diffusion], k, [p.beacon_x, p.beacon_y]])
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(self.span > 0, (x - self.lo) / np.where(self.span > 0, self.span, 1.0), 0.0)
        return np.clip(u, 0.0, 1.0), int(np.clip(p.switch_row, self.r_lo, self.r_hi))

    def center(self):
        return np.full(self.dim, 0.5), int(round(0.5 * (self.r_lo + self.r_hi)))

    def reflect(self, u):
        """Fold ``u`` back into ``[0, 1]`` by reflection at the bounds."""
        u = np.mod(np.asarray(u, dtype=float), 2.0)
        return np.where(u > 1.0, 2.0 - u, u)

    def reflect_row(self, r):
        lo, hi = self.r_lo, self.r_hi
        if hi == lo:
            return lo
        period = 2 * (hi - lo)
        z = (int(r) - lo) % period
        return lo + (z if z <= hi - lo else period - z)
