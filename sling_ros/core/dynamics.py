"""The dynamics kernel: the only place where the sling's equations are written.

The paper's planar sling with a powered hub (Eqs. 34-36 as corrected in
ERRATA.md) and the tether tension (Eq. 48). Geometry: hub angle theta
counter-clockwise, tether angle phi from the hub's radial direction at the
attachment point, clockwise; the payload sits at p = r e(theta) + L e(theta - phi).
The tether length L is driven by the winch (an input), so the generalized
coordinates are theta and phi.

Everything that needs the equations calls these functions: the stepping plant
(`plant.py`), the inverse-dynamics hub laws of the controller, the continuous
reference (`simulate.py`) and the supervision's energy ledger. They are compiled
with numba (`NUMBA_DISABLE_JIT=1` runs the very same code as plain Python); the
`_`-prefixed scalar kernels are what compiled code calls, the public functions
take a `PlantParams` and a `SlingState`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

from numba import njit

# Compiled once per machine and cached beside the source; no fastmath, so the
# compiled arithmetic is IEEE's, operation for operation, as in plain Python.
kernel = njit(cache=True, nogil=True)


class SlingState(NamedTuple):
    """Generalized coordinates and rates of the sling.

    Attributes: theta (rad), theta_dot (rad/s), phi (rad), phi_dot (rad/s),
    length L (m), length_rate L_dot (m/s).
    """

    theta: float
    theta_dot: float
    phi: float
    phi_dot: float
    length: float
    length_rate: float


@dataclass(frozen=True)
class PlantParams:
    """Physical constants and actuator limits of one sling (SI units).

    Attributes: payload_mass (kg), hub_radius r (m), hub_inertia (kg m^2),
    power_limit (W), torque_limit (N m), winch_rate_limit (m/s),
    winch_accel_limit (m/s^2), tether_length (m: all the tether on the reel, L
    stops there). An infinite limit is no limit.
    """

    payload_mass: float
    hub_radius: float
    hub_inertia: float
    power_limit: float = math.inf
    torque_limit: float = math.inf
    winch_rate_limit: float = math.inf
    winch_accel_limit: float = math.inf
    tether_length: float = math.inf

    @classmethod
    def from_mission(cls, mission) -> "PlantParams":
        """The plant of a `config.Mission`: its sling, its limits, its final length."""
        return cls(mission.payload_mass, mission.hub_radius, mission.hub_inertia,
                   mission.power_limit, mission.torque_limit, mission.winch_rate_limit,
                   mission.winch_accel_limit, mission.final_length)

    @cached_property
    def packed(self) -> tuple[float, ...]:
        """The fields as a tuple of floats, in order: what the compiled plant takes."""
        return tuple(float(v) for v in (
            self.payload_mass, self.hub_radius, self.hub_inertia, self.power_limit,
            self.torque_limit, self.winch_rate_limit, self.winch_accel_limit, self.tether_length))


# ------------------------------------------------------------------ scalar kernels
@kernel
def _terms(m, r, lacc, wd, ph, phd, L, Ld):
    """Terms of corrected Eqs. 36a/36b: (g, h, sin phi, cos phi), where
    phi_ddot = (1 + r cos(phi) / L) theta_ddot + g and
    (I_hub + m r^2 sin^2 phi) theta_ddot = torque + h + m L (L + r cos phi) g."""
    sn, cs = math.sin(ph), math.cos(ph)
    rel = wd - phd
    g = 2.0 * Ld / L * rel - r / L * wd * wd * sn
    h = (m * r * lacc * sn - 2.0 * m * L * Ld * rel - 2.0 * m * r * Ld * cs * rel
         + m * r * L * phd * sn * (2.0 * wd - phd))
    return g, h, sn, cs


@kernel
def _accelerations(m, r, inertia, torque, lacc, wd, ph, phd, L, Ld):
    """(theta_ddot, phi_ddot). Eliminating phi_ddot leaves the hub's effective
    inertia I_hub + m r^2 sin^2(phi), which never vanishes."""
    g, h, sn, cs = _terms(m, r, lacc, wd, ph, phd, L, Ld)
    wdd = (torque + h + m * L * (L + r * cs) * g) / (inertia + m * r * r * sn * sn)
    return wdd, (1.0 + r * cs / L) * wdd + g


@kernel
def _hub_torque(m, r, inertia, wdd, lacc, wd, ph, phd, L, Ld):
    """Inverse dynamics: the hub torque that produces theta_ddot = wdd."""
    g, h, sn, cs = _terms(m, r, lacc, wd, ph, phd, L, Ld)
    return (inertia + m * r * r * sn * sn) * wdd - h - m * L * (L + r * cs) * g


@kernel
def _tension(m, r, wdd, lacc, wd, ph, phd, L):
    """Eq. 48: T = m (r theta_ddot sin phi + r theta_dot^2 cos phi + L (theta_dot - phi_dot)^2 - L_ddot)."""
    rel = wd - phd
    return m * (r * wdd * math.sin(ph) + r * wd * wd * math.cos(ph) + L * rel * rel - lacc)


@kernel
def _kinetic_energy(m, r, inertia, wd, ph, phd, L, Ld):
    """Eq. 34 (corrected): hub plus payload kinetic energy."""
    rel = wd - phd
    return 0.5 * inertia * wd * wd + 0.5 * m * (
        r * r * wd * wd + Ld * Ld + L * L * rel * rel
        + 2.0 * r * L * wd * rel * math.cos(ph) - 2.0 * r * Ld * wd * math.sin(ph))


@kernel
def hub_swing_frequency(m: float, r: float, hub_inertia: float, length: float, rate: float
                        ) -> float:
    """Angular frequency of the hub swinging against the tether.

    Linearised about the radial equilibrium at hub rate w, the tension
    m w^2 (L + r) pulls the rim: omega^2 = w^2 (r/L) (1 + m (L + r)^2 / I_hub).
    A light hub makes it fast (period ~20 s at the paper's final state).

    Parameters
    ----------
    m : payload mass (kg). r : hub radius (m). hub_inertia : (kg m^2).
    length : tether length L (m). rate : hub rate w (rad/s).

    Returns
    -------
    float
        omega (rad/s).
    """
    return rate * math.sqrt(r / length * (1.0 + m * (length + r) * (length + r) / hub_inertia))


# ------------------------------------------------------------------ public API
def accelerations(p: PlantParams, s: SlingState, torque: float, length_accel: float
                  ) -> tuple[float, float]:
    """Accelerations of corrected Eqs. 36a/36b.

    Parameters
    ----------
    p : the sling. s : its state.
    torque : hub motor torque (N m).
    length_accel : winch acceleration L_ddot (m/s^2).

    Returns
    -------
    (theta_ddot, phi_ddot) : (rad/s^2, rad/s^2)
    """
    return _accelerations(p.payload_mass, p.hub_radius, p.hub_inertia, torque, length_accel,
                          s.theta_dot, s.phi, s.phi_dot, s.length, s.length_rate)


def hub_torque_for(p: PlantParams, s: SlingState, theta_ddot: float,
                   length_accel: float = 0.0) -> float:
    """Inverse dynamics: the hub torque (N m) that produces `theta_ddot` (rad/s^2) in
    state `s` while the winch accelerates at `length_accel` (m/s^2)."""
    return _hub_torque(p.payload_mass, p.hub_radius, p.hub_inertia, theta_ddot, length_accel,
                       s.theta_dot, s.phi, s.phi_dot, s.length, s.length_rate)


def tension(p: PlantParams, s: SlingState, theta_ddot: float, length_accel: float) -> float:
    """Eq. 48: tether tension on the payload along the tether (N), for the hub's
    acceleration `theta_ddot` (rad/s^2) and the winch's `length_accel` (m/s^2)."""
    return _tension(p.payload_mass, p.hub_radius, theta_ddot, length_accel, s.theta_dot, s.phi,
                    s.phi_dot, s.length)


def kinetic_energy(p: PlantParams, s: SlingState) -> float:
    """Eq. 34 (corrected): hub plus payload kinetic energy (J)."""
    return _kinetic_energy(p.payload_mass, p.hub_radius, p.hub_inertia, s.theta_dot, s.phi,
                           s.phi_dot, s.length, s.length_rate)
