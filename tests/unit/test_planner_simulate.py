"""The analytic planner against the offline runs, the sampled run against the
continuous reference, and the run's bookkeeping (phases, extend, summary)."""
import math
import subprocess
import sys

import numpy as np
import pytest

from sling_ros.core.errors import InfeasibleError
from sling_ros.core.controller import MissionController
from sling_ros.core.dynamics import PlantParams, SlingState
from sling_ros.core.phases import prepare
from sling_ros.core.plant import Plant
from sling_ros.core.planner import control_ii_deployment_time, plan
from sling_ros.core.simulate import simulate, simulate_continuous
from tests.conftest import closed_loop, mission

UNLIMITED = [
    ("A", {}),
    ("A", {"beta": 0.6}),
    ("A", {"deploy_angle": 0.8}),
    ("B", {"deploy_start_rate": 0.025}),
    ("B", {"deploy_start_rate": 0.025, "beta": 0.5, "final_spin_accel": 1e-5}),
    ("C", {"deploy_start_rate": 0.02, "deploy_end_rate": 0.04}),
    ("D", {"deploy_start_rate": 0.025}),
    ("D", {"deploy_start_rate": 0.01, "deploy_angle": 1.0}),
]


@pytest.mark.parametrize("scenario,changes", UNLIMITED, ids=lambda x: str(x))
def test_unlimited_power_phase_times_match_the_planner(scenario, changes):
    ms = mission("paper_fig2", scenario=scenario, **changes)
    pl = plan(ms)
    run = simulate(ms)
    assert run.summary["completed"]
    for planned, simulated in zip(pl.phases, run.summary["phases"]):
        assert planned.name == simulated["name"]
        # one control period, plus the head start of L0 = 1 m at the deployment rate
        assert simulated["duration_s"] == pytest.approx(planned.duration, abs=2.0 * ms.control_period)
    # deadbeat rate tracking with a held torque lags by O(control period): 1e-4 at 1 s
    assert run.summary["final_hub_rate_rad_s"] == pytest.approx(0.05, rel=2e-4)
    assert run.summary["final_length_m"] == pytest.approx(20000.0, rel=1e-6)


@pytest.mark.parametrize("name,changes", [
    ("paper_fig5", {"deploy_law": "scheduled"}),
    ("paper_fig6", {}),
    ("paper_fig6", {"deploy_start_rate": 0.03}),
])
def test_constrained_power_phase_times_match_the_planner(name, changes):
    ms = mission(name, **changes)
    pl = plan(ms)
    run = closed_loop(name, **changes)
    for planned, simulated in zip(pl.phases, run.summary["phases"]):
        # rigid spin-up from the real (L0, phi0) state, and the final spin's
        # small tether angle, differ from the closed forms by well under 0.1 %
        assert simulated["duration_s"] == pytest.approx(planned.duration, rel=1e-3,
                                                        abs=ms.control_period)


@pytest.mark.parametrize("scenario,start,end", [
    ("C", 0.02, 0.04), ("C", 0.04, 0.045), ("D", 0.02, 0.05), ("D", 0.025, 0.05),
    ("D", 0.04, 0.05)])
def test_scheduled_control_ii_at_constant_power_runs_as_planned(scenario, start, end):
    """Scenarios C and D at 5 kW, deploy_law scheduled: the hub on its planned rate
    within the power limit, the winch on Eq. 9 at Eq. 43's angle. The run reaches
    final rate and length (D from 0.02 rad/s 0.12 % short of the rate: its hub needs
    all of P to keep up, and a lag is not made up), its phases within 1 % of the
    plan's (0.20 % at most measured), and the motor spends the power: the
    deployment's energy is P times its duration within 0.2 % (Eq. 43 saturates at
    90 deg on the short tether at first, the hub then draws less)."""
    ms = mission("paper_fig6", scenario=scenario, deploy_start_rate=start, deploy_end_rate=end)
    pl = plan(ms)
    sm = simulate(ms).summary
    assert sm["completed"], sm["end_state_missed"] or sm["slack"]
    assert sm["final_hub_rate_rad_s"] == pytest.approx(0.05, rel=2e-3)
    assert sm["final_length_m"] == pytest.approx(20000.0, rel=1e-9)
    assert [p["name"] for p in sm["phases"]] == [p.name for p in pl.phases]
    for planned, simulated in zip(pl.phases, sm["phases"]):
        assert simulated["duration_s"] == pytest.approx(planned.duration, rel=0.01), planned.name
    deployment = sm["phases"][1]
    assert deployment["input_energy_J"] == pytest.approx(
        ms.power_limit * deployment["duration_s"], rel=2e-3)


