"""swarm_sim_node: one simulator shard of the robot swarm on DDS (a :class:`swarm_sim.shard.Shard`),
a lifecycle node: ``configure`` asks for the layout, ``activate`` flies broadcasts, ``deactivate``
holds them (``autostart``, default true, does the first two itself; see docs/ROS.md).

The shard knows only what a real swarm would: the field layout (asked from
field_world's ``field/get_layout`` service at start-up, never read from a scenario
file), the broadcast parameters of each sortie, and its own environment (the wind,
which the hive never sees). For every accepted broadcast it flies its share of the
robots (:meth:`Shard.fly`) and publishes the upload. When the hive reassigns a lost
shard's share to this one (``hive/assignment``, ``bee_interfaces/ShareAssignment``, signed;
the hive's ``on_shard_loss:=reassign``), it flies that share after its own, from the lost
share's own stream, and uploads it separately (``shard_index`` = the share, ``flown_by`` =
this shard); an assignment that comes before its sortie's broadcast is held until then.

Parameters (``swarm_sim/config/swarm_sim_node.yaml``; defaults = the built-in
``wind`` scenario):

* ``shard_index`` (int, 0), ``shard_count`` (int, 1): this shard is ``k`` of ``K``;
* ``wind_x``, ``wind_y`` (float, 1.0 / -2.0 ft/s): the wind the robots feel;
* ``backend`` (``auto`` | ``numpy`` | ``numba``), ``boundary``
  (``unbounded`` | ``absorbing``): micro-model options;
* ``experiment_id`` (string, ``""``): follow only this experiment; empty = follow the
  first experiment broadcast;
* ``layout_timeout`` (float s, 60): give up (exit 1) when no layout arrives by then;
* ``poses_rate`` (float Hz, 2; 0 = off), ``poses_max`` (int, 500), ``frame_id`` (``field``):
  the live view, snapshots of the robots' positions during a sortie on ``~/poses``
  (:mod:`swarm_sim.live_view`).

``k_fly``, ``dt``, ``t_s``, ``N``, ``K`` and the seed come in each broadcast.

Interfaces and QoS (see docs/ROS.md; names in :mod:`field_world.topics`): subscribes
``hive/sortie`` (``SortieBroadcast``; reliable, transient-local, depth 1: a shard that
starts late still receives the current sortie); publishes ``swarm/upload``
(``VisitUpload``; reliable, keep-all, transient-local: never dropped) and ``~/poses``
(``geometry_msgs/PoseArray``, m, reliable, volatile, keep-last 1); calls
``field/get_layout``; subscribes ``hive/assignment`` (reliable, keep-all, transient-local).

Threading: a sortie runs in a worker thread (one at a time, in order), never in the
executor, so the node keeps answering (parameter services, further broadcasts) while
it computes. An invalid broadcast is rejected with a warning naming the field; a
duplicate or stale sortie index is ignored with a warning; neither changes state.
"""

from __future__ import annotations

import concurrent.futures
import sys
import threading

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from bee_agent.assignment import AssignmentRejected
from bee_agent.broadcast import FLY, BroadcastRejected
from field_world.ros_runtime import EXIT_FAILED, Diagnostics, LayoutClient, declare_parameters, run_node
from field_world.topics import (ASSIGNMENT_QOS, ASSIGNMENT_TOPIC, BROADCAST_READER_QOS, HEARTBEAT_QOS, HEARTBEAT_TOPIC, POSES_QOS, POSES_TOPIC,
                                SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC)

from field_world.ros_convert import publishers_of, sign_msg, signature_problem
from field_world.signing import load_key

from .live_view import PoseSnapshots
from .ros_convert import assignment_from_msg, broadcast_from_msg, pose_array_msg, upload_to_msg
from .parameters import SPECS
from .shard import Shard, check_shard_settings

DEFAULTS = {"shard_index": 0, "shard_count": 1, "wind_x": 1.0, "wind_y": -2.0, "backend": "auto",
            "boundary": "unbounded", "experiment_id": "", "layout_timeout": 60.0, "autostart": True,
            "key_file": "", "heartbeat_period": 0.5, "poses_rate": 2.0, "poses_max": 500, "frame_id": "field"}


