"""The experiment journal (hive_supervisor.journal) and resuming from it, without ROS: the
engine with the in-process swarm is cut after every journal line (and in the middle of
the next one, as a crash would), started again on the cut journal, and must end with
the uninterrupted run's results without planning a journaled sortie again."""

import json
import os

import numpy as np
import pytest

from hive_supervisor.journal import JOURNAL_NAME, VERSION, Journal, JournalError, move_aside, read_journal
from hive_supervisor.planning import build_strategy
from pollinate.inprocess import run_closed_loop_in_process

SEED = 5
BUDGET = 20


def strategy_for(scenario, **kw):
    return build_strategy(scenario, strategy="closed", budget=BUDGET, seed=SEED, **kw)


def counting(strategy):
    """Count the planner's plan calls (the real planner runs)."""
    calls = []
    real = strategy.planner.plan

    def plan(*a, **k):
        calls.append(k.get("sortie_index"))
        return real(*a, **k)
    strategy.planner.plan = plan
    return calls


def comparable(rec):
    """A run record without wall times, as plain JSON."""
    from hive_supervisor.results import plain

    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if "wall" not in k}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o
    return strip(json.loads(json.dumps(plain(rec), default=float)))


@pytest.fixture(scope="module")
def reference(ros_small, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    rec = run_closed_loop_in_process(ros_small, strategy_for(ros_small, wind_estimation=True), seed=SEED,
                                     shard_count=2, journal_dir=str(out))
    lines = (out / JOURNAL_NAME).read_bytes().split(b"\n")[:-1]
    return comparable(rec), lines


def test_journal_holds_every_decision_in_order(reference):
    _, lines = reference
    kinds = [json.loads(x)["type"] for x in lines]
    assert kinds == ["header"] + ["planned", "broadcast", "upload", "upload", "recorded"] * 2
    assert all(json.loads(x)["v"] == VERSION for x in lines)


@pytest.mark.parametrize("torn", [False, True])
def test_resume_after_every_journal_line_gives_the_same_result(ros_small, reference, tmp_path, torn):
    ref, lines = reference
    for k in range(1, len(lines) + 1):
        out = tmp_path / f"cut{k}"
        out.mkdir()
        data = b"\n".join(lines[:k]) + b"\n"
        if torn and k < len(lines):
            data += lines[k][: len(lines[k]) // 2]         # a crash while writing line k+1
        (out / JOURNAL_NAME).write_bytes(data)
        strat = strategy_for(ros_small, wind_estimation=True)
        calls = counting(strat)
        rec = run_closed_loop_in_process(ros_small, strat, seed=SEED, shard_count=2, journal_dir=str(out))
        assert comparable(rec) == ref, f"cut after line {k}"
        planned_before = {json.loads(x)["sortie"] for x in lines[:k] if json.loads(x)["type"] == "planned"}
        assert not planned_before & set(calls), f"cut after line {k}: re-planned {planned_before & set(calls)}"
        assert sorted(set(calls) | planned_before) == [1, 2]
        records, _ = read_journal(str(out / JOURNAL_NAME))
        assert [r["sortie"] for r in records if r["type"] == "planned"] == [1, 2]      # never twice
        assert sorted((r["sortie"], r["shard"]) for r in records if r["type"] == "upload") == \
            [(1, 0), (1, 1), (2, 0), (2, 1)]


def test_a_complete_journal_plans_and_flies_nothing(ros_small, reference, tmp_path):
    ref, lines = reference
    (tmp_path / JOURNAL_NAME).write_bytes(b"\n".join(lines) + b"\n")
    strat = strategy_for(ros_small, wind_estimation=True)
    calls = counting(strat)
    import swarm_sim.shard as shard_mod
    flown = []
    real_fly = shard_mod.Shard.fly_batches
    shard_mod.Shard.fly_batches = lambda self, b, p, **kw: flown.append(b.sortie_index) or real_fly(self, b, p, **kw)
    try:
        rec = run_closed_loop_in_process(ros_small, strat, seed=SEED, shard_count=2, journal_dir=str(tmp_path))
    finally:
        shard_mod.Shard.fly_batches = real_fly
    assert calls == [] and flown == []
    assert comparable(rec) == ref


def test_another_experiment_in_the_folder_is_refused(ros_small, reference, tmp_path):
    _, lines = reference
    (tmp_path / JOURNAL_NAME).write_bytes(b"\n".join(lines) + b"\n")
    strat = build_strategy(ros_small, strategy="closed", budget=BUDGET, seed=SEED + 1)
    with pytest.raises(JournalError, match=r"different experiment \(seed: journaled 5, now 6\).*fresh"):
        run_closed_loop_in_process(ros_small, strat, seed=SEED + 1, shard_count=2, journal_dir=str(tmp_path))
    with pytest.raises(JournalError, match=r"shard_count"):
        run_closed_loop_in_process(ros_small, strategy_for(ros_small, wind_estimation=True), seed=SEED,
                                   shard_count=3, journal_dir=str(tmp_path))
    # nothing was appended by the refused runs
    assert (tmp_path / JOURNAL_NAME).read_bytes() == b"\n".join(lines) + b"\n"


def test_fresh_moves_the_old_files_aside(ros_small, reference, tmp_path):
    ref, lines = reference
    (tmp_path / JOURNAL_NAME).write_bytes(b"\n".join(lines) + b"\n")
    (tmp_path / "result.json").write_text("{}")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "x").write_text("x")
    strat = build_strategy(ros_small, strategy="closed", budget=BUDGET, seed=SEED + 1)
    run_closed_loop_in_process(ros_small, strat, seed=SEED + 1, shard_count=2, journal_dir=str(tmp_path), fresh=True)
    prev = [p for p in os.listdir(tmp_path) if p.startswith("previous-")]
    assert len(prev) == 1
    moved = tmp_path / prev[0]
    assert sorted(os.listdir(moved)) == [JOURNAL_NAME, "result.json", "sub"]
    assert (moved / JOURNAL_NAME).read_bytes() == b"\n".join(lines) + b"\n"
    assert (moved / "sub" / "x").read_text() == "x"
    records, _ = read_journal(str(tmp_path / JOURNAL_NAME))
    assert records[0]["fingerprint"]["seed"] == SEED + 1
    assert move_aside(str(tmp_path / "nonexistent")) is None


def test_reader_tolerates_a_torn_tail_and_refuses_damage_elsewhere(tmp_path):
    j = Journal.open(str(tmp_path))
    j.write_header("e1", {"seed": 1})
    j.append({"type": "broadcast", "sortie": 1})
    j.append({"type": "from-the-future", "anything": [1, 2]})      # a later version's line type
    j.close()
    path = tmp_path / JOURNAL_NAME
    intact = path.read_bytes()
    path.write_bytes(intact + b'{"v":1,"type":"upl')
    j = Journal.open(str(tmp_path))                               # the torn line is cut off
    assert [r["type"] for r in j.records] == ["header", "broadcast", "from-the-future"]
    j.append({"type": "recorded", "sortie": 1})
    j.close()
    records, good = read_journal(str(path))
    assert [r["type"] for r in records][-1] == "recorded" and good == path.stat().st_size
    # damage before the last line
    lines = path.read_bytes().split(b"\n")
    lines[1] = b"garbage"
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(JournalError, match=rf"{JOURNAL_NAME}: line 2: malformed"):
        Journal.open(str(tmp_path))
    # a newer format version
    path.write_bytes(intact + json.dumps({"v": VERSION + 1, "type": "planned"}).encode() + b"\n")
    with pytest.raises(JournalError, match="newer than this hive"):
        read_journal(str(path))


def test_floats_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.random(1000) * 10.0 ** rng.integers(-300, 300, 1000)
    j = Journal.open(str(tmp_path))
    j.write_header("e", {})
    j.append({"type": "upload", "visits_per_cell": x})
    j.close()
    records, _ = read_journal(str(tmp_path / JOURNAL_NAME))
    assert np.array_equal(np.asarray(records[1]["visits_per_cell"]), x)


def test_atomic_result_files_get_the_ordinary_mode(tmp_path):
    """Temporaries are created 0600 (mkstemp); the renamed result file must get what a plain
    open() would give it (0666 less the umask), not stay private."""
    import stat

    from hive_supervisor.results import atomic_path, write_text_atomic

    old = os.umask(0o022)
    try:
        write_text_atomic(str(tmp_path / "result.json"), "{}\n")
        with atomic_path(str(tmp_path / "trace.png")) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"png")
    finally:
        os.umask(old)
    for name in ("result.json", "trace.png"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o644, name
    assert sorted(os.listdir(tmp_path)) == ["result.json", "trace.png"]      # no temporaries left
