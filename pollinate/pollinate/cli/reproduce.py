"""``pollinate reproduce``: the three cases of Section V end to end, and a report.

For each case the paper's optimised parameters (Tables II-IV) are evaluated in our
macro model (both accountings) and micro model, our optimiser is run (open loop for
V-A/V-B, closed loop with and without wind estimation for V-C at N = 3000 and 1500),
and the paper-faithful Metropolis search is run for the same wall time as ours on
V-A. ``DIR/report.md`` puts everything beside the paper's reported figures;
every case also has its own ``pollinate optimize`` output directory.
"""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from field_world.scenario import load_scenario

from hive_supervisor import metrics
from .common import resolve_params, write_json

NONUNIFORM_MARGIN = 0.08
"""Planning margin on the targets for the second V-B run (f3 is an L1 objective: at its
optimum about half of each row's cells sit below target, which caps f1 near 0.92)."""

PAPER = {
    "uniform": {"table": "paper-table-2", "reported": "f2 = 0.958 (Fig. 2)"},
    "nonuniform": {"table": "paper-table-3", "reported": "cultivar 1 ~ twice cultivar 2; macro 'closely yields the "
                                                         "target', micro slightly lower (Fig. 4)"},
    "wind": {"table": "paper-table-4", "reported": "N=3000: substantial sufficient pollination after 5 sorties; "
                                                   "N=1500: significant regions unvisited (Fig. 5)"},
}


