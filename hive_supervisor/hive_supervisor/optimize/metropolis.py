"""The paper's Metropolis search (Section IV) and its temperature schedules.

Every iteration perturbs ``p_j`` of every sortie (a Gaussian step in bound-scaled
coordinates, reflected into the bounds (20); ``r_v`` moves by one row with some
probability, reflected into (21)), evaluates ``f`` with the macro model (eq. 19)
and accepts by the Metropolis rule at a temperature that follows a configurable
schedule (:func:`temperature`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from .evaluator import Evaluator
from .objective import Objective
from .space import ParamSpace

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
            if (self.time_limit is not None and time.perf_counter() - t_start > self.time_limit) \
                    or evaluator.past_deadline():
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
