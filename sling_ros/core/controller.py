"""The sampled mission controller: one (hub torque, winch rate) command per control
period, from the scenario's phases and the state it answers. The ROS controller
node and the offline closed-loop run both call `MissionController.command`."""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import NamedTuple

from . import laws
from .config import Mission
from .dynamics import SlingState, hub_swing_frequency, hub_torque_for
from .phases import (EXACT, HubProfile, HubTorque, MissionSetup, PhaseSequence, Resolution,
                     WinchSchedule, prepare)
from .plant import limit, predict_rate, state_after
from .supervision import Sample
from .vocabulary import MODE_ABORT, MODE_HOLD, MODE_RUN

# Fraction of a tracking error (hub rate, tether length) removed per control period,
# on top of the schedule's feedforward. Deadbeat (1) would ring once commands arrive a
# period late, as they do in realtime mode or on hardware with latency.
FEEDBACK_GAIN = 0.5


class Command(NamedTuple):
    torque: float  # hub motor torque (N m)
    winch_rate: float  # tether reel-out rate (m/s)
    phase: str
    phi_nominal: float  # the phase's reference tether angle (rad)


class MissionController(PhaseSequence):
    """The sampled controller: one `command(t, state)` per control period, along the
    mission's phase sequence (hold, resume and abort are the sequence's).

    Hub: a prescribed rate profile is realised by inverse dynamics over the step
    (the profile's change as feedforward, plus FEEDBACK_GAIN of the rate error), less
    the torque the model misses, which an observer (torque_observer_gain > 0)
    estimates from how far each period's hub rate fell from the model's prediction;
    constant power uses P/theta_dot. Winch: a length schedule is tracked the same
    way; a feedback law is evaluated on the measured state. The winch never reels
    past final_length. With a command_delay of d periods, each command is computed
    for the state the model predicts d periods on, under the commands in flight.

    Parameters
    ----------
    setup : the mission (or its MissionSetup, to share one plan with the caller).
    """

    def __init__(self, setup: Mission | MissionSetup, resolution: Resolution = EXACT):
        setup = prepare(setup)
        super().__init__(setup, resolution)
        self.mission = setup.mission
        self.plan = setup.plan
        self.params = setup.params
        self.dt = self.mission.control_period
        self._rates = HubRateControl(setup)
        self._ideal = self._rates.model
        self._safe_hold = SafeHold(setup, self._rates)
        self._delay = self.mission.command_delay
        self._sent: deque[Command] = deque(maxlen=self._delay + 1)  # the last commands sent
        self._last_state: SlingState | None = None  # the state the last command answered
        self._last_t: float | None = None  # and its time
        self._missed = 0.0  # N m: the hub torque the model misses (the observer's estimate)

    def command(self, t: float, s: SlingState) -> Command:
        """The command answering a state.

        Parameters
        ----------
        t : the state's time (s, mission time).
        s : the measured state.

        Returns
        -------
        Command
            Hub torque (N m), winch rate (m/s), the phase in force and its nominal
            tether angle (rad). Held or aborted: the safe hold (`safe_hold`).
        """
        if self.held or self.aborted:
            self._sent.clear()
            self._last_state = None
            return Command(*self._safe_hold.command(s), self.phase, 0.0)
        self._safe_hold.release()
        if self._sent and t == self._last_t and s == self._last_state:  # offered again:
            return self._sent[-1]  # (a lockstep resend) the same answer, not another period
        self._observe(s)
        self._last_t = t
        t, s = self._ahead(t, s)
        cmd = self._command(t, s)
        self._sent.append(cmd)
        return cmd

    def _acting(self, k: int) -> Command:
        """The command acting `k` periods from now (0: over the coming one) among those
        sent: the one sent delay - k periods ago, or the first while none is that old."""
        i = len(self._sent) - self._delay + k
        return self._sent[max(i, 0)]

    def _applied(self, s: SlingState, cmd: Command) -> tuple[float, float]:
        """(torque, winch rate) the actuators apply of `cmd` in `s`, with the model's
        missed torque: what the plant turns on, as the model sees it."""
        a = limit(self.params, cmd.torque, cmd.winch_rate, s.theta_dot, s.length)
        return a.torque + self._missed, a.winch_rate

    def _observe(self, s: SlingState) -> None:
        """The hub rate measured now against the model's prediction from the last state
        under the command that acted since: torque_observer_gain of the difference, as
        torque, joins the estimate of the torque the model misses."""
        last, gain = self._last_state, self.mission.torque_observer_gain
        self._last_state = s
        if last is None or not self._sent or gain == 0.0:
            return
        acted = self._applied(last, self._acting(-1))
        predicted = predict_rate(self._ideal, last, self.dt, *acted)
        self._missed += gain * (s.theta_dot - predicted) / self._rates.slope

    def _ahead(self, t: float, s: SlingState) -> tuple[float, SlingState]:
        """The time and state when a command sent now acts: command_delay periods on,
        under the commands in flight (none: now)."""
        if not self._sent:
            return t, s
        for k in range(self._delay):
            s = state_after(self._ideal, s, self.dt, *self._applied(s, self._acting(k)))
        return t + self._delay * self.dt, s

    def _command(self, t: float, s: SlingState) -> Command:
        ph, tau = self.update(t, s)
        dt, lf, p = self.dt, self.mission.final_length, self.params
        # Winch first: the hub's inverse dynamics depend on the rate it will reel at.
        if isinstance(ph.winch, WinchSchedule):
            length = ph.winch.length
            u = (length(tau + dt) - length(tau) + FEEDBACK_GAIN * (length(tau) - s.length)) / dt
        else:
            u = ph.winch.rate(tau, s)
        gap = lf - s.length
        u = min(u, gap / dt)
        if math.isfinite(p.winch_accel_limit):  # brake in time to stop at final_length
            u = min(u, stopping_rate(s.length_rate, gap, p.winch_accel_limit, dt))
        if isinstance(ph.hub, HubProfile):
            rate = ph.hub.rate
            torque = self._rates.torque_reaching(
                s, u, rate(tau + dt) - (1.0 - FEEDBACK_GAIN) * (rate(tau) - s.theta_dot)
            ) - self._missed
        elif isinstance(ph.hub, HubTorque):
            torque = ph.hub.torque(tau, s) - self._missed
        else:
            torque = laws.power_torque(ph.hub.power, s.theta_dot)
            if self._may_pass(s, torque, ph.hub.cap):  # land on the cap instead of passing it
                torque = min(torque, self._rates.torque_reaching(s, u, ph.hub.cap))
        return Command(torque, u, ph.name, ph.nominal_angle(tau, s))

    def _may_pass(self, s: SlingState, torque: float, cap: float) -> bool:
        """Could `torque` held for a period take the hub past `cap`? A cheap bound:
        the whole sling's spin-up over the period plus the light hub's swing
        against the tether, tau / (I_hub omega)."""
        m, r, inertia = self._ideal.payload_mass, self._ideal.hub_radius, self._ideal.hub_inertia
        whole = laws.system_inertia(inertia, m, r, s.length, s.phi)
        swing = hub_swing_frequency(m, r, inertia, s.length, max(s.theta_dot, 1e-12))
        reach = self.dt * torque / whole + torque / (inertia * swing)
        return s.theta_dot + min(reach, self.dt * torque / inertia) >= cap


