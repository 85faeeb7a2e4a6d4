"""The matrix ``K`` of the macro-continuous model (eqs. 10-13).

The expected populations on the ``M`` cells

.. math::

    \\mu = [\\mu_{B^1_{fly}} \\dots \\mu_{B^M_{fly}} \\,|\\, \\mu_{B^1_{hov}} \\dots
    \\mu_{B^M_{hov}} \\,|\\, \\mu_{V^1} \\dots \\mu_{V^M}]^T \\qquad (10)

obey the mass-action equations (11) of the reactions (3), (4), (8), (9)
(:mod:`hive_supervisor.macro.rates`), written out in eq. (12): the linear ODE
``d mu/dt = K mu`` (eq. 13), whose sparse ``K`` :func:`rate_matrix` builds.

Readings of the paper fixed here:

* Eq. (8) creates a hovering robot *and* a visit, so the columns of the 3M x 3M
  ``K`` do not sum to zero: the fly and hover rows of a column sum to minus the
  boundary-loss rate, the visit row adds ``k_hov``.
* Hovering species exist only on flower cells (eq. 12); elsewhere they stay 0.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def rate_matrix(grid, stencil, k_fly: float, *, lost_row: bool = False, failure_rate: float = 0.0) -> sp.csr_matrix:
    """``K`` of eq. (13), a (3m, 3m) CSR matrix (fly | hover | visits, eq. 10) on ``grid``.

    ``K[j, i] = k_ij`` for neighbours, ``K[i, i] = -(sum_j k_ij + loss_i + k_hov,i)``
    on the fly block; ``K[m+i, i] = K[2m+i, i] = k_hov,i`` (eq. 8 makes a hovering
    robot *and* a visit), ``K[i, m+i] = k_fly``, ``K[m+i, m+i] = -k_fly`` for
    ``i`` in ``F`` (eq. 9). The fly and hover rows of each column therefore sum
    to minus the boundary-loss rate (zero without loss); the visit rows add
    ``k_hov,i`` (visits are produced, not robots). With ``lost_row=True`` one
    extra row/column (index 3m) accumulates the lost robots (eq. 4), making the fly
    and hover columns robot-conserving. ``stencil`` holds the rates of
    :func:`hive_supervisor.macro.rates.transfer_rates` on ``grid``. ``failure_rate``
    lambda > 0 (issue 12) adds the failure reactions ``B^i_fly -> 0``, ``B^i_hov -> 0``:
    ``-lambda`` on the fly and (flower-cell) hover diagonals, not counted in the lost row.
    """
    st = stencil
    m = grid.size
    cells = np.arange(m)
    rows, cols, vals = [], [], []
    nbr = grid.neighbours
    if st.rates.shape[0] == 8:        # the 9-point stencil of the accurate scheme
        from .ninepoint import neighbours9
        nbr = neighbours9(grid)
    for d in range(st.rates.shape[0]):
        ok = nbr[d] >= 0
        rows.append(nbr[d, ok])
        cols.append(cells[ok])
        vals.append(st.rates[d, ok])
    out = st.rates.sum(axis=0) + st.loss
    rows.append(cells); cols.append(cells); vals.append(-(out + st.k_hov))
    f = np.flatnonzero(grid.flower)
    rows += [m + f, 2 * m + f, f, m + f]
    cols += [f, f, m + f, m + f]
    vals += [st.k_hov[f], st.k_hov[f], np.full(f.size, k_fly), np.full(f.size, -k_fly)]
    if failure_rate > 0:
        rows += [cells, m + f]
        cols += [cells, m + f]
        vals += [np.full(m, -float(failure_rate)), np.full(f.size, -float(failure_rate))]
    n = 3 * m
    if lost_row:
        lossy = np.flatnonzero(st.loss)
        rows.append(np.full(lossy.size, n)); cols.append(lossy); vals.append(st.loss[lossy])
        n += 1
    K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return K.tocsr()
