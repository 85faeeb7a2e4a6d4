"""Only the experiment's own nodes count (issue 10, item 4), over real rclpy graphs: with a key,
the hive refuses unsigned, badly signed and foreign uploads (a forged upload that arrives first
no longer wins), a shard refuses unsigned and foreign broadcasts, a flood of refused broadcasts
cannot push the real one out of the shard's reader, and replays change nothing. Negative checks
wait for the rejection (or a later sentinel message) instead of sleeping."""

import os
from dataclasses import replace

import numpy as np
import pytest

from conftest import SMALL, allocate_domain_id, spin_until

pytestmark = pytest.mark.ros

M = 150


def _key(tmp_path, name):
    from field_world.signing import create_key_file

    path = str(tmp_path / name)
    return path, create_key_file(path)


class Graph:
    """field_world + the node under test + a fake peer, in one executor on a domain of their own."""

    def __init__(self, nodes, fake_name):
        import rclpy
        import rclpy.executors

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=allocate_domain_id())
        self.nodes = [make(self.ctx) for make in nodes]
        self.fake = rclpy.create_node(fake_name, context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        for n in self.nodes + [self.fake]:
            self.ex.add_node(n)

    def close(self):
        for n in self.nodes + [self.fake]:
            if hasattr(n, "stop"):
                n.stop()
            self.ex.remove_node(n)
            n.destroy_node()
        self.ex.shutdown(timeout_sec=1.0)
        self.ctx.try_shutdown()


def _field(ctx):
    from rclpy.parameter import Parameter

    from field_world.node import FieldWorldNode

    return FieldWorldNode(context=ctx, parameter_overrides=[Parameter("scenario", value=SMALL)])


# =============================================================================== hive side
@pytest.fixture
def hive_graph(tmp_path):
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from rclpy.parameter import Parameter

    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from hive_supervisor.node import HiveSupervisorNode

    key_file, key = _key(tmp_path, "run.key")

    def hive(ctx):
        return HiveSupervisorNode(context=ctx, parameter_overrides=[
            Parameter("scenario", value=SMALL), Parameter("shard_count", value=2), Parameter("budget", value=40),
            Parameter("seed", value=3), Parameter("out_dir", value=str(tmp_path / "out")),
            Parameter("key_file", value=key_file), Parameter("shard_loss_timeout", value=0.0)])   # no heartbeats

    g = Graph([_field, hive], "fake_swarm")
    g.key = key
    g.hive = g.nodes[1]
    g.broadcasts = []
    g.fake.create_subscription(SortieBroadcast, SORTIE_TOPIC, g.broadcasts.append, BROADCAST_QOS)
    g.pub = g.fake.create_publisher(VisitUpload, UPLOAD_TOPIC, UPLOAD_QOS)
    assert spin_until(g.ex, lambda: g.broadcasts and g.hive.engine is not None
                      and g.hive.engine.collector.sortie_index == 1, 60), "no broadcast of sortie 1"
    yield g
    g.close()


def _upload(g, *, key, sortie=1, shard=0, value=None, **kw):
    from bee_agent.upload import Upload
    from field_world.ros_convert import sign_msg
    from swarm_sim.ros_convert import upload_to_msg

    b = g.broadcasts[-1]
    fields = dict(experiment_id=b.experiment_id, sortie_index=sortie, shard_index=shard, shard_count=2,
                  robots_flown=150, nx=15, ny=10, visits_per_cell=np.full(M, float(shard + 1) if value is None
                                                                          else value),
                  simulated_time=20.0, wall_time=0.01)
    fields.update(kw)
    msg = upload_to_msg(Upload(**fields))
    return sign_msg(msg, key) if key is not None else msg


def _state(g):
    e = g.hive.engine
    with e.lock:
        return (e.collector.sortie_index, tuple(e.collector.missing_shards()),
                {k: u.visits_per_cell.tobytes() for k, u in e.collector.uploads().items()})


def test_the_hive_signs_its_broadcasts(hive_graph):
    from field_world.ros_convert import signature_problem

    b = hive_graph.broadcasts[-1]
    assert len(b.signature) == 64 and signature_problem(b, hive_graph.key) is None
    assert signature_problem(replace_field(b, "speed", b.speed + 1e-9), hive_graph.key) is not None


def replace_field(msg, name, value):
    from rclpy.serialization import deserialize_message, serialize_message

    copy = deserialize_message(serialize_message(msg), type(msg))
    setattr(copy, name, value)
    return copy


@pytest.mark.parametrize("how", ["unsigned", "wrong key", "altered after signing"])
def test_forged_uploads_are_refused_and_change_nothing(hive_graph, how):
    g = hive_graph
    before = _state(g)
    n = len(g.hive.signature_rejections)
    if how == "unsigned":
        msg = _upload(g, key=None)
    elif how == "wrong key":
        msg = _upload(g, key=os.urandom(32))
    else:
        msg = _upload(g, key=g.key)
        msg.visits_per_cell = np.full(M, 99.0).tolist()
    g.pub.publish(msg)
    assert spin_until(g.ex, lambda: len(g.hive.signature_rejections) > n, 10), "no rejection"
    assert g.hive.signature_rejections[-1][0] == "signature"
    assert _state(g) == before
    assert g.hive.engine.rejections[-1][0] == "signature"          # in the run log too


def test_a_forged_upload_that_arrives_first_does_not_win(hive_graph):
    """Measured on the unsigned system: the first upload won and the real one was refused."""
    g = hive_graph
    g.pub.publish(_upload(g, key=None, shard=0, value=1e3))            # forged, first
    g.pub.publish(_upload(g, key=g.key, shard=0, value=1.0))           # real
    g.pub.publish(_upload(g, key=g.key, shard=1, value=2.0))
    assert spin_until(g.ex, lambda: g.hive.engine.collector.sortie_index == 2, 60), "sortie 2 not broadcast"
    np.testing.assert_array_equal(g.hive.engine.strategy.records[0].uploaded_visits, np.full(M, 3.0))
    # a replay of a sortie-1 upload (correctly signed) changes nothing: identical = duplicate
    dups = g.hive.engine.collector.duplicates
    g.pub.publish(_upload(g, key=g.key, shard=1, value=2.0))
    assert spin_until(g.ex, lambda: g.hive.engine.collector.duplicates > dups, 10)
    np.testing.assert_array_equal(g.hive.engine.strategy.records[0].uploaded_visits, np.full(M, 3.0))


# =============================================================================== swarm side
@pytest.fixture
def swarm_graph(tmp_path):
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from rclpy.parameter import Parameter

    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from swarm_sim.node import SwarmSimNode

    key_file, key = _key(tmp_path, "run.key")

    def swarm(ctx):
        return SwarmSimNode(context=ctx, parameter_overrides=[
            Parameter("shard_index", value=0), Parameter("shard_count", value=2),
            Parameter("key_file", value=key_file)])

    g = Graph([_field, swarm], "fake_hive")
    g.key = key
    g.swarm = g.nodes[1]
    g.uploads = []
    g.fake.create_subscription(VisitUpload, UPLOAD_TOPIC, g.uploads.append, UPLOAD_QOS)
    g.pub = g.fake.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    assert spin_until(g.ex, lambda: g.swarm.shard is not None, 20), "the shard got no layout"
    assert spin_until(g.ex, lambda: g.pub.get_subscription_count() > 0, 10), "the shard does not listen"
    yield g
    g.close()


def _broadcast(g, *, key, **kw):
    from bee_agent.broadcast import Broadcast
    from bee_agent.params import SortieParams
    from field_world.ros_convert import sign_msg
    from hive_supervisor.ros_convert import broadcast_to_msg

    b = Broadcast.from_params(SortieParams(5.0, 3.0, [0.8] * 3, -10.0, 20.0, 2), experiment_id="expA",
                              sortie_index=1, sortie_count=3, robot_count=300, shard_count=2,
                              sortie_duration=10.0, time_step=0.05, k_fly=0.2, seed=4)
    msg = broadcast_to_msg(replace(b, **kw))
    return sign_msg(msg, key) if key is not None else msg


def test_the_shard_refuses_unsigned_and_foreign_broadcasts_then_flies_the_real_one(swarm_graph):
    """The real broadcast goes out first; an unsigned copy and a rogue hive's flood (its own
    writer, another key) follow before the shard's executor has run: the shard refuses every
    one of them, and the flood does not push the real broadcast out of its reader."""
    import rclpy
    from bee_interfaces.msg import SortieBroadcast

    from field_world.ros_convert import signature_problem
    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC

    g = swarm_graph
    rogue_node = rclpy.create_node("rogue_hive", context=g.ctx)
    rogue_pub = rogue_node.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    g.ex.add_node(rogue_node)
    try:
        assert spin_until(g.ex, lambda: rogue_pub.get_subscription_count() > 0, 10)
        rogue = os.urandom(32)
        n = len(g.swarm.rejected)
        g.pub.publish(_broadcast(g, key=g.key))                                  # the real one, first
        rogue_pub.publish(_broadcast(g, key=None))                               # unsigned
        for j in range(1, 21):                                                   # a rogue hive's flood
            rogue_pub.publish(_broadcast(g, key=rogue, sortie_index=1 + j % 3, experiment_id="rogue"))
        assert spin_until(g.ex, lambda: g.uploads, 30), "the real broadcast was not flown"
        assert spin_until(g.ex, lambda: len(g.swarm.rejected) > n, 10)
        assert {f for f, _ in g.swarm.rejected[n:]} == {"signature"}
        assert [u.sortie_index for u in g.uploads] == [1] and g.uploads[0].experiment_id == "expA"
        assert g.swarm.shard.tracker.experiment_id == "expA"                    # never followed the rogue
        assert signature_problem(g.uploads[0], g.key) is None                   # the upload is signed
        m = len(g.swarm.ignored)
        g.pub.publish(_broadcast(g, key=g.key))                                  # a replay of the real one
        assert spin_until(g.ex, lambda: len(g.swarm.ignored) > m, 10)
        assert "duplicate" in g.swarm.ignored[-1] and len(g.uploads) == 1
    finally:
        g.ex.remove_node(rogue_node)
        rogue_node.destroy_node()


def test_a_bad_key_file_is_a_one_line_configuration_error(tmp_path):
    import subprocess
    import sys

    loose = tmp_path / "loose.key"
    loose.write_text("00" * 32)
    os.chmod(loose, 0o644)
    env = dict(os.environ, ROS_DOMAIN_ID=str(allocate_domain_id()))
    exe = os.path.join(os.path.dirname(sys.executable), "swarm_sim_node")
    proc = subprocess.run([exe, "--ros-args", "-p", f"key_file:={loose}"], capture_output=True, text=True,
                          timeout=60, env=env)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "readable by others" in lines[0] and "Traceback" not in proc.stderr
