"""Measured fast paths of :mod:`arm2r.dynamics` (numpy only, no ROS).

Each is pinned by test_dynamics.py to the reference form in arm2r.dynamics and kept only
because ``bench/run.py --sections scalar,batch`` shows it pays:

* :func:`qdd_kernel`: the forward dynamics of one ArmParams on plain floats with its constants
  bound as closure cells and the terms inlined, the same operations in the same order as
  ``arm2r.dynamics``' composition of the terms (bit-identical results). The reference
  composition makes five Python calls per evaluation and goes through an attribute per
  constant; this kernel none.
* :func:`rk4_blocked`: the RK4 step of a batch of N arms, block by block in preallocated work
  arrays, in place (the reference's operations in its order), with the stage sines and
  cosines from the angle-addition formula when the stage offsets are small
  (:func:`shift_into`): then a few ulp from the reference, else its bits.

Conventions as arm2r.dynamics: relative joint angles (rad), rad/s, N m, s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Batches of at least ``BLOCK_MIN`` arms are stepped in blocks of ``BLOCK`` arms.
BLOCK = 8192
BLOCK_MIN = 1024
#: Largest stage offset |d| (rad) for which :func:`shifted_trig` replaces sin/cos of q + d.
#: Its Taylor series stop after d^5 (sin) and d^6 (cos): the first terms left out are below
#: 5e-17 for |d| <= 1/64, under half an ulp of the result.
SMALL_SHIFT = 1.0 / 64.0


def qdd_kernel(k) -> Callable[..., tuple[float, float]]:
    """Plain-float forward dynamics ``qdd(q1, q2, v1, v2, t1, t2) -> (qdd1, qdd2)`` of the
    constants ``k`` (arm2r.dynamics' per-ArmParams terms).

    ``M(q) qdd = tau - C(q, qd) qd - g(q) - f(qd)`` with the terms of arm2r.dynamics written
    out in their operation order (rad, rad/s, N m in; rad/s^2 out). No input checks.
    """
    a1, a2, a3, d_min, a2sq = k.a1, k.a2, k.a3, k.d_min, k.a2sq
    na2 = -a2
    gx1, gy1, gx2, gy2 = k.gx1, k.gy1, k.gx2, k.gy2
    friction = k.friction
    b1, b2, fc1, fc2, inv_eps = (friction.b1, friction.b2, friction.fc1, friction.fc2,
                                 friction.inv_eps)
    sin, cos, tanh = math.sin, math.cos, math.tanh
    coulomb1 = fc1 != 0.0
    coulomb2 = fc2 != 0.0

    def qdd(q1, q2, v1, v2, t1, t2):
        s1 = sin(q1)
        c1 = cos(q1)
        s2 = sin(q2)
        c2 = cos(q2)
        a2c = a2 * c2
        m11 = a1 + 2.0 * a2c
        m12 = a3 + a2c
        nh = na2 * s2  # -h = -(a2 s2), exactly
        n1 = nh * v2 * v1 + nh * (v1 + v2) * v2
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        g1 = gx1 * s1 - gy1 * c1 + g2
        f1 = b1 * v1
        f2 = b2 * v2
        if coulomb1:
            f1 = f1 + fc1 * tanh(v1 * inv_eps)
        if coulomb2:
            f2 = f2 + fc2 * tanh(v2 * inv_eps)
        r1 = t1 - n1 - g1 - f1
        r2 = t2 + nh * v1 * v1 - g2 - f2  # t2 - (h v1) v1, exactly
        det = d_min + a2sq * s2 * s2
        return (a3 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det
    return qdd


def shifted_trig(s, c, d):
    """``(sin(q + d), cos(q + d))`` from ``s = sin q``, ``c = cos q`` for ``|d| <= SMALL_SHIFT``
    (new arrays; :func:`shift_into` writes them into given ones)."""
    s_out, c_out, u, w = (np.empty(np.shape(d)) for _ in range(4))
    shift_into(s, c, d, s_out, c_out, u, w)
    return s_out, c_out


def shift_into(s, c, d, s_out, c_out, u, w) -> None:
    """``sin(q + d), cos(q + d)`` into ``s_out, c_out`` from ``s = sin q, c = cos q``, for
    ``|d| <= SMALL_SHIFT`` (rad): ``sin(q + d) = s cos d + c sin d``, ``cos(q + d) = c cos d -
    s sin d``, with ``sin d = d - d^3/6 + d^5/120`` and ``cos d = 1 - d^2/2 + d^4/24 - d^6/720``.
    A dozen multiply-adds instead of np.sin/np.cos (~8 ns an element here, a multiply ~0.3 ns),
    and more exact than np.sin of the rounded sum q + d. ``u, w`` are work arrays."""
    mul, add, sub = np.multiply, np.add, np.subtract
    mul(d, d, out=u)                      # u = d^2
    mul(u, -1.0 / 120.0, out=w)
    add(w, 1.0 / 6.0, out=w)
    mul(w, u, out=w)
    mul(w, d, out=w)
    sub(d, w, out=w)                      # w = sin d
    mul(u, -1.0 / 720.0, out=c_out)
    add(c_out, 1.0 / 24.0, out=c_out)
    mul(c_out, u, out=c_out)
    sub(0.5, c_out, out=c_out)
    mul(c_out, u, out=c_out)
    sub(1.0, c_out, out=u)                # u = cos d
    mul(s, u, out=s_out)
    mul(c, w, out=c_out)
    add(s_out, c_out, out=s_out)          # s cos d + c sin d
    mul(c, u, out=c_out)
    mul(s, w, out=u)
    sub(c_out, u, out=c_out)              # c cos d - s sin d


#: Work arrays of :func:`_qdd_into`.
_QDD_WORK = 6
#: Work arrays of :func:`_rk4_into` before those of :func:`_qdd_into`: slopes a_i, b_i of the
#: 4 stages; stage velocities x, y, z; sin/cos of q (4) and of a stage position (4); stage
#: offsets (2); one more.
_RK4_WORK = 8 + 6 + 4 + 4 + 2 + 1


def rk4_blocked(k, q1, q2, v1, v2, t1, t2, dt):
    """arm2r.dynamics' RK4 step of N arms (1-D component arrays, broadcast), block by block.

    Each block of ``BLOCK`` arms is copied into preallocated work arrays and stepped in place
    (:func:`_rk4_into`): the ~35 temporaries of a block stay in the CPU cache instead of
    streaming N-sized temporaries through memory. Returns ``(q1', q2', v1', v2')`` (rad,
    rad/s); non-finite entries are returned as they are (the caller checks).
    """
    n = max(np.size(x) for x in (q1, q2, v1, v2, t1, t2))
    comps = [np.broadcast_to(x, (n,)) for x in (q1, q2, v1, v2, t1, t2)]
    out = np.empty((4, n))
    size = min(n, BLOCK)
    buffers = np.empty((6 + _RK4_WORK + _QDD_WORK, size))
    for start in range(0, n, size):
        stop = min(start + size, n)
        work = buffers[:, :stop - start]
        rows = slice(start, stop)
        for row, comp in zip(work[:6], comps, strict=True):
            np.copyto(row, comp[rows])
        _rk4_into(k, *work[:6], dt, *out[:, rows], work[6:])
    return out[0], out[1], out[2], out[3]


def _rk4_into(k, q1, q2, v1, v2, t1, t2, dt, n1, n2, w1, w2, work):
    """The RK4 step of arm2r.dynamics written into ``n1, n2, w1, w2`` using rows of ``work``.

    The stages evaluate the dynamics at q + d (d = dt/2 v, dt/2 x, dt y): sin and cos of those
    come from sin q, cos q by :func:`shift_into` when every |d| of the block is at most
    ``SMALL_SHIFT`` (then a few ulp from the reference), else from np.sin/np.cos of q + d
    (then the reference's bits).
    """
    (a1, a2, a3, a4, b1, b2, b3, b4, x1, x2, y1, y2, z1, z2,
     sq1, cq1, sq2, cq2, s1, c1, s2, c2, d1, d2, t) = work[:_RK4_WORK]
    qdd_work = work[_RK4_WORK:]
    mul, add = np.multiply, np.add
    h2 = 0.5 * dt
    np.sin(q1, out=sq1)
    np.cos(q1, out=cq1)
    np.sin(q2, out=sq2)
    np.cos(q2, out=cq2)
    _qdd_into(k, sq1, cq1, sq2, cq2, v1, v2, t1, t2, a1, b1, qdd_work)
    add(v1, mul(h2, a1, out=x1), out=x1)
    add(v2, mul(h2, b1, out=x2), out=x2)
    # stage 2 at q + h2 v, velocity x
    _stage_trig(q1, q2, mul(h2, v1, out=d1), mul(h2, v2, out=d2), sq1, cq1, sq2, cq2,
                s1, c1, s2, c2, t, qdd_work)
    _qdd_into(k, s1, c1, s2, c2, x1, x2, t1, t2, a2, b2, qdd_work)
    add(v1, mul(h2, a2, out=y1), out=y1)
    add(v2, mul(h2, b2, out=y2), out=y2)
    # stage 3 at q + h2 x, velocity y
    _stage_trig(q1, q2, mul(h2, x1, out=d1), mul(h2, x2, out=d2), sq1, cq1, sq2, cq2,
                s1, c1, s2, c2, t, qdd_work)
    _qdd_into(k, s1, c1, s2, c2, y1, y2, t1, t2, a3, b3, qdd_work)
    add(v1, mul(dt, a3, out=z1), out=z1)
    add(v2, mul(dt, b3, out=z2), out=z2)
    # stage 4 at q + dt y, velocity z
    _stage_trig(q1, q2, mul(dt, y1, out=d1), mul(dt, y2, out=d2), sq1, cq1, sq2, cq2,
                s1, c1, s2, c2, t, qdd_work)
    _qdd_into(k, s1, c1, s2, c2, z1, z2, t1, t2, a4, b4, qdd_work)
    s = dt / 6.0
    # q + s (v + 2 (x + y) + z) and v + s (a1 + 2 (a2 + a3) + a4), operand order as there
    for base, k1, k2, k3, k4, out in ((q1, v1, x1, y1, z1, n1), (q2, v2, x2, y2, z2, n2),
                                      (v1, a1, a2, a3, a4, w1), (v2, b1, b2, b3, b4, w2)):
        add(k2, k3, out=t)
        mul(2.0, t, out=t)
        add(k1, t, out=t)
        add(t, k4, out=t)
        mul(s, t, out=t)
        add(base, t, out=out)


def _stage_trig(q1, q2, d1, d2, sq1, cq1, sq2, cq2, s1, c1, s2, c2, t, work) -> None:
    """sin/cos of q1 + d1 and q2 + d2 into s1, c1, s2, c2 (see :func:`_rk4_into`)."""
    small = SMALL_SHIFT
    if (d1.max() <= small and d1.min() >= -small and d2.max() <= small
            and d2.min() >= -small):  # (False for a NaN: then np.sin, which keeps it)
        shift_into(sq1, cq1, d1, s1, c1, t, work[0])
        shift_into(sq2, cq2, d2, s2, c2, t, work[0])
        return
    np.add(q1, d1, out=t)
    np.sin(t, out=s1)
    np.cos(t, out=c1)
    np.add(q2, d2, out=t)
    np.sin(t, out=s2)
    np.cos(t, out=c2)


def _qdd_into(k, s1, c1, s2, c2, v1, v2, t1, t2, u1, u2, work) -> None:
    """The forward dynamics of arm2r.dynamics written into ``u1, u2`` from the sines and
    cosines of q1, q2, using the rows of ``work``: the reference's operations in its order
    (``-h v2 v1 = -(h v2 v1)`` and products of two operands commute exactly)."""
    x, y, z, w, m12, m11 = work
    mul, add, sub, neg = np.multiply, np.add, np.subtract, np.negative
    friction = k.friction
    mul(k.a2, s2, out=w)                                     # h = a2 s2
    # r1 = t1 - n1, n1 = (-h v2) v1 + (-h (v1 + v2)) v2           -> u1
    mul(mul(neg(mul(w, v2, out=x), out=x), v1, out=x), 1.0, out=x)
    mul(neg(mul(w, add(v1, v2, out=y), out=y), out=y), v2, out=y)
    sub(t1, add(x, y, out=x), out=u1)
    # r2 = t2 - n2, n2 = (h v1) v1                                 -> u2
    sub(t2, mul(mul(w, v1, out=x), v1, out=x), out=u2)
    # g2 = gx2 (s1 c2 + c1 s2) - gy2 (c1 c2 - s1 s2)                -> z
    add(mul(s1, c2, out=x), mul(c1, s2, out=y), out=x)
    mul(k.gx2, x, out=x)
    sub(mul(c1, c2, out=y), mul(s1, s2, out=z), out=y)
    mul(k.gy2, y, out=y)
    sub(x, y, out=z)
    # g1 = gx1 s1 - gy1 c1 + g2                                     -> x
    sub(mul(k.gx1, s1, out=x), mul(k.gy1, c1, out=y), out=x)
    add(x, z, out=x)
    sub(u1, x, out=u1)
    sub(u2, z, out=u2)
    # - f(qd)
    sub(u1, _friction_into(friction.b1, friction.fc1, friction.inv_eps, v1, x, y), out=u1)
    sub(u2, _friction_into(friction.b2, friction.fc2, friction.inv_eps, v2, x, y), out=u2)
    # det = d_min + a2sq s2 s2                                      -> w
    add(k.d_min, mul(mul(k.a2sq, s2, out=w), s2, out=w), out=w)
    # M11 = a1 + 2 a2 c2, M12 = a3 + a2 c2 (M22 = a3)
    mul(k.a2, c2, out=x)
    add(k.a3, x, out=m12)
    add(k.a1, mul(2.0, x, out=m11), out=m11)
    # qdd = ((M22 r1 - M12 r2) / det, (M11 r2 - M12 r1) / det)
    sub(mul(k.a3, u1, out=x), mul(m12, u2, out=y), out=x)
    sub(mul(m11, u2, out=y), mul(m12, u1, out=z), out=y)
    np.divide(x, w, out=u1)
    np.divide(y, w, out=u2)


def _friction_into(b: float, fc: float, inv_eps: float, v, out, work):
    """``b v (+ fc tanh(v inv_eps))`` into ``out``: arm2r.dynamics.Friction.torque in place."""
    np.multiply(b, v, out=out)
    if fc != 0.0:
        np.multiply(fc, np.tanh(np.multiply(v, inv_eps, out=work), out=work), out=work)
        np.add(out, work, out=out)
    return out


__all__ = ['BLOCK', 'BLOCK_MIN', 'SMALL_SHIFT', 'qdd_kernel', 'rk4_blocked', 'shift_into',
           'shifted_trig']
