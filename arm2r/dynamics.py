"""Rigid-body dynamics of the planar 2R arm (numpy only, no ROS).

Derived from the Lagrangian ``L = K - V`` in RELATIVE joint angles (docs/derivation.md):

    M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau

with ``a1 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2)``, ``a2 = m2 l1 r2``, ``a3 = I2 + m2 r2^2``:

    M = [[a1 + 2 a2 c2, a3 + a2 c2], [a3 + a2 c2, a3]]
    C = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]],  h = a2 s2   (Christoffel form)
    g = dV/dq,  V = -m1 gvec . p_c1 - m2 gvec . p_c2   (any gravity vector gvec)
    f = b qd + fc tanh(qd / coulomb_eps)              (viscous + smooth Coulomb)

``r_i`` is the distance of link i's centre of mass from its proximal joint, ``I_i`` its inertia
about that centre (:class:`arm2r.model.ArmParams`). Angles rad, rates rad/s, torques N m,
energies J. ``c2 = cos q2``, ``s2 = sin q2``, ``c12 = cos(q1 + q2)``, ``s12 = sin(q1 + q2)``.

Every function takes one configuration (pairs of shape ``(2,)``) or a batch (``(..., 2)``,
broadcast against each other) and returns the matching leading shape. One configuration runs
on plain floats (``math``); a batch is vectorised with numpy. The ``*_scalar`` kernels take and
return plain floats for the simulator's hot loop. Bad inputs (wrong shape, non-numeric,
non-finite, dt <= 0, unknown method) raise ``ValueError`` naming the argument.

Parameters whose mass matrix is singular somewhere (``det M = (I1 + m1 r1^2) a3 + m2 l1^2 I2 +
a2^2 sin^2 q2`` reaching 0 at q2 = 0, e.g. ``I2 = r2 = 0``) are rejected by the functions that
invert M. Angles whose sum overflows are fine (c12, s12 come from the addition theorem); a
result too large for a float (from velocities near 1e200, say) comes back as inf, as in numpy
and without warnings, and the integrators raise ValueError rather than return such a state.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from arm2r.kinematics import _F64, _batch, _pair, _trig_arrays
from arm2r.model import ArmParams, DerivedConstants

__all__ = [
    'METHODS', 'apply_joint_limits', 'coriolis_matrix', 'forward_dynamics',
    'forward_dynamics_scalar', 'friction_torque', 'gravity_vector', 'inverse_dynamics',
    'kinetic_energy', 'mass_matrix', 'physics_step_scalar', 'potential_energy',
    'saturate_effort', 'simulate', 'step', 'step_scalar', 'step_symplectic_euler_scalar',
    'total_energy',
]

#: Integration methods of :func:`step`.
METHODS = ('rk4', 'symplectic_euler')

#: Newton tolerance of the implicit momentum update of symplectic Euler (relative to |p|).
SYMPLECTIC_TOLERANCE = 1e-14
SYMPLECTIC_MAX_ITERATIONS = 50

_sin, _cos, _tanh = math.sin, math.cos, math.tanh
_array = np.array
_ndarray = np.ndarray
_SHAPE2 = (2,)


# --------------------------------------------------------------------------- derived constants

class _Constants:
    """Numbers derived from one ArmParams, computed once and cached by identity."""

    __slots__ = ('params', 'a1', 'a2', 'a3', 'j1', 'd_min', 'a2sq', 'kg1', 'kg2', 'gx', 'gy',
                 'b1', 'b2', 'fc1', 'fc2', 'inv_eps', 'fd', 'tau1_max', 'tau2_max', 'limits',
                 'singular', 'qdd', 'rk4', 'kernels')

    def __init__(self, p: ArmParams) -> None:
        self.params = p
        m1, m2, l1, r1, r2 = p.m1, p.m2, p.l1, p.r1, p.r2
        self.a1 = p.I1 + p.I2 + m1 * r1 * r1 + m2 * (l1 * l1 + r2 * r2)
        self.a2 = m2 * l1 * r2
        self.a3 = p.I2 + m2 * r2 * r2
        # a1 - a3 without the cancellation: link 1 about joint 1 plus the elbow mass.
        self.j1 = p.I1 + m1 * r1 * r1 + m2 * l1 * l1
        # det M = j1 a3 - a2^2 c2^2 = d_min + a2^2 s2^2 with d_min = det M at q2 = 0, pi formed
        # without cancellation: (I1 + m1 r1^2) a3 + m2 l1^2 I2. The hot loops use the sum of
        # two non-negative terms, accurate even for nearly singular parameters.
        self.d_min = (p.I1 + m1 * r1 * r1) * self.a3 + m2 * l1 * l1 * p.I2
        self.a2sq = self.a2 * self.a2
        # Static moments: m1 r1 + m2 l1 about joint 1 (link 1 + elbow), m2 r2 of link 2.
        self.kg1 = m1 * r1 + m2 * l1
        self.kg2 = m2 * r2
        self.gx, self.gy = p.gravity
        self.b1, self.b2, self.fc1, self.fc2 = p.b1, p.b2, p.fc1, p.fc2
        self.inv_eps = 1.0 / p.coulomb_eps
        # The hot loops unpack this tuple once (one attribute lookup instead of 14); gravity
        # enters as the static moments times the gravity components.
        self.fd = (self.a1, self.a2, self.a3, self.d_min, self.a2sq, self.kg1 * self.gx,
                   self.kg1 * self.gy, self.kg2 * self.gx, self.kg2 * self.gy, self.b1, self.b2,
                   self.fc1, self.fc2, self.inv_eps)
        self.tau1_max, self.tau2_max = p.tau1_max, p.tau2_max
        self.limits = (p.q1_min, p.q1_max, p.q2_min, p.q2_max)
        # The scalar hot-path kernels with these constants bound as closure cells (no
        # per-call unpacking of ``fd``); ``kernels`` maps each method of :func:`step` to one.
        self.qdd = _qdd_kernel(self.fd)
        self.rk4 = _rk4_kernel(self.fd)
        self.kernels = {'rk4': self.rk4, 'symplectic_euler': functools.partial(_symplectic, self)}
        self.singular = None
        if not self.d_min > 1e-12 * self.j1 * self.a3:
            self.singular = (
                'the mass matrix is singular for these parameters: det M at q2 = 0 is '
                f'(I1 + m1 r1^2)(I2 + m2 r2^2) + m2 l1^2 I2 = {self.d_min:.3g}; give link 1 or '
                f'link 2 rotational inertia (I1={p.I1}, I2={p.I2}, r1={r1}, r2={r2})')


#: per-ArmParams constants (see arm2r.model.DerivedConstants); hot paths read _CACHE directly
_constants = DerivedConstants(_Constants)
_CACHE: dict[int, _Constants] = _constants.entries


def _invertible(p: ArmParams) -> _Constants:
    k = _CACHE.get(id(p))
    if k is None or k.params is not p:
        k = _constants(p)
    if k.singular is not None:
        raise ValueError(k.singular)
    return k


# --------------------------------------------------------------------------- input parsing

def _parse(names: tuple[str, ...], *values):
    """Flat plain floats if every value is one pair, else broadcast (..., 2) float arrays.

    Returns ``(floats, None)`` or ``(None, arrays)``; ValueError for bad shapes/values.
    (:func:`_parse1` .. :func:`_parse3` are the same, unrolled for the hot single-pair paths.)
    """
    flat: list[float] = []
    for v in values:
        pair = _pair(v)
        if pair is None:
            return None, _arrays(names, values)
        flat += pair
    _check_flat(names, values, flat)
    return flat, None


def _check_flat(names, values, flat) -> None:
    total = sum(flat)
    if total - total != 0.0:  # NaN/inf somewhere (or an overflowing sum: check exactly)
        for i, x in enumerate(flat):
            if not math.isfinite(x):
                raise ValueError(f'{names[i // 2]} must be finite (got {values[i // 2]!r})')


def _arrays(names, values):
    arrays = [_batch(v, name) for v, name in zip(values, names, strict=True)]
    try:
        return np.broadcast_arrays(*arrays)
    except ValueError:
        shapes = ', '.join(f'{n} {a.shape}' for n, a in zip(names, arrays, strict=True))
        raise ValueError(f'shapes do not broadcast: {shapes}') from None


def _parse1(name: str, u):
    a = _pair(u)
    if a is None:
        return None, _arrays((name,), (u,))
    if (a[0] - a[0]) + (a[1] - a[1]) != 0.0:
        _check_flat((name,), (u,), a)
    return a, None


def _parse2(names, u, v):
    a = _pair(u)
    if a is not None:
        b = _pair(v)
        if b is not None:
            flat = (a[0], a[1], b[0], b[1])
            x = flat[0] + flat[1] + flat[2] + flat[3]
            if x - x != 0.0:
                _check_flat(names, (u, v), flat)
            return flat, None
    return None, _arrays(names, (u, v))


def _parse3(names, u, v, w):
    a = _pair(u)
    if a is not None:
        b = _pair(v)
        if b is not None:
            c = _pair(w)
            if c is not None:
                flat = (a[0], a[1], b[0], b[1], c[0], c[1])
                x = flat[0] + flat[1] + flat[2] + flat[3] + flat[4] + flat[5]
                if x - x != 0.0:
                    _check_flat(names, (u, v, w), flat)
                return flat, None
    return None, _arrays(names, (u, v, w))


def _stack2(a, b) -> np.ndarray:
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape + (2,))
    out[..., 0] = a
    out[..., 1] = b
    return out


def _matrix(m11, m12, m21, m22) -> np.ndarray:
    m11, m12, m21, m22 = np.broadcast_arrays(m11, m12, m21, m22)
    out = np.empty(m11.shape + (2, 2))
    out[..., 0, 0] = m11
    out[..., 0, 1] = m12
    out[..., 1, 0] = m21
    out[..., 1, 1] = m22
    return out


def _check_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f'dt must be a number of seconds (got {dt!r})') from None
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f'dt must be finite and > 0 s (got {dt!r})')
    return dt


# --------------------------------------------------------------------------- the model terms

def mass_matrix(p: ArmParams, q):
    """Joint-space inertia ``M(q)`` (kg m^2), symmetric positive definite.

    ``M11 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2 + 2 l1 r2 c2)``,
    ``M12 = M21 = I2 + m2 (r2^2 + l1 r2 c2)``, ``M22 = I2 + m2 r2^2`` (depends on q2 only).
    Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)  # uniform rods
        >>> mass_matrix(p, (0.0, math.pi / 2)).round(6).tolist()
        [[1.304, 0.170667], [0.170667, 0.170667]]
    """
    k = _constants(p)
    flat, arrays = _parse1('q', q)
    if flat is not None:
        m11, m12, m22 = _mass_scalar(k, flat[1])
        return _array(((m11, m12), (m12, m22)))
    a2c = k.a2 * np.cos(arrays[0][..., 1])
    m12 = k.a3 + a2c
    return _matrix(k.a1 + 2.0 * a2c, m12, m12, k.a3)


def _mass_scalar(k: _Constants, q2: float) -> tuple[float, float, float]:
    """``(M11, M12, M22)`` of :func:`mass_matrix` on plain floats (M21 = M12)."""
    a2c = k.a2 * _cos(q2)
    return k.a1 + 2.0 * a2c, k.a3 + a2c, k.a3


def coriolis_matrix(p: ArmParams, q, qd):
    """Coriolis/centrifugal matrix ``C(q, qd)`` (kg m^2/s), Christoffel form.

    ``h = m2 l1 r2 sin q2``; ``C = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]]``, so that
    ``C qd = [-h (2 qd1 qd2 + qd2^2), h qd1^2]`` and ``dM/dt - 2 C`` is skew-symmetric.
    Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> coriolis_matrix(p, (0.0, math.pi / 2), (1.0, 0.0)).round(12).tolist()
        [[-0.0, -0.32], [0.32, 0.0]]
    """
    k = _constants(p)
    flat, arrays = _parse2(('q', 'qd'), q, qd)
    if flat is not None:
        h = k.a2 * _sin(flat[1])
        v1, v2 = flat[2], flat[3]
        c12 = -h * (v1 + v2)
        return _array(((-h * v2, c12), (h * v1, 0.0)))
    qa, va = arrays
    h = k.a2 * np.sin(qa[..., 1])
    v1 = va[..., 0]
    v2 = va[..., 1]
    with np.errstate(over='ignore', invalid='ignore'):
        out = _matrix(-h * v2, -h * (v1 + v2), h * v1, np.zeros_like(h))
    return out


def gravity_vector(p: ArmParams, q):
    """Gravity torques ``g(q) = dV/dq`` (N m) for the gravity vector ``(gx, gy) = p.gravity``.

    ``g2 = m2 r2 (gx s12 - gy c12)``, ``g1 = (m1 r1 + m2 l1)(gx s1 - gy c1) + g2``; with the
    default ``(0, -9.81)``: ``g1 = 9.81 ((m1 r1 + m2 l1) c1 + m2 r2 c12)``. Holding the arm
    still takes ``tau = g(q)``. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> gravity_vector(p, (0.0, 0.0)).round(6).tolist()
        [15.8922, 3.1392]
    """
    k = _constants(p)
    flat, arrays = _parse1('q', q)
    if flat is not None:
        return _array(_gravity_scalar(k, flat[0], flat[1]))
    gx, gy = k.gx, k.gy
    c1, s1, c12, s12 = _trig_arrays(arrays[0])
    g2 = k.kg2 * (gx * s12 - gy * c12)
    return _stack2(k.kg1 * (gx * s1 - gy * c1) + g2, g2)


def _gravity_scalar(k: _Constants, q1: float, q2: float) -> tuple[float, float]:
    """``(g1, g2)`` of :func:`gravity_vector` on plain floats."""
    gx, gy = k.gx, k.gy
    s1 = _sin(q1)
    c1 = _cos(q1)
    s2 = _sin(q2)
    c2 = _cos(q2)
    g2 = k.kg2 * (gx * (s1 * c2 + c1 * s2) - gy * (c1 * c2 - s1 * s2))
    return k.kg1 * (gx * s1 - gy * c1) + g2, g2


def friction_torque(p: ArmParams, qd):
    """Joint friction ``f_i = b_i qd_i + fc_i tanh(qd_i / coulomb_eps)`` (N m), opposing motion.

    The tanh is a smooth Coulomb model: ``+-fc`` once ``|qd| >> coulomb_eps`` (rad/s), zero at
    rest, so the ODE stays non-stiff enough for fixed steps. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(b1=0.1, b2=0.2, fc1=0.5, fc2=0.0)
        >>> friction_torque(p, (2.0, -1.0)).round(12).tolist()
        [0.7, -0.2]
    """
    k = _constants(p)
    flat, arrays = _parse1('qd', qd)
    if flat is not None:
        v1, v2 = flat
        f1 = k.b1 * v1 + k.fc1 * _tanh(v1 * k.inv_eps)
        f2 = k.b2 * v2 + k.fc2 * _tanh(v2 * k.inv_eps)
        return _array((f1, f2))
    va = arrays[0]
    with np.errstate(over='ignore', invalid='ignore'):
        out = _friction_arrays(k, va[..., 0], va[..., 1], _stack=True)
    return out


def _friction_arrays(k: _Constants, v1, v2, _stack: bool = False):
    f1 = k.b1 * v1
    f2 = k.b2 * v2
    if k.fc1 != 0.0:
        f1 = f1 + k.fc1 * np.tanh(v1 * k.inv_eps)
    if k.fc2 != 0.0:
        f2 = f2 + k.fc2 * np.tanh(v2 * k.inv_eps)
    return _stack2(f1, f2) if _stack else (f1, f2)


def _qdd_kernel(fd: tuple) -> Callable[..., tuple[float, float]]:
    """Plain-float forward dynamics (the formula of :func:`forward_dynamics`) of one model:
    ``qdd(q1, q2, v1, v2, t1, t2) -> (qdd1, qdd2)``, the constants ``fd`` bound as closure cells
    (built once per ArmParams by :class:`_Constants`)."""
    a1, a2, a3, d_min, a2sq, gx1, gy1, gx2, gy2, b1, b2, fc1, fc2, inv_eps = fd
    sin, cos, tanh = _sin, _cos, _tanh
    coulomb = fc1 != 0.0 or fc2 != 0.0

    def qdd(q1, q2, v1, v2, t1, t2):
        s1 = sin(q1)
        c1 = cos(q1)
        s2 = sin(q2)
        c2 = cos(q2)
        h = a2 * s2
        a2c = a2 * c2
        m12 = a3 + a2c
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        r1 = t1 + h * v2 * (v1 + v1 + v2) - (gx1 * s1 - gy1 * c1) - g2 - b1 * v1
        r2 = t2 - h * v1 * v1 - g2 - b2 * v2
        if coulomb:
            if fc1 != 0.0:
                r1 -= fc1 * tanh(v1 * inv_eps)
            if fc2 != 0.0:
                r2 -= fc2 * tanh(v2 * inv_eps)
        det = d_min + a2sq * s2 * s2
        return (a3 * r1 - m12 * r2) / det, ((a1 + a2c + a2c) * r2 - m12 * r1) / det
    return qdd


def _qdd_arrays(k: _Constants, q1, q2, v1, v2, t1, t2):
    """Vectorised :func:`_qdd_kernel` on component arrays."""
    s2 = np.sin(q2)
    c2 = np.cos(q2)
    h = k.a2 * s2
    a2c = k.a2 * c2
    m12 = k.a3 + a2c
    s1 = np.sin(q1)
    c1 = np.cos(q1)
    g2 = k.kg2 * (k.gx * (s1 * c2 + c1 * s2) - k.gy * (c1 * c2 - s1 * s2))
    f1, f2 = _friction_arrays(k, v1, v2)
    r1 = t1 + h * v2 * (2.0 * v1 + v2) - k.kg1 * (k.gx * s1 - k.gy * c1) - g2 - f1
    r2 = t2 - h * v1 * v1 - g2 - f2
    det = k.d_min + k.a2sq * s2 * s2
    return (k.a3 * r1 - m12 * r2) / det, ((k.a1 + 2.0 * a2c) * r2 - m12 * r1) / det


def forward_dynamics_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                            tau1: float, tau2: float) -> tuple[float, float]:
    """Plain-float kernel of :func:`forward_dynamics`: ``(qdd1, qdd2)`` in rad/s^2.

    No input validation (non-finite in gives non-finite out).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> forward_dynamics_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        (0.0, 0.0)
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    return k.qdd(q1, q2, qd1, qd2, tau1, tau2)


