"""The 9-point stencil of the ``"accurate"`` scheme: transfers along the diagonals too.

Why. A robot of the micro model (eq. 2) is a diffusion ``dq = v(q) dt + sqrt(2 D) dW``: per unit
time its displacement has mean ``v`` and second moment ``2 D I``. A macro scheme is a Markov
chain on the cells whose rates ``r_k`` (cell ``i`` -> neighbour ``i + k``, centre offset
``d_k``) should have the same local moments,

    ``sum_k r_k d_k = v``                  (first moment: the drift of eq. 1),
    ``sum_k r_k d_k d_k^T = 2 D I + E``    (second moment; ``E`` the numerical diffusion x 2),

with every ``r_k >= 0`` (positivity). On the 5 points (E, W, N, S) the drift can only be carried
by axis jumps, whose second moment ``diag(|v_x| h_x, |v_y| h_y)`` has a cross-stream part
``(v h / 2) |sin 2a| (|sin a| + |cos a|)`` for a flow at angle ``a`` (the numerical diffusion
that only shrinks with ``h``). With the 8 neighbours the drift is carried by the *corner
transport upwind* split: in the flow's quadrant, the diagonal jump at rate ``g = min(p, q)``
and the axis jump of the larger component at ``|p - q|`` (``p = |v_x| / h_x``, ``q = |v_y| / h_y``,
``h`` the upwind centre distances), whose first moment is exactly ``v`` and whose cross-stream
second moment ``p q |p - q| h_x^2 h_y^2 / |v|^2`` vanishes on the axes and on the diagonals
(on a square lattice it is the smallest over every positive 8-neighbour split: the optimum of the linear programme
``min sum_k r_k (n . d_k)^2`` s.t. ``sum_k r_k d_k = v``, ``r >= 0`` is at a 2-jump vertex, and
of the 2-jump splits containing ``v`` in their cone (E, NE) is the smallest).

The drift jumps' second moment is ``M_v = [[|v_x| h_x, s g h_x h_y], [s g h_x h_y, |v_y| h_y]]``
(``s = sign(v_x v_y)``). The rest of ``2 D I``, ``R = 2 D I - M_v``, is added by symmetric
zero-mean pairs of jumps along the four lattice directions ``G = {(h, 0), (0, h'), (h, h'),
(h, -h')}``: a pair at rate ``alpha_g / 2`` each way adds ``alpha_g g g^T`` (:func:`_fit_pairs`).
Where ``R`` lies in the cone of those pairs the split is exact (``E = 0``). At the paper's speeds
it usually does not (``M_v`` exceeds ``2 D`` along the stream: that excess is what a positive
scheme must add); then, in the flow's frame (``t = v / |v|``, ``n`` across it), the two lattice
directions bracketing ``n`` are weighted so that the cross-stream moment is exactly ``2 D``
(``R_nn`` matched, when positive) with no shear (``R_nt`` matched; dropped where it would need
a negative weight), and the along-stream moment takes the excess.

Field and margin. A chain matching the local moments solves the forward equation
``d rho/dt = -div(m1 rho) + 1/2 div div(m2 rho)``: where the second moment ``m2`` varies in
space its numerical part ``E`` acts as a spurious drift ``1/2 div E`` (the flux form
``div(D grad rho)`` of a finite-volume scheme has none). In the margin the cells grow outwards
(4 -> 8 ft..) and so does ``E ~ |v| h``: that drift pushed robots out of the margin (measured: the
visits 3-6 % low on sets flying south or north out of the field). The margin's cells (no
flowers) therefore keep the 5-point finite-volume rates of
:func:`hive_supervisor.macro.rates.graded_rates` (flux form; no diagonal transfers), and the
9-point rates below are those of the field's cells (whose lattice is even: the margin's first
ring has the field's sub-cell widths, :class:`hive_supervisor.macro.accurate.AccurateOptions`).

On the graded grid (:func:`hive_supervisor.macro.grid.build_margin_grid`) the diagonal pairs
need a locally symmetric lattice (``s_E = s_W`` and ``s_N = s_S``: every field sub-cell but
those next to the margin); on the other cells (the margin and the field's edge sub-cells) the
diffusion uses axis pairs only, weighted for zero mean on the uneven spacing
(``r_E = a / (s_E (s_E + s_W))``, ``r_W = a / (s_W (s_E + s_W))``, ``a = max(R_xx, 0)``; the same
along y), as the 5-point ``upwind-corrected`` rates do (with the default grid these are margin
cells, whose rates are then replaced by the flux form above; ``boundary="absorbing"`` has no
margin and every field cell has an even lattice but those on the field's edge). The velocity of eq. (1) (plus the drift)
is taken at the cell's centre. Rates to a neighbour beyond the grid's outer edge form the loss
of eq. (4).

The stencil (:class:`hive_supervisor.macro.rates.Stencil` with ``rates`` of shape (8, m), in
the order of :data:`DIRECTIONS9`) is integrated by explicit Euler (eq. 13) at positivity
sub-steps (``dt_sub (sum_k r_k + loss + k_hov) <= 1``) by the kernels below; its adjoint
(:class:`hive_supervisor.gradient.SortieAdjoint`) is the same recursion transposed.
"""

