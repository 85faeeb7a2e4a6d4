"""Batched uploads and early planning (issue 12 item 4), without ROS: the micro model's landing
hook, a shard's batches, the hive's acceptance of batches, and the engine planning sortie j+1
from a landed fraction in process (deterministic; late batches recorded and counted); the
journal resume with batches. The DDS == in-process run is in tests/test_ros_batches.py."""

import json
import os

import numpy as np
import pytest

from bee_agent.broadcast import Broadcast, BroadcastRejected
from bee_agent.upload import Upload
from bee_agent.wire import roundtrip_broadcast
from field_world.scenario import load_scenario
from hive_supervisor.journal import JOURNAL_NAME, read_journal
from hive_supervisor.planning import build_strategy
from hive_supervisor.uploads import ACCEPTED, DUPLICATE, UploadCollector, UploadRejected
from pollinate.inprocess import run_closed_loop_in_process
from swarm_sim.micro import HAVE_NUMBA, MicroModel
from swarm_sim.shard import Shard

HERE = os.path.dirname(__file__)
BATTERY = os.path.join(HERE, "data", "ros_small_battery.yaml")
SEED = 7
BUDGET = 20
PERIOD = 2.0          # s of simulated time between batches (40 steps of 0.05 s)
FRACTION = 0.5


@pytest.fixture(scope="module")
def battery_scenario():
    return load_scenario(BATTERY)


def sortie_params(scenario):
    from bee_agent.params import SortieParams
    return SortieParams(4.0, 3.0, [0.6] * scenario.layout.num_rows, -10.0, 20.0, 2)


def model_for(scenario, backend="numpy", battery=True):
    sw = scenario.swarm
    return MicroModel(scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt,
                      wind=scenario.wind, backend=backend, battery=sw.battery if battery else None)


# ------------------------------------------------------------------------------ micro model
@pytest.mark.parametrize("shard", [(0, 1), (1, 3)])
def test_landing_batches_add_up_to_the_single_upload_bit_for_bit(battery_scenario, shard):
    k, K = shard
    p = sortie_params(battery_scenario)
    model = model_for(battery_scenario)
    plain = model.simulate(p, 300, seed=SEED, sortie_index=2, shard_index=k, shard_count=K, return_positions=True)
    calls = []
    hooked = model.simulate(p, 300, seed=SEED, sortie_index=2, shard_index=k, shard_count=K, return_positions=True,
                            landing=(40, lambda step, v, landed: calls.append((step, v.copy(), landed))))
    # the hook changes nothing: same visits, same end state (same random stream)
    np.testing.assert_array_equal(hooked.visits, plain.visits)
    np.testing.assert_array_equal(hooked.state, plain.state)
    np.testing.assert_array_equal(hooked.x, plain.x)
    assert hooked.steps == plain.steps
    # batches at every 40 steps while the sortie runs; they and the rest add up exactly
    assert [c[0] for c in calls] == list(range(40, hooked.steps, 40))[:len(calls)]
    assert len(calls) >= 3
    total = hooked.unsent_visits.copy()
    for _, v, _ in calls:
        total = total + v
    np.testing.assert_array_equal(total, plain.visits)
    landed = [c[2] for c in calls]
    assert landed == sorted(landed) and landed[-1] <= plain.n_landed
    assert landed[0] < landed[-1]                       # robots do land during the sortie
    assert sum(float(v.sum()) for _, v, _ in calls) > 0  # and their visits come before the end
    assert plain.n_landed > 0.5 * plain.n_robots


def test_batch_landed_counts_and_visits_match_the_sortie_stopped_at_each_boundary(battery_scenario):
    """At boundary s the landed count is the one of the same sortie flown for s steps only, and the
    visits handed out so far (robots landed by then) are a part of that sortie's visits."""
    p = sortie_params(battery_scenario)
    model = model_for(battery_scenario)
    calls = []
    model.simulate(p, 300, seed=SEED, landing=(40, lambda step, v, landed: calls.append((step, v.copy(), landed))))
    so_far = np.zeros(battery_scenario.layout.num_cells)
    for step, v, landed in calls:
        so_far = so_far + v
        part = model.simulate(p, 300, seed=SEED, steps=step)
        assert part.n_landed == landed
        assert np.all(so_far <= part.visits)
    assert 0 < so_far.sum() < part.visits.sum()


