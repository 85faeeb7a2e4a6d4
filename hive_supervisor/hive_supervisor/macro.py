"""Macro-continuous model of the pollination swarm (Section III-B/C, eqs. 3-14).

The field is cut into the ``M`` square cells (side ``l``) of a
:class:`field_world.layout.FieldLayout`. The expected populations

.. math::

    \\mu = [\\mu_{B^1_{fly}} \\dots \\mu_{B^M_{fly}} \\,|\\, \\mu_{B^1_{hov}} \\dots
    \\mu_{B^M_{hov}} \\,|\\, \\mu_{V^1} \\dots \\mu_{V^M}]^T \\qquad (10)

obey the linear ODE ``d mu/dt = K mu`` (eq. 13), ``mu(t) = exp(K t) mu(0)``
(eq. 14), where ``K`` collects the reactions

* (3)  ``B^i_fly -> B^j_fly`` at ``k_ij`` for neighbouring cells ``i ~ j``;
* (4)  ``B^i_fly -> 0`` at ``k_ij`` across the domain boundary (robots lost);
* (8)  ``B^i_fly -> B^i_hov + V^i`` at ``k_hov,j`` for ``i`` in row ``j`` (``F_j``);
* (9)  ``B^i_hov -> B^i_fly`` at ``k_fly`` for ``i`` in ``F``;

written out in eq. (12). The transfer rate is ``k_ij = k^d_ij + k^v_ij`` with

* (5)  ``k^d = D / l^2``;
* (6)  ``k^v1_ij = max(v_n, 0) / l``, ``v_n`` the component of the velocity field of
  eq. (1) along the direction ``i -> j``, sampled at the midpoint of the edge that
  ``i`` and ``j`` share (upwind / donor-cell transfer);
* (7)  ``k^v2_ij = |v_n| / (2 l)`` (the numerical diffusion of the upwind scheme);

and the paper's choice ``k^v = k^v1 - k^v2`` (= ``v_n / (2 l)``, a central
difference, negative against the flow). Other choices are offered, see
:data:`SCHEMES`. The velocity field is always evaluated by
:func:`bee_agent.velocity.velocity_field` (the one definition of eq. 1), plus an
optional constant ``drift`` (for instance a wind estimate; the hive does not know
the real wind, so the default is zero).

Visits never feed back into the flying/hovering dynamics, so they are obtained by
quadrature: with explicit Euler at step ``dt`` (the paper's integrator)
``V_{n+1} = V_n + dt k_hov fly_n``, which is exactly the Euler step of the full
3M system. Losses across the boundary are accumulated the same way.

Integrators: ``"euler"`` (explicit Euler, ``round(t_s/dt)`` steps, Section IV) and
``"expm"`` (``scipy.sparse.linalg.expm_multiply`` of eq. 14). Backends for Euler:
``"numpy"`` (scipy.sparse matrix-vector products), ``"numba"`` (compiled 5-point
stencil kernels of :mod:`hive_supervisor._macro_kernels`) and ``"auto"`` (numba if
importable); both give the same numbers to ~1e-12 relative. Batches
(:meth:`MacroModel.sortie_visits_batch`) run in chunks of 16 parameter sets per
compiled call, on ``threads`` threads.

Readings of the paper fixed here:

* The velocity of a transfer is sampled at the midpoint of the shared edge (eqs.
  6-7), for the boundary loss (eq. 4) at the midpoint of the boundary edge. An edge
  lying exactly on ``x_{r_v}`` is east of the switch (``x >= x_{r_v}``: due east),
  as in eq. (1).
* ``k^v = k^v1 - k^v2`` (scheme ``"paper"``) is not clipped: rates against the
  flow are negative whenever the cell Peclet number ``|v_n| l / D`` exceeds 2, and
  so are some populations (Table II: down to about -15 visits in a cell).
* Eq. (8) creates a hovering robot *and* a visit, so the columns of the 3M x 3M
  ``K`` do not sum to zero: the fly and hover rows of a column sum to minus the
  boundary-loss rate, the visit row adds ``k_hov``.
* Hovering species exist only on flower cells (eq. 12); elsewhere they stay 0.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import expm_multiply

from bee_agent.checks import finite_number, finite_vector2
from bee_agent.params import SortieParams
from bee_agent.velocity import velocity_field

SCHEMES = ("paper", "upwind", "upwind-corrected", "fine")
"""Names of the transfer-rate schemes (see :data:`SCHEME_DOCS`)."""

SCHEME_DOCS = {
    "paper": "eqs. (5)-(7) as published: k = D/l^2 + k^v1 - k^v2 (central; rates against the flow "
             "can be negative, hence negative populations).",
    "upwind": "donor-cell upwind: k = D/l^2 + k^v1 (all rates >= 0; adds numerical diffusion |v_n| l/2).",
    "upwind-corrected": "k = max(D/l^2 - |v_n|/(2l), 0) + k^v1: upwind with its numerical diffusion "
                        "removed from D per edge, floored at zero (rates >= 0).",
    "fine": "upwind-corrected on an internal grid refined by `refine` (default 2, cells l/refine), "
            "Euler sub-stepped if needed for positivity, aggregated to the layout's cells.",
}

INTEGRATORS = ("euler", "expm")
BACKENDS = ("auto", "numpy", "numba")

# directions: east, west, north, south (dx, dy)
_DIRS = ((1, 0), (-1, 0), (0, 1), (0, -1))


def numba_available() -> bool:
    """True when the numba kernels import (and compile) in this environment."""
    try:
        from . import _macro_kernels  # noqa: F401
    except Exception:  # pragma: no cover - depends on the environment
        return False
    return True


@dataclass(frozen=True)
class MacroResult:
    """State of the macro model at the end of a run, on the layout's cells.

    ``fly``, ``hover``, ``visits`` are (M,) arrays (``visits`` counts the visits
    accrued during the run, ``mu_V(t) - mu_V(0)``); ``lost`` is the expected number
    of robots that left the domain (eq. 4); ``steps`` the Euler steps taken (0 for
    ``expm``).
    """

    fly: np.ndarray
    hover: np.ndarray
    visits: np.ndarray
    lost: float
    steps: int


@dataclass(frozen=True)
class Stencil:
    """Per-cell transfer rates on the internal grid (flat index ``iy*nx + ix``).

    ``rates[d]`` is the rate ``k_ij`` from each cell to its neighbour in direction
    ``d`` (east, west, north, south; 0 where there is no neighbour), ``loss`` the
    summed rate out of the domain (eq. 4), ``k_hov`` the hover rate of each cell
    (0 off flowers).
    """

    rates: np.ndarray
    loss: np.ndarray
    k_hov: np.ndarray


class MacroModel:
    """The macro-continuous model (eq. 13) of one field, for any sortie parameters.

    Parameters
    ----------
    layout : FieldLayout
        The field (cells of side ``l``).
    k_fly : float
        Rate of resuming flight after a visit (eq. 9).
    sortie_duration : float
        ``t_s``.
    dt : float
        Euler time step (the paper's 0.05 s); ``round(t_s/dt)`` steps per sortie.
    scheme : str
        One of :data:`SCHEMES` (default ``"paper"``, faithful to eqs. 5-7).
    integrator : str
        ``"euler"`` (the paper's) or ``"expm"`` (eq. 14 via ``expm_multiply``).
    drift : (float, float)
        Constant velocity added to eq. (1) when computing ``k^v`` (wind estimate).
    backend : str
        ``"numpy"``, ``"numba"`` or ``"auto"`` (numba if importable) for Euler.
    boundary_loss : bool
        Include the loss reactions (4) (default True). Without them the boundary
        is reflecting and ``K`` conserves robots.
    refine : int
        Refinement factor of the internal grid for ``scheme="fine"`` (ignored otherwise).
    threads : int or None
        Threads for :meth:`sortie_visits_batch` with the numba backend (default: the
        number of CPU cores); results do not depend on it.
    """

    def __init__(self, layout, *, k_fly, sortie_duration, dt, scheme="paper", integrator="euler",
                 drift=(0.0, 0.0), backend="auto", boundary_loss=True, refine=2, threads=None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme {scheme!r}: expected one of {', '.join(SCHEMES)}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator {integrator!r}: expected one of {', '.join(INTEGRATORS)}")
        if backend not in BACKENDS:
            raise ValueError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
        self.layout = layout
        self.k_fly = finite_number(k_fly, "k_fly", nonneg=True)
        self.sortie_duration = finite_number(sortie_duration, "sortie_duration", positive=True)
        self.dt = finite_number(dt, "dt", positive=True)
        self.scheme = scheme
        self.integrator = integrator
        self.drift = finite_vector2(drift, "drift")
        self.boundary_loss = bool(boundary_loss)
        if backend == "auto":
            backend = "numba" if numba_available() else "numpy"
        elif backend == "numba" and not numba_available():
            raise ImportError("backend='numba' requested but numba is not importable")
        self.backend = backend
        self.threads = max(1, int(threads if threads is not None else (os.cpu_count() or 1)))
        self.refine = int(refine) if scheme == "fine" else 1
        if self.refine < 1:
            raise ValueError("refine must be >= 1")
        self._build_grid()

    # ------------------------------------------------------------------ geometry
    @classmethod
    def from_scenario(cls, scenario, **kwargs) -> "MacroModel":
        """A model of ``scenario.layout`` with the scenario's k_fly, t_s and dt (overridable)."""
        sw = scenario.swarm
        args = dict(k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt)
        args.update(kwargs)
        return cls(scenario.layout, **args)

    def _build_grid(self):
        lay, r = self.layout, self.refine
        self.nx, self.ny = lay.nx * r, lay.ny * r          # internal grid
        self.l = lay.cell_size / r
        m = self.nx * self.ny
        self.num_internal = m
        ix = np.arange(m) % self.nx
        iy = np.arange(m) // self.nx
        ox, oy = lay.origin
        # parent (layout) cell of each internal cell
        self._parent = (iy // r) * lay.nx + (ix // r)
        self._row = lay.row_of_cell[self._parent]
        self._flower = self._row > 0
        # edge midpoints (E, W, N, S), computed from integer edge indices so that the two
        # cells sharing an edge sample the field at bit-identical points
        xe = [ox + (ix + 1) * self.l, ox + ix * self.l, ox + (ix + 0.5) * self.l, ox + (ix + 0.5) * self.l]
        ye = [oy + (iy + 0.5) * self.l, oy + (iy + 0.5) * self.l, oy + (iy + 1) * self.l, oy + iy * self.l]
        self._edge_x = np.stack(xe)
        self._edge_y = np.stack(ye)
        nbr = np.full((4, m), -1, dtype=np.int64)
        for d, (dx, dy) in enumerate(_DIRS):
            jx, jy = ix + dx, iy + dy
            ok = (jx >= 0) & (jx < self.nx) & (jy >= 0) & (jy < self.ny)
            nbr[d, ok] = (jy * self.nx + jx)[ok]
        self._nbr = nbr
        self._n_steps_sortie = int(round(self.sortie_duration / self.dt))

    # ------------------------------------------------------------------ parameters
    def _params(self, params) -> SortieParams:
        if not isinstance(params, SortieParams):
            params = SortieParams.from_vector(params)
        return params.for_rows(self.layout.num_rows)

    def stencil(self, params) -> Stencil:
        """Transfer rates of eqs. (4)-(7) for ``params`` on the internal grid (vectorised)."""
        p = self._params(params)
        l, D = self.l, p.diffusion
        vx, vy = velocity_field(self._edge_x, self._edge_y, speed=p.speed, beacon_xy=p.beacon_xy,
                                switch_x=self.layout.switch_x(p.switch_row), wind=self.drift)
        # component along i -> j: east +vx, west -vx, north +vy, south -vy
        vn = np.stack([vx[0], -vx[1], vy[2], -vy[3]])
        kv1 = np.maximum(vn, 0.0) / l                      # eq. (6)
        kv2 = np.abs(vn) / (2.0 * l)                       # eq. (7)
        kd = D / l ** 2                                    # eq. (5)
        if self.scheme == "paper":
            k = kd + (kv1 - kv2)
        elif self.scheme == "upwind":
            k = kd + kv1
        else:  # upwind-corrected, fine
            k = np.maximum(kd - kv2, 0.0) + kv1
        has_nbr = self._nbr >= 0
        rates = np.where(has_nbr, k, 0.0)
        loss = np.where(has_nbr, 0.0, k).sum(axis=0) if self.boundary_loss else np.zeros(self.num_internal)
        khov = np.zeros(self.num_internal)
        khov[self._flower] = p.hover_rate_per_row[self._row[self._flower] - 1]
        return Stencil(rates=rates, loss=loss, k_hov=khov)

    def substeps(self, params=None) -> int:
        """Euler sub-steps per ``dt``: 1 except for ``"fine"``, where it is the smallest
        count keeping ``dt_sub (sum of out rates + k_hov) <= 1`` (positivity)."""
        if self.scheme != "fine":
            return 1
        st = self.stencil(params)
        rmax = float(np.max(st.rates.sum(axis=0) + st.loss + st.k_hov))
        return max(1, int(math.ceil(self.dt * rmax / 0.999)))

    # ------------------------------------------------------------------ K of eq. (13)
    def rate_matrix(self, params, *, lost_row=False) -> sp.csr_matrix:
        """``K`` of eq. (13), a (3M, 3M) CSR matrix (fly | hover | visits, eq. 10).

        ``K[j, i] = k_ij`` for neighbours, ``K[i, i] = -(sum_j k_ij + loss_i + k_hov,i)``
        on the fly block; ``K[M+i, i] = K[2M+i, i] = k_hov,i`` (eq. 8 makes a hovering
        robot *and* a visit), ``K[i, M+i] = k_fly``, ``K[M+i, M+i] = -k_fly`` for
        ``i`` in ``F`` (eq. 9). The fly and hover rows of each column therefore sum
        to minus the boundary-loss rate (zero without loss); the visit rows add
        ``k_hov,i`` (visits are produced, not robots). With ``lost_row=True`` one
        extra row/column (index 3M) accumulates the lost robots, making the fly and
        hover columns robot-conserving. For ``scheme="fine"`` the matrix is that of
        the internal grid.
        """
        st = self.stencil(params)
        m = self.num_internal
        cells = np.arange(m)
        rows, cols, vals = [], [], []
        for d in range(4):
            ok = self._nbr[d] >= 0
            rows.append(self._nbr[d, ok])
            cols.append(cells[ok])
            vals.append(st.rates[d, ok])
        out = st.rates.sum(axis=0) + st.loss
        rows.append(cells); cols.append(cells); vals.append(-(out + st.k_hov))
        f = np.flatnonzero(self._flower)
        rows += [m + f, 2 * m + f, f, m + f]
        cols += [f, f, m + f, m + f]
        vals += [st.k_hov[f], st.k_hov[f], np.full(f.size, self.k_fly), np.full(f.size, -self.k_fly)]
        n = 3 * m
        if lost_row:
            lossy = np.flatnonzero(st.loss)
            rows.append(np.full(lossy.size, n)); cols.append(lossy); vals.append(st.loss[lossy])
            n += 1
        K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        return K.tocsr()

    # ------------------------------------------------------------------ initial condition
    def initial_fly(self, n_robots) -> np.ndarray:
        """Section IV: ``floor(N/M_H + 0.5)`` flying robots in each hive cell (split
        evenly over the sub-cells of the internal grid for ``"fine"``)."""
        pop = self.layout.initial_hive_population(n_robots)
        return pop[self._parent] / self.refine ** 2

    def _aggregate(self, arr):
        if self.refine == 1:
            return arr
        return np.bincount(self._parent, weights=arr, minlength=self.layout.num_cells)

    # ------------------------------------------------------------------ integration
    def _euler_steps(self, t):
        if t is None:
            return self._n_steps_sortie
        return int(round(float(t) / self.dt))

    def _euler_coeffs(self, st, dt):
        """dt-scaled stencil coefficients on the padded (ny+2, nx+2) grid."""
        ny, nx = self.ny, self.nx
        pad = lambda a: np.pad(a.reshape(ny, nx), 1)
        out = st.rates.sum(axis=0) + st.loss
        a = pad(1.0 - dt * (out + st.k_hov))
        R = [pad(dt * st.rates[d]) for d in range(4)]   # E, W, N, S outgoing, padded
        cW = np.zeros_like(a); cE = np.zeros_like(a); cS = np.zeros_like(a); cN = np.zeros_like(a)
        cW[:, 1:] = R[0][:, :-1]   # from west neighbour, moving east
        cE[:, :-1] = R[1][:, 1:]   # from east neighbour, moving west
        cS[1:, :] = R[2][:-1, :]   # from south neighbour, moving north
        cN[:-1, :] = R[3][1:, :]   # from north neighbour, moving south
        kf = pad(np.where(self._flower, dt * self.k_fly, 0.0))
        kh = pad(dt * st.k_hov)
        return a, cW, cE, cS, cN, kf, kh

    def _step_matrix(self, st, dt):
        """``P = I + dt A`` of the (fly | hover) Euler recursion, CSR (2M, 2M)."""
        m = self.num_internal
        cells = np.arange(m)
        f = np.flatnonzero(self._flower)
        out = st.rates.sum(axis=0) + st.loss
        rows, cols, vals = [], [], []
        for d in range(4):
            ok = self._nbr[d] >= 0
            rows.append(self._nbr[d, ok]); cols.append(cells[ok]); vals.append(dt * st.rates[d, ok])
        rows.append(cells); cols.append(cells); vals.append(1.0 - dt * (out + st.k_hov))
        rows += [m + f, f, m + f]
        cols += [f, m + f, m + f]
        vals += [dt * st.k_hov[f], np.full(f.size, dt * self.k_fly), np.full(f.size, 1.0 - dt * self.k_fly)]
        hov_off = np.setdiff1d(cells, f)   # hover species off flowers: identity (always 0)
        rows.append(m + hov_off); cols.append(m + hov_off); vals.append(np.ones(hov_off.size))
        P = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * m, 2 * m))
        return P.tocsr()

    def _run_euler_numpy(self, st, fly0, n_steps, dt):
        m = self.num_internal
        P = self._step_matrix(st, dt)
        s = np.concatenate([fly0, np.zeros(m)])
        s2 = np.empty_like(s)
        acc = np.zeros(m)
        matvec = _fast_csr_matvec(P)
        for _ in range(n_steps):
            acc += s[:m]
            matvec(s, s2)
            s, s2 = s2, s
        return s[:m].copy(), s[m:].copy(), acc

    def _run_euler_numba(self, st, fly0, n_steps, dt):
        from . import _macro_kernels as kern
        C = np.stack(self._euler_coeffs(st, dt))                  # (7, ny+2, nx+2)
        S = np.zeros((2,) + C.shape[1:])
        S[0, 1:-1, 1:-1] = fly0.reshape(self.ny, self.nx)
        acc = kern.euler_single(C, S, n_steps)
        cut = lambda z: np.ascontiguousarray(z[1:-1, 1:-1]).reshape(-1)
        return cut(S[0]), cut(S[1]), cut(acc)

    def _run(self, params, n_robots, t=None):
        """Internal-grid run: returns (fly, hover, visits, lost, steps)."""
        st = self.stencil(params)
        fly0 = self.initial_fly(n_robots)
        if self.integrator == "expm":
            m = self.num_internal
            K = self.rate_matrix(params, lost_row=True)
            mu0 = np.zeros(3 * m + 1)
            mu0[:m] = fly0
            tt = self.sortie_duration if t is None else float(t)
            mu = expm_multiply(K * tt, mu0, traceA=float(K.diagonal().sum()) * tt)
            return mu[:m], mu[m:2 * m], mu[2 * m:3 * m], float(mu[3 * m]), 0
        nsub = self.substeps(params)
        n_steps = self._euler_steps(t) * nsub
        dt = self.dt / nsub
        run = self._run_euler_numba if self.backend == "numba" else self._run_euler_numpy
        fly, hov, acc = run(st, fly0, n_steps, dt)
        return fly, hov, dt * st.k_hov * acc, float(dt * st.loss @ acc), n_steps

    # ------------------------------------------------------------------ public API
    def simulate(self, params, n_robots, *, t=None) -> MacroResult:
        """Run one sortie (or ``t`` seconds) from the hive; the state on the layout's cells."""
        fly, hov, vis, lost, steps = self._run(params, n_robots, t)
        return MacroResult(fly=self._aggregate(fly), hover=self._aggregate(hov), visits=self._aggregate(vis),
                           lost=lost, steps=steps)

    def sortie_state(self, params, n_robots, *, t=None):
        """``(fly, hover, visits)`` at ``t_s`` (or ``t``), each (M,); ``visits`` is
        ``mu_V(t_s) - mu_V(0)``."""
        r = self.simulate(params, n_robots, t=t)
        return r.fly, r.hover, r.visits

    def sortie_visits(self, params, n_robots) -> np.ndarray:
        """Expected visits per cell accrued in one sortie from the initial condition of
        Section IV (``floor(N/M_H + 0.5)`` flying robots per hive cell), (M,)."""
        return self.simulate(params, n_robots).visits

    def sortie_visits_batch(self, params_list, n_robots) -> np.ndarray:
        """:meth:`sortie_visits` for each parameter set, (B, M). With the numba Euler
        backend all sets advance together in one compiled loop (batch innermost)."""
        params_list = [self._params(p) for p in params_list]
        B = len(params_list)
        if B == 0:
            return np.zeros((0, self.layout.num_cells))
        if self.integrator != "euler" or self.backend != "numba":
            return np.stack([self.sortie_visits(p, n_robots) for p in params_list])
        nsubs = [self.substeps(p) for p in params_list]
        out = np.empty((B, self.layout.num_cells))
        # sets needing the same number of sub-steps run together
        for nsub in sorted(set(nsubs)):
            idx = [b for b in range(B) if nsubs[b] == nsub]
            out[idx] = self._batch_numba([params_list[b] for b in idx], n_robots, nsub)
        return out

    def _batch_numba(self, plist, n_robots, nsub):
        """Chunks of ``BATCH`` sets (the last padded with inert all-zero sets), run on
        ``threads`` threads (the kernel releases the GIL; chunks are independent, so
        the result does not depend on the thread count)."""
        from . import _macro_kernels as kern
        dt = self.dt / nsub
        n_steps = self._n_steps_sortie * nsub
        nb_ = kern.BATCH
        B = len(plist)
        sts = [self.stencil(p) for p in plist]
        coeffs = [np.stack(self._euler_coeffs(st, dt)) for st in sts]       # (7, ny+2, nx+2) each
        ny2, nx2 = coeffs[0].shape[1:]
        fly0 = np.zeros((ny2, nx2))
        fly0[1:-1, 1:-1] = self.initial_fly(n_robots).reshape(self.ny, self.nx)
        chunks = [list(range(s0, min(s0 + nb_, B))) for s0 in range(0, B, nb_)]

        def run(idx):
            C = np.zeros((7, ny2, nx2, nb_))
            for k, b in enumerate(idx):
                C[..., k] = coeffs[b]
            S = np.zeros((2, ny2, nx2, nb_))
            S[0, :, :, : len(idx)] = fly0[:, :, None]
            acc = kern.euler_batch(C.reshape(7, ny2, nx2 * nb_), S.reshape(2, ny2, nx2 * nb_), n_steps)
            return acc.reshape(ny2, nx2, nb_)[1:-1, 1:-1, : len(idx)].reshape(-1, len(idx))

        threads = min(self.threads, len(chunks))
        if threads > 1:
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(max_workers=threads) as pool:
                accs = list(pool.map(run, chunks))
        else:
            accs = [run(c) for c in chunks]
        acc = np.concatenate(accs, axis=1)                                  # (M_int, B)
        kh = np.stack([st.k_hov for st in sts], axis=-1)
        vis = (dt * kh * acc).T
        if self.refine == 1:
            return vis
        return np.stack([self._aggregate(v) for v in vis])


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


def cumulative_visits(per_sortie: np.ndarray) -> np.ndarray:
    """Cumulative visits after each sortie (rows of ``per_sortie`` summed in order)."""
    return np.cumsum(np.asarray(per_sortie, dtype=float), axis=0)


def fraction_reaching(visits, layout, target=None) -> float:
    """``f2``: fraction of flower cells whose visits reach the target (the layout's
    ``target_visits_per_cell`` unless ``target`` is given)."""
    f = layout.flower_mask
    tgt = layout.target_visits_per_cell[f] if target is None else np.full(int(f.sum()), float(target))
    return float(np.mean(np.asarray(visits)[f] >= tgt))
