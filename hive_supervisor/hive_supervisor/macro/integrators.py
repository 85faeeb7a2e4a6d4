"""Time integration of the macro-continuous model (eqs. 13-14).

Integrators (:data:`INTEGRATORS`): ``"euler"`` (explicit Euler of eq. 13 at step
``dt``, ``round(t_s/dt)`` steps, the paper's integrator, Section IV) and ``"expm"``
(``mu(t) = exp(K t) mu(0)``, eq. 14, by ``scipy.sparse.linalg.expm_multiply``).
Backends for Euler (:data:`BACKENDS`): ``"numpy"`` (scipy.sparse matrix-vector
products with the step matrix :func:`euler_step_matrix`), ``"numba"`` (compiled
5-point stencil kernels of :mod:`hive_supervisor.macro._kernels` on the
coefficients of :func:`euler_coefficients`) and ``"auto"`` (numba if importable);
both give the same numbers to ~1e-12 relative. Batches
(:func:`run_euler_numba_batch`) run whole chunks of 16 sets (small grids) and single-set
calls for the rest on ``threads`` threads (bit-identical to the single calls; a batch of
any size costs at most its single calls); the older padded path (:func:`run_euler_numba_batch_padded`: chunks of 16
sets per compiled call, the last padded with inert sets) is kept for the benchmark.

Visits never feed back into the flying/hovering dynamics, so they are obtained by
quadrature: with explicit Euler at step ``dt``
``V_{n+1} = V_n + dt k_hov fly_n``, which is exactly the Euler step of the full
3M system. Losses across the boundary (eq. 4) are accumulated the same way. The
Euler functions therefore return ``acc = sum_{n<N} fly_n``; visits are
``dt k_hov acc`` and the loss ``dt loss . acc``.

Robot failures (issue 12, ``failure_rate`` lambda > 0): the loss reaction
``B^i_fly -> 0``, ``B^i_hov -> 0`` at rate lambda adds ``-lambda I`` to the fly and hover
blocks of ``K``. It commutes with ``K``, so ``exp((K - lambda I) t) = exp(-lambda t) exp(K t)``
exactly; the Euler recursion integrates it the same way, exactly: one step is
``q P`` with ``q = exp(-lambda dt)`` (``P`` the Euler step of eq. 13), so
``fly_n = q^n fly_n^(0)``. :func:`euler_coefficients` and :func:`euler_step_matrix` take
``failure_rate`` and return the coefficients of ``q P``; for the compiled kernels, whose
hover update is ``h - kf h + kh f``, the hover population is carried rescaled by
``s = (1 - q + q kf) / (q kf)`` (:func:`failure_hover_scale`), which makes ``q P`` fit that
form (coefficients ``q a, q cW, .., 1 - q + q kf, q kh / s``).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import expm_multiply

INTEGRATORS = ("euler", "expm")
BACKENDS = ("auto", "numpy", "numba")
KERNELS = ("auto", "plain", "tiled")
"""The compiled Euler kernels of one parameter set (numba backend): ``"plain"``
(:func:`hive_supervisor.macro._kernels.euler_single`, every cell every step), ``"tiled"``
(:func:`hive_supervisor.macro._tiled.euler_tiled`: temporally blocked row wavefront over the
active box, bit-identical) and ``"auto"`` (tiled on grids of at least :data:`TILED_MIN_CELLS`
padded cells, plain below)."""

TILED_MIN_CELLS = 40000
"""``kernel="auto"``: the smallest padded grid ``(ny+2)(nx+2)`` run by the tiled kernel (96 bytes
of state, coefficients and sums per cell: 3.7 MB, about half this machine's 8 MB L3). Measured
on the 2-core machine (``pollinate bench --big``): on field-100x (352 x 252 = 88704 padded cells,
8.1 MB, streamed from memory every step by the plain kernel) the tiled kernel is 1.7x faster;
on field-16x (142 x 102 = 14484, 1.4 MB, L3-resident) and the paper's field (999) it is 1.2x and
2x slower (its per-row overhead: short rows, the rows of ``depth`` steps in flight), so those
run the plain kernel. Both kernels give bit-identical results: the threshold changes only the
speed."""


def use_tiled(shape, kernel: str = "auto", flush: bool = False) -> bool:
    """Whether a padded grid of ``shape`` (ny+2, nx+2) runs the tiled kernel under ``kernel``
    (one of :data:`KERNELS`); ``flush`` (subnormals flushed) needs the tiled kernel."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel {kernel!r}: expected one of {', '.join(KERNELS)}")
    if flush:
        if kernel == "plain":
            raise ValueError("flush_subnormals needs the tiled kernel (kernel 'auto' or 'tiled')")
        return True
    if kernel == "auto":
        return int(shape[0]) * int(shape[1]) >= TILED_MIN_CELLS
    return kernel == "tiled"


