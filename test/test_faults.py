"""Faults across processes: the simulator and the controller as separate executables, killed,
restarted, paused and resumed while this process watches over DDS.

The executables run as ``python -m arm2r.<node> --ros-args ...`` in a namespace of their own and
inherit this session's ROS_DOMAIN_ID (test/conftest.py). Everything asserted is about SIM time or
about what the nodes say (their log, /diagnostics); no wall-clock performance is asserted. The
simulator runs free (real time), as it would on a robot, so a dead controller is really dead:

* the controller killed mid-motion: the simulator's watchdog holds the last command for
  ``command_timeout`` (sim time) then applies zero torque (the ``effort`` field of joint_states),
  says so once, and a restarted controller takes over and stops the arm;
* the simulator killed: the controller stops commanding (it only commands on fresh joint states),
  says so once in its log and /diagnostics goes WARN with stale_joint_states; when a new
  simulator starts (its time starts again at zero) the controller holds the pose it finds;
* the simulator paused and resumed repeatedly while targets keep arriving: no joint state while
  paused, sim time continues with no gap and no jump (stamps step by exactly one publish period),
  the watchdog does not fire (sim time stood still), the controller reports each stale episode
  once, and the arm ends at the last target.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import call_service, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from arm2r.simulator import MAX_CATCH_UP_WALL_S

REPO = Path(__file__).resolve().parents[1]
S = 1_000_000_000
PERIOD_NS = 10_000_000          # default publish_rate 100 Hz
COMMAND_TIMEOUT_NS = S // 2     # default command_timeout 0.5 s
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Wall seconds for executables to start and match (generous: a loaded 2-core CI machine).
STARTUP_S = 60.0
_namespaces = itertools.count()


class Process:
    """One arm2r executable in a child process, its output (stdout + stderr) in a file."""

    def __init__(self, module: str, namespace: str, log_dir: Path, *params: str) -> None:
        self.module = module
        self.log = log_dir / f'{module.rsplit(".", 1)[-1]}-{time.monotonic_ns()}.log'
        args = [sys.executable, '-m', module, '--ros-args', '-r', f'__ns:={namespace}']
        for p in params:
            args += ['-p', p]
        self._file = open(self.log, 'w')  # noqa: SIM115 - closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
        self.popen = subprocess.Popen(args, cwd=REPO, stdout=self._file,
                                      stderr=subprocess.STDOUT, env=env)

    def output(self) -> str:
        return self.log.read_text(errors='replace')

    def kill(self) -> None:
        """SIGKILL: no clean shutdown, as a crash or an OOM kill."""
        self.popen.kill()
        self.popen.wait(timeout=10)

    def stop(self) -> int:
        """SIGINT and wait: the normal end (exit code)."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        self._file.close()
        return self.popen.returncode


class Observer(Node):
    """The test's eyes and hands: joint states, commands, diagnostics, targets, pause."""

    def __init__(self, context, ns: str) -> None:
        super().__init__(f'fault_observer_{next(_namespaces)}', context=context)
        self.ns = ns
        # (stamp ns, position, velocity, effort, wall receive time)
        self.states: list[tuple[int, tuple, tuple, tuple, float]] = []
        self.commands: list[tuple[float, ...]] = []
        self.diagnostics: list[DiagnosticStatus] = []
        self.create_subscription(JointState, f'{ns}/joint_states', self._on_state, RELIABLE)
        self.create_subscription(Float64MultiArray, f'{ns}/effort_controller/commands',
                                 lambda m: self.commands.append(tuple(m.data)), RELIABLE)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        self.target_pub = self.create_publisher(
            JointState, f'{ns}/torque_controller/target_joints', RELIABLE)
        self.pause_client = self.create_client(SetBool, f'{ns}/dynamics/pause')

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * S + msg.header.stamp.nanosec
        self.states.append((stamp, tuple(msg.position), tuple(msg.velocity), tuple(msg.effort),
                            time.monotonic()))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [s for s in msg.status if s.name.startswith(self.ns + '/')]

    def target(self, q1: float, q2: float) -> None:
        self.target_pub.publish(JointState(name=['joint1', 'joint2'], position=[q1, q2]))

    def last_diagnostic(self, node: str) -> dict[str, str] | None:
        for status in reversed(self.diagnostics):
            if status.name == f'{self.ns}/{node}':
                values = {kv.key: kv.value for kv in status.values}
                values['__level__'] = level(status.level)
                return values
        return None


def level(value) -> int:
    """A DiagnosticStatus level (a byte field: bytes in rclpy) as an int."""
    return value[0] if isinstance(value, bytes) else int(value)


def wait(executor, predicate, timeout: float, what) -> None:
    """Spin until ``predicate()``; ``what`` names the event (or is a callable giving the name
    and what was seen instead, called only on a timeout)."""
    if not spin_until(executor, predicate, timeout):
        raise AssertionError(f'timed out waiting for {what() if callable(what) else what}')


def pause(executor, observer: Observer, paused: bool) -> None:
    result = call_service(executor, observer.pause_client, SetBool.Request(data=paused), 25.0)
    assert result is not None and result.success, 'the pause response'


