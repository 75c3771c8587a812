"""Derive the sling's equations of motion with sympy and hold the implementation to them.

What is derived here, from nothing but the geometry (ERRATA.md, "Geometry and
sign conventions"):

* the payload position p = r e(theta) + L e(theta - phi), e(a) = (cos a, sin a),
  with the tether length L(t) a prescribed input (L, L_dot, L_ddot given);
* the kinetic energy T = 1/2 I theta_dot^2 + 1/2 m |p_dot|^2;
* Lagrange's equations for the coordinates (theta, phi), with the hub torque tau
  as the generalized force on theta and none on phi, and their solution for
  (theta_ddot, phi_ddot);
* the tether tension N = -m p_ddot . u, u the unit vector from the rim point to
  the payload;
* the energy rate dT/dt along the motion;
* the Control II length law, by solving Eq. 9 with sympy's dsolve.

Why: the paper's printed equations carry typesetting errors (ERRATA.md lists
Eqs. 34, 36a, 36b among them), and the dynamics kernel in sling_ros/core/dynamics.py claims to
implement the corrected forms. Re-deriving them independently and comparing at
random states of widely varied magnitude checks both the errata (the corrected
Eqs. 34, 36a, 36b, 3, 48 must be identities of the derivation, and the printed
34/36a/36b must not be, which shows these tests can fail) and the code
(`accelerations`, `hub_torque_for`, `tension`, `kinetic_energy` and the laws of
sling_ros/core/laws.py).

Symbolic identities are decided exactly: every trigonometric function is of theta
or phi alone, so after `expand_trig` an expression is a polynomial in
sin/cos of those angles and its remainder modulo sin^2 + cos^2 - 1 (a Groebner
basis) is zero iff the identity holds. Numerical comparisons use `lambdify` and
the tolerance |a - b| <= 1e-9 (|a| + |b| + scale), where `scale` is the sum of
the absolute values of the monomials of the reference expression (the size of
what rounding can lose), so large cancellations do not produce false failures.
"""
from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numpy as np
import pytest
import sympy as sp

from sling_ros.core import laws
from sling_ros.core.dynamics import (PlantParams, SlingState, accelerations, hub_torque_for,
                                     kinetic_energy, tension)

SEED = 20240611
N_SAMPLES = 50
RTOL = 1e-9

# ----------------------------------------------------------------- symbols
m, r, I = sp.symbols("m r I", positive=True)
L = sp.symbols("L", positive=True)
tau = sp.symbols("tau", real=True)
th, wd, thdd = sp.symbols("theta theta_dot theta_ddot", real=True)
ph, phd, phdd = sp.symbols("phi phi_dot phi_ddot", real=True)
Ld, Ldd = sp.symbols("L_dot L_ddot", real=True)
# time derivative chains of the symbols (L is prescribed: L_ddot is an input)
_CHAINS = ((th, wd, thdd), (ph, phd, phdd), (L, Ld, Ldd))
STATE = (m, r, I, th, wd, ph, phd, L, Ld)


def ddt(expr):
    """Total time derivative of an expression in the state symbols (chain rule)."""
    return sum((sp.diff(expr, q) * dq + sp.diff(expr, dq) * ddq for q, dq, ddq in _CHAINS),
               sp.Integer(0))


def e(a):
    return sp.Matrix([sp.cos(a), sp.sin(a)])


def trig_normal_form(expr):
    """Canonical form of a polynomial in sin/cos of theta and phi (rational coefficients allowed).

    The numerator is reduced modulo sin^2 + cos^2 - 1 for each angle; the result is
    zero iff `expr` vanishes identically.
    """
    expr = sp.together(sp.expand_trig(expr))
    num, den = sp.fraction(expr)
    rep, gens, rels = {}, [], []
    for a in (th, ph):
        s, c = sp.Dummy("s"), sp.Dummy("c")
        rep[sp.sin(a)], rep[sp.cos(a)] = s, c
        gens += [s, c]
        rels.append(s ** 2 + c ** 2 - 1)
    poly = sp.expand(num).xreplace(rep)
    assert not poly.has(th, ph), f"trigonometric functions of non-basic arguments left: {poly}"
    _, rem = sp.reduced(poly, rels, *gens)
    return sp.expand(rem.xreplace({v: k for k, v in rep.items()})) / den


