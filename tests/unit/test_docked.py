"""The docked spin-up (a torque-limited motor spinning the retracted payload latched at
the rim), the tabletop rig that completes on it, and the end state a run must reach
to be complete."""
import math

import numpy as np
import pytest

from sling_ros.core.errors import SlingError
from sling_ros.core.phases import prepare
from sling_ros.core.plant import WRAP_ANGLE, Plant
from sling_ros.core.simulate import simulate, simulate_continuous
from tests.conftest import CONFIG, mission
from tests.unit.test_cli import sling

LAB = mission("lab_tabletop")


def docked_plant(ms=LAB) -> Plant:
    setup = prepare(ms)
    assert setup.docked and setup.initial.state.theta_dot == 0.0
    return setup.plant()


def test_a_docked_sling_spins_as_one_rigid_body():
    plant, dt, torque = docked_plant(), 0.01, 0.03
    m, r, length = LAB.payload_mass, LAB.hub_radius, LAB.initial_length
    inertia = LAB.hub_inertia + m * (r + length) ** 2  # the payload radially at the rim
    for k in range(1, 21):
        applied = plant.step(dt, torque, 0.0)
        t = k * dt
        s = plant.state
        assert applied.torque == torque and applied.winch_rate == 0.0
        assert s.theta_dot == pytest.approx(torque * t / inertia, rel=1e-12)
        assert s.theta == pytest.approx(0.5 * torque * t * t / inertia, rel=1e-12)
        assert (s.phi, s.phi_dot, s.length, s.length_rate) == (0.0, 0.0, length, 0.0)
        assert plant.ledger_residual() == pytest.approx(0.0, abs=1e-15)
        assert plant.slack(t - dt, dt) is None  # no tether to slacken: the latch holds it
        reading = plant.measure()  # the latch's load, in line with the tether
        assert reading.tension == pytest.approx(m * (r + length) * s.theta_dot ** 2, rel=1e-12)
        assert reading.kinetic_energy == pytest.approx(0.5 * inertia * s.theta_dot ** 2, rel=1e-12)


def test_the_torque_limit_acts_and_a_reel_in_keeps_it_docked():
    plant = docked_plant()
    applied = plant.step(0.01, 1.0, -0.2)  # more than the motor gives; reel in: latched
    assert applied.torque == LAB.torque_limit and applied.clamped == ("torque_limit",)
    assert plant.docked and plant.state.length == LAB.initial_length


def test_the_first_reel_out_releases_the_payload_co_rotating():
    plant = docked_plant()
    for _ in range(40):
        plant.step(0.01, LAB.torque_limit, 0.0)
    before = plant.state
    plant.step(0.01, 0.0, 0.05)
    after = plant.state
    assert not plant.docked and after.length > before.length
    assert abs(after.phi) < 1e-3 and plant.slack(0.4, 0.01) is None  # taut on its way out
    assert plant.ledger_residual() == pytest.approx(0.0, abs=1e-9)


def test_the_tabletop_rig_completes_within_its_actuators():
    """0.05 N m of hub torque and 0.5 m/s^2 of reel: the docked spin-up, the deployment
    at 1 rad and the spin-up to 6 rad/s, all on a taut tether clear of the hub."""
    run = simulate(LAB, extend=2.0)
    sm, s = run.summary, run.series
    assert sm["completed"] and sm["slack"] is None and sm["end_state_missed"] is None
    assert np.abs(s["torque"]).max() <= LAB.torque_limit
    reel_accel = np.abs(np.diff(s["length_rate"])) / LAB.control_period
    assert reel_accel.max() <= LAB.winch_accel_limit * (1 + 1e-9)
    assert s["tension"][1:].min() > 0.0 and np.abs(s["phi"]).max() < WRAP_ANGLE
    # the spin-up cannot beat the rigid body at full torque, the planner's bound
    spin = sm["phases"][0]
    rigid = (LAB.hub_inertia + LAB.payload_mass * (LAB.hub_radius + LAB.initial_length) ** 2)
    assert spin["duration_s"] >= rigid * LAB.deploy_start_rate / LAB.torque_limit
    assert spin["duration_s"] == pytest.approx(prepare(LAB).plan.phases[0].duration, abs=0.3)


def test_the_same_spin_up_free_on_its_short_tether_fails():
    """Free on 5 mm of line, the hard spin-up swings the payload onto the hub or slackens
    the line: why the rig docks it."""
    sm = simulate(mission("lab_tabletop", spin_up="free")).summary
    assert not sm["completed"] and sm["slack"] and sm["phases"][0]["name"] == "initial_spin"


def test_the_continuous_reference_refuses_a_docked_start():
    with pytest.raises(SlingError, match="spin_up to free"):
        simulate_continuous(mission("lab_tabletop", winch_accel_limit=math.inf))


def test_a_schedule_that_ends_off_the_end_state_is_not_complete():
    """Scenario D at 5 kW from 0.03 rad/s on the measured law: its hub falls to 0.024 rad/s in the first
    hours, then accelerates at the planned rate, and the deployment ends 42 % short of
    final_rate."""
    sm = simulate(mission("paper_fig5", scenario="D", deploy_start_rate=0.03)).summary
    assert sm["slack"] is None and not sm["completed"]
    assert sm["end_state_missed"].startswith("the end state missed: hub rate 0.0287")
    assert "% off final_rate 0.05 rad/s" in sm["end_state_missed"]
    out = sling("simulate", "--config", str(CONFIG / "paper_fig5.yaml"), "--set", "scenario=D",
                "--set", "deploy_start_rate=0.03", check=False)
    assert out.returncode == 1 and "NOT COMPLETED" in out.stdout
    assert "NOT AT END STATE  the end state missed: hub rate" in out.stdout
