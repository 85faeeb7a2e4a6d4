"""One pollination experiment over ROS 2: field_world, K swarm_sim shards and the hive.

    ros2 launch pollinate experiment.launch.py scenario:=wind shards:=2 seed:=0 out_dir:=out/run
    ros2 launch pollinate experiment.launch.py scenario:=tests/data/ros_small.yaml shards:=2 \\
        robots:=300 sortie_duration:=20.0 sorties:=2 budget:=40

Arguments (``ros2 launch pollinate experiment.launch.py --show-args``): ``scenario`` (a built-in
name or a scenario YAML path), ``shards`` (K), ``seed``, ``out_dir`` (where the hive writes its
result files; empty = nowhere), ``wind_estimation`` and ``estimate_failures`` (true/false), and the quick-run overrides
``robots`` (N), ``sortie_duration`` (t_s, s), ``sorties`` (beta), ``budget`` (macro evaluations
per plan; 0 = each setting's default), ``on_shard_loss`` (``fail`` | ``reassign``) and
``shard_loss_timeout`` (s; the hive's parameters of the same names), ``key_file`` (the run's signing key: every broadcast and
upload is signed, docs/SECURITY.md; default ``<out_dir>/run.key``, created when missing), and the
batched uploads ``upload_period`` (s), ``plan_at_landed_fraction``, ``plan_deadline`` (s; checked
against the scenario like ``pollinate optimize``'s options). Each node reads its parameter file from
``share/<pkg>/config``; the shards get the scenario's wind (the hive never sees it), named
``swarm_sim_0`` .. ``swarm_sim_<K-1>``, as scripts/run_experiment.sh names them. field_world and
the shards are lifecycle nodes started with ``autostart:=false``; launch configures each and
activates it once it is inactive (``ros2 lifecycle set /swarm_sim_k deactivate`` then takes one out of service).

When the hive exits, everything else is shut down (SIGINT, then launch's SIGTERM/SIGKILL
escalation). The exit status of ``ros2 launch`` says whether the hive succeeded: 0 when it
exited 0, 1 otherwise (launch reports every failure as 1; the hive's own code is in the log
line ``hive_supervisor_node exited with code N``). A bad argument fails the launch (exit 1)
with a message naming it.
"""

import math
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import LifecycleNode, Node

ARGUMENTS = [
    ("scenario", "wind", "built-in scenario name (uniform, nonuniform, wind) or scenario YAML path"),
    ("shards", "1", "K, number of swarm_sim shards"),
    ("seed", "0", "planner seed and the swarm's base RNG seed"),
    ("out_dir", "", "folder for the hive's result files (empty = none)"),
    ("wind_estimation", "false", "closed loop: fit the unknown wind to the uploads (true/false)"),
    ("estimate_failures", "false", "closed loop: plan with the failure rate estimated from the robots that come "
                                   "back (true/false)"),
    ("robots", "0", "override N (0 = the scenario's)"),
    ("sortie_duration", "0.0", "override t_s in s (0 = the scenario's)"),
    ("sorties", "0", "override beta (0 = the scenario's)"),
    ("budget", "0", "macro evaluations per plan call (0 = the node's default)"),
    ("on_shard_loss", "fail", "a lost shard: fail (the sortie fails naming it) or reassign (a live shard flies its "
                              "share from the lost shard's own stream: the same result)"),
    ("shard_loss_timeout", "5.0", "s of heartbeat silence after which a shard whose upload is missing is lost "
                                  "(0 = wait for the sortie timeout; reassign needs > 0)"),
    ("upload_period", "0.0", "simulated s between a shard's batched uploads (0 = one upload per sortie)"),
    ("plan_at_landed_fraction", "1.0", "closed loop: plan the next sortie once this fraction of the swarm "
                                       "landed (0 < f <= 1; 1 = wait for every upload)"),
    ("plan_deadline", "0.0", "wall-clock s after a broadcast to plan from the batches received (0 = none)"),
    ("key_file", "", "the run's signing key (default: <out_dir>/run.key, created when missing; "
                     "empty without out_dir = a key for this launch only, in a private temporary file)"),
]


def _config(pkg):
    return os.path.join(get_package_share_directory(pkg), "config", f"{pkg}_node.yaml")


def _int(name, text, lo=0, hi=2**31 - 1):
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"argument {name}: expected an integer, got {text!r}") from None
    if not lo <= value <= hi:
        raise ValueError(f"argument {name}: {value} outside {lo}..{hi}")
    return value


def _float(name, text):
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"argument {name}: expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"argument {name}: expected a finite number >= 0, got {text!r}")
    return value


def _bool(name, text):
    t = text.strip().lower()
    if t not in ("true", "false", "1", "0"):
        raise ValueError(f"argument {name}: expected true or false, got {text!r}")
    return t in ("true", "1")


def _choice(name, text, choices):
    if text not in choices:
        raise ValueError(f"argument {name}: expected one of {', '.join(choices)}, got {text!r}")
    return text


