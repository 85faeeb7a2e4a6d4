"""Exact gradients of the macro model's sortie visits by the adjoint of the Euler recursion.

Within one sortie the parameters are constant and the macro-continuous model
(eq. 13) is linear in the state, so for any scalar ``L(V)`` of the visits
``V`` accrued in one sortie (``V = dt k_hov sum_{n<T} fly_n``, exactly what
:class:`hive_supervisor.macro.MacroModel` computes with ``integrator="euler"``)

* a forward pass of the explicit-Euler recursion stores the flying populations
  ``fly_n``, ``n = 0..T-1``;
* a backward pass propagates the adjoint ``lambda_n = dL/dstate_n``
  (``lambda_T = 0``; ``lambda_n = P^T lambda_{n+1} + dL/dV * dt k_hov`` on the fly
  block) and accumulates, per cell ``i`` and direction ``d``,
  ``S_d[i] = sum_n lambda_{n+1}[nbr_d(i)] fly_n[i]`` (and the same for the cell
  itself and its hover species);
* the sensitivities of ``L`` to each transfer rate ``k_{i->nbr_d(i)}``, to the loss
  rate and to the hover rate of each cell follow in closed form
  (``dL/dk_{i->j} = dt (S_j - S_i)``, ...), and the chain rule through the rate
  build (:meth:`MacroModel.stencil`, differentiated by central differences of the
  vectorised rate build -- exact for ``v``, ``D``, ``k_hov``, which enter the rates
  linearly, and O(h^2) accurate for ``x_B``, ``y_B``) gives ``dL/dp``.

``r_v`` is discrete and has no gradient; callers enumerate or perturb it.

Robot failures (``model.failure_rate`` lambda > 0, issue 12): the forward pass is the
recursion ``q P`` (``q = exp(-lambda dt)``) of
:func:`hive_supervisor.macro.integrators.euler_coefficients`, whose visits are the visits
made (flowers pollinated); every coefficient then carries the factor ``q`` and the hover
coefficient also ``1/s`` (the kernels' rescaled hover variable), so the closed-form
sensitivities above are multiplied by ``q`` (and ``dL/dk_hov``'s hover part by ``q/s``):
still exact. lambda is a property of the swarm, not a planned parameter.

Checkpointing (``SortieAdjoint(..., checkpoint=...)``): instead of all ``T`` flying
populations (``T x (ny+2)(nx+2)`` numbers: 24 kB per cell at 3000 steps, 2.1 GB at the
100x field) the forward pass keeps the full state (fly, hover) every ``K`` steps
(``K = ceil(sqrt(T))`` by default), and the backward pass recomputes each segment of
``K`` steps from its checkpoint, last segment first: memory ``(2 T/K + K)`` grids, i.e.
O(sqrt(T)) x cells (about 165 grids instead of 3000 at T = 3000), for one more forward
pass. The recomputed segment is the same arithmetic as the stored pass, so the visits
and gradients are bit-identical to the stored version (checked in the tests).
``checkpoint="auto"`` (default) stores when the stored pass fits in
:data:`STORE_BYTES` and checkpoints otherwise.

Fast kernel on big grids: when the model's Euler kernel is the tiled one
(:func:`hive_supervisor.macro.integrators.use_tiled`: ``kernel="auto"`` on grids of at least
:data:`hive_supervisor.macro.integrators.TILED_MIN_CELLS` padded cells -- field-100x --
or ``kernel="tiled"``), the stored forward pass, the checkpointed forward pass and every
recomputed segment run :func:`hive_supervisor.macro._tiled.euler_tiled` (temporally
blocked over the active box, the same per-cell arithmetic): visits and gradients are
bit-identical to the plain kernels' (tested). The backward sweep is unchanged.

The cost of one gradient is about four forward evaluations (:data:`GRADIENT_COST`; five
with checkpointing, but the budget unit stays the same so that results do not depend on it).
The continuous parameters are ordered ``[v, D, k_hov (1 shared or Q per row), x_B, y_B]``
(see :func:`continuous_vector`).
"""

from __future__ import annotations

import math

import numpy as np

from bee_agent.params import SortieParams

from .macro.integrators import failure_hover_scale

try:  # numba is a project requirement; the numpy fallback is slow but exact
    import numba as _nb
except Exception:  # pragma: no cover - depends on the environment
    _nb = None

STORE_BYTES = 256 * 2 ** 20
"""``checkpoint="auto"``: the largest stored forward pass (bytes) before checkpointing is
used instead (the paper's field stores 24 MB; 16x 340 MB and 100x 2.1 GB checkpoint)."""

