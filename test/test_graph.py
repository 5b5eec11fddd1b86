"""arm2r.ros.graph.GraphWatch and its /diagnostics ERROR: conflicting sources in a shared graph.

In-process DDS (the graph as rcl caches it); each test uses a namespace of its own.
"""

from __future__ import annotations

import itertools
import os

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.node import Node
from ros_helpers import spin_until
from std_msgs.msg import Float64MultiArray

from arm2r.ros.common import NodeDiagnostics

_ids = itertools.count()


def _namespace() -> str:
    return f'/graph_{os.getpid()}_{next(_ids)}'


def test_a_second_publisher_on_an_input_is_a_problem_naming_both(executor, ros_context):
    ns = _namespace()
    watcher = Node('watcher', namespace=ns, context=ros_context)
    sub = watcher.create_subscription(Float64MultiArray, 'commands', lambda m: None, 10)
    first = Node('first_controller', namespace=ns, context=ros_context)
    first.create_publisher(Float64MultiArray, 'commands', 10)
    for node in (watcher, first):
        executor.add_node(node)
    diagnostics = NodeDiagnostics(watcher)
    graph = diagnostics.watch_graph(inputs=[sub.topic_name])
    arrays: list[DiagnosticArray] = []
    watcher.create_subscription(DiagnosticArray, '/diagnostics', arrays.append, 10)
    assert spin_until(executor, lambda: sub.get_publisher_count() == 1, 10.0)
    assert spin_until(executor, lambda: graph.survey() == (), 5.0)
    assert graph.problems == ()

    second = Node('second_controller', namespace=ns, context=ros_context)
    second.create_publisher(Float64MultiArray, 'commands', 10)
    executor.add_node(second)
    assert spin_until(executor, lambda: graph.problems != (), 5.0)
    (problem,) = graph.problems
    assert f'2 publishers on {ns}/commands' in problem
    assert f'{ns}/first_controller' in problem and f'{ns}/second_controller' in problem

    def error_published() -> bool:
        return any(s.level == DiagnosticStatus.ERROR and s.message.startswith('graph: 2 '
                                                                              'publishers')
                   for a in arrays for s in a.status
                   if s.name == watcher.get_fully_qualified_name())
    assert spin_until(executor, error_published, 5.0)

    executor.remove_node(second)
    second.destroy_node()
    assert spin_until(executor, lambda: graph.problems == (), 10.0)
    assert graph.episodes == 1


def test_another_publisher_on_an_output_and_a_twin_node_name(executor, ros_context):
    ns = _namespace()
    node = Node('dynamics', namespace=ns, context=ros_context)
    pub = node.create_publisher(Float64MultiArray, 'joint_states', 10)
    twin = Node('dynamics', namespace=ns, context=ros_context)
    twin.create_publisher(Float64MultiArray, 'joint_states', 10)
    for n in (node, twin):
        executor.add_node(n)
    diagnostics = NodeDiagnostics(node)
    graph = diagnostics.watch_graph(outputs=[pub.topic_name])
    assert spin_until(executor, lambda: len(graph.problems) == 2, 5.0), graph.problems
    twins, others = graph.problems
    assert twins.startswith(f'2 nodes are named {ns}/dynamics')
    assert others.startswith(f'1 other publisher(s) on {ns}/joint_states')


def test_a_problem_lists_at_most_four_sources(executor, ros_context):
    ns = _namespace()
    watcher = Node('watcher', namespace=ns, context=ros_context)
    sub = watcher.create_subscription(Float64MultiArray, 'in', lambda m: None, 10)
    peers = [Node(f'peer{k}', namespace=ns, context=ros_context) for k in range(6)]
    for peer in peers:
        peer.create_publisher(Float64MultiArray, 'in', 10)
    for n in (watcher, *peers):
        executor.add_node(n)
    graph = NodeDiagnostics(watcher).watch_graph(inputs=[sub.topic_name])
    assert spin_until(executor, lambda: graph.problems and '6 publishers' in graph.problems[0],
                      10.0), graph.problems
    assert graph.problems[0].endswith('and 2 more')


def test_endpoints_that_cannot_talk_to_the_node_are_problems(executor, ros_context):
    # rclpy's QoS event handlers (a log line) are off on arm2r's endpoints; the watch says it.
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from arm2r.ros.common import NO_PUB_EVENTS, NO_SUB_EVENTS

    ns = _namespace()
    watcher = Node('watcher', namespace=ns, context=ros_context)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    watcher.create_subscription(Float64MultiArray, 'in', lambda m: None, reliable,
                                event_callbacks=NO_SUB_EVENTS)
    watcher.create_publisher(Float64MultiArray, 'out', 10, event_callbacks=NO_PUB_EVENTS)
    graph = NodeDiagnostics(watcher).watch_graph()
    executor.add_node(watcher)
    # Another context: one DDS participant cannot hold a topic under two types. Nothing needs
    # to spin it: discovery runs in DDS's threads.
    other = Context()
    rclpy.init(context=other)
    try:
        peer = Node('peer', namespace=ns, context=other)
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        peer.create_publisher(Float64MultiArray, 'in', best_effort)  # offers less than needed
        peer.create_subscription(String, 'out', lambda m: None, 10)  # another type
        assert spin_until(executor, lambda: len(graph.problems) == 2, 10.0), graph.problems
        qos, typed = graph.problems  # subscriptions first
        assert typed == (f'1 subscriber(s) of another type on {ns}/out (this node: '
                         'std_msgs/msg/Float64MultiArray), no messages between them: '
                         f'{ns}/peer (std_msgs/msg/String)')
        assert qos.startswith(f'1 publisher(s) with incompatible QoS on {ns}/in, no messages '
                              'between them (')
        assert qos.endswith(f'): {ns}/peer') and 'reliab' in qos.lower()
        peer.destroy_node()
    finally:
        rclpy.try_shutdown(context=other)
    assert spin_until(executor, lambda: graph.problems == (), 10.0), graph.problems
