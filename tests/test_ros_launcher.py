"""Cross-process: scripts/run_experiment.sh starts the three nodes as processes (own
domain id, localhost only) on the small scenario with 2 shards, from .venv/bin and through
`ros2 run` (when a ros2 command exists); a shard killed mid-run makes the hive name the
missing shard and exit non-zero within its timeout; SIGINT/SIGTERM to the launcher stop
every process group and exit 130/143; a domain id held by another run is refused; bad
option values exit 2 with one line."""

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from conftest import allocate_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.system]

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "scripts", "run_experiment.sh")
SMALL = os.path.join(REPO, "tests", "data", "ros_small.yaml")
VENV = os.path.dirname(os.path.dirname(sys.executable))
ROS2 = shutil.which("ros2") or (os.path.join(REPO, ".ros2-tools", "bin", "ros2")
                                if os.access(os.path.join(REPO, ".ros2-tools", "bin", "ros2"), os.X_OK) else None)
VIAS = ["venv", pytest.param("ros2", marks=pytest.mark.skipif(
    ROS2 is None, reason="no ros2 command (make ros2-tools builds it from ../shared/tools/ros2-cli)"))]


def _started(line):
    """{name: pid} of the launcher's `run_experiment: started name=pid ...` line."""
    return {k: int(v) for k, v in (item.split("=") for item in line.split("started ", 1)[1].split())}


