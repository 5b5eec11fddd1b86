"""The kinematics node through its topics: FK pose/twist, IK answers, scheduling, rejections,
parameters, markers, and the executable's --help / start-up errors.

Expected values are closed-form expressions written here with the math module (the default arm:
l1 = 1.0 m, l2 = 0.8 m), never computed with arm2r.kinematics.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from helpers import fk_by_hand
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from arm2r.ros.kinematics_node import KinematicsNode
from arm2r.ros.common import make_executor, ns_to_stamp, stamp_to_ns

L1, L2 = 1.0, 0.8
NS = 1_000_000_000
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_namespaces = itertools.count()


def fk(q1: float, q2: float) -> tuple[float, float]:
    return fk_by_hand(L1, L2, (q1, q2))


def elbow(q1: float) -> tuple[float, float]:
    return L1 * math.cos(q1), L1 * math.sin(q1)


def ik_closed_form(x: float, y: float) -> dict[str, tuple[float, float]]:
    """Both branches by the law of cosines (q2 >= 0 is 'down', q2 <= 0 is 'up')."""
    c2 = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
    out = {}
    for name, q2 in (('down', math.acos(c2)), ('up', -math.acos(c2))):
        q1 = math.atan2(y, x) - math.atan2(L2 * math.sin(q2), L1 + L2 * math.cos(q2))
        out[name] = (q1, q2)
    return out


class Probe(Node):
    """The test's end of every topic of one kinematics node."""

    def __init__(self, context, namespace: str) -> None:
        super().__init__('probe', context=context, namespace=namespace)
        self.poses: list[PoseStamped] = []
        self.twists: list[TwistStamped] = []
        self.answers: list[JointState] = []
        self.markers: list[MarkerArray] = []
        self.state_pub = self.create_publisher(JointState, 'joint_states', RELIABLE)
        self.request_pub = self.create_publisher(PoseStamped, 'kinematics/ik_request', RELIABLE)
        self.wrench_pub = self.create_publisher(WrenchStamped, 'torque_controller/target_wrench',
                                                RELIABLE)
        self.create_subscription(PoseStamped, 'kinematics/end_effector_pose',
                                 self.poses.append, RELIABLE)
        self.create_subscription(TwistStamped, 'kinematics/end_effector_twist',
                                 self.twists.append, RELIABLE)
        self.create_subscription(JointState, 'kinematics/ik_solution', self.answers.append,
                                 RELIABLE)
        self.create_subscription(MarkerArray, 'kinematics/markers', self.markers.append,
                                 RELIABLE)

    def state(self, q, qd=(0.0, 0.0), stamp_ns: int = 0, names=('joint1', 'joint2')) -> None:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.name = list(names)
        msg.position = [float(v) for v in q]
        msg.velocity = [float(v) for v in qd]
        self.state_pub.publish(msg)

    def request(self, x, y, stamp_ns: int = 0, frame: str = 'base_link') -> None:
        msg = PoseStamped()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.header.frame_id = frame
        msg.pose.position.x = float(x)
        msg.pose.position.y = float(y)
        msg.pose.position.z = 0.7  # ignored by design
        msg.pose.orientation.w = 1.0
        self.request_pub.publish(msg)


@pytest.fixture(params=['single', 'events'])
def executor(request, ros_context):
    """Each test on both executors arm2r ships (arm2r.ros.common.make_executor); nodes added
    are destroyed after."""
    ex = make_executor(ros_context, request.param)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


@pytest.fixture
def rig(executor, ros_context):
    """make(**params) -> (node, probe), both spinning in ``executor``, topics matched."""

    def make(**params):
        namespace = f'/kin_test_{os.getpid()}_{next(_namespaces)}'
        node = KinematicsNode(context=ros_context, namespace=namespace, parameter_overrides=[
            Parameter('use_sim_time', value=True),
            *(Parameter(k, value=v) for k, v in params.items())])
        probe = Probe(ros_context, namespace)
        executor.add_node(node)
        executor.add_node(probe)
        matched = spin_until(executor, lambda: all(
            pub.get_subscription_count() > 0
            for pub in (probe.state_pub, probe.request_pub, probe.wrench_pub)) and all(
            sub.get_publisher_count() > 0 for sub in probe.subscriptions), timeout=10.0)
        assert matched, 'probe and node did not match'
        return node, probe

    return make


def _spin_for(executor, predicate, timeout=5.0):
    assert spin_until(executor, predicate, timeout), 'timed out waiting for the node'


def send_state(executor, probe, q, stamp_ns, qd=(0.0, 0.0)) -> None:
    """Publish a joint state and wait until the node has published its pose."""
    count = len(probe.poses)
    probe.state(q, qd, stamp_ns=stamp_ns)
    _spin_for(executor, lambda: len(probe.poses) > count)


def send_request(executor, node, probe, x, y, stamp_ns=0, frame='base_link') -> None:
    """Publish an IK request and wait until the node has queued it."""
    count = node.pending_requests
    probe.request(x, y, stamp_ns=stamp_ns, frame=frame)
    _spin_for(executor, lambda: node.pending_requests > count)


