"""Descriptors of hive_supervisor_node's parameters (``ros2 param describe``): type (the
default's, in :data:`hive_supervisor.node.DEFAULTS`), description with the unit, range.
Every hive parameter is read-only (fixed for a run)."""

from bee_agent.assignment import SHARD_LOSS_POLICIES
from field_world.param_spec import ParamSpec

#: Planner budget (macro evaluations per plan call) the node uses when ``budget`` is 0: sized so
#: that the built-in wind scenario's 5 closed-loop sorties finish well within 5 minutes on a
#: 2-core machine (see docs/ROS.md).
DEFAULT_NODE_BUDGET = 1500
_BIG = 2**31 - 1
#: Descriptors (``ros2 param describe``); every hive parameter is read-only (fixed for a run).
SPECS = {
    "scenario": ParamSpec("built-in scenario name or scenario YAML path (field_world must serve the same field)"),
    "strategy": ParamSpec("open | closed (empty: the scenario's objective.strategy)"),
    "optimizer": ParamSpec("the planner's optimiser, adjoint | metropolis (empty: its default)"),
    "budget": ParamSpec(f"macro evaluations per plan call (0: {DEFAULT_NODE_BUDGET})", range=(0, _BIG)),
    "seed": ParamSpec("planner seed and the swarm's base RNG seed (broadcast)", range=(0, 2**63 - 1)),
    "wind_estimation": ParamSpec("closed loop: fit the unknown wind to the uploads and plan with it"),
    "estimate_failures": ParamSpec("closed loop: plan with the robot failure rate estimated from the robots "
                                   "that come back (false: the scenario's objective.estimate_failures)"),
    "scheme": ParamSpec("macro-model rate scheme: paper | upwind | upwind-corrected | fine | accurate"),
    "accounting": ParamSpec("multi-sortie accounting: cumulative | paper-eq17"),
    "horizon": ParamSpec("closed loop: single (the paper) | remaining (receding horizon)"),
    "target_margin": ParamSpec("plan against the targets raised by this fraction", range=(0.0, 10.0)),
    "incremental": ParamSpec("closed loop, adjoint: incremental planning (one single-sortie library per rounded "
                             "drift estimate reused by every plan, a short refinement from the previous plan; "
                             "budget = the refinement's, 0: 48); other parameters than without it"),
    "shard_count": ParamSpec("K, number of swarm_sim shards that upload each sortie", range=(1, 9999)),
    "sortie_timeout": ParamSpec("from a broadcast until every shard's upload must be in [s]", range=(0.001, 86400.0)),
    "layout_timeout": ParamSpec("waiting for field_world's layout service [s]", range=(0.1, 86400.0)),
    "out_dir": ParamSpec("folder for the result files (empty: none)"),
    "experiment_id": ParamSpec("experiment id (empty: <scenario>-seed<seed>-<random>)"),
    "robots": ParamSpec("override N, robots in the swarm (0: the scenario's)", range=(0, _BIG)),
    "sortie_duration": ParamSpec("override t_s, duration of a sortie [s] (0: the scenario's)", range=(0.0, 1e6)),
    "sorties": ParamSpec("override beta, number of sorties (0: the scenario's)", range=(0, 100000)),
    "plots": ParamSpec("write trace.png and visits.png into out_dir"),
    "shard_loss_timeout": ParamSpec("a shard silent this long (no heartbeat since the broadcast or its last "
                                    "one) while its upload is missing fails the sortie at once, named [s] "
                                    "(0: wait for sortie_timeout; needed for shards with heartbeat_period 0)",
                                    range=(0.0, 86400.0)),
    "on_shard_loss": ParamSpec("a lost shard (shard_loss_timeout): fail = the sortie fails naming it; reassign = a "
                               "live shard flies its share from the lost shard's own stream (same result; needs "
                               "shard_loss_timeout > 0)", choices=SHARD_LOSS_POLICIES),
    "upload_period": ParamSpec("simulated time between a shard's batched uploads, sent in each broadcast [s] "
                               "(0: one upload at the end of the sortie; else a whole number of time steps)",
                               range=(0.0, 604800.0)),
    "plan_at_landed_fraction": ParamSpec("closed loop: plan the next sortie once this fraction of the swarm has "
                                         "landed, on batch boundaries (1: wait for every shard's final upload)",
                                         range=(0.0, 1.0)),
    "plan_deadline": ParamSpec("plan the next sortie this long after the broadcast from the batches received so "
                               "far [s, wall clock] (0: no deadline)", range=(0.0, 604800.0)),
    "key_file": ParamSpec("the run's signing key (a 0600 file; empty: unsigned messages, docs/SECURITY.md)"),
}

#: ``fresh`` (:data:`hive_supervisor.node.RESUME_DEFAULTS`), declared after the journal's folder is known.
RESUME_SPECS = {"fresh": ParamSpec("start over in out_dir, moving its earlier files into previous-<timestamp>/ "
                                   "(default: resume from the journal there)")}
