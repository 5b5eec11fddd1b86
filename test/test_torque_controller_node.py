"""TorqueControllerNode in-process: joint states in from a test publisher, commands captured.

The wiring and the contract over DDS: topics, message conversion and rejections, parameters,
diagnostics, the answer tag, the closed loop. The controller's logic (modes, schedule, hold,
wrench timeout, time going back) is tested without DDS in test_controller.py. Expected torques
are written out by hand here (the notes' absolute-angle statics and the gravity torque dV/dq),
not computed with arm2r.control.
"""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from helpers import big_endian_joint_state
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from arm2r.model import ArmParams
from arm2r.ros.common import ns_to_stamp
from arm2r.ros.torque_controller_node import TorqueControllerNode

S = 1_000_000_000
MS = 1_000_000
ARM = ArmParams()  # the node's default arm model: l1 = 1, l2 = 0.8, m1 = 1, m2 = 0.8, rods
KP, KD = (100.0, 50.0), (25.0, 6.0)  # the node's default gains
_namespaces = itertools.count()


# --------------------------------------------------------------------------- hand formulas

def statics(q, force, p: ArmParams = ARM) -> np.ndarray:
    th1, th2 = q[0], q[0] + q[1]
    fx, fy = force
    t1 = -p.l1 * fx * math.sin(th1) + p.l1 * fy * math.cos(th1)
    t2 = -p.l2 * fx * math.sin(th2) + p.l2 * fy * math.cos(th2)
    return np.array([t1 + t2, t2])


def gravity(q, p: ArmParams = ARM) -> np.ndarray:
    gx, gy = p.gravity
    th1, th2 = q[0], q[0] + q[1]
    a = -gx * math.sin(th1) + gy * math.cos(th1)
    b = -gx * math.sin(th2) + gy * math.cos(th2)
    return np.array([-p.m1 * p.r1 * a - p.m2 * (p.l1 * a + p.r2 * b), -p.m2 * p.r2 * b])


def end_effector(q, p: ArmParams = ARM) -> tuple[float, float]:
    th1, th2 = q[0], q[0] + q[1]
    return (p.l1 * math.cos(th1) + p.l2 * math.cos(th2),
            p.l1 * math.sin(th1) + p.l2 * math.sin(th2))


def hold_torque(q, qd, q_hold) -> np.ndarray:
    return np.array([KP[i] * (q_hold[i] - q[i]) - KD[i] * qd[i] for i in (0, 1)]) + gravity(q)


# --------------------------------------------------------------------------- rig

class Rig:
    """A controller (in its own namespace) and a peer node: state/target publishers, capture."""

    def __init__(self, executor, context, **params) -> None:
        params.setdefault('use_sim_time', True)
        ns = f'/tc_test_{next(_namespaces)}'
        self.executor = executor
        self.controller = TorqueControllerNode(
            context=context, namespace=ns,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.peer = Node('tc_test_peer', namespace=ns, context=context)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.state_pub = self.peer.create_publisher(JointState, 'joint_states', reliable)
        self.wrench_pub = self.peer.create_publisher(
            WrenchStamped, 'torque_controller/target_wrench', reliable)
        self.joints_pub = self.peer.create_publisher(
            JointState, 'torque_controller/target_joints', reliable)
        self.pose_pub = self.peer.create_publisher(
            PoseStamped, 'torque_controller/target_pose', reliable)
        self.commands: list[list[float]] = []
        self.labels: list[list[tuple[str, int, int]]] = []  # layout.dim of each command

        def on_command(m: Float64MultiArray) -> None:
            self.commands.append(list(m.data))
            self.labels.append([(d.label, d.size, d.stride) for d in m.layout.dim])

        self.peer.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                      on_command, reliable)
        self.diagnostics: list[DiagnosticStatus] = []
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        executor.add_node(self.controller)
        executor.add_node(self.peer)
        pubs = (self.state_pub, self.wrench_pub, self.joints_pub, self.pose_pub)
        assert spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs)
                          and self.controller._command_pub.get_subscription_count() >= 1)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [s for s in msg.status
                             if s.name == self.controller.get_fully_qualified_name()]

    def state(self, q, qd=(0.0, 0.0), t_ns: int = 0, names=('joint1', 'joint2')) -> np.ndarray:
        """Publish a joint state; return the one command that answers it."""
        n = len(self.commands)
        self.state_pub.publish(joint_state(q, qd, t_ns, names))
        assert spin_until(self.executor, lambda: len(self.commands) > n), 'no command'
        assert len(self.commands) == n + 1
        return np.array(self.commands[-1])

    def rejected(self, publish, topic: str, reason_part: str) -> None:
        """Publish a bad input; it must be rejected once under ``topic`` naming the problem."""
        before = self.controller.diagnostics.rejected_total
        n = len(self.commands)
        publish()
        assert spin_until(self.executor,
                          lambda: self.controller.diagnostics.rejected_total > before)
        assert self.controller.diagnostics.rejected_total == before + 1
        reasons = [r for k, r in self.controller.diagnostics.last_reason.items()
                   if k.startswith(topic)]
        assert any(reason_part in r for r in reasons), reasons
        assert len(self.commands) == n

    def target(self, publish) -> None:
        """Publish a target and spin until the controller holds it (pending)."""
        before = self.controller.pending_targets
        publish()
        assert spin_until(self.executor, lambda: self.controller.pending_targets > before)

    def wrench(self, fx: float, fy: float, t_ns: int = 0, **fields) -> WrenchStamped:
        msg = WrenchStamped()
        msg.header.stamp = ns_to_stamp(t_ns)
        msg.header.frame_id = fields.pop('frame_id', 'base_link')
        msg.wrench.force.x, msg.wrench.force.y = fx, fy
        for name, value in fields.items():
            part, axis = name.split('_')
            setattr(getattr(msg.wrench, part), axis, value)
        return msg

    def param(self, **values):
        results = self.controller.set_parameters([Parameter(k, value=v)
                                                  for k, v in values.items()])
        return results[0]


