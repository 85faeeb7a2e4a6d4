"""Several machines (issue 11, item 7): field_world and the hive in one network namespace, two
swarm_sim shards in another, joined by a veth pair; both namespaces, the pair and their
addresses (10.231.x.1-2/24, inside the namespaces only; nothing is added to the root namespace)
are created by the test and removed afterwards. Discovery is ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
inside them and Fast DDS is held to UDPv4 (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), so that every
message crosses the veth pair rather than shared memory. The result is identical to the
one-machine run (the in-process closed loop, which tests/test_ros_graph.py shows equal to a
one-machine DDS run). Skipped, saying why, where namespaces cannot be created (not root, no
`ip`, no permission)."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import SMALL, allocate_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.system]

VENV = os.path.dirname(os.path.dirname(sys.executable))
SEED, BUDGET = 2, 40


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


@pytest.fixture
def two_namespaces():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2's `ip` (not available here)")
    tag = f"{os.getpid() % 10000}"
    a, b = f"beeA{tag}", f"beeB{tag}"
    net = 10 + os.getpid() % 200
    try:
        _ip("netns", "add", a)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create a network namespace here: {exc.stderr.strip()}")
    try:
        _ip("netns", "add", b)
        # the pair is created inside namespace a, then one end moved to b: nothing in the root namespace
        _ip("-n", a, "link", "add", "vethA", "type", "veth", "peer", "name", "vethB", "netns", b)
        for ns, dev, host in ((a, "vethA", 1), (b, "vethB", 2)):
            _ip("-n", ns, "addr", "add", f"10.231.{net}.{host}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up", "multicast", "on")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)       # DDS discovery multicast
        yield a, b
    finally:
        for ns in (a, b):
            _ip("netns", "del", ns, check=False)


def _env(tmp_path, domain):
    e = dict(os.environ)
    e.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    e.update(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", ROS_DOMAIN_ID=str(domain), AMENT_PREFIX_PATH=VENV,
             FASTDDS_BUILTIN_TRANSPORTS="UDPv4", ROS_LOG_DIR=str(tmp_path / "ros-log"), PYTHONUNBUFFERED="1")
    return e


def test_an_experiment_across_two_network_namespaces(two_namespaces, tmp_path):
    from field_world.scenario import load_scenario
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process

    ns_a, ns_b = two_namespaces
    env = _env(tmp_path, allocate_domain_id())
    sc = load_scenario(SMALL)
    wx, wy = (float(w) for w in sc.wind)
    out = tmp_path / "out"
    runs = {
        "field": (ns_a, ["field_world_node", "--ros-args", "-p", f"scenario:={SMALL}"]),
        "swarm_0": (ns_b, ["swarm_sim_node", "--ros-args", "-r", "__node:=swarm_sim_0", "-p", "shard_index:=0",
                           "-p", "shard_count:=2", "-p", f"wind_x:={wx!r}", "-p", f"wind_y:={wy!r}"]),
        "swarm_1": (ns_b, ["swarm_sim_node", "--ros-args", "-r", "__node:=swarm_sim_1", "-p", "shard_index:=1",
                           "-p", "shard_count:=2", "-p", f"wind_x:={wx!r}", "-p", f"wind_y:={wy!r}"]),
        "hive": (ns_a, ["hive_supervisor_node", "--ros-args", "-p", f"scenario:={SMALL}", "-p", "shard_count:=2",
                        "-p", f"seed:={SEED}", "-p", f"budget:={BUDGET}", "-p", f"out_dir:={out}",
                        "-p", "sortie_timeout:=60.0"]),
    }
    procs = {}
    t0 = time.monotonic()
    try:
        for name, (ns, argv) in runs.items():
            procs[name] = subprocess.Popen(["ip", "netns", "exec", ns, os.path.join(VENV, "bin", argv[0]), *argv[1:]],
                                           env=env, stdout=open(tmp_path / f"{name}.log", "w"),
                                           stderr=subprocess.STDOUT, start_new_session=True, cwd="/")
        code = procs["hive"].wait(timeout=150)
        wall = time.monotonic() - t0
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    logs = {n: (tmp_path / f"{n}.log").read_text() for n in runs}
    assert code == 0, logs["hive"][-3000:]
    print(f"experiment across two network namespaces: {wall:.1f} s")
    assert "sortie 2: uploaded" in logs["swarm_1"]
    result = json.loads((out / "result.json").read_text())

    strategy = build_strategy(sc, strategy="closed", budget=BUDGET, seed=SEED)
    ref = run_closed_loop_in_process(sc, strategy, seed=SEED, shard_count=2)
    flown = result["closed_loop"]["sorties"]
    assert len(flown) == len(ref["sorties"]) == 2
    for got, want in zip(flown, ref["sorties"]):
        np.testing.assert_array_equal(np.asarray(got["uploaded_visits"]), np.asarray(want["uploaded_visits"]))
        assert got["params"] == json.loads(json.dumps(want["params"]))
    assert result["closed_loop"]["final_micro_metrics"] == json.loads(json.dumps(ref["final_metrics"]))
