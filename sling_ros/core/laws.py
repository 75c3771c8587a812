"""The paper's open-loop laws as pure functions (SI, radians).

Unlimited power (hub motion prescribed): Control I (Eq. 7), Control II (Eqs. 9,
13-14), Control III (Eqs. 16-18), the modified angle profile (Eqs. 30-33).
Constrained power: Control I (Eqs. 39-42, corrected), Control II (Eq. 43,
corrected, solved numerically), Control III (Eqs. 44-46).
"""
from __future__ import annotations

import math

from scipy.optimize import brentq

from .errors import InfeasibleError

HALF_PI = 0.5 * math.pi


# ---------------------------------------------------------------- unlimited power
def control_i_rate(r: float, hub_rate: float, phi: float) -> float:
    """Eq. 7: the deployment rate that holds tether angle `phi` at a constant hub rate.

    Parameters
    ----------
    r : hub radius (m). hub_rate : theta_dot (rad/s). phi : tether angle (rad).

    Returns
    -------
    float
        L_dot (m/s).
    """
    return 0.5 * r * hub_rate * math.sin(phi)


def modified_angle(t: float, t_transition: float, t_end: float, phi_deploy: float) -> float:
    """Eq. 30 for any deployment angle: constant, then linear to 0 between t_t and t_d.

    Parameters
    ----------
    t : time into the deployment (s). t_transition, t_end : t_t and t_d (s).
    phi_deploy : the constant angle (rad).

    Returns
    -------
    float
        The nominal tether angle (rad).
    """
    if t <= t_transition:
        return phi_deploy
    if t >= t_end:
        return 0.0
    return phi_deploy * (1.0 - (t - t_transition) / (t_end - t_transition))


def transition_duration(r: float, hub_rate: float, phi_deploy: float, span: float) -> float:
    """Time for the Eq. 32 ramp (angle phi_deploy -> 0) to reel out `span` metres.

    The integral of (r w / 2) sin(phi_d (1 - s)) over the ramp is
    (r w / 2) (t_d - t_t) (1 - cos phi_d) / phi_d; for phi_d = pi/2 this gives Eq. 33.

    Parameters
    ----------
    r : hub radius (m). hub_rate : w (rad/s). phi_deploy : phi_d (rad). span : metres to reel out.

    Returns
    -------
    float
        t_d - t_t (s).
    """
    return 2.0 * span * phi_deploy / (r * hub_rate * (1.0 - math.cos(phi_deploy)))


def control_ii_length(r: float, rate0: float, alpha: float, phi: float, length0: float,
                      t: float) -> tuple[float, float]:
    """Eqs. 13-14 generalised to L(0) = length0: (L, L_dot) at time t into the phase.

    Solves Eq. 9, 2 w L_dot + alpha L = r w^2 sin(phi) - r alpha cos(phi), w = rate0 + alpha t,
    with the integrating factor sqrt(w) of Eq. 11.

    Parameters
    ----------
    r : hub radius (m). rate0 : hub rate at the start (rad/s). alpha : hub acceleration
    (rad/s^2, nonzero). phi : tether angle (rad). length0 : L(0) (m). t : time (s).

    Returns
    -------
    (L, L_dot) : (m, m/s)
    """
    sn, cs = math.sin(phi), math.cos(phi)
    w = rate0 + alpha * t
    k = r * sn / (5.0 * alpha)
    c = math.sqrt(rate0) * (length0 + r * cs - k * rate0 ** 2)
    return k * w * w - r * cs + c / math.sqrt(w), 2.0 * k * alpha * w - 0.5 * alpha * c * w ** -1.5


def control_ii_rate(r: float, hub_rate: float, alpha: float, phi: float, length: float) -> float:
    """Eq. 9 solved for L_dot at the current length: the feedback form of Control II.

    Parameters
    ----------
    r : hub radius (m). hub_rate : theta_dot (rad/s). alpha : hub acceleration (rad/s^2).
    phi : tether angle (rad). length : L (m).

    Returns
    -------
    float
        L_dot (m/s).
    """
    return (r * hub_rate ** 2 * math.sin(phi) - r * alpha * math.cos(phi) - alpha * length) / (
        2.0 * hub_rate)


def control_iii_angle(r: float, length: float, alpha: float, hub_rate: float) -> float:
    """Eqs. 16-17: the pseudo-equilibrium tether angle while the hub accelerates.

    Parameters
    ----------
    r : hub radius (m). length : L (m). alpha : hub acceleration (rad/s^2).
    hub_rate : theta_dot (rad/s).

    Returns
    -------
    float
        phi (rad).

    Raises
    ------
    InfeasibleError
        alpha beyond the Eq. 18 bound: no pseudo-equilibrium.
    """
    a = r / length * hub_rate ** 2
    b = -r / length * alpha
    arg = alpha / math.hypot(a, b)
    if arg > 1.0:
        raise InfeasibleError(f"Eq. 16 has no solution: hub acceleration {alpha:g} rad/s^2 exceeds "
                              f"the Eq. 18 bound at hub rate {hub_rate:g} rad/s")
    return math.asin(arg) - math.atan2(b, a)


