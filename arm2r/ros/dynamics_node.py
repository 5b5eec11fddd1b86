"""Dynamics simulator node: the ROS side of :class:`arm2r.simulator.Simulator`.

Subscribes ``effort_controller/commands`` (std_msgs/Float64MultiArray ``[tau1, tau2]`` N m, with
the optional answer tag :data:`arm2r.ros.common.ANSWER_LABEL`), publishes ``joint_states`` and
``/clock`` in sim time, serves ``~/reset``, ``~/pause``, ``~/step``, reports /diagnostics. The
node converts messages and owns the parameters and the steady-clock timers (the free-running
pace, :class:`arm2r.simulator.Pacer`, and the wall-time lockstep timeout); physics, watchdog,
the lockstep answer rules and the one-commanding-source rule are the Simulator's. It watches the
graph (:class:`arm2r.ros.graph.GraphWatch`): one publisher on the command topic, nobody else on
``joint_states``, ``robot_description`` (the arm's URDF, latched, republished when the model
changes) and ``/clock`` (if it publishes it), no other node of its name. Contract:
``docs/NODES.md`` ``#dynamics``, ``#lockstep-answer-tag``, ``#time-and-stamps``,
``#rejections``, ``#diagnostics``, ``#parameters``.

Example (free fall, 10x real time; see ``--help`` for every parameter)::

    dynamics_node --ros-args -p real_time_factor:=10.0 -p b1:=0.1
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from arm2r.ros.common import (DESCRIPTION_QOS, NO_PUB_EVENTS, NodeDiagnostics,
                              ParameterBinding, answer_tag, expected_answer, parse_cli, run_node,
                              subscribe_wire)
from arm2r.simulator import (ALL_PARAMETERS, MAX_TICK_WALL_S, RATE_WARN_FRACTION,
                             CommandRefusedError, DynamicsConfig, Pacer, RateMeter, Simulator)
from arm2r.stamps import NS_PER_S, format_seconds, seconds_to_ns
from arm2r.wire import JointStateEncoder, read_float64_multi_array

_monotonic = time.monotonic
COMMAND_TOPIC = 'effort_controller/commands'


class DynamicsNode(Node):
    """The simulator node: see the module docstring and ``docs/NODES.md#dynamics``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('dynamics', **kwargs)
        self.simulator: Simulator | None = None  # _build checks limits once it exists
        try:
            self._binding = ParameterBinding(self, ALL_PARAMETERS, self._build, self._on_config)
        except Exception:
            self.destroy_node()
            raise
        cfg = self._binding.config
        #: the simulation this node publishes (state, counters, watchdog)
        self.simulator = sim = Simulator(cfg, log=self.get_logger(), source=COMMAND_TOPIC)
        self._sim_command = sim.command  # bound once: the per-cycle path
        self._expected = None  # common.expected_answer of the state last published

        # joint_states and the commands travel in their wire form (arm2r.wire, docs/NODES.md)
        self._encode_state = JointStateEncoder(cfg.joint_names).encode
        self._clock_msg = ClockMsg()

        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

        def publisher(msg_type: type, topic: str, qos: QoSProfile) -> Any:
            # No QoS event handlers (common.NO_PUB_EVENTS: the graph watch reports mismatches).
            return self.create_publisher(msg_type, topic, qos, event_callbacks=NO_PUB_EVENTS)
        self._js_pub = publisher(JointState, 'joint_states', reliable10)
        self._clock_pub = publisher(ClockMsg, '/clock', reliable10) if cfg.publish_clock else None
        # As robot_state_publisher offers it: the last description, kept for late joiners.
        self._description_pub = publisher(String, 'robot_description', DESCRIPTION_QOS)
        self._description = ''
        sub = subscribe_wire(self, Float64MultiArray, COMMAND_TOPIC, 10,
                             read_float64_multi_array, self._on_command_fields,
                             lambda *rejected: self.diagnostics.reject(*rejected), COMMAND_TOPIC,
                             on_message=self.on_command)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/step', self._on_step)
        self.diagnostics = NodeDiagnostics(self, self._diagnostic_status)
        outputs = [p.topic_name for p in (self._js_pub, self._clock_pub, self._description_pub)
                   if p is not None]
        self.diagnostics.watch_graph(inputs=[sub.topic_name], outputs=outputs)
        self._rate = RateMeter(cfg.period_ns / NS_PER_S, None, _monotonic(), 0)
        self._published_wall = _monotonic()
        self._pacer: Pacer | None = None  # made by _configure_timers in free-running mode

        # One timer, the mode's pace or lockstep timeout (each timer costs every wait of the
        # SingleThreadedExecutor, docs/benchmarks.md).
        self._pace_timer = self._lockstep_timer = self.create_timer(
            1.0, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._load_timing(cfg)
        self._configure_timers()
        self._publish_description()
        self._publish()

    # ----------------------------------------------------------------- configuration

    config = property(lambda self: self._binding.config, doc='The validated configuration.')

    def _build(self, values: dict[str, Any]) -> DynamicsConfig:
        """A config from parameter values (ValueError if invalid), refused at runtime when its
        joint limits would not contain the current state (the hard stop would jump it)."""
        cfg = DynamicsConfig.from_values(values)
        if self.simulator is not None:
            self.simulator.check_limits(cfg)
        return cfg

    def _load_timing(self, cfg: DynamicsConfig) -> None:
        self._lockstep = cfg.lockstep
        self._lockstep_timeout_ns = seconds_to_ns(cfg.lockstep_timeout)
        # 1 % slack: the timer's own rounding must not make a real timeout look early
        self._lockstep_timeout_s = cfg.lockstep_timeout * 0.99
        self._timing = cfg.lockstep, cfg.lockstep_timeout, cfg.real_time_factor, cfg.period_ns

    def _on_config(self, cfg: DynamicsConfig) -> None:
        """Runtime parameters: the Simulator's from its next period, the timers if changed."""
        old = self._timing
        self.simulator.configure(cfg)
        self._load_timing(cfg)
        if self._timing != old:
            self._configure_timers()
        self._publish_description()

    def _publish_description(self) -> None:
        text = self.simulator.robot_description
        if text != self._description:  # only a model change is news to the subscribers
            self._description = text
            self._description_pub.publish(String(data=text))

    def _configure_timers(self) -> None:
        """Arm the timer of the current mode (pacer or lockstep timeout), cancel the other."""
        cfg = self.config
        paused = self.simulator.paused
        self._stop_timers()
        paced = None if cfg.lockstep or paused else cfg.real_time_factor
        self._rate.restart(cfg.period_ns / NS_PER_S, paced, _monotonic(), self.simulator.t_ns)
        self._rate_from_tick = True  # the window starts at the first tick (spin may not yet)
        if cfg.lockstep:
            self._lockstep_timer.timer_period_ns = self._lockstep_timeout_ns
            if not paused:
                self._lockstep_timer.reset()
        else:
            self._pacer = Pacer(cfg.period_ns / NS_PER_S, cfg.real_time_factor, _monotonic())
            self._pace_timer.timer_period_ns = seconds_to_ns(self._pacer.wall_period_s)
            if not paused:
                self._pace_timer.reset()

    def _stop_timers(self) -> None:
        self._pace_timer.cancel()  # the lockstep timer too: one timer

    # ----------------------------------------------------------------- publication

    def _publish(self) -> None:
        """Publish the simulator's current state (and /clock) at its sim time."""
        sim = self.simulator
        sec, nanosec = divmod(sim.t_ns, NS_PER_S)
        # Only while someone subscribes: /clock is volatile, so a message nobody has matched
        # reaches nobody, and the count (~1 us) is cheaper than the publish (~5 us, measured).
        if self._clock_pub is not None and self._clock_pub.get_subscription_count():
            clock_stamp = self._clock_msg.clock
            clock_stamp.sec, clock_stamp.nanosec = sec, nanosec
            self._clock_pub.publish(self._clock_msg)
        state = self._encode_state(sec, nanosec, (sim.q1, sim.q2), (sim.qd1, sim.qd2),
                                   (sim.tau1, sim.tau2))
        self._expected = expected_answer(sim.t_ns, sim.commanding_source)
        self._js_pub.publish(state)
        if self._lockstep and not sim.paused:
            # The lockstep timeout runs from here, but the timer is not reset per cycle: a
            # reset costs ~20 us of a ~100 us cycle on the EventsExecutor (measured). Instead
            # _on_lockstep_timeout re-arms it for what is left of the timeout since this time.
            self._published_wall = _monotonic()

    def _published_or_stopped(self, advanced: bool) -> bool:
        """Publish a due state; stop the timers if the simulator paused itself on a fault."""
        if advanced:
            self._publish()
        elif self.simulator.paused:
            self._stop_timers()
        return advanced

    # ----------------------------------------------------------------- callbacks

    def _on_command_fields(self, dims: tuple, _data_offset: int, efforts: tuple) -> None:
        self._command(efforts, dims[0][0] if dims else None)  # arm2r.wire's reading

    def on_command(self, msg: Float64MultiArray) -> None:
        """Handle one command message (what the subscription's wire form falls back to)."""
        dims = msg.layout.dim  # only dims[0] is read, however many dims
        self._command(msg.data, dims[0].label if dims else None)

    def _command(self, data: Sequence[float], label: str | None) -> None:
        """The efforts ``data`` (N m) and the first layout label of one command."""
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
        tag = answer_tag(label, self._expected) if label is not None else None
        if tag is None:
            answers, source = None, ''
        elif tag.__class__ is str:
            self.diagnostics.reject(COMMAND_TOPIC, tag)
            return
        else:
            answers, source = tag
        try:
            advanced = self._sim_command(tau1, tau2, answers, source)
        except CommandRefusedError as err:  # another source's, or a foreign answer
            self.diagnostics.reject(COMMAND_TOPIC, str(err))
            if err.alarm:  # a second commanding source: ERROR now, not at the next status
                self.diagnostics.publish()
            return
        self._published_or_stopped(advanced)

    def _on_timer(self) -> None:
        (self._on_lockstep_timeout if self._lockstep else self._on_pace_timer)()

    def _on_lockstep_timeout(self) -> None:
        sim = self.simulator
        if not self._lockstep or sim.paused:
            return  # an event queued before the timer was cancelled
        # The timer runs from its last (re-)arm, not from the last joint state (see _publish),
        # and an event can be queued before a re-arm: it is a timeout only if that state is
        # lockstep_timeout old (wall time).
        if _monotonic() - self._published_wall >= self._lockstep_timeout_s:
            if not self._published_or_stopped(sim.lockstep_timeout()):
                return  # the period failed: the simulation paused
        # Fire again when lockstep_timeout has passed since the last joint state, as a reset at
        # each publication did (what is left is > 1 % of the timeout, or this was a timeout;
        # at least 1 ns, whatever the clocks say). Costs a re-arm per timeout, not per cycle.
        timer = self._lockstep_timer
        left_ns = self._lockstep_timeout_ns - round((_monotonic() - self._published_wall)
                                                    * NS_PER_S)
        timer.timer_period_ns = max(left_ns, 1)
        timer.reset()

    def _on_pace_timer(self) -> None:
        sim = self.simulator
        if self._lockstep or sim.paused:
            return
        now = _monotonic()
        if self._rate_from_tick:
            self._rate_from_tick = False
            self._rate.anchor(now, sim.t_ns)
        skip, due, lagging = self._pacer.take(now)
        if not skip + due:
            return
        # Slower than the pace (cut at the deadline) or too far behind: the pace slips, and the
        # other callbacks run before the next tick.
        if not sim.run_tick(skip, due, self._publish, now + MAX_TICK_WALL_S, _monotonic):
            lagging = True
        if sim.paused:  # a period failed: the simulator paused itself
            self._stop_timers()
        elif lagging:
            self._pacer.slip(_monotonic())

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        sim = self.simulator
        sim.reset()
        self._publish()
        cfg = self.config
        response.success = True
        response.message = (
            f'reset to q = {list(cfg.initial_positions)} rad, qd = '
            f'{list(cfg.initial_velocities)} rad/s at t = {format_seconds(sim.t_ns)}')
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response
                  ) -> SetBool.Response:
        sim = self.simulator
        was = sim.paused
        advanced = sim.set_paused(bool(request.data))
        if sim.paused != was:
            self._configure_timers()  # only arms a timer when running
        self._published_or_stopped(advanced)
        response.success = True
        state = 'paused' if sim.paused else 'running'
        response.message = (f'already {state}' if was == sim.paused else state) + \
            f' at t = {format_seconds(sim.t_ns)}'
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        sim = self.simulator
        if not sim.paused:
            response.success = False
            response.message = 'not paused: ~/step only works while paused (call ~/pause first)'
            return response
        response.success = self._published_or_stopped(sim.step_paused())
        response.message = (f'stepped to t = {format_seconds(sim.t_ns)}' if response.success
                            else 'step failed: the state became non-finite')
        return response

    def _diagnostic_status(self) -> dict[str, Any]:
        sim = self.simulator
        rtf, slow = self._rate.sample(_monotonic(), sim.t_ns)
        status = {
            'sim_time': f'{sim.t_ns / NS_PER_S:.6f}', 'real_time_factor': f'{rtf:.3f}',
            'mode': 'lockstep' if self._lockstep else 'free-running', 'paused': sim.paused,
            'integrator': self.config.integrator,
            'rejected_commands': self.diagnostics.rejected_total, **sim.counters()}
        errors, warnings = sim.health()
        if slow and not sim.paused:
            warnings.append(f'real-time factor {rtf:.3f} is below '
                            f'{round(RATE_WARN_FRACTION * 100)} % of real_time_factor '
                            f'{self._rate.target!r}')
        if errors or warnings:
            level = DiagnosticStatus.ERROR if errors else DiagnosticStatus.WARN
            status['__level__'] = (level, '; '.join(errors or warnings))
        elif sim.paused:
            status['__level__'] = (DiagnosticStatus.OK, 'paused')
        return status

    # ----------------------------------------------------------------- inspection (tests)

    # The simulator's state (documented there), read through the node; sim_time_ns is the
    # stamp of the last published joint state (integer ns).
    sim_time_ns = property(lambda self: self.simulator.t_ns)
    paused = property(lambda self: self.simulator.paused)
    watchdog_timed_out = property(lambda self: self.simulator.watchdog_timed_out)


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``dynamics_node``: run the simulator until SIGINT."""
    _, ros_argv = parse_cli('dynamics_node', 'Simulate the planar 2R arm: torques in on '
                            'effort_controller/commands, joint_states and /clock out. Services '
                            '~/reset, ~/pause, ~/step.', argv, ALL_PARAMETERS)
    return run_node(DynamicsNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
