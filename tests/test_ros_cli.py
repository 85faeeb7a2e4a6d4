"""The system driven as a ROS 2 user drives it, only through `ros2` commands (issue 11,
items 1, 3, 4 and 8): `ros2 pkg executables`, `ros2 run` of every node, `ros2 topic echo
--once` of the latched topics, `ros2 param describe` of every parameter, a refused
`ros2 param set` of the wrong type, `ros2 lifecycle` transitions of a shard, and `ros2 launch pollinate experiment.launch.py` on the
small scenario with 2 shards (exit 0, results written, no process left; a failing hive makes
it exit 1).

The `ros2` command is ros2cli + launch built from their Jazzy sources by `make ros2-tools`
(from ../shared/tools/ros2-cli next to the clone, into .ros2-tools/; `make test` does it);
without it every test here skips with that reason.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from conftest import SMALL, allocate_domain_id

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.dirname(os.path.dirname(sys.executable))
_LOCAL = os.path.join(REPO, ".ros2-tools", "bin", "ros2")
ROS2 = shutil.which("ros2") or (_LOCAL if os.access(_LOCAL, os.X_OK) else None)

pytestmark = [pytest.mark.ros, pytest.mark.skipif(
    ROS2 is None, reason="no ros2 command: `make ros2-tools` builds it from ../shared/tools/ros2-cli (absent here)")]

NODES = {"field_world": "field_world_node", "swarm_sim": "swarm_sim_node",
         "hive_supervisor": "hive_supervisor_node", "pollinate": "pollinate"}


@pytest.fixture
def env(tmp_path):
    e = dict(os.environ)
    e.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    e.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(allocate_domain_id()),
             AMENT_PREFIX_PATH=VENV, ROS_LOG_DIR=str(tmp_path / "ros-log"), PYTHONUNBUFFERED="1")
    e["PATH"] = os.path.dirname(ROS2) + os.pathsep + e.get("PATH", "")
    return e


NO_DAEMON = ()     # the graph comes from the ros2 daemon of the test's domain, stopped at the end


def ros2(env, *args, timeout=60, check=True):
    for _ in range(10):        # the daemon's first answer can miss a node for a moment: ask again
        proc = subprocess.run([ROS2, *args], env=env, capture_output=True, text=True, timeout=timeout, cwd="/")
        if "Node not found" not in proc.stderr:
            break
        time.sleep(0.5)
    if check:
        assert proc.returncode == 0, f"ros2 {' '.join(args)}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def start(env, log, *args):
    """`ros2 run ...` in a process group of its own."""
    return subprocess.Popen([ROS2, "run", *args], env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True, cwd="/")


def stop(proc, timeout=15):
    """SIGINT to the process group (ros2 run and the node), then SIGKILL; the exit code."""
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def group_gone(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


_TYPES = {bool: "boolean", int: "integer", float: "double", str: "string"}


def _declared():
    """(node, DEFAULTS, SPECS) of every node as the test below starts it: every parameter it declares."""
    from field_world import parameters as field
    from hive_supervisor import node as hive, parameters as hive_params
    from swarm_sim import node as swarm, parameters as swarm_params

    return (("/field_world_node", field.DEFAULTS, field.SPECS),
            ("/swarm_sim_0", swarm.DEFAULTS, swarm_params.SPECS),
            ("/hive_supervisor_node", {**hive.DEFAULTS, **hive.RESUME_DEFAULTS},
             {**hive_params.SPECS, **hive_params.RESUME_SPECS}))


def _expected_block(name, default, spec):
    """What `ros2 param describe` prints for a parameter declared with ``default`` and ``spec``."""
    lines = [f"Parameter name: {name}", f"  Type: {_TYPES[type(default)]}", f"  Description: {spec.description}",
             "  Constraints:"]
    if spec.read_only:
        lines.append("    Read only: true")
    if spec.range is not None and not isinstance(default, (bool, str)):
        lo, hi = (type(default)(v) for v in spec.range)
        lines += [f"    Min value: {lo}", f"    Max value: {hi}"] + (["    Step: 1"] if isinstance(default, int) else [])
    if spec.choices:
        lines.append("    Additional constraints: one of: " + ", ".join(spec.choices))
    return "\n".join(lines)


def _blocks(text):
    """`ros2 param describe` output -> {name: its block}."""
    parts = ["Parameter name:" + p for p in text.split("Parameter name:")[1:]]
    return {p.split("\n", 1)[0].split(":", 1)[1].strip(): p.rstrip("\n") for p in parts}


def test_pkg_executables_lists_every_node(env):
    out = ros2(env, "pkg", "executables").stdout.splitlines()
    for pkg, exe in NODES.items():
        assert f"{pkg} {exe}" in out, out
        assert os.access(os.path.join(VENV, "lib", pkg, exe), os.X_OK)
        assert ros2(env, "pkg", "executables", pkg).stdout.split() == [pkg, exe]
    assert "pollinate" in ros2(env, "run", "pollinate", "pollinate", "--help").stdout


@pytest.mark.system
def test_ros2_run_of_every_node_latched_topics_and_parameters(env, tmp_path):
    """field_world, shard 0 of 2 and the hive started with `ros2 run` (the hive then waits for
    shard 1); the latched topics echoed
    once; every parameter of every node (its DEFAULTS and SPECS) described, with the type,
