"""The cells the macro-continuous model lives on (Section III-B).

The field is cut into the ``M`` square cells (side ``l``) of a
:class:`field_world.layout.FieldLayout`. The model runs on an *internal* grid: the
layout's cells themselves, or, for the ``"fine"`` scheme, each layout cell cut into
``refine x refine`` sub-cells of side ``l / refine`` (results are summed back onto
the layout's cells by :meth:`CellGrid.aggregate`).

Internal cells are numbered ``iy * nx + ix`` (``ix`` east, ``iy`` north). For each
cell the grid holds its neighbour in the four directions east, west, north, south
(:data:`DIRECTIONS`; -1 across the domain boundary, where eq. (4) loses robots),
the midpoints of its four edges (where the velocity of eq. 1 is sampled for eqs.
6-7), its parent layout cell and its plant row (``row > 0`` marks the flower cells
``F`` of eqs. 8-9; ``F_j`` is row ``j``).

The two cells sharing an edge sample the velocity field at bit-identical points:
the midpoints are computed from integer edge indices. An edge lying exactly on
``x_{r_v}`` is east of the switch (``x >= x_{r_v}``: due east), as in eq. (1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DIRECTIONS = ((1, 0), (-1, 0), (0, 1), (0, -1))
"""The neighbour directions east, west, north, south as ``(dx, dy)`` (the order of
:attr:`CellGrid.neighbours` and of :attr:`hive_supervisor.macro.rates.Stencil.rates`)."""


@dataclass(frozen=True)
class CellGrid:
    """Geometry of the internal grid of the macro model (flat index ``iy*nx + ix``).

    Attributes
    ----------
    nx, ny : int
        Internal cells along x and y (the layout's times ``refine``).
    l : float
        Side of an internal cell.
    refine : int
        Sub-cells per layout cell along each axis (1 except for the ``"fine"`` scheme).
    parent : int array (m,)
        The layout cell of each internal cell.
    row : int array (m,)
        The plant row (1..Q) of each internal cell, 0 off flowers.
    flower : bool array (m,)
        ``row > 0``: the flower cells ``F`` of eqs. (8)-(9).
    edge_x, edge_y : float arrays (4, m)
        Midpoints of the east, west, north and south edge of each cell.
    neighbours : int array (4, m)
        Index of the east, west, north, south neighbour, -1 across the boundary.
    num_layout_cells : int
        ``M`` of the layout (the length of :meth:`aggregate`'s result).
    """

    nx: int
    ny: int
    l: float
    refine: int
    parent: np.ndarray
    row: np.ndarray
    flower: np.ndarray
    edge_x: np.ndarray
    edge_y: np.ndarray
    neighbours: np.ndarray
    num_layout_cells: int

    @property
    def size(self) -> int:
        """Number of internal cells ``m = nx * ny``."""
        return self.nx * self.ny

    def aggregate(self, values) -> np.ndarray:
        """Sum per-internal-cell ``values`` (m,) onto the layout's cells (M,) (the
        identity when ``refine == 1``)."""
        if self.refine == 1:
            return values
        return np.bincount(self.parent, weights=values, minlength=self.num_layout_cells)

    def to_internal(self, values) -> np.ndarray:
        """Per-layout-cell ``values`` (M,) read on each internal cell (m,) (the
        identity when ``refine == 1``)."""
        if self.refine == 1:
            return values
        return np.asarray(values)[self.parent]


def build_grid(layout, refine: int = 1) -> CellGrid:
    """The internal grid of ``layout`` with ``refine x refine`` sub-cells per cell."""
    r = int(refine)
    nx, ny = layout.nx * r, layout.ny * r
    l = layout.cell_size / r
    m = nx * ny
    ix = np.arange(m) % nx
    iy = np.arange(m) // nx
    ox, oy = layout.origin
    parent = (iy // r) * layout.nx + (ix // r)
    row = layout.row_of_cell[parent]
    # edge midpoints (E, W, N, S), computed from integer edge indices so that the two
    # cells sharing an edge sample the field at bit-identical points
    xe = [ox + (ix + 1) * l, ox + ix * l, ox + (ix + 0.5) * l, ox + (ix + 0.5) * l]
    ye = [oy + (iy + 0.5) * l, oy + (iy + 0.5) * l, oy + (iy + 1) * l, oy + iy * l]
    nbr = np.full((4, m), -1, dtype=np.int64)
    for d, (dx, dy) in enumerate(DIRECTIONS):
        jx, jy = ix + dx, iy + dy
        ok = (jx >= 0) & (jx < nx) & (jy >= 0) & (jy < ny)
        nbr[d, ok] = (jy * nx + jx)[ok]
    return CellGrid(nx=nx, ny=ny, l=l, refine=r, parent=parent, row=row, flower=row > 0,
                    edge_x=np.stack(xe), edge_y=np.stack(ye), neighbours=nbr,
                    num_layout_cells=layout.num_cells)
