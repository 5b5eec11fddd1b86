"""Soak (`make soak`): one hour of SIMULATED time of the whole arm, in lockstep, in one process.

The three bringup nodes (:func:`arm2r.ros.bringup.build_nodes`, lockstep) run in one executor with
a driver node that plays a busy operator, deterministic from ``--seed`` and driven by sim time:
every few sim seconds a new action, drawn at random:

* IK requests on ``kinematics/ik_request``: reachable targets (the answer is the controller's
  joint target in joint mode: the arm goes there), unreachable ones (beyond the reach, inside the
  inner radius: answered empty, ignored by the controller), and ones stamped ahead (scheduled);
* a wrench stream on ``torque_controller/target_wrench`` (every 50 ms sim, up to 20 N);
* Cartesian impedance targets on ``torque_controller/target_pose`` (reachable or not);
* mode switches (``mode`` parameter: joint / wrench / cartesian);
* invalid inputs the nodes must reject (NaN, wrong frames, a non-zero torque component, stale and
  far-future stamps, wrong joint names), each with its expected count per node.

Checked all along: every float of every message on every output topic is finite (joint_states,
commands, end-effector pose/twist, IK answers, markers, /diagnostics values that are numbers);
the rejected-input count of each node equals what was sent to be rejected; no internal error.
Measured per 5-minute sim window: wall time, cycles (publish periods) per wall second, resident
memory (VmRSS from /proc/self/status), IK answers, rejections. At the end: a table, the memory
growth (start, end, and from the end of the first window, i.e. after warm-up), the rate
stability (min/max window rate over the median) and the wall time of the whole run, also in
out/soak.json.

Figures are reported, not asserted (the bench policy); the exit code is 1 only when a check
failed (a non-finite value, a rejection count that does not match, an internal error, a node
exception).

Usage: .venv/bin/python bench/soak.py [--sim-seconds 3600] [--window 300] [--seed 1]
       [--executor shipped|single|events] [--out out/soak.json]
(``shipped``, the default, is what the executables spin: arm2r.ros.common.make_executor(),
EventsExecutor unless $ARM2R_EXECUTOR says otherwise.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import statistics
import sys
import time
import traceback
from collections import Counter
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(1, ROOT)

from domain import private_domain  # noqa: E402

S = 1_000_000_000
PERIOD_NS = 10_000_000  # the YAML's 100 Hz publish rate
INVALID_FRAME = 'soak_invalid'


def rss_kib() -> int:
    """Resident set size of this process (kB), from /proc/self/status (no psutil)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    raise RuntimeError('VmRSS not in /proc/self/status')


def finite_array(values) -> bool:
    total = sum(values)
    if total - total == 0.0:  # NaN or inf anywhere makes this NaN
        return True
    return all(math.isfinite(v) for v in values)  # (or a finite sum that overflowed)


