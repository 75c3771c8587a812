"""Offline simulators.

`simulate` is the closed-loop run: the stepping plant and the sampled mission
controller at the configured control period, exactly as the ROS simulator and
controller nodes run them (a ROS lockstep run can be checked against it step
for step). `simulate_continuous` is the continuous-time reference: the same
phases with their laws evaluated continuously, integrated by solve_ivp with an
event at each phase end.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .config import Mission
from .controller import MissionController
from .dynamics import (PlantParams, SlingState, accelerations, hub_swing_frequency,
                       hub_torque_for, kinetic_energy, tension)
from .errors import SlingError
from .phases import (HubProfile, HubTorque, MissionSetup, Phase, WinchSchedule, build_phases,
                     hold_phase, prepare)
from .plant import WRAP_ANGLE, Slack, limit
from .planner import Plan
from .summary import summarize
from .timebase import run_time_limit, sample_time
from .vocabulary import COMPLETE, PHASES

COLUMNS = ("t", "theta", "theta_dot", "phi", "phi_dot", "length", "length_rate", "tension",
           "torque", "power", "kinetic_energy", "input_energy", "braking_energy", "phi_nominal",
           "phase")  # "phase" indexes vocabulary.PHASES
UNITS = dict(zip(COLUMNS, ("s", "rad", "rad/s", "rad", "rad/s", "m", "m/s", "N", "N*m", "W", "J",
                           "J", "J", "rad", "")))

Progress = Callable[[float, str], None]  # (sim time s, phase name)


def state_at(series: dict[str, np.ndarray], k: int) -> SlingState:
    """The state of a run's sample `k` (its series' state columns)."""
    return SlingState(*(float(series[c][k]) for c in SlingState._fields))


@dataclass(frozen=True)
class Disturbance:
    """What the controller does not know of the sling it runs: the plant's payload mass
    and hub inertia off the mission's by these fractions, commands that act `delay`
    control periods after the state they answer (the first command is held until then,
    as a rig holds its initial state), and a tether angle measured `angle_bias` off
    (an angle encoder zeroed within a count: up to one count, 1.5 mrad at 4096 per
    turn, and the model then misjudges the tether's torque on the hub)."""

    mass_error: float = field(default=0.0, metadata={"unit": ""})
    inertia_error: float = field(default=0.0, metadata={"unit": ""})
    delay: int = field(default=0, metadata={"unit": "periods"})
    angle_bias: float = field(default=0.0, metadata={"unit": "rad"})

    def __post_init__(self):
        for name in ("mass_error", "inertia_error"):
            if not -1.0 < getattr(self, name) < math.inf:
                raise SlingError(f"{name} = {getattr(self, name)!r}: a fraction in (-1, .inf)")
        if not (isinstance(self.delay, int) and self.delay >= 0):
            raise SlingError(f"delay = {self.delay!r}: a whole number of periods >= 0")
        if not math.isfinite(self.angle_bias):
            raise SlingError(f"angle_bias = {self.angle_bias!r}: a finite angle (rad)")

    def plant(self, p: PlantParams) -> PlantParams:
        """The disturbed plant of the sling `p`."""
        return dataclasses.replace(p, payload_mass=p.payload_mass * (1.0 + self.mass_error),
                                   hub_inertia=p.hub_inertia * (1.0 + self.inertia_error))


@dataclass
class Run:
    """A finished run: time series (one array per COLUMNS entry) and its summary."""

    mission: Mission
    plan: Plan
    series: dict[str, np.ndarray]
    summary: dict
    method: str
    steps: int = 0  # control steps (closed loop)
    transitions: list = field(default_factory=list)
    evaluations: int = 0  # right-hand-side evaluations of the solver (continuous)


def simulate(ms: Mission | MissionSetup, extend: float = 0.0, progress: Progress | None = None,
             progress_every: int = 2000, disturbance: Disturbance = Disturbance()) -> Run:
    """Closed-loop offline run at the mission's control period.

    Parameters
    ----------
    ms : the mission, or its MissionSetup.
    extend : seconds run on after completion, holding the final state.
    progress : called every `progress_every` steps with (sim time s, phase).
    disturbance : a plant other than the controller's model, late commands.

    Returns
    -------
    Run
        The series (one sample per control period) and the summary.
    """
    setup = prepare(ms)
    ms, pl, ic = setup.mission, setup.plan, setup.initial
    plant = setup.plant(disturbance.plant(setup.params))
    ctrl = MissionController(setup)
    dt = ms.control_period
    in_transit: deque = deque()  # commands on their way to the plant
    rows: list[tuple] = []
    stop_at = math.inf
    slack = None
    k = 0
    while True:
        t = sample_time(ic.time, k, dt)
        meas = plant.measure()
        cmd = ctrl.command(t, meas.state._replace(phi=meas.state.phi + disturbance.angle_bias))
        rows.append((t, *meas.state, meas.tension, meas.torque, meas.power, meas.kinetic_energy,
                     meas.input_energy, meas.braking_energy, cmd.phi_nominal,
                     PHASES.index(cmd.phase)))
        if meas.tension < 0.0:  # slack at this sample (the first: the start was slack)
            slack = Slack(t, 0.0, meas.tension)
            break
        if ctrl.complete and stop_at == math.inf:  # (completed as the last command acts)
            stop_at = dict(ctrl.transitions)[COMPLETE] + extend
        if t >= stop_at - 1e-9 * dt or (stop_at == math.inf and ctrl.overrun(t, meas.state)):
            break
        if progress and k % progress_every == 0:
            progress(t, cmd.phase)
        in_transit.append(cmd)
        acting = in_transit.popleft() if len(in_transit) > disturbance.delay else in_transit[0]
        plant.step(dt, acting.torque, acting.winch_rate)
        k += 1
        slack = plant.slack(t, dt)
        if slack:  # the taut-tether model ends here: so does the run
            break
    series = {c: np.array(col) for c, col in zip(COLUMNS, zip(*rows))}
    return Run(ms, pl, series, summarize(setup, series, ctrl.transitions, slack), "closed_loop",
               k, ctrl.transitions)


def warm_up(setup: MissionSetup, steps: int = 3) -> None:
    """A few throw-away closed-loop steps, so that the compiled kernel is loaded now
    (about 10 ms over its first calls) rather than on a realtime loop's first
    commands, where it once tripped a 1 kHz run as a silent controller."""
    ic, dt, p = setup.initial, setup.mission.control_period, setup.params
    plant = setup.plant()
    ctrl = MissionController(setup)
    for k in range(steps):
        cmd = ctrl.command(sample_time(ic.time, k, dt), plant.measure().state)
        plant.step(dt, cmd.torque, cmd.winch_rate)
    hub_swing_frequency(p.payload_mass, p.hub_radius, p.hub_inertia, ic.state.length, 1.0)
    kinetic_energy(p, ic.state)


# ------------------------------------------------------------- continuous reference
def _continuous_rhs(params: PlantParams, ph: Phase, t_start: float, period: float):
    """Right-hand side of y = (theta, theta_dot, phi, phi_dot, L, E_in, E_brake) in one phase.

    The winch rate is an algebraic function of (tau, state); L_ddot, needed by the hub
    equation and the tension, is its time derivative along the motion. For a
    feedback law that derivative depends on the accelerations, which depend on
    L_ddot linearly, so it is solved from two central differences.
    """
    h_fd = 1e-4  # s, finite-difference step for rates' time derivatives

    def winch_rate(tau, s):
        """The law's rate, limited as the plant limits it. The reel's end stop is left
        out (length -inf): the deployment's event ends the phase at final_length, and
        applied at trial points beyond it the stop would only put a kink inside the
        step that ends the phase."""
        u = ph.winch.rate(tau) if isinstance(ph.winch, WinchSchedule) else ph.winch.rate(tau, s)
        return limit(params, 0.0, u, s.theta_dot, -math.inf).winch_rate

    def hub(tau, s, lacc):
        """(torque, theta_ddot) of the hub law."""
        if isinstance(ph.hub, HubProfile):  # the profile, and a rate error decaying at 1/period
            correction = (ph.hub.rate(tau) - s.theta_dot) / period
            torque = hub_torque_for(params, s, ph.hub.accel(tau) + correction, lacc)
        elif isinstance(ph.hub, HubTorque):
            torque = ph.hub.torque(tau, s)
        else:
            torque = ph.hub.power / s.theta_dot
        torque = limit(params, torque, 0.0, s.theta_dot, s.length).torque
        return torque, accelerations(params, s, torque, lacc)[0]

    def rates(tau, s, lacc):
        torque, wdd = hub(tau, s, lacc)
        _, phdd = accelerations(params, s, torque, lacc)
        return torque, (s.theta_dot, wdd, s.phi_dot, phdd, s.length_rate)

    def length_accel(tau, s):
        if isinstance(ph.winch, WinchSchedule):
            # one-sided, from inside the phase: a schedule may end (kink) at the phase end
            if tau < h_fd:
                return (winch_rate(tau + h_fd, s) - winch_rate(tau, s)) / h_fd
            return (winch_rate(tau, s) - winch_rate(tau - h_fd, s)) / h_fd

        def diff(lacc):
            _, xd = rates(tau, s, lacc)
            fwd = SlingState(*(a + h_fd * b for a, b in zip(s[:5], xd)), 0.0)
            bwd = SlingState(*(a - h_fd * b for a, b in zip(s[:5], xd)), 0.0)
            return (winch_rate(tau + h_fd, fwd) - winch_rate(tau - h_fd, bwd)) / (2 * h_fd)
        d0 = diff(0.0)
        return d0 / (1.0 - (diff(1.0) - d0))

    def evaluate(t, y):
        tau = t - t_start
        s = SlingState(y[0], y[1], y[2], y[3], y[4], 0.0)
        s = s._replace(length_rate=winch_rate(tau, s))
        lacc = length_accel(tau, s)
        torque, xd = rates(tau, s, lacc)
        ten = tension(params, s, xd[1], lacc)
        return s, torque, lacc, ten, xd

    def rhs(t, y):
        s, torque, _, ten, xd = evaluate(t, y)
        return [*xd, torque * s.theta_dot, ten * s.length_rate]

    return rhs, evaluate


def simulate_continuous(ms: Mission | MissionSetup, extend: float = 0.0, rtol: float = 1e-10,
                        samples_per_period: int = 1) -> Run:
    """Continuous-time reference run (solve_ivp, DOP853, an event at every phase end).

    Parameters
    ----------
    ms : the mission (ideal winch only), or its MissionSetup.
    extend : seconds run on after completion.
    rtol : solve_ivp's relative tolerance.
    samples_per_period : output samples per control period.
    """
    setup = prepare(ms)
    ms, pl, ic, params = setup.mission, setup.plan, setup.initial, setup.params
    if math.isfinite(ms.winch_accel_limit):
        raise SlingError("the continuous reference models an ideal winch: set "
                         "winch_accel_limit to .inf")
    if setup.docked:
        raise SlingError("the continuous reference models the tether free from the start: "
                         "set spin_up to free (or torque_limit to .inf)")
    factories = build_phases(ms, pl, sampled=False)
    t, s = ic.time, ic.state
    y = [*s[:5], ic.input_energy, 0.0]
    transitions: list[tuple[str, float]] = []
    chunks = []
    evaluations = 0
    t_limit = t + run_time_limit(pl.mission_time, ms.control_period)
    index = 0
    slack = None
    while True:
        ph = factories[index](t, s) if index < len(factories) else hold_phase(ms, s)
        transitions.append((ph.name, t))
        index += 1
        if ph.end.reached(0.0, s):
            continue
        rhs, evaluate = _continuous_rhs(params, ph, t, ms.control_period)
        reeling = evaluate(t, y)[0]  # an ideal winch steps to the phase's rate: book the impulse
        y[6] += kinetic_energy(params, s) - kinetic_energy(params, reeling)
        s = reeling
        event = ph.event(t)
        t_end, events = (t + extend, []) if event is None else (t_limit, [event])

        def slackening(tt, yy):  # the tension, falling through 0: the model's end
            return evaluate(tt, yy)[3]
        slackening.terminal, slackening.direction = True, -1.0

        def wrapping(tt, yy):  # the angle, reaching WRAP_ANGLE: the tether on the hub
            return WRAP_ANGLE - abs(yy[2])
        wrapping.terminal, wrapping.direction = True, -1.0
        events += [slackening, wrapping]

        def row(tt, yy):
            st, torque, _, ten, _ = evaluate(tt, yy)
            return (tt, *st, ten, torque, torque * st.theta_dot, kinetic_energy(params, st),
                    yy[5], yy[6], ph.nominal_angle(tt - transitions[-1][1], st),
                    PHASES.index(ph.name))
        if slackening(t, y) < 0.0:  # slack as the phase begins
            chunks.append(row(t, y))
            slack = Slack(t, 0.0, chunks[-1][7])
            break
        if t_end > t:
            step = ms.control_period / samples_per_period
            grid = np.arange(t, t_end, step)
            sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", rtol=rtol, atol=1e-9,
                            events=events, dense_output=True)
            if sol.status < 0:
                raise SlingError(f"continuous reference failed in {ph.name}: {sol.message}")
            evaluations += sol.nfev
            t_stop = sol.t[-1]
            grid = grid[grid < t_stop]
            chunks.extend(row(tt, sol.sol(tt)) for tt in [*grid, t_stop])
            y = list(sol.y[:, -1])
            t = t_stop
            s = evaluate(t, y)[0]
            if sol.t_events[-2].size or sol.t_events[-1].size:
                slack = Slack(float(t), 0.0, chunks[-1][7],
                              y[2] if sol.t_events[-1].size else None)
                break
            if event is not None and not sol.t_events[0].size:
                break  # timed out
        if ph.name == COMPLETE:
            break
    series = {c: np.array(col) for c, col in zip(COLUMNS, zip(*chunks))}
    return Run(ms, pl, series, summarize(setup, series, transitions, slack), "continuous", 0,
               transitions, evaluations)
