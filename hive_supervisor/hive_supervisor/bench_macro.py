"""Benchmark of the macro-continuous model (:mod:`hive_supervisor.macro`).

:func:`bench_macro` times, on the ``uniform`` scenario (875 cells, 3000 Euler steps
per sortie) with the Table II sortie-1 parameters:

* the baseline: a straightforward scipy.sparse explicit-Euler loop on the full
  3M x 3M ``K`` of eq. (13), ``mu <- mu + dt K mu``, measured in the same process;
* building ``K`` (:meth:`MacroModel.rate_matrix`) and the stencil;
* one sortie for every scheme x integrator x backend;
* a batch of 64 random parameter sets (per set).

Each figure is the minimum wall time over ``repeats`` runs (after one warm-up run,
so numba compilation is excluded). ``speedup`` is baseline time / time.
Run ``python -m hive_supervisor.bench_macro`` for a table.

The planning-scale cases (``pollinate bench --scale``), each with the old path measured
beside the new one in the same process: :func:`bench_batches` (batch sizes: the batch
path vs the old one padded to 16 vs single calls, bit-identity checked),
:func:`bench_fields` (one sortie and one adjoint gradient, stored vs checkpointed, on the
``uniform``, ``field-16x`` and ``field-100x`` fields) and :func:`bench_planning`
(closed-loop planning per sortie: today vs ``reuse_library`` vs ``reuse_library`` +
``plan_time_limit``; the macro model stands in for the uploads, so its f1/f2 are the
planner's own prediction, not the micro swarm's).

The big-field cases of issue 13 (``pollinate bench --big``), old and new path interleaved in
this process: :func:`bench_kernels` (one sortie, plain vs tiled kernel vs
``flush_subnormals``, bit-identity checked), :func:`bench_gradients` (one checkpointed
adjoint gradient, plain vs tiled forward/recompute, bit-identity checked) and
:func:`bench_optimize` (``pollinate optimize`` in a child process: wall time, peak RSS).
"""

from __future__ import annotations

import os
import time

import numpy as np

from .macro import SCHEMES, MacroModel, numba_available


def _best(fn, repeats):
    fn()                                     # warm-up (compilation, caches)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _random_params(scenario, n, seed=0):
    from bee_agent.params import SortieParams
    rng = np.random.default_rng(seed)
    b = scenario.bounds
    q = scenario.layout.num_rows
    out = []
    for _ in range(n):
        out.append(SortieParams(rng.uniform(*b["v"]), rng.uniform(*b["D"]), rng.uniform(*b["k_hov"], size=q),
                                rng.uniform(*b["x_B"]), rng.uniform(*b["y_B"]),
                                int(rng.integers(b["r_v"][0], b["r_v"][1] + 1))))
    return out


