"""The damped deployment (`deploy_law: damped`), a closed loop on the tether angle.

At a constant hub rate w the tether-angle equation (corrected Eq. 36a, theta_ddot = 0)
is affine in the reel rate:

    phi_ddot = 2 (L_dot / L) (w - phi_dot) - (r / L) w^2 sin(phi),

so the reel rate that gives any wanted angular acceleration v is

    L_dot = (L v + r w^2 sin(phi)) / (2 (w - phi_dot))        (feedback linearization).

With v = phi_ddot_ref - 2 zeta omega (phi_dot - phi_dot_ref) - omega^2 (phi - phi_ref) the
angle error obeys e'' + 2 zeta omega e' + omega^2 e = 0 exactly: it decays at the chosen
bandwidth omega, critically damped (zeta = 1), whatever the tether's own libration.

The reference (`AngleReference`) holds deploy_angle, then ramps the angle smoothly to 0
(its rate and acceleration zero at both ends) so that the length, which the law makes
follow from the angle, comes to rest just as the angle and its rate reach 0, a few
metres past the reel's stop at final_length (STOP_ANGLE): the reel stops with next to
nothing left to librate. Of all ramps of a smooth family, the
planner takes the fastest whose tension, m (r w^2 cos(phi) + L (w - phi_dot)^2 -
L_ddot), never exceeds (1 + damping_tension_margin) of the deployment's final tension,
within the winch's rate and acceleration limits.

At constrained power the tether is left librating by the hub's torque, not by the
reel: there the law ends the mission with a settling ramp of that torque
(`SettlingRamp`). msg_docs/damped_deployment.md derives it all.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.polynomial import chebyshev
from scipy.optimize import brentq, minimize

from .errors import InfeasibleError

GRID = 1000  # samples of the ramp
SHAPE_TERMS = 4  # Chebyshev terms of the ramp's shape beyond the minimum-jerk one
STOP_ANGLE = math.radians(0.1)  # rad: the reference aims past the reel's stop at final_length
# by the length its length loop turns into this angle, so that the deployment ends on the
# stop (a length reached) and not on an exponential approach to it, which a sampled law's
# lag of a few metres (second order in the period) would stretch by minutes
REVERSAL = 1e-6  # of the ramp's largest reel rate: the reel-in a ramp may show (round-off)
LENGTH_BANDWIDTH = 0.25  # of the angle bandwidth: the slower loop that corrects length


@dataclass(frozen=True)
class Ramp:
    """A reference ramp sampled on its grid: time into the ramp (s), angle (rad), its
    rate (rad/s) and acceleration (rad/s^2), the length (m), reel rate (m/s) and
    acceleration (m/s^2) and the tension (N) it implies."""

    tau: np.ndarray
    phi: np.ndarray
    phi_dot: np.ndarray
    phi_ddot: np.ndarray
    length: np.ndarray
    length_rate: np.ndarray
    length_accel: np.ndarray
    tension: np.ndarray


@dataclass(frozen=True)
class AngleReference:
    """The damped deployment's reference: deploy_angle until `ramp_start` s into the
    deployment (reeling at `reel_rate` m/s from `length0` m), then `ramp`."""

    deploy_angle: float
    length0: float
    reel_rate: float
    ramp_start: float
    ramp: Ramp

    def from_length(self, length0: float) -> "AngleReference":
        """The same ramp, reached from another starting length (m) at the same reel rate:
        a deployment anchored where the tether measured at its start."""
        start = self.length0 + self.reel_rate * self.ramp_start
        return dataclasses.replace(self, length0=length0,
                                   ramp_start=(start - length0) / self.reel_rate)

    @property
    def duration(self) -> float:
        """The deployment's planned time (s): to the ramp's end."""
        return self.ramp_start + float(self.ramp.tau[-1])

    @property
    def peak_tension(self) -> float:
        """The reference's largest tension (N): the ramp's (before it, it only grows)."""
        return float(self.ramp.tension.max())

    def at(self, tau: float) -> tuple[float, float, float, float]:
        """(phi, phi_dot, phi_ddot, L) of the reference `tau` s into the deployment."""
        x = tau - self.ramp_start
        if x <= 0.0:
            return self.deploy_angle, 0.0, 0.0, self.length0 + self.reel_rate * tau
        rp = self.ramp
        if x >= rp.tau[-1]:
            return 0.0, 0.0, 0.0, float(rp.length[-1])
        i = min(int(x / rp.tau[-1] * GRID), GRID - 1)
        f = (x - rp.tau[i]) / (rp.tau[i + 1] - rp.tau[i])

        def lerp(a):
            return float(a[i] + f * (a[i + 1] - a[i]))
        return lerp(rp.phi), lerp(rp.phi_dot), lerp(rp.phi_ddot), lerp(rp.length)


@dataclass(frozen=True)
class Gains:
    """The law's gains: the angle loop's bandwidth omega (rad/s, critically damped) and
    the length loop's gain (rad of angle per m of length behind the reference)."""

    bandwidth: float
    length_gain: float

    @classmethod
    def of(cls, bandwidth: float, r: float, rate: float) -> "Gains":
        """The length loop LENGTH_BANDWIDTH as fast as the angle's: near the end of the
        ramp L_dot ~ (r w / 2) phi, so an angle k e closes it at (r w / 2) k."""
        return cls(bandwidth, 2.0 * LENGTH_BANDWIDTH * bandwidth / (r * rate))


