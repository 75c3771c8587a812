"""The plant: the paper's planar sling with a powered hub (Eqs. 34-36 as corrected
in ERRATA.md), tether tension (Eq. 48), kinetic energy and the energy ledger.

Geometry: hub angle theta counter-clockwise, tether angle phi from the hub's
radial direction at the attachment point, clockwise; the payload sits at
p = r e(theta) + L e(theta - phi). The tether length L is driven by the winch
(an input), so the generalized coordinates are theta and phi.

The unlimited-power case of the paper (prescribed hub motion, Eq. 3) is the same
plant with the hub torque chosen by inverse dynamics (`hub_torque_for`), so one
plant serves both power cases.

Hot loops use plain floats and `math`: the stepping plant is called once per
control period by the ROS simulator and tens of thousands of times per offline run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .config import Mission, hub_swing_frequency
from .errors import CommandError

# RK4 sub-step size, in radians of the fastest oscillation (see `_rate_scale`).
# Far inside RK4's stability limit (2.8 rad); at 0.25 the energy ledger of every
# shipped mission closes to < 1e-6 (at 0.5 the tabletop spin-up does not).
SUBSTEP_SCALE = 0.25


class SlingState(NamedTuple):
    """Generalized coordinates and rates (rad, rad/s, m, m/s)."""

    theta: float
    theta_dot: float
    phi: float
    phi_dot: float
    length: float
    length_rate: float


@dataclass(frozen=True)
class PlantParams:
    """Physical constants and actuator limits of one sling (SI)."""

    payload_mass: float
    hub_radius: float
    hub_inertia: float
    power_limit: float = math.inf
    torque_limit: float = math.inf
    winch_rate_limit: float = math.inf
    winch_accel_limit: float = math.inf
    tether_length: float = math.inf  # all the tether on the reel: L stops there

    @classmethod
    def from_mission(cls, mission: Mission) -> "PlantParams":
        return cls(mission.payload_mass, mission.hub_radius, mission.hub_inertia,
                   mission.power_limit, mission.torque_limit, mission.winch_rate_limit,
                   mission.winch_accel_limit, mission.final_length)


def accelerations(p: PlantParams, s: SlingState, torque: float, length_accel: float
                  ) -> tuple[float, float]:
    """(theta_ddot, phi_ddot) of corrected Eqs. 36a/36b for hub torque and winch L_ddot.

    Eliminating phi_ddot between the two equations leaves the hub's effective
    inertia I_hub + m r^2 sin^2(phi), which never vanishes.
    """
    m, r = p.payload_mass, p.hub_radius
    _, wd, ph, phd, L, Ld = s
    sn, cs = math.sin(ph), math.cos(ph)
    rel = wd - phd
    g = 2.0 * Ld / L * rel - r / L * wd * wd * sn            # 36a right-hand side
    h = (m * r * length_accel * sn - 2.0 * m * L * Ld * rel
         - 2.0 * m * r * Ld * cs * rel + m * r * L * phd * sn * (2.0 * wd - phd))
    wdd = (torque + h + m * L * (L + r * cs) * g) / (p.hub_inertia + m * r * r * sn * sn)
    return wdd, (1.0 + r * cs / L) * wdd + g


def hub_torque_for(p: PlantParams, s: SlingState, theta_ddot: float,
                   length_accel: float = 0.0) -> float:
    """Inverse dynamics: the hub torque that produces `theta_ddot` in state `s`."""
    m, r = p.payload_mass, p.hub_radius
    _, wd, ph, phd, L, Ld = s
    sn, cs = math.sin(ph), math.cos(ph)
    rel = wd - phd
    g = 2.0 * Ld / L * rel - r / L * wd * wd * sn
    h = (m * r * length_accel * sn - 2.0 * m * L * Ld * rel
         - 2.0 * m * r * Ld * cs * rel + m * r * L * phd * sn * (2.0 * wd - phd))
    return (p.hub_inertia + m * r * r * sn * sn) * theta_ddot - h - m * L * (L + r * cs) * g


def tension(p: PlantParams, s: SlingState, theta_ddot: float, length_accel: float) -> float:
    """Eq. 48: tether tension on the payload along the tether (N)."""
    _, wd, ph, phd, L, _ = s
    r = p.hub_radius
    rel = wd - phd
    return p.payload_mass * (r * theta_ddot * math.sin(ph) + r * wd * wd * math.cos(ph)
                             + L * rel * rel - length_accel)


def kinetic_energy(p: PlantParams, s: SlingState) -> float:
    """Eq. 34 (corrected): hub plus payload kinetic energy (J)."""
    m, r = p.payload_mass, p.hub_radius
    _, wd, ph, phd, L, Ld = s
    rel = wd - phd
    return 0.5 * p.hub_inertia * wd * wd + 0.5 * m * (
        r * r * wd * wd + Ld * Ld + L * L * rel * rel
        + 2.0 * r * L * wd * rel * math.cos(ph) - 2.0 * r * Ld * wd * math.sin(ph))


def payload_speed(p: PlantParams, s: SlingState) -> float:
    """Inertial speed of the payload (m/s): sqrt(2 T_payload / m)."""
    hub = 0.5 * p.hub_inertia * s.theta_dot ** 2
    return math.sqrt(max(0.0, 2.0 * (kinetic_energy(p, s) - hub) / p.payload_mass))


class Applied(NamedTuple):
    """What the actuators actually did with a command, and which limits acted."""

    torque: float
    winch_rate: float
    clamped: tuple[str, ...]  # names of the limits that changed the command


class Measurement(NamedTuple):
    """What the sensors read at the plant's current instant."""

    state: SlingState
    torque: float          # hub torque being applied (N m)
    tension: float         # Eq. 48 (N)
    power: float           # torque * theta_dot (W)
    kinetic_energy: float  # (J)
    input_energy: float    # integral of torque * theta_dot (J)
    braking_energy: float  # work taken by the winch, integral of tension * L_dot (J)


