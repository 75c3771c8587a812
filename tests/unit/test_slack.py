"""A slack tether (tension < 0), which the taut-tether equations do not describe: every
offline simulation stops there and says so instead of integrating on."""
import dataclasses
import math

import pytest

from sling_ros.core.phases import prepare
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
