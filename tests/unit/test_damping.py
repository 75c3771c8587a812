"""The damped deployment (core/damping.py): the issue's goals on the Fig. 2 sling, the
law's exact linearization, its reference, its convergence from disturbed starts, the
continuous reference, and the mission keys' errors."""
import dataclasses
import math

import numpy as np
import pytest

from sling_ros.core.config import ConfigError
from sling_ros.core.damping import (STOP_ANGLE, damped_rate, mission_gains, mission_reference,
                                    settling_ramp, settling_start_rate)
from sling_ros.core.dynamics import PlantParams, SlingState, accelerations, hub_torque_for
from sling_ros.core.errors import InfeasibleError
from sling_ros.core.phases import prepare
from sling_ros.core.simulate import Disturbance, simulate, simulate_continuous
from tests.conftest import closed_loop, mission

DAMPED = {"deploy_law": "damped"}
EXTEND = 4400.0  # s after the deployment: the window
FIG4_DEPLOYMENT = 1966.0  # s: the open-loop beta ramp's deployment (Fig. 4), the bar to beat


def deployment_end(run) -> float:
    dep = next(p for p in run.summary["phases"] if p["name"] == "deployment")
    return dep["start_s"] + dep["duration_s"]


def residual_libration(run, after: float) -> float:
    """The largest tether angle (rad) from `after` s past the deployment to the run's end."""
    s = run.series
    return float(np.abs(s["phi"][s["t"] >= deployment_end(run) + after]).max())


def test_fig2_meets_the_goals():
    run = closed_loop("paper_fig2", EXTEND, **DAMPED)
    sm = run.summary
    assert sm["completed"] and sm["deploy_law"] == "damped"
    assert sm["run_end_s"] == pytest.approx(deployment_end(run) + EXTEND)
    assert sm["peak_tension_N"] <= 1.05 * sm["nominal_tension_N"]
    assert residual_libration(run, run.mission.libration_period) <= math.radians(0.5)
    assert deployment_end(run) <= FIG4_DEPLOYMENT
    assert sm["final_length_m"] == pytest.approx(20000.0)
    dep = run.series["t"] <= deployment_end(run)
    assert run.series["length_rate"][dep].min() >= 0.0  # the reel never reverses


def test_the_open_loop_law_librates_where_the_damped_one_does_not():
    free = closed_loop("paper_fig2", EXTEND)  # Eq. 7 at a constant angle: Fig. 2
    damped = closed_loop("paper_fig2", EXTEND, **DAMPED)
    assert residual_libration(free, 0.0) > 100.0 * residual_libration(damped, 0.0)
    assert free.summary["peak_tension_N"] > 1.4 * damped.summary["peak_tension_N"]


def test_the_law_linearizes_the_angle_exactly():
    """At the hub's constant rate (the torque of theta_ddot = 0) and the reel rate of the
    law, corrected Eq. 36a gives phi_ddot = -2 w phi_dot - w^2 (phi - phi_d) while the
    reference holds deploy_angle and the length is on it: critically damped at w."""
    ms = mission("paper_fig2", **DAMPED)
    ref, gains, p = mission_reference(ms), mission_gains(ms), PlantParams.from_mission(ms)
    w, rate = gains.bandwidth, ms.deploy_start_rate
    rng = np.random.default_rng(3)
    for tau in rng.uniform(0.0, ref.ramp_start, 20):
        phi_d, _, _, length = ref.at(tau)
        phi = phi_d - rng.uniform(0.0, 0.5)
        phi_dot = rng.uniform(-2e-3, 2e-3)
        s = SlingState(0.0, rate, phi, phi_dot, length, 0.0)
        s = s._replace(length_rate=damped_rate(ref, gains, ms.hub_radius, tau, s))
        theta_ddot, phi_ddot = accelerations(p, s, hub_torque_for(p, s, 0.0), 0.0)
        assert theta_ddot == pytest.approx(0.0, abs=1e-15)
        assert phi_ddot == pytest.approx(-2.0 * w * phi_dot - w * w * (phi - phi_d), rel=1e-9)


