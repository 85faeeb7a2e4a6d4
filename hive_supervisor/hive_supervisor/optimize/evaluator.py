"""Counted evaluations of the macro model, the unit of every optimiser's budget.

One *evaluation* is one single-sortie solve of the macro model (eq. 13 integrated
over ``t_s``, giving ``mu_V(p, t_s)`` of eq. 19); an adjoint gradient
(:class:`hive_supervisor.gradient.SortieAdjoint`) costs
:data:`hive_supervisor.gradient.GRADIENT_COST` evaluations. Budgets are counted in
evaluations, never in wall time, so that results do not depend on the machine.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from bee_agent.params import SortieParams

from ..gradient import GRADIENT_COST, SortieAdjoint


CACHE_BYTES = 256 * 2 ** 20
"""Default memory limit of an :class:`Evaluator`'s cache of visit maps (bytes)."""


class Evaluator:
    """Single-sortie macro visits with an evaluation counter (the budget's unit).

    Results are cached by the exact parameter vector, and a cache hit is free. The cache is
    bounded (least recently used maps dropped first) to ``cache_bytes`` of visit maps
    (default :data:`CACHE_BYTES`, 256 MiB: 38,000 maps at the paper's field, more than any
    default budget, so nothing is dropped there; 380 at the 100x field); a dropped map
    that is asked for again is recomputed and counted again.
    Two or more uncached sets are solved by :meth:`MacroModel.sortie_visits_batch`
    (threaded single-set calls, bit-identical to one call each), fewer one at a time.
    """

    def __init__(self, model, n_robots: int, *, shared_k_hov: bool = True, batch_min: int = 2,
                 cache_bytes: int = None):
        self.model = model
        self.n_robots = int(n_robots)
        self.count = 0
        self.batch_min = int(batch_min)
        self.cache_bytes = int(CACHE_BYTES if cache_bytes is None else cache_bytes)
        self.cache_entries = max(1, self.cache_bytes // (8 * max(1, model.layout.num_cells)))
        """Most visit maps the cache holds (``cache_bytes`` / bytes per map)."""
        self._cache = OrderedDict()
        self._adjoint = None
        self.shared_k_hov = shared_k_hov
        self.deadline = None
        self._t0 = time.perf_counter()
        self.time_limited = False
        """Set once the time limit stopped something (the library or the search)."""
        """``time.perf_counter()`` value after which :meth:`spent` reports the budget spent
        (a planning time limit; ``None``: evaluations only)."""
        self.library_deadline = None
        """When the quasi-random library stops growing under a time limit (the library's
        share of it; ``None``: :attr:`deadline`)."""

    def past_deadline(self, deadline=None) -> bool:
        """True once the planning time limit (:attr:`deadline`, or ``deadline`` if given) has passed."""
        d = self.deadline if deadline is None else deadline
        if d is not None and time.perf_counter() >= d:
            self.time_limited = True
            return True
        return False

    def spent(self, cost, budget_end) -> bool:
        """Whether ``cost`` more evaluations would pass ``budget_end``, or would end after the
        time limit at the mean time per evaluation so far (the optimisers then stop and
        return their best so far)."""
        if self.count + cost > budget_end:
            return True
        if self.deadline is None:
            return False
        now = time.perf_counter()
        per_eval = (now - self._t0) / self.count if self.count else 0.0
        if now + cost * per_eval >= self.deadline:
            self.time_limited = True
            return True
        return False

    @staticmethod
    def _key(p: SortieParams):
        return p.to_vector().tobytes()

    def visits(self, params_list) -> np.ndarray:
        params_list = list(params_list)
        out = [None] * len(params_list)
        todo = []
        for k, p in enumerate(params_list):
            key = self._key(p)
            hit = self._cache.get(key)
            if hit is None:
                todo.append(k)
            else:
                self._cache.move_to_end(key)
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
                self._remember(self._key(params_list[k]), v)
                out[k] = v
        return np.stack(out) if out else np.zeros((0, self.model.layout.num_cells))

    def _remember(self, key, v):
        self._cache[key] = v
        self._cache.move_to_end(key)
        while len(self._cache) > self.cache_entries:
            self._cache.popitem(last=False)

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
        key = self._key(p)
        if key not in self._cache:
            self._remember(key, v)
        return v, state

    def backward(self, state, dL_dV):
        """Adjoint pass (costs ``GRADIENT_COST - 1`` evaluations)."""
        self.count += GRADIENT_COST - 1
        return self.adjoint.backward(state, dL_dV)
