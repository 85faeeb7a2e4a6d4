"""SI units on the wire (REP 103, issue 11 item 5), converted once (field_world.units): the
messages carry m, m/s, m^2/s; a receiver gets back the round-tripped feet, which the
in-process transport applies too (so both transports fly bit-identical parameters)."""

import numpy as np
import pytest

from bee_agent.broadcast import Broadcast
from bee_agent.params import SortieParams
from bee_agent.wire import broadcast_from_wire, broadcast_to_wire, roundtrip_broadcast
from field_world.units import M_PER_FT, ft_to_m, m_to_ft, roundtrip_layout


def _broadcast(v=7.552077825512872, d=4.363000231061431, xb=-24.368935522343488, yb=1.4896170382025957):
    p = SortieParams(v, d, [1.2148193886868723] * 3, xb, yb, 1)
    return Broadcast.from_params(p, experiment_id="e", sortie_index=1, sortie_count=2, robot_count=300,
                                 shard_count=2, sortie_duration=20.0, time_step=0.05, k_fly=0.2, seed=3)


def test_broadcast_wire_form_is_si():
    b = _broadcast()
    w = broadcast_to_wire(b)
    assert w.speed == pytest.approx(b.speed * 0.3048, rel=1e-15)
    assert w.diffusion == pytest.approx(b.diffusion * 0.3048 ** 2, rel=1e-15)
    assert (w.beacon_x, w.beacon_y) == pytest.approx((b.beacon_x * 0.3048, b.beacon_y * 0.3048), rel=1e-15)
    # times (s) and rates (1/s) are the same in both unit systems
    assert (w.sortie_duration, w.time_step, w.k_fly) == (b.sortie_duration, b.time_step, b.k_fly)
    np.testing.assert_array_equal(w.hover_rate_per_row, b.hover_rate_per_row)
    back = broadcast_from_wire(w)
    assert back.speed == pytest.approx(b.speed, rel=1e-15) and back.same_content(roundtrip_broadcast(b))


def test_roundtrip_is_not_always_exact_which_is_why_both_transports_apply_it():
    rng = np.random.default_rng(0)
    x = rng.uniform(-100, 100, 10_000)
    moved = np.count_nonzero(m_to_ft(ft_to_m(x)) != x)
    assert 0 < moved < x.size            # some values move by an ulp, most do not
    assert np.all(np.abs(m_to_ft(ft_to_m(x)) - x) <= 2 * np.spacing(np.abs(x)))


def test_broadcast_message_is_si_and_the_shard_reads_the_roundtrip():
    from hive_supervisor.ros_convert import broadcast_to_msg
    from swarm_sim.ros_convert import broadcast_from_msg

    b = _broadcast()
    msg = broadcast_to_msg(b)
    assert msg.speed == b.speed * M_PER_FT and msg.beacon_x == b.beacon_x * M_PER_FT
    assert msg.header.frame_id == "field"
    assert broadcast_from_msg(msg).same_content(roundtrip_broadcast(b))


def test_layout_message_is_metres_and_roundtrip_matches(uniform):
    from field_world.ros_convert import layout_from_msg, layout_to_msg, occupancy_grid_msg

    lay = uniform.layout
    msg = layout_to_msg(lay)
    assert msg.cell_size == pytest.approx(4 * 0.3048) and msg.hive_x_max == pytest.approx(lay.hive.x_max * 0.3048)
    assert layout_from_msg(msg).same_as(roundtrip_layout(lay))
    occ = occupancy_grid_msg(lay)
    assert occ.info.resolution == pytest.approx(1.2192) and occ.header.frame_id == "field"
    assert occ.info.width * occ.info.resolution == pytest.approx(140 * 0.3048)
