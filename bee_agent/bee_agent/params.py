"""Per-sortie parameters ``p = [v, D, k_hov,1..Q, x_B, y_B, r_v]`` (eq. 15).

Units are the scenario's: ``v`` length/s, ``D`` length^2/s, ``k_hov`` 1/s,
``x_B``/``y_B`` length, ``r_v`` a 1-based row number.

A *parameter file* is a YAML mapping with a ``sorties:`` list, one entry per sortie
with the keys ``v``, ``D``, ``k_hov`` (one number shared by every row, or a list with
one per row), ``x_B``, ``y_B``, ``r_v``::

    name: paper-table-2
    sorties:
      - {v: 6.03, D: 3.00, k_hov: 1.02, x_B: -13.79, y_B: 70.11, r_v: 3}
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import yaml

from .checks import finite_array, finite_number

KEYS = ("v", "D", "k_hov", "x_B", "y_B", "r_v")


class ParamsError(ValueError):
    """Malformed or out-of-range sortie parameters; the message names the field."""


def _params_error(name, reason):
    return ParamsError(f"{name}: {reason}")


def _finite(value, name):
    return finite_number(value, name, strict_type=True, error=_params_error)


@dataclass(frozen=True, eq=False)
class SortieParams:
    """The parameters the hive broadcasts for one sortie.

    ``hover_rate_per_row`` always holds one rate per plant row (Q entries); a shared
    ``k_hov`` is stored as Q equal entries.
    """

    speed: float                 # v
    diffusion: float             # D
    hover_rate_per_row: np.ndarray  # k_hov,j, j = 1..Q
    beacon_x: float              # x_B
    beacon_y: float              # y_B
    switch_row: int              # r_v (1-based)

    def __post_init__(self):
        object.__setattr__(self, "speed", _finite(self.speed, "v"))
        object.__setattr__(self, "diffusion", _finite(self.diffusion, "D"))
        object.__setattr__(self, "beacon_x", _finite(self.beacon_x, "x_B"))
        object.__setattr__(self, "beacon_y", _finite(self.beacon_y, "y_B"))
        r = _finite(self.switch_row, "r_v")
        if r != int(r):
            raise ParamsError(f"r_v: expected an integer row number, got {self.switch_row!r}")
        object.__setattr__(self, "switch_row", int(r))
        k = np.array(finite_array(self.hover_rate_per_row, "k_hov", what="rates", error=_params_error))
        if k.size == 0:
            raise ParamsError(f"k_hov: expected at least one rate, got {self.hover_rate_per_row!r}")
        k.setflags(write=False)
        object.__setattr__(self, "hover_rate_per_row", k)
        if self.speed < 0:
            raise ParamsError(f"v: must be >= 0, got {self.speed}")
        if self.diffusion < 0:
            raise ParamsError(f"D: must be >= 0, got {self.diffusion}")
        if np.any(k < 0):
            raise ParamsError(f"k_hov: rates must be >= 0, got {k.tolist()}")
        if self.switch_row < 1:
            raise ParamsError(f"r_v: must be >= 1, got {self.switch_row}")

    # -------------------------------------------------------------------------------
    @property
    def beacon_xy(self):
        return (self.beacon_x, self.beacon_y)

    @property
    def num_rows(self) -> int:
        return int(self.hover_rate_per_row.size)

    def for_rows(self, num_rows: int) -> "SortieParams":
        """The same parameters with ``k_hov`` expanded to ``num_rows`` rows.

        A single shared rate is repeated; a list of another length is an error.
        """
        k = self.hover_rate_per_row
        if k.size == num_rows:
            return self
        if k.size == 1:
            return SortieParams(self.speed, self.diffusion, np.repeat(k, num_rows), self.beacon_x,
                                self.beacon_y, self.switch_row)
        raise ParamsError(f"k_hov: {k.size} rates given for a field of {num_rows} rows")

    def check(self, *, num_rows: int, bounds: dict | None = None, dt: float | None = None) -> None:
        """Raise :class:`ParamsError` unless the parameters fit a field of ``num_rows``
        rows, the scenario's ``bounds`` (``{name: (lo, hi)}``) and ``k_hov*dt <= 1``."""
        if self.hover_rate_per_row.size != num_rows:
            raise ParamsError(f"k_hov: expected {num_rows} rates (one per row), got {self.hover_rate_per_row.size}")
        if not 1 <= self.switch_row <= num_rows:
            raise ParamsError(f"r_v: must be within 1..{num_rows}, got {self.switch_row}")
        if dt is not None and np.any(self.hover_rate_per_row * dt > 1):
            raise ParamsError(f"k_hov: k_hov*dt exceeds 1 at dt={dt}")
        if bounds:
            values = {"v": [self.speed], "D": [self.diffusion], "k_hov": self.hover_rate_per_row.tolist(),
                      "x_B": [self.beacon_x], "y_B": [self.beacon_y], "r_v": [self.switch_row]}
            tol = 1e-9
            for key, (lo, hi) in bounds.items():
                for val in values[key]:
                    if val < lo - tol * max(1, abs(lo)) or val > hi + tol * max(1, abs(hi)):
                        raise ParamsError(f"{key}: {val} outside the bounds [{lo}, {hi}]")

    def to_vector(self) -> np.ndarray:
        """``p`` of eq. (15): ``[v, D, k_hov_1..k_hov_Q, x_B, y_B, r_v]``."""
        return np.concatenate([[self.speed, self.diffusion], self.hover_rate_per_row,
                               [self.beacon_x, self.beacon_y, float(self.switch_row)]])

    @classmethod
    def from_vector(cls, p) -> "SortieParams":
        """Inverse of :meth:`to_vector` (``r_v`` is rounded to the nearest row)."""
        p = np.asarray(p, dtype=float)
        return cls(p[0], p[1], p[2:-3], p[-3], p[-2], int(round(p[-1])))

    def to_mapping(self) -> dict:
        """The parameter-file form of one sortie (``k_hov`` a number when shared)."""
        k = self.hover_rate_per_row
        k_out = float(k[0]) if np.all(k == k[0]) else [float(x) for x in k]
        return {"v": float(self.speed), "D": float(self.diffusion), "k_hov": k_out,
                "x_B": float(self.beacon_x), "y_B": float(self.beacon_y), "r_v": int(self.switch_row)}

    @classmethod
    def from_mapping(cls, m: dict, where: str = "sortie") -> "SortieParams":
        """Parse one ``sorties:`` entry of a parameter file."""
        if not isinstance(m, dict):
            raise ParamsError(f"{where}: expected a mapping with keys {', '.join(KEYS)}")
        for key in m:
            if key not in KEYS:
                raise ParamsError(f"{where}.{key}: unknown key (allowed: {', '.join(KEYS)})")
        for key in KEYS:
            if key not in m:
                raise ParamsError(f"{where}.{key}: missing")
        k = m["k_hov"]
        k_list = k if isinstance(k, list) else [k]
        for j, val in enumerate(k_list):
            _finite(val, f"{where}.k_hov[{j}]")
        try:
            return cls(m["v"], m["D"], k_list, m["x_B"], m["y_B"], m["r_v"])
        except ParamsError as exc:
            raise ParamsError(f"{where}.{exc}") from None

    def __eq__(self, other):
        return isinstance(other, SortieParams) and np.array_equal(self.to_vector(), other.to_vector())

    def __repr__(self):
        return "SortieParams(" + ", ".join(f"{k}={v}" for k, v in self.to_mapping().items()) + ")"


