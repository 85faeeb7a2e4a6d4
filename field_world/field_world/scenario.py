"""Scenario files: the field, the swarm, the objective, the parameter bounds, the wind.

A scenario is a YAML mapping; every length is in the scenario's length unit (the
paper's: ft) and every time in seconds. The shipped scenarios (``uniform``,
``nonuniform``, ``wind``: Section V of the paper) live in ``field_world/scenarios/``
and document each key. Loading validates everything and raises
:class:`ScenarioError` naming the offending key (``field.rows.width``, ...) on the
first problem found; nothing is half-loaded.

Schema (keys marked * are optional)::

    name: str                                # 1-100 of A-Z a-z 0-9 . _ - (it ends up in paths)
    description*: str
    units*: {length: ft, time: s}
    field:
      domain: {width: W, height: H}          # the modelled rectangle, south-west corner at origin
      origin*: [x0, y0]                      # default [0, 0]
      cell_size: l                           # side of a localisation cell
      hive: {center: [x_H, y_H], size: [w, h]}
      rows:                                  # either the regular form ...
        count: Q
        first_x: x of the west edge of row 1
        width: row width along x
        pitch: distance between the west edges of consecutive rows
        y_extent*: [y_min, y_max]            # default: the whole domain
        cultivars: [c_1, ..., c_Q]           # cultivar of each row (ints >= 1)
      # ... or an explicit list: rows: [{x: [x0, x1], y: [y0, y1], cultivar: c}, ...]
    swarm:
      robots: N
      k_fly: 1/s                             # rate of resuming flight after a visit
      sortie_duration: t_s
      dt: time step of both models
      start*: hive_uniform                   # robots start uniformly inside the hive
      failure_rate*: 1/s                     # robot failures (default 0): fail, stop, never upload
      battery*:                              # energy-limited return (default: unlimited)
        capacity: {mean: s, sd*: s, min*: s} # flight-time budget per robot, max(min, N(mean, sd))
        drain: {flying: 1/s, hovering: 1/s}  # energy (flight seconds) used per s in each state
        return_speed: ft/s                   # straight flight home when the energy left is
        margin*: s                           #   drain.flying * distance / return_speed + margin
    objective:
      metric: f1 | f2 | f3                   # eqs. (17), (18)
      sorties: beta
      targets: {uniform: 100} | {per_cultivar: {1: 100, 2: 50}} | {per_row: [..Q values..]}
      shared_k_hov*: true                    # one k_hov for every row (Sections V-A, V-C)
      strategy*: open | closed               # default open
      estimate_failures*: false              # closed loop: plan with the failure rate estimated
                                             #   from the robots that come back (issue 12)
    bounds*:                                 # defaults: the paper's ranges (Section V)
      v: [1, 10]
      D: [3, 5]
      k_hov: [0.05, 1.25]
      x_B: [x_H - 50, x_H]
      y_B: [-50, 150]
      r_v: [1, Q]
    wind*: [w_x, w_y]                        # added to robot velocity, micro model only

A cell belongs to a plant row when its centre lies inside the row's rectangle; it
is a hive cell when it overlaps the hive rectangle with positive area.

**Limits** (checked before anything is allocated; the error names the key):
``swarm.robots`` <= :data:`MAX_ROBOTS`; cells ``nx * ny`` <= :data:`MAX_CELLS`;
steps per sortie ``t_s / dt`` <= :data:`MAX_STEPS_PER_SORTIE`; ``objective.sorties``
<= :data:`MAX_SORTIES`; plant rows <= :data:`MAX_ROWS`. Files are read with
:func:`load_yaml_file`: at most :data:`MAX_FILE_BYTES`, UTF-8, nesting at most
:data:`MAX_YAML_DEPTH` deep, at most :data:`MAX_YAML_ALIASES` aliases and
:data:`MAX_YAML_NODES` nodes once aliases are expanded (a "billion laughs" file is refused
before it is built).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from importlib import resources

import numpy as np
import yaml

from .layout import FieldLayout, Rect


class ScenarioError(ValueError):
    """A scenario file or mapping is malformed; the message names the bad key."""


#: Swarm size of an experiment (all shards together); well below the uint32 ``robot_count``
#: of the messages and what one machine simulates (a shard holds a few arrays per robot).
MAX_ROBOTS = 10_000_000
#: Localisation cells of a field (``nx * ny``); the macro model is an ``M x M`` sparse system.
MAX_CELLS = 250_000
#: Time steps ``t_s / dt`` of one sortie.
MAX_STEPS_PER_SORTIE = 1_000_000
#: Sorties of an experiment (``beta``).
MAX_SORTIES = 1_000
#: Plant rows of a field.
MAX_ROWS = 10_000
#: Input files (scenario, parameter files) larger than this are refused unread.
MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_YAML_DEPTH = 64
MAX_YAML_ALIASES = 1_000
MAX_YAML_NODES = 1_000_000
#: A scenario's ``name`` becomes part of paths (``out/experiment-<name>-seed<S>``): no spaces,
#: slashes or ``..``.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


def _yaml_shape_check(text: str, where: str) -> None:
    """Walk the YAML event stream (iterative: no recursion) and refuse nesting deeper than
    :data:`MAX_YAML_DEPTH` or more than :data:`MAX_YAML_ALIASES` aliases."""
    depth = aliases = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise ScenarioError(f"{where}: nested deeper than {MAX_YAML_DEPTH} levels "
                                    f"(line {event.start_mark.line + 1})")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_YAML_ALIASES:
                raise ScenarioError(f"{where}: more than {MAX_YAML_ALIASES} YAML aliases")


def _expanded_size(node, memo, where) -> int:
    """Nodes of ``node`` with every alias expanded (memoised on the shared nodes)."""
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = 1                       # (a recursive alias counts once)
    if isinstance(node, yaml.SequenceNode):
        n = 1 + sum(_expanded_size(c, memo, where) for c in node.value)
    elif isinstance(node, yaml.MappingNode):
        n = 1 + sum(_expanded_size(k, memo, where) + _expanded_size(v, memo, where) for k, v in node.value)
    else:
        n = 1 + len(node.value) // 64    # long strings count by size
    if n > MAX_YAML_NODES:
        raise ScenarioError(f"{where}: more than {MAX_YAML_NODES} YAML nodes once its aliases are expanded "
                            f"(an alias bomb?)")
    memo[key] = n
    return n


def load_yaml_text(text: str, where: str):
    """Parse one YAML document safely (see :func:`load_yaml_file`); ``where`` names it."""
    try:
        _yaml_shape_check(text, where)
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        if node is None:
            return None
        _expanded_size(node, {}, where)
        loader = yaml.SafeLoader("")
        try:
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{where}: not valid YAML: {' '.join(str(exc).split())}") from None


def load_yaml_file(path: str, what: str = "file"):
    """Read the YAML file ``path`` safely: at most :data:`MAX_FILE_BYTES`, UTF-8 text (bytes
    that do not decode are an error naming the file and the offset), nesting and aliases
    bounded (:func:`_yaml_shape_check`, :func:`_expanded_size`). Every problem is a
    :class:`ScenarioError` naming ``path``."""
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {size} bytes; a {what} is at most {MAX_FILE_BYTES} bytes")
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a folder, not a {what}") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                            f"a {what} is a YAML text file") from None
    if "\x00" in text:
        raise ScenarioError(f"{path}: contains NUL bytes; a {what} is a YAML text file")
    return load_yaml_text(text, path)


PARAMETER_NAMES = ("v", "D", "k_hov", "x_B", "y_B", "r_v")
METRICS = ("f1", "f2", "f3")
STRATEGIES = ("open", "closed")


@dataclass(frozen=True)
class BatterySpec:
    """``swarm.battery`` (issue 12): energy-limited asynchronous return.

    Energy is counted in seconds of flight. Robot ``i`` starts with the capacity
    ``max(capacity_min, capacity_mean + capacity_sd Z_i)`` (``Z_i`` standard normal) and
    drains ``drain_flying`` per s while flying, ``drain_hovering`` per s while hovering.
    When its remaining energy is at most what the straight flight home needs,
    ``drain_flying * distance / return_speed + margin``, it flies straight to the hive
    centre at ``return_speed`` (ft/s; no visits on the way) and lands."""

    capacity_mean: float
    capacity_sd: float
    capacity_min: float
    drain_flying: float
    drain_hovering: float
    return_speed: float
    margin: float


@dataclass(frozen=True)
class SwarmSpec:
    """Swarm settings of a scenario (Section V)."""

    robots: int
    k_fly: float
    sortie_duration: float
    dt: float
    start: str = "hive_uniform"
    failure_rate: float = 0.0
    """``swarm.failure_rate`` (1/s, default 0): each robot fails at this rate in any state, stops
    and never returns; its visits happened but are never uploaded (issue 12)."""
    battery: BatterySpec | None = None
    """``swarm.battery`` (default none: unlimited energy)."""

    @property
    def steps_per_sortie(self) -> int:
        """Number of time steps ``round(t_s / dt)`` in one sortie."""
        return int(round(self.sortie_duration / self.dt))


@dataclass(frozen=True)
class ObjectiveSpec:
    """What the hive optimises."""

    metric: str
    sorties: int
    targets: dict
    shared_k_hov: bool = True
    strategy: str = "open"
    estimate_failures: bool = False
    """``objective.estimate_failures``: the closed loop plans each sortie with the failure
    rate estimated from the robots that came back, not ``swarm.failure_rate`` (issue 12)."""


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: the layout built from ``field``, plus the rest."""

    name: str
    description: str
    layout: FieldLayout
    swarm: SwarmSpec
    objective: ObjectiveSpec
    bounds: dict
    wind: tuple | None
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False)

    def with_overrides(self, *, robots=None, wind="keep", sortie_duration=None, sorties=None):
        """A copy with some swarm/objective settings changed (validated)."""
        raw = _deepcopy(self.raw)
        if robots is not None:
            raw["swarm"]["robots"] = int(robots)
        if sortie_duration is not None:
            raw["swarm"]["sortie_duration"] = float(sortie_duration)
        if sorties is not None:
            raw["objective"]["sorties"] = int(sorties)
        if wind != "keep":
            if wind is None:
                raw.pop("wind", None)
            else:
                raw["wind"] = [float(wind[0]), float(wind[1])]
        return scenario_from_mapping(raw, source=self.source)


