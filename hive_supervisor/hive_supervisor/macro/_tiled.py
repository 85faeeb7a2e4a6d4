"""Cache-friendly numba kernels of the explicit-Euler macro recursion (eq. 13) for big grids.

The recursion is the one of :mod:`hive_supervisor.macro._kernels` (the flying/hovering part
of eq. 12, Euler-stepped as in eq. 13, on the grid padded with a zero ghost border)::

    fly'[c] = a[c] fly[c] + cW[c] fly[W] + cE[c] fly[E] + cS[c] fly[S] + cN[c] fly[N] + kf[c] hov[c]
    hov'[c] = hov[c] - kf[c] hov[c] + kh[c] fly[c]
    acc[c] += fly[c]                      (sum of fly over the steps n = 0..N-1; visits by eq. 19)

evaluated per cell by *the same expression in the same order* as
:func:`hive_supervisor.macro._kernels.euler_single`; only the order in which cells and
steps are visited changes, and no cell's value depends on that order, so the results are
bit-identical (checked by ``tests/test_macro_tiled.py`` on the paper field, 16x and random
grids). Two changes of the visiting order make it fast on big grids (the 100x field:
352 x 252 padded cells, whose state and coefficients, ~9 MB, do not fit in a core's cache):

* **Temporal blocking (row wavefront).** ``depth`` steps are advanced in one sweep over
  the grid rows: at sweep position ``j`` row ``j`` of step ``s+1``, row ``j-1`` of step
  ``s+2``, ..., row ``j-depth+1`` of step ``s+depth`` are computed, in that order. Row
  ``r`` of step ``k`` needs rows ``r-1..r+1`` of step ``k-1`` (done: they are at most
  ``j-(k-2)``) and overwrites, in the two ping-pong buffers, row ``r`` of step ``k-2``,
  whose last readers (rows ``r-1..r+1`` of step ``k-1``) are done too. The rows in flight
  (``depth + 2`` rows of the state, coefficients and ``acc``) stay in the L2 cache, so
  the coefficients and the state are read from memory once per ``depth`` steps instead of
  every step.
* **Active box.** Populations start in the hive cells and a 5-point step spreads them by
  at most one cell in each direction, so the cells outside the bounding box of the
  non-zero populations (grown by one cell per step) are exactly ``+0.0`` in the existing
  kernel too (``a > 0``, so ``a * 0 + ... = +0.0``) and are skipped; ``acc`` there
  stays exactly what it was. After every block the box is shrunk to the cells actually
  non-zero (in both buffers: the spreading front underflows to zero).

``flush`` (``MacroModel(flush_subnormals=True)``, not the default) sets each population
below the smallest normal double (2.2e-308) in magnitude to zero after it is computed,
so that no subnormal number is carried (subnormal arithmetic is slow at the front);
every flushed value is below 2.2e-308, and the results change by far less than 1e-300
(tested).
"""

from __future__ import annotations

import numba as nb
import numpy as np

L2_BYTES = 512 * 1024
"""Cache budget (bytes) of the rows in flight, per core (this machine's L2: 512 KiB)."""

MAX_DEPTH = 32
"""Largest number of steps advanced per sweep."""

TINY = 2.2250738585072014e-308
"""The smallest positive normal double; ``flush`` zeroes magnitudes below it."""


def wavefront_depth(nx2: int) -> int:
    """Steps per sweep for padded rows of ``nx2`` cells: the ``depth + 2`` rows in flight
    (12 doubles per cell: two buffers of fly and hover, 7 coefficients, ``acc``) fit in
    :data:`L2_BYTES`; between 2 and :data:`MAX_DEPTH`."""
    rows = L2_BYTES // (12 * 8 * max(1, nx2))
    return int(max(2, min(MAX_DEPTH, rows - 2)))


@nb.njit(inline="always", fastmath=True)
def _row(C, Sp, Sn, acc, iy, x0, x1, flush):  # pragma: no cover - compiled
    # The cell update of _kernels._euler_rows (B = 1), the same expression. Column indices are
    # unsigned so that numba emits no negative-index wraparound select, which would keep LLVM
    # from vectorising the loop (x0 >= 1, so q - 1 >= 0).
    n = x1 - x0 + 1
    for i in range(n):
        q = nb.uint64(x0 + i)
        qw = nb.uint64(x0 + i - 1)
        qe = nb.uint64(x0 + i + 1)
        f = Sp[0, iy, q]
        h = Sp[1, iy, q]
        Sn[0, iy, q] = (C[0, iy, q] * f + C[1, iy, q] * Sp[0, iy, qw] + C[2, iy, q] * Sp[0, iy, qe]
                        + C[3, iy, q] * Sp[0, iy - 1, q] + C[4, iy, q] * Sp[0, iy + 1, q] + C[5, iy, q] * h)
        Sn[1, iy, q] = h - C[5, iy, q] * h + C[6, iy, q] * f
    for i in range(n):
        q = nb.uint64(x0 + i)
        acc[iy, q] += Sp[0, iy, q]
    if flush:
        # a pass of its own: fused into the loop above, LLVM contracts the update differently
        # (fastmath) and the unflushed values would change in their last bits
        for i in range(n):
            q = nb.uint64(x0 + i)
            u = Sn[0, iy, q]
            v = Sn[1, iy, q]
            Sn[0, iy, q] = u if abs(u) >= TINY else 0.0
            Sn[1, iy, q] = v if abs(v) >= TINY else 0.0


@nb.njit(inline="always")
def _copy_row(src, dst, iy, nx2):  # pragma: no cover - compiled
    for i in range(nx2 - 2):
        q = nb.uint64(1 + i)
        dst[iy, q] = src[iy, q]