def test_no_battery_no_landing_the_final_batch_is_everything(battery_scenario):
    p = sortie_params(battery_scenario)
    backends = ["numpy"] + (["numba"] if HAVE_NUMBA else [])
    for backend in backends:
        model = model_for(battery_scenario, backend=backend, battery=False)
        calls = []
        res = model.simulate(p, 300, seed=SEED, landing=(40, lambda *a: calls.append(a)))
        assert calls == []
        np.testing.assert_array_equal(res.unsent_visits, model.simulate(p, 300, seed=SEED).visits)


def test_the_battery_refuses_the_numba_backend_naming_it(battery_scenario):
    with pytest.raises(ValueError, match="backend 'numba'.*numpy backend only"):
        model_for(battery_scenario, backend="numba")


# ------------------------------------------------------------------------------ shard
def broadcast(scenario, *, period=PERIOD, shard_count=1, sortie=1, battery=True):
    sw = scenario.swarm
    return roundtrip_broadcast(Broadcast.from_params(
        sortie_params(scenario), experiment_id="e", sortie_index=sortie, sortie_count=2, robot_count=sw.robots,
        shard_count=shard_count, sortie_duration=sw.sortie_duration, time_step=sw.dt, k_fly=sw.k_fly, seed=SEED,
        battery=sw.battery if battery else None, upload_period=period))


def test_shard_batches_sum_to_the_single_upload(battery_scenario):
    for k in range(2):
        single = Shard(battery_scenario.layout, shard_index=k, shard_count=2, wind=battery_scenario.wind)
        b0 = broadcast(battery_scenario, period=0.0, shard_count=2)
        one = single.fly(b0, single.decide(b0)[1])
        batched = Shard(battery_scenario.layout, shard_index=k, shard_count=2, wind=battery_scenario.wind)
        b = broadcast(battery_scenario, shard_count=2)
        seen = []
        ups = batched.fly_batches(b, batched.decide(b)[1], on_batch=seen.append)
        assert seen == ups and len(ups) >= 3
        assert [u.batch_index for u in ups] == list(range(len(ups)))
        assert [u.final for u in ups] == [False] * (len(ups) - 1) + [True]
        assert [u.simulated_time for u in ups[:-1]] == [PERIOD * (i + 1) for i in range(len(ups) - 1)]
        assert ups[-1].robots_landed == one.robots_landed
        total = ups[0].visits_per_cell
        for u in ups[1:]:
            total = total + u.visits_per_cell
        np.testing.assert_array_equal(total, one.visits_per_cell)
        assert one.final and one.batch_index == 0


def test_a_shard_without_battery_sends_one_final_batch(battery_scenario):
    shard = Shard(battery_scenario.layout, wind=battery_scenario.wind)
    b = broadcast(battery_scenario, battery=False)
    ups = shard.fly_batches(b, shard.decide(b)[1])
    # no robot lands early; at t_s every robot that did not fail (here: all) is back and uploads
    assert len(ups) == 1 and ups[0].final and ups[0].robots_landed == ups[0].robots_flown


def test_a_broadcast_whose_period_is_not_whole_steps_is_refused(battery_scenario):
    shard = Shard(battery_scenario.layout, wind=battery_scenario.wind)
    with pytest.raises(BroadcastRejected) as e:
        shard.decide(broadcast(battery_scenario, period=0.07))
    assert e.value.field == "upload_period"


# ------------------------------------------------------------------------------ collector
def batch(i, visits, landed, final=False, shard=0, sortie=1):
    v = np.zeros(150)
    v[:3] = visits
    return Upload("e", sortie, shard, 1, 300, 15, 10, v, 2.0 * (i + 1), 0.1, landed, i, final)


