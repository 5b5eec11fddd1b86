"""ROS figures, one measurement per process: ``ros_bench.py CASE --executor KIND``.

bench/run.py starts each case in a fresh process with its own ROS_DOMAIN_ID (so no run sees
another) and reads the JSON line the case prints last. Cases:

* ``pingpong-1proc`` / ``pingpong-2proc`` / ``pingpong-3proc``: the bare rclpy two-hop loop with
  the message types of the arm loop: a "sim" node publishes JointState on ``joint_states``; a
  "controller" node answers each with a Float64MultiArray on ``effort_controller/commands``; the
  sim publishes the next JointState from that callback (a periodic 50 ms check restarts the loop
  after a lost message, the mechanism of DynamicsNode's lockstep timeout: no timer reset per
  cycle). One state in flight, as in arm2r's tagged loop: the answer carries the state's nanosec
  in ``layout.data_offset`` and only the answer to the last state advances (``stale_answers``
  counts the others). Cycles/s and loop period percentiles. 2proc: controller in a child.
  3proc: controller in a child and a bare "fk" node in another child that answers each
  JointState with one PoseStamped on ``~/end_effector_pose`` (stamp copied, no computation),
  the message KinematicsNode publishes per joint state (it also publishes a TwistStamped per
  state and ~/markers at <= 30 Hz, which the bare node does not): the anchor of
  ``lockstep-3proc``.
* ``lockstep-1proc``: DynamicsNode (lockstep, publish_rate 1000 = one 1 ms RK4 step per cycle)
  and TorqueControllerNode (joint mode, holding) in one executor; cycles/s from the sim time.
* ``lockstep-1proc-wallclock``: the same with the controller's ``use_sim_time`` false. The
  controller's sim time comes from the joint states' stamps, with no /clock subscription either
  way (common.StampClock), so this should equal ``lockstep-1proc``: a check of that.
* ``lockstep-2proc``: the same two nodes, each in its own child process; cycles/s from
  DynamicsNode's /diagnostics (publish_periods over the receive times of two reports).
* ``lockstep-3proc``: the three bringup nodes (DynamicsNode in lockstep as above,
  KinematicsNode, TorqueControllerNode; use_sim_time true for the last two, as
  arm2r.ros.bringup builds them), each in its own child process; cycles/s from /diagnostics as
  for 2proc. The kinematics node is not on the loop's path (nothing waits for it) but it
  shares the 2 cores and the joint_states delivery; its /diagnostics ``joint_states_processed``
  over the same window is returned as ``kinematics_rate`` (it keeps up if that equals
  ``rate``).
* ``realtime-1khz`` / ``realtime-bare``: DynamicsNode free-running (publish_rate 1000,
  real_time_factor 1) and TorqueControllerNode in one child process / its anchor, a bare node
  with a 1 kHz steady timer publishing a JointState per tick (:class:`BareTimerSim`) and
  BareController, the same layout and messages. Achieved rate and sim/wall from this process's
  receive times; p50/p99/max period from the sim's publish times (child side, as below) and
  ``recv_*`` from the receive times; the controller's answer latency (command publish after
  its state's publish, child side) p50/p99 and commands per state. ``realtime-bare-rearm``:
  the anchor with its timer re-armed at each tick for the next slot (period set + reset)
  instead of periodic: what that timer path costs.
* ``callback-costs``: CPU time of the 1 kHz loop's two callbacks in process (the pace tick,
  the controller's joint-state callback), nothing spinning.
* ``ik-roundtrip`` / ``ik-bare``: a client publishes an IK request (PoseStamped stamped with the
  stamp of the JointState it publishes next, so it is due at that state) and then that JointState,
  and waits for the answer on ``kinematics/ik_solution`` (the answer copies the request's
  stamp); the next request goes out from the callback of the answer to the latest one, so one
  request is in flight (a 0.5 s retry restarts the chain after a lost message; an answer to an
  older request only ends its own round trip). Round trip: from publishing a request to
  receiving its answer. ``ik-roundtrip`` talks to KinematicsNode in a child process (nothing
  subscribes to its pose, twist and marker outputs), ``ik-bare`` to a bare echo node in a child
  that answers the first JointState after a request with a JointState (the same message
  pattern, no work). p50/p99 round trip.
* ``bag-play`` / ``bag-record`` (``--duration`` = number of messages): BagPlayer publishing a
  bag as fast as it can vs a bare publish loop of the same bytes (first to last publish, best
  of 3); BagRecorder vs a bare raw subscriber under the same flood (best of 2). run.py uses
  ``bag-record`` only when bench/bench_bag.py is absent.

Loop period (the ping-pong and lockstep cases: ``p50_s``, ``p99_s``, ``max_s``): the wall time
between consecutive joint_states publications, one closed-loop cycle each, over the same window
as the rate. Measured at the source in every case, the same way: :func:`publish_times` wraps
the publish method of the sim's joint_states publisher (DynamicsNode's or BareSim's) to append
``time.perf_counter()`` before each call (~0.1 us per cycle; the node's code, its messages and
the node graph are unchanged). For a node in a child process the child does this and prints
the times when it stops (perf_counter is CLOCK_MONOTONIC, one clock for all processes), and
the case keeps those inside its window. Not a probe subscriber in another process: that would
add one delivery per cycle to the loop it measures, and its own scheduling delays (a third or
fourth process on 2 cores) to the periods, and the anchors would need the same probe.

Executors: ``single`` (rclpy SingleThreadedExecutor) or ``events``
(rclpy.experimental.EventsExecutor), used by every process of the case (the probe/client side
too). Every process spins in its main thread (see :class:`Spinner`); counters are read
between spin_once calls.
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
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(1, ROOT)

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

import timing  # noqa: E402

RELIABLE10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
JOINTS = ['joint1', 'joint2']
RESTART_S = 0.05
#: The free-running period of ``realtime-1khz`` and of its anchor ``realtime-bare``.
REALTIME_PERIOD_S = 0.001


def make_executor(kind: str, context: Context):
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    raise ValueError(f'unknown executor {kind!r} (single | events)')


def bare_sim_endpoints(node: Node, on_command) -> tuple[Any, Any]:
    """The bare sims' reused JointState, its joint_states publisher and the command
    subscription (the message types and QoS of the arm loop)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    js = JointState(name=list(JOINTS), position=[0.3, 0.9], velocity=[0.0, 0.0],
                    effort=[0.0, 0.0])
    pub = node.create_publisher(JointState, 'joint_states', RELIABLE10)
    node.create_subscription(Float64MultiArray, 'effort_controller/commands', on_command, 10)
    return js, pub


