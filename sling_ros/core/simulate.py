"""Offline simulators.

`simulate` is the closed-loop run: the stepping plant and the sampled mission
controller at the configured control period, exactly as the ROS simulator and
controller nodes run them (a ROS lockstep run can be checked against it step
for step). `simulate_continuous` is the continuous-time reference: the same
phases with their laws evaluated continuously, integrated by solve_ivp with an
event at each phase end.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from .config import Mission
from .errors import SlingError
from .model import (Plant, PlantParams, SlingState, accelerations, hub_torque_for,
                    kinetic_energy, tension)
from .planner import Plan, plan
from .scenarios import (COMPLETE, LENGTH_TOL, RATE_TOL, HubProfile, MissionController, Phase,
                        WinchSchedule, build_phases, hold_phase, initial_conditions)

COLUMNS = ("t", "theta", "theta_dot", "phi", "phi_dot", "length", "length_rate", "tension",
           "torque", "power", "kinetic_energy", "input_energy", "braking_energy", "phi_nominal",
           "phase")
PHASE_NAMES = ("initial_spin", "deployment", "final_spin", COMPLETE)  # "phase" column indexes this

Progress = Callable[[float, str], None]  # (sim time s, phase name)


@dataclass
class Run:
    """A finished run: time series (one array per COLUMNS entry) and its summary."""

    mission: Mission
    plan: Plan
    series: dict[str, np.ndarray]
    summary: dict
    method: str
    steps: int = 0
    transitions: list = field(default_factory=list)


def jsonable(value):
    """A summary for JSON, which has no NaN or infinity: those become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def sample_time(t0: float, k: int, dt: float) -> float:
    """Sim time of control step k, on the nanosecond grid of ROS stamps, so that a
    ROS run and the offline run evaluate the laws at the very same times."""
    return nanoseconds(t0 + k * dt) / 1e9


def nanoseconds(t: float) -> int:
    return round(t * 1e9)


def _timeout_after(pl: Plan, dt: float) -> float:
    """Stop a run that has not completed by then (the schedule failed to end)."""
    return 3.0 * pl.mission_time + 100.0 * dt


def simulate(ms: Mission, extend: float = 0.0, progress: Progress | None = None,
             progress_every: int = 2000) -> Run:
    """Closed-loop offline run at ms.control_period; `extend` s are run after completion."""
    pl = plan(ms)
    ic = initial_conditions(ms, pl)
    plant = Plant(PlantParams.from_mission(ms), ic.state, ic.input_energy)
    ctrl = MissionController(ms, pl)
    dt, t_limit = ms.control_period, ic.time + _timeout_after(pl, ms.control_period)
    rows: list[tuple] = []
    stop_at = math.inf
    k = 0
    while True:
        t = sample_time(ic.time, k, dt)
        meas = plant.measure()
        cmd = ctrl.command(t, meas.state)
        rows.append((t, *meas.state, meas.tension, meas.torque, meas.power, meas.kinetic_energy,
                     meas.input_energy, meas.braking_energy, cmd.phi_nominal,
                     PHASE_NAMES.index(cmd.phase)))
        if ctrl.complete and stop_at == math.inf:
            stop_at = t + extend
        if t >= stop_at - 1e-9 * dt or (stop_at == math.inf and t > t_limit):
            break
        if progress and k % progress_every == 0:
            progress(t, cmd.phase)
        plant.step(dt, cmd.torque, cmd.winch_rate)
        k += 1
    series = {c: np.array(col) for c, col in zip(COLUMNS, zip(*rows))}
    return Run(ms, pl, series, summarize(ms, pl, series, ctrl.transitions), "closed_loop", k,
               ctrl.transitions)


