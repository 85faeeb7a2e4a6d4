"""Checks of the numeric settings handed to the models (not the broadcast parameters,
which :mod:`bee_agent.params` checks): each error names the setting at fault.

A NaN compares false with everything, so ``dt <= 0`` lets ``dt = nan`` through; these
helpers test finiteness first.
"""

from __future__ import annotations

import math


def finite_number(value, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """``value`` as a float, or ``ValueError("<name>: ...")`` if it is not a finite
    number (or, with ``positive``/``nonneg``, not > 0 / >= 0)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if positive and x <= 0:
        raise ValueError(f"{name}: must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise ValueError(f"{name}: must be >= 0, got {value!r}")
    return x


def finite_vector2(value, name: str) -> tuple:
    """``value`` (two numbers, e.g. a wind or drift in ft/s) as a float pair, or
    ``ValueError`` naming ``name``."""
    try:
        n = len(value)
    except TypeError:
        n = -1
    if n != 2:
        raise ValueError(f"{name}: expected two numbers (x, y), got {value!r}")
    return finite_number(value[0], f"{name}[0]"), finite_number(value[1], f"{name}[1]")