def test_the_reference_ends_at_rest_within_its_limits():
    ms = mission("paper_fig2", **DAMPED)
    ref = mission_reference(ms)
    rp = ref.ramp
    ceiling = (1.0 + ms.damping_tension_margin) * ms.payload_mass * ms.final_rate ** 2 * (
        ms.final_length + ms.hub_radius)
    assert ref.ramp_start > 0.0 and ref.peak_tension <= ceiling
    assert rp.phi[0] == ms.deploy_angle and rp.phi[-1] == pytest.approx(0.0, abs=1e-12)
    for series in (rp.phi_dot, rp.phi_ddot):  # the angle starts and stops with no rate
        assert series[0] == pytest.approx(0.0, abs=1e-12)
        assert series[-1] == pytest.approx(0.0, abs=1e-12)
    assert rp.length_rate[-1] == pytest.approx(0.0, abs=1e-9)  # the reel stops as it ends
    past_the_stop = rp.length[-1] - ms.final_length  # what the length loop turns into
    assert past_the_stop * mission_gains(ms).length_gain == pytest.approx(STOP_ANGLE)
    assert rp.length_rate.min() >= -1e-6 * rp.length_rate.max()
    start = ref.at(0.0)
    assert start[0] == ms.deploy_angle and start[3] == ms.initial_length
    assert ref.at(ref.duration + 1.0) == (0.0, 0.0, 0.0, rp.length[-1])


def test_a_tighter_tension_margin_takes_longer():
    times = [mission_reference(mission("paper_fig2", **DAMPED, damping_tension_margin=m)).duration
             for m in (0.02, 0.04, 0.1)]
    assert times[0] > times[1] > times[2]


@pytest.mark.parametrize("phi_error,phi_dot", [(-0.2, 0.0), (-0.2, 2e-3), (0.0, -2e-3),
                                               (-0.5, 0.0)])
def test_a_disturbed_start_still_ends_without_libration(phi_error, phi_dot):
    """The tether released off its nominal angle, or swinging: the open-loop law would
    carry that libration on; the damped law absorbs it during the deployment. (Released
    at 90 deg swinging outward, it wraps on the hub within seconds: no law's case.)"""
    setup = prepare(mission("paper_fig2", **DAMPED))
    ic = setup.initial
    state = ic.state._replace(phi=ic.state.phi + phi_error, phi_dot=phi_dot)
    run = simulate(dataclasses.replace(setup, initial=ic._replace(state=state)), extend=EXTEND)
    assert run.summary["completed"]
    assert run.summary["peak_tension_N"] <= 1.05 * run.summary["nominal_tension_N"]
    assert residual_libration(run, run.mission.libration_period) <= math.radians(0.5)


def test_sampled_law_converges_to_the_continuous_reference():
    ms = mission("paper_fig2", **DAMPED)
    cont = simulate_continuous(ms, samples_per_period=4)  # fine enough to interpolate
    assert cont.summary["completed"]
    end = cont.summary["mission_time_s"]
    errors = []  # (angle rad, length m) before the stop
    for dt in (1.0, 0.5, 0.25):
        run = simulate(ms.replace(control_period=dt))
        s = run.series
        before = s["t"] < min(end, run.summary["mission_time_s"]) - 10.0
        errors.append(np.array([
            np.abs(s[k][before] - np.interp(s["t"][before], cont.series["t"], cont.series[k])
                   ).max() for k in ("phi", "length")]))
        assert run.summary["mission_time_s"] == pytest.approx(end, abs=3.0 * dt)
        assert run.summary["peak_tension_N"] == pytest.approx(cont.summary["peak_tension_N"],
                                                              rel=5e-3)
    assert errors[0][0] < 3e-3 and errors[0][1] < 10.0
    assert np.all(errors[0] > 3.0 * errors[1]) and np.all(errors[1] > 3.0 * errors[2])


def test_scenario_b_deploys_damped_then_spins_up():
    run = closed_loop("paper_fig2", 0.0, scenario="B", deploy_start_rate=0.025,
                      damping_tension_margin=0.1, **DAMPED)
    assert run.summary["completed"]
    assert run.summary["final_hub_rate_rad_s"] == pytest.approx(0.05, rel=1e-3)
    assert run.summary["final_length_m"] == pytest.approx(20000.0)


