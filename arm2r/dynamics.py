"""Rigid-body dynamics of the planar 2R arm (numpy only, no ROS).

Derived from the Lagrangian ``L = K - V`` in RELATIVE joint angles (docs/derivation.md):

    M(q) qdd + C(q, qd) qd + g(q) + f(qd) = tau

with ``a1 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2)``, ``a2 = m2 l1 r2``, ``a3 = I2 + m2 r2^2``:

    M = [[a1 + 2 a2 c2, a3 + a2 c2], [a3 + a2 c2, a3]]
    C = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]],  h = a2 s2   (Christoffel form)
    g = dV/dq,  V = -m1 gvec . p_c1 - m2 gvec . p_c2   (any gravity vector gvec)
    f = b qd + fc tanh(qd / coulomb_eps)              (viscous + smooth Coulomb, :class:`Friction`)

``r_i`` is the distance of link i's centre of mass from its proximal joint, ``I_i`` its inertia
about that centre (:class:`arm2r.model.ArmParams`). Angles rad, rates rad/s, torques N m,
energies J. ``c2 = cos q2``, ``s2 = sin q2``, ``c12 = cos(q1 + q2)``, ``s12 = sin(q1 + q2)``.

Each term is written once, as a function of the sines and cosines over an array namespace
(``FLOATS``: ``math`` on plain floats; ``ARRAYS``: numpy on arrays), modern_robotics style:
forward and inverse dynamics, the energies and the integrators are composed of them. One RK4
(:func:`_rk4`) and one symplectic Euler serve one configuration and a batch; one stop model
(impacts and resting contact, :func:`_physics_step`) serves :func:`physics_step_scalar` (the
simulator's step) and :func:`simulate`. The constants are derived once per ArmParams
(``p.derived(Terms)``). The fast paths that pay are in :mod:`arm2r.dynamics_fast`.

Every public function takes one configuration (pairs of shape ``(2,)``) or a batch
(``(..., 2)``, broadcast against each other) and returns the matching leading shape; the
``*_scalar`` functions take and return plain floats. Inputs are parsed once by
:mod:`arm2r.inputs`: strings, bools, NaN, infinities, integers beyond the float range, wrong
shapes, dt <= 0 and unknown methods raise ``ValueError`` naming the argument.

ArmParams refuses parameters whose mass matrix is singular somewhere, so M is always
invertible here. Angles whose sum overflows are fine (c12, s12 come from the addition
theorem); a result too large for a float (from velocities near 1e200, say) comes back as inf,
as in numpy and without warnings, and the integrators raise ValueError rather than return
such a state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np

from arm2r import dynamics_fast as fast
from arm2r.inputs import as_batch, as_batches, as_count, as_number, as_pair, finite_pairs3
from arm2r.model import ArmParams

__all__ = [
    'ARRAYS', 'FLOATS', 'METHODS', 'Friction', 'Terms', 'apply_joint_limits', 'coriolis_matrix',
    'forward_dynamics', 'forward_dynamics_scalar', 'friction_torque', 'gravity_vector',
    'gravity_vector_scalar', 'inverse_dynamics', 'kinetic_energy', 'mass_matrix',
    'mass_matrix_scalar', 'physics_step_scalar', 'potential_energy', 'qdd_reference',
    'saturate_effort', 'saturate_effort_scalar', 'simulate', 'step', 'step_scalar',
    'step_symplectic_euler_scalar', 'total_energy',
]

#: Integration methods of :func:`step`.
METHODS = ('rk4', 'symplectic_euler')

#: Newton tolerance of the implicit momentum update of symplectic Euler (relative to |p|).
SYMPLECTIC_TOLERANCE = 1e-14
SYMPLECTIC_MAX_ITERATIONS = 50


def _where_floats(condition, a, b):
    return a if condition else b


def _clip_floats(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def _where_array_tuples(condition, a, b):
    return tuple(np.where(condition, x, y) for x, y in zip(a, b, strict=True))


#: The array namespaces the terms are written over: plain floats and numpy arrays.
FLOATS = SimpleNamespace(sin=math.sin, cos=math.cos, tanh=math.tanh, abs=abs, any=bool,
                          all=bool, not_=lambda x: not x, where=_where_floats, clip=_clip_floats,
                          where_all=_where_floats)
ARRAYS = SimpleNamespace(sin=np.sin, cos=np.cos, tanh=np.tanh, abs=np.abs, any=np.any,
                          all=np.all, not_=np.logical_not, where=np.where, clip=np.clip,
                          where_all=_where_array_tuples)


# --------------------------------------------------------------------------- the arm's terms

class Friction:
    """Joint friction ``f_i = b_i qd_i + fc_i tanh(qd_i / coulomb_eps)`` (N m), opposing motion.

    Viscous ``b_i`` (N m s/rad) plus a smooth Coulomb term: ``+-fc_i`` (N m) once
    ``|qd_i| >> coulomb_eps`` (rad/s), zero at rest, so the ODE stays non-stiff enough for
    fixed steps (a true sign() would not).

    Example:
        >>> Friction(0.1, 0.2, 0.5, 0.0, 1e-3).torque(FLOATS, 2.0, -1.0)
        (0.7, -0.2)
    """

    __slots__ = ('b1', 'b2', 'fc1', 'fc2', 'inv_eps')

    def __init__(self, b1: float, b2: float, fc1: float, fc2: float,
                 coulomb_eps: float) -> None:
        self.b1, self.b2, self.fc1, self.fc2 = b1, b2, fc1, fc2
        self.inv_eps = 1.0 / coulomb_eps

    @classmethod
    def of(cls, p: ArmParams) -> Friction:
        """The friction model of ``p`` (its b, fc and coulomb_eps)."""
        return cls(p.b1, p.b2, p.fc1, p.fc2, p.coulomb_eps)

    def torque(self, xp, v1, v2):
        """``(f1, f2)`` at joint rates ``v1, v2`` (rad/s) in the namespace ``xp``."""
        f1 = self.b1 * v1
        f2 = self.b2 * v2
        if self.fc1 != 0.0:
            f1 = f1 + self.fc1 * xp.tanh(v1 * self.inv_eps)
        if self.fc2 != 0.0:
            f2 = f2 + self.fc2 * xp.tanh(v2 * self.inv_eps)
        return f1, f2


class Terms:
    """The constants of the terms, derived once per ArmParams (``p.derived(Terms)``)."""

    __slots__ = ('a1', 'a2', 'a3', 'd_min', 'a2sq', 'kg1', 'kg2', 'gx', 'gy', 'gx1', 'gy1', 'gx2',
                 'gy2', 'friction',
                 'tau1_max', 'tau2_max', 'limits', 'qdd')

    def __init__(self, p: ArmParams) -> None:
        m1, m2, l1, r1, r2 = p.m1, p.m2, p.l1, p.r1, p.r2
        self.a1 = p.I1 + p.I2 + m1 * r1 * r1 + m2 * (l1 * l1 + r2 * r2)
        self.a2 = m2 * l1 * r2
        self.a3 = p.I2 + m2 * r2 * r2
        # det M = (I1 + m1 r1^2 + m2 l1^2) a3 - a2^2 c2^2 = d_min + a2^2 s2^2, with d_min (det M
        # at q2 = 0, pi) formed without cancellation: the sum of two non-negative terms,
        # accurate even for nearly singular parameters.
        self.d_min = (p.I1 + m1 * r1 * r1) * self.a3 + m2 * l1 * l1 * p.I2
        self.a2sq = self.a2 * self.a2
        # static moments: m1 r1 + m2 l1 about joint 1 (link 1 + elbow), m2 r2 of link 2
        self.kg1 = m1 * r1 + m2 * l1
        self.kg2 = m2 * r2
        self.gx, self.gy = p.gravity
        self.gx1, self.gy1 = self.kg1 * self.gx, self.kg1 * self.gy
        self.gx2, self.gy2 = self.kg2 * self.gx, self.kg2 * self.gy
        self.friction = Friction.of(p)
        self.tau1_max, self.tau2_max = p.tau1_max, p.tau2_max
        self.limits = (p.q1_min, p.q1_max, p.q2_min, p.q2_max)
        self.qdd = fast.qdd_kernel(self)


def _terms(p: ArmParams) -> Terms:
    if type(p) is not ArmParams and not isinstance(p, ArmParams):
        raise TypeError(f'p must be an arm2r.model.ArmParams (got {type(p).__name__})')
    return p.derived(Terms)


def _mass_terms(k: Terms, c2):
    """``(M11, M12, M22)`` of :func:`mass_matrix` from ``c2 = cos q2`` (M21 = M12)."""
    a2c = k.a2 * c2
    return k.a1 + 2.0 * a2c, k.a3 + a2c, k.a3


def _coriolis_terms(k: Terms, s2, v1, v2):
    """``(C11, C12, C21)`` of :func:`coriolis_matrix` (C22 = 0) from ``s2 = sin q2``."""
    h = k.a2 * s2
    return -h * v2, -h * (v1 + v2), h * v1


def _coriolis_forces(k: Terms, s2, v1, v2):
    """``C(q, qd) qd`` (N m) from the terms of :func:`_coriolis_terms`."""
    c11, c12, c21 = _coriolis_terms(k, s2, v1, v2)
    return c11 * v1 + c12 * v2, c21 * v1


def _gravity_terms(k: Terms, s1, c1, s2, c2):
    """``(g1, g2)`` of :func:`gravity_vector`; s12, c12 by the addition theorem; ``gx1 = (m1 r1
    + m2 l1) gx``, ``gx2 = m2 r2 gx`` (and the same for gy) are the static moments' weights."""
    g2 = k.gx2 * (s1 * c2 + c1 * s2) - k.gy2 * (c1 * c2 - s1 * s2)
    return k.gx1 * s1 - k.gy1 * c1 + g2, g2


