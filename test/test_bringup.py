"""Bringup: the three nodes wired together move the simulated arm to a requested pose.

In-process (one executor, lockstep), namespaced, parameter precedence, the executable in a
subprocess driven from this process over DDS (the cross-process bar). The launch files are
tested in test_launch.py.
The end effector is measured from joint_states with the closed-form FK written here.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from helpers import fk_by_hand
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import call_service, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from arm2r.ros import bringup
from arm2r.ros.common import stamp_to_ns

REPO = Path(__file__).resolve().parents[1]
L1, L2 = 1.0, 0.8  # config/arm2r.yaml
Q0 = (0.3, 0.9)  # the dynamics node's default initial_positions
NS = 1_000_000_000
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
TARGET = (1.2, 0.6)
#: The arm must be within 1 mm of a reachable target by this sim time after the request.
SETTLE_SIM_S = 6.0


def distance_to(state: JointState, target) -> float:
    q = dict(zip(state.name, state.position, strict=True))
    x, y = fk_by_hand(L1, L2, (q['joint1'], q['joint2']))
    return math.hypot(x - target[0], y - target[1])


class Operator(Node):
    """What a user does: request poses, watch joint_states and the IK answers."""

    def __init__(self, context, namespace: str = '') -> None:
        super().__init__('operator', context=context, namespace=namespace or None)
        self.states: list[JointState] = []
        self.answers: list[JointState] = []
        self.clock: list[int] = []
        self.request_pub = self.create_publisher(PoseStamped, 'kinematics/ik_request', RELIABLE)
        self.create_subscription(JointState, 'joint_states', self.states.append, RELIABLE)
        self.create_subscription(JointState, 'kinematics/ik_solution', self.answers.append,
                                 RELIABLE)
        self.create_subscription(
            Clock, '/clock', lambda m: self.clock.append(stamp_to_ns(m.clock)), RELIABLE)

    def request(self, x: float, y: float) -> None:
        msg = PoseStamped()
        msg.header.frame_id = 'base_link'
        msg.pose.position.x, msg.pose.position.y = float(x), float(y)
        msg.pose.orientation.w = 1.0
        self.request_pub.publish(msg)

    def sim_now(self) -> int:
        return stamp_to_ns(self.states[-1].header.stamp) if self.states else -1


def _wait(executor, predicate, timeout: float, what: str) -> None:
    assert spin_until(executor, predicate, timeout), f'timed out waiting for {what}'


def _move_and_measure(executor, operator: Operator, target) -> int:
    """Request ``target`` and return the sim time (ns after the request) the arm got within 1 mm.

    Then let it run 0.5 s (sim) more and check it stays within 1 mm.
    """
    _wait(executor, lambda: operator.states, 10.0, 'joint_states')
    _wait(executor, lambda: operator.request_pub.get_subscription_count() > 0, 10.0, 'matching')
    start = operator.sim_now()
    operator.request(*target)
    _wait(executor, lambda: operator.states and distance_to(operator.states[-1], target) < 1e-3
          or operator.sim_now() - start > SETTLE_SIM_S * NS, 60.0, 'the arm to move')
    reached = operator.sim_now() - start
    assert distance_to(operator.states[-1], target) < 1e-3, (
        f'end effector {distance_to(operator.states[-1], target):.4f} m from the target after '
        f'{reached / NS:.2f} s of sim time')
    _wait(executor, lambda: operator.sim_now() - start > reached + NS // 2, 30.0, 'settling')
    assert distance_to(operator.states[-1], target) < 1e-3
    answers = [a for a in operator.answers if len(a.position)]
    assert answers and fk_by_hand(L1, L2, answers[-1].position) == pytest.approx(target, abs=1e-9)
    return reached


def _build(executor, ros_context, **kwargs):
    nodes = bringup.build_nodes(context=ros_context, **kwargs)
    for node in nodes:
        executor.add_node(node)
    return nodes


# ----------------------------------------------------------------------------- in process

def test_lockstep_ik_request_moves_the_arm_there(executor, ros_context):
    dynamics, kinematics, controller = _build(executor, ros_context, lockstep=True)
    assert dynamics.get_parameter('lockstep').value is True
    assert dynamics.get_parameter('use_sim_time').value is False
    assert kinematics.get_parameter('use_sim_time').value is True
    assert controller.get_parameter('use_sim_time').value is True
    assert controller.get_parameter('mode').value == 'joint'
    operator = Operator(ros_context)
    executor.add_node(operator)
    # with no request the controller holds the initial pose against gravity
    _wait(executor, lambda: operator.sim_now() >= NS // 2, 30.0, '0.5 s of sim time')
    held = dict(zip(operator.states[-1].name, operator.states[-1].position, strict=True))
    assert (held['joint1'], held['joint2']) == pytest.approx(Q0, abs=5e-3)
    reached = _move_and_measure(executor, operator, TARGET)
    assert 0 < reached <= SETTLE_SIM_S * NS
    # /clock is the joint_states time base
    assert operator.clock and max(operator.clock) >= stamp_to_ns(operator.states[0].header.stamp)

    # an unreachable request: empty answer, the arm stays where it is
    count = len(operator.answers)
    operator.request(3.0, 0.0)
    _wait(executor, lambda: len(operator.answers) > count, 10.0, 'the IK answer')
    assert len(operator.answers[-1].position) == 0
    assert kinematics.ik_unsolved['beyond_reach'] == 1
    start = operator.sim_now()
    _wait(executor, lambda: operator.sim_now() - start > NS // 2, 30.0, 'sim time')
    assert distance_to(operator.states[-1], TARGET) < 1e-3


def _record_answers(controller, tagged: bool = True) -> dict[int, tuple[float, float]]:
    """Wrap the controller's command publisher: {stamp of the joint state answered: command}.
    ``tagged=False`` strips the answer tag (an untagged controller, as another one would be)."""
    answers: dict[int, tuple[float, float]] = {}
    publish = controller._command_pub.publish

    def recording(data: bytes) -> None:  # the node publishes the command's CDR bytes
        msg = deserialize_message(data, Float64MultiArray)
        answers[controller.controller.now_ns] = (msg.data[0], msg.data[1])
        if not tagged:
            msg.layout.dim = []
            data = serialize_message(msg)
        publish(data)

    controller._command_pub.publish = recording
    return answers


def _misaligned(states: list[JointState], answers, period_ns: int) -> list[int]:
    """Stamps of states whose applied effort is not the answer to the state one period before
    (an aligned lockstep loop integrates each period with the answer to its first state)."""
    bad = []
    for state in states:
        stamp = stamp_to_ns(state.header.stamp)
        answer = answers.get(stamp - period_ns)
        if answer is None or tuple(state.effort) != answer:
            bad.append(stamp)
    return bad


def _aligned_running_loop(executor, ros_context, tagged: bool):
    """Bringup in lockstep, the arm moving to TARGET, checked aligned over 0.5 s of sim time:
    returns the simulator, the operator, the recorded answers and the publish period.

    Once the loop runs, lockstep_timeout 5 s: on a loaded machine the default 50 ms can run out
    before an answer (seen once in a test loop), and the period it integrates without its answer
    is a misalignment the checks count; no timeout is part of what is tested here. (At start-up
    the default is kept: the first state goes out before the controller exists.)"""
    dynamics, _kinematics, controller = _build(executor, ros_context, lockstep=True)
    period = dynamics.config.period_ns
    answers = _record_answers(controller, tagged)
    operator = Operator(ros_context)
    executor.add_node(operator)
    _wait(executor, lambda: operator.sim_now() >= NS // 2, 30.0, '0.5 s of sim time')
    assert dynamics.set_parameters([Parameter('lockstep_timeout', value=5.0)])[0].successful
    operator.request(*TARGET)  # moving: every answer differs from the one before
    start = len(operator.states)
    _wait(executor, lambda: operator.sim_now() >= NS, 30.0, '1 s of sim time')
    running = operator.states[start + 1:]
    assert len(running) > 20 and not _misaligned(running, answers, period)
    return dynamics, operator, answers, period


def test_lockstep_pause_reset_resume_keeps_an_untagged_loop_aligned(executor, ros_context):
    """The README's advice for a reset in lockstep with an untagged controller (pause, reset,
    resume): every period after the resume is integrated with the controller's answer to the
    state that starts it, as before the reset: no period of extra loop delay (which a reset in a
    running untagged loop adds: the answer to the replaced state then advances the loop too)."""
    _dynamics, operator, answers, period = _aligned_running_loop(executor, ros_context, False)
    pause = operator.create_client(SetBool, '/dynamics/pause')
    reset = operator.create_client(Trigger, '/dynamics/reset')
    assert _call(executor, pause, SetBool.Request(data=True)).success
    assert _call(executor, reset, Trigger.Request()).success
    spin_until(executor, lambda: False, 0.2)  # every answer in flight arrives while paused
    seen = len(operator.states)
    assert _call(executor, pause, SetBool.Request(data=False)).success
    _wait(executor, lambda: len(operator.states) > seen + 100, 30.0, '100 states after resume')
    resumed = operator.states[seen + 1:]
    assert not _misaligned(resumed, answers, period)
    # (the first state after the resume, too: integrated with the answer to the reset state)
    first = operator.states[seen]
    assert tuple(first.effort) == answers[stamp_to_ns(first.header.stamp) - period]


def test_lockstep_reset_in_a_running_loop_keeps_it_aligned(executor, ros_context):
    """A ~/reset while the loop runs publishes the reset state over an unanswered one; the
    controller's answer to that replaced state is tagged with its stamp, so it does not advance
    the simulator: every period after the reset is integrated with the answer to its own first
    state (an untagged answer would shift the loop by one period for good)."""
    dynamics, operator, answers, period = _aligned_running_loop(executor, ros_context, True)
    reset = operator.create_client(Trigger, '/dynamics/reset')
    for _ in range(3):
        _wait(executor, reset.service_is_ready, 10.0, 'the reset service')
        future = reset.call_async(Trigger.Request())
        _wait(executor, future.done, 10.0, 'the reset')
        seen = len(operator.states)
        _wait(executor, lambda s=seen: len(operator.states) > s + 100, 30.0, '100 more states')
        assert not _misaligned(operator.states[seen + 1:], answers, period)
    assert dynamics.simulator.resets == 3


def test_namespaced_bringup_uses_the_same_relative_wiring(executor, ros_context):
    nodes = _build(executor, ros_context, lockstep=True, namespace='/left_arm')
    assert [n.get_fully_qualified_name() for n in nodes] == [
        '/left_arm/dynamics', '/left_arm/kinematics', '/left_arm/torque_controller']
    # the YAML's /** section reached all three under the namespace (b1: 0.05, default 0.0)
    assert all(n.get_parameter('b1').value == 0.05 for n in nodes)
    operator = Operator(ros_context, namespace='/left_arm')
    executor.add_node(operator)
    target = (-0.4, 1.3)
    _move_and_measure(executor, operator, target)
    # the remapped joint target stayed inside the namespace, and so did the commands
    subscribed = {t for t, _ in nodes[2].get_subscriber_names_and_types_by_node(
        'torque_controller', '/left_arm')}
    published = {t for t, _ in nodes[2].get_publisher_names_and_types_by_node(
        'torque_controller', '/left_arm')}
    assert '/left_arm/kinematics/ik_solution' in subscribed
    assert '/left_arm/torque_controller/target_joints' not in subscribed
    assert '/left_arm/effort_controller/commands' in published


def test_user_parameters_win_over_the_package_yaml(ros_context, tmp_path):
    user = tmp_path / 'mine.yaml'
    user.write_text('/**:\n  ros__parameters:\n    l2: 0.7\n'
                    'kinematics:\n  ros__parameters:\n    branch: up\n')
    nodes = bringup.build_nodes(
        context=ros_context, ros_args=['--params-file', str(user), '-p', 'dynamics:dt:=0.002'],
        overrides={'torque_controller': {'kp': [80.0, 40.0]}, '/**': {'b2': 0.1}})
    try:
        dynamics, kinematics, controller = nodes
        assert [n.get_parameter('l2').value for n in nodes] == [0.7, 0.7, 0.7]
        assert [n.get_parameter('b2').value for n in nodes] == [0.1, 0.1, 0.1]
        assert [n.get_parameter('b1').value for n in nodes] == [0.05, 0.05, 0.05]  # package
        assert kinematics.get_parameter('branch').value == 'up'
        assert dynamics.get_parameter('dt').value == 0.002
        assert list(controller.get_parameter('kp').value) == [80.0, 40.0]
        assert kinematics.config.arm.l2 == 0.7
    finally:
        for node in nodes:
            node.destroy_node()


def test_invalid_parameter_fails_cleanly_and_builds_nothing(ros_context):
    with pytest.raises(ValueError, match='branch'):
        bringup.build_nodes(context=ros_context, overrides={'kinematics': {'branch': 'left'}})
    with pytest.raises(ValueError, match='unknown node'):
        bringup.build_nodes(context=ros_context, overrides={'kinematic': {'branch': 'up'}})


def test_config_file_and_ros_arguments():
    assert bringup.config_file() == REPO / 'config' / 'arm2r.yaml'
    argv = ['bringup', '--lockstep', '--ros-args', '-p', 'a:=1', '--', 'x', '--ros-args', '-r',
            '__ns:=/n']
    assert bringup.ros_arguments(argv) == ['-p', 'a:=1', '-r', '__ns:=/n']


# ----------------------------------------------------------------------------- executable

def _bringup_cmd(*args: str) -> list[str]:
    return [sys.executable, '-m', 'arm2r.ros.bringup', *args]


def test_help_exits_0():
    result = subprocess.run(_bringup_cmd('--help'), capture_output=True, text=True, timeout=60,
                            cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout.lower() and '--lockstep' in result.stdout
    assert 'kinematics/ik_request' in result.stdout


def test_invalid_start_up_parameter_is_one_line_exit_1():
    result = subprocess.run(_bringup_cmd('--ros-args', '-p', 'kinematics:branch:=left'),
                            capture_output=True, text=True, timeout=60, cwd=REPO)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error:') and 'branch' in lines[0], lines


def _call(executor, client, request, timeout: float = 10.0):
    result = call_service(executor, client, request, timeout)
    assert result is not None, f'no response from {client.srv_name} within {timeout} s'
    return result


def test_bringup_process_driven_from_another_process(executor, ros_context):
    """The executable runs in its own process; this one requests, watches, resets, configures.

    In lockstep: the closed loop inside the bringup process then runs on sim time whatever the
    machine's load (free-running at 4x real time, a starved process applies each command
    several periods late and the arm swung at saturated torque in CI-like runs at load 7-8);
    the user's -p still has to reach the node."""
    process = subprocess.Popen(
        _bringup_cmd('--lockstep', '--ros-args', '-p', 'dynamics:real_time_factor:=4.0'),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        operator = Operator(ros_context)
        executor.add_node(operator)
        _wait(executor, lambda: len(operator.states) > 5 and len(operator.clock) > 5, 30.0,
              'joint_states and /clock from the bringup process')
        assert operator.clock == sorted(operator.clock)
        get_params = operator.create_client(GetParameters, '/dynamics/get_parameters')
        value = _call(executor, get_params, GetParameters.Request(names=['real_time_factor']))
        assert value.values[0].double_value == 4.0  # the user's -p reached the node

        _move_and_measure(executor, operator, TARGET)

        reset = operator.create_client(Trigger, '/dynamics/reset')
        pause = operator.create_client(SetBool, '/dynamics/pause')
        # Paused, so the reset state is the last one published: the lockstep loop runs
        # thousands of states a second, and a loaded reader can lose one among them (depth 10).
        assert _call(executor, pause, SetBool.Request(data=True)).success
        seen = len(operator.states)
        before = operator.sim_now()
        assert _call(executor, reset, Trigger.Request()).success

        # The reset publishes the initial state itself, also while paused.
        def reset_state_seen():
            for state in operator.states[seen:]:
                q = dict(zip(state.name, state.position, strict=True))
                qd = dict(zip(state.name, state.velocity, strict=True))
                if (stamp_to_ns(state.header.stamp) > before
                        and math.dist((q['joint1'], q['joint2']), Q0) < 1e-12
                        and (qd['joint1'], qd['joint2']) == (0.0, 0.0)):
                    return True
            return False

        _wait(executor, reset_state_seen, 10.0, 'the reset state')
        assert _call(executor, pause, SetBool.Request(data=False)).success
        assert operator.clock == sorted(operator.clock)  # reset never turns time back

        set_params = operator.create_client(SetParameters, '/kinematics/set_parameters')
        bad = _call(executor, set_params, SetParameters.Request(
            parameters=[Parameter('branch', value='left').to_parameter_msg()]))
        assert not bad.results[0].successful and 'branch' in bad.results[0].reason
        good = _call(executor, set_params, SetParameters.Request(
            parameters=[Parameter('branch', value='up').to_parameter_msg()]))
        assert good.results[0].successful
        get_kin = operator.create_client(GetParameters, '/kinematics/get_parameters')
        value = _call(executor, get_kin, GetParameters.Request(names=['branch']))
        assert value.values[0].string_value == 'up'
        # the new branch is used: the answer to the next request has q2 <= 0
        count = len(operator.answers)
        operator.request(*TARGET)
        _wait(executor, lambda: len(operator.answers) > count, 10.0, 'the IK answer')
        assert operator.answers[-1].position[1] < 0.0
    finally:
        process.send_signal(signal.SIGINT)
        try:
            _out, err = process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            _out, err = process.communicate()
    assert process.returncode == 0, err[-2000:]
    assert 'Traceback' not in err
