"""Flying a lost shard's share elsewhere (``on_shard_loss`` ``reassign``; pure, no ROS).

A sortie's robots are split into ``K`` shares (:mod:`bee_agent.shares`); share ``k`` is
normally flown by shard ``k`` from the random stream ``(seed, sortie_index, run 0,
share k)``. When shard ``k`` is lost mid-sortie (its heartbeat stopped, its upload
missing) the hive may hand share ``k`` of that sortie to a live shard ``a``: an
:class:`Assignment` (the ROS-free form of ``bee_interfaces/ShareAssignment``). Shard ``a``
then flies share ``k`` *with share k's own stream* after its own share and uploads it as
a separate upload with ``shard_index = k`` and ``flown_by = a``: the upload is the one
shard ``k`` would have sent, so the sortie's total, and the experiment's result, are
those of a healthy run.

:func:`choose_assignee` is the hive's deterministic choice of ``a``: among the live
shards, the one with the fewest extra shares in this sortie, the lowest index on a tie.
:func:`check_assignment` validates one against the shard count (``MessageRejected``
naming the field).
"""

from __future__ import annotations

from dataclasses import dataclass

from .broadcast import MessageRejected

#: ``on_shard_loss`` values: ``fail`` the sortie naming the lost shard (the default), or
#: ``reassign`` its share to a live shard.
SHARD_LOSS_POLICIES = ("fail", "reassign")


class AssignmentRejected(MessageRejected):
    """An assignment a shard refuses; ``field`` is the message field at fault."""


@dataclass(frozen=True)
class Assignment:
    """Share ``share_index`` of sortie ``sortie_index`` is flown by shard ``assigned_to``."""

    experiment_id: str
    sortie_index: int
    share_index: int
    assigned_to: int
    shard_count: int


def check_policy(value) -> str:
    """``value`` if it is one of :data:`SHARD_LOSS_POLICIES`, else ``ValueError`` naming
    ``on_shard_loss``."""
    if value not in SHARD_LOSS_POLICIES:
        raise ValueError(f"on_shard_loss: expected one of {', '.join(SHARD_LOSS_POLICIES)}, got {value!r}")
    return value


def check_assignment(a: Assignment, shard_count: int) -> Assignment:
    """``a`` when it fits a swarm of ``shard_count`` shards; :class:`AssignmentRejected`
    naming the field otherwise (an empty experiment id, a sortie index < 1, a share or
    assignee outside ``0..K-1``, a share assigned to its own shard, another ``K``)."""
    kk = int(shard_count)
    if not str(a.experiment_id):
        raise AssignmentRejected("experiment_id", "empty")
    if int(a.shard_count) != kk:
        raise AssignmentRejected("shard_count", f"assignment says {a.shard_count} shards, this swarm has {kk}")
    if int(a.sortie_index) < 1:
        raise AssignmentRejected("sortie_index", f"must be >= 1, got {a.sortie_index}")
    for name in ("share_index", "assigned_to"):
        v = int(getattr(a, name))
        if not 0 <= v < kk:
            raise AssignmentRejected(name, f"{v} outside 0..{kk - 1}")
    if int(a.share_index) == int(a.assigned_to):
        raise AssignmentRejected("assigned_to", f"share {a.share_index} is its own shard's; nothing to reassign")
    return a


def choose_assignee(live, extra_shares: dict | None = None):
    """The shard that flies a lost share: of the ``live`` shard indices, the one with the
    fewest extra shares already assigned to it in this sortie (``extra_shares``: shard ->
    count), the lowest index on a tie; None when no shard is live."""
    extra = extra_shares or {}
    live = sorted({int(k) for k in live})
    if not live:
        return None
    return min(live, key=lambda k: (extra.get(k, 0), k))
