"""The swarm's side of the ROS messages: broadcasts in, uploads out.

``bee_agent`` (including :mod:`bee_agent.broadcast`) is ROS-free; the node converts at its
edge with these helpers (message types imported lazily). float64[] fields are filled
from ``array.array('d')`` buffers (see :func:`field_world.ros_convert.f64_array`) and
read with the buffer protocol, never element by element.
"""

from __future__ import annotations

import numpy as np

from field_world.ros_convert import f64_array, to_numpy

from bee_agent.assignment import Assignment
from bee_agent.broadcast import BATTERY_FIELDS, Broadcast
from bee_agent.upload import Upload
from bee_agent.wire import broadcast_from_wire


def broadcast_from_msg(msg) -> Broadcast:
    """The :class:`Broadcast` (ft) of a ``SortieBroadcast`` message (SI; not validated)."""
    return broadcast_from_wire(Broadcast(
        experiment_id=str(msg.experiment_id), sortie_index=int(msg.sortie_index),
        sortie_count=int(msg.sortie_count), robot_count=int(msg.robot_count),
        shard_count=int(msg.shard_count), sortie_duration=float(msg.sortie_duration),
        time_step=float(msg.time_step), k_fly=float(msg.k_fly), speed=float(msg.speed),
        diffusion=float(msg.diffusion), hover_rate_per_row=to_numpy(msg.hover_rate_per_row, np.float64),
        beacon_x=float(msg.beacon_x), beacon_y=float(msg.beacon_y), switch_row=int(msg.switch_row),
        seed=int(msg.seed), failure_rate=float(msg.failure_rate), battery=bool(msg.battery),
        upload_period=float(msg.upload_period), **{name: float(getattr(msg, name)) for name in BATTERY_FIELDS}))


def upload_to_msg(up: Upload, *, stamp=None):
    """A ``bee_interfaces/VisitUpload`` carrying ``up`` (swarm side)."""
    from bee_interfaces.msg import VisitUpload

    msg = VisitUpload()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.experiment_id = str(up.experiment_id)
    msg.sortie_index = int(up.sortie_index)
    msg.shard_index = int(up.shard_index)
    msg.shard_count = int(up.shard_count)
    msg.robots_flown = int(up.robots_flown)
    msg.nx = int(up.nx)
    msg.ny = int(up.ny)
    msg.visits_per_cell = f64_array(up.visits_per_cell)
    msg.simulated_time = float(up.simulated_time)
    msg.wall_time = float(up.wall_time)
    msg.flown_by = int(up.flier)
    msg.robots_landed = int(up.robots_landed)
    msg.batch_index = int(up.batch_index)
    msg.final = bool(up.final)
    return msg


def assignment_from_msg(msg) -> Assignment:
    """The :class:`bee_agent.assignment.Assignment` of a ``ShareAssignment`` message (not validated)."""
    return Assignment(experiment_id=str(msg.experiment_id), sortie_index=int(msg.sortie_index),
                      share_index=int(msg.share_index), assigned_to=int(msg.assigned_to),
                      shard_count=int(msg.shard_count))


def pose_array_msg(x_m, y_m, *, frame_id: str, stamp=None):
    """A ``geometry_msgs/PoseArray`` of robots at ``(x_m, y_m)`` (metres, already converted by
    :mod:`field_world.units`) on the field plane (z 0, identity orientation) in ``frame_id``."""
    from geometry_msgs.msg import Pose, PoseArray

    msg = PoseArray()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    poses = []
    for xi, yi in zip(np.asarray(x_m, dtype=np.float64).tolist(), np.asarray(y_m, dtype=np.float64).tolist()):
        pose = Pose()
        pose.position.x, pose.position.y = xi, yi
        pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg
