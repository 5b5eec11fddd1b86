"""``bag play`` (arm2r.bag.play): BagPlayer in-process and the player as a process publishing into
this one (played messages compared byte for byte with the bag), live publishers, offsets, loops,
/clock, rosbag2 bag directories, non-CDR channels, the QoS it publishes with.
"""

from __future__ import annotations

import io
import re
import subprocess
import threading
import time

import pytest
from bag_helpers import (
    ROOT,
    ROSBAG2_DATA,
    TOOL,
    WBAG_TOPICS,
    joint_bag,
    non_cdr_bag,
    play_while_spinning,
    run_tool,
    stop,
    wbag_by_topic,
)
from ros_helpers import spin_until

from arm2r.bag import BagError, BagWriter, read_messages


def test_play_process_delivers_the_bag_bytes_in_order_with_the_recorded_spacing(
        tmp_path, ros_context, executor):
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    bag = tmp_path / 'play.mcap'
    n, spacing_ns, rate = 40, 25_000_000, 2.0
    sent = joint_bag(bag, n, spacing_ns, topic='/bag_test/play_src')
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
    play_while_spinning(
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
    joint_bag(bag, 10, 10_000_000)  # 10 joint states over 0.09 s, 1 chatter at t0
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
    joint_bag(bag, 5, 10_000_000, topic='/bag_test/live_js')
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
    joint_bag(bag, 100, 30_000_000, topic='/bag_test/late_js')  # 3 s of joint states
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
    sent = joint_bag(bag, 5, 10_000_000, topic='/bag_test/cli_js')
    live = Node('bag_test_live_publisher', context=ros_context)
    executor.add_node(live)
    publisher = live.create_publisher(JointState, '/bag_test/cli_js', 10)
    arrivals: list[bytes] = []
    live.create_subscription(JointState, '/bag_test/cli_js', arrivals.append,
                             QoSProfile(depth=100), raw=True)
    play = ['play', str(bag), '--topics', '/bag_test/cli_js', '--discovery-wait', '10']
    refused = run_tool(*play)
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
        stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert arrivals == sent
    warnings = [x for x in stderr.splitlines() if 'warning' in x]
    assert warnings == ['bag play: warning: --force: playing next to live publishers on '
                        '/bag_test/cli_js (/bag_test_live_publisher)'], stderr
    live.destroy_publisher(publisher)
    alone = run_tool(*play[:-2], '--discovery-wait', '1')
    assert alone.returncode == 0, alone.stderr
    assert 'warning' not in alone.stderr and 'published 5 messages' in alone.stderr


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


def test_play_process_plays_every_message_of_a_split_rosbag2_bag_in_order(ros_context,
                                                                        executor):
    """The 5 files of wbag, played as one bag: each topic's messages all arrive, in order."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    expected = wbag_by_topic()
    node = Node('bag_test_split_listener', context=ros_context)
    executor.add_node(node)
    received: dict[str, list[str]] = {t: [] for t in WBAG_TOPICS}
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for topic in WBAG_TOPICS:  # (the wire adds CDR padding: compare the texts, not the bytes)
        node.create_subscription(String, '/' + topic,
                                 lambda m, t=topic: received[t].append(m.data), deep)
    # The bag spans 2 us of log time: at rate 4e-7 it plays over 5 s.
    stderr = play_while_spinning(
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
    joint_bag(bag, 3, 10_000_000)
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
        stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert 'not playing the recorded /clock' in stderr
    assert len(clocks) > 20
    assert publishers == {1}
    assert clocks == sorted(clocks)
    assert first - 10_000_000 <= clocks[0] and clocks[-1] <= last
    assert clocks[-1] - clocks[0] > (last - first) / 2  # it advanced with the bag


def test_player_skips_and_plot_refuses_channels_that_are_not_cdr(tmp_path, ros_context):
    from arm2r.bag.play import BagPlayer
    from arm2r.bag.plot import plot_bag

    mixed = tmp_path / 'mixed.mcap'
    non_cdr_bag(mixed, {'/js_json': 'json', '/js': 'cdr'})
    messages = io.StringIO()
    player = BagPlayer(mixed, context=ros_context, discovery_wait=0.0, message_stream=messages)
    try:
        assert player.played_topics == ['/js']
        assert ("skipping /js_json: message encoding 'json', not 'cdr' (only CDR is played)"
                in messages.getvalue())
    finally:
        player.destroy_node()
    only_json = tmp_path / 'json.mcap'
    non_cdr_bag(only_json, {'/js_json': 'json'})
    with pytest.raises(BagError, match='nothing to play.*CDR'):
        BagPlayer(only_json, context=ros_context, discovery_wait=0.0,
                  message_stream=io.StringIO())
    with pytest.raises(BagError, match="cannot plot /js_json: message encoding 'json'"):
        plot_bag(mixed, tmp_path / 'x.png', joint_topic='js_json')
    with pytest.raises(BagError, match="no sensor_msgs/msg/JointState messages to plot.*"
                                       "/js_json: message encoding 'json'"):
        plot_bag(only_json, tmp_path / 'y.png')
    assert plot_bag(mixed, tmp_path / 'z.png', joint_topic='js').joint_topics == ['/js']
