"""The shard's live view, without ROS: which snapshots of robot positions go out during a
sortie, subsampled, in metres (issue 11, item 6).

:class:`PoseSnapshots` is the ``progress`` callback of :meth:`swarm_sim.micro.MicroModel.simulate`
(called every :data:`CHUNK_STEPS` steps; the hook changes no result). It passes a snapshot on
to ``emit(step, x_m, y_m)`` at most ``rate`` times per second of wall time, plus the first
chunk's and the last step's, so every sortie shows at least its start and its end. The robots
shown are those with ``id % stride == 0`` (``stride = ceil(n / max_poses)``): the same robots
in every snapshot of a sortie, in id order, at most ``max_poses`` of them; lost robots are not
shown.
Positions are converted from the models' feet to metres here (:mod:`field_world.units`) --
the field frame of ``field/occupancy``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from field_world.units import ft_to_m

#: steps between two calls of the hook (a few ms of simulation on the numba kernel)
CHUNK_STEPS = 10


class PoseSnapshots:
    """The ``progress`` callback of one sortie of ``n_robots`` robots and ``n_steps`` steps."""

    def __init__(self, emit, *, rate: float, max_poses: int, n_robots: int, n_steps: int, clock=time.monotonic):
        if not rate > 0 or max_poses < 1:
            raise ValueError(f"rate must be > 0 and max_poses >= 1, got {rate!r}, {max_poses!r}")
        self.emit = emit
        self.period = 1.0 / float(rate)
        self.stride = max(1, math.ceil(int(n_robots) / int(max_poses)))
        self.n_steps = int(n_steps)
        self.clock = clock
        self.last = None          # wall time of the last snapshot emitted
        self.emitted = 0

    @property
    def progress(self):
        """``(every, callback)`` for :meth:`MicroModel.simulate`."""
        return (CHUNK_STEPS, self)

    def __call__(self, step, ids, x, y):
        now = self.clock()
        if self.last is not None and step < self.n_steps and now - self.last < self.period:
            return
        keep = np.flatnonzero(ids % self.stride == 0)
        keep = keep[np.argsort(ids[keep], kind="stable")]        # robot id order: the same robot, the same place
        self.last = now
        self.emitted += 1
        self.emit(int(step), ft_to_m(np.asarray(x[keep], dtype=np.float64)),
                  ft_to_m(np.asarray(y[keep], dtype=np.float64)))
