"""The field: a grid of square cells with rows of flowering plants and a hive.

Conventions (used everywhere in the project, and in the ROS messages):

* Units are the scenario's (the paper's: feet and seconds).
* ``x`` points east, ``y`` north. The grid has ``nx`` columns and ``ny`` rows of
  cells of side ``cell_size`` (the paper's ``l``), its south-west corner at
  ``origin``.
* Cells are indexed row-major from the south-west corner:
  ``i = iy * nx + ix``; cell 0 is the south-west cell, cell ``nx - 1`` the
  south-east one (the paper's Fig. 3 numbers the same cells 1..M).
* ``row_of_cell[i]`` is the plant row (1..Q) whose flowers cell ``i`` holds, 0 for
  no flowers (the paper's sets F_j); ``cultivar_of_cell[i]`` likewise (F_C1, F_C2);
  ``hive_cells`` are the cells that overlap the hive rectangle (the set H).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle ``[x_min, x_max] x [y_min, y_max]``."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def contains(self, x, y):
        """Vectorised test: True where ``(x, y)`` lies inside (edges included)."""
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)


@dataclass(frozen=True, eq=False)
class FieldLayout:
    """A field discretised into cells; every array has one entry per cell.

    Attributes
    ----------
    cell_size : float
        Side ``l`` of a square cell.
    nx, ny : int
        Number of cell columns (along x) and rows (along y); ``M = nx * ny``.
    origin : tuple(float, float)
        Position of the south-west corner of cell 0.
    row_of_cell : int array (M,)
        Plant row 1..Q whose flowers the cell holds; 0 = no flowers.
    cultivar_of_cell : int array (M,)
        Cultivar (1, 2, ...) of the cell's flowers; 0 = no flowers.
    hive_cells : int array (M_H,)
        Indices of the cells that overlap the hive.
    target_visits_per_cell : float array (M,)
        Target number of flower visits N^d_Vi; 0 for cells without flowers.
    row_x_left, row_x_right : float arrays (Q,)
        x of the west and east edge of each plant row; ``row_x_left[r_v - 1]``
        is the switch abscissa ``x_{r_v}`` of eq. (1).
    hive : Rect
        The hive rectangle (robots start uniformly inside it).
    """

    cell_size: float
    nx: int
    ny: int
    origin: tuple
    row_of_cell: np.ndarray
    cultivar_of_cell: np.ndarray
    hive_cells: np.ndarray
    target_visits_per_cell: np.ndarray
    row_x_left: np.ndarray
    row_x_right: np.ndarray
    hive: Rect

    def __post_init__(self):
        m = self.nx * self.ny
        for name in ("row_of_cell", "cultivar_of_cell", "target_visits_per_cell"):
            arr = getattr(self, name)
            if np.shape(arr) != (m,):
                raise ValueError(f"FieldLayout.{name}: expected {m} entries (nx*ny), got {np.shape(arr)}")
        if len(self.row_x_left) != len(self.row_x_right):
            raise ValueError("FieldLayout.row_x_left and row_x_right differ in length")
        for arr in (self.row_of_cell, self.cultivar_of_cell, self.hive_cells,
                    self.target_visits_per_cell, self.row_x_left, self.row_x_right):
            arr.setflags(write=False)

    # ---- sizes -----------------------------------------------------------------------
    @property
    def num_cells(self) -> int:
        """M, the number of cells."""
        return self.nx * self.ny

    @property
    def num_rows(self) -> int:
        """Q, the number of plant rows."""
        return len(self.row_x_left)

    @property
    def flower_mask(self) -> np.ndarray:
        """Boolean (M,): cells in F (they hold flowers)."""
        return self.row_of_cell > 0

    @property
    def flower_cells(self) -> np.ndarray:
        """Indices of the cells in F."""
        return np.flatnonzero(self.row_of_cell > 0)

    @property
    def cultivars(self) -> list:
        """Sorted list of the cultivar ids present."""
        return sorted(int(c) for c in np.unique(self.cultivar_of_cell) if c > 0)

    def flower_cells_of_row(self, row: int) -> np.ndarray:
        """Indices of the cells in F_j for plant row ``row`` (1-based)."""
        return np.flatnonzero(self.row_of_cell == row)

    def flower_cells_of_cultivar(self, cultivar: int) -> np.ndarray:
        """Indices of the cells in F_C for ``cultivar``."""
        return np.flatnonzero(self.cultivar_of_cell == cultivar)

    # ---- geometry --------------------------------------------------------------------
    @property
    def width(self) -> float:
        return self.nx * self.cell_size

    @property
    def height(self) -> float:
        return self.ny * self.cell_size

    def cell_centers(self):
        """Return ``(xc, yc)``, arrays (M,) of cell-centre coordinates."""
        ix = np.arange(self.num_cells) % self.nx
        iy = np.arange(self.num_cells) // self.nx
        return (self.origin[0] + (ix + 0.5) * self.cell_size,
                self.origin[1] + (iy + 0.5) * self.cell_size)

    def cell_index(self, x, y):
        """Vectorised cell lookup: index of the cell holding ``(x, y)``, -1 outside.

        A point on an interior cell edge belongs to the cell to its east/north.
        """
        fx = np.floor((np.asarray(x, dtype=float) - self.origin[0]) / self.cell_size)
        fy = np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.cell_size)
        inside = (fx >= 0) & (fx < self.nx) & (fy >= 0) & (fy < self.ny)
        idx = np.where(inside, fy * self.nx + fx, -1)
        return idx.astype(np.int64)

    def switch_x(self, switch_row: int) -> float:
        """``x_{r_v}``: west edge of plant row ``switch_row`` (1-based), eq. (1)."""
        if not 1 <= int(switch_row) <= self.num_rows:
            raise ValueError(f"switch row r_v={switch_row} outside 1..{self.num_rows}")
        return float(self.row_x_left[int(switch_row) - 1])

    def initial_hive_population(self, n_robots: int) -> np.ndarray:
        """Macro initial condition of Section IV: ``floor(N/M_H + 0.5)`` robots per hive cell."""
        pop = np.zeros(self.num_cells)
        pop[self.hive_cells] = np.floor(n_robots / len(self.hive_cells) + 0.5)
        return pop

    # ---- summaries -------------------------------------------------------------------
    def counts(self) -> dict:
        """Sizes a user checks first: nx, ny, M, M_F, M_H, Q and flower cells per row."""
        return {
            "nx": self.nx,
            "ny": self.ny,
            "cell_size": self.cell_size,
            "M": self.num_cells,
            "M_F": int(self.flower_mask.sum()),
            "M_H": int(len(self.hive_cells)),
            "Q": self.num_rows,
            "flower_cells_per_row": [int((self.row_of_cell == r).sum()) for r in range(1, self.num_rows + 1)],
            "flower_cells_per_cultivar": {str(c): int((self.cultivar_of_cell == c).sum()) for c in self.cultivars},
        }

    def ascii_map(self) -> str:
        """A map for humans, north at the top: ``H`` hive, ``1``/``2``.. cultivar, ``.`` empty."""
        chars = np.full(self.num_cells, ".", dtype="<U1")
        for c in self.cultivars:
            chars[self.cultivar_of_cell == c] = str(c % 10)
        chars[self.hive_cells] = "H"
        grid = chars.reshape(self.ny, self.nx)[::-1]
        return "\n".join("".join(line) for line in grid)

    def to_dict(self) -> dict:
        """Plain-Python form (lists), the same content as the FieldLayout ROS message."""
        return {
            "cell_size": float(self.cell_size),
            "nx": int(self.nx),
            "ny": int(self.ny),
            "origin": [float(self.origin[0]), float(self.origin[1])],
            "row_of_cell": self.row_of_cell.tolist(),
            "cultivar_of_cell": self.cultivar_of_cell.tolist(),
            "hive_cells": self.hive_cells.tolist(),
            "target_visits_per_cell": self.target_visits_per_cell.tolist(),
            "row_x_left": self.row_x_left.tolist(),
            "row_x_right": self.row_x_right.tolist(),
            "hive": [self.hive.x_min, self.hive.x_max, self.hive.y_min, self.hive.y_max],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "FieldLayout":
        """Inverse of :meth:`to_dict` (validates sizes)."""
        hx0, hx1, hy0, hy1 = (float(v) for v in d["hive"])
        return cls(
            cell_size=float(d["cell_size"]),
            nx=int(d["nx"]),
            ny=int(d["ny"]),
            origin=(float(d["origin"][0]), float(d["origin"][1])),
            row_of_cell=np.asarray(d["row_of_cell"], dtype=np.int64),
            cultivar_of_cell=np.asarray(d["cultivar_of_cell"], dtype=np.int64),
            hive_cells=np.asarray(d["hive_cells"], dtype=np.int64),
            target_visits_per_cell=np.asarray(d["target_visits_per_cell"], dtype=float),
            row_x_left=np.asarray(d["row_x_left"], dtype=float),
            row_x_right=np.asarray(d["row_x_right"], dtype=float),
            hive=Rect(hx0, hx1, hy0, hy1),
        )

    def same_as(self, other: "FieldLayout") -> bool:
        """True when both layouts describe the same field."""
        a, b = self.to_dict(), other.to_dict()
        return a == b
