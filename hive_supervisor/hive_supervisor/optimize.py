"""Choosing the sortie parameters ``P = [p_1 .. p_beta]`` (Section IV, eqs. 19-21).

The hive maximises ``f1``, ``f2`` or ``f3`` (:mod:`hive_supervisor.metrics`) of the
visits the macro-continuous model predicts, within the bounds (20)-(21) of the
scenario (``r_v`` an integer row). Two optimisers (:data:`OPTIMIZERS`):

* ``metropolis`` -- the paper's method: every iteration perturbs ``p_j`` of every
  sortie (a Gaussian step in bound-scaled coordinates, reflected into the bounds;
  ``r_v`` moves by one row with some probability), evaluates ``f`` with the macro
  model and accepts by the Metropolis rule at a temperature that follows a
  configurable schedule (:class:`Metropolis`).
* ``adjoint`` -- library + combination + gradient refinement (:class:`AdjointSearch`):
  with either accounting the scored visit map is ``V = base + sum_j w_j new_j``, a
  weighted sum of *independent* single-sortie maps (``w_j = 1`` cumulative,
  ``beta - j + 1`` for ``paper-eq17``). So (1) a quasi-random (Sobol) library of
  single-sortie maps is computed in batches; (2) a coordinate-exchange search picks
  the best combination of library maps for the beta slots (pure numpy, no model
  evaluations); (3) block-coordinate refinement: each sortie in turn, the others
  being a fixed background, is refined by L-BFGS-B on a smooth surrogate of the
  metric (:func:`hive_supervisor.gradient.surrogate`, width annealed towards zero
  cycle by cycle) with exact adjoint gradients
  (:class:`hive_supervisor.gradient.SortieAdjoint`), from several starts (its
  current choice and the best-scoring, mutually distinct library entries for that
  slot), with ``r_v +- 1`` tried on each result; every refined map joins the
  library and the combination search re-assigns sorties after each cycle (a form
  of column generation).

Both are budgeted by **macro evaluations** (one = one single-sortie solve of the
macro model; an adjoint gradient costs :data:`hive_supervisor.gradient.GRADIENT_COST`),
never by wall time, and are deterministic for a given seed: a planner derives its
generator from ``np.random.SeedSequence(entropy=seed, spawn_key=(sortie_index,))``,
so a run over ROS 2 and a run in process produce identical parameters.

:class:`Planner` is what :class:`hive_supervisor.strategy.SortieStrategy` calls:
``plan(initial_visits, n_sorties, *, sortie_index, drift) -> list[SortieParams]``,
setting ``last_info = {evaluations, wall_time, trace, best_f, ...}``.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from bee_agent.params import SortieParams

from . import metrics
from .gradient import GRADIENT_COST, SortieAdjoint, continuous_names, params_from_continuous, surrogate

OPTIMIZERS = ("metropolis", "adjoint")

DEFAULT_BUDGET_PER_SORTIE = {"metropolis": 2000, "adjoint": 1000}
"""Default budget of a ``plan`` call, in macro evaluations (single-sortie solves) per
sortie planned: 3000 for the adjoint search on the paper's 3-sortie open-loop cases
(~35-60 s on 2 cores), 1000 for a closed-loop plan of one sortie."""

DEFAULT_BUDGET = {k: 3 * v for k, v in DEFAULT_BUDGET_PER_SORTIE.items()}
"""Default budgets of a 3-sortie plan (the paper's open-loop cases)."""


def default_budget(optimizer: str, n_sorties: int) -> int:
    """Default evaluation budget of one plan of ``n_sorties`` sorties."""
    return int(DEFAULT_BUDGET_PER_SORTIE.get(optimizer, 1000) * max(1, int(n_sorties)))


# ------------------------------------------------------------------------------------
# parameter space
# ------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------
# model evaluations (counted)
# ------------------------------------------------------------------------------------
class Evaluator:
    """Single-sortie macro visits with an evaluation counter (the budget's unit).

    Results are cached by the exact parameter vector, and a cache hit is free.
    """

    def __init__(self, model, n_robots: int, *, shared_k_hov: bool = True, batch_min: int = 12):
        self.model = model
        self.n_robots = int(n_robots)
        self.count = 0
        self.batch_min = int(batch_min)
        self._cache = {}
        self._adjoint = None
        self.shared_k_hov = shared_k_hov

    @staticmethod
    def _key(p: SortieParams):
        return p.to_vector().tobytes()

    def visits(self, params_list) -> np.ndarray:
        params_list = list(params_list)
        out = [None] * len(params_list)
        todo = []
        for k, p in enumerate(params_list):
            hit = self._cache.get(self._key(p))
            if hit is None:
                todo.append(k)
            else:
                out[k] = hit
        if todo:
            plist = [params_list[k] for k in todo]
            if len(plist) >= self.batch_min:
                maps = self.model.sortie_visits_batch(plist, self.n_robots)
            else:
                maps = np.stack([self.model.sortie_visits(p, self.n_robots) for p in plist])
            self.count += len(plist)
            for k, v in zip(todo, maps):
                v = np.asarray(v, dtype=float)
                v.setflags(write=False)
                self._cache[self._key(params_list[k])] = v
                out[k] = v
        return np.stack(out) if out else np.zeros((0, self.model.layout.num_cells))

    @property
    def adjoint(self) -> SortieAdjoint:
        if self._adjoint is None:
            self._adjoint = SortieAdjoint(self.model, self.n_robots, shared_k_hov=self.shared_k_hov)
        return self._adjoint

    def forward(self, p: SortieParams):
        """Forward pass keeping the states for :meth:`backward` (costs one evaluation)."""
        self.count += 1
        v, state = self.adjoint.forward(p)
        v.setflags(write=False)
        self._cache.setdefault(self._key(p), v)
        return v, state

    def backward(self, state, dL_dV):
        """Adjoint pass (costs ``GRADIENT_COST - 1`` evaluations)."""
        self.count += GRADIENT_COST - 1
        return self.adjoint.backward(state, dL_dV)


# ------------------------------------------------------------------------------------
# the objective of n sorties under an accounting
# ------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------
# temperature schedules (Metropolis)
# ------------------------------------------------------------------------------------
DEFAULT_T0 = {"f1": 2e-3, "f2": 4e-3, "f3": 150.0}


def temperature(schedule: dict, k: int, n: int, metric: str) -> float:
    """Temperature at iteration ``k`` of ``n``.

    ``schedule = {"kind": "geometric"|"linear"|"constant"|"log", "t0": .., "t_end": ..}``;
    ``t0`` defaults to :data:`DEFAULT_T0` of the metric, ``t_end`` to ``t0/100``.
    """
    kind = schedule.get("kind", "geometric")
    t0 = float(schedule.get("t0", DEFAULT_T0[metric]))
    t_end = float(schedule.get("t_end", t0 / 100.0))
    frac = k / max(n - 1, 1)
    if kind == "constant":
        return t0
    if kind == "linear":
        return t0 + (t_end - t0) * frac
    if kind == "geometric":
        return t0 * (t_end / t0) ** frac
    if kind == "log":
        return t0 / math.log(math.e + k)
    raise ValueError(f"temperature schedule kind {kind!r}: expected geometric, linear, constant or log")


# ------------------------------------------------------------------------------------
# Metropolis (Section IV)
# ------------------------------------------------------------------------------------
class Metropolis:
    """The paper's Metropolis search: all sorties perturbed every iteration (open loop).

    Options: ``step`` (Gaussian step, fraction of each range, default 0.05),
    ``row_move_prob`` (probability that ``r_v`` of a sortie moves by one row, default
    0.2), ``schedule`` (see :func:`temperature`), ``initial`` ("center" or a list of
    SortieParams), ``time_limit`` (seconds; stops early when exceeded -- for
    same-wall-time comparisons only, it makes the result depend on the machine).
    """

    name = "metropolis"

    def __init__(self, *, step: float = 0.05, row_move_prob: float = 0.2, schedule: dict | None = None,
                 initial="center", time_limit: float | None = None):
        self.time_limit = None if time_limit is None else float(time_limit)
        self.step = float(step)
        self.row_move_prob = float(row_move_prob)
        self.schedule = dict(schedule or {"kind": "geometric"})
        self.initial = initial

    def run(self, space: ParamSpace, evaluator: Evaluator, objective: Objective, budget: int, rng,
            progress=None) -> dict:
        n = objective.n
        if isinstance(self.initial, (list, tuple)):
            states = [space.from_params(p) for p in self.initial[:n]]
            while len(states) < n:
                states.append(space.center())
        else:
            states = [space.center() for _ in range(n)]
        U = np.stack([s[0] for s in states])
        R = np.array([s[1] for s in states], dtype=int)
        start = evaluator.count

        def evaluate(U, R):
            plist = [space.to_params(U[j], R[j]) for j in range(n)]
            maps = evaluator.visits(plist)
            return objective.value(maps), plist, maps

        f, plist, maps = evaluate(U, R)
        best = (f, plist, maps)
        iters = max(0, (int(budget) - n) // n)
        trace = [{"iteration": 0, "evaluations": evaluator.count - start, "f": f, "best": f,
                  "accepted": True, "temperature": None, "y_B": [p.beacon_y for p in plist]}]
        accepted = 0
        t_start = time.perf_counter()
        for k in range(iters):
            if self.time_limit is not None and time.perf_counter() - t_start > self.time_limit:
                iters = k
                break
            T = temperature(self.schedule, k, iters, objective.metric)
            U2 = space.reflect(U + self.step * rng.standard_normal(U.shape))
            moves = rng.random(n) < self.row_move_prob
            steps = rng.choice(np.array([-1, 1]), size=n)
            R2 = np.array([space.reflect_row(R[j] + steps[j]) if moves[j] else R[j] for j in range(n)], dtype=int)
            f2, plist2, maps2 = evaluate(U2, R2)
            u = rng.random()
            ok = f2 >= f or u < math.exp((f2 - f) / T)
            if ok:
                U, R, f, plist, maps = U2, R2, f2, plist2, maps2
                accepted += 1
                if f > best[0]:
                    best = (f, plist, maps)
            trace.append({"iteration": k + 1, "evaluations": evaluator.count - start, "f": f2 if ok else f,
                          "proposed": f2, "best": best[0], "accepted": bool(ok), "temperature": T,
                          "y_B": [p.beacon_y for p in plist]})
            if progress is not None:
                progress(evaluator.count - start, best[0])
        return {"params": best[1], "maps": best[2], "best_f": best[0], "trace": trace,
                "iterations": iters, "acceptance_rate": accepted / max(iters, 1)}


# ------------------------------------------------------------------------------------
# library + combination + adjoint refinement
# ------------------------------------------------------------------------------------
class _Library:
    """Single-sortie parameter sets and their visit maps, appendable without re-stacking."""

    def __init__(self, params, maps):
        maps = np.asarray(maps, dtype=float)
        self.params = list(params)
        self._buf = np.empty((max(2 * len(self.params), 64), maps.shape[1]))
        self._buf[:len(self.params)] = maps
        self._n = len(self.params)

    @property
    def maps(self) -> np.ndarray:
        return self._buf[:self._n]

    def append(self, p, v):
        if self._n == self._buf.shape[0]:
            grown = np.empty((2 * self._n, self._buf.shape[1]))
            grown[:self._n] = self._buf[:self._n]
            self._buf = grown
        self._buf[self._n] = v
        self.params.append(p)
        self._n += 1


class _BudgetExhausted(Exception):
    """Raised inside an objective callback when the evaluation budget is spent."""


class AdjointSearch:
    """Library of single-sortie maps, best combination, then adjoint-gradient refinement.

    ``mode="blocks"`` (default) refines one sortie at a time (block coordinates: the
    other sorties' visits are a fixed background, so each block is a 5-D problem for a
    shared ``k_hov``, ``Q + 4``-D otherwise), by L-BFGS-B from several starts -- the
    current choice and the best-scoring library entries for that slot -- and adds every
    refined map to the library, so that the next combination search can re-assign
    sorties (column generation). ``mode="joint"`` refines all sorties at once.

    Options: ``library_fraction`` (share of the budget spent on the quasi-random library,
    default 0.25), ``restarts`` (combination-search restarts, default 8), ``widths``
    (surrogate widths as fractions of the mean target, annealed one per cycle; default
    (0.1, 0.05, 0.03, 0.02)), ``starts`` (block starts per slot, default 3),
    ``block_iterations`` (L-BFGS-B iterations per start, default 10), ``polish``
    (share of the budget kept for a final joint refinement, default 0: it did not help on V-A),
    ``diverse_starts`` (block starts with distinct beacon positions / ``r_v``, default True),
    ``refine_top`` / ``row_rounds`` (joint mode: combinations refined, rounds of r_v moves).
    """

    name = "adjoint"

    def __init__(self, *, mode: str = "blocks", library_fraction: float = 0.25, restarts: int = 8,
                 refine_top: int = 2, widths=(0.1, 0.05, 0.03, 0.02), row_rounds: int = 2, starts: int = 3,
                 block_iterations: int = 10, polish: float = 0.0, diverse_starts: bool = True, initial=None):
        if mode not in ("blocks", "joint"):
            raise ValueError(f"AdjointSearch mode {mode!r}: expected 'blocks' or 'joint'")
        self.mode = mode
        self.library_fraction = float(library_fraction)
        self.restarts = int(restarts)
        self.refine_top = int(refine_top)
        self.widths = tuple(widths)
        self.row_rounds = int(row_rounds)
        self.starts = int(starts)
        self.block_iterations = int(block_iterations)
        self.polish = float(polish)
        self.diverse_starts = bool(diverse_starts)
        self.initial = initial

    @staticmethod
    def _width(objective, wfrac):
        t = objective.target[objective.target > 0]
        return max(float(wfrac) * (float(np.mean(t)) if t.size else 1.0), 1e-6)

    # ---- library -------------------------------------------------------------------
    @staticmethod
    def library_points(space: ParamSpace, size: int, rng):
        """Quasi-random (scrambled Sobol) sortie parameters covering the box."""
        if size <= 0:
            return []
        sampler = qmc.Sobol(d=space.dim + 1, scramble=True, seed=rng)
        m = int(math.ceil(math.log2(max(size, 2))))
        pts = sampler.random_base2(m)[:size]
        rows = space.rows
        out = []
        for z in pts:
            r = rows[min(int(z[-1] * rows.size), rows.size - 1)]
            out.append((z[:-1], int(r)))
        return out

    # ---- combinations ----------------------------------------------------------------
    @staticmethod
    def _score(objective: Objective, V, width):
        """Exact metric, ties broken by the smooth surrogate (vectorised over rows of V)."""
        mask = objective.target > 0
        return AdjointSearch._score_f(objective.metric, V[..., mask], objective.target[mask], width)

    @staticmethod
    def _score_f(metric, Vf, tf, width):
        """:meth:`_score` on flower cells only (``Vf`` (..., M_F), ``tf`` (M_F,))."""
        if metric == "f2":
            f = np.mean(Vf >= tf, axis=-1)
            s = np.mean(0.5 * (1 + np.tanh(0.5 * (Vf - tf) / width)), axis=-1)
            return f + 1e-3 * s
        ratio = np.minimum(Vf / tf, 1.0)
        if metric == "f1":
            f = np.mean(ratio, axis=-1)
            return f + 1e-3 * f
        return -np.abs(Vf - tf).sum(axis=-1)

    def combine(self, objective: Objective, lib_maps: np.ndarray, rng, width: float, start=None, restarts=None):
        """Coordinate-exchange search for the best ``n``-tuple of library maps (from a
        greedy start, ``start`` if given, and random restarts).

        Returns a list of (score, index tuple), best first, distinct tuples.
        """
        n, L = objective.n, lib_maps.shape[0]
        w = objective.weights
        mask = objective.target > 0
        lib = np.ascontiguousarray(lib_maps[:, mask])
        base = objective.base[mask]
        tf = objective.target[mask]
        metric = objective.metric
        restarts = self.restarts if restarts is None else int(restarts)
        found = {}
        for rep in range(max(1, restarts) + (start is not None)):
            if start is not None and rep == max(1, restarts):
                idx = list(start)
            elif rep == 0:   # greedy
                idx = []
                V = base.copy()
                for j in range(n):
                    sc = self._score_f(metric, V[None, :] + w[j] * lib, tf, width)
                    k = int(np.argmax(sc))
                    idx.append(k)
                    V = V + w[j] * lib[k]
            else:
                idx = list(rng.integers(0, L, size=n))
            for _ in range(20):
                changed = False
                for j in range(n):
                    V_rest = base + sum(w[i] * lib[idx[i]] for i in range(n) if i != j)
                    sc = self._score_f(metric, V_rest[None, :] + w[j] * lib, tf, width)
                    k = int(np.argmax(sc))
                    if k != idx[j] and sc[k] > sc[idx[j]]:
                        idx[j] = k
                        changed = True
                if not changed:
                    break
            V = base + sum(w[i] * lib[idx[i]] for i in range(n))
            key = tuple(idx)
            found[key] = float(self._score_f(metric, V[None, :], tf, width)[0])
        return sorted(((s, k) for k, s in found.items()), reverse=True)

    # ---- gradient refinement ---------------------------------------------------------
    def refine(self, space, evaluator, objective, U, R, budget_end, record):
        """Anneal the surrogate width, L-BFGS-B at each width, discrete r_v moves between."""
        n = objective.n
        U = np.array(U, dtype=float)
        R = np.array(R, dtype=int)
        for round_ in range(max(1, self.row_rounds)):
            for wfrac in self.widths:
                width = self._width(objective, wfrac)
                if evaluator.count + n * GRADIENT_COST > budget_end:
                    return U, R
                U = self._lbfgs(space, evaluator, objective, U, R, width, budget_end, record)
            if round_ + 1 < self.row_rounds or self.row_rounds == 1:
                U, R = self._row_moves(space, evaluator, objective, U, R, budget_end, record)
        return U, R

    def _lbfgs(self, space, evaluator, objective, U, R, width, budget_end, record):
        n, d = U.shape
        scale = space.span
        per_call = n * GRADIENT_COST
        best = {"s": -np.inf, "z": U.ravel().copy()}

        def fun(z):
            if evaluator.count + per_call > budget_end:
                raise _BudgetExhausted
            Z = np.clip(z.reshape(n, d), 0.0, 1.0)
            plist = [space.to_params(Z[j], R[j]) for j in range(n)]
            fwd = [evaluator.forward(p) for p in plist]
            maps = np.stack([v for v, _ in fwd])
            V = objective.total(maps)
            s, dS = surrogate(objective.metric, V, objective.target, width=width)
            grads = [evaluator.backward(fwd[j][1], objective.weights[j] * dS) * scale for j in range(n)]
            del fwd
            record(plist, maps)
            if s > best["s"]:
                best.update(s=s, z=Z.ravel().copy())
            return -s, -np.concatenate(grads)

        maxfun = int((budget_end - evaluator.count) // per_call)
        if maxfun < 2:
            return U
        try:
            minimize(fun, U.ravel(), jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * (n * d),
                     options={"maxfun": maxfun, "maxiter": maxfun, "ftol": 1e-10, "gtol": 1e-9})
        except _BudgetExhausted:
            pass
        return np.clip(best["z"].reshape(n, d), 0.0, 1.0)

    def _row_moves(self, space, evaluator, objective, U, R, budget_end, record):
        """For each sortie, re-choose r_v among all rows (others fixed), by the exact metric."""
        n = objective.n
        rows = space.rows
        R = R.copy()
        for j in range(n):
            if evaluator.count + rows.size > budget_end:
                break
            plist = [space.to_params(U[i], R[i]) for i in range(n)]
            maps = np.array(evaluator.visits(plist))
            cands = [space.to_params(U[j], r) for r in rows]
            cmaps = evaluator.visits(cands)
            V_rest = objective.total(maps) - objective.weights[j] * maps[j]
            width = objective.default_width() if objective.metric != "f3" else 1.0
            s = self._score(objective, V_rest[None, :] + objective.weights[j] * cmaps, width)
            k = int(np.argmax(s))
            if rows[k] != R[j]:
                R[j] = int(rows[k])
            maps[j] = cmaps[k]
            record([space.to_params(U[i], R[i]) for i in range(n)], maps)
        return U, R

    # ---- block coordinates ---------------------------------------------------------
    def _block(self, space, evaluator, objective, V_rest, j, start, width, budget_end):
        """L-BFGS-B on sortie ``j`` alone from ``start = (u, r)``; returns (params, map, u)."""
        w = objective.weights[j]
        u0, r = start
        best = {"s": -np.inf, "p": None, "v": None, "u": None}

        def fun(z):
            if evaluator.count + GRADIENT_COST > budget_end:
                raise _BudgetExhausted
            z = np.clip(z, 0.0, 1.0)
            p = space.to_params(z, r)
            v, st = evaluator.forward(p)
            s, dS = surrogate(objective.metric, V_rest + w * v, objective.target, width=width)
            g = evaluator.backward(st, w * dS) * space.span
            if s > best["s"]:
                best.update(s=s, p=p, v=v, u=z.copy())
            return -s, -g

        try:
            minimize(fun, np.asarray(u0, dtype=float), jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * space.dim,
                     options={"maxiter": self.block_iterations, "maxfun": self.block_iterations + 4,
                              "ftol": 1e-12, "gtol": 1e-10})
        except _BudgetExhausted:
            pass
        if best["p"] is None:
            return None
        return best["p"], best["v"], best["u"]

    def _pick_starts(self, space, lib_params, order):
        """The first ``starts`` entries of ``order``; with ``diverse_starts`` skipping entries
        whose beacon lies within 10% of the box (and same ``r_v``) of one already picked."""
        k = max(1, self.starts)
        if not self.diverse_starts:
            return order[:k]
        picked, keys = [], []
        for i in order:
            u, r = space.from_params(lib_params[i])
            key = (r, u[-2], u[-1])
            if any(r == kr and abs(u[-2] - kx) < 0.1 and abs(u[-1] - ky) < 0.1 for kr, kx, ky in keys):
                continue
            picked.append(i)
            keys.append(key)
            if len(picked) >= k:
                break
        return picked

    def _run_blocks(self, space, evaluator, objective, lib_params, lib_maps, idx, rng, budget_end, record):
        n, w = objective.n, objective.weights
        lib = _Library(lib_params, lib_maps)
        idx = list(idx)
        polish_budget = int(self.polish * (budget_end - evaluator.count)) if n > 1 else 0
        block_end = budget_end - polish_budget
        cycle = 0
        while evaluator.count + 2 * GRADIENT_COST <= block_end:
            width = self._width(objective, self.widths[min(cycle, len(self.widths) - 1)])
            for j in range(n):
                if evaluator.count + 2 * GRADIENT_COST > block_end:
                    break
                maps = lib.maps[idx]
                V_rest = objective.total(maps) - w[j] * maps[j]
                sc = self._score(objective, V_rest[None, :] + w[j] * lib.maps, width)
                order = [idx[j]] + [int(k) for k in np.argsort(-sc, kind="stable") if int(k) != idx[j]]
                starts = self._pick_starts(space, lib.params, order)
                for k in starts:
                    out = self._block(space, evaluator, objective, V_rest, j, space.from_params(lib.params[k]),
                                      width, block_end)
                    if out is None:
                        break
                    p, v, _ = out
                    lib.append(p, v)
                    # the neighbouring rows of the refined sortie (cheap discrete moves)
                    for dr in (-1, 1):
                        r2 = p.switch_row + dr
                        if space.r_lo <= r2 <= space.r_hi and evaluator.count + 1 <= block_end:
                            u2, _ = space.from_params(p)
                            p2 = space.to_params(u2, r2)
                            lib.append(p2, evaluator.visits([p2])[0])
                sc = self._score(objective, V_rest[None, :] + w[j] * lib.maps, width)
                k = int(np.argmax(sc))
                if sc[k] > sc[idx[j]]:
                    idx[j] = k
                record([lib.params[i] for i in idx], lib.maps[idx])
            # re-assign sorties over the enlarged library (no model evaluations)
            combos = self.combine(objective, lib.maps, rng, width, start=idx)
            if combos and combos[0][0] > float(self._score(objective, objective.total(lib.maps[idx])[None, :],
                                                           width)[0]):
                idx = list(combos[0][1])
            record([lib.params[i] for i in idx], lib.maps[idx])
            cycle += 1
        lib_params = lib.params
        if polish_budget > 0 and evaluator.count + n * GRADIENT_COST * 2 <= budget_end:
            U = np.stack([space.from_params(lib_params[i])[0] for i in idx])
            R = np.array([lib_params[i].switch_row for i in idx], dtype=int)
            width = self._width(objective, self.widths[-1])
            record.stage = "polish"
            self._lbfgs(space, evaluator, objective, U, R, width, budget_end, record)

    # ---- driver ----------------------------------------------------------------------
    def run(self, space: ParamSpace, evaluator: Evaluator, objective: Objective, budget: int, rng,
            progress=None, library_rng=None) -> dict:
        n = objective.n
        start = evaluator.count
        budget_end = start + int(budget)
        trace = []
        best = {"f": -np.inf, "params": None, "maps": None}

        def record(plist, maps, stage=None):
            f = objective.value(maps)
            if f > best["f"]:
                best.update(f=f, params=list(plist), maps=np.array(maps))
            trace.append({"evaluations": evaluator.count - start, "f": f, "best": best["f"],
                          "stage": stage or record.stage, "y_B": [p.beacon_y for p in plist]})
            if progress is not None:
                progress(evaluator.count - start, best["f"])

        record.stage = "library"
        lib_size = max(2 * n, int(self.library_fraction * budget))
        pts = self.library_points(space, lib_size, library_rng if library_rng is not None else rng)
        lib_params = [space.to_params(u, r) for u, r in pts]
        if self.initial:
            lib_params = [p.for_rows(space.num_rows) for p in self.initial] + lib_params
        lib_maps = []
        chunk = 64
        for k in range(0, len(lib_params), chunk):
            lib_maps.append(evaluator.visits(lib_params[k:k + chunk]))
            if progress is not None:
                progress(evaluator.count - start, best["f"])
        lib_maps = np.concatenate(lib_maps)
        record.stage = "combination"
        width0 = self._width(objective, self.widths[0])
        combos = self.combine(objective, lib_maps, rng, width0)
        record([lib_params[i] for i in combos[0][1]], lib_maps[list(combos[0][1])])
        record.stage = "adjoint"
        if self.mode == "blocks":
            self._run_blocks(space, evaluator, objective, lib_params, lib_maps, combos[0][1], rng, budget_end, record)
        else:
            tops = combos[:max(1, self.refine_top)]
            remaining = budget_end - evaluator.count
            for t, (s, idx) in enumerate(tops):
                share_end = evaluator.count + remaining // len(tops) if t < len(tops) - 1 else budget_end
                U = np.stack([space.from_params(lib_params[i])[0] for i in idx])
                R = np.array([lib_params[i].switch_row for i in idx], dtype=int)
                self.refine(space, evaluator, objective, U, R, share_end, record)
        return {"params": best["params"], "maps": best["maps"], "best_f": best["f"], "trace": trace,
                "library_size": len(lib_params), "combination_f": float(objective.value(lib_maps[list(combos[0][1])])),
                "mode": self.mode}


# ------------------------------------------------------------------------------------
# the planner the strategies call
# ------------------------------------------------------------------------------------
def make_optimizer(name: str, **options):
    if name == "metropolis":
        return Metropolis(**options)
    if name == "adjoint":
        return AdjointSearch(**options)
    raise ValueError(f"optimizer: expected one of {', '.join(OPTIMIZERS)}, got {name!r}")


def sortie_rng(seed: int, sortie_index: int) -> np.random.Generator:
    """The optimiser's generator for the plan made before sortie ``sortie_index``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(int(sortie_index),)))


class Planner:
    """Plans sorties with the macro model (``plan`` as :class:`SortieStrategy` expects).

    Parameters
    ----------
    scenario : Scenario
    optimizer : str or optimiser object (``metropolis``, ``adjoint``)
    budget : macro evaluations per ``plan`` call (default :func:`default_budget`: per sortie planned)
    seed : int
    scheme, accounting : the macro scheme and the multi-sortie accounting
    metric : default the scenario's objective metric
    robots : default the scenario's N
    optimizer_options : passed to the optimiser's constructor
    progress : optional callable(evaluations_used, best_f) (never affects results)
    target_margin : plan against the targets raised by this fraction (default 0: the
        scenario's targets; e.g. 0.08 buys robustness to the macro/micro mismatch and the
        within-row spread that f3, an L1 objective, otherwise splits half below target)
    """

    def __init__(self, scenario, *, optimizer="adjoint", budget=None, seed=0, scheme="paper",
                 accounting="cumulative", metric=None, robots=None, optimizer_options=None, progress=None,
                 integrator="euler", backend="auto", target_margin=0.0):
        self.scenario = scenario
        self.target_margin = float(target_margin)
        self.layout = scenario.layout
        self.space = ParamSpace(scenario)
        if isinstance(optimizer, str):
            self.optimizer = make_optimizer(optimizer, **(optimizer_options or {}))
        else:
            self.optimizer = optimizer
        self.optimizer_name = getattr(self.optimizer, "name", str(optimizer))
        self.budget = None if budget is None else int(budget)
        self.seed = int(seed)
        self.scheme = scheme
        self.accounting = accounting
        self.metric = metric or scenario.objective.metric
        self.robots = int(robots or scenario.swarm.robots)
        self.integrator = integrator
        self.backend = backend
        self.progress = progress
        self.last_info: dict = {}
        self._models = {}
        self.total_evaluations = 0

    def budget_for(self, n_sorties: int) -> int:
        """The evaluation budget of a plan of ``n_sorties`` sorties."""
        return self.budget if self.budget is not None else default_budget(self.optimizer_name, n_sorties)

    def model(self, drift=None):
        """The macro model the hive plans with (cached per drift)."""
        from .macro import MacroModel

        key = (0.0, 0.0) if drift is None else (float(drift[0]), float(drift[1]))
        if key not in self._models:
            sw = self.scenario.swarm
            self._models[key] = MacroModel(self.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration,
                                           dt=sw.dt, scheme=self.scheme, integrator=self.integrator,
                                           drift=key, backend=self.backend)
        return self._models[key]

    def predict(self, params, drift=None) -> np.ndarray:
        """Macro prediction of one sortie's visits (the strategy's ``predictor``)."""
        return self.model(drift).sortie_visits(params.for_rows(self.layout.num_rows), self.robots)

    def plan(self, initial_visits, n_sorties, *, sortie_index=1, drift=None) -> list:
        t0 = time.perf_counter()
        rng = sortie_rng(self.seed, sortie_index)
        model = self.model(drift)
        evaluator = Evaluator(model, self.robots, shared_k_hov=self.space.shared_k_hov)
        objective = Objective(self.layout, self.metric, self.accounting, n_sorties, initial_visits,
                              target_scale=1.0 + self.target_margin)
        kwargs = {}
        if isinstance(self.optimizer, AdjointSearch):
            kwargs["library_rng"] = np.random.default_rng(
                np.random.SeedSequence(entropy=self.seed, spawn_key=(int(sortie_index), 1)))
        budget = self.budget_for(n_sorties)
        res = self.optimizer.run(self.space, evaluator, objective, budget, rng, progress=self.progress,
                                 **kwargs)
        params = [p.for_rows(self.layout.num_rows) for p in res["params"]]
        for p in params:
            p.check(num_rows=self.layout.num_rows, bounds=self.scenario.bounds, dt=self.scenario.swarm.dt)
        maps = evaluator.visits(params)
        self.total_evaluations += evaluator.count
        info = {k: v for k, v in res.items() if k not in ("params", "maps")}
        info.update(optimizer=self.optimizer_name, evaluations=evaluator.count, budget=budget,
                    wall_time=time.perf_counter() - t0, seed=self.seed, sortie_index=int(sortie_index),
                    n_sorties=int(n_sorties), drift=None if drift is None else [float(drift[0]), float(drift[1])],
                    metric=self.metric, accounting=self.accounting, scheme=self.scheme,
                    target_margin=self.target_margin,
                    best_f=float(metrics.metric(self.metric, objective.total(maps), objective.true_target)),
                    planned_f=float(objective.value(maps)), predicted_metrics=objective.all_metrics(maps))
        self.last_info = info
        self.last_maps = maps
        return params
