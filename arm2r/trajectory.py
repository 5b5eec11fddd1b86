"""Joint trajectories without ROS: validation, spline sampling, replacement and tolerances.

The plain-data side of a ``trajectory_msgs/JointTrajectory`` input with the semantics of
ros2_controllers' JointTrajectoryController (JTC). The caller (the controller) resolves the
joint order (points are in the arm's joint order), converts ``time_from_start`` and
``header.stamp`` to integer ns and passes plain floats; nothing here knows a message type.

Units and conventions: positions in rad (RELATIVE joint angles, see :mod:`arm2r.model`),
velocities in rad/s, accelerations in rad/s^2, times in integer ns (sim time). A point is
``(time_from_start_ns, positions, velocities | None, accelerations | None)``
(:class:`TrajectoryPoint`); an empty sequence is the same as None, as in the message.

The rules:

* Validation (:func:`validate_points`): at least one point, at most :data:`MAX_POINTS` (checked
  before any per-point work); ``time_from_start`` >= 0 and strictly increasing (the first may be
  0); one position per joint at every point; velocities and accelerations absent or one per
  joint, present at every point or at none (accelerations only with velocities); every number
  finite; every position within the joint limits; the last point at rest (velocities zero or
  absent, unless allowed: JTC's ``allow_nonzero_velocity_at_trajectory_end``). Only the
  points are checked against the limits: a cubic or quintic between them may overshoot.
* Timing: point i is due at ``start_ns + time_from_start_i``; ``start_ns`` is the header stamp,
  0 meaning *now* (the time the trajectory takes effect).
* Interpolation, per segment, of the order the fields allow: positions only -> linear (velocity
  the slope, acceleration 0); positions + velocities -> cubic Hermite (C1 at the knots);
  positions + velocities + accelerations -> quintic (C2 at the knots). The first segment runs
  from the start state (the state the arm is in when the trajectory takes effect, at ``t0``) to
  the first point due after ``t0``, with the same order (the start's velocity / acceleration
  used only when the points give them). A first point due exactly at ``t0`` starts there without
  a segment (JTC: no interpolation from the initial point when ``time_from_start`` = 0). Points
  due before ``t0`` (a start stamp in the past) are skipped: the first segment joins the start
  state to the first point still ahead (ROS 1 JTC; the reference never jumps mid-segment).
* Before ``t0`` the trajectory holds the start position; from the last point on it holds the
  last position; both with zero velocity and acceleration.
* Replacement (:meth:`Trajectory.replace_from`): a new trajectory replaces the old one from its
  start time ``J = max(start_ns, now_ns)``: before ``J`` the old one is still sampled, from
  ``J`` on the new one, joined to the old one's reference state at ``J`` (continuous reference;
  or to a measured state the caller passes). ros2_controllers' JTC (Jazzy) forgets the old
  trajectory at once; ROS 1's JTC and this module keep it until the new start.
* Tolerances (:class:`Tolerances`, JTC's ``constraints``): a path bound per joint checked while
  the trajectory runs (``|q_ref - q| <= path_i``), a goal bound per joint and a stopped-velocity
  bound checked from the end on, and ``goal_time_ns``, how long after the end the goal may be
  reached (0: no limit, JTC's "wait a potentially infinite amount of time"); a bound of 0 is
  not checked.
* The defined stop on a violation (a path bound exceeded, or the goal not reached in time), as
  JTC: hold the position measured at that moment, ``Trajectory.hold(t_ns, q)``, until a new
  trajectory arrives.

Example (positions only: linear; one joint pair, times in ns):
    >>> traj = Trajectory(0, (0.0, 0.0), None, None,
    ...                   [TrajectoryPoint(1_000_000_000, (1.0, -0.5))], start_ns=0)
    >>> traj.sample(500_000_000)
    ((0.5, -0.25), (1.0, -0.5), (0.0, 0.0))
    >>> traj.end_ns, traj.is_done(1_000_000_000)
    (1000000000, True)
    >>> validate_points([(0, (0.0, 1.0), None, None), (0, (1.0, 1.0), None, None)])
    'time_from_start does not increase at point 1: 0 s after 0 s'
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from arm2r.inputs import as_count, as_number
from arm2r.stamps import NS_PER_S, format_seconds

#: Most points one trajectory may have; a longer one is refused before any per-point work.
MAX_POINTS = 10_000
#: Largest |velocity| (rad/s) of the last point taken as zero (JTC: the float epsilon).
END_VELOCITY_ZERO = 1.1920928955078125e-07
#: Most segments a trajectory may keep after replacements (old segments still ahead + new).
MAX_SEGMENTS = 2 * MAX_POINTS

Floats = tuple[float, ...]


class TrajectoryPoint(NamedTuple):
    """One point: due ``time_from_start_ns`` (ns) after the start; positions (rad), velocities
    (rad/s) and accelerations (rad/s^2) in the arm's joint order, the latter two optional."""

    time_from_start_ns: int
    positions: Sequence[float]
    velocities: Sequence[float] | None = None
    accelerations: Sequence[float] | None = None


