"""swarm_sim and field_world as managed (lifecycle) nodes (issue 11, item 5), over a real rclpy graph: with
autostart false it waits unconfigured; configure asks for the layout, activate flies; a
deactivated shard holds a broadcast (no state change) and flies it when activated again."""

import numpy as np
import pytest

from conftest import SMALL, spin_until

pytestmark = pytest.mark.ros


def test_a_deactivated_shard_holds_the_broadcast_until_activated(ros_context):
    import rclpy
    import rclpy.executors
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from bee_agent.broadcast import Broadcast
    from bee_agent.params import SortieParams
    from field_world.node import FieldWorldNode
    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from hive_supervisor.ros_convert import broadcast_to_msg
    from swarm_sim.node import SwarmSimNode

    field = FieldWorldNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)])
    swarm = SwarmSimNode(context=ros_context, node_name="swarm_sim_lc",
                         parameter_overrides=[Parameter("autostart", value=False)])
    probe = rclpy.create_node("probe", context=ros_context)
    uploads = []
    pub = probe.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    probe.create_subscription(VisitUpload, UPLOAD_TOPIC, uploads.append, UPLOAD_QOS)
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    for n in (field, swarm, probe):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: False, 0.5)
        assert swarm.layout_client is None and swarm.shard is None     # unconfigured: asks for nothing
        assert swarm.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: swarm.shard is not None, 15) and not swarm.active
        p = SortieParams(5.0, 3.0, [0.5] * 3, -10.0, 20.0, 2)
        b = Broadcast.from_params(p, experiment_id="lc", sortie_index=1, sortie_count=1, robot_count=100,
                                  shard_count=1, sortie_duration=5.0, time_step=0.05, k_fly=0.2, seed=1)
        pub.publish(broadcast_to_msg(b))
        assert spin_until(ex, lambda: swarm._held is not None, 10)
        spin_until(ex, lambda: False, 0.5)
        assert not uploads and swarm.shard.tracker.last_sortie == 0    # held: nothing flown, no state change
        swarm.trigger_activate()
        assert spin_until(ex, lambda: len(uploads) == 1, 30) and uploads[0].sortie_index == 1
        assert swarm.trigger_deactivate() == TransitionCallbackReturn.SUCCESS and not swarm.active
        assert np.asarray(uploads[0].visits_per_cell).sum() > 0
    finally:
        for n in (field, swarm, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)


def test_field_world_serves_only_while_active(ros_context):
    """field_world with autostart false: no latched layout, no service, a shard waits; configure +
    activate: the shard gets the layout; deactivate withdraws the service (a second shard times out)."""
    import rclpy
    import rclpy.executors
    from bee_interfaces.msg import FieldLayout
    from lifecycle_msgs.msg import State
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from field_world.node import FieldWorldNode
    from field_world.topics import LATCHED_QOS, LAYOUT_SERVICE, LAYOUT_TOPIC
    from swarm_sim.node import SwarmSimNode

    field = FieldWorldNode(context=ros_context, node_name="field_lc", parameter_overrides=[
        Parameter("scenario", value=SMALL), Parameter("autostart", value=False)])
    swarm = SwarmSimNode(context=ros_context, node_name="swarm_sim_field_lc")
    probe = rclpy.create_node("probe_field_lc", context=ros_context)
    layouts = []
    probe.create_subscription(FieldLayout, LAYOUT_TOPIC, layouts.append, LATCHED_QOS)
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    nodes = [field, swarm, probe]
    for n in nodes:
        ex.add_node(n)
    try:
        spin_until(ex, lambda: False, 1.0)
        assert field._state_machine.current_state[0] == State.PRIMARY_STATE_UNCONFIGURED
        assert not layouts and swarm.shard is None and field.requests_served == 0
        assert "/" + LAYOUT_SERVICE not in [name for name, _ in probe.get_service_names_and_types_by_node("field_lc", "/")]
        assert field.trigger_configure() == TransitionCallbackReturn.SUCCESS
        spin_until(ex, lambda: False, 0.5)
        assert not layouts and swarm.shard is None                     # inactive: still nothing served
        assert field.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: swarm.shard is not None and layouts, 20)
        assert swarm.shard.layout.num_cells == field.layout.num_cells and field.requests_served == 1
        assert "/" + LAYOUT_SERVICE in [name for name, _ in probe.get_service_names_and_types_by_node("field_lc", "/")]
        assert field.trigger_deactivate() == TransitionCallbackReturn.SUCCESS and field.service is None
        late = SwarmSimNode(context=ros_context, node_name="swarm_sim_field_lc_late",
                            parameter_overrides=[Parameter("layout_timeout", value=1.5)])
        nodes.append(late)
        ex.add_node(late)
        assert spin_until(ex, lambda: late.exit_code is not None, 10) and late.shard is None
        assert field.requests_served == 1
    finally:
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)