class Spinner:
    """An executor spinning its nodes in THIS thread, for a while or until a condition.

    Always the main thread: rclpy 7.1's EventsExecutor spun from a background thread starves
    and then hangs in shutdown (measured), and SingleThreadedExecutor.spin() is this same
    spin_once loop anyway.
    """

    def __init__(self, kind: str, nodes: list[Node], context: Context) -> None:
        self.executor = make_executor(kind, context)
        self.context = context
        self.nodes = nodes
        for node in nodes:
            self.executor.add_node(node)

    def spin_for(self, seconds: float) -> None:
        deadline = time.perf_counter() + seconds
        spin_once = self.executor.spin_once
        while time.perf_counter() < deadline:
            spin_once(timeout_sec=0.05)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.perf_counter() + timeout
        spin_once = self.executor.spin_once
        while not predicate():
            if time.perf_counter() >= deadline:
                return False
            spin_once(timeout_sec=0.05)
        return True

    def stop(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()


# --------------------------------------------------------------------------- bare nodes

class BareSim(Node):
    """Publishes a JointState per command that answers the last one (the lockstep pattern, no
    physics).

    One state in flight, as in arm2r's lockstep loop (whose tag lets only the answer to the
    last state advance it): the command carries the nanosec of the state it answers in
    ``layout.data_offset`` (BareController), and any other command is ignored. Without that,
    a restart published while a start-up answer is still on its way leaves two states in
    flight for good, and two processes then run two cycles at once (measured: each process
    busy 115 us of a 125 us cycle, docs/benchmarks.md "The two-process anchor").
    """

    def __init__(self, context: Context) -> None:

        super().__init__('bare_sim', context=context)
        self.cycles = 0
        #: commands that answered an older state (what would have been a second state in flight)
        self.stale_answers = 0
        self._t_ns = 0
        self._js, self._pub = bare_sim_endpoints(self, self._on_command)
        from rclpy.clock import Clock, ClockType
        # A periodic check, not a timer reset per publish (a reset costs ~20 us per cycle on the
        # EventsExecutor): the same mechanism as DynamicsNode's lockstep timeout.
        self._published = time.monotonic()
        self._restart = self.create_timer(RESTART_S, self._on_restart,
                                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_command(self, msg) -> None:
        if len(msg.data) != 2:
            return
        if msg.layout.data_offset != self._js.header.stamp.nanosec:
            self.stale_answers += 1
            return
        self.cycles += 1
        self._publish()

    def _on_restart(self) -> None:
        if time.monotonic() - self._published >= 0.99 * RESTART_S:
            self._publish()

    def _publish(self) -> None:
        self._t_ns += 1_000_000
        stamp = self._js.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._t_ns, 1_000_000_000)
        self._pub.publish(self._js)
        self._published = time.monotonic()


class BareController(Node):
    """Answers each JointState with a Float64MultiArray (no control law)."""

    def __init__(self, context: Context) -> None:
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        super().__init__('bare_controller', context=context)
        self._cmd = Float64MultiArray()
        self._cmd.data = [0.0, 0.0]
        self._pub = self.create_publisher(Float64MultiArray, 'effort_controller/commands', 10)
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE10)

    def _on_state(self, msg) -> None:
        if len(msg.position) != 2:
            return
        self._cmd.layout.data_offset = msg.header.stamp.nanosec  # the state answered
        self._pub.publish(self._cmd)


