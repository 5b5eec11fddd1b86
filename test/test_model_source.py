"""One model source and many arms, through the nodes' topics (DDS, in one process).

The simulator publishes robot_description (latched) made from its parameters; kinematics and the
controller take their model from it by default, so a runtime ``l1`` on the simulator moves the
kinematics node's pose; ``model_source: parameters`` keeps the node's own model and a different
description is an ERROR naming the fields; a bad description is refused with its reason and the
model in force kept; ``frame_prefix`` prefixes every published and accepted frame; a simulator
with ``publish_clock: false`` does not claim /clock. Expected poses are written here with the
math module (helpers.fk_by_hand), never computed with arm2r.kinematics.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from helpers import fk_by_hand
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import call_service, spin_until, wait_exit
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from arm2r.model import ArmParams
from arm2r.ros.common import ns_to_stamp
from arm2r.ros.dynamics_node import DynamicsNode
from arm2r.ros.kinematics_node import KinematicsNode
from arm2r.ros.torque_controller_node import TorqueControllerNode
from arm2r.urdf import robot_description

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
_namespaces = itertools.count()
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _namespace() -> str:
    return f'/model_test_{os.getpid()}_{next(_namespaces)}'


def _params(**values) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


class Watcher(Node):
    """Poses, markers, descriptions and /diagnostics seen in one namespace; with ``publish``
    it also publishes joint states and descriptions (not next to a simulator: a second
    publisher is a graph ERROR)."""

    def __init__(self, context, namespace: str, publish: bool = True) -> None:
        super().__init__('watcher', context=context, namespace=namespace)
        self.poses: list[PoseStamped] = []
        self.markers: list[MarkerArray] = []
        self.descriptions: list[String] = []
        self.statuses: list[DiagnosticStatus] = []
        self.create_subscription(PoseStamped, 'kinematics/end_effector_pose',
                                 self.poses.append, RELIABLE)
        self.create_subscription(MarkerArray, 'kinematics/markers', self.markers.append,
                                 RELIABLE)
        self.create_subscription(String, 'robot_description', self.descriptions.append, LATCHED)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.statuses.extend(m.status), RELIABLE)
        if publish:
            self.state_pub = self.create_publisher(JointState, 'joint_states', RELIABLE)
            self.description_pub = self.create_publisher(String, 'robot_description', LATCHED)

    def state(self, q, stamp_ns: int) -> None:
        self.state_pub.publish(JointState(header=_header(stamp_ns), name=['joint1', 'joint2'],
                                          position=list(q), velocity=[0.0, 0.0]))

    def status_of(self, name: str) -> DiagnosticStatus | None:
        matching = [s for s in self.statuses if s.name == name]
        return matching[-1] if matching else None


def _header(stamp_ns: int) -> Header:
    return Header(stamp=ns_to_stamp(stamp_ns))


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _pose_matches(pose: PoseStamped, l1: float, l2: float, q) -> bool:
    x, y = fk_by_hand(l1, l2, q)
    p = pose.pose.position
    return abs(p.x - x) <= 1e-9 and abs(p.y - y) <= 1e-9


@pytest.fixture
def arm(executor, ros_context):
    """make(dynamics=..., kinematics=...) -> (dynamics, kinematics, watcher) in a namespace;
    ``dynamics=None`` starts no simulator (the watcher publishes the joint states)."""

    def make(dynamics: dict | None = None, kinematics: dict | None = None):
        namespace = _namespace()
        nodes = []
        if dynamics is not None:
            nodes.append(DynamicsNode(context=ros_context, namespace=namespace,
                                      parameter_overrides=_params(**{'publish_clock': False,
                                                                     **dynamics})))
        kin = KinematicsNode(context=ros_context, namespace=namespace,
                             parameter_overrides=_params(**(kinematics or {})))
        watcher = Watcher(ros_context, namespace, publish=dynamics is None)
        for node in (*nodes, kin, watcher):
            executor.add_node(node)
        return (nodes[0] if nodes else None), kin, watcher

    return make


def _pause(executor, watcher) -> None:
    client = watcher.create_client(SetBool, 'dynamics/pause')
    assert call_service(executor, client, SetBool.Request(data=True)) is not None


def _step_pose(executor, dynamics, watcher) -> PoseStamped:
    """Step the paused simulator once; the kinematics pose of that state."""
    client = watcher.create_client(Trigger, 'dynamics/step')
    response = call_service(executor, client, Trigger.Request())
    assert response is not None and response.success, response
    stamp = ns_to_stamp(dynamics.simulator.t_ns)
    assert spin_until(executor, lambda: any(p.header.stamp == stamp for p in watcher.poses))
    return next(p for p in watcher.poses if p.header.stamp == stamp)


def _diagnostics_of(executor, watcher, node) -> DiagnosticStatus:
    """The next /diagnostics status of ``node`` (published at 1 Hz)."""
    name = node.get_fully_qualified_name()
    count = len(watcher.statuses)
    assert spin_until(executor, lambda: any(s.name == name for s in watcher.statuses[count:]),
                      5.0)
    return [s for s in watcher.statuses[count:] if s.name == name][-1]


def test_simulator_l1_change_reaches_the_kinematics_pose(executor, arm):
    """The bar: ``param set /dynamics l1 1.2`` -> within 1 s the kinematics node's pose is FK
    with l1 = 1.2 to 1e-9 m (the kinematics node's own parameter l1 stays 1.0)."""
    dynamics, kin, watcher = arm(dynamics={})
    assert spin_until(executor, lambda: watcher.poses and watcher.descriptions, 10.0)
    _pause(executor, watcher)
    sim = dynamics.simulator
    assert _pose_matches(_step_pose(executor, dynamics, watcher), 1.0, 0.8, (sim.q1, sim.q2))
    result = dynamics.set_parameters([Parameter('l1', value=1.2)])[0]
    assert result.successful, result.reason
    # the bar's 1 s is the deadline of the change reaching the kinematics node
    assert spin_until(executor, lambda: kin.config.arm.l1 == 1.2, 1.0)
    pose = _step_pose(executor, dynamics, watcher)
    assert _pose_matches(pose, 1.2, 0.8, (sim.q1, sim.q2)), (pose.pose.position, sim.q1)
    assert not _pose_matches(pose, 1.0, 0.8, (sim.q1, sim.q2))
    assert kin.get_parameter('l1').value == 1.0  # its own parameter is not the model in use
    status = _diagnostics_of(executor, watcher, kin)
    assert status.level != DiagnosticStatus.ERROR, status.message
    assert _values(status)['model'] == 'robot_description'


def test_description_republished_only_on_a_model_change(executor, arm):
    dynamics, _kin, watcher = arm(dynamics={})
    assert spin_until(executor, lambda: len(watcher.descriptions) == 1, 10.0)
    assert '<origin xyz="1.0 0 0"' in watcher.descriptions[0].data  # joint2 at l1 = 1.0 m
    assert dynamics.set_parameters([Parameter('command_timeout', value=0.7)])[0].successful
    assert dynamics.set_parameters([Parameter('b1', value=0.3)])[0].successful
    assert spin_until(executor, lambda: len(watcher.descriptions) == 2)
    spin_until(executor, lambda: len(watcher.descriptions) > 2, 0.5)
    assert len(watcher.descriptions) == 2  # the timeout change is not a model change
    assert 'damping="0.3"' in watcher.descriptions[1].data


def test_model_source_parameters_keeps_its_own_model_and_reports_the_mismatch(executor, arm):
    _dynamics, kin, watcher = arm(dynamics={'b2': 0.5, 'fc1': 0.2},
                                  kinematics={'model_source': 'parameters'})
    assert spin_until(executor, lambda: watcher.descriptions and kin._model.accepted, 10.0)
    assert kin.config.arm.b2 == 0.0
    status = _diagnostics_of(executor, watcher, kin)
    assert status.level == DiagnosticStatus.ERROR
    assert status.message.endswith('differ: b2 0.0 vs 0.5, fc1 0.0 vs 0.2'), status.message
    # switched to the description at runtime: the ERROR clears, the model is the simulator's
    assert kin.set_parameters([Parameter('model_source', value='robot_description')]
                              )[0].successful
    assert (kin.config.arm.b2, kin.config.arm.fc1) == (0.5, 0.2)
    status = _diagnostics_of(executor, watcher, kin)
    assert status.level != DiagnosticStatus.ERROR, status.message


@pytest.mark.parametrize('text, reason', [
    ('not xml <', 'not XML'),
    ('<robot name="x"/>', "joint 'joint1' found 0 times"),
    (robot_description(ArmParams()).replace('<mass value="1.0"/>', '<mass value="nan"/>'),
     'link1 mass must be finite'),
    ('x' * 2_000_000, 'more than 1000000'),
])
def test_bad_description_is_refused_and_the_model_kept(executor, arm, text, reason):
    _dynamics, kin, watcher = arm(kinematics={})
    assert spin_until(executor, lambda: watcher.description_pub.get_subscription_count() > 0,
                      10.0)
    watcher.description_pub.publish(String(data=robot_description(ArmParams(l1=1.3))))
    assert spin_until(executor, lambda: kin.config.arm.l1 == 1.3)
    watcher.description_pub.publish(String(data=text))
    assert spin_until(executor, lambda: kin.diagnostics.rejected_total == 1)
    assert kin.config.arm.l1 == 1.3
    (last,) = kin.diagnostics.last_reason.values()
    assert reason in last and len(last) <= 230, last
    assert spin_until(executor, lambda: watcher.state_pub.get_subscription_count() > 0)
    watcher.state((0.0, 0.0), 1_000_000)
    assert spin_until(executor, lambda: watcher.poses)
    assert _pose_matches(watcher.poses[-1], 1.3, 0.8, (0.0, 0.0))


def test_controller_takes_the_description_and_refuses_one_its_max_effort_exceeds(
        executor, ros_context):
    """The controller's cross-field check (max_effort <= tau_max) covers the description."""
    namespace = _namespace()
    node = TorqueControllerNode(context=ros_context, namespace=namespace)
    watcher = Watcher(ros_context, namespace)
    executor.add_node(node)
    executor.add_node(watcher)
    assert spin_until(executor, lambda: watcher.description_pub.get_subscription_count() > 0,
                      10.0)
    watcher.description_pub.publish(String(data=robot_description(ArmParams(tau1_max=40.0))))
    assert spin_until(executor, lambda: node.diagnostics.rejected_total == 1)
    (last,) = node.diagnostics.last_reason.values()
    assert 'max_effort' in last and 'tau1_max = 40.0' in last, last
    assert node.config.arm.tau1_max == 50.0
    watcher.description_pub.publish(String(data=robot_description(ArmParams(l2=0.7))))
    assert spin_until(executor, lambda: node.config.arm.l2 == 0.7)
    assert node.controller.configure(node.config) is None


def test_two_arms_markers_and_poses_in_their_own_prefixed_frames(executor, ros_context):
    """Two namespaced kinematics nodes with frame_prefix '<ns>/': every frame they publish is
    prefixed, and a request in the other arm's frame (or a bare base_link) is refused."""
    arms = {}
    root = _namespace()
    for name in ('left_arm', 'right_arm'):
        kin = KinematicsNode(context=ros_context, namespace=f'{root}/{name}',
                             parameter_overrides=_params(frame_prefix=f'{name}/'))
        watcher = Watcher(ros_context, f'{root}/{name}')
        executor.add_node(kin)
        executor.add_node(watcher)
        arms[name] = kin, watcher
    for _kin, watcher in arms.values():
        assert spin_until(executor, lambda w=watcher: w.state_pub.get_subscription_count() > 0,
                          10.0)
        watcher.state((0.2, 0.4), 1_000_000)
    assert spin_until(executor, lambda: all(w.markers and w.poses for _, w in arms.values()))
    for name, (kin, watcher) in arms.items():
        frames = {m.header.frame_id for m in watcher.markers[-1].markers}
        assert frames == {f'{name}/base_link'}, frames
        assert watcher.poses[-1].header.frame_id == f'{name}/base_link'
        other = 'right_arm' if name == 'left_arm' else 'left_arm'
        request = watcher.create_publisher(PoseStamped, 'kinematics/ik_request', RELIABLE)
        assert spin_until(executor, lambda r=request: r.get_subscription_count() > 0)
        for frame in (f'{other}/base_link', 'base_link', f'{name}/base_link', ''):
            msg = PoseStamped()
            msg.header.frame_id = frame
            msg.pose.position.x, msg.pose.orientation.w = 1.2, 1.0
            request.publish(msg)
        assert spin_until(executor, lambda k=kin: k.diagnostics.rejected_total == 2 and
                          k.pending_requests == 2)
        (last,) = kin.diagnostics.last_reason.values()  # of the bare base_link, sent second
        assert last == f"frame_id 'base_link' is not '{name}/base_link' (or empty)", last


def test_bad_frame_prefix_is_a_start_up_error(ros_context):
    with pytest.raises(ValueError, match='frame_prefix'):
        KinematicsNode(context=ros_context, namespace=_namespace(),
                       parameter_overrides=_params(frame_prefix='left arm'))


def test_controller_accepts_its_prefixed_frame_only(executor, ros_context):
    node = TorqueControllerNode(context=ros_context, namespace=_namespace(),
                                parameter_overrides=_params(frame_prefix='left_arm/'))
    executor.add_node(node)
    pub = node.create_publisher(PoseStamped, 'torque_controller/target_pose', RELIABLE)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)
    for frame in ('base_link', 'right_arm/base_link', 'left_arm/base_link', ''):
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose.position.x = 1.0
        pub.publish(msg)
    assert spin_until(executor, lambda: node.pending_targets == 2)
    assert node.diagnostics.rejected_total == 2
    reasons = ' '.join(node.diagnostics.last_reason.values())
    assert "'right_arm/base_link' is not 'left_arm/base_link'" in reasons, reasons


