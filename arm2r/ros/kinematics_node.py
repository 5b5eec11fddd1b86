"""Kinematics node: end-effector pose and twist from joint states, IK on request, RViz markers.

The contract (topics, the one-answer-per-request rule, scheduling by stamp, rejections,
diagnostics, parameters) is docs/NODES.md#kinematics (and #time-and-stamps, #rejections,
#diagnostics, #parameters). The node converts messages, owns the parameters, publishers and
diagnostics; the computing is ROS-free: forward kinematics in :mod:`arm2r.kinematics`, the IK
requests (scheduling by stamp, the policy, the counts) in :class:`arm2r.ik.IKRequests`, the
force arrow's expiry in :class:`arm2r.ik.ForceArrow`, the bounded input checks in
:func:`arm2r.ik.parse_joint_state` and :func:`arm2r.ik.check_ik_request`. The node watches the
graph (:class:`arm2r.ros.graph.GraphWatch`): one publisher on ``joint_states`` and on
``robot_description``, nobody else on its outputs. The arm model is the graph's
``robot_description`` unless ``model_source: parameters`` (:class:`arm2r.description.
ModelSource`); every frame published or accepted is ``<frame_prefix>base_link``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Twist, TwistStamped, Vector3
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from arm2r import kinematics as kin
from arm2r.description import ModelSource
from arm2r.ik import (
    ALL_PARAMETERS,
    PARAMETERS,
    ForceArrow,
    IKAnswer,
    IKRequests,
    JointSample,
    KinematicsConfig,
    answer_frame,
    check_frame,
    check_ik_request,
    parse_joint_state,
)
from arm2r.ros.common import (
    NodeDiagnostics,
    ParameterBinding,
    follow_robot_description,
    parse_cli,
    run_node,
    stamp_to_ns,
)
from arm2r.stamps import NS_PER_S, seconds_to_ns

#: Wall seconds without a joint state after which a stamp going back is a restarted simulator
#: even while two publishers are matched (a killed one stays matched until its DDS lease ends).
RESTART_QUIET_S = 0.5
#: re-exported: the node's parameters and config are validated ROS-free in arm2r.ik
__all__ = ['ALL_PARAMETERS', 'PARAMETERS', 'KinematicsConfig', 'KinematicsNode', 'main']


def _all_finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


class KinematicsNode(Node):
    """Forward kinematics publisher, IK server and marker publisher (docs/NODES.md#kinematics)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('kinematics', **kwargs)
        self._model = ModelSource(KinematicsConfig.from_values)
        self._binding = ParameterBinding(self, ALL_PARAMETERS, self._model.build,
                                         self._on_config)
        self._requests: IKRequests[PoseStamped] = IKRequests(self._binding.config)
        self._now_ns: int | None = None
        self._last_state_wall = 0.0
        self._joint_states_processed = 0
        self._internal_errors = 0
        self._internal_errors_reported = 0
        self._clock_jumps = 0
        self._force = ForceArrow()
        self._last_markers_wall: float | None = None

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pose_pub = self.create_publisher(PoseStamped, '~/end_effector_pose', reliable)
        self._twist_pub = self.create_publisher(TwistStamped, '~/end_effector_twist', reliable)
        self._ik_pub = self.create_publisher(JointState, '~/ik_solution', reliable)
        self._marker_pub = self.create_publisher(MarkerArray, '~/markers', reliable)
        self.diagnostics = NodeDiagnostics(self, self._status)
        self._states_sub = self.create_subscription(JointState, 'joint_states',
                                                    self._on_joint_state, reliable)
        # Requests may come in bursts (a bag replay publishes them all before un-pausing).
        self.create_subscription(PoseStamped, '~/ik_request', self._on_ik_request,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(WrenchStamped, 'torque_controller/target_wrench',
                                 self._on_wrench, reliable)
        description = follow_robot_description(self, self._model, self._binding,
                                               self.diagnostics.reject)
        self.diagnostics.watch_graph(inputs=[self._states_sub.topic_name,
                                             description.topic_name], outputs=[
            pub.topic_name for pub in (self._pose_pub, self._twist_pub, self._ik_pub,
                                       self._marker_pub)])

    # ------------------------------------------------------------------ parameters

    @property
    def config(self) -> KinematicsConfig:
        return self._binding.config

    def _on_config(self, config: KinematicsConfig) -> None:
        self._requests.configure(config)

    # ------------------------------------------------------------------ diagnostics

    @property
    def internal_errors(self) -> int:
        """Outputs suppressed because they were not finite."""
        return self._internal_errors

    def _status(self) -> dict[str, Any]:
        status: dict[str, Any] = {
            'now': 'none' if self._now_ns is None else f'{self._now_ns / NS_PER_S:.3f}',
            'joint_states_processed': self._joint_states_processed,
            **self._requests.totals(),
            'clock_jumps_back': self._clock_jumps,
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
        elif self._now_ns is None:
            status['__level__'] = (DiagnosticStatus.WARN, 'no joint state received yet')
        return status

    @property
    def pending_requests(self) -> int:
        """IK requests accepted and waiting for their joint state."""
        return len(self._requests)

    @property
    def ik_unsolved(self) -> dict[str, int]:
        """Valid IK requests answered empty, by reason (:data:`arm2r.ik.REASONS`). Invalid
        requests are counted as rejections in ``diagnostics``."""
        return self._requests.unsolved

    # ------------------------------------------------------------------ joint states

    def _on_joint_state(self, msg: JointState) -> None:
        sample = parse_joint_state(msg.name, msg.position, msg.velocity, msg.effort,
                                   self.config.joint_names)
        if isinstance(sample, str):
            self.diagnostics.reject('joint_states', sample)
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if self._now_ns is not None and stamp_ns <= self._now_ns:
            # One simulator's stamps only increase: with more than one publisher an old stamp
            # is another source's (a replay), not a clock reset that would drop every request.
            publishers = self._states_sub.get_publisher_count()
            quiet = time.monotonic() - self._last_state_wall
            if publishers > 1 and quiet < RESTART_QUIET_S:
                self.diagnostics.reject('joint_states', (
                    f'joint state from another source: stamp {stamp_ns / NS_PER_S:.6f} s is '
                    f'not after {self._now_ns / NS_PER_S:.6f} s ({publishers} publishers)'))
                return
            if stamp_ns < self._now_ns:
                self._clock_jumped_back(stamp_ns)
        self._now_ns = stamp_ns
        self._last_state_wall = time.monotonic()
        self._joint_states_processed += 1
        self._publish_forward_kinematics(msg.header, sample)
        self._serve_due_requests(sample)
        self._maybe_publish_markers(msg.header, sample)

    def _clock_jumped_back(self, stamp_ns: int) -> None:
        self._clock_jumps += 1
        dropped = self._requests.drop_all()
        self.get_logger().warning(
            f'joint state stamp {stamp_ns / NS_PER_S:.6f} s is before the previous one '
            f'({self._now_ns / NS_PER_S:.6f} s): clock reset; answering {len(dropped)} pending '
            'IK request(s) empty')
        self._force.clear()
        for request, answer in dropped:
            self._publish_ik(request, answer)

    def _publish_forward_kinematics(self, header: Header, sample: JointSample) -> None:
        p, q, qd = self.config.arm, sample.q, sample.qd
        x, y = kin.forward_kinematics(p, q).tolist()
        yaw = float(kin.end_effector_yaw(q))
        if not _all_finite((x, y, yaw)):
            self._internal_error(f'non-finite end-effector pose for q = {q}')
            return
        out = Header(stamp=header.stamp, frame_id=self.config.frame)
        self._pose_pub.publish(PoseStamped(header=out, pose=Pose(
            position=Point(x=x, y=y, z=0.0),
            orientation=Quaternion(z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)))))
        if qd is None:
            return
        vx, vy = kin.end_effector_velocity(p, q, qd).tolist()
        wz = qd[0] + qd[1]
        if not _all_finite((vx, vy, wz)):
            self._internal_error(f'non-finite end-effector twist for q = {q}, qd = {qd}')
            return
        self._twist_pub.publish(TwistStamped(header=out, twist=Twist(
            linear=Vector3(x=vx, y=vy, z=0.0), angular=Vector3(z=wz))))

    def _internal_error(self, text: str) -> None:
        self._internal_errors += 1
        self.get_logger().error(f'{text}: not published', throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ IK

    def _on_ik_request(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        reason = check_ik_request(msg.header.frame_id, (p.x, p.y, p.z), (o.x, o.y, o.z, o.w),
                                  self.config.frame)
        if reason is None:
            target = (msg.pose.position.x, msg.pose.position.y)
            reason = self._requests.offer(stamp_to_ns(msg.header.stamp), msg, target,
                                          self._now_ns)
        if reason is not None:
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(msg.header, None)
        else:  # it may have evicted the farthest-future request from a full queue
            self._answer_expired(self._requests.take_expired())

    def _serve_due_requests(self, sample: JointSample) -> None:
        answers, expired = self._requests.answer_due(self._now_ns, sample.q)
        for request, answer in answers:
            self._publish_ik(request, answer)
        self._answer_expired(expired)

    def _answer_expired(self, expired: list[tuple[PoseStamped, str]]) -> None:
        # Evicted, or queued before the first joint state and stale by then: rejected like on
        # arrival, answered empty.
        for request, reason in expired:
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(request.header, None)

    def _publish_ik(self, request: PoseStamped, answer: IKAnswer) -> None:
        p = request.pose.position
        if answer.clamped_to is not None:
            self.get_logger().info(
                f'IK target ({p.x:.4f}, {p.y:.4f}) out of reach; clamped to the workspace '
                f'boundary ({answer.clamped_to[0]:.4f}, {answer.clamped_to[1]:.4f})',
                throttle_duration_sec=1.0)
        if answer.q is None:
            self.get_logger().warning(
                f'IK request ({p.x:.4f}, {p.y:.4f}) not solved ({answer.reason}): {answer.text}',
                throttle_duration_sec=1.0)
        self._publish_answer(request.header, answer.q)

    def _publish_answer(self, header: Header, solution: tuple[float, float] | None) -> None:
        if solution is not None and not _all_finite(solution):
            self._internal_error(f'non-finite IK solution {solution}')
            solution = None
        out = Header(stamp=header.stamp, frame_id=answer_frame(header.frame_id))
        self._ik_pub.publish(JointState(header=out, name=list(self.config.joint_names),
                                        position=list(solution or ())))

    # ------------------------------------------------------------------ force target, markers

    def _on_wrench(self, msg: WrenchStamped) -> None:
        reason = check_frame(msg.header.frame_id, self.config.frame)
        if reason is not None:
            self.diagnostics.reject('torque_controller/target_wrench', reason)
            return
        f, t = msg.wrench.force, msg.wrench.torque
        if not _all_finite((f.x, f.y, f.z, t.x, t.y, t.z)):
            self.diagnostics.reject('torque_controller/target_wrench', 'non-finite wrench')
            return
        self._force.offer(float(f.x), float(f.y), stamp_to_ns(msg.header.stamp), self._now_ns)

    def _maybe_publish_markers(self, header: Header, sample: JointSample) -> None:
        wall = time.monotonic()
        if self._last_markers_wall is not None and \
                wall - self._last_markers_wall < 1.0 / self.config.marker_rate:
            return
        markers = self.build_markers(header, sample.q)
        if markers is None:
            self._internal_error(f'non-finite marker for q = {sample.q}')
            return
        self._last_markers_wall = wall
        self._marker_pub.publish(markers)

    def build_markers(self, header: Header, q: tuple[float, float]) -> MarkerArray | None:
        """The arm drawn at joint angles ``q`` (None if any coordinate is not finite)."""
        config = self.config
        elbow = tuple(float(v) for v in kin.elbow_position(config.arm, q))
        tip = tuple(float(v) for v in kin.forward_kinematics(config.arm, q))
        arrow_end = self._force.end(tip, self._now_ns, seconds_to_ns(config.target_timeout),
                                    config.force_arrow_scale)
        if not _all_finite(elbow + tip + (arrow_end or ())):
            return None
        stamp = (header.stamp, config.frame)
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
