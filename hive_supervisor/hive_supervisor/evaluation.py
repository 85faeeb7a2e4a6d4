"""Evaluate a list of per-sortie parameters under the macro-continuous model (eq. 19).

Conventions of the returned dictionaries (shared with the micro evaluation of
``pollinate.evaluation``, which builds on :func:`visit_summary`):

* ``per_sortie_visits`` -- beta maps (M,), the visits made *during* each sortie;
* ``visits`` -- the cumulative visits after the last sortie (M,);
* ``objective_visits`` -- the map the metrics score under the chosen accounting;
* ``f1``, ``f2``, ``f3``, ``cultivar_mean_visits`` -- computed on ``objective_visits``.
"""

from __future__ import annotations

import time

import numpy as np

from . import metrics


def visit_summary(layout, per_sortie, accounting) -> dict:
    """Metrics and maps of per-sortie visit maps ``per_sortie`` (beta, M) under ``accounting``
    (see the module docstring for the keys)."""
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
    """Expected visits of each sortie (macro-continuous model, eq. 19) and the metrics (with
    the scenario's ``swarm.failure_rate``: the visits made, failed robots' included; with its
    ``swarm.battery``: the return approximation of :class:`hive_supervisor.macro.MacroModel`)."""
    from .macro import MacroModel

    sw = scenario.swarm
    n = robots or sw.robots
    model = MacroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       scheme=scheme, integrator=integrator, drift=drift,
                       failure_rate=getattr(sw, "failure_rate", 0.0), battery=getattr(sw, "battery", None))
    t0 = time.perf_counter()
    per_sortie = model.sortie_visits_batch(list(params), n)
    out = visit_summary(scenario.layout, per_sortie, accounting)
    out.update(model="macro", scheme=scheme, integrator=integrator, robots=n, wall_time=time.perf_counter() - t0)
    return out


def jsonable(result: dict) -> dict:
    """The result with arrays as lists and private keys dropped (for ``--json``)."""
    out = {}
    for k, v in result.items():
        if k.startswith("_"):
            continue
        out[k] = v.tolist() if isinstance(v, np.ndarray) else v
    return out
