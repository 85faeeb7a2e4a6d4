"""hive_supervisor_node: the hive of the swarm, driving an open- or closed-loop experiment.

What it does (the paper's broadcast architecture, Section II-B):

1. asks field_world for the field layout (service ``field/get_layout``) and checks it
   is the field of the scenario it was configured with;
2. builds the sortie strategy with :func:`hive_supervisor.planning.build_strategy` --
   the very object ``pollinate optimize`` drives in process;
3. for ``j = 1 .. beta``: plans sortie ``j`` (``strategy.next_sortie()``), broadcasts it
   on ``hive/sortie``, waits until every shard ``0 .. K-1`` uploaded its visits of sortie
   ``j`` on ``swarm/upload`` (at most ``sortie_timeout`` s; on time-out it logs the
   missing shard(s), publishes a ``failed`` status and exits 1), sums the shards
   (:class:`hive_supervisor.uploads.UploadCollector`) and feeds the sum to the strategy;
4. writes the same result files as ``pollinate optimize --out`` into ``out_dir``
   (plus ``ros_run.json`` and ``sorties.tsv`` with the DDS-side details), publishes a
   final latched ``HiveStatus`` (``done``) on ``hive/status`` and exits 0.

The hive never learns the wind: it sees the layout and the uploads only.

Parameters (``hive_supervisor/config/hive_supervisor_node.yaml``; defaults = the built-in
``wind`` scenario): ``scenario``; ``strategy`` / ``optimizer`` / ``budget`` / ``seed`` /
``wind_estimation`` / ``scheme`` / ``accounting`` / ``horizon`` / ``target_margin`` (as
``pollinate optimize``;
empty / 0 = the scenario's or the planner's default -- ``budget`` 0 means
:data:`DEFAULT_NODE_BUDGET`); ``shard_count`` (K); ``sortie_timeout`` (s per sortie, from
the broadcast); ``layout_timeout`` (s); ``out_dir`` (empty = no files); ``experiment_id``
(empty = generated); overrides ``robots`` / ``sortie_duration`` / ``sorties`` (0 = the
scenario's; for tests).

Status (``hive/status``, ``HiveStatus``): ``broadcast`` (planning / sending sortie ``j``;
``j = 0`` while waiting for the layout), ``waiting`` (for the uploads of sortie ``j``),
``done``, ``failed`` (``message`` says why, e.g. the missing shards); ``f1..f3`` are the
metrics of the visits recorded so far (NaN before the first upload).

QoS (see docs/ROS.md): broadcasts reliable + transient-local depth 1 (a late shard gets
the current sortie); uploads reliable + keep-all + transient-local (never dropped);
status reliable + transient-local depth 1 (the final status is latched).

Threading: the executor (main thread) only moves messages; planning and waiting run
in a driver thread, so a long optimisation never stalls the upload subscription.
Every inbound upload is validated (:mod:`hive_supervisor.uploads`); a bad one is
rejected with a warning naming the field and changes nothing; an identical
duplicate is ignored.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import uuid

import numpy as np
import rclpy
import rclpy.executors
from rclpy.node import Node

from bee_agent.broadcast import Broadcast
from field_world.ros_convert import declare_parameters, exit_watchdog, layout_from_msg
from field_world.scenario import load_scenario
from field_world.topics import (BROADCAST_QOS, LAYOUT_SERVICE, SORTIE_TOPIC, STATUS_QOS, STATUS_TOPIC, UPLOAD_QOS,
                                UPLOAD_TOPIC)

from .ros_convert import broadcast_to_msg, status_msg, upload_from_msg
from .uploads import DUPLICATE, UploadCollector, UploadRejected

#: Planner budget (macro evaluations per plan call) the node uses when ``budget`` is 0:
#: sized so that the built-in wind scenario's 5 closed-loop sorties finish well within
#: 5 minutes on a 2-core machine (measured: about 2 minutes end to end; see docs/ROS.md).
DEFAULT_NODE_BUDGET = 1500

DEFAULTS = {
    "scenario": "wind",
    "strategy": "",            # "" = the scenario's objective.strategy
    "optimizer": "",           # "" = the planner's default
    "budget": 0,               # 0 = DEFAULT_NODE_BUDGET
    "seed": 0,
    "wind_estimation": False,
    "scheme": "paper",
    "accounting": "cumulative",
    "horizon": "single",
    "target_margin": 0.0,      # plan against the targets raised by this fraction (pollinate --target-margin)
    "shard_count": 1,
    "sortie_timeout": 120.0,
    "layout_timeout": 60.0,
    "out_dir": "",
    "experiment_id": "",
    "robots": 0,               # overrides (0 = scenario)
    "sortie_duration": 0.0,
    "sorties": 0,
    "plots": True,             # write trace.png and visits.png with the results
}

EXIT_OK = 0
EXIT_FAILED = 1          # a sortie timed out (missing shards), no layout, planning error
EXIT_CONFIG = 2          # bad parameters or the served layout is not the scenario's field


class HiveError(RuntimeError):
    """The experiment cannot go on; ``code`` is the process exit code."""

    def __init__(self, message, code=EXIT_FAILED):
        super().__init__(message)
        self.code = code


def _fmt_params(p) -> str:
    m = p.to_mapping()
    k = m["k_hov"]
    ks = f"{k:.4g}" if isinstance(k, float) else "[" + ", ".join(f"{x:.3g}" for x in k) + "]"
    return (f"v={m['v']:.4g} D={m['D']:.4g} k_hov={ks} x_B={m['x_B']:.4g} y_B={m['y_B']:.4g} "
            f"r_v={m['r_v']}")


class HiveSupervisorNode(Node):
    """The hive (see the module docstring). ``finished`` is set when the run ended;
    ``exit_code`` then holds the process exit code."""

    def __init__(self, *, context=None, node_name: str = "hive_supervisor_node", parameter_overrides=None,
                 autostart: bool = True, **kw):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [], **kw)
        from bee_interfaces.msg import HiveStatus, SortieBroadcast, VisitUpload
        from bee_interfaces.srv import GetFieldLayout

        cfg = declare_parameters(self, DEFAULTS)
        self.config = cfg
        scenario = load_scenario(cfg["scenario"])
        over = {k: cfg[k] for k in ("robots", "sortie_duration", "sorties") if cfg[k]}
        self.scenario = scenario.with_overrides(**over) if over else scenario
        if cfg["shard_count"] < 1:
            raise ValueError(f"shard_count: must be >= 1, got {cfg['shard_count']}")
        if cfg["sortie_timeout"] <= 0:
            raise ValueError(f"sortie_timeout: must be > 0, got {cfg['sortie_timeout']}")
        self.shard_count = cfg["shard_count"]
        self.strategy_name = cfg["strategy"] or self.scenario.objective.strategy
        self.budget = cfg["budget"] or DEFAULT_NODE_BUDGET
        self.seed = cfg["seed"]
        self.experiment_id = cfg["experiment_id"] or f"{self.scenario.name}-seed{self.seed}-{uuid.uuid4().hex[:8]}"
        self.sortie_count = self.scenario.objective.sorties

        self.layout = None
        self.strategy = None
        self.collector = None
        self.exit_code = None
        self.finished = threading.Event()
        self.sortie_log: list = []        # one dict per completed sortie (what sorties.tsv holds)
        self.rejections: list = []        # (field, reason) of every rejected upload
        self.result = None                # what the results writer returned
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._state = "broadcast"
        self._t0 = time.monotonic()

        self.broadcast_pub = self.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
        self.status_pub = self.create_publisher(HiveStatus, STATUS_TOPIC, STATUS_QOS)
        self.upload_sub = self.create_subscription(VisitUpload, UPLOAD_TOPIC, self._on_upload, UPLOAD_QOS)
        self.layout_client = self.create_client(GetFieldLayout, LAYOUT_SERVICE)
        self._GetFieldLayout = GetFieldLayout

        self.get_logger().info(
            f"experiment {self.experiment_id!r}: scenario {self.scenario.name!r}, {self.strategy_name} loop, "
            f"{self.sortie_count} sorties of {self.scenario.swarm.sortie_duration} s, N={self.scenario.swarm.robots} "
            f"robots in {self.shard_count} shard(s), seed {self.seed}, budget {self.budget}")
        self._driver = threading.Thread(target=self._run, name="hive-driver", daemon=True)
        if autostart:
            self.start()

    # ---------------------------------------------------------------------------------
    def start(self):
        if not self._driver.is_alive() and not self.finished.is_set():
            self._driver.start()

    def stop(self):
        """Ask the driver to stop (SIGINT, test tear-down)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    @property
    def state(self) -> str:
        """The last published status state (broadcast, waiting, done, failed)."""
        return self._state

    def _publish_status(self, state, sortie_index, metrics=None, message=""):
        self._state = state
        self.status_pub.publish(status_msg(experiment_id=self.experiment_id, state=state, sortie_index=sortie_index,
                                           sortie_count=self.sortie_count, metrics=metrics, message=message))

    # ---------------------------------------------------------------------------------
    def _on_upload(self, msg):
        """Executor thread: validate and store one upload."""
        up = upload_from_msg(msg)
        with self._cond:
            if self.collector is None:
                if up.experiment_id != self.experiment_id:
                    reason = ("experiment_id", f"unknown experiment {up.experiment_id!r} (this hive runs "
                                               f"{self.experiment_id!r})")
                else:
                    reason = ("sortie_index", f"sortie {up.sortie_index} was not broadcast yet (no sortie opened)")
                self.rejections.append(reason)
                self.get_logger().warning(f"rejected upload from shard {up.shard_index}: {reason[0]}: {reason[1]}")
                return
            try:
                verdict = self.collector.offer(up)
            except UploadRejected as exc:
                self.rejections.append((exc.field, exc.reason))
                self.get_logger().warning(f"rejected upload (experiment {up.experiment_id!r}, sortie "
                                          f"{up.sortie_index}, shard {up.shard_index}): {exc.field}: {exc.reason}")
                return
            if verdict == DUPLICATE:
                self.get_logger().info(f"duplicate upload of sortie {up.sortie_index} from shard {up.shard_index} "
                                       f"ignored (identical)")
                return
            missing = self.collector.missing_shards()
            self.get_logger().info(f"sortie {up.sortie_index}: upload from shard {up.shard_index}/{up.shard_count} "
                                   f"({up.robots_flown} robots, {float(np.sum(up.visits_per_cell)):.0f} visits, "
                                   f"{up.wall_time:.2f} s); missing {missing if missing else 'none'}")
            self._cond.notify_all()

    # ---------------------------------------------------------------------------------
    def _get_layout(self):
        deadline = time.monotonic() + self.config["layout_timeout"]
        future = None
        while not self._stop.is_set():
            if time.monotonic() > deadline:
                raise HiveError(f"no field layout from {LAYOUT_SERVICE} within {self.config['layout_timeout']} s; "
                                f"is field_world_node running (same ROS_DOMAIN_ID)?")
            if future is None:
                if self.layout_client.service_is_ready():
                    future = self.layout_client.call_async(self._GetFieldLayout.Request())
            elif future.done():
                if future.exception() is not None:
                    self.get_logger().warning(f"layout request failed ({future.exception()}); retrying")
                    future = None
                else:
                    return layout_from_msg(future.result().layout)
            time.sleep(0.01)
        raise HiveError("stopped while waiting for the field layout")

    def _build_strategy(self):
        from .planning import build_strategy

        kw = dict(strategy=self.strategy_name, budget=self.budget, seed=self.seed,
                  wind_estimation=self.config["wind_estimation"], scheme=self.config["scheme"],
                  accounting=self.config["accounting"], horizon=self.config["horizon"])
        if self.config["optimizer"]:
            kw["optimizer"] = self.config["optimizer"]
        if self.config["target_margin"]:
            kw["target_margin"] = self.config["target_margin"]
        return build_strategy(self.scenario, **kw)

    def _run(self):
        """Driver thread: the whole experiment."""
        code = EXIT_FAILED
        message = ""
        try:
            self._publish_status("broadcast", 0, message="waiting for the field layout")
            layout = self._get_layout()
            if not layout.same_as(self.scenario.layout):
                raise HiveError(f"the layout served on {LAYOUT_SERVICE} ({layout.nx} x {layout.ny} cells, "
                                f"Q={layout.num_rows}) is not the field of scenario {self.scenario.name!r} "
                                f"({self.scenario.layout.nx} x {self.scenario.layout.ny}, "
                                f"Q={self.scenario.layout.num_rows}); start field_world with the same scenario",
                                EXIT_CONFIG)
            self.layout = layout
            self.get_logger().info(f"layout from {LAYOUT_SERVICE}: {layout.nx} x {layout.ny} cells, "
                                   f"Q={layout.num_rows} (matches scenario {self.scenario.name!r})")
            try:
                self.strategy = self._build_strategy()
            except ValueError as exc:      # unknown strategy/optimizer/scheme/..., bad combination
                raise HiveError(f"bad parameters: {exc}", EXIT_CONFIG) from None
            with self._cond:
                self.collector = UploadCollector(experiment_id=self.experiment_id, nx=layout.nx, ny=layout.ny,
                                                 shard_count=self.shard_count,
                                                 robot_count=self.scenario.swarm.robots)
            while not self.strategy.done:
                if self._stop.is_set():
                    raise HiveError("stopped before the last sortie")
                self._fly_one_sortie()
            self._write_results(status="done")
            final = self.strategy.metrics_so_far()
            message = (f"{self.sortie_count} sorties done: " +
                       ", ".join(f"{k}={final[k]:.4g}" for k in ("f1", "f2", "f3")) +
                       (f"; results in {self.config['out_dir']}" if self.config["out_dir"] else ""))
            self._publish_status("done", self.sortie_count, final, message)
            self.get_logger().info(message)
            code = EXIT_OK
        except HiveError as exc:
            code = exc.code
            message = str(exc)
        except Exception as exc:  # a bug or a planner error: fail loudly, exit non-zero
            code = EXIT_FAILED
            message = f"{type(exc).__name__}: {exc}"
            import traceback
            self.get_logger().error(traceback.format_exc())
        if code != EXIT_OK:
            self.get_logger().error(f"experiment {self.experiment_id!r} failed: {message}")
            j = self.strategy.sortie_index if self.strategy is not None else 0
            metrics = self.strategy.metrics_so_far() if self.strategy is not None else None
            try:
                self._publish_status("failed", j, metrics, message)
                if self.strategy is not None:
                    self._write_results(status="failed", message=message)
            except Exception as exc:  # pragma: no cover - best effort on the way out
                self.get_logger().error(f"could not record the failure: {exc}")
        self.exit_code = code
        self.finished.set()

    def _fly_one_sortie(self):
        st = self.strategy
        j = st.sortie_index
        t_plan = time.monotonic()
        so_far = st.metrics_so_far() if j > 1 else None
        self._publish_status("broadcast", j, so_far, f"planning sortie {j}")
        params = st.next_sortie()
        plan_s = time.monotonic() - t_plan
        drift = st.records[j - 1].drift_estimate
        self.get_logger().info(f"sortie {j}/{self.sortie_count}: {_fmt_params(params)} (planned in {plan_s:.2f} s"
                               + (f", drift estimate ({drift[0]:.2f}, {drift[1]:.2f}) ft/s" if drift else "") + ")")
        sw = self.scenario.swarm
        b = Broadcast.from_params(params, experiment_id=self.experiment_id, sortie_index=j,
                                  sortie_count=self.sortie_count, robot_count=sw.robots, shard_count=self.shard_count,
                                  sortie_duration=sw.sortie_duration, time_step=sw.dt, k_fly=sw.k_fly, seed=self.seed)
        timeout = self.config["sortie_timeout"]
        with self._cond:
            self.collector.open_sortie(j, robot_count=sw.robots)
        t_bc = time.monotonic()
        self.broadcast_pub.publish(broadcast_to_msg(b, stamp=self.get_clock().now().to_msg()))
        self._publish_status("waiting", j, so_far, f"sortie {j} broadcast; waiting for {self.shard_count} shard(s)")
        with self._cond:
            self._cond.wait_for(lambda: self.collector.complete or self._stop.is_set(), timeout=timeout)
            missing = self.collector.missing_shards()
            got = sorted(self.collector.uploads())
            if self._stop.is_set() and missing:
                raise HiveError(f"stopped while waiting for sortie {j} (missing shard(s) {missing})")
            if missing:
                raise HiveError(f"sortie {j}: timed out after {timeout:g} s waiting for upload(s) from shard(s) "
                                f"{', '.join(str(k) for k in missing)} of {self.shard_count} (received from "
                                f"{got if got else 'none'})")
            uploads = self.collector.uploads()
            total = self.collector.close_sortie()
        wait_s = time.monotonic() - t_bc
        st.record_upload(j, total)
        m = st.metrics_so_far()
        row = {"sortie": j, **params.to_mapping(), "visits": float(total.sum()),
               "f1": m["f1"], "f2": m["f2"], "f3": m["f3"], "plan_s": plan_s, "wait_s": wait_s,
               "shards": {str(k): {"robots": u.robots_flown, "visits": float(u.visits_per_cell.sum()),
                                   "wall_time": u.wall_time} for k, u in sorted(uploads.items())}}
        self.sortie_log.append(row)
        self.get_logger().info(f"sortie {j}/{self.sortie_count} done: {total.sum():.0f} visits from "
                               f"{self.shard_count} shard(s) in {wait_s:.2f} s; so far f1={m['f1']:.4f} "
                               f"f2={m['f2']:.4f} f3={m['f3']:.1f}")

    # ---------------------------------------------------------------------------------
    def _write_results(self, *, status, message=""):
        out = self.config["out_dir"]
        if not out:
            return
        os.makedirs(out, exist_ok=True)
        if status == "done":
            self.result = self.result_dict()
            _write_optimize_results(out, self.scenario, self.strategy, self.result, plots=self.config["plots"])
        info = {
            "experiment_id": self.experiment_id,
            "status": status,
            "message": message,
            "scenario": self.scenario.name,
            "scenario_source": self.scenario.source,
            "strategy": self.strategy_name,
            "seed": self.seed,
            "budget": self.budget,
            "shard_count": self.shard_count,
            "robots": self.scenario.swarm.robots,
            "sortie_duration": self.scenario.swarm.sortie_duration,
            "sorties": self.sortie_log,
            "uploads_rejected": [list(r) for r in self.rejections],
            "wall_time": time.monotonic() - self._t0,
        }
        with open(os.path.join(out, "ros_run.json"), "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=1, default=float)
            fh.write("\n")
        cols = ["sortie", "v", "D", "k_hov", "x_B", "y_B", "r_v", "visits", "f1", "f2", "f3", "plan_s", "wait_s"]
        with open(os.path.join(out, "sorties.tsv"), "w", encoding="utf-8") as fh:
            fh.write("\t".join(cols) + "\n")
            for row in self.sortie_log:
                vals = []
                for c in cols:
                    v = row[c]
                    if isinstance(v, list):
                        v = "[" + ",".join(f"{x:.4g}" for x in v) + "]"
                    elif isinstance(v, float):
                        v = f"{v:.4f}" if c in ("f1", "f2") else f"{v:.4g}"
                    vals.append(str(v))
                fh.write("\t".join(vals) + "\n")

    def result_dict(self) -> dict:
        """The run in the form :func:`hive_supervisor.offline.run_closed_loop_in_process`
        returns (same keys; the uploads are what came over DDS, summed over shards)."""
        from .results import closed_loop_record, sortie_entry

        sorties = [sortie_entry(self.strategy, rec.index, plan_wall_time=row["plan_s"], micro_wall_time=row["wait_s"])
                   for rec, row in zip(self.strategy.records, self.sortie_log)]
        out = closed_loop_record(self.strategy, sorties, seed=self.seed, shard_count=self.shard_count,
                                 robots=self.scenario.swarm.robots, true_wind=None,   # the hive does not know it
                                 wall_time=time.monotonic() - self._t0)
        out.update(transport="ros2", experiment_id=self.experiment_id)
        return out


def _write_optimize_results(out_dir, scenario, strategy, closed, *, plots=True):
    """Write the files of ``pollinate optimize --strategy closed --out DIR`` for this run
    (:mod:`hive_supervisor.results`): ``params.yaml``, ``result.json``, ``trace.png``,
    ``visits.png``. ``closed`` is :meth:`HiveSupervisorNode.result_dict` (the shape of
    :func:`hive_supervisor.offline.run_closed_loop_in_process`). There is no micro-model
    validation (``validation_runs`` 0): the hive does not know the wind, only the uploads."""
    from .evaluation import evaluate_macro
    from .results import closed_loop_section, macro_section, write_result_files

    settings = dict(getattr(strategy, "settings", {}) or {})
    scheme = settings.get("scheme", "paper")
    accounting = settings.get("accounting", "cumulative")
    optimizer = settings.get("optimizer", "")
    n = int(closed["robots"])
    params = list(closed["params"])
    traces = [r.extra.get("trace", []) for r in strategy.records]
    result = {"scenario": scenario.name, "scenario_source": scenario.source, "settings": settings,
              "robots": n, "sorties": scenario.objective.sorties, "validation_runs": 0,
              "transport": "ros2", "experiment_id": closed.get("experiment_id")}
    result["evaluations"] = int(sum(int(r.extra.get("evaluations", 0)) for r in strategy.records))
    result["closed_loop"] = closed_loop_section(closed, strategy)
    result["wall_time_optimization"] = float(sum(s["plan_wall_time"] for s in closed["sorties"]))
    result["params"] = [p.to_mapping() for p in params]
    macro = evaluate_macro(scenario, params, scheme=scheme, accounting=accounting, robots=n)
    result["macro"] = macro_section(macro, closed_loop=True)
    result["trace"] = traces
    result["wall_time"] = closed["wall_time"]
    write_result_files(out_dir, scenario, strategy, result, params, macro, None, closed, traces, plots=plots,
                       name=f"{scenario.name}-{strategy.mode}-{optimizer}",
                       description=f"hive_supervisor_node (ROS 2) --scenario {scenario.name} --strategy "
                                   f"{strategy.mode} --optimizer {optimizer} --seed {closed['seed']} (N={n}, "
                                   f"{closed['shard_count']} shard(s), {scheme}, {accounting})")
    return result


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    code = EXIT_FAILED
    try:
        node = HiveSupervisorNode()
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
        # let the final (latched) status and any log go out before leaving
        t_end = time.monotonic() + 0.3
        while rclpy.ok() and time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
        code = node.exit_code if node.exit_code is not None else EXIT_FAILED
    except ValueError as exc:
        print(f"hive_supervisor_node: {exc}", file=sys.stderr)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        code = EXIT_FAILED
    finally:
        exit_watchdog(code, name="hive_supervisor_node")
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
