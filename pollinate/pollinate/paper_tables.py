"""Evaluate the paper's Tables II, III and IV under both models, both accountings and
every macro scheme, and print a Markdown table (the README's "Paper tables" section).

    .venv/bin/python scripts/paper_tables.py [--runs 30] [--seed 0] [--out FILE.md]
    .venv/bin/python -m pollinate.paper_tables ...        (the same)

Micro figures are the metrics of the mean visit map over ``--runs`` runs (as the paper
averages 30 runs); Table IV is evaluated in the micro model with the scenario's wind
[1, -2] ft/s, which the macro model does not know.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import os

from hive_supervisor.evaluation import evaluate_macro
from hive_supervisor.macro import SCHEMES
from hive_supervisor.metrics import ACCOUNTINGS
from .cli.common import load_checked
from .evaluation import micro_runs, score_micro_runs

CASES = (
    ("II", "uniform", "paper-table-2", "f2 = 0.958 (macro)"),
    ("III", "nonuniform", "paper-table-3", "macro 'closely yields the target', micro 'approximately' ratio 2"),
    ("IV", "wind", "paper-table-4", "no figure given (Fig. 5: N = 3000 covers most of the field)"),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30, help="micro runs averaged (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="micro seed (default 0)")
    ap.add_argument("--out", help="also write the Markdown to this file")
    args = ap.parse_args(argv)
    if args.runs < 1:
        print("paper_tables: --runs: must be >= 1", file=sys.stderr)
        return 2
    t0 = time.time()
    lines = ["| table | scenario | model | scheme | accounting | f1 | f2 | f3 | cultivar 1 / 2 mean visits | paper reports |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for table, scen, params_name, reported in CASES:
        scenario, params = load_checked(scen, params_name)
        rows = []
        per_run = micro_runs(scenario, params, runs=args.runs, seed=args.seed)
        for acc in ACCOUNTINGS:
            for scheme in SCHEMES:
                rows.append(("macro", scheme, acc, evaluate_macro(scenario, params, scheme=scheme, accounting=acc)))
            rows.append((f"micro ({args.runs} runs)", "-", acc,
                         score_micro_runs(scenario.layout, per_run, acc)))
        for model, scheme, acc, r in rows:
            means = " / ".join(f"{v:.1f}" for v in r["cultivar_mean_visits"].values())
            lines.append(f"| {table} | {scen} | {model} | {scheme} | {acc} | {r['f1']:.3f} | {r['f2']:.3f} | "
                         f"{r['f3']:.0f} | {means} | {reported} |")
    text = "\n".join(lines)
    footer = (f"\nMeasured {time.strftime('%Y-%m-%d')} on {platform.machine()} ({platform.processor() or 'cpu'}), "
              f"{os.cpu_count()} cores, in {time.time() - t0:.0f} s; micro seed {args.seed}.")
    print(text + footer)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text + footer + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
