"""IK requests, ROS-free: the policy, the queue of requests waiting for their joint state, and
the kinematics node's configuration (docs/NODES.md#kinematics).

:func:`solve_ik_request` is one target in, one joint-space answer (or the reason there is
none): solve both branches (:func:`arm2r.kinematics.inverse_kinematics`), optionally clamp an
unreachable target onto the workspace boundary, choose the branch, and express each joint angle
as the 2 pi-equivalent nearest the current joint angle inside the joint limits
(:func:`arm2r.kinematics.equivalent_within_limits`), so the controller moves the short way
round and never past a limit. Relative angles (rad), positions in m in ``base_link``.
:class:`IKRequests` schedules requests by stamp (:class:`arm2r.schedule.TargetSchedule`),
answers them at their joint state and counts the outcomes. :func:`parse_joint_state`,
:func:`check_ik_request` and :func:`check_frame` are the node's input checks: every size and
length is checked before any per-element work, and a reason quotes at most a few dozen
characters of the input (a 10 MB ``frame_id`` costs O(1) and is never echoed).

Example:
    >>> from arm2r.model import ArmParams
    >>> answer = solve_ik_request(ArmParams(l1=1.0, l2=0.8), 1.0, 0.8, 'down', (6.0, 0.0))
    >>> [round(v, 6) for v in answer.q], answer.reason
    ([6.283185, 1.570796], 'ok')
    >>> solve_ik_request(ArmParams(l1=1.0, l2=0.8), 2.5, 0.0, 'nearest', (0.0, 0.0)).reason
    'beyond_reach'
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, TypeVar

from arm2r import description
from arm2r import kinematics as kin
from arm2r.inputs import as_number, as_pair
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.schedule import TargetSchedule
from arm2r.stamps import foreign_state_reason, seconds_to_ns

RequestT = TypeVar('RequestT')

#: Values of the ``branch`` option: elbow up (q2 <= 0), elbow down (q2 >= 0), or the branch
#: nearer the current joint angles (:func:`arm2r.kinematics.select_branch`).
BRANCHES = ('up', 'down', 'nearest')
#: Values of the ``unreachable`` option: answer nothing, or solve for the nearest reachable point.
UNREACHABLE = ('reject', 'clamp')

#: Reason keys of :attr:`IKAnswer.reason` besides ``'ok'``: the :class:`arm2r.kinematics.IKReason`
#: names in lower case (unreachable targets), ``'joint_limits'`` (no branch inside them) and
#: ``'clock_jumped_back'`` (pending when the clock was reset, :meth:`IKRequests.drop_all`).
REASONS = ('beyond_reach', 'inside_inner', 'at_origin', 'non_finite', 'joint_limits',
           'clock_jumped_back')

#: Parameters of the kinematics node besides the arm's (:data:`arm2r.params.ARM_PARAMETERS`).
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('joint_names', ['joint1', 'joint2'],
              'names of joint 1 and joint 2 in joint_states and ik_solution', length=2,
              read_only=True),
    ParamSpec('branch', 'nearest',
              'IK branch: up (q2 <= 0), down (q2 >= 0) or nearest to the current joint state',
              choices=BRANCHES),
    ParamSpec('unreachable', 'reject',
              'IK target out of reach: reject (empty answer) or clamp to the workspace boundary',
              choices=UNREACHABLE),
    ParamSpec('marker_rate', 30.0, 'maximum publication rate of ~/markers (wall time)', 'Hz',
              0.1, 1000.0),
    ParamSpec('target_timeout', 0.5,
              'an ik_request stamped more than this before now is stale; a force target is '
              'drawn for this long', 's', 0.0, 3600.0),
    ParamSpec('max_target_lead', 3600.0,
              'an ik_request stamped more than this after now is rejected', 's', 0.0, 1e6),
    ParamSpec('force_arrow_scale', 0.02, 'length of the force target arrow per newton', 'm/N',
              0.0, 10.0),
) + description.PARAMETERS

ALL_PARAMETERS = ARM_PARAMETERS + PARAMETERS


@dataclass(frozen=True)
class KinematicsConfig:
    """Validated configuration of the kinematics node (see :data:`PARAMETERS`)."""

    arm: ArmParams
    joint_names: tuple[str, str]
    branch: str
    unreachable: str
    marker_rate: float
    target_timeout: float
    max_target_lead: float
    force_arrow_scale: float
    #: ``<frame_prefix>base_link``: the frame of every pose published and accepted
    frame: str = 'base_link'

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> KinematicsConfig:
        """Build from ROS parameter values; raises ``ValueError`` naming the parameter."""
        v = check_values(PARAMETERS, values)
        arm = arm_params_from_values(values)
        return cls(arm=arm, joint_names=(v['joint_names'][0], v['joint_names'][1]),
                   branch=v['branch'], unreachable=v['unreachable'],
                   marker_rate=v['marker_rate'], target_timeout=v['target_timeout'],
                   max_target_lead=v['max_target_lead'],
                   force_arrow_scale=v['force_arrow_scale'],
                   frame=description.prefixed_frame(v['frame_prefix']))


#: The frame of every pose the node takes and gives (after its ``frame_prefix``); an input's
#: frame_id must be it or empty.
FRAME = 'base_link'
#: Longest ``frame_id`` compared with :data:`FRAME` or copied into an answer: a longer one is
#: rejected by its length alone.
MAX_FRAME_ID_CHARS = 256
#: Most entries of a joint state's name, position, velocity or effort array (the arm has 2):
#: a longer array is rejected by its length before any per-element work.
MAX_JOINT_ENTRIES = 64
#: Longest joint name looked at (a longer one cannot be one of ``joint_names``).
MAX_JOINT_NAME_CHARS = 256
#: Characters of an input string quoted in a reason, and names listed.
_QUOTE_CHARS = 40
_QUOTE_NAMES = 4


def _cut(text: str) -> str:
    """``text`` shortened to :data:`_QUOTE_CHARS` characters for a reason (says how long)."""
    if len(text) <= _QUOTE_CHARS:
        return text
    return f'{text[:_QUOTE_CHARS]}... ({len(text)} chars)'


def _name_list(names: list[str]) -> str:
    """The names as a short list literal: at most 4, each cut (see :func:`_cut`)."""
    shown = ', '.join(repr(_cut(n)) for n in names[:_QUOTE_NAMES])
    more = f', ... ({len(names)} names)' if len(names) > _QUOTE_NAMES else ''
    return f'[{shown}{more}]'


class JointSample(NamedTuple):
    """The arm's joint angles (rad) and velocities (rad/s) of one valid joint state."""

    q: tuple[float, float]
    qd: tuple[float, float] | None  # None: the joint state had no velocities


