"""The planner the sortie strategies call, and the choice of optimiser (Section IV).

The hive solves the problem of eq. (19): maximise ``f(P)`` (eqs. 17-18) of the
visits the macro model predicts, within the bounds (20)-(21). Two optimisers
(:data:`OPTIMIZERS`): ``metropolis``, the paper's method
(:class:`hive_supervisor.optimize.metropolis.Metropolis`), and ``adjoint``
(:class:`hive_supervisor.optimize.adjoint_search.AdjointSearch`).

Both are budgeted by **macro evaluations** (one = one single-sortie solve of the
macro model; an adjoint gradient costs :data:`hive_supervisor.gradient.GRADIENT_COST`),
never by wall time, and are deterministic for a given seed: a planner derives its
generator from ``np.random.SeedSequence(entropy=seed, spawn_key=(sortie_index,))``
(:func:`sortie_rng`), so a run over ROS 2 and a run in process produce identical
parameters.

:class:`Planner` is what :class:`hive_supervisor.strategy.SortieStrategy` calls:
``plan(initial_visits, n_sorties, *, sortie_index, drift) -> list[SortieParams]``,
setting ``last_info = {evaluations, wall_time, trace, best_f, ...}``.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from .. import metrics
from .adjoint_search import AdjointSearch
from .evaluator import Evaluator
from .metropolis import Metropolis
from .objective import Objective
from .space import ParamSpace

OPTIMIZERS = ("metropolis", "adjoint")

DEFAULT_BUDGET_PER_SORTIE = {"metropolis": 2000, "adjoint": 1000}
"""Default budget of a ``plan`` call, in macro evaluations (single-sortie solves) per
sortie planned: 3000 for the adjoint search on the paper's 3-sortie open-loop cases
(~35-60 s on 2 cores), 1000 for a closed-loop plan of one sortie."""

DEFAULT_BUDGET = {k: 3 * v for k, v in DEFAULT_BUDGET_PER_SORTIE.items()}
"""Default budgets of a 3-sortie plan (the paper's open-loop cases)."""


#: What a plan's ``last_info["battery"]`` says on a scenario with a battery.
BATTERY_FALLBACK = ("not modelled by the planner: no adjoint of the battery approximation; planned with "
                    "unlimited energy")

MODEL_CACHE_SIZE = 8
"""Macro models a :class:`Planner` keeps (one per drift estimate, least recently used dropped)."""


def default_budget(optimizer: str, n_sorties: int) -> int:
    """Default evaluation budget of one plan of ``n_sorties`` sorties."""
    return int(DEFAULT_BUDGET_PER_SORTIE.get(optimizer, 1000) * max(1, int(n_sorties)))


def make_optimizer(name: str, **options):
    if name == "metropolis":
        return Metropolis(**options)
    if name == "adjoint":
        return AdjointSearch(**options)
    raise ValueError(f"optimizer: expected one of {', '.join(OPTIMIZERS)}, got {name!r}")


def sortie_rng(seed: int, sortie_index: int) -> np.random.Generator:
    """The optimiser's generator for the plan made before sortie ``sortie_index``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=(int(sortie_index),)))


class Planner:
    """Plans sorties with the macro model (``plan`` as :class:`SortieStrategy` expects).

    Parameters
    ----------
    scenario : Scenario
    optimizer : str or optimiser object (``metropolis``, ``adjoint``)
    budget : macro evaluations per ``plan`` call (default :func:`default_budget`: per sortie planned)
    seed : int
    scheme, accounting : the macro scheme and the multi-sortie accounting
    metric : default the scenario's objective metric
    robots : default the scenario's N
    optimizer_options : passed to the optimiser's constructor
    progress : optional callable(evaluations_used, best_f) (never affects results)
    target_margin : plan against the targets raised by this fraction (default 0: the
        scenario's targets; e.g. 0.08 buys robustness to the macro/micro mismatch and the
        within-row spread that f3, an L1 objective, otherwise splits half below target)
    reuse_library : adjoint optimiser only (default False: every plan draws and computes its
        own library, today's results). True: closed-loop plans share one quasi-random
        single-sortie library, drawn from the stream ``SeedSequence(seed, spawn_key=(0, 1))``
        for every sortie and computed once per :meth:`library_key` (drift estimate, scheme,
        integrator, backend, scenario and field, robots, bounds, seed, library size): a
        sortie's macro visit map does not depend on the earlier sorties (the model is linear
        and every sortie starts at the hive), only the objective does. Its evaluations are
        charged to each plan's budget as if recomputed. Warm start: the maps the previous
        plans refined (same key) join the library for free, and with a new key the previous
        plan's parameters are evaluated and prepended. Changes the parameters (another library
        stream), hence an option.
    plan_time_limit : seconds (default None: evaluations only). A plan stops when it is
        reached and returns the best plan found so far; the quasi-random library gets the
        optimiser's ``library_fraction`` of the time (at least one batch of 16; with
        ``reuse_library`` the next plans complete it, again within that share). The result
        then depends on the machine's speed.
    library_cache_size : libraries kept (least recently used dropped; default 4), each
        about ``library size x M x 8`` bytes, plus their warm-start entries (at most
        ``warm_entries``, default 256, per library).
    """

    def __init__(self, scenario, *, optimizer="adjoint", budget=None, seed=0, scheme="paper",
                 accounting="cumulative", metric=None, robots=None, optimizer_options=None, progress=None,
                 integrator="euler", backend="auto", target_margin=0.0, reuse_library=False,
                 plan_time_limit=None, library_cache_size=4, warm_entries=256):
        self.scenario = scenario
        self.target_margin = float(target_margin)
        self.layout = scenario.layout
        self.space = ParamSpace(scenario)
        if isinstance(optimizer, str):
            self.optimizer = make_optimizer(optimizer, **(optimizer_options or {}))
        else:
            self.optimizer = optimizer
        self.optimizer_name = getattr(self.optimizer, "name", str(optimizer))
        self.budget = None if budget is None else int(budget)
        self.seed = int(seed)
        self.scheme = scheme
        self.accounting = accounting
        self.metric = metric or scenario.objective.metric
        self.robots = int(robots or scenario.swarm.robots)
        self.integrator = integrator
        self.backend = backend
        self.progress = progress
        self.last_info: dict = {}
        self._models = OrderedDict()
        self.total_evaluations = 0
        self.reuse_library = bool(reuse_library)
        self.plan_time_limit = None if plan_time_limit is None else float(plan_time_limit)
        if self.plan_time_limit is not None and not self.plan_time_limit > 0:
            raise ValueError(f"plan_time_limit: expected a positive number of seconds, got {plan_time_limit!r}")
        self.library_cache_size = max(1, int(library_cache_size))
        self.warm_entries = max(0, int(warm_entries))
        self._libraries = OrderedDict()     # library_key -> {"library": (params, maps), "warm": (params, maps)}
        self._last_plan = None

    def budget_for(self, n_sorties: int) -> int:
        """The evaluation budget of a plan of ``n_sorties`` sorties."""
        return self.budget if self.budget is not None else default_budget(self.optimizer_name, n_sorties)

    def model(self, drift=None, failure_rate=None):
        """The macro model the hive plans with (cached per drift and failure rate, the last
        :data:`MODEL_CACHE_SIZE`), with the scenario's robot failure rate -- or ``failure_rate``
        when given (the closed loop's estimate, :mod:`hive_supervisor.failure_estimation`) -- as
        its loss term (the plan maximises the visits made; gradients stay exact).

        The scenario's battery is **not** modelled by the planner: the adjoint gradient
        (:mod:`hive_supervisor.gradient`) has no adjoint of the battery approximation, so the
        planner falls back to unlimited energy and says so in every plan's ``last_info``
        (``battery: "not modelled ..."``)."""
        from ..macro import MacroModel

        sw = self.scenario.swarm
        lam = float(getattr(sw, "failure_rate", 0.0)) if failure_rate is None else float(failure_rate)
        key = ((0.0, 0.0) if drift is None else (float(drift[0]), float(drift[1]))) + (lam,)
        if key in self._models:
            self._models.move_to_end(key)
        else:
            while len(self._models) >= MODEL_CACHE_SIZE:
                self._models.popitem(last=False)
            self._models[key] = MacroModel(self.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration,
                                           dt=sw.dt, scheme=self.scheme, integrator=self.integrator,
                                           drift=key[:2], backend=self.backend, failure_rate=lam)
        return self._models[key]

    def predict(self, params, drift=None, failure_rate=None) -> np.ndarray:
        """Macro prediction of one sortie's visits (the strategy's ``predictor``)."""
        return self.model(drift, failure_rate).sortie_visits(params.for_rows(self.layout.num_rows), self.robots)

    def library_key(self, drift, budget: int, n_sorties: int = 1, failure_rate=None) -> tuple:
        """What a plan's quasi-random library depends on (``reuse_library``): the drift
        estimate, scheme, integrator, backend, scenario and field, robots, bounds, seed and
        library size (from the budget and ``library_fraction``) -- not the sortie index nor
        the visits so far."""
        d = (0.0, 0.0) if drift is None else (float(drift[0]), float(drift[1]))
        sw = self.scenario.swarm
        lib_size = max(2 * int(n_sorties), int(self.optimizer.library_fraction * int(budget)))
        bounds = tuple(sorted((k, tuple(np.ravel(v).tolist())) for k, v in self.scenario.bounds.items()))
        lam = float(getattr(sw, "failure_rate", 0.0)) if failure_rate is None else float(failure_rate)
        return (d, lam, self.scheme, self.integrator, self.backend, self.scenario.name, self.layout.num_cells,
                float(sw.k_fly), float(sw.sortie_duration), float(sw.dt), self.robots, bounds,
                bool(self.space.shared_k_hov), self.seed, lib_size)

    def plan(self, initial_visits, n_sorties, *, sortie_index=1, drift=None, failure_rate=None) -> list:
        """Optimise ``n_sorties`` sorties from ``initial_visits``; ``failure_rate`` (1/s): plan
        with this rate instead of the scenario's (None: the scenario's)."""
        t0 = time.perf_counter()
        rng = sortie_rng(self.seed, sortie_index)
        model = self.model(drift, failure_rate)
        evaluator = Evaluator(model, self.robots, shared_k_hov=self.space.shared_k_hov)
        if self.plan_time_limit is not None:
            evaluator.deadline = t0 + self.plan_time_limit
            frac = getattr(self.optimizer, "library_fraction", 1.0)
            evaluator.library_deadline = t0 + frac * self.plan_time_limit
        objective = Objective(self.layout, self.metric, self.accounting, n_sorties, initial_visits,
                              target_scale=1.0 + self.target_margin)
        kwargs = {}
        budget = self.budget_for(n_sorties)
        entry = None
        reuse = self.reuse_library and isinstance(self.optimizer, AdjointSearch)
        if isinstance(self.optimizer, AdjointSearch):
            lib_stream = (0, 1) if reuse else (int(sortie_index), 1)
            kwargs["library_rng"] = np.random.default_rng(
                np.random.SeedSequence(entropy=self.seed, spawn_key=lib_stream))
        if reuse:
            key = self.library_key(drift, budget, n_sorties, failure_rate)
            entry = self._libraries.get(key)
            if entry is not None:
                self._libraries.move_to_end(key)
                kwargs["library"] = entry["library"]
                kwargs["warm"] = entry["warm"]
            elif self._last_plan is not None:
                kwargs["initial"] = list(self._last_plan)
        res = self.optimizer.run(self.space, evaluator, objective, budget, rng, progress=self.progress,
                                 **kwargs)
        if reuse:
            self._store_library(key, entry, res)
        params = [p.for_rows(self.layout.num_rows) for p in res["params"]]
        self._last_plan = params
        for p in params:
            p.check(num_rows=self.layout.num_rows, bounds=self.scenario.bounds, dt=self.scenario.swarm.dt)
        maps = evaluator.visits(params)
        self.total_evaluations += evaluator.count
        info = {k: v for k, v in res.items() if k not in ("params", "maps", "library", "refined")}
        if reuse:
            info.update(library_reused=entry is not None, libraries_cached=len(self._libraries))
        if self.plan_time_limit is not None:
            info.update(plan_time_limit=self.plan_time_limit, time_limited=bool(evaluator.time_limited))
        if failure_rate is not None or model.failure_rate > 0:
            info["failure_rate"] = float(model.failure_rate)
        if getattr(self.scenario.swarm, "battery", None) is not None:
            info["battery"] = BATTERY_FALLBACK
        info.update(optimizer=self.optimizer_name, evaluations=evaluator.count, budget=budget,
                    wall_time=time.perf_counter() - t0, seed=self.seed, sortie_index=int(sortie_index),
                    n_sorties=int(n_sorties), drift=None if drift is None else [float(drift[0]), float(drift[1])],
                    metric=self.metric, accounting=self.accounting, scheme=self.scheme,
                    target_margin=self.target_margin,
                    best_f=float(metrics.metric(self.metric, objective.total(maps), objective.true_target)),
                    planned_f=float(objective.value(maps)), predicted_metrics=objective.all_metrics(maps))
        self.last_info = info
        self.last_maps = maps
        return params

    def _store_library(self, key, entry, res):
        """Keep the plan's quasi-random library under ``key`` (also a part of it cut by the
        time limit: the next plan with the key computes the rest) and add the refined maps to
        the key's warm-start entries (the newest :attr:`warm_entries` kept)."""
        lib_params, lib_maps = res["library"]
        if entry is None:
            entry = {"warm": ([], np.zeros((0, np.asarray(lib_maps).shape[1])))}
            self._libraries[key] = entry
            while len(self._libraries) > self.library_cache_size:
                self._libraries.popitem(last=False)
        if "library" not in entry or len(lib_params) > len(entry["library"][0]):
            maps = np.array(lib_maps)
            maps.setflags(write=False)
            entry["library"] = (list(lib_params), maps)
        r_params, r_maps = res["refined"]
        if len(r_params) and self.warm_entries:
            w_params = (list(entry["warm"][0]) + list(r_params))[-self.warm_entries:]
            w_maps = np.concatenate([entry["warm"][1], r_maps])[-self.warm_entries:]
            w_maps.setflags(write=False)
            entry["warm"] = (w_params, w_maps)