# ----------------------------------------------------------------------------- forward kinematics

def test_pose_and_twist_are_the_closed_form_with_copied_stamps(rig, executor):
    node, probe = rig()
    q1, q2, qd1, qd2 = 0.3, 0.9, 0.5, -0.2
    # names in the other order: the node reorders them
    probe.state((q2, q1), (qd2, qd1), stamp_ns=12 * NS + 500, names=('joint2', 'joint1'))
    _spin_for(executor, lambda: probe.poses and probe.twists)
    pose, twist = probe.poses[0], probe.twists[0]
    assert stamp_to_ns(pose.header.stamp) == stamp_to_ns(twist.header.stamp) == 12 * NS + 500
    assert pose.header.frame_id == twist.header.frame_id == 'base_link'
    x, y = fk(q1, q2)
    assert (pose.pose.position.x, pose.pose.position.y) == pytest.approx((x, y), abs=1e-12)
    assert pose.pose.position.z == 0.0
    o = pose.pose.orientation
    assert (o.x, o.y, o.z, o.w) == pytest.approx(
        (0.0, 0.0, math.sin((q1 + q2) / 2), math.cos((q1 + q2) / 2)), abs=1e-12)
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
    vx = -L1 * s1 * qd1 - L2 * s12 * (qd1 + qd2)
    vy = L1 * c1 * qd1 + L2 * c12 * (qd1 + qd2)
    lin, ang = twist.twist.linear, twist.twist.angular
    assert (lin.x, lin.y, lin.z) == pytest.approx((vx, vy, 0.0), abs=1e-12)
    assert (ang.x, ang.y, ang.z) == pytest.approx((0.0, 0.0, qd1 + qd2), abs=1e-12)


def test_state_without_velocities_gives_pose_only(rig, executor):
    node, probe = rig()
    msg = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0])
    probe.state_pub.publish(msg)
    # a full one afterwards, to know the first was handled
    send_state(executor, probe, (0.1, 0.2), NS)
    _spin_for(executor, lambda: len(probe.poses) == 2 and probe.twists)
    assert (probe.poses[0].pose.position.x, probe.poses[0].pose.position.y) == pytest.approx(
        (L1 + L2, 0.0))
    assert len(probe.twists) == 1 and stamp_to_ns(probe.twists[0].header.stamp) == NS
    assert node.diagnostics.rejected_total == 0


def test_overflowing_twist_is_not_published(rig, executor):
    """Finite but huge velocities overflow J qd to inf: the pose goes out, the twist does not."""
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), NS, qd=(1e308, 1e308))
    send_state(executor, probe, (0.3, 0.9), 2 * NS, qd=(0.1, 0.0))
    _spin_for(executor, lambda: probe.twists)
    assert len(probe.poses) == 2
    assert [stamp_to_ns(t.header.stamp) for t in probe.twists] == [2 * NS]
    status = node._status()
    assert status['internal_errors'] == 1 and status['__level__'][0] == DiagnosticStatus.ERROR


# ----------------------------------------------------------------------------- inverse kinematics

TARGET = (1.2, 0.6)


@pytest.mark.parametrize('branch', ['up', 'down'])
def test_ik_branches_reach_the_target_with_the_header_copied(rig, executor, branch):
    node, probe = rig(branch=branch)
    send_state(executor, probe, (0.3, 0.9), NS)
    # stamp 0: solved at the next joint state
    send_request(executor, node, probe, *TARGET, stamp_ns=0, frame='base_link')
    assert probe.answers == []
    send_state(executor, probe, (0.3, 0.9), NS + 10_000_000)
    _spin_for(executor, lambda: probe.answers)
    answer = probe.answers[0]
    assert answer.header.frame_id == 'base_link' and stamp_to_ns(answer.header.stamp) == 0
    assert list(answer.name) == ['joint1', 'joint2']
    assert len(answer.velocity) == 0 and len(answer.effort) == 0
    q1, q2 = answer.position
    assert fk(q1, q2) == pytest.approx(TARGET, abs=1e-9)
    assert (q2 < 0) if branch == 'up' else (q2 > 0)
    assert (q1, q2) == pytest.approx(ik_closed_form(*TARGET)[branch], abs=1e-9)