def quiet(executor, observer: Observer, for_s: float = 0.3, timeout: float = 10.0) -> None:
    """Spin until no joint state has arrived for ``for_s`` wall seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        count = len(observer.states)
        spin_until(executor, lambda c=count: len(observer.states) != c, for_s)
        if len(observer.states) == count:
            return
    raise AssertionError(f'joint states still arriving after {timeout} s')


def resting(states, n: int = 30) -> bool:
    """The last ``n`` joint states all have |qd| < 0.02 rad/s."""
    return len(states) >= n and all(max(abs(v) for v in s[2]) < 0.02 for s in states[-n:])


def all_finite(state) -> bool:
    return all(math.isfinite(v) for part in state[1:4] for v in part)


@pytest.fixture
def processes(tmp_path):
    started: list[Process] = []

    def start(module: str, ns: str, *params: str) -> Process:
        process = Process(module, ns, tmp_path, *params)
        started.append(process)
        return process

    yield start
    for process in started:
        process.stop()


def start_sim(processes, ns: str, *params: str) -> Process:
    return processes('arm2r.ros.dynamics_node', ns, *params)


def start_controller(processes, ns: str) -> Process:
    return processes('arm2r.ros.torque_controller_node', ns, 'use_sim_time:=true')


# --------------------------------------------------------------------------- controller dies

def test_killed_controller_zeroes_torque_after_command_timeout_and_a_new_one_resumes(
        executor, ros_context, processes):
    ns = f'/faults_ctl_{os.getpid()}_{next(_namespaces)}'
    observer = Observer(ros_context, ns)
    executor.add_node(observer)
    sim = start_sim(processes, ns)
    controller = start_controller(processes, ns)
    wait(executor, lambda: len(observer.states) > 20 and observer.states[-1][3] != (0.0, 0.0),
         STARTUP_S, 'the controller commanding (non-zero effort)')
    wait(executor, lambda: observer.target_pub.get_subscription_count() >= 1, 10.0,
         'the controller subscribing its target')
    wait(executor, lambda: resting(observer.states), 30.0, 'the arm held at rest first')
    # (The simulator started first: its watchdog may have fired before the controller came up;
    # only what is logged from here on counts.)
    sim_mark = len(sim.output())
    observer.target(1.6, -1.2)
    wait(executor, lambda: max(abs(v) for v in observer.states[-1][2]) > 0.3, 15.0,
         'the arm moving to the target')

    controller.kill()
    kill_ns = observer.states[-1][0]
    wait(executor, lambda: any(s[3] == (0.0, 0.0) and s[0] > kill_ns for s in observer.states),
         10.0, 'zero torque after the controller died')
    zero_ns = next(s[0] for s in observer.states if s[3] == (0.0, 0.0) and s[0] > kill_ns)
    # The applied effort changes every period while the controller answers a moving arm; the
    # last command is then held until the watchdog releases it. The held run starts at the first
    # state integrated with the last command and must last exactly command_timeout of sim time
    # (the watchdog runs on sim time, the command's receive time is a state stamp): this does
    # not depend on how far behind this observer or the controller ran on a loaded machine.
    before_zero = [s for s in observer.states if s[0] < zero_ns]
    last = before_zero[-1][3]
    run = 0
    while run < len(before_zero) and before_zero[-1 - run][3] == last:
        run += 1
    first_held_ns = before_zero[-run][0]
    assert last != (0.0, 0.0)
    assert zero_ns - first_held_ns == COMMAND_TIMEOUT_NS, (
        f'last command held for {(zero_ns - first_held_ns) / S} s of sim time, '
        f'command_timeout {COMMAND_TIMEOUT_NS / S} s')
    # ... and that last command was one the controller sent until it was killed.
    assert first_held_ns >= kill_ns - 25 * PERIOD_NS, (kill_ns - first_held_ns) / S
    held = {last}
    print(f'controller killed at sim {kill_ns / S:.2f} s, moving at '
          f'{max(abs(v) for v in observer.states[-1][2]):.2f} rad/s; last command {held} held, '
          f'zero torque from sim {zero_ns / S:.2f} s ({(zero_ns - kill_ns) / S:.2f} s later)')
    spin_until(executor, lambda: False, 0.5)
    after = [s for s in observer.states if s[0] >= zero_ns]
    assert after and all(s[3] == (0.0, 0.0) for s in after)
    wait(executor, lambda: 'applying zero torque' in sim.output()[sim_mark:], 5.0,
         'the watchdog warning')
    assert sim.output()[sim_mark:].count('applying zero torque') == 1  # once per episode

    restarted = start_controller(processes, ns)
    wait(executor, lambda: observer.states[-1][3] != (0.0, 0.0), STARTUP_S,
         'the restarted controller commanding')
    resume_ns = next(s[0] for s in observer.states if s[0] > zero_ns and s[3] != (0.0, 0.0))

    def at_rest() -> bool:
        recent = [s for s in observer.states if s[0] > resume_ns + S][-50:]
        return len(recent) == 50 and all(max(abs(v) for v in s[2]) < 0.02 for s in recent)

    wait(executor, at_rest, 30.0, 'the restarted controller stopping the arm')
    print(f'restarted controller: first command at sim {resume_ns / S:.2f} s; at rest by sim '
          f'{observer.states[-1][0] / S:.2f} s')
    wait(executor, lambda: 'commands resumed' in sim.output()[sim_mark:], 5.0,
         'the watchdog info')
    assert all(all_finite(s) for s in observer.states)
    stamps = [s[0] for s in observer.states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    for process in (restarted, sim):
        code = process.stop()
        assert code == 0, f'exit code {code} on SIGINT; its output:\n' + process.output()[-3000:]
    for p in (sim, restarted):
        assert 'Traceback' not in p.output(), p.output()[-3000:]


# --------------------------------------------------------------------------- simulator dies

def test_killed_simulator_stops_the_controller_which_says_so_and_recovers(
        executor, ros_context, processes):
    ns = f'/faults_sim_{os.getpid()}_{next(_namespaces)}'
    observer = Observer(ros_context, ns)
    executor.add_node(observer)
    sim = start_sim(processes, ns)
    controller = start_controller(processes, ns)
    # Long enough that the next simulator, whose clock starts again at 0, is seen before it
    # passes this one's last stamp (the controller detects the restart by time going back).
    wait(executor, lambda: len(observer.commands) > 50 and observer.states
         and observer.states[-1][0] > 3 * S, STARTUP_S, 'commands for 3 s of sim time')
    mark = len(controller.output())  # (a start-up "no joint state yet" may be before this)
    sim.kill()
    killed_at = time.monotonic()
    count = len(observer.commands)
    # No fresh joint state, no command: after the in-flight ones, the count stops.
    spin_until(executor, lambda: False, 0.3)
    count = len(observer.commands)
    assert count >= 50

    def says_stale() -> bool:
        d = observer.last_diagnostic('torque_controller')
        return d is not None and d.get('stale_joint_states') == 'True' \
            and d['__level__'] == level(DiagnosticStatus.WARN)

    wait(executor, says_stale, 10.0, 'the controller reporting stale joint states')
    wait(executor, lambda: 'not commanding until joint states resume'
         in controller.output()[mark:], 5.0, 'the stale warning in the controller log')
    assert len(observer.commands) == count, 'commands without joint states'
    assert time.monotonic() - killed_at > 0.5  # (it waited for state_timeout, not sooner)
    assert controller.output()[mark:].count('not commanding until joint states resume') == 1
    print(f'simulator killed after {count} commands; WARN stale reported, no command since')

    new_sim = start_sim(processes, ns)  # its sim time starts again at zero
    wait(executor, lambda: len(observer.commands) > count + 50, STARTUP_S, 'commands again')
    wait(executor, lambda: 'joint states resumed' in controller.output()[mark:], 5.0,
         'the resume info in the controller log')
    wait(executor, lambda: (observer.last_diagnostic('torque_controller') or {}).get(
        'stale_joint_states') == 'False', 10.0, 'diagnostics back to fresh')
    d = observer.last_diagnostic('torque_controller')
    assert int(d['time_jumps_back']) == 1  # the new simulator's clock restarted at zero

    # The new simulator is held where it starts (the controller holds the pose it finds).
    def held() -> bool:
        recent = observer.states[-30:]
        return len(observer.states) > 200 and all(
            max(abs(v) for v in s[2]) < 0.02 for s in recent)

    wait(executor, held, 20.0, 'the arm held by the controller')
    assert all(all(math.isfinite(v) for v in c) for c in observer.commands)
    for process in (controller, new_sim):
        code = process.stop()
        assert code == 0, f'exit code {code} on SIGINT; its output:\n' + process.output()[-3000:]
    for p in (controller, new_sim):
        assert 'Traceback' not in p.output(), p.output()[-3000:]


# --------------------------------------------------------------------------- a replay next to it

REPLAY_QD = (9.0, -9.0)  # marks the replayed states among the ones the observer hears


def end_effector(q, l1: float = 1.0, l2: float = 0.8) -> tuple[float, float]:
    """The default arm's end effector (relative angles): l1 (cos, sin) th1 + l2 (cos, sin) th2."""
    th1, th2 = q[0], q[0] + q[1]
    return (l1 * math.cos(th1) + l2 * math.cos(th2), l1 * math.sin(th1) + l2 * math.sin(th2))