def test_batches_are_accepted_in_order_duplicates_ignored_gaps_refused():
    c = UploadCollector(experiment_id="e", nx=15, ny=10, shard_count=1, robot_count=300)
    c.open_sortie(1, steps=400)
    assert c.offer(batch(0, [1, 2, 3], 10)) == ACCEPTED
    assert c.offer(batch(0, [1, 2, 3], 10)) == DUPLICATE
    with pytest.raises(UploadRejected) as e:                       # a gap: batch 2 before 1
        c.offer(batch(2, [1, 1, 1], 30))
    assert e.value.field == "batch_index" and "out of order: expected batch 1" in e.value.reason
    with pytest.raises(UploadRejected) as e:                       # another batch 0
        c.offer(batch(0, [9, 9, 9], 10))
    assert e.value.field == "batch_index"
    with pytest.raises(UploadRejected) as e:                       # the landed count is cumulative
        c.offer(batch(1, [1, 1, 1], 5))
    assert e.value.field == "robots_landed"
    assert c.missing_shards() == [0] and not c.complete
    assert c.offer(batch(1, [1, 1, 1], 200)) == ACCEPTED
    assert c.landed_cut(1, 0.5) == {0: 1}                           # 200 of 300 landed at batch 1
    assert c.landed_cut(1, 0.9) is None
    assert c.offer(batch(2, [0, 0, 5], 250, final=True)) == ACCEPTED
    with pytest.raises(UploadRejected) as e:
        c.offer(batch(3, [0, 0, 1], 250, final=True))
    assert e.value.field == "final"
    assert c.complete and c.landed_cut(1, 0.9) is None
    np.testing.assert_array_equal(c.total(1)[:3], [2, 3, 9])
    np.testing.assert_array_equal(c.total(1, {0: 0})[:3], [1, 2, 3])


# ------------------------------------------------------------------------------ engine, in process
def comparable(rec):
    from hive_supervisor.results import plain

    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if "wall" not in k}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o
    return strip(json.loads(json.dumps(plain(rec), default=float)))


def run(scenario, journal_dir=None, **kw):
    strat = build_strategy(scenario, strategy="closed", budget=BUDGET, seed=SEED)
    return run_closed_loop_in_process(scenario, strat, seed=SEED, shard_count=2, journal_dir=journal_dir, **kw)


@pytest.fixture(scope="module")
def runs(battery_scenario, tmp_path_factory):
    out = tmp_path_factory.mktemp("batched")
    early = run(battery_scenario, journal_dir=str(out), upload_period=PERIOD, plan_at_landed_fraction=FRACTION)
    lines = (out / JOURNAL_NAME).read_bytes().split(b"\n")[:-1]
    return {"early": early, "lines": lines, "whole": run(battery_scenario),
            "batched_whole": run(battery_scenario, upload_period=PERIOD)}


def test_batches_without_early_planning_change_no_result(runs):
    assert comparable(runs["batched_whole"]) == comparable(runs["whole"])


def test_early_planning_in_process_is_deterministic_and_counts_the_late_visits(battery_scenario, runs):
    early, whole = runs["early"], runs["whole"]
    again = run(battery_scenario, upload_period=PERIOD, plan_at_landed_fraction=FRACTION)
    assert comparable(again) == comparable(early)
    s1 = early["sorties"][0]
    # sortie 1 planned from nothing: the same parameters and, once its late batches are in, the same visits
    assert s1["params"] == whole["sorties"][0]["params"]
    np.testing.assert_array_equal(early["uploads"][0], whole["uploads"][0])
    # sortie 2 was planned from the visits up to the cut, fewer than sortie 1's whole upload
    cut = s1["cut"]
    assert cut["robots_landed"] >= FRACTION * battery_scenario.swarm.robots
    assert 0 < cut["visits"] < float(whole["uploads"][0].sum())
    late = s1["late"]
    assert late["batches"] and late["visits"] == float(whole["uploads"][0].sum()) - cut["visits"]
    assert late["cut"] == cut["batches"]
    assert early["sorties"][1]["params"] != whole["sorties"][1]["params"]
    # the last sortie is recorded whole; the final metrics count every visit
    assert "cut" not in early["sorties"][1] and "late" not in early["sorties"][1]
    np.testing.assert_array_equal(early["visits"], early["uploads"].sum(axis=0))
    from hive_supervisor import metrics
    assert early["final_metrics"] == metrics.summary(early["visits"], battery_scenario.layout)


