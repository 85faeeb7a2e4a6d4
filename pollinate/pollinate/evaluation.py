"""Validate per-sortie parameters in the micro-continuous model, as the paper does (30 runs).

The micro counterpart of :func:`hive_supervisor.evaluation.evaluate_macro`, with the
same keys (see that module), plus:

* ``per_run`` -- each metric's mean and standard deviation over the runs (``f1..f3``
  themselves are computed on the mean map, as the paper averages 30 runs);
* ``cultivar_ratio_per_run`` -- where the field has two cultivars or more: the mean
  and sd over the runs of each run's cultivar ratio.
"""

from __future__ import annotations

import os
import time

import numpy as np

from hive_supervisor import metrics
from hive_supervisor.evaluation import visit_summary
from swarm_sim.micro import MicroModel


def _wind(scenario, wind):
    w = scenario.wind if wind == "scenario" else wind
    return (0.0, 0.0) if w is None else (float(w[0]), float(w[1]))


def micro_runs(scenario, params, *, runs=30, seed=0, robots=None, wind="scenario", boundary="unbounded",
               backend="auto", threads=None) -> np.ndarray:
    """The visits of ``runs`` independent micro-model runs of each sortie, shape (runs, beta, M).

    ``wind="scenario"`` uses the scenario's wind (none if it has none); otherwise a
    pair ``(w_x, w_y)`` or None. Run ``r`` of sortie ``j`` uses the random stream
    ``(seed, j, r, shard 0)``. The runs are flown on ``threads`` threads (default: the
    number of CPU cores; see :meth:`swarm_sim.micro.MicroModel.run_many`), which does
    not change the result. With the scenario's ``swarm.failure_rate`` > 0 these are the
    visits made (flowers pollinated), including those of robots that failed; with its
    ``swarm.battery`` the robots return on low energy (numpy backend).
    """
    sw = scenario.swarm
    n = robots or sw.robots
    model = MicroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       wind=_wind(scenario, wind), boundary=boundary, backend=backend,
                       failure_rate=getattr(sw, "failure_rate", 0.0), battery=getattr(sw, "battery", None))
    threads = (os.cpu_count() or 1) if threads is None else int(threads)
    return np.stack([model.run_many(p, n, runs, seed=seed, sortie_index=j, threads=threads)
                     for j, p in enumerate(params, start=1)], axis=1)


def evaluate_micro(scenario, params, *, runs=30, seed=0, accounting="cumulative", robots=None, wind="scenario",
                   boundary="unbounded", backend="auto", threads=None) -> dict:
    """Mean over ``runs`` independent micro-model runs of each sortie (:func:`micro_runs`),
    and the metrics (:func:`score_micro_runs`)."""
    t0 = time.perf_counter()
    per_run = micro_runs(scenario, params, runs=runs, seed=seed, robots=robots, wind=wind, boundary=boundary,
                         backend=backend, threads=threads)
    out = score_micro_runs(scenario.layout, per_run, accounting)
    out.update(model="micro", runs=runs, seed=seed, robots=robots or scenario.swarm.robots,
               wind=list(_wind(scenario, wind)), boundary=boundary, wall_time=time.perf_counter() - t0)
    return out


def score_micro_runs(layout, per_run, accounting="cumulative") -> dict:
    """Metrics of micro runs ``per_run`` (runs, beta, M): on the mean map, and per run."""
    out = visit_summary(layout, per_run.mean(axis=0), accounting)
    run_obj = metrics.objective_visits(per_run, accounting)                   # (runs, M)
    target = layout.target_visits_per_cell
    out["per_run"] = {}
    for name in metrics.METRICS:
        vals = np.asarray(metrics.metric(name, run_obj, target), dtype=float)
        out["per_run"][name] = {"mean": float(vals.mean()),
                                "sd": float(vals.std(ddof=1)) if len(per_run) > 1 else 0.0}
    if "cultivar_ratio" in out:
        c = layout.cultivars
        ratios = [metrics.cultivar_ratio(run_obj[r], layout, c[0], c[1]) for r in range(run_obj.shape[0])]
        out["cultivar_ratio_per_run"] = {"mean": float(np.mean(ratios)),
                                         "sd": float(np.std(ratios, ddof=1)) if len(ratios) > 1 else 0.0}
    return out