def euler_kernel(C, S, n_steps: int, kernel: str = "auto", flush: bool = False):
    """``n_steps`` Euler steps of eq. (13) on one parameter set by the compiled kernel
    :func:`use_tiled` picks: ``C`` (7, ny+2, nx+2) packed coefficients of
    :func:`euler_coefficients`, ``S`` (2, ny+2, nx+2) = (fly, hover) overwritten with the
    final state; returns ``acc`` (ny+2, nx+2), the sum of fly over the steps."""
    if use_tiled(S.shape[1:], kernel, flush):
        from . import _tiled
        F0 = np.zeros((0,) + S.shape[1:])
        CK0 = np.zeros((0,) + S.shape)
        return _tiled.euler_tiled(C, S, int(n_steps), _tiled.wavefront_depth(S.shape[2]), bool(flush),
                                  F0, 0, CK0, 1)
    from . import _kernels as kern
    return kern.euler_single(C, S, n_steps)


def numba_available() -> bool:
    """True when the numba kernels (plain and tiled) import in this environment."""
    try:
        from . import _kernels  # noqa: F401
        from . import _tiled  # noqa: F401
    except Exception:  # pragma: no cover - depends on the environment
        return False
    return True


def positivity_substeps(stencil, dt: float) -> int:
    """Smallest count of Euler sub-steps per ``dt`` keeping ``dt_sub (sum of out rates +
    k_hov) <= 1`` in every cell (then, with non-negative rates, populations stay >= 0)."""
    rmax = float(np.max(stencil.rates.sum(axis=0) + stencil.loss + stencil.k_hov))
    return max(1, int(math.ceil(dt * rmax / 0.999)))


def failure_hover_scale(kf, q):
    """``s = (1 - q + q kf) / (q kf)`` where ``kf > 0`` (1 elsewhere): the factor between the
    compiled kernels' hover variable and the hover population under failures (see the module
    docstring); ``kf = dt k_fly`` (padded grid), ``q = exp(-lambda dt)``."""
    kf = np.asarray(kf, dtype=float)
    return np.where(kf > 0, (1.0 - q + q * kf) / np.where(kf > 0, q * kf, 1.0), 1.0)


