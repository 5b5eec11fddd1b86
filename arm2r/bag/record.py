"""``bag record`` as a node: :class:`BagRecorder` writes the graph's messages into one MCAP file.

It subscribes with ``raw=True`` and stores the exact wire bytes; the log time is the receive
time on the node's clock (wall time, or /clock with ``use_sim_time``). Which topics it takes is
:func:`arm2r.bag.plan.records_topic`; the file layer is :class:`arm2r.bag.BagWriter`.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Iterable
from typing import TextIO

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from arm2r.bag.console import Console, human_size
from arm2r.bag.mcap_io import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_INTERVAL,
    BagError,
    BagWriter,
    QosRecord,
    message_definition,
    qos_profiles_yaml,
    type_hash,
)
from arm2r.bag.plan import (
    absolute_topic,
    check_positive,
    message_class,
    records_topic,
    type_hash_string,
)

# Subscription history while recording: deep, because a Python callback can fall behind a
# fast publisher for a moment and KEEP_LAST would then drop messages.
RECORD_DEPTH = 1000


def _policy_name(policy) -> str:
    return policy.name.lower() if hasattr(policy, 'name') else str(policy)


def qos_record(profile: QoSProfile) -> QosRecord:
    """A publisher's QoS as rosbag2 records it (Fast DDS reports history as unknown, depth 0)."""
    return QosRecord(
        history=_policy_name(profile.history),
        depth=int(profile.depth),
        reliability=_policy_name(profile.reliability),
        durability=_policy_name(profile.durability),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=_policy_name(profile.liveliness),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offers: Iterable[QoSProfile]) -> QoSProfile:
    """QoS to record with, compatible with every offer (rosbag2's adapt_request_to_offers).

    Reliable only if every publisher is reliable, transient-local only if every one is.
    """
    offers = list(offers)
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                   for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class BagRecorder(Node):
    """Record topics into one MCAP file: ``bag record`` as a node.

    ``topics=None`` records every topic with a publisher in the graph (re-scanned every
    ``discovery_period`` s), except :data:`arm2r.bag.plan.EXCLUDED_TOPICS` and hidden topics
    unless ``include_all``. A topic is subscribed once it has a publisher, with a QoS compatible
    with all its publishers, whose offered QoS goes into the bag. ``max_messages`` /
    ``duration`` (s, wall) set ``done``; :meth:`close` (or destroying the node) finishes the
    file.

    Example (in-process, with an executor spinning it)::

        recorder = BagRecorder('out.mcap', ['/joint_states'], context=context)
        executor.add_node(recorder)
        ...spin...
        recorder.close()

    """

    def __init__(self, output: str | os.PathLike, topics: Iterable[str] | None = None, *,
                 context: Context | None = None, include_all: bool = False,
                 max_messages: int | None = None, duration: float | None = None,
                 discovery_period: float = 1.0, status_period: float = 0.5,
                 status_stream: TextIO | None = None, overwrite: bool = False,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL, compression: str = 'zstd',
                 use_sim_time: bool = False, node_name: str = 'arm2r_bag_recorder') -> None:
        if max_messages is not None and max_messages < 1:
            raise BagError(f'--max-messages must be >= 1 (got {max_messages})')
        check_positive('--duration', duration)
        check_positive('--discovery-period', discovery_period)
        check_positive('status period', status_period)
        self._requested = None if topics is None else [absolute_topic(t) for t in topics]
        if self._requested is not None and not self._requested:
            self._requested = None
        overrides = [Parameter('use_sim_time', value=True)] if use_sim_time else None
        super().__init__(node_name, context=context, parameter_overrides=overrides,
                         start_parameter_services=False)
        try:
            self.writer = BagWriter(output, chunk_size=chunk_size, flush_interval=flush_interval,
                                    compression=compression, overwrite=overwrite)
        except BagError:
            super().destroy_node()
            raise
        self._console = Console('record', status_stream,
                                rclpy.logging.get_logger(node_name).warning)
        self.include_all = include_all
        self.max_messages = max_messages
        self.done = False
        self.stop_reason = ''
        self.error: str | None = None
        self._recorded: dict[str, object] = {}
        self._skipped: set[str] = set()
        self._closed = False
        self._started = time.monotonic()
        self._last_count = -1
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._record_timers = [
            self.create_timer(discovery_period, self._discover, clock=steady),
            self.create_timer(status_period, self._tick, clock=steady),
        ]
        if duration is not None:
            self._record_timers.append(self.create_timer(
                duration, lambda: self._finish(f'--duration {duration:g} s reached'),
                clock=steady))
        self._console.say(f'writing {self.writer.path}'
                          + ('' if self._requested is None
                             else f' (topics: {" ".join(self._requested)})'))
        self._discover()

    @property
    def output(self):
        return self.writer.path

    @property
    def message_count(self) -> int:
        return self.writer.message_count

    @property
    def recorded_topics(self) -> list[str]:
        return list(self._recorded)

    def _discover(self) -> None:
        if self.done:
            return
        for topic, types in self.get_topic_names_and_types():
            if (topic in self._recorded or topic in self._skipped
                    or not records_topic(topic, self._requested, self.include_all)):
                continue
            offers = self.get_publishers_info_by_topic(topic)
            if not offers:
                continue  # wait for a publisher: its QoS decides ours and goes into the bag
            type_name = types[0]
            if len(types) > 1:
                self._console.warn(f'{topic} has several types ({", ".join(types)}); '
                                   f'recording {type_name}')
            try:
                cls = message_class(type_name)
                message_definition(type_name)
            except BagError as exc:
                self._console.warn(f'not recording {topic}: {exc}')
                self._skipped.add(topic)
                continue
            profiles = [o.qos_profile for o in offers]
            qos_yaml = qos_profiles_yaml(qos_record(p) for p in profiles)
            digest = type_hash(type_name) or type_hash_string(offers[0].topic_type_hash)
            self.writer.add_channel(topic, type_name, qos_yaml, topic_type_hash=digest)
            self._recorded[topic] = self.create_subscription(
                cls, topic, functools.partial(self._on_message, topic),
                subscription_qos(profiles), raw=True)
            self._console.say(f'recording {topic} [{type_name}]')

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.done:
            return
        try:
            self.writer.write(topic, data, self.get_clock().now().nanoseconds)
        except (OSError, BagError) as exc:
            self.error = f'writing {self.writer.path} failed: {exc}'
            self._finish('write error')
            return
        if self.max_messages is not None and self.writer.message_count >= self.max_messages:
            self._finish(f'--max-messages {self.max_messages} reached')

    def _tick(self) -> None:
        if self._closed:
            return
        try:
            self.writer.tick()
        except OSError as exc:
            self.error = f'writing {self.writer.path} failed: {exc}'
            self._finish('write error')
        self._show_status()

    def _show_status(self) -> None:
        count = self.writer.message_count
        self._console.status(
            f'{len(self._recorded)} topics, {count} messages, '
            f'{human_size(self.writer.bytes_written)}, {time.monotonic() - self._started:.1f} s',
            changed=count != self._last_count)
        self._last_count = count

    def _finish(self, reason: str) -> None:
        if not self.done:
            self.done = True
            self.stop_reason = reason

    def close(self) -> None:
        """Stop recording and finish the file (summary, index, footer). Idempotent."""
        if self._closed:
            return
        self._finish('closed')
        for subscription in self._recorded.values():
            self.destroy_subscription(subscription)
        for timer in self._record_timers:
            self.destroy_timer(timer)
        self._record_timers = []
        self._closed = True
        self.writer.close()
        self._show_status()
        if self._requested is not None:
            missing = [t for t in self._requested if t not in self._recorded
                       and t not in self._skipped]
            if missing:
                self._console.warn(f'never saw a publisher on {", ".join(missing)}')
        counts = ', '.join(f'{t} {c}' for t, c in self.writer.topic_counts.items())
        if counts:
            self._console.say(f'messages per topic: {counts}')
        self._console.say(f'wrote {self.writer.message_count} messages on '
                          f'{len(self._recorded)} topics to {self.writer.path} '
                          f'({human_size(self.writer.bytes_written)})')
        self._console.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


__all__ = ['RECORD_DEPTH', 'BagRecorder', 'qos_record', 'subscription_qos']
