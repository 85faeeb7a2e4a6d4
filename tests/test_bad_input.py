"""Fault injection, bad input: every class of absurd or broken input of issue 10 given to
the real executables (``pollinate``, ``hive_supervisor_node``, ``field_world_node`` as
subprocesses) ends within seconds with exit status 2 and one line on stderr naming the
file / key / option, never a traceback, and before any big allocation."""

import os
import subprocess
import sys
import time

import pytest
import yaml

from conftest import SMALL, allocate_domain_id

VENV_BIN = os.path.dirname(sys.executable)
LIMIT_S = 20.0        # "within seconds" on a loaded 2-core machine (each process imports numpy/scipy)


def _scenario(tmp_path, name, edit):
    raw = yaml.safe_load(open(SMALL))
    edit(raw)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


def _run(args, env=None):
    t0 = time.monotonic()
    proc = subprocess.run(args, capture_output=True, text=True, timeout=60, env=env)
    return proc, time.monotonic() - t0


def _assert_one_line_exit_2(proc, took, *needles):
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err[-2000:])
    assert "Traceback" not in err and "Traceback" not in proc.stdout
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err[-2000:]
    for n in needles:
        assert n in lines[0], lines[0]
    assert took < LIMIT_S, f"took {took:.1f} s"
    return lines[0]


def _deep_yaml(depth):
    return "a: " + "[" * depth + "]" * depth + "\n"


BAD_SCENARIOS = {
    # name: (edit of the small scenario, what the error names)
    "robots_1e10": (lambda r: r["swarm"].__setitem__("robots", 1e10), ["swarm.robots", "10000000"]),
    "t_s_1e9": (lambda r: r["swarm"].__setitem__("sortie_duration", 1e9), ["swarm.sortie_duration", "steps"]),
    "cell_size_0.001": (lambda r: r["field"].__setitem__("cell_size", 0.001), ["field.cell_size", "cells"]),
    "domain_4e6_ft": (lambda r: r["field"]["domain"].update(width=4e6, height=4e6), ["field.cell_size", "cells"]),
    "sorties_1e6": (lambda r: r["objective"].__setitem__("sorties", 10 ** 6), ["objective.sorties"]),
}


def _in_process(capsys, args):
    """The same ``pollinate`` main, in this process (for the cases beyond one subprocess each)."""
    from pollinate.cli import main

    t0 = time.monotonic()
    code = main(args)
    took = time.monotonic() - t0
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out.out, out.err), took


def test_absurd_scenario_numbers(tmp_path, capsys):
    for case in sorted(BAD_SCENARIOS):
        edit, needles = BAD_SCENARIOS[case]
        path = _scenario(tmp_path, case, edit)
        args = ["layout", "--scenario", path]
        if case == "robots_1e10":          # one of them through the installed executable
            proc, took = _run([os.path.join(VENV_BIN, "pollinate"), *args])
        else:
            proc, took = _in_process(capsys, args)
        _assert_one_line_exit_2(proc, took, f"{case}.yaml", *needles)


