"""arm2r.dynamics against derivations that share no code with it.

1. A symbolic Euler-Lagrange derivation (sympy) from the centre-of-mass positions in relative
   angles: K = sum 1/2 m |v_c|^2 + 1/2 I w^2, V = -sum m gvec . p_c, L = K - V. M, C qd, the
   Christoffel C and g are read off the equations and compared numerically at random
   parameters with non-uniform r_i, I_i and a tilted gravity vector.
2. The same Lagrangian in the notes' ABSOLUTE angles maps onto the relative one (M = S^T M_abs S),
   and the notes' own K and V, differentiated correctly, give the terms docs/derivation.md
   says their expanded L1, L2 get wrong.
3. forward_dynamics against a purely numerical Lagrangian: derivatives of a plain L(q, qd) by
   complex steps (q) and exact central differences (qd, L is quadratic in qd), to 1e-10.
"""

from __future__ import annotations

import cmath
import functools
import math

import numpy as np
import pytest
import sympy as sp

import arm2r.dynamics as dyn
from arm2r.model import ArmParams
from helpers import assert_close



t = sp.Symbol('t')
PARAMS = sp.symbols('l1 l2 m1 m2 r1 r2 I1 I2 gx gy', real=True)
l1, l2, m1, m2, r1, r2, I1, I2, gx, gy = PARAMS
Q = sp.symbols('q1 q2', real=True)
QD = sp.symbols('qd1 qd2', real=True)
QDD = sp.symbols('qdd1 qdd2', real=True)


def euler_lagrange(lagrangian, coords):
    """d/dt dL/dqd_i - dL/dq_i for coordinate functions of t, as plain symbols Q, QD, QDD."""
    eqs = [sp.diff(sp.diff(lagrangian, c.diff(t)), t) - sp.diff(lagrangian, c) for c in coords]
    # highest derivatives first, so q'' is not read as (q')' of a substituted q'
    for symbols, order in ((QDD, 2), (QD, 1)):
        subs = {c.diff(t, order): s for c, s in zip(coords, symbols, strict=True)}
        eqs = [e.subs(subs) for e in eqs]
    subs = dict(zip(coords, Q, strict=True))
    return sp.Matrix([sp.expand(e.subs(subs)) for e in eqs])


def rigid_lagrangian(th1, th2):
    """K - V of the two links, link 1 at absolute angle th1 and link 2 at th2 (functions of t)."""
    e1 = sp.Matrix([sp.cos(th1), sp.sin(th1)])
    e2 = sp.Matrix([sp.cos(th2), sp.sin(th2)])
    pc1 = r1 * e1
    pc2 = l1 * e1 + r2 * e2
    vc1 = pc1.diff(t)
    vc2 = pc2.diff(t)
    kinetic = (m1 * vc1.dot(vc1) / 2 + I1 * th1.diff(t) ** 2 / 2
               + m2 * vc2.dot(vc2) / 2 + I2 * th2.diff(t) ** 2 / 2)
    gvec = sp.Matrix([gx, gy])
    potential = -m1 * gvec.dot(pc1) - m2 * gvec.dot(pc2)
    return kinetic - potential, kinetic, potential


@functools.lru_cache(maxsize=1)
def relative_model():
    """Numeric callables for M, C qd, Christoffel C, g, K, V derived symbolically."""
    f1, f2 = sp.Function('q1')(t), sp.Function('q2')(t)
    lag, kin_e, pot_e = rigid_lagrangian(f1, f1 + f2)  # relative angles: theta2 = q1 + q2
    eqs = euler_lagrange(lag, (f1, f2))
    mass = eqs.jacobian(QDD).applyfunc(sp.simplify)
    rest = (eqs - mass * sp.Matrix(QDD)).applyfunc(sp.expand)
    at_rest = {QD[0]: 0, QD[1]: 0}
    grav = rest.subs(at_rest).applyfunc(sp.simplify)
    coriolis_qd = (rest - grav).applyfunc(sp.simplify)
    # Christoffel symbols of the first kind from M alone
    christoffel = sp.zeros(2, 2)
    for i in range(2):
        for j in range(2):
            christoffel[i, j] = sum(
                (sp.diff(mass[i, j], Q[k]) + sp.diff(mass[i, k], Q[j])
                 - sp.diff(mass[j, k], Q[i])) * QD[k] / 2 for k in range(2))
    state = {c.diff(t): v for c, v in zip((f1, f2), QD, strict=True)}
    coords = {f1: Q[0], f2: Q[1]}
    kin_e = kin_e.subs(state).subs(coords)
    pot_e = pot_e.subs(coords)
    args = (*PARAMS, *Q, *QD)
    return {name: sp.lambdify(args, expr, 'numpy') for name, expr in (
        ('M', mass), ('Cqd', coriolis_qd), ('C', christoffel), ('g', grav), ('K', kin_e),
        ('V', pot_e))}


