"""``bag record`` (arm2r.bag.record): BagRecorder in-process and the recorder as a process
(SIGINT, SIGKILL), the QoS it subscribes with. Recorded bags are checked with independent
readers (rosbags, and a raw subscriber seeing the same wire bytes).
"""

from __future__ import annotations

import re
import signal
import time

from bag_helpers import (
    joint_state,
    record_process,
    run_tool,
    stop,
)
from ros_helpers import spin_until

from arm2r.bag import bag_summary, read_messages, type_hash


def test_in_process_recording_reads_back_in_rosbags_with_the_published_values(
        tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState

    from arm2r.bag.record import BagRecorder

    topic = '/bag_test/in_process'
    node = Node('bag_test_publisher', context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(
        JointState, topic, QoSProfile(depth=50, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    wire: list[bytes] = []  # what an independent raw subscriber receives
    node.create_subscription(JointState, topic, wire.append, QoSProfile(depth=50), raw=True)
    out = tmp_path / 'in_process.mcap'
    recorder = BagRecorder(out, [topic], context=ros_context, discovery_period=0.1)
    executor.add_node(recorder)
    assert spin_until(executor, lambda: recorder.recorded_topics == [topic], 5.0)
    assert spin_until(executor, lambda: publisher.get_subscription_count() == 2, 5.0)
    n = 25
    for i in range(n):
        publisher.publish(joint_state(i))
        executor.spin_once(timeout_sec=0.002)
    assert spin_until(executor, lambda: recorder.message_count == n and len(wire) == n, 5.0)
    recorder.close()
    assert recorder.message_count == n

    assert [data for _, _, _, data in read_messages(out)] == wire  # exact wire bytes
    with AnyReader([out]) as reader:
        (connection,) = reader.connections
        assert connection.topic == topic
        assert connection.msgtype == 'sensor_msgs/msg/JointState'
        qos = connection.ext.offered_qos_profiles
        assert [q.durability.name for q in qos] == ['TRANSIENT_LOCAL']
        assert [q.reliability.name for q in qos] == ['RELIABLE']
        decoded = [reader.deserialize(raw, connection.msgtype)
                   for _, _, raw in reader.messages()]
    assert len(decoded) == n
    for i, message in enumerate(decoded):
        assert list(message.name) == ['joint1', 'joint2']
        assert list(message.position) == [0.01 * i, -0.02 * i]
        assert list(message.effort) == [1.5, -float(i)]
        assert message.header.stamp.sec == i and message.header.frame_id == 'base_link'
    channel = bag_summary(out).topics[topic]
    assert channel.type_hash == type_hash('sensor_msgs/msg/JointState')


def test_recorder_records_every_new_topic_but_the_excluded_ones(tmp_path, ros_context, executor):
    from rclpy.node import Node
    from std_msgs.msg import String

    from arm2r.bag.record import BagRecorder

    node = Node('bag_test_graph', context=ros_context)
    executor.add_node(node)
    first = node.create_publisher(String, '/bag_test/first', 10)
    node.create_publisher(String, '/diagnostics', 10)
    recorder = BagRecorder(tmp_path / 'all.mcap', context=ros_context, discovery_period=0.1)
    executor.add_node(recorder)
    assert spin_until(executor, lambda: '/bag_test/first' in recorder.recorded_topics, 5.0)
    late = node.create_publisher(String, '/bag_test/late', 10)  # appears after the start
    assert spin_until(executor, lambda: '/bag_test/late' in recorder.recorded_topics, 5.0)
    assert spin_until(executor, lambda: late.get_subscription_count() > 0
                      and first.get_subscription_count() > 0, 5.0)
    first.publish(String(data='a'))
    late.publish(String(data='b'))
    assert spin_until(executor, lambda: recorder.message_count == 2, 5.0)
    recorder.close()
    recorded = set(recorder.recorded_topics)
    assert {'/bag_test/first', '/bag_test/late'} <= recorded
    assert not recorded & {'/diagnostics', '/rosout', '/parameter_events', '/clock'}
    assert {t: s.count for t, s in bag_summary(tmp_path / 'all.mcap').topics.items()
            if t.startswith('/bag_test/')} == {'/bag_test/first': 1, '/bag_test/late': 1}

    everything = BagRecorder(tmp_path / 'everything.mcap', context=ros_context,
                             include_all=True, discovery_period=0.1,
                             node_name='bag_test_recorder_all')
    executor.add_node(everything)
    assert spin_until(executor, lambda: {'/diagnostics', '/rosout'}
                      <= set(everything.recorded_topics), 5.0), everything.recorded_topics
    everything.close()


def test_recorder_with_sim_time_logs_the_clock_time(tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from arm2r.bag.record import BagRecorder

    node = Node('bag_test_sim_clock', context=ros_context)
    executor.add_node(node)
    clock = node.create_publisher(Clock, '/clock', 10)
    chatter = node.create_publisher(String, '/bag_test/sim', 10)
    recorder = BagRecorder(tmp_path / 'sim.mcap', ['/bag_test/sim'], context=ros_context,
                           use_sim_time=True, discovery_period=0.1,
                           node_name='bag_test_recorder_sim')
    executor.add_node(recorder)
    assert spin_until(executor, lambda: chatter.get_subscription_count() > 0
                      and clock.get_subscription_count() > 0, 5.0)
    sim_ns = 1234 * 10**9 + 5678

    def clock_reached() -> bool:
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(sim_ns, 10**9)
        clock.publish(message)
        return recorder.get_clock().now().nanoseconds == sim_ns

    assert spin_until(executor, clock_reached, 5.0)
    chatter.publish(String(data='at sim time'))
    assert spin_until(executor, lambda: recorder.message_count == 1, 5.0)
    recorder.close()
    assert [t for _, _, t, _ in read_messages(tmp_path / 'sim.mcap')] == [sim_ns]


def test_record_process_stopped_by_sigint_keeps_every_received_message(
        tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState

    topic = '/bag_test/sigint'
    out = tmp_path / 'sigint.mcap'
    node = Node('bag_test_sigint', context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(JointState, topic, QoSProfile(depth=100))
    process, stderr = record_process(topic, '-o', str(out), '--discovery-period', '0.2')
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 20.0), \
            stderr.text()
        n = 40
        for i in range(n):
            publisher.publish(joint_state(i))
            executor.spin_once(timeout_sec=0.002)
        # Delivered and written before the signal: the status line says so.
        assert stderr.wait_for(rf'\b{n} messages', executor, 10.0), stderr.lines
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0, stderr.text()
    finally:
        stop(process)
    assert 'Traceback' not in stderr.text()
    summary = bag_summary(out)
    assert summary.complete, summary.error
    assert summary.topics[topic].count == n
    with AnyReader([out]) as reader:
        positions = [list(reader.deserialize(raw, c.msgtype).position)
                     for c, _, raw in reader.messages()]
    assert positions == [[0.01 * i, -0.02 * i] for i in range(n)]


def test_record_process_killed_leaves_its_closed_chunks_readable(tmp_path, ros_context,
                                                                 executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    topic = '/bag_test/sigkill'
    out = tmp_path / 'killed.mcap'
    node = Node('bag_test_sigkill', context=ros_context)
    executor.add_node(node)
    publisher = node.create_publisher(JointState, topic, QoSProfile(depth=100))
    process, stderr = record_process(topic, '-o', str(out), '--discovery-period', '0.2',
                                      '--flush-interval', '0.2')
    published = 0
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 20.0), \
            stderr.text()
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            publisher.publish(joint_state(published))
            published += 1
            spin_until(executor, lambda: False, 0.01)
        assert stderr.wait_for(r'\b[1-9]\d* messages', executor, 5.0)
        process.send_signal(signal.SIGKILL)
        assert process.wait(timeout=10) == -signal.SIGKILL
    finally:
        stop(process)

    info = run_tool('info', str(out))
    assert info.returncode == 1, info.stdout + info.stderr
    assert 'Traceback' not in info.stderr
    (warning,) = info.stderr.strip().splitlines()
    assert 'warning' in warning and 'truncated' in warning
    count = int(re.search(r'^Messages:\s+(\d+)$', info.stdout, re.MULTILINE).group(1))
    assert 0 < count <= published
    readable = list(read_messages(out, tolerant=True))
    assert len(readable) == count
    positions = [list(deserialize_message(d, JointState).position) for _, _, _, d in readable]
    assert positions == [[0.01 * i, -0.02 * i] for i in range(count)]


def test_subscription_qos_is_compatible_with_every_offer():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from arm2r.bag.record import subscription_qos

    reliable = QoSProfile(depth=1)
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert subscription_qos([reliable, latched]).reliability == ReliabilityPolicy.RELIABLE
    assert subscription_qos([reliable, latched]).durability == DurabilityPolicy.VOLATILE
    assert subscription_qos([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert subscription_qos([reliable, best_effort]).reliability == \
        ReliabilityPolicy.BEST_EFFORT
