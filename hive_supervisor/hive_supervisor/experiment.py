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
experiment naming the missing shard(s); so does, sooner, a missing shard whose heartbeat
stopped for ``shard_loss_timeout`` under the ``on_shard_loss`` policy ``fail`` (the
default). Under ``reassign`` the engine instead hands the lost shard's share of that
sortie to a live shard (see *Shard loss* below); a stop request (test tear-down) fails it as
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

**Shard loss** (``on_shard_loss="reassign"``). A share ``k`` of the open sortie whose
upload is missing and whose shard -- and every shard it was already assigned to -- has
been silent for ``shard_loss_timeout`` (since its last heartbeat; since the broadcast for
one that never beat) is *lost*: the engine picks a live shard ``a``
(:func:`bee_agent.assignment.choose_assignee`: of the shards heard within the timeout, the
one with the fewest extra shares in this sortie, lowest index first), journals the
assignment (``{"type": "assignment", "sortie", "share", "assigned_to"}``) and only then
lets the collector accept share ``k`` from ``flown_by = a`` and sends the
:class:`bee_agent.assignment.Assignment` (:meth:`Transport.send_assignment`). Shard ``a``
flies share ``k`` from share ``k``'s own stream, so the upload, the sortie's total and
the result are those of a healthy run. The sortie's deadline is moved to
``sortie_timeout`` after the assignment (the assignee flies one share more). The share's
own shard may still upload it (a restart that beats the assignment: the same visits, a
duplicate for whichever comes second); from the next sortie on every shard flies its own
share again, and a shard still dead is reassigned again once it has been silent for
the timeout. A resumed engine restores the journaled assignments before it replays the
uploads and sends those of the open sortie again after its broadcast, so it never
assigns a share twice differently. No live shard left: the sortie fails as under ``fail``.