description, read-only flag, range and choices declared, in one `ros2 param describe` per node;
a string refused for a
    float; the wind set within its range; each node stopped by SIGINT to its group (exit 0 for
    field_world and the shard), no process left."""
    procs = {
        "field": start(env, tmp_path / "field.log", "field_world", "field_world_node", "--ros-args",
                       "-p", f"scenario:={SMALL}"),
        "swarm": start(env, tmp_path / "swarm.log", "swarm_sim", "swarm_sim_node", "--ros-args",
                       "-r", "__node:=swarm_sim_0", "-p", "wind_x:=1", "-p", "shard_count:=2"),
        "hive": start(env, tmp_path / "hive.log", "hive_supervisor", "hive_supervisor_node", "--ros-args",
                      "-p", f"scenario:={SMALL}", "-p", "shard_count:=2", "-p", "budget:=20",
                      "-p", "sortie_timeout:=600.0", "-p", "shard_loss_timeout:=0.0"),   # waits for shard 1,
                                                                                          # which never comes
    }
    try:
        wait_for(lambda: "listening on hive/sortie" in (tmp_path / "swarm.log").read_text(), 60, "the shard's layout")
        for topic, typ in (("/field/layout", "bee_interfaces/msg/FieldLayout"),
                           ("/field/occupancy", "nav_msgs/msg/OccupancyGrid"),
                           ("/hive/status", "bee_interfaces/msg/HiveStatus")):
            out = ros2(env, "topic", "echo", "--once", "--qos-durability", "transient_local",
                       "--qos-reliability", "reliable", topic, typ, "--no-arr", timeout=60).stdout
            assert out.strip(), topic
        assert "state:" in out
        for node, defaults, specs in _declared():
            text = ros2(env, "param", "describe", "--no-daemon", "--timeout", "20", node, *defaults).stdout
            assert _blocks(text) == {name: _expected_block(name, d, specs[name]) for name, d in defaults.items()}, \
                (node, text)
        refused = ros2(env, "param", "set", "/swarm_sim_0", "wind_x", "banana", *NO_DAEMON, check=False)
        assert "Setting parameter failed" in refused.stdout + refused.stderr, refused.stdout + refused.stderr
        assert "Double value is: 1.0" in ros2(env, "param", "get", "/swarm_sim_0", "wind_x", *NO_DAEMON).stdout
        assert "successful" in ros2(env, "param", "set", "/swarm_sim_0", "wind_x", "-0.5", *NO_DAEMON).stdout.lower()
        assert "Double value is: -0.5" in ros2(env, "param", "get", "/swarm_sim_0", "wind_x", *NO_DAEMON).stdout
        read_only = ros2(env, "param", "set", "/hive_supervisor_node", "seed", "3", *NO_DAEMON, check=False)
        assert "Setting parameter failed" in read_only.stdout + read_only.stderr
    finally:
        codes = {name: stop(p) for name, p in procs.items()}
        ros2(env, "daemon", "stop", check=False)
    assert codes["field"] == 0 and codes["swarm"] == 0, codes
    assert all(group_gone(p.pid) for p in procs.values())


@pytest.mark.system
def test_ros2_launch_of_the_experiment(env, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([ROS2, "launch", "pollinate", "experiment.launch.py", f"scenario:={SMALL}", "shards:=2",
                             "seed:=2", "budget:=40", f"out_dir:={out}"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True, cwd="/")
    try:
        text, _ = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, text[-3000:]
    pids = [int(w.split("]")[0]) for w in text.split("process started with pid [")[1:]]
    assert len(pids) == 4, text[-3000:]                  # field_world, 2 shards, the hive
    assert all(group_gone(pid) or not os.path.exists(f"/proc/{pid}") for pid in pids)
    assert not any(os.path.exists(f"/proc/{pid}") for pid in pids), "a node outlived ros2 launch"
    result = json.loads((out / "result.json").read_text())
    assert len(result["params"]) == 2 and result["transport"] == "ros2"
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "done" and run["shard_count"] == 2

    # the same experiment through the launcher's .venv/bin branch gives the same result
    ref = tmp_path / "ref"
    p = subprocess.run(["bash", os.path.join(REPO, "scripts", "run_experiment.sh"), "--scenario", SMALL,
                        "--shards", "2", "--seed", "2", "--budget", "40", "--out", str(ref), "--via", "venv",
                        "--domain-id", str(allocate_domain_id())], env=env, capture_output=True, text=True,
                       timeout=150)
    assert p.returncode == 0, p.stdout[-2000:]
    ref_result = json.loads((ref / "result.json").read_text())
    assert ref_result["params"] == result["params"]
    assert ref_result["closed_loop"]["final_micro_metrics"] == result["closed_loop"]["final_micro_metrics"]


def test_ros2_launch_exits_1_when_the_hive_fails(env, tmp_path):
    """sortie_duration 0.01 s is shorter than the scenario's dt: the hive exits 2; launch 1."""
    proc = subprocess.run([ROS2, "launch", "pollinate", "experiment.launch.py", f"scenario:={SMALL}",
                           "sortie_duration:=0.01", f"out_dir:={tmp_path / 'out'}"], env=env,
                          capture_output=True, text=True, timeout=90, start_new_session=True, cwd="/")
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "hive_supervisor_node exited with code" in proc.stdout + proc.stderr


