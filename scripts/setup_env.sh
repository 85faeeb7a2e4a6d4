#!/usr/bin/env bash
# Set up the project's environment in .venv/ at the repo root (idempotent, cheap on re-run):
#   1. check prerequisites (python3.11 with headers, cmake, C and C++ compilers, ninja or make)
#   2. create .venv/                                  (once)
#   3. pip install -r requirements.txt                (when requirements.txt changed)
#   4. repoint the ROS wheels' hard-coded include paths in .venv/share/**/*.cmake
#   5. build bee_interfaces with plain cmake into the .venv prefix
#                                                     (when bee_interfaces/ or the pins changed)
#   6. pip install -e the four ament_python packages  (when a setup.py/setup.cfg/package.xml changed),
#      then each console script also at .venv/lib/<pkg>/<exe>, where `ros2 run` and launch look
# Each stage records a hash of its inputs in .venv/.setup-stamps/; a stage whose inputs did
# not change is skipped. FORCE=1 re-runs every stage.
#
# Environment: VENV (default <repo>/.venv), PYTHON (default python3.11), FORCE=1.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$REPO/.venv}"
PYTHON="${PYTHON:-python3.11}"
STAMPS="$VENV/.setup-stamps"
PACKAGES=(field_world bee_agent swarm_sim hive_supervisor pollinate)

# The ROS wheels' bootstrap .pth re-executes python once with LD_LIBRARY_PATH and sets this
# guard; inherited from another interpreter it would stop the venv's python from doing so.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

log() { printf '[setup_env] %s\n' "$*"; }
die() { printf '[setup_env] ERROR: %s\n' "$*" >&2; exit 1; }

# ---------------------------------------------------------------- 1. prerequisites
have() { command -v "$1" >/dev/null 2>&1; }

missing_tools() {
    local m=()
    have "$PYTHON" || m+=("$PYTHON")
    have cmake || m+=(cmake)
    { have cc || have gcc; } || m+=("C compiler (cc/gcc)")
    { have c++ || have g++; } || m+=("C++ compiler (c++/g++)")
    { have ninja || have make; } || m+=("ninja or make")
    printf '%s\n' "${m[@]+"${m[@]}"}"
}

MISSING="$(missing_tools)"
if [[ -n "$MISSING" ]]; then
    if [[ "$(id -u)" == 0 ]] && have apt-get; then
        log "missing: $(echo "$MISSING" | paste -sd, -); installing with apt-get"
        pkgs=(cmake g++ make)
        have "$PYTHON" || pkgs+=(python3.11 python3.11-venv python3.11-dev)
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${pkgs[@]}"
        MISSING="$(missing_tools)"
    fi
    [[ -z "$MISSING" ]] || die "missing prerequisites: $(echo "$MISSING" | paste -sd, -)
  (Debian/Ubuntu: apt-get install -y python3.11 python3.11-venv python3.11-dev cmake g++ make)"
fi
PYVER="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "$PYVER" == 3.11 ]] || die "$PYTHON is Python $PYVER; the ROS 2 Jazzy wheels need CPython 3.11 (set PYTHON=...)"
"$PYTHON" -c 'import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
    || die "Python.h not found for $PYTHON (install python3.11-dev); bee_interfaces needs it"
"$PYTHON" -c 'import venv, ensurepip' 2>/dev/null || die "$PYTHON lacks venv/ensurepip (install python3.11-venv)"
if have ninja; then CMAKE_GENERATOR=Ninja; else CMAKE_GENERATOR="Unix Makefiles"; fi

# ---------------------------------------------------------------- stamp helpers
hash_files() {  # sha256 over the names and contents of the given files (sorted)
    local f
    for f in $(printf '%s\n' "$@" | LC_ALL=C sort); do
        printf '%s\n' "${f#"$REPO"/}"
        sha256sum < "$f"
    done | sha256sum | cut -d' ' -f1
}
stamp_ok() { [[ -z "${FORCE:-}" && -f "$STAMPS/$1" && "$(cat "$STAMPS/$1")" == "$2" ]]; }
stamp_set() { mkdir -p "$STAMPS"; printf '%s\n' "$2" > "$STAMPS/$1"; }

VPY="$VENV/bin/python"

