"""Who else is on this node's topics: conflicting sources in a shared ROS graph, detected.

A ROS graph is shared: a ``ros2 bag play`` next to the live nodes, a launch started twice, a
second controller. None of that is an error to DDS, and rclpy gives no message its sender
(``MessageInfo`` has no publisher gid on Jazzy), so each node watches the graph instead
(docs/NODES.md#diagnostics):

* each topic it consumes that must have one source (the simulator's ``joint_states`` for the
  controller, the controller's commands for the simulator) has at most one publisher;
* each topic it produces has no other publisher;
* no other node has its fully qualified name.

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


class GraphWatch:
    """The graph around ``node``: single-source inputs, exclusive outputs, a unique name.

    Args:
        node: the node that watches (and whose logger reports).
        inputs: topic names (resolved, e.g. ``sub.topic_name``) that must have one publisher.
        outputs: topic names this node publishes that nobody else may publish.
        on_change: called with the new problems whenever they change.
        period_s: wall period of the check.
    """

    def __init__(self, node: Node, inputs: Sequence[str] = (), outputs: Sequence[str] = (),
                 on_change: Callable[[tuple[str, ...]], None] | None = None,
                 period_s: float = 0.5) -> None:
        self._node = node
        self._inputs = tuple(inputs)
        self._outputs = tuple(outputs)
        self._on_change = on_change
        self.problems: tuple[str, ...] = ()
        self.episodes = 0
        self._timer = node.create_timer(period_s, self.check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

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
        return tuple(problems)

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
