"""Confidence intervals for the studies' rates and means (95 % unless told).

* `wilson_interval`: a success rate's interval, the Wilson score interval (Wilson 1927, "Probable
  inference, the law of succession, and statistical inference", JASA 22, 209-212; recommended
  over the Wald interval by Agresti and Coull 1998, "Approximate is better than 'exact' for
  interval estimation of binomial proportions", The American Statistician 52, 119-126, and by
  Newcombe 1998, "Two-sided confidence intervals for the single proportion: comparison of seven
  methods", Statistics in Medicine 17, 857-872, whose method 3 it is). Unlike the Wald interval
  it stays inside [0, 1] and is not of zero width at 0 or n successes.
* `t_interval`: a mean's interval from the Student t distribution, ``mean +- t s / sqrt(n)``
  (for means over seeds, where n is small, and over runs).
* `bootstrap_interval`: the percentile bootstrap of any statistic (Efron and Tibshirani 1993,
  "An Introduction to the Bootstrap", ch. 13), seeded.

Pure Python and numpy (the t quantile by bisection of the t distribution function, computed with
the regularized incomplete beta function's continued fraction, Press et al., "Numerical
Recipes", 3rd ed., section 6.4), so no statistics package is needed.
"""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import Callable, Sequence

import numpy as np

CONFIDENCE = 0.95


def _check_confidence(confidence: float) -> None:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie strictly between 0 and 1, got {confidence}")


def normal_quantile(p: float) -> float:
    """The standard normal distribution's ``p`` quantile (1.959964 for 0.975)."""
    return NormalDist().inv_cdf(p)


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``successes / n``:

        (p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n),

    z the normal ``(1 + confidence) / 2`` quantile: the p whose score test does not reject at that
    level. (NaN, NaN) when ``n`` is 0.

    Raises:
        ValueError: for a count outside 0..n or a confidence outside (0, 1).
    """
    _check_confidence(confidence)
    if isinstance(successes, bool) or isinstance(n, bool) or int(successes) != successes or int(n) != n:
        raise ValueError(f"successes and n must be integers, got {successes!r} and {n!r}")
    successes, n = int(successes), int(n)
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return float("nan"), float("nan")
    z = normal_quantile(0.5 + confidence / 2)
    p = successes / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    low, high = (centre - half) / scale, (centre + half) / scale
    # at 0 or n successes one end is exactly 0 or 1; rounding must not put it a hair outside
    return (0.0 if successes == 0 else max(0.0, low)), (1.0 if successes == n else min(1.0, high))


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz; Numerical Recipes 6.4)."""
    tiny, eps = 1e-300, 1e-15
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def regularized_beta(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularized incomplete beta function, for x in [0, 1]."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """The Student t distribution function with ``df`` degrees of freedom."""
    if not df > 0:
        raise ValueError(f"df must be positive, got {df}")
    tail = 0.5 * regularized_beta(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """The Student t distribution's ``p`` quantile (2.776 for 0.975 and 4 degrees of freedom), by
    bisection of `t_cdf` to 1e-12."""
    if not 0 < p < 1:
        raise ValueError(f"p must lie strictly between 0 and 1, got {p}")
    if p < 0.5:
        return -t_quantile(1 - p, df)
    low, high = 0.0, 1.0
    while t_cdf(high, df) < p:
        high *= 2.0
    while high - low > 1e-12 * max(1.0, high):
        mid = 0.5 * (low + high)
        if t_cdf(mid, df) < p:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def t_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """``mean +- t_{n-1} s / sqrt(n)`` of the finite ``values`` (s the sample standard deviation):
    the mean's interval under normal errors. (NaN, NaN) with fewer than two finite values; the
    mean twice when they are all equal."""
    _check_confidence(confidence)
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 2:
        return float("nan"), float("nan")
    mean = float(a.mean())
    half = t_quantile(0.5 + confidence / 2, a.size - 1) * float(a.std(ddof=1)) / math.sqrt(a.size)
    return mean - half, mean + half


def bootstrap_interval(values: Sequence[float], statistic: Callable[[np.ndarray], float] = np.mean, *,
                       confidence: float = CONFIDENCE, resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """The percentile bootstrap interval of ``statistic`` over the finite ``values``: the
    ``(1 -+ confidence) / 2`` quantiles of the statistic over ``resamples`` resamples with
    replacement, drawn from ``numpy.random.default_rng(seed)``. (NaN, NaN) with no finite value."""
    _check_confidence(confidence)
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    stats = np.array([statistic(a[rng.integers(0, a.size, a.size)]) for _ in range(int(resamples))])
    alpha = (1 - confidence) / 2
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1 - alpha))


def clipped(interval: tuple[float, float], low: float = 0.0, high: float = 1.0) -> tuple[float, float]:
    """An interval cut to ``[low, high]`` (a t interval of rates near 100 % can pass 1)."""
    a, b = interval
    return (max(low, a) if math.isfinite(a) else a), (min(high, b) if math.isfinite(b) else b)
