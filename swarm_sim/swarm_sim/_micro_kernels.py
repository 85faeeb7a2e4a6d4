"""Compiled (numba) twin of the micro model's time loop; see :mod:`swarm_sim.micro`.

This module only imports if numba does. :func:`sortie_kernel` is a transcription of
the numpy path -- eq. (1) as in :func:`bee_agent.velocity.velocity_field`, eq. (2), and
the controller rules and list bookkeeping of :mod:`bee_agent.controller`
-- as loops over the flying and hovering lists inside a loop over steps. It consumes
the random numbers in exactly the order the numpy path does and evaluates every
floating-point expression in the same order (no fastmath, hence no FMA contraction),
so both backends give bit-identical results; the test suite checks this.

Random numbers. numba can take a ``numpy.random.Generator`` into an njit function, and
its ``standard_normal``/``random`` reproduce numpy's streams exactly (checked), but each
draw is a call through the bit generator's function pointer (about 7.8 ns per normal
and 6.4 ns per uniform here). The kernel instead copies the PCG64 state out of the
Generator, advances it inline -- numpy's PCG64 is the 128-bit LCG with the XSL-RR
output, done with an LLVM ``i128`` intrinsic -- and draws normals with numpy's own
ziggurat (same tables, same branches, ``random_standard_normal``), about 5.5 and 3 ns;
the final state is written back into the Generator, so the Generator ends exactly
where numpy's own draws would have left it.

Note on numba performance: every helper that is called (not inlined) inside the hot
loop takes scalars only; passing arrays to a non-inlined njit call makes numba emit
reference counting (atomic increments) in every iteration, which cost 10x here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from llvmlite import ir

from bee_agent.controller import FAILED, LOST

try:  # numpy's ziggurat tables, as shipped with numba's Generator support
    from numba.np.random._constants import (ki_double, wi_double, fi_double,
                                            ziggurat_nor_r, ziggurat_nor_inv_r)
    KI = np.asarray(ki_double, dtype=np.uint64)
    WI = np.asarray(wi_double, dtype=np.float64)
    FI = np.asarray(fi_double, dtype=np.float64)
    ZIG_R = float(ziggurat_nor_r)
    ZIG_INV_R = float(ziggurat_nor_inv_r)
    HAVE_TABLES = True
except Exception:  # pragma: no cover - depends on numba internals
    KI = np.zeros(256, dtype=np.uint64)
    WI = np.zeros(256)
    FI = np.zeros(256)
    ZIG_R = ZIG_INV_R = 0.0
    HAVE_TABLES = False

_LOST = np.int8(LOST)
_FAILED = np.int8(FAILED)

# ---------------------------------------------------------------------------------------
# numpy's PCG64 and ziggurat, inline
# ---------------------------------------------------------------------------------------
@intrinsic
def _muladd128(typingctx, a_hi, a_lo, m_hi, m_lo, b_hi, b_lo):
    """``a * m + b (mod 2**128)`` on (hi, lo) uint64 pairs, in LLVM ``i128``."""
    u64 = types.uint64
    sig = types.UniTuple(u64, 2)(u64, u64, u64, u64, u64, u64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        c64 = ir.Constant(i128, 64)

        def join(hi, lo):
            return builder.or_(builder.shl(builder.zext(hi, i128), c64), builder.zext(lo, i128))

        a = join(args[0], args[1])
        m = join(args[2], args[3])
        b = join(args[4], args[5])
        r = builder.add(builder.mul(a, m), b)
        lo = builder.trunc(r, ir.IntType(64))
        hi = builder.trunc(builder.lshr(r, c64), ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, (hi, lo))

    return sig, codegen


_M128 = (1 << 128) - 1
_MUL = 0x2360ED051FC65DA44385DF649FCCF645          # numpy's PCG_DEFAULT_MULTIPLIER_128
_MUL2 = (_MUL * _MUL) & _M128                      # two LCG steps at once: s*MUL^2 + inc*(MUL+1)
MUL_HI, MUL_LO = np.uint64(_MUL >> 64), np.uint64(_MUL & ((1 << 64) - 1))
MUL2_HI, MUL2_LO = np.uint64(_MUL2 >> 64), np.uint64(_MUL2 & ((1 << 64) - 1))


@njit(inline="always")
def _pcg_step(s_hi, s_lo, i_hi, i_lo):
    """128-bit LCG step of numpy's PCG64: ``s = s * MUL + inc (mod 2**128)``."""
    return _muladd128(s_hi, s_lo, MUL_HI, MUL_LO, i_hi, i_lo)


