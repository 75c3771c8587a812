"""The minimum-time schedule over a mission's phase parameters (`sling optimize`).

The search spans families of schedules: each scenario of Table 1 over its hub
rates (the initial spin's rate, for C the rate the deployment accelerates to),
scenario A's angle profile (the ramp's start beta, the deployment angle) and, at
unlimited power, the damped law's tension margin. The planner times every point
of each family's grid: it is cheap, and a run takes as long as its plan to within
0.2 % for every scenario. The closed-loop run then checks a family's points
fastest-planned first (`study.run_one`, run on for one libration period after the
mission so that a libration it leaves behind counts): a point passes if its run
completes and, under a tension limit, its peak tension stays within it. A
family's best is its first point that passes; along a one-key family, bisection
between it and the faster-planned neighbour that failed moves it to the edge.
"""
from __future__ import annotations

import itertools
import math
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from scipy.optimize import minimize

from . import laws
from .config import check_simulated, mission_from_dict
from .errors import ConfigError, InfeasibleError
from .planner import plan
from .study import run_one
from .vocabulary import DEPLOY_DAMPED, DEPLOY_MEASURED, DEPLOY_SCHEDULED

RATES = 12  # hub rates per family, from RATE_LOW * final_rate to final_rate
RATE_LOW = 0.1
C_FRACTIONS = (0.1, 0.3, 0.6)  # scenario C: deploy_end_rate this far from start to final
BETAS = tuple(float(b) for b in np.round(np.linspace(0.0, 0.9, 10), 3))
ANGLES = tuple(float(a) for a in np.linspace(0.3, 0.5 * math.pi, 10))
MARGINS = tuple(float(m) for m in np.round(np.linspace(0.01, 0.25, 13), 3))
BISECTIONS = 6
POLISH_PLANS = 40  # a grid family's best point, moved by Nelder-Mead on its planned time


@dataclass(frozen=True)
class Family:
    """Schedules that differ in `key` alone (None: a grid over several keys)."""

    name: str
    fixed: Mapping[str, Any]
    key: str | None
    points: tuple[Mapping[str, Any], ...]


@dataclass
class Point:
    """One schedule: its keys, its planned time and, once run, its check."""

    family: str
    changes: dict
    planned_s: float
    run: dict | None = None  # study.run_one's row
    passed: bool = False
    why: str | None = None  # why it did not pass

    def as_dict(self) -> dict:
        r = self.run or {}
        return {"family": self.family, "changes": self.changes, "planned_s": self.planned_s,
                "mission_time_s": r.get("mission_time_s"),
                "peak_tension_N": r.get("peak_tension_N"), "passed": self.passed,
                "why": self.why}


@dataclass
class Search:
    """What `optimize` found: each family's best, every point checked, the points the
    planner refused (counted by family), the mission as given."""

    tension_limit: float | None
    given: Point
    best: dict[str, Point | None] = field(default_factory=dict)
    checked: list[Point] = field(default_factory=list)
    refused: dict[str, int] = field(default_factory=dict)

    @property
    def fastest(self) -> Point | None:
        found = [p for p in self.best.values() if p]
        return min(found, key=lambda p: p.run["mission_time_s"]) if found else None


def families(base: Mapping[str, Any]) -> list[Family]:
    """The schedules searched for the mission `base` (a mission file's keys)."""
    ms = mission_from_dict(base)
    wf = ms.final_rate
    rates = tuple(float(w) for w in np.linspace(RATE_LOW, 1.0, RATES)[:-1] * wf)
    out = []

    def family(name, fixed, key, points):
        out.append(Family(name, fixed, key, tuple(points)))

    if ms.unlimited_power:
        flat = {"scenario": "A", "deploy_start_rate": wf, "deploy_end_rate": wf,
                "deploy_law": DEPLOY_MEASURED}
        family("A, angle ramp", {**flat, "deploy_angle": ms.deploy_angle}, "beta",
               ({"beta": b} for b in BETAS))
        family("A, deployment angle", {**flat, "beta": 0.0}, "deploy_angle",
               ({"deploy_angle": a} for a in ANGLES))
        family("A, damped", {**flat, "beta": 0.0, "deploy_law": DEPLOY_DAMPED},
               "damping_tension_margin", ({"damping_tension_margin": m} for m in MARGINS))
        laws = (DEPLOY_MEASURED,)
    else:
        family("A", {"scenario": "A", "deploy_start_rate": wf, "deploy_end_rate": wf}, "deploy_law",
               ({"deploy_law": law} for law in (DEPLOY_MEASURED, DEPLOY_SCHEDULED)))
        laws = (DEPLOY_MEASURED, DEPLOY_SCHEDULED)
    zero = {"beta": 0.0} if ms.unlimited_power else {}
    for law in laws:  # (deploy_end_rate null: B's is its start rate)
        family(f"B, {law}" if len(laws) > 1 else "B",
               {"scenario": "B", "deploy_law": law, "deploy_end_rate": None, **zero},
               "deploy_start_rate", ({"deploy_start_rate": w} for w in rates))
    control_ii = {"deploy_law": DEPLOY_MEASURED if ms.unlimited_power else DEPLOY_SCHEDULED, **zero}
    family("C", {"scenario": "C", **control_ii}, None,
           ({"deploy_start_rate": w, "deploy_end_rate": w + f * (wf - w)}
            for w in rates for f in C_FRACTIONS))
    family("D", {"scenario": "D", **control_ii, "deploy_end_rate": wf}, "deploy_start_rate",
           ({"deploy_start_rate": w} for w in rates))
    return out


