"""Micro-continuous model of Section III-A: every robot simulated, vectorised over robots.

Model
-----
Each sortie, ``N`` robots start **flying**, uniformly at random inside the hive
rectangle ``layout.hive``. Time advances in ``S = round(t_s / dt)`` steps of ``dt``;
in every step, in this order:

1. **Move** (eq. 2, Ito-Taylor / Euler-Maruyama). Every flying robot moves by

   .. math:: \\mathbf q_i(t+\\Delta t) - \\mathbf q_i(t)
             = (\\mathbf v(\\mathbf q_i(t)) + \\mathbf v_w)\\,\\Delta t
               + (2 D \\Delta t)^{1/2}\\,\\mathbf Z(t)                      \\qquad (2)

   with ``v`` the velocity field of eq. (1) (:func:`bee_agent.velocity.velocity_field`:
   radial from the beacon ``q_B`` at speed ``v`` west of ``x_{r_v}``, due east beyond),
   ``v_w`` the wind of Section V-C (micro model only) and ``Z`` two independent
   standard normals. Hovering robots are stationary.
2. **Hover test.** A robot flying (after the move) in a flower cell of row ``j``
   starts hovering with probability ``k_hov,j dt``; each start is one visit in that
   cell (reaction (8)). Membership is cell based (``layout.row_of_cell``), as in the
   macro model. Outside the domain nobody hovers.
3. **Resume test.** A robot hovering since before this step resumes flying with
   probability ``k_fly dt`` (reaction (9)). A robot that started hovering in step 2
   is not tested in the same step; a robot that resumes moves from the next step on.

(See :mod:`bee_agent.controller`; the order "move, hover, resume" is the one of the
project's model notes.)

Robot failures (issue 12, ``failure_rate`` lambda > 0, default 0): before the move of
every step each robot (flying or hovering) fails with probability ``lambda dt``; a failed
robot stops where it is (state ``FAILED``) and never returns. Its visits happened
(:attr:`SortieResult.visits`) but are never uploaded: :attr:`SortieResult.recorded_visits`
counts only the visits of robots that did not fail (robots lost under an absorbing
boundary keep theirs, as before).

Energy-limited asynchronous return (issue 12, ``battery``: a
:class:`field_world.scenario.BatterySpec`; default None = unlimited energy). Robot ``i``
gets the capacity ``max(min, mean + sd Z_i)`` (flight seconds; ``Z_i`` drawn by
``rng.standard_normal(n)`` right after the start positions, only with a battery). Each
step, after the failure test: robots whose remaining energy is at most
``drain_flying * |q - q_hive| / return_speed + margin`` (``q_hive`` the hive centre) leave
the flying/hovering lists and fly straight home (state ``RETURNING``, no visits), landing
(state ``LANDED``) after ``|q - q_hive| / return_speed`` s; then every flying robot is
charged ``drain_flying dt`` and every hovering one ``drain_hovering dt``, and the step goes
on as above. The sortie ends when no robot is flying, hovering or returning, or at ``t_s``
(``SortieResult.steps`` counts the steps run). Robots still out at ``t_s`` upload as before.
The battery runs on the numpy backend only (``backend="auto"`` picks it; ``"numba"`` is
refused).

Landing hook (issue 12, batched uploads: ``simulate(..., landing=(every, callback))``):
after every ``every`` steps, while the sortie is not over, the time loop pauses and calls
``callback(step, visits, robots_landed)`` with the visits (M,) made by the robots that have
landed since the previous call (all their visits: a landed robot makes no more) and the
shard's robots landed so far; :attr:`SortieResult.unsent_visits` holds the rest (robots still
out at the end, failed or lost ones), the final batch. The hook draws no random number and
changes no arithmetic, so ``visits`` is bit-identical with and without it and the batches
plus ``unsent_visits`` add up to ``visits`` exactly (integer counts). Without a battery no
robot ever lands: the callback is never called and ``unsent_visits`` is ``visits`` (every
backend); with a battery it runs where the battery does (numpy). Not with ``blocks``.

Boundary: ``"unbounded"`` (the paper: the environment is unbounded; a robot outside
the domain cannot visit flowers but keeps flying and may diffuse back) or
``"absorbing"`` (a robot that ends a move outside the domain is lost for the rest of
the sortie, like the boundary reactions (4) of the macro model).

Reproducibility
---------------
The random stream of one (sortie, run, shard) is ``Generator(PCG64(SeedSequence(
entropy=seed, spawn_key=(sortie_index, run_index, shard_index))))``
(:func:`sortie_seed_sequence`). Random numbers are consumed in a fixed order:

* ``rng.random((n, 2))`` for the start positions (x then y per robot);
* per step, only when ``failure_rate > 0``: ``rng.random(n_fly)`` then
  ``rng.random(n_hov)`` for the failure test (flying list, then hovering list), so the
  streams without failures are those of before;
* per step: ``rng.standard_normal((n_fly, 2))`` for the flying robots (x then y per
  robot), then one ``rng.random()`` per flying robot in a cell with ``k_hov > 0``,
  then one per hovering robot -- each time in the order of the flying / hovering
  lists that :func:`bee_agent.controller.rebuild_lists` maintains (initially every
  robot flying, in index order).

The numba backend consumes the same numbers in the same order and evaluates the same
floating-point expressions, so **both backends are bit-identical**, and a ROS node that
calls :meth:`MicroModel.run_sortie` with the same arguments reproduces it exactly.

Sharding: a swarm of ``N`` robots can be split into ``K`` shards (e.g. one simulator
node each); shard ``k`` simulates :func:`shard_share` ``(N, k, K)`` robots from its own
stream, and the visits of the shards add up. A sharded run is a different (equally
valid) sample from an unsharded one with the same seed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from bee_agent.checks import finite_number, finite_vector2
from bee_agent.shares import shard_share
from bee_agent.controller import (FAILED, FLYING, HOVERING, LANDED, LOST, RETURNING, STATE_DTYPE, controller_step,
                                  failure_probability, hover_probability_per_cell, rebuild_lists,
                                  record_visits, resume_probability)
from bee_agent.velocity import velocity_field

BOUNDARIES = ("unbounded", "absorbing")
BACKENDS = ("auto", "numpy", "numba")

try:
    from . import _micro_kernels as _kernels
    HAVE_NUMBA = True
except Exception:  # pragma: no cover - numba missing or broken
    _kernels = None
    HAVE_NUMBA = False


_FAST_HYPOT = None


def _fast_hypot() -> bool:
    """Whether the kernel may use its own libm-identical hypot (checked once)."""
    global _FAST_HYPOT
    if _FAST_HYPOT is None:
        _FAST_HYPOT = _kernels.hypot_matches_libm()
    return _FAST_HYPOT


# ---------------------------------------------------------------------------------------
# seeds and shards
# ---------------------------------------------------------------------------------------
def sortie_seed_sequence(seed, sortie_index=1, run_index=0, shard_index=0) -> np.random.SeedSequence:
    """``SeedSequence(entropy=seed, spawn_key=(sortie_index, run_index, shard_index))``.

    Independent streams per sortie, run and shard of one experiment seed.
    """
    return np.random.SeedSequence(entropy=int(seed),
                                  spawn_key=(int(sortie_index), int(run_index), int(shard_index)))


def make_rng(seed, sortie_index=1, run_index=0, shard_index=0) -> np.random.Generator:
    """The ``Generator(PCG64)`` of one (sortie, run, shard)."""
    return np.random.Generator(np.random.PCG64(sortie_seed_sequence(seed, sortie_index, run_index, shard_index)))


def block_seed_sequence(seed, sortie_index=1, run_index=0, shard_index=0, block_index=0) -> np.random.SeedSequence:
    """``SeedSequence(entropy=seed, spawn_key=(sortie_index, run_index, shard_index, block_index))``:
    the stream of robot block ``block_index`` of a (sortie, run, shard) when the model flies
    its robots in blocks (``MicroModel(..., blocks=B)``); distinct from the unblocked
    stream :func:`sortie_seed_sequence` (a 3-element spawn key)."""
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(int(sortie_index), int(run_index),
                                                                int(shard_index), int(block_index)))


# ---------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------
@dataclass
class SortieResult:
    """Outcome of one simulated sortie (one shard).

    ``visits`` (M,) float64 integer counts per cell (visits made); ``n_landed`` robots back
    at the hive before ``t_s`` (battery); ``recorded_visits`` (M,)
    the visits of robots that did not fail (what the shard uploads; the same array as
    ``visits`` without failures); ``n_robots`` robots flown;
    ``n_flying``/``n_hovering``/``n_lost``/``n_failed`` their states at the end; ``steps`` and
    ``t_simulated = steps * dt``. With ``return_positions=True`` also the start and end
    positions and end states of every robot.
    """

    visits: np.ndarray
    n_robots: int
    n_flying: int
    n_hovering: int
    n_lost: int
    steps: int
    t_simulated: float
    backend: str
    sortie_index: int = 1
    run_index: int = 0
    shard_index: int = 0
    shard_count: int = 1
    x0: np.ndarray | None = field(default=None, repr=False)
    y0: np.ndarray | None = field(default=None, repr=False)
    x: np.ndarray | None = field(default=None, repr=False)
    y: np.ndarray | None = field(default=None, repr=False)
    state: np.ndarray | None = field(default=None, repr=False)
    recorded_visits: np.ndarray | None = field(default=None, repr=False)
    n_failed: int = 0
    n_landed: int = 0
    unsent_visits: np.ndarray | None = field(default=None, repr=False)
    """With the landing hook: the visits not handed to it (the final batch); else None."""

    @property
    def total_visits(self) -> float:
        return float(self.visits.sum())


# ---------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------
class MicroModel:
    """Micro-continuous model (Section III-A) on a :class:`field_world.FieldLayout`.

    Parameters
    ----------
    layout : FieldLayout
    k_fly : float
        Resume rate ``k_fly`` (1/s); ``k_fly dt`` per step.
    sortie_duration : float
        ``t_s``; the sortie has ``round(t_s / dt)`` steps.
    dt : float
        Time step of eq. (2) and of the per-step decisions.
    wind : (float, float)
        ``v_w``, added to the velocity field (eq. 1) of every flying robot.
    boundary : "unbounded" | "absorbing"
    backend : "auto" | "numpy" | "numba"
        ``numpy``: vectorised numpy (the reference). ``numba``: compiled loop over robots
        with numpy's PCG64 and ziggurat inline (:mod:`swarm_sim._micro_kernels`).
        ``auto``: ``numba`` if it imports, else ``numpy``. Both give bit-identical
        results.
    blocks : int or None
        ``None`` (default): a shard's robots draw from one stream ``(seed, sortie, run,
        shard)`` (:func:`make_rng`) and fly on one core -- every existing result. ``B >= 1``:
        the shard's robots are split into ``B`` blocks (block ``b`` flies
        ``shard_share(n, b, B)`` robots, the shard's robots ``sum_{c<b} n_c ..`` in order)
        and block ``b`` draws from its own stream ``SeedSequence(seed, spawn_key=(sortie,
        run, shard, b))`` (:func:`block_seed_sequence`); robots never interact, so blocks
        fly independently on ``threads`` threads (:meth:`simulate`) and their visit counts
        are summed (exact: integer counts). The result depends on ``B`` (other streams than
        unblocked) but not on the thread count.
    failure_rate : float
        Robot failures, 1/s (default 0; see the module docstring).
    battery : BatterySpec or None
        Energy-limited return (default None; see the module docstring; numpy backend).
    """

    def __init__(self, layout, *, k_fly, sortie_duration, dt, wind=(0.0, 0.0),
                 boundary="unbounded", backend="auto", blocks=None, failure_rate=0.0, battery=None):
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary: expected one of {BOUNDARIES}, got {boundary!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        if battery is not None and backend == "numba":
            raise ValueError("backend 'numba': the battery (energy-limited return) runs on the numpy backend only")
        if backend == "auto":
            backend = "numba" if HAVE_NUMBA and _kernels.HAVE_TABLES and battery is None else "numpy"
        if backend == "numba" and not HAVE_NUMBA:
            raise ValueError(f"backend {backend!r}: numba is not importable")
        if backend == "numba" and not _kernels.HAVE_TABLES:
            raise ValueError("backend 'numba': numba's copy of numpy's ziggurat tables was not found")
        self.layout = layout
        self.k_fly = finite_number(k_fly, "k_fly", nonneg=True)
        self.dt = finite_number(dt, "dt", positive=True)
        self.sortie_duration = finite_number(sortie_duration, "sortie_duration", positive=True)
        self.steps = int(round(self.sortie_duration / self.dt))
        self.p_resume = resume_probability(self.k_fly, self.dt)
        self.failure_rate = finite_number(failure_rate, "failure_rate", nonneg=True)
        self.p_fail = failure_probability(self.failure_rate, self.dt)
        self.battery = battery
        self.wind = finite_vector2((0.0, 0.0) if wind is None else wind, "wind")
        self.boundary = boundary
        self.backend = backend
        if blocks is not None and (isinstance(blocks, bool) or int(blocks) != blocks or int(blocks) < 1):
            raise ValueError(f"blocks: expected None or an integer >= 1, got {blocks!r}")
        self.blocks = None if blocks is None else int(blocks)

    @classmethod
    def from_scenario(cls, scenario, **kw) -> "MicroModel":
        """A model with the scenario's layout, k_fly, t_s, dt, wind and failure rate (overridable)."""
        args = dict(k_fly=scenario.swarm.k_fly, sortie_duration=scenario.swarm.sortie_duration,
                    dt=scenario.swarm.dt, wind=scenario.wind or (0.0, 0.0))
        if getattr(scenario.swarm, "failure_rate", 0.0):
            args["failure_rate"] = scenario.swarm.failure_rate
        if getattr(scenario.swarm, "battery", None) is not None:
            args["battery"] = scenario.swarm.battery
        args.update(kw)
        return cls(scenario.layout, **args)

    @property
    def num_cells(self) -> int:
        return self.layout.num_cells

    # -----------------------------------------------------------------------------------
    def simulate(self, params, n_robots, *, seed, sortie_index=1, run_index=0, shard_index=0,
                 shard_count=1, return_positions=False, steps=None, threads=None, progress=None,
                 landing=None) -> SortieResult:
        """Simulate this shard's robots for one sortie and return a :class:`SortieResult`.

        ``params`` is a :class:`bee_agent.params.SortieParams` (a shared ``k_hov`` is
        expanded to every row). ``n_robots`` is the whole swarm's ``N``; this shard flies
        :func:`shard_share` ``(N, shard_index, shard_count)`` of them. ``steps``
        overrides the number of steps (default ``round(t_s / dt)``). With ``blocks`` set
        (see the class), the blocks fly on ``threads`` threads (default: every core; the
        numba kernel releases the GIL; the result does not depend on ``threads``).

        ``progress``: ``(every, callback)`` -- a hook for a live view: ``callback(step, ids, x,
        y)`` after every ``every`` steps and after the last one, with the number of steps done
        and the ids and positions (ft, the field's frame) of the robots still flying or hovering
        (not the lost ones; arrays the callback must not keep or change). The time loop only
        pauses for it: the random stream and the arithmetic are the same, so the result is
        bit-identical to a call without it (tested). Not with ``blocks``.

        ``landing``: ``(every, callback)`` -- the batched-upload hook of the module docstring,
        ``callback(step, visits_landed_since_last_call, robots_landed_so_far)``; the rest is
        :attr:`SortieResult.unsent_visits`. Changes no result. Not with ``blocks``.
        """
        if landing is not None:
            every_l, _cb = landing
            if isinstance(every_l, bool) or int(every_l) != every_l or int(every_l) < 1:
                raise ValueError(f"landing: expected (every >= 1, callback), got every={every_l!r}")
            if self.blocks is not None:
                raise ValueError("landing: the batched-upload hook is not available with blocks")
        if progress is not None:
            every, _callback = progress
            if isinstance(every, bool) or int(every) != every or int(every) < 1:
                raise ValueError(f"progress: expected (every >= 1, callback), got every={every!r}")
            if self.blocks is not None:
                raise ValueError("progress: not available with blocks")
            if self.battery is not None:
                raise ValueError("progress: not available with the battery")
        lay = self.layout
        params = params.for_rows(lay.num_rows)
        n = shard_share(n_robots, shard_index, shard_count)
        n_steps = self.steps if steps is None else int(steps)
        if self.blocks is None:
            rng = make_rng(seed, sortie_index, run_index, shard_index)
            self._unsent = None
            visits, x, y, state, x0, y0, recorded = self._fly(params, n, rng, n_steps, return_positions, progress,
                                                              landing if self.battery is not None else None)
        else:
            visits, x, y, state, x0, y0, recorded = self._fly_blocks(params, n, seed, sortie_index, run_index,
                                                                     shard_index, n_steps, return_positions, threads)
        res = SortieResult(
            visits=visits, n_robots=n,
            n_flying=int(np.count_nonzero(state == FLYING)),
            n_hovering=int(np.count_nonzero(state == HOVERING)),
            n_lost=int(np.count_nonzero(state == LOST)),
            n_failed=int(np.count_nonzero(state == FAILED)), recorded_visits=recorded,
            n_landed=int(np.count_nonzero(state == LANDED)),
            steps=self._steps_run if self.battery is not None and self.blocks is None else n_steps, t_simulated=n_steps * self.dt, backend=self.backend,
            sortie_index=int(sortie_index), run_index=int(run_index),
            shard_index=int(shard_index), shard_count=int(shard_count))
        if landing is not None:      # without a battery nobody landed: the whole map is the final batch
            res.unsent_visits = self._unsent if self.battery is not None else visits
        if return_positions:
            res.x0, res.y0, res.x, res.y, res.state = x0, y0, x, y, state
        return res

    def _fly_blocks(self, params, n, seed, sortie_index, run_index, shard_index, n_steps, return_positions,
                    threads):
        """The shard's ``n`` robots in :attr:`blocks` blocks, each with its own stream; the
        blocks' visits summed and their robots concatenated in block order."""
        B = self.blocks
        sizes = [shard_share(n, b, B) for b in range(B)]
        outs = [None] * B

        def fly(b):
            rng = np.random.Generator(np.random.PCG64(block_seed_sequence(seed, sortie_index, run_index,
                                                                          shard_index, b)))
            outs[b] = self._fly(params, sizes[b], rng, n_steps, return_positions)

        threads = (os.cpu_count() or 1) if threads is None else int(threads)
        if threads < 1:
            raise ValueError(f"threads: must be >= 1, got {threads}")
        threads = min(threads, B) if self.backend == "numba" else 1
        if threads > 1:
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(max_workers=threads) as pool:
                list(pool.map(fly, range(B)))
        else:
            for b in range(B):
                fly(b)
        visits = outs[0][0].copy()
        for o in outs[1:]:
            visits += o[0]
        recorded = visits
        if self.p_fail > 0:
            recorded = outs[0][6].copy()
            for o in outs[1:]:
                recorded += o[6]
        cat = lambda k: np.concatenate([o[k] for o in outs])  # noqa: E731
        x0 = cat(4) if return_positions else None
        y0 = cat(5) if return_positions else None
        return visits, cat(1), cat(2), cat(3), x0, y0, recorded

    def _fly(self, params, n, rng, n_steps, return_positions, progress=None, landing=None):
        """``n`` robots from the hive for ``n_steps`` steps drawing from ``rng``: returns
        (visits, x, y, state, x0, y0, recorded_visits). With ``progress`` the steps run in chunks
        of ``every`` (the lists, the PCG64 state and the visits carry over unchanged from one
        chunk to the next), with the callback between chunks."""
        lay = self.layout
        table = hover_probability_per_cell(lay, params.hover_rate_per_row, self.dt)
        switch_x = lay.switch_x(params.switch_row)
        sigma = math.sqrt(2.0 * params.diffusion * self.dt)

        # start: uniform in the hive rectangle, flying
        u = rng.random((n, 2))
        h = lay.hive
        x = h.x_min + (h.x_max - h.x_min) * u[:, 0]
        y = h.y_min + (h.y_max - h.y_min) * u[:, 1]
        x0, y0 = (x.copy(), y.copy()) if return_positions else (None, None)
        state = np.full(n, FLYING, dtype=STATE_DTYPE)
        visits = np.zeros(lay.num_cells)
        absorbing = self.boundary == "absorbing"
        if absorbing:
            state[lay.cell_index(x, y) < 0] = LOST
        # the flying list (robot id, x, y), initially every robot in index order; the
        # hovering list starts empty. Robots are stored in list order (contiguous).
        fid = np.flatnonzero(state == FLYING).astype(np.int64)
        p_fail = self.p_fail
        events = None

        if self.battery is not None:
            log = [] if p_fail > 0 else None
            fid, fx, fy, hid, hx, hy = self._run_numpy_battery(rng, x, y, state, fid, visits, n_steps, sigma,
                                                               params, switch_x, table, absorbing, log, landing)
            if log is not None:
                events = (np.concatenate([e[0] for e in log] or [np.zeros(0, np.int64)]),
                          np.concatenate([e[1] for e in log] or [np.zeros(0, np.int64)]))
        elif self.backend == "numpy":
            log = [] if p_fail > 0 else None
            fid, fx, fy, hid, hx, hy = self._run_numpy(rng, x, y, state, fid, visits, n_steps, sigma,
                                                       params, switch_x, table, absorbing, log, progress)
            if log is not None:
                events = (np.concatenate([e[0] for e in log] or [np.zeros(0, np.int64)]),
                          np.concatenate([e[1] for e in log] or [np.zeros(0, np.int64)]))
        else:
            buf = lambda dt_: np.zeros(n, dtype=dt_)  # noqa: E731
            f_id, f_x, f_y = buf(np.int64), buf(np.float64), buf(np.float64)
            h_id, h_x, h_y = buf(np.int64), buf(np.float64), buf(np.float64)
            f_id[:fid.size] = fid
            f_x[:fid.size] = x[fid]
            f_y[:fid.size] = y[fid]
            counts = np.array([fid.size, 0], dtype=np.int64)
            st = _kernels.pcg64_state_to_array(rng.bit_generator)
            cap = max(4 * n, 1024) if p_fail > 0 else 0
            ev_id, ev_cell = np.zeros(cap, np.int64), np.zeros(cap, np.int64)
            ev_n = np.zeros(1, np.int64)
            scratch = (buf(np.int64), buf(np.float64), buf(np.float64), buf(np.int64))
            every = n_steps if progress is None else int(progress[0])
            done = 0
            while True:
                chunk = min(every, n_steps - done)
                left = chunk
                while True:
                    left -= _kernels.sortie_kernel(
                        st, f_id, f_x, f_y, h_id, h_x, h_y, counts, *scratch,
                        x, y, state, visits,
                        left, self.dt, sigma, float(params.speed), float(params.beacon_x),
                        float(params.beacon_y), float(switch_x), self.wind[0], self.wind[1],
                        float(lay.origin[0]), float(lay.origin[1]), float(lay.cell_size), int(lay.nx),
                        int(lay.ny), table, self.p_resume, absorbing, _fast_hypot(), p_fail, ev_id, ev_cell, ev_n)
                    if left <= 0:
                        break
                    # the visit log is full: grow it and continue from where the kernel stopped
                    ev_id = np.concatenate([ev_id, np.zeros(ev_id.size, np.int64)])
                    ev_cell = np.concatenate([ev_cell, np.zeros(ev_cell.size, np.int64)])
                done += chunk
                if progress is not None:
                    nf, nh = int(counts[0]), int(counts[1])
                    progress[1](done, np.concatenate([f_id[:nf], h_id[:nh]]), np.concatenate([f_x[:nf], h_x[:nh]]),
                                np.concatenate([f_y[:nf], h_y[:nh]]))
                if done >= n_steps:
                    break
            _kernels.pcg64_state_from_array(rng.bit_generator, st)
            if p_fail > 0:
                events = (ev_id[:ev_n[0]], ev_cell[:ev_n[0]])
            nf, nh = int(counts[0]), int(counts[1])
            fid, fx, fy = f_id[:nf], f_x[:nf], f_y[:nf]
            hid, hx, hy = h_id[:nh], h_x[:nh], h_y[:nh]
        x[fid], y[fid], state[fid] = fx, fy, FLYING
        x[hid], y[hid], state[hid] = hx, hy, HOVERING
        recorded = visits
        if events is not None:       # the visits of robots that did not fail
            ok = state[events[0]] != FAILED
            recorded = np.bincount(events[1][ok], minlength=lay.num_cells).astype(np.float64)
        return visits, x, y, state, x0, y0, recorded

    def _run_numpy(self, rng, x, y, state, fid, visits, n_steps, sigma, params, switch_x, table,
                   absorbing, log=None, progress=None):
        """The time loop, vectorised over robots (the reference implementation).

        Works on the flying list ``(fid, fx, fy)`` and the hovering list ``(hid, hx, hy)``
        (robot ids and positions in list order) and returns them; lost robots get their
        final position and the state LOST written into ``x, y, state`` when lost (FAILED
        when failed). With failures, ``log`` collects each step's visits as (robot ids, cells).
        """
        lay = self.layout
        dt = self.dt
        speed = params.speed
        beacon = params.beacon_xy
        wind = self.wind
        p_resume = self.p_resume
        fx, fy = x[fid], y[fid]
        hid = np.zeros(0, dtype=np.int64)
        hx = np.zeros(0)
        hy = np.zeros(0)
        p_fail = self.p_fail
        every = int(progress[0]) if progress is not None else 0
        for step in range(n_steps):
            if p_fail > 0:
                # (0) failure test: flying list, then hovering list
                dead_f = rng.random(fid.size) < p_fail
                dead_h = rng.random(hid.size) < p_fail
                if dead_f.any():
                    d = fid[dead_f]
                    x[d], y[d], state[d] = fx[dead_f], fy[dead_f], FAILED
                    keep = ~dead_f
                    fid, fx, fy = fid[keep], fx[keep], fy[keep]
                if dead_h.any():
                    d = hid[dead_h]
                    x[d], y[d], state[d] = hx[dead_h], hy[dead_h], FAILED
                    keep = ~dead_h
                    hid, hx, hy = hid[keep], hx[keep], hy[keep]
            # (1) move the flying robots, eq. (2), in flying-list order
            z = rng.standard_normal((fid.size, 2))
            vx, vy = velocity_field(fx, fy, speed=speed, beacon_xy=beacon, switch_x=switch_x, wind=wind)
            fx = fx + (vx * dt + sigma * z[:, 0])
            fy = fy + (vy * dt + sigma * z[:, 1])
            c = lay.cell_index(fx, fy)
            if absorbing:
                out = c < 0
                if out.any():
                    lost = fid[out]
                    x[lost], y[lost], state[lost] = fx[out], fy[out], LOST
                    keep = ~out
                    fid, fx, fy, c = fid[keep], fx[keep], fy[keep], c[keep]
            # (2) hover test, (3) resume test; one visit per start; rebuild the lists
            started, resumed = controller_step(rng, c, hid.size, table, p_resume)
            record_visits(visits, c[started])
            if log is not None:
                log.append((fid[started], c[started]))
            (fid, fx, fy), (hid, hx, hy) = rebuild_lists((fid, fx, fy), (hid, hx, hy), started, resumed)
            if every and ((step + 1) % every == 0 or step + 1 == n_steps):
                progress[1](step + 1, np.concatenate([fid, hid]), np.concatenate([fx, hx]), np.concatenate([fy, hy]))
        if every and n_steps == 0:
            progress[1](0, np.concatenate([fid, hid]), np.concatenate([fx, hx]), np.concatenate([fy, hy]))
        return fid, fx, fy, hid, hx, hy

    def _run_numpy_battery(self, rng, x, y, state, fid, visits, n_steps, sigma, params, switch_x, table,
                           absorbing, log, landing=None):
        """:meth:`_run_numpy` with the battery (module docstring); sets ``self._steps_run``.
        With ``landing`` (the batched-upload hook) every visit is also kept as (robot, cell) until
        its robot has landed and been handed to the callback; the rest ends in ``self._unsent``."""
        bat = self.battery
        lay = self.layout
        dt = self.dt
        n = x.size
        cap = np.full(n, bat.capacity_mean)
        if bat.capacity_sd > 0:
            cap = bat.capacity_mean + bat.capacity_sd * rng.standard_normal(n)
        energy = np.maximum(cap, bat.capacity_min)
        h = lay.hive
        hcx, hcy = 0.5 * (h.x_min + h.x_max), 0.5 * (h.y_min + h.y_max)
        speed, beacon, wind, p_resume, p_fail = params.speed, params.beacon_xy, self.wind, self.p_resume, self.p_fail
        fx, fy = x[fid], y[fid]
        hid = np.zeros(0, dtype=np.int64)
        hx = np.zeros(0)
        hy = np.zeros(0)
        rid = np.zeros(0, dtype=np.int64)     # returning: robot ids and flight time left
        rt = np.zeros(0)
        steps_run = 0
        every = int(landing[0]) if landing is not None else 0
        pend = [] if landing is not None else None      # (robot ids, cells) of visits not handed out yet
        for _ in range(n_steps):
            if fid.size == 0 and hid.size == 0 and rid.size == 0:
                break                       # every robot landed, failed or was lost
            steps_run += 1
            if p_fail > 0:
                dead_f = rng.random(fid.size) < p_fail
                dead_h = rng.random(hid.size) < p_fail
                dead_r = rng.random(rid.size) < p_fail
                for ids, px, py, dead in ((fid, fx, fy, dead_f), (hid, hx, hy, dead_h)):
                    d = ids[dead]
                    x[d], y[d], state[d] = px[dead], py[dead], FAILED
                state[rid[dead_r]] = FAILED
                fid, fx, fy = fid[~dead_f], fx[~dead_f], fy[~dead_f]
                hid, hx, hy = hid[~dead_h], hx[~dead_h], hy[~dead_h]
                rid, rt = rid[~dead_r], rt[~dead_r]
            # returning robots fly home; those arriving land
            rt = rt - dt
            home = rt <= 0
            state[rid[home]] = LANDED
            x[rid[home]], y[rid[home]] = hcx, hcy
            rid, rt = rid[~home], rt[~home]
            # low energy: fly straight home (leaves the flying / hovering lists)
            new_r, new_t = [rid], [rt]
            keep = []
            for ids, px, py in ((fid, fx, fy), (hid, hx, hy)):
                dist = np.hypot(px - hcx, py - hcy)
                go = energy[ids] <= bat.drain_flying * dist / bat.return_speed + bat.margin
                state[ids[go]] = RETURNING
                x[ids[go]], y[ids[go]] = px[go], py[go]
                new_r.append(ids[go])
                new_t.append(dist[go] / bat.return_speed)
                keep.append(~go)
            fid, fx, fy = fid[keep[0]], fx[keep[0]], fy[keep[0]]
            hid, hx, hy = hid[keep[1]], hx[keep[1]], hy[keep[1]]
            rid, rt = np.concatenate(new_r), np.concatenate(new_t)
            energy[fid] -= bat.drain_flying * dt
            energy[hid] -= bat.drain_hovering * dt
            energy[rid] -= bat.drain_flying * dt
            # the step of :meth:`_run_numpy`
            z = rng.standard_normal((fid.size, 2))
            vx, vy = velocity_field(fx, fy, speed=speed, beacon_xy=beacon, switch_x=switch_x, wind=wind)
            fx = fx + (vx * dt + sigma * z[:, 0])
            fy = fy + (vy * dt + sigma * z[:, 1])
            c = lay.cell_index(fx, fy)
            if absorbing:
                out = c < 0
                if out.any():
                    lost = fid[out]
                    x[lost], y[lost], state[lost] = fx[out], fy[out], LOST
                    keep_ = ~out
                    fid, fx, fy, c = fid[keep_], fx[keep_], fy[keep_], c[keep_]
            started, resumed = controller_step(rng, c, hid.size, table, p_resume)
            record_visits(visits, c[started])
            if log is not None:
                log.append((fid[started], c[started]))
            if pend is not None:
                pend.append((fid[started], c[started]))
            (fid, fx, fy), (hid, hx, hy) = rebuild_lists((fid, fx, fy), (hid, hx, hy), started, resumed)
            if every and steps_run % every == 0 and steps_run < n_steps and (fid.size or hid.size or rid.size):
                ids, cells = self._pending(pend)
                home = state[ids] == LANDED
                pend = [(ids[~home], cells[~home])]
                landing[1](steps_run, np.bincount(cells[home], minlength=lay.num_cells).astype(np.float64),
                           int(np.count_nonzero(state == LANDED)))
        state[rid] = RETURNING
        self._steps_run = steps_run
        if pend is not None:
            self._unsent = np.bincount(self._pending(pend)[1], minlength=lay.num_cells).astype(np.float64)
        return fid, fx, fy, hid, hx, hy

    @staticmethod
    def _pending(pend):
        """The landing hook's pending visits as one (robot ids, cells) pair."""
        if not pend:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return (np.concatenate([p[0] for p in pend]).astype(np.int64),
                np.concatenate([p[1] for p in pend]).astype(np.int64))

    # -----------------------------------------------------------------------------------
    def run_sortie(self, params, n_robots, *, seed, sortie_index=1, run_index=0, shard_index=0,
                   shard_count=1, threads=None, progress=None) -> np.ndarray:
        """Visits per cell, (M,) float64 of integer counts, of this shard's robots (``threads``:
        see :meth:`simulate`; used only with ``blocks``; ``progress``: the live-view hook of
        :meth:`simulate`, which changes no result)."""
        return self.simulate(params, n_robots, seed=seed, sortie_index=sortie_index, run_index=run_index,
                             shard_index=shard_index, shard_count=shard_count, threads=threads,
                             progress=progress).visits

    def run_sortie_sharded(self, params, n_robots, *, seed, sortie_index=1, shard_count=1,
                           run_index=0) -> np.ndarray:
        """Sum of :meth:`run_sortie` over shards ``0 .. shard_count-1`` (what the hive
        receives from ``shard_count`` simulator nodes)."""
        total = np.zeros(self.num_cells)
        for k in range(int(shard_count)):
            total += self.run_sortie(params, n_robots, seed=seed, sortie_index=sortie_index,
                                     run_index=run_index, shard_index=k, shard_count=shard_count)
        return total

    def run_many(self, params, n_robots, runs, *, seed, sortie_index=1, threads=1) -> np.ndarray:
        """``runs`` independent sorties (``run_index = 0 .. runs-1``), shape (runs, M).

        ``threads > 1`` flies the runs on that many threads with the numba backend (its
        kernel releases the GIL; the numpy backend ignores it). Each run draws from its
        own stream ``(seed, sortie_index, run)``, so the result does not depend on
        ``threads``.
        """
        runs, threads = int(runs), int(threads)
        if runs < 1:
            raise ValueError(f"runs: must be >= 1, got {runs}")
        if threads < 1:
            raise ValueError(f"threads: must be >= 1, got {threads}")
        out = np.empty((runs, self.num_cells))

        def fly(r):
            out[r] = self.run_sortie(params, n_robots, seed=seed, sortie_index=sortie_index, run_index=r)

        threads = min(threads, runs) if self.backend == "numba" else 1
        if threads > 1:
            from concurrent.futures import ThreadPoolExecutor
            with ThreadPoolExecutor(max_workers=threads) as pool:
                list(pool.map(fly, range(runs)))
        else:
            for r in range(runs):
                fly(r)
        return out
