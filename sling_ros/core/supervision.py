"""Supervision from the measured state alone, independent of the controller
process: the start of the mission among streamed states, and the mission's
energy ledger and summary. (The phase is tracked by the mission's own
`phases.PhaseSequence` on measured states; the safety envelope and the loop's
timing are `safety`'s.) The supervisor node and `sling report` are thin adapters
over this.
"""
from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from .dynamics import SlingState, kinetic_energy
from .phases import MissionSetup
from .summary import summarize
from .timebase import nanoseconds


class Sample(NamedTuple):
    """One measured state: its stamp (ns on the plant's clock), time (s, on the
    plant's clock or, once the mission has started, mission time), state, the hub
    torque held since the previous sample (N m) and the tether tension (N)."""

    stamp_ns: int
    t: float
    state: SlingState
    torque: float
    tension: float


class MissionStart:
    """The mission starts at the state the first command answers.

    Motor drivers stream states from power-on, before the start; the simulator's
    clock is mission time, a rig's may be the epoch. Samples are kept (at most
    `keep`; None: all) until `begin` names the first answered stamp; from then on
    samples come out with mission times (stamp - `offset`), the first answered
    state at the mission's initial time.
    """

    def __init__(self, setup: MissionSetup, keep: int | None = None):
        self.setup = setup
        self.offset: float | None = None  # plant stamp minus mission time (s)
        self._waiting: deque[Sample] = deque(maxlen=keep)

    @property
    def started(self) -> bool:
        return self.offset is not None

    @property
    def waiting(self) -> int:
        """Samples kept until the start."""
        return len(self._waiting)

    def add(self, sample: Sample) -> list[Sample]:
        """Samples ready for the mission's account (none before the start)."""
        if self.offset is None:
            self._waiting.append(sample)
            return []
        return [self._shift(sample)]

    def begin(self, stamp_ns: int | None) -> list[Sample]:
        """Start at the state stamped `stamp_ns` (None: at the first sample, on the
        plant's own clock); return the waiting samples from there on, in order."""
        if self.offset is not None:
            return []
        if stamp_ns is None:
            self.offset = 0.0
            kept = list(self._waiting)
        else:
            self.offset = (stamp_ns - nanoseconds(self.setup.initial.time)) / 1e9
            kept = [s for s in self._waiting if s.stamp_ns >= stamp_ns]
        self._waiting.clear()
        return [self._shift(s) for s in sorted(kept, key=lambda s: s.stamp_ns)]

    def _shift(self, s: Sample) -> Sample:
        return s._replace(t=s.stamp_ns / 1e9 - self.offset)


class MeasuredRun:
    """The run as the sensors saw it: the energy ledger, and the samples a summary
    needs.

    A held hub torque does exactly tau * (theta_1 - theta_0) of work over a step,
    so the motor's input is exact from measured angles; the tether's braking
    work closes the ledger, E_brake = E_in - KE, with the first sample's KE booked
    as input (the rigid spin-up before the run, as the offline run books it).

    With `keep_all` (the report, which draws the series) every sample is kept.
    Without it (the supervisor, whose runs may last days) memory stays constant:
    only the samples a summary reads are kept, the first, those `pin`ned (where a
    phase began), the tension peak and the last, so `summary` is the same as with
    every sample.
    """

    def __init__(self, setup: MissionSetup, keep_all: bool = True):
        self.setup = setup
        self.keep_all = keep_all
        self.samples = 0  # taken so far
        self._kept: list[tuple] = []  # (t, state, torque, tension, KE, E_in)
        self._last: tuple | None = None
        self._peak: tuple | None = None

    @property
    def first(self) -> tuple | None:
        """The first sample, (t, state, torque, tension, KE, E_in), or None."""
        return self._kept[0] if self._kept else None

    @property
    def last(self) -> tuple | None:
        """The newest sample, as `first`."""
        return self._last

    def add(self, t: float, s: SlingState, torque: float, tension: float,
            pin: bool = False) -> None:
        """One sample at time `t` (s): the state, the hub torque held since the previous
        sample (N m) and the tension (N); `pin` keeps it (a phase began here)."""
        ke = kinetic_energy(self.setup.params, s)
        last = self._last
        e_in = ke if last is None else last[5] + torque * (s.theta - last[1].theta)
        row = (t, s, torque, tension, ke, e_in)
        if self.keep_all or pin or last is None:
            self._kept.append(row)
        if self._peak is None or tension > self._peak[3]:
            self._peak = row
        self._last = row
        self.samples += 1

    def series(self) -> dict[str, np.ndarray]:
        """The kept samples as arrays, keyed as `simulate.COLUMNS` (SI units), the
        ledger's input and braking energies (J) included."""
        rows = self._kept
        if not self.keep_all:
            rows = sorted({id(r): r for r in (*rows, self._peak, self._last)}.values(),
                          key=lambda r: r[0])
        t = np.array([r[0] for r in rows])
        states = np.array([r[1] for r in rows])
        ke = np.array([r[4] for r in rows])
        e_in = np.array([r[5] for r in rows])
        torque = np.array([r[2] for r in rows])
        return {"t": t, "theta": states[:, 0], "theta_dot": states[:, 1], "phi": states[:, 2],
                "phi_dot": states[:, 3], "length": states[:, 4], "length_rate": states[:, 5],
                "torque": torque, "power": torque * states[:, 1],
                "tension": np.array([r[3] for r in rows]),
                "kinetic_energy": ke, "input_energy": e_in, "braking_energy": e_in - ke}

    def summary(self, transitions: list[tuple[str, float]]) -> dict:
        """`summary.summarize` of the measured run; each transition must fall on a
        sample that was pinned (or, with keep_all, on any sample)."""
        return summarize(self.setup, self.series(), transitions)


# /sling/telemetry: what the supervisor derives from each measured state, in this
# order (the contract's field list, msg_docs/interfaces.md); the unit ends the name.
TELEMETRY = ("power_W", "kinetic_energy_J", "input_energy_J", "braking_energy_J",
             "tension_filtered_N", "tension_nominal_N", "tether_angle_nominal_rad",
             "tether_angle_error_rad", "hub_rate_error_rad_s", "length_error_m",
             "tracking_error", "latency_s")


def telemetry(measured: MeasuredRun, nominal_tension: float, nominal_angle: float,
              reference: tuple[float, float] | None, tracking_error: float | None,
              filtered_tension: float | None, latency: float | None) -> tuple[float, ...]:
    """The TELEMETRY values of the newest sample in `measured`: its power and energy
    ledger; the tension filtered as the protection judges it and the mission's
    nominal one; the phase law's nominal tether angle and the measured one's error;
    hub rate and length errors against the offline prediction's `reference` (rate,
    length; None once it no longer applies: NaN) and the normalized `tracking_error`;
    the latency (s) of the newest answered state (NaN before one). NaN marks what
    is not known."""
    _, s, torque, _, ke, e_in = measured.last
    nan = float("nan")
    rate_error, length_error = ((s.theta_dot - reference[0], s.length - reference[1])
                                if reference is not None else (nan, nan))
    return (torque * s.theta_dot, ke, e_in, e_in - ke,
            nan if filtered_tension is None else filtered_tension, nominal_tension,
            nominal_angle, s.phi - nominal_angle, rate_error, length_error,
            nan if tracking_error is None else tracking_error,
            nan if latency is None else latency)
