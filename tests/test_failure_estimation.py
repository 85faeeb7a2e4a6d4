"""The failure-rate estimate of the closed loop (issue 12, hive_supervisor.failure_estimation):
against an independent computation (a brute-force maximum of the binomial likelihood written
here), simulated binomial returns converging to the true rate within the binomial variance,
the edge rules, the battery's mixture of exposure times, and the micro model's returns."""
import math

import numpy as np
import pytest

from bee_agent.params import SortieParams
from field_world.scenario import scenario_from_mapping
from hive_supervisor.failure_estimation import (FailureEstimator, SortieReturns, estimate_failure_rate,
                                                log_likelihood, mle_standard_error)

LAM, TS = 1.0 / 600.0, 150.0          # the `failures` scenario's rate and sortie duration


def brute_force_mle(flown, returned, times_weights, lam_max, n=200001):
    """Independent: argmax over a fine grid of sum_j r_j ln p_j + (n_j - r_j) ln(1 - p_j),
    p_j = sum_k w_jk exp(-lam t_jk), everything written out here."""
    lam = np.linspace(lam_max / n, lam_max, n)
    ll = np.zeros_like(lam)
    for nj, rj, (t, w) in zip(flown, returned, times_weights):
        p = np.exp(-np.outer(lam, t)) @ (np.asarray(w) / np.sum(w))
        ll += rj * np.log(p) + (nj - rj) * np.log1p(-p)
    return lam[int(np.argmax(ll))], lam[1] - lam[0]


def test_closed_form_is_the_maximum_of_the_pooled_binomial_likelihood():
    flown, returned = [3000, 3000, 2990], [2341, 2370, 2302]
    est = estimate_failure_rate([SortieReturns.whole_sortie(n, r, TS) for n, r in zip(flown, returned)])
    assert est.rule == "mle" and est.flown == sum(flown) and est.returned == sum(returned)
    assert est.rate == pytest.approx(-math.log(sum(returned) / sum(flown)) / TS, rel=1e-12)
    ref, step = brute_force_mle(flown, returned, [([TS], [1.0])] * 3, 0.01)
    assert abs(est.rate - ref) <= step


def test_unequal_durations_and_mixtures_match_the_brute_force_maximum():
    flown, returned = [500, 800, 300], [420, 610, 250]
    tw = [([60.0], [1.0]), ([40.0, 90.0, 150.0], [0.3, 0.5, 0.2]), ([20.0, 150.0], [0.6, 0.4])]
    est = estimate_failure_rate([SortieReturns(n, r, np.array(t), np.array(w))
                                 for n, r, (t, w) in zip(flown, returned, tw)])
    ref, step = brute_force_mle(flown, returned, tw, 0.02)
    assert est.rule == "mle" and abs(est.rate - ref) <= step
    # the score is zero there: the log-likelihood is lower on both sides
    rs = [SortieReturns(n, r, np.array(t), np.array(w)) for n, r, (t, w) in zip(flown, returned, tw)]
    assert log_likelihood(est.rate, rs) > max(log_likelihood(est.rate * 0.99, rs), log_likelihood(est.rate * 1.01, rs))


def test_simulated_binomial_returns_converge_to_the_true_rate():
    """r_j ~ Bin(n_j, exp(-lambda t_s)); 5 sorties of 3000 robots (the `failures` scenario).
    Tolerance from the binomial variance (delta method): sd(lambda_hat) = sqrt((1-p)/(N p))/t_s.
    Over 400 experiments the mean is within 4 standard errors of the mean (plus the O(1/N)
    bias, far below) and the spread within 15 % of the delta-method sd; with 100x the robots
    the error shrinks ~10x."""
    rng = np.random.default_rng(2026)
    p = math.exp(-LAM * TS)
    for n_per_sortie, reps in ((3000, 400), (300000, 100)):
        n_total = 5 * n_per_sortie
        sd = math.sqrt((1 - p) / (n_total * p)) / TS
        rates = []
        for _ in range(reps):
            r = rng.binomial(n_per_sortie, p, size=5)
            rates.append(estimate_failure_rate([SortieReturns.whole_sortie(n_per_sortie, int(x), TS) for x in r]).rate)
        rates = np.array(rates)
        assert abs(rates.mean() - LAM) < 4 * sd / math.sqrt(reps)
        assert rates.std(ddof=1) == pytest.approx(sd, rel=0.15)
        assert mle_standard_error(LAM, n_total, TS) == pytest.approx(sd, rel=1e-12)
        assert np.all(np.abs(rates - LAM) < 6 * sd)


