"""The experiment engine: one experiment's life, the one sortie loop of the code base (pure, no ROS).

For ``j = 1 .. beta`` the engine

1. **plans** sortie ``j`` (``strategy.next_sortie()``: the macro model and optimiser,
   from the visits recorded so far in the closed loop);
2. **broadcasts** it through its transport (:meth:`Transport.send_broadcast`) as a
   :class:`bee_agent.broadcast.Broadcast` to ``K`` shards;
3. **collects** the ``K`` shard uploads (:meth:`Experiment.offer_upload`, validated by
   :class:`hive_supervisor.uploads.UploadCollector`: a bad upload is refused naming the
   field and changes nothing, an identical duplicate is ignored), for at most
   ``sortie_timeout`` seconds of the engine's clock;
4. **records** their sum with the strategy (``strategy.record_upload``) and a row of the
   run log; then plans the next sortie, and after sortie ``beta`` is done.

Failure paths: a sortie whose uploads are not all in by its deadline fails the
experiment naming the missing shard(s); a stop request (test tear-down) fails it as
"stopped"; an interrupt (:meth:`Experiment.interrupt`: SIGINT, SIGTERM) ends it as
``interrupted`` with the signal's exit code (130, 143); an exception while planning
fails it with the exception's text. In each case the engine publishes a ``failed``
status and keeps what it recorded.

**Journal and resume** (``journal``: a :class:`hive_supervisor.journal.Journal` in the
output folder). Before it acts, the engine appends each decision to the journal,
fsync'd: the sortie's parameters when planned (with the prediction, the drift estimate
and the planner's diagnostics), the broadcast before it goes out, each accepted upload
before it is stored. An engine built on a journal that already holds an experiment
resumes it: the journal must be of the same experiment (same id, scenario, strategy
settings, shard count, robots, seed: :meth:`Experiment.fingerprint`; else
:class:`hive_supervisor.journal.JournalError`); every journaled sortie's parameters are
restored into the strategy (never planned again: each plan draws from its own stream
``SeedSequence(seed, spawn_key=(j,))``, so a sortie planned after the restart gets what
an uninterrupted run would have); the journaled uploads are replayed into the
collector, the complete sorties recorded, and the open sortie (planned, perhaps
broadcast, perhaps some uploads in) is broadcast again at the first :meth:`step`. The
final results (parameters, uploads, metrics) are then identical to an uninterrupted
run's; only wall times differ.

A *transport* moves messages and nothing else; it has two methods (:class:`Transport`):
``send_broadcast(broadcast)`` and ``publish_status(status)``. Uploads reach the engine
through :meth:`Experiment.offer_upload` (from any thread), and time passes on the
engine's ``clock``. The in-process loop (``pollinate.inprocess``: the micro model flies
each broadcast at once) and the ROS 2 hive node (``hive_supervisor.node``: DDS) are
the two transports; both drive :meth:`Experiment.run`, so a run over DDS and a run in
process take the same decisions and give the same results.

:meth:`Experiment.step` does one piece of work and never waits, so the engine can be
driven by hand (the unit tests do, with a fake transport and a fake clock);
:meth:`Experiment.run` is ``step`` in a loop that sleeps on a condition variable while
it waits for uploads.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from bee_agent.broadcast import Broadcast
from bee_agent.checks import seed_value, swarm_size, timeout_seconds

from bee_agent.params import SortieParams
from bee_agent.upload import Upload

from .journal import FRESH_HINT, JournalError
from .results import closed_loop_record, plain, sortie_entry
from .uploads import DUPLICATE, UploadCollector, UploadRejected

PLANNING = "planning"      # phases of the engine (the published status states are below)
WAITING = "waiting"
DONE = "done"
FAILED = "failed"

#: ``HiveStatus.state`` values: ``broadcast`` while planning and sending sortie ``j``,
#: ``waiting`` for its uploads, then ``done`` or ``failed``.
STATUS_STATES = ("planning", "waiting", "done", "failed")

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_SIGINT = 130      # 128 + SIGINT: the shell's convention for a run ended by a signal
EXIT_SIGTERM = 143     # 128 + SIGTERM

#: ``ros_run.json`` ``status`` values.
OUTCOMES = ("done", "failed", "interrupted")


@dataclass(frozen=True)
class Status:
    """What the hive says about itself (``bee_interfaces/HiveStatus`` without the stamp)."""

    experiment_id: str
    state: str
    sortie_index: int
    sortie_count: int
    metrics: dict | None = None      # f1, f2, f3 of the visits recorded so far (None before the first)
    message: str = ""


class Transport(Protocol):
    """How the engine talks to the swarm (see the module docstring)."""

    def send_broadcast(self, broadcast: Broadcast) -> None:
        """Deliver ``broadcast`` to every shard (uploads come back via ``offer_upload``)."""

    def publish_status(self, status: Status) -> None:
        """Tell the world what the hive is doing."""


@dataclass
class SortieLogRow:
    """One completed sortie as the run log (``ros_run.json``, ``sorties.tsv``) shows it."""

    sortie: int
    params: dict
    visits: float
    metrics: dict
    plan_s: float
    wait_s: float
    shards: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"sortie": self.sortie, **self.params, "visits": self.visits,
                **{k: self.metrics[k] for k in ("f1", "f2", "f3")}, "plan_s": self.plan_s,
                "wait_s": self.wait_s, "shards": self.shards}


def params_record(p) -> dict:
    """A sortie's parameters as a journal entry (every row's ``k_hov``; exact floats)."""
    return {"v": float(p.speed), "D": float(p.diffusion), "k_hov": [float(x) for x in p.hover_rate_per_row],
            "x_B": float(p.beacon_x), "y_B": float(p.beacon_y), "r_v": int(p.switch_row)}


def params_from_record(m: dict) -> SortieParams:
    """Inverse of :func:`params_record`."""
    return SortieParams(m["v"], m["D"], list(m["k_hov"]), m["x_B"], m["y_B"], int(m["r_v"]))


def upload_record(up) -> dict:
    """An accepted upload as a journal entry (every field of :class:`bee_agent.upload.Upload`)."""
    return {"type": "upload", "experiment_id": up.experiment_id, "sortie": int(up.sortie_index),
            "shard": int(up.shard_index), "shard_count": int(up.shard_count), "robots_flown": int(up.robots_flown),
            "nx": int(up.nx), "ny": int(up.ny), "visits_per_cell": np.asarray(up.visits_per_cell, dtype=float),
            "simulated_time": float(up.simulated_time), "wall_time": float(up.wall_time),
            "robots_landed": int(up.robots_landed), "batch_index": int(up.batch_index), "final": bool(up.final)}


def upload_from_record(r: dict) -> Upload:
    """Inverse of :func:`upload_record`."""
    return Upload(experiment_id=str(r["experiment_id"]), sortie_index=int(r["sortie"]), shard_index=int(r["shard"]),
                  shard_count=int(r["shard_count"]), robots_flown=int(r["robots_flown"]), nx=int(r["nx"]),
                  ny=int(r["ny"]), visits_per_cell=np.asarray(r["visits_per_cell"], dtype=float),
                  simulated_time=float(r.get("simulated_time", 0.0)), wall_time=float(r.get("wall_time", 0.0)),
                  robots_landed=int(r.get("robots_landed", 0)), batch_index=int(r.get("batch_index", 0)),
                  final=bool(r.get("final", True)))


def describe_params(p) -> str:
    """One line for a log: ``v=.. D=.. k_hov=.. x_B=.. y_B=.. r_v=..``."""
    m = p.to_mapping()
    k = m["k_hov"]
    ks = f"{k:.4g}" if isinstance(k, float) else "[" + ", ".join(f"{x:.3g}" for x in k) + "]"
    return (f"v={m['v']:.4g} D={m['D']:.4g} k_hov={ks} x_B={m['x_B']:.4g} y_B={m['y_B']:.4g} "
            f"r_v={m['r_v']}")


class Experiment:
    """One experiment of ``strategy.sortie_count`` sorties (see the module docstring).

    Parameters
    ----------
    scenario : field_world.scenario.Scenario
        The field, swarm settings (``k_fly``, ``dt``, ``t_s``) and objective.
    strategy : hive_supervisor.strategy.SortieStrategy
        Plans each sortie and keeps the records.
    transport : Transport
        Sends broadcasts and status; set later with :meth:`attach` if it needs the engine.
    experiment_id : str
        Carried by every broadcast; only uploads echoing it count.
    shard_count : int
        ``K``, the shards that each fly their share of the robots.
    robots : int, optional
        ``N`` (default: the scenario's).
    seed : int
        The experiment seed carried by every broadcast (the shards' random streams).
    sortie_timeout : float or None
        Seconds from a broadcast until every upload must be in (finite, > 0; None: no
        deadline, for a transport that flies each broadcast at once).
    clock : callable
        Monotonic seconds (default :func:`time.monotonic`).
    logger : logging-like (``info``, ``warning``, ``error``), optional
    on_sortie : callable(entry), optional
        Called after each sortie is recorded with its entry
        (:func:`hive_supervisor.results.sortie_entry`).
    on_finish : callable(experiment), optional
        Called once when the experiment ends (done or failed), before the final status
        is published: where the result files are written.
    shard_loss_timeout : float, optional
        A shard whose upload is still missing and that has sent no heartbeat
        (:meth:`note_heartbeat`) for this many seconds -- counted from its last beat or the
        sortie's broadcast, whichever is later -- fails the sortie at once, named (default
        None: only the sortie's deadline; shards that do not beat need None).
    journal : hive_supervisor.journal.Journal, optional
        Where every decision is written before it is acted on; a journal that already
        holds this experiment is resumed (see the module docstring).
    """

    def __init__(self, scenario, strategy, *, transport=None, experiment_id: str, shard_count: int = 1,
                 robots: int | None = None, seed: int = 0, sortie_timeout: float = 120.0,
                 clock=time.monotonic, logger=None, on_sortie=None, on_finish=None, journal=None,
                 shard_loss_timeout: float | None = None):
        robots = robots if robots is not None else scenario.swarm.robots
        swarm_size(robots, shard_count)                     # limits, before anything is allocated
        seed_value(seed)
        if sortie_timeout is not None:
            timeout_seconds(sortie_timeout, "sortie_timeout")
        self.scenario = scenario
        self.strategy = strategy
        self.transport = transport
        self.experiment_id = str(experiment_id)
        self.shard_count = int(shard_count)
        self.robots = int(robots)
        self.seed = int(seed)
        self.sortie_timeout = math.inf if sortie_timeout is None else float(sortie_timeout)
        self.sortie_count = strategy.sortie_count
        self.clock = clock
        self.log = logger or logging.getLogger("hive_supervisor.experiment")
        self.on_sortie = on_sortie
        self.on_finish = on_finish
        layout = scenario.layout
        self.collector = UploadCollector(experiment_id=self.experiment_id, nx=layout.nx, ny=layout.ny,
                                         shard_count=self.shard_count, robot_count=self.robots)
        self.phase = PLANNING
        self.exit_code: int | None = None
        self.message = ""
        self.error: Exception | None = None  # an unexpected exception while planning, and its traceback
        self.error_traceback = ""
        self.sortie_log: list[SortieLogRow] = []
        self.entries: list[dict] = []      # sortie_entry of every recorded sortie
        self.rejections: list = []         # (field, reason) of every refused upload
        self.lock = threading.Condition()  # guards the collector, phase and logs
        self._stop = threading.Event()
        self._deadline = None
        # shard loss: a shard that beat once and then fell silent for this long is lost
        if shard_loss_timeout is not None and not (float(shard_loss_timeout) > 0):
            raise ValueError(f"shard_loss_timeout: must be > 0 s (or off), got {shard_loss_timeout}")
        self.shard_loss_timeout = None if shard_loss_timeout is None else float(shard_loss_timeout)
        self._last_beat: dict = {}          # shard index -> engine clock of its last heartbeat
        self._broadcast_clock = None        # engine clock of the open sortie's broadcast
        self._t_broadcast = None
        self._plan_s = 0.0
        self._t0 = clock()
        self._wall_t0 = time.perf_counter()
        self._stop_code = None             # set by interrupt(): the exit code of an interrupted run
        self._ending = False               # _finish has begun (it runs once)
        self.journal = journal
        self.resumed_sorties = 0           # sorties recorded from the journal at start-up
        self._journaled_broadcasts: set = set()
        self._plan_times: dict = {}        # sortie -> plan_s (journaled ones restored)
        if journal is not None:
            self._resume(journal)

    def attach(self, transport) -> None:
        """Set the transport (for one that needs the engine to hand it uploads)."""
        self.transport = transport

    # ------------------------------------------------------------------ inputs
    def offer_upload(self, upload) -> str:
        """One upload arrived (any thread). Returns ``"accepted"`` or ``"duplicate"``;
        raises :class:`hive_supervisor.uploads.UploadRejected` naming the field (and
        changes nothing) for a bad, stale, foreign or premature upload."""
        with self.lock:
            try:
                if self.finished:
                    if self._is_duplicate(upload):      # a redelivery (a resumed hive gets the history)
                        self.collector.duplicates += 1
                        return DUPLICATE
                    raise UploadRejected("sortie_index", f"the experiment has ended ({self.phase}); sortie "
                                                         f"{upload.sortie_index} is no longer collected")
                if self.journal is not None and self.collector.validate(upload) is None:
                    self._journal(upload_record(upload))          # on disk before it counts
                verdict = self.collector.offer(upload)
            except UploadRejected as exc:
                self.rejections.append((exc.field, exc.reason))
                raise
            if verdict != DUPLICATE:
                self.lock.notify_all()
            return verdict

    def _is_duplicate(self, upload) -> bool:
        try:
            return self.collector.validate(upload) == DUPLICATE
        except UploadRejected:
            return False

    def note_heartbeat(self, shard_index: int, now: float | None = None) -> None:
        """Shard ``shard_index`` said it is alive (any thread). With ``shard_loss_timeout``, a
        shard still missing from the open sortie that has been silent for longer than that
        (no heartbeat since the broadcast, or since its last one) fails the experiment at once,
        naming it, instead of at the sortie's deadline."""
        k = int(shard_index)
        if 0 <= k < self.shard_count:
            with self.lock:
                self._last_beat[k] = self.clock() if now is None else now

    def lost_shards(self, now: float | None = None) -> list:
        """Missing shards of the open sortie whose heartbeat stopped (see :meth:`note_heartbeat`)."""
        now = self.clock() if now is None else now
        with self.lock:
            return self._silent(self.collector.missing_shards(), now)

    def _silent(self, shards, now) -> list:
        """Those of ``shards`` silent for more than ``shard_loss_timeout`` s: since their last
        heartbeat, or since the sortie's broadcast when none came after it (lock held)."""
        if self.shard_loss_timeout is None or self._broadcast_clock is None:
            return []
        return [k for k in shards
                if now - max(self._last_beat.get(k, -math.inf), self._broadcast_clock) > self.shard_loss_timeout]

    def note_rejection(self, field_name: str, reason: str) -> None:
        """Record a message refused before it reached :meth:`offer_upload` (a transport's own
        check, e.g. a bad signature), for the run log."""
        with self.lock:
            self.rejections.append((field_name, reason))

    def stop(self) -> None:
        """Ask the engine to stop: it fails the experiment at its next step."""
        self._stop.set()
        with self.lock:
            self.lock.notify_all()

    def interrupt(self, code: int = EXIT_SIGINT) -> None:
        """A signal asked the run to end: like :meth:`stop`, but the experiment ends as
        ``interrupted`` with exit code ``code`` (130 SIGINT, 143 SIGTERM). What was
        recorded, and the journal, stay on disk; the same command resumes the run."""
        with self.lock:
            if self._stop_code is None:
                self._stop_code = int(code)
        self.stop()

    def end_interrupted(self) -> None:
        """End an interrupted run now, from the calling thread (the node's main thread when
        the driver thread is still inside the planner and cannot be stopped): the results
        writer runs once with the sorties recorded so far. No-op once the end has begun."""
        if self._stop_code is None:
            self.interrupt()
        self._fail(f"interrupted while planning sortie {self.sortie_index}", code=self._stop_code)

    # ------------------------------------------------------------------ state
    @property
    def finished(self) -> bool:
        return self.phase in (DONE, FAILED)

    @property
    def outcome(self) -> str | None:
        """``"done"``, ``"failed"`` or ``"interrupted"`` once finished (None before)."""
        if not self.finished:
            return None
        if self.phase == DONE:
            return "done"
        return "interrupted" if self._stop_code is not None and self.exit_code == self._stop_code else "failed"

    def fingerprint(self) -> dict:
        """What a journal must match to be resumed by this engine: the scenario (name and a
        hash of its validated mapping), the strategy's settings, shard count, robots, seed
        and sortie count."""
        import hashlib
        import json

        raw = json.dumps(plain(self.scenario.raw), sort_keys=True, default=float)
        return {"scenario": self.scenario.name, "scenario_sha256": hashlib.sha256(raw.encode()).hexdigest(),
                "strategy": plain(dict(self.strategy.settings)), "shard_count": self.shard_count,
                "robots": self.robots, "seed": self.seed, "sortie_count": self.sortie_count}

    @property
    def sortie_index(self) -> int:
        """The sortie being planned or flown (``beta + 1`` once every sortie is done)."""
        return self.strategy.sortie_index

    def missing_shards(self) -> list:
        with self.lock:
            return self.collector.missing_shards()

    def metrics_so_far(self):
        """f1..f3 of the visits recorded so far, or None before the first upload."""
        if not any(r.uploaded_visits is not None for r in self.strategy.records):
            return None
        return self.strategy.metrics_so_far()

    def wall_time(self) -> float:
        return time.perf_counter() - self._wall_t0

    # ------------------------------------------------------------------ the sortie loop
    def run(self, poll: float = 0.5) -> int:
        """Drive the experiment to its end; returns the exit code (0 done, 1 failed)."""
        while not self.finished:
            try:
                worked = self.step()
            except Exception as exc:      # a bug or a planner error: fail loudly
                self.error = exc
                self.error_traceback = traceback.format_exc()
                self._fail(f"{type(exc).__name__}: {exc}")
                continue
            if not worked:
                with self.lock:
                    if self.phase == WAITING and not self.collector.complete and not self._stop.is_set():
                        left = self._deadline - self.clock()
                        if left > 0:
                            self.lock.wait(timeout=min(poll, left))
        return self.exit_code

    def step(self, now: float | None = None) -> bool:
        """Do the next piece of work: plan and broadcast, record a complete sortie, or
        fail on a deadline or a stop request. Returns False when there was nothing to
        do (waiting for uploads, or finished). Never waits."""
        if self.finished:
            return False
        if self.phase == PLANNING:
            if self._stop.is_set():
                self._fail(f"{self._stopped_word()} before sortie {self.sortie_index}", code=self._exit_on_stop())
            elif self.strategy.done:          # resumed from a journal holding every sortie
                self._finish_done()
            else:
                self._plan_and_broadcast()
            return True
        now = self.clock() if now is None else now
        with self.lock:
            j = self.collector.sortie_index
            missing = self.collector.missing_shards()
            if missing:
                got = sorted(self.collector.uploads())
                if self._stop.is_set():
                    reason = f"{self._stopped_word()} while waiting for sortie {j} (missing shard(s) {missing})"
                elif now >= self._deadline:
                    reason = (f"sortie {j}: timed out after {self.sortie_timeout:g} s waiting for upload(s) from "
                              f"shard(s) {', '.join(str(k) for k in missing)} of {self.shard_count} (received "
                              f"from {got if got else 'none'})")
                elif self._silent(missing, now):
                    lost = self._silent(missing, now)
                    reason = (f"sortie {j}: shard(s) {', '.join(str(k) for k in lost)} of {self.shard_count} lost: no "
                              f"heartbeat for more than {self.shard_loss_timeout:g} s (received uploads from "
                              f"{got if got else 'none'})")
                else:
                    return False
            else:
                uploads = self.collector.uploads()
                total = self.collector.close_sortie()
                reason = None
        if reason is not None:
            self._fail(reason, code=self._exit_on_stop() if self._stop.is_set() else EXIT_FAILED)
        else:
            self._record(j, total, uploads, now)
        return True

    def _stopped_word(self) -> str:
        return "stopped" if self._stop_code is None else "interrupted"

    def _exit_on_stop(self) -> int:
        return EXIT_FAILED if self._stop_code is None else self._stop_code

    # ------------------------------------------------------------------ journal
    def _journal(self, record: dict) -> None:
        if self.journal is not None:
            self.journal.append(record)

    def _resume(self, journal) -> None:
        """Start from ``journal``: a new one gets the header; one of this experiment is
        replayed (module docstring); one of another experiment is refused."""
        fp = self.fingerprint()
        if journal.header is None:
            journal.write_header(self.experiment_id, fp)
            return
        if journal.experiment_id != self.experiment_id:
            raise JournalError(f"experiment_id: the journal {journal.path} is of experiment "
                               f"{journal.experiment_id!r}, not {self.experiment_id!r}; resume with that id, or "
                               f"start over with {FRESH_HINT}")
        journal.check_fingerprint(fp)
        planned = {int(r["sortie"]): r for r in journal.of_type("planned")}
        self._journaled_broadcasts = {int(r["sortie"]) for r in journal.of_type("broadcast")}
        waited = {int(r["sortie"]): float(r.get("wait_s", 0.0)) for r in journal.of_type("recorded")}
        uploads: dict = {}
        for r in journal.of_type("upload"):
            uploads.setdefault(int(r["sortie"]), []).append(upload_from_record(r))
        st = self.strategy
        est = st.drift_estimator
        for j in range(1, self.sortie_count + 1):
            rec = planned.get(j)
            if rec is None:
                break
            open_plan = rec.get("open_plan")
            st.restore(j, params_from_record(rec["params"]), predicted_visits=rec.get("predicted"),
                       drift_estimate=rec.get("drift"), extra=rec.get("extra"),
                       open_plan=None if open_plan is None else [params_from_record(m) for m in open_plan])
            self._plan_times[j] = float(rec.get("plan_s", 0.0))
            if est is not None and rec.get("estimator_evaluations") is not None:
                est.evaluations = int(rec["estimator_evaluations"])
            if j not in self._journaled_broadcasts:
                break
            self.collector.open_sortie(j, robot_count=self.robots, steps=self.scenario.swarm.steps_per_sortie)
            for up in uploads.get(j, []):
                self.collector.offer(up)
            if not self.collector.complete:
                break
            got = self.collector.uploads()
            total = self.collector.close_sortie()
            self._close_sortie(j, total, got, waited.get(j, 0.0))
            self.resumed_sorties += 1
        self.log.info(f"experiment {self.experiment_id!r} resumed from {journal.path}: {self.resumed_sorties} "
                      f"sortie(s) recorded, {len(planned)} planned, next sortie {st.sortie_index}")

    # ------------------------------------------------------------------ pieces
    def _status(self, state, message="", sortie_index=None):
        j = self.sortie_index if sortie_index is None else sortie_index
        status = Status(self.experiment_id, state, min(j, self.sortie_count), self.sortie_count,
                        self.metrics_so_far(), message)
        if self.transport is not None:
            self.transport.publish_status(status)

    def _plan_and_broadcast(self):
        st = self.strategy
        j = st.sortie_index
        self._status("planning", f"planning sortie {j}")
        t0 = time.perf_counter()
        planned_before = len(st.records)
        params = st.next_sortie()
        if len(st.records) > planned_before:          # planned now (not restored from the journal)
            self._plan_times[j] = time.perf_counter() - t0
            rec = st.records[j - 1]
            est = st.drift_estimator
            self._journal({"type": "planned", "sortie": j, "params": params_record(params),
                           "drift": None if rec.drift_estimate is None else list(rec.drift_estimate),
                           "predicted": rec.predicted_visits, "extra": plain(rec.extra),
                           "plan_s": self._plan_times[j],
                           "open_plan": ([params_record(p) for p in st._open_plan]
                                         if st.mode == "open" and j == 1 and st._open_plan else None),
                           "estimator_evaluations": None if est is None else int(est.evaluations)})
            verb = "planned in"
        else:
            verb = "from the journal; planned in"
        self._plan_s = self._plan_times.get(j, 0.0)
        drift = st.records[j - 1].drift_estimate
        extra = st.records[j - 1].extra or {}
        if j == 1 and "battery" in extra:
            self.log.warning(f"the planner does not model the scenario's battery ({extra['battery']})")
        fest = extra.get("failure_estimate")
        if fest is not None:
            self.log.info(f"sortie {j}: planned with failure rate {fest['planned_with']:.6g} 1/s (estimate from "
                          f"{fest['returned']} of {fest['flown']} robots back, {fest['rule']})")
        self.log.info(f"sortie {j}/{self.sortie_count}: {describe_params(params)} ({verb} {self._plan_s:.2f} s"
                      + (f", drift estimate ({drift[0]:.2f}, {drift[1]:.2f}) ft/s" if drift else "") + ")")
        if self._stop.is_set() or self.finished:      # interrupted while planning: the plan is journaled
            return
        sw = self.scenario.swarm
        b = Broadcast.from_params(params, experiment_id=self.experiment_id, sortie_index=j,
                                  sortie_count=self.sortie_count, robot_count=self.robots,
                                  shard_count=self.shard_count, sortie_duration=sw.sortie_duration, time_step=sw.dt,
                                  k_fly=sw.k_fly, seed=self.seed, failure_rate=sw.failure_rate,
                                  battery=sw.battery)
        if j not in self._journaled_broadcasts:
            self._journal({"type": "broadcast", "sortie": j})
            self._journaled_broadcasts.add(j)
        with self.lock:
            if self.collector.sortie_index != j:      # (a resumed open sortie is open already)
                self.collector.open_sortie(j, robot_count=self.robots, steps=self.scenario.swarm.steps_per_sortie)
            self._t_broadcast = time.perf_counter()
            self._broadcast_clock = self.clock()
            self._deadline = self._broadcast_clock + self.sortie_timeout
            self.phase = WAITING
            self.lock.notify_all()
        self.transport.send_broadcast(b)
        self._status("waiting", f"sortie {j} broadcast; waiting for {self.shard_count} shard(s)")

    def _close_sortie(self, j, total, uploads, wait_s):
        """Record sortie ``j``'s total with the strategy and add its entry and log row."""
        st = self.strategy
        st.record_upload(j, total, robots_flown=sum(int(u.robots_flown) for u in uploads.values()),
                         robots_returned=sum(int(u.robots_landed) for u in uploads.values()))
        plan_s = self._plan_times.get(j, 0.0)
        entry = sortie_entry(st, j, plan_wall_time=plan_s, micro_wall_time=wait_s)
        row = SortieLogRow(sortie=j, params=st.records[j - 1].params.to_mapping(), visits=float(total.sum()),
                           metrics=entry["metrics_after"], plan_s=plan_s, wait_s=wait_s,
                           shards={str(k): {"robots": u.robots_flown, "landed": u.robots_landed,
                                            "visits": float(np.sum(u.visits_per_cell)),
                                            "wall_time": u.wall_time} for k, u in sorted(uploads.items())})
        with self.lock:
            self.entries.append(entry)
            self.sortie_log.append(row)
        return entry

    def _record(self, j, total, uploads, now):
        st = self.strategy
        wait_s = time.perf_counter() - self._t_broadcast
        entry = self._close_sortie(j, total, uploads, wait_s)
        self._journal({"type": "recorded", "sortie": j, "wait_s": wait_s})
        with self.lock:
            if not self.finished:
                self.phase = PLANNING
        m = entry["metrics_after"]
        self.log.info(f"sortie {j}/{self.sortie_count} done: {total.sum():.0f} visits from {self.shard_count} "
                      f"shard(s) in {wait_s:.2f} s; so far f1={m['f1']:.4f} f2={m['f2']:.4f} f3={m['f3']:.1f}")
        if self.on_sortie is not None:
            self.on_sortie(entry)
        if st.done:
            self._finish_done()

    def _finish_done(self):
        final = self.strategy.metrics_so_far()
        self._finish(DONE, EXIT_OK, f"{self.sortie_count} sorties done: "
                     + ", ".join(f"{k}={final[k]:.4g}" for k in ("f1", "f2", "f3")))

    def _fail(self, message, code=EXIT_FAILED):
        if self._ending:
            return
        word = "interrupted" if self._stop_code is not None and code == self._stop_code else "failed"
        self.log.error(f"experiment {self.experiment_id!r} {word}: {message}")
        self._finish(FAILED, code, message)

    def _finish(self, phase, code, message):
        """End the experiment (once): ``on_finish(self)`` (the results writer) first, then
        the final status, so that whoever sees ``done`` finds the result files on disk."""
        with self.lock:
            if self._ending:
                return
            self._ending = True
            self.phase = phase
            self.exit_code = code
            self.message = message
            self.lock.notify_all()
        if self.on_finish is not None:
            try:
                self.on_finish(self)
            except Exception as exc:
                self.log.error(f"could not write the results: {type(exc).__name__}: {exc}")
                if phase == DONE:
                    with self.lock:
                        self.phase, self.exit_code = FAILED, EXIT_FAILED
                        self.message = f"could not write the results: {exc}"
        self._status(self.phase, self.message,
                     sortie_index=self.sortie_count if self.phase == DONE else None)

    # ------------------------------------------------------------------ results
    def record(self, *, true_wind=None) -> dict:
        """The run record (:func:`hive_supervisor.results.closed_loop_record`) of the
        sorties recorded so far; ``true_wind`` only where the caller knows it."""
        return closed_loop_record(self.strategy, list(self.entries), seed=self.seed, shard_count=self.shard_count,
                                  robots=self.robots, true_wind=true_wind, wall_time=self.wall_time())

    def run_log(self, *, status: str, extra: dict | None = None) -> dict:
        """What ``ros_run.json`` holds: identity, settings, the per-sortie rows, the
        refused uploads and the wall time."""
        info = {
            "experiment_id": self.experiment_id, "status": status, "message": self.message,
            "scenario": self.scenario.name, "scenario_source": self.scenario.source,
            "strategy": self.strategy.mode, "seed": self.seed, "shard_count": self.shard_count,
            "robots": self.robots, "sortie_duration": self.scenario.swarm.sortie_duration,
        }
        info.update(extra or {})
        with self.lock:
            info["sorties"] = [r.as_dict() for r in self.sortie_log]
            info["uploads_rejected"] = [list(r) for r in self.rejections]
        info["wall_time"] = self.wall_time()
        return info