class SwarmSimNode(LifecycleNode):
    """One simulator shard (see the module docstring), a managed (lifecycle) node."""

    def __init__(self, *, context=None, node_name: str = "swarm_sim_node", parameter_overrides=None, **kw):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [], **kw)
        from bee_interfaces.msg import ShardHeartbeat, ShareAssignment, SortieBroadcast, VisitUpload

        self._SortieBroadcast = SortieBroadcast
        self._ShareAssignment = ShareAssignment
        self._ShardHeartbeat = ShardHeartbeat
        self.config = cfg = declare_parameters(self, DEFAULTS, SPECS)
        check_shard_settings(shard_index=cfg["shard_index"], shard_count=cfg["shard_count"],   # ValueError: exit 2
                             backend=cfg["backend"], boundary=cfg["boundary"])
        self.shard_index, self.shard_count = cfg["shard_index"], cfg["shard_count"]
        self.key = load_key(cfg["key_file"])   # SigningError (a ValueError): exit 2
        self.wind = (cfg["wind_x"], cfg["wind_y"])
        self.shard: Shard | None = None
        self.exit_code = None             # set to 1 when the layout never comes
        self.flown: list = []             # (sortie_index, visits) of every sortie uploaded, in order
        self.flown_for: list = []         # (sortie_index, share, visits) of every reassigned share uploaded
        self.last_robots = 0              # robots flown in the last sortie
        self.rejected: list = []          # (field, reason) of every rejected broadcast
        self.ignored: list = []           # reasons of every ignored (duplicate/stale) broadcast
        self._lock = threading.Lock()
        self._pending = 0                 # sorties queued or running in the worker
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1,
                                                             thread_name_prefix=f"shard{self.shard_index}")
        self._VisitUpload = VisitUpload
        self.active = False               # lifecycle state active: broadcasts are flown
        self._held = None                 # the last broadcast that came while inactive
        self._held_assignments: list = []  # assignments that came while inactive
        self.layout_client = None
        self.poses_pub = None             # the live view's publisher (poses_rate > 0)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.diagnostics = Diagnostics(self, f"shard {self.shard_index} of {self.shard_count}", self._diagnose)
        if cfg["autostart"]:
            self.trigger_configure()
            self.trigger_activate()

    # ------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        """unconfigured -> inactive: the upload publisher, and the layout asked from field_world."""
        self.upload_pub = self.create_publisher(self._VisitUpload, UPLOAD_TOPIC, UPLOAD_QOS)
        if self.config["heartbeat_period"] > 0:         # the hive notices a silent shard within seconds
            self.heartbeat_pub = self.create_publisher(self._ShardHeartbeat, HEARTBEAT_TOPIC, HEARTBEAT_QOS)
            self.create_timer(self.config["heartbeat_period"], self._beat)
        if self.config["poses_rate"] > 0:
            from geometry_msgs.msg import PoseArray
            self.poses_pub = self.create_publisher(PoseArray, POSES_TOPIC, POSES_QOS)
        self.layout_client = LayoutClient(self, on_layout=self._on_layout, on_failure=self._on_no_layout,
                                          timeout=self.config["layout_timeout"])
        self.get_logger().info(f"shard {self.shard_index} of {self.shard_count}: wind {self.wind}, backend "
                               f"{self.config['backend']}; waiting for the field layout on {self.layout_client.service}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """inactive -> active: broadcasts are flown again, first the one held while inactive."""
        self.active = True
        held, self._held = self._held, None
        if held is not None:
            self._on_broadcast(held)
        held_a, self._held_assignments = self._held_assignments, []
        for msg in held_a:
            self._on_assignment(msg)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """active -> inactive: out of service; a sortie in flight still uploads, a new broadcast waits."""
        self.active = False
        return TransitionCallbackReturn.SUCCESS

    def _beat(self):
        msg = self._ShardHeartbeat(shard_index=self.shard_index, shard_count=self.shard_count, busy=self.busy)
        msg.header.stamp = self.get_clock().now().to_msg()
        if self.shard is not None:
            msg.experiment_id = self.shard.tracker.experiment_id
            msg.sortie_index = int(self.shard.tracker.last_sortie)
        self.heartbeat_pub.publish(sign_msg(msg, self.key) if self.key is not None else msg)

    @property
    def busy(self) -> bool:
        """True while a sortie is queued or being simulated."""
        with self._lock:
            return self._pending > 0

    def _diagnose(self):
        last = self.flown[-1][0] if self.flown else 0
        level = 0 if self.shard is not None else 1
        return level, ("flying" if self.busy else "idle") if self.shard is not None else "waiting for the layout", {
            "last_sortie": last, "robots": self.last_robots, "rejected_messages": len(self.rejected),
            "ignored_messages": len(self.ignored), "wind_x": self.wind[0], "wind_y": self.wind[1]}

    def _on_parameters_set(self, params):
        """A new wind (accepted by the descriptors' type and range) flies from the next sortie."""
        changed = {p.name: float(p.value) for p in params if p.name in ("wind_x", "wind_y")}
        if changed:
            self.wind = (changed.get("wind_x", self.wind[0]), changed.get("wind_y", self.wind[1]))
            self.config.update(changed)
            if self.shard is not None:
                self.shard.set_wind(self.wind)
            self.get_logger().info(f"wind set to {self.wind} ft/s (from the next sortie)")

    def _on_no_layout(self, message):
        self.get_logger().error(message)
        self.exit_code = EXIT_FAILED

    def _on_layout(self, layout):
        cfg = self.config
        self.shard = Shard(layout, shard_index=self.shard_index, shard_count=self.shard_count, wind=self.wind,
                           backend=cfg["backend"], boundary=cfg["boundary"], experiment_id=cfg["experiment_id"])
        self.create_subscription(self._SortieBroadcast, SORTIE_TOPIC, self._on_broadcast, BROADCAST_READER_QOS)
        self.create_subscription(self._ShareAssignment, ASSIGNMENT_TOPIC, self._on_assignment, ASSIGNMENT_QOS)
        self.get_logger().info(f"layout: {layout.nx} x {layout.ny} cells, Q={layout.num_rows}; listening on "
                               f"{SORTIE_TOPIC}")
        self._worker.submit(self._run_logged, self.shard.warm_up, "micro-model warm-up")

    def _signed(self, msg, what: str, topic: str) -> bool:
        """True when ``msg`` carries a valid signature under the run's key (or the run signs
        nothing); else the refusal is recorded and logged with the topic's publishers (their
        endpoint GIDs) and False: the message changes no state."""
        if self.key is None:
            return True
        problem = signature_problem(msg, self.key)
        if problem:
            self.rejected.append(("signature", problem))
            self.get_logger().warning(f"rejected {what}: signature: {problem}; publishers on {topic}: "
                                      f"{publishers_of(self, topic)}")
        return not problem

    def _on_broadcast(self, msg):
        if not self.active:                    # held (no state change) until the shard is activated again
            self._held = msg
            return self.get_logger().info("broadcast held: this shard is inactive (ros2 lifecycle set ... activate)")
        if not self._signed(msg, f"broadcast (experiment {msg.experiment_id!r}, sortie {msg.sortie_index})",
                            SORTIE_TOPIC):
            return
        b = broadcast_from_msg(msg)
        try:
            verdict, detail = self.shard.decide(b)
        except BroadcastRejected as exc:
            self.rejected.append((exc.field, exc.reason))
            self.get_logger().warning(f"rejected broadcast (experiment {b.experiment_id!r}, sortie "
                                      f"{b.sortie_index}): {exc.field}: {exc.reason}")
            return
        if verdict != FLY:
            self.ignored.append(detail)
            self.get_logger().warning(f"ignored broadcast: {detail}")
            return
        with self._lock:
            self._pending += 1
        self.get_logger().info(f"sortie {b.sortie_index}/{b.sortie_count} of {b.experiment_id!r}: flying "
                               f"{self.shard.share(b.robot_count)} of {b.robot_count} robots for "
                               f"{b.sortie_duration} s ({detail!r})")
        self._worker.submit(self._fly, b, detail)
        for share in self.shard.take_held():           # assignments that came before this broadcast
            self._submit_share(b, detail, share)

    def _on_assignment(self, msg):
        """The hive hands a lost shard's share to a shard: fly it (after the own share) when it is ours."""
        if self.shard is None:
            return
        if not self.active:
            self._held_assignments.append(msg)
            return
        if not self._signed(msg, f"assignment (sortie {msg.sortie_index}, share {msg.share_index})", ASSIGNMENT_TOPIC):
            return
        a = assignment_from_msg(msg)
        try:
            verdict, detail = self.shard.decide_assignment(a)
        except AssignmentRejected as exc:
            self.rejected.append((exc.field, exc.reason))
            return self.get_logger().warning(f"rejected assignment (sortie {a.sortie_index}, share {a.share_index}): "
                                             f"{exc.field}: {exc.reason}")
        if verdict == FLY:
            self._submit_share(self.shard.tracker.last, self.shard.last_params, detail)
        elif a.assigned_to == self.shard_index:
            self.get_logger().info(f"assignment of share {a.share_index} of sortie {a.sortie_index}: {detail}")

    def _submit_share(self, b, params, share):
        with self._lock:
            self._pending += 1
        self.get_logger().warning(f"sortie {b.sortie_index}: flying shard {share}'s share too (reassigned by the hive)")
        self._worker.submit(self._fly, b, params, share)

    def _publish_upload(self, up):
        """Publish one upload (a batch, or the sortie's only upload), signed."""
        out = upload_to_msg(up, stamp=self.get_clock().now().to_msg())
        self.upload_pub.publish(sign_msg(out, self.key) if self.key is not None else out)
        if not up.final:
            self.get_logger().info(f"sortie {up.sortie_index}: batch {up.batch_index} uploaded at t = "
                                   f"{up.simulated_time:g} s: {up.visits_per_cell.sum():.0f} visits, "
                                   f"{up.robots_landed} robots landed so far")

    def _fly(self, b, params, share=None):
        """Worker thread: fly the shard's robots (or the reassigned ``share``, from its own
        stream, no live view) and publish the upload -- with the broadcast's ``upload_period``
        > 0, each batch as soon as the micro model reaches its boundary."""
        try:
            if share is None:
                ups = self.shard.fly_batches(b, params, on_batch=self._publish_upload, progress=self._live_view(b))
            else:
                ups = self.shard.fly_batches(b, params, on_batch=self._publish_upload, share_index=share)
            up = ups[-1]
            visits = ups[0].visits_per_cell
            for u in ups[1:]:
                visits = visits + u.visits_per_cell
            self.last_robots = up.robots_flown
            if share is None:
                self.flown.append((b.sortie_index, visits))
            else:
                self.flown_for.append((b.sortie_index, share, visits))
            self.get_logger().info(f"sortie {b.sortie_index}: uploaded {visits.sum():.0f} visits of "
                                   f"{up.robots_flown} robots in {len(ups)} batch(es)"
                                   + (f" (share {share}, flown for the lost shard)" if share is not None else "")
                                   + f" ({up.wall_time:.2f} s)")
        except Exception as exc:  # keep the node alive; the hive times out and names this shard
            self.get_logger().error(f"sortie {b.sortie_index} failed: {type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._pending -= 1

    def _live_view(self, b):
        """The progress hook publishing this sortie's snapshots on ~/poses (None when off)."""
        if self.poses_pub is None:
            return None
        frame = self.config["frame_id"]
        emit = lambda step, x, y: self.poses_pub.publish(  # noqa: E731
            pose_array_msg(x, y, frame_id=frame, stamp=self.get_clock().now().to_msg()))
        return PoseSnapshots(emit, rate=self.config["poses_rate"], max_poses=self.config["poses_max"],
                             n_robots=self.shard.share(b.robot_count),
                             n_steps=self.shard.model(b).steps).progress

    def _run_logged(self, fn, what):
        try:
            fn()
        except Exception as exc:  # pragma: no cover - the real sortie will report it
            self.get_logger().warning(f"{what} failed: {exc}")

    def destroy_node(self):
        self._worker.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(SwarmSimNode, name="swarm_sim_node", args=args)


if __name__ == "__main__":
    sys.exit(main())
