"""Transfer, loss and hover rates of the macro-continuous model (eqs. 3-9, 5-7).

The reactions of the model are

* (3)  ``B^i_fly -> B^j_fly`` at ``k_ij`` for neighbouring cells ``i ~ j``;
* (4)  ``B^i_fly -> 0`` at ``k_ij`` across the domain boundary (robots lost);
* (8)  ``B^i_fly -> B^i_hov + V^i`` at ``k_hov,j`` for ``i`` in row ``j`` (``F_j``);
* (9)  ``B^i_hov -> B^i_fly`` at ``k_fly`` for ``i`` in ``F``.

The transfer rate is ``k_ij = k^d_ij + k^v_ij`` with

* (5)  ``k^d = D / l^2``;
* (6)  ``k^v1_ij = max(v_n, 0) / l``, ``v_n`` the component of the velocity field of
  eq. (1) along the direction ``i -> j``, sampled at the midpoint of the edge that
  ``i`` and ``j`` share (upwind / donor-cell transfer);
* (7)  ``k^v2_ij = |v_n| / (2 l)`` (the numerical diffusion of the upwind scheme);

and the paper's choice ``k^v = k^v1 - k^v2`` (= ``v_n / (2 l)``, a central
difference, negative against the flow). Other choices are offered, see
:data:`SCHEMES`. The velocity field is always evaluated by
:func:`bee_agent.velocity.velocity_field` (the one definition of eq. 1), plus an
optional constant ``drift`` (for instance a wind estimate; the hive does not know
the real wind, so the default is zero).

Readings of the paper fixed here:

* The velocity of a transfer is sampled at the midpoint of the shared edge (eqs.
  6-7), for the boundary loss (eq. 4) at the midpoint of the boundary edge.
* ``k^v = k^v1 - k^v2`` (scheme ``"paper"``) is not clipped: rates against the
  flow are negative whenever the cell Peclet number ``|v_n| l / D`` exceeds 2, and
  so are some populations (Table II: down to about -15 visits in a cell).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bee_agent.velocity import velocity_field

SCHEMES = ("paper", "upwind", "upwind-corrected", "fine", "accurate")
"""Names of the transfer-rate schemes (see :data:`SCHEME_DOCS`)."""

SCHEME_DOCS = {
    "paper": "eqs. (5)-(7) as published: k = D/l^2 + k^v1 - k^v2 (central; rates against the flow "
             "can be negative, hence negative populations).",
    "upwind": "donor-cell upwind: k = D/l^2 + k^v1 (all rates >= 0; adds numerical diffusion |v_n| l/2).",
    "upwind-corrected": "k = max(D/l^2 - |v_n|/(2l), 0) + k^v1: upwind with its numerical diffusion "
                        "removed from D per edge, floored at zero (rates >= 0).",
    "fine": "upwind-corrected on an internal grid refined by `refine` (default 2, cells l/refine), "
            "Euler sub-stepped if needed for positivity, aggregated to the layout's cells.",
    "accurate": "the unbounded environment (Section III-B): a margin of cells around the field that robots "
                "fly back from, a 9-point stencil on the field's cells cut 2 x 2 (transfers to the 8 neighbours "
                "matching the drift and 2 D across the stream), Euler at the coarsest positive step; within 3 % "
                "of the micro model on Tables II-IV (hive_supervisor.macro.accurate; the former 5-point "
                "stencil: AccurateOptions(stencil='5-point')).",
}


@dataclass(frozen=True)
class Stencil:
    """Per-cell transfer rates on the internal grid (flat index ``iy*nx + ix``).

    ``rates[d]`` is the rate ``k_ij`` from each cell to its neighbour in direction
    ``d`` (east, west, north, south; 0 where there is no neighbour; shape (4, m), or (8, m)
    for the 9-point stencil of the ``"accurate"`` scheme, directions
    :data:`hive_supervisor.macro.ninepoint.DIRECTIONS9`), ``loss`` the
    summed rate out of the domain (eq. 4), ``k_hov`` the hover rate of each cell
    (0 off flowers).
    """

    rates: np.ndarray
    loss: np.ndarray
    k_hov: np.ndarray


def transfer_rates(grid, params, *, scheme: str, switch_x: float, drift=(0.0, 0.0),
                   boundary_loss: bool = True) -> Stencil:
    """The rates of reactions (3), (4) and (8) on ``grid`` for ``params`` (vectorised).

    ``k_ij`` of eqs. (5)-(7) under ``scheme`` (one of :data:`SCHEMES`) for every cell and
    direction; the rates across the boundary are summed into the loss rate of eq. (4)
    (zero with ``boundary_loss=False``: a reflecting boundary); ``k_hov`` of the cell's
    row on flower cells (eq. 8). ``params`` is a :class:`bee_agent.params.SortieParams`
    with one hover rate per row, ``switch_x`` the abscissa ``x_{r_v}`` of eq. (1).
    """
    if scheme == "accurate" or not grid.uniform:
        if scheme not in ("accurate", "upwind-corrected", "fine"):
            raise ValueError(f"scheme {scheme!r}: a graded grid takes the upwind-corrected rates only")
        return graded_rates(grid, params, switch_x=switch_x, drift=drift, boundary_loss=boundary_loss)
    l, D = grid.l, params.diffusion
    vx, vy = velocity_field(grid.edge_x, grid.edge_y, speed=params.speed, beacon_xy=params.beacon_xy,
                            switch_x=switch_x, wind=drift)
    # component along i -> j: east +vx, west -vx, north +vy, south -vy
    vn = np.stack([vx[0], -vx[1], vy[2], -vy[3]])
    kv1 = np.maximum(vn, 0.0) / l                      # eq. (6)
    kv2 = np.abs(vn) / (2.0 * l)                       # eq. (7)
    kd = D / l ** 2                                    # eq. (5)
    if scheme == "paper":
        k = kd + (kv1 - kv2)
    elif scheme == "upwind":
        k = kd + kv1
    elif scheme in ("upwind-corrected", "fine"):
        k = np.maximum(kd - kv2, 0.0) + kv1
    else:
        raise ValueError(f"scheme {scheme!r}: expected one of {', '.join(SCHEMES)}")
    return _stencil(grid, params, k, boundary_loss)


def graded_rates(grid, params, *, switch_x: float, drift=(0.0, 0.0), boundary_loss: bool = True) -> Stencil:
    """Finite-volume rates of reactions (3), (4), (8) on a graded grid
    (:func:`hive_supervisor.macro.grid.build_margin_grid`): upwind-corrected (the
    ``"upwind-corrected"`` choice of eqs. 5-7) with each cell's own width ``h_i`` and the
    centre distance ``s_ij`` to its neighbour:

    ``k_ij = max(D - |v_n| s_ij / 2, 0) / (s_ij h_i) + max(v_n, 0) / h_i``,

    the diffusive flux ``D (c_i - c_j) / s_ij`` through the shared face minus the upwind
    flux's numerical diffusion ``|v_n| s_ij / 2``, plus the upwind donor flux ``v_n c_i``
    (``c`` = robots per area; on a uniform grid ``s = h = l`` and this is eq. (5) with
    eq. (6) and the correction of ``"upwind-corrected"``). The velocity is eq. (1) plus ``drift`` at the
    midpoint of the shared edge, in the margin as in the field (the environment is
    unbounded). Rates across the grid's outer edge form the loss of eq. (4).
    """
    return _stencil(grid, params, graded_rate_values(grid, params, switch_x=switch_x, drift=drift), boundary_loss)


def graded_rate_values(grid, params, *, switch_x: float, drift=(0.0, 0.0)) -> np.ndarray:
    """``k_ij`` (4, m) of :func:`graded_rates` for every cell and direction (E, W, N, S), before the
    rates across the grid's outer edge are moved into the loss."""
    D = params.diffusion
    vx, vy = velocity_field(grid.edge_x, grid.edge_y, speed=params.speed, beacon_xy=params.beacon_xy,
                            switch_x=switch_x, wind=drift)
    vn = np.stack([vx[0], -vx[1], vy[2], -vy[3]])
    s, h = grid.spacing, grid.width
    return np.maximum(D - 0.5 * np.abs(vn) * s, 0.0) / (s * h) + np.maximum(vn, 0.0) / h


def _stencil(grid, params, k, boundary_loss) -> Stencil:
    """The :class:`Stencil` of per-direction rates ``k`` (4, cells): rates to existing
    neighbours (reaction 3), the rest summed into the loss of eq. (4) (none with
    ``boundary_loss=False``), and the hover rate of each flower cell's row (eq. 8)."""
    has_nbr = grid.neighbours >= 0
    rates = np.where(has_nbr, k, 0.0)
    loss = np.where(has_nbr, 0.0, k).sum(axis=0) if boundary_loss else np.zeros(grid.size)
    khov = np.zeros(grid.size)
    khov[grid.flower] = params.hover_rate_per_row[grid.row[grid.flower] - 1]     # eq. (8)
    return Stencil(rates=rates, loss=loss, k_hov=khov)