@pytest.mark.parametrize('near', ['up', 'down'])
def test_ik_nearest_follows_the_current_joint_state(rig, executor, near):
    node, probe = rig(branch='nearest')
    expected = ik_closed_form(*TARGET)[near]
    current = (expected[0] + 0.05, expected[1] - 0.05)
    send_state(executor, probe, current, NS)
    send_request(executor, node, probe, *TARGET)
    send_state(executor, probe, current, 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    assert tuple(probe.answers[0].position) == pytest.approx(expected, abs=1e-9)


def test_ik_answer_takes_the_short_way_round(rig, executor):
    """q1 = -2.9 is answered as -2.9 + 2 pi when the arm is at q1 = 3.0 (same pose)."""
    node, probe = rig(branch='nearest')
    target = fk(-2.9, 0.5)
    send_state(executor, probe, (3.0, 0.5), NS)
    send_request(executor, node, probe, *target)
    send_state(executor, probe, (3.0, 0.5), 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    q1, q2 = probe.answers[0].position
    assert (q1, q2) == pytest.approx((-2.9 + 2 * math.pi, 0.5), abs=1e-9)
    assert fk(q1, q2) == pytest.approx(target, abs=1e-9)


def test_ik_respects_joint_limits(rig, executor):
    """With q2 >= 0 only, 'up' (q2 < 0) is unsolvable and 'nearest' falls back to 'down'."""
    node, probe = rig(branch='up', q2_min=0.0)
    send_state(executor, probe, (0.3, 0.9), NS)
    send_request(executor, node, probe, *TARGET, stamp_ns=NS)
    send_state(executor, probe, (0.3, 0.9), NS + 1)
    _spin_for(executor, lambda: probe.answers)
    assert len(probe.answers[0].position) == 0
    assert node.ik_unsolved['joint_limits'] == 1
    assert node.set_parameters([Parameter('branch', value='nearest')])[0].successful
    down = ik_closed_form(*TARGET)['down']
    up = ik_closed_form(*TARGET)['up']
    send_request(executor, node, probe, *TARGET)
    # nearer to 'up', but 'up' is not allowed
    send_state(executor, probe, (up[0], 0.0), 2 * NS)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    assert tuple(probe.answers[1].position) == pytest.approx(down, abs=1e-9)


def test_stamped_request_waits_for_its_joint_state(rig, executor):
    node, probe = rig(branch='nearest')
    send_state(executor, probe, (0.3, 0.9), NS)
    send_request(executor, node, probe, *TARGET, stamp_ns=3 * NS)
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: len(probe.poses) == 2)
    executor.spin_once(timeout_sec=0.05)
    assert probe.answers == []  # not due yet
    # the joint state at the request's time decides 'nearest': here it is near 'up'
    up = ik_closed_form(*TARGET)['up']
    send_state(executor, probe, up, 3 * NS)
    _spin_for(executor, lambda: probe.answers)
    assert stamp_to_ns(probe.answers[0].header.stamp) == 3 * NS
    assert tuple(probe.answers[0].position) == pytest.approx(up, abs=1e-9)


@pytest.mark.parametrize(('target', 'reason'), [
    ((2.5, 0.0), 'beyond_reach'), ((0.1, 0.05), 'inside_inner'), ((0.0, 0.0), 'at_origin')])
def test_unreachable_request_gets_an_empty_answer(rig, executor, target, reason):
    node, probe = rig(unreachable='reject')
    send_state(executor, probe, (0.3, 0.9), NS)
    send_request(executor, node, probe, *target, stamp_ns=NS + 5, frame='')
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    answer = probe.answers[0]
    assert len(answer.position) == 0 and list(answer.name) == ['joint1', 'joint2']
    assert stamp_to_ns(answer.header.stamp) == NS + 5 and answer.header.frame_id == ''
    assert node.ik_unsolved == {reason: 1}
    assert node.diagnostics.rejected_total == 0  # a valid request, just not solvable


def test_base_of_an_equal_link_arm_is_answered_with_the_current_q1(rig, executor):
    node, probe = rig(l2=L1)  # no hole: the base is reached folded, with any q1
    send_state(executor, probe, (0.3, 2.9), NS)
    send_request(executor, node, probe, 0.0, 0.0)
    send_state(executor, probe, (0.3, 2.9), 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    assert tuple(probe.answers[0].position) == pytest.approx((0.3, math.pi), abs=1e-12)
    assert sum(node.ik_unsolved.values()) == 0


@pytest.mark.parametrize(('target', 'boundary'), [
    ((3.0, 4.0), (1.8 * 0.6, 1.8 * 0.8)),  # beyond reach: onto the outer circle
    ((0.0, -0.1), (0.0, -0.2)),  # inside the hole: onto the inner circle |l1 - l2| = 0.2
])
def test_clamp_answers_the_boundary_point(rig, executor, target, boundary):
    node, probe = rig(unreachable='clamp')
    send_state(executor, probe, (0.3, 0.9), NS)
    send_request(executor, node, probe, *target)
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    q1, q2 = probe.answers[0].position
    assert fk(q1, q2) == pytest.approx(boundary, abs=1e-9)
    assert sum(node.ik_unsolved.values()) == 0


def test_request_before_any_joint_state_is_answered_at_the_first(rig, executor):
    node, probe = rig()
    probe.request(*TARGET, stamp_ns=5 * NS)  # no "now" yet: queued
    probe.request(*TARGET, stamp_ns=1)  # stale once the first state (5 s) arrives
    _spin_for(executor, lambda: node.pending_requests == 2)
    send_state(executor, probe, (0.3, 0.9), 5 * NS)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    by_stamp = {stamp_to_ns(a.header.stamp): a for a in probe.answers}
    assert len(by_stamp[5 * NS].position) == 2 and len(by_stamp[1].position) == 0
    assert any('stale stamp' in k for k in node.diagnostics.rejections)


def test_clock_jump_back_answers_pending_requests_empty(rig, executor):
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), 10 * NS)
    send_request(executor, node, probe, *TARGET, stamp_ns=20 * NS)
    send_state(executor, probe, (0.3, 0.9), NS)  # a restarted simulator
    _spin_for(executor, lambda: probe.answers)
    assert len(probe.answers[0].position) == 0
    assert node.ik_unsolved['clock_jumped_back'] == 1
    # and it keeps working on the new timeline
    send_request(executor, node, probe, *TARGET)
    send_state(executor, probe, (0.3, 0.9), NS + 10)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    assert fk(*probe.answers[1].position) == pytest.approx(TARGET, abs=1e-9)