def joint_state(q, qd=(0.0, 0.0), t_ns: int = 0, names=('joint1', 'joint2')) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    msg.velocity = [float(v) for v in qd]
    return msg


def pose(x: float, y: float, t_ns: int = 0, frame_id: str = 'base_link') -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y = x, y
    return msg


@pytest.fixture
def rig_factory(executor, ros_context):
    return lambda **params: Rig(executor, ros_context, **params)


# --------------------------------------------------------------------------- modes

def test_wrench_mode_publishes_jt_f_plus_gravity(rig_factory):
    rig = rig_factory(mode='wrench')
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(3.0, -7.5)))
    for k, q in enumerate([(0.3, 0.9), (-1.2, 2.0), (2.5, -0.4), (0.0, 0.0)]):
        tau = rig.state(q, (0.4, -0.2), t_ns=k * 10_000_000)
        np.testing.assert_allclose(tau, statics(q, (3.0, -7.5)) + gravity(q), rtol=0, atol=1e-12)
    assert rig.param(gravity_compensation=False).successful
    tau = rig.state((0.7, 0.1), t_ns=50_000_000)
    np.testing.assert_allclose(tau, statics((0.7, 0.1), (3.0, -7.5)), rtol=0, atol=1e-12)


def test_one_command_per_joint_state(rig_factory):
    rig = rig_factory()
    for k in range(40):
        rig.state((0.3 + 0.001 * k, 0.9), t_ns=k * 10_000_000)
    spin_until(rig.executor, lambda: False, timeout=0.2)  # nothing else may arrive
    assert len(rig.commands) == 40
    assert rig.controller.commands_published == rig.controller.states_processed == 40
    # each names the joint state it answers (the lockstep correlation tag) and this controller
    source = rig.controller.source
    assert re.fullmatch(re.escape(rig.controller.get_fully_qualified_name()) + '#[0-9a-f]{8}',
                        source)
    assert rig.labels == [[(f'answers_joint_state_ns:{k * 10_000_000}@{source}', 2, 2)]
                          for k in range(40)]


def test_sim_time_comes_from_the_joint_states_without_a_clock_subscription(rig_factory):
    rig = rig_factory()
    controller = rig.controller
    clock = controller.get_clock()

    def clock_subscriptions() -> list[str]:
        return [s.topic_name for s in controller.subscriptions if s.topic_name == '/clock']

    assert clock.ros_time_is_active
    assert clock_subscriptions() == []
    assert clock.now().nanoseconds == 0  # no state yet: ROS time unset, as before a /clock
    rig.state((0.3, 0.9), t_ns=1_234_567_891)
    assert clock.now().nanoseconds == 1_234_567_891
    rig.state((0.3, 0.9), t_ns=1_244_567_891)
    assert clock.now().nanoseconds == 1_244_567_891
    # A rejected state (not finite) does not move the clock.
    rig.rejected(lambda: rig.state_pub.publish(joint_state((math.nan, 0.9), t_ns=9 * S)),
                 'joint_states', 'non-finite')
    assert clock.now().nanoseconds == 1_244_567_891
    # use_sim_time still switches the clock, and switching it on makes no /clock subscription.
    assert rig.param(use_sim_time=False).successful
    assert not clock.ros_time_is_active
    assert abs(clock.now().nanoseconds - time.time_ns()) < 5 * S
    rig.state((0.3, 0.9), t_ns=1_254_567_891)
    assert rig.param(use_sim_time=True).successful
    assert clock.ros_time_is_active and clock_subscriptions() == []
    rig.state((0.3, 0.9), t_ns=1_264_567_891)
    assert clock.now().nanoseconds == 1_264_567_891


