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