def _joint_name(joint_names: Sequence[str] | None, j: int) -> str:
    return joint_names[j] if joint_names is not None else f'joint{j + 1}'


def _given(field: Sequence[float] | None) -> bool:
    return field is not None and len(field) > 0


_SINGULAR = {'positions': 'position', 'velocities': 'velocity', 'accelerations': 'acceleration'}


def _check_field(i: int, label: str, values: object, joint_count: int,
                 joint_names: Sequence[str] | None) -> str | None:
    """The reason a present field of point i is refused: length, then finiteness."""
    try:
        size = len(values)  # type: ignore[arg-type]
    except TypeError:
        return f'point {i} {label} must be a sequence of numbers, not {type(values).__name__}'
    if size != joint_count:
        return f'point {i} has {size} {label} for {joint_count} joints'
    for j in range(joint_count):
        value = values[j]
        if type(value) is not float or value - value != 0.0:  # else a finite float already
            try:
                as_number(f'point {i} {_joint_name(joint_names, j)} {_SINGULAR[label]}', value)
            except ValueError as err:
                return str(err)
    return None


def validate_points(points: Sequence[object], joint_count: int = 2, *,
                    limits: Sequence[tuple[float, float]] | None = None,
                    joint_names: Sequence[str] | None = None,
                    start_ns: int | None = None, now_ns: int | None = None,
                    allow_nonzero_end_velocity: bool = False) -> str | None:
    """The reason ``points`` are refused as a trajectory, or None when they are valid.

    Args:
        points: :class:`TrajectoryPoint` s (or 2- to 4-tuples of the same fields), in the arm's
            joint order.
        joint_count: joints of the arm (positions per point).
        limits: per joint ``(lower, upper)`` position limits in rad (inclusive), or None.
        joint_names: names used in the reasons (default ``joint1``, ``joint2``, ...).
        start_ns, now_ns: when both are given, a trajectory whose last point is due before
            ``now_ns`` (``start_ns + time_from_start`` of the last point) is refused, as JTC
            refuses one that "ends in the past".
        allow_nonzero_end_velocity: JTC's ``allow_nonzero_velocity_at_trajectory_end`` (default
            False: a last point with a velocity above :data:`END_VELOCITY_ZERO` rad/s is refused,
            as the trajectory then holds its last position at rest).

    The checks, in order (the first failing one is the reason): a sequence; not empty; at most
    :data:`MAX_POINTS` points; then per point: its shape, ``time_from_start_ns`` an integer >= 0
    and > the previous one, one position per joint, velocities / accelerations absent or one per
    joint and present at every point if at point 0, accelerations only with velocities, every
    number finite, each position within ``limits``; finally the last point's velocities and
    the end against ``now_ns``.

    Example:
        >>> validate_points([]), validate_points([(0, (0.0,), None, None)])
        ('no points', 'point 0 has 1 positions for 2 joints')
        >>> validate_points([(0, (0.0, 4.0))], limits=[(-3.0, 3.0), (-3.0, 3.0)])
        'point 0 joint2 position 4 rad is outside its limits [-3, 3] rad'
    """
    try:
        count = len(points)
    except TypeError:
        return f'points must be a sequence, not {type(points).__name__}'
    if count == 0:
        return 'no points'
    if count > MAX_POINTS:
        return f'{count} points: more than {MAX_POINTS}'
    has_vel = has_acc = False
    previous_ns = 0
    for i, point in enumerate(points):
        kind = type(point)
        if not (kind is TrajectoryPoint or kind is tuple or kind is list or isinstance(
                point, Sequence) and not isinstance(point, str | bytes)) or not (
                2 <= len(point) <= 4):
            return (f'point {i} must be (time_from_start_ns, positions, velocities, '
                    f'accelerations), not {type(point).__name__}')
        time_ns, positions, *rest = point
        velocities = rest[0] if rest else None
        accelerations = rest[1] if len(rest) > 1 else None
        if type(time_ns) is not int or time_ns < 0:  # else an integer >= 0 already
            try:
                time_ns = as_count(f'point {i} time_from_start_ns', time_ns)
            except ValueError as err:
                return str(err)
        if i > 0 and time_ns <= previous_ns:
            return (f'time_from_start does not increase at point {i}: '
                    f'{format_seconds(time_ns)} after {format_seconds(previous_ns)}')
        previous_ns = time_ns
        if positions is None:
            return f'point {i} has no positions'
        reason = _check_field(i, 'positions', positions, joint_count, joint_names)
        if reason is not None:
            return reason
        vel, acc = _given(velocities), _given(accelerations)
        if i == 0:
            has_vel, has_acc = vel, acc
            if acc and not vel:
                return 'accelerations without velocities: give both or only positions'
        elif vel != has_vel:
            return (f'point {i} has {"" if vel else "no "}velocities but point 0 has '
                    f'{"them" if has_vel else "none"}')
        elif acc != has_acc:
            return (f'point {i} has {"" if acc else "no "}accelerations but point 0 has '
                    f'{"them" if has_acc else "none"}')
        for label, field, present in (('velocities', velocities, vel),
                                      ('accelerations', accelerations, acc)):
            if present:
                reason = _check_field(i, label, field, joint_count, joint_names)
                if reason is not None:
                    return reason
        if limits is not None:
            for j, (lower, upper) in enumerate(limits):
                value = float(positions[j])
                if not lower <= value <= upper:
                    return (f'point {i} {_joint_name(joint_names, j)} position {value:.6g} rad '
                            f'is outside its limits [{lower:.6g}, {upper:.6g}] rad')
    last_velocities = points[-1][2] if len(points[-1]) > 2 else None  # type: ignore[index]
    if not allow_nonzero_end_velocity and _given(last_velocities):
        for j, v in enumerate(last_velocities):  # type: ignore[arg-type]
            if abs(float(v)) > END_VELOCITY_ZERO:
                return (f'last point {_joint_name(joint_names, j)} velocity {float(v):.6g} rad/s '
                        f'is not zero (a trajectory ends at rest)')
    if start_ns is not None and now_ns is not None and start_ns + previous_ns < now_ns:
        return (f'ends in the past: start {format_seconds(start_ns)} + '
                f'{format_seconds(previous_ns)} is before now {format_seconds(now_ns)}')
    return None


