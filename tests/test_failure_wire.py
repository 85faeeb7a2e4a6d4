"""Failures and batteries over the wire (issue 12): the hive's broadcast carries the scenario's
failure rate and battery (SI: return speed in m/s, converted once in bee_agent.wire), the shard
flies them, bad values are refused naming the field and changing nothing, the upload carries
robots_landed (robots back, not failed; final=True, batch_index=0), the hive refuses
robots_landed > robots_flown; the planner's battery fallback is stated."""
import os
from dataclasses import replace

import numpy as np
import pytest

from bee_agent.broadcast import BATTERY_FIELDS, Broadcast, BroadcastRejected
from bee_agent.params import SortieParams
from bee_agent.shares import shard_share
from bee_agent.upload import Upload
from bee_agent.wire import broadcast_to_wire, roundtrip_broadcast
from field_world.scenario import load_scenario, scenario_from_mapping
from field_world.units import M_PER_FT, roundtrip_layout
from hive_supervisor.uploads import UploadCollector, UploadRejected
from swarm_sim.micro import MicroModel
from swarm_sim.shard import Shard

SMALL = os.path.join(os.path.dirname(__file__), "data", "ros_small.yaml")
BATTERY = load_scenario("battery").swarm.battery
SHORT = replace(BATTERY, capacity_mean=12.0, capacity_sd=3.0, capacity_min=5.0)   # within a 20 s sortie


@pytest.fixture(scope="module")
def layout():
    return load_scenario(SMALL).layout


def make_broadcast(layout, *, failure_rate=0.0, battery=None, **kw):
    p = SortieParams(5.0, 3.0, [0.8] * layout.num_rows, -10.0, 20.0, 2)
    b = Broadcast.from_params(p, experiment_id="exp", sortie_index=1, sortie_count=2, robot_count=300,
                              shard_count=2, sortie_duration=20.0, time_step=0.05, k_fly=0.2, seed=7,
                              failure_rate=failure_rate, battery=battery)
    return replace(b, **kw) if kw else b


def test_wire_form_and_message_carry_failures_and_battery_in_si(layout):
    from hive_supervisor.ros_convert import broadcast_to_msg
    from swarm_sim.ros_convert import broadcast_from_msg

    b = make_broadcast(layout, failure_rate=1 / 600, battery=BATTERY)
    w = broadcast_to_wire(b)
    assert w.battery_return_speed == BATTERY.return_speed * M_PER_FT       # ft/s -> m/s, once
    for name in ("failure_rate", "battery_capacity_mean", "battery_capacity_sd", "battery_capacity_min",
                 "battery_drain_flying", "battery_drain_hovering", "battery_margin"):
        assert getattr(w, name) == getattr(b, name)                         # s, 1/s, s/s: unchanged
    msg = broadcast_to_msg(b)
    assert msg.battery is True and msg.failure_rate == 1 / 600 and msg.upload_period == 0.0
    assert msg.battery_return_speed == BATTERY.return_speed * M_PER_FT and msg.battery_capacity_mean == 120.0
    got = broadcast_from_msg(msg)
    assert got.same_content(roundtrip_broadcast(b))
    assert got.battery_spec().capacity_sd == 30.0
    assert abs(got.battery_spec().return_speed - BATTERY.return_speed) <= 2 * np.spacing(BATTERY.return_speed)
    # features off: the message is today's (zeros, false) and the shard reads no battery
    off = broadcast_to_msg(make_broadcast(layout))
    assert off.failure_rate == 0.0 and off.battery is False
    assert all(getattr(off, name) == 0.0 for name in BATTERY_FIELDS)
    assert broadcast_from_msg(off).battery_spec() is None


