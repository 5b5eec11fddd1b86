"""Torque controller node: one effort command per joint state, in one of three modes.

Interfaces (relative names, so ``--ros-args -r __ns:=/left_arm`` and remapping work):

* sub ``joint_states`` (sensor_msgs/JointState, RELIABLE depth 10): names must be the
  ``joint_names`` parameter (any order, reordered; duplicates rejected), one finite position and
  one finite velocity per joint (effort ignored). Each valid joint state is answered by exactly
  one command, computed in the callback; an invalid one is rejected (counted, throttled warning)
  and answered by nothing.
* pub ``effort_controller/commands`` (std_msgs/Float64MultiArray, ``data = [tau1, tau2]`` N m,
  the ros2_control JointGroupEffortController convention), clamped to ``max_effort``, with
  ``layout.dim = [{label: 'answers_joint_state_ns:<stamp>', size: 2, stride: 2}]`` naming the
  joint state answered (:data:`arm2r.ros.common.ANSWER_LABEL`; lockstep uses it). A
  non-finite result is never published (counted as an internal error, /diagnostics ERROR).
* sub ``~/target_wrench`` (geometry_msgs/WrenchStamped): force.x, force.y (N) in ``base_link``;
  force.z and every torque component must be exactly zero, frame_id ``base_link`` or empty.
* sub ``~/target_joints`` (sensor_msgs/JointState): positions (rad, relative, absolute joint
  positions, not wrapped) for ``joint_names`` in any order, inside the joint limits of the arm
  model; velocity/effort ignored. An EMPTY position (an unsolvable IK answer of the kinematics
  node) is ignored with an info log (counted in /diagnostics, not a rejection).
* sub ``~/target_pose`` (geometry_msgs/PoseStamped): position x, y (m) in ``base_link`` (frame
  ``base_link`` or empty); z and orientation are ignored. A target outside the workspace is
  accepted (the impedance spring pulls the arm towards it).
* /diagnostics at 1 Hz wall: mode, active target, commands, mean callback cost, rejected inputs
  by reason, pending targets, stale-state and wrench-timeout state, internal errors.

Modes (parameter ``mode``, switchable at runtime):

* ``joint`` (default): tau = Kp (q_ref - q) + Kd (qd_ref - qd) + g(q) + M(q) qdd_ref along a
  :class:`~arm2r.control.MinimumJerkPath` limited by ``max_joint_velocity`` (min duration
  ``min_move_duration``). A new target re-plans from the REFERENCE state (pos, vel, acc of the
  current path) at the target's effective time, so the reference is continuous up to the
  acceleration and a far target never produces a torque spike.
* ``wrench``: tau = J(q)^T F (+ g(q) if ``gravity_compensation``).
* ``cartesian``: F = K (x_d - x) - D xdot, tau = J(q)^T F (+ g(q) if ``gravity_compensation``),
  K = ``cartesian_stiffness``, D = ``cartesian_damping`` (diagonal).

Design decisions:

* **Time**: the node's *now* is the stamp of the latest valid joint state (sim time), never the
  node clock, so a lockstep closed loop or a bag replay is deterministic. Internally times are
  seconds since the first joint state (keeps float precision with wall-clock stamps).
* **Target scheduling** (:class:`arm2r.schedule.TargetSchedule`, the rules of NODES.md): stamp
  0 = effective at the next joint state; a future stamp waits in a bounded queue (1000) until a
  joint state with stamp >= it; stale (older than now - ``target_timeout``) and far-future (more
  than ``max_target_lead`` ahead) stamps are rejected with the reason. A joint target's path
  starts at its *effective time* = its stamp (or the joint state's stamp for stamp 0), so a
  target that arrives one cycle late gives the same commands as one on time (from the next
  cycle on). A target that becomes effective with a stamp older than the target (or hold) in
  force arrived out of order: on time it would already have been replaced, so it is ignored
  (info log, ``superseded_targets`` in /diagnostics).
* **Goals vs stream**: joint and pose targets are goals: they persist until replaced.
  ``target_timeout`` also applies to the wrench *stream*: when the wrench in force is older than
  ``target_timeout`` (sim time) with no newer one, the controller falls back to holding the
  current pose (logged once; a new wrench resumes wrench control).
* **Holding the pose**: with no target yet, after a mode switch, and after a wrench timeout the
  arm holds the measured position of that moment: tau = Kp (q_hold - q) - Kd qd + g(q) (the joint
  law with zero reference velocity; in joint mode this is the path at rest). On a mode switch,
  targets of the new mode that took effect before the switch are forgotten; only targets taking
  effect after it end the hold. Targets for an inactive mode are validated and scheduled as
  usual, and discarded when they become effective.
* ``gravity_compensation`` applies to the wrench and cartesian laws; the joint law and the pose
  hold always compensate gravity (that is what keeps the pose).
* **Stale joint states**: the controller only commands on fresh joint states. If none arrives for
  ``state_timeout`` WALL seconds (the simulator may be dead and sim time stopped), it says so
  once (warning, /diagnostics WARN) and again (info) when they resume.
* **Time going backwards** (a restarted simulator): pending targets are dropped (counted and
  logged), the time base restarts, and the arm holds its current pose in the current mode.
* **Runtime parameters** (validated as a whole by :class:`ControllerConfig`): gains, limits, the
  arm model and timeouts apply from the next joint state; ``max_joint_velocity`` and
  ``min_move_duration`` apply to the next planned move (the current one finishes as planned);
  ``max_effort`` must not exceed the arm's ``tau1_max``/``tau2_max``. ``joint_names`` is
  read-only.

Example::

    torque_controller_node --ros-args -p use_sim_time:=true -p mode:=wrench
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from arm2r.control import (
    MinimumJerkPath,
    clamp_float,
    impedance_torque,
    pd_gravity_torque_floats,
    wrench_torque,
)
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.ros.common import (
    NodeDiagnostics,
    ParameterBinding,
    answer_label,
    parse_cli,
    run_node,
    stamp_to_ns,
)
from arm2r.schedule import TargetSchedule
from arm2r.stamps import NS_PER_S, seconds_to_ns

_monotonic = time.monotonic
_perf_counter = time.perf_counter
MODES = ('wrench', 'joint', 'cartesian')
COMMAND_TOPIC = 'effort_controller/commands'
STATE_TOPIC = 'joint_states'
WRENCH_TOPIC = '~/target_wrench'
JOINTS_TOPIC = '~/target_joints'
POSE_TOPIC = '~/target_pose'
ACCEPTED_FRAMES = ('', 'base_link')
#: Bound of each pending target queue (NODES.md) and the depth of the target subscriptions, so
#: a replay can queue a full burst before un-pausing the simulator.
MAX_PENDING = 1000
#: Wall period of the stale-joint-state check (detection latency <= state_timeout + this).
STALE_CHECK_PERIOD_S = 0.05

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
    ParamSpec('max_target_lead', 3600.0, 'reject target stamps further ahead of now', 's',
              0.0, 1e9),
    ParamSpec('state_timeout', 0.5, 'warn when no joint state arrives for this long (wall)',
              's', 0.01, 3600.0),
    ParamSpec('joint_names', ['joint1', 'joint2'], 'names of the joints in joint_states',
              length=2, read_only=True),
)

ALL_PARAMETERS: tuple[ParamSpec, ...] = ARM_PARAMETERS + PARAMETERS


def _format_s(ns: int) -> str:
    return f'{ns / NS_PER_S:.9f}'.rstrip('0').rstrip('.') + ' s'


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
            state_timeout=v['state_timeout'], joint_names=tuple(v['joint_names']))


class TorqueControllerNode(Node):
    """The controller: see the module docstring for interfaces and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('torque_controller', **kwargs)
        try:
            self._binding = ParameterBinding(
                self, ALL_PARAMETERS, ControllerConfig.from_values, self._on_config)
        except Exception:
            self.destroy_node()
            raise
        cfg = self._binding.config
        names = cfg.joint_names
        self._joint_names = list(names)
        self._joint_index = {name: i for i, name in enumerate(names)}

        timeout_ns = seconds_to_ns(cfg.target_timeout)
        lead_ns = seconds_to_ns(cfg.max_target_lead)
        self._schedules: dict[str, TargetSchedule] = {
            mode: TargetSchedule(timeout_ns, lead_ns, MAX_PENDING) for mode in MODES}
        self._mode_topic = {'wrench': WRENCH_TOPIC, 'joint': JOINTS_TOPIC, 'cartesian': POSE_TOPIC}
        self._load_config(cfg)

        # Time base and control state.
        self._now_ns: int | None = None       # stamp of the last valid joint state
        self._epoch_ns = 0                    # stamp of the first one (times are relative to it)
        self._mode = cfg.mode
        self._switch_pending = True           # (re)establish the hold at the next joint state
        self._hold_q = (0.0, 0.0)
        self._path: MinimumJerkPath | None = None
        self._wrench: tuple[float, float] | None = None
        self._wrench_ns = 0                   # effective time of the wrench in force
        self._in_force_ns = 0                 # effective time of the target (or hold) in force
        self._pose: tuple[float, float] | None = None
        self._active = 'hold'

        # Counters (diagnostics and tests).
        self.states_processed = 0
        self.commands_published = 0
        self.internal_errors = 0
        self.empty_joint_targets = 0
        self.time_jumps_back = 0
        self.wrench_timeouts = 0
        self.superseded_targets = 0
        self._cost_s = 0.0
        self._cost_n = 0
        self._diag_errors = 0
        self._diag_mark = (time.monotonic(), 0)

        self._command = Float64MultiArray()
        self._command.data = [0.0, 0.0]
        # Tagged with the stamp of the joint state each command answers (ros_common.ANSWER_LABEL)
        # so a lockstep simulator never takes a late answer for the current one.
        self._answer_dim = MultiArrayDimension(label=answer_label(0), size=2, stride=2)
        self._command.layout.dim = [self._answer_dim]
        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        deep = QoSProfile(depth=MAX_PENDING, reliability=ReliabilityPolicy.RELIABLE)
        self._command_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, reliable10)
        self.create_subscription(JointState, STATE_TOPIC, self._on_joint_state, reliable10)
        self.create_subscription(WrenchStamped, WRENCH_TOPIC, self._on_target_wrench, deep)
        self.create_subscription(JointState, JOINTS_TOPIC, self._on_target_joints, deep)
        self.create_subscription(PoseStamped, POSE_TOPIC, self._on_target_pose, deep)
        self.diagnostics = NodeDiagnostics(self, self._diagnostic_status)

        self._last_state_wall = time.monotonic()
        self._stale = False
        self.create_timer(STALE_CHECK_PERIOD_S, self._check_stale,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ----------------------------------------------------------------- configuration

    @property
    def config(self) -> ControllerConfig:
        return self._binding.config

    def _load_config(self, cfg: ControllerConfig) -> None:
        """Copy what the hot path needs into plain attributes."""
        self._arm = cfg.arm
        self._kp = cfg.kp
        self._kd = cfg.kd
        self._stiffness = cfg.cartesian_stiffness
        self._damping = cfg.cartesian_damping
        self._max_effort = cfg.max_effort
        # Plain floats for the per-cycle path (what the control laws take the pairs as).
        self._kp_floats = (float(cfg.kp[0]), float(cfg.kp[1]))
        self._kd_floats = (float(cfg.kd[0]), float(cfg.kd[1]))
        self._max_effort_floats = (float(cfg.max_effort[0]), float(cfg.max_effort[1]))
        self._gravity_compensation = cfg.gravity_compensation
        self._target_timeout_ns = seconds_to_ns(cfg.target_timeout)
        self._q_limits = ((cfg.arm.q1_min, cfg.arm.q1_max), (cfg.arm.q2_min, cfg.arm.q2_max))
        for schedule in self._schedules.values():
            schedule.target_timeout_ns = self._target_timeout_ns
            schedule.max_lead_ns = seconds_to_ns(cfg.max_target_lead)

    def _on_config(self, cfg: ControllerConfig) -> None:
        self._load_config(cfg)
        if cfg.mode != self._mode:
            self.get_logger().info(
                f'mode {self._mode} -> {cfg.mode}: holding the current pose until a '
                f'{cfg.mode} target takes effect')
            self._mode = cfg.mode
            self._switch_pending = True

    # ----------------------------------------------------------------- joint states

    def _match_names(self, names: Sequence[str]) -> tuple[int, int] | str:
        """Indices of joint_names[0], joint_names[1] in ``names``, or the rejection reason."""
        expected = self._joint_names
        if len(names) == 2 and names[0] == expected[0] and names[1] == expected[1]:
            return 0, 1
        names = list(names)
        if len(set(names)) != len(names):
            duplicate = next(n for n in names if names.count(n) > 1)
            return f'duplicate joint name {duplicate!r} in {names!r}'
        if sorted(names) != sorted(expected):
            return f'joint names {names!r} do not match joint_names {expected!r}'
        return names.index(expected[0]), names.index(expected[1])

    def _on_joint_state(self, msg: JointState) -> None:
        start = _perf_counter()
        names = msg.name
        expected = self._joint_names
        # The fast path of _match_names inline (names in order, as the simulator sends them):
        # saves its call, ~0.2 us of this callback's ~4 us of Python per joint state.
        if len(names) == 2 and names[0] == expected[0] and names[1] == expected[1]:
            i, j = 0, 1
        else:
            order = self._match_names(names)
            if isinstance(order, str):
                self.diagnostics.reject(STATE_TOPIC, order)
                return
            i, j = order
        position, velocity = msg.position, msg.velocity
        if len(position) != 2 or len(velocity) != 2:
            self.diagnostics.reject(
                STATE_TOPIC, f'{len(position)} positions and {len(velocity)} velocities for 2 '
                'joints (both are needed)')
            return
        q1, q2, qd1, qd2 = position[i], position[j], velocity[i], velocity[j]
        if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(qd1)
                and math.isfinite(qd2)):
            self.diagnostics.reject(
                STATE_TOPIC, f'non-finite position/velocity {list(position)!r}, '
                f'{list(velocity)!r}')
            return
        stamp = msg.header.stamp
        now_ns = stamp.sec * NS_PER_S + stamp.nanosec
        self._last_state_wall = _monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info(f'joint states resumed at t = {_format_s(now_ns)}')
        restarted = self._now_ns is None
        if restarted:
            self._epoch_ns = now_ns
        elif now_ns < self._now_ns:
            self._time_went_back(now_ns)
            restarted = True
        self._now_ns = now_ns
        self.states_processed += 1
        q = (q1, q2)
        qd = (qd1, qd2)
        t = (now_ns - self._epoch_ns) * 1e-9
        if self._switch_pending:
            # The hold at start-up (or after a clock restart) is no target: targets stamped
            # before it still take effect. A hold after a mode switch supersedes older ones.
            self._start_hold(q, t, -1 if restarted else now_ns)
        self._take_due_targets(now_ns)

        tau1, tau2 = self._control_law(q, qd, now_ns, t)
        max1, max2 = self._max_effort_floats
        tau1 = clamp_float(tau1, max1)
        tau2 = clamp_float(tau2, max2)
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self.internal_errors += 1
            self._diag_errors += 1
            self.get_logger().error(
                f'non-finite command {[tau1, tau2]!r} for q = {list(q)!r}, qd = {list(qd)!r} '
                f'in {self._mode} mode: nothing published', throttle_duration_sec=1.0)
            return
        data = self._command.data
        data[0] = tau1
        data[1] = tau2
        self._answer_dim.label = answer_label(now_ns)
        self._command_pub.publish(self._command)
        self.commands_published += 1
        self._cost_s += _perf_counter() - start
        self._cost_n += 1

    def _time_went_back(self, now_ns: int) -> None:
        dropped = sum(len(s.clear()) for s in self._schedules.values())
        for schedule in self._schedules.values():
            schedule.restart_time()
        self.time_jumps_back += 1
        self.get_logger().warning(
            f'joint state time went back from {_format_s(self._now_ns or 0)} to '
            f'{_format_s(now_ns)} (simulator restarted?): dropped {dropped} pending targets, '
            'holding the current pose')
        self._epoch_ns = now_ns
        self._switch_pending = True

    def _start_hold(self, q: tuple[float, float], t: float, in_force_ns: int) -> None:
        """Hold the measured pose ``q`` from time ``t`` (s); forget the targets.

        Targets effective before ``in_force_ns`` are superseded by the hold.
        """
        self._switch_pending = False
        self._in_force_ns = in_force_ns
        self._hold_q = q
        self._path = MinimumJerkPath.hold(q, t0=t)
        self._wrench = None
        self._pose = None
        self._active = 'hold'

    def _take_due_targets(self, now_ns: int) -> None:
        for mode, schedule in self._schedules.items():
            if not len(schedule):
                continue
            ready = schedule.due(now_ns)
            for _stamp, _payload, reason in schedule.take_expired():
                self.diagnostics.reject(self._mode_topic[mode], reason)
            if not ready:
                continue
            if mode != self._mode:
                self.get_logger().debug(
                    f'{len(ready)} {mode} target(s) took effect in {self._mode} mode: ignored')
                continue
            for stamp_ns, values in ready:
                effective_ns = stamp_ns if stamp_ns else now_ns
                if effective_ns < self._in_force_ns:
                    # Arrived late with a stamp older than the target (or hold) in force: on
                    # time it would have been replaced by it already.
                    self.superseded_targets += 1
                    self.get_logger().info(
                        f'{mode} target stamped {_format_s(stamp_ns)} is older than the one '
                        f'in force (since {_format_s(self._in_force_ns)}): superseded, ignored',
                        throttle_duration_sec=1.0)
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

    def _plan(self, q_target: tuple[float, float], t_effective: float) -> None:
        path = self._path
        assert path is not None  # set by _start_hold at the first joint state
        t0 = max(t_effective, path.t0)
        q0, v0, a0 = path.sample(t0)
        cfg = self.config
        try:
            self._path = MinimumJerkPath(q0, q_target, cfg.max_joint_velocity,
                                         cfg.min_move_duration, t0=t0, v0=v0, a0=a0)
        except ValueError as err:  # only with a non-finite reference: a bug
            self.internal_errors += 1
            self._diag_errors += 1
            self.get_logger().error(f'could not plan a move to {list(q_target)!r}: {err}')
            return
        self._active = (f'joint target {list(q_target)!r} rad (move of '
                        f'{self._path.duration:.3f} s)')

    def _control_law(self, q: tuple[float, float], qd: tuple[float, float], now_ns: int,
                     t: float) -> tuple[float, float]:
        """The torque of the mode in force, not yet clamped (plain floats)."""
        p = self._arm
        mode = self._mode
        kp1, kp2 = self._kp_floats
        kd1, kd2 = self._kd_floats
        if mode == 'joint':
            path = self._path
            assert path is not None
            (r1, r2), (rd1, rd2), qdd_ref = path.sample_floats(t)
            return pd_gravity_torque_floats(p, q[0], q[1], qd[0], qd[1], r1, r2, rd1, rd2, kp1, kp2,
                                      kd1, kd2, (qdd_ref[0], qdd_ref[1]))
        if mode == 'wrench' and self._wrench is not None:
            if now_ns - self._wrench_ns <= self._target_timeout_ns:
                return wrench_torque(p, q, self._wrench, self._gravity_compensation).tolist()
            self.wrench_timeouts += 1
            self.get_logger().warning(
                f'no wrench on {WRENCH_TOPIC} for {_format_s(now_ns - self._wrench_ns)} '
                f'(target_timeout {_format_s(self._target_timeout_ns)}): holding the current '
                'pose until the next one')
            self._start_hold(q, t, now_ns)
        elif mode == 'cartesian' and self._pose is not None:
            return impedance_torque(p, q, qd, self._pose, self._stiffness, self._damping,
                                    self._gravity_compensation).tolist()
        h1, h2 = self._hold_q
        return pd_gravity_torque_floats(p, q[0], q[1], qd[0], qd[1], h1, h2, 0.0, 0.0, kp1, kp2, kd1,
                                  kd2, None)

    # ----------------------------------------------------------------- targets

    def _offer(self, mode: str, stamp: Any, values: tuple[float, float]) -> None:
        stamp_ns = stamp_to_ns(stamp)
        reason = self._schedules[mode].offer(stamp_ns, (stamp_ns, values), self._now_ns)
        if reason is not None:
            self.diagnostics.reject(self._mode_topic[mode], reason)

    @staticmethod
    def _frame_reason(frame_id: str) -> str | None:
        if frame_id in ACCEPTED_FRAMES:
            return None
        return f'frame_id {frame_id!r} is not base_link (or empty)'

    def _on_target_wrench(self, msg: WrenchStamped) -> None:
        reason = self._frame_reason(msg.header.frame_id)
        force, torque = msg.wrench.force, msg.wrench.torque
        if reason is None:
            unused = {'force.z': force.z, 'torque.x': torque.x, 'torque.y': torque.y,
                      'torque.z': torque.z}
            nonzero = [f'{k} = {v!r}' for k, v in unused.items() if v != 0.0]
            if nonzero:
                reason = (f'{", ".join(nonzero)}: only force.x and force.y can be applied by '
                          'a planar arm (the other components must be zero)')
            elif not (math.isfinite(force.x) and math.isfinite(force.y)):
                reason = f'non-finite force ({force.x!r}, {force.y!r})'
        if reason is not None:
            self.diagnostics.reject(WRENCH_TOPIC, reason)
            return
        self._offer('wrench', msg.header.stamp, (force.x, force.y))

    def _on_target_joints(self, msg: JointState) -> None:
        if len(msg.position) == 0:
            self.empty_joint_targets += 1
            self.get_logger().info(
                f'ignoring a joint target with no positions on {JOINTS_TOPIC} (an unsolvable '
                'IK request?)', throttle_duration_sec=1.0)
            return
        order = self._match_names(msg.name)
        if isinstance(order, str):
            self.diagnostics.reject(JOINTS_TOPIC, order)
            return
        if len(msg.position) != 2:
            self.diagnostics.reject(
                JOINTS_TOPIC, f'{len(msg.position)} positions for names {list(msg.name)!r}')
            return
        target = (msg.position[order[0]], msg.position[order[1]])
        if not (math.isfinite(target[0]) and math.isfinite(target[1])):
            self.diagnostics.reject(JOINTS_TOPIC, f'non-finite position {list(target)!r}')
            return
        for k, (value, (lo, hi)) in enumerate(zip(target, self._q_limits, strict=True)):
            if not lo <= value <= hi:
                self.diagnostics.reject(
                    JOINTS_TOPIC, f'{self._joint_names[k]} target {value!r} rad is outside '
                    f'the joint limits [{lo!r}, {hi!r}] rad')
                return
        self._offer('joint', msg.header.stamp, target)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        reason = self._frame_reason(msg.header.frame_id)
        x, y = msg.pose.position.x, msg.pose.position.y
        if reason is None and not (math.isfinite(x) and math.isfinite(y)):
            reason = f'non-finite position ({x!r}, {y!r})'
        if reason is not None:
            self.diagnostics.reject(POSE_TOPIC, reason)
            return
        self._offer('cartesian', msg.header.stamp, (x, y))

    # ----------------------------------------------------------------- watchdog, diagnostics

    def _check_stale(self) -> None:
        if self._stale:
            return
        quiet = time.monotonic() - self._last_state_wall
        if quiet > self.config.state_timeout:
            self._stale = True
            what = 'no joint state received yet' if self._now_ns is None else \
                f'no joint state for {quiet:.2f} s'
            self.get_logger().warning(
                f'{what} on {STATE_TOPIC} (state_timeout {self.config.state_timeout} s wall): '
                'not commanding until joint states resume')

    def _diagnostic_status(self) -> dict[str, Any]:
        now = time.monotonic()
        wall0, commands0 = self._diag_mark
        self._diag_mark = (now, self.commands_published)
        rate = (self.commands_published - commands0) / (now - wall0) if now > wall0 else 0.0
        status: dict[str, Any] = {
            'mode': self._mode,
            'active': self._active,
            'time': '' if self._now_ns is None else f'{self._now_ns / NS_PER_S:.6f}',
            'joint_states': self.states_processed,
            'commands': self.commands_published,
            'command_rate_hz': f'{rate:.1f}',
            'callback_cost_us': f'{self.mean_callback_cost_us:.1f}',
            'pending_targets': self.pending_targets,
            'stale_joint_states': self._stale,
            'wrench_timeouts': self.wrench_timeouts,
            'superseded_targets': self.superseded_targets,
            'empty_joint_targets': self.empty_joint_targets,
            'time_jumps_back': self.time_jumps_back,
            'internal_errors': self.internal_errors,
        }
        errors, self._diag_errors = self._diag_errors, 0
        if errors:
            status['__level__'] = (DiagnosticStatus.ERROR,
                                   f'{errors} non-finite command(s) not published')
        elif self._stale:
            status['__level__'] = (DiagnosticStatus.WARN,
                                   f'no joint states for more than {self.config.state_timeout} s')
        return status

    # ----------------------------------------------------------------- inspection

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def stale(self) -> bool:
        """True while no joint state arrived for ``state_timeout`` wall seconds."""
        return self._stale

    @property
    def pending_targets(self) -> int:
        """Targets received and not yet effective (all modes)."""
        return sum(len(s) for s in self._schedules.values())

    @property
    def reference_path(self) -> MinimumJerkPath | None:
        """The joint-mode reference path in force (None before the first joint state)."""
        return self._path

    @property
    def mean_callback_cost_us(self) -> float:
        """Mean wall time of the joint-state callback up to the publish (us)."""
        return 1e6 * self._cost_s / self._cost_n if self._cost_n else 0.0


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``torque_controller_node``: run the controller until SIGINT."""
    _, ros_argv = parse_cli(
        'torque_controller_node',
        'Torque controller of the planar 2R arm: joint_states in, one effort command per joint '
        'state out on effort_controller/commands; modes wrench | joint | cartesian (parameter '
        'mode), targets on ~/target_wrench, ~/target_joints, ~/target_pose.', argv,
        ALL_PARAMETERS)
    return run_node(TorqueControllerNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
