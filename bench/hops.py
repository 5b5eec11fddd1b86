"""Where the closed loop's time goes: a per-hop breakdown, per process, arm2r vs the bare anchor.

``hops.py PAIR --executor single|events|both --duration 3 --rounds 2`` runs the bare rclpy
ping-pong (ros_bench.py's BareSim / BareController / BareFK) and the arm2r loop (DynamicsNode in
lockstep, TorqueControllerNode, KinematicsNode) back to back, ``rounds`` times interleaved, each
in a fresh process and private ROS_DOMAIN_ID, and prints one table per executor: per process
and per cycle (one joint state -> command round), the mean time in each hop. PAIR is ``1proc``
(every node in this process), ``2proc`` (the controller in a child) or ``3proc`` (controller
and kinematics / bare fk in children); the sim is always in the first process. ``--tree DIR``
(DIR/bench/hops.py a copy of this file) also runs DIR's arm2r loop in each round (column
``before``). ``--clock cpu`` times the hops in thread CPU time instead of wall time (a loaded
machine's preemption then does not count; each wrapper costs ~2 us more). ``--json`` prints the
raw result.

``hops.py waitset`` measures what one more entity of each kind (timer, subscription,
publisher, service) costs every wait of the SingleThreadedExecutor (us per wait).

The hops (each the mean per cycle over the window; a callback's parts are measured inside it):

* ``blocked``: in rcl's ``WaitSet.wait`` (nothing to do; SingleThreadedExecutor only).
* ``executor``: the rest of ``spin_once`` outside the callbacks and takes: on the
  SingleThreadedExecutor rclpy's Python wait-set rebuild (every entity of every node, once per
  wait), the ready scan and the task machinery; on the EventsExecutor its C++ take, conversion
  and dispatch (not separable from Python) and its wait.
* ``take``: ``Executor._take_subscription`` (rcl_take: DDS read and CDR deserialisation into
  the C struct, then conversion to the Python message; for arm2r's raw subscriptions of the
  loop, the CDR bytes as they are; SingleThreadedExecutor only).
* ``convert``: the callback's own Python (checks, field reads, the node's bookkeeping; for
  arm2r's loop also reading the CDR bytes, :mod:`arm2r.wire`) = callback - tag - compute -
  clock - build - publish.
* ``tag``: the answer tag, built (controller, ``answer_label``) or parsed (simulator,
  ``answer_tag``).
* ``compute``: ``TorqueController.on_joint_state`` / ``Simulator.command`` (the physics).
* ``clock``: the controller's ROS clock set from the state's stamp (``StampClock.advance``).
* ``build``: the simulator's joint state (its CDR bytes, :mod:`arm2r.wire`) and /clock message
  fill (``_publish`` minus its publishes).
* ``publish``: ``Publisher.publish`` per topic (a message: conversion to C, CDR serialisation,
  DDS write; the bytes arm2r's loop publishes: rmw's copy and the DDS write).
* ``other callbacks``: every other callback (the controller's /clock TimeSource, timers:
  diagnostics, graph watch, stale check, lockstep timeout).
* ``main thread CPU``: ``time.thread_time`` of the spinning thread (the rest of the process,
  DDS's own threads, is ``process CPU`` - this).
* ``wait-set entities``: the mean size of the wait set rclpy builds (subscriptions, guard
  conditions, timers, clients, services, events), and ``waits``: rebuilds per cycle.

``transport + scheduling`` (2proc, 3proc) is the cycle time minus the sim's and the
controller's main-thread CPU time: the two DDS deliveries (their threads) and the waits of
each process for a core on the shared machine, everything the loop's threads do not run in.
``busy`` is the wall time in ``spin_once`` outside ``blocked`` (SingleThreadedExecutor).

Instrumentation: every measured function is wrapped (two ``perf_counter`` calls, ~0.1-0.2 us
a wrapper) in both the arm2r and the bare run, with the same wrappers where both have the hop;
rclpy's wait set is timed by a subclass installed as ``rclpy.executors._rclpy.WaitSet`` for the
run. The node code, messages and graph are unchanged. Windows: each process counts from a
SIGUSR1 (children) or its own mark to the end signal, normalised by the cycles it saw.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(1, ROOT)

import rclpy  # noqa: E402
import rclpy.executors  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402

import ros_bench  # noqa: E402
from domain import private_domain  # noqa: E402

_clock = time.perf_counter
#: The clock of the hops: wall (perf_counter, ~0.06 us a call) or, with ``--clock cpu``, the
#: spinning thread's CPU time (thread_time, ~1 us a call: preemption by other jobs on a loaded
#: machine does not count, but each wrapper costs ~2 us more, in both loops).
CLOCKS = {'wall': time.perf_counter, 'cpu': time.thread_time}
START_TIMEOUT_S = 8.0
WARMUP_S = 0.5


# --------------------------------------------------------------------------- the ledger

class Ledger:
    """Accumulated wall time (s) and call count per hop, plus the cycle counter."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.cycles = 0
        self.entities = 0

        self.clock = time.perf_counter

    def wrap(self, key: str, fn):
        total, calls, clock = self.total, self.calls, self.clock

        def timed(*args, **kwargs):
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                total[key] += clock() - t0
                calls[key] += 1
        return timed

    def snapshot(self) -> dict[str, Any]:
        return {'t': _clock(), 'thread': time.thread_time(), 'process': time.process_time(),
                'cycles': self.cycles, 'entities': self.entities, 'total': dict(self.total),
                'calls': dict(self.calls)}