def euler_coefficients(grid, stencil, k_fly: float, dt: float, failure_rate: float = 0.0) -> tuple:
    """dt-scaled coefficients of one explicit-Euler step of eq. (13) (fly | hover part of
    eq. 12) on the padded ``(ny+2, nx+2)`` grid: ``(a, cW, cE, cS, cN, kf, kh)`` with

    ``fly'[c] = a fly[c] + cW fly[W] + cE fly[E] + cS fly[S] + cN fly[N] + kf hov[c]``,
    ``hov'[c] = (1 - kf) hov[c] + kh fly[c]``,

    ``a = 1 - dt (sum of outgoing rates + loss + k_hov)``, ``cW[c] = dt k_{W->c}`` (the
    rate of the west neighbour into ``c``) and so on, ``kf = dt k_fly`` on flower cells
    (eq. 9) and ``kh = dt k_hov`` (eq. 8). The ghost border is zero. These are the
    inputs of the numba kernels and of :class:`hive_supervisor.gradient.SortieAdjoint`.

    ``failure_rate`` lambda > 0: the coefficients of ``q P`` (``q = exp(-lambda dt)``) with the
    hover variable rescaled by :func:`failure_hover_scale` (module docstring); needs
    ``k_fly > 0``. With ``failure_rate = 0`` the arrays are exactly those above.
    """
    st = stencil
    ny, nx = grid.ny, grid.nx
    pad = lambda a: np.pad(a.reshape(ny, nx), 1)
    out = st.rates.sum(axis=0) + st.loss
    a = pad(1.0 - dt * (out + st.k_hov))
    R = [pad(dt * st.rates[d]) for d in range(4)]   # E, W, N, S outgoing, padded
    cW = np.zeros_like(a); cE = np.zeros_like(a); cS = np.zeros_like(a); cN = np.zeros_like(a)
    cW[:, 1:] = R[0][:, :-1]   # from west neighbour, moving east
    cE[:, :-1] = R[1][:, 1:]   # from east neighbour, moving west
    cS[1:, :] = R[2][:-1, :]   # from south neighbour, moving north
    cN[:-1, :] = R[3][1:, :]   # from north neighbour, moving south
    kf = pad(np.where(grid.flower, dt * k_fly, 0.0))
    kh = pad(dt * st.k_hov)
    if failure_rate > 0:
        if not k_fly > 0:
            raise ValueError("failure_rate > 0 needs k_fly > 0 (the Euler kernels' hover rescaling)")
        q = math.exp(-failure_rate * dt)
        s = failure_hover_scale(kf, q)
        kf2 = np.where(kf > 0, 1.0 - q + q * kf, 0.0)
        return q * a, q * cW, q * cE, q * cS, q * cN, kf2, q * kh / s
    return a, cW, cE, cS, cN, kf, kh


def euler_step_matrix(grid, stencil, k_fly: float, dt: float, failure_rate: float = 0.0) -> sp.csr_matrix:
    """``P = I + dt A`` of the (fly | hover) explicit-Euler recursion of eq. (13), CSR (2m, 2m)
    (``A`` the fly and hover blocks of ``K``, :func:`hive_supervisor.macro.assembly.rate_matrix`);
    ``exp(-failure_rate dt) P`` with failures (module docstring)."""
    st = stencil
    m = grid.size
    cells = np.arange(m)
    f = np.flatnonzero(grid.flower)
    out = st.rates.sum(axis=0) + st.loss
    rows, cols, vals = [], [], []
    nbr = grid.neighbours
    if st.rates.shape[0] == 8:        # the 9-point stencil of the accurate scheme
        from .ninepoint import neighbours9
        nbr = neighbours9(grid)
    for d in range(st.rates.shape[0]):
        ok = nbr[d] >= 0
        rows.append(nbr[d, ok]); cols.append(cells[ok]); vals.append(dt * st.rates[d, ok])
    rows.append(cells); cols.append(cells); vals.append(1.0 - dt * (out + st.k_hov))
    rows += [m + f, f, m + f]
    cols += [f, m + f, m + f]
    vals += [dt * st.k_hov[f], np.full(f.size, dt * k_fly), np.full(f.size, 1.0 - dt * k_fly)]
    hov_off = np.setdiff1d(cells, f)   # hover species off flowers: identity (always 0)
    rows.append(m + hov_off); cols.append(m + hov_off); vals.append(np.ones(hov_off.size))
    P = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * m, 2 * m))
    P = P.tocsr()
    if failure_rate > 0:
        P = P * math.exp(-failure_rate * dt)
    return P


def run_euler_numpy(grid, stencil, k_fly, fly0, n_steps, dt, failure_rate=0.0):
    """``n_steps`` explicit-Euler steps from ``(fly0, 0)`` by sparse products with
    :func:`euler_step_matrix`; returns ``(fly, hover, acc)``, each (m,)."""
    m = grid.size
    P = euler_step_matrix(grid, stencil, k_fly, dt, failure_rate)
    s = np.concatenate([fly0, np.zeros(m)])
    s2 = np.empty_like(s)
    acc = np.zeros(m)
    matvec = _fast_csr_matvec(P)
    for _ in range(n_steps):
        acc += s[:m]
        matvec(s, s2)
        s, s2 = s2, s
    return s[:m].copy(), s[m:].copy(), acc


