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
from .incremental import DRIFT_STEP, DRIFT_TOLERANCE, LIBRARY_BYTES, LibraryCache, quantise_drift, scenario_fingerprint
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


INCREMENTAL_LIBRARY = 256
"""Default size of an incremental planner's quasi-random library (maps, computed once per key)."""

INCREMENTAL_REFINE = 48
"""Default refinement budget of one incremental plan (macro evaluations; a gradient costs 4)."""


def _positive_int(value, name, low=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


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
    library_bytes : memory bound (bytes) of the visit maps a planner keeps across plans, all
        libraries and warm entries together (default :data:`LIBRARY_BYTES`, 1 GiB; least
        recently used libraries dropped first, :class:`LibraryCache`), and of the maps one
        adjoint plan holds (its quasi-random library is cut to ``library_bytes / (8 M)``
        maps, and its working library stops growing there). With the defaults nothing is cut
        below a budget of ~600,000 evaluations on the paper's field, so results are today's;
        the evaluator's own cache is bounded separately (:data:`evaluator.CACHE_BYTES`).
    incremental : adjoint optimiser only (default False: today's results). True: closed-loop
        planning that reuses what earlier plans computed -- one quasi-random library of
        ``library_size`` single-sortie maps (default :data:`INCREMENTAL_LIBRARY`), drawn from
        ``SeedSequence(seed, spawn_key=(0, 2))`` and computed once per key (scenario
        fingerprint, scheme, integrator, backend, robots, seed, drift estimate rounded to
        ``drift_step``; not charged to later plans); a drift estimate within
        ``drift_tolerance`` of a cached library's drift reuses that library, and the plan is
        then made under that library's drift; a drift farther than that from every cached
        one gets a library of its own of ``drift_library_fraction x library_size`` maps
        (the first plan's library is full size). Each plan is then the combination search
        over the library, the maps refined by the earlier plans with the same key (free)
        and the previous plan (evaluated when its key differs), against the current
        objective, plus a short block-adjoint refinement of ``refine_budget`` evaluations
        (default :data:`INCREMENTAL_REFINE`; ``budget``, if given, replaces it), all within
        ``plan_time_limit`` when set. Other parameters than without it, hence an option.
    """

    def __init__(self, scenario, *, optimizer="adjoint", budget=None, seed=0, scheme="paper",
                 accounting="cumulative", metric=None, robots=None, optimizer_options=None, progress=None,
                 integrator="euler", backend="auto", target_margin=0.0, reuse_library=False,
                 plan_time_limit=None, library_cache_size=4, warm_entries=256, library_bytes=LIBRARY_BYTES,
                 incremental=False, library_size=None, refine_budget=None, drift_step=DRIFT_STEP,
                 drift_tolerance=DRIFT_TOLERANCE, drift_library_fraction=0.5):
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
        map_bytes = 8 * max(1, self.layout.num_cells)
        if not (isinstance(library_bytes, (int, np.integer)) and library_bytes >= 2 * map_bytes):
            raise ValueError(f"library_bytes: expected an integer of at least {2 * map_bytes} bytes (two visit "
                             f"maps of this field), got {library_bytes!r}")
        self.library_bytes = int(library_bytes)
        self.max_maps = self.library_bytes // map_bytes
        """Most visit maps one plan, or the planner's library cache, holds (``library_bytes``)."""
        # library_key -> {"library": (params, maps), "warm": (params, maps)}, bounded (LRU)
        self._libraries = LibraryCache(self.library_cache_size, self.library_bytes)
        self._last_plan = None
        self._last_key = None
        self.incremental = bool(incremental)
        if self.incremental and not isinstance(self.optimizer, AdjointSearch):
            raise ValueError(f"incremental: needs the adjoint optimiser, got {self.optimizer_name!r}")
        if self.incremental and self.reuse_library:
            raise ValueError("incremental: reuse_library is a different library policy; use one of them")
        self.library_size = _positive_int(INCREMENTAL_LIBRARY if library_size is None else library_size,
                                          "library_size")
        self.refine_budget = None if refine_budget is None else _positive_int(refine_budget, "refine_budget", 0)
        self.drift_step = float(drift_step)
        quantise_drift(None, self.drift_step)          # checks drift_step
        if not (np.isfinite(drift_tolerance) and drift_tolerance >= 0):
            raise ValueError(f"drift_tolerance: expected a distance >= 0 (length/s), got {drift_tolerance!r}")
        self.drift_tolerance = float(drift_tolerance)
        if not 0 < float(drift_library_fraction) <= 1:
            raise ValueError(f"drift_library_fraction: expected a fraction in (0, 1], got {drift_library_fraction!r}")
        self.drift_library_fraction = float(drift_library_fraction)
        self._fingerprint = None
        self.library_builds = 0
        """Libraries an incremental planner has computed (or completed) so far."""

    def budget_for(self, n_sorties: int) -> int:
        """The evaluation budget of a plan of ``n_sorties`` sorties (incremental: of its
        refinement; the library is computed once per key on top)."""
        if self.incremental:
            return self._refine_budget()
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
        """Parameters of ``n_sorties`` sorties from ``initial_visits`` (the visits recorded so
        far) under ``drift`` (None: no drift), with the stream :func:`sortie_rng` of
        ``sortie_index``; ``failure_rate`` (1/s): plan with this rate instead of the scenario's
        (None: the scenario's; not with ``incremental``, whose library is built for the
        scenario's rate); diagnostics in :attr:`last_info`, maps in :attr:`last_maps`."""
        if self.incremental:
            if failure_rate is not None:
                raise ValueError("incremental: plans with the scenario's failure rate; an estimated failure_rate "
                                 "(estimate_failures) needs the default planner")
            return self._plan_incremental(initial_visits, n_sorties, sortie_index, drift)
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
            entry = self._libraries.get(key)        # (marked recently used)
            if entry is not None:
                kwargs["library"] = entry["library"]
                kwargs["warm"] = entry["warm"]
            elif self._last_plan is not None:
                kwargs["initial"] = list(self._last_plan)
        if isinstance(self.optimizer, AdjointSearch) and self.max_maps < budget:
            # the memory bound can bite (never at the default budgets on the paper's field)
            kwargs["max_maps"] = self.max_maps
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
        return self._finish(params, maps, info, evaluator=evaluator, budget=budget, t0=t0,
                            sortie_index=sortie_index, n_sorties=n_sorties, drift=drift, objective=objective)

    def _finish(self, params, maps, info, *, evaluator, budget, t0, sortie_index, n_sorties, drift, objective):
        """The diagnostics every plan reports (into ``info``, kept as :attr:`last_info`, with
        :attr:`last_maps`); returns ``params``."""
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
        if "library" not in entry or len(lib_params) > len(entry["library"][0]):
            maps = np.array(lib_maps)
            maps.setflags(write=False)
            entry["library"] = (list(lib_params), maps)
        self._add_warm(entry, res["refined"])
        self._libraries.put(key, entry)

    def _add_warm(self, entry, refined):
        """Append the maps a plan refined to ``entry``'s warm-start entries (the newest
        :attr:`warm_entries` kept)."""
        r_params, r_maps = refined
        if len(r_params) and self.warm_entries:
            w_params = (list(entry["warm"][0]) + list(r_params))[-self.warm_entries:]
            w_maps = np.concatenate([entry["warm"][1], r_maps])[-self.warm_entries:]
            w_maps.setflags(write=False)
            entry["warm"] = (w_params, w_maps)

    # ---- incremental closed-loop planning -----------------------------------------
    def incremental_key(self, drift) -> tuple:
        """``(what the maps depend on but the drift, drift rounded to drift_step)``: the key
        of an incremental library (scenario fingerprint, scheme, integrator, backend, robots,
        seed, library size; not the sortie index nor the visits so far)."""
        if self._fingerprint is None:
            self._fingerprint = scenario_fingerprint(self.scenario)
        return ((self._fingerprint, self.scheme, self.integrator, self.backend, self.robots, self.seed,
                 self.library_size), quantise_drift(drift, self.drift_step))

    def _library_points(self, stop, start=0):
        """Points ``start .. stop-1`` of the incremental library stream as parameter sets (a
        Sobol prefix of the full library, so a smaller drift library is the full one's first
        maps). The points are drawn once (``library_size x (d + 1)`` numbers, kept)."""
        from .library import library_points

        if getattr(self, "_points", None) is None or self._points[0] != self.library_size:
            rng = np.random.default_rng(np.random.SeedSequence(entropy=self.seed, spawn_key=(0, 2)))
            self._points = (self.library_size, library_points(self.space, self.library_size, rng))
        return [self.space.to_params(u, r) for u, r in self._points[1][start:stop]]

    def _refine_budget(self) -> int:
        """An incremental plan's refinement budget: ``refine_budget``, else ``budget``, else
        :data:`INCREMENTAL_REFINE`."""
        if self.refine_budget is not None:
            return self.refine_budget
        return self.budget if self.budget is not None else INCREMENTAL_REFINE

    def _plan_incremental(self, initial_visits, n_sorties, sortie_index, drift):
        """One incremental plan (see the class docstring, ``incremental``)."""
        t0 = time.perf_counter()
        rng = sortie_rng(self.seed, sortie_index)
        match, qdrift = self.incremental_key(drift)
        key, entry = self._libraries.nearest(match, qdrift, self.drift_tolerance)
        reused = entry is not None
        if entry is None:
            size = self.library_size
            if self._libraries.has_prefix(match):       # a library of another drift exists: a smaller one
                size = max(2 * int(n_sorties), int(round(self.drift_library_fraction * self.library_size)))
            size = max(1, min(size, self.max_maps - min(self.warm_entries, self.max_maps // 2)))
            key, entry = (match, qdrift), {"size": size, "library": ([], np.zeros((0, self.layout.num_cells))),
                                           "warm": ([], np.zeros((0, self.layout.num_cells)))}
        lib_drift = key[1]
        model = self.model(lib_drift)
        evaluator = Evaluator(model, self.robots, shared_k_hov=self.space.shared_k_hov)
        if self.plan_time_limit is not None:
            evaluator.deadline = t0 + self.plan_time_limit
            evaluator.library_deadline = t0 + self.optimizer.library_fraction * self.plan_time_limit
        lib_params, lib_maps = entry["library"]
        built = 0
        if len(lib_params) < entry["size"]:              # build (or complete) the library, in batches
            chunk = 64 if evaluator.deadline is None else 16
            more_p, more_m = [], []
            for k in range(len(lib_params), entry["size"], chunk):
                if (more_p or len(lib_params)) and evaluator.past_deadline(evaluator.library_deadline):
                    break
                part = self._library_points(min(k + chunk, entry["size"]), k)
                more_m.append(evaluator.visits(part))
                more_p += part
            if len(more_p):
                lib_maps = np.concatenate([lib_maps] + more_m)
                lib_maps.setflags(write=False)
                lib_params = list(lib_params) + list(more_p)
                entry["library"] = (lib_params, lib_maps)
                self.library_builds += 1
                built = len(more_p)
        objective = Objective(self.layout, self.metric, self.accounting, n_sorties, initial_visits,
                              target_scale=1.0 + self.target_margin)
        refine = self._refine_budget()
        initial = list(self._last_plan) if (self._last_plan is not None and self._last_key != key) else None
        res = self.optimizer.run(self.space, evaluator, objective, refine, rng, progress=self.progress,
                                 library=(lib_params, lib_maps), warm=entry["warm"], initial=initial,
                                 charge_library=False, max_maps=self.max_maps)
        self._add_warm(entry, res["refined"])
        self._libraries.put(key, entry)
        params = [p.for_rows(self.layout.num_rows) for p in res["params"]]
        self._last_plan, self._last_key = params, key
        for p in params:
            p.check(num_rows=self.layout.num_rows, bounds=self.scenario.bounds, dt=self.scenario.swarm.dt)
        maps = evaluator.visits(params)
        self.total_evaluations += evaluator.count
        info = {k: v for k, v in res.items() if k not in ("params", "maps", "library", "refined")}
        info.update(incremental=True, library_reused=reused, library_built=built, library_drift=list(lib_drift),
                    library_maps=len(entry["library"][0]), warm_maps=len(entry["warm"][0]),
                    libraries_cached=len(self._libraries), library_cache_bytes=self._libraries.nbytes,
                    refine_budget=int(refine))
        if self.plan_time_limit is not None:
            info.update(plan_time_limit=self.plan_time_limit, time_limited=bool(evaluator.time_limited))
        return self._finish(params, maps, info, evaluator=evaluator, budget=int(refine) + built, t0=t0,
                            sortie_index=sortie_index, n_sorties=n_sorties, drift=drift, objective=objective)
