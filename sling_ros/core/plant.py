"""The stepping plant: the sling advanced by one control period with the
(limited) command held, its sensors, the actuator limits and the energy ledger.

The ROS simulator calls exactly `Plant.step`; the offline closed-loop run and the
controller's one-period prediction call the same compiled code. The state is
integrated by classical RK4 in sub-steps sized to the fastest motion (the hub
swinging against the tether, the tether's libration, the reel-out), on the
equations of `dynamics.py`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .dynamics import (PlantParams, SlingState, _accelerations, _kinetic_energy, _tension,
                       hub_swing_frequency, kernel)
from .errors import CommandError

# RK4 sub-step size, in radians of the fastest oscillation (see `_rate_scale`).
# Far inside RK4's stability limit (2.8 rad); at 0.25 the energy ledger of every
# shipped mission closes to < 1e-6 (at 0.5 the tabletop spin-up does not).
SUBSTEP_SCALE = 0.25
# Beyond this many sub-steps in one integration the motion is past the model: the
# tether's swing, as L -> 0, grows without bound (phi_dot ~ 1 / L^2 as it is reeled in).
MAX_SUBSTEPS = 100_000

# Limits that can change a command, by the bit `_limit` sets for each.
LIMITS = ("torque_limit", "power_limit", "winch_rate_limit", "tether_length")
REFUSED = 1 << len(LIMITS)  # `_step`'s bit for a step not taken (the tether at the hub)

# The plant's working vector: the state, the two energy integrals, the command held, and
# the lowest tension of the last step.
_TH, _WD, _PH, _PHD, _L, _LD, _EIN, _EBR, _TORQUE, _TARGET, _TMIN = range(11)


class Applied(NamedTuple):
    """What the actuators did with a command: torque (N m), winch_rate (m/s), and
    `clamped`, the names of the limits (`LIMITS`) that changed it."""

    torque: float
    winch_rate: float
    clamped: tuple[str, ...]


# Past 90 deg from the radial at its exit point the tether lies on the hub's rim: it
# wraps, which the model (a fixed exit point) does not describe. The paper deploys at
# 90 deg, where a law overshoots by microradians and a free libration swings back to
# about 90 deg: within 1 deg more the exit point moves by under 2 % of the radius,
# which the model may ignore; beyond it the run stops.
WRAP_ANGLE = math.radians(91.0)


class Slack(NamedTuple):
    """Where a simulated tether left the taut-tether model: slack (tension < 0); with
    an `angle`, wrapping on the hub (|phi| past WRAP_ANGLE); with `reeled_in`, reeled in
    to the hub (L at 0, where the tether-angle equation is singular, or the state no
    longer finite). Within `span` s after `time` (s, the last sample the model held
    at), the tension there (N)."""

    time: float
    span: float
    tension: float
    angle: float | None = None  # (rad) the tether's angle, when it wrapped
    reeled_in: bool = False

    def describe(self) -> str:
        where = f"within {self.span:.6g} s after" if self.span else "at"
        if self.reeled_in:
            what = f"tether reeled in to the hub {where} t = {self.time:.9g} s"
        elif self.angle is None:
            what = f"slack tether {where} t = {self.time:.9g} s (tension {self.tension:.6g} N)"
        else:
            what = (f"tether wrapping on the hub {where} t = {self.time:.9g} s (angle "
                    f"{self.angle:.6g} rad, past 91 deg)")
        return what + ", where the equations, a taut tether's, no longer describe the sling"


class Measurement(NamedTuple):
    """What the sensors read at the plant's current instant."""

    state: SlingState
    torque: float          # hub torque being applied (N m)
    tension: float         # Eq. 48 (N)
    power: float           # torque * theta_dot (W)
    kinetic_energy: float  # (J)
    input_energy: float    # integral of torque * theta_dot (J)
    braking_energy: float  # work taken by the winch, integral of tension * L_dot (J)


def limit(p: PlantParams, torque: float, winch_rate: float, theta_dot: float, length: float
          ) -> Applied:
    """The actuator limits, as the plant applies them to a command.

    The torque is clipped to torque_limit, then to |torque * theta_dot| <=
    power_limit; the winch rate to winch_rate_limit, and to 0 outward once the
    tether is all out (length >= tether_length).

    Parameters
    ----------
    p : the sling and its limits.
    torque : commanded hub torque (N m). winch_rate : commanded reel-out rate (m/s).
    theta_dot : hub rate now (rad/s). length : tether length now (m).

    Returns
    -------
    Applied

    Raises
    ------
    CommandError
        A NaN or infinite command, which is never applied.
    """
    if not (math.isfinite(torque) and math.isfinite(winch_rate)):
        raise CommandError(f"command (torque={torque!r} N m, winch_rate={winch_rate!r} m/s) "
                           "is not finite; it was not applied")
    torque, winch_rate, flags = _limit(p.packed, torque, winch_rate, theta_dot, length)
    return Applied(torque, winch_rate, _clamped(flags))