def forward_dynamics(p: ArmParams, q, qd, tau):
    """Joint accelerations ``qdd = M^-1 (tau - C qd - g - f)`` (rad/s^2).

    ``tau`` (N m) is the applied joint torque (not saturated here); ``f`` is
    :func:`friction_torque`. M is inverted in closed form, ``det M = (I1 + m1 r1^2 + m2 l1^2)
    (I2 + m2 r2^2) - (m2 l1 r2 c2)^2 > 0``. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> tau = gravity_vector(p, (0.3, 0.5))  # holding torque
        >>> bool(abs(forward_dynamics(p, (0.3, 0.5), (0.0, 0.0), tau)).max() < 1e-12)
        True
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    # _parse3 unrolled: this is the most called entry point of the core. Three float64
    # ndarrays of shape (2,) first (the common case; what _pair accepts as a pair).
    if (type(q) is _ndarray and type(qd) is _ndarray and type(tau) is _ndarray
            and q.dtype is _F64 and qd.dtype is _F64 and tau.dtype is _F64
            and q.shape == _SHAPE2 and qd.shape == _SHAPE2 and tau.shape == _SHAPE2):
        q1, q2 = q.tolist()
        v1, v2 = qd.tolist()
        t1, t2 = tau.tolist()
        x = q1 + q2 + v1 + v2 + t1 + t2
        if x - x != 0.0:
            _check_flat(('q', 'qd', 'tau'), (q, qd, tau), (q1, q2, v1, v2, t1, t2))
        return _array(k.qdd(q1, q2, v1, v2, t1, t2))
    a = _pair(q)
    b = _pair(qd)
    c = _pair(tau)
    if a is not None and b is not None and c is not None:
        q1, q2 = a
        v1, v2 = b
        t1, t2 = c
        x = q1 + q2 + v1 + v2 + t1 + t2
        if x - x != 0.0:
            _check_flat(('q', 'qd', 'tau'), (q, qd, tau), (q1, q2, v1, v2, t1, t2))
        return _array(k.qdd(q1, q2, v1, v2, t1, t2))
    qa, va, ta = _arrays(('q', 'qd', 'tau'), (q, qd, tau))
    with np.errstate(over='ignore', invalid='ignore'):
        a1, a2 = _qdd_arrays(k, qa[..., 0], qa[..., 1], va[..., 0], va[..., 1], ta[..., 0],
                             ta[..., 1])
        out = _stack2(a1, a2)
    return out


def inverse_dynamics(p: ArmParams, q, qd, qdd):
    """Joint torques ``tau = M qdd + C qd + g + f`` (N m) producing accelerations ``qdd``.

    Inverse of :func:`forward_dynamics`; the computed-torque feed-forward. Shape ``(2,)`` or
    ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8, gravity=(0.0, 0.0))
        >>> inverse_dynamics(p, (0.0, math.pi / 2), (0.0, 0.0), (1.0, 0.0)).round(6).tolist()
        [1.304, 0.170667]
    """
    k = _constants(p)
    flat, arrays = _parse3(('q', 'qd', 'qdd'), q, qd, qdd)
    if flat is not None:
        q1, q2, v1, v2, u1, u2 = flat
        s1 = _sin(q1)
        c1 = _cos(q1)
        s2 = _sin(q2)
        c2 = _cos(q2)
        h = k.a2 * s2
        a2c = k.a2 * c2
        m12 = k.a3 + a2c
        g2 = k.kg2 * (k.gx * (s1 * c2 + c1 * s2) - k.gy * (c1 * c2 - s1 * s2))
        t1 = ((k.a1 + 2.0 * a2c) * u1 + m12 * u2 - h * v2 * (2.0 * v1 + v2)
              + k.kg1 * (k.gx * s1 - k.gy * c1) + g2 + k.b1 * v1 + k.fc1 * _tanh(v1 * k.inv_eps))
        t2 = (m12 * u1 + k.a3 * u2 + h * v1 * v1 + g2 + k.b2 * v2
              + k.fc2 * _tanh(v2 * k.inv_eps))
        return _array((t1, t2))
    qa, va, ua = arrays
    q1 = qa[..., 0]
    q2 = qa[..., 1]
    v1 = va[..., 0]
    v2 = va[..., 1]
    u1 = ua[..., 0]
    u2 = ua[..., 1]
    c1, s1, c12, s12 = _trig_arrays(qa)
    h = k.a2 * np.sin(q2)
    a2c = k.a2 * np.cos(q2)
    m12 = k.a3 + a2c
    g2 = k.kg2 * (k.gx * s12 - k.gy * c12)
    with np.errstate(over='ignore', invalid='ignore'):
        f1, f2 = _friction_arrays(k, v1, v2)
        t1 = ((k.a1 + 2.0 * a2c) * u1 + m12 * u2 - h * v2 * (2.0 * v1 + v2)
              + k.kg1 * (k.gx * s1 - k.gy * c1) + g2 + f1)
        t2 = m12 * u1 + k.a3 * u2 + h * v1 * v1 + g2 + f2
        out = _stack2(t1, t2)
    return out


# --------------------------------------------------------------------------- energies

def kinetic_energy(p: ArmParams, q, qd):
    """Kinetic energy ``K = 1/2 qd^T M(q) qd`` (J).

    Equals ``sum_i 1/2 m_i |v_ci|^2 + 1/2 I_i w_i^2`` with ``w1 = qd1``, ``w2 = qd1 + qd2``.
    Returns a float (one configuration) or an array of shape ``(...)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(kinetic_energy(p, (0.0, math.pi / 2), (1.0, 0.0)), 12)
        0.652
    """
    k = _constants(p)
    flat, arrays = _parse2(('q', 'qd'), q, qd)
    if flat is not None:
        _, q2, v1, v2 = flat
        a2c = k.a2 * _cos(q2)
        energy = 0.5 * ((k.a1 + 2.0 * a2c) * v1 * v1 + k.a3 * v2 * v2) + (k.a3 + a2c) * v1 * v2
        return energy
    qa, va = arrays
    a2c = k.a2 * np.cos(qa[..., 1])
    v1 = va[..., 0]
    v2 = va[..., 1]
    with np.errstate(over='ignore', invalid='ignore'):
        energy = (0.5 * ((k.a1 + 2.0 * a2c) * v1 * v1 + k.a3 * v2 * v2)
                  + (k.a3 + a2c) * v1 * v2)
    return energy


def potential_energy(p: ArmParams, q):
    """Gravitational potential ``V = -m1 gvec . p_c1 - m2 gvec . p_c2`` (J), zero at the base.

    ``p_c1 = r1 (c1, s1)``, ``p_c2 = l1 (c1, s1) + r2 (c12, s12)``; for ``gvec = (0, -g)`` this
    is ``g (m1 y_c1 + m2 y_c2)``. Returns a float or an array of shape ``(...)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(potential_energy(p, (math.pi / 2, 0.0)), 12)  # straight up
        15.8922
    """
    k = _constants(p)
    flat, arrays = _parse1('q', q)
    if flat is not None:
        q1, q2 = flat
        s1 = _sin(q1)
        c1 = _cos(q1)
        s2 = _sin(q2)
        c2 = _cos(q2)
        return -(k.kg1 * (k.gx * c1 + k.gy * s1)
                 + k.kg2 * (k.gx * (c1 * c2 - s1 * s2) + k.gy * (s1 * c2 + c1 * s2)))
    c1, s1, c12, s12 = _trig_arrays(arrays[0])
    return -(k.kg1 * (k.gx * c1 + k.gy * s1) + k.kg2 * (k.gx * c12 + k.gy * s12))


def total_energy(p: ArmParams, q, qd):
    """Total mechanical energy ``E = K + V`` (J); conserved without torque and friction.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(total_energy(p, (math.pi / 2, 0.0), (0.0, 0.0)), 12)
        15.8922
    """
    return kinetic_energy(p, q, qd) + potential_energy(p, q)


# --------------------------------------------------------------------------- actuator & stops

def saturate_effort(p: ArmParams, tau):
    """Clip torques to the actuator limits: ``tau_i -> min(max(tau_i, -tau_i_max), tau_i_max)``.

    Units N m. Shape ``(2,)`` or ``(..., 2)``; non-finite torques raise ValueError.

    Example:
        >>> p = ArmParams(tau1_max=50.0, tau2_max=25.0)
        >>> saturate_effort(p, (80.0, -30.0)).tolist()
        [50.0, -25.0]
    """
    k = _constants(p)
    flat, arrays = _parse1('tau', tau)
    if flat is not None:
        return _array(_saturate_scalar(k, flat[0], flat[1]))
    limit = np.array((k.tau1_max, k.tau2_max))
    return np.clip(arrays[0], -limit, limit)


def _saturate_scalar(k: _Constants, t1: float, t2: float) -> tuple[float, float]:
    """:func:`saturate_effort` on plain (finite) floats."""
    m1, m2 = k.tau1_max, k.tau2_max
    return (m1 if t1 > m1 else (-m1 if t1 < -m1 else t1),
            m2 if t2 > m2 else (-m2 if t2 < -m2 else t2))


def _stops_scalar(k: _Constants, q1: float, q2: float, v1: float, v2: float):
    """Hard stops on plain floats: ``(q1, q2, v1, v2, at_limit1, at_limit2)``."""
    lo1, hi1, lo2, hi2 = k.limits
    d1 = d2 = 0.0  # +1 on the upper stop, -1 on the lower one, 0 free
    if q1 <= lo1:
        q1, d1 = lo1, -1.0
    elif q1 >= hi1:
        q1, d1 = hi1, 1.0
    if q2 <= lo2:
        q2, d2 = lo2, -1.0
    elif q2 >= hi2:
        q2, d2 = hi2, 1.0
    if d1 == 0.0 and d2 == 0.0:
        return q1, q2, v1, v2, False, False
    out1 = v1 * d1 > 0.0
    out2 = v2 * d2 > 0.0
    if out1 or out2:
        v1, v2 = _impact(k, q2, v1, v2, d1, d2, out1, out2)
    return q1, q2, v1, v2, d1 != 0.0, d2 != 0.0


def _impact(k: _Constants, q2, v1, v2, d1, d2, out1, out2):
    """Velocities after a plastic impact on the stops that ``v`` pushes into (see below)."""
    if k.singular is not None:
        raise ValueError(k.singular)
    a2c = k.a2 * _cos(q2)
    m11 = k.a1 + 2.0 * a2c
    m12 = k.a3 + a2c
    if out1 and out2:
        # both stops: v+ = 0 takes the impulses -M v; a stop cannot pull, so if one of them
        # would have to, only the other one acts (at most one can: M is positive definite)
        lam1 = -(m11 * v1 + m12 * v2)
        lam2 = -(m12 * v1 + k.a3 * v2)
        if lam1 * d1 > 0.0:
            out1 = False
        elif lam2 * d2 > 0.0:
            out2 = False
        else:
            return 0.0, 0.0
    if out1:  # impulse on joint 1 only: v1 -> 0, joint 2 takes the reaction
        v2 += m12 / k.a3 * v1
        return (0.0, 0.0) if v2 * d2 > 0.0 else (0.0, v2)
    v1 += m12 / m11 * v2  # impulse on joint 2 only
    return (0.0, 0.0) if v1 * d1 > 0.0 else (v1, 0.0)


def apply_joint_limits(p: ArmParams, q, qd):
    """Hard stops: clamp ``q`` into ``[q_min, q_max]``; a plastic impact removes the velocity
    pointing further out.

    A joint at (or past) a limit is put on it. If its velocity points further out, the stop
    applies the joint impulse that makes that velocity component 0 (inelastic: no bounce); in
    the coupled arm the other joint takes the reaction, ``qd2 += (M12 / M22) qd1`` for a stop of
    joint 1 (``qd1 += (M12 / M11) qd2`` for joint 2), and both velocities become 0 when both
    stops act. The kinetic energy changes by ``-1/2 lambda^2 (M^-1)_ii <= 0``: a stop never
    adds energy (merely zeroing the component would, for some velocities, since M12 != 0). An
    inward ``qd_i`` is kept so the joint can leave the stop. Returns ``(q, qd, at_limit)`` with
    ``at_limit`` a bool array ``(2,)`` or ``(..., 2)``, True where the joint sits on a stop.
    Infinite limits never engage. Units rad, rad/s. This is the impact; resting contact (a
    joint held on its stop by the torque) is handled by :func:`physics_step_scalar`, the
    simulator's single-configuration step, which locks such a joint for the step.

    Example:
        >>> p = ArmParams(q2_min=-1.0, q2_max=1.0)
        >>> q, qd, hit = apply_joint_limits(p, (0.0, 1.2), (0.0, 2.0))  # link 2 slams its stop
        >>> q.tolist(), qd.round(6).tolist(), hit.tolist()  # ... and drags link 1 along
        ([0.0, 1.0], [0.416493, 0.0], [False, True])
        >>> apply_joint_limits(p, (0.0, 0.5), (0.5, 2.0))[1].tolist()  # free: unchanged
        [0.5, 2.0]
    """
    k = _constants(p)
    flat, arrays = _parse2(('q', 'qd'), q, qd)
    if flat is not None:
        q1, q2, v1, v2, at1, at2 = _stops_scalar(k, *flat)
        return _array((q1, q2)), _array((v1, v2)), _array((at1, at2))
    qa, va = arrays
    lo1, hi1, lo2, hi2 = k.limits
    lo = np.array((lo1, lo2))
    hi = np.array((hi1, hi2))
    below = qa <= lo
    above = qa >= hi
    q_out = np.clip(qa, lo, hi)
    d = above.astype(np.float64) - below
    out = va * d > 0.0
    qd_out = va.copy()
    if out.any():
        if k.singular is not None:
            raise ValueError(k.singular)
        a2c = k.a2 * np.cos(q_out[..., 1])
        m11 = k.a1 + 2.0 * a2c
        m12 = k.a3 + a2c
        v1 = va[..., 0]
        v2 = va[..., 1]
        d1 = d[..., 0]
        d2 = d[..., 1]
        o1 = out[..., 0]
        o2 = out[..., 1]
        lam1_pulls = -(m11 * v1 + m12 * v2) * d1 > 0.0
        lam2_pulls = -(m12 * v1 + k.a3 * v2) * d2 > 0.0
        both_out = o1 & o2
        single1 = (o1 & ~o2) | (both_out & lam2_pulls & ~lam1_pulls)
        single2 = (o2 & ~o1) | (both_out & lam1_pulls)
        both = both_out & ~lam1_pulls & ~lam2_pulls
        after1_v2 = v2 + m12 / k.a3 * v1
        after2_v1 = v1 + m12 / m11 * v2
        both |= single1 & (after1_v2 * d2 > 0.0)
        both |= single2 & (after2_v1 * d1 > 0.0)
        single1 &= ~both
        single2 &= ~both
        qd_out[..., 0] = np.where(both | single1, 0.0, np.where(single2, after2_v1, v1))
        qd_out[..., 1] = np.where(both | single2, 0.0, np.where(single1, after1_v2, v2))
    return q_out, qd_out, below | above


# --------------------------------------------------------------------------- integrators

def step_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                tau1: float, tau2: float, dt: float) -> tuple[float, float, float, float]:
    """One classical Runge-Kutta 4 step of the state ``(q, qd)`` with torque held over ``dt``.

    ``x = (q, qd)``, ``xdot = (qd, forward_dynamics(q, qd, tau))``; ``k1..k4`` at ``t``,
    ``t + dt/2`` (twice), ``t + dt``; ``x += dt (k1 + 2 k2 + 2 k3 + k4) / 6``. Plain floats in
    and out (rad, rad/s, N m, s); the simulator's hot-loop kernel. Raises ValueError for
    non-finite input or a step that diverges to non-finite values (dt far too large).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> step_scalar(p, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5)  # free spin of the stretched arm
        (0.5, 0.0, 1.0, 0.0)
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 + dt
    if x - x != 0.0 or not dt > 0.0:
        _check_step_inputs(q1, q2, qd1, qd2, tau1, tau2, dt)
    return _guarded(k.rk4, q1, q2, qd1, qd2, tau1, tau2, dt)


