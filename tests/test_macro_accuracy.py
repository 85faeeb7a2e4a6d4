"""The ``"accurate"`` macro scheme (hive_supervisor.macro.accurate, issue 12 item 1).

Fast tests: the graded grid's geometry, that it reproduces the uniform schemes without a
margin (an independent implementation of the same rates), positivity, robot bookkeeping,
the adjoint gradient against finite differences. System tests: the accuracy against the
micro model's mean (fewer runs than ``pollinate fidelity``'s 100; the bound is 3 % plus the
measured noise floor of the micro mean, see :func:`pollinate.fidelity.noise_floor`).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import small_scenario

from bee_agent.params import SortieParams
from field_world.scenario import load_scenario
from hive_supervisor.gradient import SortieAdjoint, continuous_vector, params_from_continuous, surrogate
from hive_supervisor.macro import MacroModel, SCHEMES
from hive_supervisor.macro.accurate import AccurateOptions
from hive_supervisor.macro.grid import build_grid, build_margin_grid, margin_widths
from pollinate import fidelity
from pollinate.cli.common import resolve_params
from pollinate.evaluation import micro_runs


def table(n, q=10):
    return [p.for_rows(q) for p in resolve_params(f"paper-table-{n}")]


def test_accurate_is_a_scheme_and_paper_stays_the_default(uniform):
    assert "accurate" in SCHEMES
    assert MacroModel.from_scenario(uniform).scheme == "paper"
    m = MacroModel.from_scenario(uniform, scheme="accurate")
    assert m.boundary == "unbounded" and not m.grid.uniform


# ------------------------------------------------------------------------------ grid
def test_margin_widths_cover_the_extent():
    assert margin_widths(4.0, 12.0, 2.0) == [4.0, 8.0]
    assert margin_widths(4.0, 13.0, 2.0) == [4.0, 9.0]         # a sliver is merged into its neighbour
    assert margin_widths(4.0, 0.0, 2.0) == []
    assert sum(margin_widths(2.0, 40.0, 1.5)) == pytest.approx(40.0)


def test_margin_grid_geometry(uniform):
    lay = uniform.layout
    g = build_margin_grid(lay, refine=(2, 3), margin=(4.0, 8.0, 12.0, 12.0), growth=2.0, first=4.0)
    assert (g.nx, g.ny) == (1 + 70 + 2, 2 + 75 + 2)
    inside = g.parent >= 0
    # every layout cell is covered exactly once (shares sum to 1); the margin has no flowers
    np.testing.assert_allclose(np.bincount(g.parent[inside], weights=g.share[inside]), 1.0)
    assert not g.flower[~inside].any() and np.all(g.share[~inside] == 0)
    assert g.flower.sum() == 6 * lay.flower_mask.sum()
    # widths add up to the field plus its margins; neighbours share their edge bit for bit
    ix, iy = np.arange(g.size) % g.nx, np.arange(g.size) // g.nx
    assert g.width[0][iy == 0].sum() == pytest.approx(140.0 + 12.0)
    assert g.width[2][ix == 0].sum() == pytest.approx(100.0 + 24.0)
    for d, o in ((0, 1), (2, 3)):
        ok = g.neighbours[d] >= 0
        j = g.neighbours[d, ok]
        assert np.array_equal(g.edge_x[d, ok], g.edge_x[o, j]) and np.array_equal(g.edge_y[d, ok], g.edge_y[o, j])
        np.testing.assert_array_equal(g.spacing[d, ok], g.spacing[o, j])
    # aggregate / split / to_internal
    vals = np.arange(lay.num_cells, dtype=float)
    np.testing.assert_allclose(g.aggregate(g.split(vals)), vals)
    np.testing.assert_array_equal(g.to_internal(vals)[~inside], 0.0)


@pytest.mark.parametrize("refine,scheme", [(1, "upwind-corrected"), (2, "fine")])
def test_graded_grid_without_margin_reproduces_the_uniform_scheme(uniform, refine, scheme):
    """The graded finite-volume rates (the 5-point stencil) without a margin, at the model's dt,
    equal the uniform grid's upwind-corrected rates (built independently by rates.transfer_rates)."""
    opts = AccurateOptions(refine=(refine, refine), time_step=None, stencil="5-point")
    acc = MacroModel.from_scenario(uniform, scheme="accurate", boundary="absorbing", accurate_options=opts)
    ref = MacroModel.from_scenario(uniform, scheme=scheme, refine=refine)
    for p in table(2) + table(3):
        a, b = acc.simulate(p, 1500), ref.simulate(p, 1500)
        np.testing.assert_allclose(a.visits, b.visits, rtol=1e-10, atol=1e-9)
        assert a.lost == pytest.approx(b.lost, rel=1e-10)