def _clamped(flags: int) -> tuple[str, ...]:
    if not flags:
        return ()
    return tuple(name for bit, name in enumerate(LIMITS) if flags >> bit & 1)


class Plant:
    """The stepping plant: advance by dt with (hub torque, winch rate) held over the step.

    The caller owns the clock (sim time = step count x dt), so the plant keeps none.

    Actuator limits act here (`limit`), as they do on hardware, at the start of
    each step. An ideal winch (infinite acceleration limit) steps to the
    commanded rate; the impulsive tether work of that step is booked in the
    braking energy so the ledger still closes. A winch with an acceleration limit
    ramps at it, the switch to the held rate split exactly inside the step. The
    reel stops dead at the tether's end.

    A docked plant is the retracted payload latched at the hub's rim: one rigid body
    that the torque alone spins (exactly, at constant torque over the step), its
    tether unloaded and the latch taking the payload's centripetal load, which the
    tension sensor then reads. The first step that pays the reel out releases it,
    the payload co-rotating with the hub (phi_dot = 0, L_dot = 0).

    A step that would take the tether to zero length (the state out of the finite
    numbers, or its swing past MAX_SUBSTEPS) is not taken: the plant keeps the state
    it began in, and `slack` reports the tether reeled in. A `cut` plant has lost its
    tether (an emulated rig carries on so where the taut equations fail): the hub
    turns alone under the torque, the reel runs at the winch's rate between its ends,
    the tether's angle stays where it was, and the sensor reads no tension.

    Parameters
    ----------
    params : the sling and its limits.
    state : the initial state.
    input_energy, braking_energy : the ledger's initial integrals (J).
    docked : the payload starts latched (its tether angle and length held).
    """

    def __init__(self, params: PlantParams, state: SlingState, input_energy: float = 0.0,
                 braking_energy: float = 0.0, docked: bool = False):
        self.params = params
        self._packed = params.packed
        self._y = np.array([*map(float, state), input_energy, braking_energy, 0.0,
                            state.length_rate, math.inf], dtype=float)
        self.docked = docked
        self.severed = False  # `cut`: the hub alone
        self._reeled_in = False  # a step refused at zero length (`slack`)
        if docked:
            self._y[[_PHD, _LD, _TARGET]] = 0.0  # latched: co-rotating, the reel held
            rigid = self._y.copy()
            rigid[_WD] = 1.0
            self._rigid_inertia = 2.0 * kinetic_energy_of(self._packed, rigid)
            # the payload's distance from the axis, from its share of that inertia
            self._radius = math.sqrt((self._rigid_inertia - params.hub_inertia)
                                     / params.payload_mass)
        self._energy0 = kinetic_energy_of(self._packed, self._y) - input_energy + braking_energy

    @property
    def state(self) -> SlingState:
        return SlingState(*self._y[:6].tolist())

    @property
    def lowest_tension(self) -> float:
        """The lowest tension (N) while the last step ran, at its RK4 points (inf before
        the first step). Below 0 the tether went slack: the equations, of a taut tether,
        no longer describe the sling, and the offline runs stop there."""
        return float(self._y[_TMIN])

    def slack(self, t: float, dt: float) -> Slack | None:
        """The slack (wrap, reel-in) of the last step, taken from `t` (s) for `dt` s;
        None: the tether taut and clear of the hub."""
        low, phi = self.lowest_tension, float(self._y[_PH])
        if self._reeled_in:
            return Slack(t, dt, self.measure().tension, reeled_in=True)
        if low < 0.0:
            return Slack(t, dt, low)
        return Slack(t, dt, low, phi) if abs(phi) > WRAP_ANGLE else None

    def measure(self) -> Measurement:
        """The sensors' reading now: state, held torque, tension, power, energies."""
        if self.severed:  # (the taut tether's tension and energy are singular at L = 0)
            y, state = self._y, self.state
            torque = float(y[_TORQUE])
            return Measurement(state, torque, 0.0, torque * state.theta_dot,
                               0.5 * self.params.hub_inertia * state.theta_dot ** 2,
                               float(y[_EIN]), float(y[_EBR]))
        *s, torque, tension, ke, e_in, e_br = _measure(self._packed, self._y)
        state = SlingState(*s)
        if self.docked:  # the latch's load: the payload's centripetal force
            tension = self.params.payload_mass * self._radius * state.theta_dot ** 2
        return Measurement(state, torque, tension, torque * state.theta_dot, ke, e_in, e_br)

    def ledger_residual(self) -> float:
        """Kinetic energy minus (initial energy + input - braking): zero when energy is
        conserved (J)."""
        y = self._y
        return kinetic_energy_of(self._packed, y) - (self._energy0 + y[_EIN] - y[_EBR])

    def limit(self, torque: float, winch_rate: float) -> Applied:
        """`limit` at the plant's current state."""
        return limit(self.params, torque, winch_rate, float(self._y[_WD]), float(self._y[_L]))

    def step(self, dt: float, torque: float, winch_rate: float) -> Applied:
        """Advance by `dt` seconds holding the (limited) command.

        Parameters
        ----------
        dt : step (s), positive and finite.
        torque : commanded hub torque (N m). winch_rate : commanded reel-out rate (m/s).

        Returns
        -------
        Applied
            What the actuators applied.

        Raises
        ------
        CommandError
            A bad dt or a non-finite command; the plant is left unchanged.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise CommandError(f"step dt = {dt!r} s: must be a positive finite number")
        if not (math.isfinite(torque) and math.isfinite(winch_rate)):
            limit(self.params, torque, winch_rate, 0.0, 0.0)  # raises, naming the command
        if self.docked and winch_rate > 0.0:
            self.docked = False  # paying out lifts the payload off its latch
        if self.severed:
            return self._step_severed(dt, torque, winch_rate)
        if self.docked:
            return self._step_docked(dt, torque)
        torque, winch_rate, flags = _step(self._packed, self._y, dt, torque, winch_rate)
        self._reeled_in = self._reeled_in or bool(flags & REFUSED)
        return Applied(torque, winch_rate, _clamped(flags))

    def cut(self) -> None:
        """The tether lost: from the next step on, the hub alone (see the class)."""
        self.severed, self.docked = True, False
        self._y[[_PHD, _LD]] = 0.0

    def _step_severed(self, dt: float, torque: float, winch_rate: float) -> Applied:
        y, p = self._y, self.params
        torque, winch_rate, flags = _limit(self._packed, torque, winch_rate, y[_WD], y[_L])
        if winch_rate < 0.0 and y[_L] <= 0.0:  # all in
            winch_rate, flags = 0.0, flags | 8
        accel = torque / p.hub_inertia
        turned = y[_WD] * dt + 0.5 * accel * dt * dt
        y[_TH] += turned
        y[_WD] += accel * dt
        y[_EIN] += torque * turned
        free = y[_L] + winch_rate * dt
        y[_L] = min(max(free, 0.0), p.tether_length)
        y[_LD] = winch_rate if y[_L] == free else 0.0  # at an end the reel stops dead
        y[_TORQUE], y[_TARGET], y[_TMIN] = torque, y[_LD], math.inf
        return Applied(torque, winch_rate, _clamped(flags))

    def _step_docked(self, dt: float, torque: float) -> Applied:
        """The rigid sling under the (limited) torque; the reel held, and no tether to
        go slack."""
        y = self._y
        torque, _, flags = _limit(self._packed, torque, 0.0, y[_WD], y[_L])
        accel = torque / self._rigid_inertia
        turned = y[_WD] * dt + 0.5 * accel * dt * dt
        y[_TH] += turned
        y[_WD] += accel * dt
        y[_EIN] += torque * turned  # the work done: the rigid body's kinetic energy gained
        y[_TORQUE], y[_TARGET], y[_TMIN] = torque, 0.0, math.inf
        return Applied(torque, 0.0, _clamped(flags))


def state_after(p: PlantParams, s: SlingState, dt: float, torque: float, winch_rate: float,
                periods: int = 1) -> SlingState:
    """The state `periods` control periods on from `s` with (torque, winch_rate) held:
    where a command sent now starts to act on a plant that applies it that late."""
    for _ in range(periods):
        plant = Plant(p, s)
        plant.step(dt, torque, winch_rate)
        s = plant.state
    return s


def predict_rate(p: PlantParams, s: SlingState, dt: float, torque: float, winch_rate: float
                 ) -> float:
    """Hub rate (rad/s) after holding (torque, winch_rate) for `dt` s from `s`: a
    plant started at `s` (winch at its rate) and stepped once."""
    return _predict_rate(p.packed, s.theta, s.theta_dot, s.phi, s.phi_dot, s.length,
                         s.length_rate, dt, torque, winch_rate)


def kinetic_energy_of(packed, y) -> float:
    return _kinetic_energy(packed[0], packed[1], packed[2], y[_WD], y[_PH], y[_PHD], y[_L],
                           y[_LD])


# ------------------------------------------------------------------ compiled plant
@kernel
def _limit(P, torque, winch_rate, wd, length):
    """(torque, winch rate, bits of LIMITS that acted) for finite commands."""
    flags = 0
    if abs(torque) > P[4]:
        torque = math.copysign(P[4], torque)
        flags |= 1
    if abs(torque * wd) > P[3]:
        torque = math.copysign(P[3] / abs(wd), torque)
        flags |= 2
    if abs(winch_rate) > P[5]:
        winch_rate = math.copysign(P[5], winch_rate)
        flags |= 4
    if winch_rate > 0.0 and length >= P[7]:
        winch_rate = 0.0
        flags |= 8
    return torque, winch_rate, flags


@kernel
def _length_accel(P, y):
    """Winch acceleration at this instant (0 once the rate command is reached)."""
    a = P[6]
    gap = y[_TARGET] - y[_LD]
    if math.isinf(a) or gap == 0.0:
        return 0.0
    return math.copysign(a, gap)


@kernel
def _measure(P, y):
    lacc = _length_accel(P, y)
    wdd, _ = _accelerations(P[0], P[1], P[2], y[_TORQUE], lacc, y[_WD], y[_PH], y[_PHD], y[_L],
                            y[_LD])
    ten = _tension(P[0], P[1], wdd, lacc, y[_WD], y[_PH], y[_PHD], y[_L])
    ke = _kinetic_energy(P[0], P[1], P[2], y[_WD], y[_PH], y[_PHD], y[_L], y[_LD])
    return (y[_TH], y[_WD], y[_PH], y[_PHD], y[_L], y[_LD], y[_TORQUE], ten, ke, y[_EIN],
            y[_EBR])


@kernel
def _step(P, y, dt, torque, winch_rate):
    before = y.copy()
    torque, winch_rate, flags = _limit(P, torque, winch_rate, y[_WD], y[_L])
    y[_TORQUE], y[_TARGET], y[_TMIN] = torque, winch_rate, math.inf
    a = P[6]
    if math.isinf(a):  # ideal winch: the rate steps, the tether takes the impulse
        _set_rate(P, y, winch_rate)
        _run(P, y, dt, 0.0)
    else:  # ramp at the limit until the commanded rate is reached, then hold it
        gap = winch_rate - y[_LD]
        ramp = min(dt, abs(gap) / a)
        if ramp > 0.0:
            _run(P, y, ramp, math.copysign(a, gap))
            if ramp < dt and y[_TARGET] == winch_rate:
                y[_LD] = winch_rate  # reached: remove the ramp's round-off
        if dt - ramp > 0.0:
            _run(P, y, dt - ramp, 0.0)
    if not (y[_L] > 0.0 and np.isfinite(y).all()):  # the tether at the hub: past the model
        y[:] = before
        flags |= REFUSED
    return torque, winch_rate, flags


@kernel
def _predict_rate(P, th, wd, ph, phd, L, Ld, dt, torque, winch_rate):
    y = np.empty(11)
    y[0], y[1], y[2], y[3], y[4], y[5] = th, wd, ph, phd, L, Ld
    y[_EIN], y[_EBR], y[_TORQUE], y[_TARGET] = 0.0, 0.0, 0.0, Ld
    _step(P, y, dt, torque, winch_rate)
    return y[_WD]


@kernel
def _set_rate(P, y, rate):
    """Step the reel-out rate; the impulsive tether work changes only the L_dot
    terms of Eq. 34, 1/2 m (L_dot^2 - 2 r L_dot theta_dot sin(phi)), and is
    booked as braking energy."""
    v = y[_LD]
    y[_EBR] -= 0.5 * P[0] * (rate - v) * (rate + v - 2.0 * P[1] * y[_WD] * math.sin(y[_PH]))
    y[_LD] = rate


@kernel
def _run(P, y, duration, lacc):
    """Integrate `duration` s at L_ddot = lacc; the reel stops dead at the tether's end."""
    hit = _first_reach(P[7] - y[_L], y[_LD], lacc, duration)
    if hit < 0.0:
        _integrate(P, y, duration, lacc)
        return
    if hit > 0.0:
        _integrate(P, y, hit, lacc)
    y[_L] = P[7]
    _set_rate(P, y, 0.0)
    y[_TARGET] = 0.0
    if duration - hit > 0.0:
        _integrate(P, y, duration - hit, 0.0)


