"""The ``bag`` command: record, play, inspect and plot rosbag2-compatible MCAP bags.

A small stand-in for ``ros2 bag`` (not on PyPI), writing single ``.mcap`` files that rosbag2,
Foxglove and the ``rosbags`` package open (file format: :mod:`arm2r.bag`); FILE may also be a
rosbag2 bag directory (``metadata.yaml`` and its split files, read in order)::

    bag record [-o FILE] [TOPIC ...] [--all] [--max-messages N] [--duration S]
    bag play FILE [--rate R] [--loop] [--topics T ...] [--remap OLD:=NEW ...]
                  [--start-offset S] [--delay S] [--clock [HZ]] [--force]
    bag info FILE
    bag plot FILE [-o out.png] [--joint-topic T] [--pose-topic T] [--l1 M] [--l2 M]

``record`` subscribes with ``raw=True`` and stores the exact wire bytes; log time is the
receive time on the node's clock (wall time, or /clock with ``--use-sim-time``). Ctrl-C or
SIGTERM finishes the file; a SIGKILL loses at most the open chunk (``--flush-interval``).
``play`` publishes the recorded bytes with the recorded spacing and QoS (reliability and
durability of the original publishers, depth 10); it refuses to play onto a topic that
already has a live publisher (a replay next to the live arm would drive it), unless
``--force``; with ``--clock`` a recorded /clock is not played (one /clock, the bag time);
channels whose message encoding is not CDR are skipped. ``--topics`` and the topic options
match a name with or without its leading slash. ``info`` reads and checks every record; for
a truncated or corrupt file it prints what is readable, a warning line, and exits 1.

From Python: :class:`BagRecorder` and :class:`BagPlayer` are nodes taking a Context;
:func:`main` takes an argument list and returns the exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, TextIO

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from arm2r.ros.common import make_executor, ns_to_stamp, stamp_to_ns
from arm2r.stamps import NS_PER_S, seconds_to_ns
from arm2r.bag import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_INTERVAL,
    BagError,
    BagReader,
    BagSummary,
    BagWriter,
    QosRecord,
    bag_summary,
    message_definition,
    qos_profiles_yaml,
    split_type_name,
    type_hash,
)
from arm2r.bag.mcap_io import MESSAGE_ENCODING, topic_key

# Not recorded unless named or --all is given (as `ros2 bag record -a` leaves out /rosout etc.).
EXCLUDED_TOPICS = ('/clock', '/diagnostics', '/rosout', '/parameter_events')
# Subscription history while recording: deep, because a Python callback can fall behind a
# fast publisher for a moment and KEEP_LAST would then drop messages.
RECORD_DEPTH = 1000
PLAY_DEPTH = 10
#: How long ``bag play`` lets discovery run before it looks for live publishers on its topics
#: (s, wall). Measured on 2 cores at load 8: of 15 new participants, 11 knew the live arm's
#: publishers within 0.5 s of creating their node, 4 took 1.17 to 1.80 s (a lost first answer
#: waits for the next announcement). The check while playing covers the rest.
DISCOVERY_WAIT_S = 2.0
#: Publishers named per topic in the refusal (the rest are counted).
_NAMES_SHOWN = 4
#: While playing, the played topics are checked for other publishers this often (s, wall):
#: discovery can take a few seconds on a loaded host (a missed announcement is repeated after
#: Fast DDS's 3 s period), so a live publisher found late still stops the replay.
GRAPH_CHECK_S = 0.5
JOINT_STATE = 'sensor_msgs/msg/JointState'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
DEFAULT_POSE_TOPIC = '/kinematics/end_effector_pose'


# ---------------------------------------------------------------------------------------------
# Helpers shared by the commands


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (what rosidl_runtime_py's get_message returns).

    Raises :class:`BagError` when the package is not installed.
    """
    package, namespace, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f'{package}.{namespace}')
    except ImportError:
        raise BagError(f'message type {type_name} is not installed (no Python module '
                       f'{package}.{namespace})') from None
    cls = getattr(module, name, None)
    if cls is None:
        raise BagError(f'message type {type_name} is not installed ({package}.{namespace} '
                       f'has no {name})')
    return cls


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


def _policy_from_yaml(value, enum):
    if isinstance(value, bool):
        return None
    if isinstance(value, int):  # rosbag2 metadata version <= 8 stored rmw enum values
        try:
            return enum(value)
        except ValueError:
            return None
    if isinstance(value, str):
        return enum.__members__.get(value.upper())
    return None


