"""Library + combination + adjoint-gradient refinement: the ``adjoint`` optimiser.

(1) a quasi-random (Sobol) library of single-sortie maps is computed in batches;
(2) a coordinate-exchange search picks the best combination of library maps for the
beta slots (pure numpy, no model evaluations) -- both in
:mod:`hive_supervisor.optimize.library`; (3) block-coordinate refinement: each
sortie in turn, the others being a fixed background, is refined by L-BFGS-B on a
smooth surrogate of the metric (:func:`hive_supervisor.gradient.surrogate`, width
annealed towards zero cycle by cycle) with exact adjoint gradients
(:class:`hive_supervisor.gradient.SortieAdjoint`) of the Euler recursion of eq.
(13), from several starts (its current choice and the best-scoring, mutually
distinct library entries for that slot), with ``r_v +- 1`` tried on each result
(eq. 21 has no gradient); every refined map joins the library and the combination
search re-assigns sorties after each cycle (a form of column generation).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from ..gradient import GRADIENT_COST, surrogate
from .evaluator import Evaluator
from .library import SortieLibrary, combine, library_points, score
from .objective import Objective
from .space import ParamSpace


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
    library_points = staticmethod(library_points)

    # ---- combinations ----------------------------------------------------------------
    def combine(self, objective: Objective, lib_maps: np.ndarray, rng, width: float, start=None, restarts=None):
        """:func:`hive_supervisor.optimize.library.combine` with this search's ``restarts``
        (unless given): a list of (score, index tuple), best first."""
        return combine(objective, lib_maps, rng, width, start=start,
                       restarts=self.restarts if restarts is None else restarts)

    # ---- gradient refinement ---------------------------------------------------------
    def refine(self, space, evaluator, objective, U, R, budget_end, record):
        """Anneal the surrogate width, L-BFGS-B at each width, discrete r_v moves between."""
        n = objective.n
        U = np.array(U, dtype=float)
        R = np.array(R, dtype=int)
        for round_ in range(max(1, self.row_rounds)):
            for wfrac in self.widths:
                width = self._width(objective, wfrac)
                if evaluator.spent(n * GRADIENT_COST, budget_end):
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
            if evaluator.spent(per_call, budget_end):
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
            if evaluator.spent(rows.size, budget_end):
                break
            plist = [space.to_params(U[i], R[i]) for i in range(n)]
            maps = np.array(evaluator.visits(plist))
            cands = [space.to_params(U[j], r) for r in rows]
            cmaps = evaluator.visits(cands)
            V_rest = objective.total(maps) - objective.weights[j] * maps[j]
            width = objective.default_width() if objective.metric != "f3" else 1.0
            s = score(objective, V_rest[None, :] + objective.weights[j] * cmaps, width)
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
            if evaluator.spent(GRADIENT_COST, budget_end):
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

    @staticmethod
    def _keep(lib, p, v, idx, j, record):
        """Add a refined map to the working library; when the library is full (``max_maps``)
        it is not kept, but the plan with it in slot ``j`` is still scored (best so far)."""
        if not lib.append(p, v):
            plist = [lib.params[i] for i in idx]
            maps = np.array(lib.maps[idx])
            plist[j], maps[j] = p, v
            record(plist, maps)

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

    def _run_blocks(self, space, evaluator, objective, lib_params, lib_maps, idx, rng, budget_end, record,
                    max_maps=None):
        n, w = objective.n, objective.weights
        lib = SortieLibrary(lib_params, lib_maps, max_maps=max_maps)
        idx = list(idx)
        polish_budget = int(self.polish * (budget_end - evaluator.count)) if n > 1 else 0
        block_end = budget_end - polish_budget
        cycle = 0
        while not evaluator.spent(2 * GRADIENT_COST, block_end):
            width = self._width(objective, self.widths[min(cycle, len(self.widths) - 1)])
            for j in range(n):
                if evaluator.spent(2 * GRADIENT_COST, block_end):
                    break
                maps = lib.maps[idx]
                V_rest = objective.total(maps) - w[j] * maps[j]
                sc = score(objective, V_rest[None, :] + w[j] * lib.maps, width)
                order = [idx[j]] + [int(k) for k in np.argsort(-sc, kind="stable") if int(k) != idx[j]]
                starts = self._pick_starts(space, lib.params, order)
                for k in starts:
                    out = self._block(space, evaluator, objective, V_rest, j, space.from_params(lib.params[k]),
                                      width, block_end)
                    if out is None:
                        break
                    p, v, _ = out
                    self._keep(lib, p, v, idx, j, record)
                    # the neighbouring rows of the refined sortie (cheap discrete moves)
                    for dr in (-1, 1):
                        r2 = p.switch_row + dr
                        if space.r_lo <= r2 <= space.r_hi and not evaluator.spent(1, block_end):
                            u2, _ = space.from_params(p)
                            p2 = space.to_params(u2, r2)
                            self._keep(lib, p2, evaluator.visits([p2])[0], idx, j, record)
                sc = score(objective, V_rest[None, :] + w[j] * lib.maps, width)
                k = int(np.argmax(sc))
                if sc[k] > sc[idx[j]]:
                    idx[j] = k
                record([lib.params[i] for i in idx], lib.maps[idx])
            # re-assign sorties over the enlarged library (no model evaluations)
            combos = self.combine(objective, lib.maps, rng, width, start=idx)
            if combos and combos[0][0] > float(score(objective, objective.total(lib.maps[idx])[None, :],
                                                           width)[0]):
                idx = list(combos[0][1])
            record([lib.params[i] for i in idx], lib.maps[idx])
            cycle += 1
        self._last_library = lib
        lib_params = lib.params
        if polish_budget > 0 and not evaluator.spent(n * GRADIENT_COST * 2, budget_end):
            U = np.stack([space.from_params(lib_params[i])[0] for i in idx])
            R = np.array([lib_params[i].switch_row for i in idx], dtype=int)
            width = self._width(objective, self.widths[-1])
            record.stage = "polish"
            self._lbfgs(space, evaluator, objective, U, R, width, budget_end, record)

    # ---- driver ----------------------------------------------------------------------
    @staticmethod
    def _compute_library(params, evaluator, progress, start, best, first):
        """Maps of ``params`` in batches of 64 (16 under a time limit); stops at the evaluator's
        ``library_deadline`` (the library's share of the time limit; after one batch when
        ``first``, so that a plan always has a library). Returns (params done, maps)."""
        maps = []
        chunk = 64 if evaluator.deadline is None else 16
        done = 0
        for k in range(0, len(params), chunk):
            if (k > 0 or not first) and evaluator.past_deadline(evaluator.library_deadline):
                break
            maps.append(evaluator.visits(params[k:k + chunk]))
            done = min(k + chunk, len(params))
            if progress is not None:
                progress(evaluator.count - start, best["f"])
        m = evaluator.model.layout.num_cells
        return list(params[:done]), (np.concatenate(maps) if maps else np.zeros((0, m)))

    def run(self, space: ParamSpace, evaluator: Evaluator, objective: Objective, budget: int, rng,
            progress=None, library_rng=None, library=None, warm=None, initial=None, charge_library=True,
            max_maps=None) -> dict:
        """Plan ``objective.n`` sorties within ``budget`` evaluations (and the evaluator's
        time limit, if set). ``library`` = (params, maps): a quasi-random library computed
        before with the same space, model and ``library_rng`` stream (its evaluations are
        charged to the budget as if recomputed, so the refinement gets the same share);
        ``warm`` = (params, maps): entries added to the library for free (the refined maps
        of earlier plans with the same model); ``initial``: parameter sets prepended to the
        library and evaluated (default the ``initial`` option). The result's ``library``
        holds the quasi-random library and ``refined`` the entries the search added.

        ``charge_library=False`` (incremental planning): a given ``library`` is used as it is
        (neither charged to the budget nor completed), so ``budget`` is all refinement.
        ``max_maps`` bounds the maps a plan holds (the quasi-random library is cut to it, and
        the working library of the refinement stops growing there; default None: the budget
        alone bounds them)."""
        n = objective.n
        start = evaluator.count
        budget_end = start + int(budget)
        initial = self.initial if initial is None else initial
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
        if max_maps is not None:
            lib_size = max(1, min(lib_size, int(max_maps)))
        if library is not None and not charge_library:
            base_params, base_maps = list(library[0]), np.asarray(library[1])
        elif library is not None:
            base_params, base_maps = list(library[0]), np.asarray(library[1])
            budget_end -= len(base_params)
            if len(base_params) < lib_size:      # a library cut by a time limit: compute the rest
                pts = self.library_points(space, lib_size, library_rng if library_rng is not None else rng)
                rest = [space.to_params(u, r) for u, r in pts[len(base_params):]]
                more_p, more_m = self._compute_library(rest, evaluator, progress, start, best, first=False)
                base_params += more_p
                base_maps = np.concatenate([base_maps] + ([more_m] if len(more_p) else []))
        else:
            pts = self.library_points(space, lib_size, library_rng if library_rng is not None else rng)
            base_params, base_maps = self._compute_library([space.to_params(u, r) for u, r in pts], evaluator,
                                                           progress, start, best, first=True)
        lib_params, lib_maps = list(base_params), base_maps
        if initial:
            init = [p.for_rows(space.num_rows) for p in initial]
            lib_params = init + lib_params
            lib_maps = np.concatenate([evaluator.visits(init), lib_maps])
        if warm is not None and len(warm[0]):
            lib_params = lib_params + list(warm[0])
            lib_maps = np.concatenate([lib_maps, np.asarray(warm[1])])
        n_start = len(lib_params)
        self._last_library = None
        record.stage = "combination"
        width0 = self._width(objective, self.widths[0])
        combos = self.combine(objective, lib_maps, rng, width0)
        record([lib_params[i] for i in combos[0][1]], lib_maps[list(combos[0][1])])
        record.stage = "adjoint"
        if self.mode == "blocks":
            self._run_blocks(space, evaluator, objective, lib_params, lib_maps, combos[0][1], rng, budget_end, record,
                             max_maps=max_maps)
        else:
            tops = combos[:max(1, self.refine_top)]
            remaining = budget_end - evaluator.count
            for t, (s, idx) in enumerate(tops):
                share_end = evaluator.count + remaining // len(tops) if t < len(tops) - 1 else budget_end
                U = np.stack([space.from_params(lib_params[i])[0] for i in idx])
                R = np.array([lib_params[i].switch_row for i in idx], dtype=int)
                self.refine(space, evaluator, objective, U, R, share_end, record)
        lib = self._last_library
        refined = (lib.params[n_start:], lib.maps[n_start:].copy()) if lib is not None else ([], None)
        return {"params": best["params"], "maps": best["maps"], "best_f": best["f"], "trace": trace,
                "library": (base_params, base_maps), "refined": refined,
                "library_size": len(lib_params), "combination_f": float(objective.value(lib_maps[list(combos[0][1])])),
                "mode": self.mode}