def bench_macro(*, repeats=5, batch=64, scenario="uniform", schemes=SCHEMES, quick=False):
    """Time the macro model; return a list of rows ``{"case", "ms", "speedup", "note"}``.

    ``ms`` is per sortie (per parameter set for the batch rows); ``speedup`` is
    relative to the scipy.sparse Euler baseline on the full K measured here.
    ``quick`` uses 2 repeats and a batch of 8 (for smoke tests).
    """
    from bee_agent.params import load_params_file
    from field_world.scenario import load_scenario

    if quick:
        repeats, batch = 2, 8
    sc = load_scenario(scenario)
    n_robots = sc.swarm.robots
    here = os.path.dirname(os.path.abspath(__file__))
    p = load_params_file(os.path.join(here, "data", "params", "paper-table-2.yaml"))[0]
    backends = ["numpy"] + (["numba"] if numba_available() else [])
    rows = []

    # --- baseline: straightforward scipy.sparse Euler on the full 3M system
    base_model = MacroModel.from_scenario(sc, scheme="paper", backend="numpy")
    K = base_model.rate_matrix(p)
    m = sc.layout.num_cells
    mu0 = np.zeros(3 * m)
    mu0[:m] = sc.layout.initial_hive_population(n_robots)
    dt, n_steps = sc.swarm.dt, sc.swarm.steps_per_sortie

    def baseline():
        mu = mu0.copy()
        for _ in range(n_steps):
            mu = mu + dt * (K @ mu)
        return mu

    t_base = _best(baseline, repeats)
    rows.append({"case": "baseline: scipy.sparse Euler, full 3M K (paper)", "ms": 1e3 * t_base, "speedup": 1.0,
                 "note": f"{m} cells, {n_steps} steps"})
    rows.append({"case": "K build (rate_matrix, 3M x 3M csr)", "ms": 1e3 * _best(lambda: base_model.rate_matrix(p), repeats),
                 "speedup": None, "note": f"nnz={K.nnz}"})
    rows.append({"case": "stencil build (eqs. 4-7)", "ms": 1e3 * _best(lambda: base_model.stencil(p), repeats),
                 "speedup": None, "note": ""})

    for scheme in schemes:
        for integrator in ("euler", "expm"):
            for backend in (backends if integrator == "euler" else ["numpy"]):
                mdl = MacroModel.from_scenario(sc, scheme=scheme, integrator=integrator, backend=backend)
                t = _best(lambda: mdl.sortie_visits(p, n_robots), repeats if integrator == "euler" else max(1, repeats // 2))
                note = (f"{mdl.nx}x{mdl.ny} cells, step {mdl.dt:g} s, substeps={mdl.substeps(p)}"
                        if scheme in ("fine", "accurate") else "")
                rows.append({"case": f"sortie {scheme}/{integrator}/{backend}", "ms": 1e3 * t,
                             "speedup": t_base / t, "note": note})

    plist = _random_params(sc, batch)
    cores = os.cpu_count() or 1
    configs = [("numpy", 1)] + ([("numba", 1)] + ([("numba", cores)] if cores > 1 else []) if numba_available() else [])
    for backend, threads in configs:
        mdl = MacroModel.from_scenario(sc, scheme="paper", backend=backend, threads=threads)
        t = _best(lambda: mdl.sortie_visits_batch(plist, n_robots), max(1, repeats // 2)) / batch
        rows.append({"case": f"batch of {batch}, paper/euler/{backend}, {threads} thread(s), per set", "ms": 1e3 * t,
                     "speedup": t_base / t, "note": ""})
    return rows


# ------------------------------------------------------------------------------------
# issue 13: batch sizes, field sizes, checkpointed adjoint, closed-loop planning per sortie
# ------------------------------------------------------------------------------------
def _peak_rss_mib() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_batches(*, scenario="uniform", sizes=(1, 3, 16, 64), repeats=3, threads=None) -> list:
    """Per-set time of a batch of each size: the batch path (``threads``, default every core,
    and 1 thread) beside the old path padded to 16 and the single calls, all in this process.
    Each row also checks that the batch equals the single calls bit for bit."""
    from field_world.scenario import load_scenario

    sc = load_scenario(scenario)
    n = sc.swarm.robots
    cores = int(threads or os.cpu_count() or 1)
    m_all = MacroModel.from_scenario(sc, threads=cores)
    m_one = MacroModel.from_scenario(sc, threads=1)
    rows = []
    for B in sizes:
        plist = [m_all._params(p) for p in _random_params(sc, B, seed=B)]
        singles = np.stack([m_one.sortie_visits(p, n) for p in plist])
        t_single = _best(lambda: [m_one.sortie_visits(p, n) for p in plist], repeats) / B
        t_new = _best(lambda: m_all.sortie_visits_batch(plist, n), repeats) / B
        t_new1 = _best(lambda: m_one.sortie_visits_batch(plist, n), repeats) / B
        t_old = _best(lambda: m_all._batch_numba(plist, n, 1, padded=True), repeats) / B
        same = bool(np.array_equal(m_all.sortie_visits_batch(plist, n), singles))
        rows.append({"case": f"{scenario}: batch of {B}, per set", "single_ms": 1e3 * t_single,
                     "new_ms": 1e3 * t_new, "new_1thread_ms": 1e3 * t_new1, "old_padded_ms": 1e3 * t_old,
                     "threads": cores, "bit_identical": same})
    return rows


def bench_fields(*, scenarios=("uniform", "field-16x", "field-100x"), repeats=1) -> list:
    """One macro sortie (numba Euler, paper scheme) per field, and one adjoint gradient with
    the forward pass stored beside the checkpointed one (time, and the state's memory)."""
    from field_world.scenario import load_scenario
    from .gradient import SortieAdjoint, surrogate

    rows = []
    for name in scenarios:
        sc = load_scenario(name)
        n = sc.swarm.robots
        m = MacroModel.from_scenario(sc, threads=1)
        p = m._params(_random_params(sc, 1, seed=3)[0])
        t = _best(lambda: m.sortie_visits(p, n), repeats)
        row = {"case": f"{name}: one macro sortie", "cells": sc.layout.num_cells, "sortie_s": t}
        v = m.sortie_visits(p, n)
        _, dS = surrogate("f2", v, sc.layout.target_visits_per_cell, width=5.0)
        T = m.steps_per_sortie
        cells_pad = (m.nx + 2) * (m.ny + 2)
        for label, ck in (("stored", False), ("checkpointed", True)):
            adj = SortieAdjoint(m, n, checkpoint=ck)
            K = adj.segment_length(T)
            grids = T if K == 0 else 2 * (-(-T // K)) + K
            if K == 0 and T * cells_pad * 8 > 2 ** 30:     # would not fit beside the rest: not run
                row[f"grad_{label}_s"] = None
            else:
                row[f"grad_{label}_s"] = _best(lambda: adj.value_and_grad(p, dS), repeats)
            row[f"grad_{label}_mib"] = grids * cells_pad * 8 / 2 ** 20
        rows.append(row)
    return rows


def bench_planning(*, scenario="wind", sorties=3, budget=1500, time_limit=1.0, seed=0) -> list:
    """Closed-loop planning per sortie (the macro model stands in for the swarm's uploads):
    today's planner, ``reuse_library=True`` and ``reuse_library`` + ``plan_time_limit``, in this
    process. Rows: mean / max planning seconds per sortie and the predicted f1, f2 after the
    last sortie."""
    from field_world.scenario import load_scenario
    from .optimize import Planner

    sc = load_scenario(scenario)
    rows = []
    for label, kw in (("today (default)", {}), ("reuse_library", {"reuse_library": True}),
                      (f"reuse_library + plan_time_limit={time_limit:g}",
                       {"reuse_library": True, "plan_time_limit": time_limit})):
        pl = Planner(sc, optimizer="adjoint", budget=budget, seed=seed, **kw)
        visits = np.zeros(sc.layout.num_cells)
        times, evals = [], 0
        for j in range(1, sorties + 1):
            t0 = time.perf_counter()
            params = pl.plan(visits, 1, sortie_index=j)
            times.append(time.perf_counter() - t0)
            evals += pl.last_info["evaluations"]
            visits = visits + pl.predict(params[0])
        from . import metrics
        f = metrics.all_metrics(visits, sc.layout.target_visits_per_cell)
        rows.append({"case": f"{scenario}: plan per sortie, {label}", "mean_s": float(np.mean(times)),
                     "max_s": float(np.max(times)), "evaluations": evals, "f1": float(f["f1"]),
                     "f2": float(f["f2"]), "sorties": sorties, "budget": budget})
    return rows


# ------------------------------------------------------------------------------------
# issue 13 items 1-3: the tiled kernel on big fields, the adjoint, optimize
# ------------------------------------------------------------------------------------
def _interleaved(fns: dict, repeats: int) -> dict:
    """Minimum wall and CPU seconds of each callable of ``fns``, run interleaved (one of each
    per round, after a warm-up round) so that a change of machine load hits every case alike."""
    for fn in fns.values():
        fn()
    best = {k: [float("inf"), float("inf")] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            best[k][0] = min(best[k][0], time.perf_counter() - t0)
            best[k][1] = min(best[k][1], time.process_time() - c0)
    return best


def bench_kernels(*, scenarios=("uniform", "field-16x", "field-100x"), repeats=3) -> list:
    """One macro sortie (paper scheme, numba, one thread) per field with the plain kernel
    (``kernel="plain"``, the old path) beside the tiled one (``kernel="tiled"``) and
    ``flush_subnormals=True``, interleaved in this process; checks the tiled visits equal
    the plain ones bit for bit and reports the flushed ones' largest difference."""
    from field_world.scenario import load_scenario
    from .macro.integrators import use_tiled

    rows = []
    for name in scenarios:
        sc = load_scenario(name)
        n = sc.swarm.robots
        mk = lambda **kw: MacroModel.from_scenario(sc, threads=1, **kw)  # noqa: E731
        models = {"plain": mk(kernel="plain"), "tiled": mk(kernel="tiled"), "flush": mk(flush_subnormals=True)}
        p = models["plain"]._params(_random_params(sc, 1, seed=3)[0])
        v = {k: m.sortie_visits(p, n) for k, m in models.items()}
        t = _interleaved({k: (lambda m=m: m.sortie_visits(p, n)) for k, m in models.items()}, repeats)
        rows.append({"case": f"{name}: one macro sortie", "cells": sc.layout.num_cells,
                     "auto": "tiled" if use_tiled((models["plain"].ny + 2, models["plain"].nx + 2)) else "plain",
                     "plain_s": t["plain"][0], "tiled_s": t["tiled"][0], "flush_s": t["flush"][0],
                     "plain_cpu_s": t["plain"][1], "tiled_cpu_s": t["tiled"][1], "flush_cpu_s": t["flush"][1],
                     "ratio": t["plain"][0] / t["tiled"][0],
                     "bit_identical": bool(np.array_equal(v["tiled"].view(np.int64), v["plain"].view(np.int64))),
                     "flush_max_diff": float(np.max(np.abs(v["flush"] - v["plain"])))})
    return rows


def bench_gradients(*, scenarios=("field-16x", "field-100x"), repeats=1) -> list:
    """One adjoint gradient (:class:`hive_supervisor.gradient.SortieAdjoint`, ``checkpoint="auto"``:
    checkpointed on these fields) with the plain kernels beside the tiled forward/recompute,
    interleaved; checks visits and gradient are bit-identical; the state's memory."""
    from field_world.scenario import load_scenario
    from .gradient import SortieAdjoint, surrogate

    rows = []
    for name in scenarios:
        sc = load_scenario(name)
        n = sc.swarm.robots
        mp = MacroModel.from_scenario(sc, threads=1, kernel="plain")
        mt = MacroModel.from_scenario(sc, threads=1, kernel="tiled")
        p = mp._params(_random_params(sc, 1, seed=3)[0])
        _, dS = surrogate("f2", mp.sortie_visits(p, n), sc.layout.target_visits_per_cell, width=5.0)
        ap, at = SortieAdjoint(mp, n), SortieAdjoint(mt, n)
        gp, gt = ap.value_and_grad(p, dS), at.value_and_grad(p, dS)
        t = _interleaved({"plain": lambda: ap.value_and_grad(p, dS), "tiled": lambda: at.value_and_grad(p, dS)},
                         repeats)
        T = mp.steps_per_sortie
        K = at.segment_length(T)
        grids = T if K == 0 else 2 * (-(-T // K)) + K
        rows.append({"case": f"{name}: one adjoint gradient", "plain_s": t["plain"][0], "tiled_s": t["tiled"][0],
                     "plain_cpu_s": t["plain"][1], "tiled_cpu_s": t["tiled"][1],
                     "ratio": t["plain"][0] / t["tiled"][0],
                     "state_mib": grids * (mp.nx + 2) * (mp.ny + 2) * 8 / 2 ** 20,
                     "bit_identical": bool(np.array_equal(gp[0], gt[0]) and np.array_equal(gp[1], gt[1]))})
    return rows


def bench_optimize(*, scenario="field-16x", extra=(), timeout=3600) -> dict:
    """``pollinate optimize --scenario SCENARIO`` with the default budget and optimiser (adjoint),
    no micro validation (``--validation-runs 0``, ``--no-plots``), in a child process: wall
    seconds and the child's peak resident memory (``ru_maxrss`` of ``os.wait4``)."""
    import shutil
    import subprocess
    import sys
    import tempfile

    out = tempfile.mkdtemp(prefix="bench-optimize-")
    exe = shutil.which("pollinate") or os.path.join(os.path.dirname(sys.executable), "pollinate")
    cmd = [exe, "optimize", "--scenario", scenario, "--validation-runs", "0", "--no-plots", "--out", out, *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")[-500:] if proc.returncode else ""
    shutil.rmtree(out, ignore_errors=True)
    return {"case": f"{scenario}: pollinate optimize (default budget, no validation)", "wall_s": wall,
            "peak_rss_mib": ru.ru_maxrss / 1024.0, "cpu_s": ru.ru_utime + ru.ru_stime, "returncode": proc.returncode,
            "error": err}


def format_big_tables(kernels, gradients, optimize) -> str:
    """The rows of :func:`bench_kernels`, :func:`bench_gradients`, :func:`bench_optimize` as text."""
    out = []
    if kernels:
        out.append(f"{'macro sortie (1 thread)':<32} {'cells':>6} {'plain s':>8} {'tiled s':>8} {'ratio':>6} "
                   f"{'flush s':>8} {'cpu plain/tiled':>16}  identical  flush diff")
        for r in kernels:
            out.append(f"{r['case']:<32} {r['cells']:6d} {r['plain_s']:8.3f} {r['tiled_s']:8.3f} {r['ratio']:5.2f}x "
                       f"{r['flush_s']:8.3f} {r['plain_cpu_s']:7.3f}/{r['tiled_cpu_s']:.3f}  "
                       f"{str(r['bit_identical']):>9}  {r['flush_max_diff']:.1e}")
    if gradients:
        out.append("")
        out.append(f"{'adjoint gradient (ckpt auto)':<32} {'plain s':>8} {'tiled s':>8} {'ratio':>6} {'state MiB':>10}"
                   f"  identical")
        for r in gradients:
            out.append(f"{r['case']:<32} {r['plain_s']:8.2f} {r['tiled_s']:8.2f} {r['ratio']:5.2f}x "
                       f"{r['state_mib']:10.0f}  {r['bit_identical']}")
    for r in optimize or ():
        out.append("")
        out.append(f"{r['case']}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU, peak RSS {r['peak_rss_mib']:.0f} MiB"
                   + ("" if r["returncode"] == 0 else f"  FAILED ({r['returncode']}): {r['error']}"))
    return "\n".join(out)


def format_scale_tables(batches, fields, planning) -> str:
    """The rows of :func:`bench_batches`, :func:`bench_fields` and :func:`bench_planning` as text."""
    out = []
    if batches:
        out.append(f"{'batch (ms per set)':<34} {'single':>8} {'new':>8} {'new 1thr':>9} {'old pad16':>10}  same")
        for r in batches:
            out.append(f"{r['case']:<34} {r['single_ms']:8.2f} {r['new_ms']:8.2f} {r['new_1thread_ms']:9.2f} "
                       f"{r['old_padded_ms']:10.2f}  {r['bit_identical']}")
    if fields:
        f = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
        out.append("")
        out.append(f"{'field':<30} {'cells':>7} {'sortie s':>9} {'grad stored s':>14} {'MiB':>8} "
                   f"{'grad ckpt s':>12} {'MiB':>6}")
        for r in fields:
            out.append(f"{r['case']:<30} {r['cells']:7d} {r['sortie_s']:9.3f} {f(r['grad_stored_s']):>14} "
                       f"{r['grad_stored_mib']:8.0f} {f(r['grad_checkpointed_s']):>12} {r['grad_checkpointed_mib']:6.1f}")
    if planning:
        out.append("")
        out.append(f"{'planning':<62} {'mean s':>7} {'max s':>7} {'evals':>6} {'f1':>6} {'f2':>6}")
        for r in planning:
            out.append(f"{r['case']:<62} {r['mean_s']:7.2f} {r['max_s']:7.2f} {r['evaluations']:6d} "
                       f"{r['f1']:6.3f} {r['f2']:6.3f}")
    return "\n".join(out)


def format_table(rows) -> str:
    """Rows of :func:`bench_macro` as a fixed-width text table."""
    w = max(len(r["case"]) for r in rows)
    lines = [f"{'case':<{w}}  {'ms':>9}  {'speedup':>8}  note", "-" * (w + 30)]
    for r in rows:
        sp_ = "" if r["speedup"] is None else f"{r['speedup']:.2f}x"
        lines.append(f"{r['case']:<{w}}  {r['ms']:9.2f}  {sp_:>8}  {r['note']}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(f"macro-model benchmark ({os.cpu_count()} CPU cores visible; min wall time over repeats)")
    print(format_table(bench_macro()))
