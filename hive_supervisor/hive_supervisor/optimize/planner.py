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
    """

    def __init__(self, scenario, *, optimizer="adjoint", budget=None, seed=0, scheme="paper",
                 accounting="cumulative", metric=None, robots=None, optimizer_options=None, progress=None,
                 integrator="euler", backend="auto", target_margin=0.0):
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
        self._models = {}
        self.total_evaluations = 0

    def budget_for(self, n_sorties: int) -> int:
        """The evaluation budget of a plan of ``n_sorties`` sorties."""
        return self.budget if self.budget is not None else default_budget(self.optimizer_name, n_sorties)

    def model(self, drift=None):
        """The macro model the hive plans with (cached per drift)."""
        from ..macro import MacroModel

        key = (0.0, 0.0) if drift is None else (float(drift[0]), float(drift[1]))
        if key not in self._models:
            sw = self.scenario.swarm
            self._models[key] = MacroModel(self.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration,
                                           dt=sw.dt, scheme=self.scheme, integrator=self.integrator,
                                           drift=key, backend=self.backend)
        return self._models[key]

    def predict(self, params, drift=None) -> np.ndarray:
        """Macro prediction of one sortie's visits (the strategy's ``predictor``)."""
        return self.model(drift).sortie_visits(params.for_rows(self.layout.num_rows), self.robots)

    def plan(self, initial_visits, n_sorties, *, sortie_index=1, drift=None) -> list:
        t0 = time.perf_counter()
        rng = sortie_rng(self.seed, sortie_index)
        model = self.model(drift)
        evaluator = Evaluator(model, self.robots, shared_k_hov=self.space.shared_k_hov)
        objective = Objective(self.layout, self.metric, self.accounting, n_sorties, initial_visits,
                              target_scale=1.0 + self.target_margin)
        kwargs = {}
        if isinstance(self.optimizer, AdjointSearch):
            kwargs["library_rng"] = np.random.default_rng(
                np.random.SeedSequence(entropy=self.seed, spawn_key=(int(sortie_index), 1)))
        budget = self.budget_for(n_sorties)
        res = self.optimizer.run(self.space, evaluator, objective, budget, rng, progress=self.progress,
                                 **kwargs)
        params = [p.for_rows(self.layout.num_rows) for p in res["params"]]
        for p in params:
            p.check(num_rows=self.layout.num_rows, bounds=self.scenario.bounds, dt=self.scenario.swarm.dt)
        maps = evaluator.visits(params)
        self.total_evaluations += evaluator.count
        info = {k: v for k, v in res.items() if k not in ("params", "maps")}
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
