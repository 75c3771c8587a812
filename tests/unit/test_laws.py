"""Each analytic law against a numerical integration of the equations of motion."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sling_ros.core import laws
from sling_ros.core.config import final_spin_accel_bound
from sling_ros.core.errors import InfeasibleError
from sling_ros.core.dynamics import PlantParams, SlingState, accelerations, hub_torque_for
from sling_ros.core.planner import constrained_control_ii, plan
from sling_ros.core.phases import prepare
from sling_ros.core.simulate import simulate
from tests.conftest import mission

M, R, I_HUB = 1000.0, 500.0, 2.5e8
PAPER = PlantParams(M, R, I_HUB)


def prescribed_hub(theta_dot, theta_ddot, length, length_rate, phi0, t_end):
    """Integrate Eq. 3 (hub motion prescribed) for phi; length(t) and rate(t) given."""
    def rhs(t, y):
        s = SlingState(0.0, theta_dot(t), y[0], y[1], length(t), length_rate(t))
        tau = hub_torque_for(PAPER, s, theta_ddot(t), 0.0)
        return [y[1], accelerations(PAPER, s, tau, 0.0)[1]]
    return solve_ivp(rhs, (0.0, t_end), [phi0, 0.0], rtol=1e-11, atol=1e-13,
                     dense_output=True)


@pytest.mark.parametrize("phi0", [0.3, 1.0, math.pi / 2])
def test_control_i_holds_the_angle(phi0):
    w, l0 = 0.05, 5.0
    v = laws.control_i_rate(R, w, phi0)
    sol = prescribed_hub(lambda t: w, lambda t: 0.0, lambda t: l0 + v * t, lambda t: v,
                         phi0, 1500.0)
    assert np.max(np.abs(sol.y[0] - phi0)) < 1e-8


def test_control_ii_holds_the_angle_while_the_hub_accelerates():
    w0, alpha, phi0, l0 = 0.02, 1e-5, 1.2, 5.0
    sol = prescribed_hub(lambda t: w0 + alpha * t, lambda t: alpha,
                         lambda t: laws.control_ii_length(R, w0, alpha, phi0, l0, t)[0],
                         lambda t: laws.control_ii_length(R, w0, alpha, phi0, l0, t)[1],
                         phi0, 2000.0)
    assert np.max(np.abs(sol.y[0] - phi0)) < 1e-8
    # Eq. 13 with L(0) = 0 is the paper's printed closed form.
    t = 700.0
    w = w0 + alpha * t
    sn, cs = math.sin(phi0), math.cos(phi0)
    eq13 = ((R * cs - R / (5 * alpha) * w0 ** 2 * sn) * math.sqrt(w0 / w)
            + R / (5 * alpha) * w ** 2 * sn - R * cs)
    assert laws.control_ii_length(R, w0, alpha, phi0, 0.0, t)[0] == pytest.approx(eq13, rel=1e-12)
    assert laws.control_ii_length(R, w0, 0.0 + 1e-12, phi0, 0.0, 10.0)[1] == pytest.approx(
        laws.control_i_rate(R, w0, phi0), rel=1e-5)  # Eq. 14 -> Eq. 7 as alpha -> 0


@pytest.mark.parametrize("fraction", [0.02, 0.05, 0.1])
def test_control_iii_angle_is_a_slowly_varying_pseudo_equilibrium(fraction):
    """Started on Eq. 16 at a hub acceleration well below the Eq. 18 bound, the
    tether stays near the moving Eq. 16 angle (the paper: valid for small alpha)."""
    lf, w0 = 20000.0, 0.025
    alpha = fraction * final_spin_accel_bound(R, lf, w0)
    phi0 = laws.control_iii_angle(R, lf, alpha, w0)
    t_end = 0.5 * w0 / alpha  # until the hub is 50 % faster
    sol = prescribed_hub(lambda t: w0 + alpha * t, lambda t: alpha, lambda t: lf, lambda t: 0.0,
                         phi0, t_end)
    nominal = np.array([laws.control_iii_angle(R, lf, alpha, w0 + alpha * t) for t in sol.t])
    assert nominal[-1] < 0.9 * phi0  # the pseudo-equilibrium does move
    assert np.max(np.abs(sol.y[0] - nominal)) < 0.05 * phi0
    with pytest.raises(InfeasibleError, match="Eq. 18"):
        laws.control_iii_angle(R, lf, 1.01 * alpha / fraction, w0)


def test_constrained_control_i_follows_eqs_41_and_42():
    """Powered hub at P / theta_dot, winch on Eq. 7 with the measured state: the
    length follows Eq. 41 and the angle Eq. 42 (both corrected)."""
    ms = mission("paper_fig5", control_period=5.0)
    run = simulate(ms)
    s = run.series
    dep = s["phase"] == 1
    t0 = run.summary["phases"][1]["start_s"]
    tt = s["t"][dep] - t0
    l41 = np.array([laws.control_i_power_length(5000.0, M, R, 0.05, ms.initial_length, x)
                    for x in tt])
    phi42 = laws.control_i_power_angle(5000.0, M, R, 0.05, l41)
    late = tt > 3600.0  # after the first hour's settling
    assert np.max(np.abs(s["length"][dep] - l41)) / 20000.0 < 0.03
    assert np.max(np.abs(s["phi"][dep][late] - phi42[late]) / phi42[late]) < 0.05


def test_constrained_control_iii_follows_eq_46():
    """L fixed, phi ~ 0, torque P / theta_dot: theta_dot(t) = sqrt(2 P t / I + w0^2)."""
    ms = mission("paper_fig6")
    run = simulate(ms)
    s = run.series
    fs = s["phase"] == 2
    t0 = run.summary["phases"][2]["start_s"]
    inertia = laws.system_inertia(I_HUB, M, R, 20000.0, 0.0)
    w0 = s["theta_dot"][fs][0]
    eq46 = np.array([laws.control_iii_power_rate(5000.0, inertia, w0, t - t0) for t in s["t"][fs]])
    assert np.max(np.abs(s["theta_dot"][fs] - eq46) / eq46) < 2e-3


def test_constrained_control_ii_solves_eq_43():
    """The Eq. 43 angle balances the power, and the planner's shooting lands on the end rate."""
    w, alpha, length = 0.03, 2e-7, 8000.0
    phi = laws.control_ii_power_angle(5000.0, I_HUB, M, R, w, alpha, length)
    ld = laws.control_ii_rate(R, w, alpha, phi, length)
    ldd = (2 * R * w * alpha * math.sin(phi) - 3 * alpha * ld) / (2 * w)
    inertia = laws.system_inertia(I_HUB, M, R, length, phi)
    balance = (inertia * alpha * w + 2 * M * length * ld * w * w
               + 2 * M * R * ld * math.cos(phi) * w * w - M * R * ldd * math.sin(phi) * w)
    assert balance == pytest.approx(5000.0, rel=1e-10)
    ms = mission("paper_fig5", scenario="D", deploy_start_rate=0.025)
    pl = plan(ms)
    duration = constrained_control_ii(ms, pl.deploy_alpha)
    assert 0.025 + pl.deploy_alpha * duration == pytest.approx(0.05, rel=1e-8)
    assert pl.phase("deployment").duration == pytest.approx(duration)


def test_initial_angle_is_the_deployment_nominal():
    ms = mission("paper_fig5")
    ic = prepare(ms).initial
    assert ic.state.phi == pytest.approx(laws.control_i_power_angle(5000.0, M, R, 0.05, 1.0))
    assert ic.time == pytest.approx(ic.input_energy / 5000.0)  # rigid spin-up at constant P