def _check_step_inputs(q1, q2, qd1, qd2, tau1, tau2, dt) -> None:
    for name, value in (('q1', q1), ('q2', q2), ('qd1', qd1), ('qd2', qd2), ('tau1', tau1),
                        ('tau2', tau2)):
        if not math.isfinite(value):
            raise ValueError(f'{name} must be finite (got {value!r})')
    _check_dt(dt)


class _StepError(ValueError):
    """Raised by the integrators themselves (as opposed to math on an overflowed state)."""


def _guarded(kernel, q1, q2, v1, v2, t1, t2, dt):
    """``kernel(...)`` (one of ``_Constants.kernels``) with a diverging step reported as
    ValueError, never returned."""
    try:
        out = kernel(q1, q2, v1, v2, t1, t2, dt)
    except _StepError:
        raise
    except (ValueError, OverflowError):  # math.sin(inf) etc.: a stage state overflowed
        out = (math.inf,) * 4
    x = out[0] + out[1] + out[2] + out[3]
    if x - x != 0.0 and not all(map(math.isfinite, out)):  # (the sum of huge ones overflows)
        raise _StepError(f'the integration step diverged to non-finite values from q = '
                         f'({q1!r}, {q2!r}), qd = ({v1!r}, {v2!r}), tau = ({t1!r}, {t2!r}); '
                         f'dt = {dt!r} s is too large for this state and torque')
    return out


