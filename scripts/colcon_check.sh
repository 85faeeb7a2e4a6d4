#!/usr/bin/env bash
# `make colcon-check`: build the whole workspace with colcon, as on a full ROS 2 Jazzy install
# (`colcon build` at the repo root), but with the venv's colcon and ROS wheels, into a
# scratch dir (default /tmp/bee-swarm-colcon-<uid>), then check the install tree has what
# `ros2 run` and `ros2 interface` would look for. Needs .venv (scripts/setup_env.sh) first.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"
OUT="${1:-/tmp/bee-swarm-colcon-$(id -u)}"
[[ -x "$VENV/bin/colcon" ]] || { echo "colcon_check: no $VENV/bin/colcon; run scripts/setup_env.sh" >&2; exit 1; }

# Same build environment as scripts/setup_env.sh uses for bee_interfaces.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
export PYTHONDONTWRITEBYTECODE=1

echo "[colcon-check] colcon build of $REPO into $OUT"
rm -rf "$OUT"
mkdir -p "$OUT"
cd "$REPO"
start=$SECONDS
colcon --log-base "$OUT/log" build \
    --base-paths "$REPO" \
    --build-base "$OUT/build" --install-base "$OUT/install" \
    --event-handlers console_direct- \
    --cmake-args -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF
echo "[colcon-check] built in $(( SECONDS - start )) s"

# The install tree a full ROS install would use.
I="$OUT/install"
fail=0
check() { if [[ -e "$I/$1" ]]; then echo "[colcon-check]   ok $1"; else echo "[colcon-check]   MISSING $1" >&2; fail=1; fi; }
check setup.bash
check bee_interfaces/share/bee_interfaces/msg/VisitUpload.msg
check bee_interfaces/share/bee_interfaces/srv/GetFieldLayout.srv
check bee_interfaces/lib/python3.11/site-packages/bee_interfaces/msg/_visit_upload.py
check bee_interfaces/lib/libbee_interfaces__rosidl_typesupport_fastrtps_c.so
for p in field_world bee_agent swarm_sim hive_supervisor pollinate; do
    check "$p/share/ament_index/resource_index/packages/$p"
    check "$p/share/$p/package.xml"
done
for exe in field_world/field_world_node swarm_sim/swarm_sim_node \
           hive_supervisor/hive_supervisor_node pollinate/pollinate; do
    check "${exe%%/*}/lib/$exe"          # where `ros2 run PKG EXE` looks
done
check pollinate/share/pollinate/launch/experiment.launch.py   # ros2 launch pollinate experiment.launch.py
check field_world/lib/python3.11/site-packages/field_world/scenarios/uniform.yaml
check hive_supervisor/lib/python3.11/site-packages/hive_supervisor/data/params/paper-table-2.yaml
for p in field_world hive_supervisor swarm_sim; do
    if [[ -d "$REPO/$p/config" ]]; then
        for f in "$REPO/$p/config"/*.yaml; do check "$p/share/$p/config/$(basename "$f")"; done
    fi
done
# The install tree works on its own, as after `source install/setup.bash` on a ROS install:
# bee_interfaces and the Python packages come from it, not from the venv's copies.
if ! (
    set +u
    # shellcheck disable=SC1091
    source "$I/setup.bash"
    set -u
    "$VENV/bin/python" - "$I" <<'PY'
import sys
import bee_interfaces.msg as m
import field_world, bee_agent, swarm_sim, hive_supervisor, pollinate
from rclpy.serialization import serialize_message, deserialize_message
for mod in (m, field_world, bee_agent, swarm_sim, hive_supervisor, pollinate):
    assert mod.__file__.startswith(sys.argv[1]), mod.__file__
u = m.VisitUpload(nx=35, ny=25, visits_per_cell=[1.5] * 875)
assert deserialize_message(serialize_message(u), m.VisitUpload) == u
from ament_index_python.packages import get_package_share_directory
assert get_package_share_directory("field_world").startswith(sys.argv[1])
print("[colcon-check]   ok packages import from the colcon install (source install/setup.bash)")
PY
    "$I/pollinate/lib/pollinate/pollinate" --help > /dev/null
    echo "[colcon-check]   ok install/pollinate/lib/pollinate/pollinate --help (ros2 run layout)"
); then fail=1; fi
[[ $fail == 0 ]] || { echo "[colcon-check] FAILED" >&2; exit 1; }
echo "[colcon-check] OK"
