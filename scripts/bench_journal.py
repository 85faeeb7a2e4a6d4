"""Cost of the experiment journal: the in-process closed loop with and without it (same process).

    python scripts/bench_journal.py [--scenario PATH] [--repeats R]

Prints a table: wall time per closed loop without the journal (the baseline), with it, the
difference, and the journal's appends and size. Each run journals into a fresh temporary folder.
"""

import argparse
import os
import statistics
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=os.path.join(REPO, "tests", "data", "ros_small.yaml"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--budget", type=int, default=30)
    args = ap.parse_args(argv)

    from field_world.scenario import load_scenario
    from hive_supervisor.journal import JOURNAL_NAME, read_journal
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process

    sc = load_scenario(args.scenario)

    def once(journal):
        strat = build_strategy(sc, strategy="closed", budget=args.budget, seed=0)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            run_closed_loop_in_process(sc, strat, seed=0, shard_count=2, journal_dir=d if journal else None)
            dt = time.perf_counter() - t0
            info = (len(read_journal(os.path.join(d, JOURNAL_NAME))[0]),
                    os.path.getsize(os.path.join(d, JOURNAL_NAME))) if journal else (0, 0)
        return dt, info

    once(False)                       # warm-up (numba kernels, caches)
    base, jour, info = [], [], (0, 0)
    for _ in range(args.repeats):
        base.append(once(False)[0])
        dt, info = once(True)
        jour.append(dt)
    b, j = statistics.median(base), statistics.median(jour)
    print(f"scenario {sc.name}, {sc.objective.sorties} sorties, 2 shards, budget {args.budget}, "
          f"median of {args.repeats}")
    print(f"{'variant':<22}{'wall s':>10}")
    print(f"{'no journal (baseline)':<22}{b:>10.4f}")
    print(f"{'journal (fsync)':<22}{j:>10.4f}")
    print(f"{'difference':<22}{j - b:>10.4f}   ({info[0]} lines, {info[1]} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
