"""The robot controller of Section II-C: hover/fly decisions and visit recording.

Vectorised over any number of robots (one array entry per robot); no ROS, no loop over
robots. The micro-continuous model (``swarm_sim.micro``) applies these rules once per
time step ``dt`` after moving the flying robots by eq. (2).

The rules (Section II-C, Section III-A)
--------------------------------------
A robot is in one of four states: :data:`FLYING`, :data:`HOVERING` (stationary at a
flower, pollinating), :data:`LOST` (left the domain under an absorbing boundary; it
takes no further part in the sortie) or :data:`FAILED` (robot failures, issue 12: it
failed, stopped and never returns; its visits are never uploaded); with a battery also
:data:`RETURNING` (flying home on low energy) and :data:`LANDED`.

* **Start hovering.** A robot flying over plant row ``j`` starts hovering with
  probability ``k_hov,j * dt`` per time step. Row membership is cell based: the robot
  is over row ``j`` when the localisation cell it occupies, ``i = layout.cell_index(x,
  y)``, has ``layout.row_of_cell[i] == j`` (the paper's set F_j, the same sets the macro
  model's reactions (8) use). Outside the domain (``i = -1``) and over cells without
  flowers the probability is 0. Each start counts **one flower visit in cell i**
  (reaction (8): ``B_fly^i -> B_hov^i + V^i``).
* **Resume flying.** A hovering robot resumes flying with probability ``k_fly * dt``
  per time step (reaction (9): ``B_hov^i -> B_fly^i``).
* Within one step the two decisions concern disjoint sets of robots: those *flying*
  at the hover test (after this step's move) and those *hovering since before this
  step*. A robot that starts hovering in a step is not also tested for resuming in it,
  and a robot that resumes in a step neither moves nor hover-tests until the next
  step. Because the sets are disjoint, the hover test and the resume test commute;
  the only thing their order could change is the order in which random numbers are
  consumed, which this module fixes (see :func:`controller_step`).

Random-number order (part of the reproducibility contract)
----------------------------------------------------------
Robots are processed in two ordered lists, the *flying list* and the *hovering
list* (initially: every robot flying, in index order). In each step
:func:`controller_step` first draws one ``U[0, 1)`` (``Generator.random``) for every
flying robot whose cell has a positive hover probability, in flying-list order, then
one for every hovering robot, in hovering-list order; a decision is "yes" when
``u < p`` (``p = k_hov,j dt`` or ``k_fly dt``). The lists are then rebuilt in a fixed
order (see :func:`rebuild_lists`). The compiled kernel in
``swarm_sim._micro_kernels`` keeps the same lists and consumes the same numbers in the
same order, which is what makes the numpy and numba backends bit-identical; working
on lists instead of scanning a state array also keeps the compiled loop free of
unpredictable branches.
"""

from __future__ import annotations

import numpy as np

#: robot states (int8 codes used in every state array)
FLYING = 0
HOVERING = 1
LOST = 2
FAILED = 3
RETURNING = 4   #: energy-limited return (issue 12): flying straight home, no visits
LANDED = 5      #: back at the hive before the end of the sortie

STATE_DTYPE = np.int8


def hover_probability_per_cell(layout, k_hov_per_row, dt) -> np.ndarray:
    """Per-step hover probability lookup table, shape ``(M + 1,)``.

    ``table[i] = k_hov,j * dt`` for a flower cell ``i`` of row ``j``
    (``j = layout.row_of_cell[i]``), 0 for a cell without flowers, and the extra last
    entry ``table[M] = 0`` stands for "outside the domain": indexing the table with
    ``layout.cell_index`` (which returns -1 outside) therefore gives 0 there.

    Raises ``ValueError`` if a probability is negative or exceeds 1 (``k_hov dt > 1``).
    """
    k = np.asarray(k_hov_per_row, dtype=float).reshape(-1)
    q = layout.num_rows
    if k.size == 1 and q != 1:
        k = np.repeat(k, q)
    if k.size != q:
        raise ValueError(f"k_hov: {k.size} rates given for a field of {q} rows")
    p_row = np.concatenate([[0.0], k * float(dt)])          # index 0 = no flowers
    if np.any(p_row < 0) or np.any(p_row > 1):
        raise ValueError(f"k_hov * dt must lie in [0, 1]; got {p_row[1:].tolist()} at dt={dt}")
    table = np.zeros(layout.num_cells + 1)
    table[:-1] = p_row[np.asarray(layout.row_of_cell, dtype=np.int64)]
    return table