@pytest.mark.system
def test_ros2_lifecycle_transitions_of_a_shard(env, tmp_path):
    """A shard started with autostart:=false is driven through its states by `ros2 lifecycle`."""
    procs = {
        "field": start(env, tmp_path / "field.log", "field_world", "field_world_node", "--ros-args",
                       "-p", f"scenario:={SMALL}"),
        "swarm": start(env, tmp_path / "swarm.log", "swarm_sim", "swarm_sim_node", "--ros-args",
                       "-r", "__node:=swarm_sim_0", "-p", "autostart:=false"),
    }
    try:
        assert "unconfigured" in ros2(env, "lifecycle", "get", "/swarm_sim_0").stdout
        for transition, state in (("configure", "inactive"), ("activate", "active"), ("deactivate", "inactive")):
            out = ros2(env, "lifecycle", "set", "/swarm_sim_0", transition).stdout
            assert "Transitioning successful" in out, out
            assert ros2(env, "lifecycle", "get", "/swarm_sim_0").stdout.startswith(state), state
        assert "/swarm_sim_0" in ros2(env, "lifecycle", "nodes").stdout
        wait_for(lambda: "listening on hive/sortie" in (tmp_path / "swarm.log").read_text(), 30, "the layout")
    finally:
        codes = {name: stop(p) for name, p in procs.items()}
        ros2(env, "daemon", "stop", check=False)
    assert codes == {"field": 0, "swarm": 0}, codes
    assert all(group_gone(p.pid) for p in procs.values())