def _det_mass(k: Terms, s2):
    """``det M(q) = d_min + a2^2 s2^2 > 0`` (kg^2 m^4)."""
    return k.d_min + k.a2sq * s2 * s2


def _solve_mass(k: Terms, s2, c2, r1, r2):
    """``M(q)^-1 (r1, r2)`` in closed form."""
    m11, m12, m22 = _mass_terms(k, c2)
    det = _det_mass(k, s2)
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


def _qdd_from_trig(k: Terms, xp, s1, c1, s2, c2, v1, v2, t1, t2):
    """Forward dynamics ``qdd = M^-1 (tau - C qd - g - f)`` from the sines and cosines of q."""
    n1, n2 = _coriolis_forces(k, s2, v1, v2)
    g1, g2 = _gravity_terms(k, s1, c1, s2, c2)
    f1, f2 = k.friction.torque(xp, v1, v2)
    return _solve_mass(k, s2, c2, t1 - n1 - g1 - f1, t2 - n2 - g2 - f2)


def qdd_reference(k: Terms, xp, q1, q2, v1, v2, t1, t2):
    """Forward dynamics qdd = M(q)^-1 (tau - C(q, qd) qd - g(q) - f(qd)) in the array
    namespace ``xp`` (:data:`FLOATS` or :data:`ARRAYS`): the reference form every fast path
    (``arm2r.dynamics_fast``) is pinned to and the one :func:`_rk4` calls. Relative angles
    (rad), rad/s, N m in; rad/s^2 out."""
    return _qdd_from_trig(k, xp, xp.sin(q1), xp.cos(q1), xp.sin(q2), xp.cos(q2), v1, v2, t1,
                          t2)


def _reduced_qdd(k: Terms, xp, joint: int, q1, q2, v, tau):
    """qdd of the free ``joint`` while the other one is locked at rest on its stop (rad/s^2).

    With qd_other = 0 the Coriolis terms of the free joint's row vanish (``(C qd)_2 = h qd1^2``,
    ``(C qd)_1 = -h (2 qd1 + qd2) qd2``), so its row of ``M qdd + C qd + g + f = tau`` with
    ``qdd_other = 0`` reads ``M_jj qdd_j = tau_j - g_j - f_j(qd_j)``.
    """
    s1, c1, s2, c2 = xp.sin(q1), xp.cos(q1), xp.sin(q2), xp.cos(q2)
    g1, g2 = _gravity_terms(k, s1, c1, s2, c2)
    m11, _, m22 = _mass_terms(k, c2)
    if joint == 2:
        return (tau - g2 - k.friction.torque(xp, 0.0, v)[1]) / m22
    return (tau - g1 - k.friction.torque(xp, v, 0.0)[0]) / m11


# --------------------------------------------------------------------------- input parsing

def _pairs(names: tuple[str, ...], values: tuple) -> list[float] | None:
    """Flat plain floats if every value is one pair, else None (the caller's batch path)."""
    flat: list[float] = []
    for name, value in zip(names, values, strict=True):
        pair = as_pair(name, value)
        if pair is None:
            return None
        flat += pair
    return flat


def _components(names: tuple[str, ...], values: tuple):
    """The broadcast (..., 2) arrays of ``values`` split into their (...) components."""
    arrays = as_batches(names, values)
    out = []
    for a in arrays:
        out += (a[..., 0], a[..., 1])
    return arrays[0].shape, out


def _stack2(a, b, shape) -> np.ndarray:
    out = np.empty(shape)
    out[..., 0] = a
    out[..., 1] = b
    return out


def _matrix(m11, m12, m21, m22, shape) -> np.ndarray:
    out = np.empty(shape[:-1] + (2, 2))
    out[..., 0, 0] = m11
    out[..., 0, 1] = m12
    out[..., 1, 0] = m21
    out[..., 1, 1] = m22
    return out


def _check_dt(dt) -> float:
    dt = as_number('dt', dt, finite=False) if type(dt) is not float else dt
    if not (dt > 0.0 and dt - dt == 0.0):
        raise ValueError(f'dt must be finite and > 0 s (got {dt!r})')
    return dt


def _check_method(method) -> None:
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f'method must be one of {METHODS} (got {method!r})')


