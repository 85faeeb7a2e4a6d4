"""The experiment engine (hive_supervisor.experiment) without a ROS graph: a fake transport
and a fake clock drive it through the happy path and every failure path (late, missing,
duplicate, bad and foreign uploads, a stop request, a planner error)."""

import threading
import time

import numpy as np
import pytest

from bee_agent.shares import shard_share
from bee_agent.upload import Upload
from hive_supervisor.experiment import DONE, FAILED, WAITING, Experiment
from hive_supervisor.planning import build_strategy
from hive_supervisor.uploads import UploadRejected


class FakeTransport:
    """Records what the engine sends; the test plays the swarm."""

    def __init__(self):
        self.broadcasts, self.statuses = [], []

    def send_broadcast(self, b):
        self.broadcasts.append(b)

    def publish_status(self, s):
        self.statuses.append(s)


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def upload(engine, *, sortie=None, shard=0, visits=None, **kw):
    b = engine.transport.broadcasts[-1]
    n = engine.scenario.layout.num_cells
    fields = dict(experiment_id=b.experiment_id, sortie_index=b.sortie_index if sortie is None else sortie,
                  shard_index=shard, shard_count=b.shard_count,
                  robots_flown=shard_share(b.robot_count, shard, b.shard_count), nx=engine.scenario.layout.nx,
                  ny=engine.scenario.layout.ny,
                  visits_per_cell=np.full(n, float(shard + 1)) if visits is None else visits)
    fields.update(kw)
    return Upload(**fields)


@pytest.fixture
def make_engine(ros_small):
    def make(*, shards=2, timeout=30.0, planner_error=None, **kw):
        strategy = build_strategy(ros_small, strategy="closed", budget=20, seed=3)
        if planner_error is not None:
            def boom(*a, **k):
                raise planner_error
            strategy.planner.plan = boom
        finished = []
        engine = Experiment(ros_small, strategy, transport=FakeTransport(), experiment_id="exp-1",
                            shard_count=shards, seed=3, sortie_timeout=timeout, clock=FakeClock(),
                            on_finish=finished.append, **kw)
        engine.finished_calls = finished
        return engine
    return make


def snapshot(e):
    c = e.collector
    return (e.phase, c.sortie_index, tuple(c.missing_shards()),
            {k: u.visits_per_cell.tobytes() for k, u in c.uploads().items()}, len(e.strategy.records),
            e.strategy.sortie_index, len(e.sortie_log))


def test_happy_path_two_sorties(make_engine, ros_small):
    e = make_engine()
    assert e.step() and e.phase == WAITING
    b = e.transport.broadcasts[-1]
    assert (b.sortie_index, b.shard_count, b.robot_count, b.seed) == (1, 2, ros_small.swarm.robots, 3)
    assert b.params() == e.strategy.records[0].params
    assert [s.state for s in e.transport.statuses] == ["planning", "waiting"]
    assert e.transport.statuses[-1].metrics is None                  # nothing recorded yet
    assert not e.step()                                              # waiting: nothing to do
    assert e.offer_upload(upload(e, shard=1)) == "accepted"
    assert not e.step()
    assert e.offer_upload(upload(e, shard=0)) == "accepted"
    assert e.step()                                                  # records sortie 1
    np.testing.assert_array_equal(e.strategy.records[0].uploaded_visits, np.full(150, 3.0))
    assert e.step() and e.transport.broadcasts[-1].sortie_index == 2
    for k in (0, 1):
        e.offer_upload(upload(e, shard=k, visits=np.full(150, 10.0)))
    assert e.step() and e.phase == DONE and e.exit_code == 0 and e.finished
    assert e.transport.statuses[-1].state == "done" and e.transport.statuses[-1].sortie_index == 2
    assert e.finished_calls == [e]                                   # results written before "done"
    rec = e.record()
    np.testing.assert_array_equal(rec["visits"], np.full(150, 23.0))
    assert [r.sortie for r in e.sortie_log] == [1, 2]
    assert e.run_log(status="done")["sorties"][1]["visits"] == 3000.0
    assert not e.step()


