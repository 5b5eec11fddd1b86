"""Where the IK round trip's time goes: ``ik_hops.py [--executor single|events] [--rounds N]``.

Two measurements, same run, arm2r's KinematicsNode against ros_bench.py's bare echo (BareIK):

* ``hops``: the ``ik-roundtrip`` / ``ik-bare`` pattern (ros_bench.IKClient: a request stamped
  like the joint state published right after it, one in flight) with the echo or the node in a
  child process, ``rounds`` times interleaved (``--duration`` s each). The child records
  ``time.perf_counter()`` (CLOCK_MONOTONIC, one clock for both processes) at the entry of its
  request and joint-state callbacks and before the answer's ``publish``; the client at each
  send and at each answer's callback. Medians per round trip of: ``to first callback`` (the
  client's two publishes, DDS delivery, the child's wake-up, wait-set build, take and
  deserialisation of the first message), ``between callbacks`` (the first callback, the second
  take), ``state callback to answer publish`` (the node's own work before the publish: checks,
  the followed clock, FK outputs, scheduling, the IK solve, building the answer),
  ``publish to answer received`` (the publish call, delivery, the client's wake-up and take),
  and the round trip.
* ``parts`` (in this process, no DDS traffic: nothing subscribes to the node's outputs): each
  piece of the node's two callbacks per round trip, every one wrapped with two perf_counter
  calls (~0.2 us each, so a piece includes its inner pieces' wrappers), best of 5 batches.

The wait-set size of each child is printed (SingleThreadedExecutor: every entity is rebuilt
into the wait set at every wait, in Python). Each child runs in its own ROS domain
(bench/domain.py). The last line is JSON.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(1, ROOT)

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402

import ros_bench as rb  # noqa: E402
from domain import private_domain  # noqa: E402

_clock = time.perf_counter


def _log_calls(obj: Any, name: str, log: list[float]) -> None:
    """Append perf_counter to ``log`` at each call of ``obj.name`` (an instance attribute)."""
    inner = getattr(obj, name)

    def logged(*args: Any, **kwargs: Any) -> Any:
        log.append(_clock())
        return inner(*args, **kwargs)
    setattr(obj, name, logged)


def _subscription(node: Any, topic: str) -> Any:
    """The node's subscription whose topic ends in ``/topic``."""
    return next(sub for sub in node.subscriptions if sub.topic_name.endswith('/' + topic))


def _entities(node: Any) -> dict[str, int]:
    return {kind: len(list(getattr(node, kind))) for kind in (
        'subscriptions', 'publishers', 'timers', 'services', 'clients', 'guards', 'waitables')}


def child(kind: str, executor: str) -> int:
    """Serve the echo ('bare') or KinematicsNode ('kinematics') until SIGTERM; print logs."""
    context = Context()
    rclpy.init(context=context)
    requests: list[float] = []
    states: list[float] = []
    published: list[float] = []
    if kind == 'bare':
        node = rb.BareIK(context)
        answer_pub = node._pub
    else:
        node = rb.arm2r_node('kinematics', context, {})
        answer_pub = node._ik_pub
    for topic, log in (('ik_request', requests), ('joint_states', states)):
        _log_calls(_subscription(node, topic), 'callback', log)  # the executor calls it
    _log_calls(answer_pub, 'publish', published)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    spinner = rb.Spinner(executor, [node], context)
    print('ready', flush=True)
    spinner.spin_until(stop.is_set, timeout=3600.0)
    print(json.dumps({'request': requests, 'state': states, 'publish': published,
                      'entities': _entities(node)}), flush=True)
    spinner.stop()
    rclpy.try_shutdown(context=context)
    return 0


def hops(kind: str, executor: str, duration: float) -> dict[str, Any]:
    """One run of the round trip against the child ``kind``; medians in us."""
    with private_domain() as env:
        env['PYTHONPATH'] = ROOT
        proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--child', kind,
                                 '--executor', executor], stdout=subprocess.PIPE, text=True,
                                env=env)
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == 'ready'
            os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
            sent, received = _client(executor, duration)
        finally:
            proc.send_signal(signal.SIGTERM)
            out = proc.communicate(timeout=30)[0].strip().splitlines()
    logs = json.loads(out[-1])
    rows = []

    def after(log: list[float], t: float) -> float | None:
        i = bisect.bisect_left(log, t)
        return log[i] if i < len(log) else None

    for s, s_next in zip(sent[:-1], sent[1:], strict=True):
        times = [after(logs['request'], s), after(logs['state'], s)]
        if None in times:
            continue
        first, second = min(times), max(times)
        pub, recv = after(logs['publish'], second), after(received, s)
        if pub is None or recv is None or recv > s_next:
            continue
        rows.append((first - s, second - first, pub - second, recv - pub, recv - s))
    if len(rows) < 10:
        raise RuntimeError(f'only {len(rows)} round trips matched')
    keys = ('to first callback', 'between callbacks', 'state callback to answer publish',
            'publish to answer received', 'round trip')
    result: dict[str, Any] = {k: statistics.median(r[i] for r in rows) * 1e6
                              for i, k in enumerate(keys)}
    result['round trips'] = len(rows)
    result['entities'] = logs['entities']
    return result