def test_two_controllers_of_one_name_sign_their_commands_differently(executor, ros_context):
    ns = f'/tc_twins_{next(_namespaces)}'
    twins = [TorqueControllerNode(context=ros_context, namespace=ns) for _ in range(2)]
    try:
        assert twins[0].source != twins[1].source
        assert all(t.source.startswith(f'{ns}/torque_controller#') for t in twins)
    finally:
        for t in twins:
            t.destroy_node()


def test_joint_mode_holds_the_first_position(rig_factory):
    rig = rig_factory()
    first = (0.3, 0.9)
    np.testing.assert_allclose(rig.state(first), gravity(first), atol=1e-12)
    q, qd = (0.35, 0.8), (0.1, -0.3)
    np.testing.assert_allclose(rig.state(q, qd, t_ns=10_000_000), hold_torque(q, qd, first),
                               atol=1e-12)


def test_mode_switch_at_runtime_holds_then_follows_the_new_mode(rig_factory):
    rig = rig_factory()
    q0 = (0.3, 0.9)
    rig.state(q0, t_ns=0)
    # A wrench target while in joint mode is scheduled but ignored when it takes effect.
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(5.0, 5.0)))
    np.testing.assert_allclose(rig.state(q0, t_ns=10_000_000), gravity(q0), atol=1e-12)
    assert rig.param(mode='wrench').successful
    assert rig.controller.mode == 'wrench'
    # Hold the pose measured at the switch, until a wrench takes effect after it.
    q1 = (0.31, 0.88)
    np.testing.assert_allclose(rig.state(q1, t_ns=20_000_000), gravity(q1), atol=1e-12)
    q2, qd2 = (0.33, 0.86), (0.2, 0.1)
    np.testing.assert_allclose(rig.state(q2, qd2, t_ns=30_000_000), hold_torque(q2, qd2, q1),
                               atol=1e-12)
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(-2.0, 4.0)))
    np.testing.assert_allclose(rig.state(q2, qd2, t_ns=40_000_000),
                               statics(q2, (-2.0, 4.0)) + gravity(q2), atol=1e-12)
    # To cartesian: hold again, then impedance at the target pose.
    assert rig.param(mode='cartesian').successful
    np.testing.assert_allclose(rig.state(q2, t_ns=50_000_000), gravity(q2), atol=1e-12)
    x = end_effector(q2)
    rig.target(lambda: rig.pose_pub.publish(pose(x[0] + 0.1, x[1], frame_id='')))
    tau = rig.state(q2, t_ns=60_000_000)
    np.testing.assert_allclose(tau, statics(q2, (200.0 * 0.1, 0.0)) + gravity(q2), atol=1e-9)


def test_targets_sent_before_the_first_joint_state(rig_factory):
    rig = rig_factory(mode='wrench')
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(0.0, 3.0, t_ns=800_000_000)))
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(5.0, 0.0, t_ns=200_000_000)))
    q = (0.3, 0.9)
    # At 1 s the 0.2 s stamp is 0.8 s old (> target_timeout 0.5 s): stale, rejected then; the
    # 0.8 s one applies from the first joint state on.
    tau = rig.state(q, t_ns=1 * S)
    np.testing.assert_allclose(tau, statics(q, (0.0, 3.0)) + gravity(q), atol=1e-12)
    assert [r for k, r in rig.controller.diagnostics.last_reason.items()
            if k.startswith('~/target_wrench') and r.startswith('stale stamp 0.2 s')]


# --------------------------------------------------------------------------- joint targets

