"""bee_interfaces: every generated message/service imports, has the documented fields, and
round-trips through rclpy's CDR serialization with non-trivial values."""
import array
import math
from pathlib import Path

import pytest

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

import bee_interfaces.msg as bmsg  # noqa: E402
import bee_interfaces.srv as bsrv  # noqa: E402

IFACE_DIR = Path(__file__).resolve().parents[1] / "bee_interfaces"

NX, NY, Q = 35, 25, 7  # 875 cells, 7 rows

# The contract of the messages (field name -> rosidl type), as documented in the .msg files.
EXPECTED_FIELDS = {
    "SortieBroadcast": {
        "header": "std_msgs/Header", "experiment_id": "string",
        "sortie_index": "uint32", "sortie_count": "uint32", "robot_count": "uint32",
        "shard_count": "uint32", "sortie_duration": "double", "time_step": "double",
        "k_fly": "double", "speed": "double", "diffusion": "double",
        "hover_rate_per_row": "sequence<double>", "beacon_x": "double", "beacon_y": "double",
        "switch_row": "uint32", "seed": "uint64",
        "failure_rate": "double", "battery": "boolean", "battery_capacity_mean": "double",
        "battery_capacity_sd": "double", "battery_capacity_min": "double", "battery_drain_flying": "double",
        "battery_drain_hovering": "double", "battery_return_speed": "double", "battery_margin": "double",
        "upload_period": "double", "signature": "string",
    },
    "VisitUpload": {
        "header": "std_msgs/Header", "experiment_id": "string", "sortie_index": "uint32", "shard_index": "uint32",
        "shard_count": "uint32", "robots_flown": "uint32", "nx": "uint32", "ny": "uint32",
        "visits_per_cell": "sequence<double>", "simulated_time": "double", "wall_time": "double",
        "robots_landed": "uint32", "batch_index": "uint32", "final": "boolean", "flown_by": "uint32",
        "signature": "string",
    },
    "ShareAssignment": {
        "header": "std_msgs/Header", "experiment_id": "string", "sortie_index": "uint32", "share_index": "uint32",
        "assigned_to": "uint32", "shard_count": "uint32", "signature": "string",
    },
    "FieldLayout": {
        "cell_size": "double", "nx": "uint32", "ny": "uint32", "origin_x": "double",
        "origin_y": "double", "row_of_cell": "sequence<uint16>",
        "cultivar_of_cell": "sequence<uint16>", "hive_cells": "sequence<uint32>",
        "target_visits_per_cell": "sequence<double>", "row_count": "uint32",
        "row_x_left": "sequence<double>", "row_x_right": "sequence<double>",
        "hive_x_min": "double", "hive_x_max": "double", "hive_y_min": "double",
        "hive_y_max": "double",
    },
    "ShardHeartbeat": {
        "header": "std_msgs/Header", "experiment_id": "string", "shard_index": "uint32", "shard_count": "uint32",
        "sortie_index": "uint32", "busy": "boolean", "signature": "string",
    },
    "HiveStatus": {
        "header": "std_msgs/Header", "experiment_id": "string", "state": "string", "sortie_index": "uint32",
        "sortie_count": "uint32", "f1": "double", "f2": "double", "f3": "double",
        "message": "string",
    },
}


def make_sortie_broadcast():
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    return bmsg.SortieBroadcast(
        header=Header(stamp=Time(sec=1_700_000_000, nanosec=123_456_789), frame_id="field"),
        experiment_id="closed-loop/nonuniform/β-test",
        sortie_index=3, sortie_count=12, robot_count=4000, shard_count=4,
        sortie_duration=1800.0, time_step=0.25, k_fly=0.0125, speed=3.5, diffusion=0.75,
        hover_rate_per_row=array.array("d", [0.001 * (q + 1) for q in range(Q)]),
        beacon_x=-12.5, beacon_y=410.25, switch_row=4, seed=2**63 + 12345)


def make_visit_upload(nx=NX, ny=NY, shard_index=2):
    return bmsg.VisitUpload(
        experiment_id="exp-42", sortie_index=7, shard_index=shard_index, shard_count=4,
        robots_flown=1000, nx=nx, ny=ny,
        visits_per_cell=array.array("d", [math.sin(i) * 100.0 + i for i in range(nx * ny)]),
        simulated_time=1800.0, wall_time=0.8125, flown_by=3)


