"""The analytic planner: phase and mission times for every scenario and power case.

Closed forms are the paper's (corrected per ERRATA.md) and assume deployment
from L = 0, as the paper does. Constrained-power Control II (scenarios C, D) has
no closed form (Eq. 43); its deployment is integrated numerically and the hub
acceleration found by shooting, as the paper's Sec. III.C suggests.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from . import laws
from .config import Mission, final_spin_accel_bound
from .damping import AngleReference, mission_reference, settling_start_rate
from .errors import InfeasibleError
from .vocabulary import DEPLOY_DAMPED, DEPLOYMENT, FINAL_SPIN, INITIAL_SPIN, SETTLING


@dataclass(frozen=True)
class PhasePlan:
    name: str
    start: float  # s
    duration: float  # s


@dataclass(frozen=True)
class Plan:
    """Analytic phase times and the characteristic numbers of a mission."""

    phases: tuple[PhasePlan, ...]
    deploy_alpha: float  # hub acceleration during deployment (rad/s^2)
    final_spin_accel: float  # unlimited power: prescribed; constrained: initial (rad/s^2)
    final_spin_accel_bound: float  # Eq. 18 at the end of deployment (rad/s^2)
    nominal_tension: float  # m w_f^2 (L_f + r) (N)
    extras: dict = field(default_factory=dict)  # scenario-specific times (s) and rates
    damped: AngleReference | None = None  # deploy_law damped: the angle reference

    @property
    def mission_time(self) -> float:
        last = self.phases[-1]
        return last.start + last.duration

    def phase(self, name: str) -> PhasePlan:
        return next(p for p in self.phases if p.name == name)


def initial_spin_time(ms: Mission, rigid_inertia: float) -> float:
    """Rigid-body spin-up of the retracted sling to deploy_start_rate.

    An ideal motor with unlimited power does it instantly (the paper); with a
    torque limit the hub first accelerates at that torque, then at constant power.
    """
    w, tmax, power = ms.deploy_start_rate, ms.torque_limit, ms.power_limit
    if math.isinf(tmax):
        return 0.0 if math.isinf(power) else 0.5 * rigid_inertia * w * w / power
    w_corner = min(w, power / tmax)  # rate at which the power limit takes over
    t = rigid_inertia * w_corner / tmax
    return t + 0.5 * rigid_inertia * (w * w - w_corner * w_corner) / power


def control_i_deployment_time(r: float, lf: float, rate: float, phi: float, beta: float,
                              length0: float = 0.0) -> tuple[float, float]:
    """Eqs. 19, 31, 33 for any deployment angle, from L = length0.

    Parameters
    ----------
    r : hub radius (m). lf : final length L_f (m). rate : hub rate (rad/s).
    phi : deployment angle (rad). beta : fraction of L_f where the ramp starts (0: none).
    length0 : initial length (m).

    Returns
    -------
    (t_t, t_d) : (s, s)
        Time to the ramp's start (t_d when beta = 0) and the deployment time.
    """
    t_t = 2.0 * (beta * lf - length0) / (r * rate * math.sin(phi)) if beta > 0 else math.inf
    if beta == 0.0:
        t_d = 2.0 * (lf - length0) / (r * rate * math.sin(phi))
        return t_d, t_d
    return t_t, t_t + laws.transition_duration(r, rate, phi, (1.0 - beta) * lf)


def control_ii_deployment_time(r: float, lf: float, rate0: float, rate1: float, phi: float) -> float:
    """Eq. 26: deployment time (s) from L = 0 at hub rate rate0 to L_f = lf (m) at rate1
    (rad/s), hub radius r (m), angle phi (rad); Eq. 28 in the limit rate1 -> rate0."""
    sn, cs = math.sin(phi), math.cos(phi)
    if math.isclose(rate0, rate1, rel_tol=1e-12):
        return 2.0 * lf / (r * sn * rate1)
    q = math.sqrt(rate0 / rate1)
    return 5.0 * (rate1 - rate0) * (lf + r * cs * (1.0 - q)) / (r * sn * (rate1 ** 2 - q * rate0 ** 2))


def constrained_control_ii(ms: Mission, alpha: float, rate0: float | None = None,
                           length0: float | None = None) -> float:
    """Integrate a constrained-power Control II deployment; return its duration (s)."""
    m, r, power, lf = ms.payload_mass, ms.hub_radius, ms.power_limit, ms.final_length
    w0 = ms.deploy_start_rate if rate0 is None else rate0
    l0 = ms.initial_length if length0 is None else length0

    def rhs(t, y):
        w, length = w0 + alpha * t, min(y[0], lf)  # (a trial step may pass final_length)
        phi = laws.control_ii_power_angle(power, ms.hub_inertia, m, r, w, alpha, length)
        return [laws.control_ii_rate(r, w, alpha, phi, length)]

    def reached(t, y):
        return y[0] - lf
    reached.terminal, reached.direction = True, 1

    t_guess = laws.control_i_power_time(power, m, r, w0, lf)
    sol = solve_ivp(rhs, (0.0, 50.0 * t_guess), [l0], events=reached, rtol=1e-10, atol=1e-6)
    if not sol.t_events[0].size:
        raise InfeasibleError("constrained Control II deployment never reaches final_length")
    return float(sol.t_events[0][0])


def constrained_control_ii_alpha(ms: Mission) -> float:
    """Shooting: the hub acceleration (rad/s^2) whose constant-power Control II
    deployment ends at deploy_end_rate.

    Raises
    ------
    InfeasibleError
        No acceleration does it at this power.
    """
    w0, w1 = ms.deploy_start_rate, ms.deploy_end_rate
    r, lf, m = ms.hub_radius, ms.final_length, ms.payload_mass
    # No deployment can accelerate the final system faster than the power allows.
    alpha_hi = ms.power_limit / (laws.system_inertia(ms.hub_inertia, m, r, lf, 0.0) * w1)

    @functools.lru_cache(maxsize=None)
    def miss(alpha):
        try:
            return w0 + alpha * constrained_control_ii(ms, alpha) - w1
        except InfeasibleError:
            return math.inf
    lo, hi = 1e-9 * alpha_hi, alpha_hi
    if miss(lo) == math.inf:
        raise InfeasibleError("constrained-power Control II is infeasible for this power")
    feasible = lo
    while miss(hi) == math.inf and hi - feasible > 1e-6 * alpha_hi:
        # bisect toward the largest feasible acceleration until one ends past w1 (or is
        # that edge): near it the tether pays out ever more slowly and the hub ends
        # fastest (from 0.02 rad/s at 5 kW the root lies within 0.4 % of the edge:
        # stepping back by a fixed factor jumped over it)
        mid = 0.5 * (feasible + hi)
        feasible, hi = (mid, hi) if miss(mid) < 0.0 else (feasible, mid)
    if miss(hi) == math.inf:
        hi = feasible
    if miss(hi) < 0.0:
        raise InfeasibleError(f"power {ms.power_limit:g} W cannot reach deploy_end_rate {w1:g} "
                              "rad/s during a Control II deployment")
    return brentq(miss, lo, hi, xtol=1e-15, rtol=1e-12)


ABSORB_FRACTION = 0.1  # of final_length, over which the tether may fall short of P


def _check_power_is_absorbed(ms: Mission) -> None:
    """Control I at constant power needs a tether that can absorb P (Eq. 38):
    P <= m r w^3 (L sin(phi) + r sin(phi) cos(phi)), at best m r w^3 (L + r/2).
    Until L reaches P / (m r w^3) - r/2 the surplus spins the hub up instead; if
    that takes more than a tenth of the tether, the plan (and Eqs. 39-47) is void."""
    m, r, w = ms.payload_mass, ms.hub_radius, ms.deploy_start_rate
    needed = ms.power_limit / (m * r * w ** 3) - 0.5 * r
    if needed > ABSORB_FRACTION * ms.final_length:
        raise InfeasibleError(
            f"power_limit = {ms.power_limit:g} W at deploy_start_rate = {w:g} rad/s: the tether "
            f"absorbs that power (Eq. 38) only beyond L = {needed:.4g} m, more than "
            f"{ABSORB_FRACTION:g} of final_length = {ms.final_length:g} m; raise deploy_start_rate "
            f"to at least {(ms.power_limit / (m * r * (ABSORB_FRACTION * ms.final_length + 0.5 * r))) ** (1 / 3):.4g} "
            "rad/s or lower power_limit")


def plan(ms: Mission) -> Plan:
    """The mission's plan: analytic phase times (for constrained Control II,
    integrated numerically, the acceleration found by shooting).

    Parameters
    ----------
    ms : a validated mission.

    Returns
    -------
    Plan
        Phase starts and durations (s), the deployment's hub acceleration and the final
        spin's (rad/s^2), the Eq. 18 bound (rad/s^2), the nominal tension (N).

    Raises
    ------
    InfeasibleError
        The mission has no plan (e.g. the tether cannot absorb the power, Eq. 38).
    """
    m, r, lf = ms.payload_mass, ms.hub_radius, ms.final_length
    w0, w1, wf = ms.deploy_start_rate, ms.deploy_end_rate, ms.final_rate
    power, phi = ms.power_limit, ms.deploy_angle
    rigid = laws.system_inertia(ms.hub_inertia, m, r, 0.0, 0.0)
    t_spin = initial_spin_time(ms, rigid)
    extras: dict = {}
    alpha = 0.0
    damped = None
    if ms.unlimited_power:
        if ms.deploy_law == DEPLOY_DAMPED:  # planned from initial_length (config checks A/B)
            damped = mission_reference(ms)
            t_dep = damped.duration
            extras.update(ramp_start_s=damped.ramp_start,
                          reference_peak_tension_N=damped.peak_tension)
        elif ms.constant_rate_deployment:
            t_t, t_dep = control_i_deployment_time(r, lf, w0, phi, ms.beta)
            extras["deploy_rate_m_s"] = laws.control_i_rate(r, w0, phi)
            if ms.beta > 0:
                extras["transition_time_s"] = t_t
        else:
            t_dep = control_ii_deployment_time(r, lf, w0, w1, phi)
            alpha = (w1 - w0) / t_dep
        fs_accel = ms.final_spin_accel
        t_fs = (wf - w1) / fs_accel
    else:
        if ms.constant_rate_deployment:
            _check_power_is_absorbed(ms)
            t_dep = laws.control_i_power_time(power, m, r, w0, lf)  # Eq. 47 at w0
        else:
            alpha = constrained_control_ii_alpha(ms)
            t_dep = constrained_control_ii(ms, alpha)
        full = laws.system_inertia(ms.hub_inertia, m, r, lf, 0.0)
        fs_accel = power / (full * w1)  # Eq. 44 at the start of the final spin
        t_fs = 0.5 * full * (wf * wf - w1 * w1) / power  # Eq. 46 (Eq. 52 with full inertia)
        if ms.settles:  # at full power to where the settling ramp takes over
            t_settle = ms.settling_time(wf)
            w_s = settling_start_rate(full, t_settle, power, wf)
            extras["settling_start_rate_rad_s"] = w_s
            t_fs = 0.5 * full * max(w_s * w_s - w1 * w1, 0.0) / power
    phases = [PhasePlan(INITIAL_SPIN, 0.0, t_spin), PhasePlan(DEPLOYMENT, t_spin, t_dep)]
    if ms.has_final_spin:
        phases.append(PhasePlan(FINAL_SPIN, t_spin + t_dep, t_fs))
    if ms.settles:  # (the run sizes its ramp on the rate it measures there)
        phases.append(PhasePlan(SETTLING, t_spin + t_dep + t_fs, t_settle))
    return Plan(tuple(phases), alpha, fs_accel, final_spin_accel_bound(r, lf, w1),
                m * wf * wf * (lf + r), extras, damped)
