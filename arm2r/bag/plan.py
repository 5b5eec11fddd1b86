"""What ``bag record`` records and what ``bag play`` plays, and when: the ROS-free rules.

The rclpy nodes (:class:`arm2r.bag.record.BagRecorder`, :class:`arm2r.bag.play.BagPlayer`)
only create subscriptions, publishers and timers around these decisions:

* :func:`records_topic`: which graph topics a recorder takes;
* :func:`plan_play`: which topics of a bag a player publishes (and as what), from when to when,
  with every reason a topic is left out;
* :func:`playback_policies`: the recorded publishers' reliability and durability to play with;
* :class:`ReplayTiming`: the wall time at which each message is due and the bag time of a
  wall instant (the /clock a replay publishes).

Topic names compare by :func:`arm2r.bag.mcap_io.topic_key` (with or without the leading slash).

Example:
    >>> parse_remaps(['joint_states:=/replay/joint_states'])
    {'/joint_states': '/replay/joint_states'}
    >>> timing = ReplayTiming(start_ns=1_000_000_000, end_ns=3_000_000_000, rate=2.0)
    >>> timing.due_s(2_000_000_000), timing.bag_time_ns(0.25), timing.total_s
    (0.5, 1500000000, 1.0)
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from arm2r.bag.mcap_io import (
    MESSAGE_ENCODING,
    BagError,
    BagSummary,
    TopicSummary,
    split_type_name,
    topic_key,
)
from arm2r.stamps import NS_PER_S, seconds_to_ns

#: Not recorded unless named or --all is given (as `ros2 bag record -a` leaves out /rosout etc.).
EXCLUDED_TOPICS = ('/clock', '/diagnostics', '/rosout', '/parameter_events')
#: Names listed in a message about many publishers (the rest are counted).
NAMES_SHOWN = 4

# rmw's enum numbers, which rosbag2 metadata version <= 8 stored instead of names.
_RELIABILITY_NUMBERS = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY_NUMBERS = ('system_default', 'transient_local', 'volatile', 'unknown',
                       'best_available')


def check_positive(name: str, value: float | None, *, allow_zero: bool = False) -> None:
    """BagError unless ``value`` is None or a finite number > 0 (>= 0 with ``allow_zero``)."""
    if value is None:
        return
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = '>= 0' if allow_zero else '> 0'
        raise BagError(f'{name} must be a finite number {bound} (got {value})')


def absolute_topic(topic: str) -> str:
    """``topic`` with a leading slash."""
    return topic if topic.startswith('/') else '/' + topic


def is_hidden(topic: str) -> bool:
    """A hidden topic (a name part starting with ``_``), left out as ros2 bag record does."""
    return any(part.startswith('_') for part in topic.split('/') if part)


def records_topic(topic: str, requested: list[str] | None, include_all: bool) -> bool:
    """Whether a recorder records graph topic ``topic``: one of ``requested`` (absolute
    names), or with none requested any topic but :data:`EXCLUDED_TOPICS` and hidden ones
    (every one with ``include_all``)."""
    if requested is not None:
        return topic in requested
    return include_all or (topic not in EXCLUDED_TOPICS and not is_hidden(topic))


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


def not_cdr(summary: TopicSummary) -> str:
    """Why a topic of the bag cannot be decoded here ('' if it can): not CDR-encoded."""
    if summary.message_encoding == MESSAGE_ENCODING:
        return ''
    return f'message encoding {summary.message_encoding!r}, not {MESSAGE_ENCODING!r}'


def parse_remaps(remaps: Iterable[str]) -> dict[str, str]:
    """``OLD:=NEW`` rules -> {absolute OLD: absolute NEW}; BagError naming a bad rule."""
    mapping = {}
    for rule in remaps:
        old, sep, new = rule.partition(':=')
        if not sep or not old or not new:
            raise BagError(f'bad --remap rule {rule!r} (expected OLD:=NEW, e.g. '
                           '/joint_states:=/replay/joint_states)')
        mapping[absolute_topic(old)] = absolute_topic(new)
    return mapping


def name_listing(names: list[str], shown: int = NAMES_SHOWN) -> str:
    """``a, b, c, d and 2 more``: at most ``shown`` names, the rest counted."""
    more = len(names) - shown
    return ', '.join(names[:shown]) + (f' and {more} more' if more > 0 else '')


def type_hash_string(topic_type_hash) -> str:
    """``RIHS01_<hex>`` from the middleware's TypeHash (``version``, ``value`` bytes); empty
    when it gave none."""
    version = getattr(topic_type_hash, 'version', -1)
    value = getattr(topic_type_hash, 'value', b'')
    if not isinstance(version, int) or version < 1 or not value or not any(value):
        return ''
    return f'RIHS{version:02d}_{value.hex()}'


def _policy_name(value, numbers: tuple[str, ...]) -> str | None:
    """A recorded policy (a name, or rmw's enum number) as its lower-case name; None if neither."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return numbers[value] if 0 <= value < len(numbers) else None
    if isinstance(value, str) and value.lower() in numbers:
        return value.lower()
    return None


def playback_policies(qos_yaml: str) -> tuple[str, str]:
    """(reliability, durability) to play a topic with, from its recorded ``offered_qos_profiles``.

    As rosbag2 does, the recorded policies are used only when every recorded publisher agreed;
    otherwise (or with no usable record) the default, ``('reliable', 'volatile')``. A policy
    other than reliable / best_effort (durability: volatile / transient_local) is the default.
    """
    default = ('reliable', 'volatile')
    if not qos_yaml.strip():
        return default
    import yaml  # PyYAML: a dependency of rclpy and of the bag layer

    try:
        profiles = yaml.safe_load(qos_yaml)
    except yaml.YAMLError:
        return default
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        return default
    reliabilities = {_policy_name(p.get('reliability'), _RELIABILITY_NUMBERS) for p in profiles}
    durabilities = {_policy_name(p.get('durability'), _DURABILITY_NUMBERS) for p in profiles}
    if len(reliabilities) != 1 or len(durabilities) != 1:
        return default
    reliability, durability = reliabilities.pop(), durabilities.pop()
    if reliability not in ('reliable', 'best_effort'):
        reliability = 'reliable'
    if durability not in ('volatile', 'transient_local'):
        durability = 'volatile'
    return reliability, durability


@dataclass
class PlayPlan:
    """What a player publishes: ``classes`` {bag topic: message class} in bag order, each topic's
    :class:`TopicSummary` in ``topics``, ``remap`` {topic_key(old): new}, and the log-time
    window ``start_ns`` .. ``end_ns`` (ns) to play."""

    classes: dict[str, type]
    topics: dict[str, TopicSummary]
    remap: dict[str, str]
    start_ns: int
    end_ns: int

    def target(self, topic: str) -> str:
        """The name ``topic`` of the bag is published as: its --remap target, else itself."""
        return self.remap.get(topic_key(topic), topic)


def plan_play(summary: BagSummary, *, topics: Iterable[str] | None = None,
              remap: dict[str, str] | None = None, start_offset: float = 0.0,
              warn: Callable[[str], object] = lambda text: None,
              load_class: Callable[[str], type] = message_class) -> PlayPlan:
    """The topics of the bag in ``summary`` a player publishes, or BagError when none is left.

    A topic is played when it has messages, matches ``topics`` (all when empty), is CDR-encoded
    (its bytes are published as they are) and its type loads (``load_class``); every topic
    left out, every ``topics`` name that matched nothing and every ``remap`` rule whose topic is
    not played is one ``warn`` line. ``start_offset`` (s) must not pass the bag's end.
    """
    path = summary.path
    if not summary.complete:
        warn(f'{summary.error}; playing the {summary.message_count} readable messages')
    available = {t: s for t, s in summary.topics.items() if s.count > 0}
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
                warn(f'{topic} is not in the bag (or has no messages)')
    else:
        selected = list(available)
    classes = {}
    for topic in selected:
        refused = not_cdr(available[topic])
        if refused:  # the bytes are published as CDR: anything else would be misread
            warn(f'skipping {topic}: {refused} (only CDR is played)')
            continue
        try:
            classes[topic] = load_class(available[topic].type_name)
        except BagError as exc:
            warn(f'skipping {topic}: {exc}')
    if not classes:
        raise BagError(f'nothing to play in {path}: no selected topic is CDR-encoded with an '
                       'installed message type')
    keyed = {topic_key(old): new for old, new in (remap or {}).items()}
    for old in keyed:
        if not any(topic_key(t) == old for t in classes):
            warn(f'--remap {old}: that topic is not played')
    start_ns = summary.start_ns + seconds_to_ns(start_offset)
    if start_ns > summary.end_ns:
        raise BagError(f'--start-offset {start_offset:g} s is past the end of the bag '
                       f'({summary.duration_s:.3f} s long)')
    return PlayPlan(classes, {t: available[t] for t in classes}, keyed, start_ns,
                    summary.end_ns)


@dataclass(frozen=True)
class ReplayTiming:
    """One pass of a replay at ``rate`` over log times ``start_ns`` .. ``end_ns`` (ns).

    A message logged at ``t`` is due ``(t - start_ns) / rate`` wall seconds after the pass
    began; the bag time of a wall instant is the inverse, held at ``end_ns``.
    """

    start_ns: int
    end_ns: int
    rate: float

    @property
    def total_s(self) -> float:
        """Wall seconds of the pass (>= 0)."""
        return max((self.end_ns - self.start_ns) / NS_PER_S / self.rate, 0.0)

    def due_s(self, log_time_ns: int) -> float | None:
        """Wall seconds after the start at which a message logged at ``log_time_ns`` is
        published; None before the start (not played)."""
        if log_time_ns < self.start_ns:
            return None
        return (log_time_ns - self.start_ns) / NS_PER_S / self.rate

    def bag_time_ns(self, elapsed_s: float) -> int:
        """The bag's log time (ns) ``elapsed_s`` wall seconds into the pass (at most end_ns)."""
        return min(self.end_ns, self.start_ns + int(elapsed_s * self.rate * NS_PER_S))


__all__ = [
    'EXCLUDED_TOPICS', 'NAMES_SHOWN', 'PlayPlan', 'ReplayTiming', 'absolute_topic',
    'check_positive', 'is_hidden', 'message_class', 'name_listing', 'not_cdr', 'parse_remaps',
    'plan_play', 'playback_policies', 'records_topic', 'type_hash_string',
]