def test_empty_joint_target_is_ignored(rig_factory):
    rig = rig_factory()
    q = (0.3, 0.9)
    rig.state(q)
    empty = joint_state((), ())
    rig.joints_pub.publish(empty)
    assert spin_until(rig.executor, lambda: rig.controller.empty_joint_targets == 1)
    assert rig.controller.diagnostics.rejected_total == 0
    np.testing.assert_allclose(rig.state(q, t_ns=10_000_000), gravity(q), atol=1e-12)


# --------------------------------------------------------------------------- bad inputs

BAD_STATES = [
    ('nan position', lambda: joint_state((math.nan, 0.9)), 'non-finite'),
    ('inf velocity', lambda: joint_state((0.3, 0.9), (0.0, math.inf)), 'non-finite'),
    ('wrong names', lambda: joint_state((0.3, 0.9), names=('joint1', 'elbow')), 'do not match'),
    ('three names', lambda: joint_state((0.3, 0.9, 0.0), (0, 0, 0), names=('joint1', 'joint2',
                                                                          'joint3')),
     'do not match'),
    ('duplicate', lambda: joint_state((0.3, 0.9), names=('joint1', 'joint1')), 'duplicate'),
    ('short position', lambda: joint_state((0.3,), (0.0, 0.0)), 'positions'),
    ('no velocity', lambda: joint_state((0.3, 0.9), ()), 'velocities'),
    # bytes on the wire that are no JointState (a raw publisher): rclpy cannot read them either
    ('malformed bytes', lambda: b'\x00\x01\x00\x00\x07\x00', 'malformed message'),
]


@pytest.mark.parametrize('label, make, reason', BAD_STATES, ids=[b[0] for b in BAD_STATES])
def test_bad_joint_state_is_rejected_and_the_next_valid_one_works(rig_factory, label, make,
                                                                  reason):
    rig = rig_factory()
    rig.rejected(lambda: rig.state_pub.publish(make()), 'joint_states', reason)
    assert rig.controller.states_processed == 0
    q = (0.4, -0.6)
    np.testing.assert_allclose(rig.state(q, t_ns=5 * S), gravity(q), atol=1e-12)  # fresh hold


def test_a_big_endian_joint_state_is_answered_like_any_other(rig_factory):
    # Big-endian CDR is not what arm2r.wire reads itself: rclpy's deserializer reads it.
    rig = rig_factory()
    q = (0.4, -0.6)
    rig.state_pub.publish(big_endian_joint_state(5, 0, ['joint1', 'joint2'], q, (0.0, 0.0)))
    assert spin_until(rig.executor, lambda: len(rig.commands) == 1), 'no command'
    np.testing.assert_allclose(rig.commands[0], gravity(q), atol=1e-12)
    assert rig.labels[0][0][0] == f'answers_joint_state_ns:{5 * S}@{rig.controller.source}'


BAD_TARGETS = [
    ('wrench nan', 'wrench', lambda r: r.wrench(math.nan, 0.0), 'non-finite'),
    ('wrench force.z', 'wrench', lambda r: r.wrench(1.0, 0.0, force_z=2.0), 'force.z'),
    ('wrench torque.z', 'wrench', lambda r: r.wrench(1.0, 0.0, torque_z=0.1), 'torque.z'),
    ('wrench frame', 'wrench', lambda r: r.wrench(1.0, 0.0, frame_id='world'), 'frame_id'),
    ('wrench stale', 'wrench', lambda r: r.wrench(1.0, 0.0, t_ns=9 * S), 'stale stamp'),
    ('wrench future', 'wrench', lambda r: r.wrench(1.0, 0.0, t_ns=3700 * S), 'future stamp'),
    ('joints nan', 'joint', lambda r: joint_state((math.nan, 0.0)), 'non-finite'),
    ('joints names', 'joint', lambda r: joint_state((0.1, 0.0), names=('a', 'b')),
     'do not match'),
    ('joints duplicate', 'joint', lambda r: joint_state((0.1, 0.0), names=('joint2', 'joint2')),
     'duplicate'),
    ('joints length', 'joint', lambda r: joint_state((0.1,), names=('joint1', 'joint2')),
     'positions'),
    ('joints limit', 'joint', lambda r: joint_state((0.1, 4.0)), 'joint limits'),
    ('joints stale', 'joint', lambda r: joint_state((0.1, 0.0), t_ns=9 * S), 'stale stamp'),
    ('pose nan', 'cartesian', lambda r: pose(math.inf, 0.0), 'non-finite'),
    ('pose frame', 'cartesian', lambda r: pose(1.0, 0.0, frame_id='map'), 'frame_id'),
    ('pose future', 'cartesian', lambda r: pose(1.0, 0.0, t_ns=4000 * S), 'future stamp'),
]
TOPICS = {'wrench': '~/target_wrench', 'joint': '~/target_joints',
          'cartesian': '~/target_pose'}


