"""The hive's side of the ROS messages: uploads in, broadcasts and status out.

Message types are imported lazily; the hive's logic (:mod:`.experiment`,
:mod:`.uploads`) never sees a message. Sequence fields go through ``array.array``
buffers (:mod:`field_world.ros_convert`).
"""

from __future__ import annotations

import numpy as np

from bee_agent.broadcast import BATTERY_FIELDS, Broadcast
from bee_agent.upload import Upload
from bee_agent.wire import broadcast_to_wire
from field_world.ros_convert import f64_array, to_numpy


def broadcast_to_msg(b: Broadcast, *, stamp=None, frame_id: str = "field"):
    """A ``bee_interfaces/SortieBroadcast`` carrying ``b`` (hive side; ``b`` in ft, the
    message in SI units: :func:`bee_agent.wire.broadcast_to_wire`)."""
    from bee_interfaces.msg import SortieBroadcast

    msg = SortieBroadcast()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    b = broadcast_to_wire(b)
    msg.experiment_id = str(b.experiment_id)
    msg.sortie_index = int(b.sortie_index)
    msg.sortie_count = int(b.sortie_count)
    msg.robot_count = int(b.robot_count)
    msg.shard_count = int(b.shard_count)
    msg.sortie_duration = float(b.sortie_duration)
    msg.time_step = float(b.time_step)
    msg.k_fly = float(b.k_fly)
    msg.speed = float(b.speed)
    msg.diffusion = float(b.diffusion)
    msg.hover_rate_per_row = f64_array(b.hover_rate_per_row)
    msg.beacon_x = float(b.beacon_x)
    msg.beacon_y = float(b.beacon_y)
    msg.switch_row = int(b.switch_row)
    msg.seed = int(b.seed)
    msg.failure_rate = float(b.failure_rate)
    msg.battery = bool(b.battery)
    for name in BATTERY_FIELDS:
        setattr(msg, name, float(getattr(b, name)))
    msg.upload_period = float(b.upload_period)
    return msg


def upload_from_msg(msg) -> Upload:
    """The :class:`bee_agent.upload.Upload` of a ``bee_interfaces/VisitUpload`` message (not validated)."""
    return Upload(
        experiment_id=str(msg.experiment_id), sortie_index=int(msg.sortie_index),
        shard_index=int(msg.shard_index), shard_count=int(msg.shard_count),
        robots_flown=int(msg.robots_flown), nx=int(msg.nx), ny=int(msg.ny),
        visits_per_cell=to_numpy(msg.visits_per_cell, np.float64),
        simulated_time=float(msg.simulated_time), wall_time=float(msg.wall_time),
        robots_landed=int(msg.robots_landed), batch_index=int(msg.batch_index), final=bool(msg.final),
        flown_by=int(msg.flown_by))


def assignment_to_msg(a, *, stamp=None):
    """A ``bee_interfaces/ShareAssignment`` carrying a :class:`bee_agent.assignment.Assignment`."""
    from bee_interfaces.msg import ShareAssignment

    msg = ShareAssignment()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.experiment_id = str(a.experiment_id)
    msg.sortie_index = int(a.sortie_index)
    msg.share_index = int(a.share_index)
    msg.assigned_to = int(a.assigned_to)
    msg.shard_count = int(a.shard_count)
    return msg


def status_msg(status, *, stamp=None):
    """A ``bee_interfaces/HiveStatus`` of a :class:`hive_supervisor.experiment.Status`
    (f1..f3 NaN before the first upload)."""
    from bee_interfaces.msg import HiveStatus

    msg = HiveStatus()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.experiment_id = str(status.experiment_id)
    msg.state = str(status.state)
    msg.sortie_index = int(status.sortie_index)
    msg.sortie_count = int(status.sortie_count)
    m = status.metrics or {}
    msg.f1 = float(m.get("f1", float("nan")))
    msg.f2 = float(m.get("f2", float("nan")))
    msg.f3 = float(m.get("f3", float("nan")))
    msg.message = str(status.message)
    return msg