@njit(inline="always")
def _pcg_output(hi, lo):
    """XSL-RR output of numpy's PCG64 (``pcg_output_xsl_rr_128_64``)."""
    v = hi ^ lo
    rot = hi >> np.uint64(58)
    return (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))


@njit(inline="always")
def _pcg_next(s_hi, s_lo, i_hi, i_lo):
    """One ``next_uint64`` of numpy's PCG64: step the LCG, then the XSL-RR output.

    Returns ``(new_s_hi, new_s_lo, value)``. Scalars only (no arrays), so that numba
    emits no reference counting in the hot loop.
    """
    hi, lo = _pcg_step(s_hi, s_lo, i_hi, i_lo)
    return hi, lo, _pcg_output(hi, lo)


@njit(inline="always")
def _u64_to_double(r):
    """numpy's ``next_double``: the top 53 bits scaled to [0, 1)."""
    return np.int64(r >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(inline="always")
def _pcg_double(s_hi, s_lo, i_hi, i_lo):
    """``Generator.random()``: returns ``(new_s_hi, new_s_lo, u)``."""
    s_hi, s_lo, r = _pcg_next(s_hi, s_lo, i_hi, i_lo)
    return s_hi, s_lo, _u64_to_double(r)


@njit
def _normal_slow(s_hi, s_lo, i_hi, i_lo, idx, rabs, x, fi_lo, fi_hi, zig_r, zig_inv_r):
    """Rare branches of numpy's ``random_standard_normal`` (about 0.7 % of draws).

    Returns ``(accepted, value, new_s_hi, new_s_lo)``; on rejection the caller draws
    again from the top. Scalar arguments only (see :func:`_pcg_next`).
    """
    if idx == 0:
        while True:
            s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
            xx = -zig_inv_r * math.log1p(-u)
            s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
            yy = -math.log1p(-u)
            if yy + yy > xx * xx:
                if ((rabs >> np.uint64(8)) & np.uint64(1)) != np.uint64(0):
                    return True, -(zig_r + xx), s_hi, s_lo
                return True, zig_r + xx, s_hi, s_lo
    s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
    if ((fi_lo - fi_hi) * u + fi_hi) < math.exp(-0.5 * x * x):
        return True, x, s_hi, s_lo
    return False, 0.0, s_hi, s_lo


@njit(inline="always")
def _zig_fast(r):
    """First stage of numpy's ziggurat on one 64-bit draw ``r``.

    Returns ``(x, accepted, idx, rabs)``; ``accepted`` (99.3 %) means ``x`` is the normal.
    """
    idx = np.intp(r & np.uint64(0xFF))
    r = r >> np.uint64(8)
    sign = r & np.uint64(1)
    rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
    x = np.int64(rabs) * WI[idx]
    if sign != np.uint64(0):
        x = -x
    return x, rabs < KI[idx], idx, rabs


@njit(inline="always")
def _zig_finish(s_hi, s_lo, i_hi, i_lo, x, idx, rabs):
    """Continue numpy's ziggurat loop after the first stage rejected a draw."""
    while True:
        fi_lo = FI[idx - 1] if idx > 0 else 0.0
        ok, val, s_hi, s_lo = _normal_slow(s_hi, s_lo, i_hi, i_lo, idx, rabs, x, fi_lo, FI[idx],
                                           ZIG_R, ZIG_INV_R)
        if ok:
            return s_hi, s_lo, val
        s_hi, s_lo, r = _pcg_next(s_hi, s_lo, i_hi, i_lo)
        x, acc, idx, rabs = _zig_fast(r)
        if acc:
            return s_hi, s_lo, x


@njit(inline="always")
def _pcg_normal(s_hi, s_lo, i_hi, i_lo):
    """``Generator.standard_normal()`` (numpy's ziggurat, same tables and branches).

    Returns ``(new_s_hi, new_s_lo, z)``.
    """
    s_hi, s_lo, r = _pcg_next(s_hi, s_lo, i_hi, i_lo)
    x, acc, idx, rabs = _zig_fast(r)
    if acc:
        return s_hi, s_lo, x
    return _zig_finish(s_hi, s_lo, i_hi, i_lo, x, idx, rabs)


@njit(inline="always")
def _pcg_normal_pair(s_hi, s_lo, i_hi, i_lo, c2_hi, c2_lo):
    """Two consecutive ``Generator.standard_normal()`` draws, ``(s_hi, s_lo, z1, z2)``.

    The same numbers as two calls of :func:`_pcg_normal`, but the states one and two
    LCG steps ahead are computed side by side (``s*MUL + inc`` and
    ``s*MUL^2 + c2`` with ``c2 = inc*(MUL + 1)``), which halves the serial dependency
    chain through the 128-bit multiply. If the first draw needs the ziggurat's slow
    path, the speculative second state is discarded and drawing continues serially.
    """
    a_hi, a_lo = _muladd128(s_hi, s_lo, MUL_HI, MUL_LO, i_hi, i_lo)
    b_hi, b_lo = _muladd128(s_hi, s_lo, MUL2_HI, MUL2_LO, c2_hi, c2_lo)
    x1, acc1, idx1, rabs1 = _zig_fast(_pcg_output(a_hi, a_lo))
    if acc1:
        x2, acc2, idx2, rabs2 = _zig_fast(_pcg_output(b_hi, b_lo))
        if acc2:
            return b_hi, b_lo, x1, x2
        s_hi, s_lo, z2 = _zig_finish(b_hi, b_lo, i_hi, i_lo, x2, idx2, rabs2)
        return s_hi, s_lo, x1, z2
    s_hi, s_lo, z1 = _zig_finish(a_hi, a_lo, i_hi, i_lo, x1, idx1, rabs1)
    s_hi, s_lo, z2 = _pcg_normal(s_hi, s_lo, i_hi, i_lo)
    return s_hi, s_lo, z1, z2


@njit(inline="always")
def _pair_increment(i_hi, i_lo):
    """``c2 = inc * (MUL + 1)`` for :func:`_pcg_normal_pair`."""
    return _muladd128(i_hi, i_lo, MUL_HI, MUL_LO, i_hi, i_lo)


@njit(cache=True)
def pcg64_doubles(st, n):
    """``n`` draws of ``Generator.random()`` from state ``st`` (advanced in place; tests)."""
    out = np.empty(n)
    s_hi, s_lo, i_hi, i_lo = st[0], st[1], st[2], st[3]
    for i in range(n):
        s_hi, s_lo, out[i] = _pcg_double(s_hi, s_lo, i_hi, i_lo)
    st[0] = s_hi
    st[1] = s_lo
    return out


@njit(cache=True)
def pcg64_normals(st, n):
    """``n`` draws of ``Generator.standard_normal()`` from state ``st`` (in place; tests)."""
    out = np.empty(n)
    s_hi, s_lo, i_hi, i_lo = st[0], st[1], st[2], st[3]
    for i in range(n):
        s_hi, s_lo, out[i] = _pcg_normal(s_hi, s_lo, i_hi, i_lo)
    st[0] = s_hi
    st[1] = s_lo
    return out


@njit(cache=True)
def pcg64_normal_pairs(st, n_pairs):
    """``2 n_pairs`` normals drawn pairwise (:func:`_pcg_normal_pair`; tests)."""
    out = np.empty(2 * n_pairs)
    s_hi, s_lo, i_hi, i_lo = st[0], st[1], st[2], st[3]
    c2_hi, c2_lo = _pair_increment(i_hi, i_lo)
    for i in range(n_pairs):
        s_hi, s_lo, out[2 * i], out[2 * i + 1] = _pcg_normal_pair(s_hi, s_lo, i_hi, i_lo, c2_hi, c2_lo)
    st[0] = s_hi
    st[1] = s_lo
    return out


# ---------------------------------------------------------------------------------------
# hypot, as the C library computes it (eq. (1) needs ||q - q_B||)
# ---------------------------------------------------------------------------------------
@njit(inline="always")
def _hypot(x, y, fast):
    """``hypot(x, y)``, bit-identical to the C library's (hence to ``np.hypot``).

    ``velocity_field`` uses ``np.hypot``, which calls libm's ``hypot``; glibc's (2.35+,
    no-FMA build) costs ~24 ns here. With ``fast`` the common case is computed with
    glibc's own algorithm (sqrt of the sum of squares, then one correction step; see
    glibc ``sysdeps/ieee754/dbl-64/e_hypot.c``), branch-free, in ~10 ns; extreme
    ranges go to libm. :func:`hypot_matches_libm` decides ``fast`` at import by
    comparing against libm, so on another C library the kernel simply calls libm.
    """
    if not fast:
        return math.hypot(x, y)
    x = abs(x)
    y = abs(y)
    ax = y if x < y else x
    ay = x if x < y else y
    if ax > 1e150 or ay < 1e-150 or ay <= ax * 2.220446049250313e-16:
        return math.hypot(ax, ay)
    h = math.sqrt(ax * ax + ay * ay)
    d1 = h - ay
    t1a = ax * (2.0 * d1 - ax)
    t2a = (d1 - 2.0 * (ax - ay)) * d1
    d2 = h - ax
    t1b = 2.0 * d2 * (ax - 2.0 * ay)
    t2b = (4.0 * d2 - ay) * ay + d2 * d2
    c = h <= 2.0 * ay
    t1 = t1a if c else t1b
    t2 = t2a if c else t2b
    return h - (t1 + t2) / (2.0 * h)


@njit(cache=True)
def hypot_many(a, b, fast):
    """:func:`_hypot` over arrays (for the self-check and the tests)."""
    out = np.empty(a.size)
    for i in range(a.size):
        out[i] = _hypot(a[i], b[i], fast)
    return out


def hypot_matches_libm(n=20000, seed=12345) -> bool:
    """True if the fast :func:`_hypot` equals ``np.hypot`` bit for bit on a sample of
    ``n`` points at several scales (takes about a millisecond)."""
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-3, 6, n)
    a = rng.standard_normal(n) * scale
    b = rng.standard_normal(n) * scale * rng.random(n)
    return bool(np.array_equal(hypot_many(a, b, True), np.hypot(a, b)))


