"""Robot failures and batteries on the paper's three cases (``pollinate failures-report``, issue 12).

For each of the paper's cases (Tables II, III, IV: the scenarios uniform, nonuniform, wind and
their plans) under four conditions -- no failures; failure rate ``lambda = 1/600`` s; batteries
of 120 +- 30 s flight time (the ``battery`` scenario's ``swarm.battery``); both -- the report
gives

* **macro vs micro**: the L1 distance over the flower cells between the macro model's visit
  map of the case's plan (cumulative over its sorties; the scenario's wind, if any, as the
  macro drift, as ``pollinate fidelity`` does) and the mean of ``runs`` micro runs, relative
  to the micro total, ``sum_F |macro - micro| / sum_F micro``
  (:func:`pollinate.fidelity.l1_error`), plus the micro mean's own noise floor
  (:func:`pollinate.fidelity.noise_floor`). Macro with failures: the loss term of eq. (13);
  with the battery: the return approximation (:class:`hive_supervisor.macro.MacroModel`).
* **closed loop**: f1 and f2 (eqs. 17-18, of the visits made, all sorties) reached by the
  closed loop in process (:func:`pollinate.inprocess.run_closed_loop_in_process`; the same
  engine as over DDS) when the planner uses the scenario's failure rate (``known lambda``)
  and when it estimates it from the robots that come back (``estimated lambda``,
  :mod:`hive_supervisor.failure_estimation`), with the last estimate. Without failures
  every robot comes back, the estimate is 0 = the scenario's rate and both runs are the
  same (run once, shown in both columns). The planner does not model the battery (no
  adjoint of its approximation; it plans with unlimited energy and says so).

The agreement's macro scheme is ``scheme`` (default ``accurate``, the closest to the micro
model; ``paper`` is the paper's, ~10 % off on these plans); the planner's is ``plan_scheme``
(default ``paper``, as the hive node's). Run time is bounded by ``runs`` (micro runs per case and condition), ``budget`` (macro
evaluations per plan) and the optional ``robots``/``sorties`` overrides.
"""

from __future__ import annotations

import time

import numpy as np

from field_world.scenario import load_scenario, scenario_from_mapping

from .fidelity import l1_error, noise_floor

CASES = (("II", "uniform", "paper-table-2"), ("III", "nonuniform", "paper-table-3"), ("IV", "wind", "paper-table-4"))
FAILURE_RATE = 1.0 / 600.0
CONDITIONS = ("none", "failures", "battery", "both")
CONDITION_LABELS = {"none": "no failures", "failures": "lambda = 1/600 s", "battery": "battery 120 +- 30 s",
                    "both": "lambda = 1/600 s + battery"}


def battery_mapping() -> dict:
    """The ``battery`` scenario's ``swarm.battery`` (120 +- 30 s, min 30, drains 1 / 0.5, 5 ft/s, margin 5 s)."""
    return dict(load_scenario("battery").raw["swarm"]["battery"])