@pytest.mark.parametrize('kind', ['single', 'events'])
def test_a_replay_next_to_the_live_nodes_cannot_move_the_arm(executor, ros_context, processes,
                                                             monkeypatch, kind):
    """A second joint_states publisher with old stamps (a bag played next to the live nodes),
    from outside the controller's process: the controller keeps commanding the live arm, which
    stays within 1 mm of the pose it holds; its /diagnostics is ERROR naming both publishers."""
    monkeypatch.setenv('ARM2R_EXECUTOR', kind)
    ns = f'/faults_replay_{os.getpid()}_{next(_namespaces)}'
    observer = Observer(ros_context, ns)
    executor.add_node(observer)
    start_sim(processes, ns)
    controller = start_controller(processes, ns)
    wait(executor, lambda: resting(observer.states, 50), STARTUP_S, 'the arm held at rest')
    held = observer.states[-1][1]
    replayer = Node(f'replayer_{next(_namespaces)}', namespace=ns, context=ros_context)
    executor.add_node(replayer)
    replay = replayer.create_publisher(JointState, f'{ns}/joint_states', RELIABLE)
    mark = len(observer.states)
    for k in range(1, 201):  # 2 s of a recorded fall at 100 Hz, stamped from 10 ms on
        msg = JointState(name=['joint1', 'joint2'], position=[-1.0 - 0.005 * k, 0.2],
                         velocity=list(REPLAY_QD))
        msg.header.stamp.nanosec = k * 10_000_000 % S
        msg.header.stamp.sec = k * 10_000_000 // S
        replay.publish(msg)
        spin_until(executor, lambda: False, 0.01)

    def error_names_both() -> bool:
        d = observer.last_diagnostic('torque_controller')
        return d is not None and d['__level__'] == level(DiagnosticStatus.ERROR) \
            and f'2 publishers on {ns}/joint_states' in d.get('graph', '') \
            and f'{ns}/dynamics' in d['graph'] and replayer.get_name() in d['graph']

    wait(executor, error_names_both, 5.0, 'the controller ERROR naming both publishers')
    d = observer.last_diagnostic('torque_controller')
    told = [line for line in controller.output().splitlines()
            if 'went back' in line or 'joint state for' in line or 'resumed' in line]
    assert int(d['foreign_joint_states']) > 0 and int(d['time_jumps_back']) == 0, \
        f"foreign {d['foreign_joint_states']}, time jumps back {d['time_jumps_back']}: {told}"
    live = [s[1] for s in observer.states[mark:] if s[2] != REPLAY_QD]
    assert len(live) > 100
    far = max(math.dist(end_effector(q), end_effector(held)) for q in live)
    assert far < 1e-3, f'the live arm moved {far:.4f} m; the controller said {told}'