**Batched uploads and early planning** (issue 12; off by default). With ``upload_period``
> 0 (carried by the broadcast) each shard uploads its sortie in batches as its robots land
(``batch_index`` 0, 1, ..., the last ``final``; :mod:`hive_supervisor.uploads` accepts them in
order, ignores duplicates, refuses a gap or a reordering naming ``batch_index``); each accepted
batch is journaled before it counts. With ``plan_at_landed_fraction`` f < 1 the closed loop
does not wait for every final batch of sortie ``j``: it records sortie ``j`` with the visits of
the first batch boundary at which the shards' landed robots reach ``f N``
(:meth:`hive_supervisor.uploads.UploadCollector.landed_cut`: defined by the batches' contents,
never by when they arrive, so DDS and in process plan from exactly the same batches) and plans
``j + 1``. With ``plan_deadline`` (s of the engine's clock after the broadcast; over ROS only,
wall-clock, so not reproducible) it plans at that time from every batch received, if the
fraction was not reached first. The batches of sortie ``j`` past the cut are *late*: they are
collected while ``j + 1`` flies (journaled as they come) and added to sortie ``j``'s record
just before sortie ``j + 2`` is planned (the engine waits for every final batch of ``j`` by
then, within ``j``'s own ``sortie_timeout``), so every visit counts in the final metrics; the
sortie's entry says what came late (``late``: the cut, the late batches and their visits).
The last sortie is always recorded whole. The cut and each folding of late batches are
journaled (``recorded`` with ``cut``, ``folded``) and replayed in order on resume.

A *transport* moves messages and nothing else; it has two methods (:class:`Transport`):
``send_broadcast(broadcast)`` and ``publish_status(status)`` (and, for the ``reassign``
policy, ``send_assignment(assignment)``). Uploads reach the engine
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

from bee_agent.assignment import Assignment, check_policy, choose_assignee
from bee_agent.broadcast import Broadcast
from bee_agent.checks import (landed_fraction_value, plan_deadline_value, seed_value, swarm_size, timeout_seconds,
                              upload_period_value)

from bee_agent.params import SortieParams
from bee_agent.upload import Upload

from .journal import FRESH_HINT, JournalError
from .results import closed_loop_record, plain, sortie_entry
from .uploads import DUPLICATE, UploadCollector, UploadRejected, combine_batches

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

    # send_assignment(assignment) -> None: deliver a bee_agent.assignment.Assignment to the
    # shards (needed only by the ``reassign`` shard-loss policy)


def check_shard_loss_settings(on_shard_loss: str, shard_loss_timeout, *, upload_period: float = 0.0) -> str:
    """The policy if the combination can work, else ``ValueError`` naming the setting:
    ``reassign`` needs a ``shard_loss_timeout`` > 0 (the heartbeat is how a loss is noticed)
    and one upload per shard and sortie (``upload_period`` 0: a reassigned share is flown
    whole, so batched partial uploads of a lost shard could not be completed by another)."""
    check_policy(on_shard_loss)
    if on_shard_loss == "reassign":
        if shard_loss_timeout is None or not float(shard_loss_timeout) > 0:
            raise ValueError("on_shard_loss: reassign needs shard_loss_timeout > 0 s (a lost shard is noticed by its "
                             "heartbeat)")
        if float(upload_period or 0.0) > 0:
            raise ValueError(f"on_shard_loss: reassign cannot be combined with upload_period {upload_period:g} s > 0 "
                             f"(batched uploads); use upload_period 0 or on_shard_loss fail")
    return on_shard_loss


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
    late_visits: float | None = None    # visits of the batches that came after the planning cut
    late_batches: int | None = None

    def as_dict(self) -> dict:
        d = {"sortie": self.sortie, **self.params, "visits": self.visits,
             **{k: self.metrics[k] for k in ("f1", "f2", "f3")}, "plan_s": self.plan_s,
             "wait_s": self.wait_s, "shards": self.shards}
        if self.late_batches is not None:
            d.update(late_visits=self.late_visits, late_batches=self.late_batches)
        return d


def params_record(p) -> dict:
    """A sortie's parameters as a journal entry (every row's ``k_hov``; exact floats)."""
    return {"v": float(p.speed), "D": float(p.diffusion), "k_hov": [float(x) for x in p.hover_rate_per_row],
            "x_B": float(p.beacon_x), "y_B": float(p.beacon_y), "r_v": int(p.switch_row)}


def params_from_record(m: dict) -> SortieParams:
    """Inverse of :func:`params_record`."""
    return SortieParams(m["v"], m["D"], list(m["k_hov"]), m["x_B"], m["y_B"], int(m["r_v"]))


def upload_record(up) -> dict:
    """An accepted upload as a journal entry (every field of :class:`bee_agent.upload.Upload`;
    ``flown_by`` only when another shard than ``shard`` flew it, so ordinary records are
    unchanged and older readers, which ignore unknown keys, read both)."""
    rec = {"type": "upload", "experiment_id": up.experiment_id, "sortie": int(up.sortie_index),
            "shard": int(up.shard_index), "shard_count": int(up.shard_count), "robots_flown": int(up.robots_flown),
            "nx": int(up.nx), "ny": int(up.ny), "visits_per_cell": np.asarray(up.visits_per_cell, dtype=float),
            "simulated_time": float(up.simulated_time), "wall_time": float(up.wall_time),
            "robots_landed": int(up.robots_landed), "batch_index": int(up.batch_index), "final": bool(up.final)}
    if up.flier != int(up.shard_index):
        rec["flown_by"] = int(up.flier)
    return rec


def upload_from_record(r: dict) -> Upload:
    """Inverse of :func:`upload_record`."""
    return Upload(experiment_id=str(r["experiment_id"]), sortie_index=int(r["sortie"]), shard_index=int(r["shard"]),
                  shard_count=int(r["shard_count"]), robots_flown=int(r["robots_flown"]), nx=int(r["nx"]),
                  ny=int(r["ny"]), visits_per_cell=np.asarray(r["visits_per_cell"], dtype=float),
                  simulated_time=float(r.get("simulated_time", 0.0)), wall_time=float(r.get("wall_time", 0.0)),
                  robots_landed=int(r.get("robots_landed", 0)), batch_index=int(r.get("batch_index", 0)),
                  final=bool(r.get("final", True)), flown_by=None if r.get("flown_by") is None else int(r["flown_by"]))


def cut_record(cut):
    """A planning cut (``{shard: last batch index}`` or None = every batch) as a journal field."""
    return None if cut is None else {str(k): int(v) for k, v in sorted(cut.items())}


def cut_from_record(c):
    """Inverse of :func:`cut_record`."""
    return None if c is None else {int(k): int(v) for k, v in c.items()}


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
    on_shard_loss : str
        What a lost shard (above) does to the sortie: ``"fail"`` (default) fails it, named;
        ``"reassign"`` flies its share on a live shard (module docstring; needs
        ``shard_loss_timeout`` and a transport with ``send_assignment``).
    journal : hive_supervisor.journal.Journal, optional
        Where every decision is written before it is acted on; a journal that already
        holds this experiment is resumed (see the module docstring).
    upload_period : float
        Simulated seconds between a shard's batched uploads, sent in every broadcast (0, the
        default: one upload per shard and sortie); a whole number of the scenario's ``dt``;
        ``on_shard_loss="reassign"`` needs 0 (:func:`check_shard_loss_settings`).
    plan_at_landed_fraction : float
        ``0 < f <= 1``: plan the next sortie once this fraction of the swarm has landed, on
        batch boundaries (default 1: wait for every final upload, as without batches).
    plan_deadline : float or None
        Seconds of ``clock`` after a broadcast at which the next sortie is planned from the
        batches received so far (default None: no deadline; 0 means none too).
    """

    def __init__(self, scenario, strategy, *, transport=None, experiment_id: str, shard_count: int = 1,
                 robots: int | None = None, seed: int = 0, sortie_timeout: float = 120.0,
                 clock=time.monotonic, logger=None, on_sortie=None, on_finish=None, journal=None,
                 shard_loss_timeout: float | None = None, on_shard_loss: str = "fail",
                 upload_period: float = 0.0, plan_at_landed_fraction: float = 1.0,
                 plan_deadline: float | None = None):
        robots = robots if robots is not None else scenario.swarm.robots
        swarm_size(robots, shard_count)                     # limits, before anything is allocated
        seed_value(seed)
        if sortie_timeout is not None:
            timeout_seconds(sortie_timeout, "sortie_timeout")
        self.upload_period = upload_period_value(upload_period, scenario.swarm.dt)
        self.plan_at_landed_fraction = landed_fraction_value(plan_at_landed_fraction)
        self.plan_deadline = plan_deadline_value(plan_deadline)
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
        self.on_shard_loss = check_shard_loss_settings(on_shard_loss, self.shard_loss_timeout,
                                                       upload_period=upload_period)
        self.reassigned: list = []          # every assignment: {"sortie", "share", "assigned_to"}
        self._journaled_assignments: dict = {}   # sortie -> [(share, assigned_to)] from the journal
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
        self._pending_late: dict = {}      # sortie recorded at a cut -> that cut; its late batches still to fold
        self._late_deadline: dict = {}     # such a sortie -> engine clock by which its final batches must be in
        self._offers = 0                   # accepted uploads so far (the run loop's wake-up check)
        self._seen_offers = -1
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
                self._offers += 1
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
        """Missing shares of the open sortie whose shard's heartbeat stopped (see
        :meth:`note_heartbeat`; under ``reassign``, and every shard they were assigned to)."""
        now = self.clock() if now is None else now
        with self.lock:
            return self._lost(self._missing(), now)

    def _missing(self) -> list:
        """Shards whose final upload of the open sortie, or of the earlier sortie recorded at a
        cut and still waiting for its late batches, is not in (lock held)."""
        missing = set(self.collector.missing_shards())
        for i in self._pending_late:
            missing.update(self.collector.missing_shards(i))
        return sorted(missing)

    def _silent(self, shards, now) -> list:
        """Those of ``shards`` silent for more than ``shard_loss_timeout`` s: since their last
        heartbeat, or since the sortie's broadcast when none came after it (lock held)."""
        if self.shard_loss_timeout is None or self._broadcast_clock is None:
            return []
        return [k for k in shards
                if now - max(self._last_beat.get(k, -math.inf), self._broadcast_clock) > self.shard_loss_timeout]

    def _silent_for(self, k, now) -> float:
        """Seconds shard ``k`` has been silent (lock held): under ``fail``, since its last beat
        or the broadcast, whichever is later; under ``reassign``, since its last beat (a shard
        dead since an earlier sortie is lost at once), or the broadcast when it never beat."""
        beat = self._last_beat.get(k)
        if self.on_shard_loss == "reassign" and beat is not None:
            return now - beat
        return now - max(-math.inf if beat is None else beat, self._broadcast_clock)

    def _lost(self, missing, now) -> list:
        """The missing shares of the open sortie whose shard, and every shard they were
        assigned to, has been silent for more than ``shard_loss_timeout`` (lock held)."""
        if self.shard_loss_timeout is None or self._broadcast_clock is None:
            return []
        if self.on_shard_loss == "fail":
            return self._silent(missing, now)
        return [k for k in missing
                if all(self._silent_for(c, now) > self.shard_loss_timeout
                       for c in {k} | self.collector.assignees(k))]

    def _reassignment(self, j, lost, now):
        """``[(share, assigned_to)]`` for the ``lost`` shares of sortie ``j`` (lock held), or
        None when no shard is live: each to :func:`bee_agent.assignment.choose_assignee` of
        the shards heard within ``shard_loss_timeout``, counting the shares already given."""
        live = [k for k in range(self.shard_count)
                if k not in lost and self._silent_for(k, now) <= self.shard_loss_timeout]
        extra: dict = {}
        for r in self.reassigned:
            if r["sortie"] == j:
                extra[r["assigned_to"]] = extra.get(r["assigned_to"], 0) + 1
        plan = []
        for share in lost:
            to = choose_assignee(live, extra)
            if to is None:
                return None
            extra[to] = extra.get(to, 0) + 1
            plan.append((share, to))
        return plan

    def _assign(self, j, share, to, now) -> None:
        """Journal the assignment, then let the collector accept it (lock held)."""
        self._journal({"type": "assignment", "sortie": j, "share": int(share), "assigned_to": int(to)})
        self.collector.assign(share, to)
        self.reassigned.append({"sortie": j, "share": int(share), "assigned_to": int(to)})
        self._deadline = max(self._deadline, now + self.sortie_timeout)
        self.log.warning(f"sortie {j}: shard {share} of {self.shard_count} lost (no heartbeat for more than "
                         f"{self.shard_loss_timeout:g} s); its share is flown by shard {to} (on_shard_loss reassign)")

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
                "robots": self.robots, "seed": self.seed, "sortie_count": self.sortie_count,
                **({"batches": {"upload_period": self.upload_period,
                                "plan_at_landed_fraction": self.plan_at_landed_fraction,
                                "plan_deadline": self.plan_deadline}}
                   if self.upload_period or self.plan_at_landed_fraction < 1 or self.plan_deadline else {})}

    @property
    def sortie_index(self) -> int:
        """The sortie being planned or flown (``beta + 1`` once every sortie is done)."""
        return self.strategy.sortie_index

    def missing_shards(self) -> list:
        with self.lock:
            return self._missing()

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
                    if self.phase == WAITING and self._offers == self._seen_offers and not self._stop.is_set():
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
            self._seen_offers = self._offers
            assignments = None
            c = self.collector
            j = c.sortie_index
            prev = j - 1 if (j - 1) in self._pending_late else None   # recorded at a cut, late batches due
            prev_done = prev is None or c.is_complete(prev)
            cut = self._cut(j, now)
            if cut is not None and prev_done:
                reason = None
                uploads = c.uploads(j)
                late_expected = False
                if cut == "all":
                    total = c.total(j)
                    c.close(j)
                    cut = None
                else:
                    total = c.total(j, cut)
                    uploads = {k: combine_batches(c.batches(j, k)[:v + 1]) for k, v in cut.items() if v >= 0}
                    late_expected = not all(cut[k] >= 0 and c.batches(j, k)[cut[k]].final for k in cut)
                    if not late_expected:
                        c.close(j)
                if prev is not None:
                    c.close(prev)
            else:
                missing = self._missing()
                got = sorted(k for k, u in c.uploads().items() if u.final)
                late_missing = [] if prev_done else c.missing_shards(prev)
                if self._stop.is_set():
                    reason = f"{self._stopped_word()} while waiting for sortie {j} (missing shard(s) {missing})"
                elif late_missing and now >= self._late_deadline.get(prev, self._deadline):
                    reason = (f"sortie {prev}: timed out after {self.sortie_timeout:g} s waiting for the late "
                              f"batches of shard(s) {', '.join(str(k) for k in late_missing)} of {self.shard_count}")
                elif now >= self._deadline:
                    reason = (f"sortie {j}: timed out after {self.sortie_timeout:g} s waiting for upload(s) from "
                              f"shard(s) {', '.join(str(k) for k in missing)} of {self.shard_count} (received "
                              f"from {got if got else 'none'})")
                elif self._lost(missing, now):
                    lost = self._lost(missing, now)
                    reason = (f"sortie {j}: shard(s) {', '.join(str(k) for k in lost)} of {self.shard_count} lost: no "
                              f"heartbeat for more than {self.shard_loss_timeout:g} s (received uploads from "
                              f"{got if got else 'none'})")
                    if self.on_shard_loss == "reassign":
                        plan = self._reassignment(j, lost, now)
                        if plan is not None:
                            for share, to in plan:
                                self._assign(j, share, to, now)
                            assignments = plan
                            reason = None
                        else:
                            reason += "; no live shard left to fly the share(s) (on_shard_loss reassign)"
                else:
                    return False
        if assignments:                          # reassigned: tell the swarm (outside the lock), keep waiting
            for share, to in assignments:
                self.transport.send_assignment(Assignment(self.experiment_id, j, share, to, self.shard_count))
            return True
        if reason is not None:
            self._fail(reason, code=self._exit_on_stop() if self._stop.is_set() else EXIT_FAILED)
            return True
        if prev is not None:
            self._journal({"type": "folded", "sortie": prev})
            self._fold(prev)
        self._record(j, total, uploads, now, cut=cut, late_expected=late_expected)
        return True

    def _cut(self, j, now):
        """Where sortie ``j`` may be recorded now (lock held): ``"all"`` (every final batch is in),
        a cut ``{shard: last batch index}`` (early planning: the landed fraction on a batch boundary,
        else the deadline), or None (keep waiting). The last sortie is always recorded whole."""
        c = self.collector
        last = j >= self.sortie_count
        if not last and self.plan_at_landed_fraction < 1:
            cut = c.landed_cut(j, self.plan_at_landed_fraction)
            if cut is not None:
                return cut
        if c.is_complete(j):
            return "all"
        if not last and self.plan_deadline is not None and self._broadcast_clock is not None \
                and now >= self._broadcast_clock + self.plan_deadline:
            return c.received_cut(j)
        return None

    def _fold(self, i) -> None:
        """Add the late batches of sortie ``i`` (recorded at a cut) to its record, entry and log row."""
        cut = self._pending_late.pop(i)
        self._late_deadline.pop(i, None)
        c = self.collector
        late = c.total(i) - c.total(i, cut)                   # integer counts: exact
        batches = [{"shard": k, "batch": int(b.batch_index), "visits": float(np.sum(b.visits_per_cell)),
                    "robots_landed": int(b.robots_landed), "final": bool(b.final)}
                   for k in range(self.shard_count) for b in c.batches(i, k)[cut.get(k, -1) + 1:]]
        self.strategy.add_late_visits(i, late)
        info = {"cut": {str(k): int(v) for k, v in sorted(cut.items())}, "batches": batches,
                "visits": float(np.sum(late))}
        with self.lock:
            for e in self.entries:
                if e["sortie"] == i:
                    e["late"] = info
                    e["uploaded_total_with_late"] = float(np.sum(self.strategy.records[i - 1].uploaded_visits))
            for r in self.sortie_log:
                if r.sortie == i:
                    r.late_visits = info["visits"]
                    r.late_batches = len(batches)
        self.log.info(f"sortie {i}: {len(batches)} late batch(es), {info['visits']:.0f} visits, added to its record")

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
        assigned: dict = {}
        for r in journal.of_type("assignment"):
            assigned.setdefault(int(r["sortie"]), []).append((int(r["share"]), int(r["assigned_to"])))
        self._journaled_assignments = assigned
        uploads: dict = {}
        for r in journal.of_type("upload"):
            uploads.setdefault(int(r["sortie"]), []).append(upload_from_record(r))
        st = self.strategy
        est = st.drift_estimator
        c = self.collector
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
            c.open_sortie(j, robot_count=self.robots, steps=self.scenario.swarm.steps_per_sortie, keep_previous=True)
            for share, to in assigned.get(j, []):
                c.assign(share, to)
                self.reassigned.append({"sortie": j, "share": share, "assigned_to": to})
            for up in uploads.get(j, []):
                c.offer(up)
        # the decisions, in the order they were taken: a sortie recorded (whole or at a cut), the
        # late batches of a sortie recorded at a cut added to it
        for r in journal.records:
            kind = r.get("type")
            if kind == "folded":
                self._fold(int(r["sortie"]))
                c.close(int(r["sortie"]))
            elif kind == "recorded":
                j = int(r["sortie"])
                cut = cut_from_record(r.get("cut"))
                if cut is None:
                    got, total = c.uploads(j), c.total(j)
                    c.close(j)
                else:
                    total = c.total(j, cut)
                    got = {k: combine_batches(c.batches(j, k)[:v + 1]) for k, v in cut.items() if v >= 0}
                    if r.get("late_expected"):
                        self._pending_late[j] = cut
                    else:
                        c.close(j)
                self._close_sortie(j, total, got, float(r.get("wait_s", 0.0)), cut=cut)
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
                                  battery=sw.battery, upload_period=self.upload_period)
        if j not in self._journaled_broadcasts:
            self._journal({"type": "broadcast", "sortie": j})
            self._journaled_broadcasts.add(j)
        with self.lock:
            if self.collector.sortie_index != j:      # (a resumed open sortie is open already)
                self.collector.open_sortie(j, robot_count=self.robots, steps=self.scenario.swarm.steps_per_sortie,
                                           keep_previous=(j - 1) in self._pending_late)
            self._t_broadcast = time.perf_counter()
            self._broadcast_clock = self.clock()
            self._deadline = self._broadcast_clock + self.sortie_timeout
            for i in self._pending_late:              # (resumed: late batches get this sortie's time)
                self._late_deadline.setdefault(i, self._deadline)
            self.phase = WAITING
            self.lock.notify_all()
        self.transport.send_broadcast(b)
        for share, to in self._journaled_assignments.get(j, []):    # resumed: the same assignments again
            self.transport.send_assignment(Assignment(self.experiment_id, j, share, to, self.shard_count))
        self._status("waiting", f"sortie {j} broadcast; waiting for {self.shard_count} shard(s)")

    def _close_sortie(self, j, total, uploads, wait_s, cut=None):
        """Record sortie ``j``'s total (at ``cut``: the visits up to it) with the strategy and add
        its entry and log row."""
        st = self.strategy
        st.record_upload(j, total, robots_flown=sum(int(u.robots_flown) for u in uploads.values()),
                         robots_returned=sum(int(u.robots_landed) for u in uploads.values()))
        plan_s = self._plan_times.get(j, 0.0)
        entry = sortie_entry(st, j, plan_wall_time=plan_s, micro_wall_time=wait_s)
        if cut is not None:
            entry["cut"] = {"batches": {str(k): int(v) for k, v in sorted(cut.items())},
                            "robots_landed": int(sum(self.collector.batches(j, k)[v].robots_landed
                                                     for k, v in cut.items() if v >= 0)),
                            "visits": float(np.sum(total))}
        row = SortieLogRow(sortie=j, params=st.records[j - 1].params.to_mapping(), visits=float(total.sum()),
                           metrics=entry["metrics_after"], plan_s=plan_s, wait_s=wait_s,
                           shards={str(k): {"robots": u.robots_flown, "landed": u.robots_landed,
                                            "visits": float(np.sum(u.visits_per_cell)),
                                            "wall_time": u.wall_time,
                                            **({"flown_by": u.flier} if u.flier != k else {})}
                                   for k, u in sorted(uploads.items())})
        with self.lock:
            self.entries.append(entry)
            self.sortie_log.append(row)
        return entry

    def _record(self, j, total, uploads, now, cut=None, late_expected=False):
        st = self.strategy
        wait_s = time.perf_counter() - self._t_broadcast
        rec = {"type": "recorded", "sortie": j, "wait_s": wait_s}
        if cut is not None:
            rec.update(cut=cut_record(cut), late_expected=bool(late_expected))
        self._journal(rec)
        entry = self._close_sortie(j, total, uploads, wait_s, cut=cut)
        if late_expected:
            self._pending_late[j] = cut
            self._late_deadline[j] = self._deadline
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
        if self.on_shard_loss != "fail":          # (a fail-policy run log is unchanged)
            info["on_shard_loss"] = self.on_shard_loss
            info["shard_loss_timeout"] = self.shard_loss_timeout
        with self.lock:
            if self.on_shard_loss != "fail":
                info["reassigned"] = [dict(r, lost_shard=r["share"]) for r in self.reassigned]
            info["sorties"] = [r.as_dict() for r in self.sortie_log]
            info["uploads_rejected"] = [list(r) for r in self.rejections]
        info["wall_time"] = self.wall_time()
        return info
