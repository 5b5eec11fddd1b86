"""The dynamics simulator node: trajectories equal arm2r.dynamics.simulate, services, watchdog,
input rejection, parameters, start-up errors, and a second process over DDS.

Expected trajectories come from the numeric core (:func:`arm2r.dynamics.simulate`), which the
node must reproduce sample by sample; the node is never used to compute its own expectation.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import call_service, interrupt, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import SetBool, Trigger

from arm2r.dynamics import simulate
from arm2r.ros.dynamics_node import DynamicsNode
from arm2r.model import ArmParams
from arm2r.ros.common import ANSWER_LABEL, answer_label

NS = 1_000_000_000
Q0 = (0.3, 0.9)  # the documented default initial_positions
_ns_counter = itertools.count()
RELIABLE10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Probe(Node):
    """The test's side of the topics: records joint_states and /clock, answers with commands."""

    def __init__(self, context, namespace: str) -> None:
        super().__init__('probe', context=context, namespace=namespace)
        self.states: list[tuple[int, tuple, tuple, tuple]] = []
        self.names: list[list[str]] = []
        self.clock: list[int] = []
        #: answer(stamp_ns) -> list of commands (each a list of floats) to send for that state
        self.answer = None
        self.cmd_pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                             RELIABLE10)
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE10)
        self.create_subscription(Clock, '/clock', self._on_clock, RELIABLE10)
        self.srv = {
            'reset': self.create_client(Trigger, 'dynamics/reset'),
            'pause': self.create_client(SetBool, 'dynamics/pause'),
            'step': self.create_client(Trigger, 'dynamics/step'),
        }

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        self.states.append((stamp, tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)))
        self.names.append(list(msg.name))
        if self.answer is not None:
            for command in self.answer(stamp):
                self.send(command)

    def _on_clock(self, msg: Clock) -> None:
        self.clock.append(msg.clock.sec * NS + msg.clock.nanosec)

    def send(self, values) -> None:
        """Publish a command: a list of floats, or a ready Float64MultiArray."""
        if isinstance(values, Float64MultiArray):
            self.cmd_pub.publish(values)
            return
        msg = Float64MultiArray()
        msg.data = [float(v) for v in values]
        self.cmd_pub.publish(msg)


def call(executor, client, request, timeout: float = 5.0):
    result = call_service(executor, client, request, timeout)
    assert result is not None, f'no response from {client.srv_name} within {timeout} s'
    return result


def setup(executor, ros_context, **params):
    """A dynamics node and a probe in a fresh namespace, matched both ways."""
    namespace = f'/dyn_test_{os.getpid()}_{next(_ns_counter)}'
    probe = Probe(ros_context, namespace)
    executor.add_node(probe)
    node = DynamicsNode(context=ros_context, namespace=namespace,
                        parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    executor.add_node(node)
    js_pub = next(p for p in node.publishers if p.topic_name.endswith('/joint_states'))
    assert spin_until(executor, lambda: js_pub.get_subscription_count() > 0
                      and probe.cmd_pub.get_subscription_count() > 0)
    return node, probe


def reference(p: ArmParams, tau, n_periods: int, steps: int = 10, q0=Q0, qd0=(0.0, 0.0),
              method: str = 'rk4'):
    q, qd = simulate(p, np.array(q0), np.array(qd0), np.array(tau, dtype=float), 0.001,
                     n_periods * steps, method=method)
    return q[::steps], qd[::steps]


def assert_matches(states, t0_ns: int, q_ref, qd_ref, period_ns: int = 10_000_000) -> None:
    """Every recorded state at t0 + k period equals reference row k to 1e-9."""
    checked = 0
    for stamp, pos, vel, _ in states:
        k, rest = divmod(stamp - t0_ns, period_ns)
        if k < 0:
            continue
        assert rest == 0, f'stamp {stamp} is not on the publish grid'
        np.testing.assert_allclose(pos, q_ref[k], rtol=0, atol=1e-9, err_msg=f'q at k={k}')
        np.testing.assert_allclose(vel, qd_ref[k], rtol=0, atol=1e-9, err_msg=f'qd at k={k}')
        checked += 1
    assert checked >= len(q_ref) - 1


def stamps_of(states):
    return [s[0] for s in states]


def test_free_fall_in_lockstep_equals_simulate(executor, ros_context):
    # No controller: the lockstep timeout advances each period with zero torque.
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=0.001,
                        b1=0.1, fc2=0.05)
    n = 40
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= n * 10_000_000)
    stamps = stamps_of(probe.states)
    assert stamps == list(range(stamps[0], stamps[-1] + 1, 10_000_000)), 'a period was skipped'
    assert stamps[0] <= 10_000_000  # t = 0 published at start (seen unless before matching)
    q_ref, qd_ref = reference(ArmParams(b1=0.1, fc2=0.05), (0.0, 0.0), n)
    assert_matches(probe.states, 0, q_ref, qd_ref)
    assert all(s[3] == (0.0, 0.0) for s in probe.states)
    assert probe.names[0] == ['joint1', 'joint2']
    # the arm really fell (the comparison is not between two constant states)
    assert abs(probe.states[-1][1][0] - Q0[0]) > 0.05