@kernel
def _first_reach(gap, rate, accel, horizon):
    """First time in [0, horizon] at which rate t + accel t^2 / 2 reaches gap >= 0;
    -1 if it does not."""
    if gap <= 0.0:
        return 0.0 if rate > 0.0 or accel > 0.0 else -1.0
    best = math.inf
    if accel == 0.0:
        if rate > 0.0:
            t = gap / rate
            if 0.0 <= t <= horizon:
                best = t
    else:
        disc = rate * rate + 2.0 * accel * gap
        if disc < 0.0:
            return -1.0
        root = math.sqrt(disc)
        for t in ((-rate + root) / accel, (-rate - root) / accel):
            if 0.0 <= t <= horizon and t < best:
                best = t
    return best if best < math.inf else -1.0


@kernel
def _derivatives(m, r, inertia, tau, lacc, L, Ld, wd, ph, phd):
    """(theta_ddot, phi_ddot, tension T) at one point."""
    wdd, phdd = _accelerations(m, r, inertia, tau, lacc, wd, ph, phd, L, Ld)
    return wdd, phdd, _tension(m, r, wdd, lacc, wd, ph, phd, L)


@kernel
def _rate_scale(P, wd, phd, L, Ld):
    """An upper estimate (1/s) of the fastest motion the sub-steps must resolve:
    the tether's libration and the hub's swing against it (`hub_swing_frequency`),
    plus the tether's own swing and the reel-out, |phi_dot| and 2 |L_dot| / L."""
    return hub_swing_frequency(P[0], P[1], P[2], L, abs(wd)) + abs(phd) + 2.0 * abs(Ld) / L


