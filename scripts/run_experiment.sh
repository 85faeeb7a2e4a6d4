#!/usr/bin/env bash
# Run one pollination experiment over ROS 2: field_world_node, K swarm_sim_node shards and
# hive_supervisor_node as separate processes on this machine, in a DDS domain of their own.
#
#   scripts/run_experiment.sh [--scenario NAME|PATH] [--shards K] [--out DIR] [--domain-id ID]
#                             [--seed S] [--budget B] [--robots N] [--sortie-duration T]
#                             [--sorties BETA] [--strategy open|closed] [--optimizer NAME]
#                             [--sortie-timeout SEC] [--wind-estimation] [--estimate-failures]
#                             [--target-margin FRAC]
#                             [--via auto|ros2|venv] [--key-file PATH] [--fresh]
#                             [--on-shard-loss fail|reassign] [--shard-loss-timeout SEC]
#                             [--upload-period SEC] [--plan-at-landed-fraction FRAC] [--plan-deadline SEC]
#
# Defaults: the built-in wind scenario, 1 shard, seed 0, --out out/experiment-<scenario>-seed<S>
# (the scenario's name slugged to [A-Za-z0-9._-]), and a domain id in 1..39 that no other run of
# this script on this machine holds (a lock file per id in /tmp/bee-swarm-domain-locks; an
# explicit --domain-id held by another run is refused). The swarm's wind is the scenario's
# (passed to the swarm_sim shards only; the hive never sees it). Results already in --out are
# never deleted: the hive resumes the experiment journaled there, or with --fresh starts over
# after moving the folder's files into previous-<timestamp>/.
# Every broadcast and upload is signed (HMAC-SHA256) with the run's key: --key-file PATH, else
# DIR/run.key, created (mode 0600) when it does not exist; every node gets its path
# (docs/SECURITY.md).
# Batched uploads (hive parameters, docs/ROS.md): --upload-period SEC (simulated s between a
# shard's batches, a whole number of the scenario's dt; 0 = one upload), --plan-at-landed-fraction
# FRAC (plan the next sortie once FRAC of the swarm has landed; 0 < FRAC <= 1), --plan-deadline
# SEC (wall-clock s after a broadcast; 0 = none); checked against the scenario before any node starts.
#
# --via: `ros2 run <pkg> <exe>` (ros2), the executables in .venv/bin (venv), or ros2 when a
# ros2 command exists (auto, the default). Through ros2 the two lifecycle nodes (field_world
# and every shard) start with autostart:=false and the script drives them with
# `ros2 lifecycle set <node> configure`, then `activate` (each call bounded by LIFECYCLE_TIMEOUT
# seconds, retried while the node is not yet discovered; a node that does not reach active stops
# the run, exit 1); from .venv/bin they configure and activate themselves. Each node runs in
# its own process group; signals go to the whole group. When the hive ends, the others get SIGINT, SIGTERM after a grace period,
# SIGKILL as a last resort; no process is left behind. SIGINT/SIGTERM to this script stop the
# hive first (it keeps what it has on disk), then the rest, in the same way.
# --on-shard-loss, --shard-loss-timeout: the hive's on_shard_loss and shard_loss_timeout (a shard
# silent that long while its upload is missing is lost; fail = the sortie fails naming it, the
# default; reassign = a live shard flies its share from the lost shard's own stream: the same
# result). With reassign a shard that dies before the hive finishes is reported but is no failure.
# Exit status: the hive's (0 done, 1 failed e.g. a shard's upload timed out, 2 configuration
# error), 1 if any other node failed (under reassign: a shard dying is not), 2 for a bad option,
# 130/143 when interrupted by SIGINT/SIGTERM.
# All traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
# Environment: VENV (default <repo>/.venv), GRACE (seconds between the stop signals, default 5),
# BEE_DOMAIN_RANGE (LO-HI the domain id is picked from, default 1-39), BEE_DOMAIN_LOCK_DIR,
# LIFECYCLE_TIMEOUT (seconds for each node to reach a lifecycle state via ros2, default 60),
# LAST_SIGNAL (default KILL; ABRT with PYTHONFAULTHANDLER=1 dumps the stack of a node that hangs).
set -uo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"
GRACE="${GRACE:-5}"
LIFECYCLE_TIMEOUT="${LIFECYCLE_TIMEOUT:-60}"