def test_a_request_into_a_full_queue_evicts_the_farthest_which_is_answered_at_once(
        rig, executor):
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), NS)
    for batch in range(20):  # 1000 far-future requests fill the queue, in batches under depth
        for k in range(50):
            probe.request(*TARGET, stamp_ns=(100 + 50 * batch + k) * NS)
        _spin_for(executor, lambda n=50 * (batch + 1): node.pending_requests == n)
    probe.request(*TARGET)  # now: not blocked by them
    _spin_for(executor, lambda: probe.answers)
    assert [stamp_to_ns(a.header.stamp) for a in probe.answers] == [1099 * NS]
    assert len(probe.answers[0].position) == 0 and node.pending_requests == 1000
    assert 'evicted from the full pending queue' in ' '.join(node.diagnostics.last_reason.values())
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    assert fk(*probe.answers[1].position) == pytest.approx(TARGET, abs=1e-9)


# ----------------------------------------------------------------------------- bad inputs

def test_bad_requests_are_rejected_answered_empty_and_counted(rig, executor):
    node, probe = rig(target_timeout=0.5, max_target_lead=10.0)
    send_state(executor, probe, (0.3, 0.9), 100 * NS)
    _spin_for(executor, lambda: probe.poses)
    probe.request(math.nan, 0.5, stamp_ns=100 * NS + 1)
    probe.request(1.0, math.inf, stamp_ns=100 * NS + 2)
    probe.request(1.0, 0.5, stamp_ns=100 * NS + 3, frame='world')
    probe.request(1.0, 0.5, stamp_ns=99 * NS)  # 1 s old > target_timeout
    probe.request(1.0, 0.5, stamp_ns=111 * NS)  # 11 s ahead > max_target_lead
    nan_orientation = PoseStamped()
    nan_orientation.header.stamp = ns_to_stamp(100 * NS + 4)
    nan_orientation.pose.position.x = 1.0
    nan_orientation.pose.orientation.w = math.nan
    probe.request_pub.publish(nan_orientation)
    _spin_for(executor, lambda: len(probe.answers) == 6)
    assert all(len(a.position) == 0 for a in probe.answers)
    assert sorted(stamp_to_ns(a.header.stamp) for a in probe.answers) == [
        99 * NS, 100 * NS + 1, 100 * NS + 2, 100 * NS + 3, 100 * NS + 4, 111 * NS]
    reasons = ' | '.join(node.diagnostics.last_reason.values())
    assert node.diagnostics.rejected_total == 6
    for text in ('non-finite pose', "frame_id 'world'", 'stale stamp', 'future stamp'):
        assert text in reasons
    assert node.pending_requests == 0
    # bytes that are no PoseStamped (a raw publisher): rejected, and no answer (no stamp to
    # answer with)
    probe.request_pub.publish(b'\x00\x01\x00\x00\x01\x00\x00\x00\x02\x00\x00\x00\xff')
    _spin_for(executor, lambda: node.diagnostics.rejected_total == 7)
    assert 'malformed message' in node.diagnostics.last_reason['ik_request: malformed message']
    # state intact: a good request is still solved
    send_request(executor, node, probe, *TARGET)
    send_state(executor, probe, (0.3, 0.9), 100 * NS + 10_000_000)
    _spin_for(executor, lambda: len(probe.answers) == 7)
    assert fk(*probe.answers[6].position) == pytest.approx(TARGET, abs=1e-9)


