"""Scenario schedules (Tables 1-3): the phases of a mission, their laws and their
end conditions, and the mission's set-up (plan and initial conditions).

A mission is a sequence of phases named `initial_spin`, `deployment`,
`final_spin`. Each phase pairs a hub law (a prescribed rate profile realised by
inverse dynamics, or constant power) with a winch law (a nominal length
schedule, or a feedback rate on the measured state) and an `End`. The same
phase objects drive the sampled controller (the ROS controller node and the
offline closed-loop run), the supervisor's phase tracker (on measured states)
and, in continuous time, the solve_ivp reference run (each `End` is its event).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

from . import laws
from .config import MAX_STEPS, Mission
from .damping import damped_rate, mission_gains, settling_ramp
from .dynamics import PlantParams, SlingState, kinetic_energy
from .errors import ConfigError
from .planner import Plan, control_i_deployment_time, plan
from .plant import Plant
from .schema import fmt
from .timebase import run_time_limit
from .vocabulary import (ABORTED, COMPLETE, DEPLOY_SCHEDULED, DEPLOYMENT, FINAL_SPIN, INITIAL_SPIN,
                         SETTLING, SPIN_DOCKED)

LENGTH_TOL = 1e-9  # deployment ends within this fraction of final_length
RATE_TOL = 1e-6  # a rate-ended phase ends within this fraction of its target rate
TIME_TOL = 1e-12  # a timed phase ends within this fraction of its duration
HOLD_GAIN = 0.25  # of the hub's inertia per control period: a settled sling's rate hold


# ------------------------------------------------------------------ hub laws
@dataclass(frozen=True)
class HubProfile:
    """Prescribed hub rate w(tau) = min(start + alpha tau, cap) (unlimited power);
    rad/s, rad/s^2, rad/s."""

    start: float
    alpha: float
    cap: float

    def rate(self, tau: float) -> float:
        return min(self.start + self.alpha * tau, self.cap)

    def accel(self, tau: float) -> float:
        return self.alpha if self.start + self.alpha * tau < self.cap else 0.0


@dataclass(frozen=True)
class HubPower:
    """Constant power P/theta_dot (Eq. 35; W), never driving the hub past `cap` (rad/s)."""

    power: float
    cap: float = math.inf


@dataclass(frozen=True)
class HubTorque:
    """A hub torque (N m) from the time into the phase and the measured state,
    torque(tau, state), within the motor's limits: no inverse dynamics."""

    torque: Callable[[float, SlingState], float]


# ---------------------------------------------------------------- winch laws
@dataclass(frozen=True)
class WinchSchedule:
    """A nominal length schedule L(tau) (m) with its rate (m/s); the winch tracks it."""

    length: Callable[[float], float]
    rate: Callable[[float], float]


@dataclass(frozen=True)
class WinchFeedback:
    """A reel-out rate (m/s) computed from the measured state: u(tau, state)."""

    rate: Callable[[float, SlingState], float]


# ------------------------------------------------------------ end conditions
@dataclass(frozen=True)
class End:
    """When a phase ends: the tether out to `value` m (LENGTH), the hub up to `value`
    rad/s (RATE), `value` s into the phase (TIME), or never (NEVER). The one
    definition the controller, the supervisor's tracker and the continuous
    reference's solve_ivp event are derived from."""

    LENGTH, RATE, TIME, NEVER = "length", "rate", "time", "never"
    kind: str
    value: float = 0.0

    def reached(self, tau: float, s: SlingState, resolution: Resolution = None) -> bool:
        """Whether the phase is over at `tau` s into it, in state `s` (within the
        tolerances that keep round-off from missing an end by a sample, or within
        the `resolution` of a measured state if coarser)."""
        res = resolution or EXACT
        if self.kind == End.LENGTH:
            return s.length >= self.value - max(LENGTH_TOL * self.value, res.length)
        if self.kind == End.RATE:
            return s.theta_dot >= self.value - max(RATE_TOL * self.value, res.rate)
        if self.kind == End.TIME:
            return tau >= self.value * (1.0 - TIME_TOL)
        return False

    def event(self, t_start: float, schedule: Callable[[float], float] | None = None):
        """A terminal solve_ivp event on y = (theta, theta_dot, phi, phi_dot, L, ...)
        for a phase that began at `t_start`, or None for NEVER: the same end, as a
        function that crosses zero upwards there. A length schedule, if the phase
        has one, ends the phase when its nominal length does: integration error must
        not leave L a hair short of the end, waiting."""
        kind, value = self.kind, self.value
        if kind == End.NEVER:
            return None

        def crossing(t, y):
            if kind == End.LENGTH:
                length = max(y[4], schedule(t - t_start)) if schedule else y[4]
                return length - value + LENGTH_TOL * value
            if kind == End.RATE:
                return y[1] - value * (1.0 - RATE_TOL)
            return t - t_start - value
        crossing.terminal, crossing.direction = True, 1
        return crossing


