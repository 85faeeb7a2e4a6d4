"""The swarm simulator: the micro-continuous model of Section III-A.

* :mod:`swarm_sim.micro` -- :class:`MicroModel`: every robot simulated (eq. 2, the
  controller of Section II-C), vectorised over robots; numpy and numba backends,
  bit-identical; sharding and per-(sortie, run, shard) random streams.
* :mod:`swarm_sim.bench_micro` -- the micro model's benchmark (``python -m
  swarm_sim.bench_micro``), beside the paper's Table I.

A library; the ROS node (one per shard) wraps :meth:`MicroModel.run_sortie`.
"""

from .micro import (MicroModel, SortieResult, make_rng, shard_share, sortie_seed_sequence,
                    HAVE_NUMBA, BACKENDS, BOUNDARIES)

__all__ = ["MicroModel", "SortieResult", "make_rng", "shard_share", "sortie_seed_sequence",
           "HAVE_NUMBA", "BACKENDS", "BOUNDARIES"]
