"""A shard's upload of one sortie as the hive receives it (pure, no ROS).

:class:`Upload` is the ROS-free form of a ``bee_interfaces/VisitUpload`` message (same
field names): the per-cell visit counts recorded by the robots of one share
(:mod:`bee_agent.shares`; ``flown_by`` says which shard flew it) during sortie ``sortie_index`` of experiment
``experiment_id``. The simulator shards build it, the hive validates and sums it
(``hive_supervisor.uploads``); the in-process loop passes it without a message.

Batched uploads (issue 12, ``SortieBroadcast.upload_period > 0``): a shard then sends
several uploads per sortie, ``batch_index`` 0, 1, ... in order, the last with ``final``;
batch ``b`` carries the visits of the robots that landed since batch ``b - 1`` (the final
batch: every visit not sent yet) and ``robots_landed``, the share's robots landed so far
(cumulative). A shard that uploads once sends batch 0 with ``final`` (the defaults).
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
    """Robots of the share back at the hive (not failed) so far (issue 12): at the end of the
    sortie, or at a batch boundary the robots landed until then; ``<= robots_flown``; the
    hive's failure estimate counts them at the final batch."""
    batch_index: int = 0
    """0-based batch of the shard's uploads in this sortie (0: one upload, today's)."""
    final: bool = True
    """The shard's last upload of the sortie (always true with one upload)."""
    flown_by: int | None = None     # the shard that flew this share (None: shard_index itself)

    @property
    def flier(self) -> int:
        """The shard that actually flew the share: ``flown_by``, or ``shard_index`` when unset
        (a lost shard's share reassigned to a live one: :mod:`bee_agent.assignment`)."""
        return int(self.shard_index if self.flown_by is None else self.flown_by)
    def same_content(self, other: "Upload") -> bool:
        """True when both carry the same data (the timing fields ignored: a resend of the
        same result is the same upload; ``flown_by`` too: a share flown by another shard from
        the same stream is the same upload)."""
        return (self.experiment_id == other.experiment_id and self.sortie_index == other.sortie_index
                and self.shard_index == other.shard_index and self.shard_count == other.shard_count
                and self.robots_flown == other.robots_flown and self.nx == other.nx and self.ny == other.ny
                and self.robots_landed == other.robots_landed and self.batch_index == other.batch_index
                and bool(self.final) == bool(other.final)
                and np.array_equal(self.visits_per_cell, other.visits_per_cell))