def test_missing_shard_times_out_naming_it(make_engine):
    e = make_engine(timeout=5.0)
    e.step()
    e.offer_upload(upload(e, shard=0))
    e.clock.now += 4.9
    assert not e.step() and e.phase == WAITING
    e.clock.now += 0.2
    assert e.step() and e.phase == FAILED and e.exit_code == 1
    assert "shard(s) 1 of 2" in e.message and "received from [0]" in e.message
    assert e.transport.statuses[-1].state == "failed" and e.finished_calls == [e]
    with pytest.raises(UploadRejected) as exc:                       # the late upload changes nothing
        e.offer_upload(upload(e, shard=1))
    assert exc.value.field == "sortie_index"
    assert e.strategy.records[0].uploaded_visits is None


@pytest.mark.parametrize("field,change", [
    ("experiment_id", dict(experiment_id="someone-else")),
    ("visits_per_cell", dict(visits_per_cell=np.ones(149))),
    ("visits_per_cell", dict(visits_per_cell=np.full(150, -1.0))),
    ("visits_per_cell", dict(visits_per_cell=np.full(150, np.nan))),
    ("robots_flown", dict(robots_flown=1)),
    ("shard_index", dict(shard_index=2)),
    ("shard_count", dict(shard_count=3)),
    ("sortie_index", dict(sortie=2)),
    ("nx", dict(nx=14)),
])
def test_bad_upload_is_refused_and_changes_nothing(make_engine, field, change):
    e = make_engine()
    e.step()
    e.offer_upload(upload(e, shard=0))
    before = snapshot(e)
    with pytest.raises(UploadRejected) as exc:
        e.offer_upload(upload(e, shard=1, **change))        # shard 1 has not uploaded yet
    assert exc.value.field == field
    assert snapshot(e) == before and e.rejections[-1][0] == field


def test_upload_before_any_broadcast_is_refused(make_engine, ros_small):
    e = make_engine()
    up = Upload("exp-1", 1, 0, 2, 150, 15, 10, np.ones(150))
    with pytest.raises(UploadRejected) as exc:
        e.offer_upload(up)
    assert exc.value.field == "sortie_index" and e.strategy.records == []


def test_duplicate_is_idempotent_and_a_changed_resend_refused(make_engine):
    e = make_engine()
    e.step()
    assert e.offer_upload(upload(e, shard=0)) == "accepted"
    before = snapshot(e)
    assert e.offer_upload(upload(e, shard=0, wall_time=9.0)) == "duplicate"
    with pytest.raises(UploadRejected) as exc:
        e.offer_upload(upload(e, shard=0, visits=np.zeros(150)))
    assert exc.value.field == "shard_index" and snapshot(e) == before


def test_late_upload_of_a_closed_sortie(make_engine):
    e = make_engine()
    e.step()
    e.offer_upload(upload(e, shard=0))
    e.offer_upload(upload(e, shard=1))
    e.step()
    e.step()                                                       # sortie 2 broadcast
    before = snapshot(e)
    with pytest.raises(UploadRejected, match="stale"):
        e.offer_upload(upload(e, sortie=1, shard=1, visits=np.full(150, 5.0)))
    assert e.offer_upload(upload(e, sortie=1, shard=1)) == "duplicate"   # an identical late re-delivery
    assert snapshot(e) == before


def test_stop_while_waiting(make_engine):
    e = make_engine()
    e.step()
    e.stop()
    assert e.step() and e.phase == FAILED and "stopped while waiting for sortie 1" in e.message


def test_planner_error_fails_the_run_with_its_text(make_engine):
    e = make_engine(planner_error=RuntimeError("no feasible plan"))
    assert e.run() == 1
    assert e.message == "RuntimeError: no feasible plan" and isinstance(e.error, RuntimeError)
    assert "no feasible plan" in e.error_traceback and e.transport.statuses[-1].state == "failed"


def test_run_waits_for_uploads_from_another_thread(ros_small):
    """run(): uploads arriving late (from another thread, real clock) but before the deadline."""
    strategy = build_strategy(ros_small, strategy="closed", budget=20, seed=3)

    class ThreadedSwarm(FakeTransport):
        def send_broadcast(self, b):
            super().send_broadcast(b)

            def answer():
                for k in (1, 0):
                    time.sleep(0.05)
                    engine.offer_upload(upload(engine, shard=k))
            threading.Thread(target=answer, daemon=True).start()

    engine = Experiment(ros_small, strategy, transport=ThreadedSwarm(), experiment_id="exp-t", shard_count=2,
                        seed=3, sortie_timeout=10.0)
    t0 = time.monotonic()
    assert engine.run(poll=5.0) == 0                     # woken by the uploads, not by the poll
    assert time.monotonic() - t0 < 8.0
    assert len(engine.sortie_log) == 2