def random_params(rng) -> ArmParams:
    l1v, l2v = rng.uniform(0.2, 2.0, 2)
    m1v, m2v = rng.uniform(0.2, 5.0, 2)
    return ArmParams(l1=l1v, l2=l2v, m1=m1v, m2=m2v,
                     r1=rng.uniform(0.05, 1.0) * l1v, r2=rng.uniform(0.05, 1.0) * l2v,
                     I1=rng.uniform(0.01, 0.5) * m1v * l1v ** 2,
                     I2=rng.uniform(0.01, 0.5) * m2v * l2v ** 2,
                     gravity=tuple(rng.uniform(-12.0, 12.0, 2)),
                     b1=rng.uniform(0, 1), b2=rng.uniform(0, 1), fc1=rng.uniform(0, 0.5),
                     fc2=rng.uniform(0, 0.5), coulomb_eps=rng.uniform(1e-3, 0.1))


def values(p: ArmParams):
    return (p.l1, p.l2, p.m1, p.m2, p.r1, p.r2, p.I1, p.I2, *p.gravity)


CASES = 60


@pytest.fixture(scope='module')
def model():
    return relative_model()


def test_mass_coriolis_gravity_match_the_symbolic_euler_lagrange_equations(model):
    rng = np.random.default_rng(20240601)
    for _ in range(CASES):
        p = random_params(rng)
        q = rng.uniform(-math.pi, math.pi, 2)
        qd = rng.uniform(-5.0, 5.0, 2)
        args = (*values(p), *q, *qd)
        m_sym = np.array(model['M'](*args), dtype=float)
        assert_close(dyn.mass_matrix(p, q), m_sym, rtol=1e-12, atol=1e-14)
        assert_close(dyn.coriolis_matrix(p, q, qd),
                                   np.array(model['C'](*args), dtype=float),
                                   rtol=1e-12, atol=1e-13)
        cqd_sym = np.array(model['Cqd'](*args), dtype=float).ravel()
        assert_close(dyn.coriolis_matrix(p, q, qd) @ qd, cqd_sym,
                                   rtol=1e-11, atol=1e-12)
        g_sym = np.array(model['g'](*args), dtype=float).ravel()
        assert_close(dyn.gravity_vector(p, q), g_sym, rtol=1e-12, atol=1e-12)
        assert math.isclose(dyn.kinetic_energy(p, q, qd), float(model['K'](*args)),
                            rel_tol=1e-12, abs_tol=1e-12)
        assert math.isclose(dyn.potential_energy(p, q), float(model['V'](*args)),
                            rel_tol=1e-12, abs_tol=1e-12)
        # and the assembled equations of motion
        tau = rng.uniform(-10.0, 10.0, 2)
        f = (np.array([p.b1, p.b2]) * qd
             + np.array([p.fc1, p.fc2]) * np.tanh(qd / p.coulomb_eps))
        qdd_sym = np.linalg.solve(m_sym, tau - cqd_sym - g_sym - f)
        assert_close(dyn.forward_dynamics(p, q, qd, tau), qdd_sym,
                                   rtol=1e-10, atol=1e-10)


