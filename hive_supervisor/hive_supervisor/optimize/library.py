"""The single-sortie library and the combination search of the adjoint optimiser.

With either accounting the scored visit map is ``V = base + sum_j w_j new_j``
(:class:`hive_supervisor.optimize.objective.Objective`), a weighted sum of
*independent* single-sortie maps. So (1) a quasi-random (scrambled Sobol) library of
single-sortie maps covering the box of eqs. (20)-(21) is computed in batches
(:func:`library_points`); (2) a coordinate-exchange search picks the best
combination of library maps for the ``beta`` slots (:func:`combine`: pure numpy, no
model evaluations), scoring candidate totals with the exact metric
(:func:`score`; for ``f2`` with a surrogate tie-break). The gradient refinement
(:class:`hive_supervisor.optimize.adjoint_search.AdjointSearch`) adds every refined
map to the :class:`SortieLibrary` and re-runs the combination search (a form of
column generation).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import qmc

from .objective import Objective
from .space import ParamSpace


class SortieLibrary:
    """Single-sortie parameter sets and their visit maps, appendable without re-stacking.

    ``max_maps`` (default None: unbounded) bounds the maps held: the buffer never grows past
    it and :meth:`append` refuses (returns False) once it is full."""

    def __init__(self, params, maps, max_maps=None):
        maps = np.asarray(maps, dtype=float)
        self.params = list(params)
        self.max_maps = None if max_maps is None else max(int(max_maps), len(self.params))
        cap = max(2 * len(self.params), 64)
        if self.max_maps is not None:
            cap = max(1, min(cap, self.max_maps))
        self._buf = np.empty((cap, maps.shape[1]))
        self._buf[:len(self.params)] = maps
        self._n = len(self.params)

    @property
    def maps(self) -> np.ndarray:
        """The visit maps (L, M) of the :attr:`params` so far (a view)."""
        return self._buf[:self._n]

    @property
    def nbytes(self) -> int:
        """Bytes of the map buffer (at most ``max_maps`` maps)."""
        return int(self._buf.nbytes)

    def append(self, p, v) -> bool:
        """Add parameter set ``p`` and its visit map ``v`` (M,); False (nothing added) when
        the library holds ``max_maps`` maps already."""
        if self.max_maps is not None and self._n >= self.max_maps:
            return False
        if self._n == self._buf.shape[0]:
            size = 2 * self._n if self.max_maps is None else min(2 * self._n, self.max_maps)
            grown = np.empty((size, self._buf.shape[1]))
            grown[:self._n] = self._buf[:self._n]
            self._buf = grown
        self._buf[self._n] = v
        self.params.append(p)
        self._n += 1
        return True


def library_points(space: ParamSpace, size: int, rng):
    """Quasi-random (scrambled Sobol) sortie parameters ``(u, r_v)`` covering the box."""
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


def score(objective: Objective, V, width):
    """Score of candidate totals ``V`` (vectorised over rows): the exact metric; for ``f2``
    (a count, hence full of ties) plus ``1e-3`` times its smooth surrogate (the mean
    sigmoid of ``(V - t) / width``) to break ties. ``f1`` and ``f3`` are scored exactly."""
    mask = objective.target > 0
    return score_on_flowers(objective.metric, V[..., mask], objective.target[mask], width)


def score_on_flowers(metric, Vf, tf, width):
    """:func:`score` on flower cells only (``Vf`` (..., M_F), ``tf`` (M_F,))."""
    if metric == "f2":
        f = np.mean(Vf >= tf, axis=-1)
        s = np.mean(0.5 * (1 + np.tanh(0.5 * (Vf - tf) / width)), axis=-1)
        return f + 1e-3 * s
    if metric == "f1":
        return np.mean(np.minimum(Vf / tf, 1.0), axis=-1)
    return -np.abs(Vf - tf).sum(axis=-1)


def combine(objective: Objective, lib_maps: np.ndarray, rng, width: float, *, restarts: int, start=None):
    """Coordinate-exchange search for the best ``n``-tuple of library maps (from a
    greedy start, ``start`` if given, and ``restarts`` random restarts).

    Returns a list of (score, index tuple), best first, distinct tuples.
    """
    n, L = objective.n, lib_maps.shape[0]
    w = objective.weights
    mask = objective.target > 0
    lib = np.ascontiguousarray(lib_maps[:, mask])
    base = objective.base[mask]
    tf = objective.target[mask]
    metric = objective.metric
    restarts = int(restarts)
    found = {}
    for rep in range(max(1, restarts) + (start is not None)):
        if start is not None and rep == max(1, restarts):
            idx = list(start)
        elif rep == 0:   # greedy
            idx = []
            V = base.copy()
            for j in range(n):
                sc = score_on_flowers(metric, V[None, :] + w[j] * lib, tf, width)
                k = int(np.argmax(sc))
                idx.append(k)
                V = V + w[j] * lib[k]
        else:
            idx = list(rng.integers(0, L, size=n))
        for _ in range(20):
            changed = False
            for j in range(n):
                V_rest = base + sum(w[i] * lib[idx[i]] for i in range(n) if i != j)
                sc = score_on_flowers(metric, V_rest[None, :] + w[j] * lib, tf, width)
                k = int(np.argmax(sc))
                if k != idx[j] and sc[k] > sc[idx[j]]:
                    idx[j] = k
                    changed = True
            if not changed:
                break
        V = base + sum(w[i] * lib[idx[i]] for i in range(n))
        key = tuple(idx)
        found[key] = float(score_on_flowers(metric, V[None, :], tf, width)[0])
    return sorted(((s, k) for k, s in found.items()), reverse=True)