@pytest.mark.parametrize(('message', 'reason'), [
    (JointState(name=['joint1', 'jointX'], position=[0.1, 0.2]), 'do not match'),
    (JointState(name=['joint1', 'joint1'], position=[0.1, 0.2]), 'duplicate joint names'),
    (JointState(name=['joint1'], position=[0.1]), 'do not match'),
    (JointState(name=['joint1', 'joint2'], position=[0.1]), '1 positions for 2'),
    (JointState(name=['joint1', 'joint2'], position=[0.1, 0.2], velocity=[1.0]),
     '1 velocities for 2'),
    (JointState(name=['joint1', 'joint2'], position=[0.1, math.nan]), 'non-finite'),
    (JointState(name=['joint1', 'joint2'], position=[0.1, 0.2], velocity=[math.inf, 0.0]),
     'non-finite'),
    # CDR bytes that are no JointState (a raw publisher)
    (b'\x00\x01\x00\x00\x02\x00\x00\x00\xff', 'malformed message'),
])
def test_bad_joint_states_are_rejected_and_change_nothing(rig, executor, message, reason):
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), NS)
    _spin_for(executor, lambda: probe.poses)
    send_request(executor, node, probe, *TARGET)
    if isinstance(message, JointState):
        message.header.stamp = ns_to_stamp(2 * NS)
    probe.state_pub.publish(message)
    _spin_for(executor, lambda: node.diagnostics.rejected_total == 1)
    assert reason in next(iter(node.diagnostics.last_reason.values()))
    assert len(probe.poses) == 1 and probe.answers == []  # nothing computed from it
    assert node.pending_requests == 1  # the pending request is still waiting
    send_state(executor, probe, (0.3, 0.9), 3 * NS)
    _spin_for(executor, lambda: probe.answers and len(probe.poses) == 2)
    assert (probe.poses[1].pose.position.x, probe.poses[1].pose.position.y) == pytest.approx(
        fk(0.3, 0.9), abs=1e-12)
    assert fk(*probe.answers[0].position) == pytest.approx(TARGET, abs=1e-9)


def _status_of(node, received):
    name = node.get_fully_qualified_name()
    return [s for a in received for s in a.status if s.name == name]


def test_huge_inputs_are_rejected_by_size_and_never_echoed(rig, executor):
    """A 10 MB frame_id (request and wrench) and a 10^5-element joint state: rejected, the
    answer, /diagnostics and the log carry at most ~1 kB."""
    from rcl_interfaces.msg import Log
    from rclpy.serialization import serialize_message

    node, probe = rig()
    diagnostics, logs = [], []
    probe.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, RELIABLE)
    probe.create_subscription(Log, '/rosout', logs.append, RELIABLE)
    send_state(executor, probe, (0.3, 0.9), NS)
    big = 'x' * 10_000_000
    probe.request(*TARGET, frame=big)
    wrench = WrenchStamped()
    wrench.header.frame_id = big
    probe.wrench_pub.publish(wrench)
    n = 100_000
    probe.state_pub.publish(JointState(name=['joint1'] * n, position=[0.0] * n))
    _spin_for(executor, lambda: probe.answers and node.diagnostics.rejected_total == 3)
    answer = probe.answers[0]
    assert len(answer.position) == 0 and answer.header.frame_id == ''
    assert len(serialize_message(answer)) < 1024
    reasons = node.diagnostics.last_reason
    assert sum('too many entries: 100000 names' in r for r in reasons.values()) == 1
    assert sum("frame_id 'xxxx" in r and '(10000000 chars)' in r
               for r in reasons.values()) == 2, reasons
    _spin_for(executor, lambda: (node.diagnostics.publish() or True) and
              _status_of(node, diagnostics) and
              any(log.name.endswith('kinematics') for log in logs))
    assert len(serialize_message(_status_of(node, diagnostics)[-1])) < 2048
    mine = [log for log in logs if log.name.endswith('kinematics')]
    assert mine and all(len(log.msg) < 1024 for log in mine)
    # nothing changed: the next state and request are served
    send_request(executor, node, probe, *TARGET)
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    assert fk(*probe.answers[1].position) == pytest.approx(TARGET, abs=1e-9)


