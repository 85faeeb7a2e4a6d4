"""Open- and closed-loop sortie strategies (Section IV): uploads in, next parameters out.

A strategy is a pure object -- no ROS, no simulator -- that the hive drives one
sortie at a time::

    strategy = SortieStrategy(scenario, planner, mode="closed")
    while not strategy.done:
        p = strategy.next_sortie()                 # SortieParams for sortie strategy.sortie_index
        visits = <fly the sortie: micro model in process, or swarm uploads over ROS 2>
        strategy.record_upload(strategy.sortie_index, visits)

* ``open``: the planner optimises all beta sorties jointly at the first call, from
  zero recorded visits; the uploads are recorded (for the report) but never change
  the plan (the paper's open-loop strategy).
* ``closed``: before sortie ``j`` the planner optimises from the visits actually
  recorded in sorties ``1..j-1`` (``nu(p_{j-1}, t_s)`` of Section IV). With
  ``horizon="single"`` (the paper) it optimises sortie ``j`` alone; with
  ``horizon="remaining"`` it optimises sorties ``j..beta`` jointly and flies the
  first (receding horizon). An optional ``drift_estimator`` fits the unknown wind to
  the uploads and hands it to the planner, which puts it into ``k^v``. An optional
  ``failure_estimator`` (``estimate_failures``, issue 12:
  :class:`hive_supervisor.failure_estimation.FailureEstimator`) estimates the robot
  failure rate from the robots that came back in sorties ``1..j-1`` (maximum likelihood)
  and the planner plans sortie ``j`` with it instead of the scenario's (unknown) rate;
  without it the planner uses the scenario's rate.

The planner is any object with
``plan(initial_visits, n_sorties, *, sortie_index, drift) -> list[SortieParams]``
(see :mod:`hive_supervisor.optimize`); it must be deterministic for a given seed
and ``sortie_index`` so that a run over ROS 2 and a run in process agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bee_agent.checks import InvalidValue, visit_map
from bee_agent.params import SortieParams

from . import metrics

MODES = ("open", "closed")
HORIZONS = ("single", "remaining")


class UploadError(InvalidValue):
    """An upload that does not fit the strategy's state; ``field`` names the field."""


@dataclass
class SortieRecord:
    """What the hive knows about one sortie."""

    index: int
    params: SortieParams
    predicted_visits: np.ndarray | None = None   # macro prediction of this sortie's visits
    uploaded_visits: np.ndarray | None = None    # what the swarm recorded (sum over shards)
    drift_estimate: tuple | None = None          # wind estimate used to plan this sortie
    extra: dict = field(default_factory=dict)    # planner diagnostics (evaluations, trace, ...)
    robots_flown: int | None = None              # robots flown (sum over shards) once uploaded
    robots_returned: int | None = None           # of those, back at the hive (not failed)