_isfinite = math.isfinite


def _all_finite(values) -> bool:
    return all(map(_isfinite, values))


def parse_joint_state(names, position, velocity, effort, expected: tuple[str, str]
                      ) -> JointSample | str:
    """The sample of a ``sensor_msgs/JointState`` (its ``name``, ``position``, ``velocity``,
    ``effort`` sequences) for the joints ``expected`` (in that order), or the rejection reason.

    The names may come in any order; velocities and efforts are empty or one per name; every
    number must be finite. Bounded work whatever the input: the array lengths are checked
    first (at most :data:`MAX_JOINT_ENTRIES`), then the name lengths (at most
    :data:`MAX_JOINT_NAME_CHARS`), then duplicates with a set (O(n)); a reason lists at most 4
    names of at most 40 characters each.

    Example:
        >>> parse_joint_state(['joint2', 'joint1'], [0.9, 0.3], [], [], ('joint1', 'joint2'))
        JointSample(q=(0.3, 0.9), qd=None)
        >>> parse_joint_state(['j'] * 10**5, [0.0], [], [], ('joint1', 'joint2'))
        'too many entries: 100000 names, 1 positions, 0 velocities, 0 efforts (at most 64 each)'
    """
    sizes = (len(names), len(position), len(velocity), len(effort))
    if sizes[0] == 2 and sizes[1] == 2 and sizes[2] in (0, 2) and sizes[3] in (0, 2):
        # The arm's own state (a joint state per simulator step): the same checks, in brief.
        a, b = names
        order = (0, 1) if (a, b) == expected else (1, 0) if (b, a) == expected else None
        if order is not None and a != b and len(a) <= MAX_JOINT_NAME_CHARS and \
                len(b) <= MAX_JOINT_NAME_CHARS and all(map(_isfinite, position)) and \
                all(map(_isfinite, velocity)) and all(map(_isfinite, effort)):
            i, j = order
            q = (float(position[i]), float(position[j]))
            return JointSample(q, (float(velocity[i]), float(velocity[j])) if sizes[2] else None)
    if max(sizes) > MAX_JOINT_ENTRIES:
        return (f'too many entries: {sizes[0]} names, {sizes[1]} positions, {sizes[2]} '
                f'velocities, {sizes[3]} efforts (at most {MAX_JOINT_ENTRIES} each)')
    names = list(names)
    longest = max((len(n) for n in names), default=0)
    if longest > MAX_JOINT_NAME_CHARS:
        return (f'joint name of {longest} characters in {_name_list(names)} (at most '
                f'{MAX_JOINT_NAME_CHARS})')
    if len(set(names)) != len(names):
        return f'duplicate joint names {_name_list(names)}'
    if len(names) != len(expected) or set(names) != set(expected):
        return f'joint names {_name_list(names)} do not match joint_names {list(expected)}'
    n = len(names)
    if sizes[1] != n:
        return f'{sizes[1]} positions for {n} joint names'
    if sizes[2] not in (0, n):
        return f'{sizes[2]} velocities for {n} joint names'
    if sizes[3] not in (0, n):
        return f'{sizes[3]} efforts for {n} joint names'
    if not (_all_finite(position) and _all_finite(velocity) and _all_finite(effort)):
        return 'non-finite position, velocity or effort'
    i, j = names.index(expected[0]), names.index(expected[1])
    q = (float(position[i]), float(position[j]))
    qd = (float(velocity[i]), float(velocity[j])) if sizes[2] else None
    return JointSample(q, qd)