class Plant:
    """The stepping plant: advance by dt with (hub torque, winch rate) held over the step.

    The caller owns the clock (sim time = step count x dt), so the plant keeps none.

    Actuator limits act here, as they do on hardware: the torque is clipped to
    torque_limit and to |torque * theta_dot| <= power_limit at the start of the
    step; the winch rate to winch_rate_limit. An ideal winch (infinite
    acceleration limit) steps to the commanded rate; the impulsive tether work of
    that step is booked in the braking energy so the ledger still closes.
    """

    def __init__(self, params: PlantParams, state: SlingState, input_energy: float = 0.0,
                 braking_energy: float = 0.0):
        self.params = params
        self._y = [*map(float, state), float(input_energy), float(braking_energy)]
        self._torque = 0.0
        self._winch_target = float(state.length_rate)
        self._energy0 = kinetic_energy(params, state) - input_energy + braking_energy

    @property
    def state(self) -> SlingState:
        return SlingState(*self._y[:6])

    def _length_accel(self) -> float:
        """Winch acceleration at this instant (0 once the rate command is reached)."""
        a = self.params.winch_accel_limit
        gap = self._winch_target - self._y[5]
        if math.isinf(a) or gap == 0.0:
            return 0.0
        return math.copysign(a, gap)

    def measure(self) -> Measurement:
        p, s = self.params, self.state
        lacc = self._length_accel()
        wdd, _ = accelerations(p, s, self._torque, lacc)
        return Measurement(s, self._torque, tension(p, s, wdd, lacc),
                           self._torque * s.theta_dot, kinetic_energy(p, s),
                           self._y[6], self._y[7])

    def ledger_residual(self) -> float:
        """Kinetic energy minus (initial energy + input - braking): zero when energy is conserved."""
        return kinetic_energy(self.params, self.state) - (self._energy0 + self._y[6] - self._y[7])

    def limit(self, torque: float, winch_rate: float) -> Applied:
        """Apply the actuator limits to a command; NaN or infinite commands raise CommandError."""
        if not (math.isfinite(torque) and math.isfinite(winch_rate)):
            raise CommandError(f"command (torque={torque!r} N m, winch_rate={winch_rate!r} m/s) "
                               "is not finite; it was not applied")
        p, clamped = self.params, []
        if abs(torque) > p.torque_limit:
            torque, clamped = math.copysign(p.torque_limit, torque), ["torque_limit"]
        wd = self._y[1]
        if abs(torque * wd) > p.power_limit:
            torque = math.copysign(p.power_limit / abs(wd), torque)
            clamped.append("power_limit")
        if abs(winch_rate) > p.winch_rate_limit:
            winch_rate = math.copysign(p.winch_rate_limit, winch_rate)
            clamped.append("winch_rate_limit")
        if winch_rate > 0.0 and self._y[4] >= p.tether_length:
            winch_rate = 0.0
            clamped.append("tether_length")
        return Applied(torque, winch_rate, tuple(clamped))

    def step(self, dt: float, torque: float, winch_rate: float) -> Applied:
        """Advance by `dt` seconds holding the (limited) command; return what was applied."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise CommandError(f"step dt = {dt!r} s: must be a positive finite number")
        applied = self.limit(torque, winch_rate)
        self._torque, self._winch_target = applied.torque, applied.winch_rate
        a = self.params.winch_accel_limit
        if math.isinf(a):  # ideal winch: the rate steps, the tether takes the impulse
            self._set_rate(applied.winch_rate)
            self._run(dt, 0.0)
        else:  # ramp at the limit until the commanded rate is reached, then hold it
            gap = applied.winch_rate - self._y[5]
            ramp = min(dt, abs(gap) / a)
            if ramp > 0.0:
                self._run(ramp, math.copysign(a, gap))
                if ramp < dt and self._winch_target == applied.winch_rate:
                    self._y[5] = applied.winch_rate  # reached: remove the ramp's round-off
            if dt - ramp > 0.0:
                self._run(dt - ramp, 0.0)
        return applied

    def _set_rate(self, rate: float) -> None:
        """Step the reel-out rate; the impulsive tether work changes only the L_dot
        terms of Eq. 34, 1/2 m (L_dot^2 - 2 r L_dot theta_dot sin(phi)), and is
        booked as braking energy."""
        y, p = self._y, self.params
        v = y[5]
        y[7] -= 0.5 * p.payload_mass * (rate - v) * (rate + v - 2.0 * p.hub_radius * y[1]
                                                     * math.sin(y[2]))
        y[5] = rate

    def _run(self, duration: float, lacc: float) -> None:
        """Integrate `duration` s at L_ddot = lacc; the reel stops dead at the tether's end."""
        y = self._y
        hit = _first_reach(self.params.tether_length - y[4], y[5], lacc, duration)
        if hit is None:
            self._integrate(duration, lacc)
            return
        if hit > 0.0:
            self._integrate(hit, lacc)
        y[4] = self.params.tether_length
        self._set_rate(0.0)
        self._winch_target = 0.0
        if duration - hit > 0.0:
            self._integrate(duration - hit, 0.0)

    def _integrate(self, dt: float, lacc: float) -> None:
        """Classical RK4 over dt with L_ddot = lacc, in sub-steps sized to the dynamics.

        L and L_dot are exact polynomials in time under a constant L_ddot, so RK4
        carries only (theta_dot, phi, phi_dot) and integrates theta and the two
        energy integrals by the same quadrature.
        """
        p, y = self.params, self._y
        m, r, inertia, tau = p.payload_mass, p.hub_radius, p.hub_inertia, self._torque
        mr = m * r
        sin, cos = math.sin, math.cos

        def f(L, Ld, wd, ph, phd):
            """(theta_ddot, phi_ddot, tension power T L_dot): accelerations() inlined for speed."""
            sn, cs = sin(ph), cos(ph)
            rel = wd - phd
            g = 2.0 * Ld / L * rel - r / L * wd * wd * sn
            h = (mr * lacc * sn - 2.0 * m * L * Ld * rel - 2.0 * mr * Ld * cs * rel
                 + mr * L * phd * sn * (2.0 * wd - phd))
            wdd = (tau + h + m * L * (L + r * cs) * g) / (inertia + mr * r * sn * sn)
            phdd = (1.0 + r * cs / L) * wdd + g
            return wdd, phdd, m * (r * wdd * sn + r * wd * wd * cs + L * rel * rel - lacc) * Ld

        th, wd, ph, phd, L, Ld, e_in, e_br = y
        k1 = f(L, Ld, wd, ph, phd)
        # sqrt(|phi_ddot|): a strongly forced swing (a short tether on an accelerating hub)
        scale = _rate_scale(y, p) + math.sqrt(abs(k1[1]))
        n = max(1, math.ceil(dt * scale / SUBSTEP_SCALE))
        h = dt / n
        hh = 0.5 * h
        for i in range(n):
            Lm, Ldm = L + hh * Ld + 0.5 * lacc * hh * hh, Ld + lacc * hh  # mid-step
            L1, Ld1 = L + h * Ld + 0.5 * lacc * h * h, Ld + lacc * h  # end of sub-step
            a1, b1, c1 = k1 if i == 0 else f(L, Ld, wd, ph, phd)
            w2, p2, q2 = wd + hh * a1, ph + hh * phd, phd + hh * b1
            a2, b2, c2 = f(Lm, Ldm, w2, p2, q2)
            w3, p3, q3 = wd + hh * a2, ph + hh * q2, phd + hh * b2
            a3, b3, c3 = f(Lm, Ldm, w3, p3, q3)
            w4, p4, q4 = wd + h * a3, ph + h * q3, phd + h * b3
            a4, b4, c4 = f(L1, Ld1, w4, p4, q4)
            h6 = h / 6.0
            th += h6 * (wd + 2.0 * w2 + 2.0 * w3 + w4)
            e_in += h6 * tau * (wd + 2.0 * w2 + 2.0 * w3 + w4)
            e_br += h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
            wd += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            ph += h6 * (phd + 2.0 * q2 + 2.0 * q3 + q4)
            phd += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            L, Ld = L1, Ld1
        y[:] = th, wd, ph, phd, L, Ld, e_in, e_br


def _first_reach(gap: float, rate: float, accel: float, horizon: float) -> float | None:
    """First time in [0, horizon] at which rate t + accel t^2 / 2 reaches gap >= 0."""
    if gap <= 0.0:
        return 0.0 if rate > 0.0 or accel > 0.0 else None
    if accel == 0.0:
        roots = [gap / rate] if rate > 0.0 else []
    else:
        disc = rate * rate + 2.0 * accel * gap
        if disc < 0.0:
            return None
        root = math.sqrt(disc)
        roots = [(-rate + root) / accel, (-rate - root) / accel]
    roots = [t for t in roots if 0.0 <= t <= horizon]
    return min(roots) if roots else None


def _rate_scale(y: list[float], params: PlantParams) -> float:
    """An upper estimate (1/s) of the fastest motion the sub-steps must resolve:
    the tether's libration and the hub's swing against it (`hub_swing_frequency`),
    plus the tether's own swing and the reel-out, |phi_dot| and 2 |L_dot| / L."""
    wd, phd, L, Ld = abs(y[1]), abs(y[3]), y[4], abs(y[5])
    return (hub_swing_frequency(params.payload_mass, params.hub_radius, params.hub_inertia, L, wd)
            + phd + 2.0 * Ld / L)
