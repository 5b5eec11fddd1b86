"""Shared helpers of the ``bag`` tests with ROS (test_bag_record, test_bag_play, test_bag_cli):
messages, bags written for a test, the ``bag`` command as a subprocess, rosbag2's own bags."""

from __future__ import annotations

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from ros_helpers import spin_until

from arm2r.bag import BagWriter

ROOT = Path(__file__).resolve().parents[1]
TOOL = [sys.executable, '-m', 'arm2r.bag.cli']
ROSBAG2_DATA = ROOT / 'test' / 'data' / 'rosbag2'  # ros2/rosbag2's own test bags (its README)
WBAG_TOPICS = [c * 3 for c in 'ABCDEFGH']  # recorded without a leading slash
JOINT_STATE = 'sensor_msgs/msg/JointState'


def joint_state(i: int):
    from sensor_msgs.msg import JointState

    message = JointState(name=['joint1', 'joint2'], position=[0.01 * i, -0.02 * i],
                         velocity=[float(i), 0.5], effort=[1.5, -float(i)])
    message.header.stamp.sec = i
    message.header.frame_id = 'base_link'
    return message


def cdr(message) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(message)


class Lines:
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


def record_process(*args: str) -> tuple[subprocess.Popen, Lines]:
    process = subprocess.Popen([*TOOL, 'record', *args], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    return process, Lines(process.stderr)


def run_tool(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*TOOL, *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)


def play_while_spinning(executor, args: list[str], done, timeout: float) -> str:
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
        stop(process)
    _, stderr = process.communicate()
    assert process.returncode == 0, stderr
    assert 'Traceback' not in stderr
    return stderr


def joint_bag(path: Path, n: int, spacing_ns: int, topic: str = '/joint_states',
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
            datas.append(cdr(joint_state(i)))
            bag.write(topic, datas[-1], t)
            if pose_topic:
                pose = PoseStamped()
                pose.pose.position.x = 1.0 + 0.01 * i
                pose.pose.position.y = 0.3
                bag.write(pose_topic, cdr(pose), t)
            if i % 10 == 0:
                from std_msgs.msg import String

                bag.write('/chatter', cdr(String(data=f'note {i}')), t)
    return datas


def wbag_by_topic() -> dict[str, list[str]]:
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


def non_cdr_bag(path: Path, encodings: dict[str, str]) -> None:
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
            data = cdr(joint_state(i)) if encoding == 'cdr' else b'{"position": [0, 0]}'
            writer.add_message(channel, log_time=i + 1, data=data, publish_time=i + 1)
        writer.finish()
