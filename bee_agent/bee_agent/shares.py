"""How a swarm of ``N`` robots is split into shares, one per simulator shard.

The hive broadcasts one sortie to ``K`` shards; shard ``k`` flies share ``k``:
:func:`shard_share` robots drawn from the random stream ``(seed, sortie_index,
run 0, shard k)`` (see :func:`swarm_sim.micro.sortie_seed_sequence`). So a share's
upload depends only on the broadcast and ``k``, never on which process flies it; the
shares sum to ``N``. The hive checks each upload's ``robots_flown`` against the same
rule.
"""

from __future__ import annotations


def shard_share(n_robots: int, shard_index: int, shard_count: int) -> int:
    """Robots of share ``k`` of ``K``: ``N // K + (k < N % K)`` (the first ``N mod K``
    shares fly one robot more; they sum to ``N``). ``ValueError`` for ``K < 1``,
    ``k`` outside ``0..K-1`` or ``N < 0``."""
    n, k, kk = int(n_robots), int(shard_index), int(shard_count)
    if kk < 1 or not 0 <= k < kk:
        raise ValueError(f"shard {k} of {kk}: need shard_count >= 1 and 0 <= shard_index < shard_count")
    if n < 0:
        raise ValueError(f"n_robots must be >= 0, got {n}")
    return n // kk + (1 if k < n % kk else 0)