def _floats(name: str, values: Sequence[float] | None, joint_count: int) -> Floats:
    """A start-state field as floats (None -> zeros); ValueError naming ``name``."""
    if values is None:
        return (0.0,) * joint_count
    if len(values) != joint_count:
        raise ValueError(f'{name} must have {joint_count} values (got {len(values)})')
    return tuple(as_number(f'{name}[{j}]', v) for j, v in enumerate(values))


# A segment is (start time ns, per-joint coefficients (c0..c5) of
#   q(tau) = c0 + c1 tau + c2 tau^2 + c3 tau^3 + c4 tau^4 + c5 tau^5,  tau = (t - start) / 1e9 s).
# Every order (hold, linear, cubic, quintic) is this one polynomial with trailing zeros.
Coefficients = tuple[float, float, float, float, float, float]
Segment = tuple[int, tuple[Coefficients, ...]]


def segment_coefficients(duration_s: float, qa: float, qb: float,
                         va: float | None = None, vb: float | None = None,
                         aa: float | None = None, ab: float | None = None) -> Coefficients:
    """Coefficients (c0..c5) of the polynomial from state a at tau = 0 to b at tau = T.

    ``duration_s`` T > 0 (s); positions rad, velocities rad/s, accelerations rad/s^2. The order
    is what is given, with h = qb - qa:

    * linear (no velocities): c0 = qa, c1 = h / T;
    * cubic Hermite (velocities): c0 = qa, c1 = va, c2 = (3 h - (2 va + vb) T) / T^2,
      c3 = (-2 h + (va + vb) T) / T^3;
    * quintic (velocities and accelerations): c0 = qa, c1 = va, c2 = aa / 2,
      c3 = (20 h - (8 vb + 12 va) T - (3 aa - ab) T^2) / (2 T^3),
      c4 = (-30 h + (14 vb + 16 va) T + (3 aa - 2 ab) T^2) / (2 T^4),
      c5 = (12 h - 6 (vb + va) T + (ab - aa) T^2) / (2 T^5).

    Example:
        >>> segment_coefficients(2.0, 1.0, 3.0)
        (1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    """
    T = duration_s
    h = qb - qa
    if va is None or vb is None:
        return (qa, h / T, 0.0, 0.0, 0.0, 0.0)
    if aa is None or ab is None:
        return (qa, va, (3.0 * h - (2.0 * va + vb) * T) / T ** 2,
                (-2.0 * h + (va + vb) * T) / T ** 3, 0.0, 0.0)
    return (qa, va, 0.5 * aa,
            (20.0 * h - (8.0 * vb + 12.0 * va) * T - (3.0 * aa - ab) * T ** 2) / (2.0 * T ** 3),
            (-30.0 * h + (14.0 * vb + 16.0 * va) * T + (3.0 * aa - 2.0 * ab) * T ** 2)
            / (2.0 * T ** 4),
            (12.0 * h - 6.0 * (vb + va) * T + (ab - aa) * T ** 2) / (2.0 * T ** 5))


