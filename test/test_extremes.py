"""Physical extremes in closed loop: hard stops at full torque, singular poses in every controller
mode, tiny and huge arms within the parameter ranges.

The simulator (lockstep) and the controller run in one executor, wired as in bringup; a monitor
records every joint state and command. For every case:

* every published number is finite;
* saturation holds: |effort_i| <= tau_i_max in joint_states, |command_i| <= max_effort_i;
* the hard stops hold: q_min <= q <= q_max;
* no velocity blow-up, checked by energy: the mechanical energy E = T + V (written here from the
  model, not with arm2r.dynamics) can only come from the motors, so E_k <= E_0 + W_k with W_k the
  work of the applied torques, which is exact per publish period because the torque is held over
  the period: W += tau . (q_k - q_{k-1}). Friction and the stops only take energy out.
* where the physics says so, the arm comes to rest where it should (at the stops, at the target,
  stretched towards an unreachable target).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from helpers import fk_by_hand
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from arm2r.ros.dynamics_node import DynamicsNode
from arm2r.ros.torque_controller_node import TorqueControllerNode

S = 1_000_000_000
PI = math.pi
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
_namespaces = itertools.count()
DEFAULT_ARM = {'l1': 1.0, 'l2': 0.8, 'm1': 1.0, 'm2': 0.8, 'gravity': [0.0, -9.81],
               'tau1_max': 50.0, 'tau2_max': 25.0, 'q1_min': -2 * PI, 'q1_max': 2 * PI,
               'q2_min': -PI, 'q2_max': PI}


# --------------------------------------------------------------------------- the model, by hand

def mass_matrix(a: dict, q2: float) -> tuple[float, float, float]:
    l1, r1, r2, m1, m2, i1, i2 = a['l1'], a['r1'], a['r2'], a['m1'], a['m2'], a['I1'], a['I2']
    c2 = math.cos(q2)
    m11 = i1 + i2 + m1 * r1 ** 2 + m2 * (l1 ** 2 + r2 ** 2 + 2 * l1 * r2 * c2)
    m12 = i2 + m2 * (r2 ** 2 + l1 * r2 * c2)
    m22 = i2 + m2 * r2 ** 2
    return m11, m12, m22


def energy(a: dict, q, qd) -> float:
    """Kinetic + potential energy; V = -sum m g . p_com (zero at the base)."""
    m11, m12, m22 = mass_matrix(a, q[1])
    kinetic = 0.5 * (m11 * qd[0] ** 2 + 2 * m12 * qd[0] * qd[1] + m22 * qd[1] ** 2)
    gx, gy = a['gravity']
    c1, s1, c12, s12 = math.cos(q[0]), math.sin(q[0]), math.cos(q[0] + q[1]), \
        math.sin(q[0] + q[1])
    p1 = (a['r1'] * c1, a['r1'] * s1)
    p2 = (a['l1'] * c1 + a['r2'] * c12, a['l1'] * s1 + a['r2'] * s12)
    potential = -a['m1'] * (gx * p1[0] + gy * p1[1]) - a['m2'] * (gx * p2[0] + gy * p2[1])
    return kinetic + potential


def full_arm(arm: dict) -> dict:
    a = {**DEFAULT_ARM, **arm}
    a.setdefault('r1', a['l1'] / 2)
    a.setdefault('r2', a['l2'] / 2)
    a.setdefault('I1', a['m1'] * a['l1'] ** 2 / 12)
    a.setdefault('I2', a['m2'] * a['l2'] ** 2 / 12)
    return a


# --------------------------------------------------------------------------- cases

@dataclass
class Case:
    name: str
    q0: tuple[float, float]
    mode: str | None                    # None: no controller, the test commands torques
    arm: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)
    dynamics: dict[str, Any] = field(default_factory=dict)
    target: tuple[float, float] | None = None   # joint or pose target
    wrench: tuple[float, float] | None = None   # streamed every cycle
    torques: list[tuple[float, tuple[float, float]]] = field(default_factory=list)
    sim_s: float = 4.0
    rest_at: tuple[float, float] | None = None  # expected final q (at rest), tol rest_tol
    rest_tol: float = 0.01
    check_rest: bool = True
    tip_radius: float | None = None              # expected final |tip| (m), at rest


NARROW = {'q1_min': -1.0, 'q1_max': 1.0, 'q2_min': -1.2, 'q2_max': 1.2}
# A 1 mm, 1 g arm with 1 mN m motors, the default gains scaled by its inertia (x 1e-9: the same
# closed-loop bandwidth, ~10 rad/s, as the default arm).
TINY = {'l1': 1e-3, 'l2': 1e-3, 'm1': 1e-3, 'm2': 1e-3, 'tau1_max': 1e-3, 'tau2_max': 1e-3}
TINY_GAINS = {'kp': [1e-7, 5e-8], 'kd': [2.5e-8, 6e-9], 'max_effort': [1e-3, 1e-3],
              'cartesian_stiffness': [0.2, 0.2], 'cartesian_damping': [0.02, 0.02]}
# Its gravity pendulum time scale sqrt(l/g) is 10 ms: a 100 Hz loop cannot hold it (gravity
# compensation a whole period stale), so the tiny arm runs at 1 kHz with 0.1 ms physics steps.
TINY_SIM = {'dt': 1e-4, 'publish_rate': 1000.0}
# The largest arm in range (100 m, 10 t links, 100 m/s^2 gravity): gravity needs ~1.5e8 N m,
# the motors give 1e6: it falls, saturated.
HUGE = {'l1': 100.0, 'l2': 100.0, 'm1': 1e4, 'm2': 1e4, 'tau1_max': 1e6, 'tau2_max': 1e6,
        'gravity': [0.0, -100.0]}
HUGE_GAINS = {'kp': [1e5, 1e5], 'kd': [1e4, 1e4], 'max_effort': [1e6, 1e6]}
# A 10 m, 100 kg arm the motors can hold, with the stiffest gains in range.
BIG = {'l1': 10.0, 'l2': 8.0, 'm1': 100.0, 'm2': 80.0, 'tau1_max': 1e6, 'tau2_max': 1e6,
       'b1': 1e3, 'b2': 5e2}
BIG_GAINS = {'kp': [1e5, 5e4], 'kd': [1e4, 5e3], 'max_effort': [1e6, 1e6]}

CASES = [
    Case('stops_rk4', (0.0, 0.0), None, arm=NARROW,
         torques=[(0.0, (1e12, 1e12)), (3.0, (-1e12, -1e12))], sim_s=6.0,
         rest_at=(-1.0, -1.2), rest_tol=0.0),  # BUG-3 in /work/notes/BUGS.md
    Case('stops_symplectic', (0.0, 0.0), None, arm=NARROW,
         dynamics={'integrator': 'symplectic_euler'},
         torques=[(0.0, (-1e300, 1e300)), (3.0, (1e300, -1e300))], sim_s=6.0,
         rest_at=(1.0, -1.2), rest_tol=0.0),
    Case('joint_hold_stretched', (0.3, 0.0), 'joint', rest_at=(0.3, 0.0), sim_s=2.0),
    Case('joint_stretched_to_folded_stop', (0.3, 0.0), 'joint', target=(-0.5, PI),
         rest_at=(-0.5, PI), sim_s=6.0),
    Case('joint_folded_to_stretched', (0.3, -PI), 'joint', target=(1.0, 0.0),
         rest_at=(1.0, 0.0), sim_s=6.0),
    Case('wrench_stretched_radial', (0.0, 0.0), 'wrench', wrench=(40.0, 0.0),
         rest_at=(0.0, 0.0), rest_tol=1e-6, sim_s=2.0),
    # Joint 1 pinned at its stop by J1^T F > 0; link 2 turns until it points along the force
    # (q1 + q2 = pi/2, where J2^T F = 0 and the equilibrium is stable).
    Case('wrench_stretched_tangential_into_stop', (0.0, 0.0), 'wrench', wrench=(0.0, 30.0),
         arm={'q1_max': 1.0, 'b1': 2.0, 'b2': 2.0}, rest_at=(1.0, PI / 2 - 1.0), rest_tol=1e-3,
         sim_s=8.0),
    Case('wrench_folded_towards_base', (0.3, PI), 'wrench', wrench=(-20.0, -5.0),
         check_rest=False, sim_s=3.0),
    Case('cartesian_target_beyond_reach', (0.3, 0.9), 'cartesian', target=(3.0, 1.0),
         arm={'b1': 0.5, 'b2': 0.5}, rest_at=(math.atan2(1.0, 3.0), 0.0), rest_tol=0.02,
         sim_s=8.0),
    Case('cartesian_target_at_the_base_folds', (0.3, 0.9), 'cartesian', target=(0.0, 0.0),
         arm={'b1': 0.5, 'b2': 0.5}, tip_radius=0.2, sim_s=6.0),  # |l1 - l2|: folded
    Case('tiny_joint_move', (0.3, 0.9), 'joint', arm=TINY, controller=TINY_GAINS,
         dynamics=TINY_SIM, target=(1.0, -0.5), rest_at=(1.0, -0.5), sim_s=3.0),
    Case('tiny_cartesian', (0.3, 0.9), 'cartesian', arm=TINY, controller=TINY_GAINS,
         dynamics=TINY_SIM, target=(1.2e-3, 0.8e-3), sim_s=3.0, check_rest=False),
    Case('huge_falls_saturated', (0.3, 0.9), 'joint', arm=HUGE, controller=HUGE_GAINS,
         sim_s=5.0, check_rest=False),
    Case('big_joint_move', (0.3, 0.9), 'joint', arm=BIG, controller=BIG_GAINS,
         target=(0.8, 0.2), rest_at=(0.8, 0.2), rest_tol=0.02, sim_s=8.0),
]


# --------------------------------------------------------------------------- the rig

class Driver(Node):
    """Records joint states and commands; plays the operator (targets, streamed wrench, raw
    torques when there is no controller), answering each joint state inside its callback."""

    def __init__(self, context, ns: str, case: Case) -> None:
        super().__init__(f'extremes_driver_{next(_namespaces)}', context=context)
        self.case = case
        self.states: list[tuple[int, tuple, tuple, tuple]] = []
        self.commands: list[tuple[float, float]] = []
        self.command_pub = None
        if case.mode is None:
            self.command_pub = self.create_publisher(
                Float64MultiArray, f'{ns}/effort_controller/commands', RELIABLE)
        else:
            self.create_subscription(Float64MultiArray, f'{ns}/effort_controller/commands',
                                     lambda m: self.commands.append(tuple(m.data)), RELIABLE)
        self.wrench_pub = self.create_publisher(
            WrenchStamped, f'{ns}/torque_controller/target_wrench', RELIABLE)
        self.joints_pub = self.create_publisher(
            JointState, f'{ns}/torque_controller/target_joints', RELIABLE)
        self.pose_pub = self.create_publisher(
            PoseStamped, f'{ns}/torque_controller/target_pose', RELIABLE)
        self.create_subscription(JointState, f'{ns}/joint_states', self._on_state, RELIABLE)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * S + msg.header.stamp.nanosec
        self.states.append((stamp, tuple(msg.position), tuple(msg.velocity), tuple(msg.effort)))
        case = self.case
        if self.command_pub is not None:
            elapsed = stamp - self.states[0][0]
            tau = next(t for start, t in reversed(case.torques) if elapsed >= start * S)
            self.command_pub.publish(Float64MultiArray(data=list(tau)))
        if case.wrench is not None:
            w = WrenchStamped()
            w.header.stamp = msg.header.stamp
            w.header.frame_id = 'base_link'
            w.wrench.force.x, w.wrench.force.y = case.wrench
            self.wrench_pub.publish(w)

    def send_target(self) -> None:
        case = self.case
        if case.target is None or case.mode not in ('joint', 'cartesian'):
            return
        if case.mode == 'joint':
            self.joints_pub.publish(JointState(name=['joint1', 'joint2'],
                                               position=list(case.target)))
        else:
            p = PoseStamped()
            p.header.frame_id = 'base_link'
            p.pose.position.x, p.pose.position.y = case.target
            self.pose_pub.publish(p)


def overrides(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def run_case(executor, ros_context, case: Case):
    ns = f'/extremes_{next(_namespaces)}'
    arm = {**DEFAULT_ARM, **case.arm}
    # Nothing moves before the loop is closed: a lockstep timeout no start-up reaches, then a
    # ~/reset (which publishes the initial state again) once everyone is matched, then the
    # ordinary 0.05 s timeout so a missing command can never stall the run.
    dyn = DynamicsNode(context=ros_context, namespace=ns, parameter_overrides=overrides({
        **arm, 'lockstep': True, 'lockstep_timeout': 60.0,
        'initial_positions': list(case.q0), **case.dynamics}))
    nodes: list[Node] = [dyn]
    controller = None
    if case.mode is not None:
        controller = TorqueControllerNode(context=ros_context, namespace=ns,
                                          parameter_overrides=overrides({
                                              **arm, 'use_sim_time': True, 'mode': case.mode,
                                              **case.controller}))
        nodes.append(controller)
    driver = Driver(ros_context, ns, case)
    nodes.append(driver)
    reset = driver.create_client(Trigger, f'{ns}/dynamics/reset')
    for node in nodes:
        executor.add_node(node)
    targets = [driver.joints_pub, driver.pose_pub, driver.wrench_pub] if controller else []
    assert spin_until(executor, lambda: dyn.count_subscribers(f'{ns}/joint_states')
                      >= (2 if controller else 1)
                      and all(p.get_subscription_count() >= 1 for p in targets)
                      and dyn.count_publishers(f'{ns}/effort_controller/commands') >= 1
                      and reset.service_is_ready(), 10.0)
    driver.send_target()
    if controller is not None and case.target is not None:
        assert spin_until(executor, lambda: controller.pending_targets >= 1, 5.0)
    driver.states.clear()
    future = reset.call_async(Trigger.Request())
    assert spin_until(executor, future.done, 10.0) and future.result().success
    assert dyn.set_parameters([Parameter('lockstep_timeout', value=0.05)])[0].successful
    end = dyn.sim_time_ns + round(case.sim_s * S)
    assert spin_until(executor, lambda: dyn.sim_time_ns >= end or dyn.paused, 120.0)
    return arm, dyn, controller, driver


# --------------------------------------------------------------------------- the checks

@pytest.mark.parametrize('case', CASES, ids=[c.name for c in CASES])
def test_extreme_case_stays_physical(executor, ros_context, case):
    arm, dyn, controller, driver = run_case(executor, ros_context, case)
    a = full_arm(arm)
    states = driver.states
    assert not dyn.paused, 'the simulator stopped (non-finite state)'
    rate = case.dynamics.get('publish_rate', 100.0)
    assert len(states) >= case.sim_s * rate * 0.9
    for stamp, q, qd, effort in states:
        values = (*q, *qd, *effort)
        assert all(math.isfinite(v) for v in values), (stamp, values)
        assert abs(effort[0]) <= a['tau1_max'] and abs(effort[1]) <= a['tau2_max'], effort
        assert a['q1_min'] <= q[0] <= a['q1_max'] and a['q2_min'] <= q[1] <= a['q2_max'], q
    if controller is not None:
        limit = case.controller.get('max_effort', [50.0, 25.0])
        assert driver.commands, 'no command'
        for c in driver.commands:
            assert all(math.isfinite(v) for v in c) and abs(c[0]) <= limit[0] \
                and abs(c[1]) <= limit[1], c
        assert controller.internal_errors == 0
    # Energy: E_k <= E_0 + W_k (motors are the only source).
    e0 = energy(a, states[0][1], states[0][2])
    work = 0.0
    worst = -math.inf
    scale = abs(e0) + 1e-30
    for prev, cur in zip(states[:-1], states[1:], strict=True):
        work += cur[3][0] * (cur[1][0] - prev[1][0]) + cur[3][1] * (cur[1][1] - prev[1][1])
        excess = energy(a, cur[1], cur[2]) - e0 - work
        scale = max(scale, abs(work), abs(energy(a, cur[1], cur[2])))
        worst = max(worst, excess)
    vmax = max(max(abs(v) for v in s[2]) for s in states)
    print(f'{case.name}: {len(states)} states, max |qd| {vmax:.3g} rad/s, energy excess over '
          f'motor work {worst:.3g} J (scale {scale:.3g} J)')
    assert worst <= 1e-6 * scale, f'energy gained beyond the motor work: {worst} J'
    # The published velocity is the derivative of the published position: over the last
    # second, the displacement equals the (trapezoid) integral of the velocity.
    tail = states[-int(rate) - 1:]
    period = (tail[1][0] - tail[0][0]) * 1e-9
    for j in (0, 1):
        moved = tail[-1][1][j] - tail[0][1][j]
        integral = sum(0.5 * (a[2][j] + b[2][j]) * period
                       for a, b in zip(tail[:-1], tail[1:], strict=True))
        travel = sum(abs(s[2][j]) * period for s in tail)
        assert abs(moved - integral) <= 1e-4 + 0.01 * travel, (
            f'joint {j + 1}: moved {moved:.6g} rad in the last second, its published velocity '
            f'integrates to {integral:.6g} rad')
    if case.rest_at is not None and case.check_rest:
        q, qd = states[-1][1], states[-1][2]
        assert max(abs(v) for v in qd) <= max(0.02, case.rest_tol), f'not at rest: qd = {qd}'
        assert math.dist(q, case.rest_at) <= case.rest_tol, f'at {q}, expected {case.rest_at}'
    if case.tip_radius is not None:
        q, qd = states[-1][1], states[-1][2]
        assert max(abs(v) for v in qd) <= 0.02, f'not at rest: qd = {qd}'
        tip = fk_by_hand(a['l1'], a['l2'], q)
        assert abs(math.hypot(*tip) - case.tip_radius) <= 0.01, f'tip at {tip}'
    if case.name.startswith('stops'):
        # At the stops, at rest, exactly: the full saturated torque, nothing more.
        final_tau = case.torques[-1][1]
        expected = (math.copysign(a['tau1_max'], final_tau[0]),
                    math.copysign(a['tau2_max'], final_tau[1]))
        assert states[-1][3] == expected and states[-1][2] == (0.0, 0.0)
