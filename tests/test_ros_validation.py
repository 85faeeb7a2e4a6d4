"""Plain unit tests (no ROS graph) of the inbound validation used by the nodes:
hive_supervisor.uploads.UploadCollector and bee_agent.broadcast."""

import copy
import os
from dataclasses import replace

import numpy as np
import pytest

from bee_agent.params import SortieParams
from field_world.scenario import load_scenario
from bee_agent.shares import shard_share
from bee_agent.upload import Upload
from hive_supervisor.uploads import ACCEPTED, DUPLICATE, UploadCollector, UploadRejected
from bee_agent.broadcast import FLY, IGNORE, Broadcast, BroadcastRejected, BroadcastTracker, validate_broadcast

SMALL = os.path.join(os.path.dirname(__file__), "data", "ros_small.yaml")


@pytest.fixture(scope="module")
def layout():
    return load_scenario(SMALL).layout


def make_upload(layout, *, shard=0, shards=2, sortie=1, exp="exp", robots=300, visits=None, **kw):
    v = np.arange(layout.num_cells, dtype=float) if visits is None else visits
    up = Upload(experiment_id=exp, sortie_index=sortie, shard_index=shard, shard_count=shards,
                robots_flown=shard_share(robots, shard, shards), nx=layout.nx, ny=layout.ny,
                visits_per_cell=np.asarray(v, dtype=float), simulated_time=20.0, wall_time=0.1)
    return replace(up, **kw) if kw else up


def collector(layout, shards=2, robots=300):
    c = UploadCollector(experiment_id="exp", nx=layout.nx, ny=layout.ny, shard_count=shards, robot_count=robots)
    c.open_sortie(1)
    return c


# ---------------------------------------------------------------------------- uploads
def test_collect_two_shards_and_total(layout):
    c = collector(layout)
    assert c.missing_shards() == [0, 1] and not c.complete
    a = make_upload(layout, shard=1, visits=np.ones(layout.num_cells))
    b = make_upload(layout, shard=0, visits=2 * np.ones(layout.num_cells))
    assert c.offer(a) == ACCEPTED
    assert c.missing_shards() == [0]
    assert c.offer(b) == ACCEPTED
    assert c.complete
    np.testing.assert_array_equal(c.total(), 3 * np.ones(layout.num_cells))
    np.testing.assert_array_equal(c.close_sortie(), 3 * np.ones(layout.num_cells))


def _state(c):
    return (c.sortie_index, {j: dict(s.uploads) for j, s in c._sorties.items()}, c.missing_shards())


@pytest.mark.parametrize("field,change", [
    ("experiment_id", dict(experiment_id="other")),
    ("sortie_index", dict(sortie_index=2)),                  # not broadcast yet
    ("shard_count", dict(shard_count=3)),
    ("shard_index", dict(shard_index=5)),
    ("nx", dict(nx=99)),
    ("ny", dict(ny=1)),
    ("robots_flown", dict(robots_flown=1)),
    ("visits_per_cell", dict(visits_per_cell=np.ones(7))),
    ("visits_per_cell", "negative"),
    ("visits_per_cell", "nan"),
    ("visits_per_cell", "inf"),
])
def test_rejections_name_the_field_and_change_nothing(layout, field, change):
    c = collector(layout)
    c.offer(make_upload(layout, shard=1))
    before = _state(c)
    if change == "negative":
        v = np.zeros(layout.num_cells); v[3] = -1
        bad = make_upload(layout, visits=v)
    elif change in ("nan", "inf"):
        v = np.zeros(layout.num_cells); v[3] = np.nan if change == "nan" else np.inf
        bad = make_upload(layout, visits=v)
    else:
        bad = make_upload(layout, **change)
    with pytest.raises(UploadRejected) as ei:
        c.offer(bad)
    assert ei.value.field == field
    assert str(ei.value).startswith(field + ":")
    assert _state(c) == before
    assert c.rejected == 1


def test_duplicate_upload_is_idempotent(layout):
    c = collector(layout)
    up = make_upload(layout, shard=0)
    assert c.offer(up) == ACCEPTED
    before = _state(c)
    again = replace(up, wall_time=5.0, visits_per_cell=up.visits_per_cell.copy())   # timing may differ
    assert c.offer(again) == DUPLICATE
    assert _state(c) == before and c.duplicates == 1
    with pytest.raises(UploadRejected) as ei:      # same shard, different visits: refused
        c.offer(make_upload(layout, shard=0, visits=np.zeros(layout.num_cells)))
    assert ei.value.field == "shard_index"
    assert _state(c) == before


def test_stale_sortie(layout):
    c = collector(layout, shards=1)
    first = make_upload(layout, shards=1)
    c.offer(first)
    c.close_sortie()
    c.open_sortie(2)
    # a late identical re-delivery of sortie 1 is harmless ...
    assert c.offer(first) == DUPLICATE
    # ... a different upload for a closed sortie is stale
    with pytest.raises(UploadRejected) as ei:
        c.offer(make_upload(layout, shards=1, visits=np.zeros(layout.num_cells)))
    assert ei.value.field == "sortie_index" and "stale" in ei.value.reason
    with pytest.raises(ValueError):
        c.open_sortie(2)
    assert c.missing_shards() == [0]