def params_from_mapping(raw, where="params") -> list:
    """Parse a parameter-file mapping into a list of :class:`SortieParams`."""
    if not isinstance(raw, dict) or "sorties" not in raw:
        raise ParamsError(f"{where}: expected a mapping with a 'sorties:' list")
    for key in raw:
        if key not in ("name", "description", "source", "sorties", "metrics"):
            raise ParamsError(f"{where}.{key}: unknown key (allowed: name, description, source, sorties, metrics)")
    sorties = raw["sorties"]
    if not isinstance(sorties, list) or not sorties:
        raise ParamsError(f"{where}.sorties: expected a non-empty list")
    return [SortieParams.from_mapping(s, f"{where}.sorties[{j}]") for j, s in enumerate(sorties)]


def load_params_file(path: str) -> list:
    """Read a parameter file (see module docstring)."""
    from field_world.scenario import ScenarioError, load_yaml_file

    try:
        raw = load_yaml_file(str(path), "parameter file")    # bounded: size, UTF-8, nesting, aliases
    except ScenarioError as exc:
        raise ParamsError(str(exc)) from None
    return params_from_mapping(raw, where=str(path))


def dump_params_file(path: str, sorties, *, name: str = "", description: str = "", metrics: dict | None = None) -> None:
    """Write ``sorties`` (SortieParams) as a parameter file readable by :func:`load_params_file`."""
    out = {}
    if name:
        out["name"] = name
    if description:
        out["description"] = description
    out["sorties"] = [p.to_mapping() for p in sorties]
    if metrics:
        out["metrics"] = metrics
    with open(path, "w", encoding="utf-8") as fh:
        yaml.safe_dump(out, fh, sort_keys=False, default_flow_style=None)
