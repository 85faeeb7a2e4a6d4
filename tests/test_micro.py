"""Micro-continuous model (swarm_sim.micro, bee_agent.controller): no ROS.

Statistical tests use fixed seeds, so they are deterministic; every tolerance is stated
as a number of standard errors computed from the model's own law.
"""

import math
import os
import re

import numpy as np
import pytest

from bee_agent.controller import FLYING, HOVERING, LOST, hover_probability_per_cell
from bee_agent.params import SortieParams, load_params_file
from field_world.scenario import load_scenario, scenario_from_mapping
from bee_agent.shares import shard_share
from swarm_sim.micro import HAVE_NUMBA, MicroModel, make_rng, sortie_seed_sequence

PARAMS_DIR = os.path.join(os.path.dirname(__file__), "..", "hive_supervisor", "hive_supervisor", "data", "params")
TABLE2 = load_params_file(os.path.join(PARAMS_DIR, "paper-table-2.yaml"))
TABLE3 = load_params_file(os.path.join(PARAMS_DIR, "paper-table-3.yaml"))

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")
BACKENDS = ["numpy"] + (["numba"] if HAVE_NUMBA else [])


def field_scenario(*, width, height, hive_center, hive_size=(4, 12), row_x, row_width, k_fly=0.2,
                   t_s=150.0, dt=0.05, cell=4):
    """A one-row scenario mapping -> Scenario (rows cover the full height)."""
    raw = {
        "name": "test",
        "field": {
            "domain": {"width": width, "height": height},
            "cell_size": cell,
            "hive": {"center": list(hive_center), "size": list(hive_size)},
            "rows": {"count": 1, "first_x": row_x, "width": row_width, "pitch": row_width, "cultivars": [1]},
        },
        "swarm": {"robots": 100, "k_fly": k_fly, "sortie_duration": t_s, "dt": dt},
        "objective": {"metric": "f1", "sorties": 1, "targets": {"uniform": 10}},
        "bounds": {"k_hov": [0.0001, 1.25], "v": [0.0001, 10], "D": [0, 5],
                   "x_B": [-1e8, 1e8], "y_B": [-1e8, 1e8]},
    }
    return scenario_from_mapping(raw)


def far_row_scenario(t_s):
    """400 x 200 ft, hive at (20, 100), the only row at x in [380, 388]: no flowers
    within reach of the robots in these tests (they never get there)."""
    return field_scenario(width=400, height=200, hive_center=(20, 100), row_x=380, row_width=8, t_s=t_s)


def full_flower_scenario(t_s, k_fly=0.2, dt=0.05):
    """40 x 40 ft entirely covered by one row; the hive in the middle."""
    return field_scenario(width=40, height=40, hive_center=(20, 20), row_x=0, row_width=40, t_s=t_s,
                          k_fly=k_fly, dt=dt)


# ---------------------------------------------------------------------------------------
# seeds, shards, API
# ---------------------------------------------------------------------------------------
def test_seed_sequence_layout():
    ss = sortie_seed_sequence(7, 2, 3, 4)
    assert ss.entropy == 7 and tuple(ss.spawn_key) == (2, 3, 4)
    a = make_rng(7, 2, 3, 4).random(4)
    b = np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=7, spawn_key=(2, 3, 4)))).random(4)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_identical_different_streams_differ(uniform, backend):
    m = MicroModel.from_scenario(uniform, backend=backend)
    p = TABLE2[0]
    kw = dict(seed=11, sortie_index=1, run_index=0, shard_index=0, shard_count=1)
    a = m.run_sortie(p, 300, **kw)
    b = m.run_sortie(p, 300, **kw)
    assert a.dtype == np.float64 and a.shape == (uniform.layout.num_cells,)
    assert np.array_equal(a, b)
    assert np.all(a == np.round(a)) and a.sum() > 0
    for change in ({"seed": 12}, {"sortie_index": 2}, {"run_index": 1}, {"shard_index": 1, "shard_count": 2}):
        c = m.run_sortie(p, 300, **{**kw, **change})
        assert not np.array_equal(a, c), change


def test_shard_share_sums_to_n():
    for n in (0, 1, 7, 1500, 1501, 99991):
        for k in (1, 2, 3, 7, 16):
            shares = [shard_share(n, i, k) for i in range(k)]
            assert sum(shares) == n
            assert max(shares) - min(shares) <= 1
    with pytest.raises(ValueError):
        shard_share(10, 3, 3)


