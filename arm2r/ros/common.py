"""ROS plumbing shared by the arm2r nodes: parameters, input rejection, diagnostics, main().

Kept thin on purpose: the maths is in the ROS-free core, the validation rules in
:mod:`arm2r.params` and in each node's config dataclass. This module only connects them to rclpy:

* :class:`ParameterBinding` declares a node's parameters once (descriptors with ranges and units),
  builds the node's config dataclass from them, and guards runtime ``set_parameters``: a change is
  accepted only if the whole new config validates; otherwise it is rejected with the reason and
  nothing changes.
* :class:`NodeDiagnostics` counts every rejected input by reason, warns (throttled) naming what
  was wrong, and publishes ``/diagnostics`` at 1 Hz of wall time.
* :func:`run_node` is the body of every executable's ``main``: ``--help``, one-line start-up
  errors with exit code 1 (no traceback), a bounded clean exit 0 on SIGINT / SIGTERM
  (:mod:`arm2r.ros.process`).
"""

from __future__ import annotations

import argparse
import collections
import math
import re
import difflib
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.time import Time as RosTime
from std_msgs.msg import String

from arm2r.params import ParamSpec, check_value
from arm2r.wire import TRUNCATED

if TYPE_CHECKING:
    from arm2r.ros.graph import GraphWatch

ConfigT = TypeVar('ConfigT')


# --------------------------------------------------------------------------- parameters

def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS ParameterDescriptor of a spec: description with unit, range, read-only flag."""
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    if spec.choices:
        text += ' (one of: ' + ', '.join(spec.choices) + ')'
    d = ParameterDescriptor(description=text, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    is_number = isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool)
    if is_number and (spec.minimum is not None or spec.maximum is not None):
        lo = spec.minimum if spec.minimum is not None else -sys.float_info.max
        hi = spec.maximum if spec.maximum is not None else sys.float_info.max
        if isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare_parameters(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare each spec'd parameter on ``node`` once; return the values it starts with."""
    values = {}
    for spec in specs:
        default = list(spec.default) if isinstance(spec.default, list) else spec.default
        param = node.declare_parameter(spec.name, default, descriptor(spec))
        values[spec.name] = param.value
    return values


