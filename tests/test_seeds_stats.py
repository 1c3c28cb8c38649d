"""compare.stats: the interquartile mean, its stratified bootstrap and the probability of
improvement, against direct computation (lower AoI is better)."""

from __future__ import annotations

import numpy as np
import pytest

from compare.stats import (
    iqm,
    iqm_interval,
    loglog_fit,
    mean_interval,
    probability_of_improvement,
)


def test_iqm_is_the_mean_of_the_middle_half():
    # 8 values: the 2 lowest and the 2 highest are trimmed
    x = np.array([100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0])
    assert iqm(x) == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))
    # over a (runs, tasks) matrix it trims the pooled scores, as rliable's aggregate_iqm
    m = np.arange(12.0).reshape(4, 3)
    assert iqm(m) == pytest.approx(np.mean(np.arange(3.0, 9.0)))


def test_interval_brackets_the_estimate_and_shrinks_with_runs():
    rng = np.random.default_rng(1)
    few = iqm_interval(rng.normal(5.0, 1.0, size=5))
    many = iqm_interval(rng.normal(5.0, 1.0, size=200))
    for ci in (few, many):
        assert ci.low <= ci.value <= ci.high
    assert many.high - many.low < 0.5 * (few.high - few.low)
    assert abs(many.value - 5.0) < 0.3


def test_bootstrap_is_stratified_by_task():
    # Constant within each task but different between tasks: resampling runs within a task
    # changes nothing, so the stratified interval is a point; a pooled bootstrap would not be.
    m = np.column_stack([np.full(6, 2.0), np.full(6, 9.0)])
    ci = mean_interval(m)
    assert ci.value == ci.low == ci.high == pytest.approx(5.5)
    # one varying task: only its spread enters
    m2 = np.column_stack([np.array([1.0, 2, 3, 4, 5, 6]), np.full(6, 9.0)])
    ci2 = mean_interval(m2)
    assert ci2.low < ci2.value < ci2.high
    assert ci2.high - ci2.low < 3.5 / 2 * 2  # at most the task's own mean's range / 2 tasks


def test_probability_of_improvement_counts_pairs_and_ties():
    a = np.array([1.0, 2.0, 3.0])
    b = np.array([2.0, 4.0])
    # pairs (a < b): 1<2, 1<4, 2<4, 3<4 -> 4; ties: 2=2 -> 1 (half); of 6 pairs
    assert probability_of_improvement(a, b).value == pytest.approx(4.5 / 6)
    assert probability_of_improvement(b, a).value == pytest.approx(1.5 / 6)
    # every run of a below every run of b: 1 with a point interval
    sure = probability_of_improvement(np.array([1.0, 1.1]), np.array([5.0, 6.0, 7.0]))
    assert sure.value == sure.low == sure.high == 1.0
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(np.ones((3, 2)), np.ones((3, 1)))


def test_a_single_run_is_held_fixed():
    # one run of b (a method run with one seed): only a's runs are resampled
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.5])
    p = probability_of_improvement(a, b)
    assert p.value == pytest.approx(0.5)
    assert 0.0 <= p.low < 0.5 < p.high <= 1.0
    assert iqm_interval(b).low == iqm_interval(b).high == 2.5


def test_bootstrap_is_reproducible():
    x = np.random.default_rng(3).normal(size=7)
    assert iqm_interval(x, seed=4) == iqm_interval(x, seed=4)


def test_loglog_fit_against_the_closed_form():
    x = np.array([2.0, 4.0, 8.0, 16.0, 32.0])
    exact = loglog_fit(x, 3.0 * x ** -0.5)
    assert exact.slope == pytest.approx(-0.5) and exact.intercept == pytest.approx(np.log(3.0))
    assert exact.r2 == pytest.approx(1.0) and exact.slope_ci95 == pytest.approx(0.0, abs=1e-12)
    y = x ** -0.5 * np.exp(np.array([0.1, -0.05, 0.02, -0.1, 0.04]))
    fit = loglog_fit(x, y)
    lx, ly = np.log(x), np.log(y)
    slope = np.sum((lx - lx.mean()) * (ly - ly.mean())) / np.sum((lx - lx.mean()) ** 2)
    residual = ly - ly.mean() - slope * (lx - lx.mean())
    stderr = np.sqrt(np.sum(residual ** 2) / 3 / np.sum((lx - lx.mean()) ** 2))
    assert fit.slope == pytest.approx(slope)
    assert fit.slope_ci95 == pytest.approx(3.182446305284263 * stderr)  # t(0.975, 3)
    assert fit.points == 5 and np.isnan(loglog_fit(x[:2], y[:2]).slope_ci95)