def playback_qos(qos_yaml: str) -> QoSProfile:
    """Publisher QoS for playback: the recorded publishers' reliability and durability, depth 10.

    As rosbag2 does, the recorded policies are used only when every recorded publisher agreed;
    otherwise (or with no usable record) the default, reliable and volatile.
    """
    default = QoSProfile(depth=PLAY_DEPTH)
    if not qos_yaml.strip():
        return default
    import yaml  # PyYAML: a dependency of rclpy

    try:
        profiles = yaml.safe_load(qos_yaml)
    except yaml.YAMLError:
        return default
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        return default
    reliabilities = {_policy_from_yaml(p.get('reliability'), ReliabilityPolicy) for p in profiles}
    durabilities = {_policy_from_yaml(p.get('durability'), DurabilityPolicy) for p in profiles}
    if len(reliabilities) != 1 or len(durabilities) != 1:
        return default
    reliability, durability = reliabilities.pop(), durabilities.pop()
    if reliability not in (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT):
        reliability = ReliabilityPolicy.RELIABLE
    if durability not in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL):
        durability = DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PLAY_DEPTH,
                      reliability=reliability, durability=durability)


def _hash_string(topic_type_hash) -> str:
    """``RIHS01_<hex>`` from rclpy's TypeHash (empty when the middleware gave none)."""
    version = getattr(topic_type_hash, 'version', -1)
    value = getattr(topic_type_hash, 'value', b'')
    if not isinstance(version, int) or version < 1 or not value or not any(value):
        return ''
    return f'RIHS{version:02d}_{value.hex()}'


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def _not_cdr(summary) -> str:
    """Why a topic of the bag cannot be decoded here ('' if it can): not CDR-encoded."""
    if summary.message_encoding == MESSAGE_ENCODING:
        return ''
    return f'message encoding {summary.message_encoding!r}, not {MESSAGE_ENCODING!r}'


def _is_hidden(topic: str) -> bool:
    return any(part.startswith('_') for part in topic.split('/') if part)


def human_size(size: float) -> str:
    """``27.1 KiB`` style size, as ros2 bag info prints it."""
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.0f} {unit}' if unit == 'B' else f'{size:.1f} {unit}'
        size /= 1024.0
    return f'{size:.1f} GiB'


class _Console:
    """One-line messages (``bag <command>: ...``) and a throttled status line on a stream.

    On a terminal the status line is redrawn in place; otherwise each update is a new line, so a
    pipe or a log file (or a test reading stderr) sees every update.
    """

    def __init__(self, command: str, stream: TextIO | None) -> None:
        self.command = command
        self.stream = stream
        self.tty = bool(stream is not None and hasattr(stream, 'isatty') and stream.isatty())
        self._status_shown = False
        self._last_status = None

    def say(self, text: str) -> None:
        if self.stream is None:
            return
        self._end_status()
        self.stream.write(f'bag {self.command}: {text}\n')
        self.stream.flush()

    def status(self, text: str, *, changed: bool = True) -> None:
        if self.stream is None or (not changed and not self.tty) or text == self._last_status:
            return
        self._last_status = text
        if self.tty:
            self.stream.write(f'\r{text}\x1b[K')
            self._status_shown = True
        else:
            self.stream.write(f'bag {self.command}: {text}\n')
        self.stream.flush()

    def _end_status(self) -> None:
        if self._status_shown:
            self.stream.write('\n')
            self._status_shown = False

    def close(self) -> None:
        if self.stream is not None:
            self._end_status()
            self.stream.flush()


class _StopFlag:
    """SIGINT/SIGTERM set a flag the spin loop checks, so a signal never lands mid-write."""

    def __init__(self) -> None:
        self.is_set = False
        self.signal_name = ''
        self._previous: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:
        if self.is_set and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C: the user insists
        self.is_set = True
        self.signal_name = signal.Signals(signum).name

    def install(self) -> _StopFlag:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


def _warn(console: _Console, logger_name: str, text: str) -> None:
    """A warning line on the console's stream, or to the ROS logger when there is none."""
    if console.stream is not None:
        console.say(f'warning: {text}')
    else:
        rclpy.logging.get_logger(logger_name).warning(text)


def _positive(name: str, value: float | None, *, allow_zero: bool = False) -> None:
    if value is None:
        return
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = '>= 0' if allow_zero else '> 0'
        raise BagError(f'{name} must be a finite number {bound} (got {value})')


# ---------------------------------------------------------------------------------------------
# record


