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

Batched uploads (issue 12): a shard may send a sortie in several batches, ``batch_index``
0, 1, ... in order, the last with ``final``; a shard is complete once its final batch is
in (a single upload is batch 0 with ``final``). A repeated batch identical to the stored one
is a duplicate (ignored); a batch out of order or after a gap is refused naming
``batch_index``, one after the final naming ``final``, a different batch under a stored
index naming ``batch_index``, a ``robots_landed`` that decreases or exceeds the share naming
``robots_landed``. :meth:`UploadCollector.landed_cut` finds the first batch boundary at which
a fraction of the swarm has landed (the closed loop's early planning cut), and
:meth:`UploadCollector.total` sums any prefix of each shard's batches. A sortie stays open for
late batches after the next one is opened when ``open_sortie(..., keep_previous=True)``.

Rejections (field named in the reason): ``experiment_id`` unknown; ``sortie_index``
stale (an earlier sortie) or not broadcast yet; ``shard_count`` differs from the
hive's; ``shard_index`` out of range or a different upload for a shard that already
uploaded; ``nx``/``ny`` differ from the layout; ``visits_per_cell`` of the wrong
length, negative, NaN or infinite; ``robots_flown`` differs from the shard's share
(when the collector knows the robot count); ``flown_by`` neither the share's own shard
nor a shard the share was assigned to (:meth:`UploadCollector.assign`, the
``reassign`` shard-loss policy); ``robots_landed`` (robots back, not failed, issue 12)
outside ``0..robots_flown`` or fewer than an earlier batch's.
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
    uploads: dict = field(default_factory=dict)   # shard_index -> Upload: its batches so far combined
    batches: dict = field(default_factory=dict)   # shard_index -> [Upload, ...] in batch order
    closed: bool = False
    assignees: dict = field(default_factory=dict)  # share index -> shards it was assigned to (reassign)


def combine_batches(batches: list) -> Upload:
    """One shard's batches as one upload: the visits summed in batch order, the last batch's
    ``robots_landed``, ``batch_index``, ``final`` and times. A single batch is returned as is."""
    if len(batches) == 1:
        return batches[0]
    last = batches[-1]
    v = batches[0].visits_per_cell
    for b in batches[1:]:
        v = v + b.visits_per_cell
    v.setflags(write=False)
    return Upload(last.experiment_id, last.sortie_index, last.shard_index, last.shard_count, last.robots_flown,
                  last.nx, last.ny, v, last.simulated_time, last.wall_time, last.robots_landed, last.batch_index,
                  last.final, last.flown_by)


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

    def open_sortie(self, sortie_index: int, *, robot_count: int | None = None, steps: int | None = None,
                    keep_previous: bool = False) -> None:
        """Start collecting sortie ``sortie_index``; it must exceed every earlier one.
        ``steps`` (time steps of the sortie), when given, bounds each upload's total visits
        by ``robots_flown * steps`` (a robot starts at most one visit per step).
        The previous sortie is closed unless ``keep_previous`` (it still takes late batches)."""
        j = int(sortie_index)
        if j < 1:
            raise ValueError(f"sortie_index: must be >= 1, got {sortie_index}")
        if self._sorties and j <= max(self._sorties):
            raise ValueError(f"sortie_index: {j} is not after the last opened sortie {max(self._sorties)}")
        if self._current is not None and not keep_previous:
            self._current.closed = True
        if robot_count is not None:
            self.robot_count = int(robot_count)
        if steps is not None:
            self.steps = int(steps)
        self._current = _Sortie(j)
        self._sorties[j] = self._current

    def assign(self, share_index: int, assigned_to: int, sortie_index: int | None = None) -> None:
        """Let shard ``assigned_to`` upload share ``share_index`` of a sortie (default: the
        current one) with ``flown_by = assigned_to`` (the share's own shard may still upload
        it too). ``ValueError`` for an index outside ``0..K-1`` or a sortie never opened."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        for name, v in (("share_index", share_index), ("assigned_to", assigned_to)):
            if not 0 <= int(v) < self.shard_count:
                raise ValueError(f"{name}: {v} outside 0..{self.shard_count - 1}")
        if j not in self._sorties:
            raise ValueError(f"sortie_index: sortie {j} was never opened")
        self._sorties[j].assignees.setdefault(int(share_index), set()).add(int(assigned_to))

    def assignees(self, share_index: int, sortie_index: int | None = None) -> set:
        """Shards that share ``share_index`` of a sortie (default: the current one) was assigned to."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        s = self._sorties.get(j)
        return set() if s is None else set(s.assignees.get(int(share_index), ()))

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
        flier = up.flier
        if flier != k and flier not in sortie.assignees.get(k, ()):
            who = sorted(sortie.assignees.get(k, ()))
            raise UploadRejected("flown_by", f"shard {flier} was not assigned share {k} of sortie {j} (share {k} is "
                                             f"flown by shard {k}" + (f" or {who}" if who else "") + ")")
        got = sortie.batches.get(k, [])
        i = int(up.batch_index)
        if i < len(got) and got[i].same_content(up):
            return DUPLICATE
        if sortie.closed:
            raise UploadRejected("sortie_index", f"stale: sortie {j} is closed (current sortie {self.sortie_index})")
        if i < len(got):
            if i == 0 and len(got) == 1 and got[0].final and up.final:
                raise UploadRejected("shard_index", f"shard {k} already uploaded different visits for sortie {j}")
            raise UploadRejected("batch_index", f"shard {k} already sent a different batch {i} of sortie {j}")
        if got and got[-1].final:
            raise UploadRejected("final", f"shard {k} already sent its final batch ({len(got) - 1}) of sortie {j}; "
                                          f"batch {i} comes after it")
        if i != len(got):
            raise UploadRejected("batch_index", f"batch {i} of shard {k} for sortie {j} is out of order: expected "
                                                f"batch {len(got)} (batches come in order, without gaps)")
        if self.robot_count is not None:
            share = shard_share(self.robot_count, k, self.shard_count)
            if int(up.robots_flown) != share:
                raise UploadRejected("robots_flown", f"shard {k} should fly {share} of {self.robot_count} robots, "
                                                     f"upload says {up.robots_flown}")
        if not 0 <= int(up.robots_landed) <= int(up.robots_flown):
            raise UploadRejected("robots_landed", f"{up.robots_landed} robots back of {up.robots_flown} flown "
                                                  f"(must be 0..robots_flown)")
        if got and int(up.robots_landed) < int(got[-1].robots_landed):
            raise UploadRejected("robots_landed", f"{up.robots_landed} is fewer than the {got[-1].robots_landed} "
                                                  f"landed by batch {len(got) - 1} (the count is cumulative)")
        if self.steps is not None:
            total = float(np.sum(up.visits_per_cell)) + sum(float(np.sum(b.visits_per_cell)) for b in got)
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
                        float(up.wall_time), int(up.robots_landed), int(up.batch_index), bool(up.final),
                        None if up.flier == int(up.shard_index) else up.flier)
        sortie = self._sorties[stored.sortie_index]
        batches = sortie.batches.setdefault(stored.shard_index, [])
        batches.append(stored)
        sortie.uploads[stored.shard_index] = combine_batches(batches)
        return ACCEPTED

    # ---------------------------------------------------------------------------------
    def uploads(self, sortie_index: int | None = None) -> dict:
        """``{shard_index: Upload}`` received for a sortie (default: the current one), each
        shard's batches so far combined (:func:`combine_batches`)."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        s = self._sorties.get(j)
        return {} if s is None else dict(s.uploads)

    def batches(self, sortie_index: int, shard_index: int) -> list:
        """The batches of shard ``shard_index`` for sortie ``sortie_index`` received so far, in order."""
        s = self._sorties.get(int(sortie_index))
        return [] if s is None else list(s.batches.get(int(shard_index), []))

    def missing_shards(self, sortie_index: int | None = None) -> list:
        """Shard indices whose final upload of the sortie is not in (default: the current one)."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        got = self.uploads(j)
        return [k for k in range(self.shard_count) if k not in got or not got[k].final]

    def is_complete(self, sortie_index: int) -> bool:
        """True when every shard's final upload of sortie ``sortie_index`` is in."""
        return int(sortie_index) in self._sorties and not self.missing_shards(sortie_index)

    def is_closed(self, sortie_index: int) -> bool:
        s = self._sorties.get(int(sortie_index))
        return s is not None and s.closed

    @property
    def complete(self) -> bool:
        """True when every shard's final upload of the current sortie is in."""
        return self._current is not None and not self.missing_shards()

    def received_cut(self, sortie_index: int) -> dict:
        """``{shard: index of its last batch received}`` (-1: none yet) -- every batch in so far."""
        s = self._sorties[int(sortie_index)]
        return {k: len(s.batches.get(k, [])) - 1 for k in range(self.shard_count)}

    def landed_cut(self, sortie_index: int, fraction: float) -> dict | None:
        """The closed loop's planning cut: the first batch boundary ``b`` (0, 1, ...) at which
        the shards' ``robots_landed`` add up to at least ``fraction * robot_count``, as
        ``{shard: last batch index in the cut}`` (``b``, or the shard's final index when that is
        earlier); None while some shard's batch ``b`` is not in yet or no boundary reaches the
        fraction before the finals. Depends only on the batches' contents, never on when they
        arrived."""
        s = self._sorties[int(sortie_index)]
        need = float(fraction) * float(self.robot_count)
        b = 0
        while True:
            cut, landed, all_final = {}, 0, True
            for k in range(self.shard_count):
                got = s.batches.get(k, [])
                if got and got[-1].final and len(got) - 1 <= b:
                    idx = len(got) - 1
                elif len(got) > b:
                    idx, all_final = b, False
                else:
                    return None                     # batch b of shard k is not in yet
                cut[k] = idx
                landed += int(got[idx].robots_landed)
            if landed >= need:
                return cut
            if all_final:
                return None                         # never reached before the finals
            b += 1

    def total(self, sortie_index: int | None = None, cut: dict | None = None) -> np.ndarray:
        """Sum over shards (in shard order) of the sortie's visit maps: every batch (each shard's
        final one must be in), or with ``cut`` (``{shard: last batch index}``, -1 = none) the
        batches ``0 .. cut[k]`` of each shard."""
        j = self.sortie_index if sortie_index is None else int(sortie_index)
        if j not in self._sorties:
            raise KeyError(f"sortie {j} was never opened")
        s = self._sorties[j]
        if cut is None:
            missing = self.missing_shards(j)
            if missing:
                raise RuntimeError(f"sortie {j}: shard(s) {missing} have not uploaded")
        total = np.zeros(self.num_cells)
        for k in range(self.shard_count):
            if cut is None:
                total = total + s.uploads[k].visits_per_cell
            elif cut.get(k, -1) >= 0:
                total = total + combine_batches(s.batches[k][:cut[k] + 1]).visits_per_cell
        return total

    def close(self, sortie_index: int) -> None:
        """Sortie ``sortie_index`` accepts no further uploads."""
        self._sorties[int(sortie_index)].closed = True

    def close_sortie(self) -> np.ndarray:
        """The current sortie's total; the sortie accepts no further uploads."""
        total = self.total()
        self._current.closed = True
        return total
