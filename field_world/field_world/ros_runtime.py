"""What every node of the system shares at run time: ``main()``, parameters, the layout client.

* :func:`run_node` -- the one ``main()`` of every node: ``rclpy.init``, build the node,
  spin until the node says it is finished (``node.exit_code`` set) or the context is
  shut down (SIGINT/SIGTERM), let the last messages go out, tear down, and return the
  exit code. A configuration error while building the node (``ValueError``: a bad
  parameter, a malformed scenario) prints one line naming it and returns 2.
* :func:`declare_parameters` -- declare a node's parameters from a defaults table, typed,
  with descriptions, ranges and read-only flags (:class:`ParamSpec`, ``ros2 param describe``).
* :class:`LayoutClient` -- ask field_world for the layout (``field/get_layout``),
  event-driven: the request goes out when the service is ready, the answer arrives in a
  done callback; a deadline ends the wait.
"""

from __future__ import annotations

import os
import sys
import threading
import time

from .param_spec import ParamSpec, check_choice  # noqa: F401  (ParamSpec: re-exported for the nodes)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_CONFIG = 2


SIGNAL_EXIT_CODES = "signal"   # run_node(interrupted_code=...): 128 + the signal's number (130, 143)


def _remember_signals() -> list:
    """Python handlers for SIGINT and SIGTERM that only note the signal. Installed before
    ``rclpy.init``, they are chained by rclpy's own handlers (which shut the context down),
    so the run knows which signal ended it."""
    import signal

    received: list = []

    def note(signum, frame):
        received.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, note)
        except ValueError:   # not the main thread (a test driving run_node from a thread)
            pass
    return received


def run_node(make_node, *, name: str, args=None, interrupted_code=EXIT_OK, linger: float = 0.3) -> int:
    """Run the node built by ``make_node()`` until it finishes; return the exit code.

    The node signals the end of its work by setting ``node.exit_code`` (an int). A node
    that never does (field_world) runs until SIGINT/SIGTERM, and then the exit code is
    ``interrupted_code`` (:data:`SIGNAL_EXIT_CODES`: 130 for SIGINT, 143 for SIGTERM).
    An interrupted node with an ``interrupt(code)`` method gets that call (to keep what it
    has) instead of ``stop()``. After the end, the executor spins ``linger`` seconds more
    so that a final latched status and the last log lines go out."""
    import rclpy
    import rclpy.executors

    by_signal = interrupted_code == SIGNAL_EXIT_CODES
    received = _remember_signals() if by_signal else []

    def interrupted() -> int:
        if not by_signal:
            return interrupted_code
        return 128 + int(received[0]) if received else 128 + 2

    rclpy.init(args=args)
    node = None
    code = EXIT_FAILED
    watchdog = None
    finished = None
    try:
        node = make_node()
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not received and getattr(node, "exit_code", None) is None:
            if not _spin_once(executor, 0.1, received):
                break
        finished = getattr(node, "exit_code", None)
        if finished is not None:
            t_end = time.monotonic() + linger
            while rclpy.ok() and not received and time.monotonic() < t_end:
                if not _spin_once(executor, 0.05, received):
                    break
        code = finished if finished is not None else interrupted()
    except ValueError as exc:          # bad parameters or scenario: one line, no traceback
        print(f"{name}: {exc}", file=sys.stderr)
        code = EXIT_CONFIG
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        code = interrupted()
    finally:
        watchdog = exit_watchdog(code, name=name)
        if node is not None:
            if finished is None and code != EXIT_CONFIG and hasattr(node, "interrupt"):
                node.interrupt(code)
            elif hasattr(node, "stop"):
                node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
        watchdog.cancel()
    return code


def _spin_once(executor, timeout: float, received: list) -> bool:
    """One ``executor.spin_once``; False when the context was shut down under it.

    A SIGINT/SIGTERM arriving while ``spin_once`` is inside rcl (rclpy's handler shuts the
    context down from the signal) makes rcl raise ``RCLError`` ("the given context is not
    valid") instead of ``ExternalShutdownException``, depending on the exact instant. Either
    way the run was interrupted: that is reported as False, never as a traceback. An error
    while the context is still valid and no signal arrived is a real one and propagates."""
    import rclpy
    import rclpy.executors

    try:
        executor.spin_once(timeout_sec=timeout)
        return True
    except rclpy.executors.ExternalShutdownException:
        return False
    except Exception:
        if received or not rclpy.ok():
            return False
        raise


def exit_watchdog(code: int, seconds: float = 3.0, name: str = "node") -> threading.Timer:
    """Start a daemon timer that ends the process with ``code`` if tearing the node down
    (``destroy_node``, ``rclpy.try_shutdown``: DDS participant deletion) takes longer than
    ``seconds``. Rarely, under load, that teardown was seen to hang; a node that finished
    its work must still exit. The caller cancels the timer once the teardown is over."""

    def _force():
        sys.stderr.write(f"{name}: shutdown did not finish within {seconds:g} s; exiting with {code}\n")
        sys.stderr.flush()
        os._exit(code)

    timer = threading.Timer(seconds, _force)
    timer.daemon = True
    timer.start()
    return timer


