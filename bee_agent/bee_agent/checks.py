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

The documented maxima of a run (:data:`MAX_ROBOTS`, :data:`MAX_ROBOTS_PER_SHARD`,
:data:`MAX_SHARDS`, :data:`MAX_CELLS`, :data:`MAX_STEPS_PER_SORTIE`, :data:`MAX_SORTIES`,
:data:`MAX_BUDGET`, :data:`MAX_SEED`, :data:`MAX_TIMEOUT`) and their checks
(:func:`swarm_size`, :func:`seed_value`, :func:`timeout_seconds`, :func:`budget_value`) are
shared by the ``pollinate`` CLI, the experiment engine and the hive node, so an option
means the same everywhere.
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


# ------------------------------------------------------------------------------------
# documented maxima of a run (the scenario's own are in field_world.scenario)
# ------------------------------------------------------------------------------------
from field_world.scenario import MAX_CELLS, MAX_ROBOTS, MAX_SORTIES, MAX_STEPS_PER_SORTIE  # noqa: E402

#: Robots one simulator shard flies (its share ``ceil(N / K)``).
MAX_ROBOTS_PER_SHARD = 2_000_000
#: Simulator shards of an experiment.
MAX_SHARDS = 1_000
#: Macro evaluations of one plan (the planner's budget).
MAX_BUDGET = 10_000_000
#: Seeds are ``uint64`` on the wire (``SortieBroadcast.seed``).
MAX_SEED = 2 ** 64 - 1
#: Any timeout, s (a week): finite and positive, below this.
MAX_TIMEOUT = 7 * 24 * 3600.0

__all_limits__ = ("MAX_ROBOTS", "MAX_ROBOTS_PER_SHARD", "MAX_SHARDS", "MAX_CELLS", "MAX_STEPS_PER_SORTIE",
                  "MAX_SORTIES", "MAX_BUDGET", "MAX_SEED", "MAX_TIMEOUT")


def seed_value(value, name: str = "seed", *, error=InvalidValue) -> int:
    """A seed: a whole number in ``0 .. 2**64 - 1`` (the broadcast's ``uint64``)."""
    return whole_number(value, name, minimum=0, maximum=MAX_SEED, error=error)


def timeout_seconds(value, name: str, *, error=InvalidValue) -> float:
    """A timeout: finite, > 0 and at most :data:`MAX_TIMEOUT` seconds (NaN and inf refused)."""
    x = finite_number(value, name, positive=True, error=error)
    if x > MAX_TIMEOUT:
        raise error(name, f"must be <= {MAX_TIMEOUT:g} s, got {value!r}")
    return x


def swarm_size(robots, shards, *, robots_name: str = "robots", shards_name: str = "shard_count",
               error=InvalidValue) -> tuple:
    """``(N, K)`` checked against :data:`MAX_ROBOTS`, :data:`MAX_SHARDS` and the share of one
    shard against :data:`MAX_ROBOTS_PER_SHARD` -- before anything is allocated."""
    n = whole_number(robots, robots_name, minimum=1, maximum=MAX_ROBOTS, error=error)
    k = whole_number(shards, shards_name, minimum=1, maximum=MAX_SHARDS, error=error)
    if -(-n // k) > MAX_ROBOTS_PER_SHARD:
        raise error(robots_name, f"{n} robots in {k} shard(s) is {-(-n // k)} per shard; at most "
                                 f"{MAX_ROBOTS_PER_SHARD} per shard (use more shards)")
    return n, k


def budget_value(value, name: str = "budget", *, error=InvalidValue) -> int:
    """A planning budget: a whole number in ``1 .. MAX_BUDGET`` evaluations."""
    return whole_number(value, name, minimum=1, maximum=MAX_BUDGET, error=error)


def upload_period_value(value, dt: float | None = None, name: str = "upload_period", *,
                        error=InvalidValue) -> float:
    """Batched uploads (issue 12): the simulated time between two batches of a shard, s.
    ``0`` = one upload at the end of the sortie (today's behaviour); else finite, > 0, at most
    :data:`MAX_TIMEOUT` and -- when the time step ``dt`` is given -- a whole number of time
    steps (batches fall on step boundaries)."""
    x = finite_number(value, name, nonneg=True, error=error)
    if x == 0:
        return 0.0
    if x > MAX_TIMEOUT:
        raise error(name, f"must be <= {MAX_TIMEOUT:g} s, got {value!r}")
    if dt is not None:
        steps = round(x / float(dt))
        if steps < 1 or abs(steps * float(dt) - x) > 1e-9 * x:
            raise error(name, f"{x:g} s is not a whole number (>= 1) of time steps dt = {float(dt):g} s")
    return x


def upload_period_steps(upload_period: float, dt: float) -> int:
    """Time steps between two batches (0: one upload at the end); see :func:`upload_period_value`."""
    return 0 if not upload_period else int(round(float(upload_period) / float(dt)))


def landed_fraction_value(value, name: str = "plan_at_landed_fraction", *, error=InvalidValue) -> float:
    """The closed loop's planning cut (issue 12): plan sortie j+1 once this fraction of the swarm
    has landed; ``0 < f <= 1`` (1 = wait for every shard's final upload, today's behaviour)."""
    x = finite_number(value, name, error=error)
    if not 0 < x <= 1:
        raise error(name, f"must be in (0, 1], got {value!r}")
    return x


def plan_deadline_value(value, name: str = "plan_deadline", *, error=InvalidValue) -> float | None:
    """Wall-clock seconds after a broadcast at which the hive plans the next sortie from the
    batches received so far; ``0`` or None = no deadline (DDS only; see docs/ROS.md)."""
    if value is None:
        return None
    x = finite_number(value, name, nonneg=True, error=error)
    if x == 0:
        return None
    if x > MAX_TIMEOUT:
        raise error(name, f"must be <= {MAX_TIMEOUT:g} s, got {value!r}")
    return x


def check_run_settings(settings: dict, *, error=InvalidValue) -> None:
    """The hive node's numeric parameters (``seed``, ``robots`` (0 = the scenario's),
    ``shard_count``, ``sortie_timeout``, ``layout_timeout``, ``budget`` (0 = the default), and
    when present ``upload_period``, ``plan_at_landed_fraction``, ``plan_deadline``)
    against the maxima above, as ``pollinate`` checks its options; ``error`` names the
    parameter."""
    seed_value(settings["seed"], "seed", error=error)
    swarm_size(settings["robots"] or 1, settings["shard_count"], robots_name="robots", shards_name="shard_count",
               error=error)
    for name in ("sortie_timeout", "layout_timeout"):
        timeout_seconds(settings[name], name, error=error)
    if settings["budget"]:
        budget_value(settings["budget"], "budget", error=error)
    if "upload_period" in settings:
        upload_period_value(settings["upload_period"], error=error)
    if "plan_at_landed_fraction" in settings:
        landed_fraction_value(settings["plan_at_landed_fraction"], error=error)
    if "plan_deadline" in settings:
        plan_deadline_value(settings["plan_deadline"], error=error)
