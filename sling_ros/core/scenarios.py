"""Scenario schedules (Tables 1-3) and the sampled mission controller.

A mission is a list of phases named `initial_spin`, `deployment`, `final_spin`.
Each phase pairs a hub law (a prescribed rate profile realised by inverse
dynamics, or constant power) with a winch law (a nominal length schedule, or a
feedback rate on the measured state) and an end condition. The same phase
objects drive the sampled controller (the ROS controller node and the offline
closed-loop run) and, in continuous time, the solve_ivp reference run.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

from . import laws
from .config import Mission, hub_swing_frequency
from .model import Plant, PlantParams, SlingState, hub_torque_for, kinetic_energy
from .planner import Plan, control_i_deployment_time, plan

COMPLETE = "complete"  # the phase name once every phase has ended (holding final rate and length)
ABORTED = "aborted"  # the phase name after an abort: winch stopped, hub torque zero, for good
LENGTH_TOL = 1e-9  # deployment ends within this fraction of final_length
RATE_TOL = 1e-6  # a power-limited spin ends within this fraction of its target rate
# Fraction of a tracking error (hub rate, tether length) removed per control period,
# on top of the schedule's feedforward. Deadbeat (1) would ring once commands arrive a
# period late, as they do in realtime mode or on hardware with latency.
FEEDBACK_GAIN = 0.5


# ------------------------------------------------------------------ hub laws
@dataclass(frozen=True)
class HubProfile:
    """Prescribed hub rate w(tau) = min(start + alpha tau, cap) (unlimited power)."""

    start: float
    alpha: float
    cap: float

    def rate(self, tau: float) -> float:
        return min(self.start + self.alpha * tau, self.cap)

    def accel(self, tau: float) -> float:
        return self.alpha if self.start + self.alpha * tau < self.cap else 0.0


@dataclass(frozen=True)
class HubPower:
    """Constant power P/theta_dot (Eq. 35), never driving the hub past `cap`."""

    power: float
    cap: float = math.inf


# ---------------------------------------------------------------- winch laws
@dataclass(frozen=True)
class WinchSchedule:
    """A nominal length schedule L(tau) with its rate; the winch tracks it."""

    length: Callable[[float], float]
    rate: Callable[[float], float]


@dataclass(frozen=True)
class WinchFeedback:
    """A reel-out rate computed from the measured state: u(tau, state)."""

    rate: Callable[[float, SlingState], float]


@dataclass(frozen=True)
class Phase:
    name: str
    hub: HubProfile | HubPower
    winch: WinchSchedule | WinchFeedback
    # ("length", L_f) | ("rate", w) | ("time", s into the phase) | ("never", 0); a
    # prescribed hub profile ends on its schedule, a power-limited spin on the rate.
    end: tuple[str, float]
    nominal_angle: Callable[[float, SlingState], float]  # reference phi for plots (rad)

    def done(self, tau: float, s: SlingState, final_length: float) -> bool:
        kind, value = self.end
        if kind == "length":
            return s.length >= value - LENGTH_TOL * final_length
        if kind == "rate":
            return s.theta_dot >= value * (1.0 - RATE_TOL)
        if kind == "time":
            return tau >= value * (1.0 - 1e-12)
        return False


def _hold(length: float) -> WinchSchedule:
    return WinchSchedule(lambda tau: length, lambda tau: 0.0)


def _zero(tau: float, s: SlingState) -> float:
    return 0.0


PhaseFactory = Callable[[float, SlingState], Phase]  # (start time, state at start) -> Phase


def build_phases(ms: Mission, pl: Plan) -> list[PhaseFactory]:
    """The scenario's schedule: one factory per phase, called when the phase begins.

    Factories, because a deployment is anchored at the length measured when it
    starts (L0 > 0: L = 0 is a singularity of the tether-angle equation).
    """
    m, r, lf, power = ms.payload_mass, ms.hub_radius, ms.final_length, ms.power_limit
    w0, w1, wf, phi_d = ms.deploy_start_rate, ms.deploy_end_rate, ms.final_rate, ms.deploy_angle
    unlimited = ms.unlimited_power
    alpha = pl.deploy_alpha

    def ahead(s):
        """The tether angle half a control period ahead: a feedback law evaluated there
        makes up for the half-period lag of the zero-order hold, so the sampled law
        converges to the continuous one at second order in the control period."""
        return s.phi + 0.5 * ms.control_period * s.phi_dot

    def initial_spin(t0, s0):
        return Phase("initial_spin", HubProfile(w0, 0.0, w0), _hold(s0.length), ("rate", w0),
                     _zero)

    def deployment(t0, s0):
        l0 = s0.length
        if unlimited and ms.scenario in ("A", "B"):  # Control I, modified profile (Eqs. 30-33)
            t_t, t_d = control_i_deployment_time(r, lf, w0, phi_d, ms.beta, l0)
            v = laws.control_i_rate(r, w0, phi_d)

            def angle(tau, s=None):
                return laws.modified_angle(tau, t_t, t_d, phi_d)

            def length(tau):
                if tau <= t_t or t_d == t_t:  # constant angle (beta = 0: no ramp at all)
                    return min(l0 + v * tau, lf)
                span = t_d - t_t
                x = min(tau, t_d) - t_t
                ramp = 0.5 * r * w0 * span / phi_d * (
                    math.cos(phi_d * (1.0 - x / span)) - math.cos(phi_d))
                return min(l0 + v * t_t + ramp, lf)

            return Phase("deployment", HubProfile(w0, 0.0, w0),
                         WinchSchedule(length, lambda tau: laws.control_i_rate(r, w0, angle(tau))),
                         ("length", lf), angle)
        if unlimited:  # Control II (Eqs. 13-14 from L0)
            def length(tau):
                return min(laws.control_ii_length(r, w0, alpha, phi_d, l0, tau)[0], lf)

            return Phase("deployment", HubProfile(w0, alpha, w1),
                         WinchSchedule(length, lambda tau: laws.control_ii_length(
                             r, w0, alpha, phi_d, l0, tau)[1]),
                         ("length", lf), lambda tau, s: phi_d)
        hub = HubPower(power)
        if ms.scenario in ("A", "B"):  # constrained Control I
            def angle(tau, s):
                return laws.control_i_power_angle(power, m, r, w0, s.length)
            if ms.deploy_law == "scheduled":  # L(t) of corrected Eq. 41, Table 3
                def length(tau):
                    return min(laws.control_i_power_length(power, m, r, w0, l0, tau), lf)

                def rate(tau):
                    return 0.5 * power / (m * w0 * w0 * (r + length(tau)))  # Eq. 40
                winch = WinchSchedule(length, rate)
            else:  # Eq. 7 on the measured hub rate and tether angle (Fig. 5)
                winch = WinchFeedback(lambda tau, s: laws.control_i_rate(r, s.theta_dot, ahead(s)))
            return Phase("deployment", hub, winch, ("length", lf), angle)

        def angle2(tau, s):  # constrained Control II: Eq. 43's angle for the measured state
            return laws.control_ii_power_angle(power, ms.hub_inertia, m, r, s.theta_dot, alpha,
                                               s.length)

        def rate2(tau, s):  # Eq. 9 on the measured state, like Eq. 7 in Fig. 5
            return laws.control_ii_rate(r, s.theta_dot, alpha, ahead(s), s.length)
        return Phase("deployment", hub, WinchFeedback(rate2), ("length", lf), angle2)

    def final_spin(t0, s0):
        if unlimited:  # Control III: constant acceleration, L = L_f (Eqs. 16-18)
            a = pl.final_spin_accel
            hub = HubProfile(w1, a, wf)
            return Phase("final_spin", hub, _hold(lf), ("time", (wf - w1) / a),
                         lambda tau, s: laws.control_iii_angle(r, lf, a, hub.rate(tau)))

        def angle(tau, s):  # Eq. 16 at the Eq. 44 acceleration of the moment
            inertia = laws.system_inertia(ms.hub_inertia, m, r, lf, s.phi)
            return laws.control_iii_angle(r, lf, power / (inertia * s.theta_dot), s.theta_dot)
        return Phase("final_spin", HubPower(power, wf), _hold(lf), ("rate", wf), angle)

    phases = [initial_spin, deployment]
    if ms.has_final_spin:
        phases.append(final_spin)
    return phases


def hold_phase(ms: Mission, length: float) -> Phase:
    """After the mission: hold the final hub rate and the tether length."""
    return Phase(COMPLETE, HubProfile(ms.final_rate, 0.0, ms.final_rate), _hold(length),
                 ("never", 0.0), _zero)


class InitialConditions(NamedTuple):
    time: float
    state: SlingState
    input_energy: float


def initial_conditions(ms: Mission, pl: Plan | None = None) -> InitialConditions:
    """Where the mission starts.

    With a torque-limited motor the hub starts at rest and the initial spin is
    simulated. With an ideal motor the retracted sling is spun up as a rigid body
    (the paper): instantly for unlimited power, in KE/P seconds at constant power;
    the simulation then starts at the deployment with the tether at its nominal
    angle (deploy_angle; Eq. 39/42 or Eq. 43 for constrained power), phi_dot = 0.
    """
    pl = pl or plan(ms)
    params = PlantParams.from_mission(ms)
    l0, w0 = ms.initial_length, ms.deploy_start_rate
    if math.isfinite(ms.torque_limit):
        return InitialConditions(0.0, SlingState(0.0, 0.0, 0.0, 0.0, l0, 0.0), 0.0)
    rest = SlingState(0.0, w0, 0.0, 0.0, l0, 0.0)
    first = build_phases(ms, pl)[1](0.0, rest)
    # Eq. 39/42 is a small-angle law: on a short tether it can exceed 90 deg; saturate.
    s0 = rest._replace(phi=min(first.nominal_angle(0.0, rest), laws.HALF_PI))
    ke = kinetic_energy(params, s0)
    t0 = 0.0 if ms.unlimited_power else ke / ms.power_limit
    return InitialConditions(t0, s0, ke)


class Command(NamedTuple):
    torque: float  # hub motor torque (N m)
    winch_rate: float  # tether reel-out rate (m/s)
    phase: str
    phi_nominal: float  # the phase's reference tether angle (rad)


class MissionController:
    """The sampled controller: one `command(t, state)` per control period.

    Hub: a prescribed rate profile is realised by inverse dynamics over the step
    (the profile's change as feedforward, plus FEEDBACK_GAIN of the rate error);
    constant power uses P/theta_dot. Winch: a length schedule is tracked the same
    way; a feedback law is evaluated on the measured state. The winch never reels
    past final_length.
    """

    def __init__(self, ms: Mission, pl: Plan | None = None):
        self.mission = ms
        self.plan = pl or plan(ms)
        self.params = PlantParams.from_mission(ms)
        # The model the controller predicts with: the sling without actuator
        # limits, except the winch's acceleration limit, which shapes L(t).
        self._ideal = dataclasses.replace(self.params, power_limit=math.inf,
                                          torque_limit=math.inf, winch_rate_limit=math.inf)
        self.dt = ms.control_period
        self._factories = build_phases(ms, self.plan)
        self._index = -1
        self._phase: Phase | None = None
        self._start = 0.0
        self._held_since: float | None = None
        self._slope_cache: tuple | None = None  # (L, phi, slope) of _slope
        self.transitions: list[tuple[str, float]] = []  # (phase name, start time)

    @property
    def phase(self) -> str:
        return self._phase.name if self._phase else "initial_spin"

    @property
    def complete(self) -> bool:
        return self._phase is not None and self._phase.name == COMPLETE

    @property
    def held(self) -> bool:
        return self._held_since is not None

    @property
    def aborted(self) -> bool:
        return self.phase == ABORTED

    def hold(self, t: float) -> None:
        """Stop the winch and the hub motor; the schedule's clock stops with them."""
        if self._held_since is None and not self.aborted:
            self._held_since = t

    def resume(self, t: float) -> None:
        """Continue the schedule where the hold stopped it."""
        if self._held_since is not None:
            self._start += t - self._held_since
            self._held_since = None

    def abort(self, t: float) -> None:
        """End the mission: winch stopped and hub torque zero from now on."""
        if not self.aborted:
            self._held_since = None
            self._phase = Phase(ABORTED, HubPower(0.0), _hold(0.0), ("never", 0.0), _zero)
            self.transitions.append((ABORTED, t))

    def _advance(self, t: float, s: SlingState) -> None:
        self._index += 1
        if self._index < len(self._factories):
            self._phase = self._factories[self._index](t, s)
        else:
            self._phase = hold_phase(self.mission, s.length)
        self._start = t
        self.transitions.append((self._phase.name, t))

    def current_phase(self, t: float, s: SlingState) -> tuple[Phase, float]:
        """The phase in force at (t, s), entering the next ones whose predecessors ended."""
        if self._phase is None:
            self._advance(t, s)
        lf = self.mission.final_length
        while self._phase.done(t - self._start, s, lf):
            self._advance(t, s)
        return self._phase, t - self._start

    def command(self, t: float, s: SlingState) -> Command:
        if self.held or self.aborted:
            return Command(0.0, 0.0, self.phase, 0.0)
        ph, tau = self.current_phase(t, s)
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
            u = min(u, math.sqrt(2.0 * p.winch_accel_limit * max(gap, 0.0)))
        if isinstance(ph.hub, HubProfile):
            rate = ph.hub.rate
            torque = self._torque_reaching(
                s, u, rate(tau + dt) - (1.0 - FEEDBACK_GAIN) * (rate(tau) - s.theta_dot))
        else:
            torque = laws.power_torque(ph.hub.power, s.theta_dot)
            if self._may_pass(s, torque, ph.hub.cap):  # land on the cap instead of passing it
                torque = min(torque, self._torque_reaching(s, u, ph.hub.cap))
        return Command(torque, u, ph.name, ph.nominal_angle(tau, s))

    def _torque_reaching(self, s: SlingState, winch_rate: float, target_rate: float) -> float:
        """Inverse dynamics over one control period: the held torque after which the
        hub turns at `target_rate` (deadbeat rate feedback).

        The instantaneous inverse dynamics (`hub_torque_for`) is not enough: a light
        hub swings against the tether within a period, so the torque is found on
        the model's own step, which is affine in the torque to first order (one
        secant from the instantaneous guess).
        """
        p, dt = self._ideal, self.dt
        guess = hub_torque_for(p, s._replace(length_rate=winch_rate),
                               (target_rate - s.theta_dot) / dt)
        reached = self._predict(s, guess, winch_rate)
        slope = self._slope(s, guess, winch_rate, reached)
        if not slope > 0.0:  # cannot happen below the period limit the mission config enforces
            return guess
        return guess + (target_rate - reached) / slope

    def _slope(self, s: SlingState, guess: float, winch_rate: float, reached: float) -> float:
        """d(theta_dot after a period)/d(torque): found with a probe step, and reused
        while the tether's length and angle stay within 2 % and 0.02 rad (it varies
        slowly with them, and only scales the small correction to the guess)."""
        cached = self._slope_cache
        if cached and abs(s.length - cached[0]) <= 0.02 * cached[0] \
                and abs(s.phi - cached[1]) <= 0.02:
            return cached[2]
        probe = 1e-3 * abs(guess) + self._ideal.hub_inertia * abs(s.theta_dot) * 1e-6 / self.dt \
            + 1e-12
        slope = (self._predict(s, guess + probe, winch_rate) - reached) / probe
        self._slope_cache = (s.length, s.phi, slope)
        return slope

    def _may_pass(self, s: SlingState, torque: float, cap: float) -> bool:
        """Could `torque` held for a period take the hub past `cap`? A cheap bound:
        the whole sling's spin-up over the period plus the light hub's swing
        against the tether, tau / (I_hub omega)."""
        m, r, inertia = self._ideal.payload_mass, self._ideal.hub_radius, self._ideal.hub_inertia
        whole = laws.system_inertia(inertia, m, r, s.length, s.phi)
        swing = hub_swing_frequency(m, r, inertia, s.length, max(s.theta_dot, 1e-12))
        reach = self.dt * torque / whole + torque / (inertia * swing)
        return s.theta_dot + min(reach, self.dt * torque / inertia) >= cap

    def _predict(self, s: SlingState, torque: float, winch_rate: float) -> float:
        model = Plant(self._ideal, s)
        model.step(self.dt, torque, winch_rate)
        return model.state.theta_dot
