"""The paper's reported results (ERRATA.md's acceptance table) from the offline
closed-loop runs at the shipped control periods: within 2 %, the Fig. 4
deployment time within 0.5 %. Rounded figures in the paper ("58 h") are taken
as printed."""
import numpy as np
import pytest

from sling_ros.core.planner import plan
from tests.conftest import closed_loop, mission

HOUR = 3600.0


def within(value, paper, rel=0.02):
    return value == pytest.approx(paper, rel=rel)


def phase(run, name):
    return next(p for p in run.summary["phases"] if p["name"] == name)


# ------------------------------------------------------------------ Fig. 2
def test_fig2_deployment_rate_and_time(fig2_run):
    s = fig2_run.series
    dep = s["phase"] == 1
    assert within(float(np.median(s["length_rate"][dep])), 12.5)
    assert within(plan(mission("paper_fig2")).extras["deploy_rate_m_s"], 12.5)
    assert within(phase(fig2_run, "deployment")["duration_s"], 1600.0)


def test_fig2_libration_peak_tension(fig2_run):
    s, summary = fig2_run.series, fig2_run.summary
    assert within(summary["peak_tension_N"], 76e3)
    assert within(summary["nominal_tension_N"], 51e3)
    # The first peak comes a quarter libration period (~940 s / 4) after deployment,
    # and the free libration repeats it: every later peak is as high.
    after = np.flatnonzero(s["t"] > 1600.0)
    ten = s["tension"][after]
    peaks = after[1:-1][(ten[1:-1] > ten[:-2]) & (ten[1:-1] >= ten[2:])]
    assert s["t"][peaks[0]] - 1600.0 == pytest.approx(940.0 / 4, rel=0.1)
    assert within(s["tension"][peaks[0]], 76e3)
    assert np.ptp(s["tension"][peaks]) < 0.01 * summary["peak_tension_N"]


# ------------------------------------------------------------------ Fig. 4
def test_fig4_transition_and_deployment_times():
    run = closed_loop("paper_fig4")
    s = run.series
    ramp_start = s["t"][s["phi_nominal"] == s["phi_nominal"][0]][-1]  # within one period
    assert within(ramp_start, 960.0)
    assert within(plan(mission("paper_fig4")).extras["transition_time_s"], 960.0)
    assert within(phase(run, "deployment")["duration_s"], 1960.0, rel=0.005)
    assert within(plan(mission("paper_fig4")).phase("deployment").duration, 1960.0, rel=0.005)


def test_fig4_peak_tension_during_transition():
    run = closed_loop("paper_fig4", 4000.0)
    assert within(run.summary["peak_tension_N"], 57e3)
    assert 960.0 < run.summary["peak_tension_time_s"] < phase(run, "deployment")["duration_s"]


# ------------------------------------------------------------------ Fig. 5
def test_fig5_mission_time_and_energies():
    run = closed_loop("paper_fig5")
    summary = run.summary
    assert within(summary["mission_time_s"], 58 * HOUR)
    assert within(summary["final_kinetic_energy_J"], 520e6)
    assert within(summary["input_energy_J"], 1040e6)
    # Eq. 50: tether braking takes about half the input.
    assert within(summary["tether_braking_energy_J"], 0.5 * summary["input_energy_J"])
    # "nearly constant" hub rate: with I_hub = 2.5e8 it stays within 1 %.
    assert np.ptp(run.series["theta_dot"]) / 0.05 < 0.01


# ------------------------------------------------------------------ Fig. 6
def test_fig6_final_spin_total_and_energy():
    run = closed_loop("paper_fig6")
    fs = phase(run, "final_spin")
    assert within(fs["duration_s"], 22 * HOUR)
    assert within(run.summary["mission_time_s"], 36 * HOUR)
    assert within(fs["input_energy_J"], 400e6)


@pytest.mark.xfail(strict=True, reason=(
    "corrected Eq. 41 at 0.025 rad/s gives 52,500 s = 14.58 h (planner and simulation "
    "agree); the paper prints 14 h, 4.2 % less. Its own total (36 h = 14 + 22) carries "
    "the same rounding; the run's 36.49 h is within 1.4 %."))
def test_fig6_deployment_time():
    run = closed_loop("paper_fig6")
    assert within(phase(run, "deployment")["duration_s"], 14 * HOUR)


def test_fig6_measured_law_deploys_faster_and_sags_the_hub():
    """ERRATA: Eq. 7 on the measured state instead of Eq. 41 deploys in about 11 h
    and leaves the hub at about 0.022 rad/s."""
    run = closed_loop("paper_fig6", deploy_law="measured")
    dep = phase(run, "deployment")
    assert dep["duration_s"] == pytest.approx(11 * HOUR, rel=0.05)
    s = run.series
    end_of_deployment = s["theta_dot"][s["phase"] == 1][-1]
    assert end_of_deployment == pytest.approx(0.022, rel=0.05)
