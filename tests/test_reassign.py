"""The ``reassign`` shard-loss policy without ROS: the engine (fake clock, a transport whose
swarm is real :class:`swarm_sim.shard.Shard` objects) hands a lost shard's share to the
right live shard, refuses an upload of that share from any other shard, resumes the
assignment from its journal without assigning twice, and ends with exactly the result of a
healthy run; the shard's side (which assignments it flies, the share's own stream)."""

import numpy as np
import pytest

from bee_agent.assignment import Assignment, AssignmentRejected, check_assignment, choose_assignee
from bee_agent.wire import roundtrip_broadcast
from field_world.units import roundtrip_layout
from hive_supervisor.experiment import DONE, FAILED, WAITING, Experiment, check_shard_loss_settings
from hive_supervisor.journal import Journal
from hive_supervisor.planning import build_strategy
from hive_supervisor.uploads import UploadRejected
from swarm_sim.shard import Shard

SEED = 5
LOSS = 3.0


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


class ShardSwarm:
    """The engine's transport; the test decides which real shard flies what and when."""

    def __init__(self, scenario, shards):
        layout = roundtrip_layout(scenario.layout)
        self.shards = [Shard(layout, shard_index=k, shard_count=shards, wind=scenario.wind or (0.0, 0.0),
                             backend="numpy") for k in range(shards)]
        self.broadcasts, self.statuses, self.assignments = [], [], []
        self.params = {}

    def send_broadcast(self, b):
        b = roundtrip_broadcast(b)
        self.broadcasts.append(b)
        for s in self.shards:
            verdict, params = s.decide(b)
            if verdict == "fly":
                self.params[s.shard_index] = params

    def send_assignment(self, a):
        self.assignments.append(a)

    def publish_status(self, s):
        self.statuses.append(s)

    def fly(self, k, share=None):
        """Shard ``k``'s upload of its own share (or of ``share``) of the last broadcast."""
        return self.shards[k].fly(self.broadcasts[-1], self.params[k], share_index=share)


def make(scenario, *, shards=3, policy="reassign", journal=None, clock=None):
    strategy = build_strategy(scenario, strategy="closed", budget=20, seed=SEED)
    swarm = ShardSwarm(scenario, shards)
    e = Experiment(scenario, strategy, transport=swarm, experiment_id="exp-r", shard_count=shards, seed=SEED,
                   sortie_timeout=60.0, clock=clock or FakeClock(), shard_loss_timeout=LOSS, on_shard_loss=policy,
                   journal=journal)
    return e, swarm