SCENARIO=wind
SHARDS=1
OUT=""
DOMAIN_ID=""
SEED=0
HIVE_EXTRA=()
UPLOAD_PERIOD=0
LANDED_FRACTION=1
PLAN_DEADLINE=0
KEY_FILE=""
VIA=auto
ON_SHARD_LOSS=fail

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"; }   # the header above
die() { printf 'run_experiment: %s\n' "$*" >&2; exit 2; }
need() { [[ $# -ge 2 && -n "$2" ]] || die "$1 needs a value"; }
# Option values are checked here, so that nothing but a plain number or word reaches a node's
# `-p name:=value` (parsed as YAML there).
int_opt() { [[ "$2" =~ ^[0-9]{1,12}$ ]] || die "$1: expected a non-negative integer, got '$2'"; }
float_opt() { [[ "$2" =~ ^[0-9]{1,12}(\.[0-9]{0,12})?([eE][-+]?[0-9]{1,3})?$ ]] \
    || die "$1: expected a non-negative decimal number, got '$2'"; }
as_float() { if [[ "$1" =~ [.eE] ]]; then printf '%s' "$1"; else printf '%s.0' "$1"; fi; }   # 5 -> 5.0 (a double)
word_opt() { [[ "$2" =~ ^[A-Za-z][A-Za-z0-9_-]{0,63}$ ]] || die "$1: expected a name ([A-Za-z][A-Za-z0-9_-]*), got '$2'"; }

while [[ $# -gt 0 ]]; do
    case "$1" in
        --scenario) need "$@"; SCENARIO="$2"; shift 2 ;;
        --shards) need "$@"; SHARDS="$2"; shift 2 ;;
        --out) need "$@"; OUT="$2"; shift 2 ;;
        --domain-id) need "$@"; DOMAIN_ID="$2"; shift 2 ;;
        --seed) need "$@"; SEED="$2"; shift 2 ;;
        --budget) need "$@"; int_opt "$1" "$2"; HIVE_EXTRA+=(-p "budget:=$2"); shift 2 ;;
        --robots) need "$@"; int_opt "$1" "$2"; HIVE_EXTRA+=(-p "robots:=$2"); shift 2 ;;
        --sortie-duration) need "$@"; float_opt "$1" "$2"; HIVE_EXTRA+=(-p "sortie_duration:=$(as_float "$2")"); shift 2 ;;
        --sorties) need "$@"; int_opt "$1" "$2"; HIVE_EXTRA+=(-p "sorties:=$2"); shift 2 ;;
        --strategy) need "$@"; word_opt "$1" "$2"; HIVE_EXTRA+=(-p "strategy:=$2"); shift 2 ;;
        --optimizer) need "$@"; word_opt "$1" "$2"; HIVE_EXTRA+=(-p "optimizer:=$2"); shift 2 ;;
        --sortie-timeout) need "$@"; float_opt "$1" "$2"; HIVE_EXTRA+=(-p "sortie_timeout:=$(as_float "$2")"); shift 2 ;;
        --target-margin) need "$@"; float_opt "$1" "$2"; HIVE_EXTRA+=(-p "target_margin:=$(as_float "$2")"); shift 2 ;;
        --wind-estimation) HIVE_EXTRA+=(-p "wind_estimation:=true"); shift ;;
        --estimate-failures) HIVE_EXTRA+=(-p "estimate_failures:=true"); shift ;;
        --fresh) HIVE_EXTRA+=(-p "fresh:=true"); shift ;;
        --upload-period) need "$@"; float_opt "$1" "$2"; UPLOAD_PERIOD="$2"; shift 2 ;;
        --plan-at-landed-fraction) need "$@"; float_opt "$1" "$2"; LANDED_FRACTION="$2"; shift 2 ;;
        --plan-deadline) need "$@"; float_opt "$1" "$2"; PLAN_DEADLINE="$2"; shift 2 ;;
        --key-file) need "$@"; KEY_FILE="$2"; shift 2 ;;
        --on-shard-loss) need "$@"; [[ "$2" =~ ^(fail|reassign)$ ]] \
            || die "--on-shard-loss: expected fail or reassign, got '$2'"
            ON_SHARD_LOSS="$2"; HIVE_EXTRA+=(-p "on_shard_loss:=$2"); shift 2 ;;
        --shard-loss-timeout) need "$@"; float_opt "$1" "$2"; LOSS_TIMEOUT="$2"; HIVE_EXTRA+=(-p "shard_loss_timeout:=$(as_float "$2")"); shift 2 ;;
        --via) need "$@"; VIA="$2"; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) die "unknown option $1 (see --help)" ;;
    esac