class SortieStrategy:
    """Drives beta sorties of a scenario; see the module docstring."""

    def __init__(self, scenario, planner, *, mode: str = "closed", horizon: str = "single",
                 drift_estimator=None, predictor=None, settings: dict | None = None, failure_estimator=None):
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}")
        if horizon not in HORIZONS:
            raise ValueError(f"horizon: expected one of {', '.join(HORIZONS)}, got {horizon!r}")
        self.scenario = scenario
        self.layout = scenario.layout
        self.planner = planner
        self.mode = mode
        self.horizon = horizon
        self.drift_estimator = drift_estimator
        if failure_estimator is not None and mode != "closed":
            raise ValueError("estimate_failures: only meaningful with the closed-loop strategy")
        self.failure_estimator = failure_estimator
        self.predictor = predictor          # callable(params, drift) -> predicted visits (M,), optional
        self.sortie_count = scenario.objective.sorties
        self.settings = dict(settings or {})   # how it was built (recorded in result files)
        self.records: list[SortieRecord] = []
        self._open_plan: list | None = None

    # -------------------------------------------------------------------------------
    @property
    def sortie_index(self) -> int:
        """1-based index of the sortie to fly next (or being flown)."""
        done = sum(1 for r in self.records if r.uploaded_visits is not None)
        return done + 1

    @property
    def done(self) -> bool:
        return self.sortie_index > self.sortie_count

    @property
    def recorded_visits(self) -> np.ndarray:
        """Total visits per cell uploaded so far (the closed loop's ``nu``)."""
        total = np.zeros(self.layout.num_cells)
        for r in self.records:
            if r.uploaded_visits is not None:
                total += r.uploaded_visits
        return total

    def _current_drift(self):
        if self.drift_estimator is None or self.mode != "closed":
            return None
        flown = [r for r in self.records if r.uploaded_visits is not None]
        if not flown:
            return None
        return tuple(float(x) for x in self.drift_estimator.estimate(
            [r.params for r in flown], [r.uploaded_visits for r in flown]))

    def next_sortie(self) -> SortieParams:
        """Parameters of sortie :attr:`sortie_index`; planning happens on the first call
        for that sortie, later calls return the same parameters."""
        if self.done:
            raise RuntimeError("all sorties are done")
        j = self.sortie_index
        if len(self.records) >= j:
            return self.records[j - 1].params
        drift = self._current_drift()
        extra = {}
        lam, est = None, None
        if self.failure_estimator is not None:
            lam, est = self.failure_estimator.rate_for_planning(self.records)
        if self.mode == "open":
            if self._open_plan is None:
                self._open_plan = list(self.planner.plan(np.zeros(self.layout.num_cells), self.sortie_count,
                                                         sortie_index=1, drift=None))
                extra = dict(getattr(self.planner, "last_info", {}) or {})
            params = self._open_plan[j - 1]
        else:
            n = 1 if self.horizon == "single" else self.sortie_count - j + 1
            kw = {} if lam is None else {"failure_rate": lam}
            plan = self.planner.plan(self.recorded_visits, n, sortie_index=j, drift=drift, **kw)
            params = plan[0]
            extra = dict(getattr(self.planner, "last_info", {}) or {})
        if est is not None:
            extra["failure_estimate"] = {**est.as_dict(), "planned_with": float(lam)}
        predicted = None
        if self.predictor is not None:
            predicted = self.predictor(params, drift) if lam is None else self.predictor(params, drift,
                                                                                         failure_rate=lam)
        self.records.append(SortieRecord(index=j, params=params, predicted_visits=predicted,
                                         drift_estimate=drift, extra=extra))
        return params

    def restore(self, sortie_index: int, params: SortieParams, *, predicted_visits=None, drift_estimate=None,
                extra=None, open_plan=None) -> None:
        """Put back sortie ``sortie_index`` as an earlier run of the same experiment planned it
        (the hive's journal, :mod:`hive_supervisor.journal`): :meth:`next_sortie` then returns
        these parameters without planning. Sorties are restored in order, before any is
        planned anew; ``open_plan`` (open loop, sortie 1) is the whole plan."""
        j = int(sortie_index)
        if j != len(self.records) + 1:
            raise ValueError(f"sortie_index: restoring sortie {j}, expected sortie {len(self.records) + 1}")
        if self.mode == "open" and open_plan is not None:
            self._open_plan = list(open_plan)
        if self.mode == "open" and self._open_plan is None:
            raise ValueError("open_plan: the open loop's first sortie carries the whole plan")
        predicted = None if predicted_visits is None else np.asarray(predicted_visits, dtype=float)
        drift = None if drift_estimate is None else tuple(float(x) for x in drift_estimate)
        self.records.append(SortieRecord(index=j, params=params, predicted_visits=predicted,
                                         drift_estimate=drift, extra=dict(extra or {})))

    def record_upload(self, sortie_index: int, visits, *, robots_flown=None, robots_returned=None) -> bool:
        """Record the swarm's visits of sortie ``sortie_index`` (summed over shards), and the
        robots flown and back (not failed), summed over shards, when known (the failure
        estimate counts them).

        Returns True when recorded, False for an exact duplicate of an upload already
        recorded (idempotent). Raises :class:`UploadError` -- and changes nothing --
        for a wrong size, negative/NaN counts, or a sortie that was not broadcast or
        differs from the one already recorded.
        """
        arr = visit_map(visits, self.layout.num_cells, "visits_per_cell", error=UploadError)
        if not 1 <= sortie_index <= len(self.records):
            raise UploadError("sortie_index", f"{sortie_index} was not broadcast (next expected {self.sortie_index})")
        rec = self.records[sortie_index - 1]
        if rec.uploaded_visits is not None:
            if np.array_equal(rec.uploaded_visits, arr):
                return False
            raise UploadError("sortie_index", f"sortie {sortie_index} already has a different upload (stale)")
        if robots_flown is not None:
            flown = int(robots_flown)
            back = flown if robots_returned is None else int(robots_returned)
            if not 0 <= back <= flown:
                raise UploadError("robots_landed", f"{back} robots back of {flown} flown")
            rec.robots_flown, rec.robots_returned = flown, back
        rec.uploaded_visits = arr
        return True

    def add_late_visits(self, sortie_index: int, visits) -> None:
        """Add visits of sortie ``sortie_index`` that arrived after it was recorded (batched uploads
        past the planning cut, issue 12) to its record: later plans and the metrics count them."""
        arr = visit_map(visits, self.layout.num_cells, "visits_per_cell", error=UploadError)
        if not 1 <= sortie_index <= len(self.records) or self.records[sortie_index - 1].uploaded_visits is None:
            raise UploadError("sortie_index", f"sortie {sortie_index} has no recorded upload to add late visits to")
        rec = self.records[sortie_index - 1]
        rec.uploaded_visits = rec.uploaded_visits + arr

    # -------------------------------------------------------------------------------
    def metrics_so_far(self) -> dict:
        """f1, f2, f3 and cultivar means of the recorded visits."""
        return metrics.summary(self.recorded_visits, self.layout)

    def params_list(self) -> list:
        """Parameters of the sorties planned so far (flown or being flown)."""
        return [r.params for r in self.records]

    def open_loop_plan(self) -> list:
        """Open loop: the whole plan of :attr:`sortie_count` sorties (planned by the
        first :meth:`next_sortie` call, which this makes if it has not happened yet)."""
        if self.mode != "open":
            raise RuntimeError("open_loop_plan: only the open-loop strategy plans every sortie at once")
        if self._open_plan is None and not self.done:
            self.next_sortie()
        return list(self._open_plan)