class BareTimerSim(Node):
    """A steady-clock timer at 1 kHz publishing one JointState per tick, stamped with the tick's
    slot (k ms after the first), and subscribing the commands (no work): the anchor of
    ``realtime-1khz``, what a bare rclpy node with a 1 kHz timer costs on the same executor."""

    def __init__(self, context: Context, rearm: bool = False) -> None:
        from rclpy.clock import Clock, ClockType

        super().__init__('bare_timer_sim', context=context)
        #: re-arm the timer at each tick for the next slot (period set + reset) instead of a
        #: periodic timer: the alternative the periodic design is measured against
        self._rearm = rearm
        self._t_ns = 0
        self._js, self._pub = bare_sim_endpoints(self, self._on_command)
        self._timer = self.create_timer(REALTIME_PERIOD_S, self._on_tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._start = time.monotonic()

    def _on_command(self, msg) -> None:
        pass

    def _on_tick(self) -> None:
        self._t_ns += 1_000_000
        stamp = self._js.header.stamp
        stamp.sec, stamp.nanosec = divmod(self._t_ns, 1_000_000_000)
        self._pub.publish(self._js)
        if self._rearm:
            # the next slot on the absolute schedule, armed from now
            slot = self._start + (math.floor((time.monotonic() - self._start)
                                             / REALTIME_PERIOD_S) + 1) * REALTIME_PERIOD_S
            self._timer.timer_period_ns = max(1, round((slot - time.monotonic()) * 1e9))
            self._timer.reset()


class BareFK(Node):
    """Answers each JointState with one PoseStamped on ``~/end_effector_pose`` (stamp copied,
    no kinematics): the message KinematicsNode publishes per joint state."""

    def __init__(self, context: Context) -> None:
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        super().__init__('bare_fk', context=context)
        self._pose = PoseStamped()
        self._pose.header.frame_id = 'base_link'
        self._pose.pose.orientation.w = 1.0
        self._pub = self.create_publisher(PoseStamped, '~/end_effector_pose', RELIABLE10)
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE10)

    def _on_state(self, msg) -> None:
        if len(msg.position) != 2:
            return
        self._pose.header.stamp = msg.header.stamp
        self._pub.publish(self._pose)


class BareIK(Node):
    """Answers the first JointState after a PoseStamped request with a JointState."""

    def __init__(self, context: Context) -> None:
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        super().__init__('kinematics', context=context)
        self._pending = []
        self._answer = JointState()
        self._answer.name = list(JOINTS)
        self._pub = self.create_publisher(JointState, '~/ik_solution', RELIABLE10)
        self.create_subscription(PoseStamped, '~/ik_request', self._on_request,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE10)

    def _on_request(self, msg) -> None:
        self._pending.append(msg)

    def _on_state(self, msg) -> None:
        while self._pending:
            request = self._pending.pop(0)
            self._answer.header = request.header
            self._answer.position = [request.pose.position.x, request.pose.position.y]
            self._pub.publish(self._answer)


# --------------------------------------------------------------------------- arm2r nodes

