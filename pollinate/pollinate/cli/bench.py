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
    p.add_argument("--scale", action="store_true",
                   help="also the planning-scale cases, each beside the old path in the same run: batch sizes "
                        "1/3/16/64 (batch path vs the old one padded to 16), one macro sortie and one adjoint "
                        "gradient (stored vs checkpointed) on the uniform, field-16x and field-100x fields, "
                        "closed-loop planning per sortie on wind (today vs reuse_library vs reuse_library + "
                        "plan_time_limit 1 s, budget 1500), and N = 10^6 robots on every core (blocks); "
                        "minutes. With --quick: small sizes (seconds)")
    p.add_argument("--big", action="store_true",
                   help="only the big-field cases of issue 13 (no other row): one macro sortie on the uniform, "
                        "field-16x and field-100x fields with the plain kernel beside the tiled one and "
                        "flush_subnormals (interleaved, ratio, bit-identity), one adjoint gradient on 16x and 100x "
                        "(plain vs tiled), `pollinate optimize` on field-16x with the default budget (wall time, "
                        "peak RSS; --big-optimize-100x adds field-100x) and N = 10^6 micro robots (robot-steps/s "
                        "per core, 1 and every core); minutes")
    p.add_argument("--big-optimize-100x", action="store_true",
                   help="with --big: also `pollinate optimize` on field-100x (about ten minutes or more)")
    p.add_argument("--closed-loop", action="store_true",
                   help="also closed-loop planning per sortie on wind (N = 3000, 5 sorties, micro model in "
                        "process): the default planner and --incremental one after the other in this run, for "
                        "every seed of --seeds, without and with wind estimation; mean planning s per sortie, "
                        "final micro f1/f2, ratio default/incremental (~15 min on 2 cores; with --quick: "
                        "seed 0, N = 600, 2 sorties, no wind estimation)")
    p.add_argument("--seeds", default="0-4", metavar="A-B|A,B,..",
                   help="seeds of --closed-loop (default 0-4)")
    p.add_argument("--only-closed-loop", action="store_true",
                   help="run the --closed-loop cases alone (skip the macro and micro tables)")
    p.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    p.set_defaults(run=run)
    return p


def parse_seeds(text: str) -> tuple:
    """``"0-4"`` or ``"0,2,5"`` -> a tuple of seeds (ValueError naming ``--seeds``)."""
    try:
        if "-" in text.strip("-"):
            a, b = text.split("-", 1)
            seeds = tuple(range(int(a), int(b) + 1))
        else:
            seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"--seeds: expected A-B or A,B,.. (integers), got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(seeds) > 100:
        raise ValueError(f"--seeds: expected 1..100 seeds >= 0, got {text!r}")
    return seeds


def run(args) -> int:
    if args.big:
        out = run_big(quick=args.quick, optimize_100x=args.big_optimize_100x)
        if args.json:
            write_json(args.json, out)
            print(f"wrote {args.json}")
        return 0
    from hive_supervisor.bench_macro import bench_macro, format_table as macro_table
    from swarm_sim.bench_micro import bench_micro, format_table as micro_table

    seeds = parse_seeds(args.seeds)
    if args.only_closed_loop:
        args.closed_loop = True
    out = {}
    if not args.only_closed_loop:
        macro_rows = bench_macro(quick=args.quick)
        print(macro_table(macro_rows))
        print()
        micro = bench_micro(quick=args.quick)
        print(micro_table(micro))
        out = {"macro": macro_rows, "micro": micro}
    if args.scale:
        out.update(run_scale(quick=args.quick))
    if args.closed_loop:
        out["closed_loop"] = run_closed_loop(seeds=seeds, quick=args.quick)
    if args.json:
        write_json(args.json, out)
        print(f"wrote {args.json}")
    return 0


def run_scale(quick=False) -> dict:
    """The ``--scale`` cases (printed as they finish); returns their rows."""
    import os

    from hive_supervisor.bench_macro import bench_batches, bench_fields, bench_planning, format_scale_tables
    from swarm_sim.bench_micro import bench_blocks, format_blocks_table

    print(f"\nplanning-scale cases ({os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} at the start)")
    batches = bench_batches(sizes=(1, 3, 16) if quick else (1, 3, 16, 64), repeats=1 if quick else 3)
    batches += bench_batches(scenario="field-16x", sizes=(1, 3) if quick else (1, 3, 16), repeats=1)
    print(format_scale_tables(batches, [], []), flush=True)
    fields = bench_fields(scenarios=("uniform", "field-16x") if quick else ("uniform", "field-16x", "field-100x"))
    print(format_scale_tables([], fields, []), flush=True)
    planning = bench_planning(sorties=2 if quick else 3, budget=60 if quick else 1500,
                              time_limit=0.3 if quick else 1.0)
    print(format_scale_tables([], [], planning), flush=True)
    blocks = bench_blocks(n_robots=20_000 if quick else 1_000_000, steps=50 if quick else 300)
    print()
    print(format_blocks_table(blocks))
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    return {"batches": batches, "fields": fields, "planning": planning, "micro_blocks": blocks}


def run_big(quick=False, optimize_100x=False) -> dict:
    """The ``--big`` cases (issue 13 targets; printed as they finish); returns their rows."""
    import datetime
    import os

    from hive_supervisor.bench_macro import bench_gradients, bench_kernels, bench_optimize, format_big_tables
    from swarm_sim.bench_micro import bench_blocks, format_blocks_table

    print(f"big-field cases, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, "
          f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    kernels = bench_kernels(scenarios=("uniform", "field-16x") if quick else ("uniform", "field-16x", "field-100x"),
                            repeats=1 if quick else 3)
    print(format_big_tables(kernels, [], []), flush=True)
    gradients = bench_gradients(scenarios=("field-16x",) if quick else ("field-16x", "field-100x"))
    print(format_big_tables([], gradients, []), flush=True)
    optimize = [] if quick else [bench_optimize(scenario="field-16x")]
    if optimize_100x and not quick:
        optimize.append(bench_optimize(scenario="field-100x"))
    print(format_big_tables([], [], optimize), flush=True)
    blocks = bench_blocks(n_robots=20_000 if quick else 1_000_000, steps=50 if quick else 300)
    print()
    print(format_blocks_table(blocks))
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    return {"kernels": kernels, "gradients": gradients, "optimize": optimize, "micro_blocks": blocks}
def run_closed_loop(seeds=(0, 1, 2, 3, 4), quick=False) -> list:
    """The ``--closed-loop`` cases (:mod:`pollinate.bench_closed_loop`), printed as they finish."""
    import datetime
    import os

    from ..bench_closed_loop import HEADER, bench_closed_loop, format_table

    print(f"\nclosed-loop planning on wind, default vs incremental ({os.cpu_count()} cores; load average "
          f"{os.getloadavg()[0]:.2f} at the start, {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC)")
    print(HEADER, flush=True)
    kw = dict(seeds=seeds[:1], wind_estimation=(False,), robots=600, sorties=2) if quick else dict(seeds=seeds)
    rows = bench_closed_loop(progress=lambda line: print(line, flush=True), **kw)
    print()
    print(format_table(rows))
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
    return rows