def damped_rate(ref: AngleReference, gains: Gains, r: float, tau: float, s,
                lead: float = 0.0) -> float:
    """The reel rate (m/s) of the damped law `tau` s into the deployment, in the measured
    state `s` (a SlingState), evaluated `lead` s ahead: a sampled law leads by half its
    period to make up for the zero-order hold's lag (as `phases.ahead`), the state
    carried there by its rates (the angle's acceleration by the reference's)."""
    phi_r, phi_dot_r, phi_ddot_r, length_r = ref.at(tau + lead)
    phi = s.phi + lead * s.phi_dot
    phi_dot = s.phi_dot + lead * phi_ddot_r
    length = s.length + lead * s.length_rate
    w = gains.bandwidth
    target = min(phi_r + gains.length_gain * (length_r - length), ref.deploy_angle)
    v = phi_ddot_r - 2.0 * w * (phi_dot - phi_dot_r) - w * w * (phi - target)
    rate = s.theta_dot
    return (length * v + r * rate * rate * math.sin(phi)) / (2.0 * (rate - phi_dot))


# ------------------------------------------------------------------ the planner
@dataclass(frozen=True)
class RampProblem:
    """What a ramp must do: payload mass m (kg), hub radius r (m), hub rate w (rad/s),
    deployment angle (rad), initial length and the length it ends at (m), the tension
    ceiling (N) and the winch's rate (m/s) and acceleration (m/s^2) limits."""

    m: float
    r: float
    rate: float
    deploy_angle: float
    length0: float
    end_length: float
    ceiling: float
    winch_rate_limit: float
    winch_accel_limit: float


_S = np.linspace(0.0, 1.0, GRID + 1)
_BUMP = _S ** 2 * (1.0 - _S) ** 2  # the minimum-jerk ramp's rate profile
_BUMP_SLOPE = 2.0 * _S * (1.0 - _S) * (1.0 - 2.0 * _S)


def _trapezoid(y: np.ndarray, dx: float) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * dx)))