# pip, minus this machine's noise about absent local mirror folders
pip_q() {
    local rc=0
    "$VPY" -m pip --disable-pip-version-check "$@" \
        2> >(grep -v -e 'is ignored: it is neither a file nor a directory' >&2) || rc=$?
    return $rc
}
T0=$SECONDS
took() { log "  ... $(( SECONDS - T0 )) s"; T0=$SECONDS; }

# ---------------------------------------------------------------- 2. venv
PY_ID="$("$PYTHON" -c 'import sys; print(sys.version, sys.base_prefix)')"
if [[ -x "$VPY" ]] && stamp_ok venv "$PY_ID"; then
    log "venv: up to date ($VENV)"
else
    log "venv: creating $VENV with $(command -v "$PYTHON") (Python $PYVER)"
    rm -rf "$VENV"
    "$PYTHON" -m venv "$VENV"
    # keep colcon (on a full ROS install: `colcon build` at the repo root) out of the venv,
    # whose share/ holds the package.xml of every ROS wheel
    touch "$VENV/COLCON_IGNORE"
    stamp_set venv "$PY_ID"
fi

# ---------------------------------------------------------------- 3. requirements
REQ_HASH="$(hash_files "$REPO/requirements.txt")"
if stamp_ok requirements "$REQ_HASH"; then
    log "requirements: up to date"
else
    log "requirements: pip install -r requirements.txt (ROS 2 Jazzy wheels, numpy, scipy, ...)"
    pip_q install --quiet -r "$REPO/requirements.txt"
    rm -f "$STAMPS/repoint"
    stamp_set requirements "$REQ_HASH"
    took
fi

# ---------------------------------------------------------------- 4. repoint cmake include paths
# The wheels' exported CMake files name the include dirs of the machine that built them
# (/opt/python/cp311-cp311/include/python3.11 and its numpy include dir).
if stamp_ok repoint "$REQ_HASH"; then
    log "cmake include paths: up to date"
else
    log "cmake include paths: repointing .venv/share/**/*.cmake at this venv's Python and numpy headers"
    "$VPY" - "$VENV/share" <<'EOF'
import pathlib, sys, sysconfig
import numpy
share = pathlib.Path(sys.argv[1])
py_inc = sysconfig.get_paths()["include"]
np_inc = numpy.get_include()
subs = [  # longest first
    ("/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include", np_inc),
    ("/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/core/include", np_inc),
    ("/opt/python/cp311-cp311/include/python3.11", py_inc),
]
changed = 0
for f in share.rglob("*.cmake"):
    text = f.read_text()
    if "/opt/python/" not in text:
        continue
    new = text
    for old, rep in subs:
        new = new.replace(old, rep)
    if new != text:
        f.write_text(new)
        changed += 1
left = [str(f) for f in share.rglob("*.cmake") if "/opt/python/cp311-cp311/include" in f.read_text()]
if left:
    sys.exit("still hard-coded include paths in: " + ", ".join(left))
print(f"[setup_env]   {changed} files repointed (python: {py_inc}; numpy: {np_inc})")
EOF
    stamp_set repoint "$REQ_HASH"
fi

# ---------------------------------------------------------------- 5. bee_interfaces
IFACE_HASH="$(hash_files $(find "$REPO/bee_interfaces" -type f -not -name '*.pyc') "$REPO/requirements.txt")"
IFACE_BUILD="$VENV/build/bee_interfaces"
if stamp_ok bee_interfaces "$IFACE_HASH" && [[ -f "$VENV/share/bee_interfaces/package.xml" ]]; then
    log "bee_interfaces: up to date"
else
    log "bee_interfaces: cmake build + install into $VENV (build dir $IFACE_BUILD)"
    rm -rf "$IFACE_BUILD"
    mkdir -p "$IFACE_BUILD"
    (
        export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV" PATH="$VENV/bin:$PATH"
        cmake -S "$REPO/bee_interfaces" -B "$IFACE_BUILD" -G "$CMAKE_GENERATOR" \
            -DCMAKE_INSTALL_PREFIX="$VENV" -DPython3_EXECUTABLE="$VPY" \
            -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$IFACE_BUILD/configure.log" 2>&1 \
            || { tail -n 40 "$IFACE_BUILD/configure.log" >&2; exit 1; }
        cmake --build "$IFACE_BUILD" --parallel "$(nproc)" > "$IFACE_BUILD/build.log" 2>&1 \
            || { tail -n 40 "$IFACE_BUILD/build.log" >&2; exit 1; }
        cmake --install "$IFACE_BUILD" > "$IFACE_BUILD/install.log" 2>&1 \
            || { tail -n 40 "$IFACE_BUILD/install.log" >&2; exit 1; }
    ) || die "bee_interfaces build failed (logs in $IFACE_BUILD)"
    stamp_set bee_interfaces "$IFACE_HASH"
    took
