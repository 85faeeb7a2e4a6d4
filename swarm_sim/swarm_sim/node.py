"""swarm_sim_node: one simulator shard of the robot swarm.

The shard knows only what a real swarm would: the field layout (asked from
field_world's ``field/get_layout`` service at start-up, never read from a scenario
file), the broadcast parameters of each sortie, and its own environment (the wind,
which the hive never sees). For every accepted broadcast it simulates its share
``shard_share(N, k, K)`` of the ``N`` robots with the micro model
(:class:`swarm_sim.micro.MicroModel`) and the random stream ``(seed, sortie_index,
run 0, shard k)`` -- exactly what ``hive_supervisor.offline`` does in process -- and
uploads its per-cell visit counts.

Parameters (``swarm_sim/config/swarm_sim_node.yaml``; defaults = the built-in
``wind`` scenario):

* ``shard_index`` (int, 0), ``shard_count`` (int, 1): this shard is ``k`` of ``K``;
* ``wind_x``, ``wind_y`` (float, 1.0 / -2.0 ft/s): the wind the robots feel;
* ``backend`` (``auto`` | ``numpy`` | ``numba``), ``boundary``
  (``unbounded`` | ``absorbing``): micro-model options;
* ``experiment_id`` (string, ``""``): follow only this experiment; empty = follow the
  first experiment broadcast;
* ``layout_timeout`` (float s, 60): give up (exit 1) when no layout arrives by then.

``k_fly``, ``dt``, ``t_s``, ``N``, ``K`` and the seed come in each broadcast.

Interfaces and QoS (see docs/ROS.md):

* subscribes ``hive/sortie`` (``SortieBroadcast``): reliable, transient-local, depth 1 --
  a shard that starts late still receives the current sortie;
* publishes ``swarm/upload`` (``VisitUpload``): reliable, keep-all, transient-local --
  no upload is dropped, even one published before the hive's reader matched;
* calls ``field/get_layout`` (``GetFieldLayout``).

Threading: a sortie runs in a worker thread (one at a time, in order), never in the
executor, so the node keeps answering (parameter services, further broadcasts, ...)
while it computes. Invalid broadcasts are rejected with a warning naming the field;
a duplicate or stale sortie index is ignored with a warning; neither changes state.
"""

from __future__ import annotations

import concurrent.futures
import sys
import threading
import time

import rclpy
import rclpy.executors
from rclpy.node import Node

from bee_agent.broadcast import FLY, BroadcastRejected, BroadcastTracker
from field_world.ros_convert import declare_parameters, exit_watchdog, layout_from_msg
from field_world.topics import BROADCAST_QOS, LAYOUT_SERVICE, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC

from .micro import BACKENDS, BOUNDARIES, MicroModel, shard_share
from .ros_convert import broadcast_from_msg, upload_msg

DEFAULTS = {
    "shard_index": 0,
    "shard_count": 1,
    "wind_x": 1.0,
    "wind_y": -2.0,
    "backend": "auto",
    "boundary": "unbounded",
    "experiment_id": "",
    "layout_timeout": 60.0,
}


