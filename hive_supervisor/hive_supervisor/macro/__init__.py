"""Macro-continuous model of the pollination swarm (Section III-B/C, eqs. 3-14).

The field is cut into the ``M`` square cells (side ``l``) of a
:class:`field_world.layout.FieldLayout`; the expected populations ``mu`` of flying
robots, hovering robots and visits per cell (eq. 10) obey the linear ODE
``d mu/dt = K mu`` (eq. 13), ``mu(t) = exp(K t) mu(0)`` (eq. 14). One concept per
module:

* :mod:`.grid` -- the (internal) cells: neighbours, edge midpoints, flower rows; uniform
  grids and the graded grids with a margin outside the field (:func:`build_margin_grid`);
* :mod:`.accurate` -- the ``"accurate"`` scheme: the paper's unbounded environment (a
  margin robots fly back from) on a finer graded grid, within 3 % of the micro model on
  the paper's Tables II-IV; :mod:`.ninepoint` -- its 9-point stencil (transfers to the 8
  neighbours matching the drift and 2 D across the stream), kernels and adjoint sweeps;
* :mod:`.rates` -- the rates of reactions (3), (4), (8) with ``k_ij`` of eqs.
  (5)-(7) per scheme (:data:`SCHEMES`, :data:`SCHEME_DOCS`, :class:`Stencil`);
* :mod:`.assembly` -- ``K`` of eqs. (12)-(13), a sparse matrix (:func:`rate_matrix`);
* :mod:`.integrators` -- explicit Euler (numpy / numba, :data:`BACKENDS`) and
  ``expm_multiply`` of eq. (14) (:data:`INTEGRATORS`); :mod:`._kernels` holds the
  compiled numba stencil loops;
* :mod:`.model` -- :class:`MacroModel`, the facade the hive uses, and :class:`MacroResult`.
"""

from .assembly import rate_matrix
from .accurate import AccurateOptions
from .grid import DIRECTIONS, CellGrid, build_grid, build_margin_grid
from .integrators import (BACKENDS, INTEGRATORS, euler_coefficients, euler_step_matrix, numba_available,
                          positivity_substeps)
from .model import MacroModel, MacroResult
from .rates import SCHEME_DOCS, SCHEMES, Stencil, transfer_rates

__all__ = ["MacroModel", "MacroResult", "Stencil", "CellGrid", "AccurateOptions", "build_margin_grid", "SCHEMES", "SCHEME_DOCS", "INTEGRATORS",
           "BACKENDS", "DIRECTIONS", "numba_available", "build_grid", "transfer_rates", "rate_matrix",
           "euler_coefficients", "euler_step_matrix", "positivity_substeps"]
