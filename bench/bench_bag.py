"""Throughput of the bag tool with sensor_msgs/JointState (2 joints): write, read, record, play.

``measure(n_messages) -> dict`` (flat; the ``*_per_s`` keys are rates in messages/s):

* ``write_msgs_per_s`` / ``read_msgs_per_s``: :class:`arm2r.bag.BagWriter` writing ``n``
  pre-serialised messages (zstd chunks, CRCs), and :func:`arm2r.bag.bag_summary` reading and
  checking them back. No ROS.
* ``record_flood_msgs_per_s``: a ``bag record`` process receiving a flood (this process
  publishes ``n`` messages back to back, reliable, KEEP_LAST 1000): receive rate from the
  bag's log times; ``record_flood_received`` of ``n`` were kept. ``publish_flood_msgs_per_s``
  is how fast this process published (the ceiling the recorder is measured against).
* ``record_flood_events_msgs_per_s``: the same flood, recorder with ``--executor events``.
* ``record_1khz_msgs_per_s``: the same at a paced 1 kHz (min(n, 2000) messages); the
  ``record_1khz_received`` count says whether anything was lost at that rate.
* ``play_flood_msgs_per_s``: :class:`arm2r.bag.play.BagPlayer` in this process publishing a bag
  of ``n`` messages as fast as it can (``rate`` 1e6) into a ``bag record`` process;
  ``play_flood_received`` of them arrived.
* ``play_1khz_msgs_per_s``: playing a 1 kHz bag at rate 1 (achieved publish rate; nominal
  1000), with ``play_1khz_p99_lateness_s`` the 99th percentile of how late a message went out
  against its schedule, from the receive times in the recording.

Run: ``.venv/bin/python bench/bench_bag.py [N]`` (prints the dict as JSON). Uses the
environment's ROS_DOMAIN_ID (bench/run.py gives each measurement a private one).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TOPIC = '/bench/joint_states'
TOOL = [sys.executable, '-m', 'arm2r.bag.cli']


def joint_state_bytes(n: int) -> list[bytes]:
    """``n`` rclpy-serialised 2-joint JointStates, 1 ms apart (the messages of every figure)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    out = []
    for i in range(n):
        message = JointState(name=['joint1', 'joint2'], position=[1e-3 * i, -1e-3 * i],
                             velocity=[0.1, 0.2], effort=[1.0, 2.0])
        message.header.stamp.sec = i // 1000
        message.header.stamp.nanosec = (i % 1000) * 1_000_000
        out.append(serialize_message(message))
    return out


def _measure_files(n: int, folder: Path) -> dict:
    from arm2r.bag import BagWriter, bag_summary

    datas = joint_state_bytes(n)
    path = folder / 'write.mcap'
    start = time.perf_counter()
    with BagWriter(path) as bag:
        bag.add_channel(TOPIC, 'sensor_msgs/msg/JointState')
        for i, data in enumerate(datas):
            bag.write(TOPIC, data, 1_000_000 * i)
    write_s = time.perf_counter() - start
    start = time.perf_counter()
    summary = bag_summary(path)
    read_s = time.perf_counter() - start
    assert summary.complete and summary.message_count == n, summary.error
    return {'write_msgs_per_s': n / write_s, 'read_msgs_per_s': n / read_s,
            'write_bytes_per_message': path.stat().st_size / n}