def test_total_needs_all_shards(layout):
    c = collector(layout)
    c.offer(make_upload(layout, shard=0))
    with pytest.raises(RuntimeError, match=r"\[1\]"):
        c.total()


def test_upload_before_any_sortie_rejected(layout):
    c = UploadCollector(experiment_id="exp", nx=layout.nx, ny=layout.ny, shard_count=1)
    with pytest.raises(UploadRejected) as ei:
        c.offer(make_upload(layout, shards=1))
    assert ei.value.field == "sortie_index"


# ---------------------------------------------------------------------------- broadcasts
def make_broadcast(layout, **kw):
    q = layout.num_rows
    p = SortieParams(5.0, 3.0, [0.8] * q, -10.0, 20.0, 2)
    b = Broadcast.from_params(p, experiment_id="exp", sortie_index=1, sortie_count=2, robot_count=300,
                              shard_count=2, sortie_duration=20.0, time_step=0.05, k_fly=0.2, seed=7)
    return replace(b, **kw) if kw else b


def test_valid_broadcast(layout):
    p = validate_broadcast(make_broadcast(layout), layout, shard_index=1, shard_count=2)
    assert p.switch_row == 2 and p.hover_rate_per_row.size == layout.num_rows


@pytest.mark.parametrize("field,change", [
    ("hover_rate_per_row", dict(hover_rate_per_row=np.ones(7) * 0.5)),
    ("hover_rate_per_row", dict(hover_rate_per_row=np.array([0.5, np.nan, 0.5]))),
    ("hover_rate_per_row", dict(hover_rate_per_row=np.array([0.5, -0.1, 0.5]))),
    ("hover_rate_per_row", dict(hover_rate_per_row=np.array([0.5, 30.0, 0.5]))),   # k_hov*dt > 1
    ("switch_row", dict(switch_row=0)),
    ("switch_row", dict(switch_row=4)),
    ("speed", dict(speed=-1.0)),
    ("speed", dict(speed=float("nan"))),
    ("diffusion", dict(diffusion=-0.5)),
    ("beacon_x", dict(beacon_x=float("inf"))),
    ("beacon_y", dict(beacon_y=float("nan"))),
    ("robot_count", dict(robot_count=0)),
    ("time_step", dict(time_step=0.0)),
    ("time_step", dict(time_step=float("nan"))),
    ("sortie_duration", dict(sortie_duration=0.0)),
    ("sortie_duration", dict(sortie_duration=20.02)),
    ("k_fly", dict(k_fly=0.0)),
    ("k_fly", dict(k_fly=50.0)),
    ("sortie_index", dict(sortie_index=0)),
    ("sortie_index", dict(sortie_index=3)),
    ("sortie_count", dict(sortie_count=0)),
    ("shard_count", dict(shard_count=3)),
    ("experiment_id", dict(experiment_id="")),
])
def test_broadcast_rejections(layout, field, change):
    with pytest.raises(BroadcastRejected) as ei:
        validate_broadcast(make_broadcast(layout, **change), layout, shard_index=1, shard_count=2)
    assert ei.value.field == field


def test_tracker_follows_one_experiment_in_order(layout):
    t = BroadcastTracker(layout, shard_index=0, shard_count=2)
    b1 = make_broadcast(layout)
    verdict, params = t.decide(b1)
    assert verdict == FLY and isinstance(params, SortieParams)
    # the same broadcast again (latched copy, redelivery): ignored, state unchanged
    state = copy.copy(t.__dict__)
    assert t.decide(make_broadcast(layout))[0] == IGNORE
    assert t.decide(make_broadcast(layout, speed=2.0))[0] == IGNORE     # duplicate index, other params
    assert t.__dict__ == state
    # another experiment: unknown id, rejected
    with pytest.raises(BroadcastRejected) as ei:
        t.decide(make_broadcast(layout, experiment_id="other", sortie_index=2))
    assert ei.value.field == "experiment_id"
    assert t.__dict__ == state
    assert t.decide(make_broadcast(layout, sortie_index=2))[0] == FLY
    assert t.decide(make_broadcast(layout, sortie_index=1))[0] == IGNORE   # stale
    assert t.last_sortie == 2


def test_tracker_bound_experiment(layout):
    t = BroadcastTracker(layout, shard_index=0, shard_count=2, experiment_id="mine")
    with pytest.raises(BroadcastRejected) as ei:
        t.decide(make_broadcast(layout))
    assert ei.value.field == "experiment_id" and t.last_sortie == 0
    assert t.decide(make_broadcast(layout, experiment_id="mine"))[0] == FLY


def test_occupancy_values(layout):
    from field_world.ros_convert import occupancy_values
    occ = occupancy_values(layout)
    assert occ.dtype == np.int8 and occ.shape == (layout.num_cells,)
    assert set(np.unique(occ)) == {0, 50, 75, 100}
    assert np.all(occ[layout.hive_cells] == 100)
    assert np.all(occ[layout.flower_cells_of_cultivar(1)] == 50)
    assert np.all(occ[layout.flower_cells_of_cultivar(2)] == 75)
