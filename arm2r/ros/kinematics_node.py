"""Kinematics node: end-effector pose and twist from joint states, IK on request, RViz markers.

Topics (all relative, so a namespace or remapping moves them together):

* sub ``joint_states`` (sensor_msgs/JointState): names must be the two ``joint_names`` (any
  order, reordered; no duplicates), positions finite, velocities empty or finite.
* pub ``~/end_effector_pose`` (geometry_msgs/PoseStamped, frame ``base_link``): position
  (x, y, 0) from forward kinematics, orientation the yaw q1 + q2 about +z.
* pub ``~/end_effector_twist`` (geometry_msgs/TwistStamped, frame ``base_link``): linear = J(q) qd,
  angular.z = qd1 + qd2. Not published for a joint state with an empty velocity array.
  Both copy the stamp of the joint state they were computed from.
* sub ``~/ik_request`` (geometry_msgs/PoseStamped): the target end-effector position; only
  position.x and position.y are used (z and the orientation are ignored: a 2R arm positions its
  tip in the plane and cannot choose its yaw independently), but every number must be finite and
  the frame must be ``base_link`` or empty.
* pub ``~/ik_solution`` (sensor_msgs/JointState): exactly ONE answer per request, header copied
  from the request, name = ``joint_names``, position = the chosen solution (velocity and effort
  empty). A request that cannot be solved (out of reach with ``unreachable: reject``, no branch
  inside the joint limits) or that is rejected as invalid (non-finite numbers, wrong frame,
  stale or too-far-future stamp, full queue) is answered with an EMPTY position, so a client
  waiting for its answer always gets one; the reason is logged and counted in /diagnostics.
* sub ``torque_controller/target_wrench`` (geometry_msgs/WrenchStamped): only for display, the
  force target is drawn as an arrow at the end effector until it is older than
  ``target_timeout`` (the wrench stream's own expiry at the controller).
* pub ``~/markers`` (visualization_msgs/MarkerArray, frame ``base_link``): the links as a line
  strip, the joints as spheres, the end effector as a sphere and the force target as an arrow,
  so RViz shows the arm without TF. Published on joint states, at most ``marker_rate`` per second
  of wall time.

IK scheduling (see :mod:`arm2r.schedule`): a request stamped 0 is solved at the next joint
state; a stamped one when the first joint state with stamp >= its stamp is processed, using that
joint state for ``branch: nearest`` and as the reference for the joint angles' 2 pi
representation: each joint angle of the answer is the equivalent angle (q + 2 pi k) closest to
the current joint angle inside the joint limits, so the controller moves the short way round.

Time: the node's *now* is the stamp of the latest joint state (sim time). A joint state stamped
before the previous one means the simulation clock was reset: pending requests are answered
empty (reason ``clock jumped back``) and scheduling restarts from the new time.
"""

from __future__ import annotations

import collections
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from arm2r import kinematics as kin
from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS, ParamSpec, arm_params_from_values, check_values
from arm2r.ros.common import (
    NodeDiagnostics,
    ParameterBinding,
    parse_cli,
    run_node,
    stamp_to_ns,
)
from arm2r.schedule import TargetSchedule, seconds_to_ns

FRAME = 'base_link'
TWO_PI = 2.0 * math.pi
# Joint-limit tolerance for an IK answer: the core clips boundary cosines, so a solution at a
# limit can differ from it by rounding only.
LIMIT_TOLERANCE = 1e-9

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('joint_names', ['joint1', 'joint2'],
              'names of joint 1 and joint 2 in joint_states and ik_solution', length=2,
              read_only=True),
    ParamSpec('branch', 'nearest',
              'IK branch: up (q2 <= 0), down (q2 >= 0) or nearest to the current joint state',
              choices=('up', 'down', 'nearest')),
    ParamSpec('unreachable', 'reject',
              'IK target out of reach: reject (empty answer) or clamp to the workspace boundary',
              choices=('reject', 'clamp')),
    ParamSpec('marker_rate', 30.0, 'maximum publication rate of ~/markers (wall time)', 'Hz',
              0.1, 1000.0),
    ParamSpec('target_timeout', 0.5,
              'an ik_request stamped more than this before now is stale; a force target is '
              'drawn for this long', 's', 0.0, 3600.0),
    ParamSpec('max_target_lead', 3600.0,
              'an ik_request stamped more than this after now is rejected', 's', 0.0, 1e6),
    ParamSpec('force_arrow_scale', 0.02, 'length of the force target arrow per newton', 'm/N',
              0.0, 10.0),
)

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

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> KinematicsConfig:
        """Build from ROS parameter values; raises ``ValueError`` naming the parameter."""
        v = check_values(PARAMETERS, values)
        arm = arm_params_from_values(values)
        return cls(arm=arm, joint_names=(v['joint_names'][0], v['joint_names'][1]),
                   branch=v['branch'], unreachable=v['unreachable'],
                   marker_rate=v['marker_rate'], target_timeout=v['target_timeout'],
                   max_target_lead=v['max_target_lead'],
                   force_arrow_scale=v['force_arrow_scale'])


