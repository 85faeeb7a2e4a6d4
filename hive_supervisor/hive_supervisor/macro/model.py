"""The macro-continuous model of one field (Section III-B/C, eqs. 3-14): the facade.

:class:`MacroModel` ties together the internal grid (:mod:`.grid`), the rates of
eqs. (3)-(9) under a scheme (:mod:`.rates`), the matrix ``K`` of eq. (13)
(:mod:`.assembly`) and the integrators of eqs. (13)-(14) (:mod:`.integrators`),
and answers what the hive asks: the expected visits per cell of one sortie,
``mu_V(p, t_s) - mu_V(p, 0)`` (eq. 19), for one parameter set or a batch, from the
initial condition of Section IV.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from bee_agent.checks import finite_number, finite_vector2
from bee_agent.params import SortieParams

from .assembly import rate_matrix
from .grid import CellGrid, build_grid
from .integrators import (BACKENDS, INTEGRATORS, KERNELS, euler_coefficients, euler_step_matrix, numba_available,
                          positivity_substeps, run_euler_numba, run_euler_numba_batch,
                          run_euler_numba_batch_padded, run_euler_numpy,
                          run_expm)
from .accurate import DEFAULT as ACCURATE_DEFAULT
from .accurate import accurate_grid, accurate_step
from .rates import SCHEMES, Stencil, transfer_rates


@dataclass(frozen=True)
class MacroResult:
    """State of the macro model at the end of a run, on the layout's cells.

    ``fly``, ``hover``, ``visits`` are (M,) arrays (``visits`` counts the visits
    accrued during the run, ``mu_V(t) - mu_V(0)``: the visits actually made, flowers
    pollinated); ``lost`` is the expected number
    of robots that left the domain (eq. 4; for ``scheme="accurate"``: lost past the
    margin's outer edge or still flying in the margin); ``steps`` the Euler steps taken
    (0 for ``expm``). ``recorded_visits`` (M,): the expected visits uploaded at the end
    of the run, made by robots that did not fail (equal to ``visits`` -- the same array --
    when ``failure_rate`` is 0); ``failed``: the expected number of robots that failed.
    """

    fly: np.ndarray
    hover: np.ndarray
    visits: np.ndarray
    lost: float
    steps: int
    recorded_visits: np.ndarray | None = None
    failed: float = 0.0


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
    boundary : None, "unbounded" or "absorbing"
        The domain's edge. ``scheme="accurate"``: ``"unbounded"`` (default; the paper's
        environment, a margin robots come back from) or ``"absorbing"`` (eq. 4 at the
        field's edge); every other scheme is ``"absorbing"`` (eq. 4; None means that).
    accurate_options : AccurateOptions or None
        Grid and step of ``scheme="accurate"`` (default
        :data:`hive_supervisor.macro.accurate.DEFAULT`). That scheme integrates at its
        own step ``t_s / ceil(t_s / time_step)`` (attribute ``dt``), not at ``dt``.
    threads : int or None
        Threads for :meth:`sortie_visits_batch` with the numba backend (default: the
        number of CPU cores); results do not depend on it.
    failure_rate : float
        Robot failures (issue 12), lambda in 1/s (default 0: none, every result as before).
        A robot fails at rate lambda in any state, stops and never returns; the visits it
        made happened (they stay in ``visits``) but are never uploaded.

    Failures (the derivation). The failure reactions ``B^i_fly -> 0``, ``B^i_hov -> 0`` at
    rate lambda are a loss term ``-lambda I`` on the fly and hover blocks of ``K`` (eq. 13),
    exact for independent robots: each robot is alive at ``t`` with probability
    ``exp(-lambda t)`` whatever its state, so ``mu_lambda(t) = exp(-lambda t) mu_0(t)`` for the
    fly and hover populations (``-lambda I`` commutes with ``K``). The visits made are
    ``V_i = int_0^{t_s} k_hov,i exp(-lambda t) fly_0,i(t) dt`` (eq. 19 with the loss). A visit
    made at ``t`` is uploaded only if its robot survives to the end of the sortie,
    probability ``exp(-lambda (t_s - t))`` (memoryless failures, independent of the robot's
    path), so the recorded-visit quadrature weights the visit rate by that factor:
    ``R_i = int_0^{t_s} k_hov,i exp(-lambda t) fly_0,i(t) exp(-lambda (t_s - t)) dt
    = exp(-lambda t_s) V_i(lambda = 0)``. The Euler recursion does the same exactly at
    the grid times (``fly_n = exp(-lambda n dt) fly_n^(0)``, see
    :mod:`hive_supervisor.macro.integrators`), so ``R = exp(-lambda t_s) V^(0)`` holds
    to rounding for every scheme and integrator. :meth:`simulate` therefore runs the
    model twice when lambda > 0 (with and without the loss); :meth:`sortie_visits` (what
    the optimiser plans with: flowers pollinated) runs once.

    battery : BatterySpec or None
        Energy-limited asynchronous return (issue 12; :class:`field_world.scenario.BatterySpec`;
        default None). **An approximation** (measured against the micro model in the README
        and tests/test_battery.py): the return is treated as a state-independent hazard.
        A first run without the battery gives the flying and hovering totals ``F_n, H_n``
        and the mean distance ``d_n`` of the robots out from the hive centre; a robot of
        capacity ``E`` is taken to drain at the mean mix ``(d_f F + d_h H) / (F + H)`` (so
        its energy used by ``t_n`` is ``C_n``, the same for all robots) and to head home
        at the first ``t_n`` with ``E - C_n <= d_f d_n / u + margin``, i.e. when ``E <=
        G_n = max_{m<=n} (C_m + d_f d_m / u + margin)``. The share still out is ``S_n =
        P(max(E_min, mean + sd Z) > G_n)``, the same in every cell, so -- like the failure
        factor -- it scales the populations: ``V = dt k_hov sum_n S_n e^{-lambda t_n} fly_n``
        (``fly_n`` without battery and failures). For a deterministic return time (sd = 0,
        equal drains) this is exact. Recorded visits: a visit at ``t_n`` is uploaded if its
        robot does not fail before its sortie ends (``min(tau, t_s)``, the flight home
        neglected): weight ``sum_{m>=n} (S_m - S_{m+1}) e^{-lambda t_{m+1}} + S_N e^{-lambda t_s}``.
        Runs by sparse products (numpy), two passes; no adjoint (the planner does not use it).
    kernel : str
        The compiled Euler kernel of the numba backend, one of
        :data:`hive_supervisor.macro.integrators.KERNELS`: ``"auto"`` (default: the tiled,
        temporally blocked kernel over the active box on grids of at least
        :data:`hive_supervisor.macro.integrators.TILED_MIN_CELLS` padded cells -- field-100x;
        the plain one below, e.g. field-16x and the paper's field), ``"plain"`` or ``"tiled"``. Every choice
        gives bit-identical results (same per-cell arithmetic of eq. 13; tested); only the
        speed differs. :class:`hive_supervisor.gradient.SortieAdjoint` uses the same kernel
        for its forward and recomputed segments.
    flush_subnormals : bool
        Not the default (False). True zeroes every fly/hover population below the smallest
        normal double (2.2e-308) in magnitude after each Euler step (numba backend, tiled
        kernel; the numpy backend ignores it), so that the spreading front carries no
        subnormal numbers (slow arithmetic on some CPUs) and the active box stays smaller.
        Changes results by less than 1e-300 (tested; at the fields measured not at all).
    """

    def __init__(self, layout, *, k_fly, sortie_duration, dt, scheme="paper", integrator="euler",
                 drift=(0.0, 0.0), backend="auto", boundary_loss=True, refine=2, threads=None, boundary=None,
                 accurate_options=None, failure_rate=0.0, battery=None, kernel="auto", flush_subnormals=False):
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
        self.failure_rate = finite_number(failure_rate, "failure_rate", nonneg=True)
        if self.failure_rate > 0 and not self.k_fly > 0:
            raise ValueError("failure_rate > 0 needs k_fly > 0")
        self.battery = battery
        if backend == "auto":
            backend = "numba" if numba_available() else "numpy"
        elif backend == "numba" and not numba_available():
            raise ImportError("backend='numba' requested but numba is not importable")
        self.backend = backend
        if kernel not in KERNELS:
            raise ValueError(f"kernel {kernel!r}: expected one of {', '.join(KERNELS)}")
        self.flush_subnormals = bool(flush_subnormals)
        if self.flush_subnormals and kernel == "plain":
            raise ValueError("flush_subnormals needs the tiled kernel (kernel 'auto' or 'tiled')")
        self.kernel = kernel
        self.threads = max(1, int(threads if threads is not None else (os.cpu_count() or 1)))
        if scheme == "accurate":
            self.boundary = "unbounded" if boundary is None else boundary
            self.accurate_options = accurate_options or ACCURATE_DEFAULT
            grid = accurate_grid(layout, self.accurate_options, self.boundary)
            self.refine = grid.refine
            self.dt = accurate_step(self.accurate_options, self.sortie_duration, self.dt)
        else:
            if boundary not in (None, "absorbing"):
                raise ValueError(f"boundary {boundary!r}: scheme {scheme!r} loses robots at the field's edge "
                                 "(eq. 4, 'absorbing'); 'unbounded' needs scheme 'accurate'")
            self.boundary = "absorbing"
            self.accurate_options = None
            self.refine = int(refine) if scheme == "fine" else 1
            if self.refine < 1:
                raise ValueError("refine must be >= 1")
            grid = build_grid(layout, self.refine)
        self.grid: CellGrid = grid
        """The internal grid (the layout's cells, or their ``refine x refine`` sub-cells)."""
        self.nx, self.ny = self.grid.nx, self.grid.ny
        self.l = self.grid.l
        self.num_internal = self.grid.size
        self.steps_per_sortie = int(round(self.sortie_duration / self.dt))
        """Euler steps of ``dt`` in one sortie, ``round(t_s / dt)`` (before sub-stepping)."""

    @classmethod
    def from_scenario(cls, scenario, **kwargs) -> "MacroModel":
        """A model of ``scenario.layout`` with the scenario's k_fly, t_s, dt and failure rate
        (overridable)."""
        sw = scenario.swarm
        args = dict(k_fly=sw.k_fly, sortie_duration=sw.sortie_duration, dt=sw.dt)
        if getattr(sw, "failure_rate", 0.0):
            args["failure_rate"] = sw.failure_rate
        if getattr(sw, "battery", None) is not None:
            args["battery"] = sw.battery
        args.update(kwargs)
        return cls(scenario.layout, **args)

    # ------------------------------------------------------------------ rates
    def _params(self, params) -> SortieParams:
        """``params`` (a :class:`SortieParams` or its vector) with one hover rate per row."""
        if not isinstance(params, SortieParams):
            params = SortieParams.from_vector(params)
        return params.for_rows(self.layout.num_rows)

    def stencil(self, params) -> Stencil:
        """Transfer rates of eqs. (4)-(7) and hover rates (eq. 8) for ``params`` on the
        internal grid (:func:`hive_supervisor.macro.rates.transfer_rates`)."""
        p = self._params(params)
        if self.scheme == "accurate" and self.accurate_options.stencil == "9-point":
            from .ninepoint import ninepoint_rates
            return ninepoint_rates(self.grid, p, switch_x=self.layout.switch_x(p.switch_row), drift=self.drift,
                                   boundary_loss=self.boundary_loss)
        return transfer_rates(self.grid, p, scheme=self.scheme, switch_x=self.layout.switch_x(p.switch_row),
                              drift=self.drift, boundary_loss=self.boundary_loss)

    def substeps(self, params=None, stencil=None) -> int:
        """Euler sub-steps per ``dt``: 1 except for ``"fine"`` and ``"accurate"``, where it is
        the smallest count keeping ``dt_sub (sum of out rates + k_hov) <= 1`` (positivity);
        ``stencil``: the already built :meth:`stencil` of ``params`` (not built again)."""
        if self.scheme not in ("fine", "accurate"):
            return 1
        return positivity_substeps(self.stencil(params) if stencil is None else stencil, self.dt)

    # ------------------------------------------------------------------ K of eq. (13)
    def rate_matrix(self, params, *, lost_row=False) -> sp.csr_matrix:
        """``K`` of eq. (13), a (3M, 3M) CSR matrix (fly | hover | visits, eq. 10); see
        :func:`hive_supervisor.macro.assembly.rate_matrix`. With ``lost_row=True`` one
        extra row/column (index 3M) accumulates the lost robots. For ``scheme="fine"``
        the matrix is that of the internal grid."""
        return rate_matrix(self.grid, self.stencil(params), self.k_fly, lost_row=lost_row,
                           failure_rate=self.failure_rate)

    def euler_coefficients(self, stencil: Stencil, dt: float) -> tuple:
        """dt-scaled coefficients ``(a, cW, cE, cS, cN, kf, kh)`` of one explicit-Euler step of
        eq. (13) for ``stencil`` on the padded ``(ny+2, nx+2)`` internal grid; see
        :func:`hive_supervisor.macro.integrators.euler_coefficients` (with the model's
        ``failure_rate``)."""
        return euler_coefficients(self.grid, stencil, self.k_fly, dt, self.failure_rate)

    def euler_step_matrix(self, stencil: Stencil, dt: float) -> sp.csr_matrix:
        """``P = I + dt A`` of the (fly | hover) Euler recursion, CSR (2M, 2M); see
        :func:`hive_supervisor.macro.integrators.euler_step_matrix` (with the model's
        ``failure_rate``)."""
        return euler_step_matrix(self.grid, stencil, self.k_fly, dt, self.failure_rate)

    # ------------------------------------------------------------------ initial condition
    def initial_fly(self, n_robots) -> np.ndarray:
        """Section IV: ``floor(N/M_H + 0.5)`` flying robots in each hive cell (split
        evenly over the sub-cells of the internal grid for ``"fine"``)."""
        pop = self.layout.initial_hive_population(n_robots)
        if not self.grid.uniform:
            return self.grid.split(pop)
        return pop[self.grid.parent] / self.refine ** 2

    def aggregate(self, values) -> np.ndarray:
        """Per-internal-cell ``values`` summed onto the layout's cells (M,) (identity
        unless ``scheme="fine"``)."""
        return self.grid.aggregate(values)

    # ------------------------------------------------------------------ integration
    def _euler_steps(self, t):
        if t is None:
            return self.steps_per_sortie
        return int(round(float(t) / self.dt))

    def _run(self, params, n_robots, t=None, failure_rate=None):
        """Internal-grid run: returns (fly, hover, visits, lost, steps); ``failure_rate``
        defaults to the model's."""
        lam = self.failure_rate if failure_rate is None else failure_rate
        st = self.stencil(params)
        fly0 = self.initial_fly(n_robots)
        if self.integrator == "expm":
            m = self.num_internal
            K = rate_matrix(self.grid, st, self.k_fly, lost_row=True, failure_rate=lam)
            mu0 = np.zeros(3 * m + 1)
            mu0[:m] = fly0
            tt = self.sortie_duration if t is None else float(t)
            mu = run_expm(K, mu0, tt)
            return mu[:m], mu[m:2 * m], mu[2 * m:3 * m], float(mu[3 * m]), 0
        nsub = self.substeps(params, st)
        n_steps = self._euler_steps(t) * nsub
        dt = self.dt / nsub
        if self.backend == "numba":
            kw = {"kernel": self.kernel, "flush": self.flush_subnormals}
            fly, hov, acc = (run_euler_numba(self.grid, st, self.k_fly, fly0, n_steps, dt, lam, **kw) if lam > 0
                             else run_euler_numba(self.grid, st, self.k_fly, fly0, n_steps, dt, **kw))
        else:
            fly, hov, acc = (run_euler_numpy(self.grid, st, self.k_fly, fly0, n_steps, dt, lam) if lam > 0
                             else run_euler_numpy(self.grid, st, self.k_fly, fly0, n_steps, dt))
        return fly, hov, dt * st.k_hov * acc, float(dt * st.loss @ acc), n_steps

    # ------------------------------------------------------------------ public API
    def simulate(self, params, n_robots, *, t=None) -> MacroResult:
        """Run one sortie (or ``t`` seconds) from the hive; the state on the layout's cells
        (``recorded_visits``: see :class:`MacroResult` and the class docstring)."""
        if self.battery is not None:
            return self._simulate_battery(params, n_robots, t)
        fly, hov, vis, lost, steps = self._run(params, n_robots, t)
        fly_field = self.aggregate(fly)
        failed = 0.0
        if self.failure_rate > 0:
            failed = float(self.initial_fly(n_robots).sum() - fly.sum() - hov.sum() - lost)
        if not self.grid.uniform:      # robots flying in the margin are outside the domain too
            lost += float(fly.sum() - fly_field.sum())
        visits = self.aggregate(vis)
        recorded = visits
        if self.failure_rate > 0:
            if self.integrator == "expm":
                tt = self.sortie_duration if t is None else float(t)
            else:                  # the Euler grid's end time (round(t / dt) steps of dt)
                tt = self._euler_steps(t) * self.dt
            vis0 = self._run(params, n_robots, t, failure_rate=0.0)[2]
            recorded = math.exp(-self.failure_rate * tt) * self.aggregate(vis0)
        return MacroResult(fly=fly_field, hover=self.aggregate(hov), visits=visits,
                           lost=lost, steps=steps, recorded_visits=recorded, failed=failed)

    def _simulate_battery(self, params, n_robots, t=None):
        """:meth:`simulate` with the battery approximation (class docstring)."""
        st, fly0, P, n_steps, dt, S, _ = self._battery_share_out(params, n_robots, t)
        m = self.num_internal
        lam = self.failure_rate
        tn = dt * np.arange(n_steps + 1)
        w = S * np.exp(-lam * tn)
        # recorded: the robot out at t_n uploads at min(tau, t_s) if it has not failed by then
        rho = np.empty(n_steps + 1)
        rho[n_steps] = S[n_steps] * math.exp(-lam * tn[n_steps])
        for n in range(n_steps - 1, -1, -1):
            rho[n] = rho[n + 1] + (S[n] - S[n + 1]) * math.exp(-lam * tn[n + 1])
        # pass 2: weighted quadratures
        s = np.concatenate([fly0, np.zeros(m)])
        acc_w, acc_r = np.zeros(m), np.zeros(m)
        for n in range(n_steps):
            acc_w += w[n] * s[:m]
            acc_r += rho[n] * s[:m]
            s = P @ s
        fly, hov = w[n_steps] * s[:m], w[n_steps] * s[m:]
        lost = float(dt * st.loss @ acc_w)
        visits = self.aggregate(dt * st.k_hov * acc_w)
        recorded = self.aggregate(dt * st.k_hov * acc_r) if lam > 0 else visits
        fly_field = self.aggregate(fly)
        if not self.grid.uniform:
            lost += float(fly.sum() - fly_field.sum())
        failed = float(fly0.sum() * (1.0 - math.exp(-lam * tn[n_steps]))) if lam > 0 else 0.0
        return MacroResult(fly=fly_field, hover=self.aggregate(hov), visits=visits, lost=lost, steps=n_steps,
                           recorded_visits=recorded, failed=failed)

    def return_time_distribution(self, params, n_robots, *, t=None):
        """When the robots of one sortie come home under the battery approximation (class
        docstring), for the failure estimate (:mod:`hive_supervisor.failure_estimation`):
        ``(times, weights)``, the distribution of the time ``T`` a robot is out (exposed to
        failures). A robot heads home between ``t_n`` and ``t_{n+1}`` with probability
        ``S_n - S_{n+1}`` and flies home for the mean distance of the robots out over the
        return speed, ``d_n / u``: ``T = min(t_s, t_{n+1} + d_n / u)``; the robots still out at
        ``t_s`` (``S_N``) have ``T = t_s``. Weights sum to ``S_0`` (1 unless the hive start
        is already below the threshold). Without the battery: ``([t_s], [1])``."""
        tt = self.steps_per_sortie * self.dt if t is None else self._euler_steps(t) * self.dt
        if self.battery is None:
            return np.array([tt]), np.array([1.0])
        _, _, _, n_steps, dt, S, dbar = self._battery_share_out(params, n_robots, t)
        tn = dt * np.arange(n_steps + 1)
        ts = tn[n_steps]
        times = np.minimum(ts, tn[1:] + dbar[:-1] / self.battery.return_speed)
        weights = S[:-1] - S[1:]
        return np.append(times, ts), np.append(weights, S[n_steps])

    def _battery_share_out(self, params, n_robots, t=None):
        """Pass 1 of the battery approximation (class docstring): ``(stencil, fly0, P, n_steps,
        dt, S, dbar)`` with ``S_n`` the share still out at ``t_n`` and ``dbar_n`` the mean
        distance of the robots out from the hive centre."""
        from scipy.special import ndtr

        bat = self.battery
        st = self.stencil(params)
        fly0 = self.initial_fly(n_robots)
        m = self.num_internal
        nsub = self.substeps(params)
        n_steps = self._euler_steps(t) * nsub
        dt = self.dt / nsub
        P = euler_step_matrix(self.grid, st, self.k_fly, dt)
        g = self.grid
        xc = 0.5 * (g.edge_x[0] + g.edge_x[1])
        yc = 0.5 * (g.edge_y[2] + g.edge_y[3])
        h = self.layout.hive
        dist = np.hypot(xc - 0.5 * (h.x_min + h.x_max), yc - 0.5 * (h.y_min + h.y_max))
        # pass 1: totals and mean distance of the robots out, without battery and failures
        s = np.concatenate([fly0, np.zeros(m)])
        F, H, D = np.empty(n_steps + 1), np.empty(n_steps + 1), np.empty(n_steps + 1)
        for n in range(n_steps + 1):
            F[n], H[n] = s[:m].sum(), s[m:].sum()
            D[n] = dist @ (s[:m] + s[m:])
            if n < n_steps:
                s = P @ s
        out = np.maximum(F + H, 1e-300)
        mix = (bat.drain_flying * F + bat.drain_hovering * H) / out
        C = np.concatenate([[0.0], np.cumsum(mix[:-1] * dt)])
        G = np.maximum.accumulate(C + bat.drain_flying * (D / out) / bat.return_speed + bat.margin)
        if bat.capacity_sd > 0:
            S = 1.0 - ndtr((G - bat.capacity_mean) / bat.capacity_sd)
        else:
            S = (bat.capacity_mean > G).astype(float)
        S = np.where(G < bat.capacity_min, 1.0, S)
        return st, fly0, P, n_steps, dt, S, D / out

    def sortie_recorded_visits(self, params, n_robots) -> np.ndarray:
        """Expected visits per cell uploaded at the end of one sortie (made by robots that
        did not fail), (M,): ``exp(-lambda t_s)`` times the visits without failures."""
        if self.battery is not None:
            return self.simulate(params, n_robots).recorded_visits
        vis0 = self._run(params, n_robots, None, failure_rate=0.0)[2]
        tt = self.sortie_duration if self.integrator == "expm" else self.steps_per_sortie * self.dt
        return math.exp(-self.failure_rate * tt) * self.aggregate(vis0)

    def sortie_state(self, params, n_robots, *, t=None):
        """``(fly, hover, visits)`` at ``t_s`` (or ``t``), each (M,); ``visits`` is
        ``mu_V(t_s) - mu_V(0)``."""
        r = self.simulate(params, n_robots, t=t)
        return r.fly, r.hover, r.visits

    def sortie_visits(self, params, n_robots) -> np.ndarray:
        """Expected visits per cell accrued in one sortie from the initial condition of
        Section IV (``floor(N/M_H + 0.5)`` flying robots per hive cell), (M,)."""
        if self.battery is None and self.failure_rate > 0:
            return self.aggregate(self._run(params, n_robots)[2])     # one run: the visits made
        return self.simulate(params, n_robots).visits

    def sortie_visits_batch(self, params_list, n_robots) -> np.ndarray:
        """:meth:`sortie_visits` for each parameter set, (B, M), bit-identical to the single
        calls. With the numba Euler backend the sets run as compiled single-set calls on
        ``threads`` threads (any batch size costs at most its single calls; the result
        does not depend on the thread count); ``scheme="accurate"`` runs the sets one by one."""
        params_list = [self._params(p) for p in params_list]
        B = len(params_list)
        if B == 0:
            return np.zeros((0, self.layout.num_cells))
        if (self.integrator != "euler" or self.backend != "numba" or self.scheme == "accurate"
                or self.battery is not None):
            # "accurate": its grid (~6000 cells) makes the 16-set chunks memory bound, slower than singles
            return np.stack([self.sortie_visits(p, n_robots) for p in params_list])
        nsubs = [self.substeps(p) for p in params_list]
        out = np.empty((B, self.layout.num_cells))
        # sets needing the same number of sub-steps run together
        for nsub in sorted(set(nsubs)):
            idx = [b for b in range(B) if nsubs[b] == nsub]
            out[idx] = self._batch_numba([params_list[b] for b in idx], n_robots, nsub)
        return out

    def _batch_numba(self, plist, n_robots, nsub, padded=False):
        """Visits (B, M) of sets needing ``nsub`` sub-steps; ``padded=True`` uses the old
        16-wide padded kernel (for ``pollinate bench`` only)."""
        dt = self.dt / nsub
        n_steps = self.steps_per_sortie * nsub
        sts = [self.stencil(p) for p in plist]
        run = run_euler_numba_batch_padded if padded else run_euler_numba_batch
        if self.failure_rate > 0 and padded:
            raise ValueError("the padded batch kernel (benchmark only) has no failure_rate")
        kw = {} if padded else {"kernel": self.kernel, "flush": self.flush_subnormals}
        if self.failure_rate > 0:
            acc = run(self.grid, sts, self.k_fly, self.initial_fly(n_robots), n_steps, dt,
                      threads=self.threads, failure_rate=self.failure_rate, **kw)
        else:
            acc = run(self.grid, sts, self.k_fly, self.initial_fly(n_robots), n_steps, dt,
                      threads=self.threads, **kw)                  # (M_int, B)
        kh = np.stack([st.k_hov for st in sts], axis=-1)
        vis = (dt * kh * acc).T
        if self.refine == 1 and self.grid.uniform:
            return vis
        return np.stack([self.aggregate(v) for v in vis])