@pytest.mark.parametrize('label, mode, make, reason', BAD_TARGETS,
                         ids=[b[0] for b in BAD_TARGETS])
def test_bad_target_is_rejected_and_the_next_valid_one_works(rig_factory, label, mode, make,
                                                             reason):
    rig = rig_factory(mode=mode)
    q = (0.3, 0.9)
    rig.state(q, t_ns=10 * S)
    pub = {'wrench': rig.wrench_pub, 'joint': rig.joints_pub, 'cartesian': rig.pose_pub}[mode]
    rig.rejected(lambda: pub.publish(make(rig)), TOPICS[mode], reason)
    assert rig.controller.pending_targets == 0
    # Still holding; then a valid target works as on a fresh node.
    np.testing.assert_allclose(rig.state(q, t_ns=10 * S + 10_000_000), gravity(q), atol=1e-12)
    if mode == 'wrench':
        rig.target(lambda: pub.publish(rig.wrench(1.0, 2.0)))
        expected = statics(q, (1.0, 2.0)) + gravity(q)
    elif mode == 'cartesian':
        x = end_effector(q)
        rig.target(lambda: pub.publish(pose(x[0], x[1] - 0.05)))
        expected = statics(q, (0.0, -200.0 * 0.05)) + gravity(q)
    else:
        rig.target(lambda: pub.publish(joint_state((1.3, 0.9))))
        expected = gravity(q)  # the move starts at rest: zero error at its first instant
    np.testing.assert_allclose(rig.state(q, t_ns=10 * S + 20_000_000), expected, atol=1e-9)
    if mode == 'joint':
        path = rig.controller.controller.reference_path
        assert path is not None and path.qf.tolist() == [1.3, 0.9]


def test_non_finite_command_is_never_published(rig_factory):
    rig = rig_factory()
    rig.state((0.3, 0.9), t_ns=0)
    # Finite but absurd: kp (0.3 - 1e308) = -inf and kd (0 + 1e308) = +inf sum to NaN.
    n = len(rig.commands)
    rig.state_pub.publish(joint_state((1e308, 0.9), (-1e308, 0.0), t_ns=10_000_000))
    assert spin_until(rig.executor, lambda: rig.controller.internal_errors == 1)
    spin_until(rig.executor, lambda: False, timeout=0.1)
    assert len(rig.commands) == n
    rig.controller.diagnostics.publish()
    assert spin_until(rig.executor, lambda: rig.diagnostics)
    assert rig.diagnostics[-1].level == DiagnosticStatus.ERROR
    q = (0.3, 0.9)
    np.testing.assert_allclose(rig.state(q, t_ns=20_000_000), gravity(q), atol=1e-12)


def test_burst_beyond_the_pending_queue_is_rejected(rig_factory):
    rig = rig_factory()
    rig.state((0.3, 0.9), t_ns=1 * S)
    for chunk in range(10):
        for k in range(100):
            t_ns = 5 * S + (chunk * 100 + k) * MS  # 5 to 6 s: within max_target_lead 10 s
            rig.joints_pub.publish(joint_state((0.5, 0.5), t_ns=t_ns))
        assert spin_until(rig.executor,
                          lambda c=chunk: rig.controller.pending_targets == 100 * (c + 1))
    rig.rejected(lambda: rig.joints_pub.publish(joint_state((0.5, 0.5), t_ns=9 * S)),
                 '~/target_joints', 'queue full')
    assert rig.controller.pending_targets == 1000
    # A present target is not blocked: it evicts the farthest-future one (rejected late).
    rig.joints_pub.publish(joint_state((1.3, 0.9)))
    assert spin_until(rig.executor, lambda: rig.controller.controller.evicted_targets == 1)
    rig.state((0.3, 0.9), t_ns=1 * S + 10 * MS)
    assert rig.controller.controller.reference_path.qf.tolist() == [1.3, 0.9]
    assert rig.controller.pending_targets == 999
    assert any('evicted from the full pending queue' in r and '5.999 s' in r
               for r in rig.controller.diagnostics.last_reason.values())


# --------------------------------------------------------------------------- parameters