def _rk4_kernel(fd: tuple) -> Callable[..., tuple[float, float, float, float]]:
    """Plain-float RK4 step of one model: ``rk4(q1, q2, v1, v2, t1, t2, dt) -> (q1', q2', v1',
    v2')`` (the formula of :func:`step_scalar`), the constants ``fd`` bound as closure cells.

    The four stages are written out, each with the forward dynamics of :func:`_qdd_kernel`
    inlined: stage state ``(sq, sv)``, slope ``(sv, u)``, weighted sums ``kq, kv`` of
    ``k1 + 2 k2 + 2 k3 + k4``; the next stage starts at ``(q + c sv, v + c u)`` with
    ``c = dt/2, dt/2, dt``.
    """
    a1, a2, a3, d_min, a2sq, gx1, gy1, gx2, gy2, b1, b2, fc1, fc2, inv_eps = fd
    sin, cos, tanh = _sin, _cos, _tanh
    coulomb = fc1 != 0.0 or fc2 != 0.0

    def rk4(q1, q2, v1, v2, t1, t2, dt):
        h2 = 0.5 * dt
        # stage 1 at (q, v)
        s1 = sin(q1)
        c1 = cos(q1)
        s2 = sin(q2)
        c2 = cos(q2)
        h = a2 * s2
        a2c = a2 * c2
        m12 = a3 + a2c
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        r1 = t1 + h * v2 * (v1 + v1 + v2) - (gx1 * s1 - gy1 * c1) - g2 - b1 * v1
        r2 = t2 - h * v1 * v1 - g2 - b2 * v2
        if coulomb:
            if fc1 != 0.0:
                r1 -= fc1 * tanh(v1 * inv_eps)
            if fc2 != 0.0:
                r2 -= fc2 * tanh(v2 * inv_eps)
        det = d_min + a2sq * s2 * s2
        u1 = (a3 * r1 - m12 * r2) / det
        u2 = ((a1 + a2c + a2c) * r2 - m12 * r1) / det
        kq1 = 0.0 + v1
        kq2 = 0.0 + v2
        kv1 = 0.0 + u1
        kv2 = 0.0 + u2
        sq1 = q1 + h2 * v1
        sq2 = q2 + h2 * v2
        sv1 = v1 + h2 * u1
        sv2 = v2 + h2 * u2
        # stage 2 at t + dt/2 along k1
        s1 = sin(sq1)
        c1 = cos(sq1)
        s2 = sin(sq2)
        c2 = cos(sq2)
        h = a2 * s2
        a2c = a2 * c2
        m12 = a3 + a2c
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        r1 = t1 + h * sv2 * (sv1 + sv1 + sv2) - (gx1 * s1 - gy1 * c1) - g2 - b1 * sv1
        r2 = t2 - h * sv1 * sv1 - g2 - b2 * sv2
        if coulomb:
            if fc1 != 0.0:
                r1 -= fc1 * tanh(sv1 * inv_eps)
            if fc2 != 0.0:
                r2 -= fc2 * tanh(sv2 * inv_eps)
        det = d_min + a2sq * s2 * s2
        u1 = (a3 * r1 - m12 * r2) / det
        u2 = ((a1 + a2c + a2c) * r2 - m12 * r1) / det
        kq1 += 2.0 * sv1
        kq2 += 2.0 * sv2
        kv1 += 2.0 * u1
        kv2 += 2.0 * u2
        sq1 = q1 + h2 * sv1
        sq2 = q2 + h2 * sv2
        sv1 = v1 + h2 * u1
        sv2 = v2 + h2 * u2
        # stage 3 at t + dt/2 along k2
        s1 = sin(sq1)
        c1 = cos(sq1)
        s2 = sin(sq2)
        c2 = cos(sq2)
        h = a2 * s2
        a2c = a2 * c2
        m12 = a3 + a2c
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        r1 = t1 + h * sv2 * (sv1 + sv1 + sv2) - (gx1 * s1 - gy1 * c1) - g2 - b1 * sv1
        r2 = t2 - h * sv1 * sv1 - g2 - b2 * sv2
        if coulomb:
            if fc1 != 0.0:
                r1 -= fc1 * tanh(sv1 * inv_eps)
            if fc2 != 0.0:
                r2 -= fc2 * tanh(sv2 * inv_eps)
        det = d_min + a2sq * s2 * s2
        u1 = (a3 * r1 - m12 * r2) / det
        u2 = ((a1 + a2c + a2c) * r2 - m12 * r1) / det
        kq1 += 2.0 * sv1
        kq2 += 2.0 * sv2
        kv1 += 2.0 * u1
        kv2 += 2.0 * u2
        sq1 = q1 + dt * sv1
        sq2 = q2 + dt * sv2
        sv1 = v1 + dt * u1
        sv2 = v2 + dt * u2
        # stage 4 at t + dt along k3
        s1 = sin(sq1)
        c1 = cos(sq1)
        s2 = sin(sq2)
        c2 = cos(sq2)
        h = a2 * s2
        a2c = a2 * c2
        m12 = a3 + a2c
        g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
        r1 = t1 + h * sv2 * (sv1 + sv1 + sv2) - (gx1 * s1 - gy1 * c1) - g2 - b1 * sv1
        r2 = t2 - h * sv1 * sv1 - g2 - b2 * sv2
        if coulomb:
            if fc1 != 0.0:
                r1 -= fc1 * tanh(sv1 * inv_eps)
            if fc2 != 0.0:
                r2 -= fc2 * tanh(sv2 * inv_eps)
        det = d_min + a2sq * s2 * s2
        u1 = (a3 * r1 - m12 * r2) / det
        u2 = ((a1 + a2c + a2c) * r2 - m12 * r1) / det
        kq1 += sv1
        kq2 += sv2
        kv1 += u1
        kv2 += u2
        s = dt / 6.0
        return q1 + s * kq1, q2 + s * kq2, v1 + s * kv1, v2 + s * kv2
    return rk4