LEDGER = Ledger()


def window(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Per-cycle means (us) of everything between snapshots ``a`` and ``b``."""
    cycles = b['cycles'] - a['cycles']
    if cycles <= 0:
        raise RuntimeError('no cycles in the window')
    per = 1e6 / cycles
    keys = set(b['total'])
    hops = {k: (b['total'][k] - a['total'].get(k, 0.0)) * per for k in keys}
    calls = {k: (n - a['calls'].get(k, 0)) / cycles for k, n in b['calls'].items()}
    waits = calls.get('waitset', 0.0)
    return {
        'cycles': cycles, 'wall_us': (b['t'] - a['t']) * per,
        'thread_cpu_us': (b['thread'] - a['thread']) * per,
        'process_cpu_us': (b['process'] - a['process']) * per,
        'entities': (b['entities'] - a['entities']) / (waits * cycles) if waits else None,
        'hops': hops, 'calls': calls,
    }


# --------------------------------------------------------------------------- instrumentation

class _TimedWaitSetModule:
    """``rclpy.executors._rclpy`` with WaitSet timed (the rest forwarded)."""

    def __init__(self, real) -> None:
        self._real = real
        ledger = LEDGER

        class WaitSet(real.WaitSet):
            def __init__(self, subs, guards, timers, clients, services, events, context):
                ledger.entities += subs + guards + timers + clients + services + events
                super().__init__(subs, guards, timers, clients, services, events, context)

            def wait(self, timeout_nsec, clock=ledger.clock):
                t0 = clock()
                try:
                    return super().wait(timeout_nsec)
                finally:
                    ledger.total['blocked'] += clock() - t0
                    ledger.calls['waitset'] += 1
        self.WaitSet = WaitSet

    def __getattr__(self, name: str):
        return getattr(self._real, name)


class _TimedExecutor:
    """An executor with ``spin_once`` timed (the EventsExecutor is a C++ object: its methods
    cannot be replaced on the instance); everything else forwarded."""

    def __init__(self, executor) -> None:
        self._executor = executor
        self.spin_once = LEDGER.wrap('spin', executor.spin_once)

    def __getattr__(self, name: str):
        return getattr(self._executor, name)


def instrument_executor(spinner) -> None:
    """Time spin_once, and on the SingleThreadedExecutor the takes and rclpy's wait."""
    executor = spinner.executor
    spinner.executor = _TimedExecutor(executor)
    if isinstance(executor, rclpy.executors.Executor):
        if not isinstance(rclpy.executors._rclpy, _TimedWaitSetModule):
            rclpy.executors._rclpy = _TimedWaitSetModule(rclpy.executors._rclpy)
        take_sub = executor._take_subscription
        clock = LEDGER.clock

        def take_subscription(sub):
            t0 = clock()
            try:
                return take_sub(sub)
            finally:
                key = 'take ' + sub.topic_name
                LEDGER.total[key] += clock() - t0
                LEDGER.calls[key] += 1
        executor._take_subscription = take_subscription


def _topic(entity) -> str:
    return entity.topic_name


def _wrap_publisher(node: Node, topic: str, count_cycles: bool = False) -> None:
    for pub in node.publishers:
        if pub.topic_name == topic:
            publish = LEDGER.wrap('publish ' + topic, pub.publish)
            if count_cycles:
                def counted(msg, publish=publish):
                    LEDGER.cycles += 1
                    publish(msg)
                pub.publish = counted
            else:
                pub.publish = publish


def instrument_node(node: Node, role: str, cycles: bool) -> None:
    """Wrap ``node``'s callbacks and its loop hops; count cycles at its loop output if
    ``cycles`` (the sim's joint_states, or else the controller's commands)."""
    loop_inputs = {'/effort_controller/commands', '/joint_states'}
    for sub in node.subscriptions:
        topic = _topic(sub)
        key = ('callback ' + topic) if topic in loop_inputs else 'other callbacks'
        sub.callback = LEDGER.wrap(key, sub.callback)
    for timer in node.timers:
        timer.callback = LEDGER.wrap('other callbacks', timer.callback)
    if role == 'sim':
        _wrap_publisher(node, '/joint_states', cycles)
        if hasattr(node, 'simulator'):  # DynamicsNode
            from arm2r.ros import dynamics_node

            node._sim_command = LEDGER.wrap('compute', node._sim_command)
            node._publish = LEDGER.wrap('build', node._publish)
            _wrap_publisher(node, '/clock')
            dynamics_node.answer_tag = LEDGER.wrap('tag', dynamics_node.answer_tag)
    elif role == 'controller':
        _wrap_publisher(node, '/effort_controller/commands', cycles)
        if hasattr(node, 'controller'):  # TorqueControllerNode
            from arm2r.ros import torque_controller_node as tcn

            node._on_state = LEDGER.wrap('compute', node._on_state)
            if hasattr(node, '_advance_clock'):  # StampClock.advance, since ec92a3d
                node._advance_clock = LEDGER.wrap('clock', node._advance_clock)
            tcn.answer_label = LEDGER.wrap('tag', tcn.answer_label)
    elif role == 'fk':
        for pub in node.publishers:
            if pub.topic_name not in ('/parameter_events', '/diagnostics'):
                _wrap_publisher(node, pub.topic_name)


# --------------------------------------------------------------------------- nodes

def make_node(name: str, context: Context) -> tuple[Node, str]:
    """(node, role) for a name of the bare or the arm2r loop."""
    if name == 'bare-sim':
        return ros_bench.BareSim(context), 'sim'
    if name == 'bare-controller':
        return ros_bench.BareController(context), 'controller'
    if name == 'bare-fk':
        return ros_bench.BareFK(context), 'fk'
    if name == 'dynamics':
        return ros_bench.arm2r_node('dynamics', context, ros_bench.LOCKSTEP), 'sim'
    if name == 'controller':
        return ros_bench.arm2r_node('controller', context, {}), 'controller'
    if name == 'kinematics':
        return ros_bench.arm2r_node('kinematics', context, {}), 'fk'
    raise ValueError(f'unknown node {name!r}')


def build(kind: str, names: list[str], context: Context):
    nodes, roles = [], []
    for name in names:
        node, role = make_node(name, context)
        nodes.append(node)
        roles.append(role)
    # One cycle counter per process: the sim's joint states, else the controller's commands,
    # else (fk alone) the joint states it processed.
    counter = 'sim' if 'sim' in roles else 'controller' if 'controller' in roles else 'fk'
    for node, role in zip(nodes, roles, strict=True):
        instrument_node(node, role, role == counter)
        if counter == 'fk' and role == 'fk':
            for sub in node.subscriptions:
                if sub.topic_name == '/joint_states':
                    callback = sub.callback

                    def counted(msg, callback=callback):
                        LEDGER.cycles += 1
                        callback(msg)
                    sub.callback = counted
    spinner = ros_bench.Spinner(kind, nodes, context)
    instrument_executor(spinner)
    return nodes, spinner


def serve(kind: str, names: list[str], clock: str) -> int:
    """Child: build, instrument, spin; SIGUSR1 marks the window start, SIGTERM its end (then
    one JSON line with the window's per-cycle figures)."""
    LEDGER.clock = CLOCKS[clock]
    context = Context()
    rclpy.init(context=context)
    marks: list[dict[str, Any]] = []
    flags = {'start': False, 'stop': threading.Event()}
    signal.signal(signal.SIGUSR1, lambda *_: flags.__setitem__('start', True))
    signal.signal(signal.SIGTERM, lambda *_: flags['stop'].set())
    nodes, spinner = build(kind, names, context)
    print('ready', flush=True)
    spin_once = spinner.executor.spin_once
    stop = flags['stop']
    deadline = _clock() + 600.0
    while not stop.is_set() and _clock() < deadline:
        spin_once(timeout_sec=0.05)
        if flags['start']:
            flags['start'] = False
            marks.append(LEDGER.snapshot())
    end = LEDGER.snapshot()
    try:
        result = window(marks[0], end) if marks else {'error': 'no window start'}
    except RuntimeError as err:
        result = {'error': str(err)}
    print(json.dumps(result), flush=True)
    spinner.stop()
    rclpy.try_shutdown(context=context)
    return 0


# --------------------------------------------------------------------------- cases

LOOPS = {
    'bare': {'1proc': (['bare-sim', 'bare-controller'], []),
             '2proc': (['bare-sim'], [['bare-controller']]),
             '3proc': (['bare-sim'], [['bare-fk'], ['bare-controller']])},
    'arm2r': {'1proc': (['dynamics', 'controller'], []),
              '2proc': (['dynamics'], [['controller']]),
              '3proc': (['dynamics'], [['kinematics'], ['controller']])},
}


def run_loop(kind: str, loop: str, pair: str, duration: float, env: dict[str, str],
             clock: str = 'wall') -> dict[str, Any]:
    """One loop: the sim side here, the rest in children; per-process windows."""
    LEDGER.clock = CLOCKS[clock]
    here, child_sets = LOOPS[loop][pair]
    procs: list[tuple[str, subprocess.Popen]] = []
    try:
        for names in child_sets:
            cmd = [sys.executable, os.path.abspath(__file__), 'serve', '--executor', kind,
                   '--nodes', ','.join(names), '--clock', clock]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
            procs.append((','.join(names), proc))
            if proc.stdout.readline().strip() != 'ready':
                raise RuntimeError(f'child {names} failed to start')
        context = Context()
        rclpy.init(context=context)
        nodes, spinner = build(kind, here, context)
        if not spinner.spin_until(lambda: LEDGER.cycles > 20, START_TIMEOUT_S):
            raise RuntimeError('the loop did not start')
        spinner.spin_for(WARMUP_S)
        for _, proc in procs:
            proc.send_signal(signal.SIGUSR1)
        start = LEDGER.snapshot()
        spinner.spin_for(duration)
        end = LEDGER.snapshot()
        result = {','.join(here): window(start, end)}
        for name, proc in procs:
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=10)
            lines = [ln for ln in out.splitlines() if ln.startswith('{')]
            result[name] = json.loads(lines[-1]) if lines else {'error': 'no result'}
        procs = []
        spinner.stop()
        rclpy.try_shutdown(context=context)
        return result
    finally:
        for _, proc in procs:
            proc.kill()
            proc.wait()


