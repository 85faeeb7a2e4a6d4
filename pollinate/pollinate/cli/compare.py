"""``pollinate compare``: macro-continuous prediction vs micro-continuous mean, side by side."""

from __future__ import annotations

import numpy as np

from hive_supervisor.evaluation import evaluate_macro

from ..evaluation import evaluate_micro
from .common import add_model_options, add_scenario_option, check_runs, load_checked, write_json


def add_parser(sub):
    p = sub.add_parser(
        "compare", help="macro vs micro: per-sortie visits, L1 distance over flower cells, heat maps",
        description="Evaluate the same parameters with both models and compare them sortie by sortie "
                    "(as the paper's Figs. 3-5).")
    add_scenario_option(p, required=True)
    p.add_argument("--params", required=True, metavar="NAME|PATH", help="parameter file or built-in name")
    p.add_argument("--runs", type=int, default=30, metavar="K", help="micro runs averaged (default 30)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="micro random seed (default 0)")
    p.add_argument("--robots", type=int, default=None, metavar="N", help="robot count (default: the scenario's)")
    add_model_options(p)
    p.add_argument("--json", metavar="FILE", help="write the comparison as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="heat maps: macro (left) and micro (right) per sortie")
    p.set_defaults(run=run)
    return p


def compare(scenario, params, *, runs, seed, scheme, accounting):
    """Both evaluations plus per-sortie totals and L1 distances over the flower cells."""
    macro = evaluate_macro(scenario, params, scheme=scheme, accounting=accounting)
    micro = evaluate_micro(scenario, params, runs=runs, seed=seed, accounting=accounting)
    flowers = scenario.layout.flower_mask
    rows = []
    for j in range(len(params)):
        a, b = macro["per_sortie_visits"][j], micro["per_sortie_visits"][j]
        rows.append({"sortie": j + 1, "macro_visits": float(a.sum()), "micro_visits": float(b.sum()),
                     "ratio": float(a.sum() / b.sum()) if b.sum() > 0 else float("nan"),
                     "l1_flower_cells": float(np.abs(a - b)[flowers].sum())})
    a, b = macro["visits"], micro["visits"]
    rows.append({"sortie": "cumulative", "macro_visits": float(a.sum()), "micro_visits": float(b.sum()),
                 "ratio": float(a.sum() / b.sum()) if b.sum() > 0 else float("nan"),
                 "l1_flower_cells": float(np.abs(a - b)[flowers].sum())})
    return macro, micro, rows


def run(args) -> int:
    check_runs(args.runs)
    scenario, params = load_checked(args.scenario, args.params, robots=args.robots)
    macro, micro, rows = compare(scenario, params, runs=args.runs, seed=args.seed, scheme=args.scheme,
                                 accounting=args.accounting)
    print(f"scenario {scenario.name}, N = {macro['robots']}, scheme {args.scheme}, micro mean of {args.runs} runs"
          f" (wind {micro['wind']}), accounting {args.accounting}")
    print(f"{'sortie':>10} {'macro visits':>13} {'micro visits':>13} {'macro/micro':>12} {'L1 (flowers)':>13}")
    for r in rows:
        print(f"{r['sortie']!s:>10} {r['macro_visits']:13.1f} {r['micro_visits']:13.1f} {r['ratio']:12.3f} "
              f"{r['l1_flower_cells']:13.1f}")
    for name in ("f1", "f2", "f3"):
        print(f"  {name}: macro {macro[name]:.4f}   micro {micro[name]:.4f}")
    if args.json:
        write_json(args.json, {"rows": rows,
                               "macro": {k: macro[k] for k in ("f1", "f2", "f3", "cultivar_mean_visits")},
                               "micro": {k: micro[k] for k in ("f1", "f2", "f3", "cultivar_mean_visits", "per_run")}})
        print(f"wrote {args.json}")
    if args.plot:
        from hive_supervisor.plots import plot_visit_maps

        maps, titles = [], []
        for j in range(len(params)):
            maps += [macro["per_sortie_visits"][j], micro["per_sortie_visits"][j]]
            titles += [f"macro sortie {j + 1}", f"micro sortie {j + 1} (mean of {args.runs})"]
        maps += [macro["visits"], micro["visits"]]
        titles += ["macro cumulative", "micro cumulative"]
        plot_visit_maps(scenario.layout, maps, titles, args.plot, columns=2)
        print(f"wrote {args.plot}")
    return 0
