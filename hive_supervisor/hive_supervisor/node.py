"""hive_supervisor_node: the hive on DDS -- the ROS 2 transport of the experiment engine.

It gets the field layout from field_world (``field/get_layout``; the wrong field: exit 2),
builds the strategy (:func:`hive_supervisor.planning.strategy_from_settings`, the object
``pollinate optimize`` drives in process) and an :class:`hive_supervisor.experiment.Experiment`
whose sortie loop runs in a driver thread: broadcasts out on ``hive/sortie``, uploads from
``swarm/upload`` into the engine (a bad one is logged naming the field), status on
``hive/status`` (``planning`` while planning sortie ``j``, ``waiting`` once it is broadcast,
``done``, ``failed``). At the end it writes the result files and the run log
(``ros_run.json``, ``sorties.tsv``) into ``out_dir`` and exits 0 (done) or 1 (a sortie
timed out naming the missing shards, no layout, a planning error). It never learns the
wind. With ``on_shard_loss:=reassign`` a shard lost mid-sortie (heartbeat silent for
``shard_loss_timeout``) has its share flown by a live shard: the engine's assignment is
published, signed, on ``hive/assignment`` (``bee_interfaces/ShareAssignment``; reliable,
keep-all, transient-local) and that shard's upload of the share (``flown_by`` = itself)
is accepted; ``ros_run.json`` lists the assignments under ``reassigned``. Parameters: :data:`DEFAULTS` and :data:`RESUME_DEFAULTS`, documented in
``config/hive_supervisor_node.yaml``; ``upload_period``, ``plan_at_landed_fraction`` and
``plan_deadline`` are the batched uploads and early planning of the engine
(:mod:`hive_supervisor.experiment`; a bad value: exit 2 naming it).

With an ``out_dir``, the engine journals every decision there (``journal.jsonl``,
:mod:`hive_supervisor.journal`); a hive started again on the same ``out_dir`` resumes
the journaled experiment (its experiment id included) and ends with the same results;
``fresh:=true`` starts over, moving the folder's files into ``previous-<timestamp>/``.
SIGINT / SIGTERM end the run as ``interrupted`` (``ros_run.json``), exit status 130 / 143;
the same command resumes it. Uploads that arrive before the engine exists (a restarted
hive receives the shards' transient-local history at once) are held and offered to it.
"""

from __future__ import annotations

import sys
import threading
import uuid

import numpy as np
from rclpy.node import Node

from bee_agent.checks import check_run_settings
from field_world.ros_convert import publishers_of, sign_msg, signature_problem, visit_map_msg
from field_world.signing import load_key
from field_world.ros_runtime import (EXIT_CONFIG, EXIT_FAILED, SIGNAL_EXIT_CODES, Diagnostics, LayoutClient,
                                     declare_parameters, run_node)
from field_world.scenario import load_scenario
from field_world.units import roundtrip_layout
from field_world.topics import (ASSIGNMENT_QOS, ASSIGNMENT_TOPIC, BROADCAST_QOS, HEARTBEAT_QOS, HEARTBEAT_TOPIC, SORTIE_TOPIC, STATUS_QOS, STATUS_TOPIC,
                                UPLOAD_QOS, UPLOAD_TOPIC, VISIT_MAP_QOS, VISIT_MAP_TOPIC)

from .experiment import Experiment, Status, check_shard_loss_settings
from .journal import open_journal
from .parameters import DEFAULT_NODE_BUDGET, RESUME_SPECS, SPECS
from .planning import strategy_from_settings
from .results import write_experiment_files
from .ros_convert import assignment_to_msg, broadcast_to_msg, status_msg, upload_from_msg
from .uploads import DUPLICATE, UploadRejected


DEFAULTS = {
    "scenario": "wind", "strategy": "", "optimizer": "", "budget": 0, "seed": 0, "wind_estimation": False,
    "estimate_failures": False,
    "scheme": "paper", "accounting": "cumulative", "horizon": "single", "target_margin": 0.0, "incremental": False,
    "shard_count": 1, "sortie_timeout": 120.0, "layout_timeout": 60.0, "out_dir": "", "experiment_id": "",
    "robots": 0, "sortie_duration": 0.0, "sorties": 0, "plots": True, "key_file": "", "shard_loss_timeout": 5.0,
    "on_shard_loss": "fail",
    "upload_period": 0.0, "plan_at_landed_fraction": 1.0, "plan_deadline": 0.0,
}

