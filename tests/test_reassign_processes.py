"""``on_shard_loss reassign`` with real processes (own domain id, localhost only).

* Node processes (field_world, two shards, the hive from .venv/bin), the small scenario with
  three sorties: shard 1 is killed with SIGKILL after its upload of sortie 1 and shard 0 is
  deactivated (``lifecycle`` ``deactivate``: it keeps beating and holds what it gets); the hive
  hands shard 1's share of sortie 2 to shard 0; shard 1 is started again with the same command,
  flies sortie 2's share itself before shard 0 does (it beats the reassignment; shard 0's copy,
  once reactivated, is a duplicate) and flies its own share of sortie 3; the result is exactly
  the healthy in-process run's.
* The launcher: ``--on-shard-loss reassign`` with a shard killed mid-run exits 0 and
  ros_run.json names the lost shard and who flew its share; ``--on-shard-loss bogus`` and
  ``--shard-loss-timeout`` without a number exit 2 with one line naming the option.
"""

import json
import os
import signal
import subprocess
import time

import pytest

from conftest import SMALL, allocate_domain_id, spin_until
import test_durable_processes as dp
from test_durable_processes import Graph, _journal, _strip, _wait
from test_ros_launcher import SCRIPT, VENV, _env as launcher_env, _started

pytestmark = [pytest.mark.ros, pytest.mark.system]

SEED = 2
BUDGET = 1000        # planning a sortie takes ~0.5 s: shard 1 is killed before it flies sortie 2
SORTIES = 3
LOSS = 3.0           # s of heartbeat silence: shard 1 lost


@pytest.fixture(scope="module")
def scenario3(tmp_path_factory):
    import yaml

    raw = yaml.safe_load(open(SMALL))
    raw["objective"]["sorties"] = SORTIES
    path = tmp_path_factory.mktemp("scenario") / "ros_small_3.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def _reference(tmp_path, scenario, shards=2, budget=BUDGET, seed=SEED):
    out = tmp_path / "inprocess"
    subprocess.run([os.path.join(VENV, "bin", "pollinate"), "optimize", "--scenario", scenario, "--strategy", "closed",
                    "--budget", str(budget), "--seed", str(seed), "--shards", str(shards), "--validation-runs", "0",
                    "--no-plots", "--out", str(out)], check=True, capture_output=True, timeout=120)
    return json.loads((out / "result.json").read_text())


class NamedGraph(Graph):
    """test_durable_processes' graph with the shards named swarm_sim_<k> (their lifecycle
    services apart), and a client of shard 0's ``change_state`` in this process."""

    def __init__(self, tmp_path, scenario):
        import rclpy
        import rclpy.executors
        from lifecycle_msgs.srv import ChangeState

        self.scenario, self.tmp = scenario, tmp_path
        self.domain = allocate_domain_id()
        self.env = dp._env(self.domain)
        self.out = str(tmp_path / "out")
        self.procs, self.logs, self.hive_runs = {}, {}, 0
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node("reassign_test_client", context=self.ctx)
        self.client = self.node.create_client(ChangeState, "/swarm_sim_0/change_state")
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._start("field", dp._cmd("field_world_node", scenario=scenario))
        for k in range(2):
            self.start_shard(k)
        for k in range(2):
            _wait(lambda k=k: "listening on" in self.log(f"swarm_{k}"), f"shard {k} to get the layout")
        assert spin_until(self.ex, self.client.service_is_ready, 30), "no /swarm_sim_0/change_state"

    def start_shard(self, k):
        self._start(f"swarm_{k}", dp._cmd("swarm_sim_node", shard_index=k, shard_count=2, wind_x=1.0, wind_y=-2.0)
                    + ["-r", f"__node:=swarm_sim_{k}"])

    def transition(self, transition_id):
        from lifecycle_msgs.srv import ChangeState

        req = ChangeState.Request()
        req.transition.id = transition_id
        fut = self.client.call_async(req)
        assert spin_until(self.ex, fut.done, 20) and fut.result().success, f"transition {transition_id} of shard 0"

    def close(self):
        try:
            super().close()
        finally:
            self.ex.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self.ctx.try_shutdown()


