"""The stepping plant: energy ledger, actuator limits, bad commands, sub-stepping."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sling_ros.core.errors import CommandError
from sling_ros.core.dynamics import PlantParams, SlingState, accelerations, hub_torque_for
from sling_ros.core.plant import Plant
from sling_ros.core.simulate import simulate
from tests.conftest import mission

PAPER = PlantParams(1000.0, 500.0, 2.5e8)
LAB = PlantParams(0.05, 0.1, 0.002, winch_accel_limit=5.0)


def relative_residual(plant: Plant) -> float:
    m = plant.measure()
    scale = m.kinetic_energy + m.input_energy + m.braking_energy
    return abs(plant.ledger_residual()) / scale


@pytest.mark.parametrize("params,state,dt,torque", [
    (LAB, SlingState(0.0, 3.0, 0.4, 0.0, 0.05, 0.0), 0.005, 0.1),
    (PlantParams(1000.0, 500.0, 2.5e8, winch_accel_limit=0.05),
     SlingState(0.0, 0.05, 1.2, 0.0, 50.0, 0.0), 1.0, 1e5),
])
def test_energy_ledger_closes_with_a_finite_winch(params, state, dt, torque):
    """KE(t) = KE(0) + int(tau theta_dot) - int(T L_dot) while commands jump every step
    (random torques up to the motor's scale, random reel-in and reel-out)."""
    rng = np.random.default_rng(1)
    plant = Plant(params, state)
    for _ in range(400):
        plant.step(dt, rng.uniform(-1, 1) * torque,
                   rng.uniform(-0.5, 1.0) * params.hub_radius * state.theta_dot)
        assert relative_residual(plant) < 1e-6
    assert plant.measure().braking_energy != 0.0 and plant.measure().input_energy != 0.0


def test_energy_ledger_closes_over_whole_missions():
    """Ideal winch (impulses booked as tether work) and the paper's missions."""
    for name, changes in (("paper_fig4", {}), ("lab_ideal", {}), ("paper_fig6", {}),
                          ("lab_ideal", {"torque_limit": 0.1, "winch_accel_limit": 5.0})):
        run = simulate(mission(name, **changes))
        s = run.series
        ke0 = s["kinetic_energy"][0] - s["input_energy"][0] + s["braking_energy"][0]
        residual = s["kinetic_energy"] - (ke0 + s["input_energy"] - s["braking_energy"])
        assert np.max(np.abs(residual)) < 1e-6 * np.max(s["input_energy"]), name


def test_inverse_dynamics_inverts_forward_dynamics():
    rng = np.random.default_rng(2)
    for _ in range(100):
        s = SlingState(0.0, rng.uniform(-1, 1), rng.uniform(-3, 3), rng.uniform(-1, 1),
                       rng.uniform(0.1, 100), rng.uniform(-3, 3))
        want, lacc = rng.uniform(-1, 1), rng.uniform(-1, 1)
        tau = hub_torque_for(LAB, s, want, lacc)
        assert accelerations(LAB, s, tau, lacc)[0] == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_nan_and_infinite_commands_are_rejected_without_touching_state():
    plant = Plant(PAPER, SlingState(0.0, 0.05, 0.1, 0.0, 10.0, 0.0))
    before = (plant.state, plant.measure())
    for torque, rate in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)):
        with pytest.raises(CommandError, match="not finite"):
            plant.step(1.0, torque, rate)
    with pytest.raises(CommandError, match="dt"):
        plant.step(math.nan, 0.0, 0.0)
    assert (plant.state, plant.measure()) == before


def test_actuator_limits_clamp_and_report():
    p = PlantParams(1000.0, 500.0, 2.5e8, power_limit=5000.0, torque_limit=2e5,
                    winch_rate_limit=10.0)
    plant = Plant(p, SlingState(0.0, 0.05, 0.1, 0.0, 10.0, 0.0))
    applied = plant.step(1.0, 1e9, 50.0)
    assert applied.clamped == ("torque_limit", "power_limit", "winch_rate_limit")
    assert applied.torque == pytest.approx(5000.0 / 0.05)
    assert applied.winch_rate == 10.0 and plant.state.length_rate == 10.0
    assert plant.step(1.0, 10.0, -1.0).clamped == ()


def test_winch_acceleration_limit_ramps_the_rate():
    plant = Plant(LAB, SlingState(0.0, 3.0, 0.0, 0.0, 0.05, 0.0))
    plant.step(0.01, 0.0, 1.0)  # 5 m/s^2 for 10 ms: 0.05 m/s
    assert plant.state.length_rate == pytest.approx(0.05)
    assert plant.measure().tension != 0.0
    for _ in range(30):
        plant.step(0.01, 0.0, 1.0)
    assert plant.state.length_rate == 1.0  # reached, no round-off


def test_substeps_resolve_the_hub_tether_mode():
    """A light hub swings against the tether (period ~20 s at 20 km). One step of
    100 s (30 rad of that mode: RK4 without sub-steps diverges) must follow a
    tight solve_ivp reference; the sub-steps are sized for ~1e-3 phase accuracy
    over such a span, which is what the assertion holds them to."""
    s0 = SlingState(0.0, 0.05, 0.02, 0.0, 20000.0, 0.0)

    def rhs(t, y):
        wdd, phdd = accelerations(PAPER, SlingState(*y, 0.0), 0.0, 0.0)
        return [y[1], wdd, y[3], phdd, 0.0]
    truth = solve_ivp(rhs, (0.0, 100.0), list(s0[:5]), method="DOP853", rtol=1e-13,
                      atol=1e-14).y[:, -1]
    plant = Plant(PAPER, s0)
    plant.step(100.0, 0.0, 0.0)
    got = plant.state
    assert got.theta_dot == pytest.approx(truth[1], rel=2e-4)
    assert got.phi == pytest.approx(truth[2], rel=2e-3)
    assert got.phi_dot == pytest.approx(truth[3], rel=2e-3)
    assert abs(truth[2] - s0.phi) > 0.1 * abs(s0.phi)  # the mode did swing


@pytest.mark.parametrize("params", [PlantParams(0.05, 0.1, 0.002, tether_length=1.0),
                                    PlantParams(0.05, 0.1, 0.002, winch_accel_limit=5.0,
                                                tether_length=1.0)])
def test_the_reel_stops_at_the_tether_end(params):
    """Commands held too long (a late controller) cannot reel out more tether than
    there is: the reel stops dead at the end, the impulse booked, and says so."""
    plant = Plant(params, SlingState(0.0, 3.0, 0.3, 0.0, 0.97, 0.3))
    plant.step(0.2, 0.0, 0.5)  # would reach 1.07 m
    assert plant.state.length == 1.0 and plant.state.length_rate == 0.0
    assert relative_residual(plant) < 1e-6
    assert plant.step(0.01, 0.0, 0.5).clamped == ("tether_length",)
    assert plant.state.length == 1.0
    assert plant.step(0.01, 0.0, -0.1).clamped == ()  # reeling in is fine
    assert plant.state.length < 1.0
