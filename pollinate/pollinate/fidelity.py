"""Macro vs micro fidelity: the table of issue 12 for every macro scheme (``pollinate fidelity``).

For each case (the paper's Tables II-IV on the scenarios uniform / nonuniform / wind, and
single sorties with parameters drawn uniformly within the scenario's bounds from a seed)
the visit map of the whole plan (cumulative over its sorties) of each macro scheme is
compared with the mean of ``runs`` micro runs (:func:`pollinate.evaluation.micro_runs`),
under both readings of the domain's edge of the micro model (``"unbounded"``, the paper's
environment, and ``"absorbing"``). The error is the L1 distance over the flower cells
relative to the micro total, ``sum_F |macro - micro| / sum_F micro``.

Table IV is evaluated with the wind known to both models: the micro model flies in the
scenario's wind [1, -2] ft/s and the macro model gets it as its drift (eq. 1 + drift).

The micro mean has its own sampling error; :func:`noise_floor` estimates the L1 it adds
(``sum_F sqrt(2/pi) sd_i / sqrt(runs) / sum_F micro``, ``sd_i`` the per-run standard
deviation of cell ``i``): a macro map with no error at all would score about that.
By the triangle inequality, a scheme within ``b`` of the micro model's expectation
scores at most about ``b + noise``.
"""

from __future__ import annotations

import time

import numpy as np

from bee_agent.params import SortieParams
from field_world.scenario import load_scenario
from hive_supervisor.macro import SCHEMES, MacroModel
from hive_supervisor.macro.accurate import AccurateOptions

from .evaluation import micro_runs

PAPER_CASES = (("Table II", "uniform", "paper-table-2"), ("Table III", "nonuniform", "paper-table-3"),
               ("Table IV", "wind", "paper-table-4"))
MICRO_BOUNDARIES = ("unbounded", "absorbing")


def random_sets(scenario, n, seed):
    """``n`` single-sortie parameter sets drawn uniformly within ``scenario.bounds``
    (one k_hov per row; ``r_v`` uniform over the rows) from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    b = scenario.bounds
    q = scenario.layout.num_rows
    return [SortieParams(rng.uniform(*b["v"]), rng.uniform(*b["D"]), rng.uniform(*b["k_hov"], size=q),
                         rng.uniform(*b["x_B"]), rng.uniform(*b["y_B"]), int(rng.integers(b["r_v"][0], b["r_v"][1] + 1)))
            for _ in range(n)]


def cases(random=2, seed=0, tables=PAPER_CASES):
    """``[(label, scenario, params)]``: the paper's tables, then ``random`` random sets."""
    from .cli.common import resolve_params

    out = []
    for label, scen, name in tables:
        sc = load_scenario(scen)
        out.append((label, sc, [p.for_rows(sc.layout.num_rows) for p in resolve_params(name)]))
    if random:
        sc = load_scenario("uniform")
        for k, p in enumerate(random_sets(sc, random, seed)):
            out.append((f"random {k + 1} (seed {seed})", sc, [p]))
    return out


def l1_error(macro, micro, flowers) -> float:
    """``sum_F |macro - micro| / sum_F micro``."""
    return float(np.abs(macro - micro)[flowers].sum() / micro[flowers].sum())


def noise_floor(per_run, flowers) -> float:
    """Expected L1 (relative) of the mean of ``per_run`` (runs, M) around its expectation."""
    r = per_run.shape[0]
    sd = per_run[:, flowers].std(axis=0, ddof=1)
    return float(np.sqrt(2.0 / np.pi) * sd.sum() / np.sqrt(r) / per_run[:, flowers].mean(axis=0).sum())


VARIANT_OPTIONS = {"accurate, 5-point": AccurateOptions(stencil="5-point")}
"""``accurate_options`` of the variants that are not a scheme's default (by label)."""


def macro_visits(scenario, params, scheme, boundary=None, accurate_options=None) -> np.ndarray:
    """Cumulative visits (M,) of the plan in the macro model (the scenario's wind, if any, as drift)."""
    drift = tuple(scenario.wind) if scenario.wind else (0.0, 0.0)
    m = MacroModel.from_scenario(scenario, scheme=scheme, drift=drift, boundary=boundary,
                                 accurate_options=accurate_options)
    return m.sortie_visits_batch(params, scenario.swarm.robots).sum(axis=0)


def macro_variants(schemes=SCHEMES):
    """``[(label, scheme, boundary)]``: every scheme, plus ``accurate`` without its margin and
    ``accurate`` with its former 5-point stencil (:data:`VARIANT_OPTIONS`)."""
    out = [(s, s, None) for s in schemes]
    if "accurate" in schemes:
        out.append(("accurate, absorbing", "accurate", "absorbing"))
        out.append(("accurate, 5-point", "accurate", None))
        out.append(("accurate, 5-point, absorbing", "accurate", "absorbing"))
    return out


def _options(label):
    return VARIANT_OPTIONS.get(label.replace(", absorbing", ""))


