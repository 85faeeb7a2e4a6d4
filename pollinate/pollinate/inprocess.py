"""The experiment engine's in-process transport: the micro model flies every broadcast at once.

:class:`InProcessSwarm` is the swarm of ``K`` simulator shards without ROS: given a
broadcast it flies each share ``k`` exactly as ``swarm_sim_node`` shard ``k`` would (on the
field and broadcast as they arrive over ROS, through the same SI round trip)
(:class:`swarm_sim.shard.Shard`: the share's robots from the stream ``(seed, j, run 0,
shard k)``, the scenario's wind, unknown to the hive) and hands the uploads straight
to the engine. So :func:`run_closed_loop_in_process` and a run of the three node
processes over DDS take the same decisions and record the same visits.

Batched uploads (``upload_period`` > 0): each shard's batches (:meth:`swarm_sim.shard.Shard.fly_batches`)
are offered in simulated-time order (batch 0 of every shard, then batch 1, ...). The whole sortie
is flown before the engine looks, so every batch is in at once; the engine's planning cut
(``plan_at_landed_fraction``) is defined by the batches' contents, so it plans from exactly the
batches a DDS run plans from, and the batches past the cut are recorded as late just the same.
The wall-clock ``plan_deadline`` is a DDS-only option (every batch is in before it could fire).
"""

from __future__ import annotations

import uuid

from bee_agent.wire import roundtrip_broadcast
from field_world.units import roundtrip_layout
from hive_supervisor.experiment import Experiment
from swarm_sim.shard import Shard


class InProcessSwarm:
    """A :class:`hive_supervisor.experiment.Transport`: ``K`` shards in this process."""

    def __init__(self, scenario, shard_count: int = 1, *, wind=None, backend: str = "auto",
                 boundary: str = "unbounded"):
        wind = scenario.wind if wind is None else wind
        self.wind = (0.0, 0.0) if wind is None else (float(wind[0]), float(wind[1]))
        layout = roundtrip_layout(scenario.layout)        # the field as a shard gets it over ROS (m -> ft)
        self.shards = [Shard(layout, shard_index=k, shard_count=int(shard_count), wind=self.wind,
                             backend=backend, boundary=boundary) for k in range(int(shard_count))]
        self.engine = None
        self.statuses: list = []

    def attach(self, engine) -> None:
        self.engine = engine
        engine.attach(self)

    def send_broadcast(self, broadcast) -> None:
        """Fly every share of ``broadcast`` and offer its upload to the engine. The shards get
        the broadcast as it arrives over ROS (ft -> m -> ft, :func:`bee_agent.wire.roundtrip_broadcast`),
        so both transports fly bit-identical parameters."""
        broadcast = roundtrip_broadcast(broadcast)
        flown = []
        for shard in self.shards:
            verdict, params = shard.decide(broadcast)
            if verdict != "fly":                      # pragma: no cover - the engine never repeats a sortie
                continue
            flown.append(shard.fly_batches(broadcast, params))
        for b in range(max((len(f) for f in flown), default=0)):     # simulated-time order
            for batches in flown:
                if b < len(batches):
                    self.engine.offer_upload(batches[b])

    def publish_status(self, status) -> None:
        self.statuses.append(status)


def run_closed_loop_in_process(scenario, strategy, *, seed, shard_count=1, robots=None, progress=None,
                               micro_backend="auto", journal_dir=None, fresh=False, upload_period=0.0,
                               plan_at_landed_fraction=1.0) -> dict:
    """Fly every sortie of ``strategy`` through the experiment engine, in process.

    For each sortie ``j``: the engine plans ``p = strategy.next_sortie()``; the micro
    model (wind of the scenario, unknown to the hive) flies each of the ``K`` shares of
    the ``N`` robots; the engine records the shards' sum with ``strategy.record_upload``.

    Returns the engine's run record (:func:`hive_supervisor.results.closed_loop_record`):
    per sortie the parameters, the macro prediction, the upload, the drift estimate the
    plan used, the planner's diagnostics and the metrics of the recorded visits so far;
    and the final metrics, the true wind and the final drift estimate.
    ``progress`` is an optional callable(message) (never affects results).

    ``journal_dir``: keep the engine's journal (:mod:`hive_supervisor.journal`) in that
    folder and resume the experiment it holds (the same settings; else
    :class:`hive_supervisor.journal.JournalError`, a ``ValueError``); ``fresh`` first moves
    the folder's files aside into ``previous-<timestamp>/``. The record is the same as an
    uninterrupted run's (wall times aside).

    ``upload_period``, ``plan_at_landed_fraction``: batched uploads and early planning
    (:class:`hive_supervisor.experiment.Experiment`; defaults: one upload, wait for all).
    """
    n = int(robots if robots is not None else (getattr(strategy.planner, "robots", None) or scenario.swarm.robots))
    swarm = InProcessSwarm(scenario, shard_count, backend=micro_backend)

    def report(entry):
        if progress is None:
            return
        m = entry["metrics_after"]
        drift = entry["drift_estimate"]
        progress(f"sortie {entry['sortie']}/{strategy.sortie_count}: f1={m['f1']:.3f} f2={m['f2']:.3f} "
                 f"f3={m['f3']:.0f}" + (f" drift_est=({drift[0]:.2f},{drift[1]:.2f})" if drift else "")
                 + f" plan {entry['plan_wall_time']:.1f}s micro {entry['micro_wall_time']:.1f}s")

    journal = None
    if journal_dir is not None:
        from hive_supervisor.journal import Journal

        journal = Journal.open(journal_dir, fresh=fresh)
    experiment_id = (journal.experiment_id if journal is not None and journal.experiment_id
                     else f"{scenario.name}-in-process-{uuid.uuid4().hex[:8]}")
    try:
        engine = Experiment(scenario, strategy, experiment_id=experiment_id, shard_count=shard_count, robots=n,
                            seed=seed, sortie_timeout=None, on_sortie=report, journal=journal,
                            upload_period=upload_period, plan_at_landed_fraction=plan_at_landed_fraction)
        if progress is not None and engine.resumed_sorties:
            progress(f"resumed {engine.resumed_sorties} sortie(s) from {journal.path}")
        swarm.attach(engine)
        code = engine.run()
    finally:
        if journal is not None:
            journal.close()
    if code != 0:
        if engine.error is not None:
            raise engine.error
        raise RuntimeError(f"the in-process closed loop failed: {engine.message}")
    return engine.record(true_wind=swarm.wind)