def variant(scenario, condition: str, *, robots=None, sorties=None):
    """``scenario`` under ``condition`` (one of :data:`CONDITIONS`), validated; overrides
    ``robots`` and ``sorties`` when given."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition: expected one of {', '.join(CONDITIONS)}, got {condition!r}")
    raw = dict(scenario.raw)
    sw = dict(raw["swarm"])
    sw.pop("failure_rate", None)
    sw.pop("battery", None)
    if condition in ("failures", "both"):
        sw["failure_rate"] = FAILURE_RATE
    if condition in ("battery", "both"):
        sw["battery"] = battery_mapping()
    if robots is not None:
        sw["robots"] = int(robots)
    raw["swarm"] = sw
    obj = dict(raw["objective"])
    if sorties is not None:
        obj["sorties"] = int(sorties)
    obj["strategy"] = "closed"
    obj.pop("estimate_failures", None)
    raw["objective"] = obj
    raw["name"] = f"{scenario.name}-{condition}"
    return scenario_from_mapping(raw, source=scenario.source)


def macro_map(scenario, params, scheme: str) -> np.ndarray:
    """Cumulative visits made (M,) of ``params`` in the macro model (wind as drift)."""
    from hive_supervisor.macro import MacroModel

    drift = tuple(scenario.wind) if scenario.wind else (0.0, 0.0)
    m = MacroModel.from_scenario(scenario, scheme=scheme, drift=drift)
    return np.sum([m.sortie_visits(p, scenario.swarm.robots) for p in params], axis=0)


def agreement(scenario, params, *, runs: int, seed: int, scheme: str) -> dict:
    """Macro vs the mean of ``runs`` micro runs for one case and condition (module docstring)."""
    from .evaluation import micro_runs

    per_run = micro_runs(scenario, params, runs=runs, seed=seed).sum(axis=1)     # (runs, M)
    micro = per_run.mean(axis=0)
    macro = macro_map(scenario, params, scheme)
    fl = scenario.layout.flower_mask
    return {"l1": l1_error(macro, micro, fl), "noise": noise_floor(per_run, fl) if runs > 1 else float("nan"),
            "macro_total": float(macro[fl].sum()), "micro_total": float(micro[fl].sum())}


def closed_loop(scenario, *, estimate: bool, budget: int, seed: int, scheme: str) -> dict:
    """f1, f2 of the closed loop in process (module docstring) and the last failure estimate."""
    from hive_supervisor.planning import build_strategy

    from .inprocess import run_closed_loop_in_process

    strategy = build_strategy(scenario, strategy="closed", budget=budget, seed=seed, scheme=scheme,
                              estimate_failures=bool(estimate))
    rec = run_closed_loop_in_process(scenario, strategy, seed=seed)
    fm = rec["final_metrics"]
    est = rec.get("final_failure_estimate")
    return {"f1": float(fm["f1"]), "f2": float(fm["f2"]),
            "lambda_hat": None if est is None else est["rate"],
            "returned": int(sum(e.get("robots_returned", 0) for e in rec["sorties"])),
            "flown": int(sum(e.get("robots_flown", 0) for e in rec["sorties"]))}


def failures_report(*, cases=CASES, conditions=CONDITIONS, runs=5, budget=100, seed=0, scheme="accurate",
                    plan_scheme="paper", robots=None, sorties=None, progress=None) -> dict:
    """Every case x condition: :func:`agreement` and the closed loops with and without the
    estimate. Returns ``{"rows": [...], "settings": {...}, "wall_time": s}``."""
    from .cli.common import resolve_params

    t0 = time.perf_counter()
    rows = []
    for table, scen, params_name in cases:
        base = load_scenario(scen)
        q = base.layout.num_rows
        plan = [p.for_rows(q) for p in resolve_params(params_name)]
        for cond in conditions:
            sc = variant(base, cond, robots=robots, sorties=sorties)
            agr = agreement(sc, plan, runs=runs, seed=seed, scheme=scheme)
            if progress:
                progress(f"Table {table}, {cond}: macro vs micro {100 * agr['l1']:.2f} %")
            known = closed_loop(sc, estimate=False, budget=budget, seed=seed, scheme=plan_scheme)
            if sc.swarm.failure_rate > 0:
                est = closed_loop(sc, estimate=True, budget=budget, seed=seed, scheme=plan_scheme)
            else:
                est = dict(known, lambda_hat=0.0, same_as_known=True)
            if progress:
                progress(f"Table {table}, {cond}: closed loop f1 {known['f1']:.3f} / {est['f1']:.3f}")
            rows.append({"table": table, "scenario": scen, "condition": cond,
                         "failure_rate": float(sc.swarm.failure_rate), "battery": sc.swarm.battery is not None,
                         "sorties_plan": len(plan), "sorties_closed": sc.objective.sorties,
                         "agreement": agr, "closed_known": known, "closed_estimated": est})
    return {"rows": rows, "wall_time": time.perf_counter() - t0,
            "settings": {"runs": runs, "budget": budget, "seed": seed, "scheme": scheme, "plan_scheme": plan_scheme,
                         "robots": robots,
                         "sorties": sorties}}


def format_report(res) -> str:
    """The report as a Markdown table."""
    lines = ["| table | condition | macro vs micro L1 | micro noise | macro / micro total | closed loop, known "
             "lambda: f1 / f2 | estimated lambda: f1 / f2 | lambda_hat [1/s] | robots back |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        a, k, e = r["agreement"], r["closed_known"], r["closed_estimated"]
        lam = "-" if e.get("lambda_hat") is None else f"{e['lambda_hat']:.5f}"
        if e.get("same_as_known"):
            lam += " (= known, same run)"
        ratio = a["macro_total"] / a["micro_total"] if a["micro_total"] else float("nan")
        lines.append(f"| {r['table']} | {CONDITION_LABELS[r['condition']]} | {100 * a['l1']:.2f} % | "
                     f"{100 * a['noise']:.2f} % | {ratio:.3f} | {k['f1']:.3f} / {k['f2']:.3f} | "
                     f"{e['f1']:.3f} / {e['f2']:.3f} | {lam} | {k['returned']} / {k['flown']} |")
    return "\n".join(lines)
