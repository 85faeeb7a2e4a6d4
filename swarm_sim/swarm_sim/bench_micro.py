"""Benchmark of the micro-continuous model, beside the paper's Table I.

One sortie (t_s = 150 s, dt = 0.05 s: 3000 steps) of the ``uniform`` scenario with the
sortie-1 parameters of Table II, for N = 1000 ... 7000 (the paper's Table I) and
100 000 robots, for each backend. Reported per run: wall and CPU time, robot-steps per
second (``N * steps / time``), the speed-up over the numpy backend measured in the same
process, the peak memory traced by ``tracemalloc`` in a separate short run (the arrays
scale with N, not with the number of steps), and the paper's micro-model time. Per
backend: the fitted cost-growth exponent ``b`` of ``time ~ N^b`` (least squares in
log-log). The paper's Table I times grow like N^2.0; ours should grow like N^1.

Run: ``python -m swarm_sim.bench_micro [--repeats R] [--sizes 1000,7000] [--backends numpy,numba]``
(or ``pollinate bench``, through :func:`bench_micro`).
The machine matters: the times are single-core (neither backend uses threads), and on a
shared machine the CPU time is the steadier figure. :func:`bench_blocks` (``pollinate
bench --scale``) times one sortie of N = 10^6 robots unblocked (one core) beside
``MicroModel(blocks=B)`` on one thread and on every core.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import time
import tracemalloc
from importlib import resources as _res

import numpy as np

from bee_agent.params import load_params_file
from field_world.scenario import load_scenario

from .micro import HAVE_NUMBA, MicroModel

#: Table I of the paper: micro-model run times (s) on a 2.60 GHz PC, per N.
PAPER_TABLE1_MICRO_S = {1000: 11.7, 2000: 57.4, 3000: 94.3, 5000: 255.7, 7000: 562.7}
PAPER_TABLE1_MACRO_S = 0.6
DEFAULT_SIZES = (1000, 2000, 3000, 5000, 7000, 100000)
TARGET_ROBOT_STEPS_PER_S = 5.0e7


def _table2_sortie1():
    path = _res.files("hive_supervisor") / "data" / "params" / "paper-table-2.yaml"
    return load_params_file(str(path))[0]


def growth_exponent(sizes, times) -> float:
    """Least-squares slope of log(time) against log(N)."""
    x = np.log(np.asarray(sizes, dtype=float))
    y = np.log(np.asarray(times, dtype=float))
    if x.size < 2:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def _peak_memory_mb(model, params, n, seed) -> float:
    """Peak traced allocation (MB) of one short run (200 steps) with ``n`` robots."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        model.simulate(params, n, seed=seed, steps=200)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 1e6


def run_benchmark(sizes=DEFAULT_SIZES, backends=None, repeats=3, large_n=100000, large_repeats=1,
                  seed=2011, scenario="uniform", params=None, log=None) -> list:
    """Time one sortie per (backend, N); return one dict per row.

    ``repeats`` timed runs per row (the best is kept), ``large_repeats`` for
    ``N >= large_n``. Each backend is warmed up (numba compiles or loads its cache)
    before timing. Keys: ``backend, n_robots, steps, robot_steps, wall_s, cpu_s,
    robot_steps_per_s, robot_steps_per_cpu_s, speedup_vs_numpy, peak_mem_mb,
    paper_micro_s, total_visits``.
    """
    if backends is None:
        backends = ["numpy"] + (["numba"] if HAVE_NUMBA else [])
    sc = load_scenario(scenario)
    p = params if params is not None else _table2_sortie1()
    rows = []
    for be in backends:
        model = MicroModel.from_scenario(sc, backend=be)
        model.simulate(p, 64, seed=seed, steps=20)                      # warm-up / compile
        for n in sizes:
            reps = large_repeats if n >= large_n else repeats
            best_wall = best_cpu = math.inf
            res = None
            for r in range(reps):
                w0, c0 = time.perf_counter(), time.process_time()
                res = model.simulate(p, n, seed=seed, run_index=r)
                best_wall = min(best_wall, time.perf_counter() - w0)
                best_cpu = min(best_cpu, time.process_time() - c0)
            steps = model.steps
            row = {
                "backend": be, "n_robots": n, "steps": steps, "robot_steps": n * steps,
                "wall_s": best_wall, "cpu_s": best_cpu,
                "robot_steps_per_s": n * steps / best_wall,
                "robot_steps_per_cpu_s": n * steps / best_cpu,
                "peak_mem_mb": _peak_memory_mb(model, p, n, seed),
                "paper_micro_s": PAPER_TABLE1_MICRO_S.get(n),
                "total_visits": float(res.visits.sum()),
                "repeats": reps,
            }
            rows.append(row)
            if log:
                log(f"  {be:6s} N={n:6d}: {best_wall:8.3f} s wall, {best_cpu:8.3f} s cpu")
    base = {r["n_robots"]: r["wall_s"] for r in rows if r["backend"] == "numpy"}
    for r in rows:
        b = base.get(r["n_robots"])
        r["speedup_vs_numpy"] = b / r["wall_s"] if b else None
    return rows


def bench_micro(quick=False, **kw) -> list:
    """The benchmark rows (see :func:`run_benchmark`); ``quick``: N = 1000 ... 7000 only,
    one repeat (a smoke test). Used by ``pollinate bench``."""
    if quick:
        kw.setdefault("sizes", tuple(n for n in DEFAULT_SIZES if n < 100000))
        kw.setdefault("repeats", 1)
    return run_benchmark(**kw)


def growth_by_backend(rows) -> dict:
    """``{backend: exponent}`` fitted over every N of that backend (wall time)."""
    out = {}
    for be in sorted({r["backend"] for r in rows}):
        rs = [r for r in rows if r["backend"] == be]
        out[be] = growth_exponent([r["n_robots"] for r in rs], [r["wall_s"] for r in rs])
    return out


