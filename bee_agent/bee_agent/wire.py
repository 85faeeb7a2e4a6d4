"""The sortie broadcast in its wire (SI) form and back (REP 103; pure, no ROS).

The hive plans in the paper's units (ft, ft/s, ft^2/s); ``bee_interfaces/SortieBroadcast``
carries m, m/s, m^2/s (times in s and rates in 1/s are the same in both: ``failure_rate``
[1/s], the battery's capacities and margin [s] and drains [s/s] cross unchanged; only the
battery's ``battery_return_speed`` is a length rate, ft/s -> m/s). The hive's
message converter sends :func:`broadcast_to_wire` of its broadcast; a shard's converter
reads :func:`broadcast_from_wire` of the message. Lengths change unit only through
:mod:`field_world.units`.

Because ft -> m -> ft is not bit-exact, a shard flies :func:`roundtrip_broadcast` of what the
hive planned; the in-process transport flies the same round trip, so both transports give
bit-identical uploads.
"""

from __future__ import annotations

import dataclasses

from field_world.units import ft2_to_m2, ft_to_m, m2_to_ft2, m_to_ft

from .broadcast import Broadcast


def broadcast_to_wire(b: Broadcast) -> Broadcast:
    """``b`` (ft) with its speed in m/s, diffusion in m^2/s, beacon in m and the battery's
    return speed in m/s."""
    return dataclasses.replace(b, speed=ft_to_m(b.speed), diffusion=ft2_to_m2(b.diffusion),
                               beacon_x=ft_to_m(b.beacon_x), beacon_y=ft_to_m(b.beacon_y),
                               battery_return_speed=ft_to_m(b.battery_return_speed))


def broadcast_from_wire(w: Broadcast) -> Broadcast:
    """Inverse of :func:`broadcast_to_wire`: a broadcast read off the wire (SI) in ft."""
    return dataclasses.replace(w, speed=m_to_ft(w.speed), diffusion=m2_to_ft2(w.diffusion),
                               beacon_x=m_to_ft(w.beacon_x), beacon_y=m_to_ft(w.beacon_y),
                               battery_return_speed=m_to_ft(w.battery_return_speed))


def roundtrip_broadcast(b: Broadcast) -> Broadcast:
    """What a shard receives when the hive sends ``b`` (ft -> m -> ft)."""
    return broadcast_from_wire(broadcast_to_wire(b))
