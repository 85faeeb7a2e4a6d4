"""Collecting the swarm's per-shard uploads of one sortie (pure, no ROS).

The hive broadcasts sortie ``j`` to ``K`` simulator shards; each shard ``k`` answers
with one upload (a ``bee_interfaces/VisitUpload``): its per-cell visit counts for the
robots it simulated. :class:`UploadCollector` gathers them for the hive node:

* ``open_sortie(j)`` starts collecting sortie ``j`` (sorties are strictly increasing);
* ``offer(upload)`` validates one upload and stores it. It returns ``"accepted"`` or
  ``"duplicate"`` (an upload identical to one already stored -- DDS may redeliver,
  a shard may resend: idempotent, nothing changes), and raises :class:`UploadRejected`
  naming the offending message field otherwise; a rejected upload changes no state;
* ``missing_shards()`` lists the shards still to upload, ``complete`` says none is;
* ``total()`` sums the shards' visit maps (shard order, so the sum is deterministic
  whatever order the uploads arrived in);
* ``close_sortie()`` returns that total and freezes the sortie: later uploads for it
  are stale (an identical late duplicate is still harmless and reported as such).

Rejections (field named in the reason): ``experiment_id`` unknown; ``sortie_index``
stale (an earlier sortie) or not broadcast yet; ``shard_count`` differs from the
hive's; ``shard_index`` out of range or a different upload for a shard that already
uploaded; ``nx``/``ny`` differ from the layout; ``visits_per_cell`` of the wrong
length, negative, NaN or infinite; ``robots_flown`` differs from the shard's share
(when the collector knows the robot count); ``robots_landed`` (robots back, not failed,
issue 12) exceeds ``robots_flown``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bee_agent.broadcast import MessageRejected
from bee_agent.checks import finite_number, visit_map
from bee_agent.shares import shard_share
from bee_agent.upload import Upload

ACCEPTED = "accepted"
DUPLICATE = "duplicate"


class UploadRejected(MessageRejected):
    """An upload the hive refuses; ``field`` is the message field at fault."""


@dataclass
class _Sortie:
    index: int
    uploads: dict = field(default_factory=dict)   # shard_index -> Upload
    closed: bool = False


class UploadCollector:
    """Per-sortie, per-shard collection and validation of uploads (see module doc).

    Parameters
    ----------
    experiment_id : str
        Only uploads echoing this id are accepted.
    nx, ny : int
        Grid of the field layout; ``visits_per_cell`` must have ``nx*ny`` entries.
    shard_count : int
        ``K``; every upload must echo it and carry ``0 <= shard_index < K``.
    robot_count : int or None
        ``N`` of the current experiment; when given, ``robots_flown`` must equal the
        shard's share. ``open_sortie`` may change it (a per-sortie robot count).
    """

    def __init__(self, *, experiment_id: str, nx: int, ny: int, shard_count: int, robot_count: int | None = None):
        if int(shard_count) < 1:
            raise ValueError(f"shard_count: must be >= 1, got {shard_count}")
        self.experiment_id = str(experiment_id)
        self.nx = int(nx)
        self.ny = int(ny)
        self.shard_count = int(shard_count)
        self.robot_count = None if robot_count is None else int(robot_count)
        self.steps = None          # time steps of the current sortie (plausibility bound), see open_sortie
        self._sorties: dict[int, _Sortie] = {}
        self._current: _Sortie | None = None
        self.rejected = 0          # number of uploads refused so far (for the log/status)
        self.duplicates = 0        # number of identical re-deliveries ignored

    # ---------------------------------------------------------------------------------
    @property
    def num_cells(self) -> int:
        return self.nx * self.ny

    @property
    def sortie_index(self) -> int:
        """Index of the sortie being collected (0 before the first)."""
        return 0 if self._current is None else self._current.index

    def open_sortie(self, sortie_index: int, *, robot_count: int | None = None, steps: int | None = None) -> None:
        """Start collecting sortie ``sortie_index``; it must exceed every earlier one.
        ``steps`` (time steps of the sortie), when given, bounds each upload's total visits
        by ``robots_flown * steps`` (a robot starts at most one visit per step)."""
        j = int(sortie_index)
        if j < 1:
            raise ValueError(f"sortie_index: must be >= 1, got {sortie_index}")
        if self._sorties and j <= max(self._sorties):
            raise ValueError(f"sortie_index: {j} is not after the last opened sortie {max(self._sorties)}")
        if self._current is not None:
            self._current.closed = True
        if robot_count is not None:
            self.robot_count = int(robot_count)
        if steps is not None:
            self.steps = int(steps)
        self._current = _Sortie(j)
        self._sorties[j] = self._current

    # ---------------------------------------------------------------------------------
    def validate(self, up: Upload) -> str | None:
        """Check ``up`` without storing it: ``None`` when it would be accepted,
        ``"duplicate"`` for an identical re-delivery; raises :class:`UploadRejected`."""
        if up.experiment_id != self.experiment_id:
            raise UploadRejected("experiment_id", f"unknown experiment {up.experiment_id!r} "
                                                  f"(this hive runs {self.experiment_id!r})")
        j = int(up.sortie_index)
        if self._current is None or j > self._current.index:
            raise UploadRejected("sortie_index", f"sortie {j} was not broadcast yet "
                                                 f"(current sortie {self.sortie_index})")
        if int(up.shard_count) != self.shard_count:
            raise UploadRejected("shard_count", f"upload says {up.shard_count} shards, the hive runs {self.shard_count}")
        k = int(up.shard_index)
        if not 0 <= k < self.shard_count:
            raise UploadRejected("shard_index", f"{k} outside 0..{self.shard_count - 1}")
        if int(up.nx) != self.nx:
            raise UploadRejected("nx", f"upload grid has nx={up.nx}, the field has nx={self.nx}")
        if int(up.ny) != self.ny:
            raise UploadRejected("ny", f"upload grid has ny={up.ny}, the field has ny={self.ny}")
        visit_map(up.visits_per_cell, self.num_cells, "visits_per_cell", error=UploadRejected)
        for name in ("simulated_time", "wall_time"):
            finite_number(getattr(up, name), name, nonneg=True, error=UploadRejected)
        sortie = self._sorties.get(j)
        if sortie is None:
            raise UploadRejected("sortie_index", f"sortie {j} was never broadcast by this hive")
        prev = sortie.uploads.get(k)
        if prev is not None and prev.same_content(up):
            return DUPLICATE
        if sortie.closed:
            raise UploadRejected("sortie_index", f"stale: sortie {j} is closed (current sortie {self.sortie_index})")
        if prev is not None:
            raise UploadRejected("shard_index", f"shard {k} already uploaded different visits for sortie {j}")
        if self.robot_count is not None:
            share = shard_share(self.robot_count, k, self.shard_count)
            if int(up.robots_flown) != share:
                raise UploadRejected("robots_flown", f"shard {k} should fly {share} of {self.robot_count} robots, "
                                                     f"upload says {up.robots_flown}")
        if not 0 <= int(up.robots_landed) <= int(up.robots_flown):
            raise UploadRejected("robots_landed", f"{up.robots_landed} robots back of {up.robots_flown} flown "
                                                  f"(must be 0..robots_flown)")
        if self.steps is not None:
            total = float(np.sum(up.visits_per_cell))
            if total > int(up.robots_flown) * self.steps:
                raise UploadRejected("visits_per_cell", f"{total:.0f} visits from {up.robots_flown} robots in "
                                                        f"{self.steps} steps is impossible (at most one visit per "
                                                        f"robot and step)")
        return None

    def offer(self, up: Upload) -> str:
        """Validate and store ``up``; returns ``"accepted"`` or ``"duplicate"``.

        Raises :class:`UploadRejected` (and changes nothing) for a bad upload."""
        try:
            verdict = self.validate(up)
        except UploadRejected:
            self.rejected += 1
            raise
        if verdict == DUPLICATE:
            self.duplicates += 1
            return DUPLICATE
        v = np.array(up.visits_per_cell, dtype=float).reshape(-1)
        v.setflags(write=False)
        stored = Upload(up.experiment_id, int(up.sortie_index), int(up.shard_index), int(up.shard_count),
                        int(up.robots_flown), int(up.nx), int(up.ny), v, float(up.simulated_time),
                        float(up.wall_time), int(up.robots_landed), int(up.batch_index), bool(up.final))
        self._sorties[stored.sortie_index].uploads[stored.shard_index] = stored
        return ACCEPTED

    # ---------------------------------------------------------------------------------
    def uploads(self, sortie_index: int | None = None) -> dict:
        """``{shard_index: Upload}`` received for a sortie (default: the current one)."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        s = self._sorties.get(j)
        return {} if s is None else dict(s.uploads)

    def missing_shards(self, sortie_index: int | None = None) -> list:
        """Shard indices that have not uploaded the sortie (default: the current one)."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        got = self.uploads(j)
        return [k for k in range(self.shard_count) if k not in got]

    @property
    def complete(self) -> bool:
        """True when every shard uploaded the current sortie."""
        return self._current is not None and not self.missing_shards()

    def total(self, sortie_index: int | None = None) -> np.ndarray:
        """Sum over shards (in shard order) of the sortie's visit maps."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        if j not in self._sorties:
            raise KeyError(f"sortie {j} was never opened")
        missing = self.missing_shards(j)
        if missing:
            raise RuntimeError(f"sortie {j}: shard(s) {missing} have not uploaded")
        total = np.zeros(self.num_cells)
        ups = self._sorties[j].uploads
        for k in range(self.shard_count):
            total = total + ups[k].visits_per_cell
        return total

    def close_sortie(self) -> np.ndarray:
        """The current sortie's total; the sortie accepts no further uploads."""
        total = self.total()
        self._current.closed = True
        return total