def test_sharded_run_sums_shards(uniform):
    m = MicroModel.from_scenario(uniform)
    p = TABLE2[1]
    n, kk = 301, 4
    parts = [m.simulate(p, n, seed=5, sortie_index=2, shard_index=k, shard_count=kk) for k in range(kk)]
    assert sum(r.n_robots for r in parts) == n
    assert [r.n_robots for r in parts] == [76, 75, 75, 75]
    for r in parts:
        assert r.n_flying + r.n_hovering + r.n_lost == r.n_robots
    total = m.run_sortie_sharded(p, n, seed=5, sortie_index=2, shard_count=kk)
    assert np.array_equal(total, sum(r.visits for r in parts))


def test_run_many_rows_are_runs(uniform):
    m = MicroModel.from_scenario(uniform)
    out = m.run_many(TABLE2[0], 100, 3, seed=2, sortie_index=1)
    assert out.shape == (3, uniform.layout.num_cells)
    for r in range(3):
        assert np.array_equal(out[r], m.run_sortie(TABLE2[0], 100, seed=2, sortie_index=1, run_index=r))
    assert not np.array_equal(out[0], out[1])


@pytest.mark.parametrize("backend", BACKENDS)
def test_run_many_on_threads_equals_serial(uniform, backend):
    m = MicroModel.from_scenario(uniform, backend=backend)
    serial = m.run_many(TABLE2[1], 400, 5, seed=9, sortie_index=2, threads=1)
    assert np.array_equal(m.run_many(TABLE2[1], 400, 5, seed=9, sortie_index=2, threads=2), serial)
    assert np.array_equal(m.run_many(TABLE2[1], 400, 5, seed=9, sortie_index=2, threads=8), serial)
    for bad in ({"runs": 0}, {"threads": 0}):
        kw = {"runs": 5, "threads": 1, **bad}
        with pytest.raises(ValueError, match=next(iter(bad))):
            m.run_many(TABLE2[1], 400, kw["runs"], seed=9, threads=kw["threads"])


def test_result_bookkeeping(uniform):
    m = MicroModel.from_scenario(uniform)
    r = m.simulate(TABLE2[0], 200, seed=1, return_positions=True)
    assert r.steps == 3000 and r.t_simulated == pytest.approx(150.0)
    assert r.n_robots == 200 and r.n_lost == 0
    assert r.n_flying == np.count_nonzero(r.state == FLYING)
    assert r.n_hovering == np.count_nonzero(r.state == HOVERING)
    # hovering robots sit on flowers
    lay = uniform.layout
    hov = r.state == HOVERING
    assert np.all(lay.row_of_cell[lay.cell_index(r.x[hov], r.y[hov])] > 0)
    # start positions inside the hive
    assert np.all(lay.hive.contains(r.x0, r.y0))


def test_hover_table(uniform):
    lay = uniform.layout
    k = np.arange(1, 11) * 0.1
    t = hover_probability_per_cell(lay, k, 0.05)
    assert t.shape == (lay.num_cells + 1,) and t[-1] == 0.0
    assert np.all(t[:-1][lay.row_of_cell == 0] == 0.0)
    for j in range(1, 11):
        assert np.allclose(t[:-1][lay.row_of_cell == j], k[j - 1] * 0.05)
    assert t[lay.cell_index(-5.0, 50.0)] == 0.0            # outside -> the extra entry
    with pytest.raises(ValueError):
        hover_probability_per_cell(lay, [30.0], 0.05)       # k_hov dt > 1


def test_bad_arguments(uniform):
    with pytest.raises(ValueError):
        MicroModel.from_scenario(uniform, boundary="reflecting")
    with pytest.raises(ValueError):
        MicroModel.from_scenario(uniform, backend="cuda")
    nan = float("nan")
    for kw, named in [({"wind": (nan, 0.0)}, "wind[0]"), ({"wind": (0.0, float("inf"))}, "wind[1]"),
                      ({"wind": (1.0,)}, "wind"), ({"dt": nan}, "dt"), ({"dt": 0.0}, "dt"),
                      ({"sortie_duration": nan}, "sortie_duration"), ({"k_fly": nan}, "k_fly")]:
        with pytest.raises(ValueError, match=re.escape(named)):
            MicroModel.from_scenario(uniform, **kw)