def test_the_journal_holds_each_batch_the_cut_and_the_folding(runs):
    kinds = [json.loads(x)["type"] for x in runs["lines"]]
    recs = [json.loads(x) for x in runs["lines"]]
    ups = [r for r in recs if r["type"] == "upload"]
    assert {(r["sortie"], r["shard"]) for r in ups} == {(1, 0), (1, 1), (2, 0), (2, 1)}
    assert max(r["batch_index"] for r in ups) >= 3
    assert kinds.index("folded") < [i for i, r in enumerate(recs) if r["type"] == "recorded"][1]
    rec1 = [r for r in recs if r["type"] == "recorded"][0]
    assert rec1["late_expected"] and rec1["cut"]


def test_resume_with_batches_after_every_journal_line(battery_scenario, runs, tmp_path):
    ref, lines = comparable(runs["early"]), runs["lines"]
    for k in sorted(set(range(1, len(lines) + 1, 3)) | {len(lines) - 2, len(lines) - 1, len(lines)}):
        out = tmp_path / f"cut{k}"
        out.mkdir()
        (out / JOURNAL_NAME).write_bytes(b"\n".join(lines[:k]) + b"\n" + (lines[k][:20] if k < len(lines) else b""))
        rec = run(battery_scenario, journal_dir=str(out), upload_period=PERIOD, plan_at_landed_fraction=FRACTION)
        assert comparable(rec) == ref, f"cut after line {k}"
        records, _ = read_journal(str(out / JOURNAL_NAME))
        assert [r["sortie"] for r in records if r["type"] == "planned"] == [1, 2]
        assert [r["sortie"] for r in records if r["type"] == "folded"] == [1]


def test_a_journal_of_other_batch_settings_is_refused(battery_scenario, runs, tmp_path):
    from hive_supervisor.journal import JournalError
    (tmp_path / JOURNAL_NAME).write_bytes(b"\n".join(runs["lines"]) + b"\n")
    with pytest.raises(JournalError, match="batches"):
        run(battery_scenario, journal_dir=str(tmp_path), upload_period=PERIOD, plan_at_landed_fraction=0.8)


def test_bad_engine_options_are_refused_naming_them(battery_scenario):
    with pytest.raises(ValueError, match="plan_at_landed_fraction"):
        run(battery_scenario, plan_at_landed_fraction=0.0)
    with pytest.raises(ValueError, match="upload_period: 0.07 s is not a whole number"):
        run(battery_scenario, upload_period=0.07)


# ------------------------------------------------------------------------------ engine, fake transport and clock
from test_experiment import FakeClock, FakeTransport, upload  # noqa: E402


def fake_engine(scenario, **kw):
    from hive_supervisor.experiment import Experiment
    strategy = build_strategy(scenario, strategy="closed", budget=20, seed=3)
    return Experiment(scenario, strategy, transport=FakeTransport(), experiment_id="exp-1", shard_count=2, seed=3,
                      sortie_timeout=30.0, clock=FakeClock(), upload_period=1.0, **kw)