def test_a_second_joint_states_publisher_is_an_error_naming_both(rig, executor, ros_context):
    node, probe = rig()
    received = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', received.append, RELIABLE)
    send_state(executor, probe, (0.3, 0.9), 10 * NS)
    send_request(executor, node, probe, *TARGET, stamp_ns=20 * NS)
    replay = Node('replay', context=ros_context, namespace=probe.get_namespace())
    replay_pub = replay.create_publisher(JointState, 'joint_states', RELIABLE)
    stray = replay.create_publisher(JointState, 'kinematics/ik_solution', RELIABLE)
    executor.add_node(replay)
    ns = probe.get_namespace()

    def error():
        status = _status_of(node, received)
        return status and status[-1].level == DiagnosticStatus.ERROR and status[-1]

    _spin_for(executor, error, timeout=10.0)
    message = error().message
    assert f'2 publishers on {ns}/joint_states' in message
    assert f'{ns}/probe' in message and f'{ns}/replay' in message
    graph = {kv.key: kv.value for kv in error().values}['graph']
    assert f'other publisher(s) on {ns}/kinematics/ik_solution' in graph
    # while two publish joint_states, an old stamp is another source's, not a clock reset:
    # rejected, the pending request stays pending and the FK pose is not published from it
    msg = JointState(name=['joint1', 'joint2'], position=[0.0, 0.0])
    msg.header.stamp = ns_to_stamp(NS)
    live_ns = [10 * NS]

    def live_then_replay():  # the live simulator goes on; the replay is sent until it arrives
        live_ns[0] += NS // 100
        probe.state((0.3, 0.9), stamp_ns=live_ns[0])
        replay_pub.publish(msg)
        # Paced (a tight loop sent ~1000 live states before the replay was taken: 20 s of sim
        # time, when the pending request is due), the live states well within 0.5 s.
        return spin_until(executor, lambda: node.diagnostics.rejected_total > 0, 0.1)

    assert any(live_then_replay() for _ in range(50)), 'the replayed state never arrived'
    assert 'joint state from another source: stamp 1 s is not after 10.' in \
        ' '.join(node.diagnostics.last_reason.values())
    assert all(stamp_to_ns(pose.header.stamp) > 10 * NS for pose in probe.poses[1:])
    assert probe.answers == [] and node.pending_requests == 1
    assert node.ik_unsolved.get('clock_jumped_back', 0) == 0
    # after half a second without joint states the replay's old stamp is still another
    # source's: the simulator it follows is starved, not restarted (two nodes publish)
    spin_until(executor, lambda: False, 0.6)
    rejected = node.diagnostics.rejected_total
    msg.header.stamp = ns_to_stamp(2 * NS)
    replay_pub.publish(msg)
    _spin_for(executor, lambda: node.diagnostics.rejected_total > rejected)
    assert probe.answers == [] and node.ik_unsolved.get('clock_jumped_back', 0) == 0
    # a restarted simulator next to its killed self (one name, matched until its DDS lease
    # ends): once quiet, its old stamp is a restart, with two publishers
    replay.destroy_publisher(replay_pub)
    restarted = Node('probe', context=ros_context, namespace=ns)
    restarted_pub = restarted.create_publisher(JointState, 'joint_states', RELIABLE)
    executor.add_node(restarted)
    _spin_for(executor, lambda: node.count_publishers(f'{ns}/joint_states') == 2)
    spin_until(executor, lambda: False, 0.6)
    rejected = node.diagnostics.rejected_total
    restarted_pub.publish(msg)
    _spin_for(executor, lambda: probe.answers)
    assert node.ik_unsolved['clock_jumped_back'] == 1
    assert node.diagnostics.rejected_total == rejected
    # the others gone, the graph is clean again and a stamp going back is a clock reset
    executor.remove_node(restarted)
    restarted.destroy_node()
    replay.destroy_publisher(stray)
    _spin_for(executor, lambda: not node.diagnostics.graph.problems, timeout=10.0)
    send_request(executor, node, probe, *TARGET, stamp_ns=20 * NS)
    probe.state((0.0, 0.0), stamp_ns=NS)
    _spin_for(executor, lambda: len(probe.answers) == 2)
    assert node.ik_unsolved['clock_jumped_back'] == 2