#: Parameters rclpy itself declares on every node (or may, for QoS overrides).
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def check_overrides(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Raise ValueError naming the closest known name for a parameter given to ``node`` (in a
    ``--params-file`` section or ``-p``) that it does not have: a typo (``intergrator``) must
    not be ignored silently."""
    known = [s.name for s in specs] + list(RCLPY_PARAMETERS)
    # rclpy keeps the overrides rcl parsed for this node only here (no public accessor).
    given = getattr(node, '_parameter_overrides', {})
    for name in sorted(given):
        if name in known or name.startswith('qos_overrides.'):
            continue
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ''
        raise ValueError(f"unknown parameter '{name[:80]}' for node "
                         f"{node.get_fully_qualified_name()}{hint}; "
                         '--help of its executable lists its parameters')


class ParameterBinding(Generic[ConfigT]):
    """A node's parameters bound to its validated config dataclass.

    ``build(values) -> config`` must raise ``ValueError`` for any invalid combination. At
    construction an invalid start-up value raises (``run_node`` turns it into a one-line error).
    At runtime a rejected ``set_parameters`` returns the reason and leaves config untouched; an
    accepted one calls ``on_change(new_config)`` after ROS stored the values.
    """

    def __init__(self, node: Node, specs: Sequence[ParamSpec],
                 build: Callable[[dict[str, Any]], ConfigT],
                 on_change: Callable[[ConfigT], None] | None = None) -> None:
        self._specs = {s.name: s for s in specs}
        self._build = build
        self._on_change = on_change
        self.values = declare_parameters(node, specs)
        check_overrides(node, specs)
        self.config: ConfigT = build(dict(self.values))
        self._pending: tuple[dict[str, Any], ConfigT] | None = None
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _validate(self, params: list[rclpy.parameter.Parameter]) -> SetParametersResult:
        merged = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # e.g. use_sim_time: rclpy's own
            value = p.value
            if isinstance(value, (tuple,)) or type(value).__name__ == 'array':
                value = list(value)
            try:
                merged[p.name] = check_value(spec, value)
            except ValueError as err:
                return SetParametersResult(successful=False, reason=str(err))
        try:
            config = self._build(merged)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._pending = (merged, config)
        return SetParametersResult(successful=True)

    def adopt(self, config: ConfigT) -> None:
        """Make ``config`` (validated by the caller's own ``build``, e.g. from a
        robot_description) the one in force, as an accepted parameter change would."""
        self.config = config
        if self._on_change is not None:
            self._on_change(config)

    def _commit(self, params: list[rclpy.parameter.Parameter]) -> None:
        if self._pending is None:
            return
        self.values, self.config = self._pending
        self._pending = None
        if self._on_change is not None:
            self._on_change(self.config)


#: Event callbacks of arm2r's subscriptions and publishers: none. rclpy's defaults (a log line
#: on incompatible QoS, one on an incompatible type) are two waitables per endpoint, and the
#: SingleThreadedExecutor rebuilds every waitable into its wait set at every wait, in Python
#: (~6 us each a wait, docs/benchmarks.md#the-lockstep-loop-hop-by-hop): ~110 us a wait for the
#: controller's nine endpoints, about what a bare node's whole wait costs. The graph watch
#: (:class:`arm2r.ros.graph.GraphWatch`) reports both problems on /diagnostics instead.
NO_SUB_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)
NO_PUB_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)

#: ``robot_description`` as robot_state_publisher offers it: reliable, transient local, depth 1,
#: so a node started later still gets the description in force.
DESCRIPTION_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


def follow_robot_description(node: Node, model: Any, binding: ParameterBinding,
                             reject: Callable[[str, str], None]):
    """Subscribe ``node`` to ``robot_description`` (relative, DESCRIPTION_QOS): each one goes
    through ``model.offer(text, binding.values)`` (:class:`arm2r.description.ModelSource`);
    a config it returns is adopted by ``binding``, a reason goes to ``reject(topic, reason)``
    and the model in force is kept. Returns the subscription."""
    def on_description(msg: String) -> None:
        config = model.offer(msg.data, binding.values)
        if isinstance(config, str):
            reject('robot_description', config)
        else:
            binding.adopt(config)
    return node.create_subscription(String, 'robot_description', on_description,
                                    DESCRIPTION_QOS, event_callbacks=NO_SUB_EVENTS)


# --------------------------------------------------------------------------- diagnostics

MAX_REASON_KEYS = 32
#: Longest rejection reason kept or logged (a reason may quote the input: a 10 MB frame_id
#: must not become a 10 MB log line or diagnostics value).
MAX_REASON_CHARS = 200
#: A node logs at most one rejection warning per this many seconds (wall time); the counts in
#: /diagnostics keep every one.
REJECT_LOG_PERIOD_S = 1.0


class ThrottledLogger:
    """An rclpy logger whose ``throttle_duration_sec`` is applied here, per call site, before
    rclpy sees the call.

    rclpy's own throttle filter inspects the caller's frame (source line included) on every
    call, logged or not: ~0.5 ms a call measured under a flood of invalid commands, 80 % of the
    simulator's time per rejected message (docs/reliability.md#floods). Here a throttled call
    costs a frame lookup and a dict read; a call that is logged goes to rclpy without the filter.
    The call sites are the code's, so the table stays bounded.
    """

    def __init__(self, logger: Any, clock: Callable[[], float] = time.monotonic) -> None:
        self._logger = logger
        self._clock = clock  # wall seconds
        self._last: dict[tuple[Any, int], float] = {}  # (code, line) -> clock() when logged

    def _due(self, throttle_duration_sec: float | None = None) -> bool:
        """Whether the caller of debug/info/warning/error logs now."""
        if throttle_duration_sec is None:
            return True
        caller = sys._getframe(2)
        site = (caller.f_code, caller.f_lineno)
        now = self._clock()
        if now - self._last.get(site, -math.inf) < throttle_duration_sec:
            return False
        self._last[site] = now
        return True

    # One line per severity: rclpy keys its per-caller state by the calling line and refuses a
    # second severity from the same one.
    def debug(self, message: str, **kwargs: Any) -> bool:
        return self._due(**kwargs) and self._logger.debug(message)

    def info(self, message: str, **kwargs: Any) -> bool:
        return self._due(**kwargs) and self._logger.info(message)

    def warning(self, message: str, **kwargs: Any) -> bool:
        return self._due(**kwargs) and self._logger.warning(message)

    def error(self, message: str, **kwargs: Any) -> bool:
        return self._due(**kwargs) and self._logger.error(message)


def truncate(text: str, limit: int = MAX_REASON_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was.

    Example:
        >>> truncate('x' * 1000, 20)
        'xxxxxxxxxxxxxxxxxxxx... (1000 chars)'
    """
    return text if len(text) <= limit else f'{text[:limit]}... ({len(text)} chars)'

_NUMBER = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|\b(nan|inf)\b')


def reason_category(reason: str) -> str:
    """The value-free category of a rejection reason (see :meth:`NodeDiagnostics.reject`).

    Example:
        >>> reason_category('stale stamp 12.345 s: older than now (20.0 s)')
        'stale stamp # s'

    """
    marks = (reason.find(c) for c in ':([\'"')
    cut = min((i for i in marks if i >= 0), default=len(reason))
    return _NUMBER.sub('#', reason[:cut]).strip() or 'invalid'


#: Wall period of the graph survey (:meth:`NodeDiagnostics.watch_graph`).
GRAPH_PERIOD_S = 0.5


class NodeDiagnostics:
    """Counts rejected inputs per reason and publishes /diagnostics at 1 Hz (wall time).

    ``status()`` is called at each publication and returns extra key/values (loop rate,
    watchdog state, ...) and an optional (level, message) override.

    The node's periodic housekeeping shares this object's one steady timer (:meth:`every`: the
    graph survey, the controller's stale-state check): each timer is one more entity in every
    wait set the SingleThreadedExecutor builds, ~3 us a wait (docs/benchmarks.md).
    """

    def __init__(self, node: Node, status: Callable[[], dict[str, Any]] | None = None,
                 period: float = 1.0) -> None:
        self._node = node
        self._status = status
        self.graph: GraphWatch | None = None
        self.rejections: collections.Counter[str] = collections.Counter()
        #: the latest full reason text per count key (the example a human wants to see)
        self.last_reason: dict[str, str] = {}
        #: the node's logger, ``throttle_duration_sec`` applied here (:class:`ThrottledLogger`)
        self.log = ThrottledLogger(node.get_logger())
        self.level = DiagnosticStatus.OK
        self.message = 'ok'
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10,
                                          event_callbacks=NO_PUB_EVENTS)
        # Wall clock on purpose: a lockstep simulation runs sim time far faster than real time.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._jobs: list[list[Any]] = []  # [period_s, next due (steady s), job]
        self._timer = node.create_timer(period, self._tick, clock=self._steady)
        self.every(period, self.publish)

    def _now_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def every(self, period_s: float, job: Callable[[], Any]) -> None:
        """Call ``job()`` every ``period_s`` seconds of wall time, from this object's timer
        (which then ticks at the shortest period asked for: a job runs at the first tick at or
        after its due time, half a tick early at most)."""
        self._jobs.append([period_s, self._now_s() + period_s, job])
        tick_ns = round(min(j[0] for j in self._jobs) * 1e9)
        if tick_ns != self._timer.timer_period_ns:
            self._timer.timer_period_ns = tick_ns
            self._timer.reset()

    def _tick(self) -> None:
        now = self._now_s()
        half_tick = self._timer.timer_period_ns * 0.5e-9
        for entry in self._jobs:
            period_s, due, job = entry
            if now >= due - half_tick:
                # The next due time keeps the schedule, unless the ticks fell behind it.
                entry[1] = due + period_s if due + period_s > now else now + period_s
                job()

    def watch_graph(self, inputs: Sequence[str] = (), outputs: Sequence[str] = ()) -> GraphWatch:
        """Watch the graph for conflicting sources and endpoints that cannot talk to the node
        (:class:`arm2r.ros.graph.GraphWatch`, surveyed every GRAPH_PERIOD_S): while there is a
        problem the status is ERROR naming the sources, published at once when the problem
        appears or clears."""
        from arm2r.ros.graph import GraphWatch

        self.graph = GraphWatch(self._node, inputs, outputs, lambda _: self.publish(),
                                period_s=None)
        self.every(GRAPH_PERIOD_S, self.graph.check)
        return self.graph

    @property
    def rejected_total(self) -> int:
        return sum(self.rejections.values())

    def reject(self, topic: str, reason: str) -> None:
        """Count a rejected input and warn (throttled) with the full ``reason``.

        The count key is the reason's category (:func:`reason_category`: the text before its
        first ':', '(', '[' or quote, numbers replaced by '#'), so values in a reason never make a
        new key, and at most MAX_REASON_KEYS keys exist (the rest count under 'other'): the
        counters and every /diagnostics message stay bounded however much bad input arrives.
        """
        reason = truncate(reason)
        key = f'{topic}: {reason_category(reason)}'
        if key not in self.rejections and len(self.rejections) >= MAX_REASON_KEYS:
            key = f'{topic}: other'
        self.rejections[key] += 1
        self.last_reason[key] = reason
        self.log.warning(
            f'rejected message on {topic}: {reason} (rejected so far: {self.rejected_total})',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def publish(self) -> None:
        extra = self._status() if self._status is not None else {}
        level, message = extra.pop('__level__', (self.level, self.message))
        if self.graph is not None:
            problems = self.graph.problems
            extra['graph'] = '; '.join(problems) if problems else 'ok'
            if problems:
                more = f' (+{len(problems) - 1} more)' if len(problems) > 1 else ''
                graph = f'graph: {problems[0]}{more}'
                message = f'{message}; {graph}' if level == DiagnosticStatus.ERROR else graph
                level = DiagnosticStatus.ERROR
        status = DiagnosticStatus(
            level=level, name=self._node.get_fully_qualified_name(), message=message,
            hardware_id='arm2r')
        status.values = [KeyValue(key='rejected_inputs', value=str(self.rejected_total))]
        status.values += [KeyValue(key=f'rejected[{k}]', value=str(n))
                          for k, n in sorted(self.rejections.items())]
        status.values += [KeyValue(key=f'last[{k}]', value=r)
                          for k, r in sorted(self.last_reason.items())]
        status.values += [KeyValue(key=str(k), value=str(v)) for k, v in extra.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(array)


# --------------------------------------------------------------------------- time

class StampClock:
    """A node's ROS clock set from the stamps of the messages it computes from, instead of
    rclpy's ``/clock`` subscription.

    With ``use_sim_time: true`` rclpy's TimeSource subscribes the node to /clock. A node that
    answers joint states computes from each state's stamp anyway (docs/NODES.md#time-and-stamps),
    and the /clock beside every state is one more delivery per cycle (the simulator's send, the
    take, conversion and TimeSource callback here: ~100 us of CPU a cycle on the closed loop,
    docs/benchmarks.md). So this detaches the TimeSource from the node (``detach_node``: its
    /clock subscription is destroyed, and it makes none when ``use_sim_time`` is set later) and
    :meth:`advance` sets the ROS time to each accepted stamp (integer ns). The clock still follows
    ``use_sim_time`` at start and when it is set (the TimeSource keeps switching it); while it
    is true, ``node.get_clock().now()`` is the stamp of the last state accepted, what /clock
    made it (the simulator publishes /clock with a state's stamp just before that state).
    Before the first state ROS time is zero, as before the first /clock.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self._clock = node.get_clock()
        self._override = self._clock.set_ros_time_override
        #: whether the node runs on ROS time (use_sim_time), read when it changes
        self.active = False
        self._detach()
        node.add_post_set_parameters_callback(self._on_parameters)

    def _detach(self) -> None:
        from rclpy.time_source import TimeSource

        for sub in list(self._node.subscriptions):
            source = getattr(sub.callback, '__self__', None)
            if isinstance(source, TimeSource):  # its clock_callback: the /clock subscription
                source.detach_node()
        self.active = self._clock.ros_time_is_active

    def _on_parameters(self, params: list[rclpy.parameter.Parameter]) -> None:
        if any(p.name == 'use_sim_time' for p in params):
            self._detach()

    def advance(self, t_ns: int) -> None:
        """The ROS time is ``t_ns`` (ns) from now on, when the node runs on ROS time."""
        if self.active:
            self._override(RosTime(nanoseconds=t_ns, clock_type=ClockType.ROS_TIME))


#: The name rmw gives an endpoint whose node it has not heard of yet (the node names come in
#: their own discovery message, after the endpoints: a new process's first messages arrive
#: before its name does).
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'


def publishing_nodes(node: Node, topic: str) -> int:
    """How many nodes of known name (fully qualified) publish on ``topic`` (a resolved name): a
    killed process stays a publisher until its DDS lease ends, so a restarted node and its dead
    self count once; an endpoint whose node name is not known yet counts for none."""
    return len({(i.node_namespace, i.node_name) for i in node.get_publishers_info_by_topic(topic)
                if i.node_name != UNKNOWN_NODE_NAME})


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# --------------------------------------------------------------------------- main()

def parameter_help(specs: Sequence[ParamSpec]) -> str:
    return 'parameters (set with --ros-args -p name:=value or --params-file FILE):\n' + '\n'.join(
        '  ' + s.help_line() for s in specs)


def parse_cli(prog: str, description: str, argv: Sequence[str] | None,
              specs: Sequence[ParamSpec] = (), add_arguments: Callable | None = None
              ) -> tuple[argparse.Namespace, list[str]]:
    """Parse an executable's own options (``--help``), leaving ``--ros-args ...`` for rclpy.

    Returns (options, argv for rclpy.init). Invalid ``--ros-args`` end the process here: one
    line on stderr, exit code 1.
    """
    from arm2r.ros.process import check_ros_args

    argv = list(sys.argv if argv is None else argv)
    try:
        check_ros_args(argv)
        own = rclpy.utilities.remove_ros_args(args=argv)[1:]
    except Exception as err:  # ValueError, or rcl's RCLInvalidROSArgsError: one line, exit 1
        print(f'error: {_one_line(err)}', file=sys.stderr)
        raise SystemExit(1) from None
    parser = argparse.ArgumentParser(
        prog=prog, description=description, epilog=parameter_help(specs) if specs else None,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    if add_arguments is not None:
        add_arguments(parser)
    options = parser.parse_args(own)
    return options, argv


EXECUTOR_KINDS = ('single', 'events')
#: Environment variable choosing the executor of every arm2r executable (single | events).
EXECUTOR_ENV = 'ARM2R_EXECUTOR'


def make_executor(context=None, kind: str | None = None):
    """The executor arm2r executables spin: the one place it is chosen.

    ``kind`` 'single' is rclpy's SingleThreadedExecutor (the default), 'events' the
    EventsExecutor (rclpy.experimental); None reads ``$ARM2R_EXECUTOR``. Chosen by measurement
    (docs/reliability.md#floods): the EventsExecutor queues incoming events without bound, so a
    flood of 32k invalid commands/s starved the simulator's timers (joint_states 100 -> 0 Hz,
    /diagnostics silent, memory growing), while the SingleThreadedExecutor, whose wait set takes
    at most the subscription's history depth, kept 98-100 Hz with flat memory. A cheaper
    rejection does not change the choice: at 35-40k/s with a 8 us callback the EventsExecutor
    still fell to 18-27 Hz (each message is an event rclpy takes and converts ahead of the
    timers). The EventsExecutor remains the faster closed loop (docs/benchmarks.md): choose it
    with ``ARM2R_EXECUTOR=events`` on a graph you trust. It must be spun from the main thread.
    """
    import os

    kind = kind or os.environ.get(EXECUTOR_ENV, 'single')
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: executor must be one of single, events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


#: Lockstep correlation tag of an effort command (std_msgs/Float64MultiArray): the label of
#: ``layout.dim[0]`` is ``ANSWER_LABEL + str(stamp_ns)``, the header stamp (integer ns) of the
#: joint state the command answers (``size = stride = 2``: it still describes the two efforts).
#: TorqueControllerNode always writes it; DynamicsNode in lockstep then advances only on the
#: answer to the state it last published, so a late answer, or one to the state a ~/reset
#: replaced, never advances it (no guessing). Consumers that ignore ``layout`` (ros2_control's
#: forward command controllers) are unaffected; untagged commands are still accepted.
ANSWER_LABEL = 'answers_joint_state_ns:'


#: Longest source name in an answer tag (a node's fully qualified name plus an instance id).
MAX_SOURCE_CHARS = 120
_SOURCE_CHARS = frozenset('abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_/~.#-')


def answer_label(stamp_ns: int, source: str = '') -> str:
    """The ``layout.dim[0].label`` of a command answering the joint state stamped ``stamp_ns``,
    sent by ``source`` (optional: who commands, unique per process, e.g. the node's fully
    qualified name and an instance id; the simulator obeys one source at a time).

    Example:
        >>> answer_label(1_230_000_000)
        'answers_joint_state_ns:1230000000'
        >>> answer_label(42, '/torque_controller#5f3a')
        'answers_joint_state_ns:42@/torque_controller#5f3a'
    """
    return f'{ANSWER_LABEL}{stamp_ns}@{source}' if source else f'{ANSWER_LABEL}{stamp_ns}'


def answer_tag(label: str, expected: tuple[str, tuple[int, str]] | None = None
               ) -> tuple[int, str] | str | None:
    """(stamp ns, source) of a command's answer tag, ``label`` its ``layout.dim[0].label`` (the
    only dim read, whatever their number); source '' when not given; None when untagged (a
    label without :data:`ANSWER_LABEL`); an error text (short, the label truncated) when the
    tag is malformed. Reads at most 200 characters of the label.

    ``expected``: :func:`expected_answer` of the answer the caller expects next; a label that is
    exactly its label is its tag without parsing (~0.2 us instead of ~0.9, the same result).

    Example:
        >>> answer_tag(answer_label(42, '/c#1'))
        (42, '/c#1')
        >>> answer_tag('joints') is None
        True
    """
    if expected is not None and label == expected[0]:
        return expected[1]
    if not label.startswith(ANSWER_LABEL):
        return None
    digits, at, source = label[len(ANSWER_LABEL):200].partition('@')
    # The source repeats command after command: the last valid one is not checked again.
    if not (digits.isdigit() and digits.isascii() and len(digits) <= 20) or (
            at and source != _valid_source[0] and not (
                0 < len(source) <= MAX_SOURCE_CHARS and _SOURCE_CHARS.issuperset(source))) \
            or len(label) > 200:
        return (f'malformed answer tag: layout.dim[0].label {label[:60]!r} must be '
                f'{ANSWER_LABEL!r} followed by a joint state stamp in ns (and optionally '
                f"'@' and a source name of at most {MAX_SOURCE_CHARS} characters)")
    if at:
        _valid_source[0] = source
    return int(digits), source


#: The last source name answer_tag found valid ('' none yet: an empty source is not valid).
_valid_source = ['\0']


def expected_answer(stamp_ns: int, source: str | None) -> tuple[str, tuple[int, str]] | None:
    """(label, tag) of the answer to the state stamped ``stamp_ns`` (integer ns >= 0) from
    ``source``, for :func:`answer_tag`'s ``expected``; None unless ``source`` is the last
    source :func:`answer_tag` found valid (so the label can only mean that tag).

    Example:
        >>> answer_tag(answer_label(7, '/c#2'))
        (7, '/c#2')
        >>> expected_answer(42, '/c#2')
        ('answers_joint_state_ns:42@/c#2', (42, '/c#2'))
    """
    if not source or source != _valid_source[0]:
        return None
    return f'{ANSWER_LABEL}{stamp_ns}@{source}', (stamp_ns, source)


def message_from_wire(data: bytes, msg_type: type, reject: Callable[[str, str], None],
                      topic: str, truncated: bool = False) -> Any | None:
    """rclpy's message of the CDR bytes ``data`` (what a raw subscription takes), for what
    :mod:`arm2r.wire`'s readers leave to rclpy (another encoding, a huge or malformed message);
    None after ``reject(topic, reason)`` when rclpy cannot decode it either, or at once when the
    reader found the bytes ``truncated`` (:data:`arm2r.wire.TRUNCATED`: rclpy would raise)."""
    if not truncated:
        try:
            return deserialize_message(data, msg_type)
        except Exception:  # rclpy's RMWError (Fast CDR's), UnicodeDecodeError: says less
            pass
    reject(topic, f'malformed message: {len(data)} bytes are not a {msg_type.__name__} in CDR')
    return None


def joint_state_fields(msg: Any) -> tuple:
    """A sensor_msgs/JointState message as :func:`arm2r.wire.read_joint_state` reads its bytes:
    (sec, nanosec, frame_id, name, position, velocity, effort), the sequences as they are."""
    stamp = msg.header.stamp
    return (stamp.sec, stamp.nanosec, msg.header.frame_id, msg.name, msg.position,
            msg.velocity, msg.effort)


def subscribe_wire(node: Node, msg_type: type, topic: str, qos: QoSProfile | int,
                   read: Callable[[bytes], Any], on_fields: Callable[..., None],
                   reject: Callable[[str, str], None], name: str, *,
                   on_message: Callable[[Any], None] | None = None,
                   message_fields: Callable[[Any], tuple] | None = None) -> Any:
    """A raw subscription (the CDR bytes, docs/NODES.md#wire-form): ``on_fields(*read(data))``
    when :mod:`arm2r.wire`'s reader reads them, else rclpy's message of them
    (:func:`message_from_wire`; rejected under ``name`` when malformed) to ``on_message``, or
    as ``on_fields(*message_fields(msg))``. No QoS event handlers (:data:`NO_SUB_EVENTS`)."""
    if on_message is None:
        def on_message(msg: Any) -> None:
            on_fields(*message_fields(msg))

    def on_bytes(data: bytes) -> None:
        fields = read(data)
        if fields.__class__ is tuple:
            on_fields(*fields)
            return
        msg = message_from_wire(data, msg_type, reject, name, fields is TRUNCATED)
        if msg is not None:
            on_message(msg)

    return node.create_subscription(msg_type, topic, on_bytes, qos,
                                    event_callbacks=NO_SUB_EVENTS, raw=True)


#: Bound of the shutdown after a stop signal: destroying the nodes and the context (DDS
#: teardown) gets this long, then the process exits anyway (process.hard_exit_after).
SHUTDOWN_BOUND_S = 1.0


def _one_line(err: BaseException) -> str:
    """An rcl error as one line: its first sentence, without rcl's source locations."""
    text = ' '.join(str(err).split())
    for prefix in ('failed to initialize rcl: ', 'Failed to parse ROS arguments: '):
        text = text.removeprefix(prefix)
    return text.split(', at /')[0][:300]


def run_node(make_nodes: Callable[[], Node | list[Node]], argv: Sequence[str]) -> int:
    """Init rclpy, build the node(s), spin until SIGINT / SIGTERM; return the exit code.

    Start-up errors (bad ``--ros-args``, a missing or malformed ``--params-file``, an unknown
    or invalid parameter) are one line on stderr and exit code 1, no traceback. A stop signal
    (:class:`arm2r.ros.process.StopSignals`) ends the spin loop between callbacks; the shutdown
    is bounded by SHUTDOWN_BOUND_S, and the process then ends with exit code 0 without the
    interpreter's teardown (stdout / stderr flushed; atexit handlers do not run). An exception
    out of a callback: its traceback on stderr before the (bounded) teardown, exit code 1.
    Freed blocks of 128 KiB or more go back to the OS
    (:func:`arm2r.ros.process.return_large_blocks`).
    """
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions

    from arm2r.ros import process

    try:
        process.check_ros_args(argv)
    except ValueError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    process.return_large_blocks()  # before any DDS thread allocates
    with process.EARLY_STOP or process.StopSignals() as stop:
        stop.exit_at_once = False  # from here on there is ROS to shut down
        try:
            rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
        except Exception as err:  # rcl's RCLError / UnknownROSArgsError: bad arguments
            print(f'error: {_one_line(err)}', file=sys.stderr)
            return 1
        nodes: list[Node] = []
        stopped = False
        try:
            try:
                made = make_nodes()
            except (ValueError, ParameterException, TypeError) as err:
                print(f'error: {err}', file=sys.stderr)
                return 1
            nodes = made if isinstance(made, list) else [made]
            executor = make_executor()
            for node in nodes:
                executor.add_node(node)
            # spin_once in a loop, not spin(): the loop must see the stop flag (and
            # EventsExecutor.spin() does not return when the context shuts down, rclpy 7.1.6).
            try:
                while not stop.is_set and rclpy.ok():
                    executor.spin_once(timeout_sec=0.1)
            except ExternalShutdownException:
                pass  # rclpy.shutdown() from a callback: the EventsExecutor raises, a clean stop
            stopped = stop.is_set
            return 0
        except Exception:
            # Told before the teardown: when that outlasts its bound, the bound ends the
            # process (exit 1) before an exception left to propagate would be printed.
            traceback.print_exc()
            sys.stderr.flush()
            return 1
        finally:
            bound = process.hard_exit_after(SHUTDOWN_BOUND_S, 0 if stop.is_set else 1)
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
            bound.cancel()
            # Stopped by a signal: nothing is left to do, and the interpreter's own teardown
            # (module and middleware finalizers, 250-500 ms at load 11) is not bounded.
            if stopped:
                process.flush_and_exit(0)