done

[[ "$SHARDS" =~ ^[1-9][0-9]{0,3}$ ]] || die "--shards: expected a positive integer (at most 9999), got '$SHARDS'"
[[ "$SEED" =~ ^[0-9]{1,19}$ ]] || die "--seed: expected a non-negative integer, got '$SEED'"
[[ -z "$DOMAIN_ID" || ( "$DOMAIN_ID" =~ ^[0-9]{1,3}$ && "$DOMAIN_ID" -le 232 ) ]] \
    || die "--domain-id: expected 0..232, got '$DOMAIN_ID'"
[[ "$ON_SHARD_LOSS" == reassign && "${LOSS_TIMEOUT:-5}" =~ ^[0.]+([eE].*)?$ ]] \
    && die "--on-shard-loss: reassign needs --shard-loss-timeout > 0 (a lost shard is noticed by its heartbeat)"
[[ "$VIA" =~ ^(auto|ros2|venv)$ ]] || die "--via: expected auto, ros2 or venv, got '$VIA'"
[[ -x "$VENV/bin/python" ]] || die "no $VENV: run scripts/setup_env.sh (make setup) first"

# A scenario given as a file is passed on as an absolute path (the nodes may run elsewhere).
if [[ -f "$SCENARIO" ]]; then SCENARIO="$(cd "$(dirname "$SCENARIO")" && pwd)/$(basename "$SCENARIO")"; fi

# ---------------------------------------------------------------- environment
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE          # let the venv's python bootstrap its own libraries
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONUNBUFFERED=1
export RCUTILS_LOGGING_BUFFERED_STREAM=0

# The scenario's name (slugged for paths: [A-Za-z0-9._-], no leading dot) and wind, one per
# line (python run from / so that the source folders in the repo root cannot shadow the
# installed packages).
SCEN_INFO="$(cd / && "$VENV/bin/python" - "$SCENARIO" "$UPLOAD_PERIOD" "$LANDED_FRACTION" "$PLAN_DEADLINE" <<'EOF'
import math, re, sys
from field_world.scenario import ScenarioError, load_scenario
try:
    s = load_scenario(sys.argv[1])
except ScenarioError as exc:
    sys.exit(f"run_experiment: {exc}")
except (OSError, RecursionError, MemoryError, UnicodeError) as exc:
    sys.exit(f"run_experiment: --scenario {sys.argv[1]}: cannot be read ({type(exc).__name__})")
from bee_agent.checks import landed_fraction_value, plan_deadline_value, upload_period_value
try:
    upload_period_value(float(sys.argv[2]), s.swarm.dt, "--upload-period")
    landed_fraction_value(float(sys.argv[3]), "--plan-at-landed-fraction")
    plan_deadline_value(float(sys.argv[4]), "--plan-deadline")
except ValueError as exc:
    sys.exit(f"run_experiment: {exc}")
w = s.wind or (0.0, 0.0)
if not all(math.isfinite(float(v)) for v in w):
    sys.exit(f"run_experiment: {sys.argv[1]}: wind: must be finite, got {list(w)}")
