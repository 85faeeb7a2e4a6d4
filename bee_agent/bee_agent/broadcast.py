"""The hive's per-sortie broadcast as the swarm sees it (pure, no ROS).

:class:`Broadcast` is the ROS-free form of a ``bee_interfaces/SortieBroadcast``
message (same field names; the motion parameters gathered in a
:class:`bee_agent.params.SortieParams`). :func:`validate_broadcast` checks one
against the field layout the shard got from field_world and raises
:class:`BroadcastRejected` naming the offending message field:

* ``hover_rate_per_row``: one rate per plant row (length Q of the layout), finite,
  ``>= 0``, ``k_hov * time_step <= 1``;
* ``switch_row``: ``1 <= r_v <= Q``;
* ``speed``, ``diffusion``: finite, ``>= 0``; ``beacon_x``, ``beacon_y``: finite;
* ``robot_count > 0``; ``time_step > 0``; ``sortie_duration >= time_step`` and a whole
  number of time steps; ``k_fly > 0`` with ``k_fly * time_step <= 1``;
* ``sortie_count >= 1`` and ``1 <= sortie_index <= sortie_count``;
* ``shard_count`` equal to the shard's own (and ``shard_index`` of the shard inside it);
* ``experiment_id`` non-empty and, when the shard is bound to one, equal to it;
* ``failure_rate`` (lambda, 1/s, issue 12): finite, ``>= 0``, ``lambda * time_step <= 1``;
* with ``battery`` true: ``battery_capacity_mean > 0``, ``battery_capacity_sd >= 0``,
  ``0 <= battery_capacity_min <= battery_capacity_mean``, ``battery_drain_flying > 0``,
  ``battery_drain_hovering >= 0``, ``battery_return_speed > 0``, ``battery_margin >= 0``, all
  finite (the checks of the scenario's ``swarm.battery``); with ``battery`` false every
  ``battery_*`` field must be 0 (a value there with the battery off is an inconsistent
  message, refused rather than silently ignored);
* ``upload_period`` ``0`` or a whole number of time steps (:func:`bee_agent.checks.upload_period_value`):
  the batch period of the shards' uploads (issue 12).

:class:`BroadcastTracker` decides what a shard does with each valid broadcast: it
follows one experiment (the configured id, or the first one it sees) and flies each
sortie index once, in increasing order; a repeated sortie index (DDS redelivery, a
late-joiner's latched copy) or an older one is ignored with a reason, and changes
no state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import (MAX_SORTIES, MAX_STEPS_PER_SORTIE, InvalidValue, finite_array, finite_number, seed_value,
                     swarm_size, upload_period_value)
from .params import ParamsError, SortieParams

FLY = "fly"
IGNORE = "ignore"


class MessageRejected(InvalidValue):
    """An inbound message refused as a whole; ``field`` is the message field at fault."""


class BroadcastRejected(MessageRejected):
    """A broadcast the shard refuses; ``field`` is the message field at fault."""


@dataclass(frozen=True, eq=False)
class Broadcast:
    """ROS-free form of one ``SortieBroadcast`` (stamp left out)."""

    experiment_id: str
    sortie_index: int
    sortie_count: int
    robot_count: int
    shard_count: int
    sortie_duration: float
    time_step: float
    k_fly: float
    speed: float
    diffusion: float
    hover_rate_per_row: np.ndarray
    beacon_x: float
    beacon_y: float
    switch_row: int
    seed: int
    failure_rate: float = 0.0            # lambda [1/s] (issue 12); 0 = no failures
    battery: bool = False                # energy-limited return on (the battery_* fields apply)
    battery_capacity_mean: float = 0.0   # [s of flight]
    battery_capacity_sd: float = 0.0     # [s]
    battery_capacity_min: float = 0.0    # [s]
    battery_drain_flying: float = 0.0    # [s/s]
    battery_drain_hovering: float = 0.0  # [s/s]
    battery_return_speed: float = 0.0    # ft/s here (the message: m/s; bee_agent.wire converts)
    battery_margin: float = 0.0          # [s]
    upload_period: float = 0.0           # s of simulated time between batched uploads; 0 = one upload

    @classmethod
    def from_params(cls, params: SortieParams, *, experiment_id: str, sortie_index: int, sortie_count: int,
                    robot_count: int, shard_count: int, sortie_duration: float, time_step: float,
                    k_fly: float, seed: int, failure_rate: float = 0.0, battery=None,
                    upload_period: float = 0.0) -> "Broadcast":
        """The broadcast the hive sends for ``params`` (hive side); ``battery`` a
        :class:`field_world.scenario.BatterySpec` or None (ft, s)."""
        bat = {}
        if battery is not None:
            bat = dict(battery=True, battery_capacity_mean=float(battery.capacity_mean),
                       battery_capacity_sd=float(battery.capacity_sd),
                       battery_capacity_min=float(battery.capacity_min),
                       battery_drain_flying=float(battery.drain_flying),
                       battery_drain_hovering=float(battery.drain_hovering),
                       battery_return_speed=float(battery.return_speed), battery_margin=float(battery.margin))
        return cls(str(experiment_id), int(sortie_index), int(sortie_count), int(robot_count), int(shard_count),
                   float(sortie_duration), float(time_step), float(k_fly), float(params.speed),
                   float(params.diffusion), np.array(params.hover_rate_per_row, dtype=float),
                   float(params.beacon_x), float(params.beacon_y), int(params.switch_row), int(seed),
                   failure_rate=float(failure_rate), upload_period=float(upload_period), **bat)

    def battery_spec(self):
        """The :class:`field_world.scenario.BatterySpec` the shard flies (None without the
        battery; assumes a validated broadcast, lengths in ft)."""
        if not self.battery:
            return None
        from field_world.scenario import BatterySpec

        return BatterySpec(capacity_mean=float(self.battery_capacity_mean),
                           capacity_sd=float(self.battery_capacity_sd),
                           capacity_min=float(self.battery_capacity_min),
                           drain_flying=float(self.battery_drain_flying),
                           drain_hovering=float(self.battery_drain_hovering),
                           return_speed=float(self.battery_return_speed), margin=float(self.battery_margin))

    def params(self) -> SortieParams:
        """The motion parameters as :class:`SortieParams` (assumes a validated broadcast)."""
        return SortieParams(self.speed, self.diffusion, np.asarray(self.hover_rate_per_row, dtype=float),
                            self.beacon_x, self.beacon_y, self.switch_row)

    def same_content(self, other: "Broadcast") -> bool:
        a, b = self.__dict__, other.__dict__
        for key in a:
            if key == "hover_rate_per_row":
                if not np.array_equal(np.asarray(a[key]), np.asarray(b[key])):
                    return False
            elif a[key] != b[key]:
                return False
        return True


def _finite(value, name, *, nonneg=False, positive=False):
    return finite_number(value, name, nonneg=nonneg, positive=positive, error=BroadcastRejected)


def validate_broadcast(b: Broadcast, layout, *, shard_index: int | None = None, shard_count: int | None = None,
                       experiment_id: str | None = None) -> SortieParams:
    """Check ``b`` against ``layout`` (a :class:`field_world.layout.FieldLayout`) and
    the shard's own ``shard_index``/``shard_count``/bound ``experiment_id``.

    Returns the motion parameters; raises :class:`BroadcastRejected` on the first
    problem, naming the message field."""
    if not isinstance(b.experiment_id, str) or not b.experiment_id:
        raise BroadcastRejected("experiment_id", "must be a non-empty string")
    if experiment_id and b.experiment_id != experiment_id:
        raise BroadcastRejected("experiment_id", f"unknown experiment {b.experiment_id!r} "
                                                 f"(this shard follows {experiment_id!r})")
    if int(b.sortie_count) < 1:
        raise BroadcastRejected("sortie_count", f"must be >= 1, got {b.sortie_count}")
    if not 1 <= int(b.sortie_index) <= int(b.sortie_count):
        raise BroadcastRejected("sortie_index", f"{b.sortie_index} outside 1..{b.sortie_count}")
    if int(b.robot_count) < 1:
        raise BroadcastRejected("robot_count", f"must be > 0, got {b.robot_count}")
    if int(b.shard_count) < 1:
        raise BroadcastRejected("shard_count", f"must be >= 1, got {b.shard_count}")
    swarm_size(b.robot_count, b.shard_count, robots_name="robot_count", error=BroadcastRejected)  # the maxima
    if int(b.sortie_count) > MAX_SORTIES:
        raise BroadcastRejected("sortie_count", f"must be <= {MAX_SORTIES}, got {b.sortie_count}")
    if shard_count is not None and int(b.shard_count) != int(shard_count):
        raise BroadcastRejected("shard_count", f"broadcast says {b.shard_count} shards, this shard is one of "
                                               f"{shard_count}")
    if shard_index is not None and not 0 <= int(shard_index) < int(b.shard_count):
        raise BroadcastRejected("shard_index", f"this shard's index {shard_index} is outside 0..{b.shard_count - 1} "
                                               f"(the broadcast's shard_count is {b.shard_count})")
    dt = _finite(b.time_step, "time_step", positive=True)
    ts = _finite(b.sortie_duration, "sortie_duration", positive=True)
    if ts < dt:
        raise BroadcastRejected("sortie_duration", f"{ts} is shorter than one time step {dt}")
    if ts / dt > MAX_STEPS_PER_SORTIE * (1 + 1e-9):
        raise BroadcastRejected("sortie_duration", f"{ts:g} s at time_step {dt:g} s is more than "
                                                   f"{MAX_STEPS_PER_SORTIE} steps")
    steps = round(ts / dt)
    if abs(steps * dt - ts) > 1e-9 * ts:
        raise BroadcastRejected("sortie_duration", f"{ts} is not a whole number of time steps {dt}")
    k_fly = _finite(b.k_fly, "k_fly", positive=True)
    if k_fly * dt > 1:
        raise BroadcastRejected("k_fly", f"k_fly*time_step = {k_fly * dt} exceeds 1 (not a probability)")
    _finite(b.speed, "speed", nonneg=True)
    _finite(b.diffusion, "diffusion", nonneg=True)
    _finite(b.beacon_x, "beacon_x")
    _finite(b.beacon_y, "beacon_y")
    q = int(layout.num_rows)
    k = finite_array(b.hover_rate_per_row, "hover_rate_per_row", size=q, nonneg=True,
                     what="rates (one per row, Q)", error=BroadcastRejected)
    if np.any(k * dt > 1):
        raise BroadcastRejected("hover_rate_per_row", f"k_hov*time_step exceeds 1 (max rate {float(k.max())})")
    if not 1 <= int(b.switch_row) <= q:
        raise BroadcastRejected("switch_row", f"r_v={b.switch_row} outside 1..{q} (the rows)")
    seed_value(b.seed, "seed", error=BroadcastRejected)
    lam = _finite(b.failure_rate, "failure_rate", nonneg=True)
    if lam * dt > 1:
        raise BroadcastRejected("failure_rate", f"failure_rate*time_step = {lam * dt} exceeds 1 (not a probability)")
    validate_battery_fields(b)
    upload_period_value(b.upload_period, dt, error=BroadcastRejected)
    try:
        params = b.params()
        params.check(num_rows=q, dt=dt)
    except ParamsError as exc:   # pragma: no cover - the checks above come first
        raise BroadcastRejected("hover_rate_per_row", str(exc)) from None
    return params


BATTERY_FIELDS = ("battery_capacity_mean", "battery_capacity_sd", "battery_capacity_min", "battery_drain_flying",
                  "battery_drain_hovering", "battery_return_speed", "battery_margin")


def validate_battery_fields(b) -> None:
    """The battery fields of ``b`` (module docstring); :class:`BroadcastRejected` naming the field."""
    if not isinstance(b.battery, (bool, np.bool_)):
        raise BroadcastRejected("battery", f"expected true or false, got {b.battery!r}")
    if not b.battery:
        for name in BATTERY_FIELDS:
            x = _finite(getattr(b, name), name)
            if x != 0.0:
                raise BroadcastRejected(name, f"{x} given while battery is false (inconsistent; 0 when off)")
        return
    mean = _finite(b.battery_capacity_mean, "battery_capacity_mean", positive=True)
    _finite(b.battery_capacity_sd, "battery_capacity_sd", nonneg=True)
    lo = _finite(b.battery_capacity_min, "battery_capacity_min", nonneg=True)
    if lo > mean:
        raise BroadcastRejected("battery_capacity_min", f"{lo} exceeds battery_capacity_mean {mean}")
    _finite(b.battery_drain_flying, "battery_drain_flying", positive=True)
    _finite(b.battery_drain_hovering, "battery_drain_hovering", nonneg=True)
    _finite(b.battery_return_speed, "battery_return_speed", positive=True)
    _finite(b.battery_margin, "battery_margin", nonneg=True)


class BroadcastTracker:
    """Which broadcasts a shard flies (see the module docstring).

    ``decide(b)`` validates ``b`` (raising :class:`BroadcastRejected`) and returns
    ``("fly", params)`` for a new sortie of the followed experiment or
    ``("ignore", reason)`` for a duplicate or stale sortie index. State changes only
    on ``"fly"``."""

    def __init__(self, layout, *, shard_index: int, shard_count: int, experiment_id: str = ""):
        self.layout = layout
        self.shard_index = int(shard_index)
        self.shard_count = int(shard_count)
        self.bound_experiment = str(experiment_id or "")
        self.experiment_id = self.bound_experiment   # followed experiment ("" until the first broadcast)
        self.last_sortie = 0
        self.last: Broadcast | None = None

    def decide(self, b: Broadcast):
        params = validate_broadcast(b, self.layout, shard_index=self.shard_index, shard_count=self.shard_count,
                                    experiment_id=self.experiment_id or None)
        j = int(b.sortie_index)
        if j == self.last_sortie and self.last is not None:
            if self.last.same_content(b):
                return IGNORE, f"sortie_index: duplicate broadcast of sortie {j} (already flown)"
            return IGNORE, f"sortie_index: sortie {j} was already flown with other parameters (duplicate index)"
        if j < self.last_sortie:
            return IGNORE, f"sortie_index: stale broadcast of sortie {j} (last flown {self.last_sortie})"
        self.experiment_id = b.experiment_id
        self.last_sortie = j
        self.last = b
        return FLY, params