NEVER = End(End.NEVER)


@dataclass(frozen=True)
class Phase:
    name: str
    hub: HubProfile | HubPower | HubTorque
    winch: WinchSchedule | WinchFeedback
    end: End
    nominal_angle: Callable[[float, SlingState], float]  # reference phi (rad)

    def event(self, t_start: float):
        """The solve_ivp event of this phase's end (see `End.event`)."""
        schedule = self.winch.length if isinstance(self.winch, WinchSchedule) else None
        return self.end.event(t_start, schedule)


def _hold(length: float) -> WinchSchedule:
    return WinchSchedule(lambda tau: length, lambda tau: 0.0)


def _zero(tau: float, s: SlingState) -> float:
    return 0.0


PhaseFactory = Callable[[float, SlingState], Phase]  # (start time, state at start) -> Phase


def build_phases(ms: Mission, pl: Plan, sampled: bool = True) -> tuple[PhaseFactory, ...]:
    """The scenario's schedule: one factory per phase, called when the phase begins.

    Factories, because a deployment is anchored at the length measured when it
    starts (L0 > 0: L = 0 is a singularity of the tether-angle equation). `sampled`:
    the feedback laws run at the control period and lead by half of it (see `ahead`);
    False gives the continuous laws (the continuous reference).
    """
    m, r, lf, power = ms.payload_mass, ms.hub_radius, ms.final_length, ms.power_limit
    w0, w1, wf, phi_d = ms.deploy_start_rate, ms.deploy_end_rate, ms.final_rate, ms.deploy_angle
    alpha = pl.deploy_alpha
    deployed = End(End.LENGTH, lf)

    lead = 0.5 * ms.control_period if sampled else 0.0

    def ahead(s):
        """The tether angle `lead` (half a control period) ahead: a feedback law
        evaluated there makes up for the half-period lag of the zero-order hold, so the
        sampled law converges to the continuous one at second order in the period."""
        return s.phi + lead * s.phi_dot

    def initial_spin(t0, s0):
        return Phase(INITIAL_SPIN, HubProfile(w0, 0.0, w0), _hold(s0.length), End(End.RATE, w0),
                     _zero)

    def deployment(t0, s0):
        l0 = s0.length
        if pl.damped:  # the closed loop on the tether angle (core/damping.py)
            ref, gains = pl.damped.from_length(l0), mission_gains(ms)

            def reel(tau, s):
                return damped_rate(ref, gains, r, tau, s, lead)
            return Phase(DEPLOYMENT, HubProfile(w0, 0.0, w0), WinchFeedback(reel), deployed,
                         lambda tau, s: ref.at(tau)[0])
        if ms.unlimited_power and ms.constant_rate_deployment:  # Control I, Eqs. 30-33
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

            return Phase(DEPLOYMENT, HubProfile(w0, 0.0, w0),
                         WinchSchedule(length, lambda tau: laws.control_i_rate(r, w0, angle(tau))),
                         deployed, angle)
        if ms.unlimited_power:  # Control II (Eqs. 13-14 from L0)
            def length(tau):
                return min(laws.control_ii_length(r, w0, alpha, phi_d, l0, tau)[0], lf)

            return Phase(DEPLOYMENT, HubProfile(w0, alpha, w1),
                         WinchSchedule(length, lambda tau: laws.control_ii_length(
                             r, w0, alpha, phi_d, l0, tau)[1]),
                         deployed, lambda tau, s: phi_d)
        hub = HubPower(power)
        if ms.constant_rate_deployment:  # constrained Control I
            def angle(tau, s):
                return laws.control_i_power_angle(power, m, r, w0, s.length)
            if ms.deploy_law == DEPLOY_SCHEDULED:  # L(t) of corrected Eq. 41, Table 3
                def length(tau):
                    return min(laws.control_i_power_length(power, m, r, w0, l0, tau), lf)

                def rate(tau):
                    return 0.5 * power / (m * w0 * w0 * (r + length(tau)))  # Eq. 40
                winch = WinchSchedule(length, rate)
            else:  # Eq. 7 on the measured hub rate and tether angle (Fig. 5)
                winch = WinchFeedback(lambda tau, s: laws.control_i_rate(r, s.theta_dot, ahead(s)))
            return Phase(DEPLOYMENT, hub, winch, deployed, angle)

        # constrained Control II: the tether at Eq. 43's angle, P accelerates the hub at alpha
        if ms.deploy_law == DEPLOY_SCHEDULED:
            # the planner's deployment: the hub on w0 + alpha tau (within P), the winch on
            # Eq. 9 at Eq. 43's angle for that rate and the measured length
            profile = HubProfile(w0, alpha, w1)

            def angle2(tau, s):
                return laws.control_ii_power_angle(power, ms.hub_inertia, m, r, profile.rate(tau),
                                                   alpha, s.length)

            def rate2(tau, s):
                return laws.control_ii_rate(r, profile.rate(tau), alpha, angle2(tau, s), s.length)
            return Phase(DEPLOYMENT, profile, WinchFeedback(rate2), deployed, angle2)

        # measured: P all to the hub, the winch on Eq. 9 at the measured state (as Eq. 7 in
        # Fig. 5); at 5 kW from 0.03 rad/s its hub sags to 0.024 rad/s, ends 42 % short
        def angle2(tau, s):
            return laws.control_ii_power_angle(power, ms.hub_inertia, m, r, s.theta_dot, alpha,
                                               s.length)

        def rate2(tau, s):
            return laws.control_ii_rate(r, s.theta_dot, alpha, ahead(s), s.length)
        return Phase(DEPLOYMENT, hub, WinchFeedback(rate2), deployed, angle2)

    def final_spin(t0, s0):
        if ms.unlimited_power:  # Control III: constant acceleration, L = L_f (Eqs. 16-18)
            a = pl.final_spin_accel
            hub = HubProfile(w1, a, wf)
            # an ideal motor is on the profile's end at its time; a torque-limited one
            # lags it (the tether's torque), and the spin ends when the hub is there
            end = (End(End.TIME, (wf - w1) / a) if math.isinf(ms.torque_limit)
                   else End(End.RATE, wf))
            return Phase(FINAL_SPIN, hub, _hold(lf), end,
                         lambda tau, s: laws.control_iii_angle(r, lf, a, hub.rate(tau)))

        def angle(tau, s):  # Eq. 16 at the Eq. 44 acceleration of the moment
            inertia = laws.system_inertia(ms.hub_inertia, m, r, lf, s.phi)
            return laws.control_iii_angle(r, lf, power / (inertia * s.theta_dot), s.theta_dot)
        if ms.settles:  # at full power to the settling ramp's start, landing on no cap
            rate = pl.extras["settling_start_rate_rad_s"]
            return Phase(FINAL_SPIN, HubPower(power), _hold(lf), End(End.RATE, rate), angle)
        return Phase(FINAL_SPIN, HubPower(power, wf), _hold(lf), End(End.RATE, wf), angle)

    def settling(t0, s0):  # the torque ramped down from full power (core/damping.py)
        deployed = laws.system_inertia(ms.hub_inertia, m, r, lf, 0.0)
        ref = settling_ramp(deployed, ms.settling_time(s0.theta_dot), power, s0.theta_dot, wf,
                            ms.torque_limit)

        def angle(tau, s):  # Eq. 16 at the acceleration the ramp's torque gives
            return laws.control_iii_angle(r, lf, ref.torque(tau) / deployed, s.theta_dot)
        return Phase(SETTLING, HubTorque(lambda tau, s: ref.torque(tau)), _hold(lf),
                     End(End.TIME, ref.duration), angle)

    phases = [initial_spin, deployment]
    if ms.has_final_spin:
        phases.append(final_spin)
    if ms.settles:
        phases.append(settling)
    return tuple(phases)