def make_field_layout():
    n = NX * NY
    return bmsg.FieldLayout(
        cell_size=4.0, nx=NX, ny=NY, origin_x=-2.0, origin_y=1.5,
        row_of_cell=array.array("H", [(i % NX) // 5 for i in range(n)]),
        cultivar_of_cell=array.array("H", [((i % NX) // 5) % 3 for i in range(n)]),
        hive_cells=array.array("I", [0, 1, NX, NX + 1]),
        target_visits_per_cell=array.array("d", [2.5 if (i % NX) // 5 else 0.0 for i in range(n)]),
        row_count=Q,
        row_x_left=array.array("d", [20.0 * q for q in range(Q)]),
        row_x_right=array.array("d", [20.0 * q + 4.0 for q in range(Q)]),
        hive_x_min=-2.0, hive_x_max=6.0, hive_y_min=1.5, hive_y_max=9.5)


def make_hive_status():
    return bmsg.HiveStatus(experiment_id="exp-42", state="waiting", sortie_index=5,
                           sortie_count=12, f1=0.125, f2=-3.5e-3, f3=17.0,
                           message="waiting for shard 3 of 4")


def make_shard_heartbeat():
    return bmsg.ShardHeartbeat(experiment_id="exp-42", shard_index=3, shard_count=4, sortie_index=2, busy=True,
                               signature="ab" * 32)


def make_share_assignment():
    return bmsg.ShareAssignment(experiment_id="exp-42", sortie_index=2, share_index=1, assigned_to=0, shard_count=4,
                                signature="cd" * 32)


FACTORIES = {
    "ShareAssignment": make_share_assignment,
    "ShardHeartbeat": make_shard_heartbeat,
    "SortieBroadcast": make_sortie_broadcast,
    "VisitUpload": make_visit_upload,
    "FieldLayout": make_field_layout,
    "HiveStatus": make_hive_status,
}


def as_plain(value):
    """Message -> nested dict/list, for equality checks."""
    if hasattr(value, "get_fields_and_field_types"):
        return {k: as_plain(getattr(value, k)) for k in value.get_fields_and_field_types()}
    if isinstance(value, (array.array, list, tuple)):
        return [as_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays of fixed-size fields
        return value.tolist()
    return value


def test_every_interface_file_is_generated():
    msgs = sorted(p.stem for p in (IFACE_DIR / "msg").glob("*.msg"))
    srvs = sorted(p.stem for p in (IFACE_DIR / "srv").glob("*.srv"))
    assert msgs == sorted(EXPECTED_FIELDS)
    assert srvs == ["GetFieldLayout"]
    for name in msgs:
        assert hasattr(bmsg, name), name
    for name in srvs:
        assert hasattr(bsrv, name), name
    cmake = (IFACE_DIR / "CMakeLists.txt").read_text()
    for name in msgs:
        assert f'"msg/{name}.msg"' in cmake
    for name in srvs:
        assert f'"srv/{name}.srv"' in cmake


@pytest.mark.parametrize("name", sorted(EXPECTED_FIELDS))
def test_fields_match_contract(name):
    assert getattr(bmsg, name).get_fields_and_field_types() == EXPECTED_FIELDS[name]


@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_message_roundtrip(name):
    msg = FACTORIES[name]()
    cls = type(msg)
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, cls)
    assert back == msg
    assert as_plain(back) == as_plain(msg)
    assert back != cls()  # the values were not defaults


def test_visit_upload_layout_and_types():
    msg = make_visit_upload()
    back = deserialize_message(serialize_message(msg), bmsg.VisitUpload)
    assert len(back.visits_per_cell) == back.nx * back.ny == 875
    assert isinstance(back.visits_per_cell, array.array)  # float64[] -> array.array('d')
    assert back.visits_per_cell.typecode == "d"
    # row-major, cell 0 at the south-west corner: i = iy*nx + ix
    ix, iy = 4, 3
    assert back.visits_per_cell[iy * NX + ix] == msg.visits_per_cell[iy * NX + ix]


def test_numpy_buffers_fill_sequences():
    import numpy as np

    visits = np.arange(NX * NY, dtype=np.float64) * 0.5
    msg = bmsg.VisitUpload(nx=NX, ny=NY, visits_per_cell=array.array("d", visits.tobytes()))
    back = deserialize_message(serialize_message(msg), bmsg.VisitUpload)
    np.testing.assert_array_equal(np.frombuffer(back.visits_per_cell, dtype=np.float64), visits)


def test_large_uint64_seed_survives():
    msg = make_sortie_broadcast()
    back = deserialize_message(serialize_message(msg), bmsg.SortieBroadcast)
    assert back.seed == 2**63 + 12345
    assert back.header.stamp.sec == 1_700_000_000 and back.header.stamp.nanosec == 123_456_789
    assert list(back.hover_rate_per_row) == pytest.approx([0.001 * (q + 1) for q in range(Q)])


def test_service_roundtrip():
    req = bsrv.GetFieldLayout.Request()
    assert req.get_fields_and_field_types() == {}
    back_req = deserialize_message(serialize_message(req), bsrv.GetFieldLayout.Request)
    assert back_req == req
    resp = bsrv.GetFieldLayout.Response(layout=make_field_layout())
    assert resp.get_fields_and_field_types() == {"layout": "bee_interfaces/FieldLayout"}
    back = deserialize_message(serialize_message(resp), bsrv.GetFieldLayout.Response)
    assert back == resp
    assert len(back.layout.row_of_cell) == NX * NY
    assert back.layout.row_of_cell.typecode == "H"