def test_margin_brings_robots_back(uniform):
    """With the margin, fewer robots are lost and more visits are made than with the
    absorbing edge (the hive is 4 ft from the west edge)."""
    p = table(2)[0]
    unb = MacroModel.from_scenario(uniform, scheme="accurate").simulate(p, 1500)
    absb = MacroModel.from_scenario(uniform, scheme="accurate", boundary="absorbing").simulate(p, 1500)
    assert unb.lost < absb.lost
    assert unb.visits.sum() > 1.02 * absb.visits.sum()


def test_bad_boundary_rejected(uniform):
    with pytest.raises(ValueError, match="unbounded"):
        MacroModel.from_scenario(uniform, scheme="paper", boundary="unbounded")
    with pytest.raises(ValueError, match="boundary"):
        MacroModel.from_scenario(uniform, scheme="accurate", boundary="open")
    with pytest.raises(ValueError, match="time_step"):
        MacroModel.from_scenario(uniform, scheme="accurate", accurate_options=AccurateOptions(time_step=0.0))


# ------------------------------------------------------------------------------ positivity
@pytest.mark.parametrize("boundary", ["unbounded", "absorbing"])
def test_positivity(uniform, boundary):
    """No negative population on the internal grid (margin included) at any time, for the
    paper's tables and random sets within the bounds (the paper scheme goes to -15)."""
    m = MacroModel.from_scenario(uniform, scheme="accurate", boundary=boundary)
    plist = table(2) + table(3) + table(4) + fidelity.random_sets(uniform, 6, seed=11)
    for p in plist:
        for t in (2.0, 20.0, 150.0):
            fly, hov, vis, lost, _ = m._run(p, 1500, t)
            assert min(fly.min(), hov.min(), vis.min()) >= 0.0
            assert lost >= 0.0


def test_robots_conserved_in_the_margin(uniform):
    m = MacroModel.from_scenario(uniform, scheme="accurate", backend="numpy")
    p = table(4)[4]
    fly, hov, vis, lost, _ = m._run(p, 1500)
    assert fly.sum() + hov.sum() + lost == pytest.approx(1500.0, rel=1e-9)
    r = m.simulate(p, 1500)          # lost includes the robots still flying in the margin
    assert r.fly.sum() + r.hover.sum() + r.lost == pytest.approx(1500.0, rel=1e-9)
    assert r.lost > lost


# ------------------------------------------------------------------------------ gradients
def _small_model(sc, **kw):
    sw = sc.swarm
    return MacroModel(sc.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt, scheme="accurate", **kw)


@pytest.mark.parametrize("shared,metric,boundary,stencil,lam", [
    (False, "f2", "unbounded", "9-point", 0.0), (True, "f1", "unbounded", "9-point", 0.0),
    (False, "f3", "absorbing", "9-point", 0.0), (False, "f2", "unbounded", "9-point", 1.0 / 600),
    (False, "f2", "unbounded", "5-point", 0.0), (False, "f3", "absorbing", "5-point", 0.0)])
