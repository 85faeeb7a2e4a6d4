"""ROS 2 graph test in one process, ``on_shard_loss:=reassign``: field_world, two shards and
the hive in one executor; shard 1 is destroyed after its upload of sortie 1, the hive hands
its share of sortie 2 to shard 0 over ``hive/assignment`` (signed), and the run ends with
exactly the result.json of a healthy in-process run (``pollinate optimize --strategy
closed``, same seed and shards): parameters, uploads, metrics (wall times aside)."""

import json
import os
import subprocess
import sys
import time

import pytest

from conftest import SMALL, spin_until
from test_durable_processes import _strip
from test_ros_graph import destroy, make_graph

pytestmark = [pytest.mark.ros, pytest.mark.system]

SEED = 11
BUDGET = 60
LOSS = 2.0           # s; shard 0 beats every 0.5 s, in the same executor


def reference(tmp_path, shards=2):
    out = tmp_path / "inprocess"
    subprocess.run([os.path.join(os.path.dirname(sys.executable), "pollinate"), "optimize", "--scenario", SMALL,
                    "--strategy", "closed", "--budget", str(BUDGET), "--seed", str(SEED), "--shards", str(shards),
                    "--validation-runs", "0", "--no-plots", "--out", str(out)], check=True, capture_output=True,
                   timeout=120)
    return json.loads((out / "result.json").read_text())


def test_destroyed_shard_share_flown_by_the_other_equals_a_healthy_run(ros_context, tmp_path):
    ex, nodes = make_graph(ros_context, tmp_path, shards=2, on_shard_loss="reassign", shard_loss_timeout=LOSS,
                           sortie_timeout=60.0)
    hive, s0, s1 = nodes["hive"], nodes["swarm_0"], nodes["swarm_1"]
    try:
        def got_shard_1():                                  # the hive has shard 1's upload of sortie 1
            return hive.engine is not None and 1 in hive.engine.collector.uploads(1)
        assert spin_until(ex, lambda: got_shard_1() or hive.finished.is_set(), 60), "shard 1 never uploaded"
        assert not hive.finished.is_set()
        t_kill = time.monotonic()
        ex.remove_node(s1)                                  # shard 1 is gone: no beat, no upload
        s1.destroy_node()
        del nodes["swarm_1"]
        assert spin_until(ex, hive.finished.is_set, 90), "the hive did not finish"
        took = time.monotonic() - t_kill
        assert hive.exit_code == 0, hive.engine.message
        assert [j for j, share, _ in s0.flown_for] == [2] and all(share == 1 for _, share, _ in s0.flown_for)
        assert hive.engine.rejections == []
        assert hive.engine.reassigned == [{"sortie": 2, "share": 1, "assigned_to": 0}]
    finally:
        destroy(ex, nodes)
    print(f"reassign over DDS: {took:.2f} s from the loss to the end (shard_loss_timeout {LOSS} s)")
    out = tmp_path / "out"
    result = json.loads((out / "result.json").read_text())
    assert _strip(result) == _strip(reference(tmp_path))
    run = json.loads((out / "ros_run.json").read_text())
    assert run["status"] == "done" and run["on_shard_loss"] == "reassign"
    assert [(r["sortie"], r["lost_shard"], r["assigned_to"]) for r in run["reassigned"]] == [(2, 1, 0)]
    assert run["sorties"][1]["shards"]["1"]["flown_by"] == 0 and "flown_by" not in run["sorties"][0]["shards"]["1"]