class SwarmSimNode(Node):
    """One simulator shard (see the module docstring)."""

    def __init__(self, *, context=None, node_name: str = "swarm_sim_node", parameter_overrides=None, **kw):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [], **kw)
        from bee_interfaces.msg import SortieBroadcast, VisitUpload
        from bee_interfaces.srv import GetFieldLayout

        self._SortieBroadcast = SortieBroadcast
        cfg = declare_parameters(self, DEFAULTS)
        self.config = cfg
        self.shard_index = cfg["shard_index"]
        self.shard_count = cfg["shard_count"]
        if self.shard_count < 1 or not 0 <= self.shard_index < self.shard_count:
            raise ValueError(f"shard_index: {self.shard_index} outside 0..{self.shard_count - 1} "
                             f"(shard_count={self.shard_count})")
        if cfg["backend"] not in BACKENDS:
            raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {cfg['backend']!r}")
        if cfg["boundary"] not in BOUNDARIES:
            raise ValueError(f"boundary: expected one of {', '.join(BOUNDARIES)}, got {cfg['boundary']!r}")
        self.wind = (cfg["wind_x"], cfg["wind_y"])

        self.layout = None
        self.tracker: BroadcastTracker | None = None
        self.failed = False               # True when the layout never came (main exits 1)
        self.flown: list = []             # (sortie_index, visits) of every sortie uploaded, in order
        self.rejected: list = []          # (field, reason) of every rejected broadcast
        self.ignored: list = []           # reasons of every ignored (duplicate/stale) broadcast
        self._lock = threading.Lock()
        self._pending = 0                 # sorties queued or running in the worker
        self._models: dict = {}
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"shard{self.shard_index}")

        self.upload_pub = self.create_publisher(VisitUpload, UPLOAD_TOPIC, UPLOAD_QOS)
        self.sortie_sub = None
        self.layout_client = self.create_client(GetFieldLayout, LAYOUT_SERVICE)
        self._layout_request = GetFieldLayout.Request()
        self._layout_future = None
        self._t_start = time.monotonic()
        self._layout_timer = self.create_timer(0.1, self._poll_layout)
        self.get_logger().info(f"shard {self.shard_index} of {self.shard_count}: wind {self.wind}, backend "
                               f"{cfg['backend']}; waiting for the field layout on {LAYOUT_SERVICE}")

    # ---------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """True while a sortie is queued or being simulated."""
        with self._lock:
            return self._pending > 0

    def _poll_layout(self):
        """Timer: request the layout until it arrives, then subscribe to broadcasts."""
        if self.layout is not None:
            return
        if self._layout_future is None:
            if self.layout_client.service_is_ready():
                self._layout_future = self.layout_client.call_async(self._layout_request)
        elif self._layout_future.done():
            exc = self._layout_future.exception()
            if exc is not None:
                self.get_logger().warning(f"layout request failed ({exc}); retrying")
                self._layout_future = None
            else:
                self._on_layout(self._layout_future.result().layout)
                return
        if time.monotonic() - self._t_start > self.config["layout_timeout"]:
            self.get_logger().error(f"no field layout from {LAYOUT_SERVICE} within "
                                    f"{self.config['layout_timeout']} s; is field_world_node running?")
            self.failed = True
            self._layout_timer.cancel()

    def _on_layout(self, msg):
        try:
            layout = layout_from_msg(msg)
        except ValueError as exc:
            self.get_logger().error(f"the field layout from {LAYOUT_SERVICE} is invalid: {exc}")
            self.failed = True
            self._layout_timer.cancel()
            return
        self._layout_timer.cancel()
        self.layout = layout
        self.tracker = BroadcastTracker(layout, shard_index=self.shard_index, shard_count=self.shard_count,
                                        experiment_id=self.config["experiment_id"])
        self.sortie_sub = self.create_subscription(self._SortieBroadcast, SORTIE_TOPIC, self._on_broadcast,
                                                   BROADCAST_QOS)
        self.get_logger().info(f"layout: {layout.nx} x {layout.ny} cells, Q={layout.num_rows}; listening on "
                               f"{SORTIE_TOPIC}")
        self._worker.submit(self._warm_up)

    def _warm_up(self):
        """Worker thread, once: load/compile the micro model's kernels (a one-robot,
        one-step sortie) while the hive is still planning sortie 1. Uses no RNG stream of
        any experiment, so it changes no result."""
        try:
            from bee_agent.params import SortieParams

            q = self.layout.num_rows
            model = MicroModel(self.layout, k_fly=0.2, sortie_duration=0.05, dt=0.05, wind=self.wind,
                               boundary=self.config["boundary"], backend=self.config["backend"])
            model.simulate(SortieParams(1.0, 1.0, [0.5] * q, 0.0, 0.0, 1), 1, seed=0, steps=1)
        except Exception as exc:  # pragma: no cover - the real sortie will report it
            self.get_logger().warning(f"micro-model warm-up failed: {exc}")

    # ---------------------------------------------------------------------------------
    def _on_broadcast(self, msg):
        b = broadcast_from_msg(msg)
        try:
            verdict, detail = self.tracker.decide(b)
        except BroadcastRejected as exc:
            self.rejected.append((exc.field, exc.reason))
            self.get_logger().warning(f"rejected broadcast (experiment {b.experiment_id!r}, sortie "
                                      f"{b.sortie_index}): {exc.field}: {exc.reason}")
            return
        if verdict != FLY:
            self.ignored.append(detail)
            self.get_logger().warning(f"ignored broadcast: {detail}")
            return
        params = detail
        with self._lock:
            self._pending += 1
        self.get_logger().info(f"sortie {b.sortie_index}/{b.sortie_count} of {b.experiment_id!r}: flying "
                               f"{shard_share(b.robot_count, self.shard_index, self.shard_count)} of "
                               f"{b.robot_count} robots for {b.sortie_duration} s ({params!r})")
        self._worker.submit(self._fly, b, params)

    def _model(self, b):
        key = (b.k_fly, b.sortie_duration, b.time_step)
        model = self._models.get(key)
        if model is None:
            model = MicroModel(self.layout, k_fly=b.k_fly, sortie_duration=b.sortie_duration, dt=b.time_step,
                               wind=self.wind, boundary=self.config["boundary"], backend=self.config["backend"])
            self._models = {key: model}
        return model

    def _fly(self, b, params):
        """Worker thread: simulate the shard's robots and upload the visits."""
        try:
            t0 = time.monotonic()
            model = self._model(b)
            n = shard_share(b.robot_count, self.shard_index, self.shard_count)
            visits = model.run_sortie(params, b.robot_count, seed=b.seed, sortie_index=b.sortie_index, run_index=0,
                                      shard_index=self.shard_index, shard_count=self.shard_count)
            wall = time.monotonic() - t0
            msg = upload_msg(experiment_id=b.experiment_id, sortie_index=b.sortie_index,
                             shard_index=self.shard_index, shard_count=self.shard_count, robots_flown=n,
                             nx=self.layout.nx, ny=self.layout.ny, visits=visits,
                             simulated_time=model.steps * model.dt, wall_time=wall)
            self.upload_pub.publish(msg)
            self.flown.append((b.sortie_index, visits))
            self.get_logger().info(f"sortie {b.sortie_index}: uploaded {visits.sum():.0f} visits of {n} robots "
                                   f"({wall:.2f} s)")
        except Exception as exc:  # keep the node alive; the hive times out and names this shard
            self.get_logger().error(f"sortie {b.sortie_index} failed: {type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._pending -= 1

    def destroy_node(self):
        self._worker.shutdown(wait=False, cancel_futures=True)
        return super().destroy_node()


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = SwarmSimNode()
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.failed:
            executor.spin_once(timeout_sec=0.2)
        if node.failed:
            code = 1
    except ValueError as exc:
        print(f"swarm_sim_node: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        exit_watchdog(code, name="swarm_sim_node")
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
