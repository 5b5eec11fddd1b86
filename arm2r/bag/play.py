"""``bag play`` as a node: :class:`BagPlayer` publishes a bag's recorded bytes with their timing.

What is played, as what and from when is :func:`arm2r.bag.plan.plan_play`; when each message
is due is :class:`arm2r.bag.plan.ReplayTiming`. This module owns the publishers, the check for
live publishers on the played topics and the sleeping between messages.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TextIO

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from arm2r.bag.console import Console, progress_text
from arm2r.bag.mcap_io import BagError, BagReader, BagSummary, bag_summary
from arm2r.bag.plan import (
    ReplayTiming,
    check_positive,
    name_listing,
    plan_play,
    playback_policies,
)
from arm2r.ros.common import ns_to_stamp

PLAY_DEPTH = 10
#: How long ``bag play`` lets discovery run before it looks for live publishers on its topics
#: (s, wall). Measured on 2 cores at load 8: of 15 new participants, 11 knew the live arm's
#: publishers within 0.5 s of creating their node, 4 took 1.17 to 1.80 s (a lost first answer
#: waits for the next announcement). The check while playing covers the rest.
DISCOVERY_WAIT_S = 2.0
#: While playing, the played topics are checked for other publishers this often (s, wall):
#: discovery can take a few seconds on a loaded host (a missed announcement is repeated after
#: Fast DDS's 3 s period), so a live publisher found late still stops the replay.
GRAPH_CHECK_S = 0.5
#: How a publisher whose node is not (yet) known to discovery is named.
UNKNOWN_NODE = 'an undiscovered node'


def playback_qos(qos_yaml: str) -> QoSProfile:
    """Publisher QoS for playback: :func:`arm2r.bag.plan.playback_policies`, depth 10."""
    reliability, durability = playback_policies(qos_yaml)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PLAY_DEPTH,
                      reliability=ReliabilityPolicy[reliability.upper()],
                      durability=DurabilityPolicy[durability.upper()])


@dataclass
class PlayResult:
    """What :meth:`BagPlayer.play` did."""

    published: int = 0
    loops: int = 0
    interrupted: bool = False
    wall_time: float = 0.0  # s, from the first message on (the --delay wait not included)


class _Stopped(Exception):  # noqa: N818 - control flow, not an error
    pass


class _LivePublishers(Exception):  # noqa: N818 - control flow: carries the listing
    pass


def _node_of(info) -> str:
    """The fully qualified node name of a TopicEndpointInfo (rmw reports a participant whose
    node names have not arrived yet as _NODE_NAME_UNKNOWN_)."""
    if info.node_name == '_NODE_NAME_UNKNOWN_':
        return UNKNOWN_NODE
    return info.node_namespace.rstrip('/') + '/' + info.node_name


class BagPlayer(Node):
    """Publish a bag's messages with their recorded timing: ``bag play`` as a node.

    Publishers are created for the topics :func:`~arm2r.bag.plan.plan_play` selects
    (``topics``, renamed by ``remap``) with :func:`playback_qos`; every topic left out is one
    warning, and having nothing left to play is a :class:`BagError`. :meth:`play` blocks until
    the end (or ``should_stop()``), sleeping between messages by ``(t_i - t_0) / rate`` of wall
    time.

    Before any publisher is created, discovery runs for ``discovery_wait`` s and each topic to
    be published (``/clock`` too with ``clock_hz``) is checked for live publishers
    (:meth:`live_publishers`): if one has any, that is a :class:`BagError` naming the topics
    and their publishers, or with ``force`` one warning line and the bag is played anyway.
    Without ``force`` the check is repeated every ``GRAPH_CHECK_S`` while playing: a publisher
    discovered late stops :meth:`play` with a :class:`BagError` saying how much was played.
    """

    def __init__(self, path: str | os.PathLike, *, context: Context | None = None,
                 topics: Iterable[str] | None = None, remap: dict[str, str] | None = None,
                 rate: float = 1.0, loop: bool = False, start_offset: float = 0.0,
                 delay: float = 0.0, clock_hz: float | None = None,
                 progress_stream: TextIO | None = None, message_stream: TextIO | None = None,
                 node_name: str = 'arm2r_bag_player', force: bool = False,
                 discovery_wait: float = DISCOVERY_WAIT_S) -> None:
        check_positive('--rate', rate)
        check_positive('--discovery-wait', discovery_wait, allow_zero=True)
        check_positive('--start-offset', start_offset, allow_zero=True)
        check_positive('--delay', delay, allow_zero=True)
        check_positive('--clock', clock_hz)
        self.path = path
        self.rate = float(rate)
        self.loop = loop
        self.delay = float(delay)
        self.clock_hz = clock_hz
        self._console = Console('play', message_stream,
                                rclpy.logging.get_logger(node_name).warning)
        self._progress = Console('play', progress_stream) if progress_stream else None
        self.summary: BagSummary = bag_summary(path)
        self.plan = plan_play(self.summary, topics=topics, remap=remap,
                              start_offset=start_offset, warn=self._console.warn)
        classes = dict(self.plan.classes)
        super().__init__(node_name, context=context, start_parameter_services=False)
        self._play_publishers: dict[str, object] = {}
        try:
            if clock_hz:  # one /clock: the bag time replaces a recorded clock
                for topic in [t for t in classes
                              if self.resolve_topic_name(self.target(t)) == '/clock']:
                    del classes[topic]
                    self._console.warn(f'--clock: not playing the recorded {topic} (/clock is '
                                       'published from the bag time instead)')
            targets = [self.target(topic) for topic in classes]
            watched = list(dict.fromkeys(self.resolve_topic_name(t) for t in (
                targets + (['/clock'] if clock_hz else []))))
            live = self.live_publishers(watched, discovery_wait)
        except Exception as exc:  # an invalid remapped name, ...
            super().destroy_node()
            raise BagError(f'cannot create publishers: {exc}') from None
        if live:
            listing = '; '.join(f'{topic} ({nodes})' for topic, nodes in live.items())
            if not force:
                super().destroy_node()
                raise BagError(f'refusing to play: live publishers on {listing}; the bag '
                               'would drive whatever subscribes (stop them, --remap the '
                               'topics, or --force)')
            self._console.warn(f'--force: playing next to live publishers on {listing}')
        self._watched = [] if force else watched
        self._next_graph_check = 0.0
        try:
            for topic, cls in classes.items():
                self._play_publishers[topic] = self.create_publisher(
                    cls, self.target(topic), playback_qos(self.plan.topics[topic].qos_yaml))
            self._clock_publisher = None
            if clock_hz:
                from rosgraph_msgs.msg import Clock as ClockMsg

                self._clock_msg_type = ClockMsg
                # Reliable keep-last 1 matches both reliable and best-effort /clock readers.
                self._clock_publisher = self.create_publisher(ClockMsg, '/clock', QoSProfile(
                    depth=1))
        except Exception as exc:  # invalid remapped name, ...
            super().destroy_node()
            raise BagError(f'cannot create publishers: {exc}') from None
        for topic in classes:
            target, summary = self.target(topic), self.plan.topics[topic]
            self._console.say(f'playing {topic}' + (f' as {target}' if target != topic else '')
                              + f' [{summary.type_name}, {summary.count} messages]')

    @property
    def played_topics(self) -> list[str]:
        return list(self._play_publishers)

    def target(self, topic: str) -> str:
        """The name ``topic`` of the bag is published as: its --remap target, else itself."""
        return self.plan.target(topic)

    def live_publishers(self, topics: Iterable[str], wait_s: float) -> dict[str, str]:
        """The topics of ``topics`` (resolved names) that other nodes publish after ``wait_s``
        s of discovery, each with its publishers' names (at most 4 named)."""
        topics = list(topics)
        deadline = time.monotonic() + wait_s
        while True:
            found = self._other_publishers(topics)
            # Early out once every topic has a publisher of known name; else discovery gets
            # its full time.
            named = all(UNKNOWN_NODE not in names for names in found.values())
            if (len(found) == len(topics) and named) or time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        return {topic: name_listing(names) for topic, names in found.items()}

    def _other_publishers(self, topics: list[str]) -> dict[str, list[str]]:
        """The node names of the publishers on each of ``topics`` that has one, but this."""
        me = self.get_fully_qualified_name()
        found = {}
        for topic in topics:
            names = [name for name in map(_node_of, self.get_publishers_info_by_topic(topic))
                     if name != me]
            if names:
                found[topic] = names
        return found

    def _check_still_alone(self, now: float) -> None:
        """Raise _LivePublishers (with the listing) when a played topic gained a publisher."""
        if not self._watched or now < self._next_graph_check:
            return
        self._next_graph_check = now + GRAPH_CHECK_S
        if self._other_publishers(self._watched):
            listing = self.live_publishers(self._watched, 0.0)
            raise _LivePublishers('; '.join(f'{t} ({nodes})' for t, nodes in listing.items()))

    def wait_for_subscribers(self, timeout: float, should_stop: Callable[[], bool]) -> bool:
        """Wait up to ``timeout`` s until every publisher has a matched subscriber."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if should_stop():
                raise _Stopped
            if all(p.get_subscription_count() > 0 for p in self._play_publishers.values()):
                return True
            time.sleep(0.01)
        return all(p.get_subscription_count() > 0 for p in self._play_publishers.values())

    def play(self, should_stop: Callable[[], bool] | None = None) -> PlayResult:
        """Publish everything (``loop``: again and again) until the end or ``should_stop()``."""
        if should_stop is None:
            context = self.context
            should_stop = lambda: not context.ok()  # noqa: E731
        result = PlayResult()
        started = time.monotonic()
        late = None
        try:
            if self.delay > 0:
                self.wait_for_subscribers(self.delay, should_stop)
            started = time.monotonic()
            while True:
                if should_stop():
                    raise _Stopped
                result.loops += 1
                self._play_once(should_stop, result)
                if not self.loop:
                    break
        except _Stopped:
            result.interrupted = True
        except _LivePublishers as exc:
            result.interrupted = True
            late = str(exc)
        result.wall_time = time.monotonic() - started
        for publisher in self._play_publishers.values() if late is None else ():
            try:  # let reliable readers get the tail before the publishers go away
                publisher.wait_for_all_acked(Duration(seconds=1.0))
            except Exception:  # noqa: BLE001 - best effort only, e.g. unsupported by the rmw
                pass
        if self._progress:
            self._progress.close()
        if late is not None:
            raise BagError(f'stopped after {result.published} messages: live publishers '
                           f'appeared on {late} (discovered after the start; stop them, '
                           '--remap the topics, or --force)')
        return result

    def _play_once(self, should_stop: Callable[[], bool], result: PlayResult) -> None:
        timing = ReplayTiming(self.plan.start_ns, self.plan.end_ns, self.rate)
        t0 = time.monotonic()
        period = 1.0 / self.clock_hz if self.clock_hz else None
        next_clock = t0
        next_progress = t0

        def wait_until(target: float) -> None:
            nonlocal next_clock, next_progress
            while True:
                if should_stop():
                    raise _Stopped
                now = time.monotonic()
                self._check_still_alone(now)
                if period is not None and now >= next_clock:
                    self._publish_clock(timing.bag_time_ns(now - t0))
                    next_clock = max(next_clock + period, now - period)
                if self._progress is not None and now >= next_progress:
                    self._progress.status(progress_text(now - t0, timing.total_s, self.rate))
                    next_progress = now + 0.1
                if now >= target:
                    return
                wake = min(target, now + 0.05)
                if period is not None:
                    wake = min(wake, next_clock)
                time.sleep(max(0.0, wake - now))

        reader = BagReader(self.path)
        for channel, log_time, _, data in reader.messages(self._play_publishers):
            due = timing.due_s(log_time)
            if due is None:
                continue
            wait_until(t0 + due)
            self._play_publishers[channel.topic].publish(data)
            result.published += 1
        if self._progress is not None:
            self._progress.status(progress_text(time.monotonic() - t0, timing.total_s,
                                                self.rate))

    def _publish_clock(self, stamp_ns: int) -> None:
        message = self._clock_msg_type()
        message.clock = ns_to_stamp(stamp_ns)
        self._clock_publisher.publish(message)


__all__ = ['DISCOVERY_WAIT_S', 'GRAPH_CHECK_S', 'PLAY_DEPTH', 'BagPlayer', 'PlayResult',
           'playback_qos']