def step_symplectic_euler_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                                 tau1: float, tau2: float,
                                 dt: float) -> tuple[float, float, float, float]:
    """One symplectic Euler step in canonical momenta ``p = M(q) qd``; plain floats.

    ``H(q, p) = 1/2 p^T M(q)^-1 p + V(q)``. Momentum first, implicit in p:
    ``p' = p + dt (Q - dH/dq(q, p'))``, then ``q' = q + dt M(q)^-1 p'``; returned
    ``qd' = M(q')^-1 p'``. ``dH/dq1 = g1`` and ``dH/dq2 = g2 + h w1 (w1 + w2)`` with
    ``w = M(q)^-1 p'`` and ``h = m2 l1 r2 sin q2``, so ``p1'`` is explicit and only ``p2'`` is
    implicit: one scalar equation, quadratic in ``p2'``, solved by Newton's fixed-point iteration
    from the explicit guess to ``SYMPLECTIC_TOLERANCE`` relative to ``|p'|`` (2-4 iterations; the
    plain iteration ``p2' <- p2 + dt (...)`` stops converging already at dt = 10 ms, 30 rad/s).
    The root taken is the one continuous with dt -> 0 (positive slope). The non-conservative
    force ``Q = tau - f(qd)`` (torque and friction) is taken at the start of the step
    (explicit), which keeps the stiff smooth-Coulomb term out of the iteration. Without Q the
    energy error stays bounded (no drift) and first order in dt. ValueError if the iteration
    fails (dt far too large) or the inputs are not finite.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> [round(v, 12) for v in step_symplectic_euler_scalar(p, 0, 0, 1.0, 0, 0, 0, 0.5)]
        [0.5, 0.0, 1.0, 0.0]
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 + dt
    if x - x != 0.0 or not dt > 0.0:
        _check_step_inputs(q1, q2, qd1, qd2, tau1, tau2, dt)
    return _guarded(k.kernels['symplectic_euler'], q1, q2, qd1, qd2, tau1, tau2, dt)


def _symplectic(k: _Constants, q1, q2, qd1, qd2, tau1, tau2, dt):
    """Plain-float kernel of :func:`step_symplectic_euler_scalar`."""
    a1, a2, a3, d_min, a2sq, gx1, gy1, gx2, gy2, b1, b2, fc1, fc2, inv_eps = k.fd
    s2 = _sin(q2)
    c2 = _cos(q2)
    h = a2 * s2
    m12 = a3 + a2 * c2
    m11 = a1 + 2.0 * a2 * c2
    inv_det = 1.0 / (d_min + a2sq * s2 * s2)
    s1 = _sin(q1)
    c1 = _cos(q1)
    g2 = gx2 * (s1 * c2 + c1 * s2) - gy2 * (c1 * c2 - s1 * s2)
    g1 = gx1 * s1 - gy1 * c1 + g2
    f1 = b1 * qd1 + fc1 * _tanh(qd1 * inv_eps)
    f2 = b2 * qd2 + fc2 * _tanh(qd2 * inv_eps)
    p1 = m11 * qd1 + m12 * qd2
    p2 = m12 * qd1 + a3 * qd2
    new_p1 = p1 + dt * (tau1 - f1 - g1)
    base2 = p2 + dt * (tau2 - f2 - g2)
    # Newton on F(P2) = P2 - base2 + dt h w1 (w1 + w2), w = M^-1 (P1, P2) linear in P2.
    new_p2 = base2 - dt * h * qd1 * (qd1 + qd2)  # explicit guess (w at the old velocity)
    c = dt * h
    dw1 = -m12 * inv_det
    dws = (m11 - m12) * inv_det  # d(w1 + w2)/dP2
    for _ in range(SYMPLECTIC_MAX_ITERATIONS):
        w1 = (a3 * new_p1 - m12 * new_p2) * inv_det
        ws = w1 + (m11 * new_p2 - m12 * new_p1) * inv_det
        slope = 1.0 + c * (dw1 * ws + w1 * dws)
        if not slope > 0.0:  # past the fold of the quadratic: no physical root for this dt
            break
        change = (new_p2 - base2 + c * w1 * ws) / slope
        new_p2 -= change
        if abs(change) <= SYMPLECTIC_TOLERANCE * (abs(new_p2) + abs(new_p1) + abs(base2)):
            break
    else:
        slope = 0.0
    if not slope > 0.0:
        raise _StepError(f'symplectic Euler: the implicit momentum update did not converge in '
                         f'{SYMPLECTIC_MAX_ITERATIONS} iterations; dt = {dt!r} s is too large')
    w1 = (a3 * new_p1 - m12 * new_p2) * inv_det
    w2 = (m11 * new_p2 - m12 * new_p1) * inv_det
    n1 = q1 + dt * w1
    n2 = q2 + dt * w2
    c2n = _cos(n2)
    m12n = a3 + a2 * c2n
    s2n = _sin(n2)
    inv_det_n = 1.0 / (d_min + a2sq * s2n * s2n)
    return (n1, n2, (a3 * new_p1 - m12n * new_p2) * inv_det_n,
            ((a1 + 2.0 * a2 * c2n) * new_p2 - m12n * new_p1) * inv_det_n)


def _check_method(method) -> None:
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f'method must be one of {METHODS} (got {method!r})')


def step(p: ArmParams, q, qd, tau, dt: float, method: str = 'rk4'):
    """Advance ``(q, qd)`` by ``dt`` seconds with torque ``tau`` held constant.

    ``method='rk4'``: classical Runge-Kutta 4 (:func:`step_scalar`); ``'symplectic_euler'``:
    symplectic Euler in canonical momenta (:func:`step_symplectic_euler_scalar`). No saturation
    or joint limits inside: compose ``tau = saturate_effort(p, tau); q, qd = step(...);
    q, qd, hit = apply_joint_limits(p, q, qd)`` (what :func:`simulate` does). Returns
    ``(q_next, qd_next)``, shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> q, qd = step(p, (0.0, 0.0), (1.0, 0.0), (0.0, 0.0), 0.5)
        >>> q.tolist(), qd.tolist()
        ([0.5, 0.0], [1.0, 0.0])
    """
    _check_method(method)
    dt = _check_dt(dt)
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    flat, arrays = _parse3(('q', 'qd', 'tau'), q, qd, tau)
    if flat is not None:
        out = _guarded(k.kernels[method], *flat, dt)
        return _array((out[0], out[1])), _array((out[2], out[3]))
    qa, va, ta = arrays
    if method == 'rk4' and qa.ndim == 2 and qa.shape[0] >= _BLOCK_MIN:
        # Overflow in a diverging step is detected below and reported; no RuntimeWarnings.
        with np.errstate(over='ignore', invalid='ignore'):
            q_next, qd_next, finite = _rk4_blocked(k, qa, va, ta, dt)
    else:
        comps = (qa[..., 0], qa[..., 1], va[..., 0], va[..., 1], ta[..., 0], ta[..., 1])
        with np.errstate(over='ignore', invalid='ignore'):
            if method == 'rk4':
                n1, n2, w1, w2 = _rk4_arrays(k, *comps, dt)
            else:
                n1, n2, w1, w2 = _symplectic_arrays(k, *comps, dt)
        q_next = _stack2(n1, n2)
        qd_next = _stack2(w1, w2)
        finite = np.isfinite(q_next).all() and np.isfinite(qd_next).all()
    if not finite:
        raise ValueError(f'the integration step diverged to non-finite values; dt = {dt!r} s is '
                         'too large for some state and torque of the batch')
    return q_next, qd_next


#: Batches of (N, 2) with N >= _BLOCK_MIN arms are stepped in blocks of _BLOCK arms with
#: preallocated work arrays: the ~35 temporaries of a block stay in the CPU cache instead of
#: streaming N-sized temporaries through memory (the operations of :func:`_rk4_arrays`, in the
#: same order, but for the sines and cosines of the stage positions, see :func:`_shift_into`).
_BLOCK = 8192
_BLOCK_MIN = 1024
#: Work arrays of :func:`_qdd_into` (their number).
_QDD_WORK = 6
#: Largest stage offset |d| (rad) for which :func:`_shift_into` replaces sin/cos of q + d.
#: Its Taylor series stop after d^5 (sin) and d^6 (cos): the first terms left out are below
#: 5e-17 for |d| <= 1/64, under half an ulp of the result.
_SMALL_SHIFT = 1.0 / 64.0


def _rk4_blocked(k: _Constants, qa, va, ta, dt):
    """:func:`_rk4_arrays` on (N, 2) arrays block by block; ``(q_next, qd_next, finite)``."""
    n = qa.shape[0]
    q_next = np.empty((n, 2))
    qd_next = np.empty((n, 2))
    size = min(n, _BLOCK)
    # the 6 input components (contiguous copies: each is read many times); the rest is the
    # work of _rk4_into
    buffers = np.empty((6 + _RK4_WORK + _QDD_WORK, size))
    finite = True
    for start in range(0, n, size):
        stop = min(start + size, n)
        work = buffers[:, :stop - start]
        rows = slice(start, stop)
        q1, q2, v1, v2, t1, t2 = work[:6]
        np.copyto(q1, qa[rows, 0])
        np.copyto(q2, qa[rows, 1])
        np.copyto(v1, va[rows, 0])
        np.copyto(v2, va[rows, 1])
        np.copyto(t1, ta[rows, 0])
        np.copyto(t2, ta[rows, 1])
        _rk4_into(k, q1, q2, v1, v2, t1, t2, dt, q_next[rows, 0], q_next[rows, 1],
                  qd_next[rows, 0], qd_next[rows, 1], work[6:])
        if finite:
            finite = bool(np.isfinite(q_next[rows]).all() and np.isfinite(qd_next[rows]).all())
    return q_next, qd_next, finite


#: Work arrays of :func:`_rk4_into` before those of :func:`_qdd_into`: slopes a_i, b_i of the
#: 4 stages; stage velocities x, y, z; sin/cos of q (4) and of a stage position (4); stage
#: offsets (2); one more.
_RK4_WORK = 8 + 6 + 4 + 4 + 2 + 1


def _rk4_into(k: _Constants, q1, q2, v1, v2, t1, t2, dt, n1, n2, w1, w2, work):
    """:func:`_rk4_arrays` written into ``n1, n2, w1, w2`` using the rows of ``work``.

    The stages evaluate the dynamics at q + d (d = dt/2 v, dt/2 x, dt y): sin and cos of those
    come from sin q, cos q by the angle-addition formula (:func:`_shift_into`) when every
    |d| of the block is at most ``_SMALL_SHIFT``, else from np.sin/np.cos of q + d as in
    :func:`_rk4_arrays`. 12 of the 16 sin/cos per arm-step are then a dozen multiply-adds
    (np.sin costs ~8 ns an element here, a multiply ~0.3 ns); the results agree with
    :func:`_rk4_arrays` to a few ulp instead of bit for bit.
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
    small = _SMALL_SHIFT
    if (d1.max() <= small and d1.min() >= -small and d2.max() <= small
            and d2.min() >= -small):  # (False for a NaN: then np.sin, which keeps it)
        _shift_into(sq1, cq1, d1, s1, c1, t, work[0])
        _shift_into(sq2, cq2, d2, s2, c2, t, work[0])
        return
    np.add(q1, d1, out=t)
    np.sin(t, out=s1)
    np.cos(t, out=c1)
    np.add(q2, d2, out=t)
    np.sin(t, out=s2)
    np.cos(t, out=c2)