def test_accurate_gradient_matches_finite_differences(shared, metric, boundary, stencil, lam):
    sc = small_scenario()
    m = _small_model(sc, drift=(0.5, -0.7), boundary=boundary, accurate_options=AccurateOptions(stencil=stencil),
                     failure_rate=lam)
    q = sc.layout.num_rows
    k = [0.9] * q if shared else [0.9, 0.6, 1.1]
    p = SortieParams(4.0, 3.5, k, -10.0, 25.0, 2)
    adj = SortieAdjoint(m, 300, shared_k_hov=shared)
    target = sc.layout.target_visits_per_cell

    def L(x):
        v = m.sortie_visits(params_from_continuous(x, p.switch_row, q), 300)
        return surrogate(metric, v, target, width=3.0)[0]

    v0 = m.sortie_visits(p, 300)
    _, dS = surrogate(metric, v0, target, width=3.0)
    v, g = adj.value_and_grad(p, dS)
    np.testing.assert_allclose(v, v0, rtol=1e-12, atol=1e-9)
    x0 = continuous_vector(p, shared)
    for i in range(x0.size):
        h = 1e-4 * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        fd = (L(xp) - L(xm)) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=2e-4, abs=1e-7 * (1 + abs(fd))), (i, g[i], fd)
    assert np.any(np.abs(g) > 1e-8)


def test_accurate_batch_equals_singles(uniform):
    m = MacroModel.from_scenario(uniform, scheme="accurate")
    plist = table(2) + fidelity.random_sets(uniform, 3, seed=5)
    batch = m.sortie_visits_batch(plist, 1500)
    singles = np.stack([m.sortie_visits(p, 1500) for p in plist])
    np.testing.assert_allclose(batch, singles, rtol=0, atol=1e-10 * singles.max())


# ------------------------------------------------------------------------------ the 9-point stencil
FIVE = AccurateOptions(stencil="5-point")


def test_nine_point_is_the_default_and_five_point_an_option(uniform):
    m = MacroModel.from_scenario(uniform, scheme="accurate")
    assert m.accurate_options.stencil == "9-point" and m.stencil(table(2)[0]).rates.shape[0] == 8
    m5 = MacroModel.from_scenario(uniform, scheme="accurate", accurate_options=FIVE)
    assert m5.stencil(table(2)[0]).rates.shape[0] == 4 and (m5.nx, m5.ny) == (72, 79)
    with pytest.raises(ValueError, match="stencil"):
        AccurateOptions(stencil="7-point")


