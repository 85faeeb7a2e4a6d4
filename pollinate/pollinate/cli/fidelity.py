"""``pollinate fidelity``: every macro scheme against the micro model (both boundaries), and its cost."""

from __future__ import annotations

import os
import platform
import sys
import time

from .common import check_runs, write_json


def add_parser(sub):
    p = sub.add_parser(
        "fidelity", help="macro vs micro L1 error of every scheme on Tables II-IV and random sets, and the cost",
        description="For the paper's Tables II-IV (Table IV with the wind known to both models: micro wind, "
                    "macro drift) and single sorties drawn within the scenario bounds, print the L1 distance "
                    "over the flower cells between each macro scheme's visit map and the mean of --runs micro "
                    "runs, relative to the micro total, against the unbounded micro model (the paper's "
                    "environment) and the absorbing one (robots lost at the edge, as eq. 4); then the wall "
                    "time of one macro sortie per scheme and its ratio to the paper scheme's (same process).")
    p.add_argument("--runs", type=int, default=100, metavar="K", help="micro runs per case (default 100)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="micro random seed (default 0)")
    p.add_argument("--random", type=int, default=4, metavar="K",
                   help="random parameter sets (single sorties on the uniform scenario; default 4)")
    p.add_argument("--random-seed", type=int, default=0, metavar="S", help="seed of the random sets (default 0)")
    p.add_argument("--cost-repeats", type=int, default=7, metavar="K",
                   help="repeats of the cost measurement (min taken; default 7; 0 skips it)")
    p.add_argument("--micro-cache", metavar="DIR",
                   help="read the micro runs from / write them to DIR (one .npz per case, boundary, runs and seed)")
    p.add_argument("--json", metavar="FILE", help="write the errors, noise floors and costs as JSON")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    from .. import fidelity as fid

    check_runs(args.runs)
    if args.random < 0:
        raise ValueError(f"--random: must be >= 0, got {args.random}")
    if args.cost_repeats < 0:
        raise ValueError(f"--cost-repeats: must be >= 0, got {args.cost_repeats}")
    t0 = time.perf_counter()
    case_list = fid.cases(random=args.random, seed=args.random_seed)
    res = fid.fidelity_table(case_list, runs=args.runs, seed=args.seed, cache=args.micro_cache,
                             progress=lambda msg: print(f"  {msg}", file=sys.stderr, flush=True))
    print(f"Macro vs mean of {args.runs} micro runs (seed {args.seed}): sum over flower cells of |macro - micro| "
          f"/ micro total; Table IV with the wind known to both models (micro wind, macro drift).")
    print(fid.format_table(res))
    for k, (label, _, params) in enumerate(case_list):
        if label.startswith("random"):
            p = params[0]
            print(f"  {label}: v={p.speed:.2f} D={p.diffusion:.2f} x_B={p.beacon_x:.1f} y_B={p.beacon_y:.1f} "
                  f"r_v={p.switch_row}")
    cost = []
    if args.cost_repeats:
        cost = fid.cost_table(repeats=args.cost_repeats)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"\nCost of one macro sortie (Table II's sorties, mean; min over {args.cost_repeats} repeats, "
              f"interleaved; {platform.machine()}, {os.cpu_count()} cores, load average {load:.2f}):")
        print(fid.format_cost(cost))
    print(f"\n{time.strftime('%Y-%m-%d %H:%M')}, {time.perf_counter() - t0:.0f} s")
    if args.json:
        write_json(args.json, {
            "runs": args.runs, "seed": args.seed, "cases": res["cases"], "variants": res["variants"],
            "error": [{"variant": v, "micro": b, "case": c, "error": e} for (v, b, c), e in res["error"].items()],
            "noise": [{"micro": b, "case": c, "floor": e} for (b, c), e in res["noise"].items()],
            "cost": [{"scheme": s, "ms": ms, "ratio": r, "note": n} for s, ms, r, n in cost]})
        print(f"wrote {args.json}")
    return 0