def _overrides(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def arm2r_node(name: str, context: Context, overrides: dict[str, Any]) -> Node:
    if name == 'dynamics':
        from arm2r.ros.dynamics_node import DynamicsNode
        return DynamicsNode(context=context, parameter_overrides=_overrides(overrides))
    if name == 'controller':
        from arm2r.ros.torque_controller_node import TorqueControllerNode
        values = {'use_sim_time': True, **overrides}
        return TorqueControllerNode(context=context, parameter_overrides=_overrides(values))
    if name == 'kinematics':
        from arm2r.ros.kinematics_node import KinematicsNode
        values = {'use_sim_time': True, **overrides}
        return KinematicsNode(context=context, parameter_overrides=_overrides(values))
    raise ValueError(f'unknown node {name!r}')


LOCKSTEP = {'lockstep': True, 'publish_rate': 1000.0}
REALTIME = {'lockstep': False, 'publish_rate': 1000.0, 'real_time_factor': 1.0}


# --------------------------------------------------------------------------- loop period

def publish_times(node: Node, topic: str = 'joint_states') -> list[float]:
    """Record ``time.perf_counter()`` at each publish of ``node`` on ``topic``.

    Wraps that publisher's ``publish`` (an instance attribute shadowing the method): one
    clock read and one list append before each call, nothing else changes.
    """
    pubs = [p for p in node.publishers if p.topic_name.rsplit('/', 1)[-1] == topic]
    if len(pubs) != 1:
        raise RuntimeError(f'{node.get_name()}: {len(pubs)} publishers on {topic!r}, want 1')
    (pub,) = pubs
    times: list[float] = []
    publish = pub.publish
    append = times.append
    clock = time.perf_counter

    def timed(msg) -> None:
        append(clock())
        publish(msg)
    pub.publish = timed
    return times


def period_stats(times: list[float], t0: float, t1: float) -> dict[str, float]:
    """p50/p99/max of the intervals between consecutive ``times`` inside [t0, t1]."""
    inside = [t for t in times if t0 <= t <= t1]
    periods = sorted(b - a for a, b in zip(inside[:-1], inside[1:], strict=True))
    if len(periods) < 10:
        raise RuntimeError(f'only {len(inside)} joint_states publications in the window')
    return {'p50_s': timing.percentile(periods, 0.50), 'p99_s': timing.percentile(periods, 0.99),
            'max_s': periods[-1], 'periods': len(periods)}


# --------------------------------------------------------------------------- children

def serve(kind: str, names: list[str], overrides: dict[str, dict[str, Any]],
          timed: list[str] | None = None) -> int:
    """Child process: build the named nodes, spin until SIGTERM, print 'ready' once built.

    ``timed``: names of nodes (among ``names``) whose joint_states publish times are recorded
    (:func:`publish_times`; ``name:topic`` for the publisher on another topic) and printed on
    exit as one JSON line ``{"publish_times": {name: [perf_counter, ...]}}``.
    """
    context = Context()
    rclpy.init(context=context)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    nodes: list[Node] = []
    for name in names:
        if name == 'bare-controller':
            nodes.append(BareController(context))
        elif name == 'bare-ik':
            nodes.append(BareIK(context))
        elif name == 'bare-fk':
            nodes.append(BareFK(context))
        elif name in ('bare-timer', 'bare-timer-rearm'):
            nodes.append(BareTimerSim(context, rearm=name.endswith('rearm')))
        elif name.startswith('flood-'):
            nodes.append(Flood(context, int(name.split('-', 1)[1])))
        elif name == 'raw-counter':
            nodes.append(RawCounter(context))
        else:
            nodes.append(arm2r_node(name, context, overrides.get(name, {})))
    # 'node' times its joint_states publisher, 'node:topic' the publisher on that topic.
    by_name = dict(zip(names, nodes, strict=True))
    times = {spec: publish_times(by_name[spec.split(':')[0]], *spec.split(':')[1:])
             for spec in timed or ()}
    spinner = Spinner(kind, nodes, context)
    print('ready', flush=True)
    spinner.spin_until(stop.is_set, timeout=3600.0)
    if times:
        print(json.dumps({'publish_times': times}), flush=True)
    spinner.stop()
    rclpy.try_shutdown(context=context)
    return 0


class Children:
    """Child processes of a case (same executor kind, same ROS domain), ended on exit."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, kind: str, names: list[str],
              overrides: dict[str, dict[str, Any]] | None = None,
              timed: list[str] | None = None) -> None:
        cmd = [sys.executable, os.path.abspath(__file__), 'serve', '--executor', kind,
               '--nodes', ','.join(names), '--overrides', json.dumps(overrides or {}),
               '--timed', ','.join(timed or ())]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        self.procs.append(proc)
        line = proc.stdout.readline()
        if line.strip() != 'ready':
            proc.wait(timeout=5)
            raise RuntimeError(f'child {names} failed to start (exit code {proc.returncode})')

    def stop(self) -> dict[str, list[float]]:
        """End every child (SIGTERM) and return the publish times they printed, by node."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        times: dict[str, list[float]] = {}
        for proc in self.procs:
            try:
                out, _ = proc.communicate(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
            for line in (out or '').splitlines():
                if line.startswith('{'):
                    times.update(json.loads(line).get('publish_times', {}))
        self.procs = []
        return times

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --------------------------------------------------------------------------- cases

#: Longest wait for a loop's first cycle (discovery across processes takes ~0.4 s normally).
START_TIMEOUT_S = 5.0


def rate_of(spinner: Spinner, counter, warmup: float, duration: float,
            times: list[float] | None = None) -> dict[str, float]:
    """Cycles/s of a monotonic counter over ``duration``, from ``warmup`` s after its first
    count (wall seconds); with ``times`` (:func:`publish_times`), the loop period percentiles
    over the same window too."""
    if not spinner.spin_until(lambda: counter() > 0, START_TIMEOUT_S):
        raise RuntimeError(f'the loop did not start within {START_TIMEOUT_S} s')
    spinner.spin_for(warmup)
    c0, t0 = counter(), time.perf_counter()
    spinner.spin_for(duration)
    c1, t1 = counter(), time.perf_counter()
    rate = (c1 - c0) / (t1 - t0)
    result = {'rate': rate, 'cycle_s': 1.0 / rate if rate > 0 else float('inf'),
              'cycles': c1 - c0}
    if times is not None:
        result.update(period_stats(times, t0, t1))
    return result


def case_pingpong(kind: str, duration: float, processes: int) -> dict[str, Any]:
    context = Context()
    rclpy.init(context=context)
    with Children() as children:
        sim = BareSim(context)
        times = publish_times(sim)
        nodes: list[Node] = [sim]
        if processes >= 3:
            children.start(kind, ['bare-fk'])
        if processes >= 2:
            children.start(kind, ['bare-controller'])
        else:
            nodes.append(BareController(context))
        spinner = Spinner(kind, nodes, context)
        result = rate_of(spinner, lambda: sim.cycles, 0.5 if processes > 1 else 0.3, duration,
                         times)
        result['stale_answers'] = sim.stale_answers
        spinner.stop()
    rclpy.try_shutdown(context=context)
    return result


def case_lockstep_1proc(kind: str, duration: float,
                        controller: dict[str, Any] | None = None) -> dict[str, Any]:
    context = Context()
    rclpy.init(context=context)
    dyn = arm2r_node('dynamics', context, LOCKSTEP)
    ctrl = arm2r_node('controller', context, controller or {})
    period = dyn.config.period_ns
    times = publish_times(dyn)
    spinner = Spinner(kind, [dyn, ctrl], context)
    result = rate_of(spinner, lambda: dyn.sim_time_ns // period, 0.3, duration, times)
    spinner.stop()
    rclpy.try_shutdown(context=context)
    return result


class DiagnosticsProbe(Node):
    """Records (receive time, value) of one key of /diagnostics (any status carrying it), and
    of the keys in ``also`` in ``others[key]``."""

    def __init__(self, context: Context, key: str, also: tuple[str, ...] = ()) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        super().__init__('bench_diagnostics_probe', context=context)
        self.key = key
        self.samples: list[tuple[float, float]] = []
        self.others: dict[str, list[tuple[float, float]]] = {k: [] for k in also}
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg) -> None:
        now = time.perf_counter()
        for status in msg.status:
            for kv in status.values:
                if kv.key == self.key:
                    self.samples.append((now, float(kv.value)))
                elif kv.key in self.others:
                    self.others[kv.key].append((now, float(kv.value)))


def _rate_between(samples: list[tuple[float, float]], t0: float, t1: float) -> float | None:
    """Increase per second of a /diagnostics counter between its first and last sample in
    [t0, t1] (None with fewer than two)."""
    inside = [s for s in samples if t0 <= s[0] <= t1]
    if len(inside) < 2:
        return None
    (a, ca), (b, cb) = inside[0], inside[-1]
    return (cb - ca) / (b - a)


def case_lockstep_procs(kind: str, duration: float, names: list[str]) -> dict[str, Any]:
    """The arm2r nodes ``names`` each in its own child, DynamicsNode in lockstep; cycles/s
    from its /diagnostics publish_periods, loop period from its publish times (child side)."""
    context = Context()
    rclpy.init(context=context)
    also = ('joint_states_processed',) if 'kinematics' in names else ()
    probe = DiagnosticsProbe(context, 'publish_periods', also)
    spinner = Spinner(kind, [probe], context)
    with Children() as children:
        for name in names:
            children.start(kind, [name], {'dynamics': LOCKSTEP} if name == 'dynamics' else {},
                           timed=['dynamics'] if name == 'dynamics' else None)
        # Discovery, first cycles: wait for a report interval with more periods than the
        # lockstep timeout alone gives (20/s), i.e. the controller answering.
        def looping() -> bool:
            s = probe.samples
            return len(s) >= 2 and s[-1][1] - s[-2][1] > 100

        if not spinner.spin_until(looping, 2.0 + START_TIMEOUT_S):
            raise RuntimeError('the lockstep loop did not start (controller not answering)')
        start = len(probe.samples)

        # The reports come every 1 s of wall time; two of them ``duration`` apart often
        # arrive a few us less than that apart, which cost a whole extra report interval.
        def long_enough() -> bool:
            window = probe.samples[start:]
            return len(window) >= 2 and window[-1][0] - window[0][0] >= duration - 0.25
        spinner.spin_until(long_enough, duration + 2.5)
        window = probe.samples[start:]
        times = children.stop().get('dynamics', [])
    spinner.stop()
    rclpy.try_shutdown(context=context)
    if len(window) < 2:
        raise RuntimeError('fewer than two /diagnostics reports from the dynamics node')
    (t0, c0), (t1, c1) = window[0], window[-1]
    rate = (c1 - c0) / (t1 - t0)
    result = {'rate': rate, 'cycle_s': 1.0 / rate if rate > 0 else float('inf'),
              'cycles': c1 - c0, **period_stats(times, t0, t1)}
    for key in also:
        result['kinematics_rate' if key == 'joint_states_processed' else key] = \
            _rate_between(probe.others[key], t0, t1)
    return result


class JointStateProbe(Node):
    def __init__(self, context: Context) -> None:
        from sensor_msgs.msg import JointState

        super().__init__('bench_joint_state_probe', context=context)
        self.times: list[float] = []
        self.stamps: list[int] = []
        self.create_subscription(JointState, 'joint_states', self._on_state, RELIABLE10)

    def _on_state(self, msg) -> None:
        self.times.append(time.perf_counter())
        self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)


def case_realtime(kind: str, duration: float, bare: bool = False,
                  rearm: bool = False) -> dict[str, Any]:
    """A 1 kHz free-running sim and a controller answering each state, in one child process;
    ``bare``: BareTimerSim + BareController (the anchor), else DynamicsNode + TorqueController
    (joint mode, holding). Periods from the sim's publish times (child side, as the loop
    cases) and from this process's receive times (:class:`JointStateProbe`, what a
    subscriber sees); the controller's answer latency from its command publish times."""
    context = Context()
    rclpy.init(context=context)
    probe = JointStateProbe(context)
    spinner = Spinner(kind, [probe], context)
    sim, ctrl = ('bare-timer-rearm' if rearm else 'bare-timer', 'bare-controller') if bare \
        else ('dynamics', 'controller')
    with Children() as children:
        children.start(kind, [sim, ctrl], {} if bare else {'dynamics': REALTIME},
                       timed=[sim, f'{ctrl}:commands'])
        if not spinner.spin_until(lambda: len(probe.times) > 0, START_TIMEOUT_S):
            raise RuntimeError(f'no joint state within {START_TIMEOUT_S} s')
        spinner.spin_for(1.0)
        start = len(probe.times)
        spinner.spin_for(duration)
        times = probe.times[start:]
        stamps = probe.stamps[start:]
        published = children.stop()
    spinner.stop()
    rclpy.try_shutdown(context=context)
    if len(times) < 10:
        raise RuntimeError(f'only {len(times)} joint states received')
    periods = sorted(b - a for a, b in zip(times[:-1], times[1:], strict=True))
    wall = times[-1] - times[0]
    t0, t1 = times[0], times[-1]
    states = [t for t in published.get(sim, []) if t0 <= t <= t1]
    return {
        'rate': (len(times) - 1) / wall,
        'sim_rate': (stamps[-1] - stamps[0]) / 1e9 / wall,
        **period_stats(states, t0, t1),
        'recv_p50_s': timing.percentile(periods, 0.50),
        'recv_p99_s': timing.percentile(periods, 0.99),
        'recv_max_s': periods[-1],
        **answer_stats(states, published.get(f'{ctrl}:commands', [])),
        'messages': len(times),
    }


def answer_stats(states: list[float], commands: list[float]) -> dict[str, float]:
    """The controller's answers within the states' window: each command's publish time minus
    that of the latest state published before it (the state it answers: one command per state,
    in order), p50/p99 (s), and ``answered``, commands per state."""
    import bisect

    inside = [c for c in commands if states[0] <= c <= states[-1]]
    latencies = sorted(c - states[bisect.bisect_right(states, c) - 1] for c in inside)
    return {'answer_p50_s': timing.percentile(latencies, 0.50),
            'answer_p99_s': timing.percentile(latencies, 0.99),
            'answered': len(inside) / max(1, len(states) - 1)}


def case_callback_costs(kind: str, duration: float) -> dict[str, Any]:
    """CPU time of the two callbacks of the 1 kHz loop, in this process, nothing spinning:
    DynamicsNode's pace tick (free-running 1 kHz; its timer callback called once per ms, the
    calls that integrated one period kept: RK4 period + joint_states and /clock published)
    and TorqueControllerNode's joint-state callback (joint mode, holding: compute + command
    published). Best / median / p99 of ``duration`` s worth of calls each (``kind`` unused)."""
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context)
    dyn = arm2r_node('dynamics', context, REALTIME)
    ctrl = arm2r_node('controller', context, {})
    (tick,) = [t for t in dyn.timers if t.timer_period_ns == 1_000_000]
    (state_sub,) = [s for s in ctrl.subscriptions if s.topic_name.endswith('/joint_states')]
    cpu = time.thread_time
    ticks: list[float] = []
    end = time.perf_counter() + duration
    while time.perf_counter() < end:
        time.sleep(0.001)
        t_ns, c0 = dyn.sim_time_ns, cpu()
        tick.callback()
        if dyn.sim_time_ns - t_ns == 1_000_000:
            ticks.append(cpu() - c0)
    msg = JointState(name=list(JOINTS), position=[0.3, 0.9], velocity=[0.0, 0.0],
                     effort=[0.0, 0.0])
    answers: list[float] = []
    for k in range(1, int(duration * 1000) + 1):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        c0 = cpu()
        state_sub.callback(msg)
        answers.append(cpu() - c0)
    for node in (dyn, ctrl):
        node.destroy_node()
    rclpy.try_shutdown(context=context)

    def stats(xs: list[float]) -> dict[str, float]:
        xs = sorted(xs)
        return {'best_s': xs[0], 'p50_s': timing.percentile(xs, 0.5),
                'p99_s': timing.percentile(xs, 0.99), 'calls': len(xs)}
    return {'pace_tick': stats(ticks), 'controller_state': stats(answers)}


