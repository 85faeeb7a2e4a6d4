"""Scenario files, the field layout and the parameter files (no ROS)."""

import copy

import numpy as np
import pytest
import yaml

from bee_agent.params import ParamsError, SortieParams, dump_params_file, load_params_file, params_from_mapping
from field_world.scenario import ScenarioError, builtin_scenarios, load_scenario, scenario_from_mapping


@pytest.fixture(scope="module")
def uniform_raw():
    return copy.deepcopy(load_scenario("uniform").raw)


def test_builtin_scenarios_present():
    assert {"uniform", "nonuniform", "wind"} <= set(builtin_scenarios())


def test_paper_geometry_counts():
    """Section V and the notes: 35 x 25 cells, M_F = 500 (250 per cultivar), M_H = 3."""
    layout = load_scenario("uniform").layout
    c = layout.counts()
    assert (c["nx"], c["ny"], c["M"], c["M_F"], c["M_H"], c["Q"]) == (35, 25, 875, 500, 3, 10)
    assert c["flower_cells_per_row"] == [50] * 10
    assert c["flower_cells_per_cultivar"] == {"1": 250, "2": 250}
    # row j spans x in [24 + 12(j-1), 32 + 12(j-1)]; row 10 ends at the domain edge
    np.testing.assert_allclose(layout.row_x_left, 24 + 12 * np.arange(10))
    assert layout.row_x_right[-1] == 140
    # hive x in [4, 8], y in [44, 56]: column 1, rows 11-13
    assert sorted(layout.hive_cells.tolist()) == [11 * 35 + 1, 12 * 35 + 1, 13 * 35 + 1]
    assert layout.initial_hive_population(1500)[layout.hive_cells].tolist() == [500, 500, 500]


def test_cell_index_convention():
    layout = load_scenario("uniform").layout
    assert layout.cell_index(0.1, 0.1) == 0                       # south-west
    assert layout.cell_index(139.9, 0.1) == 34                    # south-east
    assert layout.cell_index(0.1, 99.9) == 24 * 35                # north-west
    assert layout.cell_index(-0.1, 50) == -1 and layout.cell_index(70, 100.0) == -1
    xc, yc = layout.cell_centers()
    np.testing.assert_array_equal(layout.cell_index(xc, yc), np.arange(875))
    # cultivar alternation: odd rows cultivar 1
    for q in range(1, 11):
        assert set(layout.cultivar_of_cell[layout.row_of_cell == q]) == {1 if q % 2 else 2}


def test_scenario_specifics():
    non = load_scenario("nonuniform")
    t = non.layout.target_visits_per_cell
    assert set(t[non.layout.cultivar_of_cell == 1]) == {100} and set(t[non.layout.cultivar_of_cell == 2]) == {50}
    assert non.objective.metric == "f3" and not non.objective.shared_k_hov
    wind = load_scenario("wind")
    assert wind.wind == (1.0, -2.0) and wind.swarm.robots == 3000 and wind.objective.sorties == 5
    assert wind.objective.strategy == "closed" and wind.objective.metric == "f1"
    assert load_scenario("uniform").wind is None


def test_layout_roundtrip_dict():
    layout = load_scenario("nonuniform").layout
    from field_world.layout import FieldLayout

    assert FieldLayout.from_dict(layout.to_dict()).same_as(layout)


def _set(raw, path, value):
    node = raw
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value


_DELETE = object()

BAD_CASES = [
    ("field.cell_size", 3, "field.cell_size"),                   # does not divide 140 x 100
    ("field.cell_size", -4, "field.cell_size"),
    ("field.cell_size", float("nan"), "field.cell_size"),
    ("field.domain.width", "wide", "field.domain.width"),
    ("field.hive.center", [6], "field.hive.center"),
    ("field.hive.center", [500, 500], "field.hive"),             # outside the domain
    ("field.rows.count", 0, "field.rows.count"),
    ("field.rows.pitch", 4, "field.rows.pitch"),                 # narrower than a row
    ("field.rows.cultivars", [1, 2], "field.rows.cultivars"),
    ("field.rows.colour", "blue", "field.rows.colour"),          # unknown key
    ("field.rows.width", _DELETE, "field.rows.width"),           # missing key
    ("swarm.robots", 0, "swarm.robots"),
    ("swarm.robots", 12.5, "swarm.robots"),
    ("swarm.k_fly", 0, "swarm.k_fly"),
    ("swarm.dt", 0.07, "swarm.dt"),                              # does not divide t_s
    ("swarm.start", "everywhere", "swarm.start"),
    ("objective.metric", "f4", "objective.metric"),
    ("objective.sorties", -1, "objective.sorties"),
    ("objective.targets", {"uniform": 100, "per_row": [1] * 10}, "objective.targets"),
    ("objective.targets", {"per_cultivar": {1: 100}}, "objective.targets.per_cultivar"),
    ("objective.targets", {"per_row": [100] * 9}, "objective.targets.per_row"),
    ("objective.strategy", "sideways", "objective.strategy"),
    ("bounds.r_v", [1, 11], "bounds.r_v"),
    ("bounds.v", [5, 1], "bounds.v"),
    ("bounds.speed", [1, 2], "bounds.speed"),
    ("wind", [1], "wind"),
    ("wind", [1, float("inf")], "wind"),
    ("colour", "blue", "colour"),
]


@pytest.mark.parametrize("path,value,named", BAD_CASES, ids=[f"{p}=<deleted>" if v is _DELETE else f"{p}={v!r}" for p, v, _ in BAD_CASES])
def test_bad_scenario_names_the_key(uniform_raw, path, value, named):
    raw = copy.deepcopy(uniform_raw)
    _set(raw, path, value)
    with pytest.raises(ScenarioError) as err:
        scenario_from_mapping(raw)
    assert named in str(err.value)