@kernel
def _integrate(P, y, dt, lacc):
    """Classical RK4 over dt with L_ddot = lacc, in sub-steps sized to the dynamics.

    L and L_dot are exact polynomials in time under a constant L_ddot, so RK4
    carries only (theta_dot, phi, phi_dot) and integrates theta and the two
    energy integrals by the same quadrature.
    """
    m, r, inertia, tau = P[0], P[1], P[2], y[_TORQUE]
    th, wd, ph, phd, L, Ld, e_in, e_br = y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7]
    lowest = y[_TMIN]
    a1, b1, c1 = _derivatives(m, r, inertia, tau, lacc, L, Ld, wd, ph, phd)
    # sqrt(|phi_ddot|): a strongly forced swing (a short tether on an accelerating hub)
    scale = _rate_scale(P, wd, phd, L, Ld) + math.sqrt(abs(b1))
    steps = dt * scale / SUBSTEP_SCALE
    if not steps <= MAX_SUBSTEPS:  # (or NaN) a tether reeled in to the hub: no state
        y[_WD] = math.nan  # Plant.step refuses the step
        return
    n = max(1, math.ceil(steps))
    h = dt / n
    hh = 0.5 * h
    for i in range(n):
        Lm, Ldm = L + hh * Ld + 0.5 * lacc * hh * hh, Ld + lacc * hh  # mid-step
        L1, Ld1 = L + h * Ld + 0.5 * lacc * h * h, Ld + lacc * h  # end of sub-step
        if i > 0:
            a1, b1, c1 = _derivatives(m, r, inertia, tau, lacc, L, Ld, wd, ph, phd)
        w2, p2, q2 = wd + hh * a1, ph + hh * phd, phd + hh * b1
        a2, b2, c2 = _derivatives(m, r, inertia, tau, lacc, Lm, Ldm, w2, p2, q2)
        w3, p3, q3 = wd + hh * a2, ph + hh * q2, phd + hh * b2
        a3, b3, c3 = _derivatives(m, r, inertia, tau, lacc, Lm, Ldm, w3, p3, q3)
        w4, p4, q4 = wd + h * a3, ph + h * q3, phd + h * b3
        a4, b4, c4 = _derivatives(m, r, inertia, tau, lacc, L1, Ld1, w4, p4, q4)
        lowest = min(lowest, c1, c2, c3, c4)
        h6 = h / 6.0
        th += h6 * (wd + 2.0 * w2 + 2.0 * w3 + w4)
        e_in += h6 * tau * (wd + 2.0 * w2 + 2.0 * w3 + w4)
        e_br += h6 * (c1 * Ld + 2.0 * c2 * Ldm + 2.0 * c3 * Ldm + c4 * Ld1)  # power T L_dot
        wd += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        ph += h6 * (phd + 2.0 * q2 + 2.0 * q3 + q4)
        phd += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        L, Ld = L1, Ld1
    y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7] = th, wd, ph, phd, L, Ld, e_in, e_br
    y[_TMIN] = lowest