from __future__ import annotations

import math

import numpy as np

from bee_agent.velocity import velocity_field

try:  # numba is a project requirement; the numpy paths below are the fallback
    import numba as _nb
except Exception:  # pragma: no cover - depends on the environment
    _nb = None

DIRECTIONS9 = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1))
"""Neighbour directions of the 9-point stencil as ``(dx, dy)``: east, west, north, south
(those of :data:`hive_supervisor.macro.grid.DIRECTIONS`), then north-east, north-west,
south-east, south-west."""

def neighbours9(grid) -> np.ndarray:
    """Index (8, m) of each cell's neighbour in the directions of :data:`DIRECTIONS9` on a
    tensor-product grid (-1 beyond the grid); the first four rows are ``grid.neighbours``."""
    cached = getattr(grid, "_neighbours9", None)
    if cached is not None:
        return cached
    nb = grid.neighbours
    out = np.full((8, grid.size), -1, dtype=np.int64)
    out[:4] = nb
    for k, (h, v) in enumerate(((0, 2), (1, 2), (0, 3), (1, 3)), start=4):   # NE, NW, SE, SW
        first = nb[h]
        ok = first >= 0
        out[k, ok] = nb[v, first[ok]]
    out.setflags(write=False)
    object.__setattr__(grid, "_neighbours9", out)      # the grid is immutable: computed once
    return out


