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
    width, spacing : float arrays (4, m) or None
        Graded grids only (:func:`build_margin_grid`; None on the uniform grids): the
        cell's own width along the axis of each direction (``hx`` for east/west, ``hy``
        for north/south) and the distance from its centre to the neighbour's centre
        in that direction (across the outer boundary: to a ghost cell of the same width,
        as eq. (4) has it on the uniform grids).
    share : float array (m,) or None
        Graded grids only: the fraction of its parent layout cell's area that each
        cell covers (0 in the margin, whose ``parent`` is -1).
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
    width: np.ndarray | None = None
    spacing: np.ndarray | None = None
    share: np.ndarray | None = None

    @property
    def uniform(self) -> bool:
        """True for the uniform grids of :func:`build_grid` (every cell of side ``l``);
        False for the graded grids of :func:`build_margin_grid`."""
        return self.width is None

    @property
    def size(self) -> int:
        """Number of internal cells ``m = nx * ny``."""
        return self.nx * self.ny

    def aggregate(self, values) -> np.ndarray:
        """Sum per-internal-cell ``values`` (m,) onto the layout's cells (M,) (the
        identity when ``refine == 1``)."""
        if self.share is not None:
            inside = self.parent >= 0
            return np.bincount(self.parent[inside], weights=np.asarray(values)[inside],
                               minlength=self.num_layout_cells)
        if self.refine == 1:
            return values
        return np.bincount(self.parent, weights=values, minlength=self.num_layout_cells)

    def to_internal(self, values) -> np.ndarray:
        """Per-layout-cell ``values`` (M,) read on each internal cell (m,) (the
        identity when ``refine == 1``)."""
        if self.share is not None:
            return np.where(self.parent >= 0, np.asarray(values)[np.maximum(self.parent, 0)], 0.0)
        if self.refine == 1:
            return values
        return np.asarray(values)[self.parent]

    def split(self, values) -> np.ndarray:
        """Per-layout-cell amounts ``values`` (M,) spread over the internal cells (m,) in
        proportion to area (what :meth:`aggregate` sums back; 0 in the margin)."""
        if self.share is not None:
            return self.to_internal(values) * self.share
        return np.asarray(values)[self.parent] / self.refine ** 2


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


def margin_widths(h0: float, extent: float, growth: float) -> list:
    """Widths of the margin cells leaving the field on one side: the first ``h0``, each
    next one ``growth`` times wider, until they cover ``extent`` (the last one is cut to
    fit, or merged into its neighbour when it would be under half of it)."""
    out, total, h = [], 0.0, float(h0)
    while total < extent - 1e-9:
        w = min(h, extent - total)
        if out and w < 0.5 * out[-1]:
            out[-1] += w
        else:
            out.append(w)
        total += w
        h *= growth
    return out


