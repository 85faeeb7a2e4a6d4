"""The tiled (temporally blocked, active-box) Euler kernel of the macro model (issue 13 items 1-2):
bit-identical to the plain kernel on the paper field, field-16x, field-100x (a few hundred
steps) and random grids; the automatic choice and its threshold; the adjoint's forward and
recomputed segments with it (same visits and gradients as the plain kernels, and finite
differences); ``flush_subnormals``. No timings here (they are in ``pollinate bench``)."""

from __future__ import annotations

import numpy as np
import pytest

from bee_agent.params import SortieParams
from field_world.scenario import load_scenario
from hive_supervisor.macro import MacroModel, numba_available

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not importable")

P_MIX = SortieParams(4.0, 4.0, [0.8, 0.6, 0.9], -10.0, 20.0, 2)


def _bits(a):
    """The raw bits (so that -0.0 and +0.0, or NaN payloads, count as different)."""
    return np.ascontiguousarray(a).view(np.int64)


def _same(a, b):
    return a.shape == b.shape and np.array_equal(_bits(a), _bits(b))


def _plain(C, S, n):
    from hive_supervisor.macro import _kernels
    s = S.copy()
    acc = _kernels.euler_single(C, s, n)
    return s, acc


def _tiled(C, S, n, depth, flush=False, F=None, CK=None, K=1):
    from hive_supervisor.macro import _tiled
    shape = C.shape[1:]
    F = np.zeros((0,) + shape) if F is None else F
    CK = np.zeros((0, 2) + shape) if CK is None else CK
    s = S.copy()
    acc = _tiled.euler_tiled(C, s, n, depth, flush, F, 0, CK, K)
    return s, acc


def _model_problem(name, seed=3, **kw):
    from hive_supervisor.bench_macro import _random_params
    sc = load_scenario(name)
    m = MacroModel.from_scenario(sc, threads=1, **kw)
    p = m._params(_random_params(sc, 1, seed=seed)[0])
    C = np.ascontiguousarray(np.stack(m.euler_coefficients(m.stencil(p), m.dt)))
    S = np.zeros((2,) + C.shape[1:])
    S[0, 1:-1, 1:-1] = m.initial_fly(sc.swarm.robots).reshape(m.ny, m.nx)
    return sc, m, p, C, S


def _random_problem(rng, ny, nx, *, support="blob", signs="model"):
    """Random coefficients on a padded (ny+2, nx+2) grid with a zero ghost border, and a random
    initial state. ``signs="model"``: the model's signs (transfer coefficients of either sign,
    as the paper scheme's; a > 0, kf >= 0, kh >= 0); ``"any"``: every coefficient of either sign."""
    C = np.zeros((7, ny + 2, nx + 2))
    C[:, 1:-1, 1:-1] = rng.uniform(-0.05, 0.3, size=(7, ny, nx))
    if signs == "model":
        C[0, 1:-1, 1:-1] = rng.uniform(0.2, 0.9, size=(ny, nx))      # a > 0 (dt small)
        C[5:, 1:-1, 1:-1] = np.abs(C[5:, 1:-1, 1:-1])
    C[5, 1:-1, 1:-1] *= rng.random((ny, nx)) < 0.5              # kf = 0 off flowers
    S = np.zeros((2, ny + 2, nx + 2))
    if support == "blob":
        y, x = rng.integers(1, ny + 1), rng.integers(1, nx + 1)
        S[0, y, x] = rng.uniform(1, 100)
        S[0, y:min(y + 2, ny + 1), x:min(x + 3, nx + 1)] += rng.uniform(0, 50)
    else:
        S[:, 1:-1, 1:-1] = rng.uniform(0, 10, size=(2, ny, nx))
    return C, S


# ------------------------------------------------------------------------------- the kernel
@pytest.mark.parametrize("name", ["uniform", "field-16x"])
def test_tiled_kernel_bit_identical_on_the_fields(name):
    """A whole sortie (3000 steps) on the paper field and on field-16x, at the automatic depth
    and at others: final state and the fly sums bit for bit."""
    from hive_supervisor.macro._tiled import wavefront_depth
    _, m, p, C, S = _model_problem(name)
    n = m.steps_per_sortie
    s0, a0 = _plain(C, S, n)
    for depth in sorted({wavefront_depth(C.shape[2]), 2, 5}):
        s1, a1 = _tiled(C, S, n, depth)
        assert _same(s1, s0) and _same(a1, a0), depth
    assert np.count_nonzero(a0) > 0.5 * a0.size      # the populations did spread