def _group_gone(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def _env():
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["VENV"] = VENV
    env["GRACE"] = "3"
    if ROS2:
        env["PATH"] = os.path.dirname(ROS2) + os.pathsep + env.get("PATH", "")
    return env


@pytest.mark.parametrize("via", VIAS)
def test_launcher_small_scenario_two_shards(tmp_path, via):
    out = tmp_path / "run"
    out.mkdir()
    (out / "earlier.txt").write_text("kept")            # the launcher deletes nothing in --out
    t0 = time.monotonic()
    proc = subprocess.run(["bash", SCRIPT, "--scenario", SMALL, "--shards", "2", "--out", str(out),
                           "--domain-id", str(allocate_domain_id()), "--seed", "2", "--budget", "40", "--via", via],
                          env=_env(), capture_output=True, text=True, timeout=150)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    print(f"launcher on the small scenario via {via}: {wall:.1f} s")
    assert ("nodes via ros2 run" in proc.stdout) == (via == "ros2")
    # through ros2 the script drives field_world and each shard to active with `ros2 lifecycle set`
    driven = [ln for ln in proc.stdout.splitlines() if ln.endswith("configured and activated (ros2 lifecycle set)")]
    assert len(driven) == (3 if via == "ros2" else 0), proc.stdout[-3000:]
    started = [ln for ln in proc.stdout.splitlines() if ln.startswith("run_experiment: started ")]
    assert all(_group_gone(pid) for pid in _started(started[0]).values()), "a node's process group is left"
    assert (out / "earlier.txt").read_text() == "kept"
    for name in ("field", "swarm_0", "swarm_1", "hive"):
        assert f"  {name}" in proc.stdout
    assert "per-sortie table" in proc.stdout and f"results in {out}" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    assert result["closed_loop"]["final_micro_metrics"]["f1"] > 0
    assert len(result["params"]) == 2 and result["transport"] == "ros2"
    assert (out / "trace.png").is_file() and (out / "visits.png").is_file()
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "done" and run["shard_count"] == 2 and len(run["sorties"]) == 2
    assert all(set(s["shards"]) == {"0", "1"} for s in run["sorties"])
    from bee_agent.params import load_params_file
    assert len(load_params_file(str(out / "params.yaml"))) == 2
    lines = (out / "sorties.tsv").read_text().splitlines()
    assert lines[0].startswith("sortie\t") and len(lines) == 3


@pytest.mark.parametrize("timeout,expected,within", [
    # (the sortie's deadline alone is tested on the engine: tests/test_experiment.py)
    (600.0, "shard(s) 1 of 2 lost: no heartbeat for more than 5 s", 5.0 + 25),  # the heartbeat, long before it
], ids=["heartbeat"])
def test_killed_shard_makes_the_hive_fail_in_time(tmp_path, timeout, expected, within):
    """kill -9 of a shard after it uploaded sortie 1: the hive fails naming it, at the sortie's
    deadline or, sooner, once the shard's heartbeat has stopped for shard_loss_timeout (5 s)."""
    out = tmp_path / "run"
    proc = subprocess.Popen(["bash", SCRIPT, "--scenario", SMALL, "--shards", "2", "--out", str(out),
                             "--domain-id", str(allocate_domain_id()), "--budget", "40", "--sorties", "3",
                             "--sortie-timeout", str(timeout)],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed_at = None
    try:
        pids = None
        lines = []
        for line in proc.stdout:                       # until the pids are printed
            lines.append(line)
            if line.startswith("run_experiment: started "):
                pids = _started(line)
                break
        assert pids and "swarm_1" in pids, "".join(lines)
        log = out / "log" / "swarm_1.log"
        end = time.monotonic() + 60
        while time.monotonic() < end:                  # shard 1 uploads sortie 1, then dies
            if log.exists() and "sortie 1: uploaded" in log.read_text():
                os.killpg(pids["swarm_1"], signal.SIGKILL)      # the shard's whole process group
                killed_at = time.monotonic()
                break
            time.sleep(0.02)
        assert killed_at is not None, "shard 1 never uploaded sortie 1"
        rest, _ = proc.communicate(timeout=timeout + 60)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        subprocess.run([os.path.join(VENV, "bin", "fastdds"), "shm", "clean"], capture_output=True, env=_env())
    text = "".join(lines)
    took = time.monotonic() - killed_at
    assert proc.returncode == 1, text[-3000:]
    assert expected in text, text[-3000:]
    assert took < within, f"the hive took {took:.1f} s after the kill"
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "failed" and "shard(s) 1" in run["message"]
    assert "swarm_1" in text and "hive       1" in text


def _default_sigint():
    """In the launcher's process, before exec: SIGINT to its default. A shell cannot trap a signal
    that was ignored when it started, and a suite started as a background job of a
    non-interactive shell (``make test &``) ignores SIGINT: the test must not depend on that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("via", VIAS)
def test_signal_to_the_launcher_stops_every_node(tmp_path, via, sig, code):
    """SIGINT/SIGTERM to the launcher mid-run: it stops the hive, then the others (each a
    process group), leaves no process behind, keeps the output folder and exits 130/143."""
    out = tmp_path / "run"
    proc = subprocess.Popen(["bash", SCRIPT, "--scenario", SMALL, "--shards", "2", "--out", str(out),
                             "--domain-id", str(allocate_domain_id()), "--budget", "40", "--sorties", "50",
                             "--via", via],
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_default_sigint)
    pids, lines = None, []
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("run_experiment: started "):
                pids = _started(line)
            if "sortie 2/50 done" in line:            # the run is under way
                break
        assert pids, "".join(lines)
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=60)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = "".join(lines)
    assert proc.returncode == code, text[-3000:]
    assert f"interrupted (SIG{sig.name[3:]})" in text
    assert all(_group_gone(pid) for pid in pids.values()), text[-2000:]
    assert (out / "log" / "hive.log").is_file()


def test_a_domain_held_by_another_run_is_refused(tmp_path):
    lock_dir = tmp_path / "locks"
    lock_dir.mkdir()
    domain = allocate_domain_id()
    env = {**_env(), "BEE_DOMAIN_LOCK_DIR": str(lock_dir), "BEE_DOMAIN_RANGE": f"{domain}-{domain}"}
    with open(lock_dir / f"{domain}.lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)     # as another run of the launcher holds it
        for extra in (["--domain-id", str(domain)], []):
            proc = subprocess.run(["bash", SCRIPT, "--scenario", SMALL, "--out", str(tmp_path / "run"), *extra],
                                  env=env, capture_output=True, text=True, timeout=60)
            assert proc.returncode == 2, proc.stdout + proc.stderr
            assert len(proc.stderr.strip().splitlines()) == 1 and str(domain) in proc.stderr
            assert "held by another run" in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("args,option", [
    (["--budget", "1 2"], "--budget"), (["--seed", "-1"], "--seed"), (["--sortie-timeout", "nan"], "--sortie-timeout"),
    (["--robots", "1e10"], "--robots"), (["--strategy", "open -p x:=1"], "--strategy"), (["--shards", "0"], "--shards"),
    (["--domain-id", "300"], "--domain-id"), (["--via", "docker"], "--via"), (["--sorties"], "--sorties")])
def test_bad_option_values_exit_2_with_one_line(tmp_path, args, option):
    proc = subprocess.run(["bash", SCRIPT, "--out", str(tmp_path / "run"), *args], env=_env(), capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith(f"run_experiment: {option}") and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert not (tmp_path / "run").exists()


def test_an_unsafe_scenario_name_is_refused_before_anything_starts(tmp_path):
    """A name with spaces, slashes and `..` (it would end up in paths) is refused by the
    scenario loader: one line naming the key, exit 2, no node started, nothing written."""
    import yaml

    raw = yaml.safe_load(open(SMALL))
    raw["name"] = "x/../../.. evil name"
    scen = tmp_path / "evil.yaml"
    scen.write_text(yaml.safe_dump(raw))
    before = set(os.listdir(os.path.join(REPO, "out"))) if os.path.isdir(os.path.join(REPO, "out")) else set()
    proc = subprocess.run(["bash", SCRIPT, "--scenario", str(scen), "--domain-id", str(allocate_domain_id()),
                           "--budget", "5", "--sorties", "1", "--via", "venv"],
                          env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout[-3000:] + proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "name:" in lines[0] and "not a safe name" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and "started" not in proc.stdout
    after = set(os.listdir(os.path.join(REPO, "out"))) if os.path.isdir(os.path.join(REPO, "out")) else set()
    assert after == before


@pytest.mark.skipif(ROS2 is None, reason="no ros2 command (make ros2-tools builds it from ../shared/tools/ros2-cli)")
def test_a_node_that_never_becomes_active_stops_the_run_in_time(tmp_path):
    """--via ros2 when `ros2 lifecycle set` never succeeds (a ros2 whose lifecycle verb answers
    'Node not found', everything else the real ros2): after LIFECYCLE_TIMEOUT s the launcher
    names the node, stops every node (no process group left) and exits 1; nothing was flown."""
    fake = tmp_path / "bin" / "ros2"
    fake.parent.mkdir()
    fake.write_text(f'#!/bin/bash\n[[ "$1" == lifecycle ]] && {{ echo "Node not found" >&2; exit 1; }}\n'
                    f'exec {ROS2} "$@"\n')
    fake.chmod(0o755)
    env = _env()
    env["PATH"] = str(fake.parent) + os.pathsep + env["PATH"]
    env["LIFECYCLE_TIMEOUT"] = "3"
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = subprocess.run(["bash", SCRIPT, "--scenario", SMALL, "--shards", "1", "--out", str(out), "--via", "ros2",
                           "--domain-id", str(allocate_domain_id())], env=env, capture_output=True, text=True,
                          timeout=120)
    wall = time.monotonic() - t0
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "did not succeed within 3 s" in proc.stdout and "/field_world_node" in proc.stdout, proc.stdout[-3000:]
    assert "a lifecycle node did not become active; stopping every node" in proc.stdout
    started = [ln for ln in proc.stdout.splitlines() if ln.startswith("run_experiment: started ")]
    assert all(_group_gone(pid) for pid in _started(started[0]).values()), "a node's process group is left"
    assert not (out / "result.json").exists()
    assert wall < 60, wall