# ---------------------------------------------------------------------------------------
# motion: eq. (2)
# ---------------------------------------------------------------------------------------
def test_pure_diffusion_variance():
    """Speed 0, no flowers in reach: displacement ~ N(0, 2 D t) per axis."""
    t, d, n = 10.0, 4.0, 20000
    sc = far_row_scenario(t)
    m = MicroModel.from_scenario(sc, wind=(0.0, 0.0))
    p = SortieParams(0.0, d, [1.0], 0.0, 0.0, 1)
    r = m.simulate(p, n, seed=3, return_positions=True)
    assert r.visits.sum() == 0 and r.n_flying == n
    var = 2 * d * t
    for disp in (r.x - r.x0, r.y - r.y0):
        assert abs(disp.mean()) < 5 * math.sqrt(var / n)
        # the sample variance of n normals has relative standard error sqrt(2 / (n - 1))
        assert abs(disp.var(ddof=1) / var - 1) < 5 * math.sqrt(2 / (n - 1))
    # and x, y independent
    assert abs(np.corrcoef(r.x - r.x0, r.y - r.y0)[0, 1]) < 5 / math.sqrt(n)


def test_diffusion_variance_is_not_trivially_passing():
    """The same check rejects a wrong D (guards the test above)."""
    t, n = 10.0, 20000
    m = MicroModel.from_scenario(far_row_scenario(t))
    r = m.simulate(SortieParams(0.0, 4.4, [1.0], 0.0, 0.0, 1), n, seed=3, return_positions=True)
    assert abs((r.x - r.x0).var(ddof=1) / (2 * 4.0 * t) - 1) > 5 * math.sqrt(2 / (n - 1))


@pytest.mark.parametrize("wind", [(0.0, 0.0), (1.0, -2.0)])
def test_constant_drift(wind):
    """Beacon far to the west on the hive's axis: v(q) = (v, 0) (eq. 1); mean moves at v + wind."""
    t, d, v, n = 10.0, 4.0, 3.0, 20000
    sc = far_row_scenario(t)
    m = MicroModel.from_scenario(sc, wind=wind)
    p = SortieParams(v, d, [1.0], -1.0e9, 100.0, 1)
    r = m.simulate(p, n, seed=4, return_positions=True)
    assert r.visits.sum() == 0
    se = math.sqrt(2 * d * t / n)
    assert abs((r.x - r.x0).mean() - (v + wind[0]) * t) < 5 * se
    assert abs((r.y - r.y0).mean() - wind[1] * t) < 5 * se


# ---------------------------------------------------------------------------------------
# hover / fly: the two-state chain
# ---------------------------------------------------------------------------------------
def chain_visit_law(p, q, steps):
    """Exact law of one robot's visit count for the step order "hover test on robots
    flying at the step, resume test on robots hovering since before it", starting
    flying: returns (mean, variance, P(hovering at the end))."""
    f = np.zeros(steps + 1)   # P(flying, c visits so far)
    h = np.zeros(steps + 1)   # P(hovering, c visits so far)
    f[0] = 1.0
    for _ in range(steps):
        nf = f * (1 - p) + h * q
        nh = h * (1 - q)
        nh[1:] += f[:-1] * p
        f, h = nf, nh
    c = np.arange(steps + 1)
    pr = f + h
    mean = float((c * pr).sum())
    return mean, float((c * c * pr).sum() - mean ** 2), float(h.sum())


