"""Closed-loop planning per sortie, today's planner beside the incremental one (``pollinate bench
--closed-loop``).

For every seed and wind-estimation setting, the same closed loop (``pollinate optimize
--strategy closed --validation-runs 0``: the engine plans each sortie, the micro model flies it
in process with the scenario's wind, unknown to the hive) is run twice in this process, one
right after the other: with the default planner and with ``incremental=True``. A row holds the
mean and max planning seconds per sortie as the engine measures them (the drift fit included
with wind estimation), the final micro f1 / f2 (the recorded visits after the last sortie, as
``pollinate optimize`` prints them) and the macro evaluations. :func:`format_table` prints one
line per run and the ratio default / incremental of the mean planning time.
"""

from __future__ import annotations

import os
import time


def _run(scenario, *, seed, wind_estimation, incremental, budget, robots):
    from .cli.optimize import optimize_scenario

    t0 = time.perf_counter()
    res = optimize_scenario(scenario, strategy="closed", optimizer="adjoint", budget=budget, seed=seed,
                            wind_estimation=wind_estimation, robots=robots, validation_runs=0, out=None,
                            plots=False, progress=False, incremental=incremental)
    sorties = res["closed_loop"]["sorties"]
    pw = [float(s["plan_wall_time"]) for s in sorties if s.get("plan_wall_time") is not None]
    fin = res["closed_loop"]["final_micro_metrics"]
    return {"seed": int(seed), "wind_estimation": bool(wind_estimation),
            "planner": "incremental" if incremental else "default",
            "plan_mean_s": sum(pw) / max(1, len(pw)), "plan_max_s": max(pw) if pw else 0.0,
            "plan_s": pw, "f1": float(fin["f1"]), "f2": float(fin["f2"]), "evaluations": int(res["evaluations"]),
            "wall_s": time.perf_counter() - t0, "load": os.getloadavg()[0]}


def bench_closed_loop(*, scenario="wind", seeds=(0, 1, 2, 3, 4), wind_estimation=(False, True), budget=None,
                      robots=None, sorties=None, progress=None) -> list:
    """Rows of :func:`_run` for every (wind estimation, seed): default then incremental,
    interleaved in this process. ``budget`` is the default planner's (``None``: its default,
    1000 per sortie); the incremental planner keeps its own defaults. ``robots`` /
    ``sorties`` override the scenario's (smoke tests)."""
    from field_world.scenario import load_scenario

    sc = load_scenario(scenario)
    if robots is not None or sorties is not None:
        sc = sc.with_overrides(robots=robots, sorties=sorties)
    rows = []
    for we in wind_estimation:
        for seed in seeds:
            for inc in (False, True):
                row = _run(sc, seed=seed, wind_estimation=we, incremental=inc, budget=None if inc else budget,
                           robots=robots)
                rows.append(row)
                if progress is not None:
                    progress(format_row(row))
    return rows


def format_row(r) -> str:
    return (f"{'yes' if r['wind_estimation'] else 'no':>4} {r['seed']:>4} {r['planner']:<12} "
            f"{r['plan_mean_s']:8.2f} {r['plan_max_s']:7.2f} {r['f1']:7.4f} {r['f2']:7.4f} {r['evaluations']:7d} "
            f"{r['load']:5.1f}")


HEADER = (f"{'wind':>4} {'seed':>4} {'planner':<12} {'plan s':>8} {'max s':>7} {'f1':>7} {'f2':>7} {'evals':>7} "
          f"{'load':>5}")


def format_table(rows) -> str:
    """One line per run, then per wind-estimation setting the means over the seeds and the
    ratio of the mean planning time per sortie (default / incremental)."""
    out = ["closed loop, planning per sortie (engine's plan_s, drift fit included) and final micro f1/f2",
           HEADER]
    out += [format_row(r) for r in rows]
    out.append("")
    out.append(f"{'wind':>4} {'default s':>10} {'incr. s':>8} {'ratio':>6} {'f1 def':>7} {'f1 inc':>7} "
               f"{'f2 def':>7} {'f2 inc':>7}")
    for we in sorted({r["wind_estimation"] for r in rows}):
        d = [r for r in rows if r["wind_estimation"] == we and r["planner"] == "default"]
        i = [r for r in rows if r["wind_estimation"] == we and r["planner"] == "incremental"]
        if not d or not i:
            continue
        mean = lambda rs, k: sum(r[k] for r in rs) / len(rs)  # noqa: E731
        ratio = mean(d, "plan_mean_s") / max(mean(i, "plan_mean_s"), 1e-12)
        out.append(f"{'yes' if we else 'no':>4} {mean(d, 'plan_mean_s'):10.2f} {mean(i, 'plan_mean_s'):8.2f} "
                   f"{ratio:5.1f}x {mean(d, 'f1'):7.4f} {mean(i, 'f1'):7.4f} {mean(d, 'f2'):7.4f} {mean(i, 'f2'):7.4f}")
    return "\n".join(out)
