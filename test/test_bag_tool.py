"""The ``bag`` tool with ROS: record (in-process and as a process, SIGINT and SIGKILL), play
into this process, info / plot / error handling, QoS adaptation.

Recorded bags are checked with independent readers (rosbags, and a raw subscriber seeing the
same wire bytes); played messages are compared byte for byte with what the bag holds.
"""

from __future__ import annotations

import io
import math
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from ros_helpers import spin_until

from arm2r.bag import BagError, BagWriter, bag_summary, read_messages, type_hash

ROOT = Path(__file__).resolve().parents[1]
TOOL = [sys.executable, '-m', 'arm2r.bag.cli']


def _joint_state(i: int):
    from sensor_msgs.msg import JointState

    message = JointState(name=['joint1', 'joint2'], position=[0.01 * i, -0.02 * i],
                         velocity=[float(i), 0.5], effort=[1.5, -float(i)])
    message.header.stamp.sec = i
    message.header.frame_id = 'base_link'
    return message


def _cdr(message) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(message)


class _Lines:
    """Collects a process's stderr lines in a thread so the test can wait for one."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.append(line.rstrip('\n'))

    def text(self) -> str:
        self._thread.join(timeout=5.0)
        return '\n'.join(self.lines)

    def wait_for(self, pattern: str, executor, timeout: float) -> bool:
        regex = re.compile(pattern)
        return spin_until(executor, lambda: any(regex.search(x) for x in self.lines), timeout)


def _record_process(*args: str) -> tuple[subprocess.Popen, _Lines]:
    process = subprocess.Popen([*TOOL, 'record', *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    return process, _Lines(process.stderr)


def _run(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*TOOL, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)


def _play_while_spinning(executor, args: list[str], done, timeout: float) -> str:
    """``bag play ARGS`` in a subprocess while ``executor`` spins until ``done()`` (up to
    ``timeout`` s) and the player exits (10 s more); its stderr, once it exited 0 without a
    traceback."""
    process = subprocess.Popen([*TOOL, 'play', *args], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, done, timeout)
        deadline = time.monotonic() + 10.0
        while process.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        _stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert 'Traceback' not in stderr
    return stderr


def _joint_bag(path: Path, n: int, spacing_ns: int, topic: str = '/joint_states',
               pose_topic: str | None = None, **writer_options) -> list[bytes]:
    """A bag of ``n`` JointStates (rclpy-serialised) ``spacing_ns`` apart; returns the bytes."""
    from geometry_msgs.msg import PoseStamped

    datas = []
    with BagWriter(path, **writer_options) as bag:
        bag.add_channel(topic, 'sensor_msgs/msg/JointState')
        if pose_topic:
            bag.add_channel(pose_topic, 'geometry_msgs/msg/PoseStamped')
        bag.add_channel('/chatter', 'std_msgs/msg/String')
        for i in range(n):
            t = 5_000_000_000 + i * spacing_ns
            datas.append(_cdr(_joint_state(i)))
            bag.write(topic, datas[-1], t)
            if pose_topic:
                pose = PoseStamped()
                pose.pose.position.x = 1.0 + 0.01 * i
                pose.pose.position.y = 0.3
                bag.write(pose_topic, _cdr(pose), t)
            if i % 10 == 0:
                from std_msgs.msg import String

                bag.write('/chatter', _cdr(String(data=f'note {i}')), t)
    return datas


# ---------------------------------------------------------------------------------------------
# record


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
        publisher.publish(_joint_state(i))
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
    process, stderr = _record_process(topic, '-o', str(out), '--discovery-period', '0.2')
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 20.0), \
            stderr.text()
        n = 40
        for i in range(n):
            publisher.publish(_joint_state(i))
            executor.spin_once(timeout_sec=0.002)
        # Delivered and written before the signal: the status line says so.
        assert stderr.wait_for(rf'\b{n} messages', executor, 10.0), stderr.lines
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0, stderr.text()
    finally:
        _stop(process)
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
    process, stderr = _record_process(topic, '-o', str(out), '--discovery-period', '0.2',
                                      '--flush-interval', '0.2')
    published = 0
    try:
        assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 20.0), \
            stderr.text()
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            publisher.publish(_joint_state(published))
            published += 1
            spin_until(executor, lambda: False, 0.01)
        assert stderr.wait_for(r'\b[1-9]\d* messages', executor, 5.0)
        process.send_signal(signal.SIGKILL)
        assert process.wait(timeout=10) == -signal.SIGKILL
    finally:
        _stop(process)

    info = _run('info', str(out))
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


# ---------------------------------------------------------------------------------------------
# play


def test_play_process_delivers_the_bag_bytes_in_order_with_the_recorded_spacing(
        tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path / 'play.mcap'
    n, spacing_ns, rate = 40, 25_000_000, 2.0
    sent = _joint_bag(bag, n, spacing_ns, topic='/bag_test/play_src')
    duration_s = (n - 1) * spacing_ns * 1e-9
    node = Node('bag_test_player_listener', context=ros_context)
    executor.add_node(node)
    arrivals: list[tuple[float, bytes]] = []
    node.create_subscription(JointState, '/bag_test/play_dst',
                             lambda data: arrivals.append((time.monotonic(), data)),
                             QoSProfile(depth=100), raw=True)
    chatter: list[bytes] = []
    node.create_subscription(String, '/chatter', chatter.append, 10, raw=True)
    clocks: list[int] = []
    node.create_subscription(
        Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 10)
    _play_while_spinning(
        executor, [str(bag), '--topics', '/bag_test/play_src',
                   '--remap', '/bag_test/play_src:=/bag_test/play_dst', '--rate', str(rate),
                   '--delay', '15', '--clock', '50'], lambda: len(arrivals) == n, 30.0)
    assert [data for _, data in arrivals] == sent  # all, in order, byte for byte
    assert arrivals[-1][0] - arrivals[0][0] >= 0.8 * duration_s / rate
    assert chatter == []  # not selected with --topics
    assert len(clocks) > 3
    assert all(5_000_000_000 <= c <= 5_000_000_000 + (n - 1) * spacing_ns for c in clocks)
    assert clocks == sorted(clocks)


def test_player_skips_topics_of_unknown_types_and_refuses_when_nothing_is_left(
        tmp_path, ros_context):
    from arm2r.bag.play import BagPlayer

    mixed = tmp_path / 'mixed.mcap'
    with BagWriter(mixed) as bag:
        bag.add_channel('/unknown', 'no_such_msgs/msg/Thing', definition='int32 x\n')
        bag.add_channel('/known', 'std_msgs/msg/Empty')
        bag.write('/unknown', b'\x00\x01\x00\x00\x07\x00\x00\x00', 1)
        bag.write('/known', b'\x00\x01\x00\x00\x00', 2)
    messages = io.StringIO()
    player = BagPlayer(mixed, context=ros_context, message_stream=messages)
    try:
        assert player.played_topics == ['/known']
        assert re.search(r'skipping /unknown: .*not installed', messages.getvalue())
        result = player.play()
        assert (result.published, result.interrupted) == (1, False)
    finally:
        player.destroy_node()

    only_unknown = tmp_path / 'unknown.mcap'
    with BagWriter(only_unknown) as bag:
        bag.add_channel('/unknown', 'no_such_msgs/msg/Thing', definition='int32 x\n')
        bag.write('/unknown', b'\x00\x01\x00\x00\x07\x00\x00\x00', 1)
    with pytest.raises(BagError, match='nothing to play'):
        BagPlayer(only_unknown, context=ros_context, message_stream=io.StringIO())
    with pytest.raises(BagError, match='no topic of .* matches --topics /nope'):
        BagPlayer(mixed, context=ros_context, topics=['/nope'])
    with pytest.raises(BagError, match='past the end'):
        BagPlayer(mixed, context=ros_context, start_offset=10.0, message_stream=io.StringIO())


def test_player_loops_and_starts_at_the_offset(tmp_path, ros_context):
    from arm2r.bag.play import BagPlayer

    bag = tmp_path / 'loop.mcap'
    _joint_bag(bag, 10, 10_000_000)  # 10 joint states over 0.09 s, 1 chatter at t0
    player = BagPlayer(bag, context=ros_context, topics=['/joint_states'], rate=10.0,
                       start_offset=0.045)
    try:
        assert player.play().published == 5  # t = 0.05 ... 0.09 s
    finally:
        player.destroy_node()
    looped = BagPlayer(bag, context=ros_context, loop=True, rate=100.0)
    stop_at = time.monotonic() + 0.5
    try:
        result = looped.play(should_stop=lambda: time.monotonic() > stop_at)
    finally:
        looped.destroy_node()
    assert result.interrupted and result.loops >= 3
    # Every loop but the interrupted last one publishes all 11 messages.
    assert (result.loops - 1) * 11 <= result.published <= result.loops * 11


def test_player_refuses_topics_with_live_publishers_unless_forced(tmp_path, ros_context):
    """A replay next to live nodes would drive what subscribes: refused, or --force warns."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from arm2r.bag.play import BagPlayer

    bag = tmp_path / 'live.mcap'
    _joint_bag(bag, 5, 10_000_000, topic='/bag_test/live_js')
    live = Node('live_sim', context=ros_context, namespace='/bag_test')
    publishers = [live.create_publisher(JointState, '/bag_test/live_js', 10),
                  live.create_publisher(Clock, '/clock', 10)]
    try:
        with pytest.raises(BagError) as refused:
            BagPlayer(bag, context=ros_context, topics=['/bag_test/live_js'], clock_hz=10.0)
        assert str(refused.value) == (
            'refusing to play: live publishers on /bag_test/live_js (/bag_test/live_sim); '
            '/clock (/bag_test/live_sim); the bag would drive whatever subscribes (stop them, '
            '--remap the topics, or --force)')
        assert live.count_publishers('/bag_test/live_js') == 1  # the refused player made none
        messages = io.StringIO()
        forced = BagPlayer(bag, context=ros_context, topics=['/bag_test/live_js'],
                           force=True, message_stream=messages)
        try:
            assert forced.play().published == 5
        finally:
            forced.destroy_node()
        warnings = [x for x in messages.getvalue().splitlines() if 'warning' in x]
        assert warnings == ['bag play: warning: --force: playing next to live publishers on '
                            '/bag_test/live_js (/bag_test/live_sim)']
        # a remap away from the live topic is not a conflict
        remapped = BagPlayer(bag, context=ros_context, remap={
            '/bag_test/live_js': '/bag_test/replayed_js'}, topics=['/bag_test/live_js'])
        remapped.destroy_node()
    finally:
        for publisher in publishers:
            live.destroy_publisher(publisher)
        live.destroy_node()
    quiet = io.StringIO()
    player = BagPlayer(bag, context=ros_context, topics=['/bag_test/live_js'], clock_hz=10.0,
                       message_stream=quiet)
    try:
        assert player.play().published == 5
    finally:
        player.destroy_node()
    assert 'warning' not in quiet.getvalue()


