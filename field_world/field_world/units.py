"""Units at the ROS message boundary (REP 103): the models and scenario files keep the paper's
feet; every ROS interface carries SI units (m, m/s, m^2/s, s).

This module is the one place where lengths change unit, in both directions, for every
message of the system: :mod:`field_world.ros_convert` (the field layout and occupancy grid)
and :mod:`bee_agent.wire` (the sortie broadcast) call these functions and nothing else.

ft -> m -> ft is not bit-exact in floating point (about 1 value in 11 moves by one ulp), so
whatever crosses the wire is, on arrival, the *round-tripped* value. The in-process
transport (``pollinate.inprocess``) applies the same round trip (:func:`roundtrip_layout`,
:func:`bee_agent.wire.roundtrip_broadcast`), so a run over DDS and one in process fly
bit-identical parameters on bit-identical fields.
"""

from __future__ import annotations

import numpy as np

#: metres per foot (the international foot, exact)
M_PER_FT = 0.3048
#: square metres per square foot
M2_PER_FT2 = M_PER_FT * M_PER_FT


def ft_to_m(x):
    """Length(s) in ft -> m (a float for a scalar, a float64 array for an array)."""
    if np.ndim(x):
        return np.asarray(x, dtype=np.float64) * M_PER_FT
    return float(x) * M_PER_FT


def m_to_ft(x):
    """Length(s) in m -> ft."""
    if np.ndim(x):
        return np.asarray(x, dtype=np.float64) / M_PER_FT
    return float(x) / M_PER_FT


def ft2_to_m2(x) -> float:
    """A diffusion coefficient (or any area rate) ft^2/s -> m^2/s."""
    return float(x) * M2_PER_FT2


def m2_to_ft2(x) -> float:
    return float(x) / M2_PER_FT2


def roundtrip_layout(layout):
    """The :class:`field_world.layout.FieldLayout` a receiver of ``layout``'s ROS message
    reconstructs: every length through :func:`ft_to_m` then :func:`m_to_ft` (what
    ``layout_from_msg(layout_to_msg(layout))`` gives, without ROS)."""
    from .layout import FieldLayout, Rect

    rt = lambda v: m_to_ft(ft_to_m(v))  # noqa: E731
    h = layout.hive
    return FieldLayout(
        cell_size=rt(layout.cell_size), nx=int(layout.nx), ny=int(layout.ny),
        origin=(rt(layout.origin[0]), rt(layout.origin[1])),
        row_of_cell=np.array(layout.row_of_cell, dtype=np.int64),
        cultivar_of_cell=np.array(layout.cultivar_of_cell, dtype=np.int64),
        hive_cells=np.array(layout.hive_cells, dtype=np.int64),
        target_visits_per_cell=np.array(layout.target_visits_per_cell, dtype=np.float64),
        row_x_left=rt(np.asarray(layout.row_x_left, dtype=np.float64)),
        row_x_right=rt(np.asarray(layout.row_x_right, dtype=np.float64)),
        hive=Rect(rt(h.x_min), rt(h.x_max), rt(h.y_min), rt(h.y_max)))