def test_tiled_kernel_bit_identical_on_field_100x_spreading():
    """field-100x for the first 400 steps (the active box growing from the hive)."""
    _, m, p, C, S = _model_problem("field-100x", seed=5)
    s0, a0 = _plain(C, S, 400)
    s1, a1 = _tiled(C, S, 400, 13)
    assert _same(s1, s0) and _same(a1, a0)


@pytest.mark.parametrize("seed", range(6))
def test_tiled_kernel_bit_identical_on_random_grids(seed):
    """Random shapes (down to one row or column), coefficients, supports, steps and depths."""
    rng = np.random.default_rng(seed)
    for _ in range(6):
        ny, nx = int(rng.integers(1, 30)), int(rng.integers(1, 40))
        C, S = _random_problem(rng, ny, nx, support="blob" if rng.random() < 0.7 else "full")
        n = int(rng.integers(0, 90))
        depth = int(rng.integers(1, 12))
        s0, a0 = _plain(C, S, n)
        s1, a1 = _tiled(C, S, n, depth)
        assert _same(s1, s0) and _same(a1, a0), (ny, nx, n, depth)


@pytest.mark.parametrize("seed", range(3))
def test_tiled_kernel_equal_values_for_any_coefficient_signs(seed):
    """Coefficients of any sign (not the model's): the same values; only the sign of a zero in
    a cell the populations never reached may differ (the plain kernel computes it, under
    fastmath's no-signed-zeros; the tiled one leaves +0.0)."""
    rng = np.random.default_rng(100 + seed)
    for _ in range(6):
        ny, nx = int(rng.integers(1, 30)), int(rng.integers(1, 40))
        C, S = _random_problem(rng, ny, nx, signs="any")
        n, depth = int(rng.integers(0, 60)), int(rng.integers(1, 12))
        s0, a0 = _plain(C, S, n)
        s1, a1 = _tiled(C, S, n, depth)
        assert np.array_equal(s1, s0) and np.array_equal(a1, a0), (ny, nx, n, depth)
        nz = s0 != 0
        assert _same(s1[nz], s0[nz])


