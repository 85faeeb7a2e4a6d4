"""``pollinate optimize``: choose the sortie parameters with the macro model, validate them
in the micro model, and write ``params.yaml``, ``result.json`` and the figures."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from field_world.scenario import load_scenario

from hive_supervisor.optimize import DEFAULT_BUDGET_PER_SORTIE, OPTIMIZERS
from hive_supervisor.results import assemble_result, write_result_files
from hive_supervisor.strategy import HORIZONS, MODES

from .common import add_model_options, add_scenario_option


def add_parser(sub):
    p = sub.add_parser(
        "optimize", help="optimise the sortie parameters (open or closed loop) and validate them",
        description="Optimise the per-sortie parameters P = [p_1..p_beta] for the scenario's objective with "
                    "the macro model (Section IV), then validate in the micro model: open loop -- the plan "
                    "is flown --validation-runs times; closed loop -- every sortie is planned from the "
                    "visits the micro model actually recorded (with the scenario's wind, unknown to the "
                    "hive). Writes DIR/params.yaml, DIR/result.json, DIR/trace.png and DIR/visits.png.")
    add_scenario_option(p, required=True)
    p.add_argument("--strategy", choices=MODES, default=None,
                   help="open or closed loop (default: the scenario's objective.strategy)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, default="adjoint",
                   help="adjoint (library + combination + adjoint-gradient refinement, default) or "
                        "metropolis (the paper's)")
    p.add_argument("--budget", type=int, default=None, metavar="EVALS",
                   help="macro evaluations (single-sortie solves) per plan; default per sortie planned: "
                        + ", ".join(f"{k} {v}" for k, v in DEFAULT_BUDGET_PER_SORTIE.items())
                        + " (open loop plans all sorties at once, closed loop one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser and of the micro model (default 0)")
    p.add_argument("--wind-estimation", action="store_true",
                   help="closed loop: fit the wind to the uploads before each sortie and plan with it")
    p.add_argument("--estimate-failures", action="store_true",
                   help="closed loop: estimate the robot failure rate from the robots that come back and plan "
                        "each sortie with it instead of the scenario's (default: the scenario's "
                        "objective.estimate_failures)")
    p.add_argument("--horizon", choices=HORIZONS, default="single",
                   help="closed loop: optimise the next sortie alone (single, the paper) or all remaining "
                        "sorties and fly the first (remaining)")
    add_model_options(p)
    p.add_argument("--robots", type=int, default=None, metavar="N", help="swarm size (default: the scenario's)")
    p.add_argument("--shards", type=int, default=1, metavar="K",
                   help="closed loop: simulate the swarm as K shards (as K simulator nodes would; default 1)")
    p.add_argument("--validation-runs", type=int, default=30, metavar="R",
                   help="micro-model runs per sortie to validate the parameters (default 30; 0 = none)")
    p.add_argument("--target-margin", type=float, default=0.0, metavar="FRAC",
                   help="plan against the targets raised by FRAC (e.g. 0.08); metrics are always reported "
                        "against the scenario's own targets (default 0)")
    p.add_argument("--reuse-library", action="store_true",
                   help="adjoint, closed loop: compute the single-sortie library once per drift estimate and "
                        "reuse it (and the maps refined before) in later sorties; another library stream, so "
                        "other parameters than without it")
    p.add_argument("--plan-time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop each plan after SECONDS and use its best plan so far (default: no limit; "
                        "results then depend on the machine's speed)")
    p.add_argument("--upload-period", type=float, default=0.0, metavar="SECONDS",
                   help="closed loop: each shard uploads in batches every SECONDS of simulated time as its robots "
                        "land (a whole number of dt; default 0: one upload at the end of each sortie)")
    p.add_argument("--plan-at-landed-fraction", type=float, default=1.0, metavar="FRAC",
                   help="closed loop: plan sortie j+1 once FRAC of the swarm has landed, from the batches up to that "
                        "batch boundary; later batches are recorded as late and count at the end (0 < FRAC <= 1; "
                        "default 1: wait for every upload)")
    p.add_argument("--incremental", action="store_true",
                   help="adjoint, closed loop: incremental planning -- one single-sortie library (256 maps) per "
                        "scenario, scheme and drift estimate (rounded to 0.1 ft/s; an estimate within 0.25 "
                        "ft/s of a cached one reuses it), built once; each sortie = the best combination of "
                        "it against the visits so far plus a short adjoint refinement from the previous plan "
                        "(--budget is then the refinement's per sortie, default 48); other parameters than "
                        "without it")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory; a closed loop keeps its journal there (DIR/journal.jsonl) and, run "
                        "again with the same DIR and settings, resumes from it")
    p.add_argument("--fresh", action="store_true",
                   help="closed loop: start over, moving DIR's files into DIR/previous-<timestamp>/ "
                        "(nothing is deleted)")
    p.set_defaults(run=run)
    return p


# ------------------------------------------------------------------------------------
class Progress:
    """A tqdm bar on a terminal, plain progress lines otherwise (to stderr)."""

    def __init__(self, total, desc="optimize", stream=None):
        self.stream = stream or sys.stderr
        self.total = max(int(total), 1)
        self.done_before = 0
        self.last = 0
        self.best = None
        self.bar = None
        self.next_line = 0.1
        self.t0 = time.perf_counter()
        if getattr(self.stream, "isatty", lambda: False)():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=self.total, desc=desc, unit="eval", file=self.stream, leave=True)
            except Exception:  # pragma: no cover - tqdm missing
                self.bar = None

    def __call__(self, evaluations, best):
        now = self.done_before + int(evaluations)
        self.best = best
        # a plan that has not scored a candidate yet reports -inf: say so instead
        best_text = f"{best:.4g}" if np.isfinite(best) else "(none yet)"
        if self.bar is not None:
            self.bar.update(max(0, now - self.last))
            self.bar.set_postfix(best=best_text)
        else:
            while now / self.total >= self.next_line - 1e-12 and self.next_line <= 1.0 + 1e-9:
                print(f"[optimize] {100 * self.next_line:3.0f}% {now} evaluations, best {best_text}, "
                      f"{time.perf_counter() - self.t0:.1f} s", file=self.stream, flush=True)
                self.next_line += 0.1
        self.last = now

    def end_plan(self):
        self.done_before = self.last

    def message(self, text):
        if self.bar is not None:
            self.bar.write(text)
        else:
            print(text, file=self.stream, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------------------
def optimize_scenario(scenario, *, strategy=None, optimizer="adjoint", budget=None, seed=0, wind_estimation=False,
                      scheme="paper", accounting="cumulative", horizon="single", robots=None, shards=1,
                      validation_runs=30, out=None, plots=True, optimizer_options=None, progress=True,
                      estimator_scheme=None, target_margin=0.0, reuse_library=False,
                      plan_time_limit=None, journal=False, fresh=False, upload_period=0.0,
                      plan_at_landed_fraction=1.0, incremental=False, estimate_failures=None) -> dict:
    """The whole ``pollinate optimize`` run as a function (used by ``pollinate reproduce``).

    Open loop: the plan of every sortie. Closed loop: the experiment engine flies each
    sortie in process (:func:`pollinate.inprocess.run_closed_loop_in_process`). Then
    the parameters are validated in ``validation_runs`` fresh micro runs. Returns the
    result dictionary (also written to ``out/result.json`` when ``out``), assembled by
    :func:`hive_supervisor.results.assemble_result` as the hive node's. ``journal`` (closed
    loop, with ``out``): keep the engine's journal in ``out`` and resume from it
    (``fresh``: move the old files aside first). ``upload_period``, ``plan_at_landed_fraction``:
    batched uploads and early planning of the closed loop (:mod:`hive_supervisor.experiment`).
    """
    from hive_supervisor.optimize import default_budget
    from hive_supervisor.planning import build_strategy

    from ..evaluation import evaluate_micro
    from ..inprocess import run_closed_loop_in_process

    mode = strategy or scenario.objective.strategy
    n = int(robots or scenario.swarm.robots)
    beta = scenario.objective.sorties
    plans = 1 if mode == "open" else beta
    n_plan = beta if (mode == "open" or horizon == "remaining") else 1
    per_plan = budget if budget is not None else default_budget(optimizer, n_plan)
    if incremental and budget is None:
        from hive_supervisor.optimize import INCREMENTAL_REFINE
        per_plan = INCREMENTAL_REFINE
    prog = Progress(per_plan * plans, desc=f"optimize {scenario.name}") if progress else None
    strat = build_strategy(scenario, strategy=mode, optimizer=optimizer, budget=budget, seed=seed,
                           wind_estimation=wind_estimation, scheme=scheme, accounting=accounting, horizon=horizon,
                           robots=n, optimizer_options=optimizer_options, progress=prog,
                           estimator_scheme=estimator_scheme, target_margin=target_margin,
                           reuse_library=reuse_library, plan_time_limit=plan_time_limit, incremental=incremental,
                           estimate_failures=estimate_failures)
    t0 = time.perf_counter()
    if mode == "open":
        params = strat.open_loop_plan()
        if prog:
            prog.end_plan()
        closed = None
    else:
        def loop_msg(text):
            if prog:
                prog.end_plan()
                prog.message(text)

        closed = run_closed_loop_in_process(scenario, strat, seed=seed, shard_count=shards, robots=n,
                                            progress=loop_msg, journal_dir=out if (journal and out) else None,
                                            fresh=fresh, upload_period=upload_period,
                                            plan_at_landed_fraction=plan_at_landed_fraction)
        params = list(closed["params"])
    opt_wall = time.perf_counter() - t0
    if prog:
        prog.close()
    result, macro, traces = assemble_result(scenario, strat, params=params, robots=n, closed=closed,
                                            optimization_wall_time=opt_wall, validation_runs=validation_runs)
    micro = None
    if validation_runs and validation_runs > 0:
        t1 = time.perf_counter()
        micro = evaluate_micro(scenario, params, runs=int(validation_runs), seed=seed + 1000003,
                               accounting=accounting, robots=n)
        result["micro_validation"] = {
            "runs": int(validation_runs), "per_run": micro["per_run"],
            "mean_map_metrics": {k: micro[k] for k in ("f1", "f2", "f3")},
            "cultivar_mean_visits": micro["cultivar_mean_visits"],
            "cultivar_ratio": micro.get("cultivar_ratio"),
            "per_sortie_total_visits": micro["per_sortie_total_visits"],
            "wind": micro["wind"], "wall_time": time.perf_counter() - t1,
            "note": ("open-loop replay of the parameters in fresh micro runs" if mode == "closed"
                     else "the plan flown in independent micro runs"),
        }
        if "cultivar_ratio_per_run" in micro:
            result["micro_validation"]["cultivar_ratio_per_run"] = micro["cultivar_ratio_per_run"]
    result["wall_time"] = time.perf_counter() - t0
    if out:
        write_result_files(out, scenario, strat, result, params, macro, micro, closed, traces, plots=plots,
                           name=f"{scenario.name}-{mode}-{optimizer}",
                           description=f"pollinate optimize --scenario {scenario.name} --strategy {mode} "
                                       f"--optimizer {optimizer} --seed {seed} (N={n}, {scheme}, {accounting})")
    return result


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    if args.robots is not None:
        scenario = scenario.with_overrides(robots=args.robots)
    mode = args.strategy or scenario.objective.strategy
    if args.wind_estimation and mode != "closed":
        raise ValueError("--wind-estimation needs --strategy closed")
    if (args.estimate_failures or scenario.objective.estimate_failures) and mode != "closed":
        raise ValueError("--estimate-failures needs --strategy closed")
    if args.shards < 1:
        raise ValueError("--shards must be >= 1")
    if args.budget is not None and args.budget < 1:
        raise ValueError("--budget must be >= 1")
    if args.validation_runs < 0:
        raise ValueError("--validation-runs must be >= 0 (0: no micro validation)")
    if not -0.5 < args.target_margin < 2.0:
        raise ValueError("--target-margin must lie in (-0.5, 2)")
    if args.plan_time_limit is not None and not args.plan_time_limit > 0:
        raise ValueError("--plan-time-limit must be > 0 seconds")
    from bee_agent.checks import landed_fraction_value, upload_period_value

    upload_period_value(args.upload_period, scenario.swarm.dt, "--upload-period")
    landed_fraction_value(args.plan_at_landed_fraction, "--plan-at-landed-fraction")
    if mode != "closed" and (args.upload_period or args.plan_at_landed_fraction != 1.0):
        raise ValueError("--upload-period/--plan-at-landed-fraction: need --strategy closed (the open loop flies "
                         "no sortie)")
    if args.incremental and (mode != "closed" or args.optimizer != "adjoint"):
        raise ValueError("--incremental needs --strategy closed and --optimizer adjoint")
    if args.incremental and args.reuse_library:
        raise ValueError("--incremental: replaces --reuse-library (use one of them)")
    if args.fresh:
        from hive_supervisor.journal import move_aside

        moved = move_aside(args.out)
        if moved:
            print(f"moved the earlier files of {args.out} into {moved}", file=sys.stderr)
    res = optimize_scenario(scenario, strategy=mode, optimizer=args.optimizer, budget=args.budget, seed=args.seed,
                            wind_estimation=args.wind_estimation, scheme=args.scheme, accounting=args.accounting,
                            horizon=args.horizon, robots=args.robots, shards=args.shards,
                            validation_runs=args.validation_runs, out=args.out, plots=not args.no_plots,
                            target_margin=args.target_margin, reuse_library=args.reuse_library,
                            plan_time_limit=args.plan_time_limit, journal=True, upload_period=args.upload_period,
                            plan_at_landed_fraction=args.plan_at_landed_fraction, incremental=args.incremental,
                            estimate_failures=True if args.estimate_failures else None)
    m = res["macro"]
    print(f"{scenario.name}: {mode} loop, {res['settings']['optimizer']}, {res['evaluations']} macro evaluations, "
          f"{res['wall_time_optimization']:.1f} s")
    print(f"  macro ({args.scheme}, {args.accounting}): f1={m['f1']:.4f} f2={m['f2']:.4f} f3={m['f3']:.1f}")
    if "closed_loop" in res:
        c = res["closed_loop"]["final_micro_metrics"]
        print(f"  closed loop, micro (recorded): f1={c['f1']:.4f} f2={c['f2']:.4f} f3={c['f3']:.1f}")
        pw = [s["plan_wall_time"] for s in res["closed_loop"]["sorties"] if s.get("plan_wall_time") is not None]
        if pw:
            print(f"  planning per sortie: mean {sum(pw) / len(pw):.2f} s, max {max(pw):.2f} s")
        for s in res["closed_loop"]["sorties"]:
            if s["drift_estimate"] is not None:
                print(f"    sortie {s['sortie']}: drift estimate ({s['drift_estimate'][0]:.2f}, "
                      f"{s['drift_estimate'][1]:.2f}), true wind {tuple(res['closed_loop']['true_wind'])}")
    if "micro_validation" in res:
        pr = res["micro_validation"]["per_run"]
        print(f"  micro ({res['validation_runs']} runs): " + " ".join(
            f"{k}={pr[k]['mean']:.4f}+-{pr[k]['sd']:.4f}" for k in ("f1", "f2", "f3")))
    print(f"wrote {os.path.join(args.out, 'params.yaml')}, result.json"
          + ("" if args.no_plots else ", trace.png, visits.png"))
    return 0
