#!/usr/bin/env bash
# Run one pollination experiment over ROS 2: field_world_node, K swarm_sim_node shards and
# hive_supervisor_node as separate processes on this machine, in a DDS domain of their own.
#
#   scripts/run_experiment.sh [--scenario NAME|PATH] [--shards K] [--out DIR] [--domain-id ID]
#                             [--seed S] [--budget B] [--robots N] [--sortie-duration T]
#                             [--sorties BETA] [--strategy open|closed] [--optimizer NAME]
#                             [--sortie-timeout SEC] [--wind-estimation] [--target-margin FRAC]
#
# Defaults: the built-in wind scenario, 1 shard, seed 0, --out out/experiment-<scenario>-seed<S>,
# a domain id derived from this shell's PID (1..39; the tests use 40..99). The swarm's wind is the scenario's
# (passed to the swarm_sim shards only; the hive never sees it).
#
# Uses `ros2 run <pkg> <exe>` when a ros2 command exists, else the same executables from
# .venv/bin (this project's PyPI-wheel set-up has no ros2cli). Waits for the hive, then stops
# the other nodes (SIGINT, SIGTERM after a grace period, SIGKILL as a last resort), prints the
# per-sortie table and where the results are. Exit status: the hive's (0 done, 1 failed e.g.
# a shard's upload timed out, 2 configuration error), or 1 if any other node failed.
# All traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
# Environment: VENV (default <repo>/.venv), GRACE (seconds between the stop signals, default 5),
# LAST_SIGNAL (default KILL; ABRT with PYTHONFAULTHANDLER=1 dumps the stack of a node that hangs).
set -uo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"
GRACE="${GRACE:-5}"

SCENARIO=wind
SHARDS=1
OUT=""
DOMAIN_ID=""
SEED=0
HIVE_EXTRA=()

usage() { sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; }
die() { printf 'run_experiment: %s\n' "$*" >&2; exit 2; }
need() { [[ $# -ge 2 && -n "$2" ]] || die "$1 needs a value"; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --scenario) need "$@"; SCENARIO="$2"; shift 2 ;;
        --shards) need "$@"; SHARDS="$2"; shift 2 ;;
        --out) need "$@"; OUT="$2"; shift 2 ;;
        --domain-id) need "$@"; DOMAIN_ID="$2"; shift 2 ;;
        --seed) need "$@"; SEED="$2"; shift 2 ;;
        --budget) need "$@"; HIVE_EXTRA+=(-p "budget:=$2"); shift 2 ;;
        --robots) need "$@"; HIVE_EXTRA+=(-p "robots:=$2"); shift 2 ;;
        --sortie-duration) need "$@"; HIVE_EXTRA+=(-p "sortie_duration:=$2"); shift 2 ;;
        --sorties) need "$@"; HIVE_EXTRA+=(-p "sorties:=$2"); shift 2 ;;
        --strategy) need "$@"; HIVE_EXTRA+=(-p "strategy:=$2"); shift 2 ;;
        --optimizer) need "$@"; HIVE_EXTRA+=(-p "optimizer:=$2"); shift 2 ;;
        --sortie-timeout) need "$@"; HIVE_EXTRA+=(-p "sortie_timeout:=$2"); shift 2 ;;
        --target-margin) need "$@"; HIVE_EXTRA+=(-p "target_margin:=$2"); shift 2 ;;
        --wind-estimation) HIVE_EXTRA+=(-p "wind_estimation:=true"); shift ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown option $1 (see --help)" ;;
    esac
done

[[ "$SHARDS" =~ ^[1-9][0-9]*$ ]] || die "--shards: expected a positive integer, got $SHARDS"
[[ "$SEED" =~ ^[0-9]+$ ]] || die "--seed: expected a non-negative integer, got $SEED"
if [[ -z "$DOMAIN_ID" ]]; then DOMAIN_ID=$(( 1 + $$ % 39 )); fi   # 1..39; the test suite uses 40..99
[[ "$DOMAIN_ID" =~ ^[0-9]+$ && "$DOMAIN_ID" -le 232 ]] || die "--domain-id: expected 0..232, got $DOMAIN_ID"
[[ -x "$VENV/bin/python" ]] || die "no $VENV: run scripts/setup_env.sh (make setup) first"