def format_table(rows) -> str:
    """The benchmark rows as a fixed-width text table, with the growth exponents."""
    head = (f"{'backend':7s} {'N':>7s} {'wall s':>8s} {'cpu s':>8s} {'robot-steps/s':>14s} "
            f"{'(per cpu s)':>12s} {'x numpy':>8s} {'peak MB':>8s} {'paper s':>8s} {'visits':>9s}")
    lines = [head, "-" * len(head)]
    for r in rows:
        sp = f"{r['speedup_vs_numpy']:8.2f}" if r["speedup_vs_numpy"] else f"{'-':>8s}"
        paper = f"{r['paper_micro_s']:8.1f}" if r["paper_micro_s"] else f"{'-':>8s}"
        lines.append(f"{r['backend']:7s} {r['n_robots']:7d} {r['wall_s']:8.3f} {r['cpu_s']:8.3f} "
                     f"{r['robot_steps_per_s']:14.3e} {r['robot_steps_per_cpu_s']:12.3e} {sp} "
                     f"{r['peak_mem_mb']:8.2f} {paper} {r['total_visits']:9.0f}")
    lines.append("")
    paper_n = sorted(PAPER_TABLE1_MICRO_S)
    paper_b = growth_exponent(paper_n, [PAPER_TABLE1_MICRO_S[n] for n in paper_n])
    for be, b in growth_by_backend(rows).items():
        lines.append(f"cost growth time ~ N^b, {be}: b = {b:.2f}")
    lines.append(f"cost growth, paper Table I (N = 1000..7000): b = {paper_b:.2f}; "
                 f"paper macro model: {PAPER_TABLE1_MACRO_S} s for any N")
    at7000 = [r for r in rows if r["n_robots"] == 7000]
    for r in at7000:
        ok = "meets" if r["robot_steps_per_s"] >= TARGET_ROBOT_STEPS_PER_S else "below"
        lines.append(f"N = 7000, {r['backend']}: {r['robot_steps_per_s']:.3e} robot-steps/s wall "
                     f"({r['robot_steps_per_cpu_s']:.3e} per CPU s): {ok} the "
                     f"{TARGET_ROBOT_STEPS_PER_S:.0e} target")
    return "\n".join(lines)


def bench_blocks(n_robots=1_000_000, steps=300, blocks=None, threads=None, seed=0) -> list:
    """One sortie of ``n_robots`` robots (``steps`` steps of the ``uniform`` scenario, Table II
    sortie 1) flown unblocked on one core (every existing result's streams), then in
    ``blocks`` blocks (default 2 per core) on 1 thread and on ``threads`` threads (default
    every core), in this process; robot-steps per second per case and per core, and the
    speed-up of all cores over one. Also checks the blocked visits do not depend on the
    thread count."""
    sc = load_scenario("uniform")
    p = _table2_sortie1()
    cores = int(threads or os.cpu_count() or 1)
    blocks = int(blocks or 2 * cores)
    plain = MicroModel.from_scenario(sc)
    blk = MicroModel.from_scenario(sc, blocks=blocks)
    plain.simulate(p, 10, seed=seed, steps=2)          # compile / warm up
    rows = []
    out = {}
    for label, model, thr in (("unblocked, 1 core", plain, None), (f"blocks={blocks}, 1 thread", blk, 1),
                              (f"blocks={blocks}, {cores} threads", blk, cores)):
        t0, c0 = time.perf_counter(), time.process_time()
        r = model.simulate(p, n_robots, seed=seed, steps=steps, threads=thr)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[label] = r.visits
        used = 1 if thr is None else thr
        rows.append({"case": f"N={n_robots}, {steps} steps, {label}", "wall_s": wall, "cpu_s": cpu,
                     "robot_steps_per_s": n_robots * steps / wall,
                     "robot_steps_per_s_per_core": n_robots * steps / wall / used})
    base = rows[1]["wall_s"]
    for r in rows:
        r["speedup_vs_1_thread"] = base / r["wall_s"]
    vals = list(out.values())
    rows[-1]["same_as_1_thread"] = bool(np.array_equal(vals[1], vals[2]))
    return rows


def format_blocks_table(rows) -> str:
    lines = [f"{'micro, one sortie':<44} {'wall s':>7} {'cpu s':>7} {'Mrs/s':>7} {'/core':>7} {'x 1thr':>7}"]
    for r in rows:
        lines.append(f"{r['case']:<44} {r['wall_s']:7.2f} {r['cpu_s']:7.2f} {r['robot_steps_per_s'] / 1e6:7.1f} "
                     f"{r['robot_steps_per_s_per_core'] / 1e6:7.1f} {r['speedup_vs_1_thread']:7.2f}"
                     + (f"  same visits as 1 thread: {r['same_as_1_thread']}" if "same_as_1_thread" in r else ""))
    return "\n".join(lines)


def machine_summary() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    return (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"load average {load[0]:.2f}; python {platform.python_version()}, numpy {np.__version__}"
            + (f", numba {__import__('numba').__version__}" if HAVE_NUMBA else ", no numba")
            + "; single-core runs")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(str(n) for n in DEFAULT_SIZES))
    ap.add_argument("--backends", default=None, help="comma list (default: numpy and numba if available)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2011)
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s]
    backends = args.backends.split(",") if args.backends else None
    print(machine_summary(), flush=True)
    rows = run_benchmark(sizes, backends, repeats=args.repeats, seed=args.seed,
                         log=lambda s: print(s, flush=True))
    print()
    print(format_table(rows))
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB; "
          f"{machine_summary()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