class BagRecorder(Node):
    """Record topics into one MCAP file: ``bag record`` as a node.

    ``topics=None`` records every topic with a publisher in the graph (re-scanned every
    ``discovery_period`` s), except :data:`EXCLUDED_TOPICS` and hidden topics unless
    ``include_all``. A topic is subscribed once it has a publisher, with a QoS compatible with
    all its publishers, whose offered QoS goes into the bag. ``max_messages`` / ``duration``
    (s, wall) set ``done``; :meth:`close` (or destroying the node) finishes the file.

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
        _positive('--duration', duration)
        _positive('--discovery-period', discovery_period)
        _positive('status period', status_period)
        self._requested = None if topics is None else [_absolute(t) for t in topics]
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
        self._console = _Console('record', status_stream)
        self._logger_name = node_name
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

    def _wants(self, topic: str) -> bool:
        if self._requested is not None:
            return topic in self._requested
        if self.include_all:
            return True
        return topic not in EXCLUDED_TOPICS and not _is_hidden(topic)

    def _warn(self, text: str) -> None:
        _warn(self._console, self._logger_name, text)

    def _discover(self) -> None:
        if self.done:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._skipped or not self._wants(topic):
                continue
            offers = self.get_publishers_info_by_topic(topic)
            if not offers:
                continue  # wait for a publisher: its QoS decides ours and goes into the bag
            type_name = types[0]
            if len(types) > 1:
                self._warn(f'{topic} has several types ({", ".join(types)}); '
                           f'recording {type_name}')
            try:
                cls = message_class(type_name)
                message_definition(type_name)
            except BagError as exc:
                self._warn(f'not recording {topic}: {exc}')
                self._skipped.add(topic)
                continue
            profiles = [o.qos_profile for o in offers]
            qos_yaml = qos_profiles_yaml(qos_record(p) for p in profiles)
            digest = type_hash(type_name) or _hash_string(offers[0].topic_type_hash)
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
                self._warn(f'never saw a publisher on {", ".join(missing)}')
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


@contextlib.contextmanager
def _ros_session(ros_argv: list[str]):
    """An rclpy context of this command and its stop flag (SIGINT/SIGTERM); yields
    ``(context, stop, nodes)``: the nodes appended to ``nodes`` are destroyed at the end."""
    context = Context()
    rclpy.init(args=ros_argv, context=context, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopFlag().install()
    nodes: list[Node] = []
    try:
        yield context, stop, nodes
    finally:
        try:
            for node in nodes:
                node.destroy_node()
        finally:
            stop.restore()
            rclpy.try_shutdown(context=context)


def _run_record(args, ros_argv: list[str]) -> int:
    with _ros_session(ros_argv) as (context, stop, nodes):
        recorder = BagRecorder(
            args.output or time.strftime('arm2r_%Y_%m_%d-%H_%M_%S.mcap'), args.topics or None,
            context=context, include_all=args.all, max_messages=args.max_messages,
            duration=args.duration, discovery_period=args.discovery_period,
            status_stream=None if args.quiet else sys.stderr, overwrite=args.overwrite,
            chunk_size=args.chunk_size, flush_interval=args.flush_interval,
            compression=args.compression, use_sim_time=args.use_sim_time)
        nodes.append(recorder)
        executor = make_executor(context, args.executor)
        executor.add_node(recorder)
        try:
            while not stop.is_set and not recorder.done and context.ok():
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown(timeout_sec=0.0)
        if recorder.error:
            raise BagError(recorder.error)
        return 0


# ---------------------------------------------------------------------------------------------
# play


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


def _parse_remaps(remaps: Iterable[str]) -> dict[str, str]:
    mapping = {}
    for rule in remaps:
        old, sep, new = rule.partition(':=')
        if not sep or not old or not new:
            raise BagError(f'bad --remap rule {rule!r} (expected OLD:=NEW, e.g. '
                           '/joint_states:=/replay/joint_states)')
        mapping[_absolute(old)] = _absolute(new)
    return mapping


#: How a publisher whose node is not (yet) known to discovery is named.
_UNKNOWN_NODE = 'an undiscovered node'


def _node_of(info) -> str:
    """The fully qualified node name of a TopicEndpointInfo (rmw reports a participant whose
    node names have not arrived yet as _NODE_NAME_UNKNOWN_)."""
    if info.node_name == '_NODE_NAME_UNKNOWN_':
        return _UNKNOWN_NODE
    return info.node_namespace.rstrip('/') + '/' + info.node_name


class BagPlayer(Node):
    """Publish a bag's messages with their recorded timing: ``bag play`` as a node.

    Publishers are created for the selected topics (``topics``, renamed by ``remap``) with
    :func:`playback_qos`; topics whose type is not installed are skipped with a warning, and
    having nothing left to play is a :class:`BagError`. :meth:`play` blocks until the end (or
    ``should_stop()``), sleeping between messages by ``(t_i - t_0) / rate`` of wall time.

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
        _positive('--rate', rate)
        _positive('--discovery-wait', discovery_wait, allow_zero=True)
        _positive('--start-offset', start_offset, allow_zero=True)
        _positive('--delay', delay, allow_zero=True)
        _positive('--clock', clock_hz)
        self.path = path
        self.rate = float(rate)
        self.loop = loop
        self.delay = float(delay)
        self.clock_hz = clock_hz
        self._console = _Console('play', message_stream)
        self._logger_name = node_name
        self._progress = _Console('play', progress_stream) if progress_stream else None
        self.summary: BagSummary = bag_summary(path)
        if not self.summary.complete:
            self._warn(f'{self.summary.error}; playing the {self.summary.message_count} '
                       'readable messages')
        available = {t: s for t, s in self.summary.topics.items() if s.count > 0}
        if not available:
            raise BagError(f'{path} has no messages to play')
        if topics:
            wanted = list(dict.fromkeys(topic_key(t) for t in topics))
            selected = [t for t in available if topic_key(t) in wanted]
            if not selected:
                raise BagError(f'no topic of {path} matches --topics {" ".join(wanted)} '
                               f'(it has {", ".join(available)})')
            for topic in wanted:
                if not any(topic_key(t) == topic for t in selected):
                    self._warn(f'{topic} is not in the bag (or has no messages)')
        else:
            selected = list(available)
        classes = {}
        for topic in selected:
            refused = _not_cdr(available[topic])
            if refused:  # the bytes are published as CDR: anything else would be misread
                self._warn(f'skipping {topic}: {refused} (only CDR is played)')
                continue
            try:
                classes[topic] = message_class(available[topic].type_name)
            except BagError as exc:
                self._warn(f'skipping {topic}: {exc}')
        if not classes:
            raise BagError(f'nothing to play in {path}: no selected topic is CDR-encoded with an '
                           'installed message type')
        self.remap = {topic_key(old): new for old, new in (remap or {}).items()}
        for old in self.remap:
            if not any(topic_key(t) == old for t in classes):
                self._warn(f'--remap {old}: that topic is not played')
        super().__init__(node_name, context=context, start_parameter_services=False)
        self._play_publishers: dict[str, object] = {}
        try:
            if clock_hz:  # one /clock: the bag time replaces a recorded clock
                for topic in [t for t in classes
                              if self.resolve_topic_name(self._target(t)) == '/clock']:
                    del classes[topic]
                    self._warn(f'--clock: not playing the recorded {topic} (/clock is '
                               'published from the bag time instead)')
            targets = [self._target(topic) for topic in classes]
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
            self._warn(f'--force: playing next to live publishers on {listing}')
        self._watched = [] if force else watched
        self._next_graph_check = 0.0
        try:
            for topic, cls in classes.items():
                self._play_publishers[topic] = self.create_publisher(
                    cls, self._target(topic), playback_qos(available[topic].qos_yaml))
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
        first = self.summary.start_ns
        self._start_ns = first + seconds_to_ns(start_offset)
        self._end_ns = self.summary.end_ns
        if self._start_ns > self._end_ns:
            super().destroy_node()
            raise BagError(f'--start-offset {start_offset:g} s is past the end of the bag '
                           f'({self.summary.duration_s:.3f} s long)')
        for topic in classes:
            target = self._target(topic)
            self._console.say(f'playing {topic}' + (f' as {target}' if target != topic else '')
                              + f' [{available[topic].type_name}, {available[topic].count} '
                              'messages]')

    @property
    def played_topics(self) -> list[str]:
        return list(self._play_publishers)

    def _target(self, topic: str) -> str:
        """The name ``topic`` of the bag is published as: its --remap target, else itself."""
        return self.remap.get(topic_key(topic), topic)

    def _warn(self, text: str) -> None:
        _warn(self._console, self._logger_name, text)

    def live_publishers(self, topics: Iterable[str], wait_s: float) -> dict[str, str]:
        """The topics of ``topics`` (resolved names) that other nodes publish after ``wait_s``
        s of discovery, each with its publishers' names (at most 4 named)."""
        topics = list(topics)
        deadline = time.monotonic() + wait_s
        while True:
            found = self._other_publishers(topics)
            # Early out once every topic has a publisher of known name; else discovery gets
            # its full time.
            named = all(_UNKNOWN_NODE not in names for names in found.values())
            if (len(found) == len(topics) and named) or time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        live = {}
        for topic, names in found.items():
            more = len(names) - _NAMES_SHOWN
            live[topic] = ', '.join(names[:_NAMES_SHOWN]) + (f' and {more} more' if more > 0
                                                               else '')
        return live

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
        start_ns, end_ns = self._start_ns, self._end_ns
        t0 = time.monotonic()
        period = 1.0 / self.clock_hz if self.clock_hz else None
        next_clock = t0
        next_progress = t0
        total_s = max((end_ns - start_ns) / NS_PER_S / self.rate, 0.0)

        def bag_time(now: float) -> int:
            return min(end_ns, start_ns + int((now - t0) * self.rate * NS_PER_S))

        def wait_until(target: float) -> None:
            nonlocal next_clock, next_progress
            while True:
                if should_stop():
                    raise _Stopped
                now = time.monotonic()
                self._check_still_alone(now)
                if period is not None and now >= next_clock:
                    self._publish_clock(bag_time(now))
                    next_clock = max(next_clock + period, now - period)
                if self._progress is not None and now >= next_progress:
                    self._show_progress(now - t0, total_s)
                    next_progress = now + 0.1
                if now >= target:
                    return
                wake = min(target, now + 0.05)
                if period is not None:
                    wake = min(wake, next_clock)
                time.sleep(max(0.0, wake - now))

        reader = BagReader(self.path)
        for channel, log_time, _, data in reader.messages(self._play_publishers):
            if log_time < start_ns:
                continue
            wait_until(t0 + (log_time - start_ns) / NS_PER_S / self.rate)
            self._play_publishers[channel.topic].publish(data)
            result.published += 1
        if self._progress is not None:
            self._show_progress(time.monotonic() - t0, total_s)

    def _publish_clock(self, stamp_ns: int) -> None:
        message = self._clock_msg_type()
        message.clock = ns_to_stamp(stamp_ns)
        self._clock_publisher.publish(message)

    def _show_progress(self, elapsed: float, total: float) -> None:
        fraction = 1.0 if total <= 0 else min(1.0, elapsed / total)
        width = 30
        filled = int(round(fraction * width))
        self._progress.status(f'[{"#" * filled}{"." * (width - filled)}] {fraction:4.0%} '
                              f'{elapsed * self.rate:6.1f} / {total * self.rate:.1f} s '
                              f'(x{self.rate:g})')


