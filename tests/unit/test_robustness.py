"""The controller on a sling it does not know exactly (core.simulate.Disturbance): the
hub's torque observer against a payload other than the mission's, and the prediction
over a declared command delay. bench/robustness.py is the Monte Carlo."""
import math

import numpy as np
import pytest

from sling_ros.core.config import ConfigError
from sling_ros.core.errors import SlingError
from sling_ros.core.simulate import Disturbance, simulate
from tests.conftest import closed_loop, mission

DAMPED = {"deploy_law": "damped"}


def hub_rate_error(run) -> float:
    """The largest hub-rate error (fraction of the deployment's rate) while deploying."""
    s = run.series
    deploying = s["t"] <= run.summary["mission_time_s"]
    return float(np.abs(s["theta_dot"][deploying] / run.mission.final_rate - 1.0).max())


def test_a_lighter_payload_than_the_missions_is_found_by_the_torque_observer():
    """20 % lighter: the inverse dynamics' torque is 20 % too high for the tether's pull
    (10^7 N m on a 2.5e8 kg m^2 hub), which without the observer runs the hub away and
    slackens the tether; with it the hub holds its rate."""
    lighter = Disturbance(mass_error=-0.2)
    blind = simulate(mission("paper_fig2", **DAMPED), extend=1000.0, disturbance=lighter)
    assert not blind.summary["completed"] and blind.summary["slack"]
    seen = simulate(mission("paper_fig2", **DAMPED, torque_observer_gain=0.25), extend=1000.0,
                    disturbance=lighter)
    assert seen.summary["completed"]
    assert hub_rate_error(seen) < 0.01
    own_nominal = 0.8 * seen.summary["nominal_tension_N"]
    assert seen.summary["peak_tension_N"] <= 1.05 * own_nominal


def test_the_observer_changes_nothing_on_the_missions_own_sling():
    exact = closed_loop("paper_fig2", 0.0, **DAMPED)
    observed = closed_loop("paper_fig2", 0.0, **DAMPED, torque_observer_gain=0.25)
    assert observed.steps == exact.steps
    assert np.allclose(observed.series["phi"], exact.series["phi"], rtol=0.0, atol=1e-9)


def test_a_declared_delay_is_predicted_over():
    """Commands acting 2 periods late, declared: the controller commands the state it
    predicts for then, and the run is the undelayed one's but for the start, where the
    first command holds for 3 periods instead of 1 (a 3e-6 rad difference by the third
    sample, which the libration carries to ~1e-3 rad)."""
    ms = mission("paper_fig2", **DAMPED)
    undelayed = simulate(ms)
    late = simulate(ms.replace(command_delay=2), disturbance=Disturbance(delay=2))
    assert late.summary["completed"]
    assert late.steps == undelayed.steps
    assert np.array_equal(late.series["phi"][:2], undelayed.series["phi"][:2])
    assert np.abs(late.series["phi"] - undelayed.series["phi"]).max() < 2e-3
    assert late.summary["peak_tension_N"] == pytest.approx(undelayed.summary["peak_tension_N"],
                                                           rel=1e-3)


def test_an_undeclared_delay_is_what_the_fig2_law_cannot_take():
    """The same 2 periods, undeclared: the paper's constant-angle law swings the tether
    on past the hub's tangent, where it wraps on the hub and the run stops; declared,
    it librates as in Fig. 2."""
    def widest(run):
        return float(np.abs(run.series["phi"]).max())
    undeclared = simulate(mission("paper_fig2"), extend=4400.0, disturbance=Disturbance(delay=2))
    declared = simulate(mission("paper_fig2", command_delay=2), extend=4400.0,
                        disturbance=Disturbance(delay=2))
    wrapped = undeclared.summary["slack"]
    assert not undeclared.summary["completed"] and wrapped["angle_rad"] > np.radians(91.0)
    assert widest(declared) == pytest.approx(widest(closed_loop("paper_fig2", 4400.0)), abs=1e-3)


def test_a_tether_angle_read_half_a_count_low_stalls_the_spin_unless_the_observer_finds_it():
    """The lab rig with its 4096-count angle encoder zeroed half a count off: the model
    sees the tether pull on the docked hub by T r sin(1.5 mrad / 2), the rate loop
    alone settles short of the deployment rate by twice what it corrects each period,
    and the run stops at its time limit (3 x the plan + 100 periods), not complete.
    The rig mission's torque observer finds the bias and completes the mission, 8 %
    later than on an exact encoder."""
    low = Disturbance(angle_bias=-math.pi / 4096)
    blind = simulate(mission("lab_tabletop", torque_observer_gain=0.0), disturbance=low)
    assert not blind.summary["completed"]
    assert 2.9999 < blind.series["theta_dot"][-1] < 3.0 and blind.series["length"][-1] == 0.005
    planned = blind.plan.mission_time
    assert blind.series["t"][-1] == pytest.approx(3.0 * planned + 100 * 0.01, abs=0.011)
    seen = simulate(mission("lab_tabletop"), disturbance=low)
    assert seen.summary["completed"] and not seen.summary["end_state_missed"]
    exact = closed_loop("lab_tabletop").summary["mission_time_s"]
    assert seen.summary["mission_time_s"] < 1.1 * exact  # 12.88 s against 11.9 s


@pytest.mark.parametrize("kwargs,words", [
    ({"mass_error": -1.0}, "mass_error = -1.0"), ({"inertia_error": float("nan")}, "inertia_error"),
    ({"angle_bias": float("inf")}, "angle_bias = inf"),
    ({"delay": 1.5}, "delay = 1.5"), ({"delay": -1}, "delay = -1"),
])
def test_a_disturbance_out_of_range_is_named(kwargs, words):
    with pytest.raises(SlingError, match=words):
        Disturbance(**kwargs)


@pytest.mark.parametrize("overrides,words", [
    ({"command_delay": 1.5}, "command_delay = 1.5: must be a whole number"),
    ({"command_delay": -1}, "command_delay = -1"),
    ({"torque_observer_gain": 2.0}, "torque_observer_gain = 2"),
])
def test_controller_keys_out_of_range_are_refused(overrides, words):
    with pytest.raises(ConfigError, match=words):
        mission("paper_fig2", **overrides)


def test_a_state_answered_twice_gets_the_same_command():
    """A lockstep simulator offers an unanswered state again: the second answer must not
    count as another period, for the observer or for the commands in flight."""
    from sling_ros.core.controller import MissionController
    from sling_ros.core.phases import prepare
    from sling_ros.core.plant import Plant
    setup = prepare(mission("paper_fig2", **DAMPED, command_delay=2, torque_observer_gain=0.25))
    runs = []
    for answers in (1, 2):
        plant, ctrl = Plant(setup.params, setup.initial.state), MissionController(setup)
        for k in range(50):
            cmds = [ctrl.command(float(k), plant.state) for _ in range(answers)]
            assert all(c == cmds[0] for c in cmds)
            plant.step(1.0, cmds[0].torque, cmds[0].winch_rate)
        runs.append(plant.state)
    assert runs[0] == runs[1]
