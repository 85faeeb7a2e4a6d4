"""Evaluate a list of per-sortie parameters under the macro or the micro model.

This is offline tooling (used by ``pollinate evaluate/compare/optimize``): the one
place besides :mod:`hive_supervisor.offline` where the hive's code calls the swarm
simulator, to validate parameters in the micro model as the paper does (30 runs).

Conventions of the returned dictionaries:

* ``per_sortie_visits`` -- beta maps (M,), the visits made *during* each sortie;
* ``visits`` -- the cumulative visits after the last sortie (M,);
* ``objective_visits`` -- the map the metrics score under the chosen accounting;
* ``f1``, ``f2``, ``f3``, ``cultivar_mean_visits`` -- computed on ``objective_visits``
  (for the micro model: on the mean over the runs, as the paper averages 30 runs);
* micro only: ``per_run`` -- each metric's mean and standard deviation over the runs.
"""

from __future__ import annotations

import os
import time

import numpy as np

from . import metrics


def _result(layout, per_sortie, accounting):
    per_sortie = np.asarray(per_sortie, dtype=float)
    obj = metrics.objective_visits(per_sortie, accounting)
    out = metrics.summary(obj, layout)
    out["accounting"] = accounting
    out["visits"] = per_sortie.sum(axis=0)
    out["objective_visits"] = obj
    out["per_sortie_visits"] = per_sortie
    out["per_sortie_total_visits"] = per_sortie.sum(axis=1).tolist()
    return out


def evaluate_macro(scenario, params, *, scheme="paper", integrator="euler", accounting="cumulative",
                   robots=None, drift=(0.0, 0.0)) -> dict:
    """Expected visits of each sortie (macro-continuous model, eq. 19) and the metrics."""
    from .macro import MacroModel

    sw = scenario.swarm
    n = robots or sw.robots
    model = MacroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       scheme=scheme, integrator=integrator, drift=drift)
    t0 = time.perf_counter()
    per_sortie = model.sortie_visits_batch(list(params), n)
    out = _result(scenario.layout, per_sortie, accounting)
    out.update(model="macro", scheme=scheme, integrator=integrator, robots=n, wall_time=time.perf_counter() - t0)
    return out


def evaluate_micro(scenario, params, *, runs=30, seed=0, accounting="cumulative", robots=None, wind="scenario",
                   boundary="unbounded", backend="auto", threads=None) -> dict:
    """Mean over ``runs`` independent micro-model runs of each sortie, and the metrics.

    ``wind="scenario"`` uses the scenario's wind (none if it has none); otherwise a
    pair ``(w_x, w_y)`` or None. Run ``r`` of sortie ``j`` uses the random stream
    ``(seed, j, r, shard 0)``. The runs are flown on ``threads`` threads (default: the
    number of CPU cores; see :meth:`swarm_sim.micro.MicroModel.run_many`), which does
    not change the result.
    """
    from swarm_sim.micro import MicroModel

    sw = scenario.swarm
    n = robots or sw.robots
    w = scenario.wind if wind == "scenario" else wind
    w = (0.0, 0.0) if w is None else (float(w[0]), float(w[1]))
    model = MicroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       wind=w, boundary=boundary, backend=backend)
    t0 = time.perf_counter()
    threads = (os.cpu_count() or 1) if threads is None else int(threads)
    per_run = np.stack([model.run_many(p, n, runs, seed=seed, sortie_index=j, threads=threads)
                        for j, p in enumerate(params, start=1)], axis=1)      # (runs, beta, M)
    out = score_micro_runs(scenario.layout, per_run, accounting)
    out.update(model="micro", runs=runs, seed=seed, robots=n, wind=list(w), boundary=boundary,
               wall_time=time.perf_counter() - t0)
    return out


def score_micro_runs(layout, per_run, accounting="cumulative") -> dict:
    """Metrics of micro runs ``per_run`` (runs, beta, M): on the mean map, and per run."""
    out = _result(layout, per_run.mean(axis=0), accounting)
    run_obj = metrics.objective_visits(per_run, accounting)                   # (runs, M)
    target = layout.target_visits_per_cell
    out["per_run"] = {}
    for name in metrics.METRICS:
        vals = np.asarray(metrics.metric(name, run_obj, target), dtype=float)
        out["per_run"][name] = {"mean": float(vals.mean()),
                                "sd": float(vals.std(ddof=1)) if len(per_run) > 1 else 0.0}
    out["_per_run_visits"] = per_run
    return out


def jsonable(result: dict) -> dict:
    """The result with arrays as lists and private keys dropped (for ``--json``)."""
    out = {}
    for k, v in result.items():
        if k.startswith("_"):
            continue
        out[k] = v.tolist() if isinstance(v, np.ndarray) else v
    return out
