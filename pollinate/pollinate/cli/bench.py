"""``pollinate bench``: macro and micro timings beside the paper's Table I."""

from __future__ import annotations

from .common import write_json


def add_parser(sub):
    p = sub.add_parser(
        "bench", help="benchmark one macro sortie (each scheme/integrator) and micro sorties vs N",
        description="Time one macro-continuous sortie for each scheme and integrator (and a batch of 64), "
                    "and one micro-continuous sortie for N = 1000 ... 100000, with ratios against a "
                    "baseline measured in the same process, the cost-growth exponent in N and peak "
                    "memory, beside the paper's Table I.")
    p.add_argument("--quick", action="store_true", help="fewer repeats and no N = 100000 (for a smoke test)")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    from hive_supervisor.bench_macro import bench_macro, format_table as macro_table
    from swarm_sim.bench_micro import bench_micro, format_table as micro_table

    macro_rows = bench_macro(quick=args.quick)
    print(macro_table(macro_rows))
    print()
    micro = bench_micro(quick=args.quick)
    print(micro_table(micro))
    if args.json:
        write_json(args.json, {"macro": macro_rows, "micro": micro})
        print(f"wrote {args.json}")
    return 0
