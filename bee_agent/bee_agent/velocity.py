"""Velocity field of eq. (1), vectorised over any number of points.

.. math::

    \\mathbf v(\\mathbf q) = \\begin{cases}
        v\\,(\\mathbf q - \\mathbf q_B)/\\lVert \\mathbf q - \\mathbf q_B \\rVert, & x < x_{r_v} \\\\
        [v\\ 0]^T, & x \\ge x_{r_v}
    \\end{cases} \\qquad (1)

radial at speed ``v`` away from the beacon ``q_B = (x_B, y_B)`` until the west edge
``x_{r_v}`` of row ``r_v``, then due east. A constant ``wind`` (the paper's v_w of
Section V-C) is added on top; the micro model gives it the real wind, the macro
model gives it nothing or an estimate. At the beacon itself the radial direction is
undefined and the field is taken as zero (plus the wind).
"""

from __future__ import annotations

import numpy as np


def velocity_field(x, y, *, speed, beacon_xy, switch_x, wind=(0.0, 0.0)):
    """Return ``(vx, vy)`` of eq. (1) (plus ``wind``) at points ``(x, y)``.

    Parameters
    ----------
    x, y : float or array
        Positions (any broadcastable shapes), scenario length units.
    speed : float
        ``v``, length per second.
    beacon_xy : (float, float)
        ``(x_B, y_B)``.
    switch_x : float
        ``x_{r_v}``: robots at ``x >= switch_x`` fly due east.
    wind : (float, float)
        Constant drift added to the velocity.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    dx = x - beacon_xy[0]
    dy = y - beacon_xy[1]
    r = np.hypot(dx, dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(r > 0, speed / np.where(r > 0, r, 1.0), 0.0)
    east = x >= switch_x
    vx = np.where(east, speed, dx * scale) + wind[0]
    vy = np.where(east, 0.0, dy * scale) + wind[1]
    return vx, vy
