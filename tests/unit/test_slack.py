"""A slack tether (tension < 0), which the taut-tether equations do not describe: every
offline simulation stops there and says so instead of integrating on."""
import dataclasses
import math

import pytest

from sling_ros.core.dynamics import SlingState
from sling_ros.core.phases import prepare
from sling_ros.core.plant import Plant
from sling_ros.core.simulate import simulate, simulate_continuous
from tests.conftest import CONFIG, mission
from tests.unit.test_cli import sling


def test_a_winch_that_accelerates_faster_than_the_tether_pulls_goes_slack():
    """The tabletop's deployment starts 5 mm out at 3 rad/s on a 90 deg tether: the
    tether pulls the payload in at L w^2 = 0.045 m/s^2, so a reel accelerating outward
    at 1 m/s^2 outruns it in the first step."""
    run = simulate(mission("lab_ideal", winch_accel_limit=1.0))
    sm = run.summary
    assert not sm["completed"]
    assert sm["slack"]["after_s"] == 0.0 and sm["slack"]["within_s"] == 0.01
    assert sm["slack"]["tension_N"] < 0.0
    assert run.series["t"][-1] == 0.0  # nothing integrated past it
    assert all(t > 0.0 for t in run.series["tension"])  # the samples it kept were taut


def test_the_sampled_and_the_continuous_run_find_the_same_slack():
    """A tether released swinging outward at 0.3 rad/s, 0.01 rad short of 90 deg, on a
    1 m line: it passes 90 deg, where the hub's pull turns to a push."""
    setup = prepare(mission("paper_fig2", control_period=0.01))
    ic = setup.initial
    swinging = ic.state._replace(phi=math.pi / 2 - 0.01, phi_dot=0.3)
    setup = dataclasses.replace(setup, initial=ic._replace(state=swinging))
    sampled, continuous = simulate(setup).summary, simulate_continuous(setup).summary
    assert not sampled["completed"] and not continuous["completed"]
    at = continuous["slack"]["after_s"]
    assert 0.0 < at and continuous["slack"]["within_s"] == 0.0
    assert continuous["slack"]["tension_N"] == pytest.approx(0.0, abs=1e-6)
    assert sampled["slack"]["after_s"] < at <= sampled["slack"]["after_s"] + 0.01


def test_the_cli_names_the_slack_and_fails():
    out = sling("simulate", "--config", str(CONFIG / "lab_ideal.yaml"), "--set",
                "winch_accel_limit=1.0", check=False)
    assert out.returncode == 1
    assert "NOT COMPLETED" in out.stdout and "SLACK" in out.stdout
    assert "slack tether within 0.01 s after t = 0 s" in out.stdout


def test_a_step_that_would_reel_the_tether_in_through_the_hub_is_not_taken():
    """0.4 mm of tether reeled in at 5 cm/s for 10 ms would pass L = 0, where the
    tether-angle equation is singular: the plant keeps the state it had."""
    setup = prepare(mission("lab_ideal"))
    start = SlingState(0.0, 3.0, 0.3, 0.0, 0.0004, -0.05)
    plant = Plant(setup.params, start)
    plant.step(0.01, 0.0, -0.05)
    assert plant.state == start
    slack = plant.slack(0.5, 0.01)
    assert slack.reeled_in and slack.tension == plant.measure().tension > 0.0
    assert slack.describe().startswith("tether reeled in to the hub within 0.01 s after t = 0.5 s")
    # a micrometre out, swinging at 1e6 rad/s: past MAX_SUBSTEPS, refused at once
    swinging = SlingState(0.0, 3.0, 0.3, 1e6, 1e-6, -0.05)
    plant = Plant(setup.params, swinging)
    plant.step(0.01, 0.0, -0.05)
    assert plant.state == swinging and plant.slack(0.0, 0.01).reeled_in


def test_a_cut_tether_leaves_the_hub_alone_and_the_reel_between_its_ends():
    """Past the model's end an emulated rig carries on as a cut tether: the hub's
    inertia alone takes the torque, the reel stops dead at zero length, no tension."""
    setup = prepare(mission("lab_ideal"))
    p, dt = setup.params, 0.01
    plant = setup.plant()
    plant.cut()
    before = plant.state
    applied = plant.step(dt, 1e-3, -0.05)
    after = plant.state
    assert applied.torque == 1e-3 and applied.winch_rate == -0.05
    assert after.theta_dot == pytest.approx(before.theta_dot + 1e-3 * dt / p.hub_inertia,
                                            rel=1e-12)
    assert after.theta - before.theta == pytest.approx(
        before.theta_dot * dt + 0.5e-3 * dt * dt / p.hub_inertia, rel=1e-12)
    assert after.length == pytest.approx(before.length - 0.05 * dt, rel=1e-12)
    assert (after.phi, after.phi_dot) == (before.phi, 0.0)
    assert plant.measure().tension == 0.0
    for _ in range(20):  # 4.5 mm left: all in within 9 steps
        plant.step(dt, 0.0, -0.05)
    assert plant.state.length == 0.0 and plant.state.length_rate == 0.0
    assert plant.step(dt, 0.0, -0.05).clamped == ("tether_length",)
    assert plant.state.length == 0.0