def test_mixture_of_exposure_times_converges_when_the_distribution_is_known():
    """Robots out for different times T_i (the battery): survival Bernoulli(exp(-lambda T_i));
    the estimate with the true distribution of T converges; treating every robot as out for
    t_s is biased low by about the ratio E[T]/t_s."""
    rng = np.random.default_rng(7)
    lam = 0.004
    t_grid = np.linspace(30.0, 150.0, 25)
    w = np.exp(-((t_grid - 90.0) / 30.0) ** 2)
    w /= w.sum()
    n = 20000
    rates, naive = [], []
    for _ in range(50):
        T = rng.choice(t_grid, size=n, p=w)
        back = int(np.sum(rng.random(n) < np.exp(-lam * T)))
        rates.append(estimate_failure_rate([SortieReturns(n, back, t_grid, w)]).rate)
        naive.append(estimate_failure_rate([SortieReturns.whole_sortie(n, back, 150.0)]).rate)
    p = float(w @ np.exp(-lam * t_grid))
    dp = float(w @ (t_grid * np.exp(-lam * t_grid)))
    sd = math.sqrt(p * (1 - p) / n) / dp          # delta method for the mixture
    assert abs(np.mean(rates) - lam) < 4 * sd / math.sqrt(50)
    assert np.std(rates, ddof=1) == pytest.approx(sd, rel=0.3)
    assert np.mean(naive) < 0.75 * lam


def test_edge_rules():
    assert estimate_failure_rate([]).rate is None
    assert estimate_failure_rate([SortieReturns.whole_sortie(0, 0, TS)]).rule == "no data"
    all_back = estimate_failure_rate([SortieReturns.whole_sortie(100, 100, TS)] * 2)
    assert all_back.rate == 0.0 and all_back.rule == "all returned"
    none_back = estimate_failure_rate([SortieReturns.whole_sortie(100, 0, TS)] * 2)
    assert none_back.rule.startswith("none returned")
    assert none_back.rate == pytest.approx(-math.log(0.5 / 200) / TS, rel=1e-12)
    mixed_none = estimate_failure_rate([SortieReturns(100, 0, np.array([50.0, 150.0]), np.array([0.5, 0.5]))])
    assert math.isfinite(mixed_none.rate) and mixed_none.rate > 0.02
    with pytest.raises(ValueError, match="^returned"):
        SortieReturns.whole_sortie(10, 11, TS)
    with pytest.raises(ValueError, match="^times"):
        SortieReturns(10, 5, np.array([float("nan")]), np.array([1.0]))


def battery_raw(failure_rate, robots=400):
    return {"name": "battery-small",
            "field": {"domain": {"width": 60, "height": 40}, "cell_size": 4, "hive": {"center": [6, 20], "size": [4, 8]},
                      "rows": {"count": 3, "first_x": 24, "width": 8, "pitch": 12, "cultivars": [1, 2, 1]}},
            "swarm": {"robots": robots, "k_fly": 0.2, "sortie_duration": 60, "dt": 0.05, "failure_rate": failure_rate,
                      "battery": {"capacity": {"mean": 35, "sd": 10, "min": 10}, "drain": {"flying": 1.0, "hovering": 0.5},
                                  "return_speed": 5, "margin": 3}},
            "objective": {"metric": "f1", "sorties": 3, "targets": {"uniform": 20}, "strategy": "closed"},
            "bounds": {"x_B": [-44, 6], "y_B": [-30, 70]}}