_FLOAT = float
#: Stands for "not all plain floats" in the hot paths' one-expression check (x - x is NaN).
_NOT_FLOATS = math.nan
#: The result of a step whose stage math overflowed (math.sin(inf) raises).
_DIVERGED = (math.inf,) * 4
_STEP_NAMES = ('q1', 'q2', 'qd1', 'qd2', 'tau1', 'tau2')


def _step_floats(q1, q2, qd1, qd2, tau1, tau2, dt) -> tuple[float, ...]:
    """The plain-float arguments of the ``*_scalar`` steps, parsed (as_number each)."""
    values = tuple(as_number(name, value) for name, value in
                   zip(_STEP_NAMES, (q1, q2, qd1, qd2, tau1, tau2), strict=True))
    return (*values, _check_dt(dt))


def _all_floats(*values) -> bool:
    for v in values:
        if type(v) is not float:
            return False
    x = sum(values)
    return x - x == 0.0


# --------------------------------------------------------------------------- the model terms

def mass_matrix(p: ArmParams, q):
    """Joint-space inertia ``M(q)`` (kg m^2), symmetric positive definite.

    ``M11 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2 + 2 l1 r2 c2)``,
    ``M12 = M21 = I2 + m2 (r2^2 + l1 r2 c2)``, ``M22 = I2 + m2 r2^2`` (depends on q2 only).
    Relative angles (rad). Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)  # uniform rods
        >>> mass_matrix(p, (0.0, math.pi / 2)).round(6).tolist()
        [[1.304, 0.170667], [0.170667, 0.170667]]
    """
    k = _terms(p)
    flat = _pairs(('q',), (q,))
    if flat is not None:
        m11, m12, m22 = _mass_terms(k, math.cos(flat[1]))
        return np.array(((m11, m12), (m12, m22)))
    shape, (_, q2) = _components(('q',), (q,))
    m11, m12, m22 = _mass_terms(k, np.cos(q2))
    return _matrix(m11, m12, m12, m22, shape)


def mass_matrix_scalar(p: ArmParams, q2: float) -> tuple[float, float, float]:
    """``(M11, M12, M22)`` of :func:`mass_matrix` (kg m^2) on a plain float ``q2`` (rad).

    Example:
        >>> [round(m, 6) for m in mass_matrix_scalar(ArmParams(), math.pi / 2)]
        [1.304, 0.170667, 0.170667]
    """
    return _mass_terms(_terms(p), math.cos(q2 if type(q2) is float else as_number('q2', q2)))


def coriolis_matrix(p: ArmParams, q, qd):
    """Coriolis/centrifugal matrix ``C(q, qd)`` (kg m^2/s), Christoffel form.

    ``h = m2 l1 r2 sin q2``; ``C = [[-h qd2, -h (qd1 + qd2)], [h qd1, 0]]``, so that
    ``C qd = [-h (2 qd1 qd2 + qd2^2), h qd1^2]`` and ``dM/dt - 2 C`` is skew-symmetric.
    Relative angles (rad), rates (rad/s). Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> coriolis_matrix(p, (0.0, math.pi / 2), (1.0, 0.0)).round(12).tolist()
        [[-0.0, -0.32], [0.32, 0.0]]
    """
    k = _terms(p)
    flat = _pairs(('q', 'qd'), (q, qd))
    if flat is not None:
        c11, c12, c21 = _coriolis_terms(k, math.sin(flat[1]), flat[2], flat[3])
        return np.array(((c11, c12), (c21, 0.0)))
    shape, (_, q2, v1, v2) = _components(('q', 'qd'), (q, qd))
    with np.errstate(over='ignore', invalid='ignore'):
        c11, c12, c21 = _coriolis_terms(k, np.sin(q2), v1, v2)
        return _matrix(c11, c12, c21, 0.0, shape)


def gravity_vector(p: ArmParams, q):
    """Gravity torques ``g(q) = dV/dq`` (N m) for the gravity vector ``(gx, gy) = p.gravity``.

    ``g2 = m2 r2 (gx s12 - gy c12)``, ``g1 = (m1 r1 + m2 l1)(gx s1 - gy c1) + g2``; with the
    default ``(0, -9.81)``: ``g1 = 9.81 ((m1 r1 + m2 l1) c1 + m2 r2 c12)``. Holding the arm
    still takes ``tau = g(q)``. Relative angles (rad). Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> gravity_vector(p, (0.0, 0.0)).round(6).tolist()
        [15.8922, 3.1392]
    """
    k = _terms(p)
    flat = _pairs(('q',), (q,))
    if flat is not None:
        return np.array(_gravity_floats(k, flat[0], flat[1]))
    shape, (q1, q2) = _components(('q',), (q,))
    g1, g2 = _gravity_terms(k, np.sin(q1), np.cos(q1), np.sin(q2), np.cos(q2))
    return _stack2(g1, g2, shape)


def _gravity_floats(k: Terms, q1: float, q2: float) -> tuple[float, float]:
    sin, cos = math.sin, math.cos
    return _gravity_terms(k, sin(q1), cos(q1), sin(q2), cos(q2))


def gravity_vector_scalar(p: ArmParams, q1: float, q2: float) -> tuple[float, float]:
    """``(g1, g2)`` of :func:`gravity_vector` (N m) on plain floats ``q1, q2`` (rad).

    Example:
        >>> [round(g, 6) for g in gravity_vector_scalar(ArmParams(), 0.0, 0.0)]
        [15.8922, 3.1392]
    """
    if not _all_floats(q1, q2):
        q1, q2 = as_number('q1', q1), as_number('q2', q2)
    return _gravity_floats(_terms(p), q1, q2)


def friction_torque(p: ArmParams, qd):
    """Joint friction ``f_i = b_i qd_i + fc_i tanh(qd_i / coulomb_eps)`` (N m) of
    :class:`Friction`, opposing motion. Rates rad/s. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(b1=0.1, b2=0.2, fc1=0.5, fc2=0.0)
        >>> friction_torque(p, (2.0, -1.0)).round(12).tolist()
        [0.7, -0.2]
    """
    k = _terms(p)
    flat = _pairs(('qd',), (qd,))
    if flat is not None:
        return np.array(k.friction.torque(FLOATS, flat[0], flat[1]))
    shape, (v1, v2) = _components(('qd',), (qd,))
    with np.errstate(over='ignore', invalid='ignore'):
        f1, f2 = k.friction.torque(ARRAYS, v1, v2)
        return _stack2(f1, f2, shape)


def forward_dynamics_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                            tau1: float, tau2: float) -> tuple[float, float]:
    """:func:`forward_dynamics` on plain floats: ``(qdd1, qdd2)`` in rad/s^2.

    Relative angles (rad), rates (rad/s), torques (N m). Non-finite or non-numeric inputs
    raise ValueError naming the argument.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> forward_dynamics_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        (0.0, 0.0)
    """
    k = p.derived(Terms) if type(p) is ArmParams else _terms(p)
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 if _FLOAT is type(q1) is type(q2) is type(qd1) is type(
        qd2) is type(tau1) is type(tau2) else _NOT_FLOATS
    if x - x != 0.0:
        q1, q2, qd1, qd2, tau1, tau2 = _step_floats(q1, q2, qd1, qd2, tau1, tau2, 1.0)[:6]
    return k.qdd(q1, q2, qd1, qd2, tau1, tau2)