@pytest.mark.parametrize("overrides,words", [
    ({"scenario": "C", "deploy_end_rate": 0.04, "deploy_start_rate": 0.02},
     ["deploy_law = damped", "scenario C"]),
    ({"beta": 0.5}, ["beta = 0.5", "beta must be 0"]),
    ({"damping_tension_margin": 0.0}, ["damping_tension_margin"]),
    ({"damping_bandwidth": -1.0}, ["damping_bandwidth"]),
])
def test_keys_out_of_the_laws_reach_are_refused(overrides, words):
    with pytest.raises(ConfigError) as err:
        mission("paper_fig2", **DAMPED, **overrides)
    for w in words:
        assert w in str(err.value), str(err.value)


def test_a_margin_no_ramp_can_keep_is_named():
    """The tabletop's short tether cannot turn its angle to 0 within 4 % of the final
    tension from where its deployment starts."""
    with pytest.raises(InfeasibleError, match="damping_tension_margin"):
        mission_reference(mission("lab_ideal", **DAMPED, beta=0.0))


@pytest.mark.parametrize("name", ["paper_fig5", "paper_fig6"])
def test_the_open_loop_at_constrained_power_is_already_as_short_as_its_energy_allows(name):
    """Why the damped law's constrained-power goal cannot be met in full
    (msg_docs/damped_deployment.md, Limits): the open-loop run draws the full power from
    start to end, and its reel brakes the kinetic energy the deployment stores, as any
    law deploying at that hub rate must; it leaves the tether librating at its
    power-limited angle, under 0.25 deg."""
    run = simulate(mission(name), extend=2000.0)
    ms, s, series = run.mission, run.summary, run.series
    assert s["completed"]
    assert s["input_energy_J"] == pytest.approx(ms.power_limit * s["mission_time_s"], rel=1e-4)
    end = int(np.searchsorted(series["t"], s["mission_time_s"]))
    w, m, r, lf = series["theta_dot"][end], ms.payload_mass, ms.hub_radius, ms.final_length
    if name == "paper_fig6":  # deployed at deploy_start_rate, then spun up without braking
        w = ms.deploy_start_rate
    stored = 0.5 * m * w * w * ((lf + r) ** 2 - (ms.initial_length + r) ** 2)
    assert s["tether_braking_energy_J"] == pytest.approx(stored, rel=1e-4)  # to O(phi^2)
    after = np.abs(series["phi"][end:])
    assert math.radians(0.2) < after.max() < math.radians(0.25)


# ------------------------------------------------ constrained power: the settling ramp
def after_mission(run) -> np.ndarray:
    """The tether angle (rad) from the mission's end on (the sling held)."""
    return run.series["phi"][run.series["t"] >= dict(run.transitions)["complete"]]


def phase(run, name: str) -> dict:
    return next(p for p in run.summary["phases"] if p["name"] == name)


@pytest.mark.parametrize("name", ["paper_fig5", "paper_fig6"])
def test_at_constrained_power_the_damped_law_leaves_the_tether_at_rest(name):
    """The open loop ends with the torque cut at the final rate and the tether left
    librating at the angle that carried it (0.22 deg); the damped law deploys as the
    open loop does, spins up at full power, then ramps the torque down to 0 as the
    sling reaches its final rate."""
    free = simulate(mission(name, deploy_law="measured"), extend=2000.0)
    run = simulate(mission(name, **DAMPED), extend=2000.0)
    ms, sm = run.mission, run.summary
    assert sm["completed"] and sm["final_length_m"] == pytest.approx(ms.final_length)
    assert sm["final_hub_rate_rad_s"] == pytest.approx(ms.final_rate, rel=1e-4)
    assert [p["name"] for p in sm["phases"]][-2:] == ["final_spin", "settling"]
    free_left = np.abs(after_mission(free)).max()
    assert free_left > math.radians(0.2)
    assert np.abs(after_mission(run)).max() < 1e-3 * free_left
    assert sm["peak_tension_N"] <= 1.001 * sm["nominal_tension_N"]
    assert run.transitions[2][1] == free.transitions[2][1]  # the same deployment
    # full power throughout but for half the ramp (the area under 1 - S)
    unused = sm["mission_time_s"] - sm["input_energy_J"] / ms.power_limit
    assert unused == pytest.approx(0.5 * phase(run, "settling")["duration_s"], rel=0.05)