# A scenario given as a file is passed on as an absolute path (the nodes may run elsewhere).
if [[ -f "$SCENARIO" ]]; then SCENARIO="$(cd "$(dirname "$SCENARIO")" && pwd)/$(basename "$SCENARIO")"; fi

# ---------------------------------------------------------------- environment
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE          # let the venv's python bootstrap its own libraries
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="$DOMAIN_ID"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONUNBUFFERED=1
export RCUTILS_LOGGING_BUFFERED_STREAM=0

# The scenario's name and wind (python run from / so that the source folders in the repo
# root cannot shadow the installed packages).
SCEN_INFO="$(cd / && "$VENV/bin/python" - "$SCENARIO" <<'EOF'
import sys
from field_world.scenario import ScenarioError, load_scenario
try:
    s = load_scenario(sys.argv[1])
except ScenarioError as exc:
    sys.exit(f"run_experiment: {exc}")
w = s.wind or (0.0, 0.0)
print(s.name, float(w[0]), float(w[1]))
EOF
)" || exit 2
read -r SCEN_NAME WIND_X WIND_Y <<< "$SCEN_INFO"

[[ -n "$OUT" ]] || OUT="$REPO/out/experiment-$SCEN_NAME-seed$SEED"
mkdir -p "$OUT" || die "cannot create $OUT"
OUT="$(cd "$OUT" && pwd)"
LOG="$OUT/log"
mkdir -p "$LOG"
export ROS_LOG_DIR="$LOG/ros"
rm -f "$OUT/result.json" "$OUT/ros_run.json" "$OUT/sorties.tsv"

CFG_FIELD="$REPO/field_world/config/field_world_node.yaml"
CFG_SWARM="$REPO/swarm_sim/config/swarm_sim_node.yaml"
CFG_HIVE="$REPO/hive_supervisor/config/hive_supervisor_node.yaml"

if command -v ros2 >/dev/null 2>&1; then
    run_node() { local pkg="$1" exe="$2"; shift 2; exec ros2 run "$pkg" "$exe" "$@"; }
    HOW="ros2 run"
else
    run_node() { local exe="$2"; shift 2; exec "$VENV/bin/$exe" "$@"; }
    HOW="$VENV/bin"
fi

# ---------------------------------------------------------------- start the nodes
declare -A PIDS=()          # name -> pid
ORDER=()
start() {  # start NAME PKG EXE ARGS...
    local name="$1"; shift
    ( cd "$OUT" && run_node "$@" ) >"$LOG/$name.log" 2>&1 &
    PIDS[$name]=$!
    ORDER+=("$name")
}