def run_euler_numba(grid, stencil, k_fly, fly0, n_steps, dt, failure_rate=0.0, *, kernel="auto", flush=False):
    """:func:`run_euler_numpy` by the compiled stencil kernel (one parameter set; ``kernel``
    and ``flush`` as in :func:`euler_kernel`; the 9-point stencil by
    :func:`hive_supervisor.macro.ninepoint.run_euler9`, which has one kernel)."""
    if stencil.rates.shape[0] == 8:
        from .ninepoint import run_euler9
        return run_euler9(grid, stencil, k_fly, fly0, n_steps, dt, failure_rate)
    C = np.stack(euler_coefficients(grid, stencil, k_fly, dt, failure_rate))      # (7, ny+2, nx+2)
    S = np.zeros((2,) + C.shape[1:])
    S[0, 1:-1, 1:-1] = fly0.reshape(grid.ny, grid.nx)
    acc = euler_kernel(C, S, n_steps, kernel, flush)
    cut = lambda z: np.ascontiguousarray(z[1:-1, 1:-1]).reshape(-1)
    hov = S[1]
    if failure_rate > 0:          # the kernel's hover variable is the population / s
        kf = np.pad(np.where(grid.flower, dt * k_fly, 0.0).reshape(grid.ny, grid.nx), 1)
        hov = hov * failure_hover_scale(kf, math.exp(-failure_rate * dt))
    return cut(S[0]), cut(hov), cut(acc)


CHUNK_MAX_CELLS = 1500
"""Largest padded grid ``(ny+2)(nx+2)`` on which :func:`run_euler_numba_batch` runs whole
chunks of 16 sets through the 16-wide kernel (its working set, ~1.5 MB at the paper's
999 padded cells, then stays in L2 and a full chunk costs ~0.8x its single calls on this
machine); on larger grids every set is a single call."""


def run_euler_numba_batch(grid, stencils, k_fly, fly0, n_steps, dt, threads=1, failure_rate=0.0, *,
                          kernel="auto", flush=False) -> np.ndarray:
    """``acc`` (m, B) of :func:`run_euler_numba` for each stencil, all from ``fly0`` (m,).

    Work items run on ``threads`` threads (the kernels release the GIL), handed out one
    at a time: on grids of at most :data:`CHUNK_MAX_CELLS` padded cells, when there are at
    least ``threads`` whole chunks of 16 sets, each whole chunk is one call of the 16-wide kernel
    :func:`hive_supervisor.macro._kernels.euler_batch`; every other set (the remainder,
    or all of them on a larger grid) is one :func:`hive_supervisor.macro._kernels.euler_single`
    call -- never a padded chunk, so a batch of any size costs at most its single calls.
    Both kernels evaluate each cell's update by the same expression, so the result is
    bit-identical to the single calls (checked in the tests) and does not depend on the
    thread count. A work item builds its coefficients just before its call
    (:func:`euler_coefficients` with ``failure_rate``). A single call runs the kernel
    :func:`euler_kernel` picks (``kernel``, ``flush``: the tiled one on big grids, also
    bit-identical); with ``flush`` there are no 16-wide chunks.
    """
    from . import _kernels as kern
    B = len(stencils)
    ny, nx = grid.ny, grid.nx
    ny2, nx2 = ny + 2, nx + 2
    fly0_pad = np.zeros((ny2, nx2))
    fly0_pad[1:-1, 1:-1] = fly0.reshape(ny, nx)
    out = np.empty((grid.size, B))
    nb_ = kern.BATCH
    threads = max(1, int(threads))
    n_chunks = B // nb_ if ny2 * nx2 <= CHUNK_MAX_CELLS and not flush else 0
    if n_chunks < threads:       # too few chunks to keep every thread busy: single calls
        n_chunks = 0
    items = [list(range(c * nb_, (c + 1) * nb_)) for c in range(n_chunks)]
    items += [[b] for b in range(n_chunks * nb_, B)]

    def run_item(idx):
        if len(idx) == 1:
            b = idx[0]
            C = np.stack(euler_coefficients(grid, stencils[b], k_fly, dt, failure_rate))
            S = np.zeros((2, ny2, nx2))
            S[0] = fly0_pad
            acc = euler_kernel(C, S, n_steps, kernel, flush)
            out[:, b] = acc[1:-1, 1:-1].reshape(-1)
            return
        C = np.empty((7, ny2, nx2, nb_))
        for k, b in enumerate(idx):
            C[..., k] = np.stack(euler_coefficients(grid, stencils[b], k_fly, dt, failure_rate))
        S = np.zeros((2, ny2, nx2, nb_))
        S[0] = fly0_pad[:, :, None]
        acc = kern.euler_batch(C.reshape(7, ny2, nx2 * nb_), S.reshape(2, ny2, nx2 * nb_), n_steps)
        out[:, idx] = acc.reshape(ny2, nx2, nb_)[1:-1, 1:-1, :].reshape(-1, nb_)

    threads = min(threads, len(items))
    if threads > 1:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=threads) as pool:
            list(pool.map(run_item, items))
    else:
        for it in items:
            run_item(it)
    return out