def check_frame(frame_id: str, frame: str = FRAME) -> str | None:
    """None when ``frame_id`` is ``frame`` (the node's prefixed :data:`FRAME`) or empty, else
    the rejection reason (an id longer than :data:`MAX_FRAME_ID_CHARS` is rejected by its
    length, quoted cut).

    Example:
        >>> check_frame('') is None, check_frame('world')
        (True, "frame_id 'world' is not 'base_link' (or empty)")
        >>> check_frame('base_link', 'left_arm/base_link')
        "frame_id 'base_link' is not 'left_arm/base_link' (or empty)"
    """
    if len(frame_id) <= MAX_FRAME_ID_CHARS and frame_id in ('', frame):
        return None
    return f"frame_id '{_cut(frame_id)}' is not '{frame}' (or empty)"


def check_ik_request(frame_id: str, position, orientation, frame: str = FRAME) -> str | None:
    """None for a valid IK request (``frame_id`` per :func:`check_frame` against ``frame``, the
    ``position`` (x, y, z) m and ``orientation`` (x, y, z, w) all finite), else the rejection
    reason."""
    reason = check_frame(frame_id, frame)
    if reason is None and not (_all_finite(position) and _all_finite(orientation)):
        x, y, z = position
        reason = f'non-finite pose (position {x}, {y}, {z})'
    return reason


def check_wrench(frame_id: str, values, frame: str = FRAME) -> str | None:
    """None for a valid force target (``frame_id`` per :func:`check_frame` against ``frame``,
    the six ``values``, force then torque (N, N m), finite), else the rejection reason."""
    reason = check_frame(frame_id, frame)
    if reason is None and not _all_finite(values):
        reason = 'non-finite wrench'
    return reason


def answer_frame(frame_id: str) -> str:
    """The ``frame_id`` an IK answer copies from its request: the request's, unless longer than
    :data:`MAX_FRAME_ID_CHARS` (rejected; then empty), so no answer carries unbounded text."""
    return frame_id if len(frame_id) <= MAX_FRAME_ID_CHARS else ''