def is_identity(lhs, rhs=0):
    return trig_normal_form(lhs - rhs) == 0


def magnitude(expr):
    """Sum of |monomials| of the numerator over |denominator|: the rounding scale of `expr`."""
    num, den = sp.fraction(sp.together(sp.expand_trig(expr)))
    return sp.Add(*[sp.Abs(term) for term in sp.Add.make_args(sp.expand(num))]) / sp.Abs(den)


# ------------------------------------------------- the paper's equations (ERRATA.md)
rel = wd - phd
T_ERRATA = (I * wd ** 2 / 2 + m / 2 * (r ** 2 * wd ** 2 + Ld ** 2 + L ** 2 * rel ** 2
                                         + 2 * r * L * wd * rel * sp.cos(ph)
                                         - 2 * r * Ld * wd * sp.sin(ph)))
# printed Eq. 34: L_dot instead of L in the cosine term
T_PRINTED_34 = (I * wd ** 2 / 2 + m / 2 * (r ** 2 * wd ** 2 + Ld ** 2 + L ** 2 * rel ** 2
                                             + 2 * r * Ld * wd * rel * sp.cos(ph)
                                             - 2 * r * Ld * wd * sp.sin(ph)))

EQ36A_LHS = phdd - (1 + r / L * sp.cos(ph)) * thdd
EQ36A_RHS = 2 * Ld / L * rel - r / L * wd ** 2 * sp.sin(ph)
EQ36A_PRINTED_RHS = 2 * Ld * rel - r / L * wd ** 2 * sp.sin(ph)

EQ36B_LHS = ((I + m * r ** 2 + m * L ** 2 + 2 * m * r * L * sp.cos(ph)) * thdd
             - (m * L ** 2 + m * r * L * sp.cos(ph)) * phdd)
EQ36B_RHS = (m * r * Ldd * sp.sin(ph) - 2 * m * L * Ld * rel - 2 * m * r * Ld * sp.cos(ph) * rel
             + m * r * L * phd * sp.sin(ph) * (2 * wd - phd) + tau)
EQ36B_PRINTED_LHS = ((I + m * r ** 2 + m * L ** 2 + 2 * m * r * L * sp.cos(ph)) * thdd
                     - (m * L ** 2 + m * r * L) * phdd)
EQ36B_PRINTED_RHS = (m * r * Ldd * sp.sin(ph) - 2 * m * L * Ld * rel
                     - 2 * m * r * Ld * sp.cos(ph) * rel
                     + m * r * L * phd * sp.sin(ph) * rel + tau)  # tau = P / theta_dot (Eq. 35)

EQ3_PHIDD = (2 * L * Ld * rel + r * L * thdd * sp.cos(ph) - r * L * wd ** 2 * sp.sin(ph)) / L ** 2 \
    + thdd
EQ48 = m * (r * thdd * sp.sin(ph) + r * wd ** 2 * sp.cos(ph) + L * rel ** 2 - Ldd)