# --------------------------------------------------------------------------- pause / resume

def test_pause_and_resume_under_load_keeps_time_continuous(executor, ros_context, processes):
    ns = f'/faults_pause_{os.getpid()}_{next(_namespaces)}'
    observer = Observer(ros_context, ns)
    executor.add_node(observer)
    # The free-running simulator keeps real time while the controller answers: with the default
    # 0.5 s command_timeout, a controller process starved for half a second by a loaded machine
    # (seen once in a test loop next to a benchmark) rightly trips the watchdog. This test is
    # about the pause; 5 s still catches a controller that does not come back after one.
    sim = start_sim(processes, ns, 'command_timeout:=5.0')
    controller = start_controller(processes, ns)
    wait(executor, lambda: len(observer.states) > 20 and observer.states[-1][3] != (0.0, 0.0)
         and observer.target_pub.get_subscription_count() >= 1, STARTUP_S, 'the loop running')
    start = len(observer.states)
    sim_mark, controller_mark = len(sim.output()), len(controller.output())
    targets = [(0.9, -0.6), (-0.4, 1.3), (1.2, 0.4), (0.2, -1.5)]
    pauses = 4
    paused_stamps = []

    def stale_lines() -> list[str]:
        return [line for line in controller.output()[controller_mark:].splitlines()
                if 'not commanding until joint states resume' in line]

    for k in range(pauses):
        observer.target(*targets[k % len(targets)])
        spin_until(executor, lambda: False, 0.3)  # moving
        pause(executor, observer, True)
        quiet(executor, observer)  # the states already in flight, however far behind this is
        frozen = len(observer.states)
        # A loaded machine can starve the loop past state_timeout outside a pause too (one
        # more warning then, as the contract says): count this pause's warning from here.
        stale_before = len(stale_lines())
        paused_stamps.append(observer.states[-1][0])
        # Load while paused: a burst of 500 targets, the last one wins at the next state.
        for j in range(500):
            observer.target(*targets[(k + 1 + j) % len(targets)])
        # Paused until the controller has noticed (its 0.5 s state_timeout; under load its
        # check can come later than that, so wait for the warning, not a fixed time).
        wait(executor, lambda n=stale_before: len(stale_lines()) > n, 15.0,
             lambda n=k: f'the controller warning of stale joint states in pause {n + 1}; '
             f'its stale warnings so far: {stale_lines()}')
        assert len(observer.states) == frozen, 'joint states while paused'
        pause(executor, observer, False)
        wait(executor, lambda f=frozen: len(observer.states) > f + 5, 10.0, 'states again')
        # The first period after the resume (its slot, or a later one if that tick ran late:
        # the catch-up rule, at most MAX_CATCH_UP_WALL_S of sim time), not ~1 s of pause.
        jump = observer.states[frozen][0] - paused_stamps[-1]
        assert jump % PERIOD_NS == 0 and 0 < jump <= S * MAX_CATCH_UP_WALL_S + PERIOD_NS, \
            f'sim time jumped {jump / S} s over the pause'
    final = targets[(pauses + 499) % len(targets)]  # the last of the last burst

    def arrived() -> bool:
        q = observer.states[-1][1]
        return math.dist(q, final) < 0.01 and max(abs(v) for v in observer.states[-1][2]) < 0.02

    wait(executor, arrived, 30.0, f'the arm at the last target {final}')
    stamps = [s[0] for s in observer.states]
    steps = {b - a for a, b in zip(stamps[:-1], stamps[1:], strict=True)}
    # On the publish grid; a step of several periods is a tick that ran late under the load
    # (its missed slots are not published: the catch-up rule), never more than the bound.
    assert all(step % PERIOD_NS == 0 and 0 < step <= S * MAX_CATCH_UP_WALL_S + PERIOD_NS
               for step in steps), f'sim time steps {sorted(steps)[-5:]} (off the grid or a jump)'
    zero = [s[0] / S for s in observer.states[start:] if s[3] == (0.0, 0.0)]
    assert not zero, f'the watchdog fired: zero torque at sim {zero[:5]} s'
    assert 'applying zero torque' not in sim.output()[sim_mark:]
    print(f'{pauses} pauses of ~0.9 s with 500 targets each: {len(observer.states)} states, '
          f'stamps on the {PERIOD_NS / 1e6:.0f} ms grid throughout, arm at {final}')
    # Each pause warned (above); every stale episode, in a pause or not, ends (its 'resumed'
    # line is logged at the controller's next state: wait for it).
    def resumed() -> int:
        return controller.output()[controller_mark:].count('joint states resumed')

    assert len(stale_lines()) >= pauses
    wait(executor, lambda: resumed() == len(stale_lines()), 10.0,
         lambda: f'one resume per stale warning: {stale_lines()}, resumed {resumed()} times')
    assert all(all_finite(s) for s in observer.states)
    for process in (controller, sim):
        code = process.stop()
        assert code == 0, f'exit code {code} on SIGINT; its output:\n' + process.output()[-3000:]
    for p in (controller, sim):
        assert 'Traceback' not in p.output(), p.output()[-3000:]


