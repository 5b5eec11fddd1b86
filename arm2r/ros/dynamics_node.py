"""Dynamics simulator node: integrates the 2R arm under commanded joint torques.

Interfaces (relative names, so ``--ros-args -r __ns:=/left_arm`` moves them):

* sub ``effort_controller/commands`` (std_msgs/Float64MultiArray, ``data = [tau1, tau2]`` N m,
  the ros2_control JointGroupEffortController convention). ``layout`` is ignored but for one
  optional tag: ``layout.dim[0].label = 'answers_joint_state_ns:<stamp ns>'``
  (:data:`arm2r.ros.common.ANSWER_LABEL`, written by TorqueControllerNode) names the joint state
  the command answers, which lockstep uses. A command is rejected (counted by reason in
  /diagnostics, throttled warning) unless it has exactly two finite values (and, if tagged, a
  well-formed tag); a rejected command changes nothing, in lockstep it does not count as an
  answer either.
  Huge finite values are accepted and saturated to ``tau_max``.
* pub ``joint_states`` (sensor_msgs/JointState, RELIABLE, depth 10): ``name = joint_names``,
  position (rad, relative angles), velocity (rad/s), effort = the torque actually applied over the
  publish period that ended at this stamp (after saturation and the watchdog; zero at t = 0).
  Stamped with sim time.
* pub ``/clock`` (rosgraph_msgs/Clock, RELIABLE depth 10, which rclpy's best-effort time source
  accepts) with the same time, just before each joint state, when ``publish_clock`` is true.
* services ``~/reset`` (std_srvs/Trigger), ``~/pause`` (std_srvs/SetBool), ``~/step``
  (std_srvs/Trigger, only while paused).
* /diagnostics at 1 Hz wall: sim time, achieved real-time factor, physics steps, watchdog state,
  mode, rejected commands (by reason), internal errors.

Physics: each physics step of ``dt`` is :func:`arm2r.dynamics.physics_step_scalar`, the step
:func:`arm2r.dynamics.simulate` repeats (plain floats): the held torque saturated to
``tau_max``, one integrator step (``rk4`` or ``symplectic_euler``), then the hard stops of
:func:`~arm2r.dynamics.apply_joint_limits` (position clamped, the outward velocity zeroed), so
the published trajectory equals ``simulate``'s. Friction and every other model term come from
the :class:`~arm2r.model.ArmParams` built from the arm parameters. A *publish period* is
``steps_per_publish = 1 / (publish_rate dt)`` physics steps; that ratio must be a whole number
(a start-up or runtime value breaking it is rejected, no silent rounding), ``dt`` must be a whole
number of nanoseconds (sim time is kept in integer ns, so stamps are exact: period k is stamped
``k * steps_per_publish * dt``). The torque is held over a whole publish period: a command acts
from the start of the next period.

Design decisions:

* **Start**: the initial state (``initial_positions``, ``initial_velocities``, effort 0) is
  published at sim time 0 as soon as the node is built, so a lockstep loop can start (if that
  first message is missed, e.g. before discovery matched, the lockstep timeout advances anyway).
* **Free-running** (``lockstep: false``): a steady (wall) timer paces the simulation at
  ``real_time_factor`` x real time, one publish period per tick, catching up with several periods
  in one tick when the executor was late (at most 0.1 s of wall time worth; beyond that the pace
  is re-anchored and the achieved factor in /diagnostics drops instead of bursting).
* **Lockstep** (``lockstep: true``): after publishing the state at t, the next publish period is
  integrated *inside the command callback* of the next valid command (the answer to that state),
  so a closed loop runs as fast as the processes allow. With no valid command for
  ``lockstep_timeout`` wall seconds since the last joint state (steady clock) the period is
  integrated anyway with the held torque, so the
  simulation never deadlocks on a dead or slow controller (and free fall works with no
  controller). Sim time still advances exactly one publish period per joint state.
  Which command answers the state: a tagged one (see the command topic above) answers the
  state whose stamp it names, so a late answer (after the timeout went on without it) or an
  answer to the state a ~/reset replaced is held as the torque but advances nothing, and the
  loop stays aligned however loaded the machine is. An untagged command (``ros2 topic pub``,
  another controller) answers the state last published, with one guess: after a timeout (if
  the state before was answered) the next untagged command is taken for the late answer and
  skipped; a lost answer then costs one timeout, two late answers in a row shift the loop.
* **Command watchdog** (sim time, resolution one publish period): at the start of each period, if
  the last valid command (or the start / last reset, when there was none) is ``command_timeout``
  or more old, the torque is zero. Entering that state logs one warning (one per episode) and
  /diagnostics shows ``watchdog: timed out: zero torque`` (level WARN); the next valid command
  ends the episode (one info log). In lockstep with a live controller every period has its
  answer, so the watchdog never fires; when the controller dies the lockstep timeout keeps sim
  time moving and the watchdog zeroes the torque after ``command_timeout`` of *sim* time, exactly
  as in free-running mode.
* **Reset**: the state goes back to ``initial_positions`` / ``initial_velocities``, the held
  command is dropped (zero torque until the next command, watchdog episode restarted), and sim
  time does NOT go back: it jumps forward by one publish period (no integration over it) and the
  initial state is published at that new stamp right away (also while paused or in lockstep), so
  stamps stay strictly increasing and a lockstep loop continues from the reset state.
* **Pause**: no period is integrated (no joint states, no /clock) until un-paused or stepped;
  commands received while paused are still validated and held, and in lockstep a valid command
  received while paused answers the last state: the period is integrated at un-pause.
  ``~/step`` integrates and publishes one period while paused (error response otherwise).
* **Runtime parameters** (validated as a whole, see :class:`DynamicsConfig`): an arm model change
  rebuilds ArmParams, used from the next physics step; dt / publish_rate / integrator from the
  next period; ``lockstep``, ``lockstep_timeout`` and ``real_time_factor`` reconfigure the timers;
  ``initial_*`` apply at the next reset. ``joint_names`` and ``publish_clock`` are read-only.
* A non-finite state (only possible with a numerically unstable dt for the model) is never
  published: the state before the period is kept, the simulation pauses, an error is logged and
  counted (``internal_errors``), /diagnostics goes ERROR.
* All timers use the steady clock, so ``use_sim_time`` has no effect on this node (it is the
  clock source).

Example (free fall, 10x real time; see ``--help`` for every parameter)::

    dynamics_node --ros-args -p real_time_factor:=10.0 -p b1:=0.1
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from arm2r import dynamics
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.ros.common import (
    NodeDiagnostics,
    ParameterBinding,
    answered_stamp,
    parse_cli,
    run_node,
)

_monotonic = time.monotonic
NS_PER_S = 1_000_000_000
COMMAND_TOPIC = 'effort_controller/commands'
#: Longest stretch of wall time the free-running pacer catches up in one timer tick.
MAX_CATCH_UP_WALL_S = 0.1
#: Shortest wall period of the free-running pacer (beyond ~1 kHz a timer only costs CPU: the
#: catch-up integrates several periods per tick instead).
MIN_PACE_PERIOD_S = 0.001
#: Bound of physics steps per publish period (a lockstep cycle integrates them in one callback).
MAX_STEPS_PER_PUBLISH = 100_000

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('dt', 0.001, 'physics step (a whole number of nanoseconds)', 's', 1e-6, 0.1),
    ParamSpec('publish_rate', 100.0,
              'joint_states rate in sim time; 1/publish_rate must be a whole multiple of dt',
              'Hz', 0.1, 1e5),
    ParamSpec('real_time_factor', 1.0, 'free-running pace: sim seconds per wall second', '',
              0.01, 1000.0),
    ParamSpec('lockstep', False,
              'advance one publish period per valid command (event-driven closed loop)'),
    ParamSpec('lockstep_timeout', 0.05,
              'lockstep: advance anyway after this much wall time without a valid command', 's',
              1e-4, 60.0),
    ParamSpec('command_timeout', 0.5,
              'watchdog: zero torque after this much sim time without a valid command', 's',
              1e-6, 1e6),
    ParamSpec('publish_clock', True, 'publish /clock with the sim time (read-only)',
              read_only=True),
    ParamSpec('joint_names', ['joint1', 'joint2'],
              'names of the joints in joint_states (read-only)',
              length=2, read_only=True),
    ParamSpec('initial_positions', [0.3, 0.9],
              'joint positions at start and after ~/reset (inside the joint limits)', 'rad',
              -100.0, 100.0, length=2),
    ParamSpec('initial_velocities', [0.0, 0.0], 'joint velocities at start and after ~/reset',
              'rad/s', -1e3, 1e3, length=2),
    ParamSpec('integrator', 'rk4', 'integration method', choices=('rk4', 'symplectic_euler')),
)

ALL_PARAMETERS: tuple[ParamSpec, ...] = ARM_PARAMETERS + PARAMETERS


def _format_s(ns: int) -> str:
    return f'{ns / NS_PER_S:.9f}'.rstrip('0').rstrip('.') + ' s'


@dataclass(frozen=True)
class DynamicsConfig:
    """The validated configuration of the dynamics node (all parameters, SI units).

    Derived values: ``dt_ns`` (dt in integer ns), ``steps_per_publish`` (physics steps per
    publish period), ``period_ns`` (publish period in ns).

    Example:
        >>> c = DynamicsConfig.from_values({'dt': 0.002, 'publish_rate': 50.0})
        >>> c.steps_per_publish, c.period_ns, c.arm.l1
        (10, 20000000, 1.0)
        >>> DynamicsConfig.from_values({'publish_rate': 300.0})
        Traceback (most recent call last):
        ...
        ValueError: parameter 'publish_rate' = 300.0 Hz: its period 1/300.0 s is 3.333 physics \
