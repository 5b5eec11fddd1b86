"""Python cost floors: the least a plain-Python (math module) 2R implementation can cost.

Bench-only, NOT the arm2r core: no input checks, no batching, one formula each, written to be
fast. They answer "how far is arm2r's scalar path from what CPython allows?" and are checked
against Pinocchio/MuJoCo in bench/check_peers.py like the core is. Same conventions as
arm2r (relative angles, gravity vector (gx, gy), frictionless here).
"""

from __future__ import annotations

import math

from arm2r.model import ArmParams


def noop(p, x, y):
    """The per-call overhead of a Python function of the IK signature."""
    return x, y


def forward_kinematics(p: ArmParams, q1: float, q2: float) -> tuple[float, float]:
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
    return p.l1 * c1 + p.l2 * c12, p.l1 * s1 + p.l2 * s12


def jacobian(p: ArmParams, q1: float, q2: float) -> tuple[float, float, float, float]:
    """(J11, J12, J21, J22) of E(q)."""
    a = p.l2 * math.sin(q1 + q2)
    b = p.l2 * math.cos(q1 + q2)
    return -p.l1 * math.sin(q1) - a, -a, p.l1 * math.cos(q1) + b, b


def inverse_kinematics(p: ArmParams, x: float, y: float) -> tuple[float, float]:
    """Elbow-down branch (q2 >= 0), cosine clipped; no reachability report."""
    l1, l2 = p.l1, p.l2
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = 1.0 if c2 > 1.0 else (-1.0 if c2 < -1.0 else c2)
    q2 = math.acos(c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * c2)
    return q1, q2


def forward_dynamics(p: ArmParams, q1, q2, qd1, qd2, tau1, tau2) -> tuple[float, float]:
    """qdd = M^-1 (tau - C qd - g), explicit 2x2 inverse."""
    m2, l1, r2 = p.m2, p.l1, p.r2
    c2, s2 = math.cos(q2), math.sin(q2)
    gx, gy = p.gravity
    k = m2 * l1 * r2
    m22 = p.I2 + m2 * r2 * r2
    m12 = m22 + k * c2
    m11 = p.I1 + p.m1 * p.r1 * p.r1 + m2 * l1 * l1 + m22 + 2.0 * k * c2
    h = k * s2
    # g(q) = dV/dq with V = -gvec . (m1 pc1 + m2 pc2)
    t1 = q1 + q2
    w1 = p.m1 * p.r1 + m2 * l1
    g2 = m2 * r2 * (gx * math.sin(t1) - gy * math.cos(t1))
    g1 = w1 * (gx * math.sin(q1) - gy * math.cos(q1)) + g2
    b1 = tau1 + h * (2.0 * qd1 * qd2 + qd2 * qd2) - g1
    b2 = tau2 - h * qd1 * qd1 - g2
    det = m11 * m22 - m12 * m12
    return (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det


def rk4_step(p: ArmParams, q1, q2, qd1, qd2, tau1, tau2, dt):
    """Classical RK4 on (q, qd) with tau held over dt."""
    fd = forward_dynamics
    a1, a2 = fd(p, q1, q2, qd1, qd2, tau1, tau2)
    h = 0.5 * dt
    b1, b2 = fd(p, q1 + h * qd1, q2 + h * qd2, qd1 + h * a1, qd2 + h * a2, tau1, tau2)
    v1b, v2b = qd1 + h * a1, qd2 + h * a2
    c1, c2 = fd(p, q1 + h * v1b, q2 + h * v2b, qd1 + h * b1, qd2 + h * b2, tau1, tau2)
    v1c, v2c = qd1 + h * b1, qd2 + h * b2
    v1d, v2d = qd1 + dt * c1, qd2 + dt * c2
    d1, d2 = fd(p, q1 + dt * v1c, q2 + dt * v2c, v1d, v2d, tau1, tau2)
    s = dt / 6.0
    return (q1 + s * (qd1 + 2.0 * v1b + 2.0 * v1c + v1d),
            q2 + s * (qd2 + 2.0 * v2b + 2.0 * v2c + v2d),
            qd1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            qd2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2))
