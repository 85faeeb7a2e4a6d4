"""Node parameters as ROS users expect (issue 11, item 4), over a real rclpy graph: every
parameter typed and described, a set of the wrong type, out of range or of a read-only
parameter refused (and the value unchanged), an integer for a float parameter taken as that
float, a bad start-up value a ValueError naming it, and a shard's new wind flown from the
next sortie."""

import numpy as np
import pytest

from conftest import SMALL, spin_until

pytestmark = pytest.mark.ros


def _swarm(ctx, **params):
    from rclpy.parameter import Parameter

    from swarm_sim.node import SwarmSimNode

    return SwarmSimNode(context=ctx, node_name="swarm_sim_p", parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


def test_every_parameter_has_a_type_and_a_description(ros_context):
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter

    from field_world.node import FieldWorldNode
    from hive_supervisor.node import DEFAULTS as HIVE, HiveSupervisorNode
    from swarm_sim.node import DEFAULTS as SWARM

    nodes = [(FieldWorldNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)]),
              {"scenario": "", "frame_id": ""}),
             (_swarm(ros_context), SWARM),
             (HiveSupervisorNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)]), HIVE)]
    try:
        for node, defaults in nodes:
            descs = node.describe_parameters(list(defaults))
            for name, d in zip(defaults, descs):
                assert d.type != ParameterType.PARAMETER_NOT_SET and not d.dynamic_typing, name
                assert d.description, f"{node.get_name()}.{name} has no description"
            ranged = [d.name for d in descs if d.floating_point_range or d.integer_range]
            assert node.get_name() == "field_world_node" or ranged
    finally:
        for node, _ in nodes:
            node.destroy_node()


def test_wrong_type_out_of_range_and_read_only_sets_are_refused(ros_context):
    from rclpy.parameter import Parameter

    node = _swarm(ros_context, wind_x=1)          # an integer for a float: taken as 1.0
    try:
        assert node.get_parameter("wind_x").value == 1.0 and node.wind == (1.0, -2.0)
        for p in (Parameter("wind_x", value="banana"), Parameter("wind_x", value=5000.0),
                  Parameter("shard_count", value=3), Parameter("backend", value="numpy")):
            res = node.set_parameters([p])[0]
            assert not res.successful and res.reason, p.name
        assert node.get_parameter("wind_x").value == 1.0 and node.wind == (1.0, -2.0)
        assert node.get_parameter("shard_count").value == 1
    finally:
        node.destroy_node()


@pytest.mark.parametrize("params,named", [({"wind_x": "east"}, "wind_x"), ({"shard_count": 0}, "shard_count"),
                                          ({"backend": "cuda"}, "backend"), ({"layout_timeout": -1.0}, "layout_timeout")])
def test_bad_start_up_values_name_the_parameter(ros_context, params, named):
    with pytest.raises(ValueError, match=f"^{named}: "):
        _swarm(ros_context, **params)


def test_a_new_wind_flies_from_the_next_sortie(ros_context):
    import rclpy
    import rclpy.executors
    from bee_interfaces.msg import SortieBroadcast, VisitUpload
    from rclpy.parameter import Parameter

    from bee_agent.broadcast import Broadcast
    from bee_agent.params import SortieParams
    from field_world.node import FieldWorldNode
    from field_world.scenario import load_scenario
    from field_world.topics import BROADCAST_QOS, SORTIE_TOPIC, UPLOAD_QOS, UPLOAD_TOPIC
    from hive_supervisor.ros_convert import broadcast_to_msg
    from swarm_sim.micro import MicroModel

    field = FieldWorldNode(context=ros_context, parameter_overrides=[Parameter("scenario", value=SMALL)])
    swarm = _swarm(ros_context, wind_x=1.0, wind_y=-2.0)
    probe = rclpy.create_node("probe", context=ros_context)
    uploads = []
    pub = probe.create_publisher(SortieBroadcast, SORTIE_TOPIC, BROADCAST_QOS)
    probe.create_subscription(VisitUpload, UPLOAD_TOPIC, uploads.append, UPLOAD_QOS)
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    for n in (field, swarm, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: swarm.shard is not None, 15)
        p = SortieParams(5.0, 3.0, [0.5] * 3, -10.0, 20.0, 2)
        sc = load_scenario(SMALL)

        def send(j):
            b = Broadcast.from_params(p, experiment_id="wind-change", sortie_index=j, sortie_count=2,
                                      robot_count=200, shard_count=1, sortie_duration=10.0, time_step=0.05,
                                      k_fly=0.2, seed=4)
            pub.publish(broadcast_to_msg(b))

        send(1)
        assert spin_until(ex, lambda: len(uploads) == 1, 30)
        assert swarm.set_parameters([Parameter("wind_x", value=-3.0)])[0].successful
        send(2)
        assert spin_until(ex, lambda: len(uploads) == 2, 30)
        for msg, wind in zip(uploads, [(1.0, -2.0), (-3.0, -2.0)]):
            model = MicroModel(sc.layout, k_fly=0.2, sortie_duration=10.0, dt=0.05, wind=wind)
            expect = model.run_sortie(p, 200, seed=4, sortie_index=msg.sortie_index, shard_index=0, shard_count=1)
            np.testing.assert_array_equal(np.asarray(msg.visits_per_cell), expect)
    finally:
        for n in (field, swarm, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)