@pytest.mark.parametrize('values, reason', [
    ({'kp': [-1.0, 10.0]}, "'kp'"),
    ({'mode': 'position'}, 'not one of'),
    ({'max_effort': [60.0, 25.0]}, 'tau1_max'),
    ({'max_joint_velocity': 0.0}, 'max_joint_velocity'),
    ({'cartesian_damping': [1.0]}, '2 elements'),
    ({'tau2_max': 10.0}, 'max_effort'),  # the arm limit may not drop below the clamp
])
def test_invalid_runtime_parameters_are_rejected_and_change_nothing(rig_factory, values,
                                                                    reason):
    rig = rig_factory()
    before = rig.controller.config
    name = next(iter(values))
    value_before = rig.controller.get_parameter(name).value
    result = rig.param(**values)
    assert not result.successful
    assert reason in result.reason
    assert rig.controller.config == before
    assert rig.controller.get_parameter(name).value == value_before
    q = (0.3, 0.9)
    np.testing.assert_allclose(rig.state(q), gravity(q), atol=1e-12)


def test_valid_runtime_gain_change_applies_and_joint_names_are_read_only(rig_factory):
    rig = rig_factory()
    rig.state((0.3, 0.9))
    assert rig.param(kp=[10.0, 5.0]).successful
    assert rig.controller.config.kp == (10.0, 5.0)
    tau = rig.state((0.4, 0.9), t_ns=10_000_000)
    np.testing.assert_allclose(tau, [10.0 * -0.1, 0.0] + gravity((0.4, 0.9)), atol=1e-12)
    assert not rig.param(joint_names=['a', 'b']).successful


# --------------------------------------------------------------------------- staleness, diag

def test_stale_joint_states_warn_once_and_resume(rig_factory):
    rig = rig_factory(state_timeout=0.1)
    rig.state((0.3, 0.9), t_ns=0)
    assert spin_until(rig.executor, lambda: rig.controller.stale, timeout=2.0)
    rig.controller.diagnostics.publish()
    assert spin_until(rig.executor, lambda: rig.diagnostics)
    status = rig.diagnostics[-1]
    assert status.level == DiagnosticStatus.WARN and 'no joint states' in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values['stale_joint_states'] == 'True' and values['mode'] == 'joint'
    rig.state((0.3, 0.9), t_ns=10_000_000)
    assert not rig.controller.stale


def test_controller_counters_reach_the_diagnostics(rig_factory):
    rig = rig_factory(mode='wrench')
    rig.state((0.3, 0.9), t_ns=5 * S)
    rig.target(lambda: rig.wrench_pub.publish(rig.wrench(1.0, 0.0, t_ns=6 * S)))
    q = (0.2, 0.8)
    np.testing.assert_allclose(rig.state(q, t_ns=1 * S), gravity(q), atol=1e-12)  # time back
    assert rig.controller.pending_targets == 0
    rig.controller.diagnostics.publish()
    assert spin_until(rig.executor, lambda: rig.diagnostics)
    values = {kv.key: kv.value for kv in rig.diagnostics[-1].values}
    assert values['time_jumps_back'] == '1' and values['pending_targets'] == '0'
    assert values['active'] == 'hold' and values['time'] == '1.000000'
    assert values['joint_states'] == values['commands'] == '2'
    assert values['wrench_timeouts'] == values['superseded_targets'] == '0'


# --------------------------------------------------------------------------- executable

def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'arm2r.ros.torque_controller_node', *args],
                          capture_output=True, text=True, timeout=60)


def test_help_exits_zero_and_lists_parameters():
    result = _run('--help')
    assert result.returncode == 0, result.stderr
    for word in ('mode', 'kp', 'max_effort', 'joint_names', 'target_timeout'):
        assert word in result.stdout


def test_invalid_startup_parameter_exits_one_with_one_line():
    result = _run('--ros-args', '-p', 'kp:=[-1.0, 2.0]')
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error:') and "'kp'" in lines[0], lines
    assert 'Traceback' not in result.stderr


# --------------------------------------------------------------------------- closed loop