def _fit_pairs(R, t, sx, sy):
    """Non-negative weights (4, c) of the lattice pairs ``g g^T``, ``g`` in ``(sx, 0), (0, sy),
    (sx, sy), (sx, -sy)``, for the remainder ``R = (Rxx, Ryy, Rxy)`` (each (c,)) with the flow
    direction ``t`` (2, c), in closed form (module docstring):

    * ``R`` in the cone of the pairs (``Rxx >= |Rxy| sx/sy`` and ``Ryy >= |Rxy| sy/sx``): the exact
      split ``alpha_x = (Rxx - |Rxy| sx/sy)/sx^2``, ``alpha_y = (Ryy - |Rxy| sy/sx)/sy^2`` and
      ``|Rxy|/(sx sy)`` on the diagonal of ``Rxy``'s sign;
    * otherwise the two lattice directions ``g1, g2`` bracketing the cross-stream direction ``n``:
      ``alpha_1 (n.g1)^2 + alpha_2 (n.g2)^2 = max(R_nn, 0)`` (cross-stream moment exact) and
      ``alpha_1 (n.g1)(t.g1) + alpha_2 (n.g2)(t.g2) = R_nt`` (no shear), the shear dropped
      (one weight zero) where it cannot be met with ``alpha >= 0``; the along-stream moment is
      what it comes to (the excess a positive scheme must add).
    """
    Rxx, Ryy, Rxy = R
    c = Rxx.size
    tx, ty = t
    nx_, ny_ = -ty, tx
    gx = np.stack([sx, np.zeros(c), sx, sx])                 # (4, c): x, y, +, -
    gy = np.stack([np.zeros(c), sy, sy, -sy])
    alpha = np.zeros((4, c))
    # exact split where R is in the cone
    ax = Rxx - np.abs(Rxy) * sx / sy
    ay = Ryy - np.abs(Rxy) * sy / sx
    cone = (ax >= 0) & (ay >= 0)
    alpha[0] = np.where(cone, ax / (sx * sx), 0.0)
    alpha[1] = np.where(cone, ay / (sy * sy), 0.0)
    ad = np.abs(Rxy) / (sx * sy)
    alpha[2] = np.where(cone & (Rxy > 0), ad, 0.0)
    alpha[3] = np.where(cone & (Rxy < 0), ad, 0.0)
    # the bracket of n elsewhere
    Rnn = nx_ * nx_ * Rxx + ny_ * ny_ * Ryy + 2 * nx_ * ny_ * Rxy
    Rnt = nx_ * tx * Rxx + ny_ * ty * Ryy + (nx_ * ty + ny_ * tx) * Rxy
    phi = np.mod(np.arctan2(ny_, nx_), np.pi)                 # the line of n, [0, pi)
    th = np.arctan2(sy, sx)
    k1 = np.where(phi < th, 0, np.where(phi < 0.5 * np.pi, 2, np.where(phi < np.pi - th, 1, 3)))
    k2 = np.where(phi < th, 2, np.where(phi < 0.5 * np.pi, 1, np.where(phi < np.pi - th, 3, 0)))
    cols = np.arange(c)
    g1x, g1y, g2x, g2y = gx[k1, cols], gy[k1, cols], gx[k2, cols], gy[k2, cols]
    n1, n2 = nx_ * g1x + ny_ * g1y, nx_ * g2x + ny_ * g2y
    t1, t2 = tx * g1x + ty * g1y, tx * g2x + ty * g2y
    rnn = np.maximum(Rnn, 0.0)
    det = n1 * n1 * n2 * t2 - n2 * n2 * n1 * t1
    safe = np.where(np.abs(det) > 0, det, 1.0)
    a1 = np.where(np.abs(det) > 0, (rnn * n2 * t2 - n2 * n2 * Rnt) / safe, -1.0)
    a2 = np.where(np.abs(det) > 0, (n1 * n1 * Rnt - n1 * t1 * rnn) / safe, -1.0)
    only1 = rnn / np.where(n1 != 0, n1 * n1, 1.0)
    only2 = rnn / np.where(n2 != 0, n2 * n2, 1.0)
    both = (a1 >= 0) & (a2 >= 0)
    use1 = ~both & (a1 >= a2)              # shear unmet: keep the direction that carries n
    b1 = np.where(both, a1, np.where(use1, only1, 0.0))
    b2 = np.where(both, a2, np.where(use1, 0.0, only2))
    out = ~cone
    for k, (kk, bb) in enumerate(((k1, b1), (k2, b2))):
        for g in range(4):
            alpha[g] = np.where(out & (kk == g), alpha[g] + bb, alpha[g])
    return alpha