def test_constant_torque_is_saturated_and_equals_simulate(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    command = (80.0, -3.0)  # tau1_max = 50 N m by default
    # Nothing advances before the reset (no answers, long timeout): the only earlier state is
    # t = 0, the reset state is at t0 = one period, and the probe answers from there on.
    t0 = 10**7
    probe.answer = lambda stamp: [command] if stamp >= t0 else []
    reset = call(executor, probe.srv['reset'], Trigger.Request())
    assert reset.success and 't = 0.01 s' in reset.message
    n = 30
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t0 + n * 10**7)
    after = [s for s in probe.states if s[0] >= t0]
    assert after[0][0] == t0 and after[0][1] == Q0 and after[0][3] == (0.0, 0.0)
    assert all(s[3] == (50.0, -3.0) for s in after[1:]), 'effort shows the saturated torque'
    q_ref, qd_ref = reference(ArmParams(), command, n)  # simulate saturates as the node must
    assert_matches(after, t0, q_ref, qd_ref)
    q_unsat, _ = simulate(ArmParams(tau1_max=1e3), np.array(Q0), np.zeros(2),
                          np.array(command), 0.001, 300)
    assert abs(q_unsat[-1][0] - q_ref[-1][0]) > 1e-3  # saturation made a difference


def test_clock_equals_stamps_and_time_is_monotonic_across_reset(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=0.001)
    assert spin_until(executor, lambda: len(probe.states) >= 15)
    reset = call(executor, probe.srv['reset'], Trigger.Request())
    assert reset.success and 'reset' in reset.message
    assert spin_until(executor, lambda: len(probe.states) >= 30)
    stamps = stamps_of(probe.states)
    assert all(b > a for a, b in itertools.pairwise(stamps)), 'stamps strictly increase'
    # the reset state (the only exact initial state after t = 0) is published one period after
    # the last state before it: time jumped forward by one period, never back
    i = next(i for i, s in enumerate(probe.states) if s[0] > 0 and s[1] == Q0)
    assert probe.states[i][2] == (0.0, 0.0) and probe.states[i][3] == (0.0, 0.0)
    assert i >= 14 and stamps[i] == stamps[i - 1] + 10**7
    assert probe.states[i - 1][1] != Q0
    assert stamps == list(range(stamps[0], stamps[-1] + 1, 10**7))
    # after the reset the arm falls again from the initial state, as from t = 0
    after = probe.states[i:]
    q_ref, qd_ref = reference(ArmParams(), (0.0, 0.0), len(after) - 1)
    assert_matches(after, stamps[i], q_ref, qd_ref)
    assert spin_until(executor, lambda: probe.clock and probe.clock[-1] >= stamps[-1])
    assert set(stamps) <= set(probe.clock)
    assert all(b > a for a, b in itertools.pairwise(probe.clock))


def test_clock_is_published_only_while_someone_subscribes(executor, ros_context):
    # /clock is volatile: a message nobody has matched reaches nobody, so none is made.
    namespace = f'/dyn_test_{os.getpid()}_{next(_ns_counter)}'
    node = DynamicsNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=0.002)])
    executor.add_node(node)
    clock_pub = next(p for p in node.publishers if p.topic_name == '/clock')
    published: list[int] = []
    publish = clock_pub.publish

    def recorded(msg: Clock) -> None:
        published.append(msg.clock.sec * NS + msg.clock.nanosec)
        publish(msg)
    clock_pub.publish = recorded
    # /clock is one topic for the whole domain: a process killed by an earlier test (or by a
    # session that held this domain before) stays a subscriber until its DDS lease ends (20 s
    # for Fast DDS), so wait for that, naming who subscribes if it does not end.
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() == 0, 30.0), \
        'subscribers on /clock: ' + ', '.join(
            f'{i.node_namespace}/{i.node_name}'
            for i in node.get_subscriptions_info_by_topic('/clock'))
    start = node.sim_time_ns
    assert spin_until(executor, lambda: node.sim_time_ns >= start + 20 * 10**7)
    assert published == [], f'{len(published)} /clock messages with no subscriber'
    probe = Probe(ros_context, namespace)  # subscribes /clock and joint_states
    executor.add_node(probe)
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() > 0)
    assert spin_until(executor, lambda: len(probe.clock) >= 10)
    assert published and set(probe.clock) <= set(published)
    # From then on one /clock with each state, stamped as the state.
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] > published[0])
    later = [s[0] for s in probe.states if s[0] > published[0]]
    assert later and set(later) <= set(published)