def test_bad_scenario_file(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(str(p))
    with pytest.raises(ScenarioError, match="not a built-in scenario"):
        load_scenario("no-such-scenario")


def test_explicit_rows_form(uniform_raw):
    raw = copy.deepcopy(uniform_raw)
    raw["field"]["rows"] = [{"x": [24, 32], "cultivar": 1}, {"x": [36, 44], "y": [20, 80], "cultivar": 2}]
    raw["bounds"]["r_v"] = [1, 2]
    s = scenario_from_mapping(raw)
    assert s.layout.num_rows == 2
    assert (s.layout.row_of_cell == 2).sum() == 2 * 15         # 60 ft / 4 ft = 15 cells tall, 2 columns


def test_with_overrides_keeps_validation():
    s = load_scenario("wind").with_overrides(robots=300, wind=None, sortie_duration=30)
    assert s.swarm.robots == 300 and s.wind is None and s.swarm.sortie_duration == 30
    with pytest.raises(ScenarioError, match="swarm.robots"):
        load_scenario("wind").with_overrides(robots=0)


# ---- parameter files ---------------------------------------------------------------
def test_paper_tables_load():
    from pollinate.cli.common import resolve_params

    t2, t3, t4 = (resolve_params(f"paper-table-{k}") for k in (2, 3, 4))
    assert len(t2) == 3 and len(t3) == 3 and len(t4) == 5
    assert t2[0].speed == 6.03 and t2[0].switch_row == 3 and t2[0].num_rows == 1
    assert t3[1].hover_rate_per_row.tolist()[:2] == [0.45, 0.32] and t3[1].num_rows == 10
    assert t4[4].switch_row == 6 and t4[4].diffusion == 3.67
    bounds = load_scenario("uniform").bounds
    for p in t2 + t3 + t4:
        p.for_rows(10).check(num_rows=10, bounds=bounds, dt=0.05)


def test_params_roundtrip(tmp_path):
    ps = [SortieParams(5.0, 3.5, [0.5] * 10, -10.0, 50.0, 4),
          SortieParams(2.0, 4.0, np.linspace(0.1, 1.0, 10), -20.0, 10.0, 10)]
    path = tmp_path / "p.yaml"
    dump_params_file(str(path), ps, name="t")
    back = load_params_file(str(path))
    assert back[0].for_rows(10) == ps[0] and back[1] == ps[1]
    assert yaml.safe_load(path.read_text())["sorties"][0]["k_hov"] == 0.5


@pytest.mark.parametrize("entry,named", [
    ({"v": 5, "D": 3, "k_hov": 1, "x_B": 0, "y_B": 0}, "r_v"),
    ({"v": float("nan"), "D": 3, "k_hov": 1, "x_B": 0, "y_B": 0, "r_v": 2}, "v"),
    ({"v": 5, "D": -3, "k_hov": 1, "x_B": 0, "y_B": 0, "r_v": 2}, "D"),
    ({"v": 5, "D": 3, "k_hov": [1, "x"], "x_B": 0, "y_B": 0, "r_v": 2}, "k_hov"),
    ({"v": 5, "D": 3, "k_hov": 1, "x_B": 0, "y_B": 0, "r_v": 2.5}, "r_v"),
    ({"v": 5, "D": 3, "k_hov": 1, "x_B": 0, "y_B": 0, "r_v": 2, "w": 1}, "w"),
])
def test_bad_params_name_the_field(entry, named):
    with pytest.raises(ParamsError) as err:
        params_from_mapping({"sorties": [entry]})
    assert named in str(err.value)


def test_params_check_against_bounds_and_rows():
    bounds = load_scenario("uniform").bounds
    p = SortieParams(11.0, 3.0, [1.0] * 10, -10.0, 50.0, 3)
    with pytest.raises(ParamsError, match="^v:"):
        p.check(num_rows=10, bounds=bounds)
    with pytest.raises(ParamsError, match="k_hov"):
        SortieParams(5.0, 3.0, [1.0] * 9, -10.0, 50.0, 3).check(num_rows=10)
    with pytest.raises(ParamsError, match="r_v"):
        SortieParams(5.0, 3.0, [1.0] * 10, -10.0, 50.0, 11).check(num_rows=10)
    with pytest.raises(ParamsError, match="k_hov"):
        SortieParams(5.0, 3.0, [1.0] * 10, -10.0, 50.0, 3).check(num_rows=10, dt=2.0)


def test_velocity_field_eq1():
    from bee_agent.velocity import velocity_field

    x = np.array([10.0, 0.0, 30.0, 0.0])
    y = np.array([50.0, 60.0, 10.0, 50.0])
    vx, vy = velocity_field(x, y, speed=5.0, beacon_xy=(0.0, 50.0), switch_x=24.0)
    np.testing.assert_allclose(vx, [5.0, 0.0, 5.0, 0.0])       # radial east, radial north, east of x_rv, at beacon
    np.testing.assert_allclose(vy, [0.0, 5.0, 0.0, 0.0])
    np.testing.assert_allclose(np.hypot(*velocity_field(np.array([3.0]), np.array([4.0]), speed=2.0,
                                                        beacon_xy=(0.0, 0.0), switch_x=100.0)), [2.0])
    vx, vy = velocity_field(x, y, speed=5.0, beacon_xy=(0.0, 50.0), switch_x=24.0, wind=(1.0, -2.0))
    np.testing.assert_allclose(vx, [6.0, 1.0, 6.0, 1.0])
    np.testing.assert_allclose(vy, [-2.0, 3.0, -2.0, -2.0])
