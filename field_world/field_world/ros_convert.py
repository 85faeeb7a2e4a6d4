"""FieldLayout <-> ROS messages (``bee_interfaces/FieldLayout``, ``nav_msgs/OccupancyGrid``).

The layout module stays ROS-free; this module is the only place where the field meets
ROS message types (imported lazily, so :func:`occupancy_values` and the array helpers
work without ROS). Sequence fields are filled from ``array.array`` buffers (``'d'``
for float64[], ``'H'`` uint16[], ``'I'`` uint32[], ``'b'`` int8[]), which rclpy takes
without a per-element Python conversion; they are read back with ``numpy.frombuffer``.

Units (REP 103): every length on the wire is in metres (:mod:`field_world.units`, the one
place where feet become metres and back); the layout object keeps the scenario's feet.

Occupancy grid encoding (``field/occupancy``; one cell of the grid per layout cell,
``resolution`` = ``cell_size`` in m (1.2192 m for the paper's 4 ft), origin at the layout's
south-west corner in m, in frame ``frame_id`` (default ``field``: x east, y north, z up,
origin at the field's south-west corner), row-major from the south-west cell exactly like
the layout's cell index ``i = iy*nx + ix``):

====================  =====
cell                  value
====================  =====
no flowers (free)         0
flowers, cultivar 1      50
flowers, cultivar 2      75
flowers, cultivar >= 3   90
hive                    100
====================  =====

(the hive wins where a hive cell also holds flowers).
"""

from __future__ import annotations

import array

import numpy as np

from .layout import FieldLayout, Rect
from .units import ft_to_m, m_to_ft

OCC_FREE = 0
OCC_HIVE = 100
OCC_CULTIVAR = {1: 50, 2: 75}
OCC_OTHER_CULTIVAR = 90


# ------------------------------------------------------------------------------------
# buffers
# ------------------------------------------------------------------------------------
def f64_array(values) -> array.array:
    """``array.array('d')`` holding ``values`` (for a float64[] field)."""
    a = array.array("d")
    a.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return a


def u16_array(values) -> array.array:
    a = array.array("H")
    a.frombytes(np.ascontiguousarray(values, dtype=np.uint16).tobytes())
    return a


def u32_array(values) -> array.array:
    a = array.array("I")
    if a.itemsize != 4:  # pragma: no cover - every Linux/macOS ABI has 4-byte unsigned int
        raise RuntimeError("array('I') is not 32-bit on this platform")
    a.frombytes(np.ascontiguousarray(values, dtype=np.uint32).tobytes())
    return a


def i8_array(values) -> array.array:
    a = array.array("b")
    a.frombytes(np.ascontiguousarray(values, dtype=np.int8).tobytes())
    return a


def to_numpy(seq, dtype) -> np.ndarray:
    """A numpy copy of a message sequence field (array.array via the buffer protocol,
    list, or numpy array)."""
    return np.array(np.asarray(seq), dtype=dtype).reshape(-1)


# ------------------------------------------------------------------------------------
# FieldLayout message
# ------------------------------------------------------------------------------------
def layout_to_msg(layout: FieldLayout):
    """A ``bee_interfaces/FieldLayout`` message describing ``layout``."""
    from bee_interfaces.msg import FieldLayout as FieldLayoutMsg

    msg = FieldLayoutMsg()
    msg.cell_size = ft_to_m(layout.cell_size)
    msg.nx = int(layout.nx)
    msg.ny = int(layout.ny)
    msg.origin_x = ft_to_m(layout.origin[0])
    msg.origin_y = ft_to_m(layout.origin[1])
    msg.row_of_cell = u16_array(layout.row_of_cell)
    msg.cultivar_of_cell = u16_array(layout.cultivar_of_cell)
    msg.hive_cells = u32_array(layout.hive_cells)
    msg.target_visits_per_cell = f64_array(layout.target_visits_per_cell)
    msg.row_count = int(layout.num_rows)
    msg.row_x_left = f64_array(ft_to_m(np.asarray(layout.row_x_left, dtype=np.float64)))
    msg.row_x_right = f64_array(ft_to_m(np.asarray(layout.row_x_right, dtype=np.float64)))
    msg.hive_x_min = ft_to_m(layout.hive.x_min)
    msg.hive_x_max = ft_to_m(layout.hive.x_max)
    msg.hive_y_min = ft_to_m(layout.hive.y_min)
    msg.hive_y_max = ft_to_m(layout.hive.y_max)
    return msg