def test_pause_step_and_resume_free_running(executor, ros_context):
    node, probe = setup(executor, ros_context, real_time_factor=5.0)
    refused = call(executor, probe.srv['step'], Trigger.Request())
    assert not refused.success and 'not paused' in refused.message
    assert spin_until(executor, lambda: len(probe.states) >= 5)
    paused = call(executor, probe.srv['pause'], SetBool.Request(data=True))
    assert paused.success and node.paused
    # drain what was in flight, then nothing more arrives while paused
    spin_until(executor, lambda: False, timeout=0.1)
    count, t_pause = len(probe.states), node.sim_time_ns
    spin_until(executor, lambda: False, timeout=0.3)
    assert len(probe.states) == count and node.sim_time_ns == t_pause
    stepped = call(executor, probe.srv['step'], Trigger.Request())
    assert stepped.success
    assert spin_until(executor, lambda: len(probe.states) == count + 1)
    assert probe.states[-1][0] == t_pause + 10**7
    spin_until(executor, lambda: False, timeout=0.1)
    assert len(probe.states) == count + 1
    resumed = call(executor, probe.srv['pause'], SetBool.Request(data=False))
    assert resumed.success and not node.paused
    assert spin_until(executor, lambda: len(probe.states) >= count + 5)


def test_lockstep_command_received_while_paused_advances_at_unpause(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    assert call(executor, probe.srv['pause'], SetBool.Request(data=True)).success
    spin_until(executor, lambda: False, timeout=0.05)
    count, t = len(probe.states), node.sim_time_ns
    probe.send((3.0, -1.0))
    spin_until(executor, lambda: False, timeout=0.1)
    assert len(probe.states) == count and node.sim_time_ns == t, 'held, not integrated'
    assert call(executor, probe.srv['pause'], SetBool.Request(data=False)).success
    assert spin_until(executor, lambda: len(probe.states) == count + 1)
    assert probe.states[-1][0] == t + 10**7 and probe.states[-1][3] == (3.0, -1.0)
    spin_until(executor, lambda: False, timeout=0.1)
    assert len(probe.states) == count + 1, 'one answer, one period'


def test_watchdog_zeroes_torque_after_command_timeout_and_logs_once(executor, ros_context):
    # The silence is stepped with ~/step while paused, so sim time is independent of wall time.
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0,
                        command_timeout=0.05)
    logs: list[str] = []
    logger_name = node.get_logger().name
    rosout = probe.create_subscription(
        Log, '/rosout', lambda m: logs.append(m.msg) if m.name == logger_name else None,
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    assert spin_until(executor, lambda: rosout.get_publisher_count() > 0)
    t0, stop_ns = 10**7, 20 * 10**7  # answers from the reset state until 0.2 s, then silence
    probe.answer = lambda stamp: [(1.0, 0.5)] if t0 <= stamp < stop_ns else []
    assert call(executor, probe.srv['reset'], Trigger.Request()).success
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] == stop_ns)
    assert call(executor, probe.srv['pause'], SetBool.Request(data=True)).success

    def step_to(t_ns):
        while node.sim_time_ns < t_ns:
            assert call(executor, probe.srv['step'], Trigger.Request()).success
        assert spin_until(executor, lambda: probe.states[-1][0] == t_ns)

    step_to(stop_ns + 15 * 10**7)
    efforts = {s[0]: s[3] for s in probe.states}
    # the last command answered the state at stop - 1 period; it is held for command_timeout
    # (5 periods), then the torque is zero
    last_command = stop_ns - 10**7
    for k in range(1, 6):
        assert efforts[last_command + k * 10**7] == (1.0, 0.5), k
    for k in range(6, 16):
        assert efforts[last_command + k * 10**7] == (0.0, 0.0), k
    assert node.watchdog_timed_out
    assert spin_until(executor, lambda: any('watchdog: no valid command' in m for m in logs))
    spin_until(executor, lambda: False, timeout=0.1)
    assert len([m for m in logs if 'watchdog: no valid command' in m]) == 1, logs
    # commands resume: logged, torque back; a second silence is a second episode, logged again
    t_resume = node.sim_time_ns
    probe.send((2.0, 1.0))
    assert spin_until(executor, lambda: any('commands resumed' in m for m in logs))
    assert not node.watchdog_timed_out
    step_to(t_resume + 10 * 10**7)
    efforts = {s[0]: s[3] for s in probe.states}
    assert [efforts[t_resume + k * 10**7] for k in range(1, 7)] == [(2.0, 1.0)] * 5 + [(0, 0)]
    assert spin_until(executor, lambda: len(
        [m for m in logs if 'watchdog: no valid command' in m]) == 2)


def test_bad_commands_are_rejected_counted_and_change_nothing(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    command = (4.0, 2.0)
    bad = [[math.nan, 1.0], [1.0, math.inf], [-math.inf, 0.0], [1.0, 2.0, 3.0], [], [5.0]]
    t0 = 10**7  # the reset state (see test_constant_torque_is_saturated_and_equals_simulate)
    probe.answer = lambda stamp: bad + [command] if stamp >= t0 else []
    assert call(executor, probe.srv['reset'], Trigger.Request()).success
    n = 20
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t0 + n * 10**7)
    after = [s for s in probe.states if s[0] >= t0]
    # one advance per valid command only: every state on the grid, none skipped
    assert stamps_of(after) == list(range(t0, after[-1][0] + 1, 10**7))
    q_ref, qd_ref = reference(ArmParams(), command, n)
    assert_matches(after, t0, q_ref, qd_ref)
    assert all(s[3] == command for s in after[1:])
    rejections = node.diagnostics.rejections
    answered = len([s for s in probe.states if s[0] >= t0])
    topic = 'effort_controller/commands'
    assert rejections[f'{topic}: non-finite effort'] >= 3 * (answered - 1)
    assert rejections[f'{topic}: wrong length'] >= 2 * (answered - 1)
    assert rejections[f'{topic}: empty command'] >= answered - 1
    assert set(rejections) == {f'{topic}: {r}' for r in (
        'non-finite effort', 'wrong length', 'empty command')}
    # /diagnostics reports them
    _, values = latest_status(executor, probe, node)
    assert int(values['rejected_inputs']) >= 6 * (answered - 1)
    assert values['mode'] == 'lockstep' and values['watchdog'] == 'ok'
    assert int(values['physics_steps']) >= 10 * n
    assert float(values['sim_time']) >= n * 0.01 and 'real_time_factor' in values