def hold_phase(ms: Mission, s: SlingState) -> Phase:
    """After the mission (in state `s`): hold the final hub rate and the tether length.

    A settled sling (the damped law at constrained power) is held at the rate it
    settled at (within 1e-4 of the final one) by a gentle torque on the rate error,
    HOLD_GAIN of the hub's own inertia per period, with no inverse dynamics: its
    tether is at rest and carries no torque, and the rate hold's deadbeat on the
    model would set it swinging (with a payload 20 % lighter than the model it
    diverges to full power)."""
    if ms.settles:
        rate, gain = s.theta_dot, HOLD_GAIN * ms.hub_inertia / ms.control_period
        return Phase(COMPLETE, HubTorque(lambda tau, st: gain * (rate - st.theta_dot)),
                     _hold(s.length), NEVER, _zero)
    return Phase(COMPLETE, HubProfile(ms.final_rate, 0.0, ms.final_rate), _hold(s.length), NEVER,
                 _zero)


def aborted_phase() -> Phase:
    """After an abort: the controller's safe hold, for good."""
    return Phase(ABORTED, HubPower(0.0), _hold(0.0), NEVER, _zero)


class InitialConditions(NamedTuple):
    """Where the mission's first sample is: time (s), state, input energy so far (J)."""

    time: float
    state: SlingState
    input_energy: float