def _shape(coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ramp's shape on the unit interval: S(s) and its first two derivatives.

    S' is proportional to s^2 (1 - s)^2 exp(sum c_k T_k(2 s - 1)): zero, with its slope,
    at both ends, so the angle starts and stops with no rate and no acceleration
    (c = 0 is the minimum-jerk ramp)."""
    x = 2.0 * _S - 1.0
    series = np.concatenate(([0.0], coefficients))
    e = np.exp(chebyshev.chebval(x, series))
    q = _BUMP * e
    dq = (_BUMP_SLOPE + _BUMP * 2.0 * chebyshev.chebval(x, chebyshev.chebder(series))) * e
    area = _trapezoid(q, 1.0 / GRID)
    return area / area[-1], q / area[-1], dq / area[-1]


def ramp_of(pb: RampProblem, shape: tuple[np.ndarray, np.ndarray, np.ndarray],
            duration: float) -> tuple[float, Ramp]:
    """The ramp of `shape` (from `_shape`) lasting `duration` s, and the length (m) at
    which it must start to end at end_length.

    The angle falls as phi_d (1 - S(tau / duration)). Along it the law's reel rate is
    affine in the length, L_dot = a + b L, so the length is a closed-form integral.
    """
    area, q, dq = shape
    phi = pb.deploy_angle * (1.0 - area)
    phi_dot = -pb.deploy_angle / duration * q
    phi_ddot = -pb.deploy_angle / (duration * duration) * dq
    w, r = pb.rate, pb.r
    a = r * w * w * np.sin(phi) / (2.0 * (w - phi_dot))
    b = phi_ddot / (2.0 * (w - phi_dot))
    tau = _S * duration
    step = duration / GRID
    grow = np.exp(_trapezoid(b, step))
    pushed = _trapezoid(a / grow, step)
    start = pb.end_length / grow[-1] - pushed[-1]
    length = grow * (start + pushed)
    rate = a + b * length
    accel = np.gradient(rate, step)
    tension = pb.m * (r * w * w * np.cos(phi) + length * (w - phi_dot) ** 2 - accel)
    return start, Ramp(tau, phi, phi_dot, phi_ddot, length, rate, accel, tension)


def _reference(pb: RampProblem, shape, duration: float) -> AngleReference:
    start, ramp = ramp_of(pb, shape, duration)
    v = 0.5 * pb.r * pb.rate * math.sin(pb.deploy_angle)  # Eq. 7
    return AngleReference(pb.deploy_angle, pb.length0, v, (start - pb.length0) / v, ramp)


def _excess(pb: RampProblem, ramp: Ramp) -> float:
    """How far (a fraction; > 0: beyond) the ramp goes past the tension ceiling and the
    winch's limits, or reels in (a reel-in would turn the angle faster, but a deploying
    reel that reverses is not what a rig is built for)."""
    worst = [float(ramp.tension.max()) / pb.ceiling - 1.0,
             float(np.abs(ramp.length_rate).max()) / pb.winch_rate_limit - 1.0,
             -float(ramp.length_rate.min()) / float(ramp.length_rate.max()) - REVERSAL]
    if math.isfinite(pb.winch_accel_limit):
        worst.append(float(np.abs(ramp.length_accel).max()) / pb.winch_accel_limit - 1.0)
    return max(worst)


def _shortest(pb: RampProblem, coefficients: np.ndarray, natural: float
              ) -> AngleReference | None:
    """The shortest ramp of this shape within the limits (a longer ramp turns the angle
    more gently: its tension falls toward the final tension), or None if it would have
    to start before the deployment or go below the initial length."""
    shape = _shape(coefficients)

    def excess(duration):
        return _excess(pb, ramp_of(pb, shape, duration)[1])
    lo, hi = 1e-3 * natural, 4.0 * natural
    if excess(hi) > 0.0:
        return None
    if excess(lo) > 0.0:
        lo = brentq(excess, lo, hi, xtol=1e-6 * natural)
        while excess(lo) > 0.0:  # the root, from the feasible side
            lo += 1e-6 * natural
    ref = _reference(pb, shape, lo)
    if ref.ramp_start < 0.0 or ref.ramp.length.min() < pb.length0:
        return None
    return ref


@lru_cache(maxsize=32)
def plan_reference(pb: RampProblem) -> AngleReference:
    """The fastest reference within the problem's limits: over the ramp's shape, by
    Nelder-Mead from the minimum-jerk ramp, each shape at its shortest feasible
    duration. Deterministic: the same problem, the same ramp.

    Raises
    ------
    InfeasibleError
        Not even the minimum-jerk ramp keeps within the limits.
    """
    natural = pb.end_length / (0.5 * pb.r * pb.rate)  # the constant-angle deployment's time
    plain = np.zeros(SHAPE_TERMS)
    first = _shortest(pb, plain, natural)
    if first is None:
        raise InfeasibleError(
            "deploy_law = damped: no angle ramp from the deployment's start keeps the tension "
            f"within {pb.ceiling:.6g} N and the winch within its limits; raise "
            "damping_tension_margin or the winch limits")

    def cost(c):
        ref = _shortest(pb, c, natural)
        return math.inf if ref is None else ref.duration / natural
    best = minimize(cost, plain, method="Nelder-Mead",
                    options={"maxiter": 200, "xatol": 1e-4, "fatol": 1e-6,
                             "initial_simplex": np.vstack((plain, 0.5 * np.eye(SHAPE_TERMS)))})
    refined = _shortest(pb, best.x, natural)
    return refined if refined is not None and refined.duration < first.duration else first


def mission_reference(ms) -> AngleReference:
    """The damped reference of a `config.Mission` (deploy_law: damped), from its
    initial length, at its deployment rate, under its tension margin and winch limits."""
    m, r, w, lf = ms.payload_mass, ms.hub_radius, ms.deploy_start_rate, ms.final_length
    return plan_reference(RampProblem(
        m, r, w, ms.deploy_angle, ms.initial_length,
        lf + STOP_ANGLE / mission_gains(ms).length_gain,
        (1.0 + ms.damping_tension_margin) * m * w * w * (lf + r), ms.winch_rate_limit,
        ms.winch_accel_limit))


def mission_gains(ms) -> Gains:
    """The damped law's gains for a `config.Mission`."""
    return Gains.of(ms.damping_bandwidth, ms.hub_radius, ms.deploy_start_rate)


