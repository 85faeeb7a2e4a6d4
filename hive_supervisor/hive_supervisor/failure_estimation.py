"""The robot failure rate estimated from the robots that come back (issue 12; pure, no ROS).

The hive does not know the failure rate ``lambda`` of its robots; it counts, after every
sortie ``j``, the robots flown ``n_j`` and the robots back ``r_j`` (``VisitUpload.robots_flown``
and ``robots_landed`` summed over the shards; back = did not fail). Failures are the
reactions ``B^i_fly -> 0``, ``B^i_hov -> 0`` at rate ``lambda`` of the macro model (the loss
term ``-lambda I`` on the fly and hover blocks of ``K``, eq. 13 with the loss; see
:class:`hive_supervisor.macro.MacroModel`): memoryless and independent of the robot's path, so
a robot out for ``T`` seconds survives with probability ``exp(-lambda T)``.

**Without the battery** every robot is out for the whole sortie, ``T = t_s``; the returns are
binomial, ``r_j ~ Bin(n_j, p_j)`` with ``p_j = exp(-lambda t_s,j)``, and the pooled
log-likelihood

.. math:: \\ell(\\lambda) = \\sum_j r_j \\ln p_j(\\lambda) + (n_j - r_j) \\ln(1 - p_j(\\lambda))

has, for equal sortie durations, the closed-form maximum

.. math:: \\hat\\lambda = -\\ln(R / N) / t_s, \\qquad R = \\sum_j r_j,\\; N = \\sum_j n_j.

Its variance (delta method on the binomial ``Var(R/N) = p (1 - p) / N``) is
``Var(lambda_hat) ~= (1 - p) / (N p t_s^2)`` (:func:`mle_standard_error`).

**With the battery** (energy-limited return) the robots are out for different times: a
robot heads home when its energy runs low, so ``T = min(t_s, tau)`` with ``tau`` its
landing time. The hive takes the distribution of ``T`` from the macro model's battery
approximation (:meth:`hive_supervisor.macro.MacroModel.return_time_distribution`: support
points ``t_k`` and weights ``w_k`` of ``T``; the return treated as a state-independent
hazard, the flight home at the mean distance of the robots out) and the survival
probability becomes the mixture

.. math:: p_j(\\lambda) = \\sum_k w_{jk} e^{-\\lambda t_{jk}}

(the same weight as the macro model's recorded-visit factor ``rho_0``). The MLE is then the
root of the score ``d ell / d lambda = sum_j p_j' (r_j / p_j - (n_j - r_j) / (1 - p_j))``,
found by bracketing and Brent's method (:func:`estimate_failure_rate`). The approximation
is the macro model's; its error on the estimate is measured in tests/test_failure_estimation.py
and the README.

**Edge rules.** No robot flown yet (before the first upload): no estimate (``None``; the
planner then plans with the prior, 0 by default: a hive that knows nothing assumes no
failures). Every robot back (``R = N``): the MLE is ``lambda = 0`` exactly (finite, used as
is). No robot back (``R = 0``): the MLE is infinite; the estimate uses half a robot back,
``R = 1/2`` (the continuity correction), which gives a large but finite rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: The returns an estimate counts instead of 0 when no robot came back (continuity correction).
HALF_ROBOT = 0.5


@dataclass(frozen=True)
class SortieReturns:
    """One sortie's returns: ``flown`` robots, ``returned`` back (not failed), and the
    distribution of the time a robot is out: ``times`` [s] with ``weights`` (sum <= 1; the
    rest of the mass, if any, is treated as out for the longest time)."""

    flown: int
    returned: int
    times: np.ndarray
    weights: np.ndarray

    @classmethod
    def whole_sortie(cls, flown: int, returned: int, sortie_duration: float) -> "SortieReturns":
        """Every robot out for the whole sortie (no battery): ``T = t_s``."""
        return cls(int(flown), int(returned), np.array([float(sortie_duration)]), np.array([1.0]))

    def __post_init__(self):
        if self.flown < 0 or not 0 <= self.returned <= self.flown:
            raise ValueError(f"returned: {self.returned} robots back of {self.flown} flown")
        t = np.asarray(self.times, dtype=float).reshape(-1)
        w = np.asarray(self.weights, dtype=float).reshape(-1)
        if t.size == 0 or t.size != w.size or not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError("times: expected finite, non-negative times, one per weight")
        if not np.all(np.isfinite(w)) or np.any(w < -1e-12) or w.sum() <= 0:
            raise ValueError("weights: expected finite, non-negative weights with a positive sum")
        w = np.clip(w, 0.0, None)
        w = w / w.sum()                 # a distribution of T
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "weights", w)

    def survival(self, lam: float) -> float:
        """``p(lambda) = sum_k w_k exp(-lambda t_k)``."""
        return float(self.weights @ np.exp(-lam * self.times))

    def failure(self, lam: float) -> float:
        """``1 - p(lambda)``, computed without cancellation (``-sum_k w_k expm1(-lambda t_k)``)."""
        return float(-(self.weights @ np.expm1(-lam * self.times)))

    def survival_slope(self, lam: float) -> float:
        """``p'(lambda) = -sum_k w_k t_k exp(-lambda t_k)``."""
        return float(-(self.weights @ (self.times * np.exp(-lam * self.times))))


