"""Fault injection with real processes: field_world_node, two swarm_sim_node shards and
hive_supervisor_node (the executables in the venv), own domain id, localhost only.

The hive is killed with SIGKILL in each phase of a sortie -- while planning, after the
broadcast (shards frozen with SIGSTOP so that no upload is in), between the two shards'
uploads, while writing the results -- and started again with the same command: it
resumes from its journal and ends with exactly the results of the same closed loop
run in process (parameters, uploads, metrics), nothing lost, nothing planned twice.
SIGTERM / SIGINT end the hive as ``interrupted`` (exit 143 / 130) with the completed
sorties and the journal on disk; the same command then finishes the run."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import SMALL, allocate_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.system]

VENV_BIN = os.path.dirname(sys.executable)
SEED = 2
BUDGET = 1000        # planning sortie 2 takes ~0.5 s here: a window to kill the hive in
SHARDS = 2
WAIT = 60.0          # bound on every wait


def _env(domain):
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1")
    return env


def _cmd(exe, **params):
    args = [os.path.join(VENV_BIN, exe), "--ros-args"]
    for k, v in params.items():
        v = ("true" if v else "false") if isinstance(v, bool) else v
        args += ["-p", f"{k}:={v}"]
    return args


def _strip(o):
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items()
                if "wall" not in k and k not in ("plan_s", "wait_s", "transport", "experiment_id", "true_wind")}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


def _journal(out):
    path = os.path.join(out, "journal.jsonl")
    if not os.path.exists(path):
        return []
    recs = []
    with open(path, "rb") as fh:
        for line in fh.read().split(b"\n"):
            try:
                recs.append(json.loads(line))
            except ValueError:
                pass
    return recs


def _wait(pred, what, timeout=WAIT, poll=0.005):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


class Graph:
    """field_world + shards as processes; the hive started (and killed) by the test."""

    def __init__(self, tmp_path):
        self.tmp = tmp_path
        self.domain = allocate_domain_id()
        self.env = _env(self.domain)
        self.out = str(tmp_path / "out")
        self.procs = {}
        self.logs = {}
        self._start("field", _cmd("field_world_node", scenario=SMALL))
        for k in range(SHARDS):
            self._start(f"swarm_{k}", _cmd("swarm_sim_node", shard_index=k, shard_count=SHARDS, wind_x=1.0,
                                           wind_y=-2.0))
        for k in range(SHARDS):
            _wait(lambda k=k: "listening on" in self.log(f"swarm_{k}"), f"shard {k} to get the layout")
        self.hive_runs = 0

    def _start(self, name, cmd):
        log = open(self.tmp / f"{name}.log", "ab")
        self.logs[name] = self.tmp / f"{name}.log"
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()

    def log(self, name):
        return self.logs[name].read_text(errors="replace") if self.logs[name].exists() else ""

    def hive_cmd(self, **extra):
        params = dict(scenario=SMALL, shard_count=SHARDS, budget=BUDGET, seed=SEED, out_dir=self.out,
                      sortie_timeout=30.0, plots=True)
        params.update(extra)
        return _cmd("hive_supervisor_node", **params)

    def start_hive(self, **extra):
        self.hive_runs += 1
        self._start(f"hive{self.hive_runs}", self.hive_cmd(**extra))
        return self.procs[f"hive{self.hive_runs}"]

    def run_hive(self, **extra):
        p = self.start_hive(**extra)
        rc = p.wait(timeout=WAIT)
        return rc, self.log(f"hive{self.hive_runs}")

    def restart_shards(self):
        for k in range(SHARDS):
            p = self.procs[f"swarm_{k}"]
            p.send_signal(signal.SIGINT)
            p.wait(timeout=10)
        for k in range(SHARDS):
            self.logs[f"swarm_{k}"].unlink()
            self._start(f"swarm_{k}", _cmd("swarm_sim_node", shard_index=k, shard_count=SHARDS, wind_x=1.0,
                                           wind_y=-2.0))
        for k in range(SHARDS):
            _wait(lambda k=k: "listening on" in self.log(f"swarm_{k}"), f"shard {k} to get the layout")

    def signal_shards(self, sig):
        for k in range(SHARDS):
            os.kill(self.procs[f"swarm_{k}"].pid, sig)

    def close(self):
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.kill(p.pid, signal.SIGCONT)
                    p.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass
        for p in self.procs.values():
            try:
                p.wait(timeout=8)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


@pytest.fixture
def graph(tmp_path):
    g = Graph(tmp_path)
    try:
        yield g
    finally:
        g.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same closed loop in process (pollinate optimize --strategy closed), result.json (its
    true_wind, which the hive never learns, and wall times aside)."""
    out = tmp_path_factory.mktemp("inprocess")
    subprocess.run([os.path.join(VENV_BIN, "pollinate"), "optimize", "--scenario", SMALL, "--strategy", "closed",
                    "--budget", str(BUDGET), "--seed", str(SEED), "--shards", str(SHARDS), "--validation-runs", "0",
                    "--no-plots", "--out", str(out)], check=True, capture_output=True, timeout=120)
    return json.loads((out / "result.json").read_text())


