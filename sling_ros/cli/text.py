"""Numbers for people: times with hours, values with SI prefixes and units."""
from __future__ import annotations

import math


def fmt_time(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):  # None: a JSON summary's NaN
        return "—"
    digits = 2 if abs(seconds) < 100 else 1  # a tabletop phase lasts seconds
    return f"{seconds:,.{digits}f} s" + (f" ({seconds / 3600:.2f} h)" if seconds >= 3600 else "")


def fmt_si(value: float | None, unit: str) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, "")):
        if abs(value) >= scale:
            return f"{value / scale:,.4g} {prefix}{unit}"
    return f"{value:.4g} {unit}"