def planned(base: Mapping[str, Any], changes: Mapping[str, Any]) -> float | None:
    """The planned mission time (s) of `base` with `changes`; None if refused."""
    try:
        return plan(mission_from_dict({**base, **changes})).mission_time
    except (ConfigError, InfeasibleError):
        return None


def libration_period(base: Mapping[str, Any]) -> float:
    """The tether's libration period (s) at the final state (Mission.libration_period)."""
    return mission_from_dict(base).libration_period


def energy_bound(base: Mapping[str, Any]) -> float:
    """The time (s) no schedule at constant power can beat: the final kinetic energy of
    the deployed sling, rigid (Eq. 45 at phi = 0), over the power (0 at unlimited power)."""
    ms = mission_from_dict(base)
    inertia = laws.system_inertia(ms.hub_inertia, ms.payload_mass, ms.hub_radius,
                                  ms.final_length, 0.0)
    return 0.5 * inertia * ms.final_rate ** 2 / ms.power_limit


def optimize(base: Mapping[str, Any], tension_limit: float | None = None,
             checked: Callable[[Point], None] | None = None,
             executor: Executor | None = None) -> Search:
    """The fastest schedule of each family for the mission `base`, checked in the
    closed loop; `checked` is called after each run. The plans of a family's grid go
    to `executor` (a process pool: constant-power Control II is about 1 s each).

    Raises
    ------
    ConfigError
        The mission is invalid, declares a rig's command_delay, or the tension limit is not
        above the nominal tension.
    """
    ms = mission_from_dict(base)
    check_simulated(ms)  # (the closed-loop check is a simulation)
    nominal = ms.payload_mass * ms.final_rate ** 2 * (ms.final_length + ms.hub_radius)
    if tension_limit is not None and not (math.isfinite(tension_limit)
                                          and tension_limit > nominal):
        raise ConfigError(f"--tension-limit {tension_limit:g}: every schedule ends at the nominal "
                          f"tension m w_f^2 (L_f + r) = {nominal:.6g} N; give a finite limit "
                          "above it")
    extend = libration_period(base)

    def check(p: Point) -> Point:
        p.run = run_one(base, p.changes, extend)
        peak = p.run["peak_tension_N"]
        if not p.run["completed"]:
            p.why = f"{p.run['failure']}: {p.run['reason']}"
        elif tension_limit is not None and not peak <= tension_limit:
            p.why = (f"peak tension {peak:.6g} N over the mission and one libration period "
                     f"after it > the limit {tension_limit:.6g} N")
        p.passed = p.why is None
        search.checked.append(p)
        if checked:
            checked(p)
        return p

    given_time = planned(base, {})
    search = Search(tension_limit, Point("as given", {}, math.nan if given_time is None
                                                   else given_time))
    check(search.given)
    for fam in families(base):
        grid = [{**fam.fixed, **keys} for keys in fam.points]
        times = (executor.map if executor else map)(planned, itertools.repeat(dict(base)), grid)
        points = [Point(fam.name, changes, t) for changes, t in zip(grid, times) if t is not None]
        if len(points) < len(grid):
            search.refused[fam.name] = len(grid) - len(points)
        best = next((p for p in sorted(points, key=lambda p: p.planned_s) if check(p).passed),
                    None)
        if best and fam.key and isinstance(best.changes[fam.key], float):
            best = refine(base, fam, points, best, check)
        elif best and fam.key is None:
            best = polish(base, fam, best, check)
        search.best[fam.name] = best
    return search


def refine(base, fam: Family, points: list[Point], best: Point, check) -> Point:
    """Bisect `fam.key` from `best` toward a grid neighbour that planned faster and
    failed its check (or, failing that, one the planner refused), keeping the side
    that passes."""
    values = [keys[fam.key] for keys in fam.points]
    i = values.index(best.changes[fam.key])
    by_value = {p.changes[fam.key]: p for p in points}
    toward = [(by_value[values[j]].planned_s if values[j] in by_value else math.inf, j)
              for j in (i - 1, i + 1) if 0 <= j < len(values)
              and (values[j] not in by_value or (not by_value[values[j]].passed and
                                                 by_value[values[j]].planned_s < best.planned_s))]
    if not toward:
        return best
    good, bad = best.changes[fam.key], values[min(toward)[1]]
    for _ in range(BISECTIONS):
        mid = 0.5 * (good + bad)
        changes = {**best.changes, fam.key: mid}
        t = planned(base, changes)
        trial = Point(fam.name, changes, t) if t is not None and t < best.planned_s else None
        if trial and check(trial).passed:
            best, good = trial, mid
        else:
            bad = mid
    return best


def polish(base, fam: Family, best: Point, check) -> Point:
    """Move a grid family's best point down its planned time (Nelder-Mead over the
    keys its grid varies, POLISH_PLANS plans at most) and keep it if its run passes."""
    keys = list(fam.points[0])
    x0 = np.array([best.changes[k] for k in keys])

    def time_of(x):
        t = planned(base, {**best.changes, **dict(zip(keys, map(float, x)))})
        return math.inf if t is None else t
    found = minimize(time_of, x0, method="Nelder-Mead",
                     options={"maxfev": POLISH_PLANS, "initial_simplex": [
                         x0, *(x0 + np.eye(len(x0))[i] * 0.05 * x0[i] for i in range(len(x0)))]})
    if not found.fun < best.planned_s:
        return best
    trial = Point(fam.name, {**best.changes, **dict(zip(keys, map(float, found.x)))},
                  float(found.fun))
    return trial if check(trial).passed else best