# ------------------------------------------------------------------ derivation
@functools.lru_cache(maxsize=None)
def derive():
    """Kinetic energy, Lagrange equations, their solution, tension and energy rate."""
    p = r * e(th) + L * e(th - ph)
    p_dot = p.applyfunc(ddt)
    p_ddot = p_dot.applyfunc(ddt)
    T = trig_normal_form(I * wd ** 2 / 2 + m * p_dot.dot(p_dot) / 2)

    # Lagrange: d/dt dT/dq_dot - dT/dq = Q, with Q_theta = tau, Q_phi = 0
    e_th = sp.expand(ddt(sp.diff(T, wd)) - sp.diff(T, th) - tau)
    e_ph = sp.expand(ddt(sp.diff(T, phd)) - sp.diff(T, ph))

    # both are linear in the accelerations: solve the 2x2 system by Cramer's rule
    a11, a12 = sp.diff(e_th, thdd), sp.diff(e_th, phdd)
    a21, a22 = sp.diff(e_ph, thdd), sp.diff(e_ph, phdd)
    zero_acc = {thdd: 0, phdd: 0}
    b1, b2 = -e_th.subs(zero_acc), -e_ph.subs(zero_acc)
    det = sp.expand(a11 * a22 - a12 * a21)
    sol = {thdd: (b1 * a22 - a12 * b2) / det, phdd: (a11 * b2 - a21 * b1) / det}

    # inverse dynamics: given theta_ddot, the phi equation gives phi_ddot, the theta one tau
    phdd_of_thdd = -e_ph.subs(phdd, 0) / a22
    tau_of_thdd = sp.solve(e_th.subs(phdd, phdd_of_thdd), tau)[0]

    u = e(th - ph)  # unit vector rim point -> payload
    tension_sym = trig_normal_form(-m * p_ddot.dot(u))
    T_rate = sp.expand(ddt(T))

    return SimpleNamespace(p=p, T=T, e_th=e_th, e_ph=e_ph, det=det, sol=sol,
                           phdd_of_thdd=phdd_of_thdd, tau_of_thdd=tau_of_thdd,
                           tension=tension_sym, T_rate=T_rate)


def lam(args, expr):
    return sp.lambdify(args, expr, modules="numpy")


# ---------------------------------------------------------------- random states
def _loguniform(rng, lo, hi, n):
    return 10.0 ** rng.uniform(math.log10(lo), math.log10(hi), n)


def _signed(rng, mag):
    return mag * rng.choice([-1.0, 1.0], size=mag.shape)


@pytest.fixture(scope="module")
def samples():
    """N_SAMPLES random states (arrays), magnitudes spread over many decades, consistently scaled."""
    rng = np.random.default_rng(SEED)
    n = N_SAMPLES
    m_ = _loguniform(rng, 0.01, 2000.0, n)
    r_ = _loguniform(rng, 0.05, 600.0, n)
    I_ = np.clip(m_ * r_ ** 2 * _loguniform(rng, 1e-2, 1e2, n), 1e-4, 1e9)
    L_ = _loguniform(rng, 0.01, 3e4, n)
    wd_ = _signed(rng, _loguniform(rng, 1e-3, 3.0, n))
    phd_ = _signed(rng, _loguniform(rng, 1e-4, 3.0, n))
    Ld_ = _signed(rng, (r_ + L_) * np.abs(wd_) * _loguniform(rng, 1e-3, 1.0, n))
    s = SimpleNamespace(
        m=m_, r=r_, I=I_, L=L_, wd=wd_, phd=phd_, Ld=Ld_,
        th=rng.uniform(-math.pi, math.pi, n), ph=rng.uniform(-math.pi, math.pi, n),
        Ldd=_signed(rng, (r_ + L_) * wd_ ** 2 * _loguniform(rng, 1e-3, 1.0, n)),
        tau=_signed(rng, (I_ + m_ * (r_ + L_) ** 2) * wd_ ** 2 * _loguniform(rng, 1e-2, 10.0, n)),
        thdd=_signed(rng, wd_ ** 2 * _loguniform(rng, 1e-3, 10.0, n)),
    )
    s.state_args = (s.m, s.r, s.I, s.th, s.wd, s.ph, s.phd, s.L, s.Ld)
    return s


def _plant(s, i):
    return (PlantParams(float(s.m[i]), float(s.r[i]), float(s.I[i])),
            SlingState(float(s.th[i]), float(s.wd[i]), float(s.ph[i]), float(s.phd[i]),
                       float(s.L[i]), float(s.Ld[i])))