def build_margin_grid(layout, *, refine=(1, 1), margin=(0.0, 0.0, 0.0, 0.0), growth=2.0,
                      first=None, legacy_edges=False) -> CellGrid:
    """A graded tensor-product grid: the field's cells cut into ``refine = (rx, ry)``
    sub-cells, surrounded by a margin of ``margin = (west, east, south, north)`` ft of
    cells outside the domain (no flowers, ``parent`` -1) whose widths start at ``first``
    (default: the field's sub-cell width) and grow by ``growth`` outwards
    (:func:`margin_widths`).

    The margin models the paper's unbounded environment (Section III-B) around the
    modelled domain: robots that leave the field are not lost at its edge (eq. 4) but
    keep flying in the margin and may come back; only the margin's outer edge loses them.
    Column ``i`` has width ``hx[i]``, row ``j`` height ``hy[j]``; each cell records its
    width and the distance to its neighbours' centres per direction (``width``,
    ``spacing``), from which :func:`hive_supervisor.macro.rates.transfer_rates` builds
    the finite-volume rates. With no margin and ``refine = (r, r)`` the geometry is
    that of :func:`build_grid` ``(layout, r)``.

    ``legacy_edges=True`` reproduces the first version's edges of the west and south margins,
    which were wrong when a margin has several cells of unequal widths (the boundaries were
    the partial sums of the widths taken from the outside in: with a south margin of 4 then
    8 ft the inner boundary was at y = -8 instead of -4, so the velocity was sampled at the
    wrong points there; the widths and spacings were right). It is kept only so that
    ``AccurateOptions(stencil="5-point")`` gives its results bit for bit.
    """
    rx, ry = (int(refine[0]), int(refine[1]))
    if rx < 1 or ry < 1:
        raise ValueError("refine: both factors must be >= 1")
    l0 = layout.cell_size
    ox, oy = layout.origin
    fx, fy = l0 / rx, l0 / ry
    west, east, south, north = (float(m) for m in margin)
    if min(west, east, south, north) < 0:
        raise ValueError("margin: must be >= 0 on every side")
    gx = fx if first is None else float(first)
    gy = fy if first is None else float(first)
    mw, me = margin_widths(gx, west, growth), margin_widths(gx, east, growth)
    ms, mn = margin_widths(gy, south, growth), margin_widths(gy, north, growth)
    hx = np.array(mw[::-1] + [fx] * (layout.nx * rx) + me)
    hy = np.array(ms[::-1] + [fy] * (layout.ny * ry) + mn)
    # column / row boundaries; field boundaries from integer indices (bit-identical edges)
    outer = (lambda w: np.cumsum(w[::-1])[::-1]) if legacy_edges else (lambda w: np.cumsum(w)[::-1])
    xb = np.concatenate([ox - outer(mw) if mw else [], ox + np.arange(layout.nx * rx + 1) * fx,
                         ox + layout.nx * l0 + np.cumsum(me) if me else []])
    yb = np.concatenate([oy - outer(ms) if ms else [], oy + np.arange(layout.ny * ry + 1) * fy,
                         oy + layout.ny * l0 + np.cumsum(mn) if mn else []])
    nx, ny = hx.size, hy.size
    m = nx * ny
    ix = np.arange(m) % nx
    iy = np.arange(m) // nx
    jx, jy = ix - len(mw), iy - len(ms)                     # field sub-cell indices
    inside = (jx >= 0) & (jx < layout.nx * rx) & (jy >= 0) & (jy < layout.ny * ry)
    parent = np.where(inside, (jy // ry) * layout.nx + (jx // rx), -1)
    row = np.where(inside, layout.row_of_cell[np.maximum(parent, 0)], 0)
    xc = 0.5 * (xb[ix] + xb[ix + 1])
    yc = 0.5 * (yb[iy] + yb[iy + 1])
    xe = [xb[ix + 1], xb[ix], xc, xc]
    ye = [yc, yc, yb[iy + 1], yb[iy]]
    nbr = np.full((4, m), -1, dtype=np.int64)
    width = np.stack([hx[ix], hx[ix], hy[iy], hy[iy]])
    spacing = width.copy()                                  # across the outer edge: a ghost cell alike
    for d, (dx, dy) in enumerate(DIRECTIONS):
        kx, ky = ix + dx, iy + dy
        ok = (kx >= 0) & (kx < nx) & (ky >= 0) & (ky < ny)
        nbr[d, ok] = (ky * nx + kx)[ok]
        other = np.where(d < 2, hx[np.clip(kx, 0, nx - 1)], hy[np.clip(ky, 0, ny - 1)])
        spacing[d, ok] = 0.5 * (width[d, ok] + other[ok])
    share = np.where(inside, 1.0 / (rx * ry), 0.0)
    return CellGrid(nx=nx, ny=ny, l=min(fx, fy), refine=max(rx, ry), parent=parent, row=row, flower=row > 0,
                    edge_x=np.stack(xe), edge_y=np.stack(ye), neighbours=nbr, num_layout_cells=layout.num_cells,
                    width=width, spacing=spacing, share=share)
