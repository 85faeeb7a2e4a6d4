"""Fault injection with real processes: field_world_node, two swarm_sim_node shards and
hive_supervisor_node (the executables in the venv), own domain id, localhost only.

One experiment of three sorties, one field_world and two shards for the whole test; the
hive is stopped in each phase of a sortie in turn and started again with the same command
each time: kill -9 while planning sortie 2; SIGTERM while planning it again; kill -9
between the two shards' uploads of sortie 2 (shard 1 frozen with SIGSTOP); kill -9 after
the broadcast of sortie 3 (both shards frozen: no upload in); SIGINT while waiting for
sortie 3's uploads; kill -9 while writing the results. Each signal ends the hive as
``interrupted`` (exit 143 / 130) with the completed sorties and the journal on disk. The
last start ends with exactly the results of the same closed loop run in process
(parameters, uploads, metrics): nothing lost, nothing planned twice."""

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
SORTIES = 3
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

    def __init__(self, tmp_path, scenario):
        self.scenario = scenario
        self.tmp = tmp_path
        self.domain = allocate_domain_id()
        self.env = _env(self.domain)
        self.out = str(tmp_path / "out")
        self.procs = {}
        self.logs = {}
        self._start("field", _cmd("field_world_node", scenario=scenario))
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
        params = dict(scenario=self.scenario, shard_count=SHARDS, budget=BUDGET, seed=SEED, out_dir=self.out,
                      sortie_timeout=30.0, plots=True, shard_loss_timeout=0.0)   # shards are frozen on purpose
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


@pytest.fixture(scope="module")
def scenario3(tmp_path_factory):
    """The small scenario with three sorties."""
    import yaml

    raw = yaml.safe_load(open(SMALL))
    raw["objective"]["sorties"] = SORTIES
    path = tmp_path_factory.mktemp("scenario") / "ros_small_3.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


@pytest.fixture
def graph(tmp_path, scenario3):
    g = Graph(tmp_path, scenario3)
    try:
        yield g
    finally:
        g.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory, scenario3):
    """The same closed loop in process (pollinate optimize --strategy closed), result.json (its
    true_wind, which the hive never learns, and wall times aside)."""
    out = tmp_path_factory.mktemp("inprocess")
    subprocess.run([os.path.join(VENV_BIN, "pollinate"), "optimize", "--scenario", scenario3, "--strategy", "closed",
                    "--budget", str(BUDGET), "--seed", str(SEED), "--shards", str(SHARDS), "--validation-runs", "0",
                    "--no-plots", "--out", str(out)], check=True, capture_output=True, timeout=120)
    return json.loads((out / "result.json").read_text())


def _check_finished(g, reference, log):
    result = json.loads(open(os.path.join(g.out, "result.json")).read())
    assert _strip(result) == _strip(reference), log[-3000:]
    run = json.loads(open(os.path.join(g.out, "ros_run.json")).read())
    assert run["status"] == "done" and [s["sortie"] for s in run["sorties"]] == list(range(1, SORTIES + 1))
    assert run["uploads_rejected"] == []
    recs = _journal(g.out)
    assert [r["sortie"] for r in recs if r["type"] == "planned"] == list(range(1, SORTIES + 1))   # never twice
    assert sorted((r["sortie"], r["shard"]) for r in recs if r["type"] == "upload") == \
        [(s, k) for s in range(1, SORTIES + 1) for k in range(SHARDS)]
    for name in ("params.yaml", "trace.png", "visits.png", "sorties.tsv"):
        assert os.path.getsize(os.path.join(g.out, name)) > 0
    assert not [f for f in os.listdir(g.out) if f.startswith(".")]    # a killed writer's temporaries are gone
    return recs


def _count(recs, kind, sortie=None):
    return sum(r["type"] == kind and (sortie is None or r["sortie"] == sortie) for r in recs)


def _kill_hive_when(g, cond, what):
    hive = g.start_hive()
    _wait(lambda: cond(_journal(g.out)) or hive.poll() is not None, what)
    assert hive.poll() is None, f"the hive ended before {what}:\n" + g.log(f"hive{g.hive_runs}")[-3000:]
    hive.send_signal(signal.SIGKILL)
    hive.wait(timeout=10)
    return _journal(g.out)


def _interrupt(g, hive, sig, code, recorded):
    """Send ``sig`` to the running hive: exit ``code`` within seconds, ``interrupted`` run log."""
    t0 = time.monotonic()
    hive.send_signal(sig)
    rc = hive.wait(timeout=15)
    took = time.monotonic() - t0
    log = g.log(f"hive{g.hive_runs}")
    assert rc == code, log[-3000:]
    assert took < 5.0, f"{took:.1f} s from the signal to the exit"
    run = json.loads(open(os.path.join(g.out, "ros_run.json")).read())
    assert run["status"] == "interrupted" and [s["sortie"] for s in run["sorties"]] == recorded, run
    assert "interrupted" in run["message"]
    assert not os.path.exists(os.path.join(g.out, "result.json"))
    os.unlink(os.path.join(g.out, "ros_run.json"))