def _deepcopy(obj):
    return yaml.safe_load(yaml.safe_dump(obj))


# ------------------------------------------------------------------------------------
# small validators; each names the key path
# ------------------------------------------------------------------------------------
def _require_mapping(value, path):
    if not isinstance(value, dict):
        raise ScenarioError(f"{path}: expected a mapping, got {type(value).__name__}")
    return value


def _check_keys(mapping, path, required, optional=()):
    allowed = set(required) | set(optional)
    for key in mapping:
        if key not in allowed:
            where = f"{path}.{key}" if path else str(key)
            raise ScenarioError(f"{where}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in required:
        if key not in mapping:
            where = f"{path}.{key}" if path else key
            raise ScenarioError(f"{where}: missing required key")


def _number(value, path, *, positive=False, nonneg=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{path}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(f"{path}: must be finite, got {value!r}")
    if integer and x != int(x):
        raise ScenarioError(f"{path}: expected an integer, got {value!r}")
    if positive and x <= 0:
        raise ScenarioError(f"{path}: must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise ScenarioError(f"{path}: must be >= 0, got {value!r}")
    return int(x) if integer else x


def _battery(raw):
    path = "swarm.battery"
    b = _require_mapping(raw, path)
    _check_keys(b, path, ("capacity", "drain", "return_speed"), ("margin",))
    cap = _require_mapping(b["capacity"], f"{path}.capacity")
    _check_keys(cap, f"{path}.capacity", ("mean",), ("sd", "min"))
    dr = _require_mapping(b["drain"], f"{path}.drain")
    _check_keys(dr, f"{path}.drain", ("flying", "hovering"))
    spec = BatterySpec(
        capacity_mean=_number(cap["mean"], f"{path}.capacity.mean", positive=True),
        capacity_sd=_number(cap.get("sd", 0.0), f"{path}.capacity.sd", nonneg=True),
        capacity_min=_number(cap.get("min", 0.0), f"{path}.capacity.min", nonneg=True),
        drain_flying=_number(dr["flying"], f"{path}.drain.flying", positive=True),
        drain_hovering=_number(dr["hovering"], f"{path}.drain.hovering", nonneg=True),
        return_speed=_number(b["return_speed"], f"{path}.return_speed", positive=True),
        margin=_number(b.get("margin", 0.0), f"{path}.margin", nonneg=True))
    if spec.capacity_min > spec.capacity_mean:
        raise ScenarioError(f"{path}.capacity.min: {spec.capacity_min} exceeds the mean {spec.capacity_mean}")
    return spec


def _pair(value, path, **kw):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"{path}: expected a list of two numbers, got {value!r}")
    return (_number(value[0], f"{path}[0]", **kw), _number(value[1], f"{path}[1]", **kw))


def _interval(value, path, *, integer=False):
    lo, hi = _pair(value, path, integer=integer)
    if lo > hi:
        raise ScenarioError(f"{path}: lower bound {lo} exceeds upper bound {hi}")
    return (lo, hi)


# ------------------------------------------------------------------------------------
# field -> layout
# ------------------------------------------------------------------------------------
def _rows_from_spec(rows, path, domain_y):
    """Return a list of (x0, x1, y0, y1, cultivar) rectangles."""
    if isinstance(rows, list):
        if not rows:
            raise ScenarioError(f"{path}: at least one row is needed")
        if len(rows) > MAX_ROWS:
            raise ScenarioError(f"{path}: {len(rows)} rows; at most {MAX_ROWS} are supported")
        out = []
        for k, row in enumerate(rows):
            rp = f"{path}[{k}]"
            _require_mapping(row, rp)
            _check_keys(row, rp, ("x", "cultivar"), ("y",))
            x0, x1 = _interval(row["x"], f"{rp}.x")
            y0, y1 = _interval(row.get("y", list(domain_y)), f"{rp}.y")
            c = _number(row["cultivar"], f"{rp}.cultivar", integer=True, positive=True)
            out.append((x0, x1, y0, y1, c))
        return out
    _require_mapping(rows, path)
    _check_keys(rows, path, ("count", "first_x", "width", "pitch", "cultivars"), ("y_extent",))
    count = _number(rows["count"], f"{path}.count", integer=True, positive=True)
    if count > MAX_ROWS:
        raise ScenarioError(f"{path}.count: {count} rows; at most {MAX_ROWS} are supported")
    first_x = _number(rows["first_x"], f"{path}.first_x")
    width = _number(rows["width"], f"{path}.width", positive=True)
    pitch = _number(rows["pitch"], f"{path}.pitch", positive=True)
    if pitch < width:
        raise ScenarioError(f"{path}.pitch: {pitch} is smaller than the row width {width}: rows would overlap")
    y0, y1 = _interval(rows.get("y_extent", list(domain_y)), f"{path}.y_extent")
    cultivars = rows["cultivars"]
    if not isinstance(cultivars, list) or len(cultivars) != count:
        raise ScenarioError(f"{path}.cultivars: expected a list of {count} cultivar ids (one per row), got {cultivars!r}")
    cs = [_number(c, f"{path}.cultivars[{k}]", integer=True, positive=True) for k, c in enumerate(cultivars)]
    return [(first_x + k * pitch, first_x + k * pitch + width, y0, y1, cs[k]) for k in range(count)]


def _layout_from_field(fld, targets_spec, path="field"):
    _require_mapping(fld, path)
    _check_keys(fld, path, ("domain", "cell_size", "hive", "rows"), ("origin",))
    dom = _require_mapping(fld["domain"], f"{path}.domain")
    _check_keys(dom, f"{path}.domain", ("width", "height"))
    width = _number(dom["width"], f"{path}.domain.width", positive=True)
    height = _number(dom["height"], f"{path}.domain.height", positive=True)
    origin = _pair(fld.get("origin", [0.0, 0.0]), f"{path}.origin")
    l = _number(fld["cell_size"], f"{path}.cell_size", positive=True)
    nx_f, ny_f = width / l, height / l
    if nx_f * ny_f > MAX_CELLS * (1 + 1e-9):
        raise ScenarioError(f"{path}.cell_size: {l} cuts the domain {width} x {height} into {nx_f * ny_f:.3g} cells; "
                            f"at most {MAX_CELLS} cells are supported")
    nx, ny = int(round(nx_f)), int(round(ny_f))
    if abs(nx_f - nx) > 1e-9 * max(1.0, nx_f) or abs(ny_f - ny) > 1e-9 * max(1.0, ny_f):
        raise ScenarioError(f"{path}.cell_size: {l} does not divide the domain {width} x {height} into whole cells")

    hive = _require_mapping(fld["hive"], f"{path}.hive")
    _check_keys(hive, f"{path}.hive", ("center", "size"))
    hx, hy = _pair(hive["center"], f"{path}.hive.center")
    hw, hh = _pair(hive["size"], f"{path}.hive.size", positive=True)
    hive_rect = Rect(hx - hw / 2, hx + hw / 2, hy - hh / 2, hy + hh / 2)

    rows = _rows_from_spec(fld["rows"], f"{path}.rows", (origin[1], origin[1] + height))
    rows.sort(key=lambda r: r[0])
    for k in range(1, len(rows)):
        if rows[k][0] < rows[k - 1][1]:
            raise ScenarioError(f"{path}.rows: rows {k} and {k + 1} overlap along x")

    m = nx * ny
    ix = np.arange(m) % nx
    iy = np.arange(m) // nx
    xc = origin[0] + (ix + 0.5) * l
    yc = origin[1] + (iy + 0.5) * l
    row_of_cell = np.zeros(m, dtype=np.int64)
    cultivar_of_cell = np.zeros(m, dtype=np.int64)
    for q, (x0, x1, y0, y1, c) in enumerate(rows, start=1):
        inside = (xc > x0) & (xc < x1) & (yc > y0) & (yc < y1)
        row_of_cell[inside] = q
        cultivar_of_cell[inside] = c
    for q in range(1, len(rows) + 1):
        if not np.any(row_of_cell == q):
            raise ScenarioError(f"{path}.rows: row {q} covers no cell centre at cell_size {l}")

    cx0, cx1 = xc - l / 2, xc + l / 2
    cy0, cy1 = yc - l / 2, yc + l / 2
    ox = np.minimum(cx1, hive_rect.x_max) - np.maximum(cx0, hive_rect.x_min)
    oy = np.minimum(cy1, hive_rect.y_max) - np.maximum(cy0, hive_rect.y_min)
    hive_cells = np.flatnonzero((ox > 1e-12) & (oy > 1e-12))
    if hive_cells.size == 0:
        raise ScenarioError(f"{path}.hive: the hive overlaps no cell of the domain")

    targets = _targets(targets_spec, rows, row_of_cell, cultivar_of_cell, "objective.targets")
    return FieldLayout(
        cell_size=l, nx=nx, ny=ny, origin=origin,
        row_of_cell=row_of_cell, cultivar_of_cell=cultivar_of_cell,
        hive_cells=hive_cells, target_visits_per_cell=targets,
        row_x_left=np.array([r[0] for r in rows], dtype=float),
        row_x_right=np.array([r[1] for r in rows], dtype=float),
        hive=hive_rect,
    )


def _targets(spec, rows, row_of_cell, cultivar_of_cell, path):
    _require_mapping(spec, path)
    if len(spec) != 1:
        raise ScenarioError(f"{path}: give exactly one of uniform, per_cultivar, per_row")
    (kind, value), = spec.items()
    t = np.zeros(row_of_cell.shape, dtype=float)
    if kind == "uniform":
        t[row_of_cell > 0] = _number(value, f"{path}.uniform", positive=True)
    elif kind == "per_cultivar":
        _require_mapping(value, f"{path}.per_cultivar")
        present = sorted({r[4] for r in rows})
        for c in present:
            if c not in value and str(c) not in value:
                raise ScenarioError(f"{path}.per_cultivar: no target for cultivar {c}")
        for key, val in value.items():
            try:
                c = int(key)
            except (TypeError, ValueError):
                raise ScenarioError(f"{path}.per_cultivar.{key}: cultivar ids are integers") from None
            if c not in present:
                raise ScenarioError(f"{path}.per_cultivar.{key}: no row has cultivar {c}")
            t[cultivar_of_cell == c] = _number(val, f"{path}.per_cultivar.{key}", positive=True)
    elif kind == "per_row":
        if not isinstance(value, list) or len(value) != len(rows):
            raise ScenarioError(f"{path}.per_row: expected a list of {len(rows)} targets (one per row)")
        for q, val in enumerate(value, start=1):
            t[row_of_cell == q] = _number(val, f"{path}.per_row[{q - 1}]", positive=True)
    else:
        raise ScenarioError(f"{path}.{kind}: unknown key (allowed: per_cultivar, per_row, uniform)")
    return t


# ------------------------------------------------------------------------------------
# whole scenario
# ------------------------------------------------------------------------------------
def default_bounds(layout: FieldLayout) -> dict:
    """The paper's parameter ranges of Section V, relative to this field's hive."""
    x_h = 0.5 * (layout.hive.x_min + layout.hive.x_max)
    return {
        "v": (1.0, 10.0),
        "D": (3.0, 5.0),
        "k_hov": (0.05, 1.25),
        "x_B": (x_h - 50.0, x_h),
        "y_B": (-50.0, 150.0),
        "r_v": (1, layout.num_rows),
    }


def scenario_from_mapping(raw, source="<mapping>") -> Scenario:
    """Validate a scenario mapping (as parsed from YAML) and build it."""
    _require_mapping(raw, "scenario")
    _check_keys(raw, "", ("name", "field", "swarm", "objective"), ("description", "units", "bounds", "wind"))
    name = raw["name"]
    if not isinstance(name, str) or not name:
        raise ScenarioError("name: expected a non-empty string")
    if not NAME_PATTERN.fullmatch(name):
        raise ScenarioError(f"name: {name!r} is not a safe name (it becomes part of file and folder names): 1-100 "
                            f"letters, digits, '.', '_' or '-', starting with a letter or digit")
    if "description" in raw and not isinstance(raw["description"], (str, type(None))):
        raise ScenarioError(f"description: expected a string, got {type(raw['description']).__name__}")
    if "units" in raw:
        units = _require_mapping(raw["units"], "units")
        _check_keys(units, "units", (), ("length", "time"))

    obj = _require_mapping(raw["objective"], "objective")
    _check_keys(obj, "objective", ("metric", "sorties", "targets"), ("shared_k_hov", "strategy", "estimate_failures"))
    if obj["metric"] not in METRICS:
        raise ScenarioError(f"objective.metric: expected one of {', '.join(METRICS)}, got {obj['metric']!r}")
    sorties = _number(obj["sorties"], "objective.sorties", integer=True, positive=True)
    if sorties > MAX_SORTIES:
        raise ScenarioError(f"objective.sorties: {sorties}; at most {MAX_SORTIES} sorties are supported")
    shared = obj.get("shared_k_hov", True)
    if not isinstance(shared, bool):
        raise ScenarioError(f"objective.shared_k_hov: expected true or false, got {shared!r}")
    strategy = obj.get("strategy", "open")
    if strategy not in STRATEGIES:
        raise ScenarioError(f"objective.strategy: expected one of {', '.join(STRATEGIES)}, got {strategy!r}")
    estimate_failures = obj.get("estimate_failures", False)
    if not isinstance(estimate_failures, bool):
        raise ScenarioError(f"objective.estimate_failures: expected true or false, got {estimate_failures!r}")

    layout = _layout_from_field(raw["field"], obj["targets"])

    sw = _require_mapping(raw["swarm"], "swarm")
    _check_keys(sw, "swarm", ("robots", "k_fly", "sortie_duration", "dt"), ("start", "failure_rate", "battery"))
    robots = _number(sw["robots"], "swarm.robots", integer=True, positive=True)
    if robots > MAX_ROBOTS:
        raise ScenarioError(f"swarm.robots: {robots}; at most {MAX_ROBOTS} robots are supported")
    swarm = SwarmSpec(
        robots=robots,
        k_fly=_number(sw["k_fly"], "swarm.k_fly", positive=True),
        sortie_duration=_number(sw["sortie_duration"], "swarm.sortie_duration", positive=True),
        dt=_number(sw["dt"], "swarm.dt", positive=True),
        start=sw.get("start", "hive_uniform"),
        failure_rate=_number(sw.get("failure_rate", 0.0), "swarm.failure_rate", nonneg=True),
        battery=_battery(sw["battery"]) if "battery" in sw else None,
    )
    if swarm.start != "hive_uniform":
        raise ScenarioError(f"swarm.start: only 'hive_uniform' is supported, got {swarm.start!r}")
    if swarm.dt > swarm.sortie_duration:
        raise ScenarioError("swarm.dt: larger than swarm.sortie_duration")
    if swarm.sortie_duration / swarm.dt > MAX_STEPS_PER_SORTIE * (1 + 1e-9):
        raise ScenarioError(f"swarm.sortie_duration: {swarm.sortie_duration:g} s at dt={swarm.dt:g} s is "
                            f"{swarm.sortie_duration / swarm.dt:.3g} steps; at most {MAX_STEPS_PER_SORTIE} steps "
                            f"per sortie are supported")
    if abs(swarm.steps_per_sortie * swarm.dt - swarm.sortie_duration) > 1e-9 * swarm.sortie_duration:
        raise ScenarioError(f"swarm.dt: {swarm.dt} does not divide sortie_duration {swarm.sortie_duration} into whole steps")
    if swarm.k_fly * swarm.dt > 1:
        raise ScenarioError(f"swarm.k_fly: k_fly*dt = {swarm.k_fly * swarm.dt} exceeds 1 (not a probability)")
    if swarm.failure_rate * swarm.dt > 1:
        raise ScenarioError(f"swarm.failure_rate: failure_rate*dt = {swarm.failure_rate * swarm.dt} exceeds 1 "
                            "(not a probability)")

    bounds = default_bounds(layout)
    if "bounds" in raw:
        b = _require_mapping(raw["bounds"], "bounds")
        _check_keys(b, "bounds", (), PARAMETER_NAMES)
        for key, val in b.items():
            bounds[key] = _interval(val, f"bounds.{key}", integer=(key == "r_v"))
    r_lo, r_hi = bounds["r_v"]
    if r_lo < 1 or r_hi > layout.num_rows:
        raise ScenarioError(f"bounds.r_v: must lie within 1..{layout.num_rows} (the rows), got {list(bounds['r_v'])}")
    for key in ("v", "k_hov"):
        if bounds[key][0] <= 0:
            raise ScenarioError(f"bounds.{key}: lower bound must be > 0")
    if bounds["D"][0] < 0:
        raise ScenarioError("bounds.D: lower bound must be >= 0")
    if bounds["k_hov"][1] * swarm.dt > 1:
        raise ScenarioError("bounds.k_hov: k_hov*dt exceeds 1 at the upper bound (not a probability)")

    wind = None
    if raw.get("wind") is not None:
        wind = _pair(raw["wind"], "wind")

    objective = ObjectiveSpec(metric=obj["metric"], sorties=sorties, targets=dict(obj["targets"]),
                              shared_k_hov=shared, strategy=strategy, estimate_failures=estimate_failures)
    return Scenario(name=name, description=str(raw.get("description", "")), layout=layout, swarm=swarm,
                    objective=objective, bounds=bounds, wind=wind, source=source, raw=_deepcopy(raw))


def builtin_scenarios() -> list:
    """Names of the scenarios shipped in ``field_world/scenarios``."""
    folder = resources.files("field_world") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def resolve_scenario_path(name_or_path: str) -> str:
    """A path to an existing file, or the shipped scenario of that name."""
    if os.path.isfile(name_or_path):
        return name_or_path
    candidate = resources.files("field_world") / "scenarios" / f"{name_or_path}.yaml"
    if candidate.is_file():
        return str(candidate)
    raise ScenarioError(f"scenario {name_or_path!r}: no such file, and not a built-in scenario "
                        f"(built-in: {', '.join(builtin_scenarios())})")


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario by built-in name or file path."""
    path = resolve_scenario_path(name_or_path)
    raw = load_yaml_file(path, "scenario file")
    if raw is None:
        raise ScenarioError(f"{path}: empty file")
    try:
        return scenario_from_mapping(raw, source=path)
    except ScenarioError as exc:
        raise ScenarioError(f"{os.path.basename(path)}: {exc}") from None
