"""How a node parameter is declared (pure, no ROS): :class:`ParamSpec` -- description with the
unit, range, allowed values, read-only -- turned into an ``rcl_interfaces/ParameterDescriptor`` by
:func:`field_world.ros_runtime.declare_parameters`."""

from __future__ import annotations


class ParamSpec:
    """How a node parameter is declared: a description (with its unit), an inclusive range
    ``(lo, hi)`` for a number, the allowed ``choices`` for a string, and whether it may change
    while the node runs (``read_only=False``; default: it cannot)."""

    def __init__(self, description: str, *, range=None, choices=None, read_only: bool = True):
        self.description = description
        self.range = range
        self.choices = tuple(choices) if choices else None
        self.read_only = read_only


def check_choice(name, value, specs) -> str | None:
    """The reason ``value`` is not allowed for parameter ``name`` (a string outside its
    ``choices``), or None."""
    spec = (specs or {}).get(name)
    if spec and spec.choices and value not in spec.choices:
        return f"{name}: expected one of {', '.join(spec.choices)}, got {value!r}"
    return None
