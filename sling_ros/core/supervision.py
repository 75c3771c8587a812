"""Supervision from the measured state alone, independent of the controller:
the mission phase, filtered tension limits with a latched trip, and the
mission's ledger and summary. The supervisor node is a thin adapter over this.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import Mission
from .model import PlantParams, SlingState, kinetic_energy
from .planner import Plan, plan
from .scenarios import COMPLETE, LENGTH_TOL, RATE_TOL, initial_conditions
from .simulate import nanoseconds, summarize


def mission_clock_offset(ms: Mission, start_ns: int) -> float:
    """Plant stamp minus mission time (s). The state the first command answers is the
    mission's initial time: 0 s offset for the simulator, whose clock is mission time;
    the clock's own origin for motor drivers (e.g. the epoch)."""
    return (start_ns - nanoseconds(initial_conditions(ms).time)) / 1e9


class PhaseTracker:
    """Infers the mission phase from measured hub rate and tether length, with the
    end conditions the schedule uses (so both agree on the same samples)."""

    def __init__(self, ms: Mission):
        self.mission = ms
        self.phase = "initial_spin"
        self.transitions: list[tuple[str, float]] = []

    def update(self, t: float, s: SlingState) -> str:
        ms = self.mission
        if not self.transitions:
            self.transitions.append((self.phase, t))
        while True:
            nxt = self._next(s, ms)
            if nxt is None:
                return self.phase
            self.phase = nxt
            self.transitions.append((nxt, t))

    def _next(self, s: SlingState, ms: Mission) -> str | None:
        deployed = s.length >= ms.final_length * (1.0 - LENGTH_TOL)
        if self.phase == "initial_spin" and s.theta_dot >= ms.deploy_start_rate * (1 - RATE_TOL):
            return "deployment"
        if self.phase == "deployment" and deployed:
            return "final_spin" if ms.has_final_spin else COMPLETE
        if self.phase == "final_spin" and s.theta_dot >= ms.final_rate * (1 - RATE_TOL):
            return COMPLETE
        return None


@dataclass
class TensionLimits:
    warn: float = math.inf  # N
    trip: float = math.inf  # N
    filter_time: float = 0.0  # s, first-order low-pass time constant (0: unfiltered)

    def __post_init__(self):
        for name in ("warn", "trip", "filter_time"):
            value = getattr(self, name)
            if math.isnan(value) or value < 0:
                raise ValueError(f"tension {name} = {value!r}: must be >= 0")


class TensionMonitor:
    """Low-pass filtered tension against a warning and a trip threshold; the trip
    latches until `reset`. The filter keeps a single noisy sample from tripping."""

    def __init__(self, limits: TensionLimits):
        self.limits = limits
        self.filtered: float | None = None
        self._last_t: float | None = None
        self.tripped_at: float | None = None
        self.peak_filtered = -math.inf

    def update(self, t: float, tension: float) -> str:
        """Feed one sample; return 'ok', 'warn' or 'trip'."""
        if not math.isfinite(tension):
            return self.level
        if self.filtered is None or self.limits.filter_time == 0.0:
            self.filtered = tension
        else:
            dt = max(0.0, t - self._last_t)
            a = 1.0 - math.exp(-dt / self.limits.filter_time)
            self.filtered += a * (tension - self.filtered)
        self._last_t = t
        self.peak_filtered = max(self.peak_filtered, self.filtered)
        if self.tripped_at is None and self.filtered >= self.limits.trip:
            self.tripped_at = t
        return self.level

    @property
    def level(self) -> str:
        if self.tripped_at is not None:
            return "trip"
        if self.filtered is not None and self.filtered >= self.limits.warn:
            return "warn"
        return "ok"

    def reset(self) -> None:
        self.tripped_at = None


@dataclass
class MeasuredRun:
    """The run as the sensors saw it: a time series and the energy ledger.

    A held hub torque does exactly tau * (theta_1 - theta_0) of work over a step,
    so the motor's input is exact from measured angles; the tether's braking
    work closes the ledger, E_brake = E_in - KE, with the first sample's KE booked
    as input (the rigid spin-up before the run, as the offline run books it).
    """

    mission: Mission
    params: PlantParams = field(init=False)
    rows: list = field(default_factory=list)

    def __post_init__(self):
        self.params = PlantParams.from_mission(self.mission)

    def add(self, t: float, s: SlingState, torque: float, tension: float) -> None:
        """One sample; `torque` is the one held since the previous sample."""
        ke = kinetic_energy(self.params, s)
        if self.rows:
            prev_state, prev_input = self.rows[-1][1], self.rows[-1][5]
            e_in = prev_input + torque * (s.theta - prev_state.theta)
        else:
            e_in = ke
        self.rows.append((t, s, torque, tension, ke, e_in))

    def series(self) -> dict[str, np.ndarray]:
        t = np.array([r[0] for r in self.rows])
        states = np.array([r[1] for r in self.rows])
        ke = np.array([r[4] for r in self.rows])
        e_in = np.array([r[5] for r in self.rows])
        return {"t": t, "theta": states[:, 0], "theta_dot": states[:, 1], "phi": states[:, 2],
                "phi_dot": states[:, 3], "length": states[:, 4], "length_rate": states[:, 5],
                "torque": np.array([r[2] for r in self.rows]),
                "power": np.array([r[2] for r in self.rows]) * states[:, 1],
                "tension": np.array([r[3] for r in self.rows]),
                "kinetic_energy": ke, "input_energy": e_in,
                "braking_energy": e_in - ke}

    def summary(self, transitions: list[tuple[str, float]], pl: Plan | None = None) -> dict:
        return summarize(self.mission, pl or plan(self.mission), self.series(), transitions)
