"""``pollinate``: the offline tools (layout, evaluate, compare, optimize, reproduce, bench, animate).

Each subcommand is a module of this package with ``add_parser(subparsers)`` and
``run(args) -> int``. A bad option or input file ends with one line naming it and
exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = ("layout", "evaluate", "compare", "optimize", "reproduce", "bench", "animate")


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


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"pollinate {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