class Loop:
    """DynamicsNode in lockstep + the controller in one executor, and a joint-state recorder.

    The simulator's t = 0 state may be published before discovery matched the controller; a
    long lockstep timeout keeps it from advancing unanswered, and ~/reset republishes the exact
    initial state (one period later) once everything is connected, so the controller's first
    state is the initial pose at rest.
    """

    def __init__(self, executor, context, dynamics_params: dict, controller_params: dict):
        from std_srvs.srv import Trigger

        from arm2r.ros.dynamics_node import DynamicsNode

        ns = f'/tc_loop_{next(_namespaces)}'
        self.executor = executor
        self.dynamics = DynamicsNode(
            context=context, namespace=ns, parameter_overrides=[
                Parameter(k, value=v) for k, v in
                {'lockstep': True, 'lockstep_timeout': 5.0, **dynamics_params}.items()])
        self.controller = TorqueControllerNode(
            context=context, namespace=ns, parameter_overrides=[
                Parameter(k, value=v) for k, v in
                {'use_sim_time': True, **controller_params}.items()])
        self.peer = Node('tc_loop_peer', namespace=ns, context=context)
        #: (stamp ns, position, velocity, effort applied over the period ending at the stamp)
        self.states: list[tuple[int, tuple, tuple, tuple]] = []
        self.peer.create_subscription(
            JointState, 'joint_states', lambda m: self.states.append(
                (m.header.stamp.sec * S + m.header.stamp.nanosec, tuple(m.position),
                 tuple(m.velocity), tuple(m.effort))),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.joints_pub = self.peer.create_publisher(
            JointState, 'torque_controller/target_joints',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        reset = self.peer.create_client(Trigger, 'dynamics/reset')
        for node in (self.dynamics, self.controller, self.peer):
            executor.add_node(node)
        assert spin_until(executor, lambda: reset.service_is_ready()
                          and self.dynamics._js_pub.get_subscription_count() >= 2
                          and self.controller._command_pub.get_subscription_count() >= 1
                          and self.joints_pub.get_subscription_count() >= 1)
        future = reset.call_async(Trigger.Request())
        assert spin_until(executor, future.done)
        assert future.result().success
        self.start_ns = self.dynamics.sim_time_ns

    def run_until(self, t_ns: int, timeout: float = 30.0) -> None:
        assert spin_until(self.executor, lambda: self.dynamics.sim_time_ns >= t_ns
                          and self.states and self.states[-1][0] >= t_ns,
                          timeout=timeout), f'sim time stuck at {self.dynamics.sim_time_ns}'


def test_closed_loop_gravity_compensation_holds_the_initial_pose(executor, ros_context):
    q0 = [0.3, 0.9]
    loop = Loop(executor, ros_context, {'initial_positions': q0, 'b1': 0.0, 'b2': 0.0},
                {'mode': 'joint', 'b1': 0.0, 'b2': 0.0})
    loop.run_until(loop.start_ns + 5 * S)
    after_reset = [(t, q) for t, q, _, _ in loop.states if t >= loop.start_ns]
    assert after_reset[0] == (loop.start_ns, tuple(q0))
    assert after_reset[-1][0] >= loop.start_ns + 5 * S
    drift = max(max(abs(q[0] - q0[0]), abs(q[1] - q0[1])) for _, q in after_reset)
    assert drift < 1e-6
    # Lockstep: one command per state, no watchdog trips.
    assert not loop.dynamics.watchdog_timed_out
    assert loop.controller.commands_published >= len(after_reset) - 1


def test_closed_loop_joint_target_is_reached_smoothly(executor, ros_context):
    loop = Loop(executor, ros_context, {'initial_positions': [0.3, 0.9]},
                {'mode': 'joint', 'max_joint_velocity': 1.5, 'min_move_duration': 0.5})
    loop.run_until(loop.start_ns + 10_000_000)
    goal = (-0.5, 1.6)
    loop.joints_pub.publish(joint_state(goal))
    core = loop.controller.controller
    assert spin_until(executor, lambda: core.reference_path.qf.tolist() == list(goal))
    move_end = core.reference_path.t_end
    loop.run_until(loop.start_ns + 3 * S)
    _, q_final, qd_final, _ = loop.states[-1]
    np.testing.assert_allclose(q_final, goal, atol=1e-3)
    np.testing.assert_allclose(qd_final, (0.0, 0.0), atol=1e-2)
    # 15/8 * 0.8 rad / 1.5 rad/s = 1 s long, starting 10 ms after the reset state.
    assert move_end == pytest.approx(0.01 + 1.0, abs=0.02)
    # The simulator reports the torque it applied: never saturated, no jumps. Per 10 ms period
    # the feed-forward changes by at most M11 * peak jerk (60 h / T^3) * dt = 1.95 * 48 * 0.01
    # = 0.94 N m, plus the PD's share; a step to the goal would jump by kp * 0.8 = 80 N m.
    efforts = np.array([s[3] for s in loop.states if s[0] > loop.start_ns])
    assert np.max(np.abs(efforts[:, 0])) < 50.0 and np.max(np.abs(efforts[:, 1])) < 25.0
    assert np.max(np.abs(np.diff(efforts, axis=0))) < 2.0


# --------------------------------------------------------------------------- a shared graph

def test_a_replay_next_to_the_live_simulator_cannot_move_the_arm(executor, ros_context):
    """A second joint_states publisher replaying old stamps (a bag played next to the live
    nodes): the controller keeps commanding the live arm only; /diagnostics ERROR names both."""
    q0 = (0.3, 0.9)
    loop = Loop(executor, ros_context, {'initial_positions': list(q0), 'b1': 0.0, 'b2': 0.0},
                {'mode': 'joint', 'b1': 0.0, 'b2': 0.0})
    ns = loop.controller.get_namespace()
    statuses: list[DiagnosticStatus] = []
    loop.peer.create_subscription(
        DiagnosticArray, '/diagnostics', lambda m: statuses.extend(
            s for s in m.status if s.name == loop.controller.get_fully_qualified_name()), 10)
    loop.run_until(loop.start_ns + S)
    replayer = Node('replayer', namespace=ns, context=ros_context)
    replay_pub = replayer.create_publisher(
        JointState, 'joint_states', QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    executor.add_node(replayer)
    assert spin_until(executor, lambda: loop.controller._state_sub.get_publisher_count() == 2)
    core = loop.controller.controller
    # The recorded fall: old stamps, far from the live pose, one at a time next to the loop
    # (a burst beyond the depth-10 queue would also push out live states: not this test).
    for k in range(1, 101):
        replay_pub.publish(joint_state((-1.0 - 0.01 * k, 0.2), (-2.0, 1.0), t_ns=k * 10 * MS))
        assert spin_until(executor, lambda k=k: core.foreign_states == k)
    loop.run_until(loop.start_ns + 3 * S)
    assert core.time_jumps_back == 0 and core.hold_position == q0
    # The recorder hears both publishers: the replay's stamps are <= 1 s, the live ones from
    # start + 1 s on are the arm's while the replay ran and after.
    live = [q for t, q, _, _ in loop.states if t >= loop.start_ns + S]
    assert len(live) > 150
    far = max(math.dist(end_effector(q), end_effector(q0)) for q in live)
    assert far < 1e-3  # m: the live arm stayed at its held pose
    reasons = [r for k, r in loop.controller.diagnostics.last_reason.items()
               if k.startswith('joint_states')]
    assert any(r.startswith('joint state from another source: stamp 1 s is not after') for r in
               reasons), reasons
    assert spin_until(executor, lambda: statuses and statuses[-1].level == DiagnosticStatus.ERROR)
    message = statuses[-1].message
    assert f'2 publishers on {ns}/joint_states' in message
    assert f'{ns}/dynamics' in message and f'{ns}/replayer' in message


def test_a_30000_name_joint_state_with_a_duplicate_at_the_end_is_rejected(rig_factory):
    rig = rig_factory()
    names = [f'j{k}' for k in range(29_999)] + ['j0']
    huge = joint_state([0.0] * 30_000, [0.0] * 30_000, names=names)
    rig.rejected(lambda: rig.state_pub.publish(huge), 'joint_states',
                 '30000 names, 30000 positions, 30000 velocities: at most 64 each')
    rig.rejected(lambda: rig.joints_pub.publish(huge), '~/target_joints', '30000 names')
    q = (0.4, -0.6)
    np.testing.assert_allclose(rig.state(q, t_ns=5 * S), gravity(q), atol=1e-12)


def test_a_10_mb_frame_id_is_rejected_in_a_short_reason(rig_factory):
    rig = rig_factory(mode='cartesian')
    rig.state((0.3, 0.9), t_ns=S)
    big = pose(1.0, 0.0, frame_id='x' * 10_000_000)
    rig.rejected(lambda: rig.pose_pub.publish(big), '~/target_pose',
                 'frame_id of 10000000 characters is not base_link')
    wrench = rig.wrench(1.0, 0.0, frame_id='y' * 10_000_000)
    rig.rejected(lambda: rig.wrench_pub.publish(wrench), '~/target_wrench', 'frame_id of')
    assert max(len(r) for r in rig.controller.diagnostics.last_reason.values()) < 200
