"""The time grid shared by every run: sample times on the nanosecond grid of ROS
stamps, so that a ROS run and the offline run evaluate the laws at the very same
instants. No other core module is needed here."""
from __future__ import annotations

import math


def nanoseconds(t: float) -> int:
    """Time `t` (s) as the integer nanoseconds of a ROS stamp (rounded to nearest)."""
    return round(t * 1e9)


def on_grid(t: float) -> float:
    """Time `t` (s) rounded to the nanosecond grid, as a reported time: a phase
    start of -2.7e-10 s (subtraction noise) is 0.0, 210000.00000000006 is 210000.0.
    NaN and infinity stay as they are."""
    return nanoseconds(t) / 1e9 + 0.0 if math.isfinite(t) else t


def sample_time(t0: float, k: int, dt: float) -> float:
    """Time (s) of control step `k` of a run that starts at `t0` with period `dt` (s),
    rounded to the nanosecond grid."""
    return nanoseconds(t0 + k * dt) / 1e9


def run_time_limit(mission_time: float, dt: float) -> float:
    """How long (s) a run may go on without completing before it is stopped: three
    times the planned mission time, plus 100 control periods."""
    return 3.0 * mission_time + 100.0 * dt