def run_isolated(kind: str, loop: str, pair: str, duration: float, clock: str,
                 script: str | None = None) -> dict[str, Any]:
    """run_loop in a fresh process (fresh rclpy state and ledger) and a private domain;
    ``script``: this file in another checkout (its arm2r code)."""
    with private_domain() as env:
        cmd = [sys.executable, script or os.path.abspath(__file__), 'loop', '--executor', kind,
               '--loop', loop, '--pair', pair, '--duration', str(duration), '--clock', clock]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if not lines:
        return {'error': f'no result (exit {out.returncode}): {out.stderr[-300:]}'}
    return json.loads(lines[-1])


# --------------------------------------------------------------------------- the table

ROWS = ['blocked', 'executor', 'take', 'convert', 'tag', 'compute', 'clock', 'build', 'publish',
        'other callbacks', 'busy', 'main thread CPU', 'process CPU', 'wait-set entities',
        'waits per cycle']


def breakdown(w: dict[str, Any]) -> dict[str, float | None]:
    """A process window -> the ROWS (us per cycle; entities, waits as counts)."""
    h = w['hops']
    take = sum(v for k, v in h.items() if k.startswith('take '))
    callbacks = sum(v for k, v in h.items() if k.startswith('callback '))
    other = h.get('other callbacks', 0.0)
    publish = sum(v for k, v in h.items() if k.startswith('publish '))
    # build wraps the sim's publishes (joint_states, /clock): its own part is the rest.
    build_all = h.get('build', 0.0)
    build_own = build_all - sum(v for k, v in h.items() if k in (
        'publish /joint_states', 'publish /clock')) if 'build' in h else 0.0
    compute, tag, clock = h.get('compute', 0.0), h.get('tag', 0.0), h.get('clock', 0.0)
    spin, blocked = h.get('spin', 0.0), h.get('blocked', 0.0)
    # Every publish of the loop is made inside its input's callback (the sim's inside build).
    convert = callbacks - tag - compute - clock - build_own - publish
    return {
        'blocked': blocked if 'blocked' in h else None,
        'executor': spin - blocked - take - callbacks - other,
        'take': take if take else None,
        'convert': convert, 'tag': tag, 'compute': compute, 'clock': clock, 'build': build_own,
        'publish': publish, 'other callbacks': other,
        'busy': spin - blocked if 'blocked' in h else None,
        'main thread CPU': w['thread_cpu_us'], 'process CPU': w['process_cpu_us'],
        'wait-set entities': w['entities'], 'waits per cycle': w['calls'].get('waitset'),
    }


