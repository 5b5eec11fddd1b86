"""The torque controller of the 2R arm without ROS: one torque per joint state, in one of 3 modes.

:class:`TorqueController` takes stamps (integer ns, sim time) and plain floats and returns plain
floats; :class:`arm2r.ros.torque_controller_node.TorqueControllerNode` only converts messages
to these calls and publishes what they return. The behaviour is the contract of
docs/NODES.md#torque_controller (time and stamps: docs/NODES.md#time-and-stamps). SI units,
RELATIVE joint angles (rad), forces in ``base_link``.

Modes (``mode``, switchable at runtime; the laws are :mod:`arm2r.control`):

* ``joint``: tau = Kp (q_ref - q) + Kd (qd_ref - qd) + g(q) + M(q) qdd_ref along a
  :class:`~arm2r.control.MinimumJerkPath` limited by ``max_joint_velocity`` (duration at least
  ``min_move_duration``). A new target re-plans from the REFERENCE state (position, velocity,
  acceleration of the current path) at the target's effective time: the reference stays
  continuous up to the acceleration, so a far target never makes a torque spike.
* ``wrench``: tau = J(q)^T F (+ g(q) if ``gravity_compensation``).
* ``cartesian``: F = K (x_d - x) - D xdot, tau = J(q)^T F (+ g(q) if ``gravity_compensation``).

Every torque is clamped to ``max_effort``; a non-finite result is never returned (None, counted
in ``internal_errors``).

Time: *now* is the stamp of the latest joint state (never a clock of its own), so a lockstep
loop or a bag replay is deterministic; internally times are seconds since the first joint state
(float precision with wall-clock stamps). Targets are scheduled by
:class:`arm2r.schedule.TargetSchedule`: stamp 0 = effective at the next joint state, a future
stamp waits (bounded queue of :data:`MAX_PENDING`; when it is full a nearer target evicts the
farthest-future one, rejected late through ``reject``), stale and far-future stamps (more than
``max_target_lead``, 10 s by default) are rejected with the reason. A target's *effective time*
is its stamp (the joint state's for stamp 0); a joint target's path starts there, so a target
that arrives one cycle late gives the commands of one on time from the next cycle on. A target
that becomes effective with a stamp older than the target (or hold) in force arrived out of
order: on time it would already have been replaced, so it is ignored (``superseded_targets``).

Joint and pose targets are goals (in force until replaced); wrenches are a stream: when the
wrench in force is older than ``target_timeout`` the controller holds the current pose (logged
once) until a new wrench takes effect.

Holding the pose: with no target yet, after a mode switch, after a wrench timeout and after time
went back, the arm holds the position measured at that joint state, q_hold:
tau = Kp (q_hold - q) - Kd qd + g(q) (the joint law at rest). On a mode switch the targets of
the new mode that took effect before it are forgotten; a target for an inactive mode is checked
and scheduled as usual and discarded when it becomes effective. Time going backwards with one
joint_states publisher (a restarted simulator) drops the pending targets, restarts the time
base and holds.

One simulator: while joint_states has more than one publisher (the caller says so with
``single_source``), a state stamped at or before the last accepted one comes from another source
(a bag replay, a second simulator) and is rejected without changing anything, and so is one
more than MAX_FOLLOWED_STEP_NS after it (a stray publisher with wall-clock stamps; the rule is
:func:`arm2r.stamps.foreign_state_reason`, the kinematics node follows it too), unless the
followed source went quiet (stale) and every publisher is one node (then it is a restart).

Message checks (:func:`sizes_reason`, :func:`match_joint_names`, :func:`frame_reason`): sizes
before any per-element work, O(n) passes, inputs quoted short (:func:`quote`).

Example (default arm: l1 = 1, l2 = 0.8 m, uniform rods of 1 and 0.8 kg, gravity -9.81 m/s^2 y):
    >>> c = TorqueController(ControllerConfig.from_values({'mode': 'wrench'}))
    >>> def show(tau): return tuple(round(v, 6) for v in tau)
    >>> show(c.on_joint_state(1_000_000_000, (0.0, 0.0), (0.0, 0.0)))   # hold: g(q)
    (15.8922, 3.1392)
    >>> c.offer_wrench(0, (0.0, 2.0)) is None                             # accepted
    True
    >>> show(c.on_joint_state(1_010_000_000, (0.0, 0.0), (0.0, 0.0)))   # + J^T F = (3.6, 1.6)
    (19.4922, 4.7392)
    >>> c.offer_wrench(100_000_000, (1.0, 0.0))
    'stale stamp 0.1 s: 0.91 s older than now (1.01 s), more than target_timeout 0.5 s'
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from arm2r.control import (
    MinimumJerkPath,
    clamp_float,
    impedance_torque,
    pd_gravity_torque_floats,
    wrench_torque,
)
from arm2r.dynamics import inverse_dynamics
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.schedule import TargetSchedule
from arm2r.stamps import (  # MAX_FOLLOWED_STEP_NS: the one-source rule's, re-exported
    MAX_FOLLOWED_STEP_NS,
    foreign_state_reason,
    format_seconds,
    seconds_to_ns,
)
from arm2r.trajectory import (
    MAX_POINTS,
    Tolerances,
    Trajectory,
    TrajectoryPoint,
    validate_points,
)

__all__ = ['ALL_PARAMETERS', 'MAX_FOLLOWED_STEP_NS', 'MAX_FRAME_CHARS', 'MAX_JOINTS',
           'MAX_NAME_CHARS', 'MAX_PENDING', 'MODES', 'PARAMETERS', 'ControllerConfig', 'Log',
           'RecordingLog', 'TorqueController', 'frame_reason', 'match_joint_names', 'quote',
           'sizes_reason', 'trajectory_sizes_reason']

MODES = ('wrench', 'joint', 'cartesian')
#: Bound of each mode's pending target queue (docs/NODES.md#time-and-stamps).
MAX_PENDING = 1000
#: Bounds of an input message, checked before any per-element work: entries of a JointState's
#: name, position and velocity; characters of one joint name and of a frame_id.
MAX_JOINTS = 64
MAX_NAME_CHARS = 256
MAX_FRAME_CHARS = 256
#: Accepted frame_id of the targets.
ACCEPTED_FRAMES = ('', 'base_link')


# --------------------------------------------------------------------------- message checks

def quote(text: str, limit: int = 40) -> str:
    """``repr`` of at most ``limit`` characters of ``text`` (sliced before formatting, so a
    10 MB input costs no 10 MB string).

    Example:
        >>> quote('x' * 1000, 5)
        "'xxxxx'... (1000 chars)"
    """
    return repr(text) if len(text) <= limit else f'{text[:limit]!r}... ({len(text)} chars)'


def _quote_names(names: list[str], shown: int = 4) -> str:
    more = f', ... ({len(names)} names)' if len(names) > shown else ''
    return '[' + ', '.join(quote(n) for n in names[:shown]) + more + ']'


def sizes_reason(names: Sequence[str], position: Sequence[float], velocity: Sequence[float]
                 ) -> str | None:
    """Why a JointState is too big to look at (None if not): more than MAX_JOINTS names,
    positions or velocities, or a name longer than MAX_NAME_CHARS. O(len(names)) at most, and
    only once the lengths are known to be bounded.

    Example:
        >>> sizes_reason(['joint1'] * 100_000, [0.0], [])
        '100000 names, 1 positions, 0 velocities: at most 64 each'
    """
    n, p, v = len(names), len(position), len(velocity)
    if n > MAX_JOINTS or p > MAX_JOINTS or v > MAX_JOINTS:
        return f'{n} names, {p} positions, {v} velocities: at most {MAX_JOINTS} each'
    longest = max((len(n) for n in names), default=0)
    if longest > MAX_NAME_CHARS:
        return f'a joint name of {longest} characters (at most {MAX_NAME_CHARS})'
    return None


def match_joint_names(names: Sequence[str], expected: Sequence[str]) -> tuple[int, int] | str:
    """Indices of expected[0], expected[1] in ``names`` (any order), or the rejection reason.

    O(len(names)) (a set finds duplicates); call :func:`sizes_reason` first to bound it.

    Example:
        >>> match_joint_names(['joint2', 'joint1'], ('joint1', 'joint2'))
        (1, 0)
        >>> match_joint_names(['joint1', 'joint1'], ('joint1', 'joint2'))
        "duplicate joint name 'joint1' in ['joint1', 'joint1']"
    """
    names = list(names)
    seen: set[str] = set()
    for name in names:
        if name in seen:
            return f'duplicate joint name {quote(name)} in {_quote_names(names)}'
        seen.add(name)
    if len(names) != 2 or seen != set(expected):
        return f'joint names {_quote_names(names)} do not match joint_names {list(expected)!r}'
    return names.index(expected[0]), names.index(expected[1])


def trajectory_sizes_reason(joint_names: Sequence[str], points: Sequence[object]) -> str | None:
    """Why a JointTrajectory is too big to look at (None if not): more than MAX_JOINTS joint
    names, more than MAX_POINTS points, or a name longer than MAX_NAME_CHARS; only lengths are
    read before the names are known to be few.

    Example:
        >>> trajectory_sizes_reason(['joint1', 'joint2'], [()] * 20_000)
        '20000 points: at most 10000'
    """
    if len(points) > MAX_POINTS:
        return f'{len(points)} points: at most {MAX_POINTS}'
    return sizes_reason(joint_names, (), ())


def frame_reason(frame_id: str) -> str | None:
    """Why a target's ``frame_id`` is refused (None: '' or 'base_link'); the length is checked
    before any comparison.

    Example:
        >>> frame_reason('x' * 10_000_000)
        'frame_id of 10000000 characters is not base_link (or empty)'
    """
    if len(frame_id) > MAX_FRAME_CHARS:
        return f'frame_id of {len(frame_id)} characters is not base_link (or empty)'
    if frame_id in ACCEPTED_FRAMES:
        return None
    return f'frame_id {quote(frame_id)} is not base_link (or empty)'


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('mode', 'joint', 'control mode (switchable at runtime)', choices=MODES),
    ParamSpec('gravity_compensation', True, 'add g(q) to the wrench and cartesian laws'),
    ParamSpec('kp', [100.0, 50.0], 'joint PD stiffness per joint (joint mode and pose hold)',
              'N m/rad', 0.0, 1e5, length=2),
    ParamSpec('kd', [25.0, 6.0], 'joint PD damping per joint (joint mode and pose hold)',
              'N m s/rad', 0.0, 1e4, length=2),
    ParamSpec('max_joint_velocity', 1.0, 'peak joint speed of a joint-mode move', 'rad/s',
              1e-3, 100.0),
    ParamSpec('min_move_duration', 0.2, 'shortest joint-mode move', 's', 1e-3, 3600.0),
    ParamSpec('cartesian_stiffness', [200.0, 200.0], 'impedance stiffness [Kx, Ky]', 'N/m',
              0.0, 1e6, length=2),
    ParamSpec('cartesian_damping', [20.0, 20.0], 'impedance damping [Dx, Dy]', 'N s/m',
              0.0, 1e5, length=2),
    ParamSpec('max_effort', [50.0, 25.0],
              'clamp of every command per joint (at most the arm model tau1_max, tau2_max)',
              'N m', 0.0, 1e6, length=2),
    ParamSpec('target_timeout', 0.5,
              'stale target stamp age; also the wrench stream timeout (sim time)', 's',
              1e-3, 3600.0),
    ParamSpec('max_target_lead', 10.0, 'reject target stamps further ahead of now', 's',
              0.0, 1e9),
    ParamSpec('state_timeout', 0.5, 'warn when no joint state arrives for this long (wall)',
              's', 0.01, 3600.0),
    ParamSpec('joint_names', ['joint1', 'joint2'], 'names of the joints in joint_states',
              length=2, read_only=True),
    ParamSpec('trajectory_kp', [400.0, 400.0],
              'computed-torque stiffness per joint of ~/joint_trajectory tracking (wn^2)',
              '1/s^2', 0.0, 1e6, length=2),
    ParamSpec('trajectory_kd', [40.0, 40.0],
              'computed-torque damping per joint of ~/joint_trajectory tracking (2 wn)',
              '1/s', 0.0, 1e4, length=2),
    ParamSpec('path_tolerance', [0.1, 0.1],
              'largest abs(q_ref - q) per joint while a trajectory runs (0 = unchecked)', 'rad',
              0.0, 100.0, length=2),
    ParamSpec('goal_tolerance', [0.01, 0.01],
              'largest abs(q_goal - q) per joint at a trajectory end (0 = unchecked)', 'rad',
              0.0, 100.0, length=2),
    ParamSpec('goal_time', 1.0,
              'time after the end of a trajectory to be within goal_tolerance (0 = no limit)', 's',
              0.0, 3600.0),
    ParamSpec('stopped_velocity_tolerance', 0.01,
              'largest abs(qd) per joint at the goal of a trajectory (0 = unchecked)', 'rad/s',
              0.0, 100.0),
)

#: The arm model's parameters and the controller's: everything the node declares.
ALL_PARAMETERS: tuple[ParamSpec, ...] = ARM_PARAMETERS + PARAMETERS


@dataclass(frozen=True)
class ControllerConfig:
    """The validated configuration of the torque controller (all parameters, SI units).

    Example:
        >>> ControllerConfig.from_values({'mode': 'wrench'}).kp
        (100.0, 50.0)
        >>> ControllerConfig.from_values({'max_effort': [60.0, 25.0]})
        Traceback (most recent call last):
        ...
        ValueError: parameter 'max_effort' = [60.0, 25.0]: joint 1 limit 60.0 N m is above the \