# --------------------------------------------------------------------------- a late answer

def _late_answer_loop(executor, ros_context, late: tuple[int, ...], tagged: bool):
    """A lockstep simulator (no gravity) and a stand-in controller that answers state k with the
    torque (k mN m, 0), except the states in ``late``: those are answered only when the state
    after the last of them arrives (the simulator went on without them, after its timeout).
    ``tagged``: each answer names its state (ros_common.ANSWER_LABEL), as TorqueControllerNode's
    do. Returns the simulator, the received {k: effort} and the {k: answer} sent, once the loop
    ran 80 states past the hiccups."""
    from rclpy.parameter import Parameter
    from std_msgs.msg import MultiArrayDimension

    from arm2r.ros.dynamics_node import DynamicsNode
    from arm2r.ros.common import answer_label

    ns = f'/faults_late_{os.getpid()}_{next(_namespaces)}'
    # Nothing advances before the loop is closed (a timeout no start-up reaches); the loop
    # starts with the state ~/reset publishes.
    dynamics = DynamicsNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=60.0),
        Parameter('gravity', value=[0.0, 0.0])])
    peer = Node(f'late_controller_{next(_namespaces)}', context=ros_context)
    effort: dict[int, tuple] = {}
    answered: dict[int, float] = {}
    started = []
    pub = peer.create_publisher(Float64MultiArray, f'{ns}/effort_controller/commands', RELIABLE)

    def answer(k: int) -> None:
        answered[k] = k * 1e-3
        msg = Float64MultiArray(data=[k * 1e-3, 0.0])
        if tagged:
            msg.layout.dim = [MultiArrayDimension(label=answer_label(k * PERIOD_NS), size=2,
                                                  stride=2)]
        pub.publish(msg)

    def on_state(msg: JointState) -> None:
        k = (msg.header.stamp.sec * S + msg.header.stamp.nanosec) // PERIOD_NS
        if not started:
            return  # the start-up state: superseded by the reset's
        effort[k] = tuple(msg.effort)
        if k in late:
            return
        if k == late[-1] + 1:
            for j in late:
                answer(j)
        answer(k)

    peer.create_subscription(JointState, f'{ns}/joint_states', on_state, RELIABLE)
    executor.add_node(peer)
    executor.add_node(dynamics)
    wait(executor, lambda: pub.get_subscription_count() >= 1, 10.0, 'matching')
    reset = peer.create_client(Trigger, f'{ns}/dynamics/reset')
    wait(executor, reset.service_is_ready, 10.0, 'the reset service')
    started.append(True)
    future = reset.call_async(Trigger.Request())  # publishes a state: the loop starts
    wait(executor, future.done, 10.0, 'the reset')
    # 0.2 s, not the default 0.05 s: the intended hiccups need any timeout, and a loaded machine
    # rarely delays an answer that long (an unintended late answer is one more hiccup).
    assert dynamics.set_parameters([Parameter('lockstep_timeout', value=0.2)])[0].successful
    wait(executor, lambda: len(effort) > late[-1] + 80, 30.0, 'the loop running past the hiccups')
    assert all(k in answered for k in late) and late[-1] + 1 in effort
    return dynamics, effort, answered


def _misaligned_after(effort, answered, first: int) -> tuple[list[int], list[int]]:
    """The states from ``first`` on, and those among them not integrated with the answer to the
    state before them."""
    after = [k for k in range(first, first + 77) if k in effort and k - 1 in answered]
    return after, [k for k in after if effort[k][0] != answered[k - 1]]


