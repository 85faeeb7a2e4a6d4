"""A real DDS graph on this machine (Fast DDS, localhost only): a VisitUpload of 875 cells
goes from a publisher node to a subscriber node, in one process (two rclpy Contexts) and
across processes; GetFieldLayout is served and called. Every wait is bounded."""
import array
import os
import subprocess
import sys
import textwrap
import time

import pytest

from conftest import spin_until

import rclpy  # noqa: E402  (a missing rclpy is a failure, never a skip)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)

import bee_interfaces.msg as bmsg  # noqa: E402
import bee_interfaces.srv as bsrv  # noqa: E402

pytestmark = pytest.mark.ros

NX, NY = 35, 25  # 875 cells
TOPIC = "/test_env/visit_upload"
TIMEOUT = 20.0  # s, upper bound for discovery + delivery on a loaded 2-core machine

UPLOAD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                        durability=DurabilityPolicy.VOLATILE)


def visits(shard):
    return array.array("d", [float((i * 7 + shard) % 13) + 0.25 for i in range(NX * NY)])


def upload(shard=1):
    return bmsg.VisitUpload(experiment_id="dds-test", sortie_index=1, shard_index=shard,
                            shard_count=2, robots_flown=500, nx=NX, ny=NY,
                            visits_per_cell=visits(shard), simulated_time=1800.0,
                            wall_time=0.5)


@pytest.fixture
def two_contexts(ros_domain_id):
    """Publisher side and subscriber side, each in its own Context on the same domain."""
    ctxs = []
    for _ in range(2):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=ros_domain_id)
        ctxs.append(ctx)
    yield ctxs
    for ctx in ctxs:
        ctx.try_shutdown()


def test_in_process_pub_sub_875_cells(two_contexts, ros_domain_id):
    pub_ctx, sub_ctx = two_contexts
    pub_node = rclpy.create_node("test_env_uploader", context=pub_ctx)
    sub_node = rclpy.create_node("test_env_hive", context=sub_ctx)
    assert pub_ctx.get_domain_id() == sub_ctx.get_domain_id() == ros_domain_id
    pub_exec = SingleThreadedExecutor(context=pub_ctx)
    sub_exec = SingleThreadedExecutor(context=sub_ctx)
    pub_exec.add_node(pub_node)
    sub_exec.add_node(sub_node)
    received = []
    sub_node.create_subscription(bmsg.VisitUpload, TOPIC, received.append, UPLOAD_QOS)
    pub = pub_node.create_publisher(bmsg.VisitUpload, TOPIC, UPLOAD_QOS)
    try:
        assert spin_until(sub_exec, lambda: pub.get_subscription_count() > 0, TIMEOUT), \
            "subscriber not discovered"
        sent = [upload(0), upload(1)]
        for m in sent:
            pub.publish(m)
        assert spin_until(sub_exec, lambda: len(received) >= 2, TIMEOUT), \
            f"got {len(received)} of 2 uploads"
        assert [m.shard_index for m in received] == [0, 1]
        for got, want in zip(received, sent):
            assert got == want
            assert len(got.visits_per_cell) == got.nx * got.ny == 875
    finally:
        pub_exec.shutdown()
        sub_exec.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()


def test_in_process_service_get_field_layout(two_contexts):
    srv_ctx, cli_ctx = two_contexts
    srv_node = rclpy.create_node("test_env_field_world", context=srv_ctx)
    cli_node = rclpy.create_node("test_env_client", context=cli_ctx)
    layout = bmsg.FieldLayout(cell_size=4.0, nx=NX, ny=NY, row_count=3,
                              row_of_cell=array.array("H", [i % 4 for i in range(NX * NY)]))

    def handle(_req, resp):
        resp.layout = layout
        return resp

    srv_node.create_service(bsrv.GetFieldLayout, "/test_env/get_field_layout", handle)
    cli = cli_node.create_client(bsrv.GetFieldLayout, "/test_env/get_field_layout")
    executor = SingleThreadedExecutor(context=srv_ctx)
    cli_exec = SingleThreadedExecutor(context=cli_ctx)
    executor.add_node(srv_node)
    cli_exec.add_node(cli_node)
    try:
        deadline = time.monotonic() + TIMEOUT
        while not cli.service_is_ready():
            assert time.monotonic() < deadline, "service not discovered"
            executor.spin_once(timeout_sec=0.02)
            cli_exec.spin_once(timeout_sec=0.02)
        future = cli.call_async(bsrv.GetFieldLayout.Request())
        while not future.done():
            assert time.monotonic() < deadline, "no response"
            executor.spin_once(timeout_sec=0.02)
            cli_exec.spin_once(timeout_sec=0.02)
        assert future.result().layout == layout
    finally:
        executor.shutdown()
        cli_exec.shutdown()
        srv_node.destroy_node()
        cli_node.destroy_node()


CHILD_PUBLISHER = textwrap.dedent("""
    import array, sys, time
    import rclpy
    import rclpy.duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from bee_interfaces.msg import VisitUpload

    domain, topic, nx, ny, timeout = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("test_env_child_uploader", context=ctx)
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
    pub = node.create_publisher(VisitUpload, topic, qos)
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            print("child: no subscriber", flush=True)
            sys.exit(3)
        time.sleep(0.02)
    for shard in range(2):
        pub.publish(VisitUpload(experiment_id="dds-test", sortie_index=1, shard_index=shard,
                                shard_count=2, robots_flown=500, nx=nx, ny=ny,
                                visits_per_cell=array.array("d", [float((i * 7 + shard) % 13) + 0.25 for i in range(nx * ny)]),
                                simulated_time=1800.0, wall_time=0.5))
    ok = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=timeout))
    print("child: acked" if ok else "child: not acked", flush=True)
    node.destroy_node()
    ctx.try_shutdown()
    sys.exit(0 if ok else 4)
""")


@pytest.mark.system
def test_cross_process_pub_sub_875_cells(ros_context, ros_domain_id):
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ros_domain_id)
    # The child runs this same venv python, so the bootstrapper's guard variable (and the
    # LD_LIBRARY_PATH it set) stays valid; for a different interpreter drop
    # _ROS_WHEELS_BOOTSTRAP_COMPLETE from env.
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD_PUBLISHER, str(ros_domain_id), TOPIC, str(NX), str(NY),
         str(TIMEOUT)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    node = rclpy.create_node("test_env_parent_hive", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received = []
    node.create_subscription(bmsg.VisitUpload, TOPIC, received.append, UPLOAD_QOS)
    try:
        ok = spin_until(executor, lambda: len(received) >= 2 or child.poll() not in (None, 0),
                        TIMEOUT + 10)
        out = ""
        try:
            out, _ = child.communicate(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            child.kill()
            out, _ = child.communicate()
        assert ok and len(received) == 2, f"got {len(received)} of 2 uploads; child said:\n{out}"
        assert child.returncode == 0, out
        for shard, got in enumerate(received):
            assert got.shard_index == shard
            assert len(got.visits_per_cell) == 875
            assert got.visits_per_cell == visits(shard)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        executor.shutdown()
        node.destroy_node()