def _fmt(v: float | None, row: str) -> str:
    if v is None:
        return '-'
    if row in ('wait-set entities', 'waits per cycle'):
        return f'{v:.1f}'
    return f'{v:.1f}'


def table(results: dict[str, list[dict[str, Any]]], pair: str) -> str:
    """Markdown: one column per (loop, process), means over the rounds; the cycle time and
    transport rows first."""
    loops = [loop for loop in ('bare', 'before', 'arm2r') if results.get(loop)]
    columns: list[tuple[str, str]] = []
    for loop in loops:
        for proc in results[loop][0]:
            columns.append((loop, proc))

    def mean(values: list[float | None]) -> float | None:
        vals = [v for v in values if v is not None]
        return sum(vals) / len(vals) if vals else None

    cells: dict[tuple[str, str], dict[str, float | None]] = {}
    cycle: dict[str, float] = {}
    transport: dict[str, float | None] = {}
    for loop in loops:
        rounds = [r for r in results[loop] if 'error' not in r]
        layout = LOOPS['bare' if loop == 'bare' else 'arm2r']
        sim_name = layout[pair][0]
        sim_key = ','.join(sim_name)
        cycle[loop] = mean([r[sim_key]['wall_us'] for r in rounds])
        for proc in results[loop][0]:
            rows = [breakdown(r[proc]) for r in rounds if 'hops' in r.get(proc, {})]
            cells[(loop, proc)] = {row: mean([b[row] for b in rows]) for row in ROWS}
        if pair == '1proc':
            transport[loop] = None
        else:
            ctrl = ','.join(layout[pair][1][-1])
            transport[loop] = mean([r[sim_key]['wall_us'] - r[sim_key]['thread_cpu_us']
                                    - r[ctrl]['thread_cpu_us'] for r in rounds])
    head = '| hop (us per cycle) | ' + ' | '.join(f'{loop}: {p}' for loop, p in columns) + ' |'
    lines = [head, '|' + '---|' * (len(columns) + 1)]
    def first(loop: str, proc: str) -> bool:
        return proc == columns[[c[0] for c in columns].index(loop)][1]

    lines.append('| **cycle time** | ' + ' | '.join(
        f'**{cycle[loop]:.1f}**' if first(loop, p) else '' for loop, p in columns) + ' |')
    if pair != '1proc':
        lines.append('| transport + scheduling (cycle - sim and controller main thread CPU) | '
                     + ' | '.join(f'{transport[loop]:.1f}' if first(loop, p) else ''
                                  for loop, p in columns) + ' |')
    for row in ROWS:
        lines.append(f'| {row} | ' + ' | '.join(_fmt(cells[c][row], row) for c in columns)
                     + ' |')
    return '\n'.join(lines)


