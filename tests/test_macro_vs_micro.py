"""The macro-continuous model against the micro-continuous model, at two cell sizes.

The macro model is a finite-volume discretisation (cell side l) of the Fokker-Planck
equation whose sample paths the micro model simulates (eq. 2), so the discrepancy
between the macro visit map and the micro mean must shrink as l does. The paper's
field has every edge on a 2 ft grid (hive 4 x 12 ft at (6, 50), rows 8 ft wide at a
12 ft pitch from x = 24), so l = 4 ft (the paper's) and l = 2 ft describe the same
flowers; the l = 2 maps are summed into 4 ft cells before comparison. The micro model
is grid-free apart from which positions are flowers, so with the same seed its l = 2
map summed into 4 ft cells is the l = 4 map exactly: only the macro model changes.

The micro mean carries sampling noise; it is measured here by the split-half
difference of the runs and must stay well below the discrepancy being compared,
otherwise the test would say nothing about discretisation. Seeds are fixed, so the
test is deterministic.
"""

import copy
import os

import numpy as np
import pytest

pytestmark = pytest.mark.system

from bee_agent.params import load_params_file
from field_world.scenario import load_scenario, scenario_from_mapping
from hive_supervisor.macro import MacroModel
from swarm_sim.micro import MicroModel

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
TABLE2 = load_params_file(os.path.join(PARAMS_DIR, "paper-table-2.yaml"))
N_ROBOTS = 1500
RUNS = 20
COARSE_L = 4.0


def scenario_at(cell_size):
    raw = copy.deepcopy(load_scenario("uniform").raw)
    raw["field"]["cell_size"] = cell_size
    return scenario_from_mapping(raw)


def to_coarse(visits, layout):
    """Sum a visit map of ``layout`` into COARSE_L cells (row-major, south-west first)."""
    f = int(round(COARSE_L / layout.cell_size))
    grid = np.asarray(visits).reshape(layout.ny, layout.nx)
    return grid.reshape(layout.ny // f, f, layout.nx // f, f).sum(axis=(1, 3))


def rel_l1(a, b):
    return float(np.abs(a - b).sum() / b.sum())


@pytest.fixture(scope="module")
def micro_means():
    """Per cell size: the micro mean map (coarse cells) and its noise level (rel. L1 of
    the two half means' difference, halved: about the error of the full mean)."""
    out = {}
    for l in (4.0, 2.0):
        sc = scenario_at(l)
        runs = MicroModel.from_scenario(sc).run_many(TABLE2[1], N_ROBOTS, RUNS, seed=7, sortie_index=2)
        mean = to_coarse(runs.mean(axis=0), sc.layout)
        h1, h2 = to_coarse(runs[: RUNS // 2].mean(axis=0), sc.layout), to_coarse(runs[RUNS // 2:].mean(axis=0),
                                                                                 sc.layout)
        out[l] = (sc, mean, 0.5 * rel_l1(h1, h2))
    return out


def test_finer_grid_describes_the_same_field(micro_means):
    a, b = scenario_at(4.0).layout, scenario_at(2.0).layout
    np.testing.assert_allclose(micro_means[2.0][1], micro_means[4.0][1], rtol=1e-12)  # same robots
    assert (b.nx, b.ny) == (2 * a.nx, 2 * a.ny)
    assert np.array_equal(to_coarse(b.flower_mask, b) / 4, a.flower_mask.reshape(a.ny, a.nx))
    assert np.array_equal(to_coarse(b.target_visits_per_cell, b) / 4, a.target_visits_per_cell.reshape(a.ny, a.nx))


@pytest.mark.parametrize("scheme,max_ratio", [("paper", 0.5), ("upwind", 0.8), ("upwind-corrected", 0.6)])
def test_macro_approaches_micro_as_l_shrinks(micro_means, scheme, max_ratio):
    err = {}
    for l, (sc, micro, noise) in micro_means.items():
        macro = to_coarse(MacroModel.from_scenario(sc, scheme=scheme).sortie_visits(TABLE2[1], N_ROBOTS), sc.layout)
        err[l] = rel_l1(macro, micro)
    noise = micro_means[4.0][2]
    assert noise < err[4.0] / 2.5, (noise, err)   # the l = 4 discrepancy is not sampling noise
    # measured (seed 7, 20 runs): paper 0.150 -> 0.041, upwind 0.229 -> 0.146,
    # upwind-corrected 0.119 -> 0.046; first-order upwind converges slowest
    assert err[2.0] < max_ratio * err[4.0], err
