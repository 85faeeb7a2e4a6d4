"""Optional numba kernels for the explicit-Euler macro-continuous model (eq. 13).

Imported only by :mod:`hive_supervisor.macro.integrators` when ``backend`` is
``"numba"`` or ``"auto"`` and numba is importable. The kernels advance, ``n_steps`` times, the
Euler recursion of the flying/hovering part of eq. (12) on the structured grid,
padded with one ghost cell on each side (ghost populations stay zero)::

    fly'[c] = a[c] fly[c] + cW[c] fly[W] + cE[c] fly[E] + cS[c] fly[S] + cN[c] fly[N] + kf[c] hov[c]
    hov'[c] = (1 - kf[c]) hov[c] + kh[c] fly[c]
    acc[c] += fly[c]                      (sum of fly over the steps n = 0..N-1)

where ``a = 1 - dt (sum of outgoing rates + k_hov)``, ``cW[c] = dt k_{W->c}`` (the
rate of the west neighbour into c) and so on, ``kf = dt k_fly`` and
``kh = dt k_hov``. Visits and losses follow by quadrature from ``acc``
(``visits = kh * acc``), which is exactly the Euler step of the full 3M system.

Layout: ``C[k, iy, q]`` with ``k`` = (a, cW, cE, cS, cN, kf, kh) and ``q = ix*B + b``,
``b`` the parameter set (batch innermost): a grid row of all B sets is one
contiguous run of ``(nx+2)*B`` numbers and east/west neighbours are ``B`` apart.

Performance notes (measured on the 2-core machine, 35 x 25 cells):

* ``B`` must be a compile-time constant, otherwise LLVM does not vectorise the
  row loop (3x slower); hence one kernel for B = 1 and one for B = :data:`BATCH`
  (the caller pads the last chunk of a batch).
* coefficients and state are packed in one array each, so that fewer pointer
  pairs need a run-time alias check before every row (about 2x).
* B = 16 keeps a chunk's working set (~1.3 MB) in L2; B = 64 is slower per set
  than B = 1 (memory bound).
* The padded B = 16 kernel costs a whole chunk for a short batch (a batch of 3 cost
  4.5x three single calls at the paper's field, 8-10x at 16x-100x, where a chunk no
  longer fits in cache), so :func:`hive_supervisor.macro.integrators.run_euler_numba_batch`
  runs a batch as :func:`euler_single` calls on a thread pool (each set exactly the
  single-set arithmetic, bit-identical); :func:`euler_batch` remains as the old path
  (:func:`hive_supervisor.macro.integrators.run_euler_numba_batch_padded`) that
  ``pollinate bench`` measures beside it.
* Splitting one set's grid rows over threads (numba ``prange``) was 3x slower at the
  paper's field and 7x at 100x on this machine, and not bit-identical (the outlined
  loop is contracted differently under ``fastmath``): not used.
"""

from __future__ import annotations

import numba as nb
import numpy as np

BATCH = 16
"""Parameter sets per call of :func:`euler_batch`."""


@nb.njit(inline="always", fastmath=True)
def _euler_rows(C, S, n_steps, B):  # pragma: no cover - compiled
    _, ny2, w = S.shape
    S0 = S.copy()
    S1 = np.zeros_like(S)
    acc = np.zeros((ny2, w))
    for _ in range(n_steps):
        for iy in range(1, ny2 - 1):
            for q in range(B, w - B):
                f = S0[0, iy, q]
                h = S0[1, iy, q]
                S1[0, iy, q] = (C[0, iy, q] * f + C[1, iy, q] * S0[0, iy, q - B] + C[2, iy, q] * S0[0, iy, q + B]
                                + C[3, iy, q] * S0[0, iy - 1, q] + C[4, iy, q] * S0[0, iy + 1, q] + C[5, iy, q] * h)
                S1[1, iy, q] = h - C[5, iy, q] * h + C[6, iy, q] * f
            for q in range(B, w - B):
                acc[iy, q] += S0[0, iy, q]
        S0, S1 = S1, S0
    S[:, :, :] = S0
    return acc


@nb.njit(cache=True, nogil=True, fastmath=True)
def euler_single(C, S, n_steps):  # pragma: no cover - compiled
    """One parameter set: ``C`` (7, ny+2, nx+2), ``S`` = (fly, hover) (2, ny+2, nx+2),
    overwritten with the final state; returns ``acc`` (ny+2, nx+2)."""
    return _euler_rows(C, S, n_steps, 1)


@nb.njit(cache=True, nogil=True, fastmath=True)
def euler_batch(C, S, n_steps):  # pragma: no cover - compiled
    """:data:`BATCH` parameter sets: ``C`` (7, ny+2, (nx+2)*BATCH), ``S`` (2, ny+2,
    (nx+2)*BATCH) overwritten with the final state; returns ``acc`` (ny+2, (nx+2)*BATCH)."""
    return _euler_rows(C, S, n_steps, BATCH)