def test_killed_shard_is_reassigned_then_rejoins_and_the_result_is_a_healthy_runs(tmp_path, scenario3):
    from lifecycle_msgs.msg import Transition

    old = (dp.BUDGET, dp.SEED)
    dp.BUDGET, dp.SEED = BUDGET, SEED
    g = NamedGraph(tmp_path, scenario3)
    try:
        t0 = time.monotonic()
        hive = g.start_hive(on_shard_loss="reassign", shard_loss_timeout=LOSS, sortie_timeout=60.0)
        _wait(lambda: any(r["type"] == "upload" and r["sortie"] == 1 and r["shard"] == 1 for r in _journal(g.out))
              or hive.poll() is not None, "the hive to journal shard 1's upload of sortie 1")
        g.procs["swarm_1"].send_signal(signal.SIGKILL)         # shard 1 dies after sortie 1
        g.procs["swarm_1"].wait(timeout=10)
        t_kill = time.monotonic()
        # shard 0 out of service (it keeps beating: alive, so it is the assignee; it holds what it gets)
        g.transition(Transition.TRANSITION_DEACTIVATE)
        assigned = _wait(lambda: [r for r in _journal(g.out) if r["type"] == "assignment"] or hive.poll() is not None,
                         "the reassignment of shard 1's share", timeout=LOSS + 30)
        noticed = time.monotonic() - t_kill
        assert hive.poll() is None, g.log(f"hive{g.hive_runs}")[-3000:]
        lost_sortie = assigned[0]["sortie"]
        assert (assigned[0]["share"], assigned[0]["assigned_to"]) == (1, 0)
        os.rename(g.logs["swarm_1"], tmp_path / "swarm_1-killed.log")
        g.start_shard(1)                                        # the same command again
        _wait(lambda: f"sortie {lost_sortie}: uploaded" in g.log("swarm_1"), "the restarted shard 1's upload")
        g.transition(Transition.TRANSITION_ACTIVATE)           # shard 0 flies what it held
        rc = hive.wait(timeout=90)
        wall = time.monotonic() - t0
        log = g.log(f"hive{g.hive_runs}")
        assert rc == 0, log[-3000:]
    finally:
        dp.BUDGET, dp.SEED = old
        g.close()
    print(f"reassign with processes: loss noticed {noticed:.1f} s after the kill (shard_loss_timeout {LOSS:g} s), "
          f"{wall:.1f} s for the run")
    assert noticed < LOSS + 15
    result = json.loads(open(os.path.join(g.out, "result.json")).read())
    assert _strip(result) == _strip(_reference(tmp_path, scenario3))
    run = json.loads(open(os.path.join(g.out, "ros_run.json")).read())
    assert run["status"] == "done" and run["uploads_rejected"] == []
    assert [(r["sortie"], r["lost_shard"], r["assigned_to"]) for r in run["reassigned"]] == [(lost_sortie, 1, 0)]
    recs = _journal(g.out)
    ups = {(r["sortie"], r["shard"]): r for r in recs if r["type"] == "upload"}
    assert sorted(ups) == [(j, k) for j in range(1, SORTIES + 1) for k in range(2)]
    assert "flown_by" not in ups[(lost_sortie, 1)]          # the restarted shard beat the reassignment
    assert all("flown_by" not in ups[(SORTIES, k)] for k in range(2))    # and flies its own share afterwards
    assert "duplicate upload" in log and "flown by shard 0" in log     # shard 0's copy of share 1: the same visits
    assert f"sortie {SORTIES}: uploaded" in g.log("swarm_1")
    assert [r["sortie"] for r in recs if r["type"] == "planned"] == list(range(1, SORTIES + 1))


def test_launcher_reassign_with_a_killed_shard_exits_0(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(["bash", SCRIPT, "--scenario", SMALL, "--shards", "2", "--out", str(out), "--domain-id",
                             str(allocate_domain_id()), "--budget", "40", "--sorties", "3", "--seed", "2",
                             "--on-shard-loss", "reassign", "--shard-loss-timeout", "2"],
                            env=launcher_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, killed = [], False
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("run_experiment: started "):
                pids = _started(line)
                break
        log = out / "log" / "swarm_1.log"
        end = time.monotonic() + 60
        while time.monotonic() < end:                  # shard 1 uploads sortie 1, then dies
            if log.exists() and "sortie 1: uploaded" in log.read_text():
                os.killpg(pids["swarm_1"], signal.SIGKILL)
                killed = True
                break
            time.sleep(0.02)
        assert killed, "shard 1 never uploaded sortie 1"
        rest, _ = proc.communicate(timeout=150)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        subprocess.run([os.path.join(VENV, "bin", "fastdds"), "shm", "clean"], capture_output=True,
                       env=launcher_env())
    text = "".join(lines)
    assert proc.returncode == 0, text[-3000:]
    assert "swarm_1 was lost during the run; the hive flew its share elsewhere" in text, text[-3000:]
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "done" and len(run["sorties"]) == 3
    lost = [(r["sortie"], r["lost_shard"], r["assigned_to"]) for r in run["reassigned"]]
    assert lost and all(k == 1 and a == 0 for _, k, a in lost), lost
    assert (out / "result.json").is_file()


@pytest.mark.parametrize("args,option", [
    (["--on-shard-loss", "bogus"], "--on-shard-loss"), (["--on-shard-loss"], "--on-shard-loss"),
    (["--shard-loss-timeout", "soon"], "--shard-loss-timeout"),
    (["--on-shard-loss", "reassign", "--shard-loss-timeout", "0"], "--on-shard-loss")])
def test_bad_shard_loss_options_exit_2_with_one_line(tmp_path, args, option):
    proc = subprocess.run(["bash", SCRIPT, "--out", str(tmp_path / "run"), *args], env=launcher_env(),
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith(f"run_experiment: {option}") and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert not (tmp_path / "run").exists()