def test_chain_law_closed_form():
    """The DP mean equals the closed form p * sum_n f_n, f_n = f* + (1 - f*) r^n."""
    p, q, s = 0.05, 0.01, 3000
    mean, var, hov = chain_visit_law(p, q, s)
    fs = q / (p + q)
    r = 1 - p - q
    closed = p * (s * fs + (1 - fs) * (1 - r ** s) / (p + q))
    assert mean == pytest.approx(closed, rel=1e-12)
    assert hov == pytest.approx(1 - fs - (1 - fs) * r ** s, rel=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("k_hov", [0.3, 1.25])
def test_hover_fly_chain(backend, k_hov):
    """Speed 0, D 0, a field of flowers: visits match the exact discrete chain within
    3 sigma, and the hovering fraction tends to k_hov / (k_hov + k_fly)."""
    k_fly, dt, t_s, n = 0.2, 0.05, 60.0, 20000
    m = MicroModel.from_scenario(full_flower_scenario(t_s, k_fly=k_fly, dt=dt), backend=backend)
    r = m.simulate(SortieParams(0.0, 0.0, [k_hov], 0.0, 0.0, 1), n, seed=9)
    p, q = k_hov * dt, k_fly * dt
    mean1, var1, hov1 = chain_visit_law(p, q, m.steps)
    total = r.visits.sum()
    assert abs(total - n * mean1) < 3 * math.sqrt(n * var1), (total, n * mean1)
    assert abs(r.n_hovering - n * hov1) < 3 * math.sqrt(n * hov1 * (1 - hov1))
    # after t_s = 60 s >> 1 / (k_hov + k_fly) the chain is stationary: p / (p + q)
    stationary = k_hov / (k_hov + k_fly)
    assert hov1 == pytest.approx(stationary, abs=1e-4)
    # the continuous-time visit rate k_hov k_fly / (k_hov + k_fly) is the small-dt limit:
    rate_ct = k_hov * k_fly / (k_hov + k_fly)
    assert mean1 / t_s == pytest.approx(rate_ct, rel=0.2)


def test_hover_fly_chain_rejects_other_step_order():
    """The exact law above distinguishes step orders: allowing a robot to resume in
    the step it started hovering would give a mean about 1 % higher: more than 3 sigma
    at the N of :func:`test_hover_fly_chain`."""
    p, q, s, n = 1.25 * 0.05, 0.2 * 0.05, 1200, 20000
    mean_ours, var_ours, _ = chain_visit_law(p, q, s)
    # alternative: hover then resume in the same step (the hover can end at once)
    f = 1.0
    alt = 0.0
    for _ in range(s):
        alt += f * p
        f = f * (1 - p) + (1 - f) * q + f * p * q
    assert abs(n * alt - n * mean_ours) > 3 * math.sqrt(n * var_ours)


def test_mean_error_shrinks_like_inverse_sqrt_runs(uniform):
    """Difference of two independent K-run means vs two 4K-run means: RMS ratio ~ 2."""
    m = MicroModel.from_scenario(uniform)
    k = 4
    runs = m.run_many(TABLE2[0], 300, 10 * k, seed=21)
    a_k, b_k = runs[:k].mean(0), runs[k:2 * k].mean(0)
    a_4k, b_4k = runs[2 * k:6 * k].mean(0), runs[6 * k:].mean(0)
    cells = runs.mean(0) > 0.5
    assert cells.sum() > 100
    rms_k = math.sqrt(np.mean((a_k - b_k)[cells] ** 2))
    rms_4k = math.sqrt(np.mean((a_4k - b_4k)[cells] ** 2))
    assert 1.6 < rms_k / rms_4k < 2.5, rms_k / rms_4k


# ---------------------------------------------------------------------------------------
# backends
# ---------------------------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("case", ["table2", "table3-rows", "wind", "absorbing", "radial-everywhere"])
def test_backends_bit_identical(uniform, case):
    sc = uniform
    p = TABLE2[0]
    kw = {}
    n = 400
    if case == "table3-rows":
        p = TABLE3[1]
    elif case == "wind":
        sc = load_scenario("wind")
    elif case == "absorbing":
        kw = {"boundary": "absorbing"}
    elif case == "radial-everywhere":
        p = TABLE2[1]   # r_v = 10: eq. (1)'s radial branch over most of the field
    out = {}
    for be in ("numpy", "numba"):
        m = MicroModel.from_scenario(sc, backend=be, **kw)
        out[be] = m.simulate(p, n, seed=33, sortie_index=2, run_index=1, return_positions=True)
    a, b = out["numpy"], out["numba"]
    assert np.array_equal(a.visits, b.visits)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.y, b.y) and np.array_equal(a.state, b.state)
    assert (a.n_flying, a.n_hovering, a.n_lost) == (b.n_flying, b.n_hovering, b.n_lost)
    if case == "absorbing":
        assert a.n_lost > 0


@needs_numba
def test_inline_pcg64_reproduces_numpy():
    from swarm_sim import _micro_kernels as K
    for seed in (0, 1, 2):
        ss = sortie_seed_sequence(seed, 1, 0, 0)
        st = K.pcg64_state_to_array(np.random.Generator(np.random.PCG64(ss)).bit_generator)
        ref = np.random.Generator(np.random.PCG64(ss))
        assert np.array_equal(K.pcg64_doubles(st.copy(), 100000), ref.random(100000))
        ref = np.random.Generator(np.random.PCG64(ss))
        want = ref.standard_normal(200000)        # includes ~1400 slow-path draws
        assert np.array_equal(K.pcg64_normals(st.copy(), 200000), want)
        st2 = st.copy()
        assert np.array_equal(K.pcg64_normal_pairs(st2, 100000), want)
        assert np.array_equal(st2, K.pcg64_state_to_array(ref.bit_generator))


