"""The summary of a run, offline or measured: phases, mission time, tension peak
and energies, from a time series and the phase transitions. Used by the offline
simulators, the supervisor and the report alike."""
from __future__ import annotations

import math

import numpy as np

from .phases import MissionSetup
from .plant import Slack
from .timebase import on_grid
from .vocabulary import COMPLETE, INITIAL_SPIN


def summarize(setup: MissionSetup, series: dict[str, np.ndarray],
              transitions: list[tuple[str, float]], slack: Slack | None = None) -> dict:
    """Phases, mission time, tension peak and energies of a run.

    Parameters
    ----------
    setup : the mission's set-up (its plan and initial conditions).
    series : time series with at least t (s), tension (N), kinetic_energy,
        input_energy, braking_energy (J), theta_dot (rad/s), length (m).
    transitions : (phase name, start time s), in order.
    slack : where a simulation found the tether slack (and stopped); such a run is
        not complete. Nor is one whose schedule ended off its end state (the hub rate or
        length beyond END_STATE_TOL): its `end_state_missed` says by how much.

    Returns
    -------
    dict
        JSON-ready but for non-finite floats (see `jsonable`); times in s, energies
        in J, tension in N.
    """
    ms, pl = setup.mission, setup.plan
    starts = dict(transitions)
    # An ideal motor spins the rigid sling up before the run's first sample: the
    # mission began that long before it (0 s with a torque-limited motor).
    starts[INITIAL_SPIN] = transitions[0][1] - setup.initial.time
    names = [n for n, _ in transitions if n != COMPLETE]
    t = series["t"]
    phases = []
    for i, name in enumerate(names):
        end = starts.get(names[i + 1] if i + 1 < len(names) else COMPLETE, math.nan)
        energy = (np.interp(end if math.isfinite(end) else t[-1], t, series["input_energy"])
                  - (0.0 if i == 0 else np.interp(starts[name], t, series["input_energy"])))
        phases.append({"name": name, "start_s": on_grid(starts[name]),
                       "duration_s": on_grid(end - starts[name]), "input_energy_J": float(energy)})
    ended = COMPLETE in starts and slack is None  # the schedule ran to its end
    mission_time = starts.get(COMPLETE, math.nan) - starts[INITIAL_SPIN]
    at_end = int(np.searchsorted(t, starts[COMPLETE])) if ended else len(t) - 1
    at_end = min(at_end, len(t) - 1)
    missed = end_state_missed(ms, float(series["theta_dot"][at_end]),
                              float(series["length"][at_end])) if ended else None
    completed = ended and missed is None
    peak = int(np.argmax(series["tension"]))
    return {
        "scenario": ms.scenario,
        "unlimited_power": ms.unlimited_power,
        "deploy_law": ms.deploy_law if pl.damped or not ms.unlimited_power else None,
        "control_period_s": ms.control_period,
        "completed": completed,
        "mission_time_s": on_grid(mission_time),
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
        "end_state_missed": missed,
        "slack": None if slack is None else {"after_s": slack.time, "within_s": slack.span,
                                             "tension_N": slack.tension,
                                             "angle_rad": slack.angle,
                                             "reason": f"{slack.describe()}: the run stopped"},
    }


# A mission is complete only this close (relative) to its final hub rate and length:
# its schedule ending does not make a hub that lags or runs away arrive.
END_STATE_TOL = 0.01


def end_state_missed(ms, rate: float, length: float) -> str | None:
    """Why the state at the schedule's end is not the mission's end state, or None."""
    misses = [f"{name} {value:.6g} {unit} is {100 * (value / goal - 1):+.3g} % off {key} "
              f"{goal:.6g} {unit}"
              for name, key, unit, value, goal in (
                  ("hub rate", "final_rate", "rad/s", rate, ms.final_rate),
                  ("length", "final_length", "m", length, ms.final_length))
              if not abs(value / goal - 1.0) <= END_STATE_TOL]
    return ("the end state missed: " + "; ".join(misses)) if misses else None


def jsonable(value):
    """A summary for JSON, which has no NaN or infinity: those become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value