@nb.njit(inline="always")
def _support(S0, S1, y0, y1, x0, x1):  # pragma: no cover - compiled
    """Bounding box (inclusive) of the non-zero entries of S0 and S1 within [y0..y1] x [x0..x1];
    (1, 0, 1, 0) when there is none."""
    by0, by1, bx0, bx1 = y1 + 1, y0 - 1, x1 + 1, x0 - 1
    for iy in range(y0, y1 + 1):
        lo = x1 + 1
        hi = x0 - 1
        for q in range(x0, x1 + 1):
            if S0[0, iy, q] != 0.0 or S0[1, iy, q] != 0.0 or S1[0, iy, q] != 0.0 or S1[1, iy, q] != 0.0:
                lo = q
                break
        if lo <= x1:
            for q in range(x1, lo - 1, -1):
                if S0[0, iy, q] != 0.0 or S0[1, iy, q] != 0.0 or S1[0, iy, q] != 0.0 or S1[1, iy, q] != 0.0:
                    hi = q
                    break
            if iy < by0:
                by0 = iy
            by1 = iy
            if lo < bx0:
                bx0 = lo
            if hi > bx1:
                bx1 = hi
    if by1 < by0:
        return 1, 0, 1, 0
    return by0, by1, bx0, bx1


@nb.njit(inline="always", fastmath=True)
def _block(C, S0, S1, acc, s, T, y0, y1, x0, x1, ny2, nx2, flush, F, f_off):  # pragma: no cover - compiled
    """Steps s+1..s+T by the row wavefront over the box [y0..y1] x [x0..x1] of step s (the
    support of the buffers); step k lives in S0 if k is even, else in S1. With ``F`` of
    more than 0 steps, ``F[n - f_off]`` (interior cells) gets ``fly_n``."""
    j_end = min(ny2 - 2, y1 + T) + T - 1
    if F.shape[0] > 0:      # rows of F outside the box of each step are zero
        for k in range(1, T + 1):
            ry0 = max(1, y0 - k)
            ry1 = min(ny2 - 2, y1 + k)
            for r in range(1, ny2 - 1):
                if r < ry0 or r > ry1:
                    for q in range(1, nx2 - 1):
                        F[s + k - 1 - f_off, r, q] = 0.0
    for j in range(max(1, y0 - 1), j_end + 1):
        for k in range(1, T + 1):
            r = j - (k - 1)
            ry0 = max(1, y0 - k)
            ry1 = min(ny2 - 2, y1 + k)
            if r < ry0 or r > ry1:
                continue
            rx0 = max(1, x0 - k)
            rx1 = min(nx2 - 2, x1 + k)
            n = s + k - 1                  # the step read (fly_n) to make step n+1
            if n % 2 == 0:
                _row(C, S0, S1, acc, r, rx0, rx1, flush)
                if F.shape[0] > 0:
                    _copy_row(S0[0], F[n - f_off], r, nx2)
            else:
                _row(C, S1, S0, acc, r, rx0, rx1, flush)
                if F.shape[0] > 0:
                    _copy_row(S1[0], F[n - f_off], r, nx2)


@nb.njit(cache=True, nogil=True, fastmath=True)
def euler_tiled(C, S, n_steps, depth, flush, F, f_off, CK, K):  # pragma: no cover - compiled
    """``n_steps`` Euler steps of the module's recursion from the state ``S`` = (fly, hover)
    (2, ny+2, nx+2), overwritten with the final state; ``C`` (7, ny+2, nx+2) the packed
    coefficients (a, cW, cE, cS, cN, kf, kh). Returns ``acc`` (ny+2, nx+2), the sum of fly
    over the steps 0..n_steps-1 -- bit for bit those of
    :func:`hive_supervisor.macro._kernels.euler_single`.

    ``depth``: steps per sweep (:func:`wavefront_depth`); ``flush``: zero subnormal
    populations (module docstring). ``F`` (n, ny+2, nx+2), ``n > 0``: ``F[k - f_off]`` receives
    ``fly_k`` (every interior cell is written; ghosts are not). ``CK`` (n_seg, 2, ny+2, nx+2), ``n_seg > 0``: ``CK[k // K]`` receives
    the state at the steps ``k`` = 0, K, 2K, ... (blocks then end at multiples of ``K``).
    """
    _, ny2, nx2 = S.shape
    S0 = S.copy()
    S1 = np.zeros_like(S)
    acc = np.zeros((ny2, nx2))
    y0, y1, x0, x1 = _support(S0, S1, 1, ny2 - 2, 1, nx2 - 2)
    s = 0
    while s < n_steps:
        if CK.shape[0] > 0 and s % K == 0:
            CK[s // K] = S0 if s % 2 == 0 else S1
        T = min(depth, n_steps - s)
        if CK.shape[0] > 0:
            T = min(T, K - s % K)
        if y1 < y0:          # nothing left: both buffers are zero, acc stays as it is
            if F.shape[0] > 0:
                for n in range(s, s + T):
                    F[n - f_off, 1:ny2 - 1, 1:nx2 - 1] = 0.0
            s += T
            continue
        _block(C, S0, S1, acc, s, T, y0, y1, x0, x1, ny2, nx2, flush, F, f_off)
        s += T
        # the new support, within the box grown by T (both buffers: steps s and s-1)
        y0, y1, x0, x1 = _support(S0, S1, max(1, y0 - T), min(ny2 - 2, y1 + T),
                                  max(1, x0 - T), min(nx2 - 2, x1 + T))
    if n_steps % 2 == 0:
        S[:, :, :] = S0
    else:
        S[:, :, :] = S1
    return acc