def _client(executor: str, duration: float) -> tuple[list[float], list[float]]:
    context = Context()
    rclpy.init(context=context)
    client = rb.IKClient(context)
    sent: list[float] = []
    received: list[float] = []
    _log_calls(client, 'send', sent)
    client._retry.callback = client.send
    _log_calls(client, '_on_answer', received)
    for sub in client.subscriptions:
        if sub.topic_name.endswith('ik_solution'):
            sub.callback = client._on_answer
    spinner = rb.Spinner(executor, [client], context)
    if not spinner.spin_until(client.ready, 10.0):
        raise RuntimeError('the child did not match')
    spinner.spin_for(0.3)
    client.running = True
    client.send()
    spinner.spin_for(0.3)
    start = len(sent)
    spinner.spin_for(duration)
    client.running = False
    spinner.stop()
    rclpy.try_shutdown(context=context)
    return sent[start:], [t for t in received if t >= sent[start]]


def parts(batches: int = 5, n: int = 3000) -> dict[str, float]:
    """us per round trip of each piece of KinematicsNode's request and state callbacks."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    import arm2r.ik
    import arm2r.ros.kinematics_node as kn
    from arm2r.wire import JointStateEncoder

    context = Context()
    rclpy.init(context=context)
    node = rb.arm2r_node('kinematics', context, {})
    spent: collections.Counter[str] = collections.Counter()

    def timed(obj: Any, name: str, label: str) -> None:
        inner = getattr(obj, name, None)
        if inner is None:  # an older node without that piece (a before/after run)
            return

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t = _clock()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[label] += _clock() - t
        setattr(obj, name, wrapper)

    timed(kn, 'parse_joint_state', 'parse_joint_state')
    timed(kn, 'check_ik_request', 'check_ik_request')
    timed(arm2r.ik, 'solve_ik_request', 'solve_ik_request')
    timed(getattr(node, '_followed', None), 'accept', 'followed clock (one-source rule)')
    timed(node, '_advance_clock', 'ROS clock set (StampClock.advance)')
    timed(node._requests, 'offer', 'schedule offer')
    timed(node._requests, 'answer_due', 'schedule due + solve')
    for name in ('_publish_forward_kinematics', '_maybe_publish_markers', '_publish_answer'):
        timed(node, name, name.lstrip('_').replace('_', ' ') + ' (outputs unsubscribed)'
              if name != '_publish_answer' else 'answer: build + publish')
    timed(node._ik_pub, 'publish', 'answer: Publisher.publish')
    on_request, on_state = (_subscription(node, t) for t in ('ik_request', 'joint_states'))
    timed(on_request, 'callback', 'request callback (wire form)')
    timed(on_state, 'callback', 'state callback (wire form)')
    # the states as the simulator sends them: CDR bytes (arm2r.wire)
    encode_state = JointStateEncoder(['joint1', 'joint2']).encode
    request = PoseStamped()
    request.header.frame_id = 'base_link'
    request.pose.position.x, request.pose.position.y = 1.0, 0.5
    request = serialize_message(request)  # its wire form, stamp 0: due at the next state
    t_ns = 0

    def round_trip() -> None:
        nonlocal t_ns
        on_request.callback(request)
        t_ns += 1_000_000
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        on_state.callback(encode_state(sec, nanosec, (0.3, 0.9), (0.0, 0.0), (0.0, 0.0)))

    for _ in range(500):
        round_trip()
    best: dict[str, float] | None = None
    for _ in range(batches):
        spent.clear()
        t0 = _clock()
        for _ in range(n):
            round_trip()
        total = _clock() - t0
        if best is None or total < best['total']:
            best = {'total': total, **spent}
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    assert best is not None
    return {k: v / n * 1e6 for k, v in best.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--executor', default='single', choices=('single', 'events'))
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--duration', type=float, default=3.0)
    parser.add_argument('--child', choices=('bare', 'kinematics'))
    args = parser.parse_args()
    if args.child:
        return child(args.child, args.executor)
    print(os.popen('uptime').read().strip())
    result: dict[str, Any] = {'executor': args.executor, 'rounds': []}
    for i in range(args.rounds):
        pair = {kind: hops(kind, args.executor, args.duration) for kind in ('bare', 'kinematics')}
        result['rounds'].append(pair)
        print(f'round {i + 1}, {args.executor} (us, medians)')
        for key in pair['bare']:
            if key != 'entities':
                print(f'  {key:34s} bare {pair["bare"][key]:8.1f}   kinematics '
                      f'{pair["kinematics"][key]:8.1f}')
        print(f'  wait-set entities: bare {pair["bare"]["entities"]}\n'
              f'                     kinematics {pair["kinematics"]["entities"]}')
    with private_domain() as env:
        os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID',
                                                'ROS_AUTOMATIC_DISCOVERY_RANGE')})
        result['parts'] = parts()
    print('in process, per round trip (us, best of 5 batches of 3000):')
    for key, value in sorted(result['parts'].items(), key=lambda kv: -kv[1]):
        print(f'  {key:44s} {value:7.2f}')
    print(os.popen('uptime').read().strip())
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