@pytest.mark.parametrize("field,change", [
    ("failure_rate", dict(failure_rate=float("nan"))),
    ("failure_rate", dict(failure_rate=-0.01)),
    ("failure_rate", dict(failure_rate=30.0)),                       # lambda dt > 1
    ("battery_capacity_mean", dict(battery_capacity_mean=float("nan"))),
    ("battery_capacity_mean", dict(battery_capacity_mean=0.0)),
    ("battery_capacity_sd", dict(battery_capacity_sd=-1.0)),
    ("battery_capacity_min", dict(battery_capacity_min=500.0)),      # above the mean
    ("battery_drain_flying", dict(battery_drain_flying=0.0)),
    ("battery_drain_hovering", dict(battery_drain_hovering=float("inf"))),
    ("battery_return_speed", dict(battery_return_speed=-2.0)),
    ("battery_margin", dict(battery_margin=-5.0)),
    ("battery_capacity_mean", dict(battery=False)),                  # values while the battery is off
    ("upload_period", dict(upload_period=float("nan"))),
])
def test_bad_values_refused_naming_the_field_and_changing_nothing(layout, field, change):
    shard = Shard(layout, shard_index=1, shard_count=2, backend="numpy")
    b = replace(make_broadcast(layout, failure_rate=1 / 600, battery=BATTERY), **change)
    with pytest.raises(BroadcastRejected) as ei:
        shard.decide(b)
    assert ei.value.field == field and str(ei.value).startswith(field + ":")
    assert shard.tracker.last_sortie == 0 and shard.tracker.last is None and shard.tracker.experiment_id == ""
    verdict, _ = shard.decide(make_broadcast(layout, failure_rate=1 / 600, battery=BATTERY))
    assert verdict == "fly"


def test_numba_shard_refuses_a_battery_broadcast(layout):
    shard = Shard(layout, shard_index=0, shard_count=2, backend="numba")
    with pytest.raises(BroadcastRejected) as ei:
        shard.decide(make_broadcast(layout, battery=BATTERY))
    assert ei.value.field == "battery" and shard.tracker.last_sortie == 0


@pytest.mark.parametrize("lam,battery", [(0.02, None), (0.02, SHORT), (0.0, SHORT)])
def test_shard_flies_the_broadcast_failures_and_battery(layout, lam, battery):
    """The upload is the micro model's run with the broadcast's rate and battery (as received:
    the SI round trip): what the robots that did not fail recorded (a failed robot's visits
    happened but never reach the hive); robots_landed = robots that did not fail."""
    lay = roundtrip_layout(layout)
    shard = Shard(lay, shard_index=1, shard_count=2, wind=(1.0, -2.0))
    b = roundtrip_broadcast(make_broadcast(layout, failure_rate=lam, battery=battery))
    verdict, params = shard.decide(b)
    up = shard.fly(b, params)
    model = MicroModel(lay, k_fly=0.2, sortie_duration=20.0, dt=0.05, wind=(1.0, -2.0), failure_rate=lam,
                       battery=b.battery_spec())
    r = model.simulate(params, 300, seed=7, sortie_index=1, shard_index=1, shard_count=2)
    np.testing.assert_array_equal(up.visits_per_cell, r.recorded_visits)
    if lam > 0:
        assert r.recorded_visits.sum() < r.visits.sum()       # the failed robots' visits stay behind
    assert up.robots_flown == shard_share(300, 1, 2) == r.n_robots
    assert up.robots_landed == r.n_robots - r.n_failed
    assert up.final is True and up.batch_index == 0
    if lam > 0:
        assert 0 < up.robots_landed < up.robots_flown
    else:
        assert up.robots_landed == up.robots_flown
        assert r.n_landed > 0                      # (batteries: robots came home early)


def test_features_off_the_shard_upload_is_todays(layout):
    lay = roundtrip_layout(layout)
    shard = Shard(lay, shard_index=0, shard_count=2, wind=(1.0, -2.0))
    b = roundtrip_broadcast(make_broadcast(layout))
    _, params = shard.decide(b)
    up = shard.fly(b, params)
    model = MicroModel(lay, k_fly=0.2, sortie_duration=20.0, dt=0.05, wind=(1.0, -2.0))
    np.testing.assert_array_equal(up.visits_per_cell, model.run_sortie(params, 300, seed=7, sortie_index=1,
                                                                       shard_index=0, shard_count=2))
    assert up.robots_landed == up.robots_flown