def test_a_late_answer_in_lockstep_does_not_shift_the_loop_by_a_period(executor, ros_context):
    """Lockstep advances on "the command that answers the last joint state" (NODES.md). When an
    answer is late (a GC pause, a busy CPU: longer than lockstep_timeout), the simulator
    advances without it; the late answer must not then advance it once more, or every later
    command is applied one period late, for ever (BUG-4: after two such hiccups the default
    controller oscillates at full torque). Here an untagged stand-in controller (the guess after
    a timeout) is late once; from then on the effort applied over the period after state k must
    still be the answer to state k."""
    late_k = 30
    _dynamics, effort, answered = _late_answer_loop(executor, ros_context, (late_k,), False)
    after, shifted = _misaligned_after(effort, answered, late_k + 3)
    # A hiccup may misalign a state or two (this machine may add some of its own: each one
    # self-corrects); a shift that stays misaligns every state from then on.
    longest, run = 0, 0
    for k in after:
        run = run + 1 if k in shifted else 0
        longest = max(longest, run)
    assert len(after) >= 70 and longest <= 2, (
        f'after the late answer, {len(shifted)} of {len(after)} states do not carry the answer '
        f'to the state before them (first at k = {shifted[0]}: effort {effort[shifted[0]][0]:.3f},'
        f' the answer to k-1 was {answered[shifted[0] - 1]:.3f}, to k-2 '
        f'{answered.get(shifted[0] - 2, float("nan")):.3f}; longest run {longest})')


def test_tagged_answers_late_twice_in_a_row_do_not_shift_the_loop(executor, ros_context):
    """The same, with answers tagged with the stamp of the state they answer (what
    TorqueControllerNode does) and late twice in a row (a loaded machine), which the untagged
    guess cannot tell from a lost answer. The late answers are held but advance nothing: every
    later period is integrated with the answer to its own first state, and the simulator counts
    the late answers."""
    late = (30, 31)
    dynamics, effort, answered = _late_answer_loop(executor, ros_context, late, True)
    after, shifted = _misaligned_after(effort, answered, late[-1] + 2)
    # (An unintended timeout on a loaded machine misaligns one state, then the tag realigns.)
    isolated = all(k - 1 not in shifted for k in shifted)
    assert len(after) >= 70 and isolated and len(shifted) <= 3, (
        f'{len(shifted)} of {len(after)} states after the late answers do not carry the answer '
        f'to the state before them: {shifted[:10]}')
    sim = dynamics.simulator
    assert sim.lockstep_timeouts >= 2 and sim.late_answers >= len(late)


# --------------------------------------------------------------------------- damaged bags

