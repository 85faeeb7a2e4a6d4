"""``pollinate failures-report``: the paper's three cases under robot failures and batteries
(macro vs micro agreement; closed loop with the known and the estimated failure rate)."""

from __future__ import annotations

import os
import platform
import sys
import time

from .common import check_runs, write_json


def add_parser(sub):
    from hive_supervisor.macro import SCHEMES

    p = sub.add_parser(
        "failures-report", help="Tables II-IV under failures (1/600 s) and batteries (120 +- 30 s): macro vs "
                                "micro and the closed loop with the known or estimated failure rate",
        description="For the paper's Tables II, III and IV under no failures, failure rate 1/600 s, batteries of "
                    "120 +- 30 s flight time and both: the L1 distance over the flower cells between the macro "
                    "visit map of the table's plan and the mean of --runs micro runs, relative to the micro "
                    "total; and f1/f2 of the closed loop (in process, the hive's engine) planning with the "
                    "scenario's failure rate and with the rate estimated from the robots that come back.")
    p.add_argument("--runs", type=int, default=5, metavar="R", help="micro runs per case and condition (default 5)")
    p.add_argument("--budget", type=int, default=100, metavar="EVALS",
                   help="macro evaluations per closed-loop plan (default 100)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="micro and planner seed (default 0)")
    p.add_argument("--scheme", choices=SCHEMES, default="accurate",
                   help="macro scheme compared with the micro model (default accurate, the closest)")
    p.add_argument("--plan-scheme", choices=SCHEMES, default="paper",
                   help="macro scheme the closed loop's planner uses (default paper, the hive node's default)")
    p.add_argument("--cases", default="II,III,IV", metavar="LIST",
                   help="comma-separated tables out of II, III, IV (default all)")
    p.add_argument("--conditions", default="none,failures,battery,both", metavar="LIST",
                   help="comma-separated conditions out of none, failures, battery, both (default all)")
    p.add_argument("--robots", type=int, default=None, metavar="N", help="override N (default: the scenario's)")
    p.add_argument("--sorties", type=int, default=None, metavar="BETA",
                   help="override the closed loop's sorties (default: the scenario's)")
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    p.set_defaults(run=run)
    return p


def _list(value, allowed, option):
    items = [x.strip() for x in str(value).split(",") if x.strip()]
    if not items:
        raise ValueError(f"{option}: give at least one of {', '.join(allowed)}")
    for x in items:
        if x not in allowed:
            raise ValueError(f"{option}: {x!r} is not one of {', '.join(allowed)}")
    return items


def run(args) -> int:
    from .. import failures_report as fr

    check_runs(args.runs)
    if args.budget < 1:
        raise ValueError(f"--budget: must be >= 1, got {args.budget}")
    if args.robots is not None and args.robots < 1:
        raise ValueError(f"--robots: must be >= 1, got {args.robots}")
    if args.sorties is not None and args.sorties < 1:
        raise ValueError(f"--sorties: must be >= 1, got {args.sorties}")
    tables = _list(args.cases, [c[0] for c in fr.CASES], "--cases")
    conditions = _list(args.conditions, fr.CONDITIONS, "--conditions")
    cases = [c for c in fr.CASES if c[0] in tables]
    t0 = time.time()
    res = fr.failures_report(cases=cases, conditions=conditions, runs=args.runs, budget=args.budget, seed=args.seed,
                             scheme=args.scheme, plan_scheme=args.plan_scheme, robots=args.robots, sorties=args.sorties,
                             progress=lambda msg: print(f"  {msg}", file=sys.stderr, flush=True))
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    res["machine"] = {"machine": platform.machine(), "cores": os.cpu_count(),
                      "load_average": [round(x, 2) for x in load], "date_utc": time.strftime("%Y-%m-%d %H:%M UTC",
                                                                                          time.gmtime(t0))}
    print(f"Macro ({args.scheme}) vs the mean of {args.runs} micro runs (seed {args.seed}), cumulative visits made, L1 "
          f"over flower cells / micro total; closed loop in process, planner {args.plan_scheme}, budget "
          f"{args.budget} per plan.")
    print(fr.format_report(res))
    m = res["machine"]
    print(f"\n{m['date_utc']}, {m['machine']}, {m['cores']} cores, load average "
          f"{' '.join(str(x) for x in m['load_average'])}, {res['wall_time']:.0f} s.")
    if args.json:
        write_json(args.json, res)
    return 0