def _hold_segment(start_ns: int, q: Floats) -> Segment:
    return start_ns, tuple((v, 0.0, 0.0, 0.0, 0.0, 0.0) for v in q)


class Trajectory:
    """A joint trajectory sampled at integer ns: the start state joined to the points by splines.

    Args:
        t0_ns: when the trajectory takes effect (ns); the start state is the arm's then.
        q, qd, qdd: the start state (rad, rad/s, rad/s^2); qd / qdd None = zeros.
        points: the points (:class:`TrajectoryPoint`), valid for :func:`validate_points`.
        start_ns: the header stamp (ns); 0 (or None) = ``t0_ns``.
        limits, joint_names, allow_nonzero_end_velocity: passed to :func:`validate_points`.

    Raises ValueError with the reason of :func:`validate_points` (also when every point is due
    before ``t0_ns``), naming a bad start-state value, or for a spline whose coefficients
    overflow. The module docstring has the rules.

    Attributes: ``t0_ns`` (the earliest time described; before it the start position is held),
    ``start_ns`` (the resolved stamp), ``end_ns`` (the last point's due time), ``order`` (1, 3
    or 5: the spline the fields allow).

    Example (positions + velocities: cubic; at the point the given velocity):
        >>> tr = Trajectory(0, (0.0, 0.0), (0.0, 0.0), None,
        ...                 [TrajectoryPoint(1_000_000_000, (1.0, 1.0), (0.0, 2.0)),
        ...                  TrajectoryPoint(2_000_000_000, (2.0, 3.0), (0.0, 0.0))])
        >>> tr.sample(1_000_000_000)
        ((1.0, 1.0), (0.0, 2.0), (6.0, 4.0))
        >>> tr.segment_count
        2
        >>> tr.sample(5_000_000_000)
        ((2.0, 3.0), (0.0, 0.0), (0.0, 0.0))
    """

    __slots__ = ('_before', '_end', '_segments', '_starts', 'end_ns', 'order', 'start_ns',
                 't0_ns')

    def __init__(self, t0_ns: int, q: Sequence[float], qd: Sequence[float] | None,
                 qdd: Sequence[float] | None, points: Sequence[object],
                 start_ns: int | None = 0, *,
                 limits: Sequence[tuple[float, float]] | None = None,
                 joint_names: Sequence[str] | None = None,
                 allow_nonzero_end_velocity: bool = False) -> None:
        t0_ns = as_count('t0_ns', t0_ns)
        n = len(q)
        q0, v0, a0 = _floats('q', q, n), _floats('qd', qd, n), _floats('qdd', qdd, n)
        start = as_count('start_ns', start_ns) if start_ns else t0_ns
        reason = validate_points(points, n, limits=limits, joint_names=joint_names,
                                 start_ns=start, now_ns=t0_ns,
                                 allow_nonzero_end_velocity=allow_nonzero_end_velocity)
        if reason is not None:
            raise ValueError(reason)
        rows = [tuple(p) + (None,) * (4 - len(p)) for p in points]  # type: ignore[arg-type]
        with_vel, with_acc = _given(rows[0][2]), _given(rows[0][3])
        self.order = 5 if with_acc else 3 if with_vel else 1
        self.t0_ns = t0_ns
        self.start_ns = start
        knots = []
        for time_ns, pos, vel, acc in rows:
            due = start + int(time_ns)
            if due >= t0_ns:
                knots.append((due, tuple(float(v) for v in pos),
                              tuple(float(v) for v in vel) if with_vel else None,
                              tuple(float(v) for v in acc) if with_acc else None))
        # The start state as the first knot, unless the first point is due at t0 itself.
        if knots[0][0] > t0_ns:
            knots.insert(0, (t0_ns, q0, v0 if with_vel else None, a0 if with_acc else None))
        segments: list[Segment] = []
        for (ta, qa, va, aa), (tb, qb, vb, ab) in itertools.pairwise(knots):
            duration = (tb - ta) / NS_PER_S
            coefficients = tuple(
                segment_coefficients(duration, qa[j], qb[j],
                                     None if va is None else va[j], None if vb is None else vb[j],
                                     None if aa is None else aa[j], None if ab is None else ab[j])
                for j in range(n))
            total = sum(map(sum, coefficients))
            if total - total != 0.0:  # a coefficient (or their sum) beyond the float range
                raise ValueError(f'the spline from {format_seconds(ta)} to {format_seconds(tb)} '
                                 f'is beyond the float range (too far for its duration)')
            segments.append((ta, coefficients))
        self._before = q0
        self._segments = segments
        self._starts = [s[0] for s in segments]
        self.end_ns = knots[-1][0]
        self._end = knots[-1][1]

    @classmethod
    def hold(cls, t_ns: int, q: Sequence[float]) -> Trajectory:
        """Holding position ``q`` (rad) from ``t_ns`` on, zero velocity and acceleration: the
        defined stop after a tolerance violation (q = the measured position)."""
        return cls(t_ns, q, None, None, [TrajectoryPoint(0, q)], t_ns)

    @property
    def segment_count(self) -> int:
        """Polynomial segments kept (the memory a trajectory holds, bounded by MAX_SEGMENTS)."""
        return len(self._segments)

    @property
    def joint_count(self) -> int:
        """Joints per sample."""
        return len(self._end)

    @property
    def final_positions(self) -> Floats:
        """Positions of the last point (rad), held from ``end_ns`` on: the goal."""
        return self._end

    def is_done(self, t_ns: int) -> bool:
        """True from the last point's due time on (t_ns >= end_ns)."""
        return t_ns >= self.end_ns

    def sample(self, t_ns: int) -> tuple[Floats, Floats, Floats]:
        """Reference ``(q, qd, qdd)`` at ``t_ns`` (rad, rad/s, rad/s^2, per joint).

        In the segment starting at t_a, with tau = (t_ns - t_a) / 1e9 s (Horner form):
        q = c0 + c1 tau + ... + c5 tau^5, qd = dq/dtau, qdd = d^2q/dtau^2. A knot is the start
        of its segment (tau = 0), so the sample at a point's due time is that point exactly
        (with its velocity and acceleration when given). Before t0: the start position; from
        ``end_ns`` on: the last position; both with zero qd and qdd.
        """
        if t_ns >= self.end_ns:
            zeros = (0.0,) * len(self._end)
            return self._end, zeros, zeros
        index = bisect.bisect_right(self._starts, t_ns) - 1
        if index < 0:
            zeros = (0.0,) * len(self._before)
            return self._before, zeros, zeros
        start, coefficients = self._segments[index]
        tau = (t_ns - start) / NS_PER_S
        q, qd, qdd = [], [], []
        for c0, c1, c2, c3, c4, c5 in coefficients:
            q.append(c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))))
            qd.append(c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5))))
            qdd.append(2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5)))
        return tuple(q), tuple(qd), tuple(qdd)

    def replace_from(self, points: Sequence[object], start_ns: int, now_ns: int, *,
                     state: tuple[Sequence[float], Sequence[float] | None,
                                  Sequence[float] | None] | None = None,
                     limits: Sequence[tuple[float, float]] | None = None,
                     joint_names: Sequence[str] | None = None,
                     allow_nonzero_end_velocity: bool = False) -> Trajectory:
        """This trajectory until the new one's start, the new one from then on.

        ``start_ns`` is the new header stamp (0 = ``now_ns``); the junction is
        J = max(start_ns, now_ns). Before J the result samples as this trajectory (from the
        segment in force at ``now_ns`` on: the past is not kept, sampling before it gives the
        position at its start); from J it is ``Trajectory(J, *state, points, start_ns)`` with
        ``state`` = this trajectory's reference ``sample(J)`` unless the caller passes the
        measured ``(q, qd, qdd)`` (only meaningful when J = now). Raises ValueError with the
        reason the new points are refused (:func:`validate_points`, including "ends in the
        past"), or when more than :data:`MAX_SEGMENTS` segments would be kept.
        """
        now_ns = as_count('now_ns', now_ns)
        start = as_count('start_ns', start_ns) or now_ns
        junction = max(start, now_ns)
        if state is None:
            state = self.sample(junction)
        new = Trajectory(junction, state[0], state[1], state[2], points, start, limits=limits,
                         joint_names=joint_names,
                         allow_nonzero_end_velocity=allow_nonzero_end_velocity)
        kept_from = max(bisect.bisect_right(self._starts, now_ns) - 1, 0)
        kept_to = bisect.bisect_left(self._starts, junction)
        old = self._segments[kept_from:kept_to]
        if junction > self.end_ns:  # the old one holds its last position until J
            old.append(_hold_segment(self.end_ns, self._end))
        if len(old) + len(new._segments) > MAX_SEGMENTS:
            raise ValueError(f'{len(old) + len(new._segments)} segments to keep: more than '
                             f'{MAX_SEGMENTS} (the old trajectory still ahead and the new one)')
        if old:
            new.t0_ns, first = old[0]
            new._before = tuple(c[0] for c in first)
        elif junction > now_ns:  # no old segment before J: this one held its start until J
            new.t0_ns, new._before = now_ns, self._before
        new._segments = old + new._segments
        new._starts = [s[0] for s in new._segments]
        return new


