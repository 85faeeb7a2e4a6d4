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

Shard loss (the hive's ``on_shard_loss`` ``reassign``): :meth:`Shard.decide_assignment`
says what to do with a :class:`bee_agent.assignment.Assignment` -- fly share ``k`` of the
sortie it flies now (``("fly", k)``), hold it until that sortie's broadcast arrives
(``("hold", reason)``: :meth:`Shard.take_held` hands it over then), or ignore it (another
shard's, already flown, stale). ``Shard.fly(..., share_index=k)`` flies share ``k`` from
share ``k``'s own stream ``(seed, sortie_index, run 0, shard k)`` and returns the upload
with ``shard_index = k``, ``flown_by`` = this shard: bit-identical to shard ``k``'s.

Batched uploads (issue 12): :meth:`Shard.fly_batches` flies the same sortie and returns
(and hands to ``on_batch`` as soon as each is ready) a list of uploads: with the broadcast's
``upload_period`` > 0, one batch every ``upload_period`` s of simulated time while the sortie
runs (batch ``b``: the visits of the robots that landed since batch ``b - 1``, and the robots
landed so far, :meth:`swarm_sim.micro.MicroModel.simulate`'s landing hook), then the final
batch with every visit not sent yet (robots still out, failed or lost) and ``final`` true.
Their visits add up to the single upload exactly (the final batch is what the robots that did
not fail recorded, less what the earlier batches sent). With ``upload_period`` 0 it is one upload
(batch 0, final), :meth:`Shard.fly`. Without a battery no robot lands, so a shard sends only
the final batch (the option is allowed and changes nothing then).

Robot failures and the battery (issue 12) come with the broadcast (``failure_rate``,
``battery``/``battery_*``; the shard flies what the hive broadcasts, as it flies its motion
parameters): the micro model's failure test and energy-limited return
(:mod:`swarm_sim.micro`). The upload's ``robots_landed`` counts the share's robots that came
back, i.e. did not fail (``n - n_failed``: landed early on low energy, or still out at
``t_s`` and uploading then) at the final batch (at an earlier batch: the robots landed so
far); its visits are those the robots that did not fail recorded (``recorded_visits``: a
failed robot's visits happened, but never reach the hive; without failures the visits made,
as before). A battery
broadcast to a shard configured with ``backend="numba"`` is refused (field ``battery``: the
battery runs on the numpy backend only); with the battery the live-view hook is not used
(the model's chunked loop does not run the battery).

``swarm_sim_node`` wraps one shard for DDS; ``pollinate.inprocess`` runs ``K`` of them
in one process. Both fly a sortie identically.
"""

from __future__ import annotations

import time

import numpy as np

from bee_agent.assignment import AssignmentRejected, check_assignment
from bee_agent.broadcast import FLY, IGNORE, BroadcastRejected, BroadcastTracker
from bee_agent.checks import upload_period_steps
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
        self._params = None                # the validated parameters of the sortie flown last
        self._held: set = set()            # (experiment_id, sortie, share) assigned before its broadcast came
        self._assigned: set = set()        # (sortie, share) extra shares accepted to fly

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
        verdict, detail = self.tracker.decide(broadcast)
        if verdict == FLY:
            self._params = detail
        return verdict, detail

    def decide_assignment(self, a):
        """What to do with assignment ``a`` (see the module docstring): ``("fly", share)`` when
        this shard is to fly share ``a.share_index`` of the sortie it flew last (then fly it
        with ``fly(self.tracker.last, params, share_index=share)``), ``("hold", reason)`` when
        that sortie's broadcast has not come yet, ``("ignore", reason)`` for another shard's,
        a repeated or a stale one. Raises :class:`bee_agent.assignment.AssignmentRejected`
        naming the field for an invalid or foreign one; changes state only on fly/hold."""
        check_assignment(a, self.shard_count)
        if int(a.assigned_to) != self.shard_index:
            return IGNORE, f"assigned_to: share {a.share_index} of sortie {a.sortie_index} goes to shard {a.assigned_to}"
        t = self.tracker
        if t.experiment_id and a.experiment_id != t.experiment_id:
            raise AssignmentRejected("experiment_id", f"{a.experiment_id!r} is not the followed experiment "
                                                      f"{t.experiment_id!r}")
        j, k = int(a.sortie_index), int(a.share_index)
        if (j, k) in self._assigned:
            return IGNORE, f"sortie_index: share {k} of sortie {j} already flown here (duplicate)"
        if j < t.last_sortie or (j == t.last_sortie and t.last is None):
            return IGNORE, f"sortie_index: stale assignment of sortie {j} (last flown {t.last_sortie})"
        if j > t.last_sortie:
            self._held.add((a.experiment_id, j, k))
            return "hold", f"share {k} of sortie {j}: held until sortie {j}'s broadcast arrives"
        self._assigned.add((j, k))
        return FLY, k

    def take_held(self) -> list:
        """The shares assigned to this shard for the sortie it flew last, which came before
        that sortie's broadcast (each handed over once, in share order); drops older ones."""
        t = self.tracker
        ready = sorted(k for e, j, k in self._held if j == t.last_sortie and e == t.experiment_id
                       and (j, k) not in self._assigned)
        self._held = {h for h in self._held if h[1] > t.last_sortie}
        self._assigned.update((t.last_sortie, k) for k in ready)
        return ready

    @property
    def last_params(self):
        """The validated parameters of the sortie flown last (None before the first)."""
        return self._params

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

    def fly(self, broadcast, params, progress=None, share_index: int | None = None) -> Upload:
        """Simulate share ``share_index`` (default: this shard's own) of the robots for
        ``broadcast`` (with its validated ``params``) from that share's own stream and return
        its one upload (``upload_period`` must be 0; else :meth:`fly_batches`); the upload has
        ``shard_index`` = the share and ``flown_by`` = this shard. ``progress``: the live-view
        hook of :meth:`MicroModel.simulate` (changes no result)."""
        if getattr(broadcast, "upload_period", 0.0):
            raise ValueError("upload_period: this broadcast asks for batched uploads; use Shard.fly_batches")
        return self.fly_batches(broadcast, params, progress=progress, share_index=share_index)[0]

    def fly_batches(self, broadcast, params, *, on_batch=None, progress=None, share_index: int | None = None) -> list:
        """Fly the sortie (share ``share_index``, default this shard's own, from that share's own
        stream) and return its uploads in order (module docstring); ``on_batch(upload)`` is
        called with each as soon as it is ready (the last one after the flight).
        ``progress``: the live-view hook (ignored with a battery); neither changes a result."""
        share_k = self.shard_index if share_index is None else int(share_index)
        if not 0 <= share_k < self.shard_count:
            raise ValueError(f"share_index: {share_k} outside 0..{self.shard_count - 1}")
        t0 = time.monotonic()
        model = self.model(broadcast)
        every = upload_period_steps(getattr(broadcast, "upload_period", 0.0), broadcast.time_step)
        share = shard_share(broadcast.robot_count, share_k, self.shard_count)
        batches: list = []

        def upload(visits, *, simulated_time, landed, final):
            up = Upload(experiment_id=broadcast.experiment_id, sortie_index=int(broadcast.sortie_index),
                        shard_index=share_k, shard_count=self.shard_count, robots_flown=share,
                        nx=self.layout.nx, ny=self.layout.ny, visits_per_cell=visits, simulated_time=simulated_time,
                        wall_time=time.monotonic() - t0, robots_landed=int(landed), batch_index=len(batches),
                        final=final, flown_by=self.shard_index)
            batches.append(up)
            if on_batch is not None:
                on_batch(up)

        def landed(step, visits, n_landed):
            upload(visits, simulated_time=step * model.dt, landed=n_landed, final=False)

        if model.battery is not None:
            progress = None                   # the battery's time loop has no live-view hook
        res = model.simulate(params, broadcast.robot_count, seed=broadcast.seed, sortie_index=broadcast.sortie_index,
                             run_index=0, shard_index=share_k, shard_count=self.shard_count,
                             progress=progress, landing=(every, landed) if every else None)
        # what the share uploads: the visits of the robots that did not fail (recorded_visits; the
        # visits made without failures); the robots back = every robot but the failed ones (landed
        # early on low energy, or still out at t_s and uploading then)
        recorded = res.recorded_visits if res.recorded_visits is not None else res.visits
        if every:
            sent = np.zeros_like(recorded)
            for b in batches:
                sent = sent + b.visits_per_cell
            recorded = recorded - sent            # integer counts: exact
        upload(recorded, simulated_time=model.steps * model.dt, landed=int(res.n_robots - res.n_failed), final=True)
        return batches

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