@dataclass(frozen=True)
class FailureEstimate:
    """The estimate and what it rests on."""

    rate: float | None          # lambda_hat [1/s]; None before any robot was flown
    flown: int
    returned: int
    sorties: int
    rule: str                   # "mle" | "all returned" | "none returned (half a robot)" | "no data"
    standard_error: float | None = None
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        f = lambda x: None if x is None else float(x)  # noqa: E731
        return {"rate": f(self.rate), "flown": int(self.flown), "returned": int(self.returned),
                "sorties": int(self.sorties), "rule": self.rule, "standard_error": f(self.standard_error)}


def log_likelihood(lam: float, sorties) -> float:
    """``ell(lambda) = sum_j r_j ln p_j + (n_j - r_j) ln(1 - p_j)`` (module docstring)."""
    total = 0.0
    for s in sorties:
        p, q = s.survival(lam), s.failure(lam)
        if s.returned:
            total += s.returned * (math.log(p) if p > 0 else -math.inf)
        if s.flown - s.returned:
            total += (s.flown - s.returned) * (math.log(q) if q > 0 else -math.inf)
    return total


def _score(lam, sorties, returned):
    """``d ell / d lambda`` with the returns ``returned`` (floats: the half-robot rule)."""
    g = 0.0
    for s, r in zip(sorties, returned):
        dp = s.survival_slope(lam)
        p, q = s.survival(lam), s.failure(lam)
        g += dp * (r / p - (s.flown - r) / q)
    return g


def mle_standard_error(rate: float, flown: int, sortie_duration: float) -> float:
    """Delta-method standard error of the closed-form MLE (module docstring):
    ``sqrt((1 - p) / (N p)) / t_s`` with ``p = exp(-lambda t_s)``."""
    p = math.exp(-rate * sortie_duration)
    return math.sqrt((1.0 - p) / (max(flown, 1) * p)) / sortie_duration


