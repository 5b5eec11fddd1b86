"""`make graph-faults`: the shared-graph attacks of docs/reliability.md, from outside processes.

Each attack starts the installed executables (``python -m arm2r.ros.<node>``) as separate
processes in a ROS domain of its own, attacks them from another process, observes them from
this one, and prints one markdown table row: attack, executor, what held, the figures. The
bars are the issue's (issue 11); a row says ``held`` only when every bar of it held.

    .venv/bin/python tools/graph_faults.py                 # every attack, both executors
    .venv/bin/python tools/graph_faults.py flood --executor single --seconds 5
    .venv/bin/python tools/graph_faults.py huge --dynamic-history   # with a Fast DDS profile

Attacks:
* ``flood``: 50k/s invalid commands (3 efforts) for ``--seconds`` onto a free-running
  simulator: joint_states >= 90 % of its rate, resident memory < +20 MiB, /diagnostics never
  silent for more than 2 s.
* ``huge``: a 10^5-element message and a 10 MB string on every input of the three nodes:
  rejected, resident memory < +20 MiB, no output message longer than ~1 kB carries it; each
  node next to a bare rclpy process on the same inputs (the middleware's floor).
* ``sigint``: SIGINT to a process group of the three nodes, ``--rounds`` times, 0-2.8 s after
  each runs arm2r's code: every process exits 0 within 2 s, no traceback, no abort; and the
  width of the interpreter's start-up before that (where the signal is Python's own).
* ``startup``: SIGINT to a starting simulator at fixed delays after its spawn: which of the
  four documented outcomes each moment of the start-up gives (NODES.md, Process).
* ``sources``: a second publisher of joint_states (a replay), a second simulator, a second
  controller next to the live lockstep arm holding a target: ERROR naming the sources within
  1 s, the live arm within 1 mm of its target.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
MIB = 1024 * 1024


# ----------------------------------------------------------------------------- plumbing

_locks = []


def claim_domain() -> int:
    """A ROS_DOMAIN_ID no other arm2r run holds (the lock files of test/conftest.py)."""
    for domain in range(101, 0, -1):
        handle = open(f'/tmp/arm2r-domain-{domain}.lock', 'w')  # noqa: SIM115 - held
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _locks.append(handle)
        return domain
    raise RuntimeError('no free ROS domain')


def node_env(executor: str) -> dict[str, str]:
    return dict(os.environ, ARM2R_EXECUTOR=executor, PYTHONUNBUFFERED='1',
                RCUTILS_COLORIZED_OUTPUT='0')


def start(module: str, args: list[str], executor: str, group: int | None = None
          ) -> subprocess.Popen:
    return subprocess.Popen([PY, '-m', module, '--ros-args', *args], cwd=REPO,
                            env=node_env(executor), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True,
                            process_group=0 if group is None else group)


def stop(process: subprocess.Popen) -> tuple[int | None, str]:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        out, _ = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    return process.returncode, out


def rss_mib(pid: int) -> float:
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024
    return float('nan')


class Observer:
    """An rclpy node in this process recording what the arm publishes (wall receive times)."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        rclpy.init()
        self.node = Node('graph_faults_observer')
        self.states: list[tuple[float, object]] = []
        self.diagnostics: list[tuple[float, object]] = []
        self.longest: dict[str, int] = {}
        self.node.create_subscription(JointState, 'joint_states', self._on_state, 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._raw_subscriptions = []

    def _on_state(self, msg) -> None:
        self.states.append((time.monotonic(), msg))

    def _on_diagnostics(self, msg) -> None:
        self.diagnostics.append((time.monotonic(), msg))

    def measure_bytes(self, topic: str, msg_type) -> None:
        """Record the longest serialized message on ``topic``."""
        def on_raw(data: bytes) -> None:
            self.longest[topic] = max(self.longest.get(topic, 0), len(data))
        self._raw_subscriptions.append(
            self.node.create_subscription(msg_type, topic, on_raw, 100, raw=True))

    def spin_for(self, seconds: float, until=None) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
        return until is None

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def status_of(msg, name: str):
    return next((s for s in msg.status if s.name == name), None)


def row(attack: str, executor: str, held: bool, figures: str) -> str:
    line = f'| {attack} | {executor} | {"held" if held else "FAILED"} | {figures} |'
    print(line, flush=True)
    return line


# ----------------------------------------------------------------------------- attacks

FLOODER = """
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = Node('flooder')
pub = node.create_publisher(Float64MultiArray, 'effort_controller/commands', 10)
msg = Float64MultiArray(data=[1.0, 2.0, 3.0])
seconds, rate = float(sys.argv[1]), float(sys.argv[2])
time.sleep(2.0)
start = time.monotonic(); sent = 0
while (now := time.monotonic()) - start < seconds:
    due = int((now - start) * rate)
    while sent < due:
        pub.publish(msg); sent += 1
print(f'sent {sent} in {time.monotonic() - start:.2f} s', flush=True)
"""


def attack_flood(executor: str, seconds: float) -> str:
    sim = start('arm2r.ros.dynamics_node', [], executor)
    observer = Observer()
    try:
        observer.spin_for(15.0, lambda: len(observer.states) > 20)
        base = rss_mib(sim.pid)
        flooder = subprocess.Popen([PY, '-c', FLOODER, str(seconds), '50000'], cwd=REPO,
                                   stdout=subprocess.PIPE, text=True)
        observer.spin_for(2.0)
        t0 = time.monotonic()
        peak = base
        while time.monotonic() - t0 < seconds:
            observer.spin_for(0.5)
            peak = max(peak, rss_mib(sim.pid))
        sent = flooder.communicate(timeout=30)[0].strip()
    finally:
        code, _ = stop(sim)
        observer.close()
    window = [t for t, _ in observer.states if t0 + 0.5 <= t <= t0 + seconds]
    rate = len(window) / (seconds - 0.5)
    name = '/dynamics'
    times = [t for t, m in observer.diagnostics
             if status_of(m, name) and t0 <= t <= t0 + seconds]
    edges = [t0, *times, t0 + seconds]
    silent = max(b - a for a, b in zip(edges, edges[1:], strict=False))
    held = rate >= 90.0 and peak - base < 20.0 and silent <= 2.0
    return row('flood: 50k/s invalid commands', executor, held,
               f'{sent}; joint_states {rate:.1f} Hz of 100; RSS +{peak - base:.1f} MiB; '
               f'/diagnostics silent at most {silent:.2f} s; exit {code}')


HUGE_SENDER = """
import sys, time
import rclpy
from rclpy.node import Node
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = Node('huge_sender')
n, big = 100_000, 'x' * 10_000_000
sends = [
    ('effort_controller/commands', Float64MultiArray(data=[0.0] * n)),
    ('torque_controller/target_pose', PoseStamped()),
    ('kinematics/ik_request', PoseStamped()),
    ('torque_controller/target_joints', JointState(name=['joint1'] * n, position=[0.0] * n)),
]
sends[1][1].header.frame_id = big
sends[2][1].header.frame_id = big
pubs = [(node.create_publisher(type(m), t, 10), m) for t, m in sends]
time.sleep(3.0)
for _ in range(int(sys.argv[1])):
    for pub, msg in pubs:
        pub.publish(msg)
    time.sleep(0.2)
print('sent', flush=True)
"""


BARE_ANCHOR = """
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
TOPICS = {
    'dynamics': [('effort_controller/commands', Float64MultiArray, 10)],
    'kinematics': [('kinematics/ik_request', PoseStamped, 100)],
    'torque_controller': [('torque_controller/target_pose', PoseStamped, 1000),
                          ('torque_controller/target_joints', JointState, 1000)],
}[sys.argv[1]]
rclpy.init()
node = Node('bare_' + sys.argv[1])
for topic, kind, depth in TOPICS:
    node.create_subscription(kind, topic, lambda msg: None,
                             QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
rclpy.spin(node)
"""


def memory_status(pid: int) -> dict[str, float]:
    """VmRSS and VmHWM (peak since the last :func:`reset_peak`) of ``pid``, MiB."""
    out = {}
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            name, _, value = line.partition(':')
            if name in ('VmRSS', 'VmHWM'):
                out[name] = int(value.split()[0]) / 1024
    return out


def reset_peak(pid: int) -> None:
    """VmHWM := VmRSS (proc(5): clear_refs 5), so VmHWM is the true peak from now on."""
    with open(f'/proc/{pid}/clear_refs', 'w') as refs:
        refs.write('5')


def attack_huge(executor: str, rounds: int) -> str:
    """Each node next to a bare rclpy process subscribed to the same inputs with the same QoS
    and no-op callbacks (the middleware's own floor), both measured the same way: resident
    memory sampled every 0.3 s, the true peak (VmHWM), and what is kept 2 s after the last."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Log
    from sensor_msgs.msg import JointState

    names = ['dynamics', 'kinematics', 'torque_controller']
    nodes = [start('arm2r.ros.dynamics_node', ['-p', 'lockstep:=true'], executor),
             start('arm2r.ros.kinematics_node', ['-p', 'use_sim_time:=true'], executor),
             start('arm2r.ros.torque_controller_node', ['-p', 'use_sim_time:=true'], executor)]
    bare = [subprocess.Popen([PY, '-c', BARE_ANCHOR, name], cwd=REPO, env=node_env(executor))
            for name in names]
    observer = Observer()
    for topic, kind in (('/diagnostics', DiagnosticArray), ('/rosout', Log),
                        ('/kinematics/ik_solution', JointState)):
        observer.measure_bytes(topic, kind)
    procs = nodes + bare
    try:
        observer.spin_for(20.0, lambda: len(observer.states) > 50)
        observer.spin_for(1.0)
        base = [rss_mib(p.pid) for p in procs]
        for p in procs:
            reset_peak(p.pid)
        sender = subprocess.Popen([PY, '-c', HUGE_SENDER, str(rounds)], cwd=REPO,
                                  stdout=subprocess.PIPE, text=True)
        sampled = list(base)
        while sender.poll() is None:
            observer.spin_for(0.3)
            sampled = [max(a, rss_mib(p.pid)) for a, p in zip(sampled, procs, strict=True)]
        observer.spin_for(2.0)
        after = [memory_status(p.pid) for p in procs]
        n_before = len(observer.states)
        observer.spin_for(1.0)
        alive = len(observer.states) > n_before
    finally:
        codes = [stop(p)[0] for p in nodes]
        for p in bare:
            p.kill()
            p.wait()
        observer.close()

    def growth(i: int) -> str:
        return (f'{sampled[i] - base[i]:+.1f} / {after[i]["VmHWM"] - base[i]:+.1f} / '
                f'{after[i]["VmRSS"] - base[i]:+.1f}')

    worst = max(max(sampled[i], after[i]['VmRSS']) - base[i] for i in range(3))
    longest = max(observer.longest.values(), default=0)
    held = worst < 20.0 and longest < 4096 and alive and codes == [0, 0, 0]
    memory = '; '.join(f'{name} {growth(i)} (bare rclpy {growth(i + 3)})'
                       for i, name in enumerate(names))
    return row('huge: 10^5 elements and 10 MB strings on every input', executor, held,
               f'{rounds} rounds; RSS MiB sampled peak / true peak (VmHWM) / kept 2 s after: '
               f'{memory}; longest output message {longest} B '
               f'({", ".join(f"{k} {v}" for k, v in observer.longest.items())}); '
               f'loop alive after: {alive}; exits {codes}')


def running_arm2r(pid: int) -> bool:
    """True once ``pid`` runs arm2r's code: numpy's core is mapped, which ``arm2r/__init__``
    imports right after it installed the stop-signal handler (arm2r.ros.process)."""
    try:
        with open(f'/proc/{pid}/maps') as maps:
            return '_multiarray_umath' in maps.read()
    except OSError:  # ended
        return True


def attack_sigint(executor: str, rounds: int) -> str:
    """SIGINT to a process group of the three nodes at any moment of their life as arm2r
    executables: from their first arm2r import (start-up imports, rclpy init, node creation)
    into the spin loop. Before that the interpreter itself starts (no arm2r code can run
    there): that window's width is measured (spawn -> numpy mapped) and reported."""
    bad, worst, windows = [], 0.0, []
    for k in range(rounds):
        leader = subprocess.Popen(['sleep', '1000'], process_group=0)
        group = leader.pid
        procs, spawned = [], []
        for module, args in (('arm2r.ros.dynamics_node', ['-p', 'real_time_factor:=5.0']),
                             ('arm2r.ros.kinematics_node', ['-p', 'use_sim_time:=true']),
                             ('arm2r.ros.torque_controller_node', ['-p', 'use_sim_time:=true'])):
            spawned.append(time.monotonic())
            procs.append(start(module, args, executor, group))
        waiting = set(range(3))
        deadline = time.monotonic() + 30.0
        while waiting and time.monotonic() < deadline:
            for i in sorted(waiting):
                if running_arm2r(procs[i].pid):
                    windows.append(time.monotonic() - spawned[i])
                    waiting.discard(i)
            time.sleep(0.002)
        # 0 to 2.8 s after the last one runs arm2r code: imports, init, nodes, spinning.
        time.sleep((k % 8) * 0.4)
        t0 = time.monotonic()
        os.killpg(group, signal.SIGINT)
        for process in procs:
            try:
                out, _ = process.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                out, _ = process.communicate()
                bad.append(f'round {k}: hang')
                continue
            seconds = time.monotonic() - t0
            worst = max(worst, seconds)
            if process.returncode != 0 or seconds > 2.0 or any(
                    w in out for w in ('Traceback', 'FATAL', 'terminate called')):
                bad.append(f'round {k}: exit {process.returncode} after {seconds:.2f} s '
                           f'{out[-200:]!r}')
        leader.kill()
        leader.wait()
    for line in bad[:5]:
        print('   ', line, file=sys.stderr)
    windows.sort()
    window = (f'start-up before any arm2r code (spawn -> numpy mapped, {len(windows)} starts): '
              f'median {1e3 * windows[len(windows) // 2]:.0f} ms, max {1e3 * windows[-1]:.0f} '
              f'ms' if windows else 'no start measured')
    return row(f'sigint: SIGINT to a process group of the three nodes, {rounds} times',
               executor, not bad, f'{3 * rounds - len(bad)} of {3 * rounds} clean exits 0; '
               f'slowest exit {worst:.2f} s after the signal; {window}')


def attack_startup(executor: str, rounds: int) -> str:
    """SIGINT to one starting simulator at fixed delays after its spawn (0-400 ms, 20 ms
    apart, ``rounds // 10`` times each): what each moment of the start-up does. Held when
    every outcome is one of NODES.md's four: killed by the signal with no output (before
    Python's handler), Python's ``Fatal Python error: init_import_site`` (site's .pth
    imports), a KeyboardInterrupt traceback from runpy or the import system before arm2r's
    first line (no arm2r frame in it), or exit 0 with no traceback (arm2r's handler)."""
    outcomes: dict[str, list[int]] = {}
    for _ in range(max(1, rounds // 10)):
        for delay_ms in range(0, 401, 20):
            process = start('arm2r.ros.dynamics_node', [], executor)
            time.sleep(delay_ms / 1000)
            process.send_signal(signal.SIGINT)
            code, out = stop(process)
            if code == -signal.SIGINT and not out.strip():
                kind = 'killed by the signal, no output'
            elif 'Fatal Python error: init_import_site' in out and code == 1:
                kind = 'Fatal Python error: init_import_site, exit 1'
            elif code == -signal.SIGINT and out.rstrip().endswith('KeyboardInterrupt') and all(
                    frame.endswith(f'{os.sep}arm2r{os.sep}__init__.py')
                    for frame in re.findall(r'File "([^"]+)"', out)
                    if f'{os.sep}arm2r{os.sep}' in frame):
                # runpy, or the import system loading arm2r.ros.process (arm2r/__init__'s
                # first statement), before a line of it runs
                kind = 'KeyboardInterrupt in runpy / the import system, exit -2'
            elif code == 0 and 'Traceback' not in out:
                kind = 'exit 0'
            else:
                kind = f'OTHER: exit {code} {out[-120:]!r}'
            outcomes.setdefault(kind, []).append(delay_ms)
    held = not any(kind.startswith('OTHER') for kind in outcomes)
    return row('startup: SIGINT to a starting simulator 0-400 ms after its spawn', executor,
               held, '; '.join(f'{kind}: {len(ms)} ({min(ms)}-{max(ms)} ms)'
                               for kind, ms in outcomes.items()))


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _live_states(observer: Observer, since: float) -> list:
    """The joint states of the live simulator received after ``since``: the stamp-increasing
    subsequence (a replay or a second simulator started later has older stamps)."""
    out, last = [], -1
    for t, msg in observer.states:
        stamp = stamp_ns(msg)
        if stamp > last:
            last = stamp
            if t >= since:
                out.append(msg)
    return out


def _errors_naming(observer: Observer, node: str, words: tuple[str, ...], since: float):
    """Wall seconds after ``since`` of the first ERROR of ``node`` naming all ``words``."""
    for t, msg in observer.diagnostics:
        status = status_of(msg, node)
        if t >= since and status is not None and status.level == b'\x02' and all(
                w in status.message + ' '.join(v.value for v in status.values) for w in words):
            return t - since
    return None


def attack_sources(executor: str, seconds: float) -> str:
    """A replay of joint_states, a second controller with another target, a second simulator of
    the same name, one after the other, next to the live lockstep arm holding its pose."""
    from sensor_msgs.msg import JointState

    from arm2r.kinematics import forward_kinematics
    from arm2r.model import ArmParams

    arm = ArmParams()
    live = [start('arm2r.ros.dynamics_node', ['-p', 'lockstep:=true'], executor),
            start('arm2r.ros.torque_controller_node', ['-p', 'use_sim_time:=true'], executor)]
    observer = Observer()
    intruders: list[subprocess.Popen] = []
    figures, held = [], True
    try:
        # Past the replayed bag's 8 s of stamps first: the observer (like the controller) tells
        # the live states from the replayed ones by their stamps only.
        observer.spin_for(60.0, lambda: observer.states and stamp_ns(
            observer.states[-1][1]) > 12_000_000_000)
        observer.spin_for(1.0)
        rest = _live_states(observer, 0.0)[-1]
        target = forward_kinematics(arm, tuple(rest.position))
        phases = [
            ('replay', [PY, '-m', 'arm2r.bag.cli', 'play', str(REPO / 'bags' / 'free_fall.mcap'),
                        '--force', '--loop', '--topics', '/joint_states'],
             '/torque_controller', ('publishers on /joint_states',)),
            ('second controller', [PY, '-m', 'arm2r.ros.torque_controller_node', '--ros-args',
                                   '-r', '__node:=torque_controller_2', '-p',
                                   'use_sim_time:=true'],
             '/dynamics', ('publishers on /effort_controller/commands',)),
            ('second simulator', [PY, '-m', 'arm2r.ros.dynamics_node', '--ros-args', '-p',
                                  'lockstep:=true', '-p', 'initial_positions:=[-1.0, 0.5]'],
             '/torque_controller', ('publishers on /joint_states',)),
        ]
        topics = {'/torque_controller': '/joint_states', '/dynamics':
                  '/effort_controller/commands'}
        away = observer.node.create_publisher(JointState, '/torque_controller_2/target_joints',
                                              10)
        for name, cmd, watcher, words in phases:
            topic = topics[watcher]
            before = observer.node.count_publishers(topic)
            intruder = subprocess.Popen(cmd, cwd=REPO, env=node_env(executor),
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                        text=True)
            intruders.append(intruder)
            # Detection is timed from the moment the intruder's publisher is in the graph.
            observer.spin_for(
                20.0, lambda t=topic, n=before: observer.node.count_publishers(t) > n)
            t0 = time.monotonic()
            if name == 'second controller':  # its own target, far from the live arm's pose
                observer.spin_for(1.0)
                away.publish(JointState(name=['joint1', 'joint2'], position=[-0.5, 1.8]))
            observer.spin_for(seconds)
            seen = _errors_naming(observer, watcher, words, t0)
            states = _live_states(observer, t0)
            worst = max((float(np.hypot(*(np.subtract(forward_kinematics(
                arm, tuple(m.position)), target)))) for m in states), default=float('inf'))
            ok = seen is not None and seen <= 1.0 and worst < 1e-3 and len(states) > 10
            held = held and ok
            started = 'n/a' if seen is None else f'{seen:.2f} s'
            figures.append(f'{name}: ERROR after {started}, live arm off by at most '
                           f'{worst * 1e3:.3f} mm over {len(states)} states')
            stop(intruder)
            observer.spin_for(1.0)
    finally:
        for process in intruders + live:
            stop(process)
        observer.close()
    return row('sources: a replay, a second controller, a second simulator', executor, held,
               '; '.join(figures))


DYNAMIC_HISTORY = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_reader profile_name="arm2r reader" is_default_profile="true">
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_reader>
    <data_writer profile_name="arm2r writer" is_default_profile="true">
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
      <qos><publishMode><kind>ASYNCHRONOUS</kind></publishMode></qos>
    </data_writer>
  </profiles>
</dds>
"""


def use_dynamic_history() -> None:
    """This process and every one it starts: Fast DDS's DYNAMIC history memory policy (each
    sample's payload freed once taken) instead of rmw_fastrtps's PREALLOCATED_WITH_REALLOC
    (payload buffers grown to the largest sample and kept, one per sample held at once); the
    publish mode stays rmw's ASYNCHRONOUS (RMW_FASTRTPS_USE_QOS_FROM_XML takes both from XML).
    """
    import tempfile

    with tempfile.NamedTemporaryFile('w', suffix='.xml', prefix='arm2r-fastdds-',
                                     delete=False) as profile:
        profile.write(DYNAMIC_HISTORY)
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile.name
    os.environ['RMW_FASTRTPS_USE_QOS_FROM_XML'] = '1'


ATTACKS = {'flood': attack_flood, 'huge': attack_huge, 'sigint': attack_sigint,
           'startup': attack_startup, 'sources': attack_sources}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('attacks', nargs='*', metavar='ATTACK',
                        help=f'some of {", ".join(ATTACKS)} (default: all)')
    parser.add_argument('--executor', choices=('single', 'events', 'both'), default='both')
    parser.add_argument('--seconds', type=float, default=20.0, help='flood duration')
    parser.add_argument('--rounds', type=int, default=50, help='sigint rounds')
    parser.add_argument('--dynamic-history', action='store_true',
                        help="every process with Fast DDS's DYNAMIC history memory policy (an "
                             'XML profile, as a user would set it; rmw_fastrtps preallocates '
                             'and keeps the largest samples otherwise)')
    args = parser.parse_args(argv)
    unknown = sorted(set(args.attacks) - set(ATTACKS))
    if unknown:
        parser.error(f'unknown attack(s) {", ".join(unknown)}: choose from {", ".join(ATTACKS)}')
    os.environ['ROS_DOMAIN_ID'] = str(claim_domain())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if args.dynamic_history:
        use_dynamic_history()
    executors = ('single', 'events') if args.executor == 'both' else (args.executor,)
    print('| attack | executor | result | figures |\n|---|---|---|---|', flush=True)
    rows = []
    for name in args.attacks or list(ATTACKS):
        for executor in executors:
            extra = {'flood': args.seconds, 'huge': 5, 'sigint': args.rounds,
                     'startup': args.rounds, 'sources': 5.0}[name]
            rows.append(ATTACKS[name](executor, extra))
    return 0 if all('| held |' in r for r in rows) else 1


if __name__ == '__main__':
    threading.current_thread().name = 'graph_faults'
    sys.exit(main())
