"""Confidence intervals against textbook values and against their definitions."""

import math

import numpy as np
import pytest

from qlmujoco.intervals import bootstrap_interval, clipped, t_cdf, t_interval, t_quantile, wilson_interval

NEWCOMBE_1998 = [  # Newcombe 1998, Statistics in Medicine 17, Table II, method 3 (score interval, no correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
]


@pytest.mark.parametrize("successes, n, low, high", NEWCOMBE_1998)
def test_wilson_matches_newcombes_worked_examples(successes, n, low, high):
    got = wilson_interval(successes, n)
    assert got == pytest.approx((low, high), abs=5e-5)


def _score_bound(successes, n, z, upper):
    """The p where the score statistic (p_hat - p) / sqrt(p (1 - p) / n) equals -+z, by bisection:
    the Wilson interval's definition, solved without its closed form."""
    p_hat = successes / n
    lo, hi = (p_hat, 1.0) if upper else (0.0, p_hat)
    for _ in range(200):
        mid = (lo + hi) / 2
        score = (p_hat - mid) / math.sqrt(mid * (1 - mid) / n)
        if upper:
            lo, hi = (mid, hi) if score > -z else (lo, mid)
        else:
            lo, hi = (lo, mid) if score < z else (mid, hi)
    return (lo + hi) / 2


@pytest.mark.parametrize("successes, n", [(94, 100), (99, 100), (50, 100), (3, 10), (997, 1000), (1, 1)])
def test_wilson_is_the_score_tests_acceptance_region(successes, n):
    for confidence, z in ((0.95, 1.959963984540054), (0.90, 1.6448536269514722)):
        low, high = wilson_interval(successes, n, confidence)
        expect_low = 0.0 if successes == 0 else _score_bound(successes, n, z, upper=False)
        expect_high = 1.0 if successes == n else _score_bound(successes, n, z, upper=True)
        assert (low, high) == pytest.approx((expect_low, expect_high), abs=1e-9)


def test_wilson_edges_and_bad_input():
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(10, 10)[0] < 1.0 and wilson_interval(0, 10)[1] > 0.0  # not of zero width
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    # the interval near 95 % at 100 runs is about 9 points wide (the "2 to 3" is its half near 99 %)
    low, high = wilson_interval(95, 100)
    assert 0.88 < low < 0.89 and 0.978 < high < 0.979
    for bad in ((11, 10), (-1, 10), (1.5, 10), (True, 10)):
        with pytest.raises(ValueError):
            wilson_interval(*bad)
    with pytest.raises(ValueError):
        wilson_interval(1, 2, confidence=1.0)


@pytest.mark.parametrize("df, p, value", [  # Student t table (e.g. Montgomery and Runger, Table V)
    (1, 0.975, 12.706), (2, 0.975, 4.303), (4, 0.975, 2.776), (9, 0.975, 2.262), (30, 0.975, 2.042),
    (4, 0.95, 2.132), (120, 0.975, 1.980)])
def test_t_quantiles_match_the_table(df, p, value):
    assert t_quantile(p, df) == pytest.approx(value, abs=5e-4)
    assert t_quantile(1 - p, df) == pytest.approx(-value, abs=5e-4)


def test_t_cdf_against_closed_forms():
    # df = 1 is the Cauchy distribution, df = 2 has F(t) = 1/2 + t / (2 sqrt(2 + t^2))
    for t in (-3.0, -0.5, 0.0, 0.7, 4.0):
        assert t_cdf(t, 1) == pytest.approx(0.5 + math.atan(t) / math.pi, abs=1e-12)
        assert t_cdf(t, 2) == pytest.approx(0.5 + t / (2 * math.sqrt(2 + t * t)), abs=1e-12)


def test_t_interval_by_hand():
    values = [0.90, 1.00, 0.95, 0.97, 0.93]
    mean, s = np.mean(values), np.std(values, ddof=1)
    low, high = t_interval(values)
    assert (low + high) / 2 == pytest.approx(mean)
    assert (high - low) / 2 == pytest.approx(2.7764451051977987 * s / math.sqrt(5), rel=1e-9)
    assert t_interval([1.0, 1.0, 1.0]) == (1.0, 1.0)
    assert all(math.isnan(v) for v in t_interval([1.0, float("nan")]))  # one finite value: no interval
    assert clipped(t_interval([0.9, 1.0, 1.0]))[1] == 1.0


def test_bootstrap_is_seeded_and_covers_the_mean():
    rng = np.random.default_rng(4)
    values = rng.normal(10.0, 2.0, 200)
    a = bootstrap_interval(values, seed=1, resamples=2000)
    assert a == bootstrap_interval(values, seed=1, resamples=2000)
    assert a != bootstrap_interval(values, seed=2, resamples=2000)
    low, high = a
    assert low < values.mean() < high
    # about the t interval's width for a large normal sample
    t_low, t_high = t_interval(values)
    assert (high - low) == pytest.approx(t_high - t_low, rel=0.15)