class IKClient(Node):
    """Sends request + joint state, waits for the answer, repeats from the answer callback."""

    def __init__(self, context: Context) -> None:
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        super().__init__('bench_ik_client', context=context)
        self.round_trips: list[float] = []
        self.running = False
        #: perf_counter at publication, by request stamp (ns)
        self._sent_at: dict[int, float] = {}
        self._t_ns = 0
        self._n = 0
        self._request = PoseStamped()
        self._request.header.frame_id = 'base_link'
        self._state = JointState()
        self._state.name = list(JOINTS)
        self._state.position = [0.3, 0.9]
        self._state.velocity = [0.0, 0.0]
        self._state.effort = [0.0, 0.0]
        self._req_pub = self.create_publisher(
            PoseStamped, 'kinematics/ik_request',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self._js_pub = self.create_publisher(JointState, 'joint_states', RELIABLE10)
        self.create_subscription(JointState, 'kinematics/ik_solution', self._on_answer,
                                 RELIABLE10)
        from rclpy.clock import Clock, ClockType
        self._retry = self.create_timer(0.5, self.send,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def ready(self) -> bool:
        return (self._req_pub.get_subscription_count() > 0
                and self._js_pub.get_subscription_count() > 0
                and self.count_publishers('kinematics/ik_solution') > 0)

    def send(self) -> None:
        if not self.running:
            return
        self._n += 1
        # Two reachable targets in turn, so each answer is a real move of the nearest branch.
        x, y = (1.0, 0.5) if self._n % 2 else (0.6, 1.1)
        self._request.pose.position.x = x
        self._request.pose.position.y = y
        self._t_ns += 1_000_000
        sec, nanosec = divmod(self._t_ns, 1_000_000_000)
        for stamp in (self._request.header.stamp, self._state.header.stamp):
            stamp.sec, stamp.nanosec = sec, nanosec
        self._sent_at[self._t_ns] = time.perf_counter()
        self._req_pub.publish(self._request)
        self._js_pub.publish(self._state)
        self._retry.reset()

    def _on_answer(self, msg) -> None:
        now = time.perf_counter()
        if not self.running:
            return
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        sent_at = self._sent_at.pop(stamp_ns, None)
        if sent_at is not None and len(msg.position) == 2:
            self.round_trips.append(now - sent_at)
        if stamp_ns == self._t_ns:  # the latest request's: the chain goes on
            self._sent_at.clear()
            self.send()


def case_ik(kind: str, duration: float, bare: bool) -> dict[str, Any]:
    context = Context()
    rclpy.init(context=context)
    client = IKClient(context)
    spinner = Spinner(kind, [client], context)
    with Children() as children:
        children.start(kind, ['bare-ik' if bare else 'kinematics'])
        spinner.spin_until(client.ready, 5.0)
        spinner.spin_for(0.3)
        client.running = True
        client.send()
        spinner.spin_for(0.3)
        start = len(client.round_trips)
        spinner.spin_for(duration)
        client.running = False
        rtts = sorted(client.round_trips[start:])
    spinner.stop()
    rclpy.try_shutdown(context=context)
    if len(rtts) < 10:
        raise RuntimeError(f'only {len(rtts)} IK answers received')
    return {'p50_s': timing.percentile(rtts, 0.5), 'p99_s': timing.percentile(rtts, 0.99),
            'round_trips': len(rtts)}


# --------------------------------------------------------------------------- bags (fallback)

#: After a publisher sees its subscriber, the subscriber may not see the publisher yet (its
#: acks, needed by wait_for_all_acked, come once both sides matched).
SETTLE_S = 0.5
FLOOD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


class Flood(Node):
    """Publishes ``n`` JointStates back to back once a subscriber matched (+0.5 s)."""

    def __init__(self, context: Context, n: int) -> None:
        from sensor_msgs.msg import JointState

        super().__init__('bench_flood', context=context)
        self._n = n
        self._js = JointState()
        self._js.name = list(JOINTS)
        self._js.position = [0.3, 0.9]
        self._js.velocity = [0.1, -0.2]
        self._js.effort = [1.0, 2.0]
        self._pub = self.create_publisher(JointState, 'joint_states', FLOOD_QOS)
        self._matched_at: float | None = None
        self._done = False
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        if self._done:
            return
        if self._pub.get_subscription_count() == 0:
            return
        now = time.perf_counter()
        if self._matched_at is None:
            self._matched_at = now
        if now - self._matched_at < 0.5:
            return
        self._done = True
        stamp = self._js.header.stamp
        for i in range(self._n):
            stamp.sec, stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
            self._pub.publish(self._js)


class RawCounter(Node):
    def __init__(self, context: Context) -> None:
        from sensor_msgs.msg import JointState

        super().__init__('bench_raw_counter', context=context)
        self.count = 0
        self.create_subscription(JointState, 'joint_states', self._on_raw, FLOOD_QOS, raw=True)

    def _on_raw(self, data: bytes) -> None:
        self.count += 1


def _receive_rate(spinner: Spinner, counter, n: int) -> dict[str, float]:
    """Spin until ``n`` messages (or 2 s without one); rate between first and last."""
    first = last = None
    seen = 0
    deadline = time.perf_counter() + 20.0
    spin_once = spinner.executor.spin_once
    while seen < n and time.perf_counter() < deadline:
        spin_once(timeout_sec=0.05)
        now = time.perf_counter()
        c = counter()
        if c > seen:
            seen = c
            last = now
            if first is None:
                first = now
        elif last is not None and now - last > 2.0:
            break
    if first is None or last is None or seen < 2:
        raise RuntimeError(f'only {seen} of {n} messages received')
    return {'rate': (seen - 1) / (last - first), 'received': seen, 'sent': n}


def case_bag_record(kind: str, n: int) -> dict[str, Any]:
    import tempfile

    from arm2r.bag.record import BagRecorder

    context = Context()
    rclpy.init(context=context)
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        # Best of 2 alternating rounds (shared machine: noise only ever slows).
        for i, label in enumerate(('bare', 'ours') * 2):
            if label == 'ours':
                node = BagRecorder(os.path.join(tmp, f'bench{i}.mcap'), ['/joint_states'],
                                   context=context, status_stream=open(os.devnull, 'w'))
                counter = lambda node=node: node.message_count  # noqa: E731
            else:
                node = RawCounter(context)
                counter = lambda node=node: node.count  # noqa: E731
            spinner = Spinner(kind, [node], context)
            with Children() as children:
                children.start(kind, [f'flood-{n}'])
                try:
                    got = _receive_rate(spinner, counter, n)
                except RuntimeError as err:
                    got = {'error': str(err)}
                if got.get('rate', -1.0) > out.get(label, {}).get('rate', -1.0):
                    out[label] = got
            if label == 'ours':
                node.close()
            spinner.stop()
    rclpy.try_shutdown(context=context)
    ours, bare = out['ours'], out['bare']
    if 'error' in ours:
        raise RuntimeError(f'recorder: {ours["error"]}')
    return {'rate': ours['rate'], 'anchor_rate': bare.get('rate'),
            'anchor_name': 'bare raw subscriber, same flood', 'detail': out,
            'note': (f'receive rate under a flood of {n} back-to-back publishes (reliable, '
                     f'depth 1000: the rest is overwritten), best of 2: recorded '
                     f'{ours["received"]} (bare subscriber got {bare.get("received", "?")})')}


def case_bag_play(kind: str, n: int) -> dict[str, Any]:
    import tempfile

    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from arm2r.bag import BagWriter
    from arm2r.bag.play import BagPlayer

    context = Context()
    rclpy.init(context=context)
    js = JointState()
    js.name = list(JOINTS)
    js.position = [0.3, 0.9]
    js.velocity = [0.1, -0.2]
    js.effort = [1.0, 2.0]
    data = serialize_message(js)
    seconds: dict[str, float] = {}
    played = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'bench.mcap')
        with BagWriter(path) as bag:
            bag.add_channel('/joint_states', 'sensor_msgs/msg/JointState')
            for i in range(n):
                bag.write('/joint_states', data, 1_000_000_000 + i * 1_000_000)
        # Each side with a fresh subscriber process, so no backlog carries over. The time is
        # from the first to the last publish: the wait for the last acks afterwards is set by
        # the DDS heartbeat period, not by the player (measured: 0 or ~1 s, at random).
        # Best of 3 alternating rounds: the machine is shared, noise only ever slows.
        for label in ('bare', 'ours') * 3:
            with Children() as children:
                children.start(kind, ['raw-counter'])
                if label == 'ours':
                    # Bag time compressed a billion-fold: no waits, as fast as it goes.
                    node = BagPlayer(path, context=context, rate=1e9,
                                     message_stream=open(os.devnull, 'w'))
                    (pub,) = node._play_publishers.values()
                    stamps = _time_publishes(pub)
                    node.wait_for_subscribers(5.0, lambda: False)
                    time.sleep(SETTLE_S)
                    played = node.play().published
                else:
                    node = Node('bench_bare_player', context=context)
                    pub = node.create_publisher(JointState, '/joint_states', 10)
                    stamps = _time_publishes(pub)
                    deadline = time.perf_counter() + 5.0
                    while pub.get_subscription_count() == 0 and time.perf_counter() < deadline:
                        time.sleep(0.01)
                    time.sleep(SETTLE_S)
                    for _ in range(n):
                        pub.publish(data)
                seconds[label] = min(seconds.get(label, math.inf), stamps[-1] - stamps[0])
                node.destroy_node()
    rclpy.try_shutdown(context=context)
    return {'rate': (played - 1) / seconds['ours'], 'anchor_rate': (n - 1) / seconds['bare'],
            'anchor_name': 'bare publish(bytes) loop',
            'note': f'{played} messages played in {seconds["ours"]:.3f} s (rate 1e9: no '
                    'waits), first to last publish, best of 3'}


def _time_publishes(publisher) -> list[float]:
    """Wrap ``publisher.publish`` to record [first, last] call times (perf_counter)."""
    stamps: list[float] = []
    publish = publisher.publish
    clock = time.perf_counter

    def timed(msg) -> None:
        publish(msg)
        now = clock()
        if stamps:
            stamps[1:] = [now]
        else:
            stamps.append(now)
    publisher.publish = timed
    return stamps


CASES = {
    'pingpong-1proc': lambda k, d: case_pingpong(k, d, processes=1),
    'pingpong-2proc': lambda k, d: case_pingpong(k, d, processes=2),
    'pingpong-3proc': lambda k, d: case_pingpong(k, d, processes=3),
    'lockstep-1proc': case_lockstep_1proc,
    # Diagnostic variant: the controller without use_sim_time (the same cost since StampClock).
    'lockstep-1proc-wallclock': lambda k, d: case_lockstep_1proc(k, d, {'use_sim_time': False}),
    'lockstep-2proc': lambda k, d: case_lockstep_procs(k, d, ['dynamics', 'controller']),
    # Kinematics first, so it has matched joint_states before the loop starts.
    'lockstep-3proc': lambda k, d: case_lockstep_procs(
        k, d, ['kinematics', 'dynamics', 'controller']),
    'realtime-1khz': case_realtime,
    'realtime-bare': lambda k, d: case_realtime(k, d, bare=True),
    # Diagnostic variant: the bare timer re-armed per tick (period set + reset) for its next slot.
    'realtime-bare-rearm': lambda k, d: case_realtime(k, d, bare=True, rearm=True),
    'callback-costs': case_callback_costs,
    'ik-roundtrip': lambda k, d: case_ik(k, d, bare=False),
    'ik-bare': lambda k, d: case_ik(k, d, bare=True),
    'bag-record': lambda k, d: case_bag_record(k, int(d)),
    'bag-play': lambda k, d: case_bag_play(k, int(d)),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description='one ROS benchmark case (see module docstring)')
    parser.add_argument('case', choices=[*CASES, 'serve'])
    parser.add_argument('--executor', choices=('single', 'events'), default='single')
    parser.add_argument('--duration', type=float, default=3.0,
                        help='seconds measured (bag cases: number of messages)')
    parser.add_argument('--nodes', default='', help='serve: comma-separated node names')
    parser.add_argument('--overrides', default='{}', help='serve: JSON {node: {param: value}}')
    parser.add_argument('--timed', default='',
                        help='serve: comma-separated nodes whose joint_states publish times '
                             'are printed on exit')
    args = parser.parse_args(argv)
    if args.case == 'serve':
        return serve(args.executor, args.nodes.split(','), json.loads(args.overrides),
                     [n for n in args.timed.split(',') if n])
    try:
        result = CASES[args.case](args.executor, args.duration)
    except Exception as err:  # noqa: BLE001 - the harness reports it as a row
        result = {'error': f'{type(err).__name__}: {err}'}
    print(json.dumps(result), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