@dataclass(frozen=True)
class MissionSetup:
    """Everything a run derives from its mission once: the plan, the plant, the
    phases and the initial conditions. Made by `prepare`, passed to the simulators,
    the controller, the supervision and the report."""

    mission: Mission
    plan: Plan
    params: PlantParams
    phases: tuple[PhaseFactory, ...]
    initial: InitialConditions

    @property
    def docked(self) -> bool:
        """The spin-up starts with the payload latched at the rim (see Plant)."""
        return math.isfinite(self.mission.torque_limit) and self.mission.spin_up == SPIN_DOCKED

    def plant(self, params: PlantParams | None = None) -> Plant:
        """The plant at the mission's start (`params`: another plant than the model's)."""
        ic = self.initial
        return Plant(params or self.params, ic.state, ic.input_energy, docked=self.docked)


def prepare(ms: Mission | MissionSetup) -> MissionSetup:
    """Plan the mission and find where it starts (a MissionSetup is returned as it is).

    With a torque-limited motor the hub starts at rest and the initial spin is
    simulated: the payload docked at the rim (a rigid body, as the planner has it)
    or, with spin_up free, on its short tether. With an ideal motor the retracted
    sling is spun up as a rigid body (the paper): instantly for unlimited power, in KE/P seconds at constant power;
    the simulation then starts at the deployment with the tether at its nominal
    angle (deploy_angle; Eq. 39/42 or Eq. 43 for constrained power), phi_dot = 0.

    Raises
    ------
    InfeasibleError
        The plan has no solution for this mission.
    ConfigError
        The planned mission would take more than MAX_STEPS control periods.
    """
    if isinstance(ms, MissionSetup):
        return ms
    pl = plan(ms)
    steps = pl.mission_time / ms.control_period
    if not steps <= MAX_STEPS:
        raise ConfigError(
            f"control_period = {fmt(ms.control_period)}: the planned mission of "
            f"{pl.mission_time:.6g} s would take {steps:.3g} control periods, more than "
            f"{MAX_STEPS:g}; raise it to at least {pl.mission_time / MAX_STEPS:.3g} s")
    params = PlantParams.from_mission(ms)
    phases = build_phases(ms, pl)
    l0, w0 = ms.initial_length, ms.deploy_start_rate
    if math.isfinite(ms.torque_limit):
        initial = InitialConditions(0.0, SlingState(0.0, 0.0, 0.0, 0.0, l0, 0.0), 0.0)
    else:
        rest = SlingState(0.0, w0, 0.0, 0.0, l0, 0.0)
        first = phases[1](0.0, rest)
        # Eq. 39/42 is a small-angle law: on a short tether it can exceed 90 deg; saturate.
        s0 = rest._replace(phi=min(first.nominal_angle(0.0, rest), laws.HALF_PI))
        ke = kinetic_energy(params, s0)
        initial = InitialConditions(0.0 if ms.unlimited_power else ke / ms.power_limit, s0, ke)
    return MissionSetup(ms, pl, params, phases, initial)