def ninepoint_rates(grid, params, *, switch_x: float, drift=(0.0, 0.0), boundary_loss: bool = True):
    """The :class:`hive_supervisor.macro.rates.Stencil` of the 9-point scheme (module docstring)
    on a graded grid: ``rates`` (8, m) in :data:`DIRECTIONS9` order, the loss of eq. (4) (rates
    beyond the grid's edge; none with ``boundary_loss=False``) and ``k_hov`` of eq. (8)."""
    from .rates import Stencil

    D = float(params.diffusion)
    m = grid.size
    xc = 0.5 * (grid.edge_x[0] + grid.edge_x[1])
    yc = 0.5 * (grid.edge_y[2] + grid.edge_y[3])
    vx, vy = velocity_field(xc, yc, speed=params.speed, beacon_xy=params.beacon_xy, switch_x=switch_x, wind=drift)
    sE, sW, sN, sS = grid.spacing
    # drift: corner transport upwind split in the flow's quadrant
    east, north = vx >= 0, vy >= 0
    hx = np.where(east, sE, sW)
    hy = np.where(north, sN, sS)
    p = np.abs(vx) / hx
    q = np.abs(vy) / hy
    g = np.minimum(p, q)
    rates = np.zeros((8, m))
    rates[0] = np.where(east, p - g, 0.0)
    rates[1] = np.where(east, 0.0, p - g)
    rates[2] = np.where(north, q - g, 0.0)
    rates[3] = np.where(north, 0.0, q - g)
    diag = np.where(north, np.where(east, 4, 5), np.where(east, 6, 7))        # NE, NW, SE, SW
    for k in range(4, 8):
        rates[k] = np.where(diag == k, g, 0.0)
    sgn = np.where(east == north, 1.0, -1.0)
    Rxx = 2.0 * D - np.abs(vx) * hx
    Ryy = 2.0 * D - np.abs(vy) * hy
    Rxy = -sgn * g * hx * hy
    # diffusion: symmetric lattice pairs fitted where the lattice is locally symmetric
    sym = (np.abs(sE - sW) <= 1e-9 * sE) & (np.abs(sN - sS) <= 1e-9 * sN)
    speed = np.hypot(vx, vy)
    i = np.flatnonzero(sym)
    if i.size:
        sp = speed[i]
        t = np.where(sp > 0, np.stack([vx[i], vy[i]]) / np.where(sp > 0, sp, 1.0), np.array([[1.0], [0.0]]))
        al = _fit_pairs((Rxx[i], Ryy[i], Rxy[i]), t, sE[i], sN[i])           # (4, c): x, y, +, -
        half = 0.5 * al
        rates[0, i] += half[0]
        rates[1, i] += half[0]
        rates[2, i] += half[1]
        rates[3, i] += half[1]
        rates[4, i] += half[2]
        rates[7, i] += half[2]
        rates[5, i] += half[3]
        rates[6, i] += half[3]
    j = np.flatnonzero(~sym)
    if j.size:
        a = np.maximum(Rxx[j], 0.0)
        b = np.maximum(Ryy[j], 0.0)
        rates[0, j] += a / (sE[j] * (sE[j] + sW[j]))
        rates[1, j] += a / (sW[j] * (sE[j] + sW[j]))
        rates[2, j] += b / (sN[j] * (sN[j] + sS[j]))
        rates[3, j] += b / (sS[j] * (sN[j] + sS[j]))
    if grid.share is not None:
        # the margin (no flowers): the 5-point finite-volume rates (flux form, module docstring)
        from .rates import graded_rate_values
        k5 = graded_rate_values(grid, params, switch_x=switch_x, drift=drift)
        out = grid.parent < 0
        rates[:4, out] = k5[:, out]
        rates[4:, out] = 0.0
    nbr = neighbours9(grid)
    has = nbr >= 0
    loss = np.where(has, 0.0, rates).sum(axis=0) if boundary_loss else np.zeros(m)
    rates = np.where(has, rates, 0.0)
    khov = np.zeros(m)
    khov[grid.flower] = params.hover_rate_per_row[grid.row[grid.flower] - 1]     # eq. (8)
    return Stencil(rates=rates, loss=loss, k_hov=khov)


def moments(grid, stencil):
    """First moments (2, m) and second moments ``(xx, yy, xy)`` (3, m) per unit time of the
    transfers of ``stencil`` (8 directions, loss jumps counted with the ghost offsets), from the
    grid's centre distances -- what the rates were built to match (tests)."""
    sE, sW, sN, sS = grid.spacing
    ox = [sE, -sW, 0 * sE, 0 * sE, sE, -sW, sE, -sW]
    oy = [0 * sN, 0 * sN, sN, -sS, sN, sN, -sS, -sS]
    nbr = neighbours9(grid)
    r = stencil.rates
    m1 = np.stack([sum(r[k] * ox[k] for k in range(8)), sum(r[k] * oy[k] for k in range(8))])
    m2 = np.stack([sum(r[k] * ox[k] ** 2 for k in range(8)), sum(r[k] * oy[k] ** 2 for k in range(8)),
                   sum(r[k] * ox[k] * oy[k] for k in range(8))])
    return m1, m2, nbr