@njit(cache=True, nogil=True)
def sortie_kernel(st, f_id, f_x, f_y, h_id, h_x, h_y, counts, s_id, s_x, s_y, cbuf, x, y, state,
                  visits, n_steps, dt, sigma, speed, bx, by, switch_x, wx, wy, ox, oy, l, nx, ny,
                  table, p_resume, absorbing, fast_hypot, p_fail, ev_id, ev_cell, ev_n):
    """Run ``n_steps`` steps of the micro model in place; returns the steps run.

    ``st``: PCG64 state, uint64 (4,) = state hi, state lo, inc hi, inc lo (advanced in
    place). ``(f_id, f_x, f_y)``: the flying list (robot id and position, in list
    order) in its first ``counts[0]`` entries; ``(h_id, h_x, h_y)``: the hovering list,
    ``counts[1]`` entries; all (N,) buffers, updated in place with ``counts``.
    ``s_id, s_x, s_y, cbuf``: (N,) scratch (this step's starters; cells of the flying
    list). ``x, y, state``: per robot, written only for robots that get lost.
    ``visits``: (M,) float64, incremented. ``table``: (M + 1,) hover probabilities per
    cell. The rest are the scalars of eqs. (1)-(2) and of the layout's grid (cell
    lookup as in ``FieldLayout.cell_index``: ``floor((x - x0) / l)``).

    Failures (``p_fail = lambda dt > 0``): first in every step one uniform per flying robot
    (flying-list order), then one per hovering robot (hovering-list order); a robot with
    ``u < p_fail`` fails (state FAILED, position written, leaves the lists). Every visit
    is logged as ``(ev_id, ev_cell)[ev_n[0]]``; when the log could overflow in a step (it
    has fewer than ``n_fly`` free entries) the kernel stops before that step and returns
    the steps run, so the caller can grow the log and continue. ``p_fail = 0``: no draws,
    no log (the streams of a run without failures).
    """
    s_hi, s_lo, i_hi, i_lo = st[0], st[1], st[2], st[3]
    c2_hi, c2_lo = _pair_increment(i_hi, i_lo)
    inv_l = 1.0 / l
    l_pow2 = math.frexp(l)[0] == 0.5
    n_fly = counts[0]
    n_hov = counts[1]
    done = 0
    ev_cap = ev_id.size
    for _step in range(n_steps):
        if p_fail > 0.0:
            if ev_n[0] + n_fly + n_hov > ev_cap:
                break
            # (0) failure test: flying list, then hovering list
            w = 0
            for k in range(n_fly):
                s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
                if u < p_fail:
                    i = f_id[k]
                    x[i] = f_x[k]
                    y[i] = f_y[k]
                    state[i] = _FAILED
                    continue
                if w != k:
                    f_id[w] = f_id[k]
                    f_x[w] = f_x[k]
                    f_y[w] = f_y[k]
                w += 1
            n_fly = w
            w = 0
            for k in range(n_hov):
                s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
                if u < p_fail:
                    i = h_id[k]
                    x[i] = h_x[k]
                    y[i] = h_y[k]
                    state[i] = _FAILED
                    continue
                if w != k:
                    h_id[w] = h_id[k]
                    h_x[w] = h_x[k]
                    h_y[w] = h_y[k]
                w += 1
            n_hov = w
        # (1) move every flying robot by eq. (2) (flying-list order: 2 normals each)
        for k in range(n_fly):
            s_hi, s_lo, zx, zy = _pcg_normal_pair(s_hi, s_lo, i_hi, i_lo, c2_hi, c2_lo)
            xi = f_x[k]
            yi = f_y[k]
            if xi >= switch_x:                      # eq. (1), east of x_{r_v}
                vx = speed + wx
                vy = 0.0 + wy
            else:                                   # eq. (1), radial from the beacon
                dx = xi - bx
                dy = yi - by
                r = _hypot(dx, dy, fast_hypot)
                s = speed / r if r > 0.0 else 0.0
                vx = dx * s + wx
                vy = dy * s + wy
            xi = xi + (vx * dt + sigma * zx)
            yi = yi + (vy * dt + sigma * zy)
            f_x[k] = xi
            f_y[k] = yi
            if l_pow2:      # x / l == x * (1 / l) exactly when l is a power of two
                fx = math.floor((xi - ox) * inv_l)
                fy = math.floor((yi - oy) * inv_l)
            else:
                fx = math.floor((xi - ox) / l)
                fy = math.floor((yi - oy) / l)
            if fx >= 0 and fx < nx and fy >= 0 and fy < ny:
                cbuf[k] = int(fy) * nx + int(fx)
            else:
                cbuf[k] = -1
        # (2) hover test over the flying list; keep the others in order
        w = 0
        n_start = 0
        for k in range(n_fly):
            c = cbuf[k]
            if c < 0:
                if absorbing:                       # lost: leaves the lists
                    i = f_id[k]
                    x[i] = f_x[k]
                    y[i] = f_y[k]
                    state[i] = _LOST
                    continue
            else:
                p = table[c]
                if p > 0.0:
                    s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
                    if u < p:
                        visits[c] += 1.0
                        if p_fail > 0.0:
                            e = ev_n[0]
                            ev_id[e] = f_id[k]
                            ev_cell[e] = c
                            ev_n[0] = e + 1
                        s_id[n_start] = f_id[k]
                        s_x[n_start] = f_x[k]
                        s_y[n_start] = f_y[k]
                        n_start += 1
                        continue
            if w != k:                              # (nothing left the list yet: no copy)
                f_id[w] = f_id[k]
                f_x[w] = f_x[k]
                f_y[w] = f_y[k]
            w += 1
        # (3) resume test over the hovering list (robots hovering since before this step)
        w2 = 0
        for k in range(n_hov):
            s_hi, s_lo, u = _pcg_double(s_hi, s_lo, i_hi, i_lo)
            if u < p_resume:
                f_id[w] = h_id[k]
                f_x[w] = h_x[k]
                f_y[w] = h_y[k]
                w += 1
            else:
                if w2 != k:
                    h_id[w2] = h_id[k]
                    h_x[w2] = h_x[k]
                    h_y[w2] = h_y[k]
                w2 += 1
        for k in range(n_start):
            h_id[w2] = s_id[k]
            h_x[w2] = s_x[k]
            h_y[w2] = s_y[k]
            w2 += 1
        n_fly = w
        n_hov = w2
        done += 1
    counts[0] = n_fly
    counts[1] = n_hov
    st[0] = s_hi
    st[1] = s_lo
    return done


# ---------------------------------------------------------------------------------------
# PCG64 state <-> uint64[4]
# ---------------------------------------------------------------------------------------
_M64 = (1 << 64) - 1


def pcg64_state_to_array(bit_generator) -> np.ndarray:
    """The PCG64 state of ``bit_generator`` as uint64 ``[state_hi, state_lo, inc_hi, inc_lo]``."""
    s = bit_generator.state
    if s.get("bit_generator") != "PCG64":
        raise TypeError(f"inline kernel needs a PCG64 bit generator, got {s.get('bit_generator')}")
    st, inc = int(s["state"]["state"]), int(s["state"]["inc"])
    return np.array([st >> 64, st & _M64, inc >> 64, inc & _M64], dtype=np.uint64)


def pcg64_state_from_array(bit_generator, arr) -> None:
    """Write ``arr`` (from :func:`pcg64_state_to_array`) back into ``bit_generator``."""
    s = bit_generator.state
    s["state"]["state"] = (int(arr[0]) << 64) | int(arr[1])
    s["state"]["inc"] = (int(arr[2]) << 64) | int(arr[3])
    bit_generator.state = s