def failure_probability(failure_rate, dt) -> float:
    """Per-step failure probability ``lambda dt`` (checked to be a probability)."""
    p = float(failure_rate) * float(dt)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"failure_rate * dt = {p} is not a probability")
    return p


def resume_probability(k_fly, dt) -> float:
    """Per-step resume probability ``k_fly * dt`` (checked to be a probability)."""
    p = float(k_fly) * float(dt)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"k_fly * dt = {p} is not a probability")
    return p


def decide_hover(rng, p_here):
    """Hover test (Section II-C) for flying robots, in the order given.

    ``p_here`` holds ``k_hov,j dt`` of the cell each flying robot is in (0 outside the
    domain / off the flowers). One ``U[0, 1)`` is drawn (``rng.random``) per robot with
    ``p > 0``, in order; the robot starts hovering when ``u < p``. Returns a boolean
    mask over ``p_here``.
    """
    p_here = np.asarray(p_here, dtype=float)
    started = np.zeros(p_here.shape, dtype=bool)
    cand = np.flatnonzero(p_here > 0.0)
    if cand.size:
        started[cand] = rng.random(cand.size) < p_here[cand]
    return started


def decide_resume(rng, n_hovering, p_resume):
    """Resume test for ``n_hovering`` robots: one ``U[0, 1)`` each, resume when ``u < k_fly dt``.

    Returns a boolean mask of length ``n_hovering``.
    """
    if n_hovering == 0:
        return np.zeros(0, dtype=bool)
    return rng.random(int(n_hovering)) < p_resume


def controller_step(rng, cells_flying, n_hovering, hover_table, p_resume):
    """One time step of the hover/resume decisions (Section II-C).

    Parameters
    ----------
    rng : numpy.random.Generator
    cells_flying : int64 array
        Cell of each flying robot after this step's move (``-1`` outside the domain),
        in flying-list order.
    n_hovering : int
        Number of robots hovering since before this step (the hovering list).
    hover_table : float array (M + 1,)
        From :func:`hover_probability_per_cell`.
    p_resume : float
        ``k_fly dt``.

    Returns
    -------
    started : bool array (len(cells_flying),)
        Flying robots that start hovering (one visit each, in ``cells_flying[started]``).
    resumed : bool array (n_hovering,)
        Hovering robots that resume flying.

    Random numbers: first the hover test's uniforms (:func:`decide_hover`, flying
    list), then the resume test's (:func:`decide_resume`, hovering list).
    """
    started = decide_hover(rng, hover_table[cells_flying])
    resumed = decide_resume(rng, n_hovering, p_resume)
    return started, resumed


def rebuild_lists(flying, hovering, started, resumed):
    """The flying and hovering lists after a step's decisions.

    ``flying`` and ``hovering`` are tuples of parallel arrays (for instance robot id,
    x, y), one entry per robot of the list. Returns ``(flying_new, hovering_new)``
    in the same form: ``flying_new`` = the flying robots that did not start hovering
    (in order), then the robots that resumed (in hovering-list order);
    ``hovering_new`` = the hovering robots that did not resume (in order), then the
    robots that started hovering (in flying-list order).
    """
    keep_f = ~started
    keep_h = ~resumed
    flying_new = tuple(np.concatenate([f[keep_f], h[resumed]]) for f, h in zip(flying, hovering))
    hovering_new = tuple(np.concatenate([h[keep_h], f[started]]) for f, h in zip(flying, hovering))
    return flying_new, hovering_new


def record_visits(visits, starter_cells) -> None:
    """Add one visit per hover start to ``visits`` (float64 array (M,)), in place.

    ``starter_cells`` holds the cell of each robot that started hovering (all inside
    the domain, since the hover probability is 0 outside).
    """
    if len(starter_cells):
        visits += np.bincount(starter_cells, minlength=visits.size)
