"""Torque controller node: one effort command per joint state, in one of three modes.

The contract is docs/NODES.md: topics, modes and behaviour in `#torque_controller`, the answer
tag of each command in `#lockstep-answer-tag`, stamps in `#time-and-stamps`, rejection reasons
in `#rejections`, /diagnostics keys in `#diagnostics`, parameters in `#parameters`.

The controller itself is :class:`arm2r.controller.TorqueController` (ROS-free). This node
converts messages into its calls (sizes bounded, JointState names matched and reordered, frames
and unused wrench components checked; the checks are :mod:`arm2r.controller`'s), tells it
whether ``joint_states`` has one publisher, watches the graph (:class:`arm2r.ros.graph.
GraphWatch`), owns the parameters, the wall-clock stale-state check and the diagnostics, and
publishes what the controller returns, signed with this instance's source name. The arm model
is the graph's ``robot_description`` unless ``model_source: parameters``
(:class:`arm2r.description.ModelSource`); a target's frame is ``<frame_prefix>base_link``.

Example::

    torque_controller_node --ros-args -p use_sim_time:=true -p mode:=wrench
"""

from __future__ import annotations

import math
import secrets
import sys
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from std_msgs.msg import Float64MultiArray

from arm2r import controller as core
from arm2r.controller import (
    MAX_PENDING,
    MODES,
    ControllerConfig,
    TorqueController,
    frame_reason,
    match_joint_names,
    sizes_reason,
)
from arm2r.description import PARAMETERS as MODEL_PARAMETERS, ModelSource, prefixed_frame
from arm2r.ik import check_frame
from arm2r.ros.common import (
    follow_robot_description,
    joint_state_fields,
    MAX_SOURCE_CHARS,
    NO_PUB_EVENTS,
    NO_SUB_EVENTS,
    NodeDiagnostics,
    ParameterBinding,
    StampClock,
    ThrottledLogger,
    answer_label,
    parse_cli,
    publishing_nodes,
    run_node,
    stamp_to_ns,
    subscribe_wire,
    truncate,
)
from arm2r.stamps import NS_PER_S
from arm2r.wire import encode_float64_multi_array, read_joint_state

#: The controller's parameters and the model source's (model_source, frame_prefix).
PARAMETERS = core.PARAMETERS + MODEL_PARAMETERS
ALL_PARAMETERS = core.ALL_PARAMETERS + MODEL_PARAMETERS
#: Re-exported: the node's parameters and config are the controller's.
__all__ = ['ALL_PARAMETERS', 'MODES', 'PARAMETERS', 'ControllerConfig', 'TorqueControllerNode',
           'main']

_monotonic = time.monotonic
_perf_counter = time.perf_counter
_isfinite = math.isfinite
COMMAND_TOPIC = 'effort_controller/commands'
STATE_TOPIC = 'joint_states'
WRENCH_TOPIC = '~/target_wrench'
JOINTS_TOPIC = '~/target_joints'
POSE_TOPIC = '~/target_pose'
TRAJECTORY_TOPIC = '~/joint_trajectory'
#: Where the controller's late rejections (per mode, and of a waiting trajectory) came from.
MODE_TOPICS = {'wrench': WRENCH_TOPIC, 'joint': JOINTS_TOPIC, 'cartesian': POSE_TOPIC,
               'trajectory': TRAJECTORY_TOPIC}
#: Wall period of the stale-joint-state check (detection latency <= state_timeout + this).
STALE_CHECK_PERIOD_S = 0.05


def _point_fields(p: Any) -> tuple:
    """JointTrajectoryPoint -> (time_from_start ns, positions, velocities, accel., effort)."""
    d = p.time_from_start
    return d.sec * NS_PER_S + d.nanosec, p.positions, p.velocities, p.accelerations, p.effort