def stopping_rate(rate: float, gap: float, accel: float, dt: float) -> float:
    """The fastest reel-out rate (m/s) to command now, the reel at `rate`, so that it
    can still stop within `gap` (m) at `accel` (m/s^2): this period's ramp to the
    command counted, or the line reaches its end stop still moving."""
    def room(u):  # travel this period, ramping from `rate` to u, plus the stop from there
        ramp = min(abs(u - rate) / accel, dt)
        end = rate + math.copysign(accel * ramp, u - rate)
        return 0.5 * (rate + end) * ramp + end * (dt - ramp) + 0.5 * end * end / accel
    low, high = 0.0, math.sqrt(2.0 * accel * max(gap, 0.0))  # (room grows with u)
    if room(high) <= gap:
        return high
    for _ in range(50):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if room(mid) <= gap else (low, mid)
    return low


class Answer(NamedTuple):
    command: Command | None  # None: the state is not answered
    note: str | None  # why not; or, with a command, a warning


class StateAnswerer:
    """The control node's loop without ROS, which `sling replay` runs on recorded
    states: the supervisor's mode applied (hold: the safe hold; abort: for good);
    states answered in non-decreasing stamp order; after a gap of more than
    `stall_gap_ns` between answered states (a stall of this loop's or the plant's:
    the supervisor may have tripped meanwhile, its hold not heard yet) held until the
    supervisor's next mode message; so is a state answered while the supervisor is
    not heard (`supervised` False: silent too long, or its topic not its own)."""

    def __init__(self, controller: MissionController, stall_gap_ns: int):
        self.controller = controller
        self.stall_gap_ns = stall_gap_ns
        self.mode = MODE_RUN
        self.modes_heard = 0
        self.stalled_at: int | None = None  # modes_heard when a stall was found
        self.last_stamp = -1  # ns: the newest state answered

    def hear_mode(self, mode: str) -> None:
        self.mode = mode
        self.modes_heard += 1

    def answer(self, sample: Sample, supervised: bool = True) -> Answer:
        """The command answering a measured state (at its time on the plant's clock)."""
        stamp_ns, t = sample.stamp_ns, sample.t
        if stamp_ns < self.last_stamp:
            return Answer(None, f"state ignored: stamped {stamp_ns / 1e9:.9f} s, before the "
                          "last answered one")
        note = None
        if self.last_stamp >= 0 and stamp_ns - self.last_stamp > self.stall_gap_ns:
            self.stalled_at = self.modes_heard
            note = (f"{(stamp_ns - self.last_stamp) / 1e9:.3g} s since the last answered "
                    "state: holding until the supervisor's next mode")
        elif not supervised:
            self.stalled_at = self.modes_heard
            note = "the supervisor not heard: holding until its next mode"
        self.last_stamp = stamp_ns
        if self.stalled_at is not None and self.modes_heard > self.stalled_at:
            self.stalled_at = None  # the supervisor has spoken since
        ctrl = self.controller
        if self.mode == MODE_ABORT:
            ctrl.abort(t)
        elif self.mode == MODE_HOLD or self.stalled_at is not None:
            ctrl.hold(t)
        else:
            ctrl.resume(t)
        return Answer(ctrl.command(t, sample.state), note)


