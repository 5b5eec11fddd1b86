"""Kinematics and statics of the planar 2R arm (numpy only, no ROS).

Conventions (see :mod:`arm2r.model`): plane x-y of ``base_link``, joints about +z, RELATIVE joint
angles ``q = (q1, q2)``: ``q1`` is link 1 from +x, ``q2`` is link 2 relative to link 1 (URDF and
``sensor_msgs/JointState``). The handwritten notes use ABSOLUTE angles ``theta = (theta1,
theta2)``, both measured from +x: ``theta1 = q1``, ``theta2 = q1 + q2``.
:func:`absolute_from_relative` and :func:`relative_from_absolute` convert; docs/derivation.md
shows where each formula of the notes lands. Units: metres, radians, seconds, newtons.

Shorthand: ``c1 = cos q1``, ``s1 = sin q1``, ``c12 = cos(q1 + q2)``, ``s12 = sin(q1 + q2)``.

Every function takes one configuration (tuple, list or ndarray of shape ``(2,)``; targets as two
floats) or a batch (ndarray of shape ``(..., 2)``, targets as arrays) and returns the matching
leading shape. One configuration runs on plain floats (``math``), which is several times faster
than numpy for two numbers; a batch is vectorised (no Python loop over its entries; batch IK
works through cache-sized blocks of 8192 targets). The ``*_scalar`` kernels take and return
plain floats for hot loops.

Bad inputs raise ``ValueError`` with the argument name: wrong shape (the last axis must have
length 2), non-numeric or non-finite values. The exception is :func:`inverse_kinematics`, which
reports unreachable and non-finite targets through ``IKSolution.reason`` instead of raising.
cos/sin of ``q1 + q2`` are formed by the addition theorem, so any finite angles give finite
positions; a result too large for a float (velocities near 1e308) comes back as inf, as in
numpy, without a warning.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from arm2r.model import ArmParams, DerivedConstants

__all__ = [
    'BOUNDARY_TOLERANCE', 'DEFAULT_DLS_DAMPING', 'IKReason', 'IKSolution',
    'absolute_from_relative', 'absolute_torque_from_relative', 'clamp_to_workspace',
    'elbow_position', 'end_effector_velocity', 'end_effector_yaw', 'forward_kinematics',
    'forward_kinematics_scalar', 'inverse_kinematics', 'inverse_kinematics_scalar', 'jacobian',
    'jacobian_absolute', 'jacobian_dot', 'joint_torque_from_force', 'joint_velocity',
    'relative_from_absolute', 'relative_torque_from_absolute', 'select_branch', 'wrap_angle',
]

#: Default damping ``lambda`` (m) of :func:`joint_velocity`: the damped least-squares solution
#: is the exact inverse while the smallest singular value of J is >= lambda, and the largest
#: joint-speed gain is 1/lambda = 50 rad/s per m/s near a singularity.
DEFAULT_DLS_DAMPING = 0.02

#: Targets within this relative distance (of l1 + l2) outside the outer radius or inside the
#: inner radius count as on the boundary and are solved exactly (the cosine is clipped).
BOUNDARY_TOLERANCE = 1e-12

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_F64 = np.dtype(np.float64)
_array = np.array
_sin, _cos, _atan2, _sqrt, _hypot = math.sin, math.cos, math.atan2, math.sqrt, math.hypot


class IKReason(enum.IntEnum):
    """Outcome of :func:`inverse_kinematics` for one target."""

    OK = 0
    BEYOND_REACH = 1  # |target| > l1 + l2
    INSIDE_INNER = 2  # |target| < |l1 - l2|
    AT_ORIGIN = 3  # target at the base: the direction of link 1 is undefined
    NON_FINITE = 4  # a target coordinate is NaN or infinite


_REASONS = tuple(IKReason)  # indexing this is ~5x faster than IKReason(i) or IKReason.OK
_REASON_OK = IKReason.OK


@dataclass(frozen=True)
class IKSolution:
    """Both inverse-kinematics branches for a target (or a batch of targets).

    Attributes:
        elbow_up: ``(..., 2)`` relative angles with ``q2 <= 0``: the elbow lies counter-clockwise
            of the line base -> target (above it for a target on +x).
        elbow_down: ``(..., 2)`` relative angles with ``q2 >= 0`` (the mirror image).
        reachable: ``bool`` (one target) or ``ndarray[bool]`` (batch).
        reason: :class:`IKReason` (one target) or ``ndarray[int8]`` of its values (batch).
        message: ``''`` when every target is reachable, else human-readable text with numbers.

    Unreachable entries hold finite placeholder angles, never NaN: the configuration that
    reaches the nearest reachable point (:func:`clamp_to_workspace`), i.e. stretched (beyond
    reach) or folded (inside the inner radius) towards the target; ``(0, 0)`` for a non-finite
    target. Callers must check ``reachable`` before commanding them.
    """

    elbow_up: np.ndarray
    elbow_down: np.ndarray
    reachable: bool | np.ndarray
    reason: IKReason | np.ndarray
    message: str


_new_object = object.__new__


def _solution(up, down, reachable, reason, message):
    # Bypasses the generated frozen __init__ (five object.__setattr__ calls, ~0.5 us) on the
    # scalar hot path; the instance is identical to IKSolution(up, down, ...).
    sol = _new_object(IKSolution)
    d = sol.__dict__
    d['elbow_up'] = up
    d['elbow_down'] = down
    d['reachable'] = reachable
    d['reason'] = reason
    d['message'] = message
    return sol


# --------------------------------------------------------------------------- derived constants

class _Constants:
    """Numbers derived from one ArmParams, computed once and cached by identity."""

    __slots__ = ('params', 'l1', 'l2', 'd_over_l2', 'outer_sq', 'inner_sq', 'inv_2l1l2',
                 'reach_max', 'reach_min', 'r2_max', 'r2_min', 'r2_lo', 'boundary_abs')

    def __init__(self, p: ArmParams) -> None:
        self.params = p
        l1, l2 = p.l1, p.l2
        self.l1, self.l2 = l1, l2
        self.d_over_l2 = (l1 - l2) / l2
        self.reach_max = l1 + l2
        self.reach_min = abs(l1 - l2)
        self.outer_sq = self.reach_max * self.reach_max
        self.inner_sq = self.reach_min * self.reach_min
        self.inv_2l1l2 = 1.0 / (2.0 * l1 * l2)
        tol = BOUNDARY_TOLERANCE * self.reach_max
        self.boundary_abs = tol
        self.r2_max = (self.reach_max + tol) ** 2
        # No hole when l1 == l2 (or nearly): r2 < -1 never holds.
        self.r2_min = (self.reach_min - tol) ** 2 if self.reach_min > tol else -1.0
        # Lower end of the common IK path: also excludes r2 == 0 (the base, or underflow).
        self.r2_lo = self.r2_min if self.r2_min > 0.0 else 5e-324


#: per-ArmParams constants (see arm2r.model.DerivedConstants); hot paths read _CACHE directly
_constants = DerivedConstants(_Constants)
_CACHE: dict[int, _Constants] = _constants.entries


# --------------------------------------------------------------------------- input parsing

def _pair(v):
    """(a, b) plain floats if ``v`` is one pair, else None (the batch path decides)."""
    t = type(v)
    if t is np.ndarray:
        if v.ndim == 1 and v.size == 2 and v.dtype is _F64:
            return v.tolist()
        return None
    if t is tuple or t is list:
        if len(v) == 2:
            a, b = v
            if type(a) is float and type(b) is float:
                return a, b
            try:
                return float(a), float(b)
            except (TypeError, ValueError):
                return None
    return None


def _batch(v, name: str) -> np.ndarray:
    """``v`` as a float64 array of shape (..., 2) with finite entries, or ValueError."""
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f'{name} must be numeric with shape (2,) or (..., 2): {err}') from None
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f'{name} must have shape (2,) or (..., 2) (got shape {arr.shape})')
    _require_finite(arr, name)
    return arr


def _require_finite(arr: np.ndarray, name: str) -> None:
    # One summing pass instead of isfinite().all(): a sum is finite iff every entry is, unless
    # finite entries overflow it, which the exact check below sorts out.
    with np.errstate(over='ignore', invalid='ignore'):
        total = float(np.sum(arr))
    if total - total != 0.0 and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        index = tuple(int(i) for i in bad)
        raise ValueError(f'{name} must be finite (got {arr[index]!r} at index {index})')


def _finite_pair(a: float, b: float, name: str) -> None:
    # x - x is 0 for every finite x and NaN for NaN and +-inf.
    if (a - a) + (b - b) != 0.0:
        raise ValueError(f'{name} must be finite (got ({a!r}, {b!r}))')


def _both_pairs(u, v, u_name: str, v_name: str):
    """Floats (a1, a2, b1, b2) for two single pairs, or two broadcast batch arrays."""
    a = _pair(u)
    b = _pair(v)
    if a is not None and b is not None:
        _finite_pair(a[0], a[1], u_name)
        _finite_pair(b[0], b[1], v_name)
        return a[0], a[1], b[0], b[1]
    ua = _batch(u, u_name)
    va = _batch(v, v_name)
    try:
        ua, va = np.broadcast_arrays(ua, va)
    except ValueError:
        raise ValueError(f'{u_name} of shape {ua.shape} and {v_name} of shape {va.shape} '
                         'do not broadcast') from None
    return ua, va


def _stack2(a, b, shape) -> np.ndarray:
    out = np.empty(shape + (2,))
    out[..., 0] = a
    out[..., 1] = b
    return out


# --------------------------------------------------------------------------- angle conventions

def wrap_angle(angle):
    """Wrap an angle (rad) into ``(-pi, pi]``: ``angle - 2 pi k`` for the right integer k.

    Accepts a float or an array of any shape.

    Example:
        >>> round(wrap_angle(3.5 * math.pi), 12), wrap_angle(-math.pi) == math.pi
        (-1.570796326795, True)
    """
    if isinstance(angle, (float, int)):
        w = math.remainder(float(angle), _TWO_PI)  # exact, in [-pi, pi]
        return _PI if w <= -_PI else w
    a = np.asarray(angle, dtype=np.float64)
    w = np.remainder(a + _PI, _TWO_PI) - _PI  # [-pi, pi)
    return np.where(w <= -_PI, _PI, w)


def absolute_from_relative(q):
    """Absolute link angles from relative joint angles: ``theta1 = q1, theta2 = q1 + q2`` (rad).

    The notes' angles are absolute (link 2 measured from +x); URDF/JointState angles are relative.
    No wrapping is applied. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> absolute_from_relative((0.5, 0.25)).tolist()
        [0.5, 0.75]
    """
    a = _pair(q)
    if a is not None:
        _finite_pair(a[0], a[1], 'q')
        t2 = a[0] + a[1]
        return _array((a[0], t2))
    arr = _batch(q, 'q')
    out = _stack2(arr[..., 0], arr[..., 0] + arr[..., 1], arr.shape[:-1])
    return out


def relative_from_absolute(theta):
    """Relative joint angles from absolute link angles: ``q1 = theta1, q2 = theta2 - theta1``.

    Inverse of :func:`absolute_from_relative` (rad, no wrapping). Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> relative_from_absolute((0.5, 0.75)).tolist()
        [0.5, 0.25]
    """
    a = _pair(theta)
    if a is not None:
        _finite_pair(a[0], a[1], 'theta')
        q2 = a[1] - a[0]
        return _array((a[0], q2))
    arr = _batch(theta, 'theta')
    out = _stack2(arr[..., 0], arr[..., 1] - arr[..., 0], arr.shape[:-1])
    return out


def relative_torque_from_absolute(tau_abs):
    """Joint torques from generalised forces of the absolute angles: ``tau = (T1 + T2, T2)``.

    Virtual work ``tau . dq = T . dtheta`` with ``dtheta = S dq``, ``S = [[1, 0], [1, 1]]``, gives
    ``tau = S^T T``. The notes' link-by-link torques ``T1 = -l1 Fx sin theta1 + l1 Fy cos
    theta1``, ``T2 = -l2 Fx sin theta2 + l2 Fy cos theta2`` are ``T = J_abs^T F``; mapped here
    they equal :func:`joint_torque_from_force`. Units N m.

    Example:
        >>> relative_torque_from_absolute((1.0, 2.0)).tolist()
        [3.0, 2.0]
    """
    a = _pair(tau_abs)
    if a is not None:
        _finite_pair(a[0], a[1], 'tau_abs')
        t1 = a[0] + a[1]
        return _array((t1, a[1]))
    arr = _batch(tau_abs, 'tau_abs')
    out = _stack2(arr[..., 0] + arr[..., 1], arr[..., 1], arr.shape[:-1])
    return out


def absolute_torque_from_relative(tau):
    """Generalised forces of the absolute angles from joint torques: ``T = (tau1 - tau2, tau2)``.

    Inverse of :func:`relative_torque_from_absolute` (``T = S^-T tau``). Units N m.

    Example:
        >>> absolute_torque_from_relative((3.0, 2.0)).tolist()
        [1.0, 2.0]
    """
    a = _pair(tau)
    if a is not None:
        _finite_pair(a[0], a[1], 'tau')
        t1 = a[0] - a[1]
        return _array((t1, a[1]))
    arr = _batch(tau, 'tau')
    out = _stack2(arr[..., 0] - arr[..., 1], arr[..., 1], arr.shape[:-1])
    return out


# --------------------------------------------------------------------------- forward kinematics
# cos(q1 + q2) and sin(q1 + q2) are always formed as c1 c2 - s1 s2 and s1 c2 + c1 s2: the same
# four trigonometric calls as cos/sin of the sum, and finite for every finite q (q1 + q2 itself
# overflows to inf for angles near 1.8e308, and sin(inf) is a math domain error).

def _trig_arrays(arr: np.ndarray):
    q1 = arr[..., 0]
    q2 = arr[..., 1]
    c1 = np.cos(q1)
    s1 = np.sin(q1)
    c2 = np.cos(q2)
    s2 = np.sin(q2)
    return c1, s1, c1 * c2 - s1 * s2, s1 * c2 + c1 * s2


def elbow_position(p: ArmParams, q):
    """Position of the elbow (joint 2) in ``base_link``: ``[l1 c1, l1 s1]`` (m).

    ``q`` relative angles (rad), shape ``(2,)`` or ``(..., 2)``; output the same shape.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> elbow_position(p, (math.pi / 2, 0.3)).round(12).tolist()
        [0.0, 1.0]
    """
    k = _constants(p)
    a = _pair(q)
    if a is not None:
        _finite_pair(a[0], a[1], 'q')
        return _array((k.l1 * _cos(a[0]), k.l1 * _sin(a[0])))
    arr = _batch(q, 'q')
    q1 = arr[..., 0]
    return _stack2(k.l1 * np.cos(q1), k.l1 * np.sin(q1), arr.shape[:-1])


def forward_kinematics_scalar(p: ArmParams, q1: float, q2: float) -> tuple[float, float]:
    """Plain-float kernel of :func:`forward_kinematics`: ``(x, y)`` of the end effector (m).

    No validation beyond what ``math`` does (ValueError for infinite angles, NaN propagates).

    Example:
        >>> forward_kinematics_scalar(ArmParams(l1=1.0, l2=0.8), 0.0, 0.0)
        (1.8, 0.0)
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p:
        k = _constants(p)
    c1 = _cos(q1)
    s1 = _sin(q1)
    c2 = _cos(q2)
    s2 = _sin(q2)
    l2 = k.l2
    return (k.l1 * c1 + l2 * (c1 * c2 - s1 * s2), k.l1 * s1 + l2 * (s1 * c2 + c1 * s2))


