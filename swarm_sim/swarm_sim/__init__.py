"""The swarm simulator: the micro-continuous model of Section III-A.

* :mod:`swarm_sim.micro` -- :class:`MicroModel`: every robot simulated (eq. 2, the
  controller of Section II-C), vectorised over robots; numpy and numba backends,
  bit-identical; per-(sortie, run, shard) random streams.
* :mod:`swarm_sim.shard` -- :class:`Shard`: one share of the swarm without ROS (which
  broadcasts it flies, the flight, the upload).
* :mod:`swarm_sim.bench_micro` -- the micro model's benchmark (``python -m
  swarm_sim.bench_micro``), beside the paper's Table I.
* :mod:`swarm_sim.node` -- ``swarm_sim_node``: a :class:`Shard` on DDS.
"""

from .micro import BACKENDS, BOUNDARIES, HAVE_NUMBA, MicroModel, SortieResult, make_rng, sortie_seed_sequence

__all__ = ["MicroModel", "SortieResult", "make_rng", "sortie_seed_sequence", "HAVE_NUMBA", "BACKENDS", "BOUNDARIES"]
