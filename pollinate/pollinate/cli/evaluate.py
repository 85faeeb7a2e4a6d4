"""``pollinate evaluate``: metrics of a parameter file under the macro or micro model."""

from __future__ import annotations

from bee_agent.checks import finite_vector2

from hive_supervisor.evaluation import evaluate_macro, jsonable

from ..evaluation import evaluate_micro
from .common import add_model_options, add_scenario_option, check_runs, load_checked, write_json


def add_parser(sub):
    p = sub.add_parser(
        "evaluate", help="evaluate per-sortie parameters (f1, f2, f3, cultivar means)",
        description="Evaluate a parameter file (built-in paper-table-2/3/4, a params.yaml written by "
                    "`pollinate optimize`, or its output folder) on a scenario with the macro-continuous "
                    "model (expected visits) or the micro-continuous model (mean of --runs runs).")
    add_scenario_option(p, required=True)
    p.add_argument("--params", required=True, metavar="NAME|PATH", help="parameter file or built-in name")
    p.add_argument("--model", choices=("macro", "micro"), default="macro", help="model to evaluate with (default macro)")
    p.add_argument("--runs", type=int, default=30, metavar="K", help="micro: independent runs averaged (default 30)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="micro: random seed (default 0)")
    p.add_argument("--robots", type=int, default=None, metavar="N", help="robot count (default: the scenario's)")
    add_model_options(p)
    p.add_argument("--wind", type=float, nargs=2, default=None, metavar=("WX", "WY"),
                   help="micro: wind felt by the robots (default: the scenario's); macro: a drift known "
                        "to the model (default: none, the hive does not know the wind)")
    p.add_argument("--json", metavar="FILE", help="write the metrics and visit maps as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="draw per-sortie and cumulative visit heat maps")
    p.set_defaults(run=run)
    return p


def print_result(res, scenario) -> None:
    print(f"scenario {scenario.name}, model {res['model']}"
          + (f" ({res['runs']} runs, seed {res['seed']}, wind {res['wind']})" if res["model"] == "micro"
             else f" (scheme {res['scheme']})")
          + f", N = {res['robots']}, accounting {res['accounting']}")
    for j, tot in enumerate(res["per_sortie_total_visits"], start=1):
        print(f"  sortie {j}: {tot:10.1f} visits")
    line = "  f1 = {f1:.4f}   f2 = {f2:.4f}   f3 = {f3:.1f}".format(**res)
    print(line)
    means = ", ".join(f"cultivar {c}: {m:.1f}" for c, m in res["cultivar_mean_visits"].items())
    print(f"  mean visits per flower cell: {means}" + (f" (ratio {res['cultivar_ratio']:.3f})"
                                                     if "cultivar_ratio" in res else ""))
    if "per_run" in res:
        pr = res["per_run"]
        print("  per run: " + "   ".join(f"{k} = {v['mean']:.4f} +- {v['sd']:.4f}" for k, v in pr.items()))
    print(f"  wall time {res['wall_time']:.2f} s")


def run(args) -> int:
    check_runs(args.runs)
    if args.wind is not None:
        args.wind = finite_vector2(args.wind, "--wind")
    micro_wind = "scenario" if args.wind is None else tuple(args.wind)
    scenario, params = load_checked(args.scenario, args.params, robots=args.robots)
    if args.model == "macro":
        res = evaluate_macro(scenario, params, scheme=args.scheme, accounting=args.accounting,
                             drift=(0.0, 0.0) if args.wind is None else tuple(args.wind))
    else:
        res = evaluate_micro(scenario, params, runs=args.runs, seed=args.seed, accounting=args.accounting,
                             wind=micro_wind)
    print_result(res, scenario)
    if args.json:
        write_json(args.json, jsonable(res))
        print(f"wrote {args.json}")
    if args.plot:
        from hive_supervisor.plots import plot_visit_maps

        maps = list(res["per_sortie_visits"]) + [res["visits"]]
        titles = [f"{res['model']} sortie {j}" for j in range(1, len(params) + 1)] + [f"{res['model']} cumulative"]
        plot_visit_maps(scenario.layout, maps, titles, args.plot, columns=len(maps) if len(maps) <= 4 else 3)
        print(f"wrote {args.plot}")
    return 0