class HubRateControl:
    """Inverse dynamics over one control period: the held hub torque (N m) that
    brings the hub to a target rate, on the controller's model of the sling (the
    sling without actuator limits, but for the winch's acceleration limit, which
    shapes L(t); the plant or the drive applies the rest)."""

    def __init__(self, setup: MissionSetup):
        self.model = dataclasses.replace(setup.params, power_limit=math.inf,
                                         torque_limit=math.inf, winch_rate_limit=math.inf)
        self.dt = setup.mission.control_period
        self._slope_cache: tuple | None = None  # (L, phi, slope) of _slope
        self.slope = self.dt / self.model.hub_inertia  # the last found (rad/s per N m)

    def torque_reaching(self, s: SlingState, winch_rate: float, target_rate: float) -> float:
        """Inverse dynamics over one control period: the held torque after which the
        hub turns at `target_rate` (deadbeat rate feedback).

        The instantaneous inverse dynamics (`hub_torque_for`) is not enough: a light
        hub swings against the tether within a period, so the torque is found on
        the model's own step, which is affine in the torque to first order (one
        secant from the instantaneous guess).
        """
        p, dt = self.model, self.dt
        guess = hub_torque_for(p, s._replace(length_rate=winch_rate),
                               (target_rate - s.theta_dot) / dt)
        reached = predict_rate(p, s, dt, guess, winch_rate)
        slope = self._slope(s, guess, winch_rate, reached)
        if not slope > 0.0:  # cannot happen below the period limit the mission config enforces
            return guess
        self.slope = slope
        return guess + (target_rate - reached) / slope

    def _slope(self, s: SlingState, guess: float, winch_rate: float, reached: float) -> float:
        """d(theta_dot after a period)/d(torque): found with a probe step, and reused
        while the tether's length and angle stay within 2 % and 0.02 rad (it varies
        slowly with them, and only scales the small correction to the guess)."""
        cached = self._slope_cache
        if cached and abs(s.length - cached[0]) <= 0.02 * cached[0] \
                and abs(s.phi - cached[1]) <= 0.02:
            return cached[2]
        probe = 1e-3 * abs(guess) + self.model.hub_inertia * abs(s.theta_dot) * 1e-6 / self.dt \
            + 1e-12
        slope = (predict_rate(self.model, s, self.dt, guess + probe, winch_rate) - reached) / probe
        self._slope_cache = (s.length, s.phi, slope)
        return slope


class SafeHold:
    """The safe hold (msg_docs/interfaces.md, Safety): the winch commanded to a stop,
    which it reaches within its acceleration limit, and the hub held at the rate it
    had when the hold began, through `HubRateControl` (the motor's torque and power
    limits bound what it gets). Zero torque instead would let the tether drag a
    light hub down: on the tabletop rig, from 4.3 to 0.07 rad/s in 0.07 s.

    The controller holds with it on the supervisor's hold and abort; the simulator
    with one of its own when commands stop coming."""

    def __init__(self, setup: MissionSetup, rates: HubRateControl | None = None):
        self._rates = rates or HubRateControl(setup)
        self.rate: float | None = None  # the hub rate held (rad/s), None until holding

    def command(self, s: SlingState) -> tuple[float, float]:
        """(hub torque N m, winch rate m/s) that hold the sling in state `s`: the hub
        brought FEEDBACK_GAIN of the way back to the held rate each period. Deadbeat
        (all the way) diverges on a light hub once the command acts a period later or
        sooner than `s` assumes (lab rig, offline: within 1.2 % for 0 to 3 periods late
        at this gain, diverging at 0 or 2 when deadbeat expects 1)."""
        if self.rate is None:
            self.rate = s.theta_dot
        target = s.theta_dot + FEEDBACK_GAIN * (self.rate - s.theta_dot)
        return self._rates.torque_reaching(s, 0.0, target), 0.0

    def release(self) -> None:
        """The hold is over: the next one holds the rate it begins at."""
        self.rate = None