@pytest.mark.parametrize("boundary", ["unbounded", "absorbing"])
def test_nine_point_rates_match_the_local_moments(uniform, boundary):
    """Every rate >= 0; per cell the first moment of the transfers (rates x centre offsets,
    computed here from the grid's edges) is the velocity of eq. (1) at the centre (computed
    independently by bee_agent.velocity); on the even lattice the cross-stream second moment
    is 2 D wherever the drift jumps leave room for it (the shortfall of the 5-point stencil)."""
    from bee_agent.velocity import velocity_field
    from hive_supervisor.macro.ninepoint import neighbours9

    m = MacroModel.from_scenario(uniform, scheme="accurate", boundary=boundary, drift=(0.3, -0.4))
    g = m.grid
    xc, yc = 0.5 * (g.edge_x[0] + g.edge_x[1]), 0.5 * (g.edge_y[2] + g.edge_y[3])
    # centre offsets to the 8 neighbours from the cell edges: distance between centres
    ix, iy = np.arange(g.size) % g.nx, np.arange(g.size) // g.nx
    colc = np.array([xc[(iy == 0) & (ix == i)][0] for i in range(g.nx)])
    rowc = np.array([yc[(ix == 0) & (iy == j)][0] for j in range(g.ny)])
    hx = g.width[0][:g.nx]
    hy = np.array([g.width[2][j * g.nx] for j in range(g.ny)])
    pad_x = np.concatenate([[colc[0] - hx[0]], colc, [colc[-1] + hx[-1]]])     # ghost cells alike
    pad_y = np.concatenate([[rowc[0] - hy[0]], rowc, [rowc[-1] + hy[-1]]])
    offs = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)]
    for p in table(2) + table(4)[:2] + fidelity.random_sets(uniform, 4, seed=7):
        st = m.stencil(p)
        k = st.rates.copy()
        assert k.min() >= 0.0 and st.loss.min() >= 0.0
        lost = neighbours9(g) < 0          # transfers beyond the grid went to the loss
        ox = np.stack([pad_x[ix + 1 + dx] - xc for dx, dy in offs])
        oy = np.stack([pad_y[iy + 1 + dy] - yc for dx, dy in offs])
        # field cells whose every transfer is to a neighbour (the margin keeps the 5-point rates)
        full = ~lost.any(axis=0) & (g.parent >= 0)
        vx, vy = velocity_field(xc, yc, speed=p.speed, beacon_xy=p.beacon_xy,
                                switch_x=uniform.layout.switch_x(p.switch_row), wind=(0.3, -0.4))
        np.testing.assert_allclose((k * ox).sum(axis=0)[full], vx[full], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose((k * oy).sum(axis=0)[full], vy[full], rtol=1e-12, atol=1e-12)
        mxx, myy, mxy = (k * ox * ox).sum(axis=0), (k * oy * oy).sum(axis=0), (k * ox * oy).sum(axis=0)
        sp = np.hypot(vx, vy)
        tx, ty = vx / sp, vy / sp
        mnn = ty * ty * mxx + tx * tx * myy - 2 * tx * ty * mxy
        even = full & (np.abs(ox[0] + ox[1]) < 1e-9) & (np.abs(oy[2] + oy[3]) < 1e-9)
        D = p.diffusion
        # cross-stream: exactly 2 D on the even lattice unless the drift jumps alone exceed it
        assert np.all(mnn[even] >= 2 * D * (1 - 1e-9)), p
        exact = even & (np.abs(mnn - 2 * D) < 1e-9 * D)
        assert exact.sum() > 0.9 * even.sum(), (p, exact.sum(), even.sum())
        # along the stream the drift jumps' excess stays (what a positive scheme must add); where
        # the drift's own along-stream moment is just under 2 D the bracket pairs of n can leave it
        # a little short (measured >= 0.958 x 2 D on these sets)
        mtt = tx * tx * mxx + ty * ty * myy + 2 * tx * ty * mxy
        assert np.all(mtt[even] >= 0.95 * 2 * D)


def _padded_five_point(model5):
    """The model's 5-point stencil as an 8-direction one with zero diagonal rates."""
    from hive_supervisor.macro.rates import Stencil

    orig = model5.stencil

    def stencil(params):
        st = orig(params)
        return Stencil(rates=np.concatenate([st.rates, np.zeros((4, st.rates.shape[1]))]), loss=st.loss,
                       k_hov=st.k_hov)
    return stencil


@pytest.mark.parametrize("failure_rate", [0.0, 1.0 / 600])
def test_nine_point_path_with_zero_diagonals_equals_the_five_point_path(monkeypatch, failure_rate):
    """The 9-point kernels (forward numba and numpy, sparse step matrix, adjoint) on a stencil
    whose diagonal rates are 0 reproduce the 5-point kernels on the same rates: visits to
    rounding and the adjoint gradient to 1e-9."""
    sc = small_scenario()
    m5 = _small_model(sc, drift=(0.5, -0.7), accurate_options=FIVE, failure_rate=failure_rate)
    m9 = _small_model(sc, drift=(0.5, -0.7), accurate_options=FIVE, failure_rate=failure_rate)
    monkeypatch.setattr(m9, "stencil", _padded_five_point(m9))
    q = sc.layout.num_rows
    p = SortieParams(4.0, 3.5, [0.9, 0.6, 1.1], -10.0, 25.0, 2)
    assert m9.stencil(p).rates.shape[0] == 8
    v5 = m5.sortie_visits(p, 300)
    np.testing.assert_allclose(m9.sortie_visits(p, 300), v5, rtol=1e-11, atol=1e-11)
    for backend in ("numpy",):
        a5 = MacroModel(sc.layout, k_fly=0.2, sortie_duration=30.0, dt=0.05, scheme="accurate",
                        drift=(0.5, -0.7), accurate_options=FIVE, backend=backend, failure_rate=failure_rate)
        a9 = MacroModel(sc.layout, k_fly=0.2, sortie_duration=30.0, dt=0.05, scheme="accurate",
                        drift=(0.5, -0.7), accurate_options=FIVE, backend=backend, failure_rate=failure_rate)
        monkeypatch.setattr(a9, "stencil", _padded_five_point(a9))
        np.testing.assert_allclose(a9.sortie_visits(p, 300), a5.sortie_visits(p, 300), rtol=1e-11, atol=1e-11)
    target = sc.layout.target_visits_per_cell
    _, dS = surrogate("f2", v5, target, width=3.0)
    for backend in ("numba", "numpy"):
        g5 = SortieAdjoint(m5, 300, shared_k_hov=False, backend=backend).value_and_grad(p, dS)[1]
        g9 = SortieAdjoint(m9, 300, shared_k_hov=False, backend=backend).value_and_grad(p, dS)[1]
        np.testing.assert_allclose(g9, g5, rtol=1e-9, atol=1e-12 * np.abs(g5).max())
    g9c = SortieAdjoint(m9, 300, shared_k_hov=False, checkpoint=7).value_and_grad(p, dS)[1]
    np.testing.assert_allclose(g9c, g5, rtol=1e-9, atol=1e-12 * np.abs(g5).max())


def test_nine_point_backends_and_expm_agree(uniform):
    """numba == numpy (sparse step matrix) to rounding; Euler at the positivity sub-steps within
    0.5 % (L1) of expm of the same K (eq. 14), assembled by assembly.rate_matrix."""
    p = table(2)[1]
    a = MacroModel.from_scenario(uniform, scheme="accurate", backend="numba").simulate(p, 1500)
    b = MacroModel.from_scenario(uniform, scheme="accurate", backend="numpy").simulate(p, 1500)
    np.testing.assert_allclose(a.visits, b.visits, rtol=1e-10, atol=1e-9)
    assert a.lost == pytest.approx(b.lost, rel=1e-9)
    e = MacroModel.from_scenario(uniform, scheme="accurate", integrator="expm").simulate(p, 1500)
    assert np.abs(a.visits - e.visits).sum() / e.visits.sum() < 0.005


# ------------------------------------------------------------------------------ accuracy (system)
TABLE_RUNS = {"Table II": 30, "Table III": 30, "Table IV": 12}


@pytest.mark.system
def test_accurate_within_3_percent_of_micro_on_paper_tables():
    """Tables II-IV (Table IV with the wind known to both models): the accurate scheme's
    visit map is within 3 % (+ the micro mean's noise floor at these run counts) of the
    unbounded micro model; the paper scheme is not (the test can fail)."""
    for label, sc, params in fidelity.cases(random=0):
        per_run = micro_runs(sc, params, runs=TABLE_RUNS[label], seed=1).sum(axis=1)
        micro = per_run.mean(axis=0)
        fl = sc.layout.flower_mask
        noise = fidelity.noise_floor(per_run, fl)
        err = fidelity.l1_error(fidelity.macro_visits(sc, params, "accurate"), micro, fl)
        err_paper = fidelity.l1_error(fidelity.macro_visits(sc, params, "paper"), micro, fl)
        assert err <= 0.03 + noise, (label, err, noise)
        assert err_paper > 0.03 + noise, (label, err_paper, noise)


RANDOM_SEED, RANDOM_SETS, RANDOM_RUNS = 2026, 4, 16


@pytest.mark.system
def test_accurate_within_3_percent_of_micro_on_seeded_random_sets():
    """Single sorties drawn within the paper's bounds by this test (seed 2026, 4 sets): the
    accurate scheme (9-point stencil) within 3 % of the unbounded micro model, plus the noise
    allowance, and closer than the paper scheme.

    The allowance is the noise floor of the 16-run micro mean (:func:`pollinate.fidelity.noise_floor`:
    the expected L1 distance of the mean from its expectation, sqrt(2/pi) sd_i / sqrt(runs) summed
    over the flower cells, relative to the micro total, estimated from the same runs). By the
    triangle inequality a macro map within 3 % of the micro expectation scores at most 3 % plus
    the realised noise, whose mean is that floor (a sum over 500 cells: it fluctuates by a few
    per cent of itself). 16 runs keep the test near a minute on the 2 shared cores; the README's
    table uses 100 runs (noise 1.6-2.5 % on such sets)."""
    sc = load_scenario("uniform")
    fl = sc.layout.flower_mask
    for p in fidelity.random_sets(sc, RANDOM_SETS, seed=RANDOM_SEED):
        per_run = micro_runs(sc, [p], runs=RANDOM_RUNS, seed=1).sum(axis=1)
        micro = per_run.mean(axis=0)
        noise = fidelity.noise_floor(per_run, fl)
        err = fidelity.l1_error(fidelity.macro_visits(sc, [p], "accurate"), micro, fl)
        err_paper = fidelity.l1_error(fidelity.macro_visits(sc, [p], "paper"), micro, fl)
        assert err <= 0.03 + noise, (p, err, noise)
        assert err < err_paper, (p, err, err_paper)


# ------------------------------------------------------------------------------ the report
def test_fidelity_table_has_every_scheme_and_both_micro_boundaries():
    case_list = fidelity.cases(random=1, seed=3, tables=())
    res = fidelity.fidelity_table(case_list, runs=3, seed=0)
    text = fidelity.format_table(res)
    for v in [s for s in SCHEMES] + ["accurate, absorbing"]:
        assert v in res["variants"] and v in text
    (label, sc, params), = case_list
    for b in ("unbounded", "absorbing"):
        per_run = micro_runs(sc, params, runs=3, seed=0, boundary=b).sum(axis=1)
        macro = fidelity.macro_visits(sc, params, "accurate")
        fl = sc.layout.flower_mask
        assert res["error"]["accurate", b, label] == pytest.approx(
            np.abs(macro - per_run.mean(axis=0))[fl].sum() / per_run.mean(axis=0)[fl].sum(), rel=1e-12)
        assert f"| {label} | {b} |" in text


@pytest.mark.parametrize("argv,named", [(["--runs", "0"], "--runs"), (["--random", "-1"], "--random"),
                                        (["--cost-repeats", "-2"], "--cost-repeats")])
def test_fidelity_bad_options_exit_2(capsys, argv, named):
    from pollinate.cli import main

    assert main(["fidelity", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0]


def test_margin_edges_follow_the_widths(uniform):
    """The cell boundaries of every margin are the partial sums of its widths from the field
    outwards (the first version had the west/south ones reversed; kept for the 5-point option)."""
    lay = uniform.layout
    g = build_margin_grid(lay, refine=(2, 2), margin=(4.0, 4.0, 12.0, 12.0), growth=2.0)
    ix, iy = np.arange(g.size) % g.nx, np.arange(g.size) // g.nx
    col0 = ix == 0
    south = g.edge_y[3][col0]           # lower edge of each row
    north = g.edge_y[2][col0]
    np.testing.assert_allclose(north - south, g.width[2][col0])
    np.testing.assert_allclose(south[1:], north[:-1])
    row0 = iy == 0
    np.testing.assert_allclose(g.edge_x[0][row0] - g.edge_x[1][row0], g.width[0][row0])
    legacy = build_margin_grid(lay, refine=(2, 3), margin=(4.0, 4.0, 12.0, 12.0), growth=2.0, first=4.0,
                               legacy_edges=True)
    s = legacy.edge_y[3][np.arange(legacy.size) % legacy.nx == 0]
    assert s[1] == pytest.approx(-8.0)      # the first version's boundary (should be -4)


def test_micro_cache_reads_back_the_same_runs(tmp_path):
    """pollinate fidelity --micro-cache: the cached runs are those computed, keyed by everything
    they depend on (another seed or boundary is another entry)."""
    sc = small_scenario(robots=60, t_s=10.0)
    params = [SortieParams(4.0, 3.5, [0.9, 0.6, 1.1], -10.0, 25.0, 2)]
    a = fidelity.cached_micro_runs(sc, params, runs=2, seed=3, boundary="unbounded", cache=str(tmp_path))
    files = sorted(tmp_path.iterdir())
    assert len(files) == 1
    b = fidelity.cached_micro_runs(sc, params, runs=2, seed=3, boundary="unbounded", cache=str(tmp_path))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, micro_runs(sc, params, runs=2, seed=3).sum(axis=1))
    fidelity.cached_micro_runs(sc, params, runs=2, seed=4, boundary="unbounded", cache=str(tmp_path))
    fidelity.cached_micro_runs(sc, params, runs=2, seed=3, boundary="absorbing", cache=str(tmp_path))
    assert len(list(tmp_path.iterdir())) == 3