class TorqueControllerNode(Node):
    """The controller's ROS interface (docs/NODES.md#torque_controller)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('torque_controller', **kwargs)
        self._model = ModelSource(ControllerConfig.from_values)
        try:
            self._binding = ParameterBinding(
                self, ALL_PARAMETERS, self._model.build, self._on_config)
        except Exception:
            self.destroy_node()
            raise
        cfg = self._binding.config
        prefix = self._binding.values['frame_prefix']
        #: The accepted frame of targets ('' is too): ``<frame_prefix>base_link``.
        self.frame = prefixed_frame(prefix)
        self._frame_reason = (lambda f: check_frame(f, self.frame)) if prefix else frame_reason
        self._joint_names = list(cfg.joint_names)
        #: The ROS-free controller this node feeds (counters and state are read from it).
        self.controller = TorqueController(cfg, log=ThrottledLogger(self.get_logger()),
                                           reject=self._reject_late)
        self._on_state = self.controller.on_joint_state
        self.commands_published = 0
        self.empty_joint_targets = 0
        self._cost_s = 0.0
        self._cost_n = 0
        self._errors_reported = 0
        self._diag_mark = (time.monotonic(), 0)

        # Each command is tagged with the stamp of the joint state it answers (common.ANSWER_LABEL)
        # so a lockstep simulator never takes a late answer for the current one, and with this
        # instance's source name (two controllers of one name differ by the random id), so the
        # simulator can obey one commanding source.
        fqn = self.get_fully_qualified_name()[:MAX_SOURCE_CHARS - 9]
        #: Who commands: ``<fully qualified name>#<8 hex digits>``, made once per instance.
        self.source = f'{fqn}#{secrets.token_hex(4)}'
        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Deep target queues: a replay can queue a full burst before un-pausing the simulator.
        deep = QoSProfile(depth=MAX_PENDING, reliability=ReliabilityPolicy.RELIABLE)
        # No QoS event handlers (common.NO_SUB_EVENTS: the graph watch reports mismatches).
        self._command_pub = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, reliable10,
                                                  event_callbacks=NO_PUB_EVENTS)
        # The states and the commands travel in their wire form (arm2r.wire, docs/NODES.md).
        self._state_sub = subscribe_wire(
            self, JointState, STATE_TOPIC, reliable10, read_joint_state, self._joint_state,
            lambda *rejected: self.diagnostics.reject(*rejected), STATE_TOPIC,
            message_fields=joint_state_fields)
        self._single_source = lambda: self._state_sub.get_publisher_count() <= 1
        self._one_simulator = lambda: publishing_nodes(self, self._state_sub.topic_name) <= 1
        self._subscribe(WrenchStamped, WRENCH_TOPIC, self._on_target_wrench, deep)
        self._subscribe(JointState, JOINTS_TOPIC, self._on_target_joints, deep)
        self._subscribe(PoseStamped, POSE_TOPIC, self._on_target_pose, deep)
        self._subscribe(JointTrajectory, TRAJECTORY_TOPIC, self._on_trajectory, reliable10)
        self.diagnostics = NodeDiagnostics(self, self._diagnostic_status)
        description = follow_robot_description(self, self._model, self._binding,
                                               self.diagnostics.reject)
        self.diagnostics.watch_graph(inputs=[self._state_sub.topic_name, description.topic_name],
                                     outputs=[self._command_pub.topic_name])

        #: The node's ROS clock, set from each accepted joint state's stamp (no /clock).
        self.stamp_clock = StampClock(self)
        self._advance_clock = self.stamp_clock.advance
        self._last_state_wall = time.monotonic()
        self.diagnostics.every(STALE_CHECK_PERIOD_S, lambda: self.controller.check_stale(
            time.monotonic() - self._last_state_wall))

    config = property(lambda self: self._binding.config, doc='The validated configuration.')

    def _subscribe(self, msg_type: type, topic: str, callback: Any, qos: QoSProfile) -> Any:
        return self.create_subscription(msg_type, topic, callback, qos,
                                        event_callbacks=NO_SUB_EVENTS)

    def _on_config(self, cfg: ControllerConfig) -> None:
        reason = self.controller.configure(cfg)
        if reason is not None:  # joint_names is read-only, so ROS refuses this first
            self.get_logger().error(f'configuration not applied: {reason}')

    def _reject_late(self, mode: str, reason: str) -> None:
        self.diagnostics.reject(MODE_TOPICS[mode], reason)

    # ----------------------------------------------------------------- joint states

    def _match_names(self, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float]) -> tuple[int, int] | str:
        """Indices of joint_names[0], joint_names[1] in ``names``, or the rejection reason
        (the sizes are checked before any per-element work)."""
        return sizes_reason(names, position, velocity) or match_joint_names(
            names, self._joint_names)

    def _joint_state(self, sec: int, nanosec: int, _frame_id: str, names: Sequence[str],
                     position: Sequence[float], velocity: Sequence[float],
                     _effort: Sequence[float]) -> None:
        """One joint state (arm2r.wire's reading): stamp (s, ns), names, positions (rad),
        velocities (rad/s); the frame and the efforts are not used."""
        start = _perf_counter()
        expected = self._joint_names
        # The fast path of _match_names inline (names in order, as the simulator sends them):
        # saves its call, ~0.2 us of this callback's ~4 us of Python per joint state.
        if len(names) == 2 and names[0] == expected[0] and names[1] == expected[1]:
            i, j = 0, 1
        else:
            order = self._match_names(names, position, velocity)
            if isinstance(order, str):
                self.diagnostics.reject(STATE_TOPIC, order)
                return
            i, j = order
        if len(position) != 2 or len(velocity) != 2:
            self.diagnostics.reject(
                STATE_TOPIC, f'{len(position)} positions and {len(velocity)} velocities for 2 '
                'joints (both are needed)')
            return
        q1, q2, qd1, qd2 = position[i], position[j], velocity[i], velocity[j]
        if not (_isfinite(q1) and _isfinite(q2) and _isfinite(qd1) and _isfinite(qd2)):
            self.diagnostics.reject(
                STATE_TOPIC, f'non-finite position/velocity {list(position)!r}, '
                f'{list(velocity)!r}')
            return
        now_ns = sec * NS_PER_S + nanosec
        # The matched publishers (rcl calls), asked only when the state does not follow the last:
        # a message cannot arrive from an unmatched publisher, so a second source's first is seen.
        tau = self._on_state(now_ns, (q1, q2), (qd1, qd2), self._single_source,
                             self._one_simulator)
        if tau.__class__ is str:  # another source's state: changes nothing, answered by none
            self.diagnostics.reject(STATE_TOPIC, tau)
            return
        self._last_state_wall = _monotonic()
        self._advance_clock(now_ns)
        if tau is None:  # non-finite: counted and logged by the controller
            return
        self._command_pub.publish(encode_float64_multi_array(
            tau, answer_label(now_ns, self.source)))
        self.commands_published += 1
        self._cost_s += _perf_counter() - start
        self._cost_n += 1

    # ----------------------------------------------------------------- targets

    def _reject_or_pass(self, topic: str, reason: str | None) -> None:
        if reason is not None:  # an accepted target is the controller's now
            self.diagnostics.reject(topic, reason)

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
        if reason is None:
            reason = self.controller.offer_wrench(stamp_to_ns(msg.header.stamp),
                                                  (force.x, force.y))
        self._reject_or_pass(WRENCH_TOPIC, reason)

    def _on_target_joints(self, msg: JointState) -> None:
        if len(msg.position) == 0:
            self.empty_joint_targets += 1
            self.controller.log.info(
                f'ignoring a joint target with no positions on {JOINTS_TOPIC} (an unsolvable '
                'IK request?)', throttle_duration_sec=1.0)
            return
        order = self._match_names(msg.name, msg.position, msg.velocity)
        if isinstance(order, str):
            reason: str | None = order
        elif len(msg.position) != 2:
            reason = f'{len(msg.position)} positions for the 2 joint names'
        else:
            reason = self.controller.offer_joint_target(
                stamp_to_ns(msg.header.stamp), (msg.position[order[0]], msg.position[order[1]]))
        self._reject_or_pass(JOINTS_TOPIC, reason)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        reason = self._frame_reason(msg.header.frame_id)
        if reason is None:
            position = msg.pose.position
            reason = self.controller.offer_pose_target(stamp_to_ns(msg.header.stamp),
                                                       (position.x, position.y))
        self._reject_or_pass(POSE_TOPIC, reason)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        self._reject_or_pass(TRAJECTORY_TOPIC, self.controller.offer_trajectory(
            stamp_to_ns(msg.header.stamp), msg.joint_names, msg.points, _point_fields))

    # ----------------------------------------------------------------- watchdog, diagnostics

    def _diagnostic_status(self) -> dict[str, Any]:
        c = self.controller
        now = time.monotonic()
        wall0, commands0 = self._diag_mark
        self._diag_mark = (now, self.commands_published)
        rate = (self.commands_published - commands0) / (now - wall0) if now > wall0 else 0.0
        status: dict[str, Any] = {
            'mode': c.mode,
            'active': c.active,
            'time': '' if c.now_ns is None else f'{c.now_ns / NS_PER_S:.6f}',
            'joint_states': c.states_processed,
            'commands': self.commands_published,
            'command_rate_hz': f'{rate:.1f}',
            'callback_cost_us': f'{self.mean_callback_cost_us:.1f}',
            'pending_targets': c.pending_targets,
            'stale_joint_states': c.stale,
            'wrench_timeouts': c.wrench_timeouts,
            'superseded_targets': c.superseded_targets,
            'trajectory': c.trajectory_state or 'none',
            'trajectory_aborts': c.trajectory_aborts,
            'evicted_targets': c.evicted_targets,
            'foreign_joint_states': c.foreign_states,
            'empty_joint_targets': self.empty_joint_targets,
            'time_jumps_back': c.time_jumps_back,
            'internal_errors': c.internal_errors,
            **self._model.status(),
        }
        errors = c.internal_errors - self._errors_reported
        self._errors_reported = c.internal_errors
        if errors:
            status['__level__'] = (DiagnosticStatus.ERROR,
                                   f'{errors} non-finite command(s) not published')
        elif self._model.error is not None:
            status['__level__'] = (DiagnosticStatus.ERROR, self._model.error)
        elif c.stale:
            status['__level__'] = (DiagnosticStatus.WARN,
                                   f'no joint states for more than {self.config.state_timeout} s')
        elif (aborted := c.take_trajectory_warning()) is not None:
            status['__level__'] = (DiagnosticStatus.WARN, truncate(aborted))
        return status

    # ------------------------------------------ inspection: the controller's, through the node
    mode = property(lambda self: self.controller.mode)
    stale = property(lambda self: self.controller.stale)
    states_processed = property(lambda self: self.controller.states_processed)
    internal_errors = property(lambda self: self.controller.internal_errors)
    pending_targets = property(lambda self: self.controller.pending_targets)

    @property
    def mean_callback_cost_us(self) -> float:
        """Mean wall time of the joint-state callback up to the publish (us)."""
        return 1e6 * self._cost_s / self._cost_n if self._cost_n else 0.0


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``torque_controller_node``: run the controller until SIGINT."""
    _, ros_argv = parse_cli(
        'torque_controller_node', 'Torque controller of the planar 2R arm: one effort command '
        'per joint state; modes wrench | joint | cartesian, targets on ~/target_wrench, '
        '~/target_joints, ~/target_pose, ~/joint_trajectory.', argv, ALL_PARAMETERS)
    return run_node(TorqueControllerNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
