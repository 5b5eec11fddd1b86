"""~/joint_trajectory from outside: the simulator (lockstep) and the torque controller as
separate executables, this process publishing trajectory_msgs/JointTrajectory and watching.

The bar of issue 12: a 5-point trajectory over 4 s (positions and velocities: cubic) tracked
with a joint error of at most 2 mrad during the motion and 0.1 mrad at the end, with the
default gains; bad trajectories rejected with their reasons in /diagnostics; a trajectory the
arm cannot follow aborted (path tolerance) to a hold, a WARN naming the reason. The reference
is interpolated here by hand (cubic Hermite between the knots), not by arm2r.trajectory.
"""

from __future__ import annotations

import math

import pytest
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import call_service, spin_until
from std_srvs.srv import SetBool
from test_faults import S, Observer, Process, level, resting, start_sim, wait
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from arm2r.ros.common import ns_to_stamp

STARTUP_S = 60.0
Q0 = (0.3, 0.9)
#: (time_from_start s, positions rad, velocities rad/s), in the arm's joint order.
POINTS = [(0.8 * (k + 1), (0.3 + 0.25 * math.sin(k + 1), 0.9 - 0.2 * (k + 1)),
           (0.0, 0.0) if k == 4 else (0.06 * math.cos(k + 1), -0.2)) for k in range(5)]


@pytest.fixture
def processes(tmp_path):
    """Start arm2r executables (test_faults.Process); each is stopped (SIGINT) at the end."""
    started: list[Process] = []

    def start(module: str, ns: str, *params: str) -> Process:
        started.append(Process(module, ns, tmp_path, *params))
        return started[-1]

    yield start
    for process in started:
        process.stop()


def hermite(knots, t: float) -> tuple[float, float]:
    """Cubic Hermite through (time s, q, qd) knots; before / after them the end positions."""
    if t <= knots[0][0]:
        return knots[0][1]
    for (ta, qa, va), (tb, qb, vb) in zip(knots, knots[1:], strict=False):
        if t <= tb:
            h, s = tb - ta, (t - ta) / (tb - ta)
            h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
            h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
            return tuple(h00 * qa[j] + h10 * h * va[j] + h01 * qb[j] + h11 * h * vb[j]
                         for j in (0, 1))
    return knots[-1][1]


def trajectory(points, names=('joint1', 'joint2'), start_ns: int = 0) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = ns_to_stamp(start_ns)
    for t, q, v, *effort in points:
        msg.points.append(JointTrajectoryPoint(
            positions=list(q), velocities=list(v), effort=list(effort[0]) if effort else [],
            time_from_start=Duration(sec=int(t), nanosec=round((t - int(t)) * 1e9))))
    return msg


