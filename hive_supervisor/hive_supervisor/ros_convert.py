"""The hive's side of the ROS messages: uploads in, broadcasts and status out.

Message types are imported lazily; the hive's logic (:mod:`.strategy`,
:mod:`.uploads`) never sees a message. Sequence fields go through ``array.array``
buffers (:mod:`field_world.ros_convert`).
"""

from __future__ import annotations

import numpy as np

from field_world.ros_convert import layout_from_msg, layout_to_msg, to_numpy  # noqa: F401 (re-exported)
from swarm_sim.ros_convert import broadcast_from_msg, broadcast_to_msg  # noqa: F401 (re-exported)

from .uploads import Upload


def upload_from_msg(msg) -> Upload:
    """The :class:`Upload` of a ``bee_interfaces/VisitUpload`` message (not validated)."""
    return Upload(
        experiment_id=str(msg.experiment_id), sortie_index=int(msg.sortie_index),
        shard_index=int(msg.shard_index), shard_count=int(msg.shard_count),
        robots_flown=int(msg.robots_flown), nx=int(msg.nx), ny=int(msg.ny),
        visits_per_cell=to_numpy(msg.visits_per_cell, np.float64),
        simulated_time=float(msg.simulated_time), wall_time=float(msg.wall_time))


def status_msg(*, experiment_id: str, state: str, sortie_index: int, sortie_count: int,
               metrics: dict | None = None, message: str = ""):
    """A ``bee_interfaces/HiveStatus``; ``metrics`` a mapping with f1, f2, f3 (NaN if absent)."""
    from bee_interfaces.msg import HiveStatus

    msg = HiveStatus()
    msg.experiment_id = str(experiment_id)
    msg.state = str(state)
    msg.sortie_index = int(sortie_index)
    msg.sortie_count = int(sortie_count)
    m = metrics or {}
    msg.f1 = float(m.get("f1", float("nan")))
    msg.f2 = float(m.get("f2", float("nan")))
    msg.f3 = float(m.get("f3", float("nan")))
    msg.message = str(message)
    return msg
