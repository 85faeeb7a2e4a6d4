# Parameters of hive_supervisor_node (hive_supervisor/node.py); defaults = the built-in wind
# scenario, closed loop, as `pollinate optimize --scenario wind --strategy closed`.
hive_supervisor_node:
  ros__parameters:
    scenario: wind          # built-in scenario name or scenario YAML path (field_world must serve the same field)
    strategy: ""            # open | closed ("" = the scenario's objective.strategy: closed for wind)
    optimizer: ""           # planner's optimiser ("" = its default)
    budget: 0               # macro evaluations per plan call (0 = the node's default DEFAULT_NODE_BUDGET = 1500: ~2 min on wind)
    seed: 0                 # planner seed and the swarm's base RNG seed (broadcast)
    wind_estimation: false  # closed loop: fit the unknown wind to the uploads and plan with it
    estimate_failures: false # closed loop: plan with the failure rate estimated from the robots that come back (or the scenario's objective.estimate_failures)
    scheme: paper           # macro-model rate scheme: paper | upwind | upwind-corrected | fine | accurate
    accounting: cumulative  # cumulative | paper-eq17
    horizon: single         # closed loop: single (the paper) | remaining (receding horizon)
    target_margin: 0.0      # plan against the targets raised by this fraction (metrics use the real targets)
    incremental: false      # closed loop, adjoint: reuse one single-sortie library per drift estimate across sorties,
                            # short refinement from the previous plan (budget = the refinement's, 0 = 48); README
    shard_count: 1          # K, number of swarm_sim shards that upload each sortie
    sortie_timeout: 120.0   # [s] from a broadcast until every shard's upload must be in
    layout_timeout: 60.0    # [s] waiting for field_world's layout service
    out_dir: ""             # where to write params.yaml, result.json, plots, ros_run.json, sorties.tsv ("" = nowhere);
                            # also the journal (journal.jsonl): a hive started again on the same out_dir resumes
    fresh: false            # start over in out_dir: its files are moved into out_dir/previous-<timestamp>/ (never deleted)
    key_file: ""            # the run's signing key (0600 file; the launcher passes DIR/run.key); "" = unsigned, docs/SECURITY.md
    shard_loss_timeout: 5.0 # [s] a shard whose heartbeat stops this long while its upload is missing is lost (0 = off)
    on_shard_loss: fail     # a lost shard: fail the sortie naming it, or reassign its share to a live shard (same result)
    upload_period: 0.0      # [s of simulated time] between a shard's batched uploads (broadcast); 0 = one upload at the end
    plan_at_landed_fraction: 1.0  # closed loop: plan sortie j+1 once this fraction of the swarm landed (batch boundaries); 1 = wait for all
    plan_deadline: 0.0      # [s, wall clock] after a broadcast: plan from the batches received so far (0 = none; DDS only)
    plots: true             # write trace.png and visits.png into out_dir
    experiment_id: ""       # "" = <scenario>-seed<seed>-<random>
    robots: 0               # overrides for tests (0 = the scenario's): N
    sortie_duration: 0.0    # t_s [s]
    sorties: 0              # beta