def test_commands_rclpy_cannot_read_are_rejected_and_big_endian_ones_obeyed(executor,
                                                                            ros_context):
    """The command subscription takes the wire bytes (arm2r.wire): bytes that are no
    Float64MultiArray are one rejection; big-endian CDR, which arm2r.wire leaves to rclpy, is
    an ordinary untagged command."""
    import struct

    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    assert spin_until(executor, lambda: probe.states)
    count = len(probe.states)
    probe.cmd_pub.publish(b'\x00\x01\x00\x00\x05')
    topic = 'effort_controller/commands'
    assert spin_until(executor, lambda: node.diagnostics.rejections[f'{topic}: malformed message'])
    assert 'are not a Float64MultiArray in CDR' in \
        node.diagnostics.last_reason[f'{topic}: malformed message']
    assert len(probe.states) == count, 'a rejected command advanced the loop'
    # dims [], data_offset 0, data [3.0, -1.0], big-endian
    big_endian = (b'\x00\x00\x00\x00' + struct.pack('>III', 0, 0, 2) + bytes(4)
                  + struct.pack('>2d', 3.0, -1.0))
    probe.cmd_pub.publish(big_endian)
    assert spin_until(executor, lambda: len(probe.states) > count)
    assert probe.states[count][3] == (3.0, -1.0)


def _tagged(values, label: str) -> Float64MultiArray:
    msg = Float64MultiArray(data=[float(v) for v in values])
    msg.layout.dim = [MultiArrayDimension(label=label, size=2, stride=2)]
    return msg


def test_answer_tags_decide_which_command_advances_the_lockstep(executor, ros_context):
    """Tagged commands (ros_common.ANSWER_LABEL): only the answer to the state last published
    advances; one naming another stamp is held as the torque but advances nothing (counted as a
    late answer); a malformed tag is rejected like a NaN (counted, changes nothing); a first
    label that is no tag ('joints') leaves the command untagged."""
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    t0 = 10**7  # the reset state
    malformed = [ANSWER_LABEL, ANSWER_LABEL + 'abc', ANSWER_LABEL + '-5', ANSWER_LABEL + '1e9',
                 ANSWER_LABEL + '\u0661\u0662', ANSWER_LABEL + '9' * 21]

    def answer(stamp):
        msgs = [_tagged((99.0, 99.0), label) for label in malformed]
        msgs.append(_tagged((7.0, 7.0), answer_label(stamp - 10**7)))  # the state before
        msgs.append(_tagged((3.0, -1.0), answer_label(stamp)))
        return msgs if stamp >= t0 else []

    probe.answer = answer
    assert call(executor, probe.srv['reset'], Trigger.Request()).success
    n = 20
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t0 + n * 10**7)
    after = [s for s in probe.states if s[0] >= t0]
    # one advance per state (the tagged answer to it), every state on the grid
    assert [s[0] for s in after] == list(range(t0, after[-1][0] + 1, 10**7))
    assert all(s[3] == (3.0, -1.0) for s in after[1:])
    q_ref, qd_ref = reference(ArmParams(), (3.0, -1.0), n)
    assert_matches(after, t0, q_ref, qd_ref)
    rejections = node.diagnostics.rejections
    answered = len(after) - 1
    assert set(rejections) == {'effort_controller/commands: malformed answer tag'}
    assert rejections['effort_controller/commands: malformed answer tag'] >= \
        len(malformed) * answered
    assert node.simulator.late_answers >= answered

    # A first label that is not a tag: an ordinary (untagged) command, which advances.
    probe.answer = None
    spin_until(executor, lambda: False, 0.1)  # the answers still in flight
    before = len(probe.states)
    probe.cmd_pub.publish(_tagged((1.0, 1.0), 'joints'))
    assert spin_until(executor, lambda: len(probe.states) > before)
    assert probe.states[-1][3] == (1.0, 1.0)


class Intruder(Node):
    """A second controller next to the live one: answers every joint state, tagged with its
    own source and its own torques."""

    def __init__(self, context, namespace: str, source: str, torque) -> None:
        super().__init__('intruder', context=context, namespace=namespace)
        self.sent = 0
        self.pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands',
                                         RELIABLE10)

        def answer(msg: JointState) -> None:
            stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            self.pub.publish(_tagged(torque, answer_label(stamp, source)))
            self.sent += 1

        self.create_subscription(JointState, 'joint_states', answer, RELIABLE10)


