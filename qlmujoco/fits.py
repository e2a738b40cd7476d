"""Ordinary least squares with Student-t confidence intervals, for the energy study's cost models.

`fit_linear` solves ``y = X beta + e`` by least squares (`numpy.linalg.lstsq`) and gives each
coefficient's standard error from the residual variance ``s^2 = RSS / (n - p)`` and
``cov = s^2 (X^T X)^-1``, and its ``1 - alpha`` interval ``beta +- t_{1-alpha/2, n-p} se``.

`t_quantile` (and `t_cdf`) are `qlmujoco.intervals`' Student-t distribution, the one the package's
every interval uses: the regularized incomplete beta function's continued fraction, inverted by
bisection (scipy would give the same with one call; it is not otherwise a dependency).

References: Draper and Smith (1998), "Applied Regression Analysis", 3rd ed., ch. 2-3 (OLS and
its intervals); Abramowitz and Stegun (1964), 26.7 (the t distribution).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .intervals import t_cdf, t_quantile  # noqa: F401 (t_cdf: part of this module's API)


def fit_linear(columns: dict[str, Sequence[float]], y: Sequence[float], intercept: str = "c",
               level: float = 0.95) -> dict:
    """Least-squares fit of ``y`` on the named ``columns`` plus a constant named ``intercept``.

    Returns:
        ``{"n", "dof", "r2", "rmse", "coef": {name: {"value", "se", "low", "high"}}}``, intervals at
        ``level``. With fewer than p + 1 points, or collinear columns (a rank-deficient design),
        every value is NaN and ``"note"`` says why.
    """
    names = list(columns) + [intercept]
    y = np.asarray(y, dtype=float)
    x = np.column_stack([np.asarray(columns[k], dtype=float) for k in columns] + [np.ones(len(y))])
    n, p = x.shape
    nan = {k: {"value": math.nan, "se": math.nan, "low": math.nan, "high": math.nan} for k in names}
    if n <= p:
        return {"n": n, "dof": n - p, "r2": math.nan, "rmse": math.nan, "coef": nan,
                "note": f"{n} points for {p} coefficients"}
    if np.linalg.matrix_rank(x) < p:
        return {"n": n, "dof": n - p, "r2": math.nan, "rmse": math.nan, "coef": nan,
                "note": "collinear regressors (e.g. turns a fixed function of length in these runs)"}
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ beta
    rss = float(resid @ resid)
    dof = n - p
    s2 = rss / dof
    cov = s2 * np.linalg.inv(x.T @ x)
    se = np.sqrt(np.diag(cov))
    t = t_quantile(0.5 + level / 2, dof)
    tss = float(((y - y.mean()) ** 2).sum())
    coef = {k: {"value": float(b), "se": float(e), "low": float(b - t * e), "high": float(b + t * e)}
            for k, b, e in zip(names, beta, se)}
    return {"n": n, "dof": dof, "r2": 1 - rss / tss if tss > 0 else math.nan, "rmse": math.sqrt(rss / n),
            "coef": coef}


def pearson(a: Sequence[float], b: Sequence[float]) -> float:
    """Pearson correlation of ``a`` and ``b``; NaN when either is constant or has < 2 values."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or a.std() == 0 or b.std() == 0:
        return math.nan
    return float(np.corrcoef(a, b)[0, 1])


def fit_power_law(x: Sequence[float], y: Sequence[float], level: float = 0.95) -> dict:
    """Growth exponent of ``y = c * x**b``: least squares of ``log y`` on ``log x`` (`fit_linear`).

    Returns ``{"exponent": {"value", "low", "high"}, "factor": c, "r2", "n", "note"?}``; points
    with a non-positive or non-finite x or y are left out (``n`` counts those used).
    """
    return _growth(np.log, x, y, level, "exponent")


def fit_exponential(x: Sequence[float], y: Sequence[float], level: float = 0.95) -> dict:
    """Growth of ``y = c * g**x``: least squares of ``log y`` on ``x``. Returns
    ``{"per_unit": {"value", "low", "high"}, ...}`` with ``per_unit`` the factor g per unit of x
    (interval mapped through exp), the rest as `fit_power_law`."""
    return _growth(lambda v: v, x, y, level, "per_unit")


def _growth(transform, x, y, level: float, name: str) -> dict:
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y) & (y > 0) & (x > 0)
    fit = fit_linear({"b": transform(x[keep])}, np.log(y[keep]), level=level)
    b, c = fit["coef"]["b"], fit["coef"]["c"]
    slope = {k: b[k] for k in ("value", "low", "high")}
    if name == "per_unit":
        slope = {k: math.exp(v) if math.isfinite(v) else math.nan for k, v in slope.items()}
    out = {name: slope, "factor": math.exp(c["value"]) if math.isfinite(c["value"]) else math.nan,
           "r2": fit["r2"], "n": fit["n"]}
    if "note" in fit:
        out["note"] = fit["note"]
    return out