def summarize(ms: Mission, pl: Plan, series: dict[str, np.ndarray],
              transitions: list[tuple[str, float]]) -> dict:
    """Phases, mission time, tension peak and energies of a run."""
    starts = dict(transitions)
    # An ideal motor spins the rigid sling up before the run's first sample: the
    # mission began that long before it (0 s with a torque-limited motor).
    starts["initial_spin"] = transitions[0][1] - initial_conditions(ms, pl).time
    names = [n for n, _ in transitions if n != COMPLETE]
    t = series["t"]
    phases = []
    for i, name in enumerate(names):
        end = starts.get(names[i + 1] if i + 1 < len(names) else COMPLETE, math.nan)
        energy = (np.interp(end if math.isfinite(end) else t[-1], t, series["input_energy"])
                  - (0.0 if i == 0 else np.interp(starts[name], t, series["input_energy"])))
        phases.append({"name": name, "start_s": starts[name], "duration_s": end - starts[name],
                       "input_energy_J": float(energy)})
    completed = COMPLETE in starts
    mission_time = starts.get(COMPLETE, math.nan) - starts["initial_spin"]
    at_end = int(np.searchsorted(t, starts[COMPLETE])) if completed else len(t) - 1
    at_end = min(at_end, len(t) - 1)
    peak = int(np.argmax(series["tension"]))
    return {
        "scenario": ms.scenario,
        "unlimited_power": ms.unlimited_power,
        "deploy_law": None if ms.unlimited_power else ms.deploy_law,
        "control_period_s": ms.control_period,
        "completed": completed,
        "mission_time_s": mission_time,
        "phases": phases,
        "peak_tension_N": float(series["tension"][peak]),
        "peak_tension_time_s": float(t[peak]),
        "nominal_tension_N": pl.nominal_tension,
        "final_kinetic_energy_J": float(series["kinetic_energy"][at_end]),
        "input_energy_J": float(series["input_energy"][at_end]),
        "tether_braking_energy_J": float(series["braking_energy"][at_end]),
        "final_hub_rate_rad_s": float(series["theta_dot"][at_end]),
        "final_length_m": float(series["length"][at_end]),
        "run_end_s": float(t[-1]),
    }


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
        if isinstance(ph.winch, WinchSchedule):
            u = ph.winch.rate(tau)
        else:
            u = ph.winch.rate(tau, s)
        return max(-params.winch_rate_limit, min(params.winch_rate_limit, u))

    def hub(tau, s, lacc):
        """(torque, theta_ddot) of the hub law."""
        if isinstance(ph.hub, HubProfile):  # the profile, and a rate error decaying at 1/period
            correction = (ph.hub.rate(tau) - s.theta_dot) / period
            torque = hub_torque_for(params, s, ph.hub.accel(tau) + correction, lacc)
        else:
            torque = ph.hub.power / s.theta_dot
        torque = max(-params.torque_limit, min(params.torque_limit, torque))
        if abs(torque * s.theta_dot) > params.power_limit:
            torque = math.copysign(params.power_limit / abs(s.theta_dot), torque)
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


def simulate_continuous(ms: Mission, extend: float = 0.0, rtol: float = 1e-10,
                        samples_per_period: int = 1) -> Run:
    """Continuous-time reference run (solve_ivp, DOP853, an event at every phase end)."""
    if math.isfinite(ms.winch_accel_limit):
        raise SlingError("the continuous reference models an ideal winch: set "
                         "winch_accel_limit to .inf")
    pl = plan(ms)
    ic = initial_conditions(ms, pl)
    params = PlantParams.from_mission(ms)
    lf = ms.final_length
    factories = build_phases(ms, pl)
    t, s = ic.time, ic.state
    y = [*s[:5], ic.input_energy, 0.0]
    transitions: list[tuple[str, float]] = []
    chunks = []
    t_limit = t + _timeout_after(pl, ms.control_period)
    index = 0
    while True:
        if index < len(factories):
            ph = factories[index](t, s)
        else:
            ph = hold_phase(ms, s.length)
        transitions.append((ph.name, t))
        index += 1
        if ph.done(0.0, s, lf) and ph.name != COMPLETE:
            continue
        rhs, evaluate = _continuous_rhs(params, ph, t, ms.control_period)
        reeling = evaluate(t, y)[0]  # an ideal winch steps to the phase's rate: book the impulse
        y[6] += kinetic_energy(params, s) - kinetic_energy(params, reeling)
        s = reeling
        kind, value = ph.end
        if kind == "never":
            t_end = t + extend
            events = None
        else:
            t_end = t_limit
            # A schedule ends when its nominal length does: integration error must not
            # leave the state a hair short of final_length, waiting forever.
            schedule = ph.winch.length if isinstance(ph.winch, WinchSchedule) else None
            target = {"length": lambda tt, yy, t0=t: max(
                          yy[4], schedule(tt - t0) if schedule else -math.inf)
                      - value + LENGTH_TOL * lf,
                      "rate": lambda tt, yy: yy[1] - value * (1.0 - RATE_TOL),
                      "time": lambda tt, yy, t0=t: tt - t0 - value}[kind]
            target.terminal, target.direction = True, 1
            events = [target]
        if t_end > t:
            step = ms.control_period / samples_per_period
            grid = np.arange(t, t_end, step)
            sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", rtol=rtol, atol=1e-9,
                            events=events, dense_output=True)
            if sol.status < 0:
                raise SlingError(f"continuous reference failed in {ph.name}: {sol.message}")
            t_stop = sol.t[-1]
            grid = grid[grid < t_stop]
            for tt in [*grid, t_stop]:
                yy = sol.sol(tt)
                st, torque, _, ten, _ = evaluate(tt, yy)
                chunks.append((tt, *st, ten, torque, torque * st.theta_dot,
                               kinetic_energy(params, st), yy[5], yy[6],
                               ph.nominal_angle(tt - transitions[-1][1], st),
                               PHASE_NAMES.index(ph.name)))
            y = list(sol.y[:, -1])
            t = t_stop
            s = evaluate(t, y)[0]
            if events and not sol.t_events[0].size:
                break  # timed out
        if ph.name == COMPLETE:
            break
    series = {c: np.array(col) for c, col in zip(COLUMNS, zip(*chunks))}
    return Run(ms, pl, series, summarize(ms, pl, series, transitions), "continuous", 0,
               transitions)