def _key_file(given, out_dir):
    """The key every node gets: ``given`` (checked), else ``<out_dir>/run.key`` (created when
    missing), else a new key in a private temporary folder (no out_dir)."""
    import tempfile

    from field_world.signing import create_key_file, load_key_file

    if given:
        load_key_file(os.path.abspath(given))          # SigningError names the file: fails the launch
        return os.path.abspath(given)
    folder = out_dir or tempfile.mkdtemp(prefix="bee-swarm-key-")
    path = os.path.join(folder, "run.key")
    if not os.path.exists(path):
        create_key_file(path)
    load_key_file(path)
    return path


def _nodes(context):
    from launch.events import matches_action
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState
    from lifecycle_msgs.msg import Transition

    from field_world.scenario import load_scenario

    arg = {name: context.launch_configurations[name] for name, _, _ in ARGUMENTS}
    scenario = arg["scenario"]
    if os.path.isfile(scenario):
        scenario = os.path.abspath(scenario)
    sc = load_scenario(scenario)                   # ScenarioError (naming the key) fails the launch
    wind = sc.wind or (0.0, 0.0)
    shards = _int("shards", arg["shards"], 1, 9999)
    out_dir = os.path.abspath(arg["out_dir"]) if arg["out_dir"] else ""
    hive_params = {"scenario": scenario, "shard_count": shards, "seed": _int("seed", arg["seed"], 0, 2**63 - 1),
                   "out_dir": out_dir, "wind_estimation": _bool("wind_estimation", arg["wind_estimation"]),
                   "estimate_failures": _bool("estimate_failures", arg["estimate_failures"]),
                   "robots": _int("robots", arg["robots"]),
                   "sortie_duration": _float("sortie_duration", arg["sortie_duration"]),
                   "sorties": _int("sorties", arg["sorties"]), "budget": _int("budget", arg["budget"]),
                   "shard_loss_timeout": _float("shard_loss_timeout", arg["shard_loss_timeout"]),
                   "on_shard_loss": _choice("on_shard_loss", arg["on_shard_loss"], ("fail", "reassign"))}
    if hive_params["on_shard_loss"] == "reassign" and not hive_params["shard_loss_timeout"] > 0:
        raise ValueError("argument on_shard_loss: reassign needs shard_loss_timeout > 0")
    from bee_agent.checks import landed_fraction_value, plan_deadline_value, upload_period_value

    period = upload_period_value(_float("upload_period", arg["upload_period"]), sc.swarm.dt,
                                 "argument upload_period")
    fraction = landed_fraction_value(_float("plan_at_landed_fraction", arg["plan_at_landed_fraction"]),
                                     "argument plan_at_landed_fraction")
    deadline = plan_deadline_value(_float("plan_deadline", arg["plan_deadline"]), "argument plan_deadline")
    if hive_params["on_shard_loss"] == "reassign" and period > 0:
        raise ValueError("argument on_shard_loss: reassign does not combine with batched uploads (upload_period > 0)")
    hive_params.update(upload_period=period, plan_at_landed_fraction=fraction, plan_deadline=deadline or 0.0)
    cwd = out_dir or None
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    key_file = _key_file(arg["key_file"], out_dir)
    hive_params["key_file"] = key_file
    field = LifecycleNode(package="field_world", executable="field_world_node", name="field_world_node",
                          namespace="", output="screen", cwd=cwd,
                          parameters=[_config("field_world"), {"scenario": scenario, "autostart": False}])
    # the shards are managed nodes: launch drives configure, then activate, through their lifecycle services
    swarm = [LifecycleNode(package="swarm_sim", executable="swarm_sim_node", name=f"swarm_sim_{k}", namespace="",
                           output="screen", cwd=cwd,
                           parameters=[_config("swarm_sim"), {"shard_index": k, "shard_count": shards,
                                                              "wind_x": float(wind[0]), "wind_y": float(wind[1]),
                                                              "autostart": False, "key_file": key_file}])
             for k in range(shards)]
    transitions = []
    for shard in [field, *swarm]:
        transitions += [
            RegisterEventHandler(OnStateTransition(target_lifecycle_node=shard, goal_state="inactive", entities=[
                EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(shard),
                                            transition_id=Transition.TRANSITION_ACTIVATE))])),
            EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(shard),
                                        transition_id=Transition.TRANSITION_CONFIGURE))]
    hive = Node(package="hive_supervisor", executable="hive_supervisor_node", name="hive_supervisor_node",
                output="screen", parameters=[_config("hive_supervisor"), hive_params], cwd=cwd)

    def _hive_exited(event, _context):
        if event.returncode != 0:     # fails the launch: ros2 launch exits 1 (and shuts the rest down)
            raise RuntimeError(f"hive_supervisor_node exited with code {event.returncode}")
        return [LogInfo(msg="hive_supervisor_node exited with code 0; shutting the experiment down"),
                EmitEvent(event=Shutdown(reason="the hive finished"))]

    return [field, *swarm, *transitions, hive,
            RegisterEventHandler(OnProcessExit(target_action=hive, on_exit=_hive_exited))]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(name, default_value=default, description=desc)
                              for name, default, desc in ARGUMENTS] + [OpaqueFunction(function=_nodes)])