def assert_close(got, want, scale, what, rtol=RTOL):
    got, want, scale = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                             for x in (got, want, scale)))
    err = np.abs(got - want)
    bad = ~(err <= rtol * (np.abs(got) + np.abs(want) + scale))
    assert not bad.any(), (
        f"{what}: {bad.sum()} of {bad.size} samples disagree; first at index {np.argmax(bad)}: "
        f"got {got[bad][0]!r}, want {want[bad][0]!r}, scale {scale[bad][0]!r}")


# ================================================================== 1. energy
def test_kinetic_energy_matches_derivation_and_errata(samples):
    d = derive()
    assert is_identity(d.T, T_ERRATA), "ERRATA's kinetic energy is not the derived one"
    assert not is_identity(d.T, T_PRINTED_34), "printed Eq. 34 unexpectedly equals the derivation"

    s = samples
    want = lam(STATE, d.T)(*s.state_args)
    scale = lam(STATE, magnitude(d.T))(*s.state_args)
    got = [kinetic_energy(*_plant(s, i)) for i in range(N_SAMPLES)]
    assert_close(got, want, scale, "kinetic_energy()")
    # and the printed Eq. 34 is numerically different (the comparison can fail)
    printed = lam(STATE, T_PRINTED_34)(*s.state_args)
    assert np.mean(np.abs(printed - want) > 1e-6 * (np.abs(want) + scale)) > 0.9


# ====================================================== 2. forward and inverse dynamics
def test_accelerations_match_lagrange_solution(samples):
    d = derive()
    s = samples
    args = STATE + (tau, Ldd)
    vals = s.state_args + (s.tau, s.Ldd)
    got = np.array([accelerations(*_plant(s, i), float(s.tau[i]), float(s.Ldd[i]))
                    for i in range(N_SAMPLES)])
    for k, q in enumerate((thdd, phdd)):
        want = lam(args, d.sol[q])(*vals)
        scale = lam(args, magnitude(d.sol[q]))(*vals)
        assert_close(got[:, k], want, scale, f"accelerations()[{k}] ({q})")


def test_hub_torque_for_is_the_inverse_dynamics(samples):
    d = derive()
    s = samples
    args = STATE + (thdd, Ldd)
    vals = s.state_args + (s.thdd, s.Ldd)
    want = lam(args, d.tau_of_thdd)(*vals)
    scale = lam(args, magnitude(d.tau_of_thdd))(*vals)
    got = [hub_torque_for(*_plant(s, i), float(s.thdd[i]), float(s.Ldd[i]))
           for i in range(N_SAMPLES)]
    assert_close(got, want, scale, "hub_torque_for() vs derived inverse dynamics")

    # round trips: accelerations(hub_torque_for(a)) == a and hub_torque_for(accelerations(tau)) == tau
    phdd_want = lam(args, d.phdd_of_thdd)(*vals)
    acc_scale = lam(args, magnitude(d.phdd_of_thdd))(*vals)
    for i in range(N_SAMPLES):
        pp, st = _plant(s, i)
        torque = hub_torque_for(pp, st, float(s.thdd[i]), float(s.Ldd[i]))
        a_th, a_ph = accelerations(pp, st, torque, float(s.Ldd[i]))
        # theta_ddot = (torque + ...)/I_eff: rounding is relative to the torque's terms
        i_eff = pp.hub_inertia + pp.payload_mass * pp.hub_radius ** 2 * math.sin(st.phi) ** 2
        assert_close(a_th, s.thdd[i], scale[i] / i_eff, f"round trip theta_ddot, sample {i}")
        assert_close(a_ph, phdd_want[i],
                     acc_scale[i] + scale[i] / i_eff * (1 + pp.hub_radius / st.length),
                     f"round trip phi_ddot, sample {i}")
        back = hub_torque_for(pp, st, accelerations(pp, st, float(s.tau[i]), float(s.Ldd[i]))[0],
                              float(s.Ldd[i]))
        assert_close(back, s.tau[i], scale[i] + abs(s.tau[i]), f"round trip torque, sample {i}")