# -------------------------------------------------------------- constrained power
def power_torque(power: float, hub_rate: float) -> float:
    """Eq. 35: motor torque (N m) at constant power (W) and hub rate (rad/s)."""
    return power / hub_rate


def control_i_power_angle(power: float, m: float, r: float, hub_rate: float, length: float
                          ) -> float:
    """Eq. 39: the small-angle pseudo-equilibrium tether angle (rad) for a deployment
    at power P (W), payload mass m (kg), hub radius r (m), hub rate (rad/s) and
    tether length (m)."""
    return power / (m * r * hub_rate ** 3 * (length + r))


def control_i_power_length(power: float, m: float, r: float, hub_rate: float, length0: float,
                           t: float) -> float:
    """Eq. 41 (corrected) from L(0) = length0: L(t) = -r + sqrt((r + L0)^2 + P t / (m w^2)).

    Parameters
    ----------
    power : P (W). m : payload mass (kg). r : hub radius (m). hub_rate : w (rad/s).
    length0 : L(0) (m). t : time into the deployment (s).

    Returns
    -------
    float
        L(t) (m).
    """
    return -r + math.sqrt((r + length0) ** 2 + power * t / (m * hub_rate ** 2))


def control_i_power_time(power: float, m: float, r: float, hub_rate: float, length: float
                         ) -> float:
    """Eq. 41 inverted: the time (s) at which the deployment from L = 0 reaches
    `length` (m), at power (W), payload mass m (kg), hub radius r (m), hub rate (rad/s)."""
    return m * hub_rate ** 2 * (length * length + 2.0 * length * r) / power


def system_inertia(hub_inertia: float, m: float, r: float, length: float, phi: float) -> float:
    """Eq. 45: the inertia (kg m^2) of hub plus payload, a rigid tether of `length`
    (m) at angle phi (rad), for hub_inertia (kg m^2), payload mass m (kg), hub radius r (m)."""
    return hub_inertia + m * (r * r + length * length + 2.0 * r * length * math.cos(phi))


def control_iii_power_rate(power: float, inertia: float, rate0: float, t: float) -> float:
    """Eq. 46: the hub rate (rad/s) after t (s) of spin-up at constant power (W) of a
    system of `inertia` (kg m^2) that started at rate0 (rad/s)."""
    return math.sqrt(2.0 * power * t / inertia + rate0 ** 2)


def control_ii_power_angle(power: float, hub_inertia: float, m: float, r: float, hub_rate: float,
                           alpha: float, length: float) -> float:
    """Eq. 43 (corrected) solved for the tether angle of a Control II deployment at power P.

    With phi_dot = phi_ddot = 0, theta_ddot = alpha and L_dot, L_ddot from Eq. 9,
    the hub equation (36b) at torque P/w is the power balance
    I alpha w + 2 m L L_dot w^2 + 2 m r L_dot cos(phi) w^2 - m r L_ddot sin(phi) w - P = 0.
    The root is sought where the tether pays out (L_dot >= 0); the angle saturates
    at pi/2 when even that absorbs less than P.

    Parameters
    ----------
    power : P (W). hub_inertia : (kg m^2). m : payload mass (kg). r : hub radius (m).
    hub_rate : w (rad/s). alpha : hub acceleration (rad/s^2). length : L (m).

    Returns
    -------
    float
        phi (rad), in [0, pi/2].

    Raises
    ------
    InfeasibleError
        P cannot accelerate the hub at alpha here.
    """
    w = hub_rate

    def rate(ph):
        return control_ii_rate(r, w, alpha, ph, length)

    def residual(ph):
        sn, cs = math.sin(ph), math.cos(ph)
        ld = rate(ph)
        ldd = (2.0 * r * w * alpha * sn - 3.0 * alpha * ld) / (2.0 * w)
        inertia = system_inertia(hub_inertia, m, r, length, ph)
        return (inertia * alpha * w + 2.0 * m * w * w * ld * (length + r * cs)
                - m * r * ldd * sn * w - power)

    lo = 0.0 if rate(0.0) >= 0.0 else brentq(rate, 0.0, HALF_PI, xtol=1e-15)
    if residual(HALF_PI) <= 0.0:
        return HALF_PI
    if residual(lo) > 0.0:
        raise InfeasibleError(
            f"Eq. 43 has no root: power {power:g} W cannot accelerate the hub at {alpha:g} rad/s^2 "
            f"at hub rate {w:g} rad/s and tether length {length:g} m")
    return brentq(residual, lo, HALF_PI, xtol=1e-15)