stop_all() {  # SIGINT, then SIGTERM after $GRACE s, then SIGKILL; records exit codes in RCS
    local name pid t sig
    for sig in INT TERM "${LAST_SIGNAL:-KILL}"; do
        local alive=()
        for name in "${ORDER[@]}"; do
            [[ "$name" == hive ]] && continue
            [[ -n "${RCS[$name]+x}" ]] && continue
            pid="${PIDS[$name]}"
            if kill -0 "$pid" 2>/dev/null; then
                kill -s "$sig" "$pid" 2>/dev/null
                [[ "$sig" != INT ]] && echo "run_experiment: $name (pid $pid) did not stop on the previous signal; sent SIG$sig"
                [[ "$sig" != INT ]] && FORCED[$name]=$sig
                alive+=("$name")
            else
                wait "$pid" 2>/dev/null; RCS[$name]=$?
            fi
        done
        [[ ${#alive[@]} -eq 0 ]] && return
        for ((t = 0; t < GRACE * 10; t++)); do
            local still=0
            for name in "${alive[@]}"; do
                [[ -n "${RCS[$name]+x}" ]] && continue
                if kill -0 "${PIDS[$name]}" 2>/dev/null; then still=1; else wait "${PIDS[$name]}" 2>/dev/null; RCS[$name]=$?; fi
            done
            [[ $still -eq 0 ]] && return
            sleep 0.1
        done
    done
}

declare -A RCS=()
declare -A FORCED=()
on_signal() {
    echo "run_experiment: interrupted; stopping the nodes"
    kill -INT "${PIDS[hive]}" 2>/dev/null
    wait "${PIDS[hive]}" 2>/dev/null
    RCS[hive]=130
    stop_all
    exit 130
}
trap on_signal INT TERM

T0=$(date +%s%N)
echo "run_experiment: scenario $SCEN_NAME ($SCENARIO), $SHARDS shard(s), seed $SEED, ROS_DOMAIN_ID=$DOMAIN_ID (localhost only), nodes via $HOW"
echo "run_experiment: logs in $LOG"

start field field_world field_world_node --ros-args --params-file "$CFG_FIELD" -p "scenario:=$SCENARIO"
for ((k = 0; k < SHARDS; k++)); do
    start "swarm_$k" swarm_sim swarm_sim_node --ros-args -r "__node:=swarm_sim_$k" --params-file "$CFG_SWARM" \
        -p "shard_index:=$k" -p "shard_count:=$SHARDS" -p "wind_x:=$WIND_X" -p "wind_y:=$WIND_Y"
done
start hive hive_supervisor hive_supervisor_node --ros-args --params-file "$CFG_HIVE" -p "scenario:=$SCENARIO" \
    -p "shard_count:=$SHARDS" -p "seed:=$SEED" -p "out_dir:=$OUT" "${HIVE_EXTRA[@]}"
PIDLIST=""; for name in "${ORDER[@]}"; do PIDLIST+="$name=${PIDS[$name]} "; done
echo "run_experiment: started ${PIDLIST% }"

# Stream the hive's log while it runs.
tail -n +1 -F --pid="${PIDS[hive]}" "$LOG/hive.log" 2>/dev/null | sed -u 's/^/[hive] /' &
TAIL_PID=$!

wait "${PIDS[hive]}"
RCS[hive]=$?
wait "$TAIL_PID" 2>/dev/null
T1=$(date +%s%N)

# Did any other node die before the hive finished?
EARLY=()
for name in "${ORDER[@]}"; do
    [[ "$name" == hive ]] && continue
    if ! kill -0 "${PIDS[$name]}" 2>/dev/null; then
        wait "${PIDS[$name]}" 2>/dev/null; RCS[$name]=$?; EARLY+=("$name")
    fi
done
stop_all

# ---------------------------------------------------------------- report
STATUS=0
echo
echo "run_experiment: node exit codes:"
for name in "${ORDER[@]}"; do
    rc="${RCS[$name]:-?}"
    note=""
    if [[ " ${EARLY[*]-} " == *" $name "* && "$name" != hive ]]; then note=" (exited before the hive finished)"; fi
    if [[ -n "${FORCED[$name]+x}" ]]; then note="$note (needed SIG${FORCED[$name]})"; fi
    printf '  %-10s %s%s   log: %s\n' "$name" "$rc" "$note" "$LOG/$name.log"
    if [[ "$name" == hive ]]; then
        [[ "$rc" == 0 ]] || STATUS="$rc"
    elif [[ "$rc" != 0 || "${FORCED[$name]:-}" == KILL ]]; then
        [[ "$STATUS" == 0 ]] && STATUS=1
        echo "  -> $name failed; last lines of its log:"; tail -n 5 "$LOG/$name.log" | sed 's/^/     /'
    fi
done
if [[ -n "${FORCED[*]-}" && " ${FORCED[*]} " == *KILL* ]]; then
    "$VENV/bin/fastdds" shm clean >/dev/null 2>&1 || true      # segments left by a SIGKILLed process
fi

if [[ -f "$OUT/sorties.tsv" ]]; then
    echo
    echo "per-sortie table ($OUT/sorties.tsv; f1..f3 are the cumulative metrics after each sortie):"
    if command -v column >/dev/null 2>&1; then column -t -s $'\t' "$OUT/sorties.tsv" | sed 's/^/  /'
    else sed 's/^/  /' "$OUT/sorties.tsv"; fi
fi
echo
MS=$(( (T1 - T0) / 1000000 ))
printf 'run_experiment: wall time %d.%01d s (hive %s)\n' $(( MS / 1000 )) $(( MS % 1000 / 100 )) \
    "$([[ "${RCS[hive]}" == 0 ]] && echo done || echo "FAILED, exit ${RCS[hive]}")"
if [[ -f "$OUT/result.json" ]]; then
    echo "run_experiment: results in $OUT (result.json, params.yaml, plots, ros_run.json, sorties.tsv)"
else
    echo "run_experiment: no result.json in $OUT; see $LOG/hive.log"
fi
exit "$STATUS"
