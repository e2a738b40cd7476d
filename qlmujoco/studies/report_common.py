"""What REPORT.md's sections share (`qlmujoco.studies.report` and its ``report_*.py`` section
modules): number formatting and the nulls of a summary on disk read back as NaN."""

from __future__ import annotations

import math


def fmt(x, digits=2) -> str:
    """``x`` with ``digits`` decimals; "-" for None, NaN or an infinity."""
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def nulls_as_nan(value):
    """``value`` with every null (None) inside it a NaN: `qlmujoco.report.write_json` writes NaN
    and inf as null, and the tables' formatters take NaN for "no value"."""
    if value is None:
        return math.nan
    if isinstance(value, dict):
        return {k: nulls_as_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [nulls_as_nan(v) for v in value]
    return value

