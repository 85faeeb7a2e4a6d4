"""Estimating the unknown wind from the uploaded visits (the paper's future work, Section VI).

The hive knows the parameters it broadcast for sorties ``1..j`` and the visits the
swarm recorded in each; it does not know the wind. :class:`DriftEstimator` fits a
constant drift velocity ``w = (w_x, w_y)`` -- added to eq. (1) in ``k^v``, i.e.
``MacroModel(..., drift=w)`` -- to the uploads by least squares over the flower
cells::

    min_w  sum_j sum_{i in F} (s * mu_V,i(p_j; w) - nu_i^(j))^2

where ``nu^(j)`` is the upload of sortie ``j`` and ``s`` an optional common scale
(solved in closed form at each ``w``) that absorbs the macro model's known overall
bias against the micro model (it under-predicts visits by ~10% at ``l = 4 ft``), so
that the *shape* of the visit maps drives the drift estimate. The 2-variable fit
is a coarse grid followed by a bounded trust-region least-squares polish
(``scipy.optimize.least_squares``), a few dozen macro evaluations per sortie
uploaded. The estimate is a deterministic function of its inputs.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.optimize import least_squares


class DriftEstimator:
    """``estimate(params_list, uploaded_visit_maps) -> (w_x, w_y)``.

    Parameters
    ----------
    scenario : Scenario
        The layout and swarm settings (the wind of the scenario is *not* used).
    scheme : str
        Macro scheme of the fit (default ``"paper"``, as the planner's).
    robots : int
        Swarm size of the uploads (default the scenario's).
    limit : float
        Bound on each drift component, length/s (default 5).
    grid : int
        Points per axis of the starting grid (default 5; 1 = start at zero).
    fit_scale : bool
        Fit the common scale ``s`` (default True).
    max_evaluations : int
        Cap on the least-squares polish's residual evaluations (default 30).
    warm_start : bool
        Start the polish from the previous estimate instead of the grid once there is one
        (default False: every estimate starts from the grid; incremental planning sets it, a
        few dozen macro evaluations less per sortie). The estimate then depends on the
        estimates before it (still deterministic for the same sequence of calls).
    """

    def __init__(self, scenario, *, scheme="paper", robots=None, limit=5.0, grid=5, fit_scale=True,
                 max_evaluations=30, backend="auto", warm_start=False):
        self.scenario = scenario
        self.layout = scenario.layout
        self.scheme = scheme
        self.robots = int(robots or scenario.swarm.robots)
        self.limit = float(limit)
        self.grid = int(grid)
        self.fit_scale = bool(fit_scale)
        self.max_evaluations = int(max_evaluations)
        self.backend = backend
        self.evaluations = 0
        self.warm_start = bool(warm_start)
        self.last_estimate = None
        """The previous estimate (the start of the next one with ``warm_start``)."""
        self.last_info: dict = {}
        self._mask = self.layout.flower_mask
        self._lock = threading.Lock()

    def _model(self, drift, threads=None):
        from .macro import MacroModel

        sw = self.scenario.swarm
        return MacroModel(self.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                          scheme=self.scheme, drift=(float(drift[0]), float(drift[1])), backend=self.backend,
                          threads=threads)

    def predict(self, params_list, drift, threads=None) -> np.ndarray:
        """Macro visits (B, M) of each sortie under ``drift`` (a threaded batch, bit-identical
        to one call per sortie)."""
        model = self._model(drift, threads)
        q = self.layout.num_rows
        plist = [p.for_rows(q) for p in params_list]
        with self._lock:
            self.evaluations += len(plist)
        return model.sortie_visits_batch(plist, self.robots)

    def residuals(self, params_list, uploads, drift, threads=None) -> np.ndarray:
        pred = self.predict(params_list, drift, threads)[:, self._mask].ravel()
        obs = uploads[:, self._mask].ravel()
        s = 1.0
        if self.fit_scale:
            den = float(pred @ pred)
            s = float(pred @ obs) / den if den > 0 else 1.0
        return s * pred - obs

    def estimate(self, params_list, uploaded_visit_maps):
        params_list = list(params_list)
        uploads = np.asarray([np.asarray(u, dtype=float).reshape(-1) for u in uploaded_visit_maps])
        if not params_list or uploads.shape[0] != len(params_list):
            raise ValueError("estimate: need one upload per sortie parameter set (at least one)")
        start = self.evaluations
        norm = max(float(np.sqrt((uploads[:, self._mask] ** 2).sum())), 1.0)
        cache = {}

        def res(w):
            key = (round(float(w[0]), 12), round(float(w[1]), 12))
            if key not in cache:
                cache[key] = self.residuals(params_list, uploads, key) / norm
            return cache[key]

        # coarse grid start (deterministic)
        if self.warm_start and self.last_estimate is not None:
            starts = [tuple(float(x) for x in self.last_estimate)]
        elif self.grid > 1:
            axis = np.linspace(-0.8 * self.limit, 0.8 * self.limit, self.grid)
            starts = [(float(a), float(b)) for a in axis for b in axis]
        else:
            starts = [(0.0, 0.0)]
        # the grid's residuals on every core (one start per thread; each a deterministic function of w)
        import os
        from concurrent.futures import ThreadPoolExecutor
        workers = min(len(starts), os.cpu_count() or 1)
        if workers > 1:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                rs = list(pool.map(lambda w: self.residuals(params_list, uploads, w, threads=1) / norm, starts))
            for w, r in zip(starts, rs):
                cache.setdefault((round(float(w[0]), 12), round(float(w[1]), 12)), r)
        costs = [float(res(w) @ res(w)) for w in starts]
        w0 = np.array(starts[int(np.argmin(costs))])
        fit = least_squares(res, w0, bounds=([-self.limit] * 2, [self.limit] * 2), method="trf",
                            diff_step=1e-3, x_scale=1.0, max_nfev=self.max_evaluations, xtol=1e-4, ftol=1e-8)
        w = (float(fit.x[0]), float(fit.x[1]))
        self.last_estimate = w
        r = res(w)
        self.last_info = {"drift": list(w), "cost": float(r @ r), "grid_best": w0.tolist(),
                          "evaluations": self.evaluations - start, "sorties": len(params_list),
                          "status": int(fit.status)}
        return w