def test_the_settling_agrees_with_its_continuous_reference():
    ms = mission("paper_fig6", **DAMPED)
    cont, run = simulate_continuous(ms, extend=2000.0), simulate(ms, extend=2000.0)
    assert cont.summary["completed"]
    assert phase(run, "settling")["duration_s"] == pytest.approx(
        phase(cont, "settling")["duration_s"], abs=ms.control_period)
    assert run.summary["final_hub_rate_rad_s"] == pytest.approx(
        cont.summary["final_hub_rate_rad_s"], rel=2e-5)
    for r in (run, cont):
        assert np.abs(after_mission(r)).max() < math.radians(1e-3)


@pytest.mark.parametrize("disturbance", [
    Disturbance(mass_error=0.2), Disturbance(mass_error=-0.2), Disturbance(inertia_error=0.5),
    Disturbance(inertia_error=-0.5), Disturbance(delay=2)], ids=str)
def test_the_settling_holds_under_the_robustness_disturbances(disturbance):
    """A payload or hub other than the model, commands two periods late: the ramp is
    sized on the rate measured at its start, and the settled sling is held by a
    gentle torque, so each ends on the final rate with the tether at rest."""
    ms = mission("paper_fig6", command_delay=disturbance.delay, **DAMPED)
    run = simulate(ms, extend=2000.0, disturbance=disturbance)
    assert run.summary["completed"]
    assert run.summary["final_hub_rate_rad_s"] == pytest.approx(ms.final_rate, rel=3e-4)
    assert np.abs(after_mission(run)).max() < math.radians(1e-3)


def test_the_settling_ramp_lands_on_the_final_rate():
    """From the planned hand-over rate the ramp is the shortest one and needs no brake;
    from further down it is longer, from nearer the final rate it brakes what its
    shortest area would gain too much; each starts at the full power's torque and
    ends at 0, both without a step, with the sling on the final rate."""
    inertia, shortest, power, wf = 4.2e11, 194.0, 5000.0, 0.05
    w_b = settling_start_rate(inertia, shortest, power, wf)
    planned = settling_ramp(inertia, shortest, power, w_b, wf)
    assert planned.duration == pytest.approx(shortest) and planned.brake == pytest.approx(
        0.0, abs=1e-9 * planned.torque0)
    longer = settling_ramp(inertia, shortest, power, w_b - 1e-4, wf)
    assert longer.duration > 2.0 * shortest and longer.brake == 0.0
    nearer = settling_ramp(inertia, shortest, power, 0.5 * (w_b + wf), wf)
    assert nearer.duration == shortest and 0.0 < nearer.brake < 0.5 * nearer.torque0
    for ramp, rate0 in ((planned, w_b), (longer, w_b - 1e-4), (nearer, 0.5 * (w_b + wf))):
        h = 1e-6 * ramp.duration
        assert ramp.torque(0.0) == pytest.approx(power / rate0, rel=1e-12)
        assert ramp.torque(h) == pytest.approx(ramp.torque(0.0), rel=1e-9)  # no step, no kink
        assert abs(ramp.torque(ramp.duration - h)) < 1e-9 * ramp.torque0
        tau = np.linspace(0.0, ramp.duration, 20001)  # the rigid sling spun by the ramp
        torque = np.array([ramp.torque(t) for t in tau])
        gained = float(np.sum(0.5 * (torque[1:] + torque[:-1]) * np.diff(tau))) / inertia
        assert gained == pytest.approx(wf - rate0, rel=1e-8)  # the gap, to the rule's error


def test_a_shorter_settling_trades_libration_for_time():
    """settling_swings: half the ramp is unused power, and a shorter ramp excites more."""
    runs = {n: simulate(mission("paper_fig6", settling_swings=n, **DAMPED), extend=2000.0)
            for n in (2.0, 10.0)}
    times = {n: r.summary["mission_time_s"] for n, r in runs.items()}
    left = {n: np.abs(after_mission(r)).max() for n, r in runs.items()}
    assert times[2.0] < times[10.0] and left[2.0] > 10.0 * left[10.0]
    settle = {n: phase(r, "settling")["duration_s"] for n, r in runs.items()}
    assert times[10.0] - times[2.0] == pytest.approx(0.5 * (settle[10.0] - settle[2.0]), rel=0.1)