# ------------------------------------------------------------------------------------------
# Euler recursion of eq. (13) on the 9-point stencil, and its adjoint
# ------------------------------------------------------------------------------------------
def coefficients9(grid, stencil, k_fly: float, dt: float, failure_rate: float = 0.0) -> np.ndarray:
    """dt-scaled coefficients (11, ny+2, nx+2) of one Euler step on the padded grid:
    ``C[0] = a = 1 - dt (sum_k r_k + loss + k_hov)``, ``C[1 + k][c] = dt r_k[c - d_k]`` (the rate
    of the neighbour at ``c - d_k`` into ``c``, ``k`` in :data:`DIRECTIONS9` order), ``C[9] = kf =
    dt k_fly`` on flower cells, ``C[10] = kh = dt k_hov``::

        fly'[c] = a[c] fly[c] + sum_k C[1+k][c] fly[c - d_k] + kf[c] hov[c]
        hov'[c] = (1 - kf[c]) hov[c] + kh[c] fly[c]

    With ``failure_rate`` lambda > 0 the coefficients of ``q P`` (``q = exp(-lambda dt)``) with the
    hover variable rescaled as in :func:`hive_supervisor.macro.integrators.euler_coefficients`."""
    from .integrators import failure_hover_scale

    st = stencil
    ny, nx = grid.ny, grid.nx
    C = np.zeros((11, ny + 2, nx + 2))
    C[0, 1:-1, 1:-1] = (1.0 - dt * (st.rates.sum(axis=0) + st.loss + st.k_hov)).reshape(ny, nx)
    for k, (dx, dy) in enumerate(DIRECTIONS9):
        # C[1+k][c + d_k] = dt r_k[c]: rates to missing neighbours are 0, so the ghost ring stays 0
        C[1 + k, 1 + dy:ny + 1 + dy, 1 + dx:nx + 1 + dx] = dt * st.rates[k].reshape(ny, nx)
    C[9, 1:-1, 1:-1] = np.where(grid.flower, dt * k_fly, 0.0).reshape(ny, nx)
    C[10, 1:-1, 1:-1] = (dt * st.k_hov).reshape(ny, nx)
    if failure_rate > 0:
        if not k_fly > 0:
            raise ValueError("failure_rate > 0 needs k_fly > 0 (the Euler kernels' hover rescaling)")
        qf = math.exp(-failure_rate * dt)
        s = failure_hover_scale(C[9], qf)
        kf2 = np.where(C[9] > 0, 1.0 - qf + qf * C[9], 0.0)
        C[:9] *= qf
        C[10] = qf * C[10] / s
        C[9] = kf2
    return C


def _step_py(C, f, h):
    """One Euler step (numpy) on the padded grid; returns (fly', hov')."""
    fn = C[0] * f + C[9] * h
    ny2, nx2 = f.shape
    for k, (dx, dy) in enumerate(DIRECTIONS9):
        fn[1:-1, 1:-1] += C[1 + k, 1:-1, 1:-1] * f[1 - dy:ny2 - 1 - dy, 1 - dx:nx2 - 1 - dx]
    hn = h - C[9] * h + C[10] * f
    fn[0, :] = fn[-1, :] = 0.0
    fn[:, 0] = fn[:, -1] = 0.0
    return fn, hn


def forward_store_py(C, fly0, n_steps, F=None):
    """The recursion of :func:`coefficients9` from ``(fly0, 0)`` (padded), filling ``F[n]`` with
    ``fly_n`` (n < n_steps); returns ``(F, sum_n fly_n, fly_T, hov_T)``."""
    if F is None or F.shape != (n_steps,) + fly0.shape:
        F = np.empty((n_steps,) + fly0.shape)
    f = fly0.copy()
    h = np.zeros_like(f)
    acc = np.zeros_like(f)
    for n in range(n_steps):
        F[n] = f
        acc += f
        f, h = _step_py(C, f, h)
    return F, acc, f, h


def backward_py(C, F, gk):
    """Adjoint sweep (numpy) from ``lambda_T = 0``: ``lambda_n = P^T lambda_{n+1} + gk`` on the
    fly block; returns the sums ``P`` (10, ny+2, nx+2): ``P[0] = sum_n lambda_{n+1}[c] fly_n[c]``,
    ``P[1+k] = sum_n lambda_{n+1}[c + d_k] fly_n[c]``, ``P[9]`` the hover adjoint's."""
    n_steps, ny2, nx2 = F.shape
    lf = np.zeros((ny2, nx2))
    lh = np.zeros((ny2, nx2))
    P = np.zeros((10, ny2, nx2))
    I = (slice(1, -1), slice(1, -1))
    for n in range(n_steps - 1, -1, -1):
        f = F[n]
        P[0] += lf * f
        new = C[0] * lf + C[10] * lh + gk
        for k, (dx, dy) in enumerate(DIRECTIONS9):
            sh = (slice(1 + dy, ny2 - 1 + dy), slice(1 + dx, nx2 - 1 + dx))
            P[1 + k][I] += lf[sh] * f[I]
            new[I] += C[1 + k][sh] * lf[sh]
        P[9] += lh * f
        lh = C[9] * lf + (1.0 - C[9]) * lh
        new[0, :] = new[-1, :] = 0.0
        new[:, 0] = new[:, -1] = 0.0
        lf = new
    return P


