"""One factory for the hive's strategy, used by ``pollinate optimize`` and the ROS 2 hive node.

``build_strategy(scenario, ...)`` wires a :class:`hive_supervisor.optimize.Planner`
(the optimiser and its macro model), an optional
:class:`hive_supervisor.wind_estimation.DriftEstimator` and the macro predictor into
a :class:`hive_supervisor.strategy.SortieStrategy`. Everything it builds is
deterministic for a given ``seed``: the same arguments give the same parameters
in process and over ROS 2.
"""

from __future__ import annotations

from .failure_estimation import FailureEstimator
from .optimize import OPTIMIZERS, Planner
from .strategy import HORIZONS, MODES, SortieStrategy
from .wind_estimation import DriftEstimator

__all__ = ["build_strategy", "build_planner", "strategy_from_settings"]

DEFAULT_OPTIMIZER = "adjoint"


def build_planner(scenario, *, optimizer=DEFAULT_OPTIMIZER, budget=None, seed=0, scheme="paper",
                  accounting="cumulative", robots=None, optimizer_options=None, progress=None,
                  target_margin=0.0, reuse_library=False, plan_time_limit=None, incremental=False) -> Planner:
    """The planner alone (see :class:`hive_supervisor.optimize.Planner`)."""
    if isinstance(optimizer, str) and optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer: expected one of {', '.join(OPTIMIZERS)}, got {optimizer!r}")
    return Planner(scenario, optimizer=optimizer, budget=budget, seed=seed, scheme=scheme, accounting=accounting,
                   robots=robots, optimizer_options=optimizer_options, progress=progress,
                   target_margin=target_margin, reuse_library=reuse_library, plan_time_limit=plan_time_limit,
                   incremental=incremental)