def test_a_publisher_of_wall_clock_stamps_next_to_the_simulator_is_not_followed(rig, executor,
                                                                                ros_context):
    """Issue 11: a node stamping joint states with wall-clock time (~1.8e9 s) next to the
    simulator (sim time ~10 s) used to be taken as the next state, and then every live state
    looked old: the node followed the stray source. Its states are another source's now."""
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), 10 * NS)
    send_request(executor, node, probe, *TARGET, stamp_ns=20 * NS)
    stray = Node('stray', context=ros_context, namespace=probe.get_namespace())
    stray_pub = stray.create_publisher(JointState, 'joint_states', RELIABLE)
    executor.add_node(stray)
    _spin_for(executor, lambda: node._states_sub.get_publisher_count() == 2, timeout=10.0)
    wrong = JointState(name=['joint1', 'joint2'], position=[1.0, 1.0])
    live_ns = 10 * NS
    for k in range(1, 4):  # one state of each, both handled, three times
        live_ns += NS // 100
        probe.state((0.3, 0.9), stamp_ns=live_ns)
        wrong.header.stamp = ns_to_stamp(time.time_ns())
        stray_pub.publish(wrong)
        _spin_for(executor, lambda k=k: node.diagnostics.rejected_total == k and
                  node._joint_states_processed == k + 1)
    count = len(probe.poses)
    send_state(executor, probe, (0.3, 0.9), live_ns + NS // 100)  # still followed
    assert len(probe.poses) > count
    assert all(stamp_to_ns(pose.header.stamp) <= 20 * NS for pose in probe.poses)
    x, y = fk(0.3, 0.9)
    assert all(p.pose.position.x == pytest.approx(x, abs=1e-12) and
               p.pose.position.y == pytest.approx(y, abs=1e-12) for p in probe.poses)
    reasons = ' '.join(node.diagnostics.last_reason.values())
    assert 'joint state from another source: stamp ' in reasons and \
        f'is more than 10 s after {live_ns / NS:g} s' in reasons
    # the request stamped 20 s (sim) waits for the simulator's 20 s, not for the stray's now
    assert probe.answers == [] and node.pending_requests == 1
    assert node._status()['now'].startswith('10.')


def test_the_ros_clock_is_the_accepted_stamp_without_a_clock_subscription(rig, executor):
    """use_sim_time: the node's ROS time is the last accepted joint state's stamp (no /clock
    subscription, so no /clock delivery per simulator step); use_sim_time still switches it."""
    node, probe = rig()
    assert not [sub for sub in node.subscriptions if sub.topic_name == '/clock']
    send_state(executor, probe, (0.3, 0.9), 12 * NS + 345)
    assert node.get_clock().now().nanoseconds == 12 * NS + 345
    node.set_parameters([Parameter('use_sim_time', value=False)])
    assert abs(node.get_clock().now().nanoseconds - time.time_ns()) < 60 * NS
    node.set_parameters([Parameter('use_sim_time', value=True)])
    send_state(executor, probe, (0.3, 0.9), 13 * NS)
    assert node.get_clock().now().nanoseconds == 13 * NS
    assert not [sub for sub in node.subscriptions if sub.topic_name == '/clock']


def test_a_request_sent_just_before_a_state_is_answered_at_that_state(rig, executor):
    """Both waiting when the executor looks (published back to back, as a client does): the
    SingleThreadedExecutor takes the request first, so it is due at that state. Requests were
    subscribed after joint_states, and such a request waited for the state after."""
    node, probe = rig()
    send_state(executor, probe, (0.3, 0.9), NS)
    for k in range(2, 6):
        probe.request(*TARGET)  # stamp 0: at the next joint state
        probe.state((0.3, 0.9), stamp_ns=k * NS)
        time.sleep(0.2)  # both delivered before the executor waits (no assertion on time)
        _spin_for(executor, lambda k=k: len(probe.answers) == k - 1)
        assert node.pending_requests == 0
    assert all(fk(*a.position) == pytest.approx(TARGET, abs=1e-9) for a in probe.answers)


def test_outputs_nobody_subscribes_to_are_not_computed_and_flow_again_when_subscribed(
        rig, executor):
    """No subscriber on the twist: it is neither computed nor checked (an overflowing one is no
    internal error), the pose still goes out; a new subscriber gets the next twists."""
    node, probe = rig()
    probe.destroy_subscription(next(s for s in probe.subscriptions
                                    if s.topic_name.endswith('end_effector_twist')))
    _spin_for(executor, lambda: node._twist_pub.get_subscription_count() == 0, timeout=10.0)
    send_state(executor, probe, (0.3, 0.9), NS, qd=(1e308, 1e308))
    assert node.internal_errors == 0 and len(probe.poses) == 1
    twists = []
    probe.create_subscription(TwistStamped, 'kinematics/end_effector_twist', twists.append,
                              RELIABLE)
    _spin_for(executor, lambda: node._twist_pub.get_subscription_count() == 1, timeout=10.0)
    send_state(executor, probe, (0.3, 0.9), 2 * NS, qd=(0.5, -0.2))
    _spin_for(executor, lambda: twists)
    assert stamp_to_ns(twists[0].header.stamp) == 2 * NS
    assert twists[0].twist.angular.z == pytest.approx(0.3, abs=1e-15)


# ----------------------------------------------------------------------------- parameters

def test_parameter_changes_are_validated_as_a_whole(rig, executor):
    node, probe = rig()
    before = node.config
    for name, value in (('branch', 'sideways'), ('unreachable', 'ignore'),
                        ('marker_rate', 0.0), ('l1', -1.0), ('r2', 5.0),
                        ('joint_names', ['a', 'b']), ('target_timeout', math.nan),
                        ('force_arrow_scale', 'big')):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert node.config == before, name
    assert node.get_parameter('branch').value == 'nearest'
    result = node.set_parameters([Parameter('l2', value=0.5), Parameter('branch', value='up')])
    assert all(r.successful for r in result)
    assert node.config.arm.l2 == 0.5 and node.config.branch == 'up'
    # the new arm model is used: (1.5, 0) is the stretched arm with l2 = 0.5
    send_state(executor, probe, (0.3, 0.9), NS)
    send_request(executor, node, probe, 1.5, 0.0)
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: probe.answers)
    assert tuple(probe.answers[0].position) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_target_timeout_change_reaches_the_schedule(rig, executor):
    node, probe = rig()
    assert node.set_parameters([Parameter('target_timeout', value=5.0)])[0].successful
    send_state(executor, probe, (0.3, 0.9), 10 * NS)
    probe.request(*TARGET, stamp_ns=7 * NS)  # 3 s old: fine with 5 s
    _spin_for(executor, lambda: node.pending_requests == 1)
    send_state(executor, probe, (0.3, 0.9), 10 * NS + 1)
    _spin_for(executor, lambda: probe.answers)
    assert len(probe.answers[0].position) == 2 and node.diagnostics.rejected_total == 0


# ----------------------------------------------------------------------------- markers, diag.