def _run_play(args, ros_argv: list[str]) -> int:
    remap = _parse_remaps(args.remap or [])
    with _ros_session(ros_argv) as (context, stop, nodes):
        player = BagPlayer(
            args.file, context=context, topics=args.topics, remap=remap, rate=args.rate,
            loop=args.loop, start_offset=args.start_offset, delay=args.delay, force=args.force,
            discovery_wait=args.discovery_wait,
            clock_hz=args.clock, message_stream=None if args.quiet else sys.stderr,
            progress_stream=sys.stderr if sys.stderr.isatty() and not args.quiet else None)
        nodes.append(player)
        result = player.play(should_stop=lambda: stop.is_set or not context.ok())
        if not args.quiet:
            what = 'stopped' if result.interrupted else 'done'
            print(f'bag play: {what}: published {result.published} messages in '
                  f'{result.wall_time:.2f} s', file=sys.stderr)
        if not player.summary.complete:
            raise BagError(f'{player.summary.error} (played only the readable part)')
        return 0


# ---------------------------------------------------------------------------------------------
# info


def _format_time(stamp_ns: int) -> str:
    seconds, nanoseconds = divmod(stamp_ns, NS_PER_S)
    local = time.strftime('%b %e %Y %H:%M:%S', time.localtime(seconds))
    return f'{local}.{nanoseconds:09d} ({seconds}.{nanoseconds:09d})'