def test_a_second_controller_is_refused_and_named_in_an_error(executor, ros_context):
    """Two tagged controllers answer every state in lockstep: the simulator obeys the first
    (the trajectory of its torques alone), refuses the other's commands, and /diagnostics goes
    ERROR naming both publishers within 1 s of the second one appearing."""
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    live, command = '/live_controller#0a1b2c3d', (3.0, -1.0)
    t0 = 10**7  # the reset state
    probe.answer = lambda stamp: [_tagged(command, answer_label(stamp, live))] \
        if stamp >= t0 else []
    name = node.get_fully_qualified_name()
    errors = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: errors.extend(
        st for st in m.status if st.name == name and st.level == DiagnosticStatus.ERROR), 10)
    assert call(executor, probe.srv['reset'], Trigger.Request()).success
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t0 + 10**8)
    assert errors == []

    intruder = Intruder(ros_context, probe.get_namespace(), '/torque_controller#ffff0000',
                        (50.0, 25.0))
    executor.add_node(intruder)
    assert spin_until(executor, lambda: intruder.pub.get_subscription_count() > 0)
    ns = probe.get_namespace()
    sources = (f"another commanding source: '/torque_controller#ffff0000' refused, '{live}' "
               'obeyed')
    graph = [f'graph: 2 publishers on {ns}/effort_controller/commands, which must have one: '
             f'{a}, {b}' for a, b in ((f'{ns}/probe', f'{ns}/intruder'),
                                      (f'{ns}/intruder', f'{ns}/probe'))]
    # the commands name their sources, the graph the publishing nodes
    assert spin_until(executor, lambda: any(sources in st.message for st in errors),
                      timeout=1.0), 'no ERROR naming both sources within 1 s'
    assert spin_until(executor, lambda: any(g in st.message for st in errors for g in graph),
                      timeout=1.0), 'no ERROR naming both publishers within 1 s'
    n = 40
    assert spin_until(executor, lambda: probe.states[-1][0] >= t0 + n * 10**7
                      and intruder.sent >= 20)
    after = [s for s in probe.states if s[0] >= t0]
    assert [s[0] for s in after] == list(range(t0, after[-1][0] + 1, 10**7))
    assert all(s[3] == command for s in after[1:]), 'only the first controller is obeyed'
    q_ref, qd_ref = reference(ArmParams(), command, len(after) - 1)
    assert_matches(after, t0, q_ref, qd_ref)
    refused = node.diagnostics.rejections['effort_controller/commands: another commanding source']
    assert refused >= 20 and node.simulator.other_source_commands == refused
    _, values = latest_status(executor, probe, node)
    assert values['commanding_source'] == live
    assert '/torque_controller#ffff0000' in values[
        'last[effort_controller/commands: another commanding source]']


def test_runtime_limits_that_exclude_the_state_are_refused(executor, ros_context):
    """q2_max below the current q2 (with initial_positions inside it, so the config alone is
    valid): refused with the joint, the state and the limit; the arm moves on unchanged."""
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    assert call(executor, probe.srv['pause'], SetBool.Request(data=True)).success
    before = node.config
    result = node.set_parameters_atomically([Parameter('q2_max', value=0.5),
                                             Parameter('initial_positions', value=[0.3, 0.2])])
    assert not result.successful
    assert result.reason.startswith("parameter 'q2_max' = 0.5 rad would put the current joint 2 "
                                    'position 0.9 rad outside the joint limits')
    assert node.config is before and node.get_parameter('q2_max').value == math.pi
    probe.states.clear()
    for _ in range(3):
        assert call(executor, probe.srv['step'], Trigger.Request()).success
    assert spin_until(executor, lambda: len(probe.states) == 3)
    q_ref, qd_ref = reference(ArmParams(), (0.0, 0.0), 3)
    assert_matches(probe.states, 0, q_ref, qd_ref)
    # a limit that keeps the state inside is accepted
    assert node.set_parameters([Parameter('q2_max', value=1.0)])[0].successful


class Guarded:
    """A sequence of ``n`` elements that counts the elements read and refuses iteration: a
    handler that reads more than a fixed few of a huge array fails the test."""

    def __init__(self, n: int, items=()) -> None:
        self.n = n
        self.items = list(items)
        self.reads = 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        self.reads += 1
        return self.items[i] if i < len(self.items) else 0.0

    def __iter__(self):
        raise AssertionError('iterated over a huge array')


