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
leading shape. Each formula is written once over an array namespace ``xp``: one configuration
runs it on plain floats (``math``, several times faster than numpy for two numbers), a batch on
numpy arrays (no Python loop over its entries). Three scalar fast paths exist because they are
benchmarked and a call costs ~10 % there: IK (``_ik_floats``; batch IK is its vectorised twin
``_ik_block``, through cache-sized blocks of 8192 targets), forward kinematics (inline float
form) and the joint-limit equivalent of an IK answer (``equivalent_within_limits_scalar``), each
pinned to its other form by tests. The ``*_scalar`` kernels take and return plain
floats for hot loops. Derived constants live on the ArmParams (``p.derived``).

Inputs are parsed once, by :mod:`arm2r.inputs`: bad ones raise ``ValueError`` naming the
argument (wrong shape: the last axis must have length 2; strings, bools, integers beyond the
float range, non-finite values). The exception is :func:`inverse_kinematics`, which reports
unreachable and non-finite targets through ``IKSolution.reason`` instead of raising.
cos/sin of ``q1 + q2`` are formed by the addition theorem, so any finite angles give finite
positions; a result too large for a float (velocities near 1e308) comes back as inf, as in
numpy, without a warning.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from arm2r.inputs import as_batch, as_batches, as_number, as_pair
from arm2r.model import ArmParams

