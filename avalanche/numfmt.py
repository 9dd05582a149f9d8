"""Printing a value with its error: the error to two significant digits, the value to the same place."""
from __future__ import annotations

import math

__all__ = ["fmt_pm"]


def fmt_pm(value, error, digits: int = 2) -> str:
    """``value ± error`` with ``error`` rounded to ``digits`` significant digits and ``value`` to the same
    decimal place: ``fmt_pm(0.01283, 5.4498e-05) == "0.012830 ± 0.000054"``.

    Values outside [1e-3, 1e5) share a power of ten: ``(1.2830 ± 0.0054)e-07``.  Without a finite,
    positive error the value alone is printed to four significant digits.
    """
    value = float(value)
    if not math.isfinite(value):
        return f"{value}"
    if error is None or not math.isfinite(float(error)) or float(error) <= 0:
        return f"{value:.4g}"
    error = float(error)
    place = digits - 1 - math.floor(math.log10(error))  # decimals that show `digits` digits of the error
    error = round(error, place)
    place = digits - 1 - math.floor(math.log10(error))  # rounding may carry (9.96e-3 -> 0.010)
    value, error = round(value, place), round(error, place)
    scale = math.floor(math.log10(abs(value))) if value else math.floor(math.log10(error))
    if -3 <= scale < 5:
        d = max(place, 0)
        return f"{value:.{d}f} ± {error:.{d}f}"
    d = max(place + scale, 0)
    return f"({value / 10**scale:.{d}f} ± {error / 10**scale:.{d}f})e{scale:+03d}"