def _bomb_file(tmp_path):
    # a 1 KB "billion laughs" in the description: 9 levels of 9 aliases (9**9 = 387 M strings)
    base = open(SMALL).read()
    bomb = ['  - &a0 "lol lol lol lol lol lol lol"']
    for k in range(1, 10):
        bomb.append(f"  - &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    text = "\n".join(ln for ln in base.splitlines() if not ln.startswith(("description", "  Test", "  south")))
    text = text.replace("name: ros_small", "name: ros_small\ndescription:\n" + "\n".join(bomb))
    path = tmp_path / "bomb.yaml"
    path.write_text(text + "\n")
    assert os.path.getsize(path) < 2048
    return str(path)


def _files(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text(_deep_yaml(50_000))
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 8)
    return {"deep": (str(deep), ["deep.yaml", "nested deeper than"]),
            "binary": (str(binary), ["binary.yaml", "not UTF-8", "offset"]),
            "bomb": (_bomb_file(tmp_path), ["bomb.yaml", "alias"])}


@pytest.mark.parametrize("case", ["deep", "binary", "bomb"])
def test_hostile_yaml_files_as_scenario_and_params(tmp_path, capsys, case):
    path, needles = _files(tmp_path)[case]
    proc, took = _run([os.path.join(VENV_BIN, "pollinate"), "layout", "--scenario", path])
    _assert_one_line_exit_2(proc, took, *needles)
    proc, took = _in_process(capsys, ["evaluate", "--scenario", SMALL, "--params", path])
    _assert_one_line_exit_2(proc, took, *needles)


@pytest.mark.parametrize("args, needle", [
    (["evaluate", "--scenario", SMALL, "--params", "paper-table-2", "--seed", str(2 ** 64)], "--seed"),
    (["evaluate", "--scenario", SMALL, "--params", "paper-table-2", "--seed", "-1"], "--seed"),
    (["evaluate", "--scenario", SMALL, "--params", "paper-table-2", "--robots", str(10 ** 10)], "--robots"),
    (["optimize", "--scenario", SMALL, "--budget", str(10 ** 12), "--out", "{tmp}/o"], "--budget"),
    (["optimize", "--scenario", SMALL, "--shards", "0", "--out", "{tmp}/o"], "--shards"),
    (["evaluate", "--scenario", SMALL, "--params", "paper-table-2", "--model", "micro", "--runs", str(10 ** 9)],
     "--runs"),
    (["layout", "--scenario", SMALL, "--json", "{tmp}"], "--json"),
    (["optimize", "--scenario", SMALL, "--out", "{tmp}/file"], "--out"),
])
def test_bad_cli_options(tmp_path, capsys, args, needle):
    (tmp_path / "file").write_text("x")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if needle == "--seed" and args[-1] != "-1":       # 2**64 through the installed executable
        proc, took = _run([os.path.join(VENV_BIN, "pollinate"), *args])
    else:
        proc, took = _in_process(capsys, args)
    _assert_one_line_exit_2(proc, took, needle)


def _node_env():
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(allocate_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


@pytest.mark.ros
@pytest.mark.parametrize("param, needle", [
    ("seed:=18446744073709551616", "seed"),             # 2**64: does not fit the uint64 seed
    ("sortie_timeout:=nan", "sortie_timeout"),
    ("robots:=10000000000", "robots"),
    ("budget:=1000000000000", "budget"),
    ("on_shard_loss:=bogus", "on_shard_loss: expected one of fail, reassign"),
    (["on_shard_loss:=reassign", "shard_loss_timeout:=0.0"], "on_shard_loss: reassign needs shard_loss_timeout > 0"),
])
def test_bad_hive_parameters(param, needle):
    params = [param] if isinstance(param, str) else param
    proc, took = _run([os.path.join(VENV_BIN, "hive_supervisor_node"), "--ros-args",
                       *[a for p in params for a in ("-p", p)]], env=_node_env())
    line = _assert_one_line_exit_2(proc, took, needle)
    assert line.startswith("hive_supervisor_node: ")


@pytest.mark.parametrize("change, needle", [
    (dict(seed=-1), "seed: must be >= 0"), (dict(seed=2 ** 64), "seed: must be <="),
    (dict(sortie_timeout=float("inf")), "sortie_timeout: must be finite"),
    (dict(layout_timeout=-1.0), "layout_timeout: must be > 0"), (dict(layout_timeout=1e9), "layout_timeout"),
    (dict(shard_count=100000), "shard_count: must be <="), (dict(shard_count=0), "shard_count: must be >= 1"),
    (dict(robots=5_000_000, shard_count=2), "per shard"), (dict(budget=-3), "budget: must be >= 1"),
])
def test_hive_parameter_limits(change, needle):
    """The rest of the hive's numeric parameters, through the function the node calls."""
    from bee_agent.checks import check_run_settings
    from hive_supervisor.node import DEFAULTS

    cfg = dict(DEFAULTS, **change)
    check_run_settings(DEFAULTS)
    with pytest.raises(ValueError, match=needle):
        check_run_settings(cfg)


@pytest.mark.ros
@pytest.mark.parametrize("exe, case", [("field_world_node", "bomb"), ("hive_supervisor_node", "robots_1e10")])
def test_hostile_scenario_given_to_the_nodes(tmp_path, exe, case):
    files = _files(tmp_path)
    if case in files:
        path, needles = files[case]
    else:
        edit, needles = BAD_SCENARIOS[case]
        path = _scenario(tmp_path, case, edit)
    proc, took = _run([os.path.join(VENV_BIN, exe), "--ros-args", "-p", f"scenario:={path}"], env=_node_env())
    _assert_one_line_exit_2(proc, took, *needles)


@pytest.mark.ros
def test_hive_out_dir_with_another_experiments_journal(tmp_path):
    from hive_supervisor.journal import Journal

    j = Journal.open(str(tmp_path))
    j.write_header("someone-else", {"seed": 0})
    j.close()
    proc, took = _run([os.path.join(VENV_BIN, "hive_supervisor_node"), "--ros-args", "-p", f"out_dir:={tmp_path}",
                       "-p", "experiment_id:=mine"], env=_node_env())
    _assert_one_line_exit_2(proc, took, "experiment_id", "someone-else", "fresh")


@pytest.mark.parametrize("change, field", [
    (dict(robot_count=1_410_065_408), "robot_count"),      # robots: 1e10 wrapped to uint32 on the wire
    (dict(robot_count=3_000_000, shard_count=1), "robot_count"),
    (dict(sortie_duration=1e9), "sortie_duration"),
    (dict(sortie_count=10 ** 6, sortie_index=1), "sortie_count"),
])
def test_a_shard_refuses_an_absurd_broadcast_before_allocating(ros_small, change, field):
    """A broadcast beyond the maxima (from a rogue or broken hive) is refused by the shard,
    naming the field, and changes no state -- nothing is simulated."""
    from bee_agent.broadcast import Broadcast, BroadcastRejected
    from bee_agent.params import SortieParams
    from swarm_sim.shard import Shard

    sw = ros_small.swarm
    kw = dict(experiment_id="e", sortie_index=1, sortie_count=2, robot_count=300, shard_count=1,
              sortie_duration=sw.sortie_duration, time_step=sw.dt, k_fly=sw.k_fly, seed=0)
    kw.update(change)
    b = Broadcast.from_params(SortieParams(5.0, 4.0, [0.5] * 3, 0.0, 20.0, 1), **kw)
    shard = Shard(ros_small.layout, shard_index=0, shard_count=kw["shard_count"])
    t0 = time.monotonic()
    with pytest.raises(BroadcastRejected) as err:
        shard.decide(b)
    assert err.value.field == field and time.monotonic() - t0 < 1.0
    assert shard.tracker.last_sortie == 0 and shard.tracker.experiment_id == ""


@pytest.mark.parametrize("name", ["x/../../..", "two words", "..", "", "a" * 101, ".hidden"])
def test_unsafe_scenario_names_are_refused(tmp_path, capsys, name):
    path = _scenario(tmp_path, "named", lambda r: r.__setitem__("name", name))
    proc, took = _in_process(capsys, ["layout", "--scenario", path])
    _assert_one_line_exit_2(proc, took, "named.yaml", "name:")