#: Resume parameters: ``fresh`` starts over in ``out_dir`` (old files moved aside, never deleted).
RESUME_DEFAULTS = {"fresh": False}

#: Uploads held while the engine does not exist yet (a restarted hive gets the shards' history).
EARLY_UPLOADS_MAX = 4096


class HiveSupervisorNode(Node):
    """The hive (see the module docstring). ``finished`` is set when the run ended;
    ``exit_code`` then holds the process exit code and ``engine`` the experiment."""

    def __init__(self, *, context=None, node_name: str = "hive_supervisor_node", parameter_overrides=None, **kw):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [], **kw)
        from bee_interfaces.msg import HiveStatus, ShardHeartbeat, ShareAssignment, SortieBroadcast, VisitUpload

        self.config = cfg = declare_parameters(self, DEFAULTS, SPECS)
        check_run_settings(cfg)           # documented maxima: ValueError naming the parameter (exit 2)
        check_shard_loss_settings(cfg["on_shard_loss"], cfg["shard_loss_timeout"] or None,   # exit 2, one line
                                  upload_period=cfg.get("upload_period", 0.0))
        scenario = load_scenario(cfg["scenario"])
        over = {k: cfg[k] for k in ("robots", "sortie_duration", "sorties") if cfg[k]}
        self.scenario = scenario.with_overrides(**over) if over else scenario
        for name in ("shard_count", "sortie_timeout"):
            if not cfg[name] > 0:
                raise ValueError(f"{name}: must be > 0, got {cfg[name]}")
        # incremental: budget is the refinement's per plan (0: the planner's INCREMENTAL_REFINE)
        self.budget = cfg["budget"] or (None if cfg["incremental"] else DEFAULT_NODE_BUDGET)
        self.key = load_key(cfg["key_file"])   # SigningError (a ValueError): exit 2
        self.signature_rejections: list = []   # (field, reason) of uploads refused for their signature
        self.journal = self._open_journal(cfg)
        self.experiment_id = (cfg["experiment_id"] or (self.journal and self.journal.experiment_id)
                              or f"{self.scenario.name}-seed{cfg['seed']}-{uuid.uuid4().hex[:8]}")
        self._early_uploads: list = []
        self.engine: Experiment | None = None
        self.result = None                # the run record once done (the in-process loop's shape)
        self.exit_code = None
        self.finished = threading.Event()
        self._driver = None
        self._closing = False
        self.broadcast_pub = self.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
        self.status_pub = self.create_publisher(HiveStatus, STATUS_TOPIC, STATUS_QOS)
        self.assignment_pub = self.create_publisher(ShareAssignment, ASSIGNMENT_TOPIC, ASSIGNMENT_QOS)
        from nav_msgs.msg import OccupancyGrid
        self.visit_map_pub = self.create_publisher(OccupancyGrid, VISIT_MAP_TOPIC, VISIT_MAP_QOS)
        self._last_status = None
        self._mapped_sorties = -1
        self.diagnostics = Diagnostics(self, "experiment", self._diagnose)
        self.create_subscription(VisitUpload, UPLOAD_TOPIC, self._on_upload, UPLOAD_QOS)
        self.create_subscription(ShardHeartbeat, HEARTBEAT_TOPIC, self._on_heartbeat, HEARTBEAT_QOS)
        self.publish_status(Status(self.experiment_id, "planning", 0, self.scenario.objective.sorties,
                                   message="waiting for the field layout"))
        self.layout_client = LayoutClient(self, on_layout=self._on_layout, on_failure=self._end,
                                          timeout=cfg["layout_timeout"])
        self.get_logger().info(
            f"experiment {self.experiment_id!r}: scenario {self.scenario.name!r}, "
            f"{cfg['strategy'] or self.scenario.objective.strategy} loop, {self.scenario.objective.sorties} sorties "
            f"of {self.scenario.swarm.sortie_duration} s, N={self.scenario.swarm.robots} robots in "
            f"{cfg['shard_count']} shard(s), seed {cfg['seed']}, budget {self.budget}")

    # ------------------------------------------------------------ the transport
    def send_broadcast(self, broadcast):
        def make():
            msg = broadcast_to_msg(broadcast, stamp=self.get_clock().now().to_msg())
            return sign_msg(msg, self.key) if self.key is not None else msg
        self._publish(self.broadcast_pub, make)

    def send_assignment(self, assignment):
        """Publish (signed) the engine's assignment of a lost shard's share to a live shard."""
        def make():
            msg = assignment_to_msg(assignment, stamp=self.get_clock().now().to_msg())
            return sign_msg(msg, self.key) if self.key is not None else msg
        self._publish(self.assignment_pub, make)

    def publish_status(self, status: Status):
        self._last_status = status
        stamp = self.get_clock().now().to_msg()
        if not self._publish(self.status_pub, lambda: status_msg(status, stamp=stamp)):
            return
        try:
            self.diagnostics.publish()                             # a state change shows at once
        except Exception:           # a signal shut the context down after the status went out
            if self.context.ok() and not self._closing:
                raise
            return
        st = self.engine.strategy if self.engine is not None else None
        flown = sum(r.uploaded_visits is not None for r in st.records) if st is not None else 0
        if st is not None and flown != self._mapped_sorties:     # the live view: after every sortie
            self._mapped_sorties = flown
            self._publish(self.visit_map_pub, lambda: visit_map_msg(self.scenario.layout, st.recorded_visits,
                                                                    stamp=stamp))

    def _publish(self, pub, make_msg) -> bool:
        """Publish unless the node is closing or a signal shut the context down (then the
        interrupt path ends the run; a publish racing that shutdown is not a failure).
        Returns whether it published."""
        if self._closing or not self.context.ok():
            return False
        try:
            pub.publish(make_msg())
        except Exception:
            if self.context.ok():
                raise
            return False
        return True

    def _diagnose(self):
        s = self._last_status
        missing = self.engine.missing_shards() if self.engine is not None and s and s.state == "waiting" else []
        level = 2 if s and s.state == "failed" else (1 if missing and s and s.state == "waiting" else 0)
        return level, (s.message if s else "starting"), {
            "state": s.state if s else "starting", "sortie": s.sortie_index if s else 0,
            "sorties": s.sortie_count if s else 0, "missing_shards": ",".join(map(str, missing)),
            "experiment_id": self.experiment_id}

    def _on_heartbeat(self, msg):
        """A shard's "still alive" (signed like an upload); one of another experiment is not ours."""
        if self.engine is None or msg.experiment_id not in ("", self.experiment_id) \
                or msg.shard_count != self.engine.shard_count:
            return
        if self.key is not None and signature_problem(msg, self.key):
            return
        self.engine.note_heartbeat(msg.shard_index)

    def _on_upload(self, msg):
        up = upload_from_msg(msg)
        what = (f"upload (experiment {up.experiment_id!r}, sortie {up.sortie_index}, shard {up.shard_index}"
                + (f", flown by shard {up.flier}" if up.flier != up.shard_index else "")
                + ("" if up.batch_index == 0 and up.final else
                   f", batch {up.batch_index}{' final' if up.final else ''}, {up.robots_landed} landed") + ")")
        problem = signature_problem(msg, self.key) if self.key is not None else None
        if problem:                            # forged or foreign: changes nothing
            self.signature_rejections.append(("signature", problem))
            if self.engine is not None:
                self.engine.note_rejection("signature", problem)
            return self.get_logger().warning(f"rejected {what}: signature: {problem}; publishers on {UPLOAD_TOPIC}: "
                                             f"{publishers_of(self, UPLOAD_TOPIC)}")
        if self.engine is None:
            if self.exit_code is None and len(self._early_uploads) < EARLY_UPLOADS_MAX:
                self._early_uploads.append(msg)      # offered once the engine exists (resume)
                return
            return self.get_logger().warning(f"rejected {what}: sortie_index: no sortie was broadcast yet")
        try:
            verdict = self.engine.offer_upload(up)
        except UploadRejected as exc:
            self.get_logger().warning(f"rejected {what}: {exc.field}: {exc.reason}")
            return
        if verdict == DUPLICATE:
            self.get_logger().info(f"duplicate {what} ignored (identical)")
        else:
            self.get_logger().info(f"accepted {what}: {up.robots_flown} robots, "
                                   f"{float(np.sum(up.visits_per_cell)):.0f} visits; missing "
                                   f"{self.engine.missing_shards() or 'none'}")

    # ------------------------------------------------------------ the experiment
    def _on_layout(self, layout):
        sc, cfg = self.scenario, self.config
        if not layout.same_as(roundtrip_layout(sc.layout)):     # the field as it crosses the wire (m)
            return self._end(f"the layout served ({layout.nx} x {layout.ny} cells, Q={layout.num_rows}) is not the "
                             f"field of scenario {sc.name!r} ({sc.layout.nx} x {sc.layout.ny}, "
                             f"Q={sc.layout.num_rows}); start field_world with the same scenario", EXIT_CONFIG)
        try:
            strategy = strategy_from_settings(sc, cfg, budget=self.budget)
        except ValueError as exc:
            return self._end(f"bad parameters: {exc}", EXIT_CONFIG)
        try:
            self.engine = Experiment(sc, strategy, transport=self, experiment_id=self.experiment_id,
                                     shard_count=cfg["shard_count"], seed=cfg["seed"],
                                     sortie_timeout=cfg["sortie_timeout"], logger=self.get_logger(),
                                     shard_loss_timeout=cfg["shard_loss_timeout"] or None,
                                     on_shard_loss=cfg["on_shard_loss"],
                                     on_finish=self._write_results, journal=self.journal,
                                     upload_period=cfg["upload_period"],
                                     plan_at_landed_fraction=cfg["plan_at_landed_fraction"],
                                     plan_deadline=cfg["plan_deadline"] or None)
        except ValueError as exc:          # a journal of another experiment in out_dir
            return self._end(str(exc), EXIT_CONFIG)
        self._offer_early_uploads()
        self._driver = threading.Thread(target=self._drive, name="hive-driver", daemon=True)
        self._driver.start()

    def _drive(self):
        code = self.engine.run()
        if self.engine.error_traceback:
            self.get_logger().error(self.engine.error_traceback)
        self.get_logger().info(self.engine.message + (f"; results in {self.config['out_dir']}"
                                                      if self.config["out_dir"] else ""))
        self.exit_code = code
        self.finished.set()

    def _write_results(self, engine):
        """``on_finish`` of the engine: the run record and the result files."""
        ids = {"transport": "ros2", "experiment_id": self.experiment_id}
        if engine.exit_code == 0:
            self.result = {**engine.record(), **ids}
        if self.config["out_dir"]:
            write_experiment_files(self.config["out_dir"], engine, self.result, plots=self.config["plots"],
                                   source="hive_supervisor_node (ROS 2)", extra=ids,
                                   run_log_extra={"budget": self.budget})

    def _end(self, message, code=EXIT_FAILED):
        """The experiment cannot begin (no layout, the wrong field, bad parameters)."""
        self.get_logger().error(f"experiment {self.experiment_id!r} failed: {message}")
        self.publish_status(Status(self.experiment_id, "failed", 0, self.scenario.objective.sorties, message=message))
        self.exit_code = code
        self.finished.set()

    def stop(self):
        """Ask the experiment to stop (test tear-down)."""
        if self.engine is not None:
            self.engine.stop()

    # ------------------------------------------------------------ journal, resume, interrupt
    def _open_journal(self, cfg):
        """The journal in ``out_dir`` (None without one); ``fresh`` moves old files aside first."""
        fresh = declare_parameters(self, RESUME_DEFAULTS, RESUME_SPECS)["fresh"]
        journal = open_journal(cfg["out_dir"], fresh=fresh, experiment_id=cfg["experiment_id"])
        if journal is not None and journal.experiment_id:
            self.get_logger().info(f"resuming experiment {journal.experiment_id!r} from {journal.path}")
        return journal

    def _offer_early_uploads(self):
        early, self._early_uploads = self._early_uploads, []
        for msg in early:
            self._on_upload(msg)

    def interrupt(self, code):
        """SIGINT/SIGTERM (``run_node``): end the run as ``interrupted`` with exit ``code``,
        keeping the recorded sorties and the journal, and write the run log. A driver still
        inside the planner cannot be stopped; the run log is then written from here."""
        self._closing = True               # the context is shut down: publish nothing more
        engine = self.engine
        if engine is None:
            return
        engine.interrupt(code)
        if self._driver is not None:
            self._driver.join(timeout=1.0)
        if not engine.finished:
            engine.end_interrupted()
        self.exit_code = code

    def destroy_node(self):
        self._closing = True              # a driver thread still planning publishes nothing more
        self.stop()
        if self._driver is not None:      # (an interrupted run's driver may be stuck in the planner)
            self._driver.join(timeout=0.2 if self.engine is not None and self.engine.finished else 2.0)
        if self.journal is not None and (self._driver is None or not self._driver.is_alive()):
            self.journal.close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(HiveSupervisorNode, name="hive_supervisor_node", args=args, interrupted_code=SIGNAL_EXIT_CODES)


if __name__ == "__main__":
    sys.exit(main())
