"""Choosing the sortie parameters ``P = [p_1 .. p_beta]`` (Section IV, eqs. 15-21).

The hive maximises ``f1``, ``f2`` or ``f3`` (:mod:`hive_supervisor.metrics`, eqs.
17-18) of the visits the macro-continuous model predicts (eq. 19), within the
bounds (20)-(21) of the scenario (``r_v`` an integer row). Two optimisers
(:data:`OPTIMIZERS`):

* ``metropolis`` -- the paper's method: every iteration perturbs ``p_j`` of every
  sortie (a Gaussian step in bound-scaled coordinates, reflected into the bounds;
  ``r_v`` moves by one row with some probability), evaluates ``f`` with the macro
  model and accepts by the Metropolis rule at a temperature that follows a
  configurable schedule (:class:`Metropolis`).
* ``adjoint`` -- library + combination + gradient refinement (:class:`AdjointSearch`):
  the scored visit map is a weighted sum of independent single-sortie maps, so a
  quasi-random library of single-sortie maps is combined by a coordinate-exchange
  search and the combination refined with exact adjoint gradients.

Both are budgeted by macro evaluations, never by wall time, and are deterministic
for a given seed (see :mod:`.planner`). One concept per module:

* :mod:`.space` -- :class:`ParamSpace`, the box of eqs. (15), (20)-(21) in bound-scaled coordinates;
* :mod:`.evaluator` -- :class:`Evaluator`, counted (budgeted) macro evaluations;
* :mod:`.objective` -- :class:`Objective`, ``f(P)`` of ``n`` sorties under an accounting (eqs. 17-19);
* :mod:`.metropolis` -- :func:`temperature` schedules and :class:`Metropolis` (Section IV);
* :mod:`.library` -- the single-sortie library and the combination search;
* :mod:`.adjoint_search` -- :class:`AdjointSearch`, the adjoint-gradient refinement;
* :mod:`.incremental` -- :class:`LibraryCache` (libraries kept across plans, bounded in
  entries and bytes), :func:`scenario_fingerprint`, :func:`quantise_drift` (the keys of
  incremental closed-loop planning, ``Planner(incremental=True)``);
* :mod:`.planner` -- :class:`Planner`, :func:`make_optimizer`, :data:`OPTIMIZERS`, the
  default budgets and :func:`sortie_rng`.
"""

from .adjoint_search import AdjointSearch
from .evaluator import Evaluator
from .incremental import LIBRARY_BYTES, LibraryCache, quantise_drift, scenario_fingerprint
from .library import SortieLibrary, combine, library_points, score
from .metropolis import DEFAULT_T0, Metropolis, temperature
from .objective import Objective
from .planner import (DEFAULT_BUDGET, DEFAULT_BUDGET_PER_SORTIE, INCREMENTAL_LIBRARY, INCREMENTAL_REFINE, OPTIMIZERS,
                      Planner, default_budget, make_optimizer, sortie_rng)
from .space import ParamSpace

__all__ = ["OPTIMIZERS", "DEFAULT_BUDGET", "DEFAULT_BUDGET_PER_SORTIE", "DEFAULT_T0", "default_budget",
           "make_optimizer", "sortie_rng", "Planner", "ParamSpace", "Evaluator", "Objective", "temperature",
           "Metropolis", "AdjointSearch", "SortieLibrary", "library_points", "combine", "score", "LibraryCache",
           "LIBRARY_BYTES", "INCREMENTAL_LIBRARY", "INCREMENTAL_REFINE", "quantise_drift", "scenario_fingerprint"]