def forward_dynamics(p: ArmParams, q, qd, tau):
    """Joint accelerations ``qdd = M^-1 (tau - C qd - g - f)`` (rad/s^2).

    ``tau`` (N m) is the applied joint torque (not saturated here); ``f`` is
    :func:`friction_torque`. M is inverted in closed form, ``det M = (I1 + m1 r1^2 + m2 l1^2)
    (I2 + m2 r2^2) - (m2 l1 r2 c2)^2 > 0``. Relative angles (rad), rates (rad/s). Shape
    ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> tau = gravity_vector(p, (0.3, 0.5))  # holding torque
        >>> bool(abs(forward_dynamics(p, (0.3, 0.5), (0.0, 0.0), tau)).max() < 1e-12)
        True
    """
    k = p.derived(Terms) if p.__class__ is ArmParams else _terms(p)
    flat = finite_pairs3(q, qd, tau) or _pairs(('q', 'qd', 'tau'), (q, qd, tau))
    if flat is not None:
        return np.array(k.qdd(*flat))
    shape, comps = _components(('q', 'qd', 'tau'), (q, qd, tau))
    q1, q2, v1, v2, t1, t2 = comps
    with np.errstate(over='ignore', invalid='ignore'):
        a1, a2 = qdd_reference(k, ARRAYS, q1, q2, v1, v2, t1, t2)
        return _stack2(a1, a2, shape)


def inverse_dynamics(p: ArmParams, q, qd, qdd):
    """Joint torques ``tau = M qdd + C qd + g + f`` (N m) producing accelerations ``qdd``.

    Inverse of :func:`forward_dynamics`; the computed-torque feed-forward. Relative angles
    (rad), rates (rad/s), accelerations (rad/s^2). Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8, gravity=(0.0, 0.0))
        >>> inverse_dynamics(p, (0.0, math.pi / 2), (0.0, 0.0), (1.0, 0.0)).round(6).tolist()
        [1.304, 0.170667]
    """
    k = p.derived(Terms) if p.__class__ is ArmParams else _terms(p)
    names = ('q', 'qd', 'qdd')
    flat = finite_pairs3(q, qd, qdd) or _pairs(names, (q, qd, qdd))
    if flat is not None:
        return np.array(_inverse(k, FLOATS, *flat))
    shape, comps = _components(names, (q, qd, qdd))
    with np.errstate(over='ignore', invalid='ignore'):
        t1, t2 = _inverse(k, ARRAYS, *comps)
        return _stack2(t1, t2, shape)


def _inverse(k: Terms, xp, q1, q2, v1, v2, u1, u2):
    s1, c1, s2, c2 = xp.sin(q1), xp.cos(q1), xp.sin(q2), xp.cos(q2)
    m11, m12, m22 = _mass_terms(k, c2)
    n1, n2 = _coriolis_forces(k, s2, v1, v2)
    g1, g2 = _gravity_terms(k, s1, c1, s2, c2)
    f1, f2 = k.friction.torque(xp, v1, v2)
    return m11 * u1 + m12 * u2 + n1 + g1 + f1, m12 * u1 + m22 * u2 + n2 + g2 + f2


# --------------------------------------------------------------------------- energies

def _kinetic(k: Terms, c2, v1, v2):
    m11, m12, m22 = _mass_terms(k, c2)
    return 0.5 * (m11 * v1 * v1 + m22 * v2 * v2) + m12 * v1 * v2


def _potential(k: Terms, s1, c1, s2, c2):
    return -(k.gx1 * c1 + k.gy1 * s1 + k.gx2 * (c1 * c2 - s1 * s2) + k.gy2 * (s1 * c2 + c1 * s2))


def kinetic_energy(p: ArmParams, q, qd):
    """Kinetic energy ``K = 1/2 qd^T M(q) qd`` (J).

    Equals ``sum_i 1/2 m_i |v_ci|^2 + 1/2 I_i w_i^2`` with ``w1 = qd1``, ``w2 = qd1 + qd2``.
    Relative angles (rad), rates (rad/s). Returns a float (one configuration) or an array of
    shape ``(...)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(kinetic_energy(p, (0.0, math.pi / 2), (1.0, 0.0)), 12)
        0.652
    """
    k = _terms(p)
    flat = _pairs(('q', 'qd'), (q, qd))
    if flat is not None:
        return _kinetic(k, math.cos(flat[1]), flat[2], flat[3])
    _, (_, q2, v1, v2) = _components(('q', 'qd'), (q, qd))
    with np.errstate(over='ignore', invalid='ignore'):
        return _kinetic(k, np.cos(q2), v1, v2)


def potential_energy(p: ArmParams, q):
    """Gravitational potential ``V = -m1 gvec . p_c1 - m2 gvec . p_c2`` (J), zero at the base.

    ``p_c1 = r1 (c1, s1)``, ``p_c2 = l1 (c1, s1) + r2 (c12, s12)``; for ``gvec = (0, -g)`` this
    is ``g (m1 y_c1 + m2 y_c2)``. Relative angles (rad). Returns a float or an array of shape
    ``(...)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(potential_energy(p, (math.pi / 2, 0.0)), 12)  # straight up
        15.8922
    """
    k = _terms(p)
    flat = _pairs(('q',), (q,))
    xp, (q1, q2) = (FLOATS, flat) if flat is not None else (ARRAYS,
                                                              _components(('q',), (q,))[1])
    return _potential(k, xp.sin(q1), xp.cos(q1), xp.sin(q2), xp.cos(q2))


def total_energy(p: ArmParams, q, qd):
    """Total mechanical energy ``E = K + V`` (J); conserved without torque and friction.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)
        >>> round(total_energy(p, (math.pi / 2, 0.0), (0.0, 0.0)), 12)
        15.8922
    """
    return kinetic_energy(p, q, qd) + potential_energy(p, q)


# --------------------------------------------------------------------------- actuator & stops

def _saturate(k: Terms, xp, t1, t2):
    m1, m2 = k.tau1_max, k.tau2_max
    return xp.clip(t1, -m1, m1), xp.clip(t2, -m2, m2)


def saturate_effort(p: ArmParams, tau):
    """Clip torques to the actuator limits: ``tau_i -> min(max(tau_i, -tau_i_max), tau_i_max)``.

    Units N m. Shape ``(2,)`` or ``(..., 2)``; non-finite torques raise ValueError.

    Example:
        >>> p = ArmParams(tau1_max=50.0, tau2_max=25.0)
        >>> saturate_effort(p, (80.0, -30.0)).tolist()
        [50.0, -25.0]
    """
    k = _terms(p)
    flat = _pairs(('tau',), (tau,))
    if flat is not None:
        return np.array(_saturate(k, FLOATS, flat[0], flat[1]))
    shape, (t1, t2) = _components(('tau',), (tau,))
    t1, t2 = _saturate(k, ARRAYS, t1, t2)
    return _stack2(t1, t2, shape)