def estimate_failure_rate(sorties) -> FailureEstimate:
    """The pooled maximum-likelihood estimate of ``lambda`` from ``sorties`` (a sequence of
    :class:`SortieReturns`), with the edge rules of the module docstring."""
    sorties = [s for s in sorties if s.flown > 0]
    n = sum(s.flown for s in sorties)
    r = sum(s.returned for s in sorties)
    if n == 0:
        return FailureEstimate(None, 0, 0, 0, "no data")
    if r == n:
        return FailureEstimate(0.0, n, r, len(sorties), "all returned", standard_error=None)
    rule = "mle"
    returned = [float(s.returned) for s in sorties]
    if r == 0:                         # spread the half robot over the sorties by their size
        rule = "none returned (half a robot)"
        returned = [HALF_ROBOT * s.flown / n for s in sorties]
    single = all(s.times.size == 1 for s in sorties)
    t0 = sorties[0].times[0]
    if single and all(s.times[0] == t0 for s in sorties):
        rate = -math.log(sum(returned) / n) / float(t0)    # closed form (equal t_s)
        return FailureEstimate(rate, n, r, len(sorties), rule, standard_error=mle_standard_error(rate, n, t0))
    # the score is +inf at 0+ (some robot failed) and negative for large lambda (some came back)
    t_max = max(float(s.times.max()) for s in sorties)
    lo, hi = 0.0, 1.0 / max(t_max, 1e-12)
    for _ in range(200):
        if _score(hi, sorties, returned) < 0:
            break
        lo, hi = hi, 2.0 * hi
    else:  # pragma: no cover - cannot happen with some robot back
        raise RuntimeError("failure rate: the score did not change sign")
    from scipy.optimize import brentq

    a = lo if lo > 0 else hi * 1e-12
    if _score(a, sorties, returned) <= 0:     # (the whole bracket below; the root is at ~0)
        rate = a
    else:
        rate = float(brentq(_score, a, hi, args=(sorties, returned), xtol=1e-15, rtol=1e-12, maxiter=200))
    t_mean = float(np.mean([s.weights @ s.times for s in sorties]))
    return FailureEstimate(float(rate), n, r, len(sorties), rule, standard_error=mle_standard_error(rate, n, t_mean),
                           details={"mean_time_out": t_mean})


class FailureEstimator:
    """What the closed loop calls before planning each sortie (``estimate_failures``).

    ``returns_of(record)`` turns a :class:`hive_supervisor.strategy.SortieRecord` into
    :class:`SortieReturns`: with the scenario's battery the time out follows the macro model's
    return-time distribution for the sortie's parameters (:meth:`MacroModel.return_time_distribution`),
    without it ``T = t_s``. ``prior`` is the rate planned with before any robot came back
    (default 0)."""

    def __init__(self, scenario, *, scheme: str = "paper", robots: int | None = None, prior: float = 0.0):
        self.scenario = scenario
        self.scheme = scheme
        self.robots = int(robots or scenario.swarm.robots)
        self.prior = float(prior)
        if not (math.isfinite(self.prior) and self.prior >= 0):
            raise ValueError(f"failure_rate prior: must be finite and >= 0, got {prior!r}")
        self._model = None
        self._dist_cache: dict = {}

    def _return_model(self):
        if self._model is None:
            from .macro import MacroModel

            sw = self.scenario.swarm
            self._model = MacroModel(self.scenario.layout, k_fly=sw.k_fly, sortie_duration=sw.sortie_duration,
                                     dt=sw.dt, scheme=self.scheme, battery=sw.battery)
        return self._model

    def returns_of(self, record) -> SortieReturns:
        sw = self.scenario.swarm
        if sw.battery is None:
            return SortieReturns.whole_sortie(record.robots_flown, record.robots_returned, sw.sortie_duration)
        key = record.index
        if key not in self._dist_cache:
            self._dist_cache[key] = self._return_model().return_time_distribution(
                record.params.for_rows(self.scenario.layout.num_rows), self.robots)
        times, weights = self._dist_cache[key]
        return SortieReturns(record.robots_flown, record.robots_returned, times, weights)

    def estimate(self, records) -> FailureEstimate:
        """The estimate from the records with returns (uploaded sorties)."""
        rs = [self.returns_of(r) for r in records
              if r.uploaded_visits is not None and r.robots_flown is not None]
        return estimate_failure_rate(rs)

    def rate_for_planning(self, records) -> tuple:
        """``(rate, estimate)``: the estimate's rate, or the prior before any return."""
        est = self.estimate(records)
        return (self.prior if est.rate is None else est.rate), est