@pytest.mark.parametrize('damage', ['truncated', 'bit_flipped'])
def test_play_of_a_damaged_bag_publishes_the_readable_messages_and_says_so(
        executor, ros_context, tmp_path, damage):
    """``bag play`` on a bag cut short (a crash, a full disk) or with one flipped bit: every
    readable message is published, byte for byte and in order (after a cut: the prefix; after a
    flipped bit: all but the damaged chunk), one clear line says what was wrong, no traceback,
    exit code 1. (The bag helper's tests cover
    record under SIGINT/SIGKILL and ``info`` on damaged files; this is ``play``.)"""
    from rclpy.serialization import serialize_message

    from arm2r.bag import BagWriter

    topic = f'/faults_bag_{os.getpid()}_{next(_namespaces)}/joint_states'
    n = 300
    written = []
    path = tmp_path / 'whole.mcap'
    with BagWriter(path, chunk_size=4000) as bag:
        bag.add_channel(topic, 'sensor_msgs/msg/JointState')
        for i in range(n):
            msg = JointState(name=['joint1', 'joint2'], position=[0.01 * i, -0.02 * i])
            msg.header.stamp.nanosec = i
            data = bytes(serialize_message(msg))
            written.append(data)
            bag.write(topic, data, 1_000_000_000 + i * 2_000_000)
    whole = path.read_bytes()
    damaged = tmp_path / f'{damage}.mcap'
    if damage == 'truncated':
        damaged.write_bytes(whole[:len(whole) * 6 // 10])
    else:
        flipped = bytearray(whole)
        flipped[len(whole) // 2] ^= 0x10
        damaged.write_bytes(bytes(flipped))

    node = Node(f'damaged_bag_listener_{next(_namespaces)}', context=ros_context)
    received: list[bytes] = []
    node.create_subscription(JointState, topic, lambda data: received.append(bytes(data)),
                             RELIABLE, raw=True)
    executor.add_node(node)
    process = subprocess.Popen(
        [sys.executable, '-m', 'arm2r.bag.cli', 'play', str(damaged), '--delay', '10'],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait(executor, lambda: process.poll() is not None, 60.0, 'bag play to finish')
        spin_until(executor, lambda: False, 0.3)  # the tail in flight
        out, err = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 1, err
    assert 'Traceback' not in err, err
    assert 0 < len(received) < n, f'{len(received)} of {n} played'
    # Byte for byte, in order, each message at most once: a subsequence of what was written.
    index = {data: i for i, data in enumerate(written)}
    positions = [index.get(data) for data in received]
    assert None not in positions, 'a played message is not one that was written'
    assert positions == sorted(set(positions)), 'out of order or repeated'
    if damage == 'truncated':
        assert positions == list(range(len(received))), 'not the prefix before the cut'
    missing = sorted(set(range(n)) - set(positions))
    # What is lost is one damaged run (a chunk), not scattered messages.
    assert missing == list(range(missing[0], missing[-1] + 1)), missing
    problem = [line for line in err.splitlines() if 'error' in line or 'warning' in line]
    assert problem and any(('truncated' in line) or ('corrupt' in line) for line in problem), err
    print(f'{damage}: played {len(received)} of {n} messages (lost {missing[0]}..{missing[-1]});'
          f' says: {problem[-1]}')


def test_a_lost_answer_in_lockstep_costs_one_timeout_not_every_cycle(executor, ros_context):
    """The other side of the late answer: an answer that never comes (the state was dropped, the
    controller rejected it or could not compute a finite command). The simulator advances after
    lockstep_timeout, and the answer to the NEXT state must advance it at once as usual; if that
    answer is mistaken for the missing late one and held back, every later cycle waits for the
    timeout and the closed loop crawls at one period per lockstep_timeout (a trap for the BUG-4
    fix: a soak with an intermediate version of it crawled at 0.2x real time)."""
    from rclpy.parameter import Parameter

    from arm2r.ros.dynamics_node import DynamicsNode

    ns = f'/faults_lost_{os.getpid()}_{next(_namespaces)}'
    dynamics = DynamicsNode(context=ros_context, namespace=ns, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('lockstep_timeout', value=60.0),
        Parameter('gravity', value=[0.0, 0.0])])
    peer = Node(f'lossy_controller_{next(_namespaces)}', context=ros_context)
    states: list[int] = []
    lost_k = 30
    started = []
    pub = peer.create_publisher(Float64MultiArray, f'{ns}/effort_controller/commands', RELIABLE)

    def on_state(msg: JointState) -> None:
        if not started:
            return
        k = (msg.header.stamp.sec * S + msg.header.stamp.nanosec) // PERIOD_NS
        states.append(k)
        if k != lost_k:  # that one is never answered
            pub.publish(Float64MultiArray(data=[k * 1e-3, 0.0]))

    peer.create_subscription(JointState, f'{ns}/joint_states', on_state, RELIABLE)
    executor.add_node(peer)
    executor.add_node(dynamics)
    wait(executor, lambda: pub.get_subscription_count() >= 1, 10.0, 'matching')
    reset = peer.create_client(Trigger, f'{ns}/dynamics/reset')
    wait(executor, reset.service_is_ready, 10.0, 'the reset service')
    started.append(True)
    future = reset.call_async(Trigger.Request())
    wait(executor, future.done, 10.0, 'the reset')
    # A long timeout makes a crawl unmistakable: 100 cycles would take 50 s of wall time.
    assert dynamics.set_parameters([Parameter('lockstep_timeout', value=0.5)])[0].successful
    wait(executor, lambda: len(states) > lost_k + 100, 15.0,
         '100 cycles after the lost answer within 15 s (each one waiting for the 0.5 s '
         'lockstep timeout would take 50 s)')
    assert states == sorted(set(states))


_BUSY_NODE = (
    'import sys, time\n'
    'from rclpy.node import Node\n'
    'from std_msgs.msg import Float64MultiArray\n'
    'from arm2r.ros.common import run_node\n'
    'class Busy(Node):\n'
    '    def __init__(self):\n'
    "        super().__init__('busy')\n"
    "        self.pub = self.create_publisher(Float64MultiArray, 'x', 10)\n"
    '        self.create_timer(0.002, self.tick)\n'
    "        print('spinning', flush=True)\n"
    '    def tick(self):\n'
    '        end = time.perf_counter() + 0.0015  # most of the time inside a callback\n'
    '        while time.perf_counter() < end:\n'
    '            pass\n'
    '        self.pub.publish(Float64MultiArray(data=[1.0]))\n'
    '{destroy}'
    'sys.exit(run_node(Busy, sys.argv))\n')


def _signal_script(tmp_path, body: str, signum: int, executor: str, delay: float):
    """Run ``body``, send ``signum`` ``delay`` s after it spins; (exit code, seconds, output)."""
    script = tmp_path / 'node.py'
    script.write_text(body)
    env = dict(os.environ, ARM2R_EXECUTOR=executor, PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get(
                   'PYTHONPATH')])]))
    process = subprocess.Popen([sys.executable, str(script)], cwd=REPO, env=env, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    assert process.stdout.readline().strip() == 'spinning'
    time.sleep(delay)
    start = time.monotonic()
    process.send_signal(signum)
    try:
        out, _ = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return process.returncode, time.monotonic() - start, out


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_sigint_to_a_process_group_of_the_three_nodes_is_three_clean_exits(executor):
    """Ctrl-C on a launched graph sends SIGINT to the whole process group, at any moment of
    each process: while it imports, builds its node, or runs a callback (the free-running
    simulator is inside one most of the time). Raised as KeyboardInterrupt there, or shutting
    the context down under a publishing callback (rclpy's own handler), it ended 14 of 36
    processes with a traceback, a FATAL 'Exception in timers callback' or exit -2 (measured
    before arm2r.ros.process.StopSignals). Every process must exit 0 within 2 s, silently."""
    for k in range(3):
        leader = subprocess.Popen(['sleep', '60'], process_group=0)
        env = dict(os.environ, ARM2R_EXECUTOR=executor, PYTHONUNBUFFERED='1')
        ns = f'__ns:=/sigint_{os.getpid()}_{next(_namespaces)}'
        procs = [subprocess.Popen([sys.executable, '-m', f'arm2r.ros.{module}', '--ros-args',
                                   '-r', ns, *args], cwd=REPO, env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  process_group=leader.pid)
                 for module, args in (
                     ('dynamics_node', ['-p', 'real_time_factor:=5.0']),
                     ('kinematics_node', ['-p', 'use_sim_time:=true']),
                     ('torque_controller_node', ['-p', 'use_sim_time:=true']))]
        time.sleep(1.5 + 0.8 * k)  # the last round signals processes that have been running
        start = time.monotonic()
        os.killpg(leader.pid, signal.SIGINT)
        try:
            for process in procs:
                out, _ = process.communicate(timeout=20)
                seconds = time.monotonic() - start
                assert process.returncode == 0, out[-2000:]
                assert not any(w in out for w in ('Traceback', 'FATAL', 'terminate')), \
                    out[-2000:]
                assert seconds < 2.0, f'exit {seconds:.2f} s after SIGINT'
        finally:
            for process in procs:
                process.kill()
            leader.kill()
            leader.wait()


def test_a_hung_shutdown_is_bounded(tmp_path):
    """The middleware can hang while the node is torn down (Fast DDS destroy_participant): the
    process still exits 0, SHUTDOWN_BOUND_S after the signal, with its output flushed."""
    from arm2r.ros.common import SHUTDOWN_BOUND_S

    hang = ('    def destroy_node(self):\n'
            "        print('destroying', flush=True)\n"
            '        time.sleep(60)\n')
    code, seconds, out = _signal_script(tmp_path, _BUSY_NODE.format(destroy=hang),
                                        signal.SIGINT, 'events', 0.2)
    assert code == 0 and 'destroying' in out, out[-2000:]
    assert SHUTDOWN_BOUND_S <= seconds < SHUTDOWN_BOUND_S + 1.5


def _run_script(tmp_path, body: str) -> subprocess.CompletedProcess:
    script = tmp_path / 'node.py'
    script.write_text(body)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get('PYTHONPATH')])]))
    return subprocess.run([sys.executable, str(script)], cwd=REPO, capture_output=True,
                          text=True, timeout=60, env=env)


