"""The ``"accurate"`` scheme: the paper's unbounded environment on a graded grid.

The paper considers the environment unbounded (Section III-B) but its macro model loses
every robot that crosses the modelled domain's edge (eq. 4), while a micro robot that
leaves the field keeps flying and may come back. With the hive 4 ft from the west edge,
and robots that leave north or south often flying on along the edge, that loss is the
largest part of the macro/micro gap at l = 4 ft (measured by ``pollinate fidelity``; the
README's accuracy table). The ``"accurate"`` scheme therefore

* surrounds the field with a **margin** of cells outside the domain (no flowers), in which
  robots keep flying along eq. (1) (plus the drift) and diffusing, and from which they
  may come back; only the margin's outer edge loses robots (eq. 4 moved outwards). The
  margin's cells grow geometrically outwards (:func:`hive_supervisor.macro.grid.margin_widths`)
  and are aggregated away: the results live on the layout's cells, as for every scheme;
* cuts each field cell into ``refine = (rx, ry)`` sub-cells and uses the
  ``"upwind-corrected"`` rates (donor cell with the upwind scheme's numerical diffusion
  removed from D, floored at 0; finite volumes on the graded grid,
  :func:`hive_supervisor.macro.rates.graded_rates`): positive and less diffusive;
* integrates by explicit Euler (eq. 13) at the coarsest step that keeps every population
  non-negative: the sortie is cut into ``ceil(t_s / time_step)`` steps (default 1 s) and
  each step into the positivity sub-steps of
  :func:`hive_supervisor.macro.integrators.positivity_substeps` (0.07-0.2 s within the
  paper's bounds). The visit map changes by under 0.1 % between 0.05 s steps and these
  (measured on Tables II-IV and random sets): at this grid the error is the cells'
  numerical diffusion, not the step; the coarse step pays for the finer cells.

**The 9-point stencil** (default, :mod:`hive_supervisor.macro.ninepoint`): on the field's
cells (cut 2 x 2) the transfers go to all 8 neighbours, with non-negative rates whose first
moment per unit time is the drift ``v`` of eq. (1) at the cell's centre (corner transport
upwind: the diagonal jump in the flow's quadrant carries ``min(|v_x|/h_x, |v_y|/h_y)``) and
whose second moment is ``2 D I`` across the stream exactly (plus, along it, the excess a positive
scheme must add); the margin keeps the 5-point finite-volume rates and is wider (12 ft west
and east, 36 ft south and north: slow, diffusive sets flying south or north came back from
beyond 12 ft in the micro model and were 6 % low with it). That removes the
cross-stream numerical diffusion that limited the 5-point stencil on diagonal flows.
``AccurateOptions(stencil="5-point")`` is the first version described above (2 x 3 sub-cells,
upwind-corrected rates everywhere; results unchanged).

``boundary="absorbing"`` keeps the same discretisation without the margin (robots lost at
the field's edge, as eq. 4 and as ``swarm_sim``'s ``boundary="absorbing"``).

Readings and limits (measured, see the README): with the 5-point stencil the defaults were
the cheapest measured combination within 3 % of the micro model on the paper's Tables II-IV,
but parameter sets whose visits come from the tail of a diagonal fan of robots (beacon far
north or south of the hive) stayed 14-15 % off, because a positive 5-point scheme's
cross-stream numerical diffusion ``(v h / 2) |sin 2a| (|sin a| + |cos a|) / 2`` (flow at angle
``a`` to the grid) only shrinks with the cell size ``h``; the 9-point stencil removes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .grid import build_margin_grid

STENCILS = ("9-point", "5-point")
"""Stencils of the ``"accurate"`` scheme (:attr:`AccurateOptions.stencil`)."""

BOUNDARIES = ("unbounded", "absorbing")
"""Readings of the domain's edge for the ``"accurate"`` scheme: ``"unbounded"`` (the
paper's environment, Section III-B: a margin robots can come back from) or
``"absorbing"`` (eq. 4 at the field's edge)."""


@dataclass(frozen=True)
class AccurateOptions:
    """Grid and step of the ``"accurate"`` scheme (see the module docstring).

    ``refine``: sub-cells per field cell along x and y (default 2 x 2 for the 9-point stencil,
    2 x 3 for the 5-point one); ``margin``: width in ft of the
    margin west, east, south, north of the field (default 12, 12, 36, 36 for the 9-point stencil,
    4, 4, 12, 12 for the 5-point one); ``growth``: width ratio of successive
    margin cells; ``first``: width of the margin cells next to the field (default: the
    layout's cell size ``l`` for the 5-point stencil; the field's sub-cell widths for the
    9-point one, so that the field's edge sub-cells see an even lattice and get the diagonal
    pairs too); ``time_step``: the largest Euler step in s (None: the
    model's ``dt``), cut further for positivity; ``stencil``: ``"9-point"`` (default: transfers
    to the 8 neighbours matching the drift and ``2 D I``, :mod:`hive_supervisor.macro.ninepoint`)
    or ``"5-point"`` (the upwind-corrected finite-volume rates of
    :func:`hive_supervisor.macro.rates.graded_rates`, the scheme's first version, results
    unchanged).
    """

    refine: tuple | None = None
    margin: tuple | None = None
    growth: float = 2.0
    first: float | None = None
    time_step: float | None = 1.0
    stencil: str = "9-point"

    def __post_init__(self):
        if self.stencil not in STENCILS:
            raise ValueError(f"accurate stencil {self.stencil!r}: expected one of {', '.join(STENCILS)}")
        if self.refine is None:     # the measured defaults (README): 2 x 2 (9-point), 2 x 3 (5-point)
            object.__setattr__(self, "refine", (2, 2) if self.stencil == "9-point" else (2, 3))
        if self.margin is None:     # 9-point: wider (slow, diffusive sets come back from further out)
            object.__setattr__(self, "margin", (12.0, 12.0, 36.0, 36.0) if self.stencil == "9-point"
                               else (4.0, 4.0, 12.0, 12.0))

    def with_(self, **kw) -> "AccurateOptions":
        """A copy with some options replaced."""
        return replace(self, **kw)


DEFAULT = AccurateOptions()
"""The options of ``MacroModel(scheme="accurate")``."""


def accurate_grid(layout, options: AccurateOptions = DEFAULT, boundary: str = "unbounded"):
    """The internal grid of the ``"accurate"`` scheme: the field refined by
    ``options.refine``, with the margin of ``options`` (``boundary="unbounded"``) or none
    (``"absorbing"``: robots are lost at the field's edge, eq. 4)."""
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary {boundary!r}: expected one of {', '.join(BOUNDARIES)}")
    margin = options.margin if boundary == "unbounded" else (0.0, 0.0, 0.0, 0.0)
    if options.first is not None:
        first = options.first
    else:   # 9-point: None -> the sub-cell widths along each axis (build_margin_grid's default)
        first = layout.cell_size if options.stencil == "5-point" else None
    return build_margin_grid(layout, refine=options.refine, margin=margin, growth=options.growth, first=first,
                             legacy_edges=options.stencil == "5-point")


def accurate_step(options: AccurateOptions, sortie_duration: float, dt: float) -> float:
    """The Euler step of the ``"accurate"`` scheme before positivity sub-steps:
    ``t_s / ceil(t_s / time_step)`` (a whole number of steps per sortie), or ``dt``."""
    if options.time_step is None:
        return dt
    if not options.time_step > 0:
        raise ValueError(f"accurate time_step: must be > 0, got {options.time_step}")
    return sortie_duration / math.ceil(sortie_duration / float(options.time_step) - 1e-9)