def test_player_stops_when_a_live_publisher_appears_while_it_plays(tmp_path, ros_context):
    """Discovery can be late on a loaded host: a publisher found during the replay stops it."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from arm2r.bag.play import BagPlayer

    bag = tmp_path / 'late.mcap'
    _joint_bag(bag, 100, 30_000_000, topic='/bag_test/late_js')  # 3 s of joint states
    player = BagPlayer(bag, context=ros_context, topics=['/bag_test/late_js'])
    late = Node('late_sim', context=ros_context, namespace='/bag_test')
    timer = threading.Timer(0.5, lambda: late.create_publisher(
        JointState, '/bag_test/late_js', 10))
    timer.start()
    try:
        with pytest.raises(BagError) as stopped:
            player.play()
    finally:
        timer.join()
        player.destroy_node()
        late.destroy_node()
    assert re.fullmatch(
        r'stopped after \d+ messages: live publishers appeared on /bag_test/late_js '
        r'\(/bag_test/late_sim\) \(discovered after the start; stop them, --remap the topics, '
        r'or --force\)', str(stopped.value))
    assert 0 < int(str(stopped.value).split()[2]) < 100


def test_play_process_refuses_a_live_topic_in_one_line_and_plays_with_force(
        tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    bag = tmp_path / 'live_cli.mcap'
    sent = _joint_bag(bag, 5, 10_000_000, topic='/bag_test/cli_js')
    live = Node('bag_test_live_publisher', context=ros_context)
    executor.add_node(live)
    publisher = live.create_publisher(JointState, '/bag_test/cli_js', 10)
    arrivals: list[bytes] = []
    live.create_subscription(JointState, '/bag_test/cli_js', arrivals.append,
                             QoSProfile(depth=100), raw=True)
    play = ['play', str(bag), '--topics', '/bag_test/cli_js', '--discovery-wait', '10']
    refused = _run(*play)
    assert refused.returncode == 1, refused.stderr
    assert refused.stderr.splitlines() == [
        'bag play: error: refusing to play: live publishers on /bag_test/cli_js '
        '(/bag_test_live_publisher); the bag would drive whatever subscribes (stop them, '
        '--remap the topics, or --force)']
    process = subprocess.Popen([*TOOL, *play, '--force', '--delay', '15'], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: len(arrivals) == len(sent), 30.0)
        spin_until(executor, lambda: process.poll() is not None, 10.0)
    finally:
        _stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert arrivals == sent
    warnings = [x for x in stderr.splitlines() if 'warning' in x]
    assert warnings == ['bag play: warning: --force: playing next to live publishers on '
                        '/bag_test/cli_js (/bag_test_live_publisher)'], stderr
    live.destroy_publisher(publisher)
    alone = _run(*play[:-2], '--discovery-wait', '1')
    assert alone.returncode == 0, alone.stderr
    assert 'warning' not in alone.stderr and 'published 5 messages' in alone.stderr


# ---------------------------------------------------------------------------------------------
# info, plot and bad input through the command line


def test_info_prints_the_summary(tmp_path, capsys):
    from arm2r.bag.cli import main

    bag = tmp_path / 'info.mcap'
    _joint_bag(bag, 21, 50_000_000)
    assert main(['info', str(bag)]) == 0
    out = capsys.readouterr().out
    assert re.search(r'^Messages:\s+24$', out, re.MULTILINE)
    assert re.search(r'^Duration:\s+1\.000000000s$', out, re.MULTILINE)
    assert re.search(r'Topic: /joint_states +\| Type: sensor_msgs/msg/JointState +\| '
                     r'Count: 21 \| Frequency: 20\.00 Hz', out)
    assert 'Topic: /chatter' in out and 'Count: 3 ' in out
    assert re.search(r'^Start: .*\(5\.000000000\)$', out, re.MULTILINE)


def test_info_on_truncated_and_missing_files_warns_in_one_line_and_exits_1(tmp_path):
    bag = tmp_path / 'whole.mcap'
    _joint_bag(bag, 400, 1_000_000, chunk_size=4000)
    data = bag.read_bytes()
    half = tmp_path / 'half.mcap'
    half.write_bytes(data[:len(data) // 2])

    result = _run('info', str(half))
    assert result.returncode == 1
    assert 'Traceback' not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith('bag info: warning: ') and 'truncated' in line
    count = int(re.search(r'^Messages:\s+(\d+)$', result.stdout, re.MULTILINE).group(1))
    assert 0 < count < 400 + 40

    missing = _run('info', str(tmp_path / 'missing.mcap'))
    assert missing.returncode == 1 and missing.stdout == ''
    assert missing.stderr.strip() == f'bag info: error: {tmp_path / "missing.mcap"}: no such file'


def test_bad_input_gives_one_clear_line_and_exit_1(tmp_path, capsys):
    from arm2r.bag.cli import main

    bag = tmp_path / 'ok.mcap'
    _joint_bag(bag, 30, 10_000_000)
    data = bytearray(bag.read_bytes())
    data[len(data) // 2] ^= 0x04
    flipped = tmp_path / 'flipped.mcap'
    flipped.write_bytes(bytes(data))
    text = tmp_path / 'notes.mcap'
    text.write_text('not a bag\n')
    only_chatter = tmp_path / 'chatter.mcap'
    with BagWriter(only_chatter) as writer:
        writer.add_channel('/chatter', 'std_msgs/msg/String')
        writer.write('/chatter', _cdr(__import__('std_msgs.msg').msg.String(data='x')), 1)

    cases = [
        (['info', str(flipped)], 'warning: .*corrupt'),
        (['info', str(text)], 'error: .*not an MCAP file'),
        (['play', str(bag), '--topics', '/nope'], 'error: no topic of .* matches'),
        (['play', str(bag), '--remap', 'nonsense'], "error: bad --remap rule 'nonsense'"),
        (['play', str(bag), '--rate', '0'], 'error: --rate must be'),
        (['play', str(tmp_path / 'missing.mcap')], 'error: .*no such file'),
        (['plot', str(only_chatter), '-o', str(tmp_path / 'x.png')],
         'error: .*no sensor_msgs/msg/JointState messages'),
        (['plot', str(bag), '-o', str(tmp_path / 'no' / 'dir' / 'x.png')],
         'error: cannot write'),
        (['record', '-o', str(bag)], 'error: .*already exists'),
    ]
    for argv, pattern in cases:
        assert main(argv) == 1, argv
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, (argv, captured.err)
        assert re.search(pattern, lines[0]), (argv, lines[0])
        assert lines[0].startswith(f'bag {argv[0]}: ')
    assert bag_summary(bag).complete  # the refused record did not touch the existing bag


def test_plot_writes_a_png_with_the_forward_kinematics_or_the_pose_path(tmp_path):
    from arm2r.bag.plot import plot_bag

    bag = tmp_path / 'fk.mcap'
    _joint_bag(bag, 50, 20_000_000)
    png = tmp_path / 'fk.png'
    result = plot_bag(bag, png, l1=1.0, l2=0.8)
    content = png.read_bytes()
    assert content.startswith(b'\x89PNG\r\n\x1a\n') and len(content) > 20_000
    assert result.path_source.startswith('forward kinematics of /joint_states')
    assert (result.joint_messages, result.path_points) == (50, 50)
    assert result.joints == ['joint1', 'joint2'] and result.complete

    with_pose = tmp_path / 'pose.mcap'
    _joint_bag(with_pose, 20, 20_000_000, pose_topic='/kinematics/end_effector_pose')
    result = plot_bag(with_pose, tmp_path / 'pose.png')
    assert result.path_source == '/kinematics/end_effector_pose' and result.path_points == 20
    assert (tmp_path / 'pose.png').stat().st_size > 20_000

    # A foreign bag with a non-finite position: plotted, the point left out of the FK path.
    holed = tmp_path / 'nan.mcap'
    with BagWriter(holed) as writer:
        writer.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
        for i in range(5):
            message = _joint_state(i)
            if i == 2:
                message.position = [math.nan, 0.0]
            writer.write('/joint_states', _cdr(message), 5_000_000_000 + i * 20_000_000)
    result = plot_bag(holed, tmp_path / 'nan.png')
    assert (result.joint_messages, result.path_points) == (5, 4)


# ---------------------------------------------------------------------------------------------
# QoS and argument helpers


def test_playback_qos_follows_the_recorded_publishers():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from arm2r.bag import QosRecord, qos_profiles_yaml
    from arm2r.bag.play import playback_qos

    latched = playback_qos(qos_profiles_yaml([
        QosRecord(reliability='best_effort', durability='transient_local')] * 2))
    assert latched.reliability == ReliabilityPolicy.BEST_EFFORT
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert latched.depth == 10
    # rosbag2 metadata version 8 wrote rmw enum numbers: 2 = best effort, 1 = transient local.
    old = playback_qos('- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n')
    assert (old.reliability, old.durability) == (ReliabilityPolicy.BEST_EFFORT,
                                                 DurabilityPolicy.TRANSIENT_LOCAL)
    mixed = playback_qos(qos_profiles_yaml([QosRecord(reliability='best_effort'), QosRecord()]))
    for default in (mixed, playback_qos(''), playback_qos('{not: [yaml')):
        assert default.reliability == ReliabilityPolicy.RELIABLE
        assert default.durability == DurabilityPolicy.VOLATILE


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


def test_ros_arguments_are_split_from_the_tool_arguments():
    from arm2r.bag.cli import split_ros_args

    assert split_ros_args(['play', 'x.mcap', '--remap', 'a:=b']) == (
        ['play', 'x.mcap', '--remap', 'a:=b'], [])
    assert split_ros_args(['record', '--ros-args', '-p', 'use_sim_time:=true']) == (
        ['record'], ['--ros-args', '-p', 'use_sim_time:=true'])
    assert split_ros_args(['record', '--ros-args', '-r', '__ns:=/x', '--', '/a']) == (
        ['record', '/a'], ['--ros-args', '-r', '__ns:=/x', '--'])


# ---------------------------------------------------------------------------------------------
# rosbag2 bag directories, topic names, /clock, message encodings

ROSBAG2_DATA = ROOT / 'test' / 'data' / 'rosbag2'  # ros2/rosbag2's own test bags (its README)
WBAG_TOPICS = [c * 3 for c in 'ABCDEFGH']  # recorded without a leading slash


def _wbag_by_topic() -> dict[str, list[str]]:
    """wbag's String texts per topic in the order of its metadata's files, by the mcap package
    and rosbags' CDR decoder."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)

    files = yaml.safe_load((ROSBAG2_DATA / 'wbag' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['relative_file_paths']
    out: dict[str, list[str]] = {t: [] for t in WBAG_TOPICS}
    for name in files:
        with open(ROSBAG2_DATA / 'wbag' / name, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                out[channel.topic].append(
                    store.deserialize_cdr(message.data, 'std_msgs/msg/String').data)
    return out


def test_info_on_a_split_rosbag2_bag_lists_its_files_and_counts_every_message():
    result = _run('info', str(ROSBAG2_DATA / 'wbag'))
    assert result.returncode == 0, result.stderr
    files = re.findall(r'(\S+wbag_\d\.mcap)$', result.stdout, re.MULTILINE)
    assert [Path(f).name for f in files] == [f'wbag_{i}.mcap' for i in range(5)]
    assert re.search(r'^Messages:\s+6074$', result.stdout, re.MULTILINE)
    counts = dict(re.findall(r'Topic: (\S+)\s+\|.*?\| Count: (\d+) \|', result.stdout))
    assert {t: int(c) for t, c in counts.items()} == {
        t: len(m) for t, m in _wbag_by_topic().items()}


def test_play_process_plays_every_message_of_a_split_rosbag2_bag_in_order(ros_context,
                                                                        executor):
    """The 5 files of wbag, played as one bag: each topic's messages all arrive, in order."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    expected = _wbag_by_topic()
    node = Node('bag_test_split_listener', context=ros_context)
    executor.add_node(node)
    received: dict[str, list[str]] = {t: [] for t in WBAG_TOPICS}
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic in WBAG_TOPICS:  # (the wire adds CDR padding: compare the texts, not the bytes)
        node.create_subscription(String, '/' + topic,
                                 lambda m, t=topic: received[t].append(m.data), deep)
    # The bag spans 2 us of log time: at rate 4e-7 it plays over 5 s.
    stderr = _play_while_spinning(
        executor, [str(ROSBAG2_DATA / 'wbag'), '--rate', '4e-7', '--delay', '15'],
        lambda: received == expected, 60.0)
    assert 'published 6074 messages' in stderr
    assert {t: len(m) for t, m in received.items()} == {t: len(m) for t, m in expected.items()}
    assert received == expected


def test_player_selects_topics_with_or_without_the_leading_slash(tmp_path, ros_context):
    from arm2r.bag.play import BagPlayer
    from arm2r.bag.plan import parse_remaps

    messages = io.StringIO()
    player = BagPlayer(ROSBAG2_DATA / 'wbag', context=ros_context, topics=['AAA', '/BBB'],
                       remap=parse_remaps(['AAA:=/replay/AAA']), discovery_wait=0.0,
                       message_stream=messages)
    try:
        assert player.played_topics == ['AAA', 'BBB']
        assert player.resolve_topic_name(player.target('AAA')) == '/replay/AAA'
        assert 'playing AAA as /replay/AAA' in messages.getvalue()
        assert 'not played' not in messages.getvalue()
    finally:
        player.destroy_node()
    bag = tmp_path / 'slash.mcap'
    _joint_bag(bag, 3, 10_000_000)
    player = BagPlayer(bag, context=ros_context, topics=['joint_states'], discovery_wait=0.0,
                       message_stream=io.StringIO())
    try:
        assert player.played_topics == ['/joint_states']
    finally:
        player.destroy_node()


def test_player_with_clock_does_not_play_a_recorded_clock(ros_context):
    from arm2r.bag.play import BagPlayer

    reach = ROOT / 'bags' / 'reach.mcap'  # records /clock
    messages = io.StringIO()
    player = BagPlayer(reach, context=ros_context, clock_hz=50.0, discovery_wait=0.0,
                       message_stream=messages)
    try:
        assert '/clock' not in player.played_topics and '/joint_states' in player.played_topics
        assert re.search(r'--clock: not playing the recorded /clock', messages.getvalue())
    finally:
        player.destroy_node()
    player = BagPlayer(reach, context=ros_context, discovery_wait=0.0,
                       message_stream=io.StringIO())
    try:
        assert '/clock' in player.played_topics  # without --clock the recorded one plays
    finally:
        player.destroy_node()


def test_play_clock_on_a_shipped_bag_publishes_one_monotonic_sim_clock(ros_context, executor):
    """`bag play bags/free_fall.mcap --clock 100`: one /clock publisher, its time the bag's sim
    time (the joint states' stamps), never going back."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    bag = ROOT / 'bags' / 'free_fall.mcap'
    stamps = [deserialize_message(d, JointState).header.stamp for _, _, _, d in
              read_messages(bag, ['/joint_states'])]
    first, last = (s.sec * 10**9 + s.nanosec for s in (stamps[0], stamps[-1]))
    node = Node('bag_test_clock_listener', context=ros_context)
    executor.add_node(node)
    clocks: list[int] = []
    publishers: set[int] = set()

    def on_clock(message):
        clocks.append(message.clock.sec * 10**9 + message.clock.nanosec)
        publishers.add(len(node.get_publishers_info_by_topic('/clock')))

    node.create_subscription(Clock, '/clock', on_clock, QoSProfile(depth=100))
    node.create_subscription(JointState, '/joint_states', lambda _m: None, 10)
    process = subprocess.Popen(
        [*TOOL, 'play', str(bag), '--clock', '100', '--rate', '3', '--delay', '15'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        spin_until(executor, lambda: process.poll() is not None, 60.0)
        spin_until(executor, lambda: False, 0.2)
    finally:
        _stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert 'not playing the recorded /clock' in stderr
    assert len(clocks) > 20
    assert publishers == {1}
    assert clocks == sorted(clocks)
    assert first - 10_000_000 <= clocks[0] and clocks[-1] <= last
    assert clocks[-1] - clocks[0] > (last - first) / 2  # it advanced with the bag


def _non_cdr_bag(path: Path, encodings: dict[str, str]) -> None:
    """A rosbag2-profile bag with a JointState channel per topic in the given encodings."""
    from mcap.writer import Writer

    from arm2r.bag import message_definition

    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('sensor_msgs/msg/JointState', 'ros2msg',
                                        message_definition(JOINT_STATE).encode())
        for i, (topic, encoding) in enumerate(encodings.items()):
            channel = writer.register_channel(topic, encoding, schema)
            data = _cdr(_joint_state(i)) if encoding == 'cdr' else b'{"position": [0, 0]}'
            writer.add_message(channel, log_time=i + 1, data=data, publish_time=i + 1)
        writer.finish()


JOINT_STATE = 'sensor_msgs/msg/JointState'


def test_player_skips_and_plot_refuses_channels_that_are_not_cdr(tmp_path, ros_context):
    from arm2r.bag.play import BagPlayer
    from arm2r.bag.plot import plot_bag

    mixed = tmp_path / 'mixed.mcap'
    _non_cdr_bag(mixed, {'/js_json': 'json', '/js': 'cdr'})
    messages = io.StringIO()
    player = BagPlayer(mixed, context=ros_context, discovery_wait=0.0, message_stream=messages)
    try:
        assert player.played_topics == ['/js']
        assert ("skipping /js_json: message encoding 'json', not 'cdr' (only CDR is played)"
                in messages.getvalue())
    finally:
        player.destroy_node()
    only_json = tmp_path / 'json.mcap'
    _non_cdr_bag(only_json, {'/js_json': 'json'})
    with pytest.raises(BagError, match='nothing to play.*CDR'):
        BagPlayer(only_json, context=ros_context, discovery_wait=0.0,
                  message_stream=io.StringIO())
    with pytest.raises(BagError, match="cannot plot /js_json: message encoding 'json'"):
        plot_bag(mixed, tmp_path / 'x.png', joint_topic='js_json')
    with pytest.raises(BagError, match="no sensor_msgs/msg/JointState messages to plot.*"
                                       "/js_json: message encoding 'json'"):
        plot_bag(only_json, tmp_path / 'y.png')
    assert plot_bag(mixed, tmp_path / 'z.png', joint_topic='js').joint_topics == ['/js']