def test_relative_model_is_the_absolute_model_mapped_by_s():
    """The notes' absolute angles give M_abs; relative angles give S^T M_abs S."""
    th1, th2 = sp.Function('th1')(t), sp.Function('th2')(t)
    lag_abs, _, _ = rigid_lagrangian(th1, th2)
    eqs_abs = euler_lagrange(lag_abs, (th1, th2))
    m_abs = eqs_abs.jacobian(QDD)
    # in absolute angles: M_abs = [[I1 + m1 r1^2 + m2 l1^2, m2 l1 r2 cos(th2 - th1)],
    #                              [m2 l1 r2 cos(th2 - th1), I2 + m2 r2^2]]
    expected = sp.Matrix([[I1 + m1 * r1 ** 2 + m2 * l1 ** 2, m2 * l1 * r2 * sp.cos(Q[1] - Q[0])],
                          [m2 * l1 * r2 * sp.cos(Q[1] - Q[0]), I2 + m2 * r2 ** 2]])
    assert (m_abs - expected).applyfunc(sp.simplify) == sp.zeros(2, 2)
    s = sp.Matrix([[1, 0], [1, 1]])
    mapped = (s.T * m_abs * s).subs({Q[1]: Q[0] + Q[1]}, simultaneous=True)
    f1, f2 = sp.Function('q1')(t), sp.Function('q2')(t)
    lag_rel, _, _ = rigid_lagrangian(f1, f1 + f2)
    m_rel = euler_lagrange(lag_rel, (f1, f2)).jacobian(QDD)
    assert (mapped - m_rel).applyfunc(sp.simplify) == sp.zeros(2, 2)


def test_the_notes_lagrangian_differentiated_correctly():
    """Derive the notes' own K, V (absolute angles, their inertias) and check the terms that
    docs/derivation.md lists against their expanded L1, L2."""
    g = sp.Symbol('g', positive=True)
    th1, th2 = sp.Function('th1')(t), sp.Function('th2')(t)
    w1, w2 = th1.diff(t), th2.diff(t)
    vc2_sq = ((l1 * w1) ** 2 + (l2 / 2 * w2) ** 2
              + 2 * l1 * w1 * (l2 / 2) * w2 * sp.cos(th2 - th1))
    # the notes, literally: K with 1/2 m l^2 as the rotational inertias, V with sines
    k_notes = (sp.Rational(1, 2) * (sp.Rational(1, 2) * m1 * l1 ** 2) * w1 ** 2
               + sp.Rational(1, 2) * (sp.Rational(1, 2) * m2 * l2 ** 2) * w2 ** 2
               + sp.Rational(1, 2) * m2 * vc2_sq)
    v_notes = m1 * g * l1 / 2 * sp.sin(th1) + m2 * g * (l1 * sp.sin(th1) + l2 / 2 * sp.sin(th2))
    eq1, eq2 = euler_lagrange(k_notes - v_notes, (th1, th2))
    a1, a2 = QDD
    d = Q[1] - Q[0]
    # eq. 1: the th1'' coefficient carries m2 l1^2 (notes: "m1 l1"), the coupling m2 (not m1)
    assert sp.simplify(eq1.coeff(a1) - (m1 * l1 ** 2 / 2 + m2 * l1 ** 2)) == 0
    assert sp.simplify(eq1.coeff(a2) - m2 * l1 * l2 / 2 * sp.cos(d)) == 0
    # velocity terms of eq. 1 combine to -1/2 m2 l1 l2 th2'^2 sin(th2 - th1)
    vel1 = eq1.subs({a1: 0, a2: 0, g: 0})
    assert sp.simplify(vel1 + m2 * l1 * l2 / 2 * QD[1] ** 2 * sp.sin(d)) == 0
    # gravity of eq. 1: (m1 l1 / 2 + m2 l1) g cos th1 -- cos is right (dV/dth1), m2 not m1
    assert sp.simplify(eq1.subs({a1: 0, a2: 0, QD[0]: 0, QD[1]: 0})
                       - (m1 * l1 / 2 + m2 * l1) * g * sp.cos(Q[0])) == 0
    # eq. 2: gravity is (m2 g l2 / 2) cos th2 (notes: sin th2); velocity +1/2 m2 l1 l2 th1'^2 sin
    assert sp.simplify(eq2.subs({a1: 0, a2: 0, QD[0]: 0, QD[1]: 0})
                       - m2 * g * l2 / 2 * sp.cos(Q[1])) == 0
    vel2 = eq2.subs({a1: 0, a2: 0, g: 0})
    assert sp.simplify(vel2 - m2 * l1 * l2 / 2 * QD[0] ** 2 * sp.sin(d)) == 0
    assert sp.simplify(eq2.coeff(a2) - (m2 * l2 ** 2 / 2 + m2 * l2 ** 2 / 4)) == 0
    # and the notes' inertias are not a rod's: about its end m l^2 / 3, about its centre m l^2/12
    rod = ArmParams(l1=1.0, l2=1.0, m1=1.0, m2=1.0)
    assert rod.I1 + rod.m1 * rod.r1 ** 2 == pytest.approx(1.0 / 3.0) != 0.5
    assert rod.I2 == pytest.approx(1.0 / 12.0) != 0.5