def format_info(summary: BagSummary) -> str:
    """``ros2 bag info``-style text for a :class:`BagSummary` (plus rate per topic)."""
    files = summary.files or [summary.path]
    lines = [f'Files:             {files[0]}'] + [' ' * 19 + name for name in files[1:]] + [
        f'Bag size:          {human_size(summary.size_bytes)}',
        'Storage id:        mcap',
    ]
    if summary.ros_distro:
        lines.append(f'ROS Distro:        {summary.ros_distro}')
    lines += [
        f'Profile:           {summary.profile or "(none)"}',
        f'Library:           {summary.library or "(none)"}',
        f'Compression:       {summary.compression or "none"} ({summary.chunk_count} chunks)',
        f'Duration:          {summary.duration_ns / NS_PER_S:.9f}s',
    ]
    if summary.start_ns is not None:
        lines += [f'Start:             {_format_time(summary.start_ns)}',
                  f'End:               {_format_time(summary.end_ns)}']
    lines.append(f'Messages:          {summary.message_count}')
    label = 'Topic information: '
    if not summary.topics:
        lines.append(label + '(no topics)')
    width = max((len(t) for t in summary.topics), default=0)
    type_width = max((len(t.type_name) for t in summary.topics.values()), default=0)
    for index, topic in enumerate(summary.topics.values()):
        frequency = topic.frequency_hz
        rate = '-' if frequency is None else f'{frequency:.2f} Hz'
        lines.append(
            (label if index == 0 else ' ' * len(label))
            + f'Topic: {topic.topic:<{width}} | Type: {topic.type_name:<{type_width}} | '
            f'Count: {topic.count} | Frequency: {rate} | '
            f'Serialization Format: {topic.message_encoding}')
    return '\n'.join(lines)


