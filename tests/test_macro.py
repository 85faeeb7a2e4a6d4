"""Tests of the macro-continuous model (hive_supervisor.macro, eqs. 3-14)."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest

from bee_agent.params import SortieParams, load_params_file
from bee_agent.velocity import velocity_field
from field_world.scenario import scenario_from_mapping
from hive_supervisor.macro import SCHEMES, MacroModel, numba_available

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
COARSE = ("paper", "upwind", "upwind-corrected")
needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not importable")


def table(n):
    return load_params_file(os.path.join(PARAMS_DIR, f"paper-table-{n}.yaml"))


def model(scenario, **kw):
    return MacroModel.from_scenario(scenario, **kw)


def custom_scenario(*, width, height, cell, hive_center, hive_size, rows, dt=0.05, t_s=60.0):
    """A scenario built in the test (rows: dict of the regular rows form)."""
    return scenario_from_mapping({
        "name": "test",
        "field": {"domain": {"width": width, "height": height}, "cell_size": cell,
                  "hive": {"center": list(hive_center), "size": list(hive_size)}, "rows": rows},
        "swarm": {"robots": 1000, "k_fly": 0.2, "sortie_duration": t_s, "dt": dt},
        "objective": {"metric": "f1", "sorties": 1, "targets": {"uniform": 100}},
    })


# ---------------------------------------------------------------------------------- K
@pytest.mark.parametrize("scheme", SCHEMES)
def test_columns_of_K_sum_to_zero_without_boundary_loss(uniform, scheme):
    p = table(2)[0]
    m = model(uniform, scheme=scheme, boundary_loss=False)
    K = m.rate_matrix(p)
    n = m.num_internal
    assert K.shape == (3 * n, 3 * n)
    col = np.asarray(K.sum(axis=0)).ravel()
    robots = np.asarray(K[: 2 * n].sum(axis=0)).ravel()     # fly + hover rows: robots
    assert np.max(np.abs(robots)) < 1e-12
    # the visit rows add k_hov (eq. 8 makes a hovering robot *and* a visit V^i)
    khov = m.stencil(p).k_hov
    np.testing.assert_allclose(col[:n], khov, atol=1e-12)
    assert np.max(np.abs(col[n:])) < 1e-12


@pytest.mark.parametrize("scheme", COARSE)
def test_columns_of_K_sum_to_minus_loss_with_boundary_loss(uniform, scheme):
    p = table(2)[1]
    m = model(uniform, scheme=scheme)
    n = m.num_internal
    st = m.stencil(p)
    K = m.rate_matrix(p)
    robots = np.asarray(K[: 2 * n].sum(axis=0)).ravel()
    np.testing.assert_allclose(robots[:n], -st.loss, atol=1e-12)
    assert np.max(np.abs(robots[n:])) < 1e-12
    assert np.count_nonzero(st.loss) > 0
    # losses only on boundary cells
    ix, iy = np.arange(n) % m.nx, np.arange(n) // m.nx
    interior = (ix > 0) & (ix < m.nx - 1) & (iy > 0) & (iy < m.ny - 1)
    assert np.all(st.loss[interior] == 0)
    # with the extra lost row, K conserves robots exactly
    KL = m.rate_matrix(p, lost_row=True)
    rows = np.r_[np.arange(2 * n), 3 * n]
    assert np.max(np.abs(np.asarray(KL[rows].sum(axis=0)).ravel()[: 2 * n])) < 1e-12


def test_rates_sample_velocity_at_edge_midpoints(uniform):
    """Eqs. (5)-(7) for one cell, computed by hand from velocity_field at the edge midpoints."""
    p = table(2)[0]
    lay = uniform.layout
    l, D = lay.cell_size, p.diffusion
    i = 12 * lay.nx + 3                         # a cell west of the switch row (radial field)
    xc, yc = (c[i] for c in lay.cell_centers())
    kw = dict(speed=p.speed, beacon_xy=p.beacon_xy, switch_x=lay.switch_x(p.switch_row))
    vxe, _ = velocity_field(xc + l / 2, yc, **kw)
    _, vyn = velocity_field(xc, yc + l / 2, **kw)
    vxw, _ = velocity_field(xc - l / 2, yc, **kw)
    for scheme, expect in (
        ("paper", lambda vn: D / l**2 + max(vn, 0) / l - abs(vn) / (2 * l)),
        ("upwind", lambda vn: D / l**2 + max(vn, 0) / l),
        ("upwind-corrected", lambda vn: max(D / l**2 - abs(vn) / (2 * l), 0) + max(vn, 0) / l),
    ):
        K = model(uniform, scheme=scheme).rate_matrix(p)
        assert K[i + 1, i] == pytest.approx(expect(float(vxe)), rel=1e-12)          # east
        assert K[i - 1, i] == pytest.approx(expect(float(-vxw)), rel=1e-12)         # west
        assert K[i + lay.nx, i] == pytest.approx(expect(float(vyn)), rel=1e-12)     # north
    # the paper scheme's rate against the flow is negative here (cell Peclet > 2)
    K = model(uniform, scheme="paper").rate_matrix(p)
    assert K[i - 1, i] < 0


# ---------------------------------------------------------------------------------- physics
@pytest.mark.parametrize("scheme", COARSE + ("fine",))
def test_pure_diffusion_spreads_like_a_gaussian(scheme):
    D, t = 3.0, 60.0
    sc = custom_scenario(width=240, height=240, cell=4, hive_center=(122, 122), hive_size=(4, 4),
                         rows={"count": 1, "first_x": 0, "width": 4, "pitch": 4, "y_extent": [0, 8],
                               "cultivars": [1]}, t_s=t)
    m = model(sc, scheme=scheme)
    p = SortieParams(0.0, D, [0.0], 0.0, 0.0, 1)      # v = 0, no hovering
    fly, hov, vis = m.sortie_state(p, 1000)
    assert np.all(hov == 0) and np.all(vis == 0)
    xc, yc = sc.layout.cell_centers()
    mass = fly.sum()
    assert mass == pytest.approx(1000, rel=1e-3)       # hardly any loss at 6 sigma
    for c in (xc, yc):
        mean = (fly * c).sum() / mass
        var = (fly * (c - mean) ** 2).sum() / mass
        assert mean == pytest.approx(122.0, abs=1e-6)
        # exact for the coarse schemes; the fine grid, binned to 4 ft cells, is off by ~1 ft^2
        assert var == pytest.approx(2 * D * t, rel=0.02)
    # shape: analytic Gaussian density times cell area, relative L1 error
    g = 1000 * 16 * np.exp(-((xc - 122) ** 2 + (yc - 122) ** 2) / (4 * D * t)) / (4 * np.pi * D * t)
    assert np.abs(fly - g).sum() / 1000 < 0.03


@pytest.mark.parametrize("scheme", ("upwind", "upwind-corrected", "paper"))
def test_constant_velocity_moves_centroid_at_v(scheme):
    """r_v = 1 with row 1 at the west edge: eq. (1) is (v, 0) everywhere."""
    v, D, t = 5.0, 3.0, 30.0
    sc = custom_scenario(width=400, height=40, cell=4, hive_center=(42, 20), hive_size=(4, 4),
                         rows={"count": 1, "first_x": 0, "width": 4, "pitch": 4, "cultivars": [1]}, t_s=t)
    assert sc.layout.switch_x(1) == 0.0
    m = model(sc, scheme=scheme, boundary_loss=False)
    p = SortieParams(v, D, [0.0], -100.0, 20.0, 1)
    xc, _ = sc.layout.cell_centers()
    f0 = sc.layout.initial_hive_population(1000)
    x0 = (f0 * xc).sum() / f0.sum()
    fly, _, _ = m.sortie_state(p, 1000)
    assert fly.sum() == pytest.approx(f0.sum(), rel=1e-12)
    x1 = (fly * xc).sum() / fly.sum()
    assert x1 - x0 == pytest.approx(v * t, rel=0.005)
    if scheme == "upwind":
        assert fly.min() >= 0


def test_upwind_corrected_removes_numerical_diffusion():
    """With D/l^2 >= v/(2l) the corrected scheme's variance grows at 2 D t (plain upwind:
    2 (D + v l/2) t); explicit Euler removes v^2 dt per unit time (per step the jump
    variance is l^2 dt (k_E + k_W) - (v dt)^2), so both are exact up to that term."""
    v, D, t = 5.0, 12.0, 20.0
    sc = custom_scenario(width=600, height=40, cell=4, hive_center=(202, 20), hive_size=(4, 4),
                         rows={"count": 1, "first_x": 0, "width": 4, "pitch": 4, "cultivars": [1]}, t_s=t)
    p = SortieParams(v, D, [0.0], -100.0, 20.0, 1)
    xc, _ = sc.layout.cell_centers()
    out = {}
    for scheme in ("upwind", "upwind-corrected"):
        fly, _, _ = model(sc, scheme=scheme, boundary_loss=False).sortie_state(p, 1000)
        mean = (fly * xc).sum() / fly.sum()
        out[scheme] = (fly * (xc - mean) ** 2).sum() / fly.sum()
    euler = v**2 * sc.swarm.dt * t
    assert out["upwind-corrected"] == pytest.approx(2 * D * t - euler, rel=1e-9)
    assert out["upwind"] == pytest.approx(2 * (D + v * 4 / 2) * t - euler, rel=1e-9)


# ---------------------------------------------------------------------------------- integrators, backends
@pytest.mark.parametrize("sortie", range(3))
def test_euler_and_expm_agree(uniform, sortie):
    p = table(2)[sortie]
    ve = model(uniform, integrator="euler").sortie_visits(p, 1500)
    vx = model(uniform, integrator="expm").sortie_visits(p, 1500)
    assert np.max(np.abs(ve - vx)) < 0.25              # a small fraction of a visit per cell
    assert ve.sum() == pytest.approx(vx.sum(), rel=1e-3)


@needs_numba
@pytest.mark.parametrize("scheme", SCHEMES)
def test_numba_and_numpy_backends_agree(uniform, scheme):
    for p in (table(2)[0], table(3)[1]):
        a = model(uniform, scheme=scheme, backend="numpy").simulate(p, 1500)
        b = model(uniform, scheme=scheme, backend="numba").simulate(p, 1500)
        for x, y in ((a.fly, b.fly), (a.hover, b.hover), (a.visits, b.visits)):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-10 * max(1.0, np.abs(x).max()))
        assert a.lost == pytest.approx(b.lost, abs=1e-9)


def random_params(n, seed=1):
    rng = np.random.default_rng(seed)
    return [SortieParams(rng.uniform(1, 10), rng.uniform(3, 5), rng.uniform(0.05, 1.25, size=10),
                         rng.uniform(-44, 6), rng.uniform(-50, 150), int(rng.integers(1, 11))) for _ in range(n)]


@pytest.mark.parametrize("backend,threads", (("numpy", 1), ("numba", 1), ("numba", 2)))
@pytest.mark.parametrize("scheme", ("paper", "fine"))
def test_batch_equals_singles(uniform, backend, threads, scheme):
    if backend == "numba" and not numba_available():
        pytest.skip("numba not importable")
    m = model(uniform, scheme=scheme, backend=backend, threads=threads)
    # 20 sets: one whole 16-set chunk (paper grid, 1 thread) and 4 single calls; shared and per-row k_hov
    plist = table(2) + table(3)[:2] + [SortieParams(10.0, 5.0, [1.25], -44.0, 150.0, 1)] + random_params(14)
    batch = m.sortie_visits_batch(plist, 1500)
    assert batch.shape == (len(plist), uniform.layout.num_cells)
    singles = np.stack([m.sortie_visits(p, 1500) for p in plist])
    assert np.array_equal(batch, singles)          # bit-identical, not merely close


@pytest.mark.parametrize("size", (1, 2, 3, 17, 33))
def test_batch_any_size_bit_identical_for_any_thread_count(uniform, size):
    """Batches of any size (no padding to 16) give exactly the single calls, with 1, 2 or 3 threads."""
    if not numba_available():
        pytest.skip("numba not importable")
    plist = random_params(size, seed=size)
    singles = np.stack([model(uniform).sortie_visits(p, 1500) for p in plist])
    for threads in (1, 2, 3):
        assert np.array_equal(model(uniform, threads=threads).sortie_visits_batch(plist, 1500), singles)


def test_shared_k_hov_is_expanded(uniform):
    m = model(uniform)
    p = table(2)[0]
    assert p.num_rows == 1
    np.testing.assert_array_equal(m.sortie_visits(p, 1500), m.sortie_visits(p.for_rows(10), 1500))


# ---------------------------------------------------------------------------------- positivity, bookkeeping
def test_paper_scheme_goes_negative_upwind_does_not(uniform):
    """Documents the ambiguity of eqs. (6)-(7): k^v1 - k^v2 is a central difference, so
    rates against the flow are negative (cell Peclet v l / D > 2) and so are populations."""
    times = (2.0, 10.0, 50.0, 150.0)
    mins = {}
    for scheme in COARSE + ("fine",):
        m = model(uniform, scheme=scheme)
        mins[scheme] = min(min(r.fly.min(), r.hover.min(), r.visits.min())
                           for p in table(2) for r in (m.simulate(p, 1500, t=t) for t in times))
    assert mins["paper"] < -1e-3
    for scheme in ("upwind", "upwind-corrected", "fine"):
        assert mins[scheme] >= 0.0, scheme


@pytest.mark.parametrize("scheme", COARSE)
def test_visits_equal_euler_of_full_3M_system(uniform, scheme):
    """Quadrature of the visits == Euler on mu' = K mu (eq. 13) with the 3M-species K;
    total visits == dt * sum_n k_hov . fly_n."""
    p = table(3)[0]
    m = model(uniform, scheme=scheme, backend="numpy")
    K = m.rate_matrix(p)
    n, dt = m.num_internal, uniform.swarm.dt
    mu = np.zeros(3 * n)
    mu[:n] = uniform.layout.initial_hive_population(1500)
    khov = m.stencil(p).k_hov
    total = 0.0
    for _ in range(uniform.swarm.steps_per_sortie):
        total += dt * khov @ mu[:n]
        mu = mu + dt * (K @ mu)
    r = m.simulate(p, 1500)
    scale = mu[2 * n:].max()
    np.testing.assert_allclose(r.visits, mu[2 * n:], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(r.fly, mu[:n], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(r.hover, mu[n:2 * n], rtol=0, atol=1e-10 * scale)
    assert r.visits.sum() == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("integrator,backend", (("euler", "numpy"), ("euler", "numba"), ("expm", "numpy")))
@pytest.mark.parametrize("scheme", SCHEMES)
def test_robots_conserved_plus_lost(uniform, scheme, integrator, backend):
    if backend == "numba" and not numba_available():
        pytest.skip("numba not importable")
    m = model(uniform, scheme=scheme, integrator=integrator, backend=backend)
    n0 = uniform.layout.initial_hive_population(1500).sum()
    assert n0 == 1500
    for p in (table(2)[0], table(4)[4]):
        r = m.simulate(p, 1500)
        assert r.lost > 1.0                          # some robots do leave the field
        assert r.fly.sum() + r.hover.sum() + r.lost == pytest.approx(n0, rel=1e-9)


def test_drift_enters_k_v(uniform):
    """A south-east drift (the wind of Section V-C) moves the visits south-east."""
    p = table(4)[0]
    xc, yc = uniform.layout.cell_centers()
    v0 = model(uniform).sortie_visits(p, 3000)
    v1 = model(uniform, drift=(1.0, -2.0)).sortie_visits(p, 3000)
    assert (v1 * yc).sum() / v1.sum() < (v0 * yc).sum() / v0.sum() - 2.0
    north = yc > 50
    assert v1[north].sum() < 0.8 * v0[north].sum()


def test_bad_options_rejected(uniform):
    with pytest.raises(ValueError):
        model(uniform, scheme="central")
    with pytest.raises(ValueError):
        model(uniform, integrator="rk4")
    with pytest.raises(ValueError):
        model(uniform, backend="cuda")
    nan = float("nan")
    for kw, named in [({"drift": (nan, 0.0)}, "drift[0]"), ({"drift": (0.0, float("-inf"))}, "drift[1]"),
                      ({"dt": nan}, "dt"), ({"sortie_duration": -1.0}, "sortie_duration"), ({"k_fly": nan}, "k_fly")]:
        with pytest.raises(ValueError, match=re.escape(named)):
            model(uniform, **kw)
