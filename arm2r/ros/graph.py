"""Who else is on this node's topics: conflicting sources in a shared ROS graph, detected.

A ROS graph is shared: a ``ros2 bag play`` next to the live nodes, a launch started twice, a
second controller. None of that is an error to DDS, and rclpy gives no message its sender
(``MessageInfo`` has no publisher gid on Jazzy), so each node watches the graph instead
(docs/NODES.md#diagnostics):

* each topic it consumes that must have one source (the simulator's ``joint_states`` for the
  controller, the controller's commands for the simulator) has at most one publisher;
* each topic it produces has no other publisher;
* no other node has its fully qualified name;
* every publisher on a topic the node subscribes, and every subscriber on a topic it publishes,
  has the node's message type and a compatible QoS (``rclpy.qos.qos_check_compatible``): an
  endpoint that has not exchanges no messages with the node. rclpy's default QoS event handlers
  (one log line each) would say so too, but they are two waitables per endpoint in every wait
  set the SingleThreadedExecutor builds (docs/benchmarks.md), so arm2r's nodes create their
  endpoints without them (:data:`arm2r.ros.common.NO_SUB_EVENTS`) and this check reports it.

:class:`GraphWatch` checks this on a steady timer (``period_s``), keeps the current problems as
short sentences naming the sources, logs each problem once when it appears (ERROR) and once
when the graph is clean again (INFO), and calls ``on_change`` so /diagnostics can go ERROR at
once instead of at its next 1 Hz tick. The graph queries are rcl calls on the node's cached
graph (tens of microseconds), not network traffic.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSCompatibility, qos_check_compatible

#: At most this many source names are listed in one problem (the rest are counted).
MAX_NAMES = 4
#: Longest node name shown (a name is bounded by rcl, but a problem line must stay short).
MAX_NAME_CHARS = 60


def _qualified(name: str, namespace: str) -> str:
    full = namespace.rstrip('/') + '/' + name
    return full if len(full) <= MAX_NAME_CHARS else full[:MAX_NAME_CHARS - 3] + '...'


def _listing(names: list[str]) -> str:
    shown = ', '.join(names[:MAX_NAMES])
    return shown + (f' and {len(names) - MAX_NAMES} more' if len(names) > MAX_NAMES else '')


def type_name(msg_type: type) -> str:
    """The ROS type name of a message class, as the graph reports it.

    Example:
        >>> from std_msgs.msg import Float64MultiArray
        >>> type_name(Float64MultiArray)
        'std_msgs/msg/Float64MultiArray'
    """
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


class GraphWatch:
    """The graph around ``node``: single-source inputs, exclusive outputs, a unique name.

    Args:
        node: the node that watches (and whose logger reports).
        inputs: topic names (resolved, e.g. ``sub.topic_name``) that must have one publisher.
        outputs: topic names this node publishes that nobody else may publish.
        on_change: called with the new problems whenever they change.
        period_s: wall period of the check; None: no timer of its own (the owner calls
            :meth:`check` on one of its timers, as :class:`arm2r.ros.common.NodeDiagnostics`
            does: one timer less in every wait set).

    Every subscription and publisher of ``node`` (but ``/parameter_events``, rclpy's) is
    checked against the endpoints it is matched with: same type, compatible QoS.
    """

    def __init__(self, node: Node, inputs: Sequence[str] = (), outputs: Sequence[str] = (),
                 on_change: Callable[[tuple[str, ...]], None] | None = None,
                 period_s: float | None = 0.5) -> None:
        self._node = node
        self._inputs = tuple(inputs)
        self._outputs = tuple(outputs)
        self._on_change = on_change
        self.problems: tuple[str, ...] = ()
        self.episodes = 0
        self._timer = None if period_s is None else node.create_timer(
            period_s, self.check, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _publishers(self, topic: str) -> list[str]:
        return [_qualified(i.node_name, i.node_namespace)
                for i in self._node.get_publishers_info_by_topic(topic)]

    def survey(self) -> tuple[str, ...]:
        """The problems of the graph as it is now (no logging)."""
        node = self._node
        problems = []
        me = (node.get_name(), node.get_namespace())
        twins = sum(1 for entry in node.get_node_names_and_namespaces() if entry == me)
        if twins > 1:
            problems.append(f'{twins} nodes are named {node.get_fully_qualified_name()} (the '
                            f'same launch started twice?)')
        for topic in self._inputs:
            sources = self._publishers(topic)
            if len(sources) > 1:
                problems.append(f'{len(sources)} publishers on {topic}, which must have one: '
                                f'{_listing(sources)}')
        for topic in self._outputs:
            sources = self._publishers(topic)
            if len(sources) > 1:
                problems.append(f'{len(sources) - 1} other publisher(s) on {topic}, which this '
                                f'node publishes: {_listing(sources)}')
        problems += self._mismatched()
        return tuple(problems)

    def _mismatched(self) -> list[str]:
        """One problem per endpoint of the node that matched peers cannot talk to: a peer of
        another type, or whose QoS is incompatible (rcl's reason, shortened)."""
        node = self._node
        me = (node.get_name(), node.get_namespace())
        problems = []
        for endpoint in [*node.subscriptions, *node.publishers]:
            topic = endpoint.topic_name
            if topic == '/parameter_events':
                continue
            own = type_name(endpoint.msg_type)
            publishing = isinstance(endpoint, Publisher)
            publishers = node.get_publishers_info_by_topic(topic)
            subscribers = node.get_subscriptions_info_by_topic(topic)
            peers, mine = (subscribers, publishers) if publishing else (publishers, subscribers)
            # The endpoint's QoS as the graph has it (durations resolved the way the peers'
            # are: the profile it was made with says 0 for "infinite").
            mine = [i.qos_profile for i in mine if (i.node_name, i.node_namespace) == me]
            if not mine:
                continue  # not in the graph cache yet
            role = 'subscriber' if publishing else 'publisher'
            typed, unmatched, reason = [], [], ''
            for info in peers:
                name = _qualified(info.node_name, info.node_namespace)
                if info.topic_type != own:
                    typed.append(f'{name} ({info.topic_type[:MAX_NAME_CHARS]})')
                    continue
                offered, requested = ((mine[0], info.qos_profile) if publishing
                                      else (info.qos_profile, mine[0]))
                compatible, why = qos_check_compatible(offered, requested)
                if compatible == QoSCompatibility.ERROR:
                    unmatched.append(name)
                    reason = why.strip().rstrip(';')[:MAX_NAME_CHARS * 2]
            if typed:
                problems.append(f'{len(typed)} {role}(s) of another type on {topic} (this node: '
                                f'{own}), no messages between them: {_listing(typed)}')
            if unmatched:
                problems.append(f'{len(unmatched)} {role}(s) with incompatible QoS on {topic}, '
                                f'no messages between them ({reason}): {_listing(unmatched)}')
        return problems

    def check(self) -> tuple[str, ...]:
        """Survey the graph; log what appeared (once per episode) or cleared; return problems."""
        try:
            problems = self.survey()
        except Exception:  # noqa: BLE001 - the context is shutting down: keep what we had
            return self.problems
        if problems == self.problems:
            return problems
        logger = self._node.get_logger()
        for problem in problems:
            if problem not in self.problems:
                logger.error(f'graph: {problem}')
        if not problems:
            logger.info('graph: one source per topic again')
        elif not self.problems:
            self.episodes += 1
        self.problems = problems
        if self._on_change is not None:
            self._on_change(problems)
        return problems


__all__ = ['GraphWatch']