def _descriptor(name, default, spec):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    d = ParameterDescriptor(name=name, type=types[type(default)], description=spec.description if spec else "",
                            read_only=bool(spec.read_only) if spec else True)
    if spec and spec.range is not None:
        lo, hi = spec.range
        if isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        elif isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    if spec and spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d


def declare_parameters(node, defaults: dict, specs: dict | None = None) -> dict:
    """Declare ``defaults`` (name -> default) on ``node``, each with a fixed type (the
    default's), a description, a range and ``read_only`` from ``specs`` (name ->
    :class:`ParamSpec`; a parameter without a spec is read-only with no description), and
    return the values.

    A set of the wrong type or out of range is refused by rclpy; an integer given for a
    float parameter (``-p wind_x:=1``) is taken as that float. A bad start-up value raises
    ``ValueError`` naming the parameter (the node exits 2)."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    overrides = getattr(node, "_parameter_overrides", {})
    out = {}
    for name, default in defaults.items():
        spec = (specs or {}).get(name)
        over = overrides.get(name)
        if over is not None and isinstance(default, float) and not isinstance(default, bool) \
                and over.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(over.value))
        try:
            node.declare_parameter(name, default, _descriptor(name, default, spec))
        except InvalidParameterTypeException:
            got = overrides[name].value if name in overrides else None
            kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}[type(default)]
            raise ValueError(f"{name}: expected {kind}, got {got!r}") from None
        except InvalidParameterValueException:
            lo, hi = spec.range if spec and spec.range else (None, None)
            got = overrides[name].value if name in overrides else None
            raise ValueError(f"{name}: {got!r} outside {lo}..{hi}") from None
        value = node.get_parameter(name).value
        reason = check_choice(name, value, specs)
        if reason:
            raise ValueError(reason)
        out[name] = value
    return out


class LayoutClient:
    """Get the field layout from ``field/get_layout`` once, event-driven.

    A timer (``poll`` s) only checks whether the service is ready and sends the request;
    the response is handled by the future's done callback, which calls
    ``on_layout(layout)`` (a :class:`field_world.layout.FieldLayout`) in the executor
    thread. A failed request is retried; an invalid layout or no layout by ``timeout``
    seconds calls ``on_failure(message)`` once."""

    def __init__(self, node, *, on_layout, on_failure, timeout: float, poll: float = 0.1):
        from bee_interfaces.srv import GetFieldLayout

        from .topics import LAYOUT_SERVICE

        self.node = node
        self.on_layout = on_layout
        self.on_failure = on_failure
        self.timeout = float(timeout)
        self.service = LAYOUT_SERVICE
        self._request = GetFieldLayout.Request()
        self._client = node.create_client(GetFieldLayout, LAYOUT_SERVICE)
        self._future = None
        self._done = False
        self._t0 = time.monotonic()
        self._timer = node.create_timer(poll, self._tick)

    def _tick(self):
        if self._done:
            return
        if time.monotonic() - self._t0 > self.timeout:
            self._finish()
            self.on_failure(f"no field layout from {self.service} within {self.timeout:g} s; is field_world_node "
                            f"running (same ROS_DOMAIN_ID)?")
            return
        if self._future is None and self._client.service_is_ready():
            self._future = self._client.call_async(self._request)
            self._future.add_done_callback(self._on_response)

    def _on_response(self, future):
        if self._done:
            return
        if future.exception() is not None:
            self.node.get_logger().warning(f"layout request failed ({future.exception()}); retrying")
            self._future = None
            return
        from .ros_convert import layout_from_msg

        self._finish()
        try:
            layout = layout_from_msg(future.result().layout)
        except ValueError as exc:
            self.on_failure(f"the field layout from {self.service} is invalid: {exc}")
            return
        self.on_layout(layout)

    def _finish(self):
        self._done = True
        self._timer.cancel()


class Diagnostics:
    """``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` every ``period`` s: one
    ``DiagnosticStatus`` named ``<node>: <what>``, from ``report()`` -> ``(level, message,
    {key: value})`` (level 0 OK, 1 WARN, 2 ERROR), hardware_id = the node's name."""

    def __init__(self, node, what: str, report, period: float = 1.0):
        from diagnostic_msgs.msg import DiagnosticArray

        from .topics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC

        self.node = node
        self.what = what
        self.report = report
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        self._timer = node.create_timer(period, self.publish)

    def publish(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message, values = self.report()
        st = DiagnosticStatus(level=bytes([int(level)]), name=f"{self.node.get_name()}: {self.what}",
                              message=str(message), hardware_id=self.node.get_name(),
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(msg)