def saturate_effort_scalar(p: ArmParams, tau1: float, tau2: float) -> tuple[float, float]:
    """:func:`saturate_effort` on plain floats (N m): the torques the actuators apply.

    Example:
        >>> saturate_effort_scalar(ArmParams(tau1_max=50.0, tau2_max=25.0), 80.0, -30.0)
        (50.0, -25.0)
    """
    if not _all_floats(tau1, tau2):
        tau1, tau2 = as_number('tau1', tau1), as_number('tau2', tau2)
    return _saturate(_terms(p), FLOATS, tau1, tau2)


def _impact(k: Terms, xp, q1, q2, v1, v2):
    """Hard stops of :func:`apply_joint_limits`: ``(q1, q2, v1, v2, at_limit1, at_limit2)``."""
    lo1, hi1, lo2, hi2 = k.limits
    below1, above1, below2, above2 = q1 <= lo1, q1 >= hi1, q2 <= lo2, q2 >= hi2
    at1 = below1 | above1
    at2 = below2 | above2
    if not xp.any(at1 | at2):
        return q1, q2, v1, v2, at1, at2
    where = xp.where
    q1 = where(below1, lo1, where(above1, hi1, q1))
    q2 = where(below2, lo2, where(above2, hi2, q2))
    d1 = where(above1, 1.0, where(below1, -1.0, 0.0))  # +1 on the upper stop, -1 lower, 0 free
    d2 = where(above2, 1.0, where(below2, -1.0, 0.0))
    out1 = v1 * d1 > 0.0
    out2 = v2 * d2 > 0.0
    if not xp.any(out1 | out2):
        return q1, q2, v1, v2, at1, at2
    m11, m12, m22 = _mass_terms(k, xp.cos(q2))
    # both stops: v+ = 0 takes the impulses -M v; a stop cannot pull, so if one of them would
    # have to, only the other one acts (at most one can: M is positive definite)
    pulls1 = -(m11 * v1 + m12 * v2) * d1 > 0.0
    pulls2 = -(m12 * v1 + m22 * v2) * d2 > 0.0
    both_out = out1 & out2
    not_ = xp.not_
    single1 = (out1 & not_(out2)) | (both_out & pulls2 & not_(pulls1))
    single2 = (out2 & not_(out1)) | (both_out & pulls1)
    after1_v2 = v2 + m12 / m22 * v1  # impulse on joint 1 only: v1 -> 0, joint 2 takes the rest
    after2_v1 = v1 + m12 / m11 * v2  # impulse on joint 2 only
    both = ((both_out & not_(pulls1) & not_(pulls2)) | (single1 & (after1_v2 * d2 > 0.0))
            | (single2 & (after2_v1 * d1 > 0.0)))
    single1 = single1 & not_(both)
    single2 = single2 & not_(both)
    return (q1, q2, where(both | single1, 0.0, where(single2, after2_v1, v1)),
            where(both | single2, 0.0, where(single1, after1_v2, v2)), at1, at2)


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
    joint held on its stop by the torque) is part of the physics step
    (:func:`physics_step_scalar`, :func:`simulate`).

    Example:
        >>> p = ArmParams(q2_min=-1.0, q2_max=1.0)
        >>> q, qd, hit = apply_joint_limits(p, (0.0, 1.2), (0.0, 2.0))  # link 2 slams its stop
        >>> q.tolist(), qd.round(6).tolist(), hit.tolist()  # ... and drags link 1 along
        ([0.0, 1.0], [0.416493, 0.0], [False, True])
        >>> apply_joint_limits(p, (0.0, 0.5), (0.5, 2.0))[1].tolist()  # free: unchanged
        [0.5, 2.0]
    """
    k = _terms(p)
    flat = _pairs(('q', 'qd'), (q, qd))
    if flat is not None:
        q1, q2, v1, v2, at1, at2 = _impact(k, FLOATS, *flat)
        return np.array((q1, q2)), np.array((v1, v2)), np.array((at1, at2))
    shape, comps = _components(('q', 'qd'), (q, qd))
    q1, q2, v1, v2, at1, at2 = _impact(k, ARRAYS, *comps)
    at = np.empty(shape, dtype=bool)
    at[..., 0] = at1
    at[..., 1] = at2
    return _stack2(q1, q2, shape), _stack2(v1, v2, shape), at


# --------------------------------------------------------------------------- integrators

class _StepError(ValueError):
    """Raised by the integrators themselves (as opposed to math on an overflowed state)."""


def _rk4(qdd: Callable, q1, q2, v1, v2, t1, t2, dt):
    """One classical Runge-Kutta 4 step of ``x = (q, qd)``, ``xdot = (qd, qdd)``, tau held.

    ``qdd(q1, q2, v1, v2, t1, t2)`` gives the accelerations;
    stages at ``t``, ``t + dt/2`` (twice), ``t + dt``; ``x += dt (k1 + 2 k2 + 2 k3 + k4) / 6``.
    Plain floats or arrays alike (rad, rad/s, N m, s).
    """
    h2 = 0.5 * dt
    a1, b1 = qdd(q1, q2, v1, v2, t1, t2)
    x1 = v1 + h2 * a1
    x2 = v2 + h2 * b1
    a2, b2 = qdd(q1 + h2 * v1, q2 + h2 * v2, x1, x2, t1, t2)
    y1 = v1 + h2 * a2
    y2 = v2 + h2 * b2
    a3, b3 = qdd(q1 + h2 * x1, q2 + h2 * x2, y1, y2, t1, t2)
    z1 = v1 + dt * a3
    z2 = v2 + dt * b3
    a4, b4 = qdd(q1 + dt * y1, q2 + dt * y2, z1, z2, t1, t2)
    s = dt / 6.0
    return (q1 + s * (v1 + 2.0 * (x1 + y1) + z1),
            q2 + s * (v2 + 2.0 * (x2 + y2) + z2),
            v1 + s * (a1 + 2.0 * (a2 + a3) + a4),
            v2 + s * (b1 + 2.0 * (b2 + b3) + b4))


def _symplectic_euler(k: Terms, xp, q1, q2, qd1, qd2, tau1, tau2, dt):
    """One symplectic Euler step in canonical momenta (see :func:`step_symplectic_euler_scalar`)
    on floats or arrays (iterates until every entry converged)."""
    s1, c1, s2, c2 = xp.sin(q1), xp.cos(q1), xp.sin(q2), xp.cos(q2)
    m11, m12, m22 = _mass_terms(k, c2)
    inv_det = 1.0 / _det_mass(k, s2)
    h = k.a2 * s2
    g1, g2 = _gravity_terms(k, s1, c1, s2, c2)
    f1, f2 = k.friction.torque(xp, qd1, qd2)
    p1 = m11 * qd1 + m12 * qd2
    p2 = m12 * qd1 + m22 * qd2
    new_p1 = p1 + dt * (tau1 - f1 - g1)
    base2 = p2 + dt * (tau2 - f2 - g2)
    # Newton on F(P2) = P2 - base2 + dt h w1 (w1 + w2), w = M^-1 (P1, P2) linear in P2.
    new_p2 = base2 - dt * h * qd1 * (qd1 + qd2)  # explicit guess (w at the old velocity)
    c = dt * h
    dw1 = -m12 * inv_det
    dws = (m11 - m12) * inv_det  # d(w1 + w2)/dP2
    scale = xp.abs(new_p1) + xp.abs(base2)
    converged = False
    for _ in range(SYMPLECTIC_MAX_ITERATIONS):
        w1 = (m22 * new_p1 - m12 * new_p2) * inv_det
        ws = w1 + (m11 * new_p2 - m12 * new_p1) * inv_det
        slope = 1.0 + c * (dw1 * ws + w1 * dws)
        if not xp.all(slope > 0.0):  # past the fold of the quadratic: no root for this dt
            break
        change = (new_p2 - base2 + c * w1 * ws) / slope
        new_p2 = new_p2 - change
        if xp.all(xp.abs(change) <= SYMPLECTIC_TOLERANCE * (xp.abs(new_p2) + scale)):
            converged = True
            break
    if not converged:
        raise _StepError(f'symplectic Euler: the implicit momentum update did not converge in '
                         f'{SYMPLECTIC_MAX_ITERATIONS} iterations; dt = {dt!r} s is too large')
    w1, w2 = _solve_mass(k, s2, c2, new_p1, new_p2)
    n1 = q1 + dt * w1
    n2 = q2 + dt * w2
    v1, v2 = _solve_mass(k, xp.sin(n2), xp.cos(n2), new_p1, new_p2)
    return n1, n2, v1, v2


def _free_step(k: Terms, xp, method, q1, q2, v1, v2, t1, t2, dt):
    """One step of ``method`` without stops (the reference forms; the measured fast paths)."""
    if method == 'symplectic_euler':
        return _symplectic_euler(k, xp, q1, q2, v1, v2, t1, t2, dt)
    if xp is FLOATS:
        return _rk4(k.qdd, q1, q2, v1, v2, t1, t2, dt)
    if np.ndim(q1) <= 1 and max(np.size(x) for x in (q1, q2, v1, v2, t1, t2)) >= fast.BLOCK_MIN:
        return fast.rk4_blocked(k, q1, q2, v1, v2, t1, t2, dt)
    return _rk4(lambda *a: qdd_reference(k, ARRAYS, *a), q1, q2, v1, v2, t1, t2, dt)


def _locked_step(k: Terms, xp, method, free: int, q1, q2, v1, v2, t1, t2, dt):
    """One step of joint ``free`` with the other locked at rest on its stop (its qd = 0)."""
    if free == 2:
        def qdd(a1, a2, w1, w2, u1, u2):
            return w1 - w1, _reduced_qdd(k, xp, 2, a1, a2, w2, u2)
        v1 = v1 - v1
    else:
        def qdd(a1, a2, w1, w2, u1, u2):
            return _reduced_qdd(k, xp, 1, a1, a2, w1, u1), w2 - w2
        v2 = v2 - v2
    if method == 'rk4':
        return _rk4(qdd, q1, q2, v1, v2, t1, t2, dt)
    # symplectic Euler of the reduced system, whose inertia M_jj does not depend on q_j:
    # qd+ = qd + dt qdd(q, qd), q+ = q + dt qd+
    a1, a2 = qdd(q1, q2, v1, v2, t1, t2)
    w1 = v1 + dt * a1
    w2 = v2 + dt * a2
    return q1 + dt * w1, q2 + dt * w2, w1, w2


def _resting(k: Terms, xp, q1, q2, v1, v2, t1, t2, dt):
    """Which joints rest on a stop (at the limit, pushed outward): they stay locked this step.

    Without this a joint pressed on its stop would get an outward velocity from every free step
    and have it taken away by the impact, which hands (M12/M_jj) of it to the other joint each
    step: a phantom velocity the position does not have. "At rest" allows a residual speed below
    one step of the outward acceleration (``|qd_i| <= dt |qdd_i|``), the chatter two joints
    pressed on their stops would otherwise trade; zeroing it only removes energy.
    """
    lo1, hi1, lo2, hi2 = k.limits
    where = xp.where
    d1 = where(q1 == lo1, -1.0, where(q1 == hi1, 1.0, 0.0))
    d2 = where(q2 == lo2, -1.0, where(q2 == hi2, 1.0, 0.0))
    a1, a2 = qdd_reference(k, xp, q1, q2, v1, v2, t1, t2)
    lock1 = (d1 * a1 > 0.0) & (xp.abs(v1) <= dt * xp.abs(a1))
    lock2 = (d2 * a2 > 0.0) & (xp.abs(v2) <= dt * xp.abs(a2))
    # one locked joint changes the other's acceleration: re-check the other on its own stop
    r1 = _reduced_qdd(k, xp, 1, q1, q2, v1, t1)
    r2 = _reduced_qdd(k, xp, 2, q1, q2, v2, t2)
    not_ = xp.not_
    relock1 = lock2 & not_(lock1) & (d1 * r1 > 0.0) & (xp.abs(v1) <= dt * xp.abs(r1))
    relock2 = lock1 & not_(lock2) & (d2 * r2 > 0.0) & (xp.abs(v2) <= dt * xp.abs(r2))
    return lock1 | relock1, lock2 | relock2


def _physics_step(k: Terms, xp, method, q1, q2, v1, v2, t1, t2, dt, saturate, limits):
    """saturate, integrate, hard stops: ``(q1, q2, v1, v2, tau1, tau2)`` (tau as applied).

    The one stop model of :func:`physics_step_scalar` and :func:`simulate`: a joint resting on
    its stop (:func:`_resting`) is locked for the step and the other moves with its own row
    (:func:`_locked_step`); then the plastic impacts of :func:`_impact`.
    """
    if saturate:
        t1, t2 = _saturate(k, xp, t1, t2)
    if not limits:
        return (*_free_step(k, xp, method, q1, q2, v1, v2, t1, t2, dt), t1, t2)
    lo1, hi1, lo2, hi2 = k.limits
    on_stop = (q1 == lo1) | (q1 == hi1) | (q2 == lo2) | (q2 == hi2)
    if not xp.any(on_stop):
        state = _free_step(k, xp, method, q1, q2, v1, v2, t1, t2, dt)
    else:
        lock1, lock2 = _resting(k, xp, q1, q2, v1, v2, t1, t2, dt)
        not_, where_all = xp.not_, xp.where_all
        state = (q1, q2, v1 - v1, v2 - v2)  # both locked (x - x: +0.0)
        free = not_(lock1 | lock2)
        if xp.any(free):
            state = where_all(free, _free_step(k, xp, method, q1, q2, v1, v2, t1, t2, dt),
                              state)
        only1 = lock1 & not_(lock2)
        if xp.any(only1):
            state = where_all(only1, _locked_step(k, xp, method, 2, q1, q2, v1, v2, t1, t2,
                                                  dt), state)
        only2 = lock2 & not_(lock1)
        if xp.any(only2):
            state = where_all(only2, _locked_step(k, xp, method, 1, q1, q2, v1, v2, t1, t2,
                                                  dt), state)
    return (*_impact(k, xp, *state)[:4], t1, t2)


def _guarded(step: Callable, args: tuple, state: tuple):
    """``step(*args)`` with a diverging step reported as ValueError, never returned;
    ``state`` is ``(q1, q2, qd1, qd2, tau1, tau2, dt)`` for the message."""
    try:
        out = step(*args)
    except _StepError:
        raise
    except (ValueError, OverflowError):  # math.sin(inf) etc.: a stage state overflowed
        out = _DIVERGED
    x = out[0] + out[1] + out[2] + out[3]
    if x - x != 0.0:
        _check_finite(out, state)
    return out


def _check_finite(out: tuple, state: tuple) -> None:
    """ValueError unless the four state entries of ``out`` are finite (their sum may overflow)."""
    if not all(map(math.isfinite, out[:4])):
        q1, q2, v1, v2, t1, t2, dt = state
        raise _StepError(f'the integration step diverged to non-finite values from q = '
                         f'({q1!r}, {q2!r}), qd = ({v1!r}, {v2!r}), tau = ({t1!r}, {t2!r}); '
                         f'dt = {dt!r} s is too large for this state and torque')


def _guarded_arrays(step: Callable, args: tuple, dt: float):
    """``step(*args)`` on arrays, ValueError if any entry diverged to a non-finite value."""
    with np.errstate(over='ignore', invalid='ignore'):
        out = step(*args)
    if not all(np.isfinite(x).all() for x in out[:4]):
        raise ValueError(f'the integration step diverged to non-finite values; dt = {dt!r} s is '
                         'too large for some state and torque of the batch')
    return out


def step_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                tau1: float, tau2: float, dt: float) -> tuple[float, float, float, float]:
    """One classical Runge-Kutta 4 step of the state ``(q, qd)`` with torque held over ``dt``.

    ``x = (q, qd)``, ``xdot = (qd, forward_dynamics(q, qd, tau))``; ``k1..k4`` at ``t``,
    ``t + dt/2`` (twice), ``t + dt``; ``x += dt (k1 + 2 k2 + 2 k3 + k4) / 6``. Plain floats in
    and out (relative angles rad, rad/s, N m, s). Raises ValueError for non-numeric or
    non-finite input or a step that diverges to non-finite values (dt far too large).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> step_scalar(p, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5)  # free spin of the stretched arm
        (0.5, 0.0, 1.0, 0.0)
    """
    k = p.derived(Terms) if type(p) is ArmParams else _terms(p)
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 + dt if _FLOAT is type(q1) is type(q2) is type(
        qd1) is type(qd2) is type(tau1) is type(tau2) is type(dt) else _NOT_FLOATS
    if x - x != 0.0 or not dt > 0.0:
        q1, q2, qd1, qd2, tau1, tau2, dt = _step_floats(q1, q2, qd1, qd2, tau1, tau2, dt)
    try:
        out = _rk4(k.qdd, q1, q2, qd1, qd2, tau1, tau2, dt)
    except (ValueError, OverflowError):  # math.sin(inf) etc.: a stage state overflowed
        out = _DIVERGED
    x = out[0] + out[1] + out[2] + out[3]
    if x - x != 0.0:
        _check_finite(out, (q1, q2, qd1, qd2, tau1, tau2, dt))
    return out


def step_symplectic_euler_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                                 tau1: float, tau2: float,
                                 dt: float) -> tuple[float, float, float, float]:
    """One symplectic Euler step in canonical momenta ``p = M(q) qd``; plain floats.

    ``H(q, p) = 1/2 p^T M(q)^-1 p + V(q)``. Momentum first, implicit in p:
    ``p' = p + dt (Q - dH/dq(q, p'))``, then ``q' = q + dt M(q)^-1 p'``; returned
    ``qd' = M(q')^-1 p'``. ``dH/dq1 = g1`` and ``dH/dq2 = g2 + h w1 (w1 + w2)`` with
    ``w = M(q)^-1 p'`` and ``h = m2 l1 r2 sin q2``, so ``p1'`` is explicit and only ``p2'`` is
    implicit: one scalar equation, quadratic in ``p2'``, solved by Newton's iteration from the
    explicit guess to ``SYMPLECTIC_TOLERANCE`` relative to ``|p'|`` (2-4 iterations; the plain
    iteration ``p2' <- p2 + dt (...)`` stops converging already at dt = 10 ms, 30 rad/s). The
    root taken is the one continuous with dt -> 0 (positive slope). The non-conservative force
    ``Q = tau - f(qd)`` (torque and friction) is taken at the start of the step (explicit),
    which keeps the stiff smooth-Coulomb term out of the iteration. Without Q the energy error
    stays bounded (no drift) and first order in dt. Relative angles rad, rad/s, N m, s.
    ValueError if the iteration fails (dt far too large) or the inputs are not finite.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> [round(v, 12) for v in step_symplectic_euler_scalar(p, 0, 0, 1.0, 0, 0, 0, 0.5)]
        [0.5, 0.0, 1.0, 0.0]
    """
    k = _terms(p)
    if not (_all_floats(q1, q2, qd1, qd2, tau1, tau2, dt) and dt > 0.0):
        q1, q2, qd1, qd2, tau1, tau2, dt = _step_floats(q1, q2, qd1, qd2, tau1, tau2, dt)
    state = (q1, q2, qd1, qd2, tau1, tau2, dt)
    return _guarded(_symplectic_euler, (k, FLOATS, *state), state)


def step(p: ArmParams, q, qd, tau, dt: float, method: str = 'rk4'):
    """Advance ``(q, qd)`` by ``dt`` seconds with torque ``tau`` held constant.

    ``method='rk4'``: classical Runge-Kutta 4 (:func:`step_scalar`); ``'symplectic_euler'``:
    symplectic Euler in canonical momenta (:func:`step_symplectic_euler_scalar`). No saturation
    or joint limits inside: compose ``tau = saturate_effort(p, tau); q, qd = step(...);
    q, qd, hit = apply_joint_limits(p, q, qd)`` (:func:`simulate` adds resting contact).
    Relative angles rad, rad/s, N m, s. Returns ``(q_next, qd_next)``, shape ``(2,)`` or
    ``(..., 2)``.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> q, qd = step(p, (0.0, 0.0), (1.0, 0.0), (0.0, 0.0), 0.5)
        >>> q.tolist(), qd.tolist()
        ([0.5, 0.0], [1.0, 0.0])
    """
    _check_method(method)
    dt = _check_dt(dt)
    k = p.derived(Terms) if p.__class__ is ArmParams else _terms(p)
    names = ('q', 'qd', 'tau')
    flat = finite_pairs3(q, qd, tau) or _pairs(names, (q, qd, tau))
    if flat is not None:
        state = (*flat, dt)
        out = _guarded(_free_step, (k, FLOATS, method, *state), state)
        return np.array(out[:2]), np.array(out[2:])
    shape, comps = _components(names, (q, qd, tau))
    n1, n2, w1, w2 = _guarded_arrays(_free_step, (k, ARRAYS, method, *comps, dt), dt)
    return _stack2(n1, n2, shape), _stack2(w1, w2, shape)


def physics_step_scalar(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                        tau1: float, tau2: float, dt: float, method: str = 'rk4',
                        saturate: bool = True, limits: bool = True):
    """One simulator physics step on plain floats: saturate, integrate, hard stops.

    ``tau <- saturate_effort(tau)`` (if ``saturate``), one ``method`` step of ``dt`` (s), then
    the stops (if ``limits``): a joint resting on its stop, pushed outward (and slower than one
    step of that acceleration), is locked for the step, ``qd_i = 0``, and the other joint moves
    with its own row, ``M_jj qdd_j = tau_j - g_j - f_j(qd_j)`` (the Coriolis terms of that row
    vanish with ``qd_i = 0``), with the same method; then the plastic impacts of
    :func:`apply_joint_limits`. A free step followed by an impact would instead hand the other
    joint a phantom velocity every step. Returns ``(q1, q2, qd1, qd2, tau1, tau2)``: the new
    state (relative angles rad, rad/s) and the torques applied (N m, after saturation). This is
    the step :func:`simulate` repeats, one configuration or a batch.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0), q1_max=0.1, tau1_max=5.0)
        >>> q1, q2, qd1, qd2, tau1, tau2 = physics_step_scalar(p, 0, 0, 1.0, 0, 0, 0, 0.5)
        >>> (q1, q2, qd1, round(qd2, 6))  # link 1 stops, link 2 swings on
        (0.1, 0.0, 0.0, 2.875)
        >>> physics_step_scalar(p, 0.0, 0.0, 0.0, 0.0, 8.0, -1.0, 1e-3)[4:]  # tau applied
        (5.0, -1.0)
    """
    k = p.derived(Terms) if type(p) is ArmParams else _terms(p)
    if method != 'rk4':
        _check_method(method)
    x = q1 + q2 + qd1 + qd2 + tau1 + tau2 + dt if _FLOAT is type(q1) is type(q2) is type(
        qd1) is type(qd2) is type(tau1) is type(tau2) is type(dt) else _NOT_FLOATS
    if x - x != 0.0 or not dt > 0.0:
        q1, q2, qd1, qd2, tau1, tau2, dt = _step_floats(q1, q2, qd1, qd2, tau1, tau2, dt)
    try:
        out = _physics_step(k, FLOATS, method, q1, q2, qd1, qd2, tau1, tau2, dt, saturate,
                            limits)
    except _StepError:
        raise
    except (ValueError, OverflowError):  # math.sin(inf) etc.: a stage state overflowed
        out = _DIVERGED
    x = out[0] + out[1] + out[2] + out[3]
    if x - x != 0.0:
        _check_finite(out, (q1, q2, qd1, qd2, tau1, tau2, dt))
    return out


TorqueInput = Callable[[float, np.ndarray, np.ndarray], object]


def simulate(p: ArmParams, q0, qd0, tau, dt: float, n_steps: int, method: str = 'rk4',
             saturate: bool = True, limits: bool = True):
    """Reference trajectory: ``n_steps`` physics steps of ``dt`` from ``(q0, qd0)``.

    Each step is the physics step of :func:`physics_step_scalar` (saturation if ``saturate``,
    the ``method`` step, the stops with resting contact and impacts if ``limits``), for one
    configuration or a batch alike (one written form). ``tau`` is a constant torque (N m,
    shape ``(2,)`` or broadcastable to the batch) or a callable ``tau(t, q, qd)`` evaluated at
    the start of every step (``t = i dt``). Returns ``(q_traj, qd_traj)`` of shape
    ``(n_steps + 1, 2)`` (or ``(n_steps + 1, ..., 2)`` for a batch ``q0``), row 0 being the
    initial state as given. Relative angles rad, rad/s, s.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> q, qd = simulate(p, (0.0, 0.0), (1.0, 0.0), (0.0, 0.0), 0.25, 2)
        >>> q[:, 0].tolist(), qd[-1].tolist()
        ([0.0, 0.25, 0.5], [1.0, 0.0])
    """
    _check_method(method)
    dt = _check_dt(dt)
    n_steps = _steps_count(n_steps)
    k = _terms(p)
    torque_fn = tau if callable(tau) else None
    names = ('q0', 'qd0') if torque_fn is not None else ('q0', 'qd0', 'tau')
    values = (q0, qd0) if torque_fn is not None else (q0, qd0, tau)
    flat = _pairs(names, values)
    if flat is not None:
        return _simulate_floats(k, flat, torque_fn, dt, n_steps, method, saturate, limits)
    arrays = as_batches(names, values)
    shape = arrays[0].shape
    q, qd = arrays[0], arrays[1]
    q_traj = np.empty((n_steps + 1,) + shape)
    qd_traj = np.empty((n_steps + 1,) + shape)
    q_traj[0] = q
    qd_traj[0] = qd
    t1, t2 = (arrays[2][..., 0], arrays[2][..., 1]) if torque_fn is None else (None, None)
    state = (q[..., 0], q[..., 1], qd[..., 0], qd[..., 1])
    for i in range(n_steps):
        if torque_fn is not None:
            torque = as_batch('tau(t, q, qd)', torque_fn(i * dt, q_traj[i].copy(),
                                                         qd_traj[i].copy()))
            torque = np.broadcast_to(torque, shape)
            t1, t2 = torque[..., 0], torque[..., 1]
        state = _guarded_arrays(_physics_step, (k, ARRAYS, method, *state, t1, t2, dt,
                                                saturate, limits), dt)[:4]
        q_traj[i + 1, ..., 0], q_traj[i + 1, ..., 1] = state[0], state[1]
        qd_traj[i + 1, ..., 0], qd_traj[i + 1, ..., 1] = state[2], state[3]
    return q_traj, qd_traj


def _steps_count(n_steps) -> int:
    if isinstance(n_steps, float):  # (as_count would take 3.0; a count of steps is an int)
        raise ValueError(f'n_steps must be an integer >= 0 (got {n_steps!r})')
    try:
        return as_count('n_steps', n_steps, 0)
    except ValueError:
        raise ValueError(f'n_steps must be an integer >= 0 (got {n_steps!r})') from None


def _simulate_floats(k, state, torque_fn, dt, n_steps, method, saturate, limits):
    q1, q2, v1, v2 = state[:4]
    if torque_fn is None:
        t1, t2 = state[4], state[5]
    traj = np.empty((n_steps + 1, 4))
    traj[0] = (q1, q2, v1, v2)
    for i in range(n_steps):
        if torque_fn is not None:
            torque = torque_fn(i * dt, np.array((q1, q2)), np.array((v1, v2)))
            pair = as_pair('tau(t, q, qd)', torque)
            if pair is None:
                raise ValueError(f'tau(t, q, qd) must return one torque pair of shape (2,) for '
                                 f'a single configuration (got {np.shape(torque)})')
            t1, t2 = pair
        state = (q1, q2, v1, v2, t1, t2, dt)
        q1, q2, v1, v2, _, _ = _guarded(_physics_step, (k, FLOATS, method, *state, saturate,
                                                        limits), state)
        traj[i + 1] = (q1, q2, v1, v2)
    return traj[:, :2].copy(), traj[:, 2:].copy()
