"""A shard's upload of one sortie as the hive receives it (pure, no ROS).

:class:`Upload` is the ROS-free form of a ``bee_interfaces/VisitUpload`` message (same
field names): the per-cell visit counts recorded by the robots of one share
(:mod:`bee_agent.shares`) during sortie ``sortie_index`` of experiment
``experiment_id``. The simulator shards build it, the hive validates and sums it
(``hive_supervisor.uploads``); the in-process loop passes it without a message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Upload:
    """ROS-free form of one ``VisitUpload`` message (same field names; lengths in the
    layout's cells, times in s)."""

    experiment_id: str
    sortie_index: int
    shard_index: int
    shard_count: int
    robots_flown: int
    nx: int
    ny: int
    visits_per_cell: np.ndarray
    simulated_time: float = 0.0
    wall_time: float = 0.0
    robots_landed: int = 0
    """Robots of the share back at the hive (not failed) at the end of the sortie (issue 12);
    ``<= robots_flown``; the hive's failure estimate counts them."""
    batch_index: int = 0
    """0-based batch of the shard's uploads in this sortie (0: one upload, today's)."""
    final: bool = True
    """The shard's last upload of the sortie (always true with one upload)."""

    def same_content(self, other: "Upload") -> bool:
        """True when both carry the same data (the timing fields ignored: a resend of the
        same result is the same upload)."""
        return (self.experiment_id == other.experiment_id and self.sortie_index == other.sortie_index
                and self.shard_index == other.shard_index and self.shard_count == other.shard_count
                and self.robots_flown == other.robots_flown and self.nx == other.nx and self.ny == other.ny
                and self.robots_landed == other.robots_landed and self.batch_index == other.batch_index
                and bool(self.final) == bool(other.final)
                and np.array_equal(self.visits_per_cell, other.visits_per_cell))