POOL_BYTES = 256 * 2 ** 20
"""Memory limit of the state buffers a :class:`SortieAdjoint` keeps for reuse (bytes; at the
paper's field 8 buffers of 24 MB, none at 100x where one stored forward pass is 2.1 GB)."""

GRADIENT_COST = 4
"""Cost of one forward-with-states + adjoint pass, in units of one macro sortie evaluation
(measured 3.5-4.5x on the 2-core machine: forward ~1.5x, backward ~2.5x)."""


# ------------------------------------------------------------------------------------
# parameter vector <-> SortieParams
# ------------------------------------------------------------------------------------
def continuous_names(num_rows: int, shared_k_hov: bool) -> list:
    """Names of the continuous parameters in :func:`continuous_vector` order."""
    k = ["k_hov"] if shared_k_hov else [f"k_hov_{q}" for q in range(1, num_rows + 1)]
    return ["v", "D", *k, "x_B", "y_B"]


def continuous_vector(params: SortieParams, shared_k_hov: bool) -> np.ndarray:
    """``[v, D, k_hov.., x_B, y_B]`` of ``params`` (the first row's rate when shared)."""
    k = params.hover_rate_per_row
    k = k[:1] if shared_k_hov else k
    return np.concatenate([[params.speed, params.diffusion], k, [params.beacon_x, params.beacon_y]])


def params_from_continuous(x, switch_row: int, num_rows: int) -> SortieParams:
    """Inverse of :func:`continuous_vector` (``k_hov`` expanded to ``num_rows`` rows)."""
    x = np.asarray(x, dtype=float)
    k = x[2:-2]
    if k.size == 1:
        k = np.repeat(k, num_rows)
    return SortieParams(x[0], x[1], k, x[-2], x[-1], int(switch_row))


# ------------------------------------------------------------------------------------
# kernels
# ------------------------------------------------------------------------------------
def _forward_store_py(a, cW, cE, cS, cN, kf, kh, fly0, n_steps, F=None):
    """Euler recursion of :meth:`MacroModel.euler_coefficients` from ``(fly0, 0)``: fills
    ``F[n]`` with the flying populations for n = 0..n_steps-1 (``F`` is allocated unless a
    buffer of shape (n_steps, ny+2, nx+2) is given); returns ``(F, sum_n F[n])``."""
    ny2, nx2 = a.shape
    if F is None or F.shape != (n_steps, ny2, nx2):
        F = np.empty((n_steps, ny2, nx2))
    f = fly0.copy()
    h = np.zeros_like(f)
    acc = np.zeros_like(f)
    for n in range(n_steps):
        F[n] = f
        acc += f
        fn = a * f + kf * h
        fn[1:-1, 1:-1] += (cW[1:-1, 1:-1] * f[1:-1, :-2] + cE[1:-1, 1:-1] * f[1:-1, 2:]
                           + cS[1:-1, 1:-1] * f[:-2, 1:-1] + cN[1:-1, 1:-1] * f[2:, 1:-1])
        h = h - kf * h + kh * f
        f = fn
    return F, acc


def _backward_py(a, cW, cE, cS, cN, kf, kh, F, gk):
    n_steps, ny2, nx2 = F.shape
    lf = np.zeros((ny2, nx2))
    lh = np.zeros((ny2, nx2))
    P = np.zeros((6, ny2, nx2))   # self, E, W, N, S, hover
    for n in range(n_steps - 1, -1, -1):
        f = F[n]
        P[0] += lf * f
        P[1, 1:-1, 1:-1] += lf[1:-1, 2:] * f[1:-1, 1:-1]
        P[2, 1:-1, 1:-1] += lf[1:-1, :-2] * f[1:-1, 1:-1]
        P[3, 1:-1, 1:-1] += lf[2:, 1:-1] * f[1:-1, 1:-1]
        P[4, 1:-1, 1:-1] += lf[:-2, 1:-1] * f[1:-1, 1:-1]
        P[5] += lh * f
        new = a * lf + kh * lh + gk
        new[1:-1, 1:-1] += (cW[1:-1, 2:] * lf[1:-1, 2:] + cE[1:-1, :-2] * lf[1:-1, :-2]
                            + cS[2:, 1:-1] * lf[2:, 1:-1] + cN[:-2, 1:-1] * lf[:-2, 1:-1])
        lh = kf * lf + (1.0 - kf) * lh
        new[0, :] = 0.0
        new[-1, :] = 0.0
        new[:, 0] = 0.0
        new[:, -1] = 0.0
        lf = new
    return P