if _nb is not None:
    @_nb.njit(inline="always", fastmath=True)
    def _fwd_rows(C, S0, S1, iy, nx2):  # pragma: no cover - compiled
        for ix in range(1, nx2 - 1):
            f = S0[0, iy, ix]
            h = S0[1, iy, ix]
            S1[0, iy, ix] = (C[0, iy, ix] * f
                             + C[1, iy, ix] * S0[0, iy, ix - 1] + C[2, iy, ix] * S0[0, iy, ix + 1]
                             + C[3, iy, ix] * S0[0, iy - 1, ix] + C[4, iy, ix] * S0[0, iy + 1, ix]
                             + C[5, iy, ix] * S0[0, iy - 1, ix - 1] + C[6, iy, ix] * S0[0, iy - 1, ix + 1]
                             + C[7, iy, ix] * S0[0, iy + 1, ix - 1] + C[8, iy, ix] * S0[0, iy + 1, ix + 1]
                             + C[9, iy, ix] * h)
            S1[1, iy, ix] = h - C[9, iy, ix] * h + C[10, iy, ix] * f

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def euler9(C, S, n_steps):  # pragma: no cover - compiled
        """``n_steps`` Euler steps of :func:`coefficients9` (``C`` (11, ny+2, nx+2)) from the state
        ``S`` = (fly, hover) (2, ny+2, nx+2), overwritten with the final state; returns the sum of
        the flying populations over steps 0..n_steps-1."""
        _, ny2, nx2 = S.shape
        S0 = S.copy()
        S1 = np.zeros_like(S)
        acc = np.zeros((ny2, nx2))
        for _ in range(n_steps):
            for iy in range(1, ny2 - 1):
                _fwd_rows(C, S0, S1, iy, nx2)
                for ix in range(1, nx2 - 1):
                    acc[iy, ix] += S0[0, iy, ix]
            S0, S1 = S1, S0
        S[:, :, :] = S0
        return acc

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def forward_store9(C, S_init, n_steps, F):  # pragma: no cover - compiled
        """:func:`euler9` from ``S_init`` filling ``F[n]`` with ``fly_n``; returns the sum."""
        _, ny2, nx2 = S_init.shape
        S0 = S_init.copy()
        S1 = np.zeros_like(S0)
        acc = np.zeros((ny2, nx2))
        for n in range(n_steps):
            for iy in range(1, ny2 - 1):
                _fwd_rows(C, S0, S1, iy, nx2)
                for ix in range(1, nx2 - 1):
                    F[n, iy, ix] = S0[0, iy, ix]
                    acc[iy, ix] += S0[0, iy, ix]
            S0, S1 = S1, S0
        return acc

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def forward_ckpt9(C, S_init, n_steps, K, CK):  # pragma: no cover - compiled
        """:func:`euler9` from ``S_init`` keeping the state at steps 0, K, 2K, .. in ``CK``."""
        _, ny2, nx2 = S_init.shape
        S0 = S_init.copy()
        S1 = np.zeros_like(S0)
        acc = np.zeros((ny2, nx2))
        for n in range(n_steps):
            if n % K == 0:
                CK[n // K] = S0
            for iy in range(1, ny2 - 1):
                _fwd_rows(C, S0, S1, iy, nx2)
                for ix in range(1, nx2 - 1):
                    acc[iy, ix] += S0[0, iy, ix]
            S0, S1 = S1, S0
        return acc

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def segment9(C, S_init, n_steps, F):  # pragma: no cover - compiled
        """Recompute one checkpointed segment: ``F[k]`` = fly at step k from ``S_init``."""
        _, ny2, nx2 = S_init.shape
        S0 = S_init.copy()
        S1 = np.zeros_like(S0)
        for n in range(n_steps):
            for iy in range(1, ny2 - 1):
                _fwd_rows(C, S0, S1, iy, nx2)
                for ix in range(1, nx2 - 1):
                    F[n, iy, ix] = S0[0, iy, ix]
            S0, S1 = S1, S0

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def backward_seg9(C, F, n_steps, gk, L, P):  # pragma: no cover - compiled
        """Adjoint sweep over ``F[n_steps-1] .. F[0]`` continuing from ``L`` (2, ny+2, nx+2)
        (fly, hover adjoints), accumulating the sums ``P`` (10, ny+2, nx+2) of
        :func:`backward_py` (both updated in place)."""
        _, ny2, nx2 = L.shape
        L0 = L.copy()
        L1 = np.zeros_like(L0)
        for n in range(n_steps - 1, -1, -1):
            for iy in range(1, ny2 - 1):
                for ix in range(1, nx2 - 1):
                    f = F[n, iy, ix]
                    P[0, iy, ix] += L0[0, iy, ix] * f
                    P[1, iy, ix] += L0[0, iy, ix + 1] * f
                    P[2, iy, ix] += L0[0, iy, ix - 1] * f
                    P[3, iy, ix] += L0[0, iy + 1, ix] * f
                    P[4, iy, ix] += L0[0, iy - 1, ix] * f
                    P[5, iy, ix] += L0[0, iy + 1, ix + 1] * f
                    P[6, iy, ix] += L0[0, iy + 1, ix - 1] * f
                    P[7, iy, ix] += L0[0, iy - 1, ix + 1] * f
                    P[8, iy, ix] += L0[0, iy - 1, ix - 1] * f
                    P[9, iy, ix] += L0[1, iy, ix] * f
                for ix in range(1, nx2 - 1):
                    lc = L0[0, iy, ix]
                    lh = L0[1, iy, ix]
                    L1[0, iy, ix] = (C[0, iy, ix] * lc
                                     + C[1, iy, ix + 1] * L0[0, iy, ix + 1] + C[2, iy, ix - 1] * L0[0, iy, ix - 1]
                                     + C[3, iy + 1, ix] * L0[0, iy + 1, ix] + C[4, iy - 1, ix] * L0[0, iy - 1, ix]
                                     + C[5, iy + 1, ix + 1] * L0[0, iy + 1, ix + 1]
                                     + C[6, iy + 1, ix - 1] * L0[0, iy + 1, ix - 1]
                                     + C[7, iy - 1, ix + 1] * L0[0, iy - 1, ix + 1]
                                     + C[8, iy - 1, ix - 1] * L0[0, iy - 1, ix - 1]
                                     + C[10, iy, ix] * lh + gk[iy, ix])
                    L1[1, iy, ix] = C[9, iy, ix] * lc + (1.0 - C[9, iy, ix]) * lh
            L0, L1 = L1, L0
        L[:, :, :] = L0


def run_euler9(grid, stencil, k_fly, fly0, n_steps, dt, failure_rate=0.0, backend="numba"):
    """``n_steps`` Euler steps of the 9-point stencil from ``(fly0, 0)`` (internal grid, (m,));
    returns ``(fly, hover, acc)`` each (m,), ``acc = sum_{n < n_steps} fly_n`` (visits are
    ``dt k_hov acc``), as :func:`hive_supervisor.macro.integrators.run_euler_numba`."""
    from .integrators import failure_hover_scale

    C = coefficients9(grid, stencil, k_fly, dt, failure_rate)
    S = np.zeros((2,) + C.shape[1:])
    S[0, 1:-1, 1:-1] = np.asarray(fly0).reshape(grid.ny, grid.nx)
    if backend == "numba" and _nb is not None:
        acc = euler9(C, S, n_steps)
        f, h = S[0], S[1]
    else:
        f, h = S[0], S[1]
        acc = np.zeros_like(f)
        for _ in range(n_steps):
            acc += f
            f, h = _step_py(C, f, h)
    if failure_rate > 0:
        kf = np.pad(np.where(grid.flower, dt * k_fly, 0.0).reshape(grid.ny, grid.nx), 1)
        h = h * failure_hover_scale(kf, math.exp(-failure_rate * dt))
    cut = lambda z: np.ascontiguousarray(z[1:-1, 1:-1]).reshape(-1)
    return cut(f), cut(h), cut(acc)