__all__ = [
    'BLOCK', 'BOUNDARY_TOLERANCE', 'DEFAULT_DLS_DAMPING', 'IKReason', 'IKSolution',
    'LIMIT_TOLERANCE', 'absolute_from_relative', 'absolute_torque_from_relative',
    'clamp_to_workspace', 'elbow_position', 'end_effector_velocity', 'end_effector_yaw',
    'equivalent_within_limits', 'equivalent_within_limits_scalar', 'forward_kinematics',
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

#: Joint-limit tolerance (rad) of :func:`equivalent_within_limits`: IK clips boundary cosines,
#: so a solution at a limit can differ from it by rounding only.
LIMIT_TOLERANCE = 1e-9

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_array = np.array
_sin, _cos, _atan2, _sqrt, _hypot = math.sin, math.cos, math.atan2, math.sqrt, math.hypot


class IKReason(enum.IntEnum):
    """Outcome of :func:`inverse_kinematics` for one target."""

    OK = 0
    BEYOND_REACH = 1  # |target| > l1 + l2
    INSIDE_INNER = 2  # |target| < |l1 - l2|
    AT_ORIGIN = 3  # target at the base of an arm with l1 != l2 (inside the hole, no direction)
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

    The base of an arm with ``l1 = l2`` (within :data:`BOUNDARY_TOLERANCE`) is reachable folded,
    with any q1: the solution is ``q1 = 0``, ``q2 = -pi`` (up) / ``+pi`` (down).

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
    """Numbers derived from one ArmParams (``p.derived(_Constants)``): made once per arm."""

    __slots__ = ('l1', 'l2', 'd_over_l2', 'outer_sq', 'inner_sq', 'inv_2l1l2', 'reach_max',
                 'reach_min', 'r2_max', 'r2_min', 'r2_lo', 'boundary_abs', 'has_hole',
                 'q1_min', 'q1_max', 'q2_min', 'q2_max')

    def __init__(self, p: ArmParams) -> None:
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
        # No hole when l1 == l2 (or within the tolerance): r2 < -1 never holds, and the base is
        # a reachable (folded) target.
        self.has_hole = self.reach_min > tol
        self.r2_min = (self.reach_min - tol) ** 2 if self.has_hole else -1.0
        # Lower end of the common IK path: also excludes r2 == 0 (the base, or underflow).
        self.r2_lo = self.r2_min if self.r2_min > 0.0 else 5e-324
        self.q1_min, self.q1_max = p.q1_min, p.q1_max
        self.q2_min, self.q2_max = p.q2_min, p.q2_max


def _constants(p: ArmParams) -> _Constants:
    try:
        return p.derived(_Constants)
    except AttributeError:
        raise _not_an_arm(p) from None


def _not_an_arm(p) -> TypeError:
    return TypeError(f'p must be an arm2r.model.ArmParams (got {type(p).__name__})')


# --------------------------------------------------------------------------- input parsing
# Every public function parses its arguments once with arm2r.inputs: one configuration comes
# back as two floats (the math path), anything batch-shaped as a float64 array (the numpy path).

def _two_args(u, v, u_name: str, v_name: str):
    """Two pairs of floats, or two batch arrays broadcast against each other."""
    a = as_pair(u_name, u)
    b = as_pair(v_name, v)
    if a is not None and b is not None:
        return a, b
    ua, va = as_batches((u_name, v_name), (u, v))
    return ua, va


def _coordinate(name: str, value) -> float:
    """A target coordinate as a float: NaN and infinities pass (IK reports them by reason)."""
    if isinstance(value, float):
        return float(value)
    return as_number(name, value, finite=False)


def _coordinates(name: str, value) -> np.ndarray:
    """Target coordinates of any shape as float64 (non-finite values pass), or ValueError."""
    arr = np.asarray(value)
    if arr.dtype.kind not in 'iuf':
        if arr.dtype.kind != 'O':
            raise ValueError(f'{name} must be numbers, not an array of {arr.dtype}')
        flat = [_coordinate(name, v) for v in arr.ravel().tolist()]
        return np.array(flat, dtype=np.float64).reshape(arr.shape)
    return arr.astype(np.float64, copy=False)


def _stack2(a, b, shape) -> np.ndarray:
    out = np.empty(shape + (2,))
    out[..., 0] = a
    out[..., 1] = b
    return out


def _integral(rounding):
    # math.ceil/floor/round return ints and refuse infinities (infinite joint limits).
    def as_float(v: float) -> float:
        return float(rounding(v)) if v - v == 0.0 else v
    return staticmethod(as_float)


class _MathNs:
    """The few array-namespace functions the shared formulas use, on plain floats."""

    cos = staticmethod(_cos)
    sin = staticmethod(_sin)
    sqrt = staticmethod(_sqrt)
    abs = staticmethod(abs)
    maximum = staticmethod(max)
    minimum = staticmethod(min)
    ceil = _integral(math.ceil)
    floor = _integral(math.floor)
    rint = _integral(round)  # half to even, as numpy

    @staticmethod
    def where(condition: bool, a: float, b: float) -> float:
        return a if condition else b


# --------------------------------------------------------------------------- angle conventions

def wrap_angle(angle):
    """Wrap an angle (rad) into ``(-pi, pi]``: ``angle - 2 pi k`` for the right integer k.

    Accepts a finite number or an array of any shape (non-finite entries stay non-finite).

    Example:
        >>> round(wrap_angle(3.5 * math.pi), 12), wrap_angle(-math.pi) == math.pi
        (-1.570796326795, True)
    """
    if np.ndim(angle) == 0 and not isinstance(angle, np.ndarray):
        w = math.remainder(as_number('angle', angle), _TWO_PI)  # exact, in [-pi, pi]
        return _PI if w <= -_PI else w
    a = _coordinates('angle', angle)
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
    a = as_pair('q', q)
    if a is not None:
        return _array((a[0], a[0] + a[1]))
    arr = as_batch('q', q)
    return _stack2(arr[..., 0], arr[..., 0] + arr[..., 1], arr.shape[:-1])


def relative_from_absolute(theta):
    """Relative joint angles from absolute link angles: ``q1 = theta1, q2 = theta2 - theta1``.

    Inverse of :func:`absolute_from_relative` (rad, no wrapping). Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> relative_from_absolute((0.5, 0.75)).tolist()
        [0.5, 0.25]
    """
    a = as_pair('theta', theta)
    if a is not None:
        return _array((a[0], a[1] - a[0]))
    arr = as_batch('theta', theta)
    return _stack2(arr[..., 0], arr[..., 1] - arr[..., 0], arr.shape[:-1])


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
    a = as_pair('tau_abs', tau_abs)
    if a is not None:
        return _array((a[0] + a[1], a[1]))
    arr = as_batch('tau_abs', tau_abs)
    return _stack2(arr[..., 0] + arr[..., 1], arr[..., 1], arr.shape[:-1])


def absolute_torque_from_relative(tau):
    """Generalised forces of the absolute angles from joint torques: ``T = (tau1 - tau2, tau2)``.

    Inverse of :func:`relative_torque_from_absolute` (``T = S^-T tau``). Units N m.

    Example:
        >>> absolute_torque_from_relative((3.0, 2.0)).tolist()
        [1.0, 2.0]
    """
    a = as_pair('tau', tau)
    if a is not None:
        return _array((a[0] - a[1], a[1]))
    arr = as_batch('tau', tau)
    return _stack2(arr[..., 0] - arr[..., 1], arr[..., 1], arr.shape[:-1])


# --------------------------------------------------------------------------- forward kinematics
# Each formula below is written once over an array namespace ``xp`` (``math`` or ``_MathNs`` for
# one configuration, numpy for a batch). cos(q1 + q2) and sin(q1 + q2) are always formed as
# c1 c2 - s1 s2 and s1 c2 + c1 s2: the same four trigonometric calls as cos/sin of the sum, and
# finite for every finite q (q1 + q2 itself overflows to inf for angles near 1.8e308, and
# sin(inf) is a math domain error).

def _trig(q1, q2, xp):
    """``(c1, s1, c12, s12)`` of relative angles q1, q2 (rad), by the addition theorem."""
    c1 = xp.cos(q1)
    s1 = xp.sin(q1)
    c2 = xp.cos(q2)
    s2 = xp.sin(q2)
    return c1, s1, c1 * c2 - s1 * s2, s1 * c2 + c1 * s2


def _trig_arrays(arr: np.ndarray):
    return _trig(arr[..., 0], arr[..., 1], np)


def _tip(k: _Constants, q1, q2, xp):
    """End effector ``(l1 c1 + l2 c12, l1 s1 + l2 s12)`` (m) at relative angles q1, q2 (rad)."""
    c1 = xp.cos(q1)
    s1 = xp.sin(q1)
    c2 = xp.cos(q2)
    s2 = xp.sin(q2)
    l1 = k.l1
    l2 = k.l2
    return l1 * c1 + l2 * (c1 * c2 - s1 * s2), l1 * s1 + l2 * (s1 * c2 + c1 * s2)


def _jacobian_entries(k: _Constants, q1, q2, xp):
    """``(J11, J12, J21, J22)``: ``J = [[-l1 s1 - l2 s12, -l2 s12], [l1 c1 + l2 c12, l2 c12]]``."""
    c1 = xp.cos(q1)
    s1 = xp.sin(q1)
    c2 = xp.cos(q2)
    s2 = xp.sin(q2)
    ys = k.l2 * (s1 * c2 + c1 * s2)
    xs = k.l2 * (c1 * c2 - s1 * s2)
    return -k.l1 * s1 - ys, -ys, k.l1 * c1 + xs, xs


def elbow_position(p: ArmParams, q):
    """Position of the elbow (joint 2) in ``base_link``: ``[l1 c1, l1 s1]`` (m).

    ``q`` relative angles (rad), shape ``(2,)`` or ``(..., 2)``; output the same shape.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> elbow_position(p, (math.pi / 2, 0.3)).round(12).tolist()
        [0.0, 1.0]
    """
    k = _constants(p)
    a = as_pair('q', q)
    if a is not None:
        return _array((k.l1 * _cos(a[0]), k.l1 * _sin(a[0])))
    arr = as_batch('q', q)
    q1 = arr[..., 0]
    return _stack2(k.l1 * np.cos(q1), k.l1 * np.sin(q1), arr.shape[:-1])


def forward_kinematics_scalar(p: ArmParams, q1: float, q2: float) -> tuple[float, float]:
    """Plain-float kernel of :func:`forward_kinematics`: ``(x, y)`` of the end effector (m).

    For hot loops that hold floats already: no parsing (``math`` raises for infinite angles,
    NaN propagates). This and the single-configuration path of :func:`forward_kinematics` are
    the module's one scalar fast path besides IK: the formula of ``_tip`` written inline (a
    call less is ~10 % of a call here, and both are benchmarked), pinned to ``_tip`` by
    test_kinematics (equal but for the last bit numpy's and math's sine may differ in).

    Example:
        >>> forward_kinematics_scalar(ArmParams(l1=1.0, l2=0.8), 0.0, 0.0)
        (1.8, 0.0)
    """
    try:  # p.derived inline, not through _constants: one call less on the benchmarked paths
        k = p.derived(_Constants)
    except AttributeError:
        raise _not_an_arm(p) from None
    c1 = _cos(q1)
    s1 = _sin(q1)
    c2 = _cos(q2)
    s2 = _sin(q2)
    l1 = k.l1
    l2 = k.l2
    return l1 * c1 + l2 * (c1 * c2 - s1 * s2), l1 * s1 + l2 * (s1 * c2 + c1 * s2)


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
    try:
        k = p.derived(_Constants)
    except AttributeError:
        raise _not_an_arm(p) from None
    a = as_pair('q', q)
    if a is not None:
        q1, q2 = a  # the scalar fast path (see forward_kinematics_scalar)
        c1 = _cos(q1)
        s1 = _sin(q1)
        c2 = _cos(q2)
        s2 = _sin(q2)
        l1 = k.l1
        l2 = k.l2
        return _array((l1 * c1 + l2 * (c1 * c2 - s1 * s2), l1 * s1 + l2 * (s1 * c2 + c1 * s2)))
    arr = as_batch('q', q)
    flat = arr.reshape(-1, 2)
    out = np.empty(flat.shape)
    # In blocks (BLOCK): the formula's temporaries stay in the cache (~20 % for 1e5).
    for start in range(0, len(flat), BLOCK):
        block = flat[start:start + BLOCK]
        out[start:start + BLOCK, 0], out[start:start + BLOCK, 1] = _tip(
            k, block[:, 0], block[:, 1], np)
    return out.reshape(arr.shape)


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
    a = as_pair('q', q)
    if a is not None:
        yaw = a[0] + a[1]
        if yaw - yaw != 0.0:
            _c1, _s1, c12, s12 = _trig(a[0], a[1], math)
            yaw = _atan2(s12, c12)
        return yaw
    arr = as_batch('q', q)
    with np.errstate(over='ignore'):
        yaw = arr[..., 0] + arr[..., 1]
    bad = ~np.isfinite(yaw)
    if bad.any():
        _c1, _s1, c12, s12 = _trig_arrays(arr[bad])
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
    try:
        k = p.derived(_Constants)
    except AttributeError:
        raise _not_an_arm(p) from None
    a = as_pair('q', q)
    if a is not None:
        j11, j12, j21, j22 = _jacobian_entries(k, a[0], a[1], math)
        return _array(((j11, j12), (j21, j22)))
    arr = as_batch('q', q)
    return _jacobian_array(_jacobian_entries(k, arr[..., 0], arr[..., 1], np), arr.shape[:-1])


def _jacobian_array(entries, shape) -> np.ndarray:
    out = np.empty(shape + (2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = entries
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
    a = as_pair('theta', theta)
    if a is not None:
        t1, t2, xp, shape = a[0], a[1], _MathNs, None
    else:
        arr = as_batch('theta', theta)
        t1, t2, xp, shape = arr[..., 0], arr[..., 1], np, arr.shape[:-1]
    entries = (-k.l1 * xp.sin(t1), -k.l2 * xp.sin(t2), k.l1 * xp.cos(t1), k.l2 * xp.cos(t2))
    if shape is None:
        return _array((entries[:2], entries[2:]))
    return _jacobian_array(entries, shape)


def _jacobian_dot_entries(k: _Constants, c1, s1, c12, s12, v1, v2):
    """``dJ/dt`` along ``qd = (v1, v2)``: with ``w12 = v1 + v2``, ``[[-l1 c1 v1 - l2 c12 w12,
    -l2 c12 w12], [-l1 s1 v1 - l2 s12 w12, -l2 s12 w12]]``."""
    w12 = v1 + v2
    xs = k.l2 * c12 * w12
    ys = k.l2 * s12 * w12
    return -k.l1 * c1 * v1 - xs, -xs, -k.l1 * s1 * v1 - ys, -ys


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
    a, v = _two_args(q, qd, 'q', 'qd')
    if type(a) is tuple:
        e = _jacobian_dot_entries(k, *_trig(a[0], a[1], math), v[0], v[1])
        return _array((e[:2], e[2:]))
    with np.errstate(over='ignore', invalid='ignore'):
        e = _jacobian_dot_entries(k, *_trig_arrays(a), v[..., 0], v[..., 1])
        return _jacobian_array(e, a.shape[:-1])


def end_effector_velocity(p: ArmParams, q, qd):
    """End-effector linear velocity ``xd = J(q) qd`` (m/s) for joint rates ``qd`` (rad/s).

    ``xd = [J11 qd1 + J12 qd2, J21 qd1 + J22 qd2]`` with J of :func:`jacobian`.
    Shape ``(2,)`` or ``(..., 2)``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> end_effector_velocity(p, (0.0, math.pi / 2), (1.0, 1.0)).round(12).tolist()
        [-1.6, 1.0]
    """
    return _jacobian_times(p, q, qd, 'qd', transpose=False)


def _jacobian_times(p: ArmParams, q, v, name: str, transpose: bool):
    """``J(q) v``, or ``J(q)^T v`` with ``transpose``, over floats or arrays (``v`` is called
    ``name`` in errors): the product of :func:`end_effector_velocity` and
    :func:`joint_torque_from_force`. ``J^T`` swaps J12 and J21, so both are
    ``[J11 v1 + J12 v2, J21 v1 + J22 v2]`` with the same operations in the same order."""
    k = _constants(p)
    a, v = _two_args(q, v, 'q', name)
    if type(a) is tuple:
        j11, j12, j21, j22 = _jacobian_entries(k, a[0], a[1], math)
        if transpose:
            j12, j21 = j21, j12
        return _array((j11 * v[0] + j12 * v[1], j21 * v[0] + j22 * v[1]))
    j11, j12, j21, j22 = _jacobian_entries(k, a[..., 0], a[..., 1], np)
    if transpose:
        j12, j21 = j21, j12
    v1 = v[..., 0]
    v2 = v[..., 1]
    with np.errstate(over='ignore', invalid='ignore'):
        return _stack2(j11 * v1 + j12 * v2, j21 * v1 + j22 * v2, a.shape[:-1])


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
    damping = as_number('damping', damping)
    if not damping >= 0.0:
        raise ValueError(f'damping must be >= 0 (got {damping!r})')
    lam2 = damping * damping
    k = _constants(p)
    a, v = _two_args(q, xd, 'q', 'xd')
    if type(a) is tuple:
        j = _jacobian_entries(k, a[0], a[1], math)
        num1, num2, denom = _dls(*j, v[0], v[1], lam2, _MathNs)
        # denom == 0 only with damping == 0 at an exact singularity.
        if denom == 0.0:
            raise ValueError(f'J is singular at q = ({a[0]!r}, {a[1]!r}) and damping = 0')
        return _array((num1 / denom, num2 / denom))
    j = _jacobian_entries(k, a[..., 0], a[..., 1], np)
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        num1, num2, denom = _dls(*j, v[..., 0], v[..., 1], lam2, np)
        if not np.all(denom > 0.0):
            raise ValueError('J is singular at some q of the batch and damping = 0')
        return _stack2(num1 / denom, num2 / denom, a.shape[:-1])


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
    return _jacobian_times(p, q, force, 'force', transpose=True)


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
    return (f'target {_fmt_pair(x, y)} is at the base, inside the inner radius '
            f'|l1-l2| = {k.reach_min:.3f} m')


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
        if x == 0.0 and y == 0.0 and not k.has_hole:
            return 0.0, -_PI, 0.0, _PI, 0  # folded at the base; q1 is free, 0 by convention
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

    Takes two floats (no parsing) and returns ``(q1_up, q2_up, q1_down, q2_down, reason)`` with
    ``reason`` an int (:class:`IKReason` value); angles in rad, q1 in ``(-pi, pi]``,
    placeholders as documented in :class:`IKSolution` when ``reason != 0``.

    Example:
        >>> [round(v, 12) for v in inverse_kinematics_scalar(ArmParams(l1=1.0, l2=1.0), 1.0, 1.0)]
        [1.570796326795, -1.570796326795, 0.0, 1.570796326795, 0]
    """
    return _ik_floats(_constants(p), x, y)


def inverse_kinematics(p: ArmParams, x, y) -> IKSolution:
    """Both inverse-kinematics branches for the end-effector target ``(x, y)`` (m).

    ``cos q2 = (x^2 + y^2 - l1^2 - l2^2) / (2 l1 l2)``; elbow down ``q2 = +acos(.)``, elbow up
    ``q2 = -acos(.)`` (evaluated as ``atan2(s2, c2)`` for precision near the boundaries);
    ``q1 = atan2(y, x) - atan2(l2 sin q2, l1 + l2 cos q2)``, wrapped to ``(-pi, pi]``. Relative
    angles (rad). This is the notes' derivation with their relative angle ``theta2 - theta1``
    as q2, both signs of the arccosine, and ``atan2`` in place of ``tan^-1(y/x)``.

    Targets beyond ``l1 + l2``, inside ``|l1 - l2|`` (the base of an arm with ``l1 != l2``), or
    non-finite are reported in ``reason`` / ``message`` with finite placeholder angles (see
    :class:`IKSolution`); never raises for them. Targets within ``BOUNDARY_TOLERANCE * (l1 +
    l2)`` of a boundary solve exactly. ``x`` and ``y`` are numbers (one target) or
    broadcastable arrays (a batch); anything else is a ValueError naming ``x`` or ``y``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> sol = inverse_kinematics(p, 1.0, 0.8)
        >>> sol.reachable, sol.elbow_down.round(12).tolist(), sol.elbow_up.round(6).tolist()
        (True, [0.0, 1.570796326795], [1.349482, -1.570796])
        >>> bad = inverse_kinematics(p, 2.1, 0.0)
        >>> bad.reason.name, bad.message
        ('BEYOND_REACH', 'target (2.100, 0.000) is 2.100 m from the base, beyond the reach l1+l2 = 1.800 m')
    """  # noqa: E501 - the doctest output line cannot be wrapped
    try:
        k = p.derived(_Constants)
    except AttributeError:
        raise _not_an_arm(p) from None
    if type(x) is float and type(y) is float:
        xf = x
        yf = y
    elif np.ndim(x) == 0 and np.ndim(y) == 0:
        xf = _coordinate('x', x)
        yf = _coordinate('y', y)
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


#: Batch IK and batch FK work through their entries in blocks of this many (IK with work buffers
#: reused across blocks): ~20 elementwise passes over L2-resident buffers instead of main memory
#: is ~2x faster for large batches (measured: 1e6 IK targets in ~25 ms instead of ~50 ms). Each
#: block is vectorised; the loop runs once per 8192 entries.
BLOCK = 8192


def _ik_batch(k: _Constants, x, y) -> IKSolution:
    xa = _coordinates('x', x)
    ya = _coordinates('y', y)
    try:
        xa, ya = np.broadcast_arrays(xa, ya)
    except ValueError:
        raise ValueError(f'target x of shape {xa.shape} and y of shape {ya.shape} are not '
                         'broadcastable') from None
    shape = xa.shape
    xf = xa.ravel()  # a copy only when broadcast or non-contiguous
    yf = ya.ravel()
    n = xf.size
    up = np.empty((n, 2))
    down = np.empty((n, 2))
    reason = np.zeros(n, dtype=np.int8)
    work = np.empty((8, min(n, BLOCK)))
    # NaN/inf targets and squares overflowing to inf are expected and classified: no warnings.
    with np.errstate(over='ignore', invalid='ignore'):
        for start in range(0, n, BLOCK):
            stop = min(start + BLOCK, n)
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
    base = None
    if not (hi <= k.r2_max and lo >= k.r2_lo):
        x, y, base = _ik_classify(k, x, y, r2, reason, hi, lo)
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
    if base is not None:  # folded at the base, as in _ik_floats
        up[base] = (0.0, -_PI)
        down[base] = (0.0, _PI)


def _ik_classify(k: _Constants, x, y, r2, reason, hi: float, lo: float):
    """Reasons for a block with some unreachable, zero or non-finite targets (in place).

    Returns the (x, y) to solve for: the placeholder target (1, 0) for non-finite entries
    (angles (0, 0)) and the direction +x for the base, as :func:`_ik_special`; finite targets
    whose square overflows are rescaled (only their direction matters). Unreachable entries
    need nothing here: clamping r2 onto the annulus afterwards makes their placeholders. The
    third value is the mask of base targets of an arm without a hole (reachable, folded), or
    None.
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
    base = None
    if lo == 0.0:
        origin = (x == 0.0) & (y == 0.0)
        if origin.any():
            x = x.copy()
            x[origin] = 1.0  # r2 = 0 is clamped to the inner circle: folded along +x
            if k.has_hole:
                reason[origin] = IKReason.AT_ORIGIN
            else:
                base = origin
    if nonfinite is not None:
        reason[nonfinite] = IKReason.NON_FINITE
    return x, y, base


def equivalent_within_limits(angle, reference, lower, upper):
    """The angle ``angle + 2 pi k`` (rad) closest to ``reference`` inside ``[lower, upper]``.

    Rotations by 2 pi are the same arm configuration, but joint limits are on the unwrapped
    angle: this picks the representative a joint at ``reference`` reaches with the smallest
    move without leaving its limits (:data:`LIMIT_TOLERANCE` outside counts as at the limit,
    and the result is clipped onto it). NaN where no representative is inside. Floats give a
    float; arrays broadcast (e.g. ``(..., 2)`` angles against per-joint limits of shape ``(2,)``).

    Example:
        >>> round(equivalent_within_limits(-3.0, 3.0, -6.3, 6.3), 6)
        3.283185
        >>> equivalent_within_limits(-2.9, 3.1, -math.pi, math.pi)  # the elbow cannot wrap
        -2.9
        >>> math.isnan(equivalent_within_limits(0.5, 0.0, 1.0, 2.0))
        True
    """
    if all(np.ndim(v) == 0 for v in (angle, reference, lower, upper)):
        return _equivalent(as_number('angle', angle), as_number('reference', reference),
                           as_number('lower', lower, finite=False),
                           as_number('upper', upper, finite=False), _MathNs)
    return _equivalent(*(_coordinates(name, v) for name, v in (
        ('angle', angle), ('reference', reference), ('lower', lower), ('upper', upper))), np)


def equivalent_within_limits_scalar(angle: float, reference: float, lower: float,
                                    upper: float) -> float:
    """Plain-float kernel of :func:`equivalent_within_limits` (rad), for hot loops that hold
    floats already (IK answers: four per request): no parsing, ``_equivalent``'s formula written
    inline on ``math`` (~4x faster than through ``_MathNs``; one of the module's scalar fast
    paths, pinned to the public function bit for bit by test_ik). ``angle`` and ``reference``
    finite, ``lower`` and ``upper`` may be infinite; NaN where no representative is inside.

    Example:
        >>> round(equivalent_within_limits_scalar(-3.0, 3.0, -6.3, 6.3), 6)
        3.283185
    """
    d = (reference - angle) / _TWO_PI
    nearest = angle + _TWO_PI * (float(round(d)) if d - d == 0.0 else d)
    # Inside the limits (an IK answer's usual case) the nearest representative is the answer:
    # then first <= nearest <= last and both clips below return it unchanged. Exact while the
    # angles are small enough that every rounding (~1e-13 rad below 1e3 rad) stays under
    # LIMIT_TOLERANCE, which first and last are widened by.
    if lower <= nearest <= upper and -1e3 < angle < 1e3 and -1e3 < reference < 1e3:
        return nearest
    # as _MathNs: ceil/floor/round of a finite quotient, an infinite one unchanged
    d = (lower - LIMIT_TOLERANCE - angle) / _TWO_PI
    first = angle + _TWO_PI * (float(math.ceil(d)) if d - d == 0.0 else d)
    d = (upper + LIMIT_TOLERANCE - angle) / _TWO_PI
    last = angle + _TWO_PI * (float(math.floor(d)) if d - d == 0.0 else d)
    if not first <= last:
        return math.nan
    return min(max(min(max(nearest, first), last), lower), upper)


def _equivalent(a, ref, lo, hi, xp):
    """:func:`equivalent_within_limits` over ``xp``: the representatives inside the limits are
    a + 2 pi n for n from ``first`` to ``last``; the nearest of them to the reference is the
    overall nearest one clipped to that range."""
    first = a + _TWO_PI * xp.ceil((lo - LIMIT_TOLERANCE - a) / _TWO_PI)
    last = a + _TWO_PI * xp.floor((hi + LIMIT_TOLERANCE - a) / _TWO_PI)
    nearest = a + _TWO_PI * xp.rint((ref - a) / _TWO_PI)
    out = xp.minimum(xp.maximum(nearest, first), last)
    return xp.where(first <= last, xp.minimum(xp.maximum(out, lo), hi), math.nan)


def _largest_move(b1, b2, c1, c2, k: _Constants, xp):
    """max_i |e_i - c_i| from joint angles (c1, c2) to branch (b1, b2), e_i the equivalent of
    b_i within the joint limits; infinity where a joint has none."""
    m1 = xp.abs(_equivalent(b1, c1, k.q1_min, k.q1_max, xp) - c1)
    m2 = xp.abs(_equivalent(b2, c2, k.q2_min, k.q2_max, xp) - c2)
    return xp.maximum(xp.where(m1 == m1, m1, math.inf), xp.where(m2 == m2, m2, math.inf))


_DEFAULT_ARM = ArmParams()


def select_branch(solution: IKSolution, branch: str, q_current=None, *,
                  p: ArmParams | None = None):
    """Pick one IK branch: ``'up'`` (q2 <= 0), ``'down'`` (q2 >= 0) or ``'nearest'``.

    ``'nearest'`` takes the branch with the smallest largest single-joint move from
    ``q_current`` within the joint limits of ``p`` (default: those of ``ArmParams()``, q1 in
    [-2 pi, 2 pi], q2 in [-pi, pi]): joint i moves ``|e_i - q_current_i|`` with ``e_i`` the
    :func:`equivalent_within_limits` of the branch angle, so a joint turns the short way round
    only where its limits allow the wrapped angle (the elbow never wraps across +-pi with the
    default limits), and a branch with no representative inside the limits scores infinity.
    Ties go to elbow up, in the single and the batch path alike (one computation for both).
    ``q_current`` (rad, shape ``(2,)`` or broadcastable to the batch) is required for it.
    Returns a new array ``(2,)`` or ``(..., 2)`` of the solution's angles; check
    ``solution.reachable`` separately.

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
    k = _constants(_DEFAULT_ARM if p is None else p)
    up = solution.elbow_up
    down = solution.elbow_down
    c = as_pair('q_current', q_current)
    if c is not None and np.shape(up) == (2,):
        u1, u2 = up.tolist()
        d1, d2 = down.tolist()
        pick_down = _largest_move(d1, d2, c[0], c[1], k, _MathNs) < _largest_move(
            u1, u2, c[0], c[1], k, _MathNs)
        return np.array((d1, d2) if pick_down else (u1, u2))
    qc = as_batch('q_current', q_current)
    try:
        up, down, qc = np.broadcast_arrays(up, down, qc)
    except ValueError:
        raise ValueError(f'q_current of shape {qc.shape} does not broadcast to the solution '
                         f'of shape {up.shape}') from None
    c1 = qc[..., 0]
    c2 = qc[..., 1]
    with np.errstate(invalid='ignore'):
        pick_down = _largest_move(down[..., 0], down[..., 1], c1, c2, k, np) < _largest_move(
            up[..., 0], up[..., 1], c1, c2, k, np)
    return np.where(pick_down[..., None], down, up)


def clamp_to_workspace(p: ArmParams, x, y):
    """Nearest point of the reachable annulus ``|l1 - l2| <= |E| <= l1 + l2`` to ``(x, y)`` (m).

    Points outside are moved radially onto the outer circle, points in the hole onto the inner
    circle; reachable points are returned unchanged. The base itself has no direction: it maps to
    ``(reach_min, 0)`` (itself when l1 = l2), the configuration :func:`inverse_kinematics` gives
    as its placeholder. Returns ``(x, y)`` as floats or arrays; non-numbers and non-finite input:
    ValueError naming ``x`` or ``y``.

    Example:
        >>> p = ArmParams(l1=1.0, l2=0.8)
        >>> tuple(round(v, 12) for v in clamp_to_workspace(p, 0.0, 3.0))
        (0.0, 1.8)
        >>> clamp_to_workspace(ArmParams(l1=1.0, l2=0.5), 0.0, 0.0)
        (0.5, 0.0)
    """
    k = _constants(p)
    if np.ndim(x) == 0 and np.ndim(y) == 0:
        xf = as_number('x', x)
        yf = as_number('y', y)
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
    xa, ya = np.broadcast_arrays(_coordinates('x', x), _coordinates('y', y))
    for name, arr in (('x', xa), ('y', ya)):
        if not np.isfinite(arr).all():
            raise ValueError(f'{name} must be finite (got {arr[~np.isfinite(arr)][0]!r})')
    r = np.hypot(xa, ya)
    target_r = np.clip(r, k.reach_min, k.reach_max)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.where(r > 0.0, target_r / r, 1.0)
    at_base = r == 0.0
    return np.where(at_base, k.reach_min, xa * s), np.where(at_base, 0.0, ya * s)
