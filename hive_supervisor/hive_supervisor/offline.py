"""The sortie loop in process: the strategy plans, the micro model flies, uploads come back.

This (with :mod:`hive_supervisor.cli` and :mod:`hive_supervisor.evaluation`) is one
of the few places where the hive's code calls the swarm simulator. The ROS 2 hive
node runs the *same* strategy object with uploads arriving over DDS; the swarm
shards call ``MicroModel.run_sortie(params, share, seed=seed, sortie_index=j,
shard_index=k, shard_count=K)``, whose sum over shards is exactly
``run_sortie_sharded`` used here, so both give identical parameters and uploads.
"""

from __future__ import annotations

import time

from .results import closed_loop_record, sortie_entry


def _robots_of(strategy, scenario, robots):
    if robots is not None:
        return int(robots)
    planner_n = getattr(strategy.planner, "robots", None)
    return int(planner_n or scenario.swarm.robots)


def run_closed_loop_in_process(scenario, strategy, *, seed, shard_count=1, robots=None, progress=None,
                               micro_backend="auto") -> dict:
    """Fly every sortie of ``strategy`` in the micro model (with ``scenario.wind``).

    For each sortie ``j``: ``p = strategy.next_sortie()``; the micro model (wind of the
    scenario, unknown to the hive) flies it,
    ``run_sortie_sharded(p, N, seed=seed, sortie_index=j, shard_count=K)``; the
    upload is recorded with ``strategy.record_upload(j, visits)``.

    Returns a dict with, per sortie, the parameters, the macro prediction, the upload,
    the drift estimate the plan used, the planner's diagnostics and the metrics of the
    recorded visits so far; and the final metrics, true wind and final drift estimate.
    ``progress`` is an optional callable(message) (never affects results).
    """
    from swarm_sim.micro import MicroModel

    sw = scenario.swarm
    n = _robots_of(strategy, scenario, robots)
    wind = scenario.wind or (0.0, 0.0)
    micro = MicroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                       wind=(float(wind[0]), float(wind[1])), backend=micro_backend)
    sorties = []
    t_start = time.perf_counter()
    while not strategy.done:
        j = strategy.sortie_index
        t0 = time.perf_counter()
        params = strategy.next_sortie()
        t_plan = time.perf_counter() - t0
        t1 = time.perf_counter()
        visits = micro.run_sortie_sharded(params, n, seed=seed, sortie_index=j, shard_count=int(shard_count))
        t_fly = time.perf_counter() - t1
        strategy.record_upload(j, visits)
        entry = sortie_entry(strategy, j, plan_wall_time=t_plan, micro_wall_time=t_fly)
        sorties.append(entry)
        if progress is not None:
            m = entry["metrics_after"]
            drift = entry["drift_estimate"]
            progress(f"sortie {j}/{strategy.sortie_count}: f1={m['f1']:.3f} f2={m['f2']:.3f} f3={m['f3']:.0f}"
                     + (f" drift_est=({drift[0]:.2f},{drift[1]:.2f})" if drift else "")
                     + f" plan {t_plan:.1f}s micro {t_fly:.1f}s")
    return closed_loop_record(strategy, sorties, seed=seed, shard_count=shard_count, robots=n, true_wind=wind,
                              wall_time=time.perf_counter() - t_start)