def _check_finished(g, reference, log):
    result = json.loads(open(os.path.join(g.out, "result.json")).read())
    assert _strip(result) == _strip(reference), log[-3000:]
    run = json.loads(open(os.path.join(g.out, "ros_run.json")).read())
    assert run["status"] == "done" and [s["sortie"] for s in run["sorties"]] == [1, 2]
    assert run["uploads_rejected"] == []
    recs = _journal(g.out)
    assert [r["sortie"] for r in recs if r["type"] == "planned"] == [1, 2]        # never planned twice
    assert sorted((r["sortie"], r["shard"]) for r in recs if r["type"] == "upload") == \
        [(s, k) for s in (1, 2) for k in range(SHARDS)]
    for name in ("params.yaml", "trace.png", "visits.png", "sorties.tsv"):
        assert os.path.getsize(os.path.join(g.out, name)) > 0
    assert not [f for f in os.listdir(g.out) if f.startswith(".")]    # a killed writer's temporaries are gone
    return recs


def _kill_hive_when(g, cond, what):
    hive = g.start_hive()
    _wait(lambda: cond(_journal(g.out)) or hive.poll() is not None, what)
    assert hive.poll() is None, f"the hive ended before {what}:\n" + g.log(f"hive{g.hive_runs}")[-3000:]
    hive.send_signal(signal.SIGKILL)
    hive.wait(timeout=10)
    return _journal(g.out)


def test_kill_while_planning(graph, reference):
    g = graph
    recs = _kill_hive_when(g, lambda r: r and r[-1]["type"] == "recorded" and r[-1]["sortie"] == 1,
                           "sortie 1 to be recorded")
    assert recs[-1]["type"] == "recorded", "the kill missed the planning of sortie 2"
    eid = recs[0]["experiment_id"]
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    assert f"resuming experiment {eid!r}" in log and "1 sortie(s) recorded" in log
    recs = _check_finished(g, reference, log)
    assert recs[0]["experiment_id"] == eid


def test_kill_after_the_broadcast(graph, reference):
    g = graph
    g.signal_shards(signal.SIGSTOP)                         # no upload can come in
    try:
        recs = _kill_hive_when(g, lambda r: r and r[-1]["type"] == "broadcast", "the broadcast of sortie 1")
    finally:
        g.signal_shards(signal.SIGCONT)
    assert [r["type"] for r in recs][-2:] == ["planned", "broadcast"] and recs[-1]["sortie"] == 1
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    assert "from the journal" in log                        # sortie 1 broadcast again, not planned again
    _check_finished(g, reference, log)


def test_kill_between_two_shards_uploads(graph, reference):
    g = graph
    shard1 = g.procs["swarm_1"].pid
    os.kill(shard1, signal.SIGSTOP)
    try:
        recs = _kill_hive_when(g, lambda r: any(x["type"] == "upload" and x["shard"] == 0 for x in r),
                               "shard 0's upload of sortie 1")
    finally:
        os.kill(shard1, signal.SIGCONT)
    ups = [(r["sortie"], r["shard"]) for r in recs if r["type"] == "upload"]
    assert ups == [(1, 0)]
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    _check_finished(g, reference, log)


def test_kill_while_writing_results(graph, reference):
    g = graph
    done = os.path.join(g.out, "ros_run.json")
    recs = _kill_hive_when(g, lambda r: sum(x["type"] == "recorded" for x in r) == 2, "sortie 2 to be recorded")
    assert not os.path.exists(done), "the kill missed the result writing"
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    _check_finished(g, reference, log)


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_ends_the_run_as_interrupted_and_the_same_command_resumes(graph, reference, sig, code):
    g = graph
    hive = g.start_hive()
    if sig == signal.SIGINT:          # interrupt while waiting for uploads (shards frozen)
        _wait(lambda: sum(x["type"] == "recorded" for x in _journal(g.out)) == 1, "sortie 1 to be recorded")
        g.signal_shards(signal.SIGSTOP)
        _wait(lambda: any(x["type"] == "broadcast" and x["sortie"] == 2 for x in _journal(g.out)),
              "the broadcast of sortie 2")
    else:                             # interrupt while planning sortie 2
        _wait(lambda: (lambda r: r and r[-1]["type"] == "recorded")(_journal(g.out)), "sortie 1 to be recorded")
    t0 = time.monotonic()
    hive.send_signal(sig)
    rc = hive.wait(timeout=15)
    took = time.monotonic() - t0
    if sig == signal.SIGINT:
        g.signal_shards(signal.SIGCONT)
    log = g.log(f"hive{g.hive_runs}")
    assert rc == code, log[-3000:]
    assert took < 5.0
    run = json.loads(open(os.path.join(g.out, "ros_run.json")).read())
    assert run["status"] == "interrupted" and [s["sortie"] for s in run["sorties"]] == [1]
    assert "interrupted" in run["message"]
    rc, log = g.run_hive()                   # the same command
    assert rc == 0, log[-3000:]
    _check_finished(g, reference, log)


def test_fresh_starts_over_and_keeps_the_old_files(graph, reference):
    g = graph
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    old = json.loads(open(os.path.join(g.out, "result.json")).read())
    g.restart_shards()                       # a shard follows one experiment; the fresh run is another
    rc, log = g.run_hive(fresh=True)
    assert rc == 0, log[-3000:]
    prev = [d for d in os.listdir(g.out) if d.startswith("previous-")]
    assert len(prev) == 1
    assert json.loads(open(os.path.join(g.out, prev[0], "result.json")).read()) == old
    assert os.path.exists(os.path.join(g.out, prev[0], "journal.jsonl"))
    recs = _check_finished(g, reference, log)
    assert recs[0]["experiment_id"] != old["experiment_id"]
