"""Inbound validation over real rclpy graphs: a bad upload (to the hive) or broadcast (to a
swarm shard) is rejected with a warning naming the field and changes no state; a
duplicate upload is idempotent; a duplicate or stale broadcast is ignored.

Each test stands alone (``pytest path::test`` passes). A negative check never sleeps: it
waits for the rejection (or a later sentinel message on the same topic, which arrives
after the one under test) and then compares the state."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import SMALL, allocate_domain_id, spin_until

pytestmark = pytest.mark.ros

NX, NY, M = 15, 10, 150


# ======================================================================== hive side
class HiveGraph:
    def __init__(self, tmp):
        import rclpy
        import rclpy.executors
        from bee_interfaces.msg import SortieBroadcast, VisitUpload
        from rclpy.parameter import Parameter

        from field_world.node import FieldWorldNode
        from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
        from hive_supervisor.node import HiveSupervisorNode

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=allocate_domain_id())
        self.field = FieldWorldNode(context=self.ctx, parameter_overrides=[Parameter("scenario", value=SMALL)])
        self.hive = HiveSupervisorNode(context=self.ctx, parameter_overrides=[
            Parameter("scenario", value=SMALL), Parameter("shard_count", value=2), Parameter("budget", value=40),
            Parameter("seed", value=3), Parameter("sortie_timeout", value=120.0),
            Parameter("shard_loss_timeout", value=0.0),                       # the fake swarm sends no heartbeat
            Parameter("out_dir", value=str(tmp))])
        self.fake = rclpy.create_node("fake_swarm", context=self.ctx)
        self.broadcasts = []
        self.fake.create_subscription(SortieBroadcast, SORTIE_TOPIC, self.broadcasts.append, BROADCAST_QOS)
        self.pub = self.fake.create_publisher(VisitUpload, UPLOAD_TOPIC, UPLOAD_QOS)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        for n in (self.field, self.hive, self.fake):
            self.ex.add_node(n)
        self.sent = {}          # (sortie, shard) -> visits of the accepted uploads

    def experiment_id(self):
        return self.broadcasts[-1].experiment_id

    @property
    def engine(self):
        return self.hive.engine

    def upload(self, *, sortie=1, shard=0, visits=None, **fields):
        from bee_agent.upload import Upload
        from swarm_sim.ros_convert import upload_to_msg

        v = np.full(M, float(shard + 1)) if visits is None else visits
        kw = dict(experiment_id=self.experiment_id(), sortie_index=sortie, shard_index=shard, shard_count=2,
                  robots_flown=150, nx=NX, ny=NY, visits_per_cell=v, simulated_time=20.0, wall_time=0.01)
        kw.update(fields)
        return upload_to_msg(Upload(**kw))

    def state(self):
        e = self.engine
        with e.lock:
            c = e.collector
            return (c.sortie_index, tuple(c.missing_shards()),
                    {k: u.visits_per_cell.tobytes() for k, u in c.uploads().items()},
                    len(e.strategy.records), e.strategy.sortie_index)

    def wait_for_sortie(self, j, timeout=60):
        """Spin until sortie ``j`` is broadcast and open for uploads."""
        return spin_until(self.ex, lambda: self.broadcasts and self.broadcasts[-1].sortie_index == j
                          and self.engine is not None and self.engine.collector.sortie_index == j, timeout)

    def close(self):
        self.hive.stop()
        for n in (self.field, self.hive, self.fake):
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown(timeout_sec=1.0)
        self.ctx.try_shutdown()


@pytest.fixture(scope="module")
def hive_graph(tmp_path_factory):
    """A hive waiting for the uploads of sortie 1; the tests that use it leave sortie 1 open."""
    g = HiveGraph(tmp_path_factory.mktemp("hive_rejections"))
    assert g.wait_for_sortie(1), "no broadcast of sortie 1"
    yield g
    g.close()


@pytest.fixture
def fresh_hive_graph(tmp_path):
    """A hive of its own, waiting for the uploads of sortie 1 (for tests that move it on)."""
    g = HiveGraph(tmp_path)
    assert g.wait_for_sortie(1), "no broadcast of sortie 1"
    yield g
    g.close()


def _bad_visits(kind):
    v = np.ones(M)
    if kind == "negative":
        v[5] = -2.0
    elif kind == "nan":
        v[5] = np.nan
    elif kind == "short":
        v = np.ones(M - 1)
    return v


BAD_UPLOADS = [
    ("experiment_id", dict(experiment_id="somebody-else")),
    ("nx", dict(nx=NX + 1)),
    ("ny", dict(ny=NY - 1)),
    ("visits_per_cell", dict(visits="short")),
    ("visits_per_cell", dict(visits="negative")),
    ("visits_per_cell", dict(visits="nan")),
    ("sortie_index", dict(sortie=2)),            # not broadcast yet
    ("sortie_index", dict(sortie=0)),
    ("shard_index", dict(shard=2)),              # out of range 0..1
    ("shard_count", dict(shard_count=3)),
    ("robots_flown", dict(robots_flown=7)),
]


@pytest.mark.parametrize("field,bad", BAD_UPLOADS, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD_UPLOADS)])
def test_bad_upload_rejected_state_unchanged(hive_graph, field, bad):
    g = hive_graph
    before = g.state()
    n = len(g.engine.rejections)
    kw = dict(bad)
    if isinstance(kw.get("visits"), str):
        kw["visits"] = _bad_visits(kw["visits"])
    g.pub.publish(g.upload(**kw))
    assert spin_until(g.ex, lambda: len(g.engine.rejections) > n, 10), "no rejection logged"
    assert g.engine.rejections[-1][0] == field, g.engine.rejections[-1]
    assert g.state() == before


def test_good_upload_then_identical_duplicate_is_idempotent(hive_graph):
    g = hive_graph
    c = g.engine.collector
    if 0 not in c.uploads():
        g.pub.publish(g.upload(shard=0))
        assert spin_until(g.ex, lambda: c.missing_shards() == [1], 10)
    before = g.state()
    dups = c.duplicates
    g.pub.publish(g.upload(shard=0, wall_time=9.0))                       # a resend (timing differs)
    assert spin_until(g.ex, lambda: c.duplicates > dups, 10)
    assert g.state() == before
    n = len(g.engine.rejections)
    g.pub.publish(g.upload(shard=0, visits=np.zeros(M)))                 # same shard, other data
    assert spin_until(g.ex, lambda: len(g.engine.rejections) > n, 10)
    assert g.engine.rejections[-1][0] == "shard_index"
    assert g.state() == before


def test_stale_upload_after_the_sortie_closed(fresh_hive_graph):
    g = fresh_hive_graph
    g.pub.publish(g.upload(shard=0))
    g.pub.publish(g.upload(shard=1))
    assert g.wait_for_sortie(2), "sortie 2 was not broadcast"
    np.testing.assert_array_equal(g.engine.strategy.records[0].uploaded_visits, np.full(M, 1.0) + np.full(M, 2.0))
    before = g.state()
    n = len(g.engine.rejections)
    g.pub.publish(g.upload(sortie=1, shard=1, visits=np.full(M, 5.0)))   # stale, different
    assert spin_until(g.ex, lambda: len(g.engine.rejections) > n, 10)
    assert g.engine.rejections[-1][0] == "sortie_index" and "stale" in g.engine.rejections[-1][1]
    dups = g.engine.collector.duplicates
    g.pub.publish(g.upload(sortie=1, shard=1))                           # late identical re-delivery
    assert spin_until(g.ex, lambda: g.engine.collector.duplicates > dups, 10)
    assert g.state() == before


def test_experiment_completes_with_only_the_good_uploads(fresh_hive_graph):
    g = fresh_hive_graph
    g.pub.publish(g.upload(shard=0, visits=np.full(M, 1.0)))
    g.pub.publish(g.upload(shard=1, visits=np.full(M, -1.0)))            # refused: negative
    g.pub.publish(g.upload(shard=1, robots_flown=3))                     # refused: not the share
    g.pub.publish(g.upload(shard=1, visits=np.full(M, 2.0)))
    assert g.wait_for_sortie(2), "sortie 2 was not broadcast"
    g.pub.publish(g.upload(sortie=2, shard=0, visits=np.full(M, 3.0)))
    g.pub.publish(g.upload(sortie=2, shard=1, experiment_id="intruder"))  # refused: foreign
    g.pub.publish(g.upload(sortie=2, shard=1, visits=np.full(M, 4.0)))
    assert spin_until(g.ex, g.hive.finished.is_set, 30)
    assert g.hive.exit_code == 0
    recs = g.engine.strategy.records
    np.testing.assert_array_equal(recs[0].uploaded_visits, np.full(M, 3.0))
    np.testing.assert_array_equal(recs[1].uploaded_visits, np.full(M, 7.0))
    assert [r[0] for r in g.engine.rejections] == ["visits_per_cell", "robots_flown", "experiment_id"]


# ======================================================================== swarm side
class SwarmGraph:
    def __init__(self):
        import rclpy
        import rclpy.executors
        from bee_interfaces.msg import SortieBroadcast, VisitUpload
        from rclpy.parameter import Parameter

        from field_world.node import FieldWorldNode
        from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
        from swarm_sim.node import SwarmSimNode

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=allocate_domain_id())
        self.field = FieldWorldNode(context=self.ctx, parameter_overrides=[Parameter("scenario", value=SMALL)])
        self.swarm = SwarmSimNode(context=self.ctx, parameter_overrides=[
            Parameter("shard_index", value=0), Parameter("shard_count", value=2)])
        self.fake = rclpy.create_node("fake_hive", context=self.ctx)
        self.uploads = []
        self.fake.create_subscription(VisitUpload, UPLOAD_TOPIC, self.uploads.append, UPLOAD_QOS)
        self.pub = self.fake.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        for n in (self.field, self.swarm, self.fake):
            self.ex.add_node(n)

    def broadcast(self, **kw):
        from bee_agent.params import SortieParams
        from bee_agent.broadcast import Broadcast
        from hive_supervisor.ros_convert import broadcast_to_msg

        b = Broadcast.from_params(SortieParams(5.0, 3.0, [0.8] * 3, -10.0, 20.0, 2), experiment_id="expA",
                                  sortie_index=1, sortie_count=3, robot_count=300, shard_count=2,
                                  sortie_duration=10.0, time_step=0.05, k_fly=0.2, seed=4)
        return broadcast_to_msg(replace(b, **kw))

    def state(self):
        t = self.swarm.shard.tracker
        return (t.experiment_id, t.last_sortie, len(self.swarm.flown), len(self.uploads))

    def close(self):
        for n in (self.field, self.swarm, self.fake):
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown(timeout_sec=1.0)
        self.ctx.try_shutdown()


@pytest.fixture(scope="module")
def swarm_graph():
    g = SwarmGraph()
    assert spin_until(g.ex, lambda: g.swarm.shard is not None, 20), "the shard got no layout"
    assert spin_until(g.ex, lambda: g.pub.get_subscription_count() > 0, 10), "the shard does not listen"
    yield g
    g.close()


BAD_BROADCASTS = [
    ("hover_rate_per_row", dict(hover_rate_per_row=np.full(5, 0.5))),   # not Q=3 rates
    ("hover_rate_per_row", dict(hover_rate_per_row=np.array([0.5, np.nan, 0.5]))),
    ("hover_rate_per_row", dict(hover_rate_per_row=np.array([0.5, -1.0, 0.5]))),
    ("switch_row", dict(switch_row=4)),
    ("speed", dict(speed=float("nan"))),
    ("diffusion", dict(diffusion=-1.0)),
    ("robot_count", dict(robot_count=0)),
    ("time_step", dict(time_step=0.0)),
    ("k_fly", dict(k_fly=-0.2)),
    ("sortie_index", dict(sortie_index=4)),     # beyond sortie_count
    ("shard_count", dict(shard_count=3)),       # this shard is one of 2
    ("experiment_id", dict(experiment_id="")),
]


@pytest.mark.parametrize("field,change", BAD_BROADCASTS,
                         ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD_BROADCASTS)])
def test_bad_broadcast_rejected_state_unchanged(swarm_graph, field, change):
    g = swarm_graph
    before = g.state()
    n = len(g.swarm.rejected)
    g.pub.publish(g.broadcast(**change))
    assert spin_until(g.ex, lambda: len(g.swarm.rejected) > n, 10), "no rejection logged"
    assert g.swarm.rejected[-1][0] == field, g.swarm.rejected[-1]
    assert g.state() == before and not g.swarm.busy      # a sortie to fly would have been queued by now


def test_broadcast_sequence_unknown_experiment_duplicate_stale():
    g = SwarmGraph()
    try:
        assert spin_until(g.ex, lambda: g.swarm.shard is not None, 20), "the shard got no layout"
        assert spin_until(g.ex, lambda: g.pub.get_subscription_count() > 0, 10), "the shard does not listen"
        g.pub.publish(g.broadcast())                                        # expA sortie 1: flown
        assert spin_until(g.ex, lambda: len(g.uploads) == 1, 20)
        assert g.uploads[0].sortie_index == 1 and g.uploads[0].robots_flown == 150
        before = g.state()
        n = len(g.swarm.rejected)
        g.pub.publish(g.broadcast(experiment_id="expB", sortie_index=2))    # unknown experiment
        assert spin_until(g.ex, lambda: len(g.swarm.rejected) > n, 10)
        assert g.swarm.rejected[-1][0] == "experiment_id"
        m = len(g.swarm.ignored)
        g.pub.publish(g.broadcast())                                        # duplicate of sortie 1
        assert spin_until(g.ex, lambda: len(g.swarm.ignored) > m, 10)
        assert "duplicate" in g.swarm.ignored[-1]
        assert g.state() == before
        g.pub.publish(g.broadcast(sortie_index=2))                          # sortie 2: flown (the sentinel)
        assert spin_until(g.ex, lambda: len(g.uploads) == 2, 20)
        m = len(g.swarm.ignored)
        g.pub.publish(g.broadcast(sortie_index=1, speed=2.0))               # stale
        assert spin_until(g.ex, lambda: len(g.swarm.ignored) > m, 10)
        assert "stale" in g.swarm.ignored[-1]
        g.pub.publish(g.broadcast(sortie_index=3))                          # sortie 3: flown (the sentinel)
        assert spin_until(g.ex, lambda: len(g.uploads) == 3, 20)
        assert [u.sortie_index for u in g.uploads] == [1, 2, 3]             # nothing else was flown
        assert [j for j, _ in g.swarm.flown] == [1, 2, 3]
    finally:
        g.close()