def build_strategy(scenario, *, strategy=None, optimizer=DEFAULT_OPTIMIZER, budget=None, seed=0,
                   wind_estimation=False, scheme="paper", accounting="cumulative", horizon="single",
                   robots=None, optimizer_options=None, estimator_scheme=None, progress=None,
                   target_margin=0.0, reuse_library=False, plan_time_limit=None,
                   incremental=False, estimate_failures=None) -> SortieStrategy:
    """A :class:`SortieStrategy` for ``scenario``.

    Parameters
    ----------
    strategy : "open" | "closed"
        Default ``scenario.objective.strategy``.
    optimizer : one of :data:`OPTIMIZERS` (default ``"adjoint"``; ``"metropolis"`` is the paper's).
    budget : macro evaluations per plan (default :func:`default_budget`: 1000 per sortie
        planned for ``adjoint``, 2000 for ``metropolis``).
    seed : int
        The optimiser's seed (the plan before sortie ``j`` uses the stream
        ``SeedSequence(seed, spawn_key=(j,))``).
    wind_estimation : bool
        Closed loop only: fit a drift to the uploads before each sortie and plan with it.
    scheme, accounting : macro scheme of the planner; multi-sortie accounting.
    horizon : "single" (the paper: optimise the next sortie alone) | "remaining".
    robots : swarm size N (default the scenario's).
    estimator_scheme : macro scheme of the wind fit (default: the planner's ``scheme``).
    progress : optional callable(evaluations, best_f) for progress display.
    target_margin : plan against the targets raised by this fraction (default 0).
    reuse_library : adjoint only: one single-sortie library per drift estimate shared by the
        closed-loop plans, plus warm starts (default False; other parameters when True).
    plan_time_limit : seconds per plan, then the best plan so far (default None: no limit).
    incremental : adjoint only: incremental closed-loop planning (default False, today's
        results): one single-sortie library per (scenario, scheme, rounded drift estimate),
        built once and reused by every plan (a nearby drift estimate reuses it), each plan a
        combination search over it plus a short adjoint refinement from the previous plan
        (``budget``, if given, is that refinement's); see
        :class:`hive_supervisor.optimize.Planner`. With ``wind_estimation`` the drift fit
        starts from the previous estimate (``DriftEstimator(warm_start=True)``). Other
        parameters when True.
    estimate_failures : bool or None
        Closed loop only: estimate the robot failure rate from the robots that come back
        (:class:`hive_supervisor.failure_estimation.FailureEstimator`) and plan each sortie
        with the estimate instead of the scenario's rate (default None: the scenario's
        ``objective.estimate_failures``, itself default false; False: plan with the scenario's
        rate, as before).
    """
    mode = strategy or scenario.objective.strategy
    if mode not in MODES:
        raise ValueError(f"strategy: expected one of {', '.join(MODES)}, got {mode!r}")
    if horizon not in HORIZONS:
        raise ValueError(f"horizon: expected one of {', '.join(HORIZONS)}, got {horizon!r}")
    if incremental and mode != "closed":
        raise ValueError("incremental: only meaningful with the closed-loop strategy")
    planner = build_planner(scenario, optimizer=optimizer, budget=budget, seed=seed, scheme=scheme,
                            accounting=accounting, robots=robots, optimizer_options=optimizer_options,
                            progress=progress, target_margin=target_margin, reuse_library=reuse_library,
                            plan_time_limit=plan_time_limit, incremental=incremental)
    estimator = None
    if wind_estimation:
        if mode != "closed":
            raise ValueError("wind_estimation: only meaningful with the closed-loop strategy")
        estimator = DriftEstimator(scenario, scheme=estimator_scheme or scheme, robots=planner.robots,
                                   warm_start=bool(incremental))
    if estimate_failures is None:
        estimate_failures = bool(getattr(scenario.objective, "estimate_failures", False))
    failure_estimator = None
    if estimate_failures:
        if mode != "closed":
            raise ValueError("estimate_failures: only meaningful with the closed-loop strategy")
        if incremental:
            raise ValueError("estimate_failures: not with incremental planning (its library is built for the "
                             "scenario's failure rate); use one of them")
        failure_estimator = FailureEstimator(scenario, scheme=scheme, robots=planner.robots)
    n_plan = scenario.objective.sorties if mode == "open" or horizon == "remaining" else 1
    settings = {"strategy": mode, "optimizer": planner.optimizer_name, "budget": planner.budget_for(n_plan),
                "seed": int(seed), "wind_estimation": bool(wind_estimation), "scheme": scheme,
                "estimator_scheme": (estimator_scheme or scheme) if wind_estimation else None,
                "accounting": accounting, "horizon": horizon, "robots": planner.robots,
                "metric": planner.metric, "target_margin": float(target_margin)}
    if reuse_library:
        settings["reuse_library"] = True
    if plan_time_limit is not None:
        settings["plan_time_limit"] = float(plan_time_limit)
    if incremental:
        settings["incremental"] = True
    if estimate_failures:
        settings["estimate_failures"] = True
    return SortieStrategy(scenario, planner, mode=mode, horizon=horizon, drift_estimator=estimator,
                          predictor=planner.predict, settings=settings, failure_estimator=failure_estimator)


def strategy_from_settings(scenario, settings: dict, *, budget: int) -> SortieStrategy:
    """:func:`build_strategy` from the hive node's parameters (``strategy``, ``optimizer``,
    ``seed``, ``wind_estimation``, ``scheme``, ``accounting``, ``horizon``,
    ``target_margin``, ``incremental``, ``estimate_failures``; an empty ``strategy``/``optimizer``
    means the default; ``estimate_failures`` is on when the parameter or the scenario's
    ``objective.estimate_failures`` is true)."""
    kw = {"optimizer": settings["optimizer"]} if settings.get("optimizer") else {}
    return build_strategy(scenario, strategy=settings.get("strategy") or None, budget=budget,
                          seed=settings.get("seed", 0), wind_estimation=settings.get("wind_estimation", False),
                          scheme=settings.get("scheme", "paper"), accounting=settings.get("accounting", "cumulative"),
                          horizon=settings.get("horizon", "single"), target_margin=settings.get("target_margin", 0.0),
                          incremental=bool(settings.get("incremental", False)),
                          estimate_failures=bool(settings.get("estimate_failures", False)) or None, **kw)
