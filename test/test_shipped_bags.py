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
    result = subprocess.run([sys.executable, '-m', 'arm2r.bag.tool', 'info', str(path)],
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
