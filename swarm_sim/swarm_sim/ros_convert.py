"""The swarm's side of the ROS messages: broadcasts in, uploads out.

``bee_agent`` (including :mod:`bee_agent.broadcast`) is ROS-free; the node converts at its
edge with these helpers (message types imported lazily). float64[] fields are filled
from ``array.array('d')`` buffers (see :func:`field_world.ros_convert.f64_array`) and
read with the buffer protocol, never element by element.
"""

from __future__ import annotations

import numpy as np

from field_world.ros_convert import f64_array, to_numpy

from bee_agent.broadcast import Broadcast


def broadcast_from_msg(msg) -> Broadcast:
    """The :class:`Broadcast` of a ``SortieBroadcast`` message (not validated)."""
    return Broadcast(
        experiment_id=str(msg.experiment_id), sortie_index=int(msg.sortie_index),
        sortie_count=int(msg.sortie_count), robot_count=int(msg.robot_count),
        shard_count=int(msg.shard_count), sortie_duration=float(msg.sortie_duration),
        time_step=float(msg.time_step), k_fly=float(msg.k_fly), speed=float(msg.speed),
        diffusion=float(msg.diffusion), hover_rate_per_row=to_numpy(msg.hover_rate_per_row, np.float64),
        beacon_x=float(msg.beacon_x), beacon_y=float(msg.beacon_y), switch_row=int(msg.switch_row),
        seed=int(msg.seed))


def upload_msg(*, experiment_id: str, sortie_index: int, shard_index: int, shard_count: int, robots_flown: int,
               nx: int, ny: int, visits, simulated_time: float = 0.0, wall_time: float = 0.0):
    """A ``bee_interfaces/VisitUpload`` for one shard's sortie."""
    from bee_interfaces.msg import VisitUpload

    msg = VisitUpload()
    msg.experiment_id = str(experiment_id)
    msg.sortie_index = int(sortie_index)
    msg.shard_index = int(shard_index)
    msg.shard_count = int(shard_count)
    msg.robots_flown = int(robots_flown)
    msg.nx = int(nx)
    msg.ny = int(ny)
    msg.visits_per_cell = f64_array(visits)
    msg.simulated_time = float(simulated_time)
    msg.wall_time = float(wall_time)
    return msg