# --------------------------------------------------------------------------- numerical Lagrangian

def lagrangian(p: ArmParams, q, qd):
    """L = K - V from the centre-of-mass kinematics, written with cmath (complex-step safe)."""
    a1 = q[0]
    a12 = q[0] + q[1]
    w1 = qd[0]
    w12 = qd[0] + qd[1]
    vc1 = (-p.r1 * cmath.sin(a1) * w1, p.r1 * cmath.cos(a1) * w1)
    vc2 = (-p.l1 * cmath.sin(a1) * w1 - p.r2 * cmath.sin(a12) * w12,
           p.l1 * cmath.cos(a1) * w1 + p.r2 * cmath.cos(a12) * w12)
    kinetic = (0.5 * p.m1 * (vc1[0] ** 2 + vc1[1] ** 2) + 0.5 * p.I1 * w1 ** 2
               + 0.5 * p.m2 * (vc2[0] ** 2 + vc2[1] ** 2) + 0.5 * p.I2 * w12 ** 2)
    gx_, gy_ = p.gravity
    pc1 = (p.r1 * cmath.cos(a1), p.r1 * cmath.sin(a1))
    pc2 = (p.l1 * cmath.cos(a1) + p.r2 * cmath.cos(a12),
           p.l1 * cmath.sin(a1) + p.r2 * cmath.sin(a12))
    potential = -p.m1 * (gx_ * pc1[0] + gy_ * pc1[1]) - p.m2 * (gx_ * pc2[0] + gy_ * pc2[1])
    return kinetic - potential


def numerical_forward_dynamics(p: ArmParams, q, qd, tau):
    """qdd from d/dt(dL/dqd) - dL/dq = tau - f with numerically differentiated L.

    L is quadratic in qd, so central differences in qd with unit steps are exact; derivatives
    in q use complex steps, exact to rounding: no truncation error anywhere.
    """
    h = 1e-30
    e = np.eye(2)

    def momentum(qq, vv):  # dL/dqd_i
        return [(lagrangian(p, qq, vv + e[i]) - lagrangian(p, qq, vv - e[i])) / 2
                for i in range(2)]

    mass = np.array([[((momentum(q, qd + e[j])[i] - momentum(q, qd - e[j])[i]) / 2).real
                      for j in range(2)] for i in range(2)])
    dl_dq = np.array([lagrangian(p, q + 1j * h * e[j], qd).imag / h for j in range(2)])
    dp_dq = np.array([[momentum(q + 1j * h * e[j], qd)[i].imag / h for j in range(2)]
                      for i in range(2)])
    friction = (np.array([p.b1, p.b2]) * qd
                + np.array([p.fc1, p.fc2]) * np.tanh(qd / p.coulomb_eps))
    return np.linalg.solve(mass, tau - friction + dl_dq - dp_dq @ qd)


def test_forward_dynamics_matches_a_numerical_lagrangian():
    rng = np.random.default_rng(7)
    for _ in range(200):
        p = random_params(rng)
        q = rng.uniform(-math.pi, math.pi, 2)
        qd = rng.uniform(-5.0, 5.0, 2)
        tau = rng.uniform(-10.0, 10.0, 2)
        expected = numerical_forward_dynamics(p, q, qd, tau)
        got = dyn.forward_dynamics(p, q, qd, tau)
        assert_close(got, expected, rtol=1e-10, atol=1e-10)
        assert_close(dyn.forward_dynamics_scalar(p, *q, *qd, *tau), expected,
                                   rtol=1e-10, atol=1e-10)