@dataclass(frozen=True)
class Tolerances:
    """JTC's ``constraints``: bounds on the position error, per joint; 0 = not checked.

    Args:
        path: per joint, the largest |q_ref - q| (rad) while the trajectory runs.
        goal: per joint, the largest |q_goal - q| (rad) from the end on.
        goal_time_ns: how long after the end (ns) the goal may be reached; 0 = no limit.
        stopped_velocity: the largest |qd| (rad/s) at the goal (JTC's
            ``stopped_velocity_tolerance``, default 0.01); 0 = not checked.
        joint_names: names used in the reasons (default ``joint1``, ...).

    Example:
        >>> tol = Tolerances(path=(0.05, 0.0), goal=(0.01, 0.01))
        >>> tol.check_path((0.0, 5.0), (0.06, 0.0))
        'path tolerance exceeded: joint1 error 0.06 rad > 0.05 rad'
    """

    path: tuple[float, ...] = (0.0, 0.0)
    goal: tuple[float, ...] = (0.0, 0.0)
    goal_time_ns: int = 0
    stopped_velocity: float = 0.01
    joint_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        for name in ('path', 'goal'):
            values = tuple(as_number(f'Tolerances.{name}[{j}]', v)
                           for j, v in enumerate(getattr(self, name)))
            if any(v < 0.0 for v in values):
                raise ValueError(f'Tolerances.{name} must be >= 0 (got {values})')
            object.__setattr__(self, name, values)
        if len(self.path) != len(self.goal):
            raise ValueError(f'Tolerances.path and goal must have one value per joint (got '
                             f'{len(self.path)} and {len(self.goal)})')
        object.__setattr__(self, 'goal_time_ns', as_count('Tolerances.goal_time_ns',
                                                          self.goal_time_ns))
        stopped = as_number('Tolerances.stopped_velocity', self.stopped_velocity)
        if stopped < 0.0:
            raise ValueError(f'Tolerances.stopped_velocity must be >= 0 (got {stopped})')
        object.__setattr__(self, 'stopped_velocity', stopped)

    def _violations(self, bounds: Floats, q: Sequence[float], q_ref: Sequence[float]) -> list[str]:
        out = []
        for j, (bound, actual, wanted) in enumerate(zip(bounds, q, q_ref, strict=True)):
            error = wanted - actual
            if bound > 0.0 and not abs(error) <= bound:
                out.append(f'{_joint_name(self.joint_names, j)} error {error:.6g} rad > '
                           f'{bound:.6g} rad')
        return out

    def check_path(self, q: Sequence[float], q_ref: Sequence[float]) -> str | None:
        """None while every |q_ref_i - q_i| <= path_i (rad; q measured, q_ref sampled), else
        the reason naming each joint outside, its error q_ref - q and its bound. A NaN position
        is outside. Applies while the trajectory runs (t < end_ns)."""
        violations = self._violations(self.path, q, q_ref)
        return 'path tolerance exceeded: ' + '; '.join(violations) if violations else None

    def check_goal(self, t_ns: int, q: Sequence[float], qd: Sequence[float],
                   trajectory: Trajectory) -> str | None:
        """The goal state at ``t_ns``: None (not decided), ``'reached'`` or the reason.

        Before ``trajectory.end_ns``: None. From it on, the goal is reached when every
        |q_goal_i - q_i| <= goal_i (rad; q_goal the last point) and every |qd_i| <=
        ``stopped_velocity`` (rad/s). Outside, it is None while t_ns - end_ns <= goal_time_ns
        (or goal_time_ns is 0: waits without limit), else the reason naming the joints.
        """
        if t_ns < trajectory.end_ns:
            return None
        violations = self._violations(self.goal, q, trajectory.final_positions)
        if self.stopped_velocity > 0.0:
            for j, v in enumerate(qd):
                if not abs(v) <= self.stopped_velocity:
                    violations.append(f'{_joint_name(self.joint_names, j)} velocity {v:.6g} '
                                      f'rad/s > {self.stopped_velocity:.6g} rad/s')
        if not violations:
            return 'reached'
        late = t_ns - trajectory.end_ns
        if self.goal_time_ns == 0 or late <= self.goal_time_ns:
            return None
        return (f'goal not reached {format_seconds(late)} after the end (goal_time '
                f'{format_seconds(self.goal_time_ns)}): ' + '; '.join(violations))


__all__ = ['END_VELOCITY_ZERO', 'MAX_POINTS', 'MAX_SEGMENTS', 'Tolerances', 'Trajectory',
           'TrajectoryPoint', 'segment_coefficients', 'validate_points']