def _run_info(args, ros_argv: list[str]) -> int:
    summary = bag_summary(args.file)
    print(format_info(summary))
    sys.stdout.flush()
    if not summary.complete:
        print(f'bag info: warning: {summary.error}; the figures above cover only the '
              f'{summary.message_count} readable messages', file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------------------------
# plot


@dataclass
class PlotResult:
    """What :func:`plot_bag` drew."""

    output: str
    joint_topics: list[str]
    joints: list[str]
    joint_messages: int
    path_source: str  # a PoseStamped topic, or 'forward kinematics of <topic>'
    path_points: int
    complete: bool
    error: str | None


def plot_bag(path: str | os.PathLike, output: str | os.PathLike, *,
             joint_topic: str | None = None, pose_topic: str | None = None,
             l1: float = 1.0, l2: float = 0.8, dpi: int = 100) -> PlotResult:
    """Write a PNG: joint positions, velocities, efforts over time, and the end-effector path.

    Joint data comes from every ``sensor_msgs/msg/JointState`` topic (or ``joint_topic``).
    The path is from a ``geometry_msgs/msg/PoseStamped`` topic (``pose_topic``, else
    ``/kinematics/end_effector_pose``, else any), or else forward kinematics of the first two
    joints with link lengths ``l1``, ``l2`` (m), drawn over the reachable annulus
    ``|l1 - l2| <= r <= l1 + l2``. The time axis is the joint states' header stamps (the
    simulation time, which a lockstep run compresses in wall time) relative to the first one,
    or the log time since the bag start when the stamps are zero.
    """
    import matplotlib

    matplotlib.use('Agg')
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Wedge
    from rclpy.serialization import deserialize_message

    from arm2r.kinematics import forward_kinematics
    from arm2r.model import ArmParams

    _positive('--l1', l1)
    _positive('--l2', l2)
    summary = bag_summary(path)
    by_type = {}
    refused = {}  # topic -> why it cannot be decoded (not CDR)
    for topic in summary.topics.values():
        if topic.count:
            if _not_cdr(topic):
                refused[topic.topic] = f'{topic.topic}: {_not_cdr(topic)}'
                continue
            by_type.setdefault(topic.type_name, []).append(topic.topic)

    def pick(name: str, type_name: str) -> str:
        """The recorded name of topic ``name`` (with or without its slash) of ``type_name``."""
        match = [t for t in by_type.get(type_name, []) if topic_key(t) == topic_key(name)]
        if match:
            return match[0]
        why = next((r for t, r in refused.items() if topic_key(t) == topic_key(name)), '')
        raise BagError(f'{path}: ' + (f'cannot plot {why}' if why else
                                      f'no {type_name} messages on {topic_key(name)}'))

    if joint_topic is not None:
        joint_topics = [pick(joint_topic, JOINT_STATE)]
    else:
        joint_topics = by_type.get(JOINT_STATE, [])
    if not joint_topics:
        listed = ', '.join(f'{t.topic} [{t.type_name}]' for t in summary.topics.values())
        raise BagError(f'{path} has no {JOINT_STATE} messages to plot (topics: '
                       f'{listed or "none"})' + ''.join(f'; {r}' for r in refused.values()))
    pose_topics = by_type.get(POSE_STAMPED, [])
    if pose_topic is not None:
        pose_topic = pick(pose_topic, POSE_STAMPED)
    elif DEFAULT_POSE_TOPIC in pose_topics:
        pose_topic = DEFAULT_POSE_TOPIC
    elif pose_topics:
        pose_topic = pose_topics[0]

    joint_cls = message_class(JOINT_STATE)
    pose_cls = message_class(POSE_STAMPED) if pose_topic else None
    t_start = summary.start_ns or 0
    # series[(topic, joint)] = {'t': [], 'position': [], 'velocity': [], 'effort': []}
    series: dict[tuple[str, str], dict[str, list]] = {}
    fk_t, fk_q = [], []
    pose_xy = []
    joint_messages = 0
    stamp_origin: int | None = None  # first joint-state stamp (ns); 0: use log times
    wanted = list(joint_topics) + ([pose_topic] if pose_topic else [])
    reader = BagReader(path)
    for channel, log_time, _, data in reader.messages(wanted):
        t = (log_time - t_start) / NS_PER_S
        if channel.topic == pose_topic:
            pose = deserialize_message(data, pose_cls).pose.position
            pose_xy.append((pose.x, pose.y))
            continue
        message = deserialize_message(data, joint_cls)
        joint_messages += 1
        stamp = stamp_to_ns(message.header.stamp)
        if stamp_origin is None:
            stamp_origin = stamp if stamp > 0 else 0
        if stamp_origin:
            t = (stamp - stamp_origin) / NS_PER_S
        names = list(message.name) or [f'joint{i + 1}' for i in range(len(message.position))]
        for i, name in enumerate(names):
            entry = series.setdefault((channel.topic, name), {
                't': [], 'position': [], 'velocity': [], 'effort': []})
            entry['t'].append(t)
            for key in ('position', 'velocity', 'effort'):
                values = getattr(message, key)
                entry[key].append(values[i] if i < len(values) else math.nan)
        if channel.topic == joint_topics[0] and len(message.position) >= 2:
            fk_t.append(t)
            fk_q.append((message.position[0], message.position[1]))

    figure = Figure(figsize=(13, 8))
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(3, 2, width_ratios=(1.7, 1.0))
    axes = [figure.add_subplot(grid[0, 0])]
    axes += [figure.add_subplot(grid[i, 0], sharex=axes[0]) for i in (1, 2)]
    labels = {'position': 'position (rad)', 'velocity': 'velocity (rad/s)',
              'effort': 'effort (N m)'}
    multi_topic = len(joint_topics) > 1
    for axis, key in zip(axes, ('position', 'velocity', 'effort'), strict=True):
        drawn = False
        for (topic, joint), entry in series.items():
            values = np.asarray(entry[key], dtype=float)
            if np.isfinite(values).any():
                label = f'{topic} {joint}' if multi_topic else joint
                axis.plot(entry['t'], values, label=label, linewidth=1.2)
                drawn = True
        axis.set_ylabel(labels[key])
        axis.grid(True, alpha=0.3)
        if drawn:
            axis.legend(loc='upper right', fontsize='small')
        else:
            axis.text(0.5, 0.5, f'no {key} data', transform=axis.transAxes, ha='center',
                      va='center', color='gray')
    axes[0].set_title(f'Joint states ({", ".join(joint_topics)})')
    axes[2].set_xlabel('header stamp since the first joint state (s)' if stamp_origin
                       else 'time since bag start (s)')

    workspace = figure.add_subplot(grid[:, 1])
    r_min, r_max = abs(l1 - l2), l1 + l2
    workspace.add_patch(Wedge((0.0, 0.0), r_max, 0.0, 360.0, width=r_max - r_min,
                              facecolor='tab:green', alpha=0.12, edgecolor='none',
                              label=f'reachable {r_min:g} <= r <= {r_max:g} m'))
    for radius in (r_min, r_max):
        if radius > 0:
            workspace.add_patch(Circle((0.0, 0.0), radius, fill=False, edgecolor='tab:green',
                                       linewidth=0.8, linestyle='--'))
    if pose_topic:
        path_source = pose_topic
        xy = np.asarray(pose_xy, dtype=float).reshape(-1, 2)
    else:
        path_source = f'forward kinematics of {joint_topics[0]} (l1={l1:g}, l2={l2:g} m)'
        q = np.asarray(fk_q, dtype=float).reshape(-1, 2)
        # Only the lengths matter to forward kinematics; a foreign bag may hold NaN positions.
        xy = forward_kinematics(ArmParams(l1=l1, l2=l2), q[np.isfinite(q).all(axis=1)])
    if len(xy):
        workspace.plot(xy[:, 0], xy[:, 1], color='tab:blue', linewidth=1.3,
                       label='end-effector path')
        workspace.plot(xy[0, 0], xy[0, 1], 'o', color='tab:blue', label='start')
        workspace.plot(xy[-1, 0], xy[-1, 1], 's', color='tab:red', label='end')
    else:
        workspace.text(0.5, 0.5, 'no end-effector data', transform=workspace.transAxes,
                       ha='center', va='center', color='gray')
    workspace.plot(0.0, 0.0, '+', color='black', markersize=10)
    limit = 1.1 * r_max
    workspace.set_xlim(-limit, limit)
    workspace.set_ylim(-limit, limit)
    workspace.set_aspect('equal')
    workspace.set_xlabel('x (m, base_link)')
    workspace.set_ylabel('y (m, base_link)')
    workspace.set_title(f'End-effector path: {path_source}', fontsize='small')
    workspace.grid(True, alpha=0.3)
    workspace.legend(loc='lower left', fontsize='small')
    title = os.path.basename(str(path))
    if not summary.complete:
        title += ' (INCOMPLETE: readable part only)'
    figure.suptitle(title)
    figure.tight_layout()
    try:
        figure.savefig(output, dpi=dpi, format='png')
    except OSError as exc:
        raise BagError(f'cannot write {output}: {exc.strerror or exc}') from None
    return PlotResult(
        output=str(output), joint_topics=list(joint_topics),
        joints=sorted({joint for _, joint in series}), joint_messages=joint_messages,
        path_source=path_source, path_points=len(xy), complete=summary.complete,
        error=summary.error)


def _run_plot(args, ros_argv: list[str]) -> int:
    output = args.output or os.path.splitext(args.file.rstrip('/'))[0] + '.png'
    result = plot_bag(args.file, output, joint_topic=args.joint_topic,
                      pose_topic=args.pose_topic, l1=args.l1, l2=args.l2, dpi=args.dpi)
    print(f'bag plot: wrote {result.output}: {result.joint_messages} joint states '
          f'({", ".join(result.joints)}), path from {result.path_source} '
          f'({result.path_points} points)', file=sys.stderr)
    if not result.complete:
        print(f'bag plot: warning: {result.error}; the plot shows only the readable part',
              file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='bag', description='Record, play, inspect and plot rosbag2-compatible MCAP bags.')
    commands = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    record = commands.add_parser('record', help='record topics into one .mcap file')
    record.add_argument('topics', nargs='*', metavar='TOPIC',
                        help='topics to record (default: every topic in the graph except '
                        f'{", ".join(EXCLUDED_TOPICS)} and hidden ones)')
    record.add_argument('-o', '--output', help='output file (default: arm2r_<date>.mcap)')
    record.add_argument('--all', action='store_true',
                        help='with no TOPIC: also record the excluded and hidden topics')
    record.add_argument('--max-messages', type=int, metavar='N',
                        help='stop after N messages in total')
    record.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    record.add_argument('--overwrite', action='store_true', help='replace an existing file')
    record.add_argument('--use-sim-time', action='store_true',
                        help='log times from /clock instead of the wall clock')
    record.add_argument('--discovery-period', type=float, default=1.0, metavar='S',
                        help='re-scan the graph for new topics every S seconds (default 1)')
    record.add_argument('--chunk-size', type=int, default=DEFAULT_CHUNK_SIZE, metavar='BYTES',
                        help=f'close a chunk at this size (default {DEFAULT_CHUNK_SIZE})')
    record.add_argument('--flush-interval', type=float, default=DEFAULT_FLUSH_INTERVAL,
                        metavar='S', help='close and flush a chunk at this age; a crash loses '
                        f'at most this much (default {DEFAULT_FLUSH_INTERVAL:g} s)')
    record.add_argument('--compression', choices=('zstd', 'lz4', 'none'), default='zstd')
    record.add_argument('--executor', choices=('single', 'events'), default='single',
                        help='rclpy executor: single-threaded (default) or the experimental '
                        'EventsExecutor (faster)')
    record.add_argument('-q', '--quiet', action='store_true', help='no status output')
    record.set_defaults(func=_run_record)

    play = commands.add_parser('play', help='publish the messages of a bag')
    play.add_argument('file')
    play.add_argument('-r', '--rate', type=float, default=1.0, help='speed factor (default 1)')
    play.add_argument('-l', '--loop', action='store_true', help='play again and again')
    play.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    play.add_argument('-m', '--remap', nargs='+', metavar='OLD:=NEW', action='extend',
                      help='publish topic OLD as NEW')
    play.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                      help='start S seconds into the bag')
    play.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                      help='before the first message, wait up to S seconds until every topic '
                      'has a subscriber')
    play.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                      help='publish /clock with the bag time at HZ (default 40 Hz)')
    play.add_argument('-f', '--force', action='store_true',
                      help='play even onto topics that live nodes already publish (warns)')
    play.add_argument('--discovery-wait', type=float, default=DISCOVERY_WAIT_S, metavar='S',
                      help='discovery time before checking the topics for live publishers '
                           f'(default {DISCOVERY_WAIT_S:g} s)')
    play.add_argument('-q', '--quiet', action='store_true', help='no messages or progress')
    play.set_defaults(func=_run_play)

    info = commands.add_parser('info', help='summarise and check a bag')
    info.add_argument('file')
    info.set_defaults(func=_run_info)

    plot = commands.add_parser('plot', help='plot joint states and the end-effector path')
    plot.add_argument('file')
    plot.add_argument('-o', '--output', help='PNG to write (default: the bag name with .png)')
    plot.add_argument('--joint-topic', help=f'{JOINT_STATE} topic (default: all)')
    plot.add_argument('--pose-topic', help=f'{POSE_STAMPED} topic for the path (default '
                      f'{DEFAULT_POSE_TOPIC} or any; else forward kinematics)')
    plot.add_argument('--l1', type=float, default=1.0, help='link 1 length, m (default 1.0)')
    plot.add_argument('--l2', type=float, default=0.8, help='link 2 length, m (default 0.8)')
    plot.add_argument('--dpi', type=int, default=100)
    plot.set_defaults(func=_run_plot)

    from arm2r.bag.identify import add_parser as add_identify_parser

    add_identify_parser(commands)
    return parser


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the tool's own arguments and a ``--ros-args ... [--]`` block.

    Only an explicit ``--ros-args`` block goes to rclpy: rclpy's own filter would also take
    ``OLD:=NEW`` words (the deprecated remap syntax), which are ``bag play --remap`` values.
    """
    if '--ros-args' not in argv:
        return list(argv), []
    start = argv.index('--ros-args')
    rest = argv[start:]
    if '--' in rest[1:]:
        end = rest.index('--', 1)
        return argv[:start] + rest[end + 1:], rest[:end + 1]
    return argv[:start], rest


def main(argv: list[str] | None = None) -> int:
    """Run the ``bag`` command with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Every failure is one ``bag <command>: error: ...`` line on stderr and exit code 1 (2 for a
    command-line mistake); set ARM2R_BAG_DEBUG=1 to get the traceback of an unexpected error.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    own_argv, ros_part = split_ros_args(argv)
    ros_argv = ['bag', *ros_part]
    args = build_parser().parse_args(own_argv)
    try:
        return args.func(args, ros_argv)
    except BagError as exc:
        print(f'bag {args.command}: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'bag {args.command}: interrupted', file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a clear line, not a traceback, for the user
        if os.environ.get('ARM2R_BAG_DEBUG'):
            raise
        print(f'bag {args.command}: error: {type(exc).__name__}: {exc} '
              '(set ARM2R_BAG_DEBUG=1 for the traceback)', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