def add_parser(sub):
    p = sub.add_parser("reproduce", help="run the paper's three cases (Section V) and write DIR/report.md",
                       description="Reproduce Section V: uniform (open loop, f2), non-uniform (open loop, f3), "
                                   "wind (closed loop, f1, N = 3000 and 1500, with and without wind estimation); "
                                   "evaluate Tables II-IV; compare with the paper's Metropolis at equal wall time.")
    p.add_argument("--quick", action="store_true",
                   help="small budgets and 5 validation runs (a few minutes) instead of the full run")
    p.add_argument("--seed", type=int, default=0, help="seed of every optimiser and micro run (default 0)")
    p.add_argument("--validation-runs", type=int, default=None, metavar="R",
                   help="micro runs per sortie for validation (default 30, --quick 5)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(run=run)
    return p


def _say(msg):
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def _fmt(x, nd=3):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if abs(x) >= 1000:
        return f"{x:.0f}"
    return f"{x:.{nd}f}"


def _pm(d, key, nd=3):
    if d is None:
        return "-"
    m, s = d[key]["mean"], d[key]["sd"]
    return f"{_fmt(m, nd)} ± {_fmt(s, nd)}" if abs(m) < 1000 else f"{m:.0f} ± {s:.0f}"


def _params_table(rows, shared):
    if shared:
        head = "| sortie | v (ft/s) | D (ft²/s) | k_hov (1/s) | x_B (ft) | y_B (ft) | r_v |\n|---|---|---|---|---|---|---|\n"
        body = "".join(f"| {j} | {p['v']:.2f} | {p['D']:.2f} | {_k(p['k_hov'])} | {p['x_B']:.2f} | {p['y_B']:.2f} | "
                       f"{p['r_v']} |\n" for j, p in enumerate(rows, start=1))
    else:
        head = ("| sortie | v | D | x_B | y_B | r_v | k_hov,1..Q |\n|---|---|---|---|---|---|---|\n")
        body = "".join(f"| {j} | {p['v']:.2f} | {p['D']:.2f} | {p['x_B']:.2f} | {p['y_B']:.2f} | {p['r_v']} | "
                       f"{_k(p['k_hov'])} |\n" for j, p in enumerate(rows, start=1))
    return head + body


def _k(k):
    if isinstance(k, list):
        return " ".join(f"{x:.2f}" for x in k)
    return f"{k:.2f}"


def evaluate_table(scenario, name, *, runs, seed, robots=None):
    """The paper's parameters in our macro model (both accountings) and micro model."""
    from hive_supervisor.evaluation import evaluate_macro

    from ..evaluation import micro_runs, score_micro_runs

    q = scenario.layout.num_rows
    params = [p.for_rows(q) for p in resolve_params(name)]
    out = {"params": [p.to_mapping() for p in params]}
    for acc in metrics.ACCOUNTINGS:
        mac = evaluate_macro(scenario, params, accounting=acc, robots=robots)
        out[f"macro_{acc}"] = {k: mac[k] for k in ("f1", "f2", "f3")}
        out[f"macro_{acc}"]["cultivar_ratio"] = mac.get("cultivar_ratio")
    per_run = micro_runs(scenario, params, runs=runs, seed=seed + 7, robots=robots)
    mic = score_micro_runs(scenario.layout, per_run, "cumulative")
    out["micro_cumulative"] = {"per_run": mic["per_run"], "cultivar_ratio": mic.get("cultivar_ratio"),
                               "cultivar_mean_visits": mic["cultivar_mean_visits"]}
    out["micro_paper-eq17"] = {"per_run": score_micro_runs(scenario.layout, per_run, "paper-eq17")["per_run"]}
    return out


def run(args) -> int:
    from .optimize import optimize_scenario

    quick = bool(args.quick)
    runs = args.validation_runs if args.validation_runs is not None else (5 if quick else 30)
    if runs < 1:
        raise ValueError(f"--validation-runs must be >= 1, got {runs}")
    seed = int(args.seed)
    out = args.out
    os.makedirs(out, exist_ok=True)
    budgets = ({"uniform": 600, "nonuniform": 600, "wind": 150, "eq17": 400} if quick else
               {"uniform": 3000, "nonuniform": 3000, "wind": 800, "eq17": 2000})
    t_all = time.perf_counter()
    res = {"quick": quick, "seed": seed, "validation_runs": runs, "budgets": budgets, "cases": {}}

    # ------------------------------------------------------------------ V-A uniform
    uni = load_scenario("uniform")
    _say("V-A uniform: paper Table II")
    res["cases"]["uniform_table"] = evaluate_table(uni, "paper-table-2", runs=runs, seed=seed)
    _say("V-A uniform: adjoint optimiser, open loop, cumulative")
    r_uni = optimize_scenario(uni, strategy="open", optimizer="adjoint", budget=budgets["uniform"], seed=seed,
                              validation_runs=runs, out=os.path.join(out, "uniform-adjoint"), progress=True)
    res["cases"]["uniform_adjoint"] = _brief(r_uni)
    wall = r_uni["wall_time_optimization"]
    _say(f"V-A uniform: Metropolis for the same wall time ({wall:.0f} s)")
    r_met = _metropolis_same_wall(uni, wall, seed=seed, runs=runs, out=os.path.join(out, "uniform-metropolis"))
    res["cases"]["uniform_metropolis_same_wall"] = _brief(r_met)
    _say("V-A uniform: adjoint optimiser under the paper-eq17 accounting")
    r_eq = optimize_scenario(uni, strategy="open", optimizer="adjoint", budget=budgets["eq17"], seed=seed,
                             accounting="paper-eq17", validation_runs=runs,
                             out=os.path.join(out, "uniform-adjoint-eq17"), progress=True)
    res["cases"]["uniform_adjoint_eq17"] = _brief(r_eq)

    # ------------------------------------------------------------------ V-B non-uniform
    non = load_scenario("nonuniform")
    _say("V-B non-uniform: paper Table III")
    res["cases"]["nonuniform_table"] = evaluate_table(non, "paper-table-3", runs=runs, seed=seed)
    _say("V-B non-uniform: adjoint optimiser, open loop")
    r_non = optimize_scenario(non, strategy="open", optimizer="adjoint", budget=budgets["nonuniform"], seed=seed,
                              validation_runs=runs, out=os.path.join(out, "nonuniform-adjoint"), progress=True)
    res["cases"]["nonuniform_adjoint"] = _brief(r_non)
    _say(f"V-B non-uniform: adjoint optimiser, open loop, targets raised by {NONUNIFORM_MARGIN:.0%} when planning")
    r_nm = optimize_scenario(non, strategy="open", optimizer="adjoint", budget=budgets["nonuniform"], seed=seed,
                             validation_runs=runs, out=os.path.join(out, "nonuniform-adjoint-margin"), progress=True,
                             target_margin=NONUNIFORM_MARGIN)
    res["cases"]["nonuniform_adjoint_margin"] = _brief(r_nm)

    # ------------------------------------------------------------------ V-C wind
    wind = load_scenario("wind")
    res["cases"]["wind"] = {}
    for n in (3000, 1500):
        sc = wind.with_overrides(robots=n)
        _say(f"V-C wind N={n}: paper Table IV flown in the wind (open-loop replay)")
        res["cases"]["wind"][f"table_N{n}"] = evaluate_table(sc, "paper-table-4", runs=runs, seed=seed)
        for est in (False, True):
            tag = f"N{n}-{'estimation' if est else 'no-estimation'}"
            _say(f"V-C wind {tag}: closed loop")
            r = optimize_scenario(sc, strategy="closed", optimizer="adjoint", budget=budgets["wind"], seed=seed,
                                  wind_estimation=est, validation_runs=runs, out=os.path.join(out, f"wind-{tag}"),
                                  progress=True)
            res["cases"]["wind"][tag] = _brief(r)
    res["wall_time"] = time.perf_counter() - t_all
    write_json(os.path.join(out, "reproduce.json"), _plainify(res))
    with open(os.path.join(out, "report.md"), "w", encoding="utf-8") as fh:
        fh.write(render_report(res, uni, non, wind))
    _say(f"wrote {os.path.join(out, 'report.md')} ({res['wall_time']:.0f} s)")
    return 0


def _metropolis_same_wall(scenario, wall, *, seed, runs, out):
    """The paper's Metropolis with the evaluations that fit in ``wall`` seconds on this
    machine (calibrated by a short run), guarded by a time limit."""
    from hive_supervisor.planning import build_planner
    from .optimize import optimize_scenario

    pl = build_planner(scenario, optimizer="metropolis", budget=90, seed=seed)
    t0 = time.perf_counter()
    pl.plan(np.zeros(scenario.layout.num_cells), scenario.objective.sorties, sortie_index=1)
    per_eval = (time.perf_counter() - t0) / max(pl.last_info["evaluations"], 1)
    budget = max(30, int(wall / per_eval))
    return optimize_scenario(scenario, strategy="open", optimizer="metropolis", budget=budget, seed=seed,
                             validation_runs=runs, out=out, progress=True,
                             optimizer_options={"time_limit": 1.2 * wall})


def _brief(r):
    keep = ("settings", "robots", "evaluations", "wall_time_optimization", "params", "macro", "micro_validation",
            "closed_loop")
    out = {k: r[k] for k in keep if k in r}
    if "closed_loop" in out:
        cl = dict(out["closed_loop"])
        cl["sorties"] = [{k: v for k, v in s.items() if k not in ("uploaded_visits", "predicted_visits")}
                         for s in cl["sorties"]]
        out["closed_loop"] = cl
    return out


def _plainify(obj):
    from hive_supervisor.results import plain

    return plain(obj)


# ------------------------------------------------------------------------------------
def render_report(res, uni, non, wind) -> str:
    c = res["cases"]
    L = []
    w = L.append
    w("# Reproduction of Section V (Berman, Nagpal & Halász)\n\n")
    w(f"Generated by `pollinate reproduce{' --quick' if res['quick'] else ''} --seed {res['seed']}` in "
      f"{res['wall_time']:.0f} s on {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}). "
      f"Micro validation: {res['validation_runs']} runs per sortie. Macro: paper scheme (eqs. 5-7), explicit Euler, "
      f"dt = 0.05 s. Budgets are in macro evaluations (one = one single-sortie solve; an adjoint gradient counts 4). "
      f"Wall times are those of this machine, which may be shared with other jobs.\n\n")
    w("Accountings: `cumulative` = visits actually received after the last sortie (our default); `paper-eq17` = "
      "eq. (17) read literally (sortie j's initial visit state carries sorties 1..j-1, so earlier sorties count "
      "several times).\n\n")

    # ---------------- V-A
    t = c["uniform_table"]
    a = c["uniform_adjoint"]
    m = c["uniform_metropolis_same_wall"]
    e = c["uniform_adjoint_eq17"]
    w("## V-A Uniform pollination (N = 1500, 3 sorties, open loop, f2)\n\n")
    w("| parameters | accounting | macro f1 | macro f2 | micro f1 (mean ± sd) | micro f2 (mean ± sd) | "
      "evaluations | wall (s) |\n|---|---|---|---|---|---|---|---|\n")
    w("| paper's report | (paper) | - | **0.958** | - | - | - | - |\n")
    for acc in ("cumulative", "paper-eq17"):
        mm = t[f"macro_{acc}"]
        mi = t[f"micro_{acc}"]["per_run"]
        w(f"| Table II | {acc} | {_fmt(mm['f1'])} | {_fmt(mm['f2'])} | {_pm(mi, 'f1')} | {_pm(mi, 'f2')} | - | - |\n")
    for name, r in (("ours: adjoint", a), ("paper's Metropolis, same wall time", m), ("ours: adjoint", e)):
        mv = r.get("micro_validation", {}).get("per_run")
        w(f"| {name} | {r['settings']['accounting']} | {_fmt(r['macro']['f1'])} | {_fmt(r['macro']['f2'])} | "
          f"{_pm(mv, 'f1')} | {_pm(mv, 'f2')} | {r['evaluations']} | {r['wall_time_optimization']:.0f} |\n")
    w("\nOur parameters (adjoint, cumulative):\n\n")
    w(_params_table(a["params"], True))
    w("\nPaper's Table II:\n\n")
    w(_params_table(t["params"], True))
    w("\n")

    # ---------------- V-B
    t = c["nonuniform_table"]
    a = c["nonuniform_adjoint"]
    w("## V-B Non-uniform pollination (targets 100 / 50, N = 1500, 3 sorties, open loop, f3)\n\n")
    w("| parameters | macro f1 | macro f3 | macro C1/C2 | micro f1 | micro f3 | micro C1/C2 (mean ± sd) | "
      "wall (s) |\n|---|---|---|---|---|---|---|---|\n")
    w("| paper's report | - | - | ~2 ('closely yields the target') | - | - | ~2, slightly lower visits | - |\n")
    mm = t["macro_cumulative"]
    mi = t["micro_cumulative"]
    w(f"| Table III (cumulative) | {_fmt(mm['f1'])} | {_fmt(mm['f3'])} | {_fmt(mm['cultivar_ratio'])} | "
      f"{_pm(mi['per_run'], 'f1')} | {_pm(mi['per_run'], 'f3')} | {_fmt(mi['cultivar_ratio'])} (of the mean map) | - |\n")
    for label, r in (("ours: adjoint (cumulative)", a),
                     (f"ours: adjoint, targets +{NONUNIFORM_MARGIN:.0%} when planning", c["nonuniform_adjoint_margin"])):
        mv = r.get("micro_validation")
        ratio = "-"
        if mv is not None and mv.get("cultivar_ratio_per_run"):
            ratio = f"{mv['cultivar_ratio_per_run']['mean']:.3f} ± {mv['cultivar_ratio_per_run']['sd']:.3f}"
        w(f"| {label} | {_fmt(r['macro']['f1'])} | {_fmt(r['macro']['f3'])} | "
          f"{_fmt(r['macro'].get('cultivar_ratio'))} | {_pm(mv and mv['per_run'], 'f1')} | "
          f"{_pm(mv and mv['per_run'], 'f3')} | {ratio} | {r['wall_time_optimization']:.0f} |\n")
    mv = a.get("micro_validation")
    if mv is not None:
        cm = mv.get("cultivar_mean_visits", {})
        w("\nOur micro cultivar means (no margin; visits per flower cell, mean map): "
          + ", ".join(f"cultivar {k}: {v:.1f}" for k, v in cm.items()) + "\n")
    w("\nOur parameters (no margin):\n\n")
    w(_params_table(a["params"], False))
    w("\nPaper's Table III:\n\n")
    w(_params_table(t["params"], False))
    w("\n")

    # ---------------- V-C
    cw = c["wind"]
    w("## V-C Uniform pollination in an unknown wind [1, -2] ft/s (closed loop, f1, 5 sorties)\n\n")
    w("Micro metrics are those of the single closed-loop run (the visits the hive recorded), as in Fig. 5.\n\n")
    w("| N | strategy | micro f1 | micro f2 | drift estimates per sortie (true [1, -2]) | evaluations | wall (s) |\n"
      "|---|---|---|---|---|---|---|\n")
    for n in (3000, 1500):
        t = cw[f"table_N{n}"]
        mi = t["micro_cumulative"]["per_run"]
        w(f"| {n} | Table IV flown open loop in the wind ({res['validation_runs']} runs) | {_pm(mi, 'f1')} | "
          f"{_pm(mi, 'f2')} | - | - | - |\n")
        for tag in ("no-estimation", "estimation"):
            r = cw[f"N{n}-{tag}"]
            cl = r["closed_loop"]
            fm = cl["final_micro_metrics"]
            drifts = " ".join("-" if s["drift_estimate"] is None else
                              f"({s['drift_estimate'][0]:.2f}, {s['drift_estimate'][1]:.2f})" for s in cl["sorties"])
            if cl.get("final_drift_estimate"):
                fd = cl["final_drift_estimate"]
                drifts += f"; after sortie 5: ({fd[0]:.2f}, {fd[1]:.2f})"
            w(f"| {n} | ours, closed loop, {tag.replace('-', ' ')} | {_fmt(fm['f1'])} | {_fmt(fm['f2'])} | "
              f"{drifts if tag == 'estimation' else '-'} | {r['evaluations']} | {r['wall_time_optimization']:.0f} |\n")
    w("\nPer-sortie recorded metrics (micro, cumulative after each sortie):\n\n")
    w("| run | " + " | ".join(f"f1 after {j}" for j in range(1, 6)) + " |\n|---|" + "---|" * 5 + "\n")
    for n in (3000, 1500):
        for tag in ("no-estimation", "estimation"):
            cl = cw[f"N{n}-{tag}"]["closed_loop"]
            w(f"| N={n} {tag} | " + " | ".join(f"{s['metrics_after']['f1']:.3f}" for s in cl["sorties"]) + " |\n")
    w("\nOnce the recorded visits saturate f1 (= 1), every parameter set is optimal for the next sortie and "
      "the optimiser's choice is arbitrary (e.g. a low k_hov): that is the objective, not a failure.\n")
    w("\nOur parameters, N = 3000 with wind estimation:\n\n")
    w(_params_table(cw["N3000-estimation"]["params"], True))
    w("\nPaper's Table IV (N = 3000):\n\n")
    w(_params_table(cw["table_N3000"]["params"], True))
    w("\n")
    w(_targets_section(res))
    return "".join(L)


def _targets_section(res) -> str:
    c = res["cases"]
    rows = []

    def row(name, value, ok, note=""):
        rows.append(f"| {name} | {value} | {'met' if ok else '**not met**'} | {note} |\n")

    a = c["uniform_adjoint"]
    row("V-A macro f2 >= 0.88 (cumulative) in < 60 s", f"{a['macro']['f2']:.3f} in {a['wall_time_optimization']:.0f} s",
        a["macro"]["f2"] >= 0.88 and a["wall_time_optimization"] < 60)
    mv = a.get("micro_validation")
    if mv:
        f2m = mv["per_run"]["f2"]["mean"]
        row("V-A micro f2 (mean of runs) >= 0.90", f"{f2m:.3f}", f2m >= 0.90)
    e = c["uniform_adjoint_eq17"]
    row("V-A macro f2 >= 0.99 under paper-eq17", f"{e['macro']['f2']:.3f}", e["macro"]["f2"] >= 0.99)
    for key, label in (("nonuniform_adjoint", "no margin"), ("nonuniform_adjoint_margin", "planning margin")):
        mv = c[key].get("micro_validation")
        if not mv:
            continue
        ratio = mv.get("cultivar_ratio_per_run", {}).get("mean", float("nan"))
        f1m = mv["per_run"]["f1"]["mean"]
        row(f"V-B ({label}) micro C1/C2 within 5% of 2", f"{ratio:.3f}", abs(ratio - 2) <= 0.1)
        row(f"V-B ({label}) micro f1 >= 0.95", f"{f1m:.3f}", f1m >= 0.95)
    cw = c["wind"]
    f = cw["N3000-estimation"]["closed_loop"]["final_micro_metrics"]["f1"]
    row("V-C N=3000 closed loop with wind estimation: micro f1 >= 0.95", f"{f:.3f}", f >= 0.95)
    head = "## Targets\n\n"
    if res.get("quick"):
        head += ("*--quick run: budgets and validation runs are cut down; the targets refer to the full run "
                 "(`pollinate reproduce` without --quick).*\n\n")
    head += "| target | measured | status | |\n|---|---|---|---|\n"
    return head + "".join(rows) + "\n"