@dataclass(frozen=True)
class IKAnswer:
    """The answer to one IK request.

    Attributes:
        q: the joint angles ``(q1, q2)`` (rad) to command, or None when there is no answer.
        reason: ``'ok'`` or one of :data:`REASONS`.
        text: ``''`` when solved, else what is wrong, for a person (with numbers).
        clamped_to: the workspace point solved for instead of an unreachable target (the
            ``clamp`` option), else None.
    """

    q: tuple[float, float] | None
    reason: str
    text: str
    clamped_to: tuple[float, float] | None = None


def solve_ik_request(p: ArmParams, x: float, y: float, branch: str, q_current,
                     unreachable: str = 'reject') -> IKAnswer:
    """Joint angles reaching the target ``(x, y)`` (m) from the joint angles ``q_current`` (rad).

    * Unreachable targets (beyond ``l1 + l2``, inside ``|l1 - l2|``, the base of an arm with
      ``l1 != l2``): no answer with ``unreachable='reject'``; with ``'clamp'`` the target is
      moved onto the nearest point of the workspace (:func:`arm2r.kinematics.clamp_to_workspace`)
      and solved there. A non-finite target is never clamped.
    * ``branch``: ``'up'`` or ``'down'`` solve that branch only; ``'nearest'`` tries the branch
      with the smaller largest joint move within the joint limits first (ties: up), then the
      other one.
    * The base of an arm with ``l1 = l2`` is reached folded with any q1: ``'nearest'`` keeps the
      current q1 (no move of joint 1), ``'up'``/``'down'`` use q1 = 0 (as
      :func:`arm2r.kinematics.inverse_kinematics`); q2 = -pi (up) or +pi (down), one pose: where
      the limits hold both, the one nearer the current q2 (as every angle, below).
    * Each joint angle is the 2 pi-equivalent nearest ``q_current`` inside its limits
      (``p.q1_min .. p.q1_max``, ``p.q2_min .. p.q2_max``); a branch with a joint that has none
      is not an answer (reason ``'joint_limits'`` when no branch is left).

    Raises ValueError (naming the argument) for non-numbers, a bad ``branch`` or ``unreachable``
    value, or a non-finite ``q_current``; a NaN/inf target is an answer with reason
    ``'non_finite'``.
    """
    if branch not in BRANCHES:
        raise ValueError(f'branch must be one of {BRANCHES} (got {branch!r})')
    if unreachable not in UNREACHABLE:
        raise ValueError(f'unreachable must be one of {UNREACHABLE} (got {unreachable!r})')
    x = as_number('x', x, finite=False) if not (isinstance(x, float) and x != x) else x
    y = as_number('y', y, finite=False) if not (isinstance(y, float) and y != y) else y
    q_now = as_pair('q_current', q_current)
    if q_now is None:
        raise ValueError('q_current must be one pair of joint angles (q1, q2)')
    # Plain floats through the kernels (an answer per joint state is on the IK round trip):
    # (q1_up, q2_up, q1_down, q2_down, IKReason value) of the target solved.
    tx, ty = x, y
    solution = kin.inverse_kinematics_scalar(p, tx, ty)
    clamped = None
    if solution[4] != _OK and unreachable == 'clamp' and solution[4] != _NON_FINITE:
        clamped = kin.clamp_to_workspace(p, x, y)
        # The clamped point is on the boundary circle only to rounding (|E| may come out an ulp
        # inside it, where q2 is off 0 or pi by ~sqrt(ulp) = 1e-8 rad): solve it as a point on
        # the boundary, i.e. moved outwards (beyond reach) or inwards (in the hole) by half the
        # boundary tolerance, where the cosine is clipped and q2 is exactly 0 or pi.
        nudge = 0.5 * kin.BOUNDARY_TOLERANCE
        scale = 1.0 + nudge if solution[4] == kin.IKReason.BEYOND_REACH else 1.0 - nudge
        tx, ty = clamped[0] * scale, clamped[1] * scale
        solution = kin.inverse_kinematics_scalar(p, tx, ty)
    if solution[4] != _OK:  # the reason's text is built by the full function (rare path)
        full = kin.inverse_kinematics(p, tx, ty)
        return IKAnswer(None, full.reason.name.lower(), full.message, clamped)
    q1u, q2u, q1d, q2d, _ = solution
    c1, c2 = q_now

    def within(a1: float, a2: float) -> tuple[float, float]:
        return (kin.equivalent_within_limits_scalar(a1, c1, p.q1_min, p.q1_max),
                kin.equivalent_within_limits_scalar(a2, c2, p.q2_min, p.q2_max))

    if branch == 'nearest':
        # kinematics.select_branch's rule: the smaller largest joint move to the branch's
        # equivalents within the limits (none: infinite), ties to elbow up.
        up, down = within(q1u, q2u), within(q1d, q2d)
        up_first = not _largest_move(down, q_now) < _largest_move(up, q_now)
        base = (clamped if clamped is not None else (x, y)) == (0.0, 0.0)
        if base:  # folded at the base: q1 is free, so it stays
            q1u = q1d = c1
            up, down = within(c1, q2u), within(c1, q2d)
        raw = [(q1u, q2u), (q1d, q2d)] if up_first else [(q1d, q2d), (q1u, q2u)]
        candidates = (up, down) if up_first else (down, up)
    else:
        raw = [(q1u, q2u) if branch == 'up' else (q1d, q2d)]
        candidates = (within(*raw[0]),)
    for q in candidates:
        if not (math.isnan(q[0]) or math.isnan(q[1])):
            return IKAnswer(q, 'ok', '', clamped)
    return IKAnswer(None, 'joint_limits', (
        f'no {branch} solution inside the joint limits q1 in [{p.q1_min:.4f}, {p.q1_max:.4f}], '
        f'q2 in [{p.q2_min:.4f}, {p.q2_max:.4f}] (branches {raw})'), clamped)