def _shift_into(s, c, d, s_out, c_out, u, w) -> None:
    """``sin(q + d), cos(q + d)`` into ``s_out, c_out`` from ``s = sin q, c = cos q``, for
    ``|d| <= _SMALL_SHIFT``: ``sin(q + d) = s cos d + c sin d``, ``cos(q + d) = c cos d -
    s sin d``, with ``sin d = d - d^3/6 + d^5/120`` and ``cos d = 1 - d^2/2 + d^4/24 - d^6/720``.
    ``u, w`` are work arrays."""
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


def _qdd_into(k: _Constants, s1, c1, s2, c2, v1, v2, t1, t2, u1, u2, work) -> None:
    """:func:`_qdd_arrays` written into ``u1, u2`` from the sines and cosines of q1, q2 (not
    changed), using the rows of ``work`` (the same operations in the same order; products and
    sums of two operands commute exactly)."""
    x, y, z, det, m12, m22 = work
    mul, add, sub = np.multiply, np.add, np.subtract
    # g2 = kg2 (gx (s1 c2 + c1 s2) - gy (c1 c2 - s1 s2))            -> z
    add(mul(s1, c2, out=x), mul(c1, s2, out=y), out=x)
    mul(k.gx, x, out=x)
    sub(mul(c1, c2, out=y), mul(s1, s2, out=z), out=y)
    mul(k.gy, y, out=y)
    mul(k.kg2, sub(x, y, out=x), out=z)
    # r1 = t1 + h v2 (2 v1 + v2) - kg1 (gx s1 - gy c1) - g2 - f1   -> u1 (h = a2 s2)
    mul(mul(mul(k.a2, s2, out=x), v2, out=x), add(mul(2.0, v1, out=y), v2, out=y), out=x)
    add(t1, x, out=u1)
    sub(mul(k.gx, s1, out=x), mul(k.gy, c1, out=y), out=x)
    sub(u1, mul(k.kg1, x, out=x), out=u1)
    sub(u1, z, out=u1)
    sub(u1, _friction_into(k.b1, k.fc1, k.inv_eps, v1, x, y), out=u1)
    # r2 = t2 - h v1 v1 - g2 - f2                                    -> u2
    mul(mul(mul(k.a2, s2, out=x), v1, out=x), v1, out=x)
    sub(t2, x, out=u2)
    sub(u2, z, out=u2)
    sub(u2, _friction_into(k.b2, k.fc2, k.inv_eps, v2, x, y), out=u2)
    # det = d_min + a2sq s2 s2
    add(k.d_min, mul(mul(k.a2sq, s2, out=x), s2, out=x), out=det)
    # m12 = a3 + a2 c2; m22 = a1 + 2 a2 c2
    mul(k.a2, c2, out=m22)
    add(k.a3, m22, out=m12)
    add(k.a1, mul(2.0, m22, out=m22), out=m22)
    # qdd1 = (a3 r1 - m12 r2) / det, qdd2 = ((a1 + 2 a2 c2) r2 - m12 r1) / det
    sub(mul(k.a3, u1, out=x), mul(m12, u2, out=y), out=x)
    sub(mul(m22, u2, out=y), mul(m12, u1, out=z), out=y)
    np.divide(x, det, out=u1)
    np.divide(y, det, out=u2)