def build(context, executor_kind: str, seed: int):
    import rclpy  # noqa: F401  (initialised by the caller)
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool
    from visualization_msgs.msg import MarkerArray

    from arm2r.kinematics import forward_kinematics
    from arm2r.ros import bringup
    from arm2r.ros.common import make_executor

    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    dynamics, kinematics, controller = bringup.build_nodes(context=context, lockstep=True)
    arm = controller.config.arm

    class Driver(Node):
        """The operator and the monitor: acts on joint states (sim time), checks every output."""

        def __init__(self) -> None:
            super().__init__('soak_driver', context=context)
            self.rng = random.Random(seed)
            self.non_finite: list[str] = []
            self.received: Counter = Counter()
            self.expected_rejections: Counter = Counter()  # per node name
            self.actions: Counter = Counter()
            self.invalid_sent: Counter = Counter()
            self.ik_answers = Counter()
            self.tracking_errors: list[float] = []
            self.diagnostics: dict[str, dict[str, str]] = {}
            self.now_ns = 0
            self.next_action_ns = S
            self.wrench_until_ns = 0
            self.wrench = (0.0, 0.0)
            self.ik_target: tuple[float, float] | None = None  # reachable, in joint mode
            self.last_q = (0.0, 0.0)
            self.last_state = None
            self.rest_since_ns: int | None = None
            self.first_miss_ns: int | None = None
            self.ik_pub = self.create_publisher(PoseStamped, 'kinematics/ik_request', reliable)
            self.wrench_pub = self.create_publisher(
                WrenchStamped, 'torque_controller/target_wrench', reliable)
            self.pose_pub = self.create_publisher(PoseStamped, 'torque_controller/target_pose',
                                                  reliable)
            self.bad_state_pub = self.create_publisher(JointState, 'joint_states', reliable)
            self.pause_client = self.create_client(SetBool, 'dynamics/pause')
            self.create_subscription(JointState, 'joint_states', self.on_state, reliable)
            self.create_subscription(Float64MultiArray, 'effort_controller/commands',
                                     self.on_command, reliable)
            self.create_subscription(PoseStamped, 'kinematics/end_effector_pose',
                                     self.on_pose, reliable)
            self.create_subscription(TwistStamped, 'kinematics/end_effector_twist',
                                     self.on_twist, reliable)
            self.create_subscription(JointState, 'kinematics/ik_solution', self.on_answer,
                                     reliable)
            self.create_subscription(MarkerArray, 'kinematics/markers', self.on_markers,
                                     reliable)
            self.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 100)

        # ------------------------------------------------------------------ checks
        def bad(self, topic: str, what: str) -> None:
            if len(self.non_finite) < 20:
                self.non_finite.append(f'{topic} at sim {self.now_ns / S:.2f} s: {what}')

        def on_state(self, msg) -> None:
            if msg.header.frame_id == INVALID_FRAME:
                return  # one of our own invalid joint states, echoed back to us
            self.received['joint_states'] += 1
            if not (finite_array(msg.position) and finite_array(msg.velocity)
                    and finite_array(msg.effort)):
                self.bad('joint_states', f'{list(msg.position)} {list(msg.velocity)}')
            self.now_ns = msg.header.stamp.sec * S + msg.header.stamp.nanosec
            self.last_q = (msg.position[0], msg.position[1])
            self.last_state = msg
            moving = max(abs(v) for v in msg.velocity) > 1e-3
            self.rest_since_ns = None if moving else (self.rest_since_ns or self.now_ns)
            self.act()

        def on_command(self, msg) -> None:
            self.received['commands'] += 1
            if not finite_array(msg.data):
                self.bad('commands', str(list(msg.data)))

        def on_pose(self, msg) -> None:
            self.received['pose'] += 1
            p, o = msg.pose.position, msg.pose.orientation
            if not finite_array((p.x, p.y, p.z, o.x, o.y, o.z, o.w)):
                self.bad('end_effector_pose', str(p))

        def on_twist(self, msg) -> None:
            self.received['twist'] += 1
            v, w = msg.twist.linear, msg.twist.angular
            if not finite_array((v.x, v.y, v.z, w.x, w.y, w.z)):
                self.bad('end_effector_twist', str(v))

        def on_answer(self, msg) -> None:
            self.received['ik_solution'] += 1
            self.ik_answers['solved' if len(msg.position) else 'empty'] += 1
            if not finite_array(msg.position):
                self.bad('ik_solution', str(list(msg.position)))

        def on_markers(self, msg) -> None:
            self.received['markers'] += 1
            for m in msg.markers:
                numbers = [m.pose.position.x, m.pose.position.y, m.pose.position.z,
                           m.pose.orientation.w, m.scale.x, m.scale.y, m.scale.z]
                numbers += [c for pt in m.points for c in (pt.x, pt.y, pt.z)]
                if not finite_array(numbers):
                    self.bad('markers', f'marker {m.id}')

        def on_diagnostics(self, msg) -> None:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics[status.name] = values
                for key, value in values.items():
                    try:
                        number = float(value)
                    except ValueError:
                        continue
                    if not math.isfinite(number):
                        self.bad('/diagnostics', f'{status.name} {key} = {value}')

        # ------------------------------------------------------------------ actions
        def act(self) -> None:
            now = self.now_ns
            if now < self.wrench_until_ns and now % (5 * PERIOD_NS) == 0:
                self.send_wrench(self.wrench, now)
            if self.ik_target is not None and now < self.next_action_ns + 30 * S:
                # an operator waits until the arm has arrived (at rest for 0.5 s; at most 30 s)
                resting = self.rest_since_ns is not None and now - self.rest_since_ns >= S // 2
                if now < self.next_action_ns or not resting:
                    return
            if now < self.next_action_ns:
                return
            rng = self.rng
            if self.ik_target is not None and controller.mode == 'joint':
                x, y = self.tip(self.last_q)
                error = math.hypot(x - self.ik_target[0], y - self.ik_target[1])
                self.tracking_errors.append(error)
                if error >= 1e-3 and self.first_miss_ns is None:
                    self.first_miss_ns = now
            self.ik_target = None
            self.next_action_ns = now + rng.choice((3, 4, 5, 6)) * S
            action = rng.choices(('ik_reachable', 'ik_unreachable', 'ik_ahead', 'wrench',
                                  'pose', 'mode', 'invalid'),
                                 weights=(30, 8, 6, 12, 12, 10, 12))[0]
            self.actions[action] += 1
            if action == 'ik_reachable':
                if controller.mode != 'joint':
                    self.set_mode('joint')
                target = self.reachable_point()
                self.send_ik(target, 0)
                self.ik_target = target
                self.next_action_ns = now + S  # then as soon as the arm has arrived
            elif action == 'ik_unreachable':
                r = rng.choice((rng.uniform(1.85, 3.0), rng.uniform(0.0, 0.15)))
                a = rng.uniform(-math.pi, math.pi)
                self.send_ik((r * math.cos(a), r * math.sin(a)), 0)
            elif action == 'ik_ahead':
                self.send_ik(self.reachable_point(), now + rng.randint(1, 150) * PERIOD_NS)
            elif action == 'wrench':
                if controller.mode != 'wrench':
                    self.set_mode('wrench')
                f = rng.uniform(0.0, 20.0)
                a = rng.uniform(-math.pi, math.pi)
                self.wrench = (f * math.cos(a), f * math.sin(a))
                self.wrench_until_ns = now + rng.randint(1, 3) * S
                self.send_wrench(self.wrench, now)
            elif action == 'pose':
                if controller.mode != 'cartesian':
                    self.set_mode('cartesian')
                if rng.random() < 0.8:
                    target = self.reachable_point()
                else:
                    a = rng.uniform(-math.pi, math.pi)
                    target = (2.5 * math.cos(a), 2.5 * math.sin(a))
                self.send_pose(target, 0)
            elif action == 'mode':
                self.set_mode(rng.choice(('joint', 'wrench', 'cartesian')))
            else:
                self.send_invalid(now)

        def tip(self, q) -> tuple[float, float]:
            x, y = forward_kinematics(arm, q)
            return float(x), float(y)

        def reachable_point(self) -> tuple[float, float]:
            r = self.rng.uniform(arm.reach_min + 0.1, arm.reach_max - 0.1)
            a = self.rng.uniform(-math.pi, math.pi)
            return r * math.cos(a), r * math.sin(a)

        def set_mode(self, mode: str) -> None:
            result = controller.set_parameters([Parameter('mode', value=mode)])[0]
            if not result.successful:
                raise RuntimeError(f'mode {mode} rejected: {result.reason}')

        def stamp(self, ns: int):
            from builtin_interfaces.msg import Time
            return Time(sec=ns // S, nanosec=ns % S) if ns >= 0 else Time(sec=-1)

        def send_ik(self, xy, stamp_ns: int, frame: str = 'base_link') -> None:
            msg = PoseStamped()
            msg.header.stamp = self.stamp(stamp_ns)
            msg.header.frame_id = frame
            msg.pose.position.x, msg.pose.position.y = xy
            msg.pose.orientation.w = 1.0
            self.ik_pub.publish(msg)

        def send_wrench(self, force, stamp_ns: int, frame: str = 'base_link',
                        torque_z: float = 0.0) -> None:
            msg = WrenchStamped()
            msg.header.stamp = self.stamp(stamp_ns)
            msg.header.frame_id = frame
            msg.wrench.force.x, msg.wrench.force.y = force
            msg.wrench.torque.z = torque_z
            self.wrench_pub.publish(msg)

        def send_pose(self, xy, stamp_ns: int) -> None:
            msg = PoseStamped()
            msg.header.stamp = self.stamp(stamp_ns)
            msg.header.frame_id = 'base_link'
            msg.pose.position.x, msg.pose.position.y = xy
            self.pose_pub.publish(msg)

        def send_invalid(self, now: int) -> None:
            rng = self.rng
            kind = rng.choice(('ik_nan', 'ik_frame', 'ik_far_future', 'wrench_frame',
                               'wrench_torque', 'pose_nan', 'pose_stale', 'state_names',
                               'state_nan'))
            self.invalid_sent[kind] += 1
            value = rng.uniform(-1.0, 1.0)  # every bad message carries its own numbers
            exp = self.expected_rejections
            if kind == 'ik_nan':
                self.send_ik((float('nan'), value), 0)
                exp['kinematics'] += 1
            elif kind == 'ik_frame':
                self.send_ik((1.0, value), 0, frame='map')
                exp['kinematics'] += 1
            elif kind == 'ik_far_future':
                self.send_ik((1.0, value), now + 7200 * S + rng.randint(0, S))
                exp['kinematics'] += 1
            elif kind == 'wrench_frame':  # both the controller and the kinematics node see it
                self.send_wrench((value, 1.0), 0, frame='world')
                exp['torque_controller'] += 1
                exp['kinematics'] += 1
            elif kind == 'wrench_torque':  # the kinematics node only draws it: accepted there
                self.send_wrench((value, 1.0), 0, torque_z=value or 1.0)
                exp['torque_controller'] += 1
            elif kind == 'pose_nan':
                self.send_pose((value, float('inf')), 0)
                exp['torque_controller'] += 1
            elif kind == 'pose_stale':
                self.send_pose((1.0, value), max(now - 10 * S - rng.randint(0, S), 1))
                exp['torque_controller'] += 1
            else:  # joint_states the simulator never sends: both its listeners reject them
                state = JointState()
                state.header.stamp = self.stamp(now)
                state.header.frame_id = INVALID_FRAME  # (not checked by the nodes)
                if kind == 'state_names':
                    state.name, state.position = ['joint1', 'elbow'], [value, 0.0]
                else:
                    state.name, state.position = ['joint1', 'joint2'], [float('nan'), value]
                state.velocity = [0.0, 0.0]
                self.bad_state_pub.publish(state)
                exp['torque_controller'] += 1
                exp['kinematics'] += 1

    driver = Driver()
    # 'shipped': what the executables spin (make_executor's default, $ARM2R_EXECUTOR)
    executor = make_executor(context, None if executor_kind == 'shipped' else executor_kind)
    for node in (dynamics, kinematics, controller, driver):
        executor.add_node(node)
    return executor, (dynamics, kinematics, controller), driver


def run(args) -> int:
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    failures: list[str] = []
    windows: list[dict[str, Any]] = []
    executor = None
    nodes: tuple = ()
    driver = None
    rss_start = rss_kib()
    executor_name = '?'
    start_ns = sim_end_ns = 0
    wall_start = time.monotonic()
    loop_wall = 0.0
    try:
        executor, nodes, driver = build(context, args.executor, args.seed)
        executor_name = type(executor).__name__
        dynamics, kinematics, controller = nodes
        # Warm-up: discovery matched and the loop running.
        deadline = time.monotonic() + 30.0
        while driver.received['commands'] < 10:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('the loop did not start within 30 s')
        rss_start = rss_kib()
        start_ns = dynamics.sim_time_ns
        end_ns = start_ns + round(args.sim_seconds * S)
        window_ns = round(args.window * S)
        mark_wall, mark_ns = time.monotonic(), start_ns
        loop_start = time.monotonic()
        next_window = start_ns + window_ns
        print(f'soak: {args.sim_seconds:.0f} s of sim time in lockstep, {executor_name} '
              f'({args.executor}), seed {args.seed}; RSS at start {rss_start / 1024:.1f} MiB',
              flush=True)
        while dynamics.sim_time_ns < end_ns:
            executor.spin_once(timeout_sec=0.1)
            t = dynamics.sim_time_ns
            if t >= next_window or t >= end_ns:
                now = time.monotonic()
                cycles = (t - mark_ns) // PERIOD_NS
                windows.append({
                    'sim_end_s': (t - start_ns) / S, 'wall_s': now - mark_wall,
                    'cycles': cycles, 'cycles_per_s': cycles / (now - mark_wall),
                    'rss_kib': rss_kib(),
                    'ik_answers': sum(driver.ik_answers.values()),
                    'rejected': sum(n.diagnostics.rejected_total for n in nodes),
                    'non_finite': len(driver.non_finite),
                })
                w = windows[-1]
                print(f'  window {len(windows):2d}: sim {w["sim_end_s"]:7.0f} s, '
                      f'{w["cycles_per_s"]:6.0f} cycles/s, RSS {w["rss_kib"] / 1024:6.1f} MiB, '
                      f'rejected {w["rejected"]}', flush=True)
                mark_wall, mark_ns = now, t
                next_window += window_ns
        loop_wall = time.monotonic() - loop_start
        sim_end_ns = dynamics.sim_time_ns
        # Pause the simulator (through its service), then take the last /diagnostics (1 Hz).
        from std_srvs.srv import SetBool
        future = driver.pause_client.call_async(SetBool.Request(data=True))
        while not future.done():
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 2.5
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        rss_end = rss_kib()
    except Exception:  # a node callback raised: that is a finding, report it
        failures.append('exception: ' + traceback.format_exc())
        rss_end = rss_kib()
        loop_wall = loop_wall or time.monotonic() - wall_start
    wall_total = time.monotonic() - wall_start

    report: dict[str, Any] = {'windows': windows, 'failures': failures}
    if driver is not None and nodes:
        dynamics, kinematics, controller = nodes
        names = {'dynamics': dynamics, 'kinematics': kinematics,
                 'torque_controller': controller}
        rejected = {k: n.diagnostics.rejected_total for k, n in names.items()}
        reasons = {k: len(n.diagnostics.rejections) for k, n in names.items()}
        diag = {k: driver.diagnostics.get(n.get_fully_qualified_name(), {})
                for k, n in names.items()}
        internal = {k: int(diag[k].get('internal_errors', '0') or 0) for k in names}
        for k in names:
            if rejected[k] != driver.expected_rejections[k]:
                failures.append(f'{k}: {rejected[k]} inputs rejected, '
                                f'{driver.expected_rejections[k]} sent to be rejected')
            reported = diag[k].get('rejected_inputs')
            if reported is not None and int(reported) != rejected[k]:
                failures.append(f'{k}: /diagnostics says {reported} rejected, counted '
                                f'{rejected[k]}')
            if internal[k]:
                failures.append(f'{k}: {internal[k]} internal errors')
        if driver.non_finite:
            failures.append(f'{len(driver.non_finite)} non-finite values: '
                            f'{driver.non_finite[:5]}')
        missed = [e for e in driver.tracking_errors if e >= 1e-3]
        if missed:
            failures.append(f'{len(missed)} of {len(driver.tracking_errors)} reachable IK targets '
                            f'not reached (tip within 1 mm, at rest, within 31 s); the first at '
                            f'sim {(driver.first_miss_ns - start_ns) / S:.0f} s')
        periods = int(diag['dynamics'].get('publish_periods', 0) or 0)
        commands = int(diag['dynamics'].get('commands', 0) or 0)
        rates = [w['cycles_per_s'] for w in windows]
        full = [w for w in windows if w['cycles'] >= 0.99 * args.window * S / PERIOD_NS]
        full_rates = [w['cycles_per_s'] for w in full] or rates
        median = statistics.median(full_rates) if full_rates else float('nan')
        tracking = sorted(driver.tracking_errors)
        sim_end_ns = sim_end_ns or dynamics.sim_time_ns
        sim_done = (sim_end_ns - start_ns) / S
        report.update({
            'sim_seconds': sim_done,
            'wall_seconds_loop': loop_wall,
            'wall_seconds_total': wall_total,
            'executor': f'{executor_name} ({args.executor})',
            'seed': args.seed,
            'cycles': (sim_end_ns - start_ns) // PERIOD_NS,
            'cycles_per_wall_s': sim_done * 100 / loop_wall if loop_wall > 0 else None,
            'rate_median': median,
            'rate_min_over_median': min(full_rates) / median if full_rates else None,
            'rate_max_over_median': max(full_rates) / median if full_rates else None,
            'rss_start_kib': rss_start,
            'rss_end_kib': rss_end,
            'rss_growth_kib': rss_end - rss_start,
            'rss_growth_after_first_window_kib': rss_end - windows[0]['rss_kib']
            if windows else None,
            'messages_received': dict(driver.received),
            'actions': dict(driver.actions),
            'invalid_sent': dict(driver.invalid_sent),
            'expected_rejections': dict(driver.expected_rejections),
            'rejected_inputs': rejected,
            'distinct_rejection_reasons': reasons,
            'internal_errors': internal,
            'ik_answers': dict(driver.ik_answers),
            'ik_tracking_error_m': {
                'n': len(tracking),
                'reached_within_1mm': sum(e < 1e-3 for e in tracking),
                'median': statistics.median(tracking) if tracking else None,
                'p95': tracking[int(0.95 * (len(tracking) - 1))] if tracking else None,
                'max': tracking[-1] if tracking else None},
            'watchdog_trips': diag['dynamics'].get('watchdog_trips'),
            'sim_commands': commands,
            'sim_periods': periods,
            'periods_without_command': periods - commands,
            # Answers later than lockstep_timeout (wall): the period was integrated without them.
            'lockstep_timeouts': diag['dynamics'].get('lockstep_timeouts'),
            'non_finite': driver.non_finite,
            'machine': {'python': sys.version.split()[0], 'platform': platform.platform(),
                        'cpus': os.cpu_count()},
        })
        print_table(report)
    for node in [*nodes, *([driver] if driver else [])]:
        node.destroy_node()
    if executor is not None:
        executor.shutdown()
    rclpy.try_shutdown(context=context)
    report['failures'] = failures
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, 'w') as f:
        json.dump(report, f, indent=2, default=str)
    print(f'wrote {args.out}')
    if failures:
        print('SOAK FAILED:\n  ' + '\n  '.join(failures))
        return 1
    print('soak: all checks passed')
    return 0