def test_tiled_kernel_fills_F_and_checkpoints_like_the_adjoint_kernels():
    """F (every step's fly) and the checkpoints equal the adjoint's plain forward kernels,
    also into a reused buffer holding other values, and when the populations die out."""
    from hive_supervisor.gradient import _forward_ckpt_c, _forward_store_c, _segment_c
    rng = np.random.default_rng(7)
    for support in ("blob", "full", "dies"):
        C, S = _random_problem(rng, 17, 23, support="blob" if support == "dies" else support)
        if support == "dies":
            C[:] = 0.0                                 # everything is zero after one step
        n, K = 40, 7
        F0 = np.full((n,) + C.shape[1:], np.nan)
        acc0 = _forward_store_c(C, S[0].copy(), n, F0)   # from (fly0, 0)
        F1 = np.full((n,) + C.shape[1:], 3.0)          # stale values must be overwritten
        S_fly = S.copy()
        S_fly[1] = 0.0
        _, acc1 = _tiled(C, S_fly, n, 5, F=F1)
        inner = (slice(None), slice(1, -1), slice(1, -1))
        assert _same(acc1, acc0) and _same(F1[inner], F0[inner]), support
        CK0 = np.zeros((-(-n // K), 2) + C.shape[1:])
        a0 = _forward_ckpt_c(C, S.copy(), n, K, CK0)
        CK1 = np.full_like(CK0, 5.0)
        _, a1 = _tiled(C, S, n, 4, CK=CK1, K=K)
        assert _same(a1, a0) and _same(CK1, CK0), support
        seg0 = np.zeros((K,) + C.shape[1:])
        _segment_c(C, CK0[2], K, seg0)
        seg1 = np.full((K,) + C.shape[1:], -1.0)
        _tiled(C, CK0[2], K, 3, F=seg1)
        assert _same(seg1[inner], seg0[inner]), support


def test_all_zero_state_stays_zero():
    rng = np.random.default_rng(1)
    C, S = _random_problem(rng, 9, 11)
    S[:] = 0.0
    s1, a1 = _tiled(C, S, 25, 4)
    assert not s1.any() and not a1.any()


# ------------------------------------------------------------------------------- the choice
def test_automatic_choice_threshold():
    from hive_supervisor.macro.integrators import TILED_MIN_CELLS, use_tiled
    assert TILED_MIN_CELLS == 40000
    assert not use_tiled((27, 37)) and not use_tiled((102, 142))   # the paper's field, field-16x: plain
    assert use_tiled((252, 352))                                   # field-100x: tiled
    assert use_tiled((200, 200)) and not use_tiled((199, 201))     # 40000 and 39999 padded cells
    assert use_tiled((27, 37), "tiled") and not use_tiled((252, 352), "plain")
    assert use_tiled((27, 37), "auto", flush=True)
    with pytest.raises(ValueError, match="kernel"):
        use_tiled((27, 37), "fast")
    with pytest.raises(ValueError, match="flush_subnormals"):
        MacroModel.from_scenario(load_scenario("uniform"), kernel="plain", flush_subnormals=True)
    with pytest.raises(ValueError, match="kernel"):
        MacroModel.from_scenario(load_scenario("uniform"), kernel="fast")


def test_auto_runs_the_tiled_kernel_on_big_grids(monkeypatch):
    """kernel='auto' reaches the tiled kernel on field-100x and the plain one on field-16x and the
    paper's field (one second simulated)."""
    from hive_supervisor.macro import _kernels, _tiled
    calls = []
    real_t, real_p = _tiled.euler_tiled, _kernels.euler_single
    monkeypatch.setattr(_tiled, "euler_tiled", lambda *a: calls.append("tiled") or real_t(*a))
    monkeypatch.setattr(_kernels, "euler_single", lambda *a: calls.append("plain") or real_p(*a))
    for name, want in (("uniform", "plain"), ("field-16x", "plain"), ("field-100x", "tiled")):
        sc = load_scenario(name)
        m = MacroModel.from_scenario(sc, threads=1)
        calls.clear()
        m.simulate(m._params(SortieParams(4.0, 4.0, 0.7, -20.0, sc.layout.height / 2, 2)), 100, t=1.0)
        assert calls == [want], name


# ------------------------------------------------------------------------------- the model
@pytest.mark.parametrize("scheme", ["paper", "upwind", "fine", "accurate"])
def test_model_results_identical_for_every_kernel(uniform, scheme):
    """MacroModel on the paper field: kernel plain / tiled / auto give the same bits (simulate
    and the batch), also with robot failures."""
    from hive_supervisor.bench_macro import _random_params
    plist = _random_params(uniform, 3, seed=11)
    for lam in (0.0, 0.002):
        res = {}
        for kernel in ("plain", "tiled", "auto"):
            m = MacroModel.from_scenario(uniform, scheme=scheme, kernel=kernel, threads=2, failure_rate=lam)
            r = m.simulate(plist[0], 1500)
            res[kernel] = (r.fly, r.hover, r.visits, np.array([r.lost]), m.sortie_visits_batch(plist, 1500))
        for kernel in ("tiled", "auto"):
            for a, b in zip(res[kernel], res["plain"]):
                assert _same(a, b), (kernel, lam)


def test_model_field_16x_identical_and_flush(tmp_path):
    """field-16x: tiled == plain bit for bit for a batch; flush_subnormals within 1e-300."""
    from hive_supervisor.bench_macro import _random_params
    sc = load_scenario("field-16x")
    plist = _random_params(sc, 2, seed=4)
    n = sc.swarm.robots
    plain = MacroModel.from_scenario(sc, kernel="plain", threads=2).sortie_visits_batch(plist, n)
    auto = MacroModel.from_scenario(sc, threads=2, kernel="tiled").sortie_visits_batch(plist, n)
    assert _same(auto, plain)
    fl = MacroModel.from_scenario(sc, threads=2, flush_subnormals=True).sortie_visits_batch(plist, n)
    assert np.max(np.abs(fl - plain)) < 1e-300


def test_flush_zeroes_subnormals_only():
    """flush=True zeroes populations below the smallest normal double, nothing else."""
    rng = np.random.default_rng(3)
    C, S = _random_problem(rng, 6, 8, support="full")
    S[0, 3, 4] = 1e-310
    C[:, 2:5, 3:6] = 0.0                     # the cell and its neighbours do not feed it ...
    C[0, 3, 4] = 0.5                         # ... except itself: 5e-311 after one step
    s0, a0 = _tiled(C, S, 1, 2, flush=False)
    s1, a1 = _tiled(C, S, 1, 2, flush=True)
    assert s0[0, 3, 4] == 0.5 * 1e-310 and s1[0, 3, 4] == 0.0
    s0[0, 3, 4] = 0.0
    assert _same(s1, s0) and _same(a1, a0)
    assert np.max(np.abs(_tiled(C, S, 30, 4, flush=True)[1] - _tiled(C, S, 30, 4)[1])) < 1e-300


# ------------------------------------------------------------------------------- the adjoint
def test_adjoint_with_tiled_kernel_equals_plain_and_finite_differences(uniform):
    """Stored and checkpointed adjoints: tiled forward/segments give the plain kernels'
    visits and gradients bit for bit (paper field, forced tiled), and match central
    finite differences of the model."""
    from conftest import small_scenario
    from hive_supervisor.gradient import SortieAdjoint, continuous_vector, params_from_continuous, surrogate
    sc = small_scenario()
    p_uni = SortieParams(4.0, 4.0, 0.8, -10.0, 40.0, 2).for_rows(uniform.layout.num_rows)
    for scen, n, p in ((uniform, 1500, p_uni), (sc, 300, P_MIX.for_rows(sc.layout.num_rows))):
        mp = MacroModel.from_scenario(scen, kernel="plain", drift=(0.5, -0.7))
        mt = MacroModel.from_scenario(scen, kernel="tiled", drift=(0.5, -0.7))
        target = scen.layout.target_visits_per_cell
        _, dS = surrogate("f2", mp.sortie_visits(p, n), target, width=3.0)
        out = {}
        for label, m in (("plain", mp), ("tiled", mt)):
            for ck in (False, True, 7):
                adj = SortieAdjoint(m, n, checkpoint=ck)
                assert adj._tiled() == (label == "tiled")
                out[label, ck] = adj.value_and_grad(p, dS)
        for ck in (False, True, 7):
            v0, g0 = out["plain", ck]
            v1, g1 = out["tiled", ck]
            assert _same(v1, v0) and _same(g1, g0), ck
            assert _same(v1, mp.sortie_visits(p, n))
    # finite differences (small field, tiled, checkpointed)
    q = sc.layout.num_rows
    m = MacroModel.from_scenario(sc, kernel="tiled", drift=(0.5, -0.7))
    p = P_MIX.for_rows(q)
    target = sc.layout.target_visits_per_cell
    _, dS = surrogate("f2", m.sortie_visits(p, 300), target, width=3.0)
    _, g = SortieAdjoint(m, 300, checkpoint=7, shared_k_hov=False).value_and_grad(p, dS)
    x0 = continuous_vector(p, False)
    for k in range(x0.size):
        h = 1e-4 * max(1.0, abs(x0[k]))
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        L = lambda x: surrogate("f2", m.sortie_visits(params_from_continuous(x, p.switch_row, q), 300), target,
                                width=3.0)[0]
        fd = (L(xp) - L(xm)) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=2e-4, abs=1e-7 * (1 + abs(fd))), (k, g[k], fd)


def test_adjoint_field_16x_tiled_equals_plain():
    """field-16x (checkpointed under 'auto'), tiled: visits and gradient equal the plain path's."""
    from hive_supervisor.bench_macro import _random_params
    from hive_supervisor.gradient import SortieAdjoint, surrogate
    sc = load_scenario("field-16x")
    n = sc.swarm.robots
    mp = MacroModel.from_scenario(sc, kernel="plain")
    ma = MacroModel.from_scenario(sc, kernel="tiled")
    p = ma._params(_random_params(sc, 1, seed=8)[0])
    _, dS = surrogate("f2", mp.sortie_visits(p, n), sc.layout.target_visits_per_cell, width=5.0)
    a_plain, a_auto = SortieAdjoint(mp, n), SortieAdjoint(ma, n)
    assert a_auto._tiled() and not a_plain._tiled() and a_auto.segment_length(ma.steps_per_sortie) == 55
    v0, g0 = a_plain.value_and_grad(p, dS)
    v1, g1 = a_auto.value_and_grad(p, dS)
    assert _same(v1, v0) and _same(g1, g0)


def test_bench_kernels_rows_check_bit_identity():
    """The benchmark's rows (``pollinate bench --big``) carry the identity checks (no timing
    is asserted)."""
    from hive_supervisor.bench_macro import bench_kernels, format_big_tables
    rows = bench_kernels(scenarios=("uniform",), repeats=1)
    assert rows[0]["bit_identical"] is True and rows[0]["flush_max_diff"] < 1e-300
    assert rows[0]["auto"] == "plain"
    assert "uniform: one macro sortie" in format_big_tables(rows, [], [])