class _Recorder:
    """A ``bag record`` process on TOPIC; follows its status lines."""

    def __init__(self, path: Path, executor: str = 'single') -> None:
        self.path = path
        self.process = subprocess.Popen(
            [*TOOL, 'record', TOPIC, '-o', str(path), '--discovery-period', '0.2',
             '--executor', executor],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.count = 0
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.process.stderr:
            self.lines.append(line.rstrip())
            match = re.search(r'(\d+) messages', line)
            if match:
                self.count = int(match.group(1))

    def wait_idle(self, expected: int, idle_s: float = 1.0, timeout: float = 60.0) -> None:
        """Until it has ``expected`` messages or its count stopped growing for ``idle_s``."""
        deadline = time.monotonic() + timeout
        last, since = -1, time.monotonic()
        while time.monotonic() < deadline and self.count < expected:
            if self.count != last:
                last, since = self.count, time.monotonic()
            elif time.monotonic() - since > idle_s:
                break
            time.sleep(0.05)

    def stop(self):
        from arm2r.bag import bag_summary

        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._thread.join(timeout=5)
        return bag_summary(self.path)


def _log_rate(summary) -> float | None:
    topic = summary.topics.get(TOPIC)
    if topic is None or topic.count < 2:
        return None
    return topic.frequency_hz


def _measure_record(n: int, rate_hz: float | None, folder: Path, context,
                    executor: str = 'single') -> dict:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    label = 'flood' if rate_hz is None else f'{rate_hz / 1000:g}khz'
    if executor != 'single':
        label += f'_{executor}'
    node = Node(f'bench_bag_publisher_{label}', context=context)
    publisher = node.create_publisher(JointState, TOPIC, QoSProfile(depth=1000))
    recorder = _Recorder(folder / f'record_{label}.mcap', executor)
    try:
        deadline = time.monotonic() + 30.0
        while publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline or recorder.process.poll() is not None:
                raise RuntimeError('the recorder never subscribed: '
                                   + ' | '.join(recorder.lines[-3:]))
            time.sleep(0.01)
        time.sleep(0.2)
        messages = [JointState(name=['joint1', 'joint2'], position=[1e-3 * i, 0.0],
                               velocity=[0.0, 0.0], effort=[0.0, 0.0]) for i in range(n)]
        start = time.perf_counter()
        for i, message in enumerate(messages):
            if rate_hz is not None:
                target = start + i / rate_hz
                while (now := time.perf_counter()) < target:
                    time.sleep(min(target - now, 0.0005))
            publisher.publish(message)
        publish_s = time.perf_counter() - start
        recorder.wait_idle(n)
        summary = recorder.stop()
    finally:
        if recorder.process.poll() is None:
            recorder.process.kill()
        node.destroy_node()
    received = summary.topics[TOPIC].count if TOPIC in summary.topics else 0
    out = {f'record_{label}_msgs_per_s': _log_rate(summary),
           f'record_{label}_received': received, f'record_{label}_sent': n}
    if rate_hz is None and executor == 'single':
        out['publish_flood_msgs_per_s'] = n / publish_s
    return out


def _measure_play(n: int, rate_hz: float | None, folder: Path, context) -> dict:
    from arm2r.bag import BagWriter, read_messages
    from arm2r.bag.play import BagPlayer

    label = 'flood' if rate_hz is None else f'{rate_hz / 1000:g}khz'
    source = folder / f'play_{label}_source.mcap'
    period_ns = 1_000_000 if rate_hz is None else int(round(1e9 / rate_hz))
    with BagWriter(source) as bag:
        bag.add_channel(TOPIC, 'sensor_msgs/msg/JointState')
        for i, data in enumerate(joint_state_bytes(n)):
            bag.write(TOPIC, data, 10**9 + i * period_ns)
    recorder = _Recorder(folder / f'play_{label}_received.mcap')
    player = None
    try:
        player = BagPlayer(source, context=context, rate=1e6 if rate_hz is None else 1.0,
                           delay=30.0, node_name=f'bench_bag_player_{label}')
        time.sleep(0.2)
        result = player.play()
        recorder.wait_idle(n)
        summary = recorder.stop()
    finally:
        if recorder.process.poll() is None:
            recorder.process.kill()
        if player is not None:
            player.destroy_node()
    received = summary.topics[TOPIC].count if TOPIC in summary.topics else 0
    out = {f'play_{label}_msgs_per_s': result.published / result.wall_time,
           f'play_{label}_received': received, f'play_{label}_sent': result.published}
    if rate_hz is not None and received > 1:
        # Lateness of each message against the schedule of the first one (receive times).
        times = [t for _, _, t, _ in read_messages(summary.path)]
        lateness = sorted((t - times[0]) * 1e-9 - i / rate_hz for i, t in enumerate(times))
        out[f'play_{label}_p99_lateness_s'] = lateness[int(0.99 * (len(lateness) - 1))]
    return out


def measure(n_messages: int = 20000) -> dict:
    """All the figures of the module docstring for ``n_messages`` JointState messages."""
    import rclpy
    from rclpy.context import Context

    n = int(n_messages)
    if n < 10:
        raise ValueError(f'n_messages must be >= 10 (got {n_messages})')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    results: dict = {'n_messages': n}
    with tempfile.TemporaryDirectory(prefix='bench_bag_') as tmp:
        folder = Path(tmp)
        results.update(_measure_files(n, folder))
        context = Context()
        rclpy.init(context=context)
        try:
            paced = min(n, 2000)
            results.update(_measure_record(n, None, folder, context))
            results.update(_measure_record(n, None, folder, context, 'events'))
            results.update(_measure_record(paced, 1000.0, folder, context))
            results.update(_measure_play(n, None, folder, context))
            results.update(_measure_play(paced, 1000.0, folder, context))
        finally:
            rclpy.try_shutdown(context=context)
    return results


if __name__ == '__main__':
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    print(json.dumps(measure(count), indent=2))