fi

# ---------------------------------------------------------------- 6. the ament_python packages
PKG_FILES=()
for p in "${PACKAGES[@]}"; do
    PKG_FILES+=("$REPO/$p/setup.py" "$REPO/$p/setup.cfg" "$REPO/$p/package.xml" "$REPO/$p/resource/$p")
done
PKG_HASH="$(hash_files "${PKG_FILES[@]}" "$REPO/requirements.txt" "${BASH_SOURCE[0]}")"
if stamp_ok packages "$PKG_HASH"; then
    log "packages: up to date (${PACKAGES[*]}, editable)"
else
    log "packages: pip install -e ${PACKAGES[*]} (editable, --no-deps)"
    args=()
    for p in "${PACKAGES[@]}"; do args+=(-e "$REPO/$p"); done
    # editable_mode=compat puts each package's folder (e.g. <repo>/field_world) on sys.path
    # through a .pth. Otherwise a python started in the repo root (python -m pytest) would
    # import the outer folder <repo>/field_world as a namespace package, which beats
    # setuptools' default editable finder.
    pip_q install --quiet --no-deps --no-build-isolation \
        --config-settings editable_mode=compat "${args[@]}"
    # A console script that moved between packages (pollinate, once in hive_supervisor) can be
    # removed by the old package's uninstall after the new one wrote it: reinstall any package
    # whose console scripts are missing.
    for p in "${PACKAGES[@]}"; do
        for exe in $(sed -n "s/^ *'\([A-Za-z0-9_]*\) = .*:main',$/\1/p" "$REPO/$p/setup.py"); do
            if [[ ! -x "$VENV/bin/$exe" ]]; then
                log "packages: $exe missing from $VENV/bin; reinstalling $p"
                pip_q install --quiet --no-deps --no-build-isolation \
                    --config-settings editable_mode=compat -e "$REPO/$p"
                break
            fi
        done
    done
    stamp_set packages "$PKG_HASH"
    took
fi

# An editable install does not install setup.py's data_files, so link them into the venv
# prefix by hand (as colcon --symlink-install would): the ament index marker,
# share/<pkg>/package.xml and share/<pkg>/{config,launch,rviz}/. Cheap; done on every run.
for p in "${PACKAGES[@]}"; do
    mkdir -p "$VENV/share/ament_index/resource_index/packages" "$VENV/share/$p"
    ln -sfn "$REPO/$p/resource/$p" "$VENV/share/ament_index/resource_index/packages/$p"
    ln -sfn "$REPO/$p/package.xml" "$VENV/share/$p/package.xml"
    for d in config launch rviz; do      # a real folder of file links: ros2 launch's search does not follow a linked folder
        rm -rf "$VENV/share/$p/$d"
        if [[ -d "$REPO/$p/$d" ]]; then
            mkdir -p "$VENV/share/$p/$d"
            for f in "$REPO/$p/$d"/*; do [[ -f "$f" ]] && ln -s "$f" "$VENV/share/$p/$d/"; done
        fi
    done
done

# `ros2 run PKG EXE` and launch_ros' Node look for <prefix>/lib/PKG/EXE, where colcon puts an
# ament_python package's console scripts (setup.cfg: install_scripts=$base/lib/PKG). The editable
# install wrote them to .venv/bin only; copy each (a small wrapper script naming the venv's
# python) to .venv/lib/PKG/EXE as well. Cheap; done on every run, stale ones removed.
for p in "${PACKAGES[@]}"; do
    rm -rf "$VENV/lib/$p"
    for exe in $(sed -n "s/^ *'\([A-Za-z0-9_]*\) = .*:main',$/\1/p" "$REPO/$p/setup.py"); do
        [[ -x "$VENV/bin/$exe" ]] || die "$VENV/bin/$exe missing after the install of $p"
        mkdir -p "$VENV/lib/$p"
        install -m 0755 "$VENV/bin/$exe" "$VENV/lib/$p/$exe"
    done
done

log "ready: $VENV  (run with AMENT_PREFIX_PATH=$VENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)"
