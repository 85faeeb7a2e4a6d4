"""Cross-process: scripts/run_experiment.sh starts the three nodes as processes (own
domain id, localhost only) on the small scenario with 2 shards; and a shard killed
mid-run makes the hive name the missing shard and exit non-zero within its timeout."""

import json
import os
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


def _env():
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["VENV"] = VENV
    env["GRACE"] = "3"
    return env


def test_launcher_small_scenario_two_shards(tmp_path):
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = subprocess.run(["bash", SCRIPT, "--scenario", SMALL, "--shards", "2", "--out", str(out),
                           "--domain-id", str(allocate_domain_id()), "--seed", "2", "--budget", "40"],
                          env=_env(), capture_output=True, text=True, timeout=150)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    print(f"launcher on the small scenario: {wall:.1f} s")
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


def test_killed_shard_makes_the_hive_fail_in_time(tmp_path):
    out = tmp_path / "run"
    timeout = 4.0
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
                pids = dict(item.split("=") for item in line.split("started ", 1)[1].split())
                break
        assert pids and "swarm_1" in pids, "".join(lines)
        log = out / "log" / "swarm_1.log"
        end = time.monotonic() + 60
        while time.monotonic() < end:                  # shard 1 uploads sortie 1, then dies
            if log.exists() and "sortie 1: uploaded" in log.read_text():
                os.kill(int(pids["swarm_1"]), signal.SIGKILL)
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
    assert "waiting for upload(s) from shard(s) 1 of 2" in text, text[-3000:]
    assert took < timeout + 45, f"the hive took {took:.1f} s after the kill"
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "failed" and "shard(s) 1" in run["message"]
    assert "swarm_1" in text and "hive       1" in text
