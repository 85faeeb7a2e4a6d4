"""``pollinate``: the offline tools (layout, evaluate, compare, optimize, reproduce, bench, fidelity, animate,
failures-report).

Each subcommand is a module of this package with ``add_parser(subparsers)`` and
``run(args) -> int``. A bad option or input file ends with one line naming it and
exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = ("layout", "evaluate", "compare", "optimize", "reproduce", "bench", "fidelity", "animate",
               "failures_report")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pollinate",
        description="Optimise and evaluate stochastic pollination strategies for a swarm of robotic "
                    "bees (Berman, Nagpal & Halasz) with the macro- and micro-continuous models.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


#: Micro runs averaged by one command (``--runs``, ``--validation-runs``).
MAX_RUNS = 10_000


def check_options(args) -> None:
    """The numbers and paths every subcommand shares, checked before any work (the same
    limits as the hive node's parameters: :mod:`bee_agent.checks`). ``ValueError`` names
    the option."""
    import os

    from bee_agent.checks import InvalidValue, budget_value, seed_value, swarm_size, whole_number

    try:
        if getattr(args, "seed", None) is not None:
            seed_value(args.seed, "--seed")
        if getattr(args, "robots", None) is not None or getattr(args, "shards", None) is not None:
            swarm_size(args.robots if getattr(args, "robots", None) is not None else 1,
                       getattr(args, "shards", None) or 1, robots_name="--robots", shards_name="--shards")
        if getattr(args, "budget", None) is not None:
            budget_value(args.budget, "--budget")
        for name in ("runs", "validation_runs"):
            if getattr(args, name, None) is not None:
                whole_number(getattr(args, name), "--" + name.replace("_", "-"),
                             minimum=1 if name == "runs" else 0, maximum=MAX_RUNS)
    except InvalidValue as exc:
        raise ValueError(str(exc)) from None
    for name in ("json", "plot"):
        path = getattr(args, name, None)
        if path and os.path.isdir(path):
            raise ValueError(f"--{name} {path}: is a folder; give a file name")
    out = getattr(args, "out", None)
    if out and os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"--out {out}: exists and is not a folder")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_options(args)
        return int(args.run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"pollinate {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:          # an output path that cannot be written: name it, no traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pollinate {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except (MemoryError, RecursionError) as exc:
        print(f"pollinate {args.command}: error: the input is too large ({type(exc).__name__})", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