_OK, _NON_FINITE = int(kin.IKReason.OK), int(kin.IKReason.NON_FINITE)


def _largest_move(q: tuple[float, float], q_now: tuple[float, float]) -> float:
    """max_i |q_i - q_now_i| (rad); infinite when a joint angle is NaN (no equivalent)."""
    m1, m2 = abs(q[0] - q_now[0]), abs(q[1] - q_now[1])
    return max(m1 if m1 == m1 else math.inf, m2 if m2 == m2 else math.inf)


class IKRequest(NamedTuple):
    """What the kinematics node keeps of an IK request until its answer: the request's stamp
    (s, ns) and frame, which the answer copies, and its target (m), which the logs quote."""
    sec: int
    nanosec: int
    frame_id: str
    x: float
    y: float


class IKRequests(Generic[RequestT]):
    """IK requests between arrival and answer, and the counts of their outcomes (sim time, ns).

    A request is any payload (the node keeps the message) with its target ``(x, y)``. It is
    scheduled by its stamp (:class:`arm2r.schedule.TargetSchedule`: 0 = at the next joint state)
    and answered by :func:`solve_ik_request` at the joint state that makes it due, from that
    state's joint angles. Every request offered is answered exactly once: accepted ones by
    :meth:`answer_due` or :meth:`drop_all`, rejected ones by the reason :meth:`offer` returns,
    and one evicted from the full queue by a nearer request (the farthest-future one,
    :class:`arm2r.schedule.TargetSchedule`) by :meth:`take_expired` right after that offer.

    Example:
        >>> requests = IKRequests(KinematicsConfig.from_values({}))
        >>> requests.offer(0, 'r1', (1.0, 0.8), now_ns=None) is None
        True
        >>> answers, expired = requests.answer_due(1_000_000, (0.0, 1.0))
        >>> [(r, [round(v, 6) for v in a.q]) for r, a in answers], expired, requests.solved
        ([('r1', [0.0, 1.570796])], [], 1)
    """

    def __init__(self, config: KinematicsConfig) -> None:
        self._schedule: TargetSchedule[tuple[RequestT, tuple[float, float]]] = TargetSchedule(
            seconds_to_ns(config.target_timeout), seconds_to_ns(config.max_target_lead))
        self.configure(config)
        self.solved = 0
        self.clamped = 0
        #: answered without joint angles, by :attr:`IKAnswer.reason`
        self.unsolved: collections.Counter[str] = collections.Counter()

    def configure(self, config: KinematicsConfig) -> None:
        """Use ``config`` (arm, branch, unreachable, timeouts) from now on."""
        self._config = config
        self._schedule.target_timeout_ns = seconds_to_ns(config.target_timeout)
        self._schedule.max_lead_ns = seconds_to_ns(config.max_target_lead)

    def __len__(self) -> int:
        """Requests accepted and waiting for their joint state."""
        return len(self._schedule)

    def offer(self, stamp_ns: int, request: RequestT, target: tuple[float, float],
              now_ns: int | None) -> str | None:
        """Queue ``request`` for ``target`` (m); None if accepted, else the rejection reason."""
        return self._schedule.offer(stamp_ns, (request, target), now_ns)

    def answer_due(self, now_ns: int, q_now: tuple[float, float]
                   ) -> tuple[list[tuple[RequestT, IKAnswer]], list[tuple[RequestT, str]]]:
        """Answers to the requests due at a joint state stamped ``now_ns`` with angles ``q_now``,
        and the requests queued before the first joint state that were stale by then, with the
        rejection reason (answer them as rejected on arrival)."""
        c = self._config
        answers = []
        for request, (x, y) in self._schedule.due(now_ns):
            answer = solve_ik_request(c.arm, x, y, c.branch, q_now, c.unreachable)
            self.clamped += answer.clamped_to is not None
            self._count(answer)
            answers.append((request, answer))
        return answers, self.take_expired()

    def take_expired(self) -> list[tuple[RequestT, str]]:
        """The accepted requests dropped without an answer since the last call, with the reason
        (answer them as rejected): evicted from the full queue by a nearer one (after
        :meth:`offer`), or queued before the first joint state and stale by then (after
        :meth:`answer_due`, which returns them)."""
        return [(request, reason)
                for _stamp, (request, _target), reason in self._schedule.take_expired()]

    def drop_all(self) -> list[tuple[RequestT, IKAnswer]]:
        """The clock was reset (a joint state stamped before the previous one): every pending
        request is answered without angles, and scheduling restarts from the next stamp."""
        dropped = self._schedule.clear()
        self._schedule.restart_time()
        answer = IKAnswer(None, 'clock_jumped_back', 'the clock jumped back')
        for _ in dropped:
            self._count(answer)
        return [(request, answer) for request, _target in dropped]

    def totals(self) -> dict[str, int]:
        """The counts under their /diagnostics keys: ``ik_solved``, ``ik_clamped``,
        ``ik_unsolved`` (all reasons; by reason in :attr:`unsolved`), ``ik_pending``."""
        return {'ik_solved': self.solved, 'ik_clamped': self.clamped,
                'ik_unsolved': sum(self.unsolved.values()), 'ik_pending': len(self)}

    def _count(self, answer: IKAnswer) -> None:
        if answer.q is None:
            self.unsolved[answer.reason] += 1
        else:
            self.solved += 1