def cached_micro_runs(scenario, params, *, runs, seed, boundary, cache=None) -> np.ndarray:
    """Per-run cumulative visits (runs, M) of :func:`pollinate.evaluation.micro_runs`, read from
    (or written to) ``cache`` (a directory; None: no cache). The file name is a hash of
    everything the runs depend on (layout, swarm, wind, parameters, runs, seed, boundary), so a
    stale entry cannot be read for a different case."""
    import hashlib
    import os

    if cache is None:
        return micro_runs(scenario, params, runs=runs, seed=seed, boundary=boundary).sum(axis=1)
    sw = scenario.swarm
    key = repr((scenario.layout.num_cells, scenario.layout.nx, scenario.layout.cell_size, scenario.layout.origin,
                repr(scenario.layout.hive),
                scenario.layout.row_of_cell.tolist(), sw.robots, sw.k_fly, sw.sortie_duration, sw.dt,
                getattr(sw, "failure_rate", 0.0), repr(getattr(sw, "battery", None)),
                tuple(scenario.wind) if scenario.wind else None,
                [np.asarray(p.to_vector(), dtype=float).tolist() + [p.switch_row] for p in params],
                int(runs), int(seed), boundary))
    name = os.path.join(cache, "micro-" + hashlib.sha256(key.encode()).hexdigest()[:24] + ".npz")
    if os.path.exists(name):
        with np.load(name) as z:
            return z["per_run"]
    per_run = micro_runs(scenario, params, runs=runs, seed=seed, boundary=boundary).sum(axis=1)
    os.makedirs(cache, exist_ok=True)
    tmp = name + f".{os.getpid()}.tmp.npz"
    np.savez_compressed(tmp, per_run=per_run)
    os.replace(tmp, name)
    return per_run


def fidelity_table(case_list, *, runs=100, seed=0, variants=None, micro_boundaries=MICRO_BOUNDARIES,
                   progress=None, cache=None) -> dict:
    """Errors of every macro variant against the micro mean under each micro boundary
    (micro runs read from / written to the directory ``cache`` when given,
    :func:`cached_micro_runs`).

    Returns ``{"cases": [label..], "variants": [label..], "error": {(variant, boundary, case): e},
    "noise": {(boundary, case): floor}, "ratio": {(variant, boundary, case): macro/micro total},
    "micro_seconds": s}``.
    """
    variants = macro_variants() if variants is None else variants
    out = {"cases": [c[0] for c in case_list], "variants": [v[0] for v in variants], "error": {}, "noise": {},
           "ratio": {}, "boundaries": list(micro_boundaries)}
    t0 = time.perf_counter()
    for label, sc, params in case_list:
        fl = sc.layout.flower_mask
        micro = {}
        for b in micro_boundaries:
            per_run = cached_micro_runs(sc, params, runs=runs, seed=seed, boundary=b, cache=cache)   # (runs, M)
            micro[b] = per_run.mean(axis=0)
            out["noise"][b, label] = noise_floor(per_run, fl)
            if progress:
                progress(f"micro {label}, {b}: {runs} runs")
        for vlabel, scheme, boundary in variants:
            v = macro_visits(sc, params, scheme, boundary, _options(vlabel))
            for b in micro_boundaries:
                out["error"][vlabel, b, label] = l1_error(v, micro[b], fl)
                out["ratio"][vlabel, b, label] = float(v[fl].sum() / micro[b][fl].sum())
    out["micro_seconds"] = time.perf_counter() - t0
    return out


def cost_table(schemes=SCHEMES, repeats=7, scenario="uniform", params_name="paper-table-2",
               extra=("accurate, 5-point",)) -> list:
    """Wall time of one macro sortie (numba if available, else numpy) per scheme (and the
    ``extra`` variants of :data:`VARIANT_OPTIONS`), and its ratio to the paper scheme's,
    measured interleaved in this process (min over ``repeats``): ``[(scheme, ms, ratio, note)]``,
    the mean over the plan's sorties (the stencil build included)."""
    from .cli.common import resolve_params

    sc = load_scenario(scenario)
    plist = [p.for_rows(sc.layout.num_rows) for p in resolve_params(params_name)]
    n = sc.swarm.robots
    models = {s: MacroModel.from_scenario(sc, scheme=s) for s in schemes}
    for label in extra if "accurate" in schemes else ():
        models[label] = MacroModel.from_scenario(sc, scheme="accurate", accurate_options=VARIANT_OPTIONS[label])
    schemes = list(models)
    times = {s: [] for s in schemes}
    for s in schemes:
        for p in plist:
            models[s].sortie_visits(p, n)          # compile / warm up
    for _ in range(repeats):
        for s in schemes:
            t0 = time.perf_counter()
            for p in plist:
                models[s].sortie_visits(p, n)
            times[s].append((time.perf_counter() - t0) / len(plist))
    base = min(times["paper"]) if "paper" in times else None
    rows = []
    for s in schemes:
        m = models[s]
        t = min(times[s])
        note = (f"{m.nx} x {m.ny} cells, step {m.dt:g} s / {max(m.substeps(p) for p in plist)} sub-steps"
                if m.scheme in ("fine", "accurate") else f"{m.nx} x {m.ny} cells, step {m.dt:g} s")
        rows.append((s, 1e3 * t, t / base if base else float("nan"), note))
    return rows


def format_table(res) -> str:
    """The fidelity table as Markdown: a row per (case, micro boundary), a column per macro variant."""
    lines = ["| case | micro model | " + " | ".join(res["variants"]) + " | micro noise floor |",
             "|" + "---|" * (len(res["variants"]) + 3)]
    for c in res["cases"]:
        for b in res["boundaries"]:
            cells = [f"{100 * res['error'][v, b, c]:.1f} %" for v in res["variants"]]
            lines.append(f"| {c} | {b} | " + " | ".join(cells) + f" | {100 * res['noise'][b, c]:.1f} % |")
    return "\n".join(lines)


def format_cost(rows) -> str:
    """:func:`cost_table` as Markdown."""
    lines = ["| scheme | ms per sortie | vs paper | grid |", "|---|---|---|---|"]
    for s, ms, ratio, note in rows:
        lines.append(f"| {s} | {ms:.1f} | {ratio:.2f}x | {note} |")
    return "\n".join(lines)
