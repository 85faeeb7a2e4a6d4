"""Shared pytest set-up for the whole suite.

Environment (applied at import time, before any test imports rclpy):
- ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST always: DDS discovery must never leave this machine.
- ROS_DOMAIN_ID: a default for this pytest process (tests that start nodes should still take
  their own from the ``ros_domain_id`` fixture).
- ROS_LOG_DIR: a scratch dir instead of ~/.ros/log.
- AMENT_PREFIX_PATH: includes the venv prefix (sys.prefix), where bee_interfaces is installed.

Fixtures:
- ``ros_domain_id``: a ROS domain id in 40..99 (or ``BEE_TEST_DOMAINS=LO-HI``) unique within this
  process (pid + counter).
- ``ros_context``: an initialised ``rclpy.Context`` on that domain, shut down afterwards.
- ``uniform``: the built-in ``uniform`` scenario (the paper's field, Table II's case).
- ``ros_small``: the small ROS scenario (``tests/data/ros_small.yaml``, path :data:`SMALL`).

Helpers (``from conftest import ...``): :func:`allocate_domain_id`, :func:`spin_until`,
:func:`small_scenario` (a 12 x 10-cell field with 3 rows, every setting a keyword).

Markers: ``ros`` (a ROS 2 graph), ``system`` (slow end-to-end tests: processes, long
loops); ``pytest -m "not system"`` is the quick loop.
"""
import itertools
import os
import sys
import tempfile
import time

import pytest

def _domain_range():
    """Test domains: 40..99, or ``BEE_TEST_DOMAINS=LO-HI`` (so that two suites running at once on
    one machine, e.g. two work trees, never share a domain)."""
    spec = os.environ.get("BEE_TEST_DOMAINS", "")
    if spec:
        lo, _, hi = spec.partition("-")
        lo, hi = int(lo), int(hi)
        if not 0 <= lo <= hi <= 101:
            raise ValueError(f"BEE_TEST_DOMAINS: expected LO-HI within 0..101, got {spec!r}")
        return lo, hi
    return 40, 99


DOMAIN_MIN, DOMAIN_MAX = _domain_range()  # tests use domains in this range only

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above rules
os.environ.setdefault(
    "ROS_LOG_DIR", os.path.join(tempfile.gettempdir(), f"bee-swarm-ros-log-{os.getuid()}"))
_prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
if sys.prefix not in _prefixes:
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix] + _prefixes)

_span = DOMAIN_MAX - DOMAIN_MIN + 1
_counter = itertools.count(os.getpid() % _span)
os.environ.setdefault("ROS_DOMAIN_ID", str(DOMAIN_MIN + next(_counter) % _span))


SMALL = os.path.join(os.path.dirname(__file__), "data", "ros_small.yaml")


def small_scenario(*, name="small", metric="f2", sorties=2, strategy="open", shared=True, targets=None, robots=300,
                   t_s=30.0, wind=None):
    """A small field (48 x 40 ft, 3 rows, hive at the west edge) for fast model tests."""
    from field_world.scenario import scenario_from_mapping

    raw = {
        "name": name,
        "field": {"domain": {"width": 48, "height": 40}, "cell_size": 4,
                  "hive": {"center": [6, 20], "size": [4, 8]},
                  "rows": {"count": 3, "first_x": 16, "width": 8, "pitch": 12, "cultivars": [1, 2, 1]}},
        "swarm": {"robots": robots, "k_fly": 0.2, "sortie_duration": t_s, "dt": 0.05},
        "objective": {"metric": metric, "sorties": sorties, "targets": targets or {"uniform": 20},
                      "shared_k_hov": shared, "strategy": strategy},
        "bounds": {"x_B": [-44, 6]},
    }
    if wind is not None:
        raw["wind"] = list(wind)
    return scenario_from_mapping(raw)


@pytest.fixture(scope="session")
def uniform():
    from field_world.scenario import load_scenario

    return load_scenario("uniform")


@pytest.fixture(scope="session")
def ros_small():
    from field_world.scenario import load_scenario

    return load_scenario(SMALL)


def allocate_domain_id():
    """A domain id in [DOMAIN_MIN, DOMAIN_MAX], different for each call in this process
    (cycling after 60 calls); the start is offset by the pid so that two pytest processes
    running at once are unlikely to share a domain."""
    return DOMAIN_MIN + next(_counter) % _span


def spin_until(executor, predicate, timeout):
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds pass;
    return the predicate's final value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.02)
    return predicate()


@pytest.fixture
def ros_domain_id():
    return allocate_domain_id()


@pytest.fixture
def ros_context(ros_domain_id):
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