#: Wall seconds without a joint state after which a stamp going back is a restarted simulator
#: even while two publishers are matched (a killed one stays matched until its DDS lease ends).
RESTART_QUIET_S = 0.5


class FollowedClock:
    """The kinematics node's *now*: the stamp (integer ns, sim time) of the last joint state
    accepted from the one simulator it follows.

    :meth:`accept` takes a valid state's stamp and its arrival (wall s, monotonic). While the
    followed source is live (a state within :data:`RESTART_QUIET_S`) and ``joint_states`` has
    more than one publisher, a stamp that is not the followed source's next
    (:func:`arm2r.stamps.foreign_state_reason`, the controller's rule: at or before the last,
    or more than 10 s after it) is another source's: rejected, nothing changes. Otherwise it is
    accepted; a stamp before the last one then is a clock reset (a restarted simulator), said
    by :attr:`jumped_from` (the now it jumped back from) and counted in :attr:`jumps_back`.

    Example:
        >>> clock = FollowedClock()
        >>> clock.accept(5_000_000, 0.0, lambda: 2), clock.now_ns
        (None, 5000000)
        >>> clock.accept(1_000_000, 0.1, lambda: 2)[:31]
        'joint state from another source'
        >>> clock.accept(1_000_000, 0.1, lambda: 1), clock.jumped_from, clock.jumps_back
        (None, 5000000, 1)
    """

    def __init__(self) -> None:
        self.now_ns: int | None = None
        self.jumped_from: int | None = None
        self.jumps_back = 0
        self._last_wall = -math.inf

    def accept(self, stamp_ns: int, wall_s: float, publishers, nodes=None) -> str | None:
        """None if the state stamped ``stamp_ns`` is accepted (now = ``stamp_ns``), else why it
        is another source's. ``publishers()`` (the matched count) is asked only when the stamp
        breaks the rule, ``nodes()`` (how many nodes publish: a killed simulator and its
        restarted self are one) instead once the followed source is quiet; without ``nodes`` a
        quiet source's successor is always accepted."""
        now = self.now_ns
        self.jumped_from = None
        if now is not None:
            foreign = foreign_state_reason(stamp_ns, now)
            if foreign is not None:
                if wall_s - self._last_wall < RESTART_QUIET_S:
                    if publishers() > 1:
                        return foreign
                elif nodes is not None and nodes() > 1:
                    return foreign
            if stamp_ns < now:
                self.jumped_from = now
                self.jumps_back += 1
        self.now_ns = stamp_ns
        self._last_wall = wall_s
        return None