def _seen(result: subprocess.CompletedProcess) -> str:
    return f'exit {result.returncode}, stderr {result.stderr[-2000:]!r}, ' \
        f'stdout {result.stdout[-500:]!r}'


_RAISING_NODE = (
    'import sys\n'
    'from rclpy.node import Node\n'
    'from arm2r.ros.common import run_node\n'
    'class Raising(Node):\n'
    '    def __init__(self):\n'
    "        super().__init__('raising')\n"
    '        self.create_timer(0.01, self.tick)\n'
    '    def tick(self):\n'
    "        raise RuntimeError('Unable to convert call argument 0 to Python object')\n"
    'sys.exit(run_node(Raising, sys.argv))\n')


def test_an_exception_in_a_callback_is_still_a_crash(tmp_path):
    """The clean exit on a signal must not hide real errors: an exception out of a callback is
    reported with its traceback and a non-zero exit."""
    result = _run_script(tmp_path, _RAISING_NODE)
    assert 'Unable to convert call argument' in result.stderr, \
        _seen(result)
    assert result.returncode != 0


def test_an_exception_in_a_callback_is_told_even_when_the_teardown_outlasts_its_bound(
        tmp_path):
    """The teardown after the exception is bounded (SHUTDOWN_BOUND_S, then exit 1); under load
    it can take longer, and the traceback, printed only once the exception had left run_node,
    was lost (exit 1, empty stderr: seen in CI at load 3-6). A destroy_node sleeping past the
    bound stands in for the slow teardown."""
    from arm2r.ros.common import SHUTDOWN_BOUND_S

    slow = ('    def destroy_node(self):\n'
            '        import time\n'
            f'        time.sleep({SHUTDOWN_BOUND_S + 2.0})\n'
            '        super().destroy_node()\n')
    result = _run_script(tmp_path, _RAISING_NODE.replace('sys.exit(', slow + 'sys.exit(', 1))
    assert 'RuntimeError: Unable to convert call argument' in result.stderr, \
        _seen(result)
    assert result.returncode == 1


def test_a_shutdown_hung_while_holding_the_gil_is_bounded(tmp_path):
    """A teardown stuck in C code that holds the GIL (a pybind11 call into a hung middleware)
    stops every Python thread, the hard-exit timer too: the C timer of process.hard_exit_after
    still ends the process, 0.5 s after SHUTDOWN_BOUND_S, with the exit code of a stop, 0
    (faulthandler's watchdog, before it, exited 1: one of 150 signalled EventsExecutor nodes
    did; a catastrophic regex stands in for the hung C call)."""
    from arm2r.ros.common import SHUTDOWN_BOUND_S

    hang = ('    def destroy_node(self):\n'
            '        import re\n'
            "        print('destroying', flush=True)\n"
            "        re.match(r'(a*)*b', 'a' * 64)  # C, holding the GIL, for ages\n")
    code, seconds, out = _signal_script(tmp_path, _BUSY_NODE.format(destroy=hang),
                                        signal.SIGINT, 'single', 0.2)
    assert 'destroying' in out and 'Traceback' not in out, out[-2000:]
    assert code == 0
    assert SHUTDOWN_BOUND_S + 0.5 <= seconds < SHUTDOWN_BOUND_S + 3.0
