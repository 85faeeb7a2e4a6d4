"""The one set of validators of numbers and visit maps (used by every package above
``field_world``): each error names the setting or message field at fault.

A NaN compares false with everything, so ``dt <= 0`` lets ``dt = nan`` through; these
helpers test finiteness first.

Every check raises ``error(name, reason)``; the default, :class:`InvalidValue`, is a
``ValueError`` whose text is ``"<name>: <reason>"``. Callers that speak of a message
field pass their own error class with the same ``(field, reason)`` signature (for
example :class:`bee_agent.broadcast.BroadcastRejected`), so a rejection always carries
the field it is about.

(``field_world``'s scenario parser keeps its own key-path checks: it sits below
``bee_agent`` in the package graph and cannot import this module.)
"""

from __future__ import annotations

import math
import numbers

import numpy as np


class InvalidValue(ValueError):
    """A value refused by a check; ``field`` names it, ``reason`` says why."""

    def __init__(self, field_name: str, reason: str):
        super().__init__(f"{field_name}: {reason}")
        self.field = field_name
        self.reason = reason


def finite_number(value, name: str, *, positive: bool = False, nonneg: bool = False, strict_type: bool = False,
                  error=InvalidValue) -> float:
    """``value`` as a float, or ``error(name, reason)`` if it is not a finite number (or,
    with ``positive``/``nonneg``, not > 0 / >= 0). ``strict_type`` refuses anything but
    a real number (a bool or a numeric string is then an error, as in a parameter file)."""
    if strict_type and (isinstance(value, bool) or not isinstance(value, numbers.Real)):
        raise error(name, f"expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(name, f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise error(name, f"must be finite, got {value!r}")
    if positive and x <= 0:
        raise error(name, f"must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise error(name, f"must be >= 0, got {value!r}")
    return x


def finite_vector2(value, name: str, *, error=InvalidValue) -> tuple:
    """``value`` (two numbers, e.g. a wind or drift in ft/s) as a float pair, or
    ``error`` naming ``name``."""
    try:
        n = len(value)
    except TypeError:
        n = -1
    if n != 2:
        raise error(name, f"expected two numbers (x, y), got {value!r}")
    return (finite_number(value[0], f"{name}[0]", error=error),
            finite_number(value[1], f"{name}[1]", error=error))


def finite_array(values, name: str, *, size: int | None = None, nonneg: bool = False, what: str = "values",
                 error=InvalidValue) -> np.ndarray:
    """``values`` as a 1-D float array, or ``error(name, reason)`` if it has not ``size``
    entries (when given), holds NaN or infinite entries, or (``nonneg``) a negative one.
    ``what`` names the entries in the reason ("rates", "visit counts", ...)."""
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(name, f"expected an array of numbers, got {type(values).__name__}") from None
    if size is not None and arr.size != int(size):
        raise error(name, f"expected {int(size)} {what}, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise error(name, f"contains NaN or infinite {what}")
    if nonneg and np.any(arr < 0):
        raise error(name, f"contains negative {what} (min {float(arr.min())})")
    return arr


def visit_map(visits, num_cells: int, name: str = "visits_per_cell", *, error=InvalidValue) -> np.ndarray:
    """A per-cell visit map: ``num_cells`` finite, non-negative counts (float array)."""
    return finite_array(visits, name, size=num_cells, nonneg=True, what="visit counts", error=error)


def whole_number(value, name: str, *, minimum: int | None = None, maximum: int | None = None,
                 error=InvalidValue) -> int:
    """``value`` as an int, or ``error`` if it is not a whole number within
    ``[minimum, maximum]`` (bounds optional)."""
    if isinstance(value, bool):
        raise error(name, f"expected an integer, got {value!r}")
    if isinstance(value, numbers.Integral):
        n = int(value)
    else:
        x = finite_number(value, name, error=error)
        if x != int(x):
            raise error(name, f"expected an integer, got {value!r}")
        n = int(x)
    if minimum is not None and n < minimum:
        raise error(name, f"must be >= {minimum}, got {n}")
    if maximum is not None and n > maximum:
        raise error(name, f"must be <= {maximum}, got {n}")
    return n