def _points(marker: Marker) -> list[float]:
    """The marker's points flattened to [x0, y0, z0, x1, ...]."""
    return [v for p in marker.points for v in (p.x, p.y, p.z)]


def _flat(*points) -> list[float]:
    return [v for p in points for v in p]


def next_markers(executor, probe, q, stamp_ns) -> MarkerArray:
    """Publish the joint state (again, same stamp) until a new marker array comes (throttle)."""
    count = len(probe.markers)
    for _ in range(100):
        send_state(executor, probe, q, stamp_ns)
        if spin_until(executor, lambda: len(probe.markers) > count, 0.05):
            return probe.markers[-1]
    raise AssertionError('no marker array published')


def test_markers_draw_the_arm_and_the_force_target(rig, executor):
    node, probe = rig(marker_rate=1000.0, force_arrow_scale=0.02, target_timeout=0.5)
    q = (0.4, -1.1)
    send_state(executor, probe, q, NS)
    _spin_for(executor, lambda: probe.markers)
    array = probe.markers[-1]
    assert {m.header.frame_id for m in array.markers} == {'base_link'}
    assert {stamp_to_ns(m.header.stamp) for m in array.markers} == {NS}
    by_type = {m.type: m for m in array.markers}
    tip = (*fk(*q), 0.0)
    assert _points(by_type[Marker.LINE_STRIP]) == pytest.approx(
        _flat((0.0, 0.0, 0.0), (*elbow(q[0]), 0.0), tip), abs=1e-12)
    assert _points(by_type[Marker.SPHERE_LIST]) == pytest.approx(
        _flat((0.0, 0.0, 0.0), (*elbow(q[0]), 0.0)), abs=1e-12)
    p = by_type[Marker.SPHERE].pose.position
    assert (p.x, p.y, p.z) == pytest.approx(tip, abs=1e-12)
    assert by_type[Marker.ARROW].action == Marker.DELETE  # no force target yet

    wrench = WrenchStamped()
    wrench.header.frame_id = 'base_link'
    wrench.header.stamp = ns_to_stamp(NS)
    wrench.wrench.force.x, wrench.wrench.force.y = 10.0, -5.0
    probe.wrench_pub.publish(wrench)
    bad = WrenchStamped()
    bad.header.frame_id = 'tool'
    probe.wrench_pub.publish(bad)
    _spin_for(executor, lambda: node.diagnostics.rejected_total == 1)
    array = next_markers(executor, probe, q, NS + 100_000_000)
    arrow = {m.type: m for m in array.markers}[Marker.ARROW]
    assert arrow.action == Marker.ADD
    assert _points(arrow) == pytest.approx(
        _flat(tip, (tip[0] + 0.2, tip[1] - 0.1, 0.0)), abs=1e-12)
    # older than target_timeout: no longer drawn
    arrow = {m.type: m for m in next_markers(executor, probe, q, 2 * NS).markers}[Marker.ARROW]
    assert arrow.action == Marker.DELETE


def test_diagnostics_count_unsolved_requests_by_reason(rig, executor, ros_context):
    node, probe = rig()
    received = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', received.append, RELIABLE)
    send_state(executor, probe, (0.3, 0.9), NS)
    for _ in range(2):
        probe.request(5.0, 0.0)
    probe.request(*TARGET, frame='odom')
    _spin_for(executor, lambda: len(probe.answers) == 1 and node.pending_requests == 2)
    send_state(executor, probe, (0.3, 0.9), 2 * NS)
    _spin_for(executor, lambda: len(probe.answers) == 3)
    name = node.get_fully_qualified_name()

    def mine():
        return [s for a in received for s in a.status if s.name == name]

    _spin_for(executor, lambda: (node.diagnostics.publish() or True) and mine())
    assert mine()[-1].level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in mine()[-1].values}
    assert values['ik_unsolved[beyond_reach]'] == '2'
    assert values['ik_unsolved'] == '2' and values['rejected_inputs'] == '1'
    # counted under a value-free key; the full reason (naming the frame) is the 'last[...]' value
    assert any(k.startswith('rejected[') and 'frame_id' in k for k in values)
    assert any(k.startswith('last[') and 'odom' in v for k, v in values.items())


# ----------------------------------------------------------------------------- executable

def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'arm2r.ros.kinematics_node', *args],
                          capture_output=True, text=True, timeout=60, cwd=REPO)


def test_help_lists_the_parameters():
    result = _run('--help')
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout.lower()
    for name in ('branch', 'unreachable', 'marker_rate', 'target_timeout', 'l1'):
        assert name in result.stdout


@pytest.mark.parametrize(('args', 'needle'), [
    (('-p', 'branch:=sideways'), "'branch'"),
    (('-p', 'marker_rate:=0.0'), 'marker_rate'),
])
def test_invalid_start_up_parameter_is_one_line_exit_1(args, needle):
    result = _run('--ros-args', *args)
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error:') and needle in lines[0], lines
    assert 'Traceback' not in result.stderr