def print_table(r: dict[str, Any]) -> None:
    mib = 1024.0
    rows = [
        ('simulated time', f'{r["sim_seconds"]:.0f} s ({r["cycles"]} lockstep cycles)'),
        ('wall time', f'{r["wall_seconds_loop"]:.0f} s loop, {r["wall_seconds_total"]:.0f} s '
                      f'total ({r["executor"]})'),
        ('speed', f'{r["cycles_per_wall_s"]:.0f} cycles/s = '
                  f'{r["cycles_per_wall_s"] / 100:.1f}x real time'),
        ('rate per 5 min window', f'median {r["rate_median"]:.0f} cycles/s, min '
                                  f'{r["rate_min_over_median"]:.2f}x, max '
                                  f'{r["rate_max_over_median"]:.2f}x the median'),
        ('RSS start / end', f'{r["rss_start_kib"] / mib:.1f} / {r["rss_end_kib"] / mib:.1f} MiB'),
        ('RSS growth', f'{r["rss_growth_kib"] / mib:+.2f} MiB in total, '
                       f'{(r["rss_growth_after_first_window_kib"] or 0) / mib:+.2f} MiB after '
                       'the first window'),
        ('non-finite values', str(len(r['non_finite']))),
        ('messages checked', ', '.join(f'{k} {v}' for k, v in r['messages_received'].items())),
        ('actions', ', '.join(f'{k} {v}' for k, v in sorted(r['actions'].items()))),
        ('rejected / sent to reject', ', '.join(
            f'{k} {r["rejected_inputs"][k]}/{r["expected_rejections"].get(k, 0)}'
            for k in r['rejected_inputs'])),
        ('distinct rejection reasons', ', '.join(
            f'{k} {v}' for k, v in r['distinct_rejection_reasons'].items())),
        ('internal errors', ', '.join(f'{k} {v}' for k, v in r['internal_errors'].items())),
        ('IK answers', ', '.join(f'{k} {v}' for k, v in r['ik_answers'].items())),
        ('IK targets in joint mode', 'n {n}, reached (< 1 mm, at rest) {reached_within_1mm}; '
                                     'tip error median {median}, p95 {p95}, max {max} m'.format(
            **{k: (f'{v:.2g}' if isinstance(v, float) else v)
               for k, v in r['ik_tracking_error_m'].items()})),
        ('watchdog trips', str(r['watchdog_trips'])),
        ('sim commands / periods', f'{r["sim_commands"]} / {r["sim_periods"]}; lockstep '
                                   f'timeouts (late answers) {r["lockstep_timeouts"]}'),
    ]
    width = max(len(k) for k, _ in rows)
    print('\n' + '-' * 100)
    for k, v in rows:
        print(f'{k:<{width}}  {v}')
    print('-' * 100)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--sim-seconds', type=float, default=3600.0)
    parser.add_argument('--window', type=float, default=300.0, help='sim seconds per window')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--executor', choices=('shipped', 'single', 'events'), default='shipped',
                        help='shipped: arm2r.ros.common.make_executor() as the executables')
    parser.add_argument('--out', default=os.path.join(ROOT, 'out', 'soak.json'))
    args = parser.parse_args(argv)
    with private_domain() as env:
        os.environ.update(env)
        return run(args)


if __name__ == '__main__':
    sys.exit(main())