def test_kill_and_interrupt_in_every_phase_then_the_same_command_resumes(graph, reference):
    g = graph
    # 1. kill -9 while planning sortie 2 (sortie 1 recorded, no plan of sortie 2 journaled yet)
    recs = _kill_hive_when(g, lambda r: r and r[-1]["type"] == "recorded" and r[-1]["sortie"] == 1,
                           "sortie 1 to be recorded")
    assert recs[-1]["type"] == "recorded", "the kill missed the planning of sortie 2"
    eid = recs[0]["experiment_id"]
    # 2. SIGTERM while planning sortie 2: exit 143, sortie 1 kept
    hive = g.start_hive()
    _wait(lambda: "resumed from" in g.log(f"hive{g.hive_runs}") or hive.poll() is not None, "the hive to resume")
    log = g.log(f"hive{g.hive_runs}")
    assert f"resuming experiment {eid!r}" in log and "1 sortie(s) recorded" in log, log[-3000:]
    assert _count(_journal(g.out), "planned", 2) == 0, "the signal missed the planning of sortie 2"
    _interrupt(g, hive, signal.SIGTERM, 143, [1])
    # 3. kill -9 between the two shards' uploads of sortie 2 (shard 1 frozen)
    shard1 = g.procs["swarm_1"].pid
    os.kill(shard1, signal.SIGSTOP)
    try:
        recs = _kill_hive_when(g, lambda r: any(x["type"] == "upload" and x["sortie"] == 2 for x in r),
                               "shard 0's upload of sortie 2")
    finally:
        os.kill(shard1, signal.SIGCONT)
    assert [(r["sortie"], r["shard"]) for r in recs if r["type"] == "upload" and r["sortie"] == 2] == [(2, 0)]
    # 4. kill -9 after the broadcast of sortie 3, no upload in (both shards frozen)
    hive = g.start_hive()
    _wait(lambda: _count(_journal(g.out), "recorded", 2) == 1 or hive.poll() is not None, "sortie 2 to be recorded")
    g.signal_shards(signal.SIGSTOP)
    try:
        _wait(lambda: _count(_journal(g.out), "broadcast", 3) == 1 or hive.poll() is not None,
              "the broadcast of sortie 3")
        assert hive.poll() is None, g.log(f"hive{g.hive_runs}")[-3000:]
        hive.send_signal(signal.SIGKILL)
        hive.wait(timeout=10)
        recs = _journal(g.out)
        assert _count(recs, "upload", 3) == 0 and recs[-1]["type"] == "broadcast"
        # 5. SIGINT while waiting for sortie 3's uploads (broadcast again from the journal): exit 130
        hive = g.start_hive()
        _wait(lambda: "(from the journal" in g.log(f"hive{g.hive_runs}") or hive.poll() is not None,
              "sortie 3 to be broadcast again")
        _interrupt(g, hive, signal.SIGINT, 130, [1, 2])
    finally:
        g.signal_shards(signal.SIGCONT)
    # 6. kill -9 while writing the results (every sortie recorded, ros_run.json -- written last -- not yet there)
    done = os.path.join(g.out, "ros_run.json")
    recs = _kill_hive_when(g, lambda r: _count(r, "recorded") == SORTIES, "sortie 3 to be recorded")
    assert not os.path.exists(done), "the kill missed the result writing"
    # 7. the same command once more: done, the uninterrupted run's results
    rc, log = g.run_hive()
    assert rc == 0, log[-3000:]
    recs = _check_finished(g, reference, log)
    assert recs[0]["experiment_id"] == eid and _count(recs, "header") == 1
    assert _count(recs, "broadcast") == SORTIES                # each sortie's broadcast journaled once


def test_fresh_moves_the_old_files_aside(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "result.json").write_text('{"old": true}')
    (out / "journal.jsonl").write_text('{"v":1,"type":"header","experiment_id":"old","format":"hive-journal"}\n')
    env = _env(allocate_domain_id())
    proc = subprocess.run(_cmd("hive_supervisor_node", scenario=SMALL, out_dir=str(out), fresh=True,
                               layout_timeout=1.0), env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr[-2000:]                 # no field_world: no layout
    prev = [d for d in os.listdir(out) if d.startswith("previous-")]
    assert len(prev) == 1
    assert sorted(os.listdir(out / prev[0])) == ["journal.jsonl", "result.json"]
    assert (out / prev[0] / "result.json").read_text() == '{"old": true}'
    assert "old" not in (out / "journal.jsonl").read_text()        # a new journal (empty: no experiment began)


def test_pollinate_optimize_killed_mid_run_resumes_from_its_journal(tmp_path, scenario3, reference):
    """The in-process path (``pollinate optimize --strategy closed --out DIR``, the same engine)
    killed with SIGKILL after its first sortie, then run again: the uninterrupted result."""
    out = str(tmp_path / "cli")
    cmd = [os.path.join(VENV_BIN, "pollinate"), "optimize", "--scenario", scenario3, "--strategy", "closed",
           "--budget", str(BUDGET), "--seed", str(SEED), "--shards", str(SHARDS), "--validation-runs", "0",
           "--no-plots", "--out", out]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait(lambda: _count(_journal(out), "recorded") >= 1 or proc.poll() is not None, "sortie 1 to be recorded")
        assert proc.poll() is None, "pollinate ended before the kill"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not os.path.exists(os.path.join(out, "result.json"))
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "resumed" in done.stderr
    result = json.loads(open(os.path.join(out, "result.json")).read())
    assert _strip(result) == _strip(reference)
    recs = _journal(out)
    assert [r["sortie"] for r in recs if r["type"] == "planned"] == list(range(1, SORTIES + 1))