def run_euler_numba_batch_padded(grid, stencils, k_fly, fly0, n_steps, dt, threads=1) -> np.ndarray:
    """The previous batch path (kept for ``pollinate bench``): ``acc`` (m, B) as
    :func:`run_euler_numba_batch`, computed by the B = 16 kernel
    :func:`hive_supervisor.macro._kernels.euler_batch`.

    Chunks of :data:`hive_supervisor.macro._kernels.BATCH` sets (the last padded with
    inert all-zero sets), run on ``threads`` threads (the kernel releases the GIL;
    chunks are independent, so the result does not depend on the thread count).
    """
    from . import _kernels as kern
    nb_ = kern.BATCH
    B = len(stencils)
    coeffs = [np.stack(euler_coefficients(grid, st, k_fly, dt)) for st in stencils]   # (7, ny+2, nx+2) each
    ny2, nx2 = coeffs[0].shape[1:]
    fly0_pad = np.zeros((ny2, nx2))
    fly0_pad[1:-1, 1:-1] = fly0.reshape(grid.ny, grid.nx)
    chunks = [list(range(s0, min(s0 + nb_, B))) for s0 in range(0, B, nb_)]

    def run(idx):
        C = np.zeros((7, ny2, nx2, nb_))
        for k, b in enumerate(idx):
            C[..., k] = coeffs[b]
        S = np.zeros((2, ny2, nx2, nb_))
        S[0, :, :, : len(idx)] = fly0_pad[:, :, None]
        acc = kern.euler_batch(C.reshape(7, ny2, nx2 * nb_), S.reshape(2, ny2, nx2 * nb_), n_steps)
        return acc.reshape(ny2, nx2, nb_)[1:-1, 1:-1, : len(idx)].reshape(-1, len(idx))

    threads = min(int(threads), len(chunks))
    if threads > 1:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(max_workers=threads) as pool:
            accs = list(pool.map(run, chunks))
    else:
        accs = [run(c) for c in chunks]
    return np.concatenate(accs, axis=1)


def run_expm(K, mu0, t: float) -> np.ndarray:
    """``mu(t) = exp(K t) mu(0)`` (eq. 14) by ``expm_multiply``."""
    return expm_multiply(K * t, mu0, traceA=float(K.diagonal().sum()) * t)


def _fast_csr_matvec(P):
    """``y[:] = P @ x`` without allocation (scipy's compiled CSR kernel when reachable)."""
    try:
        from scipy.sparse._sparsetools import csr_matvec
        n_row, n_col = P.shape
        indptr, indices, data = P.indptr, P.indices, P.data

        def matvec(x, y):
            y.fill(0.0)
            csr_matvec(n_row, n_col, indptr, indices, data, x, y)
        matvec(np.zeros(n_col), np.zeros(n_row))  # probe the private API once
        return matvec
    except Exception:  # pragma: no cover - scipy internals changed
        def matvec(x, y):
            y[:] = P @ x
        return matvec