def _friction_into(b: float, fc: float, inv_eps: float, v, out, work):
    """``b v (+ fc tanh(v inv_eps))`` into ``out`` (as :func:`_friction_arrays`)."""
    np.multiply(b, v, out=out)
    if fc != 0.0:
        np.multiply(fc, np.tanh(np.multiply(v, inv_eps, out=work), out=work), out=work)
        np.add(out, work, out=out)
    return out


def _rk4_arrays(k: _Constants, q1, q2, v1, v2, t1, t2, dt):
    f = _qdd_arrays
    h2 = 0.5 * dt
    a1, b1 = f(k, q1, q2, v1, v2, t1, t2)
    x1 = v1 + h2 * a1
    x2 = v2 + h2 * b1
    a2, b2 = f(k, q1 + h2 * v1, q2 + h2 * v2, x1, x2, t1, t2)
    y1 = v1 + h2 * a2
    y2 = v2 + h2 * b2
    a3, b3 = f(k, q1 + h2 * x1, q2 + h2 * x2, y1, y2, t1, t2)
    z1 = v1 + dt * a3
    z2 = v2 + dt * b3
    a4, b4 = f(k, q1 + dt * y1, q2 + dt * y2, z1, z2, t1, t2)
    s = dt / 6.0
    return (q1 + s * (v1 + 2.0 * (x1 + y1) + z1),
            q2 + s * (v2 + 2.0 * (x2 + y2) + z2),
            v1 + s * (a1 + 2.0 * (a2 + a3) + a4),
            v2 + s * (b1 + 2.0 * (b2 + b3) + b4))


def _symplectic_arrays(k: _Constants, q1, q2, v1, v2, t1, t2, dt):
    """Vectorised :func:`step_symplectic_euler_scalar` (iterates until every entry converged)."""
    s1 = np.sin(q1)
    c1 = np.cos(q1)
    s2 = np.sin(q2)
    c2 = np.cos(q2)
    s12 = s1 * c2 + c1 * s2
    c12 = c1 * c2 - s1 * s2
    h = k.a2 * s2
    m12 = k.a3 + k.a2 * c2
    m11 = k.a1 + 2.0 * k.a2 * c2
    inv_det = 1.0 / (k.d_min + k.a2sq * s2 * s2)
    g2 = k.kg2 * (k.gx * s12 - k.gy * c12)
    g1 = k.kg1 * (k.gx * s1 - k.gy * c1) + g2
    f1, f2 = _friction_arrays(k, v1, v2)
    p1 = m11 * v1 + m12 * v2
    p2 = m12 * v1 + k.a3 * v2
    new_p1 = p1 + dt * (t1 - f1 - g1)
    base2 = p2 + dt * (t2 - f2 - g2)
    new_p2 = base2 - dt * h * v1 * (v1 + v2)
    c = dt * h
    dw1 = -m12 * inv_det
    dws = (m11 - m12) * inv_det
    scale = np.abs(new_p1) + np.abs(base2)
    for _ in range(SYMPLECTIC_MAX_ITERATIONS):
        w1 = (k.a3 * new_p1 - m12 * new_p2) * inv_det
        ws = w1 + (m11 * new_p2 - m12 * new_p1) * inv_det
        slope = 1.0 + c * (dw1 * ws + w1 * dws)
        if not (slope > 0.0).all():
            break
        change = (new_p2 - base2 + c * w1 * ws) / slope
        new_p2 = new_p2 - change
        if (np.abs(change) <= SYMPLECTIC_TOLERANCE * (np.abs(new_p2) + scale)).all():
            break
    else:
        slope = np.zeros(1)
    if not (slope > 0.0).all():
        raise _StepError(f'symplectic Euler: the implicit momentum update did not converge in '
                         f'{SYMPLECTIC_MAX_ITERATIONS} iterations; dt = {dt!r} s is too large')
    w1 = (k.a3 * new_p1 - m12 * new_p2) * inv_det
    w2 = (m11 * new_p2 - m12 * new_p1) * inv_det
    n1 = q1 + dt * w1
    n2 = q2 + dt * w2
    c2n = np.cos(n2)
    m12n = k.a3 + k.a2 * c2n
    s2n = np.sin(n2)
    inv_det_n = 1.0 / (k.d_min + k.a2sq * s2n * s2n)
    return (n1, n2, (k.a3 * new_p1 - m12n * new_p2) * inv_det_n,
            ((k.a1 + 2.0 * k.a2 * c2n) * new_p2 - m12n * new_p1) * inv_det_n)