class Resolution(NamedTuple):
    """The resolution of a measured state: one count of the winch's encoder (m) and
    of the hub's velocity (rad/s); a phase whose end is a length or a rate ends
    within it (a measured length never meets final_length to 1e-9)."""

    length: float = 0.0
    rate: float = 0.0


EXACT = Resolution()


class PhaseSequence:
    """The phases of a mission in order, each entered when its predecessor's end is
    reached, with a clock that a hold stops. The controller is one, on the states
    it answers; the supervisor tracks one on the states it measures, so both enter
    each phase on the same sample."""

    def __init__(self, setup: MissionSetup, resolution: Resolution = EXACT):
        self.setup = setup
        self.resolution = resolution
        self._index = -1
        self._phase: Phase | None = None
        self._start = 0.0
        self._held_since: float | None = None
        self._held_for = 0.0  # s the schedule's clock has stood still
        self.transitions: list[tuple[str, float]] = []  # (phase name, start time)

    @property
    def phase(self) -> str:
        """The name of the phase in force."""
        return self._phase.name if self._phase else INITIAL_SPIN

    @property
    def complete(self) -> bool:
        return self.phase == COMPLETE

    @property
    def aborted(self) -> bool:
        return self.phase == ABORTED

    @property
    def held(self) -> bool:
        return self._held_since is not None

    def hold(self, t: float) -> None:
        """Stop the schedule's clock at `t` (the controller holds the sling safely)."""
        if self._held_since is None and not self.aborted:
            self._held_since = t

    def resume(self, t: float) -> None:
        """Restart the schedule's clock where the hold stopped it."""
        if self._held_since is not None:
            self._start += t - self._held_since
            self._held_for += t - self._held_since
            self._held_since = None

    def abort(self, t: float) -> None:
        """End the mission for good."""
        if not self.aborted:
            self._held_since = None
            self._phase = aborted_phase()
            self.transitions.append((ABORTED, t))

    def overrun(self, t: float, s: SlingState) -> str | None:
        """Why the mission has run too long at `t` (None: it has not): its schedule's
        clock, holds not counted, past the run_time_limit of its plan, where the offline
        run stops too. A phase whose end the measured state never meets (a hub held just
        short of its final rate by a model error) would otherwise turn the motors on
        until someone stops them."""
        if not self.transitions or self.complete or self.aborted or self.held:
            return None
        ms, planned = self.setup.mission, self.setup.plan.mission_time
        elapsed = t - self.transitions[0][1] - self._held_for
        limit = run_time_limit(planned, ms.control_period)
        if elapsed <= limit:
            return None
        return (f"mission overrun: {elapsed:.6g} s on its schedule, beyond {limit:.6g} s "
                f"(3 x the planned {planned:.6g} s + 100 periods), in {self.phase} with the "
                f"hub at {s.theta_dot:.6g} of {ms.final_rate:.6g} rad/s and the tether at "
                f"{s.length:.6g} of {ms.final_length:.6g} m")

    def _advance(self, t: float, s: SlingState) -> None:
        self._index += 1
        factories = self.setup.phases
        self._phase = (factories[self._index](t, s) if self._index < len(factories)
                       else hold_phase(self.setup.mission, s))
        self._start = t
        self.transitions.append((self._phase.name, t))

    def update(self, t: float, s: SlingState) -> tuple[Phase, float]:
        """Enter the next phases whose predecessors have ended.

        Parameters
        ----------
        t : time (s). s : the state at t.

        Returns
        -------
        (Phase, tau)
            The phase in force and the time into it (s, on the schedule's clock).
        """
        if self._phase is None:
            self._advance(t, s)
        while self._phase.end.reached(t - self._start, s, self.resolution):
            self._advance(t, s)
        return self._phase, t - self._start
