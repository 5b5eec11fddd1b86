"""Bag replays: each shipped scenario bag, replayed into fresh nodes, gives the same joint states.

The replay here is written from the bag alone (its ``arm2r.scenario`` metadata record and its
recorded messages), not with the recorder's code: build the nodes with the stored parameters
(lockstep), pause the simulator, publish every recorded input message (the exact recorded
bytes), wait until they were received, step one period, un-pause, run until the bag's last
joint_states stamp, and compare stamp by stamp to 1e-9.

Plus: ``bag play`` (a subprocess) publishes a bag into this process, byte for byte.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_helpers import spin_until

ROOT = Path(__file__).resolve().parents[1]
BAG_DIR = ROOT / 'bags'
SCENARIO_BAGS = ('free_fall.mcap', 'reach.mcap', 'wrench_push.mcap', 'impedance.mcap',
                 'trajectory.mcap')
TOLERANCE = 1e-9
JOINT_STATES = '/joint_states'


def _metadata(path: Path) -> dict:
    from arm2r.bag import BagReader

    reader = BagReader(path)
    for _ in reader.messages():
        pass
    assert 'arm2r.scenario' in reader.metadata, f'{path.name} has no arm2r.scenario metadata'
    return {k: json.loads(v) if k not in ('name', 'description', 'replay', 'format_version')
            else v for k, v in reader.metadata['arm2r.scenario'].items()}


def _messages(path: Path, topics) -> list[tuple[str, str, int, bytes]]:
    from arm2r.bag import read_messages

    return list(read_messages(path, topics))


def _joint_states(records) -> dict[int, tuple[tuple[float, ...], ...]]:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    out = {}
    for _, _, _, data in records:
        msg = deserialize_message(data, JointState)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        out[stamp] = (tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
    return out


def _call(executor, node, srv_type, name, request):
    client = node.create_client(srv_type, name)
    assert spin_until(executor, client.service_is_ready, 5.0), f'no service {name}'
    future = client.call_async(request)
    assert spin_until(executor, future.done, 5.0), f'no answer from {name}'
    return future.result()


def _build_nodes(metadata: dict, context):
    from rclpy.parameter import Parameter

    from arm2r.ros.bringup import build_nodes
    from arm2r.ros.dynamics_node import DynamicsNode

    parameters = metadata['parameters']
    if metadata['nodes'] == ['dynamics']:
        return [DynamicsNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in parameters['dynamics'].items()])]
    return list(build_nodes(context=context, overrides=parameters, lockstep=True))


@pytest.fixture(scope='module')
def shipped_bags():
    missing = [name for name in SCENARIO_BAGS if not (BAG_DIR / name).is_file()]
    assert not missing, f'missing scenario bags {missing}: run `make bags`'
    return {name: BAG_DIR / name for name in SCENARIO_BAGS}


@pytest.mark.parametrize('bag_name', SCENARIO_BAGS)
def test_replay_reproduces_the_recorded_joint_states(bag_name, shipped_bags, ros_context,
                                                     executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool, Trigger

    from arm2r.bag.plan import message_class

    path = shipped_bags[bag_name]
    metadata = _metadata(path)
    recorded = _joint_states(_messages(path, [JOINT_STATES]))
    inputs = _messages(path, metadata['input_topics'])
    last_stamp = max(recorded)

    probe = Node('replay_probe', context=ros_context)
    executor.add_node(probe)
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    replayed: dict[int, tuple] = {}

    def on_joint_state(msg):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        replayed[stamp] = (tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))

    probe.create_subscription(JointState, JOINT_STATES, on_joint_state, deep)
    heard = dict.fromkeys(metadata['input_topics'], 0)
    publishers = {}
    for topic in metadata['input_topics']:
        type_name = next(t for top, t, _, _ in inputs if top == topic)
        cls = message_class(type_name)
        publishers[topic] = probe.create_publisher(cls, topic, deep)
        probe.create_subscription(
            cls, topic, lambda _msg, topic=topic: heard.__setitem__(topic, heard[topic] + 1),
            deep, raw=True)

    for node in _build_nodes(metadata, ros_context):
        executor.add_node(node)
    assert spin_until(executor, lambda: bool(replayed), 5.0), 'no joint state from the nodes'
    assert _call(executor, probe, SetBool, '/dynamics/pause', SetBool.Request(data=True)).success
    for i, (topic, _, _, data) in enumerate(inputs):
        publishers[topic].publish(data)
        if i % 5 == 4:
            spin_until(executor, lambda: False, 0.01)
    expected = {topic: sum(1 for t, _, _, _ in inputs if t == topic) for topic in heard}
    assert spin_until(executor, lambda: heard == expected, 5.0), f'inputs heard {heard}'
    spin_until(executor, lambda: False, 0.05)  # the nodes take them too
    assert _call(executor, probe, Trigger, '/dynamics/step', Trigger.Request()).success
    assert _call(executor, probe, SetBool, '/dynamics/pause', SetBool.Request(data=False)).success
    assert spin_until(executor, lambda: max(replayed) >= last_stamp, 60.0), \
        f'replay stopped at {max(replayed) / 1e9:.3f} s, the bag goes to {last_stamp / 1e9} s'
    _call(executor, probe, SetBool, '/dynamics/pause', SetBool.Request(data=True))

    missing = sorted(set(recorded) - set(replayed))
    assert not missing, f'{len(missing)} recorded stamps not replayed, first {missing[:3]}'
    worst = (0.0, None, None)
    for stamp, fields in recorded.items():
        for name, got, want in zip(('position', 'velocity', 'effort'), replayed[stamp], fields,
                                   strict=True):
            assert len(got) == len(want) == 2, f'{name} at {stamp}: {got} vs {want}'
            for g, w in zip(got, want, strict=True):
                if abs(g - w) > worst[0]:
                    worst = (abs(g - w), stamp, name)
    assert worst[0] <= TOLERANCE, (f'{bag_name}: {worst[2]} differs by {worst[0]:.3g} at '
                                   f'{worst[1] / 1e9:.2f} s')
    assert len(recorded) > 100  # a real run, not a handful of states


def test_bag_play_publishes_the_bag_into_this_process(shipped_bags, ros_context, executor):
    """``python -m arm2r.bag.cli play`` (a subprocess) delivers the recorded bytes here."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    path = shipped_bags['reach.mcap']
    topics = ['/kinematics/ik_request', JOINT_STATES]
    recorded = {t: [data for top, _, _, data in _messages(path, [t]) if top == t]
                for t in topics}
    received: dict[str, list[bytes]] = {t: [] for t in topics}
    listener = Node('play_listener', context=ros_context)
    executor.add_node(listener)
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, cls in ((topics[0], PoseStamped), (topics[1], JointState)):
        listener.create_subscription(cls, topic, received[topic].append, deep, raw=True)
    process = subprocess.Popen(
        [sys.executable, '-m', 'arm2r.bag.cli', 'play', str(path), '--topics', *topics,
         '--rate', '2', '--delay', '5', '--quiet'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        done = spin_until(
            executor, lambda: all(len(received[t]) == len(recorded[t]) for t in topics), 30.0)
    finally:
        deadline = time.monotonic() + 10.0
        while process.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if process.poll() is None:
            process.kill()
        _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert done, {t: (len(received[t]), len(recorded[t])) for t in topics}
    assert received[topics[0]] == recorded[topics[0]]
    assert received[topics[1]] == recorded[topics[1]]
    assert len(recorded[topics[0]]) == 4