@dataclass(frozen=True)
class _JointSample:
    q: tuple[float, float]
    qd: tuple[float, float] | None  # None: the joint state had no velocities


def _all_finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def equivalent_within_limits(angle: float, reference: float, lower: float,
                             upper: float) -> float | None:
    """The angle ``angle + 2 pi k`` closest to ``reference`` inside [lower, upper], or None.

    Rotations by 2 pi are the same arm configuration; choosing the representative nearest the
    current joint angle makes the controller take the short way (no full turn) and respects the
    joint limits (which are on the unwrapped angle).

    Example:
        >>> round(equivalent_within_limits(-3.0, 3.0, -6.3, 6.3), 6)
        3.283185

    """
    base = angle + TWO_PI * round((reference - angle) / TWO_PI)
    candidates = [base + TWO_PI * k for k in (0, -1, 1, -2, 2)]
    inside = [c for c in candidates
              if lower - LIMIT_TOLERANCE <= c <= upper + LIMIT_TOLERANCE]
    if not inside:
        return None
    best = min(inside, key=lambda c: abs(c - reference))
    return min(max(best, lower), upper)


class KinematicsNode(Node):
    """Forward kinematics publisher, IK server and marker publisher (see module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('kinematics', **kwargs)
        self._binding = ParameterBinding(self, ALL_PARAMETERS, KinematicsConfig.from_values,
                                         self._on_config)
        config = self._binding.config
        self._schedule: TargetSchedule[PoseStamped] = TargetSchedule(
            seconds_to_ns(config.target_timeout), seconds_to_ns(config.max_target_lead))
        self._now_ns: int | None = None
        self._joint_states_processed = 0
        self._ik_solved = 0
        self._ik_clamped = 0
        self._ik_unsolved: collections.Counter[str] = collections.Counter()
        self._internal_errors = 0
        self._internal_errors_reported = 0
        self._clock_jumps = 0
        # Latest force target for display: (fx, fy, effective stamp ns or None = next state).
        self._force: tuple[float, float, int | None] | None = None
        self._last_markers_wall: float | None = None

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._pose_pub = self.create_publisher(PoseStamped, '~/end_effector_pose', reliable)
        self._twist_pub = self.create_publisher(TwistStamped, '~/end_effector_twist', reliable)
        self._ik_pub = self.create_publisher(JointState, '~/ik_solution', reliable)
        self._marker_pub = self.create_publisher(MarkerArray, '~/markers', reliable)
        self.diagnostics = NodeDiagnostics(self, self._status)
        self.create_subscription(JointState, 'joint_states', self._on_joint_state, reliable)
        # Requests may come in bursts (a bag replay publishes them all before un-pausing).
        self.create_subscription(PoseStamped, '~/ik_request', self._on_ik_request,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(WrenchStamped, 'torque_controller/target_wrench',
                                 self._on_wrench, reliable)

    # ------------------------------------------------------------------ parameters

    @property
    def config(self) -> KinematicsConfig:
        return self._binding.config

    def _on_config(self, config: KinematicsConfig) -> None:
        self._schedule.target_timeout_ns = seconds_to_ns(config.target_timeout)
        self._schedule.max_lead_ns = seconds_to_ns(config.max_target_lead)

    # ------------------------------------------------------------------ diagnostics

    def _status(self) -> dict[str, Any]:
        status: dict[str, Any] = {
            'now': 'none' if self._now_ns is None else f'{self._now_ns / 1e9:.3f}',
            'joint_states_processed': self._joint_states_processed,
            'ik_solved': self._ik_solved,
            'ik_clamped': self._ik_clamped,
            'ik_unsolved': sum(self._ik_unsolved.values()),
            'ik_pending': len(self._schedule),
            'clock_jumps_back': self._clock_jumps,
            'internal_errors': self._internal_errors,
        }
        for reason, count in sorted(self._ik_unsolved.items()):
            status[f'ik_unsolved[{reason}]'] = count
        new_errors = self._internal_errors - self._internal_errors_reported
        self._internal_errors_reported = self._internal_errors
        if new_errors:  # ERROR for the period in which it happened
            status['__level__'] = (DiagnosticStatus.ERROR,
                                   f'{new_errors} non-finite output(s) suppressed')
        elif self._now_ns is None:
            status['__level__'] = (DiagnosticStatus.WARN, 'no joint state received yet')
        return status

    @property
    def pending_requests(self) -> int:
        """IK requests accepted and waiting for their joint state."""
        return len(self._schedule)

    @property
    def ik_unsolved(self) -> collections.Counter[str]:
        """Valid IK requests answered empty, by reason.

        Reasons: beyond_reach, inside_inner, at_origin (see IKReason), joint_limits,
        clock_jumped_back. Invalid requests are counted as rejections in ``diagnostics``.
        """
        return self._ik_unsolved

    # ------------------------------------------------------------------ joint states

    def _parse_joint_state(self, msg: JointState) -> _JointSample | str:
        names = list(msg.name)
        expected = self.config.joint_names
        if len(set(names)) != len(names):
            return f'duplicate joint names {names}'
        if sorted(names) != sorted(expected):
            return f'joint names {names} do not match joint_names {list(expected)}'
        if len(msg.position) != len(names):
            return f'{len(msg.position)} positions for {len(names)} joint names'
        if len(msg.velocity) not in (0, len(names)):
            return f'{len(msg.velocity)} velocities for {len(names)} joint names'
        if len(msg.effort) not in (0, len(names)):
            return f'{len(msg.effort)} efforts for {len(names)} joint names'
        if not (_all_finite(msg.position) and _all_finite(msg.velocity)
                and _all_finite(msg.effort)):
            return 'non-finite position, velocity or effort'
        order = [names.index(n) for n in expected]
        q = (float(msg.position[order[0]]), float(msg.position[order[1]]))
        qd = None
        if len(msg.velocity):
            qd = (float(msg.velocity[order[0]]), float(msg.velocity[order[1]]))
        return _JointSample(q, qd)

    def _on_joint_state(self, msg: JointState) -> None:
        sample = self._parse_joint_state(msg)
        if isinstance(sample, str):
            self.diagnostics.reject('joint_states', sample)
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if self._now_ns is not None and stamp_ns < self._now_ns:
            self._clock_jumped_back(stamp_ns)
        self._now_ns = stamp_ns
        self._joint_states_processed += 1
        self._publish_forward_kinematics(msg.header, sample)
        self._serve_due_requests(sample)
        self._maybe_publish_markers(msg.header, sample)

    def _clock_jumped_back(self, stamp_ns: int) -> None:
        self._clock_jumps += 1
        dropped = self._schedule.clear()
        self.get_logger().warning(
            f'joint state stamp {stamp_ns / 1e9:.6f} s is before the previous one '
            f'({self._now_ns / 1e9:.6f} s): clock reset; answering {len(dropped)} pending IK '
            'request(s) empty')
        self._schedule.restart_time()
        self._force = None
        for request in dropped:
            self._answer_unsolved(request, 'clock_jumped_back', 'the clock jumped back')

    def _publish_forward_kinematics(self, header: Header, sample: _JointSample) -> None:
        p = self.config.arm
        x, y = (float(v) for v in kin.forward_kinematics(p, sample.q))
        yaw = float(kin.end_effector_yaw(sample.q))
        pose = PoseStamped()
        pose.header.stamp = header.stamp
        pose.header.frame_id = FRAME
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, 0.0
        pose.pose.orientation.z = math.sin(yaw / 2.0)
        pose.pose.orientation.w = math.cos(yaw / 2.0)
        if not _all_finite((x, y, yaw)):
            self._internal_error(f'non-finite end-effector pose for q = {sample.q}')
            return
        self._pose_pub.publish(pose)
        if sample.qd is None:
            return
        vx, vy = (float(v) for v in kin.end_effector_velocity(p, sample.q, sample.qd))
        wz = sample.qd[0] + sample.qd[1]
        if not _all_finite((vx, vy, wz)):
            self._internal_error(f'non-finite end-effector twist for q = {sample.q}, '
                                 f'qd = {sample.qd}')
            return
        twist = TwistStamped()
        twist.header.stamp = header.stamp
        twist.header.frame_id = FRAME
        twist.twist.linear.x, twist.twist.linear.y = vx, vy
        twist.twist.angular.z = wz
        self._twist_pub.publish(twist)

    def _internal_error(self, text: str) -> None:
        self._internal_errors += 1
        self.get_logger().error(f'{text}: not published', throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ IK

    def _check_request(self, msg: PoseStamped) -> str | None:
        frame = msg.header.frame_id
        if frame not in ('', FRAME):
            return f"frame_id '{frame}' is not '{FRAME}' (or empty)"
        p, o = msg.pose.position, msg.pose.orientation
        if not _all_finite((p.x, p.y, p.z, o.x, o.y, o.z, o.w)):
            return f'non-finite pose (position {p.x}, {p.y}, {p.z})'
        return None

    def _on_ik_request(self, msg: PoseStamped) -> None:
        reason = self._check_request(msg)
        if reason is None:
            reason = self._schedule.offer(stamp_to_ns(msg.header.stamp), msg, self._now_ns)
        if reason is not None:
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(msg.header, None)

    def _serve_due_requests(self, sample: _JointSample) -> None:
        for request in self._schedule.due(self._now_ns):
            self._answer(request, sample)
        for _stamp, request, reason in self._schedule.take_expired():
            # Queued before the first joint state and stale by then: rejected like on arrival.
            self.diagnostics.reject('ik_request', reason)
            self._publish_answer(request.header, None)

    def _answer(self, request: PoseStamped, sample: _JointSample) -> None:
        x, y = request.pose.position.x, request.pose.position.y
        solution, reason, text = self.solve(x, y, sample.q)
        if solution is None:
            self._answer_unsolved(request, reason, text)
            return
        self._ik_solved += 1
        self._publish_answer(request.header, solution)

    def _answer_unsolved(self, request: PoseStamped, reason: str, text: str) -> None:
        self._ik_unsolved[reason] += 1
        p = request.pose.position
        self.get_logger().warning(
            f'IK request ({p.x:.4f}, {p.y:.4f}) not solved ({reason}): {text}',
            throttle_duration_sec=1.0)
        self._publish_answer(request.header, None)

    def solve(self, x: float, y: float, q_now: tuple[float, float]
              ) -> tuple[tuple[float, float] | None, str, str]:
        """IK for the target (x, y) at the current joint angles ``q_now`` with this config.

        Returns (solution or None, reason key, human text). The branch follows ``branch``; for
        ``nearest`` the branch closer to ``q_now`` is tried first and the other one if the first
        is outside the joint limits.
        """
        config = self.config
        p = config.arm
        result = kin.inverse_kinematics(p, x, y)
        if not result.reachable and config.unreachable == 'clamp' and \
                int(result.reason) != int(kin.IKReason.NON_FINITE):
            xc, yc = (float(v) for v in kin.clamp_to_workspace(p, x, y))
            self._ik_clamped += 1
            self.get_logger().info(
                f'IK target ({x:.4f}, {y:.4f}) out of reach ({result.message}); clamped to the '
                f'workspace boundary ({xc:.4f}, {yc:.4f})', throttle_duration_sec=1.0)
            result = kin.inverse_kinematics(p, xc, yc)
        if not result.reachable:
            return None, kin.IKReason(int(result.reason)).name.lower(), result.message
        branches = [tuple(float(v) for v in result.elbow_up),
                    tuple(float(v) for v in result.elbow_down)]
        if config.branch == 'nearest':
            first = tuple(float(v) for v in kin.select_branch(result, 'nearest', q_now))
            branches.sort(key=lambda b: b != first)
        else:
            branches = [tuple(float(v) for v in kin.select_branch(result, config.branch))]
        lower = (p.q1_min, p.q2_min)
        upper = (p.q1_max, p.q2_max)
        for branch in branches:
            angles = [equivalent_within_limits(branch[i], q_now[i], lower[i], upper[i])
                      for i in range(2)]
            if angles[0] is not None and angles[1] is not None:
                return (angles[0], angles[1]), 'ok', ''
        return None, 'joint_limits', (
            f'no {config.branch} solution inside the joint limits q1 in [{lower[0]:.4f}, '
            f'{upper[0]:.4f}], q2 in [{lower[1]:.4f}, {upper[1]:.4f}] (branches {branches})')

    def _publish_answer(self, header: Header, solution: tuple[float, float] | None) -> None:
        answer = JointState()
        answer.header = header
        answer.name = list(self.config.joint_names)
        if solution is not None:
            if not _all_finite(solution):
                self._internal_error(f'non-finite IK solution {solution}')
                solution = None
            else:
                answer.position = [solution[0], solution[1]]
        self._ik_pub.publish(answer)

    # ------------------------------------------------------------------ force target, markers

    def _on_wrench(self, msg: WrenchStamped) -> None:
        frame = msg.header.frame_id
        if frame not in ('', FRAME):
            self.diagnostics.reject('torque_controller/target_wrench',
                                    f"frame_id '{frame}' is not '{FRAME}' (or empty)")
            return
        f, t = msg.wrench.force, msg.wrench.torque
        if not _all_finite((f.x, f.y, f.z, t.x, t.y, t.z)):
            self.diagnostics.reject('torque_controller/target_wrench', 'non-finite wrench')
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        effective = stamp_ns if stamp_ns > 0 else self._now_ns
        self._force = (float(f.x), float(f.y), effective)

    def _maybe_publish_markers(self, header: Header, sample: _JointSample) -> None:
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

    def _current_force(self) -> tuple[float, float] | None:
        if self._force is None:
            return None
        fx, fy, effective = self._force
        if effective is None:  # arrived before any joint state: effective now
            effective = self._now_ns
            self._force = (fx, fy, effective)
        if self._now_ns - effective > seconds_to_ns(self.config.target_timeout):
            return None
        return fx, fy

    def build_markers(self, header: Header, q: tuple[float, float]) -> MarkerArray | None:
        """The arm drawn at joint angles ``q`` (None if any coordinate is not finite)."""
        config = self.config
        elbow = tuple(float(v) for v in kin.elbow_position(config.arm, q))
        tip = tuple(float(v) for v in kin.forward_kinematics(config.arm, q))
        force = self._current_force()
        arrow_end = None
        if force is not None and config.force_arrow_scale > 0.0 and any(force):
            arrow_end = (tip[0] + config.force_arrow_scale * force[0],
                         tip[1] + config.force_arrow_scale * force[1])
        numbers = elbow + tip + (arrow_end or ())
        if not _all_finite(numbers):
            return None

        def marker(marker_id: int, kind: int, color: tuple[float, float, float]) -> Marker:
            m = Marker()
            m.header.stamp = header.stamp
            m.header.frame_id = FRAME
            m.ns = 'arm2r'
            m.id = marker_id
            m.type = kind
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0)
            return m

        def point(xy: tuple[float, float]) -> Point:
            return Point(x=xy[0], y=xy[1], z=0.0)

        base = (0.0, 0.0)
        links = marker(0, Marker.LINE_STRIP, (0.6, 0.6, 0.65))
        links.scale.x = 0.04  # line width, m
        links.points = [point(base), point(elbow), point(tip)]
        joints = marker(1, Marker.SPHERE_LIST, (0.2, 0.3, 0.8))
        joints.scale.x = joints.scale.y = joints.scale.z = 0.08
        joints.points = [point(base), point(elbow)]
        effector = marker(2, Marker.SPHERE, (1.0, 0.5, 0.0))
        effector.scale.x = effector.scale.y = effector.scale.z = 0.06
        effector.pose.position = point(tip)
        arrow = marker(3, Marker.ARROW, (0.9, 0.1, 0.1))
        if arrow_end is None:
            arrow.action = Marker.DELETE
        else:
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.02, 0.04, 0.06  # shaft, head
            arrow.points = [point(tip), point(arrow_end)]
        return MarkerArray(markers=[links, joints, effector, arrow])


DESCRIPTION = ('Publishes the end-effector pose and twist of the planar 2R arm from '
               'joint_states, answers IK requests on ~/ik_request with ~/ik_solution, and draws '
               'the arm on ~/markers.')


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``kinematics_node``: ``--help`` lists the parameters."""
    _options, ros_argv = parse_cli('kinematics_node', DESCRIPTION, argv, ALL_PARAMETERS)
    return run_node(KinematicsNode, ros_argv)


if __name__ == '__main__':
    sys.exit(main())