steps of dt = 0.001 s; it must be a whole number of steps (e.g. publish_rate 333.333 or 250 Hz)

    """

    arm: ArmParams
    dt: float
    publish_rate: float
    real_time_factor: float
    lockstep: bool
    lockstep_timeout: float
    command_timeout: float
    publish_clock: bool
    joint_names: tuple[str, str]
    initial_positions: tuple[float, float]
    initial_velocities: tuple[float, float]
    integrator: str
    dt_ns: int
    steps_per_publish: int
    period_ns: int

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> DynamicsConfig:
        """Validate parameter values (missing ones take defaults); raise ValueError naming one."""
        arm = arm_params_from_values(values)
        v = check_values(PARAMETERS, values)
        dt = v['dt']
        dt_ns = round(dt * NS_PER_S)
        if abs(dt_ns - dt * NS_PER_S) > 1e-3:
            raise ValueError(f"parameter 'dt' = {dt!r} s must be a whole number of nanoseconds "
                             f'(sim time is kept in integer ns)')
        rate = v['publish_rate']
        ratio = 1.0 / (rate * dt)
        steps = round(ratio)
        if steps < 1 or abs(ratio - steps) > 1e-9 * ratio:
            near = [k for k in (math.floor(ratio), math.floor(ratio) + 1) if k >= 1]
            hint = ' or '.join(f'{1.0 / (k * dt):.6g}' for k in near)
            raise ValueError(
                f"parameter 'publish_rate' = {rate!r} Hz: its period 1/{rate!r} s is "
                f'{ratio:.4g} physics steps of dt = {dt!r} s; it must be a whole number of '
                f'steps (e.g. publish_rate {hint} Hz)')
        if steps > MAX_STEPS_PER_PUBLISH:
            raise ValueError(
                f"parameter 'publish_rate' = {rate!r} Hz is {steps} physics steps of dt = "
                f'{dt!r} s per publish period; at most {MAX_STEPS_PER_PUBLISH} are allowed')
        q0 = tuple(v['initial_positions'])
        limits = ((arm.q1_min, arm.q1_max), (arm.q2_min, arm.q2_max))
        for i, (q, (lo, hi)) in enumerate(zip(q0, limits, strict=True)):
            if not lo <= q <= hi:
                raise ValueError(
                    f"parameter 'initial_positions' = {list(q0)!r}: joint {i + 1} position "
                    f'{q!r} rad is outside its limits [q{i + 1}_min, q{i + 1}_max] = '
                    f'[{lo!r}, {hi!r}] rad')
        return cls(
            arm=arm, dt=dt, publish_rate=rate, real_time_factor=v['real_time_factor'],
            lockstep=v['lockstep'], lockstep_timeout=v['lockstep_timeout'],
            command_timeout=v['command_timeout'], publish_clock=v['publish_clock'],
            joint_names=tuple(v['joint_names']), initial_positions=q0,
            initial_velocities=tuple(v['initial_velocities']), integrator=v['integrator'],
            dt_ns=dt_ns, steps_per_publish=steps, period_ns=steps * dt_ns)


class DynamicsNode(Node):
    """The simulator: see the module docstring for interfaces and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('dynamics', **kwargs)
        try:
            self._binding = ParameterBinding(
                self, ALL_PARAMETERS, DynamicsConfig.from_values, self._on_config)
        except Exception:
            self.destroy_node()
            raise
        cfg = self._binding.config
        self._load_config(cfg)

        # State, plain floats (the hot path avoids numpy).
        self._q1, self._q2 = cfg.initial_positions
        self._qd1, self._qd2 = cfg.initial_velocities
        self._t_ns = 0
        self._physics_steps = 0
        self._periods = 0
        # Held command (raw, saturated per period with the current model) and watchdog.
        self._cmd1 = self._cmd2 = 0.0
        self._has_cmd = False
        self._cmd_ns = 0  # sim time of the last valid command, or of the start / last reset
        self._timed_out = False
        self._watchdog_trips = 0
        self._commands = 0
        self._answered = False  # lockstep: a valid command answered the last published state
        # lockstep: a state was left unanswered (timeout advance, or a reset published a new
        # state over it); its late answer must not advance the loop again, or every command
        # would from then on answer the state before the last one (one period more delay).
        self._skip_late_answer = False
        # ... but only if the loop was live: the state before the timed-out one was answered by
        # a command. Otherwise (start-up: the first state goes out before any controller exists;
        # a dead controller) no late answer is coming, and skipping would stall every cycle.
        self._advanced_by_command = False
        self._lockstep_timeouts = 0
        self._late_answers = 0  # lockstep: tagged commands answering a superseded state
        self._paused = False
        self._internal_errors = 0
        self._resets = 0

        self._js = JointState()
        self._js.name = list(cfg.joint_names)
        self._js.position = [self._q1, self._q2]
        self._js.velocity = [self._qd1, self._qd2]
        self._js.effort = [0.0, 0.0]
        self._clock_msg = ClockMsg()

        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._js_pub = self.create_publisher(JointState, 'joint_states', reliable10)
        self._clock_pub = (self.create_publisher(ClockMsg, '/clock', reliable10)
                           if cfg.publish_clock else None)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/step', self._on_step)
        self.diagnostics = NodeDiagnostics(self, self._diagnostic_status)
        self._rtf_mark = (time.monotonic(), 0)
        self._published_wall = time.monotonic()

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pace_timer = self.create_timer(1.0, self._on_pace_timer, clock=steady)
        self._lockstep_timer = self.create_timer(1.0, self._on_lockstep_timeout, clock=steady)
        self._pace_timer.cancel()
        self._lockstep_timer.cancel()
        self._configure_timers()
        self._publish(0.0, 0.0)

    # ----------------------------------------------------------------- configuration

    @property
    def config(self) -> DynamicsConfig:
        return self._binding.config

    def _load_config(self, cfg: DynamicsConfig) -> None:
        """Copy what the hot path needs into plain attributes."""
        self._arm = cfg.arm
        self._dt = cfg.dt
        self._dt_ns = cfg.dt_ns
        self._steps_per_publish = cfg.steps_per_publish
        self._period_ns = cfg.period_ns
        self._timeout_ns = round(cfg.command_timeout * NS_PER_S)
        self._method = cfg.integrator
        self._lockstep = cfg.lockstep
        self._lockstep_timeout_ns = round(cfg.lockstep_timeout * NS_PER_S)
        # 1 % slack: the timer's own rounding must not make a real timeout look early
        self._lockstep_timeout_s = cfg.lockstep_timeout * 0.99

    def _on_config(self, cfg: DynamicsConfig) -> None:
        old = self._cfg_timing
        self._load_config(cfg)
        if self._timing_key(cfg) != old:
            self._configure_timers()

    @staticmethod
    def _timing_key(cfg: DynamicsConfig) -> tuple:
        return cfg.lockstep, cfg.lockstep_timeout, cfg.real_time_factor, cfg.period_ns

    def _configure_timers(self) -> None:
        """Arm the timer of the current mode (pacer or lockstep timeout), cancel the other."""
        cfg = self.config
        self._cfg_timing = self._timing_key(cfg)
        self._pace_timer.cancel()
        self._lockstep_timer.cancel()
        if cfg.lockstep:
            self._lockstep_timer.timer_period_ns = self._lockstep_timeout_ns
            if not self._paused:
                self._lockstep_timer.reset()
        else:
            wall_period = self._period_ns / NS_PER_S / cfg.real_time_factor
            self._pace_timer.timer_period_ns = round(max(wall_period, MIN_PACE_PERIOD_S)
                                                     * NS_PER_S)
            self._pace_anchor()
            if not self._paused:
                self._pace_timer.reset()

    def _pace_anchor(self) -> None:
        self._anchor_wall = time.monotonic()
        self._anchor_periods = 0

    # ----------------------------------------------------------------- physics

    def _advance(self) -> bool:
        """Integrate one publish period with the held torque and publish; False on failure."""
        t_ns = self._t_ns
        p = self._arm
        if self._has_cmd and t_ns - self._cmd_ns < self._timeout_ns:
            # physics_step_scalar saturates too (as simulate does); this is the value published
            # as the applied effort.
            # (saturate_effort on the validated, finite command floats, without its ndarray)
            tau1, tau2 = dynamics._saturate_scalar(dynamics._constants(p), self._cmd1,
                                                   self._cmd2)
        else:
            tau1 = tau2 = 0.0
            if not self._timed_out and t_ns - self._cmd_ns >= self._timeout_ns:
                self._timed_out = True
                self._watchdog_trips += 1
                self.get_logger().warning(
                    f'watchdog: no valid command on {COMMAND_TOPIC} for '
                    f'{_format_s(t_ns - self._cmd_ns)} of sim time (command_timeout '
                    f'{_format_s(self._timeout_ns)}): applying zero torque')
        q1, q2, qd1, qd2 = self._q1, self._q2, self._qd1, self._qd2
        physics_step = dynamics.physics_step_scalar
        dt = self._dt
        method = self._method
        n = self._steps_per_publish
        try:
            for _ in range(n):
                q1, q2, qd1, qd2, _, _ = physics_step(p, q1, q2, qd1, qd2, tau1, tau2, dt,
                                                      method)
        except ValueError as err:  # the kernels refuse to return a diverged (non-finite) state
            return self._fail(f'physics step failed after t = {_format_s(t_ns)}: {err}')
        if not math.isfinite(q1 + q2 + qd1 + qd2):
            return self._fail(f'the state became non-finite after t = {_format_s(t_ns)}')
        self._q1, self._q2, self._qd1, self._qd2 = q1, q2, qd1, qd2
        self._t_ns = t_ns + n * self._dt_ns
        self._physics_steps += n
        self._periods += 1
        self._publish(tau1, tau2)
        return True

    def _fail(self, what: str) -> bool:
        self._internal_errors += 1
        self.get_logger().error(f'{what}: nothing published, the state before the period is '
                                f'kept and the simulation is paused (check dt for this model)')
        self._set_paused(True)
        return False

    def _publish(self, tau1: float, tau2: float) -> None:
        sec, nanosec = divmod(self._t_ns, NS_PER_S)
        if self._clock_pub is not None:
            clock_stamp = self._clock_msg.clock
            clock_stamp.sec = sec
            clock_stamp.nanosec = nanosec
            self._clock_pub.publish(self._clock_msg)
        js = self._js
        stamp = js.header.stamp
        stamp.sec = sec
        stamp.nanosec = nanosec
        # In-place writes into the message's arrays skip the generated setters' checks.
        position, velocity, effort = js.position, js.velocity, js.effort
        position[0] = self._q1
        position[1] = self._q2
        velocity[0] = self._qd1
        velocity[1] = self._qd2
        effort[0] = tau1
        effort[1] = tau2
        self._js_pub.publish(js)
        self._answered = False
        if self._lockstep and not self._paused:
            # The lockstep timeout runs from here, but the timer is not reset per cycle: a
            # reset costs ~20 us of a ~100 us cycle on the EventsExecutor (measured). Instead
            # _on_lockstep_timeout re-arms it for what is left of the timeout since this time.
            self._published_wall = _monotonic()

    # ----------------------------------------------------------------- callbacks

    def _on_command(self, msg: Float64MultiArray) -> None:
        data = msg.data
        if len(data) != 2:
            # The text before ':' is the counting category of NodeDiagnostics.reject.
            self.diagnostics.reject(
                COMMAND_TOPIC, 'empty command: expected 2 efforts [tau1, tau2]' if not data
                else f'wrong length: expected 2 efforts [tau1, tau2], got {len(data)}')
            return
        tau1 = data[0]
        tau2 = data[1]
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self.diagnostics.reject(COMMAND_TOPIC, f'non-finite effort: [{tau1}, {tau2}]')
            return
        answers = answered_stamp(msg.layout.dim) if msg.layout.dim else None
        if isinstance(answers, str):
            self.diagnostics.reject(COMMAND_TOPIC, answers)
            return
        self._cmd1 = tau1
        self._cmd2 = tau2
        self._cmd_ns = self._t_ns
        self._has_cmd = True
        self._commands += 1
        if self._timed_out:
            self._timed_out = False
            self.get_logger().info(
                f'watchdog: commands resumed at t = {_format_s(self._t_ns)}')
        if self._lockstep:
            if answers is not None:
                # Tagged (ros_common.ANSWER_LABEL): no guessing. Held as the torque either way,
                # but only the answer to the state last published advances.
                self._skip_late_answer = False
                if answers != self._t_ns:
                    self._late_answers += 1
                elif self._paused:
                    self._answered = True
                else:
                    self._advanced_by_command = True
                    self._advance()
            elif self._skip_late_answer:
                # Held as the torque, but no advance. If it was in fact the answer to the new
                # state (the late one was lost), the next timeout advances without arming the
                # skip again: one timeout lost, never a permanent shift or a stall.
                self._skip_late_answer = False
            elif self._paused:
                self._answered = True
            else:
                self._advanced_by_command = True
                self._advance()

    def _on_lockstep_timeout(self) -> None:
        if not self._lockstep or self._paused:
            return  # an event queued before the timer was cancelled
        # The timer runs from its last (re-)arm, not from the last joint state (see _publish),
        # and an event can be queued before a re-arm: it is a timeout only if that state is
        # lockstep_timeout old (wall time).
        if _monotonic() - self._published_wall >= self._lockstep_timeout_s:
            self._lockstep_timeouts += 1
            self._skip_late_answer = self._advanced_by_command
            self._advanced_by_command = False
            self._advance()
            if self._paused:
                return  # the period failed (_fail paused the simulation and its timers)
        # Fire again when lockstep_timeout has passed since the last joint state, as a reset at
        # each publication did (what is left is > 1 % of the timeout, or this was a timeout;
        # at least 1 ns, whatever the clocks say). Costs a re-arm per timeout, not per cycle.
        timer = self._lockstep_timer
        left_ns = self._lockstep_timeout_ns - round((_monotonic() - self._published_wall)
                                                    * NS_PER_S)
        timer.timer_period_ns = max(left_ns, 1)
        timer.reset()

    def _on_pace_timer(self) -> None:
        if self._lockstep or self._paused:
            return
        now = time.monotonic()
        period_s = self._period_ns / NS_PER_S
        rtf = self.config.real_time_factor
        due = int((now - self._anchor_wall) * rtf / period_s) - self._anchor_periods
        most = max(1, int(MAX_CATCH_UP_WALL_S * rtf / period_s))
        lagging = due > most
        for _ in range(min(due, most)):
            if not self._advance():
                return
            self._anchor_periods += 1
        if lagging:
            self._pace_anchor()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        cfg = self.config
        self._q1, self._q2 = cfg.initial_positions
        self._qd1, self._qd2 = cfg.initial_velocities
        self._t_ns += self._period_ns
        self._has_cmd = False
        self._cmd1 = self._cmd2 = 0.0
        self._cmd_ns = self._t_ns
        if self._timed_out:
            self._timed_out = False
        self._resets += 1
        self._publish(0.0, 0.0)
        response.success = True
        response.message = (
            f'reset to q = {list(cfg.initial_positions)} rad, qd = '
            f'{list(cfg.initial_velocities)} rad/s at t = {_format_s(self._t_ns)}')
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        was = self._paused
        self._set_paused(bool(request.data))
        response.success = True
        state = 'paused' if self._paused else 'running'
        response.message = (f'already {state}' if was == self._paused else state) + \
            f' at t = {_format_s(self._t_ns)}'
        return response

    def _set_paused(self, paused: bool) -> None:
        if paused == self._paused:
            return
        self._paused = paused
        if paused:
            self._pace_timer.cancel()
            self._lockstep_timer.cancel()
            return
        self._configure_timers()
        if self._lockstep and self._answered:
            self._advance()

    def _on_step(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        if not self._paused:
            response.success = False
            response.message = 'not paused: ~/step only works while paused (call ~/pause first)'
            return response
        response.success = self._advance()
        response.message = (f'stepped to t = {_format_s(self._t_ns)}' if response.success
                            else 'step failed: the state became non-finite')
        return response

    def _diagnostic_status(self) -> dict[str, Any]:
        now = time.monotonic()
        wall0, t0 = self._rtf_mark
        self._rtf_mark = (now, self._t_ns)
        rtf = (self._t_ns - t0) / NS_PER_S / (now - wall0) if now > wall0 else 0.0
        if self._timed_out:
            watchdog = 'timed out: zero torque'
        else:
            watchdog = 'ok' if self._has_cmd else 'no command yet'
        status = {
            'sim_time': f'{self._t_ns / NS_PER_S:.6f}',
            'real_time_factor': f'{rtf:.3f}',
            'physics_steps': self._physics_steps,
            'publish_periods': self._periods,
            'mode': 'lockstep' if self._lockstep else 'free-running',
            'paused': self._paused,
            'integrator': self.config.integrator,
            'watchdog': watchdog,
            'watchdog_trips': self._watchdog_trips,
            'lockstep_timeouts': self._lockstep_timeouts,
            'late_answers': self._late_answers,
            'commands': self._commands,
            'rejected_commands': self.diagnostics.rejected_total,
            'resets': self._resets,
            'internal_errors': self._internal_errors,
        }
        if self._internal_errors:
            status['__level__'] = (DiagnosticStatus.ERROR,
                                   'the state became non-finite: paused (check dt)')
        elif self._timed_out:
            status['__level__'] = (DiagnosticStatus.WARN,
                                   'watchdog: no command, applying zero torque')
        elif self._paused:
            status['__level__'] = (DiagnosticStatus.OK, 'paused')
        return status

    # ----------------------------------------------------------------- inspection (tests)

    @property
    def sim_time_ns(self) -> int:
        """Current sim time (integer ns): the stamp of the last published joint state."""
        return self._t_ns

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def watchdog_timed_out(self) -> bool:
        return self._timed_out


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``dynamics_node``: run the simulator until SIGINT."""
    _, ros_argv = parse_cli(
        'dynamics_node',
        'Simulate the planar 2R arm: torques in on effort_controller/commands, joint_states and '
        '/clock out. Services ~/reset, ~/pause, ~/step.', argv, ALL_PARAMETERS)
    return run_node(DynamicsNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
