"""field_world.ros_runtime over a real rclpy context: what the one ``main()`` of every node does
when the context goes away under ``spin_once``.

CI once saw the hive exit 1 with a traceback instead of 143 after a SIGTERM: rclpy's signal
handler shut the context down while ``spin_once`` was inside rcl, and rcl raised ``RCLError``
("the given context is not valid") rather than ``ExternalShutdownException``. ``_spin_once``
turns both into "interrupted" -- and only then: a callback's own error still propagates."""
import signal

import pytest

pytestmark = pytest.mark.ros


def test_spin_once_reports_a_shut_down_context_as_an_interrupt_and_keeps_real_errors(ros_domain_id):
    import rclpy
    import rclpy.executors

    from field_world.ros_runtime import _spin_once

    rclpy.init(domain_id=ros_domain_id)
    try:
        node = rclpy.create_node("spin_once_probe")
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        assert _spin_once(executor, 0.01, []) is True

        def boom():
            raise ZeroDivisionError("a callback's own error")

        timer = node.create_timer(0.001, boom)
        with pytest.raises(ZeroDivisionError):
            for _ in range(200):        # the timer fires within a few spins
                _spin_once(executor, 0.05, [])
        timer.cancel()

        rclpy.shutdown()                # what rclpy's SIGTERM handler does
        assert not rclpy.ok()
        assert _spin_once(executor, 0.05, [signal.SIGTERM]) is False
        assert _spin_once(executor, 0.05, []) is False    # context gone: an interrupt even before the note
    finally:
        rclpy.try_shutdown()