class Arm:
    """The simulator (lockstep) and the controller as processes; the observer; the publisher."""

    def __init__(self, executor, ros_context, processes, ns: str, *controller: str) -> None:
        self.executor = executor
        self.ns = ns
        start_sim(processes, ns, 'lockstep:=true', 'lockstep_timeout:=5.0',
                  f'initial_positions:=[{Q0[0]}, {Q0[1]}]')
        processes('arm2r.ros.torque_controller_node', ns, 'use_sim_time:=true', *controller)
        self.observer = Observer(ros_context, ns)
        self.pub = self.observer.create_publisher(
            JointTrajectory, f'{ns}/torque_controller/joint_trajectory',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        executor.add_node(self.observer)
        wait(executor, lambda: self.pub.get_subscription_count() >= 1
             and self.observer.target_pub.get_subscription_count() >= 1
             and len(self.observer.commands) > 10, STARTUP_S, 'the nodes to start and match')
        # Whatever the simulator did before the controller answered, the arm rests at Q0.
        self.observer.target(*Q0)
        wait(executor, lambda: resting(self.observer.states)
             and max(abs(a - b) for a, b in zip(self.observer.states[-1][1], Q0,
                                                strict=True)) < 1e-6, 30.0, 'the arm at Q0')

    def diagnostic(self) -> dict | None:
        return self.observer.last_diagnostic('torque_controller')

    def seen(self, mark: int = 0) -> str:
        """For a failure message: the controller's /diagnostics statuses from index ``mark``
        (level and message of each, the values of the last) and the last joint state."""
        mine = [s for s in self.observer.diagnostics[mark:]
                if s.name == f'{self.ns}/torque_controller']
        told = [(level(s.level), s.message) for s in mine][-10:]
        last = {kv.key: kv.value for kv in mine[-1].values} if mine else None
        states = self.observer.states
        return f'{len(mine)} statuses, the last ones {told}, the last values {last}; ' \
            f'last joint state {states[-1][:3] if states else None}'


@pytest.mark.parametrize('kind', ['single', 'events'])
def test_a_5_point_trajectory_is_tracked_to_2_mrad_and_bad_ones_are_rejected(
        executor, ros_context, processes, monkeypatch, kind):
    monkeypatch.setenv('ARM2R_EXECUTOR', kind)
    arm = Arm(executor, ros_context, processes, f'/jt_{kind}')
    observer = arm.observer
    bad = {
        'unknown': (trajectory(POINTS, names=('joint1', 'elbow')),
                    "joint names ['joint1', 'elbow'] do not match joint_names"),
        'times': (trajectory([POINTS[1], POINTS[0]]), 'time_from_start does not increase'),
        'nan': (trajectory([(1.0, (math.nan, 0.9), (0.0, 0.0))]), 'nan'),
        'lengths': (trajectory([(1.0, (0.3, 0.9, 0.1), (0.0, 0.0))]),
                    'point 0 has 3 positions for 2 joints'),
        'effort': (trajectory([(1.0, Q0, (0.0, 0.0), (1.0, 1.0))]), 'effort is not supported'),
    }
    for msg, _ in bad.values():
        arm.pub.publish(msg)

    def all_rejected() -> bool:
        d = arm.diagnostic()
        if d is None:
            return False
        reasons = [v.lower() for k, v in d.items() if k.startswith('last[~/joint_trajectory')]
        return all(any(want.lower() in r for r in reasons) for _, want in bad.values())

    wait(arm.executor, all_rejected, 20.0, 'the five rejections in /diagnostics')
    assert arm.diagnostic()['trajectory'] == 'none'

    # Starts 0.3 s after the latest state (the arm at rest at Q0 until then). The lockstep
    # loop covers 0.3 s of sim time in a few ms of wall time, so the simulator is paused while
    # the trajectory travels: it must arrive before its start, as a client's would.
    pause = arm.observer.create_client(SetBool, f'{arm.ns}/dynamics/pause')
    assert call_service(arm.executor, pause, SetBool.Request(data=True)).success
    spin_until(arm.executor, lambda: False, 0.3)  # the states already in flight arrive
    start_ns = observer.states[-1][0] + 3 * S // 10
    # Joint names in the other order (matched by name).
    arm.pub.publish(trajectory([(t, q[::-1], v[::-1]) for t, q, v in POINTS],
                               names=('joint2', 'joint1'), start_ns=start_ns))
    spin_until(arm.executor, lambda: False, 1.0)  # delivered to the matched controller
    assert call_service(arm.executor, pause, SetBool.Request(data=False)).success
    wait(arm.executor, lambda: observer.states[-1][0] >= start_ns + 5 * S, 60.0,
         'five seconds of motion')
    at_start = [s for s in observer.states if s[0] == start_ns]
    assert at_start and at_start[0][2] == pytest.approx((0.0, 0.0), abs=1e-6)
    knots = [(0.0, at_start[0][1], (0.0, 0.0))] + list(POINTS)
    motion = [s for s in observer.states if start_ns <= s[0] <= start_ns + 4 * S]
    assert len(motion) >= 380  # 401 states of 10 ms: nearly all of them seen
    errors = [max(abs(r - q) for r, q in zip(hermite(knots, (t - start_ns) / S), pos,
                                             strict=True)) for t, pos, *_ in motion]
    assert max(errors) <= 2e-3, max(errors)
    end = [max(abs(a - b) for a, b in zip(pos, POINTS[-1][1], strict=True))
           for t, pos, *_ in observer.states if t >= start_ns + 4 * S]
    assert end and max(end) <= 1e-4, max(end)
    print(f'[{kind}] max joint error during the motion {max(errors) * 1e3:.4f} mrad over '
          f'{len(motion)} states, at and after the end {max(end) * 1e3:.5f} mrad')
    wait(arm.executor, lambda: arm.diagnostic()['trajectory'] == 'reached', 10.0, 'reached')
    assert arm.diagnostic()['__level__'] == level(DiagnosticStatus.OK)


def test_a_trajectory_the_arm_cannot_follow_is_aborted_to_a_hold_with_a_warn(
        executor, ros_context, processes):
    arm = Arm(executor, ros_context, processes, '/jt_abort', 'path_tolerance:=[0.05, 0.05]')
    observer = arm.observer
    mark = len(observer.diagnostics)
    # 1.5 rad in 0.1 s: far beyond max_effort, so the arm falls behind the reference.
    arm.pub.publish(trajectory([(0.1, (1.8, 0.9), (0.0, 0.0))]))

    def warnings() -> list[tuple[DiagnosticStatus, dict[str, str]]]:
        # Every status since the publish, not only the latest: the WARN is what the contract
        # promises, not that no other status (a graph ERROR, say) is the newest when we look.
        mine = [(s, {kv.key: kv.value for kv in s.values}) for s in observer.diagnostics[mark:]
                if s.name == f'{arm.ns}/torque_controller']
        return [(s, v) for s, v in mine if level(s.level) == level(DiagnosticStatus.WARN)
                and v['trajectory'].startswith('aborted at')]

    wait(arm.executor, warnings, 20.0,
         lambda: f'the abort WARN; statuses since the publish: {arm.seen(mark)}')
    status, values = warnings()[0]
    assert 'path tolerance exceeded: joint1 error' in status.message, status.message
    assert values['trajectory_aborts'] == '1', values
    # The defined stop: the arm holds where it was when the bound was crossed, short of 1.8.
    wait(arm.executor, lambda: resting(observer.states), 30.0, 'the arm at rest')
    q_rest = observer.states[-1][1]
    assert q_rest[0] < 1.0 and abs(q_rest[1] - 0.9) < 0.2