def test_a_huge_command_costs_a_fixed_number_of_element_reads(executor, ros_context):
    """10^5 efforts: rejected by len(data) alone; 10^5 dims: only dims[0] read (the tag). The
    message handler is what the wire form falls back to for so long a sequence (arm2r.wire)."""
    from types import SimpleNamespace

    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    data = Guarded(10**5)
    dims = Guarded(10**5, [MultiArrayDimension(label='x')])
    node.on_command(SimpleNamespace(data=data, layout=SimpleNamespace(dim=dims)))
    assert data.reads == 0
    assert node.diagnostics.last_reason['effort_controller/commands: wrong length'] == \
        'wrong length: expected 2 efforts [tau1, tau2], got 100000'
    dims = Guarded(10**5, [MultiArrayDimension(label=answer_label(0, '/c#1'), size=2,
                                               stride=2)])
    data = Guarded(2, [1.0, 2.0])
    node.on_command(SimpleNamespace(data=data, layout=SimpleNamespace(dim=dims)))
    assert dims.reads == 1 and data.reads == 2
    assert node.sim_time_ns == 10**7 and node.simulator.tau1 == 1.0, 'the tag was read'

    # the same over DDS: real messages of 10^5 elements
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] == 10**7)
    count = len(probe.states)
    probe.send(Float64MultiArray(data=[0.0] * 10**5))
    huge = _tagged((4.0, 5.0), answer_label(10**7, '/c#1'))
    huge.layout.dim += [MultiArrayDimension(label='x' * 10, size=1, stride=1)] * (10**5 - 1)
    probe.send(huge)
    assert spin_until(executor, lambda: len(probe.states) > count)
    assert probe.states[-1][0] == 2 * 10**7 and probe.states[-1][3] == (4.0, 5.0)
    assert node.diagnostics.rejections['effort_controller/commands: wrong length'] == 2


def test_hard_stop_at_q2_limit(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0,
                        q2_max=1.2, tau2_max=100.0)
    command = (0.0, 100.0)
    t0 = 10**7  # the reset state (see test_constant_torque_is_saturated_and_equals_simulate)
    probe.answer = lambda stamp: [command] if stamp >= t0 else []
    assert call(executor, probe.srv['reset'], Trigger.Request()).success
    n = 40
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t0 + n * 10**7)
    after = [s for s in probe.states if s[0] >= t0]
    assert all(math.isfinite(v) for s in after for v in s[1] + s[2] + s[3])
    assert all(s[1][1] <= 1.2 for s in after)
    at_stop = [s for s in after if s[1][1] == 1.2]
    assert len(at_stop) > 10, 'q2 reached the stop and stayed'
    assert all(s[2][1] == 0.0 for s in at_stop), 'the outward velocity is zeroed'
    q_ref, qd_ref = reference(ArmParams(q2_max=1.2, tau2_max=100.0), command, n)
    assert_matches(after, t0, q_ref, qd_ref)


def test_runtime_parameters_rejected_or_applied_from_the_next_step(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0)
    assert call(executor, probe.srv['pause'], SetBool.Request(data=True)).success
    before = node.config
    for name, value, reason in [
            ('dt', -1.0, ''), ('dt', 0.0, ''),
            ('publish_rate', 1e7, ''), ('publish_rate', 300.0, 'whole number'),
            ('l1', -0.5, ''), ('r1', 5.0, "'r1'"),
            ('initial_positions', [0.3, 4.0], 'outside its limits'),
            ('integrator', 'euler', 'not one of'), ('command_timeout', math.nan, ''),
            ('joint_names', ['a', 'b'], ''), ('publish_clock', False, '')]:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, (name, value)
        assert result.reason and reason in result.reason, (name, value, result.reason)
    assert node.config == before
    assert node.get_parameter('dt').value == 0.001
    assert node.get_parameter('l1').value == 1.0

    # accepted: the model change acts from the next step
    probe.states.clear()
    for _ in range(5):
        assert call(executor, probe.srv['step'], Trigger.Request()).success
    assert node.set_parameters([Parameter('m2', value=2.0), Parameter('b1', value=0.3)])[0] \
        .successful
    assert node.config.arm.m2 == 2.0 and node.config.arm.I2 == pytest.approx(2.0 * 0.8**2 / 12)
    for _ in range(5):
        assert call(executor, probe.srv['step'], Trigger.Request()).success
    assert spin_until(executor, lambda: len(probe.states) == 10)
    q_a, qd_a = reference(ArmParams(), (0.0, 0.0), 5)
    q_b, qd_b = reference(ArmParams(m2=2.0, b1=0.3), (0.0, 0.0), 5, q0=q_a[5], qd0=qd_a[5])
    t0 = probe.states[0][0] - 10**7
    np.testing.assert_allclose([s[1] for s in probe.states],
                               np.vstack([q_a[1:], q_b[1:]]), rtol=0, atol=1e-9)
    np.testing.assert_allclose([s[2] for s in probe.states],
                               np.vstack([qd_a[1:], qd_b[1:]]), rtol=0, atol=1e-9)
    assert stamps_of(probe.states) == [t0 + k * 10**7 for k in range(1, 11)]


def latest_status(executor, probe, node):
    """The node's /diagnostics status (published on demand, received by the probe)."""
    got = []
    sub = probe.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
    assert spin_until(executor, lambda: sub.get_publisher_count() > 0)
    node.diagnostics.publish()
    name = node.get_fully_qualified_name()
    assert spin_until(executor, lambda: any(st.name == name for d in got for st in d.status))
    probe.destroy_subscription(sub)
    status = [st for d in got for st in d.status if st.name == name][-1]
    return status, {kv.key: kv.value for kv in status.values}