def waitset_costs(k: int = 40) -> dict[str, float]:
    """us per SingleThreadedExecutor wait of each kind of entity: ``spin_once(0)`` (one wait-set
    build, a zero wait, nothing ready) of a node with ``k`` more of that kind, minus a bare node's,
    over ``k``; best of 5 x 2000 waits."""
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    context = Context()
    rclpy.init(context=context)

    def cost(node: Node) -> float:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for _ in range(200):
            executor.spin_once(timeout_sec=0)
        best = math.inf
        for _ in range(5):
            t0 = _clock()
            for _ in range(2000):
                executor.spin_once(timeout_sec=0)
            best = min(best, (_clock() - t0) / 2000)
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()
        return best * 1e6

    quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)
    quiet_pub = PublisherEventCallbacks(use_default_callbacks=False)
    kinds = {
        'timer': lambda n, i: n.create_timer(100.0, lambda: None),
        'subscription (rclpy default QoS event handlers)': lambda n, i: n.create_subscription(
            Float64MultiArray, f's{i}', lambda m: None, 10),
        'subscription (no event handlers)': lambda n, i: n.create_subscription(
            Float64MultiArray, f'q{i}', lambda m: None, 10, event_callbacks=quiet_sub),
        'publisher (rclpy default QoS event handlers)': lambda n, i: n.create_publisher(
            Float64MultiArray, f'p{i}', 10),
        'publisher (no event handlers)': lambda n, i: n.create_publisher(
            Float64MultiArray, f'r{i}', 10, event_callbacks=quiet_pub),
        'service': lambda n, i: n.create_service(Trigger, f'v{i}', lambda a, b: b),
    }
    out = {'node (7 parameter services, /parameter_events)': cost(Node('base', context=context))}
    for j, (kind, make) in enumerate(kinds.items()):
        node = Node(f'n{j}', context=context)
        for i in range(k):
            make(node, i)
        out[kind] = (cost(node) - out['node (7 parameter services, /parameter_events)']) / k
    rclpy.try_shutdown(context=context)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description='per-hop breakdown (see module docstring)')
    parser.add_argument('pair', choices=('1proc', '2proc', '3proc', 'serve', 'loop', 'waitset'))
    parser.add_argument('--executor', choices=('single', 'events', 'both'), default='both')
    parser.add_argument('--duration', type=float, default=3.0)
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--nodes', default='', help='serve: comma-separated node names')
    parser.add_argument('--loop', choices=('bare', 'arm2r'), default='bare')
    parser.add_argument('--pair', dest='loop_pair', default='1proc', help='loop: the pair')
    parser.add_argument('--clock', choices=tuple(CLOCKS), default='wall',
                        help='clock of the hops (cycle time is always wall)')
    parser.add_argument('--tree', help='another checkout with this file copied to its bench/: '
                        'its arm2r loop runs in the same rounds (column "before")')
    parser.add_argument('--json', action='store_true', help='print the raw results too')
    args = parser.parse_args(argv)
    if args.pair == 'serve':
        return serve(args.executor, args.nodes.split(','), args.clock)
    if args.pair == 'waitset':
        print(f'load {os.getloadavg()[0]:.2f}')
        for kind, us in waitset_costs().items():
            print(f'| {kind} | {us:.1f} |')
        return 0
    if args.pair == 'loop':
        try:
            result = run_loop(args.executor, args.loop, args.loop_pair, args.duration,
                              dict(os.environ), args.clock)
        except Exception as err:  # noqa: BLE001 - reported as a row
            result = {'error': f'{type(err).__name__}: {err}'}
        print(json.dumps(result), flush=True)
        return 0
    kinds = ('single', 'events') if args.executor == 'both' else (args.executor,)
    for kind in kinds:
        results: dict[str, list[dict[str, Any]]] = {'bare': [], 'before': [], 'arm2r': []}
        other = os.path.join(args.tree, 'bench', 'hops.py') if args.tree else None
        for _ in range(args.rounds):
            for loop in ('bare', 'before', 'arm2r'):
                if loop == 'before' and other is None:
                    continue
                results[loop].append(run_isolated(
                    kind, 'arm2r' if loop == 'before' else loop, args.pair, args.duration,
                    args.clock, other if loop == 'before' else None))
        load = os.getloadavg()[0]
        errors = [r['error'] for rs in results.values() for r in rs if 'error' in r]
        print(f'\n{args.pair}, {kind}, {args.rounds} rounds interleaved, {args.duration} s '
              f'each, hops in {args.clock} time, load {load:.2f} at the end'
              + (f'; errors: {errors}' if errors else ''))
        if all(any('error' not in r for r in results[loop]) for loop in results
               if results[loop]):
            print(table({k: [r for r in v if 'error' not in r] for k, v in results.items()},
                        args.pair))
        if args.json:
            print(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