@needs_numba
def test_fast_hypot_matches_libm():
    from swarm_sim import _micro_kernels as K
    if not K.hypot_matches_libm():
        pytest.skip("this C library's hypot differs from glibc's algorithm; kernel uses libm")
    rng = np.random.default_rng(5)
    a = rng.standard_normal(10 ** 6) * 50
    b = rng.standard_normal(10 ** 6) * 50
    assert np.array_equal(K.hypot_many(a, b, True), np.hypot(a, b))


# ---------------------------------------------------------------------------------------
# boundary, wind
# ---------------------------------------------------------------------------------------
def test_absorbing_boundary_loses_robots():
    t_s, n = 150.0, 2000
    sc = full_flower_scenario(t_s)
    p = SortieParams(0.0, 5.0, [0.5], 0.0, 0.0, 1)
    ab = MicroModel.from_scenario(sc, boundary="absorbing").simulate(p, n, seed=8, return_positions=True)
    ub = MicroModel.from_scenario(sc, boundary="unbounded").simulate(p, n, seed=8, return_positions=True)
    assert ab.n_flying + ab.n_hovering + ab.n_lost == n
    assert ab.n_lost > n // 2 and ub.n_lost == 0
    lost = ab.state == LOST
    assert np.all(sc.layout.cell_index(ab.x[lost], ab.y[lost]) < 0)     # lost outside the domain
    # unbounded robots come back and keep visiting: far more visits
    assert ub.visits.sum() > 1.5 * ab.visits.sum()
    assert np.any(sc.layout.cell_index(ub.x, ub.y) < 0)                  # some are outside now


def test_wind_shifts_visits_south_east():
    """A field of flowers, robots diffusing from the hive (v = 0): the wind [1, -2]
    carries them, so the visit centroid moves south-east, by wind * (mean flight time
    before a visit): dy/dx = -2."""
    sc = field_scenario(width=200, height=200, hive_center=(100, 100), row_x=0, row_width=200, t_s=30.0)
    lay = sc.layout
    xc, yc = lay.cell_centers()
    p = SortieParams(0.0, 3.0, [0.5], 0.0, 0.0, 1)
    calm = MicroModel.from_scenario(sc, wind=(0.0, 0.0)).run_sortie(p, 4000, seed=4)
    windy = MicroModel.from_scenario(sc, wind=(1.0, -2.0)).run_sortie(p, 4000, seed=4)

    def centroid(v):
        return (v * xc).sum() / v.sum(), (v * yc).sum() / v.sum()

    (x0, y0), (x1, y1) = centroid(calm), centroid(windy)
    dx, dy = x1 - x0, y1 - y0
    assert dx > 1.0 and dy < -2.0, (dx, dy)
    assert dy / dx == pytest.approx(-2.0, rel=0.05)


def test_wind_moves_paper_field_visits_south(uniform):
    """In the paper's field (Table IV, sortie 1 parameters) the wind pushes the visits
    south; the eastward component is not visible in the whole-field centroid because
    the wind carries robots out across the southern edge before they reach the east."""
    wind_params = load_params_file(os.path.join(PARAMS_DIR, "paper-table-4.yaml"))[0]
    lay = uniform.layout
    xc, yc = lay.cell_centers()
    calm = MicroModel.from_scenario(uniform, wind=(0.0, 0.0)).run_sortie(wind_params, 1000, seed=4)
    windy = MicroModel.from_scenario(uniform, wind=(1.0, -2.0)).run_sortie(wind_params, 1000, seed=4)
    y0 = (calm * yc).sum() / calm.sum()
    y1 = (windy * yc).sum() / windy.sum()
    assert y1 < y0 - 10.0, (y0, y1)
    south = yc < 50
    assert windy[south].sum() / windy.sum() > calm[south].sum() / calm.sum() + 0.2


