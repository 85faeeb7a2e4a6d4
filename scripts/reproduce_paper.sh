#!/usr/bin/env bash
# Reproduce Section V of Berman, Nagpal & Halasz end to end and write a report.
#
#   scripts/reproduce_paper.sh [--quick] [--seed S] [--validation-runs R] [--out DIR]
#
# Runs `pollinate reproduce`: the paper's Tables II-IV evaluated in our macro and micro
# models, our optimiser on the three cases (uniform and non-uniform open loop; wind closed
# loop at N = 3000 and 1500, with and without wind estimation), and the paper's Metropolis
# for the same wall time. Writes DIR/report.md (default out/reproduce, or
# out/reproduce-quick with --quick) and one `pollinate optimize` directory per case.
# The full run takes roughly 15-30 minutes on 2 cores; --quick a few minutes.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"

QUICK=0
OUT=""
ARGS=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --quick) QUICK=1; ARGS+=(--quick); shift ;;
        --out) OUT="${2:?--out needs a value}"; shift 2 ;;
        --seed|--validation-runs) ARGS+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
        -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) printf 'reproduce_paper: unknown option %s\n' "$1" >&2; exit 2 ;;
    esac
done
if [[ -z "$OUT" ]]; then
    OUT="$REPO/out/reproduce"
    [[ $QUICK -eq 1 ]] && OUT="$REPO/out/reproduce-quick"
fi

if [[ -x "$VENV/bin/pollinate" ]]; then
    POLLINATE=("$VENV/bin/pollinate")
else
    # source checkout without an installed venv: run the CLI from the packages
    export PYTHONPATH="$REPO/field_world:$REPO/bee_agent:$REPO/hive_supervisor:$REPO/swarm_sim${PYTHONPATH:+:$PYTHONPATH}"
    PY="${PYTHON:-python3}"
    [[ -x "$VENV/bin/python" ]] && PY="$VENV/bin/python"
    POLLINATE=("$PY" -c 'import sys; from pollinate.cli import main; sys.exit(main())')
fi

"${POLLINATE[@]}" reproduce "${ARGS[@]}" --out "$OUT"
echo "report: $OUT/report.md"