def test_upload_message_carries_robots_landed_and_hive_checks_it(layout):
    from hive_supervisor.ros_convert import upload_from_msg
    from swarm_sim.ros_convert import upload_to_msg

    up = Upload(experiment_id="exp", sortie_index=1, shard_index=0, shard_count=2, robots_flown=150,
                nx=layout.nx, ny=layout.ny, visits_per_cell=np.ones(layout.num_cells), robots_landed=140)
    msg = upload_to_msg(up)
    assert (msg.robots_landed, msg.batch_index, msg.final) == (140, 0, True)
    back = upload_from_msg(msg)
    assert back.same_content(up) and back.robots_landed == 140
    c = UploadCollector(experiment_id="exp", nx=layout.nx, ny=layout.ny, shard_count=2, robot_count=300)
    c.open_sortie(1)
    with pytest.raises(UploadRejected) as ei:
        c.offer(replace(up, robots_landed=151))
    assert ei.value.field == "robots_landed" and c.uploads() == {}
    assert c.offer(up) == "accepted" and c.uploads()[0].robots_landed == 140


def test_engine_broadcasts_the_scenario_rate_and_battery_and_records_returns():
    import yaml

    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import InProcessSwarm
    from hive_supervisor.experiment import Experiment

    raw = yaml.safe_load(open(SMALL))
    raw["swarm"]["failure_rate"] = 0.01
    raw["swarm"]["battery"] = {"capacity": {"mean": 15, "sd": 3, "min": 5}, "drain": {"flying": 1.0, "hovering": 0.5},
                               "return_speed": 5, "margin": 2}
    raw["objective"]["sorties"] = 1
    sc = scenario_from_mapping(raw)
    sent = []

    class Recording(InProcessSwarm):
        def send_broadcast(self, broadcast):
            sent.append(broadcast)
            super().send_broadcast(broadcast)

    st = build_strategy(sc, strategy="closed", budget=4, seed=1)
    swarm = Recording(sc, 2)
    eng = Experiment(sc, st, experiment_id="e", shard_count=2, seed=1, sortie_timeout=None)
    swarm.attach(eng)
    assert eng.run() == 0
    assert sent[0].failure_rate == 0.01 and sent[0].battery and sent[0].battery_capacity_mean == 15.0
    rec = st.records[0]
    assert rec.robots_flown == 300 and 0 < rec.robots_returned < 300
    assert st.records[0].extra["battery"].startswith("not modelled by the planner")


def test_estimate_failures_option_checked_everywhere(capsys, tmp_path):
    import yaml

    from field_world.scenario import ScenarioError
    from hive_supervisor.planning import build_strategy, strategy_from_settings
    from pollinate.cli import main

    raw = yaml.safe_load(open(SMALL))
    raw["objective"]["estimate_failures"] = "yes"
    with pytest.raises(ScenarioError, match=r"^objective\.estimate_failures: expected true or false"):
        scenario_from_mapping(raw)
    raw["objective"]["estimate_failures"] = True
    sc = scenario_from_mapping(raw)
    assert sc.objective.estimate_failures is True
    assert build_strategy(sc, strategy="closed", budget=4).failure_estimator is not None     # the scenario's key
    assert build_strategy(sc, strategy="closed", budget=4, estimate_failures=False).failure_estimator is None
    with pytest.raises(ValueError, match="^estimate_failures: only meaningful with the closed-loop strategy"):
        build_strategy(sc, strategy="open", budget=4)
    plain = load_scenario(SMALL)
    cfg = {"strategy": "closed", "optimizer": "", "seed": 0, "estimate_failures": True}
    st = strategy_from_settings(plain, cfg, budget=4)                                        # the hive parameter
    assert st.failure_estimator is not None and st.settings["estimate_failures"] is True
    assert strategy_from_settings(plain, dict(cfg, estimate_failures=False), budget=4).failure_estimator is None
    assert main(["optimize", "--scenario", SMALL, "--strategy", "open", "--estimate-failures", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--estimate-failures" in err[0]