def test_mode_and_rate_changes_at_runtime(executor, ros_context):
    node, probe = setup(executor, ros_context, real_time_factor=5.0)
    assert spin_until(executor, lambda: len(probe.states) >= 3)
    # free-running -> lockstep (long timeout): nothing advances without a command
    assert node.set_parameters([Parameter('lockstep', value=True),
                                Parameter('lockstep_timeout', value=10.0)])[0].successful
    spin_until(executor, lambda: False, timeout=0.1)
    count, t = len(probe.states), node.sim_time_ns
    spin_until(executor, lambda: False, timeout=0.3)
    assert len(probe.states) == count
    # a new publish period (50 Hz = 20 physics steps) from the next period on
    assert node.set_parameters([Parameter('publish_rate', value=50.0)])[0].successful
    probe.send((0.0, 0.0))
    assert spin_until(executor, lambda: len(probe.states) == count + 1)
    assert probe.states[-1][0] == t + 2 * 10**7
    spin_until(executor, lambda: False, timeout=0.1)
    assert len(probe.states) == count + 1, 'one command, one period'
    # back to free-running: the pacer runs again
    assert node.set_parameters([Parameter('lockstep', value=False)])[0].successful
    assert spin_until(executor, lambda: len(probe.states) >= count + 4)
    stamps = stamps_of(probe.states[count:])
    # on the new 20 ms grid (a tick more than a period late skips the missed slots' states)
    assert all(b > a and (b - a) % (2 * 10**7) == 0 for a, b in itertools.pairwise(stamps))


def test_free_running_after_a_stall_publishes_the_latest_slot_once(executor, ros_context):
    """The executor stalls for 0.1 s (10 periods of 10 ms at real time): the next tick
    publishes one state, stamped with its slot, its physics integrated through the missed
    slots, whose states are never published (docs/NODES.md#dynamics, catch-up rule)."""
    node, probe = setup(executor, ros_context, command_timeout=100.0)  # free fall, 100 Hz
    assert spin_until(executor, lambda: len(probe.states) >= 3)
    t_before = node.sim_time_ns
    time.sleep(0.1)  # no spin: no tick runs
    assert spin_until(executor, lambda: node.sim_time_ns > t_before)
    t_after = node.sim_time_ns
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= t_after)
    spin_until(executor, lambda: False, timeout=0.1)
    assert t_after - t_before >= 9 * 10**7, 'the sim time kept up with the wall time'
    assert [s[0] for s in probe.states if t_before < s[0] <= t_after] == [t_after]
    k = t_after // 10**7
    q_ref, qd_ref = reference(ArmParams(), (0.0, 0.0), k)
    state = next(s for s in probe.states if s[0] == t_after)
    np.testing.assert_allclose(state[1], q_ref[k], rtol=0, atol=1e-9)
    np.testing.assert_allclose(state[2], qd_ref[k], rtol=0, atol=1e-9)


def test_a_pace_the_machine_cannot_keep_is_a_warning(executor, ros_context):
    """1 kHz at 1000x real time is 10^6 periods per wall second, beyond any Python process:
    the pace ticks stay short enough for /diagnostics to go on, and it goes WARN naming the
    achieved and the configured factor."""
    node, probe = setup(executor, ros_context, real_time_factor=1000.0, publish_rate=1000.0)
    name = node.get_fully_qualified_name()
    got = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: got.extend(
        st for st in m.status if st.name == name), 10)
    assert spin_until(executor, lambda: any(
        'real-time factor' in st.message for st in got), timeout=10.0), [st.message for st in got]
    status = next(st for st in got if 'real-time factor' in st.message)
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == DiagnosticStatus.WARN
    assert f"real-time factor {values['real_time_factor']} is below 90 % of real_time_factor " \
        '1000.0' in status.message
    assert float(values['real_time_factor']) < 900.0


def test_diverging_physics_publishes_nothing_and_pauses(executor, ros_context, monkeypatch):
    # The hard stops and the rest lock keep even absurd models finite now, so the divergence is
    # injected: the core kernel raises (as it does for a non-finite state) from its 15th call.
    from arm2r import dynamics as core

    real_step = core.physics_step_scalar
    calls = []

    def diverging_step(*args, **kwargs):
        calls.append(1)
        if len(calls) > 15:
            raise ValueError('the state diverged (injected by the test)')
        return real_step(*args, **kwargs)

    monkeypatch.setattr(core, 'physics_step_scalar', diverging_step)
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=10.0, dt=0.01,
                        publish_rate=10.0)
    assert call(executor, probe.srv['pause'], SetBool.Request(data=True)).success
    probe.send((1e6, -1e6))
    spin_until(executor, lambda: False, timeout=0.1)
    results = [call(executor, probe.srv['step'], Trigger.Request()) for _ in range(3)]
    assert not all(r.success for r in results)
    failed = next(r for r in results if not r.success)
    assert 'failed' in failed.message
    spin_until(executor, lambda: False, timeout=0.1)
    assert all(math.isfinite(v) for s in probe.states for v in s[1] + s[2] + s[3])
    good = sum(r.success for r in results)
    assert max(stamps_of(probe.states)) == good * 10**8  # nothing after the failed period
    assert node.paused and node.sim_time_ns == good * 10**8
    status, values = latest_status(executor, probe, node)
    assert status.level == DiagnosticStatus.ERROR and int(values['internal_errors']) >= 1