def layout_from_msg(msg) -> FieldLayout:
    """The :class:`FieldLayout` of a ``bee_interfaces/FieldLayout`` message.

    Raises ``ValueError`` (naming the field) for an inconsistent message."""
    nx, ny = int(msg.nx), int(msg.ny)
    if nx < 1 or ny < 1:
        raise ValueError(f"nx, ny: grid {nx} x {ny} is empty")
    if not float(msg.cell_size) > 0:
        raise ValueError(f"cell_size: must be > 0, got {msg.cell_size}")
    q = int(msg.row_count)
    if len(msg.row_x_left) != q or len(msg.row_x_right) != q:
        raise ValueError(f"row_x_left/row_x_right: expected row_count={q} entries, got "
                         f"{len(msg.row_x_left)}/{len(msg.row_x_right)}")
    m = nx * ny
    for name in ("row_of_cell", "cultivar_of_cell", "target_visits_per_cell"):
        if len(getattr(msg, name)) != m:
            raise ValueError(f"{name}: expected nx*ny={m} entries, got {len(getattr(msg, name))}")
    hive = to_numpy(msg.hive_cells, np.int64)
    if hive.size and (hive.min() < 0 or hive.max() >= m):
        raise ValueError(f"hive_cells: indices must lie in 0..{m - 1}")
    return FieldLayout(
        cell_size=m_to_ft(msg.cell_size), nx=nx, ny=ny,
        origin=(m_to_ft(msg.origin_x), m_to_ft(msg.origin_y)),
        row_of_cell=to_numpy(msg.row_of_cell, np.int64),
        cultivar_of_cell=to_numpy(msg.cultivar_of_cell, np.int64),
        hive_cells=hive,
        target_visits_per_cell=to_numpy(msg.target_visits_per_cell, np.float64),
        row_x_left=m_to_ft(to_numpy(msg.row_x_left, np.float64)),
        row_x_right=m_to_ft(to_numpy(msg.row_x_right, np.float64)),
        hive=Rect(m_to_ft(msg.hive_x_min), m_to_ft(msg.hive_x_max), m_to_ft(msg.hive_y_min), m_to_ft(msg.hive_y_max)),
    )


# ------------------------------------------------------------------------------------
# occupancy grid
# ------------------------------------------------------------------------------------
def occupancy_values(layout: FieldLayout) -> np.ndarray:
    """int8 (M,) occupancy values of the cells (see the module docstring)."""
    occ = np.full(layout.num_cells, OCC_FREE, dtype=np.int8)
    cult = np.asarray(layout.cultivar_of_cell)
    flowers = np.asarray(layout.row_of_cell) > 0
    occ[flowers] = OCC_OTHER_CULTIVAR
    for c, val in OCC_CULTIVAR.items():
        occ[flowers & (cult == c)] = val
    occ[np.asarray(layout.hive_cells, dtype=np.int64)] = OCC_HIVE
    return occ


def occupancy_grid_msg(layout: FieldLayout, *, frame_id: str = "field", stamp=None):
    """A ``nav_msgs/OccupancyGrid`` of the field (see the module docstring)."""
    from nav_msgs.msg import OccupancyGrid

    msg = OccupancyGrid()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
        msg.info.map_load_time = stamp
    msg.info.resolution = ft_to_m(layout.cell_size)
    msg.info.width = int(layout.nx)
    msg.info.height = int(layout.ny)
    msg.info.origin.position.x = ft_to_m(layout.origin[0])
    msg.info.origin.position.y = ft_to_m(layout.origin[1])
    msg.info.origin.position.z = 0.0
    msg.info.origin.orientation.w = 1.0
    msg.data = i8_array(occupancy_values(layout))
    return msg