if _nb is not None:
    # Loops are split so that each inner loop vectorises (a store into F inside the
    # stencil loop, or the accumulations next to the recursion, cost 2-3x).
    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def _forward_store_c(C, fly0, n_steps, F):  # pragma: no cover - compiled
        """``C`` = (a, cW, cE, cS, cN, kf, kh) packed (7, ny+2, nx+2). Fills ``F[n]``
        (interior cells) with the flying populations for n = 0..n_steps-1; returns their sum."""
        _, ny2, nx2 = C.shape
        S0 = np.zeros((2, ny2, nx2))
        S1 = np.zeros((2, ny2, nx2))
        acc = np.zeros((ny2, nx2))
        for iy in range(ny2):
            for ix in range(nx2):
                S0[0, iy, ix] = fly0[iy, ix]
        for n in range(n_steps):
            for iy in range(1, ny2 - 1):
                for ix in range(1, nx2 - 1):
                    f = S0[0, iy, ix]
                    h = S0[1, iy, ix]
                    S1[0, iy, ix] = (C[0, iy, ix] * f + C[1, iy, ix] * S0[0, iy, ix - 1]
                                     + C[2, iy, ix] * S0[0, iy, ix + 1] + C[3, iy, ix] * S0[0, iy - 1, ix]
                                     + C[4, iy, ix] * S0[0, iy + 1, ix] + C[5, iy, ix] * h)
                    S1[1, iy, ix] = h - C[5, iy, ix] * h + C[6, iy, ix] * f
                for ix in range(1, nx2 - 1):
                    F[n, iy, ix] = S0[0, iy, ix]
                    acc[iy, ix] += S0[0, iy, ix]
            S0, S1 = S1, S0
        return acc

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def _backward_c(C, F, gk):  # pragma: no cover - compiled
        """Adjoint sweep from ``lambda_T = 0``; returns the sums ``P`` (6, ny+2, nx+2):
        own, east, west, north, south neighbour's fly adjoint and own hover adjoint,
        each times the cell's ``fly_n``, summed over n (one :func:`_backward_seg_c`
        sweep over every step)."""
        n_steps, ny2, nx2 = F.shape
        L = np.zeros((2, ny2, nx2))
        P = np.zeros((6, ny2, nx2))
        _backward_seg_c(C, F, n_steps, gk, L, P)
        return P

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def _forward_ckpt_c(C, S_init, n_steps, K, CK):  # pragma: no cover - compiled
        """The recursion of :func:`_forward_store_c` from the state ``S_init`` (2, ny+2, nx+2)
        keeping the state at steps 0, K, 2K, ... in ``CK`` (n_seg, 2, ny+2, nx+2) instead of
        every ``fly_n``; returns the sum of the flying populations."""
        _, ny2, nx2 = C.shape
        S0 = S_init.copy()
        S1 = np.zeros((2, ny2, nx2))
        acc = np.zeros((ny2, nx2))
        for n in range(n_steps):
            if n % K == 0:
                CK[n // K] = S0
            for iy in range(1, ny2 - 1):
                for ix in range(1, nx2 - 1):
                    f = S0[0, iy, ix]
                    h = S0[1, iy, ix]
                    S1[0, iy, ix] = (C[0, iy, ix] * f + C[1, iy, ix] * S0[0, iy, ix - 1]
                                     + C[2, iy, ix] * S0[0, iy, ix + 1] + C[3, iy, ix] * S0[0, iy - 1, ix]
                                     + C[4, iy, ix] * S0[0, iy + 1, ix] + C[5, iy, ix] * h)
                    S1[1, iy, ix] = h - C[5, iy, ix] * h + C[6, iy, ix] * f
                for ix in range(1, nx2 - 1):
                    acc[iy, ix] += S0[0, iy, ix]
            S0, S1 = S1, S0
        return acc

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def _segment_c(C, S_init, n_steps, F):  # pragma: no cover - compiled
        """``n_steps`` steps of the recursion from the state ``S_init``, filling ``F[k]``
        (interior cells) with the flying populations of step k (the recomputation of one
        checkpointed segment; the same arithmetic as :func:`_forward_store_c`)."""
        _, ny2, nx2 = C.shape
        S0 = S_init.copy()
        S1 = np.zeros((2, ny2, nx2))
        for n in range(n_steps):
            for iy in range(1, ny2 - 1):
                for ix in range(1, nx2 - 1):
                    f = S0[0, iy, ix]
                    h = S0[1, iy, ix]
                    S1[0, iy, ix] = (C[0, iy, ix] * f + C[1, iy, ix] * S0[0, iy, ix - 1]
                                     + C[2, iy, ix] * S0[0, iy, ix + 1] + C[3, iy, ix] * S0[0, iy - 1, ix]
                                     + C[4, iy, ix] * S0[0, iy + 1, ix] + C[5, iy, ix] * h)
                    S1[1, iy, ix] = h - C[5, iy, ix] * h + C[6, iy, ix] * f
                for ix in range(1, nx2 - 1):
                    F[n, iy, ix] = S0[0, iy, ix]
            S0, S1 = S1, S0

    @_nb.njit(cache=True, nogil=True, fastmath=True)
    def _backward_seg_c(C, F, n_steps, gk, L, P):  # pragma: no cover - compiled
        """The sweep of :func:`_backward_c` over one segment (``F[n_steps-1]`` down to
        ``F[0]``), continuing from the adjoint ``L`` (2, ny+2, nx+2) and the sums ``P``
        (both updated in place)."""
        _, ny2, nx2 = C.shape
        L0 = L.copy()
        L1 = np.zeros((2, ny2, nx2))
        for n in range(n_steps - 1, -1, -1):
            for iy in range(1, ny2 - 1):
                for ix in range(1, nx2 - 1):
                    f = F[n, iy, ix]
                    P[0, iy, ix] += L0[0, iy, ix] * f
                    P[1, iy, ix] += L0[0, iy, ix + 1] * f
                    P[2, iy, ix] += L0[0, iy, ix - 1] * f
                    P[3, iy, ix] += L0[0, iy + 1, ix] * f
                    P[4, iy, ix] += L0[0, iy - 1, ix] * f
                    P[5, iy, ix] += L0[1, iy, ix] * f
                for ix in range(1, nx2 - 1):
                    lc = L0[0, iy, ix]
                    lh = L0[1, iy, ix]
                    L1[0, iy, ix] = (C[0, iy, ix] * lc + C[1, iy, ix + 1] * L0[0, iy, ix + 1]
                                     + C[2, iy, ix - 1] * L0[0, iy, ix - 1] + C[3, iy + 1, ix] * L0[0, iy + 1, ix]
                                     + C[4, iy - 1, ix] * L0[0, iy - 1, ix] + C[6, iy, ix] * lh + gk[iy, ix])
                    L1[1, iy, ix] = C[5, iy, ix] * lc + (1.0 - C[5, iy, ix]) * lh
            L0, L1 = L1, L0
        L[:, :, :] = L0

    def _forward_store_nb(a, cW, cE, cS, cN, kf, kh, fly0, n_steps, F=None, tiled=False, flush=False):
        C = np.ascontiguousarray(np.stack([a, cW, cE, cS, cN, kf, kh]))
        if F is None or F.shape != (n_steps,) + a.shape:
            F = np.empty((n_steps,) + a.shape)
        if tiled or flush:
            acc = _tiled_forward(C, np.stack([fly0, np.zeros_like(fly0)]), n_steps, flush, F=F)
        else:
            acc = _forward_store_c(C, np.ascontiguousarray(fly0), n_steps, F)
        return F, acc

    def _backward_nb(a, cW, cE, cS, cN, kf, kh, F, gk):
        C = np.ascontiguousarray(np.stack([a, cW, cE, cS, cN, kf, kh]))
        return _backward_c(C, F, np.ascontiguousarray(gk))
else:  # pragma: no cover
    _forward_store_nb = _forward_store_py
    _backward_nb = _backward_py


def _tiled_forward(C, S_init, n_steps, flush, F=None, CK=None, K=1):
    """:func:`hive_supervisor.macro._tiled.euler_tiled` from ``S_init`` (not modified): fills
    ``F[n]`` (interior) with ``fly_n`` if given, the checkpoints ``CK[k]`` = state at step
    ``k K`` if given; returns the sum of the flying populations (padded grid)."""
    from .macro import _tiled
    shape = C.shape[1:]
    F = np.zeros((0,) + shape) if F is None else F
    CK = np.zeros((0, 2) + shape) if CK is None else CK
    S = np.array(S_init, dtype=float, order="C", copy=True)
    return _tiled.euler_tiled(C, S, int(n_steps), _tiled.wavefront_depth(shape[1]), bool(flush), F, 0, CK, int(K))


# ------------------------------------------------------------------------------------
# the adjoint
# ------------------------------------------------------------------------------------
class SortieAdjoint:
    """Visits of one sortie and the gradient of a scalar of them, for one macro model.

    ``model`` is a :class:`hive_supervisor.macro.MacroModel` with the Euler integrator
    (any scheme; ``"fine"`` is supported on its internal grid, at a fixed sub-step count).
    """

    def __init__(self, model, n_robots: int, *, shared_k_hov: bool = True, backend: str = "auto",
                 fd_steps: dict | None = None, checkpoint="auto"):
        if getattr(model, "integrator", "euler") != "euler":
            raise ValueError("SortieAdjoint: the adjoint is of the explicit-Euler recursion "
                             "(model.integrator must be 'euler')")
        if getattr(model, "battery", None) is not None:
            raise ValueError("SortieAdjoint: no adjoint of the battery approximation (model.battery must be None)")
        self.model = model
        self.layout = model.layout
        self.n_robots = int(n_robots)
        self.shared_k_hov = bool(shared_k_hov)
        self.backend = backend
        if backend == "auto":
            self.backend = "numba" if _nb is not None else "numpy"
        # central-difference steps for the rate build (v, D, k_hov enter linearly: any step is exact)
        self.fd_steps = {"v": 1e-3, "D": 1e-3, "k_hov": 1e-3, "x_B": 1e-4, "y_B": 1e-4}
        if fd_steps:
            self.fd_steps.update(fd_steps)
        q = self.layout.num_rows
        self.names = continuous_names(q, self.shared_k_hov)
        self._pool = []
        if not (checkpoint in ("auto", None, False, True) or (isinstance(checkpoint, int) and checkpoint >= 1)):
            raise ValueError(f"checkpoint: expected 'auto', True, False or a segment length >= 1, got {checkpoint!r}")
        self.checkpoint = checkpoint
        """``"auto"`` (checkpoint when the stored pass would exceed :data:`STORE_BYTES`), ``True``
        (segments of ``ceil(sqrt(T))`` steps), ``False``/``None`` (store every step) or a
        segment length in steps. Checkpointing needs the numba backend (numpy: stored)."""

    # -------------------------------------------------------------------------------
    def _kernels(self):
        if self.backend == "numba":
            tiled, flush = self._tiled(), bool(getattr(self.model, "flush_subnormals", False))
            fwd = lambda *a, **k: _forward_store_nb(*a, tiled=tiled, flush=flush, **k)  # noqa: E731
            return fwd, _backward_nb
        return _forward_store_py, _backward_py

    def _tiled(self) -> bool:
        """Whether the forward passes run the tiled kernel (the model's ``kernel`` choice on
        its padded grid; see :func:`hive_supervisor.macro.integrators.use_tiled`)."""
        from .macro.integrators import use_tiled
        m = self.model
        return self.backend == "numba" and use_tiled((m.ny + 2, m.nx + 2), getattr(m, "kernel", "auto"),
                                                     bool(getattr(m, "flush_subnormals", False)))

    def _setup(self, params):
        m = self.model
        p = params.for_rows(self.layout.num_rows)
        st = m.stencil(p)
        nsub = m.substeps(p, st) if m.scheme in ("fine", "accurate") else m.substeps(p)
        dt = m.dt / nsub
        n_steps = m.steps_per_sortie * nsub
        fly0 = np.pad(m.initial_fly(self.n_robots).reshape(m.ny, m.nx), 1)
        if st.rates.shape[0] == 8:    # the 9-point stencil: one packed array (11, ny+2, nx+2)
            from .macro.ninepoint import coefficients9
            return p, st, dt, n_steps, coefficients9(m.grid, st, m.k_fly, dt, m.failure_rate), fly0
        coeffs = m.euler_coefficients(st, dt)
        return p, st, dt, n_steps, coeffs, fly0

    def visits(self, params: SortieParams) -> np.ndarray:
        """Visits (M,) of one sortie by this module's own forward pass (equals
        ``model.sortie_visits`` to rounding; used to check the two agree)."""
        fwd, _ = self._kernels()
        p, st, dt, n_steps, coeffs, fly0 = self._setup(params)
        if isinstance(coeffs, np.ndarray):      # 9-point
            _, acc = self._forward9(coeffs, fly0, n_steps)
            acc = np.ascontiguousarray(acc[1:-1, 1:-1]).reshape(-1)
            return self.model.aggregate(dt * st.k_hov * acc)
        F, acc = fwd(*coeffs, fly0, n_steps)
        m = self.model
        acc = np.ascontiguousarray(acc[1:-1, 1:-1]).reshape(-1)
        return m.aggregate(dt * st.k_hov * acc)

    def _dstencil(self, p: SortieParams):
        """Central-difference derivatives of the rate build wrt the continuous params:
        list of (d_rates (4, m), d_loss (m,), d_khov (m,)) in :attr:`names` order."""
        m = self.model
        x0 = continuous_vector(p, self.shared_k_hov)
        q = self.layout.num_rows
        keys = ["v", "D"] + ["k_hov"] * (x0.size - 4) + ["x_B", "y_B"]
        out = []
        for k, key in enumerate(keys):
            h = self.fd_steps[key]
            xp = x0.copy()
            xm = x0.copy()
            xp[k] += h
            xm[k] -= h
            sp_ = m.stencil(params_from_continuous(xp, p.switch_row, q))
            sm_ = m.stencil(params_from_continuous(xm, p.switch_row, q))
            out.append(((sp_.rates - sm_.rates) / (2 * h), (sp_.loss - sm_.loss) / (2 * h),
                        (sp_.k_hov - sm_.k_hov) / (2 * h)))
        return out

    def segment_length(self, n_steps: int) -> int:
        """Steps per checkpointed segment for a sortie of ``n_steps`` steps (0: store every step)."""
        if self.backend != "numba" or self.checkpoint in (None, False):
            return 0
        if self.checkpoint == "auto":
            if n_steps * (self.model.ny + 2) * (self.model.nx + 2) * 8 <= STORE_BYTES:
                return 0
            return int(np.ceil(np.sqrt(n_steps)))
        if self.checkpoint is True:
            return int(np.ceil(np.sqrt(n_steps)))
        return min(int(self.checkpoint), max(1, n_steps))

    def forward(self, params: SortieParams):
        """Forward pass: ``(visits (M,), state)``; ``state`` feeds :meth:`backward` (every
        step's flying population, or checkpoints: see :meth:`segment_length`)."""
        fwd, _ = self._kernels()
        m = self.model
        p, st, dt, n_steps, coeffs, fly0 = self._setup(params)
        K = self.segment_length(n_steps)
        if isinstance(coeffs, np.ndarray):      # 9-point (hive_supervisor.macro.ninepoint)
            return self._forward9_state(p, st, dt, coeffs, fly0, n_steps, K)
        if K:
            C = np.ascontiguousarray(np.stack(coeffs))
            S_init = np.zeros((2,) + fly0.shape)
            S_init[0] = fly0
            CK = np.empty(((n_steps + K - 1) // K, 2) + fly0.shape)
            if self._tiled():
                acc_pad = _tiled_forward(C, S_init, n_steps, getattr(m, "flush_subnormals", False), CK=CK, K=K)
            else:
                acc_pad = _forward_ckpt_c(C, S_init, n_steps, K, CK)
            acc = np.ascontiguousarray(acc_pad[1:-1, 1:-1]).reshape(-1)
            visits = m.aggregate(dt * st.k_hov * acc)
            return visits, (p, st, dt, coeffs, ("checkpoints", C, CK, K, n_steps), acc)
        buf = self._pool.pop() if self._pool else None
        F, acc_pad = fwd(*coeffs, fly0, n_steps, buf)
        acc = np.ascontiguousarray(acc_pad[1:-1, 1:-1]).reshape(-1)
        visits = m.aggregate(dt * st.k_hov * acc)
        return visits, (p, st, dt, coeffs, F, acc)

    def _forward9(self, C, fly0, n_steps, F=None):
        """Stored forward pass of the 9-point recursion: ``(F, acc)`` (padded grids)."""
        from .macro import ninepoint as nine
        if F is None or F.shape != (n_steps,) + fly0.shape:
            F = np.empty((n_steps,) + fly0.shape)
        if self.backend == "numba" and nine._nb is not None:
            S_init = np.zeros((2,) + fly0.shape)
            S_init[0] = fly0
            return F, nine.forward_store9(C, S_init, n_steps, F)
        F, acc, _, _ = nine.forward_store_py(C, fly0, n_steps, F)
        return F, acc

    def _forward9_state(self, p, st, dt, C, fly0, n_steps, K):
        """:meth:`forward` for the 9-point stencil (stored or checkpointed)."""
        from .macro import ninepoint as nine
        m = self.model
        if K and nine._nb is not None:
            S_init = np.zeros((2,) + fly0.shape)
            S_init[0] = fly0
            CK = np.empty(((n_steps + K - 1) // K, 2) + fly0.shape)
            acc_pad = nine.forward_ckpt9(C, S_init, n_steps, K, CK)
            F = ("checkpoints9", C, CK, K, n_steps)
        else:
            buf = self._pool.pop() if self._pool else None
            F, acc_pad = self._forward9(C, fly0, n_steps, buf)
        acc = np.ascontiguousarray(acc_pad[1:-1, 1:-1]).reshape(-1)
        return m.aggregate(dt * st.k_hov * acc), (p, st, dt, C, F, acc)

    def _backward9(self, state, g_int, g_pad, lam):
        """:meth:`backward` for the 9-point stencil: the sums of
        :func:`hive_supervisor.macro.ninepoint.backward_py` give ``dL/dr_k = dt (P_k - P_self)``
        for each of the 8 directions, ``dL/dloss = -dt P_self`` and
        ``dL/dk_hov = dt (P_hov - P_self) + dt g acc`` (times ``q`` and the hover rescaling
        under failures, as for the 5-point stencil)."""
        from .macro import ninepoint as nine
        m = self.model
        p, st, dt, C, F, acc = state
        if lam > 0:
            q = math.exp(-lam * dt)
            kf0 = np.pad(np.where(m.grid.flower, dt * m.k_fly, 0.0).reshape(m.ny, m.nx), 1)
            s_hov = failure_hover_scale(kf0, q)
            gk = np.ascontiguousarray(np.pad((dt * st.k_hov).reshape(m.ny, m.nx), 1) * g_pad)
        else:
            gk = np.ascontiguousarray(C[10] * g_pad)
        shape = C.shape[1:]
        if isinstance(F, tuple):      # checkpoints: recompute each segment, last first
            _, C, CK, K, n_steps = F
            L = np.zeros((2,) + shape)
            P = np.zeros((10,) + shape)
            Fseg = np.empty((K,) + shape)
            for seg in range(CK.shape[0] - 1, -1, -1):
                ns = min(K, n_steps - seg * K)
                nine.segment9(C, CK[seg], ns, Fseg)
                nine.backward_seg9(C, Fseg, ns, gk, L, P)
        else:
            if self.backend == "numba" and nine._nb is not None:
                L = np.zeros((2,) + shape)
                P = np.zeros((10,) + shape)
                nine.backward_seg9(C, F, F.shape[0], gk, L, P)
            else:
                P = nine.backward_py(C, F, gk)
            if (len(self._pool) + 1) * F.nbytes <= POOL_BYTES:
                self._pool.append(F)
        cut = lambda z: np.ascontiguousarray(z[1:-1, 1:-1]).reshape(-1)
        S = [cut(P[k]) for k in range(10)]
        dr = dt * (np.stack(S[1:9]) - S[0][None, :])                # DIRECTIONS9 order
        dloss = -dt * S[0]
        dkh = dt * (S[9] - S[0]) + dt * g_int * acc
        if lam > 0:
            dr = q * dr
            dloss = q * dloss
            dkh = dt * (q * S[9] / cut(s_hov) - q * S[0]) + dt * g_int * acc
        return np.array([float((dr * d_r).sum() + dloss @ d_l + dkh @ d_k)
                         for d_r, d_l, d_k in self._dstencil(p)])

    def backward(self, state, dL_dV) -> np.ndarray:
        """Gradient of ``L = sum_i dL_dV[i] V_i`` wrt the continuous parameters
        (:attr:`names` order), from the ``state`` of :meth:`forward`. The state is
        consumed (its buffer is recycled): call ``backward`` once per ``forward``."""
        _, bwd = self._kernels()
        m = self.model
        p, st, dt, coeffs, F, acc = state
        g = np.asarray(dL_dV, dtype=float).reshape(-1)
        g_int = m.grid.to_internal(g)
        g_pad = np.pad(g_int.reshape(m.ny, m.nx), 1)
        lam = float(getattr(m, "failure_rate", 0.0))
        if isinstance(coeffs, np.ndarray):      # 9-point (hive_supervisor.macro.ninepoint)
            return self._backward9(state, g_int, g_pad, lam)
        a, cW, cE, cS, cN, kf, kh = coeffs
        if lam > 0:   # coefficients of q P with the hover variable rescaled (integrators docstring)
            q = math.exp(-lam * dt)
            kf0 = np.pad(np.where(m.grid.flower, dt * m.k_fly, 0.0).reshape(m.ny, m.nx), 1)
            s_hov = failure_hover_scale(kf0, q)
            gk = np.ascontiguousarray(np.pad((dt * st.k_hov).reshape(m.ny, m.nx), 1) * g_pad)
        else:
            gk = np.ascontiguousarray(kh * g_pad)
        if isinstance(F, tuple):      # checkpoints: recompute each segment, last first
            _, C, CK, K, n_steps = F
            L = np.zeros((2,) + a.shape)
            P = np.zeros((6,) + a.shape)
            Fseg = np.empty((K,) + a.shape)
            tiled, flush = self._tiled(), bool(getattr(m, "flush_subnormals", False))
            for seg in range(CK.shape[0] - 1, -1, -1):
                ns = min(K, n_steps - seg * K)
                if tiled:
                    _tiled_forward(C, CK[seg], ns, flush, F=Fseg[:ns])
                else:
                    _segment_c(C, CK[seg], ns, Fseg)
                _backward_seg_c(C, Fseg, ns, gk, L, P)
        else:
            P = bwd(a, cW, cE, cS, cN, kf, kh, F, gk)
            if (len(self._pool) + 1) * F.nbytes <= POOL_BYTES:
                self._pool.append(F)     # reuse the state buffer (avoids page faults on 24 MB)
        cut = lambda z: np.ascontiguousarray(z[1:-1, 1:-1]).reshape(-1)
        S0, SE, SW, SN, SS, SH = (cut(P[k]) for k in range(6))
        # sensitivities to the stencil entries: rate i->j moves dt*rate*fly_n[i] from i to j
        dr = dt * (np.stack([SE, SW, SN, SS]) - S0[None, :])   # stencil order E, W, N, S
        dloss = -dt * S0
        dkh = dt * (SH - S0) + dt * g_int * acc
        if lam > 0:   # every coefficient carries q; the hover coefficient kh also 1/s
            dr = q * dr
            dloss = q * dloss
            dkh = dt * (q * SH / cut(s_hov) - q * S0) + dt * g_int * acc
        return np.array([float((dr * d_r).sum() + dloss @ d_l + dkh @ d_k)
                         for d_r, d_l, d_k in self._dstencil(p)])

    def value_and_grad(self, params: SortieParams, dL_dV) -> tuple:
        """``(V, dL/dx)``: the visits (M,) of the sortie and the gradient of
        ``L = sum_i dL_dV[i] V_i`` (the vector-Jacobian product ``dL_dV^T dV/dx``)
        with respect to the continuous parameters ``x`` (:attr:`names` order)."""
        visits, state = self.forward(params)
        return visits, self.backward(state, dL_dV)


# ------------------------------------------------------------------------------------
# smooth surrogates of the metrics (value and dValue/dV)
# ------------------------------------------------------------------------------------
def surrogate(name: str, visits, target, *, width: float = 5.0):
    """Smooth stand-in for metric ``name`` on one visit map: ``(value, d value / d visits)``.

    * ``f1``: ``mean(1 - w*softplus((t - V)/(w)) / t)`` with ``w = width`` (visits) --
      ``min(V/t, 1)`` smoothed over ``width`` visits;
    * ``f2``: ``mean(sigmoid((V - t)/width))``;
    * ``f3``: ``-sum(sqrt((V - t)^2 + width^2) - width)``.

    Cells with ``target == 0`` (no flowers) do not count. ``width -> 0`` recovers the metric.
    """
    v = np.asarray(visits, dtype=float)
    t = np.asarray(target, dtype=float)
    mask = t > 0
    mf = int(mask.sum())
    grad = np.zeros_like(v)
    vv, tt = v[mask], t[mask]
    w = float(width)
    if name == "f1":
        z = (tt - vv) / w
        sp_ = np.logaddexp(0.0, z)
        val = float(np.mean(1.0 - w * sp_ / tt))
        sig = 0.5 * (1.0 + np.tanh(0.5 * z))
        grad[mask] = sig / tt / mf
    elif name == "f2":
        z = (vv - tt) / w
        sig = 0.5 * (1.0 + np.tanh(0.5 * z))
        val = float(np.mean(sig))
        grad[mask] = sig * (1.0 - sig) / w / mf
    elif name == "f3":
        d = vv - tt
        r = np.sqrt(d * d + w * w)
        val = float(-np.sum(r - w))
        grad[mask] = -d / r
    else:
        raise ValueError(f"metric: expected f1, f2 or f3, got {name!r}")
    return val, grad