def test_deadline_plans_from_the_batches_received_and_folds_the_late_ones(ros_small):
    from hive_supervisor.experiment import DONE, PLANNING
    e = fake_engine(ros_small, plan_deadline=5.0)
    assert e.step() and e.transport.broadcasts[-1].upload_period == 1.0
    n = ros_small.layout.num_cells
    ones = np.ones(n)
    e.offer_upload(upload(e, shard=0, visits=ones, robots_landed=10, batch_index=0, final=False))
    assert not e.step()                                       # before the deadline: waiting
    e.clock.now += 5.0
    assert e.step() and e.phase == PLANNING                   # the deadline: sortie 1 recorded from one batch
    np.testing.assert_array_equal(e.strategy.records[0].uploaded_visits, ones)
    assert e.step()                                           # sortie 2 planned and broadcast
    assert e.transport.broadcasts[-1].sortie_index == 2
    with pytest.raises(UploadRejected) as exc:                # out of order: batch 2 before batch 1
        e.offer_upload(upload(e, sortie=1, shard=0, visits=ones, robots_landed=20, batch_index=2, final=True))
    assert exc.value.field == "batch_index" and e.rejections[-1][0] == "batch_index"
    e.offer_upload(upload(e, sortie=1, shard=0, visits=2 * ones, robots_landed=20, batch_index=1, final=True))
    e.offer_upload(upload(e, sortie=1, shard=1, visits=3 * ones, robots_landed=0, batch_index=0, final=True))
    for k in range(2):
        e.offer_upload(upload(e, sortie=2, shard=k, visits=ones, batch_index=0, final=True))
    assert e.step() and e.phase == DONE
    np.testing.assert_array_equal(e.strategy.records[0].uploaded_visits, 6 * ones)   # late visits counted
    late = e.entries[0]["late"]
    assert late["cut"] == {"0": 0, "1": -1} and late["visits"] == 5 * n
    assert [(b["shard"], b["batch"]) for b in late["batches"]] == [(0, 1), (1, 0)]
    assert e.sortie_log[0].late_batches == 2


def test_late_batches_that_never_come_fail_the_run_naming_the_sortie(ros_small):
    from hive_supervisor.experiment import FAILED
    e = fake_engine(ros_small, plan_deadline=5.0)
    e.step()
    e.clock.now += 5.0
    assert e.step()                                           # cut with nothing received
    e.step()                                                  # sortie 2 broadcast
    for k in range(2):
        e.offer_upload(upload(e, sortie=2, shard=k, batch_index=0, final=True))
    e.offer_upload(upload(e, sortie=1, shard=0, batch_index=0, final=True))
    assert not e.step()                                       # sortie 1's shard 1 still owes its batches
    e.clock.now += 31.0
    assert e.step() and e.phase == FAILED
    assert "sortie 1: timed out" in e.message and "late batches of shard(s) 1 of 2" in e.message


def test_landed_fraction_cut_through_the_engine(ros_small):
    from hive_supervisor.experiment import PLANNING
    e = fake_engine(ros_small, plan_at_landed_fraction=0.5)
    e.step()
    n = ros_small.layout.num_cells
    N = e.robots
    e.offer_upload(upload(e, shard=0, visits=np.ones(n), robots_landed=N // 4, batch_index=0, final=False))
    e.offer_upload(upload(e, shard=1, visits=np.ones(n), robots_landed=N // 8, batch_index=0, final=False))
    assert not e.step()                                       # 3/8 landed at boundary 0
    e.offer_upload(upload(e, shard=1, visits=np.ones(n), robots_landed=N // 4, batch_index=1, final=False))
    assert not e.step()                                       # shard 0's batch 1 not in yet
    e.offer_upload(upload(e, shard=0, visits=np.ones(n), robots_landed=N // 4, batch_index=1, final=False))
    assert e.step() and e.phase == PLANNING                   # 4/8 at boundary 1: the cut
    np.testing.assert_array_equal(e.strategy.records[0].uploaded_visits, 4 * np.ones(n))
    assert e.entries[0]["cut"]["batches"] == {"0": 1, "1": 1}


def test_cli_refuses_bad_batch_options_in_one_line(capsys):
    from pollinate.cli import main
    for args, name in ((["--upload-period", "0.07"], "--upload-period"),
                       (["--plan-at-landed-fraction", "0"], "--plan-at-landed-fraction"),
                       (["--plan-at-landed-fraction", "1.5"], "--plan-at-landed-fraction")):
        rc = main(["optimize", "--scenario", BATTERY, "--strategy", "closed", "--out", "/tmp/batches-never"] + args)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and name in err[0], err
    assert not os.path.exists("/tmp/batches-never/journal.jsonl")