# ------------------------------------------------- the damped end of a spin at constrained power
@dataclass(frozen=True)
class SettlingRamp:
    """The damped end of a spin at constrained power: the hub's torque taken smoothly
    from full power to 0, so that the sling arrives at its final rate with the tether
    at rest.

    The tether's angle is what carries the torque to the payload: a hub at full power
    holds it at sin(phi) ~ c L theta_ddot / (r w^2) (c = 1 + r / L; 0.22 deg at 20 km
    and 5 kW), and a torque cut at the final rate leaves it librating there once the
    hub is held. Under torque the free mode is the hub swinging against the tether
    (`hub_swing_frequency`; 19 s on the paper's light hub), so a ramp many of its
    periods long leaves the angle following the torque down to 0 with next to nothing
    excited. The torque is torque0 (1 - S(x)) - brake S'(x), x = tau / duration,
    S = 10 x^3 - 15 x^4 + 6 x^5: it starts at the full power's torque and ends at 0,
    both with zero slope, and `brake` takes off what a hub nearer its final rate than
    the shortest ramp's area must not gain."""

    torque0: float  # N m
    brake: float  # N m
    duration: float  # s

    def torque(self, tau: float) -> float:
        """The hub torque (N m) `tau` s into the ramp (0 past its end)."""
        x = min(max(tau / self.duration, 0.0), 1.0)
        return self.torque0 * (1.0 - _step(x)) - self.brake * 30.0 * x * x * (1.0 - x) ** 2


def _step(x: float) -> float:
    """S(x) = 10 x^3 - 15 x^4 + 6 x^5: 0 to 1 on [0, 1], its rate and acceleration 0 at
    both ends."""
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)


def settling_ramp(inertia: float, shortest: float, power: float, rate0: float,
                  final_rate: float, torque_limit: float = math.inf) -> SettlingRamp:
    """The ramp for a deployed sling of `inertia` kg m^2 from `rate0` rad/s at full
    power (W, within the torque limit, N m) to `final_rate`: the S-ramp from P / w0
    whose area, torque0 duration / 2, brings the rigid sling to the final rate, or,
    if that is shorter than `shortest` s, the shortest ramp with the brake that keeps
    its area."""
    torque0 = min(power / rate0, torque_limit)
    gain = inertia * (final_rate - rate0)  # N m s the ramp must give
    duration = max(2.0 * gain / torque0, shortest)
    return SettlingRamp(torque0, 0.5 * torque0 - gain / duration, duration)


def settling_start_rate(inertia: float, shortest: float, power: float, final_rate: float
                        ) -> float:
    """The hub rate (rad/s) at which a spin at full power (W) hands over to its
    settling ramp: where the S-ramp from P / w that brings the sling (`inertia`) to
    the final rate, 2 J w (w_f - w) / P long, is the `shortest` T (s):
    w (w_f - w) = P T / (2 J), the larger root."""
    room = final_rate * final_rate - 2.0 * power * shortest / inertia
    return 0.5 * (final_rate + math.sqrt(max(room, 0.0)))