# ---------------------------------------------------------------------------------------
# robots in blocks (one sortie on every core)
# ---------------------------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("boundary", ["unbounded", "absorbing"])
def test_blocks_are_deterministic_for_any_thread_count_and_match_numpy(boundary):
    """blocks=B: the same visits and robots for 1, 2 or 3 threads, equal to the numpy reference
    flown with the same block streams; block b flies shard_share(n, b, B) robots from the stream
    (seed, sortie, run, shard, b); unblocked results (blocks=None) are not those."""
    from swarm_sim.micro import block_seed_sequence

    sc = load_scenario("wind")
    p = TABLE2[0]
    kw = dict(seed=9, sortie_index=2, run_index=1, shard_index=1, shard_count=2, return_positions=True)
    B = 3
    runs = [MicroModel.from_scenario(sc, blocks=B, boundary=boundary, backend="numba").simulate(p, 901, threads=t, **kw)
            for t in (1, 2, 3)]
    ref = MicroModel.from_scenario(sc, blocks=B, boundary=boundary, backend="numpy").simulate(p, 901, threads=2, **kw)
    for r in runs + [ref]:
        assert r.n_robots == 450 and r.n_flying + r.n_hovering + r.n_lost == 450
        for k in ("visits", "x", "y", "state", "x0", "y0"):
            assert np.array_equal(getattr(r, k), getattr(runs[0], k)), k
    # block 1 is its own stream: an unblocked model flying that block's robots from it
    one = MicroModel.from_scenario(sc, boundary=boundary, backend="numba")
    rng = np.random.Generator(np.random.PCG64(block_seed_sequence(9, 2, 1, 1, 1)))
    v1, x1, *_ = one._fly(p.for_rows(sc.layout.num_rows), shard_share(450, 1, B), rng, one.steps, False)
    assert np.array_equal(runs[0].x[150:300], x1)
    plain = MicroModel.from_scenario(sc, boundary=boundary).simulate(p, 901, **kw)
    assert not np.array_equal(plain.visits, runs[0].visits)
    assert runs[0].visits.sum() == pytest.approx(plain.visits.sum(), rel=0.1)   # same law, other draws


def test_blocks_option_is_validated():
    sc = load_scenario("uniform")
    for bad in (0, -2, 1.5, True, "3"):
        with pytest.raises(ValueError, match="blocks"):
            MicroModel.from_scenario(sc, blocks=bad)
    with pytest.raises(ValueError, match="threads"):
        MicroModel.from_scenario(sc, blocks=2).simulate(TABLE2[0], 10, seed=0, threads=0)


@pytest.mark.parametrize("boundary", ["unbounded", "absorbing"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_progress_hook_changes_no_result(uniform, backend, boundary):
    """The live-view hook (``progress=(every, callback)``) pauses the time loop every ``every``
    steps: visits, end positions and states are bit-identical to a call without it, the
    callback sees the steps done (every ``every``, then the last), and its final snapshot is the
    end position of every robot not lost; both backends report the same snapshots."""
    m = MicroModel.from_scenario(uniform, backend=backend, boundary=boundary)
    p = TABLE2[0]
    kw = dict(seed=5, sortie_index=2, shard_index=1, shard_count=2, return_positions=True)
    ref = m.simulate(p, 400, **kw)
    snaps = []
    res = m.simulate(p, 400, progress=(7, lambda step, ids, x, y: snaps.append((step, ids.copy(), x.copy(), y.copy()))),
                     **kw)
    assert np.array_equal(res.visits, ref.visits) and res.visits.sum() > 0
    assert np.array_equal(res.x, ref.x) and np.array_equal(res.y, ref.y) and np.array_equal(res.state, ref.state)
    assert [s[0] for s in snaps] == list(range(7, m.steps, 7)) + ([m.steps] if m.steps % 7 else [])
    step, ids, x, y = snaps[-1]
    alive = np.flatnonzero(ref.state != LOST)
    order = np.argsort(ids)
    assert np.array_equal(ids[order], alive)
    assert np.array_equal(x[order], ref.x[alive]) and np.array_equal(y[order], ref.y[alive])
    assert not np.array_equal(snaps[0][2], snaps[-1][2])           # the robots moved in between
    if backend == "numba":
        other = []
        MicroModel.from_scenario(uniform, backend="numpy", boundary=boundary).simulate(
            p, 400, progress=(7, lambda step, ids, x, y: other.append((step, ids.copy(), x.copy(), y.copy()))), **kw)
        for a, b in zip(snaps, other, strict=True):
            assert a[0] == b[0] and all(np.array_equal(u, v) for u, v in zip(a[1:], b[1:]))
    with pytest.raises(ValueError, match="progress"):
        m.simulate(p, 10, seed=1, progress=(0, print))