def test_micro_returns_with_battery_estimated_through_the_macro_return_times():
    """The approximation measured: micro sorties with batteries (35 +- 10 s of a 60 s sortie)
    and failures (lambda = 1/100 s); the estimate through the macro model's return-time
    distribution is within 12 % of the true rate over 12 sorties x 400 robots (binomial sd
    ~3 %; measured 2026-12-18: 0.00961, -3.9 %, so the approximation's bias is a few %), the
    one that assumes T = t_s is biased low by ~40 % (measured 0.00621)."""
    from hive_supervisor.strategy import SortieRecord
    from swarm_sim.micro import MicroModel

    lam = 0.01
    sc = scenario_from_mapping(battery_raw(lam))
    params = SortieParams(3.0, 4.0, [0.5, 0.5, 0.5], -20.0, 20.0, 3)
    micro = MicroModel.from_scenario(sc, wind=(0.0, 0.0), backend="numpy")
    est = FailureEstimator(sc)
    recs = []
    for j in range(1, 13):
        r = micro.simulate(params, sc.swarm.robots, seed=5, sortie_index=j)
        recs.append(SortieRecord(index=j, params=params, uploaded_visits=r.visits,
                                 robots_flown=r.n_robots, robots_returned=r.n_robots - r.n_failed))
    fe = est.estimate(recs)
    naive = estimate_failure_rate([SortieReturns.whole_sortie(r.robots_flown, r.robots_returned, 60.0) for r in recs])
    print(f"battery: lambda_hat {fe.rate:.5f} (se {fe.standard_error:.5f}), T = t_s {naive.rate:.5f}, true {lam}")
    assert fe.rate == pytest.approx(lam, rel=0.12)
    assert naive.rate < 0.75 * lam
    times, weights = est.returns_of(recs[0]).times, est.returns_of(recs[0]).weights
    assert weights.sum() == pytest.approx(1.0) and times.max() <= 60.0 + 1e-9


def test_closed_loop_with_the_estimate_resumes_from_its_journal(tmp_path):
    """The estimate rests on the journaled uploads' robots_landed: a run cut after every journal
    line and resumed ends with the uninterrupted run's records (plans, returns, estimates)."""
    import json
    import os

    import yaml

    from hive_supervisor.journal import JOURNAL_NAME
    from hive_supervisor.planning import build_strategy
    from pollinate.inprocess import run_closed_loop_in_process
    from test_journal import comparable

    raw = yaml.safe_load(open(os.path.join(os.path.dirname(__file__), "data", "ros_small.yaml")))
    raw["swarm"]["failure_rate"] = 0.02
    sc = scenario_from_mapping(raw)
    make = lambda: build_strategy(sc, strategy="closed", budget=8, seed=2, estimate_failures=True)  # noqa: E731
    ref_dir = tmp_path / "ref"
    ref = comparable(run_closed_loop_in_process(sc, make(), seed=2, shard_count=2, journal_dir=str(ref_dir)))
    assert ref["sorties"][1]["failure_estimate"]["rule"] == "mle"
    assert ref["final_failure_estimate"]["flown"] == 600
    lines = (ref_dir / JOURNAL_NAME).read_bytes().split(b"\n")[:-1]
    ups = [json.loads(x) for x in lines if json.loads(x)["type"] == "upload"]
    assert all(0 < u["robots_landed"] < u["robots_flown"] for u in ups)
    for k in range(1, len(lines)):
        out = tmp_path / f"cut{k}"
        out.mkdir()
        (out / JOURNAL_NAME).write_bytes(b"\n".join(lines[:k]) + b"\n")
        rec = run_closed_loop_in_process(sc, make(), seed=2, shard_count=2, journal_dir=str(out))
        assert comparable(rec) == ref, f"cut after line {k}"