def strip(o):
    """``o`` without its wall times (the only fields a reassigned run may differ in)."""
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if "wall" not in k}
    if isinstance(o, list):
        return [strip(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    return o


def beat(e, shards):
    for k in shards:
        e.note_heartbeat(k)


def healthy(scenario, shards=3):
    e, swarm = make(scenario, shards=shards)
    while not e.finished:
        assert e.step()
        if e.phase == WAITING:
            for k in range(shards):
                e.offer_upload(swarm.fly(k))
    assert e.phase == DONE
    return e


def test_lost_shard_share_flown_elsewhere_equals_a_healthy_run(ros_small):
    ref = healthy(ros_small)
    e, swarm = make(ros_small)
    clock = e.clock
    assert e.step() and e.phase == WAITING                      # sortie 1 broadcast
    beat(e, [0, 1, 2])
    e.offer_upload(swarm.fly(2))                                # shard 2 done; 0 busy; 1 dies now
    clock.now += LOSS - 0.5
    beat(e, [0, 2])
    assert not e.step() and swarm.assignments == []             # not silent long enough yet
    clock.now += 1.0
    beat(e, [0, 2])
    assert e.step() and e.phase == WAITING                      # the reassignment, not a failure
    # the live shard with the fewest extra shares, lowest index: 0 (2 has uploaded, but both are live)
    assert swarm.assignments == [Assignment("exp-r", 1, 1, 0, 3)]
    assert e.reassigned == [{"sortie": 1, "share": 1, "assigned_to": 0}]
    assert not e.step()                                         # assigned: nothing more to do, no failure
    with pytest.raises(UploadRejected) as exc:                  # share 1 flown by shard 2: not assigned
        e.offer_upload(swarm.fly(2, share=1))
    assert exc.value.field == "flown_by"
    assert e.collector.missing_shards() == [0, 1]
    e.offer_upload(swarm.fly(0))
    up = swarm.fly(0, share=1)
    assert (up.shard_index, up.flown_by, up.robots_flown) == (1, 0, e.collector.uploads().get(1, up).robots_flown)
    assert e.offer_upload(up) == "accepted"
    assert e.step() and len(e.sortie_log) == 1
    assert e.sortie_log[0].shards["1"]["flown_by"] == 0 and "flown_by" not in e.sortie_log[0].shards["0"]
    # sortie 2: shard 1 is still dead -- silent since before the broadcast: reassigned at the first step
    assert e.step() and e.phase == WAITING and swarm.broadcasts[-1].sortie_index == 2
    clock.now += 0.1
    beat(e, [0, 2])
    assert e.step() and swarm.assignments[-1] == Assignment("exp-r", 2, 1, 0, 3)
    for k, share in ((0, None), (2, None), (0, 1)):
        e.offer_upload(swarm.fly(k, share))
    assert e.step() and e.phase == DONE and e.exit_code == 0
    got, want = strip(e.record()), strip(ref.record())
    assert got == want and got["final_metrics"] == want["final_metrics"]
    log = e.run_log(status="done")
    assert log["on_shard_loss"] == "reassign" and [(r["sortie"], r["lost_shard"], r["assigned_to"])
                                                   for r in log["reassigned"]] == [(1, 1, 0), (2, 1, 0)]


def test_the_owner_rejoining_before_the_assignee_is_a_duplicate_for_the_assignee(ros_small):
    e, swarm = make(ros_small, shards=2)
    e.step()
    beat(e, [0, 1])
    e.offer_upload(swarm.fly(0))
    e.clock.now += LOSS + 0.1
    beat(e, [0])
    assert e.step() and swarm.assignments == [Assignment("exp-r", 1, 1, 0, 2)]
    beat(e, [0, 1])                                             # shard 1 restarted, beats the reassignment
    assert e.offer_upload(swarm.fly(1)) == "accepted"
    assert e.offer_upload(swarm.fly(0, share=1)) == "duplicate"   # the same visits: harmless
    assert e.step() and len(e.sortie_log) == 1


def test_no_live_shard_left_fails_naming_the_lost_ones(ros_small):
    e, swarm = make(ros_small, shards=2)
    e.step()
    e.clock.now += LOSS + 0.1                                  # neither shard ever beat
    assert e.step() and e.phase == FAILED
    assert "shard(s) 0, 1 of 2 lost" in e.message and "no live shard" in e.message


def test_fail_policy_is_unchanged(ros_small):
    e, swarm = make(ros_small, shards=2, policy="fail")
    e.step()
    beat(e, [0, 1])
    e.offer_upload(swarm.fly(0))
    e.clock.now += LOSS + 0.1
    beat(e, [0])
    assert e.step() and e.phase == FAILED and swarm.assignments == []
    assert "shard(s) 1 of 2 lost: no heartbeat for more than 3 s" in e.message
    assert "on_shard_loss" not in e.run_log(status="failed") and "reassigned" not in e.run_log(status="failed")


def test_a_resumed_engine_reissues_the_journaled_assignment_and_never_assigns_twice(ros_small, tmp_path):
    ref = healthy(ros_small, shards=2)
    j1 = Journal.open(str(tmp_path))
    e, swarm = make(ros_small, shards=2, journal=j1)
    e.step()
    beat(e, [0, 1])
    e.offer_upload(swarm.fly(0))
    e.clock.now += LOSS + 0.1
    beat(e, [0])
    assert e.step() and swarm.assignments == [Assignment("exp-r", 1, 1, 0, 2)]
    e.offer_upload(swarm.fly(0, share=1))                     # journaled, with flown_by
    j1.close()                                                 # the hive is killed before recording sortie 1
    recs = [r for r in Journal.open(str(tmp_path)).records if r["type"] in ("assignment", "upload")]
    assert [(r["type"], r.get("share", r.get("shard")), r.get("assigned_to", r.get("flown_by"))) for r in recs] == \
        [("upload", 0, None), ("assignment", 1, 0), ("upload", 1, 0)]
    j2 = Journal.open(str(tmp_path))
    e2, swarm2 = make(ros_small, shards=2, journal=j2)
    # every upload of sortie 1 is journaled, none planned again: sortie 1 is recorded from them once its
    # broadcast (and its journaled assignment) went out again (the batched-upload engine's replay order)
    assert e2.resumed_sorties == 0 and e2.reassigned == [{"sortie": 1, "share": 1, "assigned_to": 0}]
    while not e2.finished:                                     # sortie 2 healthy
        assert e2.step()
        if e2.phase == WAITING:
            for k in range(2):
                e2.offer_upload(swarm2.fly(k))
    assert e2.phase == DONE and swarm2.assignments == [Assignment("exp-r", 1, 1, 0, 2)]   # the same, again
    assert strip(e2.record()) == strip(ref.record())
    assert sum(r["type"] == "assignment" for r in j2.records) == 1                            # never chosen twice
    j2.close()


def test_a_resumed_open_sortie_sends_the_same_assignment_again(ros_small, tmp_path):
    j1 = Journal.open(str(tmp_path))
    e, swarm = make(ros_small, shards=2, journal=j1)
    e.step()
    beat(e, [0, 1])
    e.clock.now += LOSS + 0.1
    beat(e, [0])
    assert e.step() and swarm.assignments == [Assignment("exp-r", 1, 1, 0, 2)]
    j1.close()                                                  # killed: no upload in
    j2 = Journal.open(str(tmp_path))
    e2, swarm2 = make(ros_small, shards=2, journal=j2)
    assert e2.step() and e2.phase == WAITING
    assert swarm2.assignments == [Assignment("exp-r", 1, 1, 0, 2)]   # re-issued with the broadcast
    e2.offer_upload(swarm2.fly(0))
    assert e2.offer_upload(swarm2.fly(0, share=1)) == "accepted"     # accepted from the journaled assignee
    assert e2.step() and len(e2.sortie_log) == 1
    assert sum(r["type"] == "assignment" for r in Journal.open(str(tmp_path)).records) == 1
    j2.close()


def test_shard_side_which_assignments_it_flies(ros_small):
    layout = roundtrip_layout(ros_small.layout)
    s0 = Shard(layout, shard_index=0, shard_count=2, backend="numpy")
    s1 = Shard(layout, shard_index=1, shard_count=2, backend="numpy")
    strategy = build_strategy(ros_small, strategy="closed", budget=20, seed=SEED)
    e = Experiment(ros_small, strategy, transport=ShardSwarm(ros_small, 2), experiment_id="exp-s", shard_count=2,
                   seed=SEED, sortie_timeout=None)
    e.step()
    b = e.transport.broadcasts[-1]
    a = Assignment("exp-s", 1, 1, 0, 2)
    assert s0.decide_assignment(a)[0] == "hold"                # before the broadcast: held
    assert s0.take_held() == []                                # (nothing for sortie 0)
    v, params = s0.decide(b)
    assert v == "fly" and s0.take_held() == [1] and s0.take_held() == []
    assert s0.decide_assignment(a)[0] == "ignore"               # handed over once
    assert s1.decide_assignment(a)[0] == "ignore"               # not for shard 1
    up = s0.fly(b, params, share_index=1)
    _, p1 = s1.decide(b)
    own = s1.fly(b, p1)
    assert up.same_content(own) and (up.shard_index, up.flown_by, own.flown_by) == (1, 0, 1)
    with pytest.raises(AssignmentRejected) as exc:
        s0.decide_assignment(Assignment("other", 1, 1, 0, 2))
    assert exc.value.field == "experiment_id"
    for bad, field in ((Assignment("x", 1, 2, 0, 2), "share_index"), (Assignment("x", 1, 0, 0, 2), "assigned_to"),
                       (Assignment("x", 0, 1, 0, 2), "sortie_index"), (Assignment("x", 1, 1, 0, 3), "shard_count")):
        with pytest.raises(AssignmentRejected) as exc:
            check_assignment(bad, 2)
        assert exc.value.field == field


def test_choice_and_settings():
    assert choose_assignee([2, 0, 3]) == 0
    assert choose_assignee([0, 2, 3], {0: 1}) == 2
    assert choose_assignee([]) is None
    with pytest.raises(ValueError, match="^on_shard_loss: expected one of fail, reassign, got 'bogus'$"):
        check_shard_loss_settings("bogus", 5.0)
    with pytest.raises(ValueError, match="^on_shard_loss: reassign needs shard_loss_timeout"):
        check_shard_loss_settings("reassign", None)
    with pytest.raises(ValueError, match="^on_shard_loss: reassign cannot be combined with upload_period"):
        check_shard_loss_settings("reassign", 5.0, upload_period=2.0)
    assert check_shard_loss_settings("fail", None, upload_period=2.0) == "fail"
