"""Every file in bags/ opens in two independent readers with the counts `bag info` prints.

The readers: the `rosbags` package (an independent rosbag2 implementation, which also
deserialises every message) and the `mcap` package's own reader. The counts they find per topic
must equal the per-topic counts in the text `bag info` prints for the same file.
"""

from __future__ import annotations

import collections
import re
import subprocess
import sys
from pathlib import Path

import pytest

BAGS = sorted((Path(__file__).resolve().parents[1] / 'bags').glob('*.mcap'))


def test_bags_are_shipped():
    assert len(BAGS) >= 4, BAGS


def _info_counts(path: Path) -> dict[str, int]:
    result = subprocess.run([sys.executable, '-m', 'arm2r.bag.cli', 'info', str(path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    counts = dict(re.findall(r'Topic: (\S+)\s+\|.*?\| Count: (\d+) \|', result.stdout))
    total = int(re.search(r'^Messages:\s+(\d+)', result.stdout, re.M).group(1))
    assert sum(int(c) for c in counts.values()) == total
    return {topic: int(n) for topic, n in counts.items()}


@pytest.mark.parametrize('path', BAGS, ids=lambda p: p.name)
def test_readers_agree_with_bag_info(path):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    by_rosbags: collections.Counter[str] = collections.Counter()
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            by_rosbags[connection.topic] += 1
    by_mcap: collections.Counter[str] = collections.Counter()
    with open(path, 'rb') as stream:
        for schema, channel, _ in make_reader(stream).iter_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            by_mcap[channel.topic] += 1
    info = _info_counts(path)
    assert dict(by_rosbags) == dict(by_mcap) == info
    assert sum(info.values()) > 0


PERIOD_NS = 10_000_000  # the simulator's default publish period (100 Hz)


@pytest.mark.parametrize('path', BAGS, ids=lambda p: p.name)
def test_log_times_are_the_sim_time_of_the_recorded_clock(path):
    """Recorded with use_sim_time: each joint state is logged at the /clock time it arrived at,
    its own stamp or one period before (/clock and the state reach the recorder in either
    order), so a timeline over log times shows the simulated seconds."""
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from arm2r.bag import read_messages

    def ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    lags = {'/joint_states': [], '/clock': []}
    log_times = []
    for topic, _, log_time, data in read_messages(path):
        log_times.append(log_time)
        if topic == '/joint_states':
            lags[topic].append(ns(deserialize_message(data, JointState).header.stamp) - log_time)
        elif topic == '/clock':
            lags[topic].append(ns(deserialize_message(data, Clock).clock) - log_time)
    assert len(lags['/joint_states']) > 100 and lags['/clock']
    for topic, values in lags.items():
        assert 0 <= min(values) and max(values) <= PERIOD_NS, (topic, min(values), max(values))
    assert log_times == sorted(log_times)
