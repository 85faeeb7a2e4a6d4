"""Pollination metrics (eqs. 17-18) and the two multi-sortie accountings.

Let ``V_i`` be the number of flower visits credited to flower cell ``i`` in F and
``N^d_i`` its target (``layout.target_visits_per_cell``):

* ``f1 = (1/M_F) sum_{i in F} min(V_i / N^d_i, 1)`` -- the total fraction of
  pollination, eq. (17);
* ``f2 = (1/M_F) #{i in F : V_i >= N^d_i}`` -- the fraction of flower cells that
  reach their target (Section IV, in words);
* ``f3 = - sum_{i in F} |V_i - N^d_i|`` -- minus the L1 distance to the target
  distribution, eq. (18).

Which ``V`` enters these depends on the accounting of several sorties (the README's
"The models, and where the paper is ambiguous"):

* ``cumulative`` (default): ``V = nu_0 + sum_j new_j``, the visits actually
  received after the last sortie (``nu_0`` the visits already recorded before the
  first optimised sortie, zero in open loop);
* ``paper-eq17``: eq. (17) read literally, ``V = sum_j mu_V(p_j, t_s)`` where the
  initial visit state of sortie ``j`` already carries the visits of sorties
  ``1..j-1`` (``mu_V(p_j, 0) = nu(p_{j-1}, t_s)``), i.e. ``V = sum_j C_j`` with
  ``C_j`` the cumulative visits after sortie ``j``: earlier sorties count several times.
"""

from __future__ import annotations

import numpy as np

ACCOUNTINGS = ("cumulative", "paper-eq17")
METRICS = ("f1", "f2", "f3")


def _flower_arrays(visits, target):
    visits = np.asarray(visits, dtype=float)
    target = np.asarray(target, dtype=float)
    mask = target > 0
    return visits[..., mask], target[mask]


def f1(visits, target) -> np.ndarray | float:
    """Eq. (17): mean over flower cells of ``min(V_i / N^d_i, 1)``. Works on (..., M) arrays."""
    v, t = _flower_arrays(visits, target)
    return np.minimum(v / t, 1.0).mean(axis=-1)


def f2(visits, target) -> np.ndarray | float:
    """Fraction of flower cells with ``V_i >= N^d_i``. Works on (..., M) arrays."""
    v, t = _flower_arrays(visits, target)
    return (v >= t).mean(axis=-1)


def f3(visits, target) -> np.ndarray | float:
    """Eq. (18): ``-sum_{i in F} |V_i - N^d_i|``. Works on (..., M) arrays."""
    v, t = _flower_arrays(visits, target)
    return -np.abs(v - t).sum(axis=-1)


METRIC_FUNCTIONS = {"f1": f1, "f2": f2, "f3": f3}


def metric(name: str, visits, target):
    """Evaluate metric ``name`` (``f1``, ``f2`` or ``f3``)."""
    try:
        return METRIC_FUNCTIONS[name](visits, target)
    except KeyError:
        raise ValueError(f"metric: expected one of {', '.join(METRICS)}, got {name!r}") from None


def all_metrics(visits, target) -> dict:
    """``{"f1": .., "f2": .., "f3": ..}`` as Python floats for one visit map (M,)."""
    return {name: float(fn(visits, target)) for name, fn in METRIC_FUNCTIONS.items()}


def cumulative_visits(per_sortie_new_visits, initial=None) -> np.ndarray:
    """Cumulative visits after each sortie, shape (beta, M) (or (..., beta, M)).

    ``per_sortie_new_visits[j]`` are the visits made *during* sortie ``j``;
    ``initial`` the visits recorded before the first of them.
    """
    new = np.asarray(per_sortie_new_visits, dtype=float)
    c = np.cumsum(new, axis=-2)
    if initial is not None:
        c = c + np.asarray(initial, dtype=float)[..., None, :]
    return c


def objective_visits(per_sortie_new_visits, accounting: str = "cumulative", initial=None) -> np.ndarray:
    """The visit map ``V`` that the metrics score, under ``accounting``.

    ``per_sortie_new_visits`` has shape (..., beta, M); the result (..., M).
    """
    c = cumulative_visits(per_sortie_new_visits, initial)
    if accounting == "cumulative":
        return c[..., -1, :]
    if accounting == "paper-eq17":
        return c.sum(axis=-2)
    raise ValueError(f"accounting: expected one of {', '.join(ACCOUNTINGS)}, got {accounting!r}")


def cultivar_mean_visits(visits, layout) -> dict:
    """Mean visits per flower cell of each cultivar, ``{cultivar: mean}`` (keys as str)."""
    visits = np.asarray(visits, dtype=float)
    return {str(c): float(visits[layout.cultivar_of_cell == c].mean()) for c in layout.cultivars}


def cultivar_ratio(visits, layout, numerator: int = 1, denominator: int = 2) -> float:
    """Ratio of the mean visits on two cultivars (default cultivar 1 / cultivar 2)."""
    means = cultivar_mean_visits(visits, layout)
    den = means[str(denominator)]
    return float(means[str(numerator)] / den) if den > 0 else float("inf")


def summary(visits, layout) -> dict:
    """All metrics and the per-cultivar means of one visit map, as plain floats."""
    out = all_metrics(visits, layout.target_visits_per_cell)
    out["cultivar_mean_visits"] = cultivar_mean_visits(visits, layout)
    if len(layout.cultivars) >= 2:
        c = layout.cultivars
        out["cultivar_ratio"] = cultivar_ratio(visits, layout, c[0], c[1])
    return out