def test_symplectic_euler_integrator_equals_simulate(executor, ros_context):
    node, probe = setup(executor, ros_context, lockstep=True, lockstep_timeout=0.001,
                        integrator='symplectic_euler', dt=0.002, publish_rate=50.0)
    n = 10
    assert spin_until(executor, lambda: probe.states and probe.states[-1][0] >= n * 2 * 10**7)
    q, qd = simulate(ArmParams(), np.array(Q0), np.zeros(2), np.zeros(2), 0.002, n * 10,
                     method='symplectic_euler')
    assert_matches(probe.states, 0, q[::10], qd[::10], period_ns=2 * 10**7)


def _run(args, timeout=30.0):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


@pytest.mark.parametrize('param, message', [
    ('dt:=-1.0', 'dt'), ('publish_rate:=300.0', 'whole number'),
    ('initial_positions:=[0.0,5.0]', 'outside its limits')])
def test_invalid_start_up_parameter_exits_1_with_one_line(param, message):
    code = ('import sys; from arm2r.ros.dynamics_node import main; '
            f'sys.exit(main(["dynamics_node", "--ros-args", "-p", "{param}"]))')
    result = _run(['-c', code])
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0] and 'Traceback' not in result.stderr


def test_help_exits_0_and_lists_parameters():
    result = _run(['-m', 'arm2r.ros.dynamics_node', '--help'])
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout
    for name in ('publish_rate', 'lockstep_timeout', 'command_timeout', 'integrator', 'l1'):
        assert name in result.stdout


def test_second_process_over_dds(executor, ros_context):
    namespace = f'/dyn_xproc_{os.getpid()}'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'arm2r.ros.dynamics_node', '--ros-args', '-r', f'__ns:={namespace}',
         '--params-file', os.path.join(REPO, 'config', 'arm2r.yaml'),
         '-p', 'real_time_factor:=2.0'],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe = Probe(ros_context, namespace)
        executor.add_node(probe)
        # States flowing first: the reset service can match before joint_states does, and the
        # state published at the reset would then reach nobody (a CI failure under load).
        assert spin_until(executor, lambda: probe.states, 20.0), 'no joint state received'
        reset = call(executor, probe.srv['reset'], Trigger.Request(), timeout=20.0)
        assert reset.success
        assert spin_until(executor, lambda: any(s[1] == Q0 for s in probe.states), 5.0), \
            f'no state at {Q0} after the reset; the last: {probe.states[-3:]}'
        assert spin_until(executor, lambda: len(probe.states) >= 5 and len(probe.clock) >= 5)
        assert spin_until(executor, lambda: probe.clock[-1] >= probe.states[-1][0])
        # /clock and joint_states match independently: compare from the first clock seen
        assert {t for t in stamps_of(probe.states) if t >= probe.clock[0]} <= set(probe.clock)
        get = probe.create_client(GetParameters, f'{namespace}/dynamics/get_parameters')
        set_ = probe.create_client(SetParameters, f'{namespace}/dynamics/set_parameters')
        values = call(executor, get, GetParameters.Request(names=['b1', 'real_time_factor']),
                      timeout=20.0).values
        # b1 from the YAML's /** section (default 0.0), real_time_factor from -p
        assert [v.double_value for v in values] == [0.05, 2.0]
        ok, bad = call(executor, set_, SetParameters.Request(parameters=[
            Parameter('b1', value=0.2).to_parameter_msg(),
            Parameter('dt', value=-1.0).to_parameter_msg()]), timeout=20.0).results
        assert ok.successful and not bad.successful and bad.reason
        values = call(executor, get, GetParameters.Request(names=['b1', 'dt']),
                      timeout=20.0).values
        assert [v.double_value for v in values] == [0.2, 0.001]
    finally:
        stderr = interrupt(proc)
    assert proc.returncode == 0, stderr
    assert 'Traceback' not in stderr


def test_lockstep_loop_started_before_its_controller_does_not_stall(executor, ros_context):
    """The first state goes out before the controller exists; its timeout must not make every
    later answer count as 'late' (each cycle would then wait for the timeout: a stall)."""
    from arm2r.ros.torque_controller_node import TorqueControllerNode

    dynamics = DynamicsNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=0.5)])
    executor.add_node(dynamics)
    controller = TorqueControllerNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True)])
    executor.add_node(controller)
    # 300 periods: with a stall each one would wait 0.5 s (150 s); the spin budget is 60 s
    assert spin_until(executor, lambda: dynamics.sim_time_ns >= 3 * 10**9, timeout=60.0)
    # only the start-up state (and at most a rare scheduling hiccup) timed out
    assert dynamics.simulator.lockstep_timeouts <= 3
    assert controller.commands_published >= 299


def test_ros_common_docstring_examples_hold():
    """The examples in ros_common (the answer tag helpers among them) run as written."""
    import doctest

    from arm2r.ros import common as ros_common

    result = doctest.testmod(ros_common)
    assert result.attempted >= 4 and result.failed == 0