class ForceArrow:
    """The force target the kinematics node draws at the end effector, and for how long.

    A wrench stamped ``s > 0`` is in force from ``s``, one stamped 0 from the node's *now* (the
    next joint state's stamp if none has arrived yet); it is drawn until it is older than
    ``target_timeout`` (the wrench stream's expiry at the controller) or the clock is reset.
    Units: N for the force, m/N for the arrow scale, integer ns of sim time.

    Example:
        >>> arrow = ForceArrow()
        >>> arrow.offer(10.0, -5.0, stamp_ns=0, now_ns=None)
        >>> arrow.end((1.8, 0.0), now_ns=1_000, timeout_ns=500, scale=0.02)
        (2.0, -0.1)
        >>> arrow.end((1.8, 0.0), now_ns=1_501, timeout_ns=500, scale=0.02) is None
        True
    """

    def __init__(self) -> None:
        # (fx, fy, in force since ns, or None: from the next joint state)
        self._force: tuple[float, float, int | None] | None = None

    def offer(self, fx: float, fy: float, stamp_ns: int, now_ns: int | None) -> None:
        """A new force target (fx, fy) stamped ``stamp_ns`` (0 = now) replaces the last one."""
        self._force = (fx, fy, stamp_ns if stamp_ns > 0 else now_ns)

    def clear(self) -> None:
        """Forget the force target (the clock was reset)."""
        self._force = None

    def end(self, tip: tuple[float, float], now_ns: int, timeout_ns: int, scale: float
            ) -> tuple[float, float] | None:
        """Where the arrow from the end effector ``tip`` ends (``tip + scale * F``, m), or None
        when there is nothing to draw (no force, a zero force or scale, expired)."""
        if self._force is None:
            return None
        fx, fy, since = self._force
        if since is None:
            since = now_ns
            self._force = (fx, fy, since)
        if now_ns - since > timeout_ns or scale <= 0.0 or not (fx or fy):
            return None
        return tip[0] + scale * fx, tip[1] + scale * fy


__all__ = ['ALL_PARAMETERS', 'BRANCHES', 'FRAME', 'FollowedClock', 'ForceArrow', 'IKAnswer',
           'IKRequests', 'JointSample', 'KinematicsConfig', 'MAX_FRAME_ID_CHARS',
           'MAX_JOINT_ENTRIES', 'MAX_JOINT_NAME_CHARS', 'PARAMETERS', 'REASONS',
           'RESTART_QUIET_S', 'UNREACHABLE', 'answer_frame', 'check_frame', 'check_ik_request',
           'check_wrench', 'parse_joint_state', 'solve_ik_request']