# ================================================================ 3. Eqs. 36a, 36b
def test_corrected_eq36_are_the_lagrange_equations(samples):
    d = derive()
    # 36b is the theta equation itself; 36a is the phi equation divided by m L^2
    assert is_identity(d.e_th, EQ36B_LHS - EQ36B_RHS)
    assert is_identity(d.e_ph, m * L ** 2 * (EQ36A_LHS - EQ36A_RHS))

    # and numerically: both residuals vanish at the Lagrange solution
    s = samples
    args = STATE + (tau, Ldd)
    vals = s.state_args + (s.tau, s.Ldd)
    for name, lhs, rhs in (("36a", EQ36A_LHS, EQ36A_RHS), ("36b", EQ36B_LHS, EQ36B_RHS)):
        on_shell = (lhs - rhs).subs(d.sol)
        res = lam(args, on_shell)(*vals)
        scale = lam(args, magnitude(lhs - rhs).subs(d.sol))(*vals)
        assert_close(res, 0.0, scale, f"corrected Eq. {name} residual")


def test_printed_eq36_do_not_hold(samples):
    d = derive()
    assert not is_identity(d.e_th, EQ36B_PRINTED_LHS - EQ36B_PRINTED_RHS)
    assert not is_identity(d.e_ph, m * L ** 2 * (EQ36A_LHS - EQ36A_PRINTED_RHS))

    s = samples
    args = STATE + (tau, Ldd)
    vals = s.state_args + (s.tau, s.Ldd)
    for name, lhs, rhs in (("36a", EQ36A_LHS, EQ36A_PRINTED_RHS),
                           ("36b", EQ36B_PRINTED_LHS, EQ36B_PRINTED_RHS)):
        res = lam(args, (lhs - rhs).subs(d.sol))(*vals)
        scale = lam(args, magnitude(lhs - rhs).subs(d.sol))(*vals)
        violated = np.abs(res) > 1e-6 * scale
        assert violated.mean() > 0.9, f"printed Eq. {name} holds at {(~violated).sum()} samples"


# ========================================================================= 4. Eq. 3
def test_eq3_is_the_phi_equation(samples):
    d = derive()
    assert is_identity(d.phdd_of_thdd, EQ3_PHIDD)

    # the implementation with the hub prescribed (torque by inverse dynamics) follows Eq. 3
    s = samples
    args = STATE + (thdd, Ldd)
    vals = s.state_args + (s.thdd, s.Ldd)
    want = lam(args, EQ3_PHIDD)(*vals)
    scale = lam(args, magnitude(EQ3_PHIDD))(*vals)
    got = []
    for i in range(N_SAMPLES):
        pp, st = _plant(s, i)
        torque = hub_torque_for(pp, st, float(s.thdd[i]), float(s.Ldd[i]))
        got.append(accelerations(pp, st, torque, float(s.Ldd[i]))[1])
    # the torque round trip adds rounding of the size of theta_ddot's terms times (1 + r/L)
    tscale = lam(args, magnitude(d.tau_of_thdd))(*vals)
    i_eff = s.I + s.m * s.r ** 2 * np.sin(s.ph) ** 2
    assert_close(got, want, scale + tscale / i_eff * (1 + s.r / s.L), "Eq. 3 vs accelerations()")