def test_run_times_out_on_the_real_clock(ros_small):
    strategy = build_strategy(ros_small, strategy="closed", budget=20, seed=3)
    engine = Experiment(ros_small, strategy, transport=FakeTransport(), experiment_id="exp-x", shard_count=1,
                        seed=3, sortie_timeout=0.3)
    t0 = time.monotonic()
    assert engine.run() == 1 and "timed out after 0.3 s" in engine.message
    assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("bad", [dict(shard_count=0), dict(sortie_timeout=0.0), dict(sortie_timeout=float("nan")),
                                 dict(sortie_timeout=float("inf")), dict(seed=2 ** 64), dict(seed=-1),
                                 dict(robots=10 ** 10), dict(shard_count=10 ** 6)])
def test_bad_settings_are_refused(ros_small, bad):
    strategy = build_strategy(ros_small, strategy="closed", budget=20, seed=3)
    kw = dict(transport=FakeTransport(), experiment_id="e", shard_count=1, sortie_timeout=1.0)
    kw.update(bad)
    with pytest.raises(ValueError, match=next(iter(bad))):
        Experiment(ros_small, strategy, **kw)


def test_interrupt_while_waiting_ends_as_interrupted_with_the_signal_code(make_engine):
    from hive_supervisor.experiment import EXIT_SIGTERM

    e = make_engine()
    assert e.step() and e.phase == WAITING
    e.offer_upload(upload(e, shard=0))
    e.interrupt(EXIT_SIGTERM)
    assert e.step()
    assert e.finished and e.exit_code == EXIT_SIGTERM and e.outcome == "interrupted"
    assert "interrupted while waiting for sortie 1" in e.message and e.finished_calls == [e]
    assert e.run_log(status=e.outcome)["status"] == "interrupted"


def test_end_interrupted_from_another_thread_runs_the_writer_once(make_engine):
    from hive_supervisor.experiment import EXIT_SIGINT

    e = make_engine()
    e.interrupt(EXIT_SIGINT)
    e.end_interrupted()                 # the node's main thread while the driver is in the planner
    e.end_interrupted()
    assert e.outcome == "interrupted" and e.exit_code == EXIT_SIGINT and e.finished_calls == [e]
    assert not e.step()                 # the driver, back from the planner, does nothing more
    assert e.transport.broadcasts == []


def test_a_stop_is_a_failure_not_an_interrupt(make_engine):
    e = make_engine()
    e.stop()
    e.step()
    assert e.outcome == "failed" and e.exit_code == 1


def test_a_shard_whose_heartbeat_stops_is_lost_within_the_loss_timeout(make_engine):
    e = make_engine(timeout=120.0, shard_loss_timeout=3.0)
    e.step()
    for k in (0, 1):
        e.note_heartbeat(k)
    e.offer_upload(upload(e, shard=0))
    e.clock.now += 2.0
    e.note_heartbeat(0)                                  # shard 0 keeps beating, shard 1 falls silent
    assert not e.step() and e.phase == WAITING
    e.clock.now += 1.5                                   # 3.5 s since shard 1's last beat
    assert e.step() and e.phase == FAILED
    assert "shard(s) 1 of 2 lost: no heartbeat for more than 3 s" in e.message
    assert e.clock.now - 1000.0 < 120.0                  # long before the sortie's deadline


def test_a_shard_that_never_beats_is_lost_that_long_after_the_broadcast(make_engine):
    e = make_engine(timeout=100.0, shard_loss_timeout=2.0)
    e.step()
    e.clock.now += 1.0
    e.note_heartbeat(0)
    e.offer_upload(upload(e, shard=0))
    e.clock.now += 0.9                                   # 1.9 s after the broadcast: not yet
    assert not e.step() and e.phase == WAITING and e.lost_shards() == []
    e.clock.now += 0.2
    assert e.lost_shards() == [1]
    assert e.step() and "shard(s) 1 of 2 lost" in e.message
    with pytest.raises(ValueError, match="shard_loss_timeout"):
        make_engine(shard_loss_timeout=0.0)


def test_without_a_loss_timeout_only_the_deadline_counts(make_engine):
    e = make_engine(timeout=10.0)
    e.step()
    e.note_heartbeat(0)
    e.clock.now += 9.9
    assert not e.step() and e.lost_shards() == []
    e.clock.now += 0.2
    assert e.step() and "timed out after 10 s" in e.message