slug = re.sub(r"[^A-Za-z0-9._-]+", "_", str(s.name)).lstrip(".")[:64] or "scenario"
print(slug)
print(repr(float(w[0])))
print(repr(float(w[1])))
EOF
)" || exit 2
mapfile -t SCEN_LINES <<< "$SCEN_INFO"
[[ ${#SCEN_LINES[@]} -eq 3 ]] || die "could not read the scenario $SCENARIO"
SCEN_NAME="${SCEN_LINES[0]}" WIND_X="${SCEN_LINES[1]}" WIND_Y="${SCEN_LINES[2]}"

# ---------------------------------------------------------------- a domain id of its own
# One lock file per domain id, held (flock) for the life of this script and its nodes: two
# runs of it on this machine never share a domain.
LOCK_DIR="${BEE_DOMAIN_LOCK_DIR:-/tmp/bee-swarm-domain-locks}"
mkdir -p "$LOCK_DIR" 2>/dev/null && chmod 1777 "$LOCK_DIR" 2>/dev/null
take_domain() {  # take_domain ID -> 0 when this script now holds ID's lock
    local f="$LOCK_DIR/$1.lock"
    exec {DOMAIN_FD}>>"$f" || return 1
    chmod 0666 "$f" 2>/dev/null
    if flock -n "$DOMAIN_FD"; then return 0; fi
    exec {DOMAIN_FD}>&-
    return 1
}
if [[ -n "$DOMAIN_ID" ]]; then
    take_domain "$DOMAIN_ID" 2>/dev/null \
        || die "--domain-id: $DOMAIN_ID is held by another run of this script ($LOCK_DIR/$DOMAIN_ID.lock)"
else
    RANGE="${BEE_DOMAIN_RANGE:-1-39}"
    [[ "$RANGE" =~ ^([0-9]{1,3})-([0-9]{1,3})$ && ${BASH_REMATCH[1]} -le ${BASH_REMATCH[2]} && ${BASH_REMATCH[2]} -le 232 ]] \
        || die "BEE_DOMAIN_RANGE: expected LO-HI within 0..232, got '$RANGE'"
    LO=${BASH_REMATCH[1]} SPAN=$(( BASH_REMATCH[2] - BASH_REMATCH[1] + 1 ))
    for ((i = 0; i < SPAN; i++)); do
        cand=$(( LO + ($$ + i) % SPAN ))
        if take_domain "$cand" 2>/dev/null; then DOMAIN_ID=$cand; break; fi
    done
    [[ -n "$DOMAIN_ID" ]] || die "every domain id in $RANGE is held by another run of this script; pass --domain-id"
fi
export ROS_DOMAIN_ID="$DOMAIN_ID"

[[ -n "$OUT" ]] || OUT="$REPO/out/experiment-$SCEN_NAME-seed$SEED"
mkdir -p "$OUT" 2>/dev/null || die "--out: cannot create $OUT"
[[ -d "$OUT" && -w "$OUT" ]] || die "--out: $OUT is not a writable folder"
OUT="$(cd "$OUT" && pwd)"
LOG="$OUT/log"
mkdir -p "$LOG" || die "--out: cannot create $LOG"
export ROS_LOG_DIR="$LOG/ros"

# The run's signing key: shared by every node of this experiment, readable by its owner only
# (created in --out unless --key-file names one; a bad key file: one line, exit 2).
[[ -n "$KEY_FILE" ]] || KEY_FILE="$OUT/run.key"
CREATE_KEY=0; [[ "$KEY_FILE" == "$OUT/run.key" && ! -e "$KEY_FILE" ]] && CREATE_KEY=1
"$VENV/bin/python" -c 'import sys
from field_world.signing import SigningError, create_key_file, load_key_file
try:
    create_key_file(sys.argv[1]) if sys.argv[2] == "1" else load_key_file(sys.argv[1])
except (SigningError, OSError) as e:
    sys.exit(f"run_experiment: --key-file: {e}")' "$KEY_FILE" "$CREATE_KEY" || exit 2
KEY_FILE="$(cd "$(dirname "$KEY_FILE")" && pwd)/$(basename "$KEY_FILE")"

CFG_FIELD="$REPO/field_world/config/field_world_node.yaml"
CFG_SWARM="$REPO/swarm_sim/config/swarm_sim_node.yaml"
CFG_HIVE="$REPO/hive_supervisor/config/hive_supervisor_node.yaml"

if [[ "$VIA" == auto ]]; then
    if command -v ros2 >/dev/null 2>&1; then VIA=ros2; else VIA=venv; fi
fi
if [[ "$VIA" == ros2 ]]; then
    command -v ros2 >/dev/null 2>&1 || die "--via ros2: no ros2 command on PATH"
    run_node() { local pkg="$1" exe="$2"; shift 2; exec ros2 run "$pkg" "$exe" "$@"; }
    HOW="ros2 run"
    AUTOSTART=false           # the lifecycle transitions are driven below with `ros2 lifecycle set`
else
    run_node() { local exe="$2"; shift 2; exec "$VENV/bin/$exe" "$@"; }
    HOW="$VENV/bin"
    AUTOSTART=true
fi

# ---------------------------------------------------------------- start the nodes
# Job control: every background job gets a process group of its own (pgid = its pid), with
# SIGINT not ignored (a non-interactive shell without it starts its background jobs ignoring
# SIGINT, and `ros2 run` forwards no signal to its child). Each signal below goes to the
# whole group, i.e. to `ros2 run` and the node alike.
set -m
declare -A PIDS=()          # name -> pid (= pgid)
ORDER=()
start() {  # start NAME PKG EXE ARGS...
    local name="$1"; shift
    ( cd "$OUT" && run_node "$@" ) >"$LOG/$name.log" 2>&1 {DOMAIN_FD}>&- &
    PIDS[$name]=$!
    ORDER+=("$name")
}
group_alive() { kill -0 -- "-$1" 2>/dev/null; }

signal_groups() {  # signal_groups NAME...: SIGINT, SIGTERM after $GRACE s, then $LAST_SIGNAL; rc in RCS
    local name sig t still alive
    for sig in INT TERM "${LAST_SIGNAL:-KILL}"; do
        alive=()
        for name in "$@"; do
            group_alive "${PIDS[$name]}" || continue
            kill -s "$sig" -- "-${PIDS[$name]}" 2>/dev/null
            if [[ "$sig" != INT ]]; then
                echo "run_experiment: $name (process group ${PIDS[$name]}) did not stop on the previous signal; sent SIG$sig"
                FORCED[$name]=$sig
            fi
            alive+=("$name")
        done
        [[ ${#alive[@]} -eq 0 ]] && break
        for ((t = 0; t < GRACE * 10; t++)); do
            still=0
            for name in "${alive[@]}"; do group_alive "${PIDS[$name]}" && still=1; done
            [[ $still -eq 0 ]] && break
            sleep 0.1
        done
    done
    for name in "$@"; do
        [[ -n "${RCS[$name]+x}" ]] && continue
        wait "${PIDS[$name]}" 2>/dev/null; RCS[$name]=$?
    done
}
others() { local n; for n in "${ORDER[@]}"; do [[ "$n" == hive ]] || printf '%s\n' "$n"; done; }

declare -A RCS=()
declare -A FORCED=()
LC_PIDS=()                  # the lifecycle helpers still running (--via ros2)
on_signal() {  # on_signal SIG CODE
    trap '' INT TERM
    local lc
    for lc in "${LC_PIDS[@]}"; do kill -- "-$lc" 2>/dev/null; done
    echo "run_experiment: SIG$1 received; stopping the hive (it keeps what is on disk), then the other nodes"
    [[ -n "${PIDS[hive]+x}" ]] && signal_groups hive
    mapfile -t rest < <(others)
    [[ ${#rest[@]} -gt 0 ]] && signal_groups "${rest[@]}"
    [[ -n "${TAIL_PID:-}" ]] && kill "$TAIL_PID" 2>/dev/null
    echo "run_experiment: interrupted (SIG$1); node exit codes:$(for n in "${ORDER[@]}"; do printf ' %s=%s' "$n" "${RCS[$n]:-?}"; done)"
    echo "run_experiment: what the hive wrote is in $OUT"
    exit "$2"
}
trap 'on_signal INT 130' INT
trap 'on_signal TERM 143' TERM

T0=$(date +%s%N)
T0_S=$(date +%s)
echo "run_experiment: scenario $SCEN_NAME ($SCENARIO), $SHARDS shard(s), seed $SEED, ROS_DOMAIN_ID=$DOMAIN_ID (localhost only; lock $LOCK_DIR/$DOMAIN_ID.lock), nodes via $HOW"
echo "run_experiment: logs in $LOG"

start field field_world field_world_node --ros-args --params-file "$CFG_FIELD" -p "scenario:=$SCENARIO" \
    -p "autostart:=$AUTOSTART"
for ((k = 0; k < SHARDS; k++)); do
    start "swarm_$k" swarm_sim swarm_sim_node --ros-args -r "__node:=swarm_sim_$k" --params-file "$CFG_SWARM" \
        -p "shard_index:=$k" -p "shard_count:=$SHARDS" -p "wind_x:=$WIND_X" -p "wind_y:=$WIND_Y" \
        -p "key_file:=$KEY_FILE" -p "autostart:=$AUTOSTART"
done

# Through ros2: drive each lifecycle node to active (configure, then activate), all in parallel,
# each transition retried (`--no-daemon`: no ros2 daemon is left behind) until it succeeds or
# LIFECYCLE_TIMEOUT s have passed; the hive starts once they are all active (its sortie timeout
# runs from its first broadcast). Each helper has a process group of its own (on_signal ends it).
lifecycle_up() {  # lifecycle_up NODE: 0 when NODE reached active
    local node="$1" transition goal out end=$(( $(date +%s) + LIFECYCLE_TIMEOUT ))
    for transition in configure activate; do
        [[ "$transition" == configure ]] && goal=inactive || goal=active
        while :; do
            # each attempt is bounded on its own (a call that hangs in discovery is retried), and a
            # transition whose answer was lost is recognised by the node's state
            out="$(timeout --foreground -k 2 15 ros2 lifecycle set --no-daemon --spin-time 1 \
                   "$node" "$transition" 2>&1 </dev/null)"
            [[ "$out" == *"Transitioning successful"* ]] && break
            [[ "$(timeout --foreground -k 2 15 ros2 lifecycle get --no-daemon --spin-time 1 "$node" 2>/dev/null \
                  </dev/null)" == "$goal "* ]] && break
            if (( $(date +%s) >= end )); then
                echo "run_experiment: $node: 'ros2 lifecycle set $node $transition' did not succeed within" \
                     "${LIFECYCLE_TIMEOUT} s: ${out##*$'\n'}"
                return 1
            fi
            sleep 0.5
        done
    done
    echo "run_experiment: $node: configured and activated (ros2 lifecycle set)"
}
if [[ "$AUTOSTART" == false ]]; then
    lifecycle_up /field_world_node {DOMAIN_FD}>&- & LC_PIDS+=($!)
    for ((k = 0; k < SHARDS; k++)); do lifecycle_up "/swarm_sim_$k" {DOMAIN_FD}>&- & LC_PIDS+=($!); done
    LC_FAIL=0
    for pid in "${LC_PIDS[@]}"; do wait "$pid" || LC_FAIL=1; done
    LC_PIDS=()
    if [[ $LC_FAIL -ne 0 ]]; then
        PIDLIST=""; for name in "${ORDER[@]}"; do PIDLIST+="$name=${PIDS[$name]} "; done
        echo "run_experiment: started ${PIDLIST% }"
        echo "run_experiment: a lifecycle node did not become active; stopping every node"
        trap - INT TERM
        signal_groups "${ORDER[@]}"
        echo "run_experiment: node exit codes:$(for n in "${ORDER[@]}"; do printf ' %s=%s' "$n" "${RCS[$n]:-?}"; done)"
        exit 1
    fi
fi
start hive hive_supervisor hive_supervisor_node --ros-args --params-file "$CFG_HIVE" -p "scenario:=$SCENARIO" \
    -p "shard_count:=$SHARDS" -p "seed:=$SEED" -p "out_dir:=$OUT" -p "key_file:=$KEY_FILE" \
    -p "upload_period:=$(as_float "$UPLOAD_PERIOD")" -p "plan_at_landed_fraction:=$(as_float "$LANDED_FRACTION")" \
    -p "plan_deadline:=$(as_float "$PLAN_DEADLINE")" "${HIVE_EXTRA[@]}"
PIDLIST=""; for name in "${ORDER[@]}"; do PIDLIST+="$name=${PIDS[$name]} "; done
echo "run_experiment: started ${PIDLIST% }"

# Stream the hive's log while it runs.
tail -n +1 -F --pid="${PIDS[hive]}" "$LOG/hive.log" 2>/dev/null | sed -u 's/^/[hive] /' &
TAIL_PID=$!

wait "${PIDS[hive]}"
RCS[hive]=$?
wait "$TAIL_PID" 2>/dev/null
T1=$(date +%s%N)
group_alive "${PIDS[hive]}" && signal_groups hive     # anything left in the hive's process group

# Did any other node die before the hive finished?
EARLY=()
for name in "${ORDER[@]}"; do
    [[ "$name" == hive ]] && continue
    if ! group_alive "${PIDS[$name]}"; then
        wait "${PIDS[$name]}" 2>/dev/null; RCS[$name]=$?; EARLY+=("$name")
    fi
done
mapfile -t REST < <(others)
signal_groups "${REST[@]}"
trap - INT TERM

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
    elif [[ "$ON_SHARD_LOSS" == reassign && "$name" == swarm_* && "${RCS[hive]}" == 0 && "${FORCED[$name]:-}" != KILL \
            && " ${EARLY[*]-} " == *" $name "* ]]; then
        echo "  -> $name was lost during the run; the hive flew its share elsewhere (on_shard_loss reassign)"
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
if [[ -f "$OUT/result.json" && "$(stat -c %Y "$OUT/result.json")" -ge "$T0_S" ]]; then
    echo "run_experiment: results in $OUT (result.json, params.yaml, plots, ros_run.json, sorties.tsv)"
else
    echo "run_experiment: no result.json written by this run in $OUT; see $LOG/hive.log"
fi
exit "$STATUS"