# ================================================================== 5. tension
def test_tension_is_minus_m_p_ddot_along_tether(samples):
    d = derive()
    assert not d.tension.has(phdd), "the tension should not depend on phi_ddot"
    assert is_identity(d.tension, EQ48), "-m p_ddot . u is not the printed Eq. 48"

    s = samples
    # at arbitrary theta_ddot (the formula is kinematic) ...
    args = STATE + (thdd, Ldd)
    f_n, f_scale = lam(args, d.tension), lam(args, magnitude(d.tension))
    got = [tension(*_plant(s, i), float(s.thdd[i]), float(s.Ldd[i])) for i in range(N_SAMPLES)]
    vals = s.state_args + (s.thdd, s.Ldd)
    assert_close(got, f_n(*vals), f_scale(*vals), "tension() at arbitrary theta_ddot")

    # ... and along the motion, with theta_ddot from accelerations() vs the Lagrange solution
    args2 = STATE + (tau, Ldd)
    vals2 = s.state_args + (s.tau, s.Ldd)
    on_shell = d.tension.subs(thdd, d.sol[thdd])
    want = lam(args2, on_shell)(*vals2)
    scale = lam(args2, magnitude(on_shell))(*vals2)
    got = []
    for i in range(N_SAMPLES):
        pp, st = _plant(s, i)
        a_th, _ = accelerations(pp, st, float(s.tau[i]), float(s.Ldd[i]))
        got.append(tension(pp, st, a_th, float(s.Ldd[i])))
    assert_close(got, want, scale, "tension() along the motion")


# ============================================================== 6. energy ledger
def test_energy_rate_is_hub_power_minus_winch_work(samples):
    d = derive()
    # exact: dT/dt - (tau theta_dot - N L_dot) = theta_dot E_theta + phi_dot E_phi, which is zero
    # whenever the Lagrange equations hold
    assert is_identity(d.T_rate - (tau * wd - d.tension * Ld), wd * d.e_th + phd * d.e_ph)

    s = samples
    args = STATE + (tau, Ldd)
    vals = s.state_args + (s.tau, s.Ldd)
    rate = d.T_rate.subs(d.sol)
    want = lam(args, rate)(*vals)
    scale = (lam(args, magnitude(d.T_rate).subs(d.sol))(*vals)
             + lam(args, sp.Abs(tau * wd) + magnitude(d.tension * Ld).subs(d.sol))(*vals))
    got = []
    for i in range(N_SAMPLES):
        pp, st = _plant(s, i)
        a_th, _ = accelerations(pp, st, float(s.tau[i]), float(s.Ldd[i]))
        got.append(float(s.tau[i]) * st.theta_dot
                   - tension(pp, st, a_th, float(s.Ldd[i])) * st.length_rate)
    assert_close(got, want, scale, "tau theta_dot - N L_dot vs derived dT/dt")


# ============================================================ 7. the control laws
@functools.lru_cache(maxsize=None)
def derive_control_ii():
    """Eq. 9 from the phi equation, solved by dsolve with L(0) = L0."""
    d = derive()
    alpha, w0, L0 = sp.symbols("alpha omega0 L0", real=True)
    # Eq. 8 / Eq. 9: phi_dot = phi_ddot = 0, theta_ddot = alpha in the phi equation
    eq8 = d.e_ph.subs({phd: 0, phdd: 0, thdd: alpha})
    eq9_lhs_minus_rhs = 2 * wd * Ld + alpha * L - (r * wd ** 2 * sp.sin(ph) - r * alpha * sp.cos(ph))
    assert is_identity(eq8, -m * L * eq9_lhs_minus_rhs), "Eq. 8/9 is not the phi equation"

    # with w = w0 + alpha t (alpha != 0), dt = dw / alpha: 2 w L'(w) + L = (r/alpha) w^2 sin - r cos
    w = sp.symbols("w", positive=True)
    Lw = sp.Function("Lw")
    ode = sp.Eq(2 * alpha * w * Lw(w).diff(w) + alpha * Lw(w),
                r * w ** 2 * sp.sin(ph) - r * alpha * sp.cos(ph))
    sol = sp.dsolve(ode, Lw(w), ics={Lw(w0): L0}).rhs
    rate = alpha * sp.diff(sol, w)  # dL/dt
    return SimpleNamespace(alpha=alpha, w0=w0, L0=L0, w=w, L=sol, L_dot=rate)