def forward_kinematics(p: ArmParams, q):
    """End-effector position ``E = [l1 c1 + l2 c12, l1 s1 + l2 s12]`` (m) in ``base_link``.

    Relative angles ``q`` (rad). The notes' eq. (1), ``x = l1 cos q1 + l2 cos q2``, is the same
    formula in absolute angles (their ``q2`` is ``q1 + q2`` here). Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> forward_kinematics(p, (0.0, math.pi / 2)).round(12).tolist()
        [1.0, 0.8]
        >>> forward_kinematics(p, np.zeros((3, 2))).shape
        (3, 2)
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p:
        k = _constants(p)
    a = _pair(q)
    if a is not None:
        q1, q2 = a
        if (q1 - q1) + (q2 - q2) != 0.0:
            _finite_pair(q1, q2, 'q')
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        l1, l2 = k.l1, k.l2
        return _array((l1 * c1 + l2 * (c1 * c2 - s1 * s2), l1 * s1 + l2 * (s1 * c2 + c1 * s2)))
    arr = _batch(q, 'q')
    c1, s1, c12, s12 = _trig_arrays(arr)
    out = np.empty(arr.shape)
    x = out[..., 0]
    y = out[..., 1]
    np.multiply(k.l1, c1, out=x)
    c12 *= k.l2
    x += c12
    np.multiply(k.l1, s1, out=y)
    s12 *= k.l2
    y += s12
    return out


def end_effector_yaw(q):
    """Orientation of link 2 (end effector) from +x: ``q1 + q2`` (rad, not wrapped).

    Returns a float for one configuration, an array of shape ``(...)`` for a batch. Should the
    sum overflow (angles near 1.8e308), the equivalent angle ``atan2(s12, c12)`` in
    ``(-pi, pi]`` is returned instead of inf (``sin``/``cos`` reduce huge angles exactly; a
    remainder by the rounded 2 pi would not).

    Example:
        >>> end_effector_yaw((0.5, 0.25))
        0.75
    """
    a = _pair(q)
    if a is not None:
        _finite_pair(a[0], a[1], 'q')
        yaw = a[0] + a[1]
        if yaw - yaw != 0.0:
            c1, s1, c2, s2 = _cos(a[0]), _sin(a[0]), _cos(a[1]), _sin(a[1])
            yaw = _atan2(s1 * c2 + c1 * s2, c1 * c2 - s1 * s2)
        return yaw
    arr = _batch(q, 'q')
    with np.errstate(over='ignore'):
        yaw = arr[..., 0] + arr[..., 1]
    bad = ~np.isfinite(yaw)
    if bad.any():
        c1, s1, c12, s12 = _trig_arrays(arr[bad])
        yaw[bad] = np.arctan2(s12, c12)
    return yaw


# --------------------------------------------------------------------------- Jacobians

def jacobian(p: ArmParams, q):
    """Jacobian ``J = dE/dq`` (m/rad) of the end-effector position w.r.t. relative angles.

    ``J = [[-l1 s1 - l2 s12, -l2 s12], [l1 c1 + l2 c12, l2 c12]]``, ``det J = l1 l2 sin q2``
    (singular when the arm is stretched or folded). Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> jacobian(p, (0.0, math.pi / 2)).round(12).tolist()
        [[-0.8, -0.8], [1.0, 0.0]]
    """
    k = _CACHE.get(id(p))
    if k is None or k.params is not p:
        k = _constants(p)
    a = _pair(q)
    if a is not None:
        q1, q2 = a
        _finite_pair(q1, q2, 'q')
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        ys = k.l2 * (s1 * c2 + c1 * s2)
        xs = k.l2 * (c1 * c2 - s1 * s2)
        return _array(((-k.l1 * s1 - ys, -ys), (k.l1 * c1 + xs, xs)))
    arr = _batch(q, 'q')
    c1, s1, c12, s12 = _trig_arrays(arr)
    ys = k.l2 * s12
    xs = k.l2 * c12
    out = np.empty(arr.shape[:-1] + (2, 2))
    out[..., 0, 0] = -k.l1 * s1 - ys
    out[..., 0, 1] = -ys
    out[..., 1, 0] = k.l1 * c1 + xs
    out[..., 1, 1] = xs
    return out


def jacobian_absolute(p: ArmParams, theta):
    """Jacobian w.r.t. ABSOLUTE angles: ``J_abs = [[-l1 s_th1, -l2 s_th2], [l1 c_th1, l2 c_th2]]``.

    This is the notes' eq. (2) with the link lengths it omits; ``J = J_abs S`` with
    ``S = [[1, 0], [1, 1]]`` gives :func:`jacobian`. Units m/rad.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> jacobian_absolute(p, (0.0, math.pi / 2)).round(12).tolist()
        [[-0.0, -0.8], [1.0, 0.0]]
    """
    k = _constants(p)
    a = _pair(theta)
    if a is not None:
        _finite_pair(a[0], a[1], 'theta')
        t1, t2 = a
        return _array(((-k.l1 * _sin(t1), -k.l2 * _sin(t2)),
                       (k.l1 * _cos(t1), k.l2 * _cos(t2))))
    arr = _batch(theta, 'theta')
    t1 = arr[..., 0]
    t2 = arr[..., 1]
    out = np.empty(arr.shape[:-1] + (2, 2))
    out[..., 0, 0] = -k.l1 * np.sin(t1)
    out[..., 0, 1] = -k.l2 * np.sin(t2)
    out[..., 1, 0] = k.l1 * np.cos(t1)
    out[..., 1, 1] = k.l2 * np.cos(t2)
    return out


def jacobian_dot(p: ArmParams, q, qd):
    """Time derivative of the Jacobian along ``qd`` (m/(rad s)): ``dJ/dt = sum_i dJ/dq_i qd_i``.

    With ``w12 = qd1 + qd2``: ``Jdot = [[-l1 c1 qd1 - l2 c12 w12, -l2 c12 w12],
    [-l1 s1 qd1 - l2 s12 w12, -l2 s12 w12]]``. The end-effector acceleration is
    ``J qdd + Jdot qd``. Shape ``(2, 2)`` or ``(..., 2, 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> jacobian_dot(p, (0.0, 0.0), (1.0, 0.0)).round(12).tolist()
        [[-1.8, -0.8], [-0.0, -0.0]]
    """
    k = _constants(p)
    v = _both_pairs(q, qd, 'q', 'qd')
    if len(v) == 4:
        q1, q2, v1, v2 = v
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        w12 = v1 + v2
        xs = k.l2 * (c1 * c2 - s1 * s2) * w12
        ys = k.l2 * (s1 * c2 + c1 * s2) * w12
        j11 = -k.l1 * c1 * v1 - xs
        j21 = -k.l1 * s1 * v1 - ys
        return _array(((j11, -xs), (j21, -ys)))
    qa, va = v
    c1, s1, c12, s12 = _trig_arrays(qa)
    v1 = va[..., 0]
    with np.errstate(over='ignore', invalid='ignore'):
        w12 = v1 + va[..., 1]
        xs = k.l2 * c12 * w12
        ys = k.l2 * s12 * w12
        out = np.empty(qa.shape[:-1] + (2, 2))
        out[..., 0, 0] = -k.l1 * c1 * v1 - xs
        out[..., 0, 1] = -xs
        out[..., 1, 0] = -k.l1 * s1 * v1 - ys
        out[..., 1, 1] = -ys
    return out


def end_effector_velocity(p: ArmParams, q, qd):
    """End-effector linear velocity ``xd = J(q) qd`` (m/s) for joint rates ``qd`` (rad/s).

    ``xd = [-(l1 s1 + l2 s12) qd1 - l2 s12 qd2, (l1 c1 + l2 c12) qd1 + l2 c12 qd2]``.
    Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> end_effector_velocity(p, (0.0, math.pi / 2), (1.0, 1.0)).round(12).tolist()
        [-1.6, 1.0]
    """
    k = _constants(p)
    v = _both_pairs(q, qd, 'q', 'qd')
    if len(v) == 4:
        q1, q2, v1, v2 = v
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        w12 = v1 + v2
        vx = -k.l1 * s1 * v1 - k.l2 * (s1 * c2 + c1 * s2) * w12
        vy = k.l1 * c1 * v1 + k.l2 * (c1 * c2 - s1 * s2) * w12
        return _array((vx, vy))
    qa, va = v
    c1, s1, c12, s12 = _trig_arrays(qa)
    v1 = va[..., 0]
    with np.errstate(over='ignore', invalid='ignore'):
        w12 = v1 + va[..., 1]
        out = _stack2(-k.l1 * s1 * v1 - k.l2 * s12 * w12, k.l1 * c1 * v1 + k.l2 * c12 * w12,
                      qa.shape[:-1])
    return out


def _dls(j11, j12, j21, j22, x1, x2, lam2, xp):
    """Damped least squares on the 2x2 J, elementwise (floats or arrays via ``xp``).

    (J^T J + l^2 I)^-1 J^T = (D adj(J) + l^2 J^T) / (D^2 + l^2 T + l^4) with D = det J and
    T = |J|_F^2, using J^T adj(J J^T) = D adj(J); l = 0 gives exactly adj(J) / D = J^-1.
    The effective damping is l_e^2 = max(0, lambda^2 - sigma_min^2), where sigma_min^2 =
    2 D^2 / (T + sqrt(T^2 - 4 D^2)) (the cancellation-free root of s^4 - T s^2 + D^2 = 0).
    Returns the two numerators and the common denominator.
    """
    det = j11 * j22 - j12 * j21
    trace = j11 * j11 + j12 * j12 + j21 * j21 + j22 * j22
    det2 = det * det
    disc = xp.sqrt(xp.maximum(trace * trace - 4.0 * det2, 0.0))
    sigma_min2 = 2.0 * det2 / (trace + disc)
    le2 = xp.maximum(lam2 - sigma_min2, 0.0)
    denom = det2 + le2 * trace + le2 * le2
    num1 = det * (j22 * x1 - j12 * x2) + le2 * (j11 * x1 + j21 * x2)
    num2 = det * (j11 * x2 - j21 * x1) + le2 * (j12 * x1 + j22 * x2)
    return num1, num2, denom


class _MathNs:
    sqrt = staticmethod(_sqrt)
    maximum = staticmethod(max)


def joint_velocity(p: ArmParams, q, xd, damping: float = DEFAULT_DLS_DAMPING):
    """Joint rates (rad/s) for an end-effector velocity ``xd`` (m/s): damped least squares.

    ``qd = J^T (J J^T + l_e^2 I)^-1 xd`` with the variable damping ``l_e^2 = max(0, lambda^2 -
    sigma_min(J)^2)``, ``lambda = damping`` (m). Far from a singularity (``sigma_min >= lambda``)
    this is exactly ``J^-1 xd``; approaching one, the component along the lost direction fades
    to zero (gain ``sigma / lambda^2 <= 1 / lambda``) instead of blowing up, and the damping is
    continuous in q. ``damping = 0`` gives the plain inverse (ValueError where J is singular).
    Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> joint_velocity(p, (0.0, math.pi / 2), (0.0, 1.0)).round(12).tolist()
        [1.0, -1.0]
        >>> joint_velocity(p, (0.0, 0.0), (1.0, 0.0)).tolist()  # stretched: along the link
        [0.0, 0.0]
    """
    damping = float(damping)
    if not (damping >= 0.0 and math.isfinite(damping)):
        raise ValueError(f'damping must be finite and >= 0 (got {damping!r})')
    lam2 = damping * damping
    v = _both_pairs(q, xd, 'q', 'xd')
    if len(v) == 4:
        q1, q2, x1, x2 = v
        k = _constants(p)
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        ys = k.l2 * (s1 * c2 + c1 * s2)
        xs = k.l2 * (c1 * c2 - s1 * s2)
        num1, num2, denom = _dls(-k.l1 * s1 - ys, -ys, k.l1 * c1 + xs, xs, x1, x2, lam2, _MathNs)
        # denom == 0 only with damping == 0 at an exact singularity.
        if denom == 0.0:
            raise ValueError(f'J is singular at q = ({q1!r}, {q2!r}) and damping = 0')
        qd1 = num1 / denom
        qd2 = num2 / denom
        return _array((qd1, qd2))
    qa, xa = v
    jac = jacobian(p, qa)
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        num1, num2, denom = _dls(jac[..., 0, 0], jac[..., 0, 1], jac[..., 1, 0],
                                 jac[..., 1, 1], xa[..., 0], xa[..., 1], lam2, np)
        if not np.all(denom > 0.0):
            raise ValueError('J is singular at some q of the batch and damping = 0')
        out = _stack2(num1 / denom, num2 / denom, qa.shape[:-1])
    return out


def joint_torque_from_force(p: ArmParams, q, force):
    """Static joint torques (N m) balancing a force ``F`` (N) at the end effector: ``J^T F``.

    ``tau1 = -(l1 s1 + l2 s12) Fx + (l1 c1 + l2 c12) Fy``, ``tau2 = -l2 s12 Fx + l2 c12 Fy``.
    In the notes' absolute angles, ``T1 = -l1 Fx sin theta1 + l1 Fy cos theta1`` and
    ``T2 = -l2 Fx sin theta2 + l2 Fy cos theta2``; then ``tau1 = T1 + T2``, ``tau2 = T2``
    (:func:`relative_torque_from_absolute`). Gravity not included. Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> joint_torque_from_force(p, (0.0, 0.0), (0.0, 10.0)).round(12).tolist()
        [18.0, 8.0]
    """
    k = _constants(p)
    v = _both_pairs(q, force, 'q', 'force')
    if len(v) == 4:
        q1, q2, fx, fy = v
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        t2 = k.l2 * (fy * (c1 * c2 - s1 * s2) - fx * (s1 * c2 + c1 * s2))
        t1 = k.l1 * (fy * c1 - fx * s1) + t2
        return _array((t1, t2))
    qa, fa = v
    c1, s1, c12, s12 = _trig_arrays(qa)
    fx = fa[..., 0]
    fy = fa[..., 1]
    with np.errstate(over='ignore', invalid='ignore'):
        t2 = k.l2 * (fy * c12 - fx * s12)
        out = _stack2(k.l1 * (fy * c1 - fx * s1) + t2, t2, qa.shape[:-1])
    return out


# --------------------------------------------------------------------------- inverse kinematics

def _fmt_pair(x: float, y: float) -> str:
    return f'({x:.3f}, {y:.3f})'


def _fmt_two(a: float, b: float) -> tuple[str, str]:
    # Enough digits that a target just past a boundary does not print equal to it.
    sa, sb = f'{a:.3f}', f'{b:.3f}'
    if sa == sb:
        sa, sb = f'{a:.15g}', f'{b:.15g}'
    return sa, sb


def _message(k: _Constants, x: float, y: float, reason: int) -> str:
    if reason == 0:
        return ''
    if reason == IKReason.NON_FINITE:
        return f'target ({x!r}, {y!r}) is not finite'
    r = _hypot(x, y)
    if reason == IKReason.BEYOND_REACH:
        sr, sl = _fmt_two(r, k.reach_max)
        return (f'target {_fmt_pair(x, y)} is {sr} m from the base, beyond the reach '
                f'l1+l2 = {sl} m')
    if reason == IKReason.INSIDE_INNER:
        sr, sl = _fmt_two(r, k.reach_min)
        return (f'target {_fmt_pair(x, y)} is {sr} m from the base, inside the inner radius '
                f'|l1-l2| = {sl} m')
    if k.reach_min > k.boundary_abs:
        return (f'target {_fmt_pair(x, y)} is at the base, inside the inner radius '
                f'|l1-l2| = {k.reach_min:.3f} m')
    return (f'target {_fmt_pair(x, y)} is at the base: with l1 = l2 every q1 reaches it '
            '(q2 = pi), so the direction of link 1 is undefined')


def _ik_special(k: _Constants, x: float, y: float, r2: float):
    """(x, y, r2, reason) to solve for a target off the common path of :func:`_ik_floats`.

    Unreachable targets are solved as if on the nearest boundary (r2 replaced by its square),
    which gives the stretched/folded placeholder pointing at the target.
    """
    if r2 - r2 != 0.0:  # NaN/inf coordinate, or finite ones whose square overflows
        if (x - x) + (y - y) != 0.0:
            return 1.0, 0.0, k.outer_sq, 4
        scale = max(abs(x), abs(y))
        return x / scale, y / scale, k.outer_sq, 1
    if r2 > k.r2_max:
        return x, y, k.outer_sq, 1
    if x == 0.0 and y == 0.0:
        # Direction undefined: use +x, matching clamp_to_workspace's (reach_min, 0).
        return 1.0, 0.0, k.inner_sq, 3
    if r2 < k.r2_min:
        return x, y, k.inner_sq, 2
    return x, y, r2, 0  # a tiny target of an l1 = l2 arm whose r2 underflows


def _ik_floats(k: _Constants, x: float, y: float):
    """(q1_up, q2_up, q1_down, q2_down, reason) for one target, plain floats.

    Law of cosines, c2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2), with 1 + c2 and 1 - c2 formed
    directly from the squared radii, (r^2 - (l1 - l2)^2) / (2 l1 l2) and ((l1 + l2)^2 - r^2) /
    (2 l1 l2), so s2 = sqrt((1 - c2)(1 + c2)) keeps full precision near both boundaries (the
    naive 1 - c2^2 loses half the digits there: 1e-8 m position errors). Clamping r^2 onto the
    annulus clips c2 to [-1, 1]: boundary targets solve exactly. q2 = +-atan2(s2, c2); with
    k1 = l1 + l2 c2 = l2 ((l1 - l2) / l2 + (1 + c2)) and k2 = +-l2 s2, q1 = atan2(y, x) -
    atan2(k2, k1) is one atan2 of the target rotated by -atan2(k2, k1) (scaled by 1 / l2).
    """
    r2 = x * x + y * y
    if not k.r2_lo <= r2 <= k.r2_max:  # the uncommon cases; also taken for NaN
        x, y, r2, reason = _ik_special(k, x, y, r2)
        if reason == 4:
            return 0.0, 0.0, 0.0, 0.0, 4
    else:
        reason = 0
    if r2 > k.outer_sq:  # within the tolerance outside: on the boundary (c2 clipped to 1)
        r2 = k.outer_sq
    elif r2 < k.inner_sq:
        r2 = k.inner_sq
    inv = k.inv_2l1l2
    one_plus = (r2 - k.inner_sq) * inv
    s2 = _sqrt(one_plus * (k.outer_sq - r2) * inv)
    q2 = _atan2(s2, one_plus - 1.0)
    kk = k.d_over_l2 + one_plus
    a = kk * y
    b = s2 * x
    c = kk * x
    d = s2 * y
    q1u = _atan2(a + b, c - d)
    q1d = _atan2(a - b, c + d)
    if q1u == -_PI:
        q1u = _PI
    if q1d == -_PI:
        q1d = _PI
    return q1u, -q2, q1d, q2, reason


def inverse_kinematics_scalar(p: ArmParams, x: float, y: float):
    """Plain-float kernel of :func:`inverse_kinematics`.

    Returns ``(q1_up, q2_up, q1_down, q2_down, reason)`` with ``reason`` an int
    (:class:`IKReason` value); angles in rad, q1 in ``(-pi, pi]``, placeholders as documented
    in :class:`IKSolution` when ``reason != 0``.

    Example:
        >>> [round(v, 12) for v in inverse_kinematics_scalar(ArmParams(l1=1.0, l2=1.0), 1.0, 1.0)]
        [1.570796326795, -1.570796326795, 0.0, 1.570796326795, 0]
    """
    return _ik_floats(_constants(p), float(x), float(y))


def inverse_kinematics(p: ArmParams, x, y) -> IKSolution:
    """Both inverse-kinematics branches for the end-effector target ``(x, y)`` (m).

    ``cos q2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2)``; elbow down ``q2 = +acos(.)``, elbow up
    ``q2 = -acos(.)`` (evaluated as ``atan2(s2, c2)`` for precision near the boundaries);
    ``q1 = atan2(y, x) - atan2(l2 sin q2, l1 + l2 cos q2)``, wrapped to ``(-pi, pi]``. Relative
    angles (rad). This is the notes' derivation with their relative angle ``theta2 - theta1``
    as q2, both signs of the arccosine, and ``atan2`` in place of ``tan^-1(y/x)``.

    Targets beyond ``l1 + l2``, inside ``|l1 - l2|``, at the base, or non-finite are reported in
    ``reason`` / ``message`` with finite placeholder angles (see :class:`IKSolution`); never
    raises for them. Targets within ``BOUNDARY_TOLERANCE * (l1 + l2)`` of a boundary solve
    exactly. ``x`` and ``y`` are floats (one target) or broadcastable arrays (a batch).

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> sol = inverse_kinematics(p, 1.0, 0.8)
        >>> sol.reachable, sol.elbow_down.round(12).tolist(), sol.elbow_up.round(6).tolist()
        (True, [0.0, 1.570796326795], [1.349482, -1.570796])
        >>> bad = inverse_kinematics(p, 2.1, 0.0)
        >>> bad.reason.name, bad.message
        ('BEYOND_REACH', 'target (2.100, 0.000) is 2.100 m from the base, beyond the reach l1+l2 = 1.800 m')
    """  # noqa: E501 - the doctest output line cannot be wrapped
    k = _CACHE.get(id(p))
    if k is None or k.params is not p:
        k = _constants(p)
    if type(x) is float and type(y) is float:
        xf = x
        yf = y
    elif np.ndim(x) == 0 and np.ndim(y) == 0:
        try:
            xf = float(x)
            yf = float(y)
        except (TypeError, ValueError):
            raise ValueError(f'target must be numeric (got x={x!r}, y={y!r})') from None
    else:
        return _ik_batch(k, x, y)
    q1u, q2u, q1d, q2d, reason = _ik_floats(k, xf, yf)
    # Built inline rather than with IKSolution(...): the frozen __init__ costs ~0.4 us.
    sol = _new_object(IKSolution)
    d = sol.__dict__
    d['elbow_up'] = _array((q1u, q2u))
    d['elbow_down'] = _array((q1d, q2d))
    if reason == 0:
        d['reachable'] = True
        d['reason'] = _REASON_OK
        d['message'] = ''
    else:
        d['reachable'] = False
        d['reason'] = _REASONS[reason]
        d['message'] = _message(k, xf, yf, reason)
    return sol


#: Batch IK works through the targets in blocks of this many, with work buffers reused across
#: blocks: ~20 elementwise passes over L2-resident buffers instead of main memory is ~2x faster
#: for large batches (measured: 1e6 targets in ~25 ms instead of ~50 ms). Each block is
#: vectorised; the loop runs once per 8192 targets.
_IK_BLOCK = 8192


def _ik_batch(k: _Constants, x, y) -> IKSolution:
    try:
        xa = np.asarray(x, dtype=np.float64)
        ya = np.asarray(y, dtype=np.float64)
        xa, ya = np.broadcast_arrays(xa, ya)
    except (TypeError, ValueError) as err:
        raise ValueError(f'target x, y must be numeric and broadcastable: {err}') from None
    shape = xa.shape
    xf = xa.ravel()  # a copy only when broadcast or non-contiguous
    yf = ya.ravel()
    n = xf.size
    up = np.empty((n, 2))
    down = np.empty((n, 2))
    reason = np.zeros(n, dtype=np.int8)
    work = np.empty((8, min(n, _IK_BLOCK)))
    # NaN/inf targets and squares overflowing to inf are expected and classified: no warnings.
    with np.errstate(over='ignore', invalid='ignore'):
        for start in range(0, n, _IK_BLOCK):
            stop = min(start + _IK_BLOCK, n)
            _ik_block(k, xf[start:stop], yf[start:stop], up[start:stop], down[start:stop],
                      reason[start:stop], work[:, :stop - start])
    up = up.reshape(shape + (2,))
    down = down.reshape(shape + (2,))
    reason = reason.reshape(shape)
    reachable = reason == 0
    message = ''
    if not reachable.all():
        bad = np.flatnonzero(~reachable.ravel())
        first = np.unravel_index(bad[0], shape)
        index = tuple(int(i) for i in first)
        message = (f'{bad.size} of {reachable.size} targets unreachable; first at index '
                   f'{index}: '
                   f'{_message(k, float(xa[first]), float(ya[first]), int(reason[first]))}')
    return _solution(up, down, reachable, reason, message)


def _ik_block(k: _Constants, x, y, up, down, reason, work) -> None:
    """Vectorised :func:`_ik_floats` on 1-D ``x, y``, writing into ``up, down, reason``."""
    r2, tmp, one_plus, s2, a, b, c, d = work
    np.multiply(x, x, out=r2)
    np.multiply(y, y, out=tmp)
    r2 += tmp
    # Two reductions decide whether the block needs the classification below at all; NaN
    # propagates through max, so a non-finite entry also takes the slow path.
    hi = r2.max()
    lo = r2.min()
    if not (hi <= k.r2_max and lo >= k.r2_lo):
        x, y = _ik_classify(k, x, y, r2, reason, hi, lo)
    # Clamping r2 onto the annulus clips c2 to [-1, 1]: boundary targets (and those within the
    # tolerance outside) solve exactly, unreachable ones give the nearest pose (placeholders).
    np.clip(r2, k.inner_sq, k.outer_sq, out=r2)
    np.subtract(r2, k.inner_sq, out=one_plus)
    one_plus *= k.inv_2l1l2
    np.subtract(k.outer_sq, r2, out=s2)
    s2 *= k.inv_2l1l2  # 1 - c2
    s2 *= one_plus
    np.sqrt(s2, out=s2)
    np.subtract(one_plus, 1.0, out=tmp)  # c2
    q2d = down[:, 1]
    np.arctan2(s2, tmp, out=q2d)
    np.negative(q2d, out=up[:, 1])
    one_plus += k.d_over_l2  # now kk = k1 / l2
    np.multiply(one_plus, y, out=a)
    np.multiply(s2, x, out=b)
    np.multiply(one_plus, x, out=c)
    np.multiply(s2, y, out=d)
    np.add(a, b, out=r2)
    np.subtract(c, d, out=tmp)
    np.arctan2(r2, tmp, out=up[:, 0])
    np.subtract(a, b, out=r2)
    np.add(c, d, out=tmp)
    np.arctan2(r2, tmp, out=down[:, 0])
    # atan2 returns -pi for (-0.0, negative) and where the true angle rounds to -pi.
    for q1 in (up[:, 0], down[:, 0]):
        if q1.min() == -_PI:
            q1[q1 == -_PI] = _PI


def _ik_classify(k: _Constants, x, y, r2, reason, hi: float, lo: float):
    """Reasons for a block with some unreachable, zero or non-finite targets (in place).

    Returns the (x, y) to solve for: the placeholder target (1, 0) for non-finite entries
    (angles (0, 0)) and the direction +x for the base, as :func:`_ik_special`; finite targets
    whose square overflows are rescaled (only their direction matters). Unreachable entries
    need nothing here: clamping r2 onto the annulus afterwards makes their placeholders.
    """
    nonfinite = None
    if not hi < math.inf:  # NaN or inf somewhere: rare, take the slow exact route
        x = x.copy()
        y = y.copy()
        finite = np.isfinite(r2)
        nonfinite = ~(np.isfinite(x) & np.isfinite(y))
        huge = ~finite & ~nonfinite
        if huge.any():
            scale = np.maximum(np.abs(x[huge]), np.abs(y[huge]))
            x[huge] /= scale
            y[huge] /= scale
        x[nonfinite] = 1.0
        y[nonfinite] = 0.0
        r2[~finite] = np.inf  # clamped to the outer circle: stretched towards (x, y)
        lo = r2.min()  # was NaN
    # 1 beyond, 2 inside (mutually exclusive), summed on int8 views of the boolean masks.
    np.copyto(reason, np.greater(r2, k.r2_max).view(np.int8))
    if lo < k.r2_min:
        inside = np.less(r2, k.r2_min).view(np.int8)
        reason += inside
        reason += inside
    if lo == 0.0:
        origin = (x == 0.0) & (y == 0.0)
        if origin.any():
            x = x.copy()
            x[origin] = 1.0  # r2 = 0 is clamped to the inner circle: folded along +x
            reason[origin] = IKReason.AT_ORIGIN
    if nonfinite is not None:
        reason[nonfinite] = IKReason.NON_FINITE
    return x, y


def select_branch(solution: IKSolution, branch: str, q_current=None):
    """Pick one IK branch: ``'up'`` (q2 <= 0), ``'down'`` (q2 >= 0) or ``'nearest'``.

    ``'nearest'`` takes the branch minimising ``max_i |wrap(q_i - q_current_i)|`` (the smallest
    largest single-joint move, differences wrapped to ``(-pi, pi]``); ties go to elbow up.
    ``q_current`` (rad, shape ``(2,)`` or broadcastable to the batch) is required for it.
    Returns a new array ``(2,)`` or ``(..., 2)``; check ``solution.reachable`` separately.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> sol = inverse_kinematics(p, 1.0, 0.8)
        >>> select_branch(sol, 'nearest', (0.1, 1.0)).round(12).tolist()
        [0.0, 1.570796326795]
        >>> select_branch(sol, 'up').round(6).tolist()
        [1.349482, -1.570796]
    """
    if branch == 'up':
        return np.array(solution.elbow_up, dtype=np.float64)
    if branch == 'down':
        return np.array(solution.elbow_down, dtype=np.float64)
    if branch != 'nearest':
        raise ValueError(f"branch must be 'up', 'down' or 'nearest' (got {branch!r})")
    if q_current is None:
        raise ValueError("branch 'nearest' needs q_current (the present joint angles)")
    up = solution.elbow_up
    down = solution.elbow_down
    c = _pair(q_current)
    if c is not None and up.shape == (2,):
        _finite_pair(c[0], c[1], 'q_current')
        u1, u2 = up.tolist()
        d1, d2 = down.tolist()
        rem = math.remainder
        move_up = max(abs(rem(u1 - c[0], _TWO_PI)), abs(rem(u2 - c[1], _TWO_PI)))
        move_down = max(abs(rem(d1 - c[0], _TWO_PI)), abs(rem(d2 - c[1], _TWO_PI)))
        return np.array((d1, d2) if move_down < move_up else (u1, u2))
    qc = _batch(q_current, 'q_current')
    try:
        move_up = np.abs(wrap_angle(up - qc)).max(axis=-1)
        move_down = np.abs(wrap_angle(down - qc)).max(axis=-1)
    except ValueError:
        raise ValueError(f'q_current of shape {qc.shape} does not broadcast to the solution '
                         f'of shape {up.shape}') from None
    pick_down = (move_down < move_up)[..., None]
    return np.where(pick_down, down, up)


def clamp_to_workspace(p: ArmParams, x, y):
    """Nearest point of the reachable annulus ``|l1 - l2| <= |E| <= l1 + l2`` to ``(x, y)`` (m).

    Points outside are moved radially onto the outer circle, points in the hole onto the inner
    circle; reachable points are returned unchanged. The base itself has no direction: it maps to
    ``(reach_min, 0)`` (itself when l1 = l2), the configuration :func:`inverse_kinematics` gives
    as its placeholder. Returns ``(x, y)`` as floats or arrays; non-finite input: ValueError.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> tuple(round(v, 12) for v in clamp_to_workspace(p, 0.0, 3.0))
        (0.0, 1.8)
        >>> clamp_to_workspace(ArmParams(l1=1.0, l2=0.5), 0.0, 0.0)
        (0.5, 0.0)
    """
    k = _constants(p)
    if np.ndim(x) == 0 and np.ndim(y) == 0:
        xf = float(x)
        yf = float(y)
        _finite_pair(xf, yf, 'target')
        r = _hypot(xf, yf)
        if r > k.reach_max:
            s = k.reach_max / r
            return xf * s, yf * s
        if r < k.reach_min:
            if r == 0.0:
                return k.reach_min, 0.0
            s = k.reach_min / r
            return xf * s, yf * s
        return xf, yf
    xa, ya = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    _require_finite(xa, 'x')
    _require_finite(ya, 'y')
    r = np.hypot(xa, ya)
    target_r = np.clip(r, k.reach_min, k.reach_max)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.where(r > 0.0, target_r / r, 1.0)
    at_base = r == 0.0
    return np.where(at_base, k.reach_min, xa * s), np.where(at_base, 0.0, ya * s)
