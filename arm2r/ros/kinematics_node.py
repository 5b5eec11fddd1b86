"""Kinematics node: end-effector pose and twist from joint states, IK on request, RViz markers.

The contract is docs/NODES.md#kinematics (and #time-and-stamps, #rejections, #diagnostics,
#parameters). The node converts messages, owns the parameters, publishers and diagnostics; the
computing is ROS-free: forward kinematics in :mod:`arm2r.kinematics`; in :mod:`arm2r.ik` the IK
requests (:class:`~arm2r.ik.IKRequests`: scheduling by stamp, the policy, the counts), the
force arrow's expiry (:class:`~arm2r.ik.ForceArrow`), the bounded input checks
(:func:`~arm2r.ik.parse_joint_state`, ``check_*``) and *now*, the last accepted joint state's
stamp, following one simulator among several publishers (:class:`~arm2r.ik.FollowedClock`, the
controller's rule). The node watches the graph (:class:`arm2r.ros.graph.GraphWatch`). The arm
model is ``robot_description`` unless ``model_source: parameters``
(:class:`arm2r.description.ModelSource`); every frame is ``<frame_prefix>base_link``. The ROS
clock is set from the accepted stamps (:class:`arm2r.ros.common.StampClock`), not ``/clock``.
Pose, twist and markers are computed and published only while subscribed.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from arm2r import kinematics as kin
from arm2r.description import ModelSource
from arm2r.ik import (
    ALL_PARAMETERS,
    PARAMETERS,
    FollowedClock,
    ForceArrow,
    IKAnswer,
    IKRequest,
    IKRequests,
    JointSample,
    KinematicsConfig,
    answer_frame,
    check_ik_request,
    check_wrench,
    parse_joint_state,
)
from arm2r.ros.common import (
    NO_PUB_EVENTS,
    NO_SUB_EVENTS,
    NodeDiagnostics,
    ParameterBinding,
    StampClock,
    follow_robot_description,
    joint_state_fields,
    parse_cli,
    publishing_nodes,
    run_node,
    stamp_to_ns,
    subscribe_wire,
)
from arm2r.stamps import NS_PER_S, seconds_to_ns
from arm2r.wire import JointStateLayouts, read_joint_state, read_pose_stamped

#: re-exported: the node's parameters and config are validated ROS-free in arm2r.ik
__all__ = ['ALL_PARAMETERS', 'PARAMETERS', 'KinematicsConfig', 'KinematicsNode', 'main']


def _all_finite(values: Sequence[float]) -> bool:
    return all(map(math.isfinite, values))


class KinematicsNode(Node):
    """Forward kinematics publisher, IK server and marker publisher (docs/NODES.md#kinematics)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('kinematics', **kwargs)
        self._model = ModelSource(KinematicsConfig.from_values)
        self._binding = ParameterBinding(self, ALL_PARAMETERS, self._model.build,
                                         self._on_config)
        self._requests: IKRequests[IKRequest] = IKRequests(self._binding.config)
        self._followed = FollowedClock()  # now: the last accepted joint state's stamp (ns)
        self._joint_states_processed = 0
        self._internal_errors = 0
        self._internal_errors_reported = 0
        self._force = ForceArrow()
        self._last_markers_wall: float | None = None

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

        def publisher(msg_type: type, topic: str) -> Any:  # no QoS event handlers (common)
            return self.create_publisher(msg_type, topic, reliable, event_callbacks=NO_PUB_EVENTS)

        def subscribe(msg_type: type, topic: str, callback: Any, qos: QoSProfile = reliable):
            return self.create_subscription(msg_type, topic, callback, qos,
                                            event_callbacks=NO_SUB_EVENTS)
        self._pose_pub = publisher(PoseStamped, '~/end_effector_pose')
        self._twist_pub = publisher(TwistStamped, '~/end_effector_twist')
        self._ik_pub = publisher(JointState, '~/ik_solution')
        self._marker_pub = publisher(MarkerArray, '~/markers')
        # Reused, filled in place (publish converts at once): no nested messages built per state.
        self._pose, self._twist = PoseStamped(), TwistStamped()
        # The IK answers in their wire form: name = joint_names (read-only), position the
        # solution or empty, velocity and effort empty, stamp and frame the request's.
        self._answers = JointStateLayouts(self._binding.config.joint_names)
        self.diagnostics = NodeDiagnostics(self, self._status)
        # Requests may come in bursts (a bag replay publishes them all before un-pausing).
        # Subscribed before joint_states: the SingleThreadedExecutor takes what is ready in
        # subscription order, so a request sent just before a state is due at that state.
        # Both in their wire form (arm2r.wire, docs/NODES.md#wire-form).
        reject = self.diagnostics.reject
        subscribe_wire(self, PoseStamped, '~/ik_request',
                       QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
                       read_pose_stamped, self._ik_request, reject, 'ik_request',
                       on_message=self.on_ik_request)
        self._states_sub = subscribe_wire(self, JointState, 'joint_states', reliable,
                                          read_joint_state, self._joint_state, reject,
                                          'joint_states', message_fields=joint_state_fields)
        self._state_nodes = lambda: publishing_nodes(self, self._states_sub.topic_name)
        subscribe(WrenchStamped, 'torque_controller/target_wrench', self._on_wrench)
        description = follow_robot_description(self, self._model, self._binding,
                                               self.diagnostics.reject)
        self.diagnostics.watch_graph(inputs=[self._states_sub.topic_name,
                                             description.topic_name], outputs=[
            pub.topic_name for pub in (self._pose_pub, self._twist_pub, self._ik_pub,
                                       self._marker_pub)])
        self._advance_clock = StampClock(self).advance

    # ------------------------------------------------------------------ parameters

    config = property(lambda self: self._binding.config, doc='The validated configuration.')

    def _on_config(self, config: KinematicsConfig) -> None:
        self._requests.configure(config)

    # ------------------------------------------------------------------ diagnostics

    internal_errors = property(lambda self: self._internal_errors,
                               doc='Outputs suppressed because they were not finite.')

    def _status(self) -> dict[str, Any]:
        now = self._followed.now_ns
        status: dict[str, Any] = {
            'now': 'none' if now is None else f'{now / NS_PER_S:.3f}',
            'joint_states_processed': self._joint_states_processed,
            **self._requests.totals(),
            'clock_jumps_back': self._followed.jumps_back,
            'internal_errors': self._internal_errors,
            **self._model.status(),
        }
        for reason, count in sorted(self._requests.unsolved.items()):
            status[f'ik_unsolved[{reason}]'] = count
        new_errors = self._internal_errors - self._internal_errors_reported
        self._internal_errors_reported = self._internal_errors
        if new_errors:  # ERROR for the period in which it happened
            status['__level__'] = (DiagnosticStatus.ERROR,
                                   f'{new_errors} non-finite output(s) suppressed')
        elif self._model.error is not None:
            status['__level__'] = (DiagnosticStatus.ERROR, self._model.error)
        elif now is None:
            status['__level__'] = (DiagnosticStatus.WARN, 'no joint state received yet')
        return status

    pending_requests = property(lambda self: len(self._requests),
                                doc='IK requests accepted and waiting for their joint state.')

    ik_unsolved = property(lambda self: self._requests.unsolved, doc='Valid IK requests answered '
                           'empty, by reason (arm2r.ik.REASONS); invalid ones are rejections.')

    # ------------------------------------------------------------------ joint states

    def _joint_state(self, sec: int, nanosec: int, _frame_id: str, names: Sequence[str],
                     position: Sequence[float], velocity: Sequence[float],
                     effort: Sequence[float]) -> None:
        """One joint state (arm2r.wire's reading): stamp (s, ns), names, positions (rad),
        velocities (rad/s), efforts (N m)."""
        sample = parse_joint_state(names, position, velocity, effort, self.config.joint_names)
        if isinstance(sample, str):
            self.diagnostics.reject('joint_states', sample)
            return
        stamp_ns = sec * NS_PER_S + nanosec
        wall = time.monotonic()
        # Another source's (a replay's old stamps, wall-clock stamps) is not a clock reset.
        foreign = self._followed.accept(stamp_ns, wall, self._states_sub.get_publisher_count,
                                        self._state_nodes)
        if foreign is not None:
            self.diagnostics.reject('joint_states', foreign)
            return
        if self._followed.jumped_from is not None:
            self._clock_jumped_back(stamp_ns, self._followed.jumped_from)
        self._advance_clock(stamp_ns)
        self._joint_states_processed += 1
        self._publish_forward_kinematics(sec, nanosec, sample)
        self._serve_due_requests(sample)
        self._maybe_publish_markers(sec, nanosec, sample, wall)

    def _clock_jumped_back(self, stamp_ns: int, before_ns: int) -> None:
        dropped = self._requests.drop_all()
        self.get_logger().warning(
            f'joint state stamp {stamp_ns / NS_PER_S:.6f} s is before the previous one '
            f'({before_ns / NS_PER_S:.6f} s): clock reset; answering {len(dropped)} pending '
            'IK request(s) empty')
        self._force.clear()
        for request, answer in dropped:
            self._publish_ik(request, answer)

    def _publish_forward_kinematics(self, sec: int, nanosec: int, sample: JointSample) -> None:
        """Pose and twist of the state stamped (``sec``, ``nanosec``), each while it has a
        subscriber (the reused messages' stamps written in place)."""
        p, q, qd = self.config.arm, sample.q, sample.qd
        if self._pose_pub.get_subscription_count():
            x, y = kin.forward_kinematics_scalar(p, q[0], q[1])
            yaw = float(kin.end_effector_yaw(q))
            if not _all_finite((x, y, yaw)):
                self._internal_error(f'non-finite end-effector pose for q = {q}')
            else:
                header, pose = self._pose.header, self._pose.pose
                header.stamp.sec, header.stamp.nanosec = sec, nanosec
                header.frame_id = self.config.frame
                pose.position.x, pose.position.y = x, y
                pose.orientation.z, pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
                self._pose_pub.publish(self._pose)
        if qd is None or not self._twist_pub.get_subscription_count():
            return
        vx, vy = kin.end_effector_velocity(p, q, qd).tolist()
        wz = qd[0] + qd[1]
        if not _all_finite((vx, vy, wz)):
            self._internal_error(f'non-finite end-effector twist for q = {q}, qd = {qd}')
            return
        header, twist = self._twist.header, self._twist.twist
        header.stamp.sec, header.stamp.nanosec = sec, nanosec
        header.frame_id = self.config.frame
        twist.linear.x, twist.linear.y, twist.angular.z = vx, vy, wz
        self._twist_pub.publish(self._twist)

    def _internal_error(self, text: str) -> None:
        self._internal_errors += 1
        self.diagnostics.log.error(f'{text}: not published', throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ IK

    def on_ik_request(self, msg: PoseStamped) -> None:
        """Handle one IK request message (what the subscription's wire form falls back to)."""
        stamp, p, o = msg.header.stamp, msg.pose.position, msg.pose.orientation
        self._ik_request(stamp.sec, stamp.nanosec, msg.header.frame_id, (p.x, p.y, p.z),
                         (o.x, o.y, o.z, o.w))

    def _ik_request(self, sec: int, nanosec: int, frame_id: str,
                    position: tuple[float, float, float],
                    orientation: tuple[float, float, float, float]) -> None:
        """One request: stamp (s, ns), frame, target position (m), orientation (quaternion)."""
        request = IKRequest(sec, nanosec, frame_id, position[0], position[1])
        reason = check_ik_request(frame_id, position, orientation, self.config.frame)
        if reason is None:
            reason = self._requests.offer(sec * NS_PER_S + nanosec, request,
                                          (position[0], position[1]), self._followed.now_ns)
        if reason is not None:
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(request, None)
        else:  # it may have evicted the farthest-future request from a full queue
            self._answer_expired(self._requests.take_expired())

    def _serve_due_requests(self, sample: JointSample) -> None:
        answers, expired = self._requests.answer_due(self._followed.now_ns, sample.q)
        for request, answer in answers:
            self._publish_ik(request, answer)
        self._answer_expired(expired)

    def _answer_expired(self, expired: list[tuple[IKRequest, str]]) -> None:
        # Evicted, or queued before the first joint state and stale by then: as if on arrival.
        for request, reason in expired:
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(request, None)

    def _publish_ik(self, request: IKRequest, answer: IKAnswer) -> None:
        if answer.clamped_to is not None:
            self.diagnostics.log.info(
                f'IK target ({request.x:.4f}, {request.y:.4f}) out of reach; clamped to the '
                f'workspace boundary ({answer.clamped_to[0]:.4f}, {answer.clamped_to[1]:.4f})',
                throttle_duration_sec=1.0)
        if answer.q is None:
            self.diagnostics.log.warning(
                f'IK request ({request.x:.4f}, {request.y:.4f}) not solved ({answer.reason}): '
                f'{answer.text}', throttle_duration_sec=1.0)
        self._publish_answer(request, answer.q)

    def _publish_answer(self, request: IKRequest, solution: tuple[float, float] | None) -> None:
        if solution is not None and not _all_finite(solution):
            self._internal_error(f'non-finite IK solution {solution}')
            solution = None
        self._ik_pub.publish(self._answers.encode(
            request.sec, request.nanosec, answer_frame(request.frame_id), solution or ()))

    # ------------------------------------------------------------------ force target, markers

    def _on_wrench(self, msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        reason = check_wrench(msg.header.frame_id, (f.x, f.y, f.z, t.x, t.y, t.z),
                              self.config.frame)
        if reason is not None:
            self.diagnostics.reject('torque_controller/target_wrench', reason)
            return
        self._force.offer(float(f.x), float(f.y), stamp_to_ns(msg.header.stamp),
                          self._followed.now_ns)

    def _maybe_publish_markers(self, sec: int, nanosec: int, sample: JointSample,
                               wall: float) -> None:
        if self._last_markers_wall is not None and \
                wall - self._last_markers_wall < 1.0 / self.config.marker_rate or \
                not self._marker_pub.get_subscription_count():
            return
        markers = self.build_markers(Time(sec=sec, nanosec=nanosec), sample.q)
        if markers is None:
            self._internal_error(f'non-finite marker for q = {sample.q}')
            return
        self._last_markers_wall = wall
        self._marker_pub.publish(markers)

    def build_markers(self, stamp: Time, q: tuple[float, float]) -> MarkerArray | None:
        """The arm drawn at joint angles ``q``, stamped ``stamp`` (None if any coordinate is
        not finite)."""
        config = self.config
        elbow = tuple(float(v) for v in kin.elbow_position(config.arm, q))
        tip = tuple(float(v) for v in kin.forward_kinematics(config.arm, q))
        arrow_end = self._force.end(tip, self._followed.now_ns,
                                    seconds_to_ns(config.target_timeout), config.force_arrow_scale)
        if not _all_finite(elbow + tip + (arrow_end or ())):
            return None
        stamp = (stamp, config.frame)
        if arrow_end is None:
            arrow = _marker(stamp, 3, Marker.ARROW, (0.9, 0.1, 0.1), (0.0, 0.0, 0.0))
            arrow.action = Marker.DELETE
        else:  # scale: shaft diameter, head diameter, head length (m)
            arrow = _marker(stamp, 3, Marker.ARROW, (0.9, 0.1, 0.1), (0.02, 0.04, 0.06),
                            (tip, arrow_end))
        effector = _marker(stamp, 2, Marker.SPHERE, (1.0, 0.5, 0.0), (0.06, 0.06, 0.06))
        effector.pose.position = Point(x=tip[0], y=tip[1], z=0.0)
        return MarkerArray(markers=[
            _marker(stamp, 0, Marker.LINE_STRIP, (0.6, 0.6, 0.65), (0.04, 0.0, 0.0),  # width, m
                    ((0.0, 0.0), elbow, tip)),
            _marker(stamp, 1, Marker.SPHERE_LIST, (0.2, 0.3, 0.8), (0.08, 0.08, 0.08),
                    ((0.0, 0.0), elbow)),
            effector, arrow])


def _marker(stamp: tuple[Any, str], marker_id: int, kind: int, rgb: tuple[float, float, float],
            scale: tuple[float, float, float], points: Sequence[tuple[float, float]] = ()
            ) -> Marker:
    """One marker; ``stamp`` is (header stamp, frame_id)."""
    m = Marker(ns='arm2r', id=marker_id, type=kind, action=Marker.ADD)
    m.header.stamp, m.header.frame_id = stamp
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
    m.scale.x, m.scale.y, m.scale.z = scale
    m.points = [Point(x=x, y=y, z=0.0) for x, y in points]
    return m


DESCRIPTION = ('Publishes the end-effector pose and twist of the planar 2R arm from '
               'joint_states, answers IK requests on ~/ik_request with ~/ik_solution, and draws '
               'the arm on ~/markers.')


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``kinematics_node``: ``--help`` lists the parameters."""
    _options, ros_argv = parse_cli('kinematics_node', DESCRIPTION, argv, ALL_PARAMETERS)
    return run_node(KinematicsNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