def test_control_ii_length_solves_eq9():
    c = derive_control_ii()
    alpha, w0, L0, w = c.alpha, c.w0, c.L0, c.w
    t = sp.symbols("t", real=True)
    # the solution satisfies Eq. 9 and L(0) = L0 exactly
    assert sp.simplify(2 * w * c.L_dot + alpha * c.L
                       - (r * w ** 2 * sp.sin(ph) - r * alpha * sp.cos(ph))) == 0
    assert sp.simplify(c.L.subs(w, w0) - L0) == 0
    # with L0 = 0 it is the printed Eq. 13, its derivative Eq. 14; Eq. 14 -> Eq. 7 as alpha -> 0
    sn, cs = sp.sin(ph), sp.cos(ph)
    eq13 = ((r * cs - r / (5 * alpha) * w0 ** 2 * sn) * sp.sqrt(w0 / w)
            + r / (5 * alpha) * w ** 2 * sn - r * cs)
    eq14 = (sp.Rational(2, 5) * r * w * sn - sp.Rational(1, 2) * (alpha / w0)
            * (r * cs - r / (5 * alpha) * w0 ** 2 * sn) * (w0 / w) ** sp.Rational(3, 2))
    w0p = sp.symbols("w0p", positive=True)
    assert sp.simplify((c.L.subs(L0, 0) - eq13).subs(w0, w0p)) == 0
    assert sp.simplify((c.L_dot.subs(L0, 0) - eq14).subs(w0, w0p)) == 0
    eq14_t = eq14.subs(w, w0p + alpha * t).subs(w0, w0p)
    assert sp.simplify(sp.limit(eq14_t, alpha, 0) - r * w0p * sn / 2) == 0

    # the implementation's closed form, at random phases
    rng = np.random.default_rng(SEED + 7)
    f_L = lam((r, ph, alpha, w0, L0, w), c.L)
    f_Ld = lam((r, ph, alpha, w0, L0, w), c.L_dot)
    f_Ls = lam((r, ph, alpha, w0, L0, w), magnitude(c.L))
    f_Lds = lam((r, ph, alpha, w0, L0, w), magnitude(c.L_dot))
    for _ in range(N_SAMPLES):
        r_ = float(_loguniform(rng, 0.05, 600.0, 1)[0])
        rate0 = float(_loguniform(rng, 1e-3, 3.0, 1)[0])
        a_ = float(_signed(rng, rate0 ** 2 * _loguniform(rng, 1e-3, 1.0, 1))[0])
        phi_ = float(rng.uniform(-math.pi, math.pi))
        len0 = float(rng.choice([0.0, float(_loguniform(rng, 0.01, 3e4, 1)[0])]))
        # w stays positive: at most halve the rate when decelerating
        t_end = 0.5 * rate0 / abs(a_) if a_ < 0 else 3.0 * rate0 / a_
        for t_ in (0.0, float(rng.uniform(0.0, t_end)), t_end):
            w_ = rate0 + a_ * t_
            got_L, got_Ld = laws.control_ii_length(r_, rate0, a_, phi_, len0, t_)
            vals = (r_, phi_, a_, rate0, len0, w_)
            sL, sLd = f_Ls(*vals), f_Lds(*vals)
            assert_close(got_L, f_L(*vals), sL, f"control_ii_length L at {vals}")
            assert_close(got_Ld, f_Ld(*vals), sLd, f"control_ii_length L_dot at {vals}")
            # Eq. 9 directly on the implementation's numbers
            rhs = r_ * w_ ** 2 * math.sin(phi_) - r_ * a_ * math.cos(phi_)
            assert_close(2 * w_ * got_Ld + a_ * got_L, rhs,
                         2 * abs(w_) * sLd + abs(a_) * sL + abs(rhs), f"Eq. 9 at {vals}")
            if t_ == 0.0:
                assert_close(got_L, len0, sL, f"L(0) = length0 at {vals}")