def test_control_ii_that_no_acceleration_brings_to_its_end_rate_is_refused():
    """From 0.015 rad/s at 5 kW the hub cannot reach 0.05 rad/s at a constant
    acceleration by the end of the deployment: that needs alpha below P / (I w_f)
    of the deployed sling, and there the deployment ends at 0.026 rad/s at best."""
    with pytest.raises(InfeasibleError, match="cannot reach deploy_end_rate 0.05 rad/s"):
        plan(mission("paper_fig6", scenario="D", deploy_start_rate=0.015))


def test_a_start_at_90_deg_on_a_short_tether_wraps_it_on_the_hub():
    """At 0.02 rad/s Eq. 42 asks for more than 90 deg at the start (it saturates
    there); the 1 m tether swings on past the hub's tangent, its payload into the
    500 m hub, within 25 s: the run stops there, not complete."""
    sm = simulate(mission("paper_fig6", deploy_start_rate=0.02)).summary
    assert not sm["completed"] and sm["slack"]["angle_rad"] > math.radians(91.0)
    assert sm["slack"]["after_s"] < 25.0 and "tether wrapping on the hub" in sm["slack"]["reason"]


def test_constrained_control_ii_reaches_its_acceleration():
    """Scenario D at 5 kW, the measured law: after the start-up transient (Eq. 43
    saturates at 90 deg on a short tether) the hub accelerates at the planned alpha. (From
    0.025 rad/s that transient wraps the tether on the hub; from 0.03 the hub
    falls to 0.024 rad/s first and ends 42 % short of final_rate: not complete.)"""
    ms = mission("paper_fig5", scenario="D", deploy_start_rate=0.03)
    alpha = plan(ms).deploy_alpha
    run = simulate(ms)
    s = run.series
    dep = (s["phase"] == 1) & (s["t"] > 5 * 3600)
    slope = np.polyfit(s["t"][dep], s["theta_dot"][dep], 1)[0]
    assert slope == pytest.approx(alpha, rel=0.05)


def test_power_the_tether_cannot_absorb_is_refused():
    """At 0.01 rad/s the tether absorbs 5 kW (Eq. 38) only beyond half its length."""
    with pytest.raises(InfeasibleError, match=r"deploy_start_rate = 0.01 rad/s.*L = 9750 m"):
        plan(mission("paper_fig6", deploy_start_rate=0.01))


def test_a_power_limited_spin_lands_on_its_target_rate():
    """The final spin's last step: P / theta_dot would pass final_rate, the
    controller commands the torque that lands on it instead."""
    ms = mission("paper_fig6")
    ctrl = MissionController(ms)
    ic = prepare(ms).initial
    ctrl.command(ic.time, ic.state)  # enter the schedule
    ctrl._advance(ic.time, ic.state._replace(length=20000.0))  # to the final spin
    s = SlingState(0.0, 0.05 - 1e-6, 0.0, 0.0, 20000.0, 0.0)
    cmd = ctrl.command(ic.time, s)
    assert cmd.phase == "final_spin" and 0.0 < cmd.torque < 5000.0 / s.theta_dot
    plant = Plant(PlantParams.from_mission(ms), s)
    plant.step(ms.control_period, cmd.torque, cmd.winch_rate)
    assert plant.state.theta_dot == pytest.approx(0.05, rel=1e-9)


def test_eq28_is_the_limit_of_eq26():
    exact = control_ii_deployment_time(500.0, 20000.0, 0.05, 0.05, 1.0)
    near = control_ii_deployment_time(500.0, 20000.0, 0.05 * (1 - 1e-7), 0.05, 1.0)
    assert exact == pytest.approx(2 * 20000.0 / (500.0 * math.sin(1.0) * 0.05))
    assert near == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("name,extend", [("paper_fig2", 2000.0), ("paper_fig4", 0.0),
                                         ("lab_ideal", 0.0)])
def test_sampled_run_converges_to_the_continuous_reference(name, extend):
    ms = mission(name)
    ref = simulate_continuous(ms, extend=extend, samples_per_period=8)  # peaks between samples
    fine = simulate(ms.replace(control_period=ms.control_period / 4), extend=extend)
    coarse = simulate(ms, extend=extend)
    for key in ("mission_time_s", "peak_tension_N", "final_kinetic_energy_J"):
        err_fine = abs(fine.summary[key] - ref.summary[key])
        err_coarse = abs(coarse.summary[key] - ref.summary[key])
        assert err_fine <= 0.01 * abs(ref.summary[key]), key
        assert err_fine <= err_coarse + 1e-9 * abs(ref.summary[key]), key  # converging


def test_extend_holds_final_rate_and_length(fig2_run):
    s = fig2_run.series
    after = s["t"] > 1600.0
    assert fig2_run.summary["run_end_s"] == pytest.approx(6000.0)
    assert np.all(s["length"][after] == pytest.approx(20000.0))
    assert np.max(np.abs(s["theta_dot"][after] - 0.05)) < 0.002


def test_core_does_not_import_rclpy():
    code = ("import sys, sling_ros.core.simulate, sling_ros.core.config, sling_ros.core.planner;"
            "print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