def test_a_simulator_without_clock_does_not_claim_clock(executor, ros_context):
    """Two simulators in two namespaces, one publishing /clock: neither reports a second clock
    publisher (the one with publish_clock false has /clock neither as output nor publisher)."""
    root = _namespace()
    clocked = DynamicsNode(context=ros_context, namespace=f'{root}/a',
                           parameter_overrides=_params(publish_clock=True))
    silent = DynamicsNode(context=ros_context, namespace=f'{root}/b',
                          parameter_overrides=_params(publish_clock=False))
    watcher = Watcher(ros_context, root, publish=False)
    for node in (clocked, silent, watcher):
        executor.add_node(node)
    spin_until(executor, lambda: False, 2.5)  # two graph-watch and diagnostics periods
    assert silent.count_publishers('/clock') >= 1  # the other's (and maybe another test's)
    assert '/clock' not in [name for name, _ in silent.get_publisher_names_and_types_by_node(
        'dynamics', f'{root}/b')]
    assert not [p for p in silent.diagnostics.graph.problems if 'clock' in p]


def test_across_processes_param_set_on_dynamics_moves_the_kinematics_pose(executor,
                                                                          ros_context):
    """The bar as a user meets it: dynamics_node and kinematics_node as two processes with the
    package YAML; ``set_parameters l1 1.2`` on /<ns>/dynamics; within 1 s every pose is FK with
    l1 = 1.2 (to 1e-9 m) of the joint state of its stamp."""
    namespace = _namespace()
    config = os.path.join(REPO, 'config', 'arm2r.yaml')
    procs = [subprocess.Popen(
        [sys.executable, '-m', f'arm2r.ros.{module}', '--ros-args', '-r', f'__ns:={namespace}',
         '--params-file', config, '-p',
         'publish_clock:=false' if module == 'dynamics_node' else 'use_sim_time:=false'],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for module in ('dynamics_node', 'kinematics_node')]
    try:
        watcher = Watcher(ros_context, namespace, publish=False)
        states: dict = {}
        watcher.create_subscription(
            JointState, 'joint_states',
            lambda m: states.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec),
                                         tuple(m.position)), RELIABLE)
        executor.add_node(watcher)

        def key(pose: PoseStamped) -> tuple[int, int]:
            return pose.header.stamp.sec, pose.header.stamp.nanosec

        def fk_ok(l1: float, pose: PoseStamped) -> bool:
            # a pose may arrive before its joint state (two topics): unknown is not a match
            q = states.get(key(pose))
            return q is not None and _pose_matches(pose, l1, 0.8, q)

        assert spin_until(executor, lambda: len(watcher.poses) > 5 and watcher.descriptions,
                          30.0)
        assert spin_until(executor, lambda: key(watcher.poses[-1]) in states)
        assert fk_ok(1.0, watcher.poses[-1])
        set_ = watcher.create_client(SetParameters, f'{namespace}/dynamics/set_parameters')
        response = call_service(executor, set_, SetParameters.Request(parameters=[
            Parameter('l1', value=1.2).to_parameter_msg()]))
        assert response is not None and response.results[0].successful
        seen = len(watcher.poses)
        assert spin_until(executor, lambda: any(
            fk_ok(1.2, p) for p in watcher.poses[seen:]), 1.0), 'not within 1 s'
        first = next(i for i in range(seen, len(watcher.poses)) if fk_ok(1.2, watcher.poses[i]))
        assert spin_until(executor, lambda: len(watcher.poses) > first + 10)
        later = watcher.poses[first:first + 10]
        assert spin_until(executor, lambda: all(key(p) in states for p in later))
        assert all(fk_ok(1.2, p) for p in later)  # and it stays on the new model
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            stderr = wait_exit(proc)
            assert proc.returncode == 0, stderr