def test_eq7_holds_the_tether_angle(samples):
    d = derive()
    # symbolic: phi_dot = phi_ddot = theta_ddot = L_ddot = 0 in the phi equation forces Eq. 7
    eq6 = d.e_ph.subs({phd: 0, phdd: 0, thdd: 0, Ldd: 0})
    assert sp.solve(eq6, Ld) == [r * wd * sp.sin(ph) / 2]

    # implementation: hub held at constant rate (torque by inverse dynamics), winch by Eq. 7
    s = samples
    for i in range(N_SAMPLES):
        pp, st = _plant(s, i)
        st = st._replace(phi_dot=0.0,
                         length_rate=laws.control_i_rate(pp.hub_radius, st.theta_dot, st.phi))
        torque = hub_torque_for(pp, st, 0.0, 0.0)
        a_th, a_ph = accelerations(pp, st, torque, 0.0)
        wsq = st.theta_dot ** 2
        i_eff = pp.hub_inertia + pp.payload_mass * pp.hub_radius ** 2 * math.sin(st.phi) ** 2
        # the scale of the hub equation's terms, as an acceleration
        m_, r_, L_ = pp.payload_mass, pp.hub_radius, st.length
        t_scale = m_ * (L_ + r_) ** 2 * (wsq + abs(st.length_rate * st.theta_dot) / L_) / i_eff
        assert_close(a_th, 0.0, t_scale * (1 + r_ / L_), f"theta_ddot under Eq. 7, sample {i}")
        assert_close(a_ph, 0.0, (t_scale + wsq) * (1 + r_ / L_),
                     f"phi_ddot under Eq. 7, sample {i}")


def test_eq16_angle_zeroes_eq15(samples):
    d = derive()
    alpha = sp.symbols("alpha", real=True)
    # Eq. 15 is the phi equation with phi_dot = phi_ddot = L_dot = L_ddot = 0, theta_ddot = alpha
    eq15 = (1 + r / L * sp.cos(ph)) * alpha - r / L * wd ** 2 * sp.sin(ph)
    assert is_identity(d.e_ph.subs({phd: 0, phdd: 0, Ld: 0, Ldd: 0, thdd: alpha}),
                       -m * L ** 2 * eq15)

    s = samples
    rng = np.random.default_rng(SEED + 16)
    for i in range(N_SAMPLES):
        r_, L_, w_ = float(s.r[i]), float(s.L[i]), float(s.wd[i])
        q = r_ / L_
        # feasible accelerations: below the Eq. 18 bound when L > r, any when L <= r
        bound = q * w_ ** 2 / math.sqrt(1.0 - q * q) if q < 1.0 else 10.0 * q * w_ ** 2
        a_ = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 0.999) * bound)
        phi_ = laws.control_iii_angle(r_, L_, a_, w_)
        res = (1.0 + q * math.cos(phi_)) * a_ - q * w_ ** 2 * math.sin(phi_)
        assert_close(res, 0.0, abs(a_) * (1 + q) + q * w_ ** 2, f"Eq. 15 residual, sample {i}")

        # and the plant agrees: at that angle, with the hub accelerated at alpha, phi_ddot = 0
        pp, st = _plant(s, i)
        st = st._replace(phi=phi_, phi_dot=0.0, length_rate=0.0)
        torque = hub_torque_for(pp, st, a_, 0.0)
        a_th, a_ph = accelerations(pp, st, torque, 0.0)
        i_eff = pp.hub_inertia + pp.payload_mass * r_ ** 2 * math.sin(phi_) ** 2
        t_scale = (pp.hub_inertia + pp.payload_mass * (L_ + r_) ** 2) * (abs(a_) + w_ ** 2) / i_eff
        assert_close(a_th, a_, t_scale, f"theta_ddot at the Eq. 16 angle, sample {i}")
        assert_close(a_ph, 0.0, t_scale * (1 + q), f"phi_ddot at the Eq. 16 angle, sample {i}")