# ------------------------------------------------------------------------------------
# live view: the cumulative visit map
# ------------------------------------------------------------------------------------
def visit_map_values(layout: FieldLayout, visits) -> np.ndarray:
    """int8 (M,) of the visits so far scaled to the target, for ``hive/visit_map``: in a cell
    with a target ``100 * min(1, visits / target)`` (100 = target reached); elsewhere the
    visits scaled to the largest target the same way; rounded to the nearest integer."""
    v = np.asarray(visits, dtype=np.float64).reshape(-1)
    target = np.asarray(layout.target_visits_per_cell, dtype=np.float64)
    ref = np.where(target > 0, target, target.max() if target.size and target.max() > 0 else 1.0)
    frac = np.clip(np.nan_to_num(v / ref, nan=0.0, posinf=1.0), 0.0, 1.0)
    return np.rint(100.0 * frac).astype(np.int8)


def visit_map_msg(layout: FieldLayout, visits, *, frame_id: str = "field", stamp=None):
    """A ``nav_msgs/OccupancyGrid`` of :func:`visit_map_values` on the field's grid (metres,
    the same geometry and frame as ``field/occupancy``)."""
    msg = occupancy_grid_msg(layout, frame_id=frame_id, stamp=stamp)
    msg.data = i8_array(visit_map_values(layout, visits))
    return msg


# ------------------------------------------------------------------------------------
# message signatures (field_world.signing; docs/SECURITY.md)
# ------------------------------------------------------------------------------------
SIGNED_MESSAGES = {"SortieBroadcast": "broadcast", "VisitUpload": "upload", "ShardHeartbeat": "heartbeat",
                   "ShareAssignment": "assignment"}
UNSIGNED_FIELDS = ("header", "signature")


def signed_fields(msg) -> dict:
    """The fields of ``msg`` that its signature covers: every field but the header and the
    signature, as the receiver sees them on the wire (sequences as numpy arrays)."""
    out = {}
    for name in msg.get_fields_and_field_types():
        if name in UNSIGNED_FIELDS:
            continue
        value = getattr(msg, name)
        if not isinstance(value, (bool, int, float, str, bytes)):
            value = np.asarray(value)
        out[name] = value
    return out


def sign_msg(msg, key: bytes):
    """Set ``msg.signature`` (a ``SortieBroadcast`` or ``VisitUpload``) under ``key``; returns ``msg``."""
    from .signing import sign

    msg.signature = sign(key, SIGNED_MESSAGES[type(msg).__name__], signed_fields(msg))
    return msg


def signature_problem(msg, key: bytes) -> str | None:
    """Why ``msg``'s signature does not hold under ``key`` (``"unsigned"``, ``"bad signature"``),
    or None when it does."""
    from .signing import verify

    if not msg.signature:
        return "unsigned (this experiment signs its messages)"
    if not verify(key, SIGNED_MESSAGES[type(msg).__name__], signed_fields(msg), msg.signature):
        return "bad signature (not signed with this experiment's key, or altered)"
    return None


def publishers_of(node, topic: str) -> str:
    """Who publishes on ``topic`` (node names and endpoint GIDs), for a rejection's log line:
    rclpy's message info carries no publisher GID in Jazzy, so this lists the candidates."""
    try:
        infos = node.get_publishers_info_by_topic(topic)
    except Exception:  # pragma: no cover - graph not available
        return "unknown"
    return ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name} [{bytes(i.endpoint_gid[:12]).hex()}]"
                     for i in infos) or "none"


# ------------------------------------------------------------------------------------
# the broadcast's battery (issue 12): BatterySpec <-> SortieBroadcast.battery, battery_*
# ------------------------------------------------------------------------------------