def physics_step_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                        tau1: float, tau2: float, dt: float, method: str = 'rk4',
                        saturate: bool = True, limits: bool = True):
    """One simulator physics step on plain floats: saturate, integrate, hard stops.

    ``tau <- saturate_effort(tau)`` (if ``saturate``), ``(q, qd) <- step(q, qd, tau, dt,
    method)``, ``(q, qd, at) <- apply_joint_limits(q, qd)`` (if ``limits``). Returns
    ``(q1, q2, qd1, qd2, at_limit1, at_limit2)``. This is the step :func:`simulate` repeats for
    one configuration, so a node built on it reproduces :func:`simulate` exactly.

    Resting contact: a joint on its stop whose free acceleration pushes it outward (and whose
    speed is below one step of that acceleration) is locked for the step, ``qd_i = 0``, and the
    other joint moves with its own row, ``M_jj qdd_j = tau_j - g_j - f_j(qd_j)`` (the Coriolis
    terms of that row vanish with ``qd_i = 0``), integrated with the same method. A free step
    followed by an impact would instead hand the other joint a phantom velocity every step.
    The batch path of :func:`simulate` (``step`` then :func:`apply_joint_limits`) models
    impacts only.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0), q1_max=0.1)
        >>> q1, q2, qd1, qd2, at1, at2 = physics_step_scalar(p, 0, 0, 1.0, 0, 0, 0, 0.5)
        >>> (q1, q2, qd1, round(qd2, 6), at1, at2)  # link 1 stops, link 2 swings on
        (0.1, 0.0, 0.0, 2.875, True, False)
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p or k.singular is not None:
        k = _invertible(p)
    try:
        kernel = k.kernels[method]
    except (KeyError, TypeError):
        _check_method(method)
        raise
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 + dt
    if x - x != 0.0 or not dt > 0.0:
        _check_step_inputs(q1, q2, qd1, qd2, tau1, tau2, dt)
    if saturate:
        m1, m2 = k.tau1_max, k.tau2_max
        tau1 = m1 if tau1 > m1 else (-m1 if tau1 < -m1 else tau1)
        tau2 = m2 if tau2 > m2 else (-m2 if tau2 < -m2 else tau2)
    if limits:
        lock1, lock2 = _resting_on_stops(k, q1, q2, qd1, qd2, tau1, tau2, dt)
        if lock1 and lock2:
            return q1, q2, 0.0, 0.0, True, True
        if lock1 or lock2:
            q1, q2, qd1, qd2 = _locked_step(k, lock1, q1, q2, qd1, qd2, tau1, tau2, dt, method)
            return _stops_scalar(k, q1, q2, qd1, qd2)
    q1, q2, qd1, qd2 = _guarded(kernel, q1, q2, qd1, qd2, tau1, tau2, dt)
    if not limits:
        return q1, q2, qd1, qd2, False, False
    return _stops_scalar(k, q1, q2, qd1, qd2)


def _reduced_acceleration(k: _Constants, joint: int, q1, q2, v, tau) -> float:
    """qdd of the free ``joint`` while the other one is locked at rest on its stop (rad/s^2).

    With qd_other = 0 the Coriolis terms of the free joint's row vanish (``(C qd)_2 = h qd1^2``,
    ``(C qd)_1 = -h (2 qd1 + qd2) qd2``), so its row of ``M qdd + C qd + g + f = tau`` with
    ``qdd_other = 0`` reads ``M_jj qdd_j = tau_j - g_j - f_j(qd_j)``.
    """
    g1, g2 = _gravity_scalar(k, q1, q2)
    if joint == 2:
        friction = k.b2 * v + (k.fc2 * math.tanh(v * k.inv_eps) if k.fc2 else 0.0)
        return (tau - g2 - friction) / k.a3
    friction = k.b1 * v + (k.fc1 * math.tanh(v * k.inv_eps) if k.fc1 else 0.0)
    return (tau - g1 - friction) / _mass_scalar(k, q2)[0]


def _resting_on_stops(k: _Constants, q1, q2, v1, v2, tau1, tau2, dt) -> tuple[bool, bool]:
    """Which joints rest on a stop (at the limit, pushed outward): they stay locked this step.

    Without this a joint pressed on its stop would get an outward velocity from every free step
    and have it taken away by the impact, which hands (M12/M_jj) of it to the other joint each
    step: a phantom velocity the position does not have (reliability BUG-5). "At rest" allows
    a residual speed below one step of the outward acceleration (``|qd_i| <= dt |qdd_i|``), the
    chatter two joints pressed on their stops would otherwise trade; zeroing it only removes
    energy.
    """
    lo1, hi1, lo2, hi2 = k.limits
    d1 = -1.0 if q1 == lo1 else 1.0 if q1 == hi1 else 0.0
    d2 = -1.0 if q2 == lo2 else 1.0 if q2 == hi2 else 0.0
    if d1 == 0.0 and d2 == 0.0:
        return False, False
    a1, a2 = k.qdd(q1, q2, v1, v2, tau1, tau2)
    lock1 = d1 * a1 > 0.0 and abs(v1) <= dt * abs(a1)
    lock2 = d2 * a2 > 0.0 and abs(v2) <= dt * abs(a2)
    # one locked joint changes the other's acceleration: re-check the other on its own stop
    if lock1 and not lock2 and d2 != 0.0:
        r2 = _reduced_acceleration(k, 2, q1, q2, v2, tau2)
        lock2 = d2 * r2 > 0.0 and abs(v2) <= dt * abs(r2)
    elif lock2 and not lock1 and d1 != 0.0:
        r1 = _reduced_acceleration(k, 1, q1, q2, v1, tau1)
        lock1 = d1 * r1 > 0.0 and abs(v1) <= dt * abs(r1)
    return lock1, lock2


def _locked_step(k: _Constants, lock1: bool, q1, q2, v1, v2, tau1, tau2, dt, method):
    """One step of the free joint with the other locked at rest (RK4, or symplectic Euler)."""
    joint = 2 if lock1 else 1
    q, v, tau = (q2, v2, tau2) if lock1 else (q1, v1, tau1)

    def acc(qj, vj):
        return _reduced_acceleration(k, joint, q1 if lock1 else qj, qj if lock1 else q2, vj,
                                     tau)

    if method == 'rk4':
        a1 = acc(q, v)
        a2 = acc(q + 0.5 * dt * v, v + 0.5 * dt * a1)
        a3 = acc(q + 0.5 * dt * (v + 0.5 * dt * a1), v + 0.5 * dt * a2)
        a4 = acc(q + dt * (v + 0.5 * dt * a2), v + dt * a3)
        q_new = q + dt * (v + dt / 6.0 * (a1 + a2 + a3))
        v_new = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    else:
        v_new = v + dt * acc(q, v)
        q_new = q + dt * v_new
    if not math.isfinite(q_new + v_new):
        raise ValueError(f'the state diverged in a step of dt = {dt!r} s on a stop')
    return (q1, q_new, 0.0, v_new) if lock1 else (q_new, q2, v_new, 0.0)


TorqueInput = Callable[[float, np.ndarray, np.ndarray], object]


def simulate(p: ArmParams, q0, qd0, tau, dt: float, n_steps: int, method: str = 'rk4',
             saturate: bool = True, limits: bool = True):
    """Reference trajectory: ``n_steps`` physics steps of ``dt`` from ``(q0, qd0)``.

    Each step is ``saturate_effort`` (if ``saturate``), :func:`step` with ``method``, then
    ``apply_joint_limits`` (if ``limits``); one configuration runs
    :func:`physics_step_scalar` (exactly the dynamics node's physics step, which also keeps a
    joint resting on its stop locked), a batch the vectorised composition (impacts only).
    ``tau`` is a constant torque (shape ``(2,)`` or broadcastable to the batch) or a callable
    ``tau(t, q, qd)`` evaluated at the start of every step (``t = i dt``). Returns
    ``(q_traj, qd_traj)`` of shape ``(n_steps + 1, 2)`` (or ``(n_steps + 1, ..., 2)`` for a
    batch ``q0``), row 0 being the initial state as given.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> q, qd = simulate(p, (0.0, 0.0), (1.0, 0.0), (0.0, 0.0), 0.25, 2)
        >>> q[:, 0].tolist(), qd[-1].tolist()
        ([0.0, 0.25, 0.5], [1.0, 0.0])
    """
    _check_method(method)
    dt = _check_dt(dt)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
        raise ValueError(f'n_steps must be an integer >= 0 (got {n_steps!r})')
    n_steps = int(n_steps)
    _invertible(p)
    torque_fn = tau if callable(tau) else None
    flat, arrays = (_parse2(('q0', 'qd0'), q0, qd0) if torque_fn is not None
                    else _parse3(('q0', 'qd0', 'tau'), q0, qd0, tau))
    if flat is not None:
        return _simulate_scalar(p, flat, torque_fn, dt, n_steps, method, saturate, limits)
    q, qd = arrays[0], arrays[1]
    tau_const = arrays[2] if torque_fn is None else None
    q_traj = np.empty((n_steps + 1,) + q.shape)
    qd_traj = np.empty((n_steps + 1,) + q.shape)
    q_traj[0] = q
    qd_traj[0] = qd
    for i in range(n_steps):
        if torque_fn is not None:
            torque = _batch(torque_fn(i * dt, q.copy(), qd.copy()), 'tau(t, q, qd)')
        else:
            torque = tau_const
        if saturate:
            torque = saturate_effort(p, torque)
        q, qd = step(p, q, qd, torque, dt, method)
        if limits:
            q, qd, _ = apply_joint_limits(p, q, qd)
        q_traj[i + 1] = q
        qd_traj[i + 1] = qd
    return q_traj, qd_traj


def _simulate_scalar(p, state, torque_fn, dt, n_steps, method, saturate, limits):
    q1, q2, v1, v2 = state[:4]
    if torque_fn is None:
        t1, t2 = state[4], state[5]
    traj = np.empty((n_steps + 1, 4))
    traj[0] = (q1, q2, v1, v2)
    for i in range(n_steps):
        if torque_fn is not None:
            torque = torque_fn(i * dt, _array((q1, q2)), _array((v1, v2)))
            t1, t2 = _parse(('tau(t, q, qd)',), torque)[0] or _single_torque_error(torque)
        q1, q2, v1, v2, _, _ = physics_step_scalar(p, q1, q2, v1, v2, t1, t2, dt, method,
                                                   saturate, limits)
        traj[i + 1] = (q1, q2, v1, v2)
    return traj[:, :2].copy(), traj[:, 2:].copy()


def _single_torque_error(torque):
    raise ValueError(f'tau(t, q, qd) must return one torque pair of shape (2,) for a single '
                     f'configuration (got {np.shape(torque)})')