arm's effort limit tau1_max = 50.0 N m

    """

    arm: ArmParams
    mode: str
    gravity_compensation: bool
    kp: tuple[float, float]
    kd: tuple[float, float]
    max_joint_velocity: float
    min_move_duration: float
    cartesian_stiffness: tuple[float, float]
    cartesian_damping: tuple[float, float]
    max_effort: tuple[float, float]
    target_timeout: float
    max_target_lead: float
    state_timeout: float
    joint_names: tuple[str, str]
    trajectory_kp: tuple[float, float] = (400.0, 400.0)
    trajectory_kd: tuple[float, float] = (40.0, 40.0)
    path_tolerance: tuple[float, float] = (0.1, 0.1)
    goal_tolerance: tuple[float, float] = (0.01, 0.01)
    goal_time: float = 1.0
    stopped_velocity_tolerance: float = 0.01

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> ControllerConfig:
        """Validate parameter values (missing ones take defaults); raise ValueError naming one."""
        arm = arm_params_from_values(values)
        v = check_values(PARAMETERS, values)
        max_effort = tuple(v['max_effort'])
        arm_limits = (arm.tau1_max, arm.tau2_max)
        for i, (limit, arm_limit) in enumerate(zip(max_effort, arm_limits, strict=True)):
            if limit > arm_limit:
                raise ValueError(
                    f"parameter 'max_effort' = {list(max_effort)!r}: joint {i + 1} limit "
                    f"{limit!r} N m is above the arm's effort limit tau{i + 1}_max = "
                    f'{arm_limit!r} N m')
        return cls(
            arm=arm, mode=v['mode'], gravity_compensation=v['gravity_compensation'],
            kp=tuple(v['kp']), kd=tuple(v['kd']), max_joint_velocity=v['max_joint_velocity'],
            min_move_duration=v['min_move_duration'],
            cartesian_stiffness=tuple(v['cartesian_stiffness']),
            cartesian_damping=tuple(v['cartesian_damping']), max_effort=max_effort,
            target_timeout=v['target_timeout'], max_target_lead=v['max_target_lead'],
            state_timeout=v['state_timeout'], joint_names=tuple(v['joint_names']),
            trajectory_kp=tuple(v['trajectory_kp']), trajectory_kd=tuple(v['trajectory_kd']),
            path_tolerance=tuple(v['path_tolerance']),
            goal_tolerance=tuple(v['goal_tolerance']), goal_time=v['goal_time'],
            stopped_velocity_tolerance=v['stopped_velocity_tolerance'])


class Log(Protocol):
    """Where the controller says what it did: an rclpy logger fits (``throttle_duration_sec``
    is passed for the messages that can repeat every cycle)."""

    def debug(self, message: str, **kwargs: Any) -> Any: ...
    def info(self, message: str, **kwargs: Any) -> Any: ...
    def warning(self, message: str, **kwargs: Any) -> Any: ...
    def error(self, message: str, **kwargs: Any) -> Any: ...


class RecordingLog:
    """A :class:`Log` that keeps the last ``maxlen`` (level, message) pairs in ``records``."""

    def __init__(self, maxlen: int = 1000) -> None:
        self.records: collections.deque[tuple[str, str]] = collections.deque(maxlen=maxlen)

    def debug(self, message: str, **kwargs: Any) -> None:
        self.records.append(('debug', message))

    def info(self, message: str, **kwargs: Any) -> None:
        self.records.append(('info', message))

    def warning(self, message: str, **kwargs: Any) -> None:
        self.records.append(('warning', message))

    def error(self, message: str, **kwargs: Any) -> None:
        self.records.append(('error', message))


class TorqueController:
    """Modes, targets and their stamp schedule, the hold, the wrench timeout (module docstring).

    Args:
        config: the validated configuration (:class:`ControllerConfig`).
        log: where events are told (default: a :class:`RecordingLog`, ``self.log``).
        reject: called as ``reject(mode, reason)`` for a target that was accepted before the
            first joint state (or before time went back) and turns out stale or too far ahead
            at the next one; by default these are appended to ``self.rejections``.

    Inputs are plain finite floats (the caller parsed its messages once); every ``offer_*``
    and :meth:`set_mode` returns None when accepted, else the reason (nothing is kept).
    """

    def __init__(self, config: ControllerConfig, log: Log | None = None,
                 reject: Callable[[str, str], None] | None = None) -> None:
        self.log: Log = RecordingLog() if log is None else log
        #: (mode, reason) of late rejections when no ``reject`` callback was given.
        self.rejections: collections.deque[tuple[str, str]] = collections.deque(maxlen=1000)
        self._reject = reject if reject is not None else self._record_rejection
        self._schedules: dict[str, TargetSchedule] = {
            mode: TargetSchedule(seconds_to_ns(config.target_timeout),
                                 seconds_to_ns(config.max_target_lead), MAX_PENDING)
            for mode in MODES}
        # False: every schedule is empty (none offered to since they were seen empty), so a
        # joint state skips their scan (~0.6 us of its ~3.4 us in the core).
        self._targets_pending = False
        self._config = config
        self._load(config)
        # Time base and control state.
        self._now_ns: int | None = None       # stamp of the last joint state
        self._epoch_ns = 0                    # stamp of the first one (times are relative to it)
        self._mode = config.mode
        self._switch_pending = True           # (re)establish the hold at the next joint state
        self._hold_q = (0.0, 0.0)
        self._path: MinimumJerkPath | None = None
        self._wrench: tuple[float, float] | None = None
        self._wrench_ns = 0                   # effective time of the wrench in force
        self._in_force_ns = 0                 # effective time of the target (or hold) in force
        self._pose: tuple[float, float] | None = None
        # The joint-mode trajectory (~/joint_trajectory): in force from its t0_ns on, the
        # minimum-jerk path before; None when a joint target or the hold is in force.
        self._traj: Trajectory | None = None
        self._traj_checked = False            # tolerances checked (until reached or aborted)
        self._traj_waiting: tuple[int, list[TrajectoryPoint]] | None = None  # no state yet
        self._traj_state = ''
        self.trajectory_aborts = 0
        self._aborts_told = 0
        self._abort_reason = ''
        self._active = 'hold'
        self._stale = False
        self.states_processed = 0
        self.internal_errors = 0
        self.time_jumps_back = 0
        self.wrench_timeouts = 0
        self.superseded_targets = 0
        self.foreign_states = 0
        self._evictions_seen = dict.fromkeys(MODES, 0)
        self._evicting: set[str] = set()  # modes in an eviction episode (logged once each)

    def _record_rejection(self, mode: str, reason: str) -> None:
        self.rejections.append((mode, reason))

    # ----------------------------------------------------------------- configuration

    def _load(self, cfg: ControllerConfig) -> None:
        """Copy what the per-state path needs into plain float attributes."""
        self._arm = cfg.arm
        self._kp = (float(cfg.kp[0]), float(cfg.kp[1]))
        self._kd = (float(cfg.kd[0]), float(cfg.kd[1]))
        self._max_effort = (float(cfg.max_effort[0]), float(cfg.max_effort[1]))
        self._stiffness = cfg.cartesian_stiffness
        self._damping = cfg.cartesian_damping
        self._gravity_compensation = cfg.gravity_compensation
        self._target_timeout_ns = seconds_to_ns(cfg.target_timeout)
        self._q_limits = ((cfg.arm.q1_min, cfg.arm.q1_max), (cfg.arm.q2_min, cfg.arm.q2_max))
        self._traj_kp = (float(cfg.trajectory_kp[0]), float(cfg.trajectory_kp[1]))
        self._traj_kd = (float(cfg.trajectory_kd[0]), float(cfg.trajectory_kd[1]))
        self._tolerances = Tolerances(
            path=cfg.path_tolerance, goal=cfg.goal_tolerance,
            goal_time_ns=seconds_to_ns(cfg.goal_time),
            stopped_velocity=cfg.stopped_velocity_tolerance, joint_names=cfg.joint_names)
        for schedule in self._schedules.values():
            schedule.target_timeout_ns = self._target_timeout_ns
            schedule.max_lead_ns = seconds_to_ns(cfg.max_target_lead)

    def configure(self, config: ControllerConfig) -> str | None:
        """Apply a new validated configuration from the next joint state; the reason if refused.

        Gains, limits, the arm model and timeouts apply from the next joint state;
        ``max_joint_velocity`` and ``min_move_duration`` from the next planned move; a new
        ``mode`` is :meth:`set_mode`. ``joint_names`` cannot change (refused).
        """
        if config.joint_names != self._config.joint_names:
            return (f'joint_names is read-only ({list(self._config.joint_names)!r}, not '
                    f'{list(config.joint_names)!r})')
        self._config = config
        self._load(config)
        if config.mode != self._mode:
            self.set_mode(config.mode)
        return None

    def set_mode(self, mode: str) -> str | None:
        """Switch the control mode: hold the pose of the next joint state until a target of
        the new mode takes effect after it. The reason if ``mode`` is not one of MODES."""
        if mode not in MODES:
            return f'mode {mode!r} is not one of {list(MODES)!r}'
        if mode != self._mode:
            self.log.info(f'mode {self._mode} -> {mode}: holding the current pose until a '
                          f'{mode} target takes effect')
            self._mode = mode
            self._switch_pending = True
        if self._config.mode != mode:
            self._config = dataclasses.replace(self._config, mode=mode)
        return None

    # ----------------------------------------------------------------- targets

    def offer_joint_target(self, stamp_ns: int, q: tuple[float, float]) -> str | None:
        """A joint-mode goal: absolute joint positions ``q`` (rad, relative angles, not
        wrapped) inside the arm's joint limits, effective at ``stamp_ns`` (0 = next state)."""
        if not (math.isfinite(q[0]) and math.isfinite(q[1])):
            return f'non-finite position {list(q)!r}'
        names = self._config.joint_names
        for k, (value, (lo, hi)) in enumerate(zip(q, self._q_limits, strict=True)):
            if not lo <= value <= hi:
                return (f'{names[k]} target {value!r} rad is outside the joint limits '
                        f'[{lo!r}, {hi!r}] rad')
        return self._offer('joint', stamp_ns, (q[0], q[1]))

    def offer_pose_target(self, stamp_ns: int, position: tuple[float, float]) -> str | None:
        """A cartesian-mode goal: end-effector ``position`` (x, y) in m in ``base_link``
        (outside the workspace is accepted: the spring pulls towards it)."""
        x, y = position
        if not (math.isfinite(x) and math.isfinite(y)):
            return f'non-finite position ({x!r}, {y!r})'
        return self._offer('cartesian', stamp_ns, (x, y))

    def offer_wrench(self, stamp_ns: int, force: tuple[float, float]) -> str | None:
        """A wrench-mode force (Fx, Fy) in N in ``base_link`` (a stream: see target_timeout)."""
        fx, fy = force
        if not (math.isfinite(fx) and math.isfinite(fy)):
            return f'non-finite force ({fx!r}, {fy!r})'
        return self._offer('wrench', stamp_ns, (fx, fy))

    def offer_trajectory(self, start_ns: int, joint_names: Sequence[str],
                         points: Sequence[Any],
                         fields: Callable[[Any], tuple] | None = None) -> str | None:
        """A joint trajectory (JointTrajectoryController semantics, :mod:`arm2r.trajectory`),
        followed in joint mode by computed torque from ``max(start_ns, now)`` on.

        ``start_ns``: the header stamp (ns, 0 = now, the latest joint state's stamp);
        ``joint_names`` in any order (each of ``joint_names`` once, nothing else); ``points``:
        ``(time_from_start_ns, positions, velocities, accelerations[, effort])`` in the order
        of ``joint_names`` (rad, rad/s, rad/s^2; empty velocities / accelerations = not given;
        a non-empty effort is refused, as JTC does), or anything ``fields`` turns into that
        (called per point only once the sizes are bounded). Sizes are checked first
        (:func:`trajectory_sizes_reason`), then the names, then each point
        (:func:`arm2r.trajectory.validate_points`: increasing times, lengths, finite, inside the
        joint limits, at rest at the end, not ending in the past).

        A trajectory in force is replaced from the new one's start time (it is sampled until
        then); otherwise the new one starts from the joint-mode reference state at its start.
        The reason if refused (nothing changes): also outside joint mode. Before the first
        joint state (or after a mode switch or a restart, until the next one) the start state
        is unknown: the latest such trajectory waits, its points checked now, and starts at that
        joint state (refused late through ``reject('trajectory', reason)`` if it then ends in
        the past), as targets stamped ahead do.
        """
        reason = trajectory_sizes_reason(joint_names, points)
        if reason is not None:
            return reason
        order = match_joint_names(joint_names, self._config.joint_names)
        if isinstance(order, str):
            return order
        if self._mode != 'joint':
            return f'a trajectory is followed in joint mode only (mode is {self._mode})'
        i, j = order
        given = points if fields is None else [fields(p) for p in points]
        if any(len(p) > 4 and len(p[4]) for p in given):
            return 'effort is not supported (positions, velocities and accelerations only)'

        def arm_order(values: Sequence[float]) -> Sequence[float] | None:
            if len(values) == 0:
                return None
            return (values[i], values[j]) if len(values) == 2 else values

        rows = [TrajectoryPoint(t, arm_order(pos) or (), arm_order(vel), arm_order(acc))
                for t, pos, vel, acc, *_ in given]
        if self._now_ns is None or self._switch_pending:
            reason = validate_points(rows, 2, limits=self._q_limits,
                                     joint_names=self._config.joint_names)
            if reason is None:
                self._traj_waiting = (start_ns, rows)
            return reason
        return self._start_trajectory(start_ns, rows, self._now_ns)

    def _start_trajectory(self, start_ns: int, rows: list[TrajectoryPoint],
                          now_ns: int) -> str | None:
        names = self._config.joint_names
        old = self._traj
        try:
            if old is not None and old.t0_ns <= now_ns:
                new = old.replace_from(rows, start_ns, now_ns, limits=self._q_limits,
                                       joint_names=names)
            else:
                junction = max(start_ns, now_ns)
                path = self._path
                assert path is not None  # set by the hold at the first joint state
                q0, v0, a0 = path.sample_floats((junction - self._epoch_ns) * 1e-9)
                new = Trajectory(junction, q0, v0, a0, rows, start_ns or now_ns,
                                 limits=self._q_limits, joint_names=names)
        except ValueError as err:
            return str(err)
        junction = max(start_ns, now_ns)
        self._in_force_ns = max(self._in_force_ns, junction)
        self._traj = new
        self._traj_checked = True
        self._traj_state = 'running'
        self._active = (f'trajectory of {len(rows)} points (spline order {new.order}) from '
                        f'{format_seconds(junction)} to {format_seconds(new.end_ns)}')
        return None

    def _offer(self, mode: str, stamp_ns: int, values: tuple[float, float]) -> str | None:
        self._targets_pending = True
        return self._schedules[mode].offer(stamp_ns, (stamp_ns, values), self._now_ns)

    # ----------------------------------------------------------------- joint states

    def on_joint_state(self, now_ns: int, q: tuple[float, float], qd: tuple[float, float],
                       single_source: bool | Callable[[], bool] = True,
                       one_simulator: bool | Callable[[], bool] = True,
                       ) -> tuple[float, float] | str | None:
        """The command (tau1, tau2) in N m answering the joint state stamped ``now_ns`` (ns).

        ``q`` (rad, relative angles) and ``qd`` (rad/s) are finite floats. The torque is
        computed at ``now_ns`` and clamped to ``max_effort``; None if it is not finite (counted
        in ``internal_errors``, logged; nothing to publish).

        ``single_source``: whether joint_states has one publisher. With more than one (a bag
        replay or a second simulator next to the live one) the controller follows the states
        whose stamps keep increasing by at most MAX_FOLLOWED_STEP_NS: a state stamped at or
        before the last accepted one, or further ahead (a node publishing wall-clock stamps
        next to a simulation), is from another source and returns the rejection reason (a
        str), answered by nothing and changing nothing (counted in ``foreign_states``). With
        one publisher, time going back is a restarted simulator (the time base restarts, the
        arm holds). Once the followed source has gone quiet (:attr:`stale`) the question is
        ``one_simulator`` instead: whether every joint_states publisher is one node (a killed
        simulator stays a matched publisher until its DDS lease ends, next to its restarted
        self of the same name); a replay or another simulator next to a starved one is still
        another source. Each may be a function returning that bool, called only for a state the
        rule would reject (the node's graph queries are rcl calls, not needed for a state that
        follows the last).
        """
        now_before = self._now_ns
        if now_before is not None:
            foreign = foreign_state_reason(now_ns, now_before)  # arm2r.stamps: the rule
            ask = one_simulator if self._stale else single_source
            if foreign is not None and not (ask() if callable(ask) else ask):
                self.foreign_states += 1
                return foreign
        if self._stale:
            self._stale = False
            self.log.info(f'joint states resumed at t = {format_seconds(now_ns)}')
        restarted = now_before is None
        if restarted:
            self._epoch_ns = now_ns
        elif now_ns < now_before:
            self._time_went_back(now_before, now_ns)
            restarted = True
        self._now_ns = now_ns
        self.states_processed += 1
        t = (now_ns - self._epoch_ns) * 1e-9
        if self._switch_pending:
            # The hold at start-up (or after a clock restart) is no target: targets stamped
            # before it still take effect. A hold after a mode switch supersedes older ones.
            self._start_hold(q, t, -1 if restarted else now_ns)
            waiting, self._traj_waiting = self._traj_waiting, None
            if waiting is not None and self._mode == 'joint':
                reason = self._start_trajectory(waiting[0], waiting[1], now_ns)
                if reason is not None:
                    self._reject('trajectory', reason)
        if self._targets_pending:
            self._take_due_targets(now_ns)
        tau1, tau2 = self._control_law(q, qd, now_ns, t)
        max1, max2 = self._max_effort
        tau1 = clamp_float(tau1, max1)
        tau2 = clamp_float(tau2, max2)
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self.internal_errors += 1
            self.log.error(
                f'non-finite command {[tau1, tau2]!r} for q = {list(q)!r}, qd = {list(qd)!r} '
                f'in {self._mode} mode: nothing published', throttle_duration_sec=1.0)
            return None
        return tau1, tau2

    def check_stale(self, quiet_s: float) -> bool:
        """The stale-state hook of the caller's wall-clock watchdog: ``quiet_s`` is the wall time
        (s) since the last joint state arrived (sim time may have stopped with the simulator).

        Beyond ``state_timeout`` the controller is stale (said once, a warning) until the next
        joint state (said again, info); it commands only on joint states anyway. Returns
        :attr:`stale`.
        """
        timeout = self._config.state_timeout
        if not self._stale and quiet_s > timeout:
            self._stale = True
            what = 'no joint state received yet' if self._now_ns is None else \
                f'no joint state for {quiet_s:.2f} s'
            self.log.warning(f'{what} on joint_states (state_timeout {timeout} s wall): '
                             'not commanding until joint states resume')
        return self._stale

    def _time_went_back(self, before_ns: int, now_ns: int) -> None:
        dropped = sum(len(s.clear()) for s in self._schedules.values())
        dropped += self._traj_waiting is not None
        self._traj_waiting = None
        for schedule in self._schedules.values():
            schedule.restart_time()
        self.time_jumps_back += 1
        self.log.warning(
            f'joint state time went back from {format_seconds(before_ns)} to '
            f'{format_seconds(now_ns)} (simulator restarted?): dropped {dropped} pending '
            'targets, holding the current pose')
        self._epoch_ns = now_ns
        self._switch_pending = True

    def _start_hold(self, q: tuple[float, float], t: float, in_force_ns: int) -> None:
        """Hold the measured pose ``q`` from time ``t`` (s); forget the targets in force.

        Targets effective before ``in_force_ns`` are superseded by the hold.
        """
        self._switch_pending = False
        self._in_force_ns = in_force_ns
        self._hold_q = q
        self._path = MinimumJerkPath.hold(q, t0=t)
        self._wrench = None
        self._pose = None
        self._traj = None
        self._active = 'hold'

    def _take_due_targets(self, now_ns: int) -> None:
        """Apply the targets due at ``now_ns``, reject the expired ones (called only while
        ``_targets_pending``, which it clears once every schedule is empty)."""
        try:
            self._take_due_scheduled(now_ns)
        finally:
            self._targets_pending = any(self._schedules.values())

    def _take_due_scheduled(self, now_ns: int) -> None:
        for mode, schedule in self._schedules.items():
            if not len(schedule):
                continue
            ready = schedule.due(now_ns)
            for _stamp, _payload, reason in schedule.take_expired():
                self._reject(mode, reason)
            self._note_evictions(mode, schedule)
            if not ready:
                continue
            if mode != self._mode:
                self.log.debug(
                    f'{len(ready)} {mode} target(s) took effect in {self._mode} mode: ignored')
                continue
            for stamp_ns, values in ready:
                effective_ns = stamp_ns if stamp_ns else now_ns
                if effective_ns < self._in_force_ns:
                    # Arrived late with a stamp older than the target (or hold) in force: on
                    # time it would have been replaced by it already.
                    self.superseded_targets += 1
                    self.log.info(
                        f'{mode} target stamped {format_seconds(stamp_ns)} is older than the '
                        f'one in force (since {format_seconds(self._in_force_ns)}): '
                        'superseded, ignored', throttle_duration_sec=1.0)
                    continue
                self._in_force_ns = effective_ns
                if mode == 'joint':
                    self._plan(values, (effective_ns - self._epoch_ns) * 1e-9)
                elif mode == 'wrench':
                    self._wrench = values
                    self._wrench_ns = effective_ns
                    self._active = f'wrench {list(values)!r} N'
                else:
                    self._pose = values
                    self._active = f'pose {list(values)!r} m'

    def _note_evictions(self, mode: str, schedule: TargetSchedule) -> None:
        """Log the first eviction of an episode (the queue full until it is not full again)."""
        new = schedule.evicted - self._evictions_seen[mode]
        self._evictions_seen[mode] = schedule.evicted
        if new and mode not in self._evicting:
            self._evicting.add(mode)
            self.log.warning(
                f'{mode} target queue full ({schedule.max_pending}): nearer targets evict the '
                'farthest-future ones (each evicted one is rejected; counted evicted_targets)')
        elif not new and len(schedule) < schedule.max_pending:
            self._evicting.discard(mode)

    def _plan(self, q_target: tuple[float, float], t_effective: float) -> None:
        path = self._path
        assert path is not None  # set by _start_hold at the first joint state
        t0 = max(t_effective, path.t0)
        q0, v0, a0 = path.sample(t0)
        traj = self._traj
        if traj is not None:  # a joint target replaces the trajectory from its reference
            t0 = t_effective
            q0, v0, a0 = traj.sample(self._epoch_ns + seconds_to_ns(t0))
            self._traj = None
            if self._traj_state == 'running':
                self._traj_state = 'replaced by a joint target'
        cfg = self._config
        try:
            self._path = MinimumJerkPath(q0, q_target, cfg.max_joint_velocity,
                                         cfg.min_move_duration, t0=t0, v0=v0, a0=a0)
        except ValueError as err:  # only with a non-finite reference: a bug
            self.internal_errors += 1
            self.log.error(f'could not plan a move to {list(q_target)!r}: {err}')
            return
        self._active = (f'joint target {list(q_target)!r} rad (move of '
                        f'{self._path.duration:.3f} s)')

    def _control_law(self, q: tuple[float, float], qd: tuple[float, float], now_ns: int,
                     t: float) -> tuple[float, float]:
        """The torque of the mode in force, not yet clamped (plain floats)."""
        p = self._arm
        mode = self._mode
        kp1, kp2 = self._kp
        kd1, kd2 = self._kd
        traj = self._traj
        if mode == 'joint' and traj is not None and now_ns >= traj.t0_ns:
            return self._track(traj, q, qd, now_ns)
        if mode == 'joint':
            path = self._path
            assert path is not None
            (r1, r2), (rd1, rd2), qdd_ref = path.sample_floats(t)
            # After the end of the move qdd_ref is exactly zero: no M(q) qdd_ref to add.
            ff = (qdd_ref[0], qdd_ref[1]) if t < path.t_end else None
            return pd_gravity_torque_floats(p, q[0], q[1], qd[0], qd[1], r1, r2, rd1, rd2,
                                            kp1, kp2, kd1, kd2, ff)
        if mode == 'wrench' and self._wrench is not None:
            if now_ns - self._wrench_ns <= self._target_timeout_ns:
                return wrench_torque(p, q, self._wrench, self._gravity_compensation).tolist()
            self.wrench_timeouts += 1
            self.log.warning(
                f'no wrench for {format_seconds(now_ns - self._wrench_ns)} (target_timeout '
                f'{format_seconds(self._target_timeout_ns)}): holding the current pose until '
                'the next one')
            self._start_hold(q, t, now_ns)
        elif mode == 'cartesian' and self._pose is not None:
            return impedance_torque(p, q, qd, self._pose, self._stiffness, self._damping,
                                    self._gravity_compensation).tolist()
        h1, h2 = self._hold_q
        return pd_gravity_torque_floats(p, q[0], q[1], qd[0], qd[1], h1, h2, 0.0, 0.0, kp1, kp2,
                                        kd1, kd2, None)

    def _track(self, traj: Trajectory, q: tuple[float, float], qd: tuple[float, float],
               now_ns: int) -> tuple[float, float]:
        """Computed torque on the trajectory, after its tolerance checks at ``now_ns``:

        tau = M(q) (qdd_ref + Kp (q_ref - q) + Kd (qd_ref - qd)) + C(q, qd) qd + g(q) + f(qd)
        (:func:`arm2r.dynamics.inverse_dynamics` of the commanded acceleration; Kp in 1/s^2,
        Kd in 1/s per joint: with the model exact the error obeys e'' + Kd e' + Kp e = 0).
        A path tolerance exceeded, or the goal not reached within goal_time, aborts the
        trajectory: the arm holds the position measured now (``Trajectory.hold``).
        """
        q_ref, qd_ref, qdd_ref = traj.sample(now_ns)
        if self._traj_checked:
            tol = self._tolerances
            if now_ns < traj.end_ns:
                verdict = tol.check_path(q, q_ref)
            else:
                verdict = tol.check_goal(now_ns, q, qd, traj)
            if verdict == 'reached':
                self._traj_checked = False
                self._traj_state = 'reached'
                self.log.info(f'trajectory goal reached at {format_seconds(now_ns)}')
            elif verdict is not None:
                self._traj_checked = False
                self._traj_state = f'aborted at {format_seconds(now_ns)}: {verdict}'
                self.trajectory_aborts += 1
                self._abort_reason = self._traj_state
                self.log.warning(f'trajectory {self._traj_state}; holding the current position')
                traj = self._traj = Trajectory.hold(now_ns, q)
                self._active = f'hold {list(q)!r} rad (trajectory aborted)'
                q_ref, qd_ref, qdd_ref = traj.sample(now_ns)
        kp1, kp2 = self._traj_kp
        kd1, kd2 = self._traj_kd
        u1 = qdd_ref[0] + kp1 * (q_ref[0] - q[0]) + kd1 * (qd_ref[0] - qd[0])
        u2 = qdd_ref[1] + kp2 * (q_ref[1] - q[1]) + kd2 * (qd_ref[1] - qd[1])
        tau1, tau2 = inverse_dynamics(self._arm, q, qd, (u1, u2)).tolist()
        return tau1, tau2

    # ----------------------------------------------------------------- inspection

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def mode(self) -> str:
        """The mode in force (joint / wrench / cartesian)."""
        return self._mode

    @property
    def stale(self) -> bool:
        """True from a :meth:`check_stale` beyond ``state_timeout`` to the next joint state."""
        return self._stale

    @property
    def now_ns(self) -> int | None:
        """Stamp of the latest joint state (ns), None before the first."""
        return self._now_ns

    @property
    def active(self) -> str:
        """What is in force, for people: ``hold``, ``joint target [...] rad (move of <d> s)``,
        ``wrench [...] N`` or ``pose [...] m``."""
        return self._active

    @property
    def hold_position(self) -> tuple[float, float]:
        """The position (rad) the arm holds when no target of the mode is in force."""
        return self._hold_q

    @property
    def trajectory(self) -> Trajectory | None:
        """The joint-mode trajectory (or its abort hold) in force or waiting for its start."""
        return self._traj

    def take_trajectory_warning(self) -> str | None:
        """The abort reason while its hold is in force or when a trajectory was aborted since
        the last call (a diagnostics period: so a short-lived abort is told once), else None."""
        told, self._aborts_told = self._aborts_told, self.trajectory_aborts
        holding = self._traj is not None and self._traj_state.startswith('aborted')
        return self._abort_reason if holding or told != self.trajectory_aborts else None

    @property
    def trajectory_state(self) -> str:
        """The latest trajectory's outcome: '' (none yet), ``running``, ``reached``,
        ``aborted at <t>: <reason>`` or ``replaced by a joint target``."""
        return self._traj_state

    @property
    def evicted_targets(self) -> int:
        """Pending targets evicted from a full queue by nearer ones (all modes)."""
        return sum(s.evicted for s in self._schedules.values())

    @property
    def pending_targets(self) -> int:
        """Targets accepted and not yet effective (all modes)."""
        return sum(len(s) for s in self._schedules.values())

    @property
    def reference_path(self) -> MinimumJerkPath | None:
        """The joint-mode reference path in force (None before the first joint state)."""
        return self._path
