"""Control laws of the 2R arm (ROS-free, numpy only): one function, one formula.

Conventions (as everywhere in arm2r): SI units, radians, RELATIVE joint angles (``q1`` of link 1
from +x, ``q2`` of link 2 relative to link 1), forces in the x-y plane of ``base_link``, torques
about +z. The model terms (Jacobian ``J(q)``, gravity torque ``g(q)``, mass matrix ``M(q)``,
forward kinematics) come from :mod:`arm2r.kinematics` and :mod:`arm2r.dynamics`; nothing here
recomputes them.

The torque laws accept one configuration (sequences or arrays of shape (2,)) and then take a
plain-float fast path (the controller runs them once per joint state), or batches of shape
(..., 2) (vectorised with numpy broadcasting, no Python loop). Gains and limits are scalars or
per-joint / per-axis pairs.

:class:`MinimumJerkPath` is the joint reference generator of the controller's ``joint`` mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from arm2r.dynamics import (
    gravity_vector,
    gravity_vector_scalar,
    mass_matrix,
    mass_matrix_scalar,
)
from arm2r.kinematics import forward_kinematics, jacobian, joint_torque_from_force
from arm2r.model import ArmParams

ArrayLike = Sequence[float] | np.ndarray | float

#: Peak speed of the rest-to-rest quintic per unit of (distance / duration): the velocity
#: 30 tau^2 (1 - tau)^2 dq / T peaks at tau = 1/2 with 15/8 dq / T.
REST_TO_REST_PEAK_FACTOR = 15.0 / 8.0


def _as_pair(value: object) -> tuple[float, float] | None:
    """Two plain floats for one pair (or a scalar, broadcast), None for anything batch-shaped.

    Cheap type checks first: the controller calls the laws once per joint state, and
    ``np.ndim`` on a tuple costs more than the law itself.
    """
    kind = type(value)
    if kind is tuple or kind is list:
        if len(value) != 2:  # type: ignore[arg-type]
            return None
        a, b = value  # type: ignore[misc]
        if type(a) is float and type(b) is float:
            return a, b
        try:
            return float(a), float(b)
        except TypeError:  # nested sequences: a batch
            return None
    if kind is float or kind is int:
        return float(value), float(value)  # type: ignore[arg-type]
    if kind is np.ndarray:
        if value.shape == (2,):  # type: ignore[union-attr]
            a, b = value.tolist()  # type: ignore[union-attr]
            return float(a), float(b)
        if value.ndim == 0:  # type: ignore[union-attr]
            return float(value), float(value)  # type: ignore[arg-type]
        return None
    if isinstance(value, (int, float, np.number)) and not isinstance(value, bool):
        return float(value), float(value)  # type: ignore[arg-type]
    return None


def _pairs(*values: object) -> list[tuple[float, float]] | None:
    """Every value as a float pair (one configuration), or None if any is a batch."""
    out = []
    for value in values:
        pair = _as_pair(value)
        if pair is None:
            return None
        out.append(pair)
    return out


# --------------------------------------------------------------------------- torque laws

def wrench_torque(p: ArmParams, q: ArrayLike, force: ArrayLike,
                  gravity_compensation: bool = True) -> np.ndarray:
    """Joint torque that applies the end-effector force ``force`` (statics, plus gravity).

    tau = J(q)^T F  (+ g(q) if ``gravity_compensation``)

    (J^T F is :func:`arm2r.kinematics.joint_torque_from_force`, g is
    :func:`arm2r.dynamics.gravity_vector`.)

    ``q`` (rad, relative angles), ``force`` F = (Fx, Fy) in N in ``base_link``; returns
    (tau1, tau2) in N m, shape (..., 2). With gravity compensation the arm at rest exerts
    exactly F on the environment (the torque also carries its own weight).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))   # l1 = 1, l2 = 0.8
        >>> wrench_torque(p, (0.0, math.pi / 2), (1.0, 0.0))   # elbow at 90 deg: push +x
        array([-0.8, -0.8])
        >>> np.round(wrench_torque(ArmParams(), (0.0, 0.0), (0.0, 0.0)), 4)   # g(q) alone
        array([15.8922,  3.1392])

    """
    tau = joint_torque_from_force(p, q, force)
    if gravity_compensation:
        tau += gravity_vector(p, q)
    return tau


def pd_gravity_torque(p: ArmParams, q: ArrayLike, qd: ArrayLike, q_ref: ArrayLike,
                      qd_ref: ArrayLike, kp: ArrayLike, kd: ArrayLike,
                      qdd_ref: ArrayLike | None = None) -> np.ndarray:
    """Joint-space PD with gravity compensation and optional inertial feed-forward.

    tau = Kp (q_ref - q) + Kd (qd_ref - qd) + g(q)  [+ M(q) qdd_ref]

    ``Kp`` (N m/rad) and ``Kd`` (N m s/rad) are diagonal: scalars or one gain per joint. Angles
    are not wrapped: ``q_ref`` is an absolute joint position (rad), so a reference one turn away
    means one turn of motion. Returns (tau1, tau2) in N m, shape (..., 2). At the reference with
    zero error the result is exactly g(q) (+ M qdd_ref).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> pd_gravity_torque(p, (0.0, 0.0), (0.0, 0.0), (0.1, -0.2), (0.0, 1.0), 10.0, 2.0)
        array([1., 0.])

    """
    single = _pairs(q, qd, q_ref, qd_ref, kp, kd)
    ff = None if qdd_ref is None or single is None else _as_pair(qdd_ref)
    if single is not None and (qdd_ref is None or ff is not None):
        (q1, q2), (qd1, qd2), (r1, r2), (rd1, rd2), (kp1, kp2), (kd1, kd2) = single
        return np.array(pd_gravity_torque_floats(p, q1, q2, qd1, qd2, r1, r2, rd1, rd2, kp1, kp2,
                                                 kd1, kd2, ff))
    q = np.asarray(q, dtype=float)
    tau = (np.asarray(kp, dtype=float) * (np.asarray(q_ref, dtype=float) - q)
           + np.asarray(kd, dtype=float) * (np.asarray(qd_ref, dtype=float)
                                            - np.asarray(qd, dtype=float))
           + gravity_vector(p, q))
    if qdd_ref is not None:
        tau = tau + np.einsum('...ij,...j->...i', mass_matrix(p, q),
                              np.asarray(qdd_ref, dtype=float))
    return tau


def pd_gravity_torque_floats(p: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
                             r1: float, r2: float, rd1: float, rd2: float, kp1: float,
                             kp2: float, kd1: float, kd2: float,
                             qdd_ref: tuple[float, float] | None) -> tuple[float, float]:
    """The float form of :func:`pd_gravity_torque` for one configuration: the controller's
    per-joint-state path.

    tau_i = Kp_i (r_i - q_i) + Kd_i (rd_i - qd_i) + g_i(q)  [+ (M(q) qdd_ref)_i]

    The same formula in the same order of operations on plain floats, so the same bits (a test
    pins the two together); the arguments are one configuration unpacked (rad, rad/s, N m/rad,
    N m s/rad, relative angles), finite and not validated (the caller validated them once);
    ``qdd_ref`` (rad/s^2) None means no feed-forward. Returns (tau1, tau2) in N m.

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> pd_gravity_torque_floats(p, 0.0, 0.0, 0.0, 0.0, 0.1, -0.2, 0.0, 1.0, 10.0, 10.0,
        ...                          2.0, 2.0, None)
        (1.0, 0.0)

    """
    g1, g2 = gravity_vector_scalar(p, q1, q2)
    tau1 = kp1 * (r1 - q1) + kd1 * (rd1 - qd1) + g1
    tau2 = kp2 * (r2 - q2) + kd2 * (rd2 - qd2) + g2
    if qdd_ref is not None:
        a1, a2 = qdd_ref
        m11, m12, m22 = mass_matrix_scalar(p, q2)  # M is symmetric: M21 = M12
        tau1 += m11 * a1 + m12 * a2
        tau2 += m12 * a1 + m22 * a2
    return tau1, tau2


def impedance_torque(p: ArmParams, q: ArrayLike, qd: ArrayLike, x_des: ArrayLike,
                     stiffness: ArrayLike, damping: ArrayLike,
                     gravity_compensation: bool = True) -> np.ndarray:
    """Cartesian impedance (spring-damper at the end effector) with gravity compensation.

    F = K (x_d - x(q)) - D xdot,  xdot = J(q) qd,  tau = J(q)^T F  (+ g(q))

    ``x_des`` (m, ``base_link``), diagonal stiffness ``K`` = (Kx, Ky) in N/m and damping
    ``D`` = (Dx, Dy) in N s/m (scalars allowed); x(q) is the forward kinematics. Returns
    (tau1, tau2) in N m, shape (..., 2). At x = x_d with xdot = 0 the result is exactly g(q)
    (or zero without gravity compensation). A target outside the workspace is not an error:
    the spring pulls the arm towards it (stretched out, it ends on the nearest reachable point).

    Example:
        >>> p = ArmParams(gravity=(0.0, 0.0))
        >>> impedance_torque(p, (0.0, math.pi / 2), (0.0, 0.0), (1.1, 0.8), 100.0, 10.0)
        array([-8., -8.])

    """
    single = _pairs(q, qd, x_des, stiffness, damping)
    if single is not None:
        (q1, q2), (qd1, qd2), (xd1, xd2), (k1, k2), (d1, d2) = single
        (j11, j12), (j21, j22) = jacobian(p, (q1, q2)).tolist()
        x1, x2 = forward_kinematics(p, (q1, q2)).tolist()
        v1 = j11 * qd1 + j12 * qd2
        v2 = j21 * qd1 + j22 * qd2
        f1 = k1 * (xd1 - x1) - d1 * v1
        f2 = k2 * (xd2 - x2) - d2 * v2
        tau1 = j11 * f1 + j21 * f2
        tau2 = j12 * f1 + j22 * f2
        if gravity_compensation:
            g1, g2 = gravity_vector(p, (q1, q2)).tolist()
            tau1 += g1
            tau2 += g2
        return np.array((tau1, tau2))
    J = jacobian(p, q)
    x = forward_kinematics(p, q)
    xdot = np.einsum('...ij,...j->...i', J, np.asarray(qd, dtype=float))
    force = (np.asarray(stiffness, dtype=float) * (np.asarray(x_des, dtype=float) - x)
             - np.asarray(damping, dtype=float) * xdot)
    tau = np.einsum('...ji,...j->...i', J, force)
    if gravity_compensation:
        tau = tau + gravity_vector(p, q)
    return tau


def clamp_effort(tau: ArrayLike, max_effort: ArrayLike) -> np.ndarray:
    """Clip each joint torque into [-max_effort_i, max_effort_i] (N m).

    tau_i <- min(max(tau_i, -max_i), max_i). ``max_effort`` is a scalar or one limit per joint
    (>= 0). A NaN stays NaN (callers check finiteness before publishing).

    Example:
        >>> clamp_effort((80.0, -30.0), (50.0, 25.0))
        array([ 50., -25.])

    """
    single = _pairs(tau, max_effort)
    if single is not None:
        (t1, t2), (m1, m2) = single
        return np.array((clamp_float(t1, m1), clamp_float(t2, m2)))
    limit = np.asarray(max_effort, dtype=float)
    return np.clip(np.asarray(tau, dtype=float), -limit, limit)


def clamp_float(value: float, limit: float) -> float:
    """The float form of :func:`clamp_effort` for one torque: min(max(value, -limit), limit).

    ``limit`` >= 0 (N m); a NaN stays NaN (the controller's per-cycle path).

    Example:
        >>> clamp_float(80.0, 50.0), clamp_float(-30.0, 25.0), clamp_float(3.0, 25.0)
        (50.0, -25.0, 3.0)

    """
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value  # NaN falls through unchanged


# --------------------------------------------------------------------------- reference path

def _velocity_shape(distance: float, v0: float, a0: float, duration: float
                    ) -> tuple[float, float, float, float, float]:
    """Coefficients (p0..p4) of the velocity qd(tau) = sum p_k tau^k, tau = s / T in [0, 1].

    From the quintic below: qd = (h/T) 30 tau^2 (1 - tau)^2 + v0 (1 - 18 tau^2 + 32 tau^3
    - 15 tau^4) + a0 T (tau - 4.5 tau^2 + 6 tau^3 - 2.5 tau^4), h = qf - q0.
    """
    alpha = distance / duration
    gamma = a0 * duration
    return (v0, gamma,
            30.0 * alpha - 18.0 * v0 - 4.5 * gamma,
            -60.0 * alpha + 32.0 * v0 + 6.0 * gamma,
            30.0 * alpha - 15.0 * v0 - 2.5 * gamma)


def illinois(f: Callable[[float], float], lo: float, f_lo: float, hi: float, f_hi: float,
             converged: Callable[[float, float, float, float, float, float], bool],
             max_steps: int = 100) -> tuple[float, float, float]:
    """Refine a bracket of a sign change of ``f`` by the Illinois method (modified regula falsi).

    ``lo < hi`` with ``f_lo = f(lo)``, ``f_hi = f(hi)`` of opposite signs. Each step evaluates
    the secant point x = (lo f_hi - hi f_lo) / (f_hi - f_lo) (the midpoint if rounding puts it
    outside (lo, hi)); x replaces the end whose f has the sign of f(x) (``f(x) > 0`` compared
    with ``f_hi > 0``; f(x) = 0 replaces hi), and when the same end is replaced twice in a row
    the value kept at the other end is halved (what makes regula falsi converge superlinearly).
    Stops after the step for which ``converged(x_previous, x, f(x), lo, hi, f_hi)`` holds (the
    bracket already updated; ``x_previous`` is ``lo`` at the first step) or after ``max_steps``.

    Returns (x, hi, f_hi): the last point evaluated and the end of the final bracket on the
    side of the original hi (for a caller that needs a point where f has the sign of f_hi).

    Example:
        >>> x, _, _ = illinois(lambda x: x * x - 2.0, 0.0, -2.0, 2.0, 2.0,
        ...                    lambda x0, x, fx, lo, hi, f_hi: abs(x - x0) < 1e-12)
        >>> abs(x - math.sqrt(2.0)) < 1e-12
        True

    """
    x = lo
    side = 0
    for _ in range(max_steps):
        x_previous = x
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        f_x = f(x)
        if (f_x > 0.0) == (f_hi > 0.0):
            hi, f_hi = x, f_x
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = x, f_x
            if side == -1:
                f_hi *= 0.5
            side = -1
        if converged(x_previous, x, f_x, lo, hi, f_hi):
            break
    return x, hi, f_hi


def _cubic(c0: float, c1: float, c2: float, c3: float, x: float) -> float:
    return c0 + x * (c1 + x * (c2 + x * c3))


def _unit_interval_roots(c0: float, c1: float, c2: float, c3: float) -> list[float]:
    """Sign-changing roots in (0, 1) of c0 + c1 x + c2 x^2 + c3 x^3 (plain floats, no numpy).

    The cubic's own critical points split [0, 1] into monotone pieces; each piece with a sign
    change holds one root, found by the Illinois (modified regula falsi) method to ~1e-10 (enough:
    the root is the location of an extremum of qd, whose value it changes by O(error^2)).
    """
    breaks = [0.0]
    a, b, c = 3.0 * c3, 2.0 * c2, c1  # derivative a x^2 + b x + c
    critical: list[float] = []
    if a != 0.0:
        disc = b * b - 4.0 * a * c
        if disc > 0.0:
            # Numerically stable pair: q = -(b + sign(b) sqrt(disc)) / 2, x = q / a, c / q.
            q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
            critical = [q / a] + ([c / q] if q != 0.0 else [])
    elif b != 0.0:
        critical = [-c / b]
    breaks.extend(sorted(x for x in critical if 0.0 < x < 1.0))
    breaks.append(1.0)
    roots = []
    for lo, hi in zip(breaks[:-1], breaks[1:], strict=True):
        f_lo = _cubic(c0, c1, c2, c3, lo)
        f_hi = _cubic(c0, c1, c2, c3, hi)
        if f_lo == 0.0:
            if lo > 0.0:
                roots.append(lo)
            continue
        if f_lo * f_hi >= 0.0:
            continue
        # The root locates an extremum of qd: an error dx in it changes qd by O(dx^2).
        x, _, _ = illinois(lambda x: _cubic(c0, c1, c2, c3, x), lo, f_lo, hi, f_hi,
                           lambda x_previous, x, f_x, lo, hi, f_hi:
                           f_x == 0.0 or abs(x - x_previous) < 1e-10)
        roots.append(x)
    return roots


def _peak_speed(distance: float, v0: float, a0: float, duration: float) -> float:
    """Exact max over tau in [0, 1] of |qd(tau)|: endpoints and the real roots of qdd."""
    p0, p1, p2, p3, p4 = _velocity_shape(distance, v0, a0, duration)
    # qd(1) = 0 always; qd(0) = v0; interior extrema where d qd / d tau = 0.
    peak = abs(v0)
    for tau in _unit_interval_roots(p1, 2.0 * p2, 3.0 * p3, 4.0 * p4):
        peak = max(peak, abs(p0 + tau * (p1 + tau * (p2 + tau * (p3 + tau * p4)))))
    return peak


class MinimumJerkPath:
    """Quintic (minimum-jerk) joint path from (q0, v0, a0) at t0 to rest at qf.

    Per joint, with s = t - t0 in [0, T] and h = qf - q0 (rad, not wrapped):

        q(s) = q0 + v0 s + a0/2 s^2 + c3 s^3 + c4 s^4 + c5 s^5
        c3 = (20 h - 12 v0 T - 3 a0 T^2) / (2 T^3)
        c4 = (-30 h + 16 v0 T + 3 a0 T^2) / (2 T^4)
        c5 = (12 h - 6 v0 T - a0 T^2) / (2 T^5)

    so q, qd, qdd are continuous at both ends: (q0, v0, a0) at s = 0, (qf, 0, 0) at s = T. One
    duration T for all joints (they start and arrive together).

    Duration: T = max(min_duration, the smallest T for which the peak |qd_i| <= limit_i on every
    joint), limit_i = max(max_joint_velocity_i, |v0_i|) (a path cannot start slower than it
    already moves, e.g. after the limit was lowered at runtime; it then only decelerates).

    * At rest (v0 = a0 = 0) this is exact: the peak is 15/8 |h| / T, so T = 15/8 max_i |h_i| /
      limit_i.
    * Otherwise the peak speed of a candidate T is computed exactly (endpoints and the real roots
      of the cubic qdd), T grows geometrically (x1.25) from the lower bound max_i |h_i| / limit_i
      (mean speed <= peak speed) until the limit holds, then the Illinois method (bracketed
      secant) refines the first feasible T until the peak is within 1e-9 of the limit or the
      bracket within 1e-6 relative. The peak need not be monotonic in T (the a0 T term grows
      with T); if no grid T satisfies the limit (a start accelerating beyond the limit), the T
      with the lowest peak/limit ratio is used and ``within_limit`` is False.

    Attributes: ``t0``, ``duration`` (s), ``q0``, ``v0``, ``a0``, ``qf`` (ndarrays (n,)),
    ``peak_speed`` (exact peak |qd| per joint, rad/s), ``within_limit`` (bool).

    Example:
        >>> path = MinimumJerkPath((0.0, 0.0), (1.0, -0.5), max_joint_velocity=1.0,
        ...                        min_duration=0.1, t0=2.0)
        >>> path.duration                    # 15/8 * 1.0 rad / (1 rad/s)
        1.875
        >>> q, qd, qdd = path.sample(2.0 + path.duration / 2)
        >>> np.round(q, 12).tolist(), np.round(qd, 12).tolist()   # halfway, at peak speed
        ([0.5, -0.25], [1.0, -0.5])
        >>> path.sample(100.0)[0].tolist()   # after the end: hold qf
        [1.0, -0.5]

    """

    #: Geometric growth factor of the duration search and the refinement's relative tolerance.
    GROWTH = 1.25
    RELATIVE_TOLERANCE = 1e-6
    MAX_GROWTH_STEPS = 80

    def __init__(self, q0: ArrayLike, qf: ArrayLike, max_joint_velocity: ArrayLike,
                 min_duration: float, t0: float = 0.0, v0: ArrayLike | None = None,
                 a0: ArrayLike | None = None) -> None:
        self.q0 = np.array(q0, dtype=float).reshape(-1)
        n = self.q0.size
        self.qf = np.array(qf, dtype=float).reshape(-1)
        self.v0 = np.zeros(n) if v0 is None else np.array(v0, dtype=float).reshape(-1)
        self.a0 = np.zeros(n) if a0 is None else np.array(a0, dtype=float).reshape(-1)
        vmax = np.broadcast_to(np.asarray(max_joint_velocity, dtype=float), (n,))
        for name, arr in (('qf', self.qf), ('v0', self.v0), ('a0', self.a0)):
            if arr.size != n:
                raise ValueError(f'MinimumJerkPath: {name} has {arr.size} joints, q0 has {n}')
        values = np.concatenate((self.q0, self.qf, self.v0, self.a0, vmax))
        if not np.all(np.isfinite(values)) or not math.isfinite(t0):
            raise ValueError('MinimumJerkPath: non-finite start, goal, limit or time')
        if not np.all(vmax > 0.0):
            raise ValueError(f'MinimumJerkPath: max_joint_velocity must be > 0 (got {vmax})')
        if not (min_duration > 0.0 and math.isfinite(min_duration)):
            raise ValueError(f'MinimumJerkPath: min_duration must be > 0 (got {min_duration!r})')
        self.t0 = float(t0)
        self.max_joint_velocity = vmax.copy()
        self.min_duration = float(min_duration)
        # Per joint: (distance h, v0, a0, speed limit), plain floats for the duration search.
        self._start_terms = list(zip((self.qf - self.q0).tolist(), self.v0.tolist(),
                                     self.a0.tolist(),
                                     np.maximum(vmax, np.abs(self.v0)).tolist(), strict=True))
        self.duration, self.within_limit = self._choose_duration()
        self._t_end = self.t0 + self.duration
        T = self.duration
        h = self.qf - self.q0
        self._c3 = (20.0 * h - 12.0 * self.v0 * T - 3.0 * self.a0 * T ** 2) / (2.0 * T ** 3)
        self._c4 = (-30.0 * h + 16.0 * self.v0 * T + 3.0 * self.a0 * T ** 2) / (2.0 * T ** 4)
        self._c5 = (12.0 * h - 6.0 * self.v0 * T - self.a0 * T ** 2) / (2.0 * T ** 5)
        # Plain-float copies for sample_floats(), the per-cycle path.
        self._joints = list(zip(self.q0.tolist(), self.v0.tolist(), self.a0.tolist(),
                                self._c3.tolist(), self._c4.tolist(), self._c5.tolist(),
                                strict=True))
        self.peak_speed = np.array([
            REST_TO_REST_PEAK_FACTOR * abs(h_i) / T if v_i == 0.0 and a_i == 0.0
            else _peak_speed(h_i, v_i, a_i, T) for h_i, v_i, a_i, _ in self._start_terms])

    @classmethod
    def hold(cls, q: ArrayLike, t0: float = 0.0) -> MinimumJerkPath:
        """A path that stays at ``q`` (zero velocity and acceleration) for all times."""
        return cls(q, q, max_joint_velocity=1.0, min_duration=1e-3, t0=t0)

    @property
    def t_end(self) -> float:
        """Time the goal is reached (s); afterwards sample() holds qf."""
        return self._t_end

    def _ratio(self, duration: float) -> float:
        return max(_peak_speed(h, v, a, duration) / lim for h, v, a, lim in self._start_terms)

    def _choose_duration(self) -> tuple[float, bool]:
        # Mean speed |h| / T cannot exceed the peak: T >= |h| / limit on every joint.
        mean_bound = max(abs(h) / lim for h, _, _, lim in self._start_terms)
        if not np.any(self.v0) and not np.any(self.a0):
            return max(self.min_duration, REST_TO_REST_PEAK_FACTOR * mean_bound), True
        lower = max(self.min_duration, mean_bound)
        ratio = self._ratio(lower)
        if ratio <= 1.0:
            return lower, True
        best_duration, best_ratio = lower, ratio
        below, duration = lower, lower
        for _ in range(self.MAX_GROWTH_STEPS):
            duration = below * self.GROWTH
            ratio = self._ratio(duration)
            if ratio <= 1.0:
                break
            if ratio < best_ratio:
                best_duration, best_ratio = duration, ratio
            elif ratio > 2.0 * best_ratio:
                break  # past the minimum: the a0 T term only grows from here
            below = duration
        else:
            ratio = math.inf
        if ratio > 1.0:
            return best_duration, False
        # Refine the bracket: `below` infeasible (excess g > 0), `above` feasible (g <= 0), with
        # the Illinois method on g(T) = peak ratio - 1 (a few evaluations, not ~20 bisections).
        g_above = ratio - 1.0
        if self._duration_converged(below, duration, g_above):
            return duration, True
        _, above, _ = illinois(lambda T: self._ratio(T) - 1.0, below, self._ratio(below) - 1.0,
                               duration, g_above,
                               lambda x_previous, x, g_x, lo, hi, g_hi:
                               self._duration_converged(lo, hi, g_hi))
        return above, True

    def _duration_converged(self, below: float, above: float, g_above: float) -> bool:
        """The refinement's stop: bracket within RELATIVE_TOLERANCE, or the peak within 1e-9
        of the limit at the feasible end."""
        return above - below <= self.RELATIVE_TOLERANCE * above or g_above > -1e-9

    def sample_floats(self, t: float) -> tuple[Sequence[float], Sequence[float],
                                               Sequence[float]]:
        """The float form of :meth:`sample`: the same numbers as plain-float sequences (the
        controller's per-cycle path; a test pins the two together)."""
        if t >= self._t_end:
            zeros = (0.0,) * self.qf.size
            return self.qf.tolist(), zeros, zeros
        s = t - self.t0
        if s <= 0.0:
            return self.q0.tolist(), self.v0.tolist(), self.a0.tolist()
        q, qd, qdd = [], [], []
        for q0, v0, a0, c3, c4, c5 in self._joints:
            q.append(q0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5)))))
            qd.append(v0 + s * (a0 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5))))
            qdd.append(a0 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5)))
        return q, qd, qdd

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference (q, qd, qdd) at time ``t`` (s): rad, rad/s, rad/s^2, each shape (n,).

        ``t`` is clamped to [t0, t0 + T]: before t0 the start state (q0, v0, a0), after the end
        exactly (qf, 0, 0).
        """
        q, qd, qdd = self.sample_floats(t)
        return np.array(q, dtype=float), np.array(qd, dtype=float), np.array(qdd, dtype=float)
