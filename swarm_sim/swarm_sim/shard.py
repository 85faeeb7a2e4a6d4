"""One simulator shard of the swarm, without ROS: which broadcasts it flies, and the flight.

A shard knows what a real share of the swarm would: the field layout, the broadcast
parameters of each sortie, and its own environment (the wind, which the hive never
sees). :meth:`Shard.decide` validates a broadcast against the layout
(:class:`bee_agent.broadcast.BroadcastTracker`: it follows one experiment and flies
each sortie index once, in order); :meth:`Shard.fly` simulates the shard's share
:func:`bee_agent.shares.shard_share` ``(N, k, K)`` of the ``N`` robots with the micro
model (eq. 2, :class:`swarm_sim.micro.MicroModel`) from the random stream
``(seed, sortie_index, run 0, shard k)`` and returns the upload
(:class:`bee_agent.upload.Upload`).

Robot failures and the battery (issue 12) come with the broadcast (``failure_rate``,
``battery``/``battery_*``; the shard flies what the hive broadcasts, as it flies its motion
parameters): the micro model's failure test and energy-limited return
(:mod:`swarm_sim.micro`). The upload's ``robots_landed`` counts the share's robots that came
back, i.e. did not fail (``n - n_failed``: landed early on low energy, or still out at
``t_s`` and uploading then); its visits are the visits made, as before. A battery
broadcast to a shard configured with ``backend="numba"`` is refused (field ``battery``: the
battery runs on the numpy backend only); with the battery the live-view hook is not used
(the model's chunked loop does not run the battery).

``swarm_sim_node`` wraps one shard for DDS; ``pollinate.inprocess`` runs ``K`` of them
in one process. Both fly a sortie identically.
"""

from __future__ import annotations

import time

from bee_agent.broadcast import BroadcastRejected, BroadcastTracker
from bee_agent.params import SortieParams
from bee_agent.shares import shard_share
from bee_agent.upload import Upload

from .micro import BACKENDS, BOUNDARIES, MicroModel


def check_shard_settings(*, shard_index: int, shard_count: int, backend: str, boundary: str) -> None:
    """``ValueError`` naming the setting unless ``0 <= shard_index < shard_count`` and the
    backend and boundary are known."""
    if int(shard_count) < 1 or not 0 <= int(shard_index) < int(shard_count):
        raise ValueError(f"shard_index: {shard_index} outside 0..{int(shard_count) - 1} (shard_count={shard_count})")
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary: expected one of {', '.join(BOUNDARIES)}, got {boundary!r}")


class Shard:
    """Shard ``shard_index`` of ``shard_count`` on ``layout`` (see the module docstring)."""

    def __init__(self, layout, *, shard_index: int = 0, shard_count: int = 1, wind=(0.0, 0.0),
                 backend: str = "auto", boundary: str = "unbounded", experiment_id: str = ""):
        check_shard_settings(shard_index=shard_index, shard_count=shard_count, backend=backend, boundary=boundary)
        shard_index, shard_count = int(shard_index), int(shard_count)
        self.layout = layout
        self.shard_index = shard_index
        self.shard_count = shard_count
        self.wind = (float(wind[0]), float(wind[1]))
        self.backend = backend
        self.boundary = boundary
        self.tracker = BroadcastTracker(layout, shard_index=shard_index, shard_count=shard_count,
                                        experiment_id=experiment_id)
        self._models: dict = {}

    def share(self, robot_count: int) -> int:
        """Robots this shard flies of a swarm of ``robot_count``."""
        return shard_share(robot_count, self.shard_index, self.shard_count)

    def decide(self, broadcast):
        """``("fly", params)`` for a new sortie to fly, ``("ignore", reason)`` for a duplicate
        or stale one; raises :class:`bee_agent.broadcast.BroadcastRejected` (naming the field)
        for an invalid or foreign one. State changes only on ``"fly"``."""
        if getattr(broadcast, "battery", False) and self.backend == "numba":
            raise BroadcastRejected("battery", "this shard runs the numba backend; the battery (energy-limited "
                                               "return) flies on the numpy backend only (backend auto or numpy)")
        return self.tracker.decide(broadcast)

    def model(self, broadcast) -> MicroModel:
        """The micro model for the broadcast's ``k_fly``, ``t_s``, ``dt``, failure rate and battery
        (kept while they stay)."""
        battery = broadcast.battery_spec() if hasattr(broadcast, "battery_spec") else None
        failure_rate = float(getattr(broadcast, "failure_rate", 0.0))
        key = (broadcast.k_fly, broadcast.sortie_duration, broadcast.time_step, failure_rate, battery)
        model = self._models.get(key)
        if model is None:
            model = MicroModel(self.layout, k_fly=broadcast.k_fly, sortie_duration=broadcast.sortie_duration,
                               dt=broadcast.time_step, wind=self.wind, boundary=self.boundary, backend=self.backend,
                               failure_rate=failure_rate, battery=battery)
            self._models = {key: model}
        return model

    def fly(self, broadcast, params, progress=None) -> Upload:
        """Simulate this shard's robots for ``broadcast`` (with its validated ``params``);
        ``progress``: the live-view hook of :meth:`MicroModel.simulate` (changes no result)."""
        t0 = time.monotonic()
        model = self.model(broadcast)
        if model.battery is not None:
            progress = None                 # (the live view's chunked loop does not run the battery)
        res = model.simulate(params, broadcast.robot_count, seed=broadcast.seed,
                             sortie_index=broadcast.sortie_index, run_index=0, shard_index=self.shard_index,
                             shard_count=self.shard_count, progress=progress)
        return Upload(experiment_id=broadcast.experiment_id, sortie_index=int(broadcast.sortie_index),
                      shard_index=self.shard_index, shard_count=self.shard_count,
                      robots_flown=self.share(broadcast.robot_count), nx=self.layout.nx, ny=self.layout.ny,
                      visits_per_cell=res.visits, simulated_time=model.steps * model.dt,
                      wall_time=time.monotonic() - t0, robots_landed=int(res.n_robots - res.n_failed),
                      batch_index=0, final=True)

    def warm_up(self) -> None:
        """Load/compile the micro model's kernels (a one-robot, one-step sortie) before the
        first broadcast. Uses no random stream of any experiment, so it changes no result."""
        q = self.layout.num_rows
        model = MicroModel(self.layout, k_fly=0.2, sortie_duration=0.05, dt=0.05, wind=self.wind,
                           boundary=self.boundary, backend=self.backend)
        model.simulate(SortieParams(1.0, 1.0, [0.5] * q, 0.0, 0.0, 1), 1, seed=0, steps=1)



    def set_wind(self, wind) -> None:
        """Fly the next sortie in ``wind`` (ft/s; a sortie in flight keeps its own)."""
        self.wind = (float(wind[0]), float(wind[1]))
        self._models = {}
