"""The main job (``make demo``): the simulated arm driven through a scripted scenario.

``python -m arm2r.demo`` (``ros2 run arm2r demo``) runs, in one process with one executor, the
three nodes of :func:`arm2r.ros.bringup.build_nodes` on the default configuration, an
in-process bag recorder (:class:`arm2r.bag.tool.BagRecorder`) writing the whole run to
``<output>/demo.mcap``, and a driver node that plays the scenario of :func:`demo_steps` through
the nodes' ROS interfaces only:

* ``kinematics/ik_request`` (geometry_msgs/PoseStamped): Cartesian targets reached through IK
  in the controller's ``joint`` mode (the IK answer is wired to the controller's joint target by
  bringup); one target lies outside the workspace and must be refused, with its reason;
* ``torque_controller/target_wrench`` (geometry_msgs/WrenchStamped): a stream of force targets
  in ``wrench`` mode;
* ``torque_controller/target_pose`` (geometry_msgs/PoseStamped): Cartesian impedance targets in
  ``cartesian`` mode;
* the controller's ``mode`` through the standard ``torque_controller/set_parameters`` service;
* it reads ``joint_states``, ``kinematics/end_effector_pose`` and ``kinematics/ik_solution``
  (and ``/rosout`` for the kinematics node's reason when it refuses a target).

By default the simulator runs in lockstep (as fast as the closed loop goes, with a long
``lockstep_timeout`` and a deterministic start, see :meth:`ScenarioDriver.start_lockstep`, so
the printed numbers are the same on every run), isolated from other processes
(``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` unless that variable is set). ``--real-time`` runs it
free at real-time speed, visible to other processes, so the arm can be watched in RViz or
Foxglove (the kinematics node's ``kinematics/markers``).

At the end the demo plots the bag to ``<output>/demo.png`` (:func:`arm2r.bag.tool.plot_bag`)
and prints a table: per step reached / refused (with the reason) / held / pushed, the final
end-effector error in mm and the settling time (from the moment the target takes effect until
the error stays below 1 mm), the energy balance of the run (:func:`energy_balance`), the wall
time and the real-time factor. Exit code 0 only when every reachable target was reached within
1 mm, the pose was held within 1 mm, the push moved the arm along the force and the unreachable
target was refused.

Time: every input the driver sends is stamped with the sim time at which it takes effect (the
stamp rule of docs/NODES.md: a node holds a target until it processes the joint state with that
stamp). The driver's *now* is the stamp of the latest joint state it received; a reactive step
(``at=None``) starts ``STEP_GAP_S`` after the previous step ended, and its inputs are sent
``DEFAULT_LEAD_S`` before they take effect. A step with an explicit ``at`` (sim seconds) is
scheduled in advance; :mod:`arm2r.scenarios` uses that to preload a whole scenario while the
simulator is paused, which makes its bags replayable exactly.

The scenario is data: a list of step dataclasses (:class:`ReachTarget`, :class:`HoldPose`,
:class:`SetMode`, :class:`PushWrench`, :class:`ImpedanceTarget`) run by
:class:`ScenarioDriver`, which :mod:`arm2r.scenarios` reuses to record the scenario bags.
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

NS_PER_S = 1_000_000_000
#: A reached target is within this distance of the requested end-effector position (m).
TOLERANCE_M = 1e-3
#: A reactive step starts this long (sim time) after the previous step ended, so its inputs,
#: sent ``DEFAULT_LEAD_S`` ahead, reach the nodes before they process the joint state they are
#: stamped for, and the sim time at which a step starts does not depend on wall-clock timing.
STEP_GAP_S = 0.1
#: Wall seconds the lockstep simulator waits for the controller's answer before integrating
#: anyway: long, so a loaded machine cannot change what is simulated (every period is answered).
LOCKSTEP_TIMEOUT_S = 2.0
#: Lead (sim time) between the driver's now and the stamp of an input it sends.
DEFAULT_LEAD_S = 0.02
#: A reactive target counts as settled after its error stayed below tolerance this long (sim s).
SETTLE_WINDOW_S = 0.3

# Topics and services, relative to the namespace (docs/NODES.md).
JOINT_STATES = 'joint_states'
IK_REQUEST = 'kinematics/ik_request'
IK_SOLUTION = 'kinematics/ik_solution'
EE_POSE = 'kinematics/end_effector_pose'
EE_TWIST = 'kinematics/end_effector_twist'
TARGET_WRENCH = 'torque_controller/target_wrench'
TARGET_POSE = 'torque_controller/target_pose'
COMMANDS = 'effort_controller/commands'
CONTROLLER_SET_PARAMETERS = 'torque_controller/set_parameters'
DYNAMICS_GET_PARAMETERS = 'dynamics/get_parameters'
DYNAMICS_PAUSE = 'dynamics/pause'
DYNAMICS_STEP = 'dynamics/step'
FRAME = 'base_link'
MODES = ('joint', 'wrench', 'cartesian')

#: Topics the demo records: the closed loop, its inputs and the kinematics outputs.
RECORDED_TOPICS = (JOINT_STATES, '/clock', COMMANDS, IK_REQUEST, IK_SOLUTION, EE_POSE,
                   EE_TWIST, TARGET_WRENCH, TARGET_POSE)


# =============================================================================================
# The scenario as data


@dataclass(frozen=True)
class ReachTarget:
    """Move the end effector to (x, y) m in base_link through an IK request (``joint`` mode).

    ``reachable=False`` states the expectation that the kinematics node refuses the target.
    ``at``: sim time (s) at which the request takes effect; None = right after the previous step.
    ``timeout``: sim seconds allowed to settle within the tolerance.
    """

    name: str
    x: float
    y: float
    reachable: bool = True
    at: float | None = None
    timeout: float = 6.0


@dataclass(frozen=True)
class HoldPose:
    """Keep the current goal for ``duration`` sim seconds; measure the largest deviation."""

    name: str
    duration: float
    at: float | None = None


@dataclass(frozen=True)
class SetMode:
    """Switch the controller's ``mode`` (joint | wrench | cartesian) with set_parameters."""

    mode: str
    at: float | None = None

    @property
    def name(self) -> str:
        return f'mode {self.mode}'


@dataclass(frozen=True)
class PushWrench:
    """A stream of force targets (``wrench`` mode): ``phases`` of (fx N, fy N, duration s).

    One WrenchStamped every 1/``rate`` sim seconds within each phase; the stream ends with a
    zero force, then the step watches the arm for ``settle`` sim seconds (the controller falls
    back to holding the pose once the stream is older than its target_timeout).
    """

    name: str
    phases: tuple[tuple[float, float, float], ...]
    rate: float = 20.0
    settle: float = 1.5
    at: float | None = None

    @property
    def stream_duration(self) -> float:
        return sum(d for _, _, d in self.phases)

    @property
    def duration(self) -> float:
        return self.stream_duration + self.settle


@dataclass(frozen=True)
class ImpedanceTarget:
    """Cartesian impedance to (x, y) m (``cartesian`` mode) through ``target_pose``."""

    name: str
    x: float
    y: float
    at: float | None = None
    timeout: float = 6.0


Step = ReachTarget | HoldPose | SetMode | PushWrench | ImpedanceTarget


def demo_steps(home: tuple[float, float]) -> list[Step]:
    """The scripted scenario of ``make demo``; ``home`` = end-effector position at start (m).

    For the default arm (l1 = 1.0 m, l2 = 0.8 m: reach 0.2 .. 1.8 m).
    """
    return [
        ReachTarget('reach A', 1.2, 0.3),
        ReachTarget('reach B', 0.4, 1.1),
        ReachTarget('reach C', -0.6, 0.9),
        ReachTarget('unreachable D', 2.0, 0.5, reachable=False),
        HoldPose('hold C vs gravity', 1.0),
        SetMode('wrench'),
        PushWrench('push +x', ((2.0, 0.0, 0.3), (-2.0, 0.0, 0.3))),
        SetMode('cartesian'),
        ImpedanceTarget('impedance E', -0.35, 1.0),
        ImpedanceTarget('impedance F', -0.2, 1.1),
        SetMode('joint'),
        ReachTarget('home', home[0], home[1]),
    ]


def seconds_to_ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


def stamp_ns(stamp) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def step_inputs(step: Step, start_ns: int) -> list[tuple[int, str, Any]]:
    """The stamped messages a step sends: [(stamp_ns, topic, message)], in stamp order."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    from arm2r.ros.common import ns_to_stamp

    def pose(x: float, y: float, at_ns: int) -> PoseStamped:
        msg = PoseStamped()
        msg.header.stamp = ns_to_stamp(at_ns)
        msg.header.frame_id = FRAME
        msg.pose.position.x = float(x)
        msg.pose.position.y = float(y)
        msg.pose.orientation.w = 1.0
        return msg

    if isinstance(step, ReachTarget):
        return [(start_ns, IK_REQUEST, pose(step.x, step.y, start_ns))]
    if isinstance(step, ImpedanceTarget):
        return [(start_ns, TARGET_POSE, pose(step.x, step.y, start_ns))]
    if isinstance(step, PushWrench):
        out = []
        t_ns = start_ns
        period_ns = seconds_to_ns(1.0 / step.rate)
        forces = []
        for fx, fy, duration in step.phases:
            count = max(1, round(duration * step.rate))
            forces += [(fx, fy)] * count
        forces.append((0.0, 0.0))  # end the push: from here the arm only carries itself
        for fx, fy in forces:
            msg = WrenchStamped()
            msg.header.stamp = ns_to_stamp(t_ns)
            msg.header.frame_id = FRAME
            msg.wrench.force.x = float(fx)
            msg.wrench.force.y = float(fy)
            out.append((t_ns, TARGET_WRENCH, msg))
            t_ns += period_ns
        return out
    return []


# =============================================================================================
# Results


@dataclass
class StepResult:
    """Outcome of one step, as printed in the summary table."""

    name: str
    kind: str  # reach | refuse | hold | push | mode
    ok: bool
    result: str
    error_mm: float | None = None
    settling_s: float | None = None
    start_ns: int = 0
    end_ns: int = 0

    def row(self) -> tuple[str, str, str, str]:
        error = '' if self.error_mm is None else f'{self.error_mm:.4f}'
        settling = '' if self.settling_s is None else f'{self.settling_s:.2f}'
        return self.name, self.result, error, settling


class SettleTracker:
    """Tracks the end-effector error to a goal from ``start_ns`` on (sim time).

    ``inside_since_ns`` is the first stamp after which every error was below ``tolerance``
    (None while the last sample is outside); the settling time is measured from ``start_ns``.
    """

    def __init__(self, goal: tuple[float, float], start_ns: int,
                 tolerance: float = TOLERANCE_M) -> None:
        self.goal = goal
        self.start_ns = start_ns
        self.tolerance = tolerance
        self.last_error: float | None = None
        self.last_ns: int | None = None
        self.max_error = 0.0
        self.inside_since_ns: int | None = None

    def update(self, t_ns: int, x: float, y: float) -> None:
        if t_ns < self.start_ns:
            return
        error = math.hypot(x - self.goal[0], y - self.goal[1])
        self.last_error = error
        self.last_ns = t_ns
        self.max_error = max(self.max_error, error)
        if error >= self.tolerance:
            self.inside_since_ns = None
        elif self.inside_since_ns is None:
            self.inside_since_ns = t_ns

    def settled_for_ns(self) -> int:
        if self.inside_since_ns is None or self.last_ns is None:
            return 0
        return self.last_ns - self.inside_since_ns

    @property
    def settling_s(self) -> float | None:
        if self.inside_since_ns is None:
            return None
        return (self.inside_since_ns - self.start_ns) / NS_PER_S


@dataclass
class EnergyBalance:
    """Energy balance of a run from its joint states (J).

    ``work``: work of the applied joint torques, the sum over publish periods of
    tau . (q_k - q_{k-1}) (exact: the simulator holds the torque over each period and reports
    it in the effort of the joint state that ends the period). ``delta_energy``: change of
    kinetic + potential energy (core ``total_energy``). ``dissipated``: the friction power
    qd . friction(qd) integrated over each period (see :func:`energy_balance`).
    ``residual = work - delta_energy - dissipated``: what the simulator's integration error
    (plus the quadrature error, plus anything lost at a hard stop) leaves over.
    """

    work: float
    delta_energy: float
    dissipated: float
    samples: int
    gaps: int

    @property
    def residual(self) -> float:
        return self.work - self.delta_energy - self.dissipated

    @property
    def relative_residual(self) -> float:
        scale = abs(self.work) + abs(self.delta_energy) + abs(self.dissipated)
        return abs(self.residual) / scale if scale > 0 else 0.0


# Gauss-Legendre nodes and weights on [0, 1] (4 points: exact for polynomials of degree 7).
_GAUSS_NODES = 0.5 + 0.5 * np.array([-0.8611363115940526, -0.3399810435848563,
                                     0.3399810435848563, 0.8611363115940526])
_GAUSS_WEIGHTS = 0.5 * np.array([0.3478548451374538, 0.6521451548625461,
                                 0.6521451548625461, 0.3478548451374538])


def energy_balance(p, t_ns: np.ndarray, q: np.ndarray, qd: np.ndarray,
                   effort: np.ndarray, period_ns: int | None = None) -> EnergyBalance:
    """Energy balance (see :class:`EnergyBalance`) of samples t (n,) ns, q, qd, effort (n, 2).

    ``effort[k]`` is the torque applied over (t[k-1], t[k]]. Dissipation per period of length
    h: the joint velocity inside the period is the cubic Hermite interpolant of qd and qdd at
    both ends (qdd from the core ``forward_dynamics`` with that period's torque), and the
    friction power qd . friction(qd) is integrated over it with 4-point Gauss-Legendre, so the
    quadrature error is O(h^5) per period instead of the trapezoid's O(h^3) (at 100 Hz the
    trapezoid rule alone would dominate the residual during fast moves). A gap (a missing
    sample, detected with ``period_ns``) is counted; the sums then skip that period.

    Example (no torque, no friction, at rest: nothing happens):
        >>> from arm2r.model import ArmParams
        >>> z = np.zeros((3, 2))
        >>> b = energy_balance(ArmParams(), np.array([0, 10, 20]), z + [0.0, 0.0], z, z)
        >>> b.samples, b.gaps, round(b.residual, 12)
        (3, 0, 0.0)

    """
    from arm2r.dynamics import forward_dynamics, friction_torque, total_energy

    t_ns = np.asarray(t_ns, dtype=np.int64)
    q, qd, effort = (np.asarray(a, dtype=float).reshape(-1, 2) for a in (q, qd, effort))
    if len(t_ns) < 2:
        return EnergyBalance(0.0, 0.0, 0.0, len(t_ns), 0)
    steps = np.diff(t_ns)
    contiguous = np.ones(len(steps), dtype=bool) if period_ns is None else steps == period_ns
    h = (steps / NS_PER_S)[:, None]
    tau = effort[1:]
    work_terms = np.einsum('ij,ij->i', tau, np.diff(q, axis=0))
    a0 = np.asarray(forward_dynamics(p, q[:-1], qd[:-1], tau))
    a1 = np.asarray(forward_dynamics(p, q[1:], qd[1:], tau))
    s = _GAUSS_NODES[None, :, None]
    v0, v1 = qd[:-1, None, :], qd[1:, None, :]
    ha0, ha1 = (h * a0)[:, None, :], (h * a1)[:, None, :]
    velocity = ((2 * s**3 - 3 * s**2 + 1) * v0 + (s**3 - 2 * s**2 + s) * ha0
                + (-2 * s**3 + 3 * s**2) * v1 + (s**3 - s**2) * ha1)
    power = np.einsum('pgj,pgj->pg', velocity, np.asarray(friction_torque(p, velocity)))
    dissipation_terms = h[:, 0] * (power @ _GAUSS_WEIGHTS)
    delta_terms = np.diff(np.asarray(total_energy(p, q, qd)))
    return EnergyBalance(
        work=float(np.sum(work_terms[contiguous])),
        delta_energy=float(np.sum(delta_terms[contiguous])),
        dissipated=float(np.sum(dissipation_terms[contiguous])),
        samples=len(t_ns), gaps=int(np.count_nonzero(~contiguous)))


# =============================================================================================
# The driver


class DriverError(RuntimeError):
    """The scenario could not be driven (a node did not answer in time, a service failed)."""


_REFUSAL_RE = re.compile(r'not solved \((?P<key>[\w-]+)\): (?P<text>.*)$', re.DOTALL)


class ScenarioDriver:
    """Drives the nodes through their ROS interfaces and records what they do.

    It owns a node (``scenario_driver``) added to ``executor``; the nodes under test must be
    spun by the same executor (the driver spins it while it waits). Everything it receives is
    kept: ``joint_states`` samples (for the energy balance), end-effector poses, IK answers.

    Args:
        executor: the executor spinning the arm's nodes.
        context: rclpy context.
        namespace: the arm's namespace (None: the root).
        wall_timeout_factor: wall seconds allowed per sim second of a step, plus 10 s.
    """

    def __init__(self, executor, context=None, namespace: str | None = None,
                 wall_timeout_factor: float = 3.0) -> None:
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from rcl_interfaces.msg import Log
        from rcl_interfaces.srv import GetParameters, SetParameters
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        kwargs: dict[str, Any] = {'context': context}
        if namespace is not None:
            kwargs['namespace'] = namespace
        self.node = Node('scenario_driver', **kwargs)
        self.executor = executor
        self.wall_timeout_factor = wall_timeout_factor
        executor.add_node(self.node)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._publishers = {
            IK_REQUEST: self.node.create_publisher(PoseStamped, IK_REQUEST, reliable),
            TARGET_WRENCH: self.node.create_publisher(WrenchStamped, TARGET_WRENCH, reliable),
            TARGET_POSE: self.node.create_publisher(PoseStamped, TARGET_POSE, reliable),
        }
        self.node.create_subscription(JointState, JOINT_STATES, self._on_joint_state, reliable)
        self.node.create_subscription(PoseStamped, EE_POSE, self._on_pose, reliable)
        self.node.create_subscription(JointState, IK_SOLUTION, self._on_ik_solution, reliable)
        self.node.create_subscription(Log, '/rosout', self._on_log, reliable)
        self._set_parameters = self.node.create_client(SetParameters, CONTROLLER_SET_PARAMETERS)
        self._get_parameters = self.node.create_client(GetParameters, DYNAMICS_GET_PARAMETERS)
        self._clients: dict[str, Any] = {}

        self.now_ns: int | None = None
        self.joint_samples: list[tuple[int, tuple[float, ...], tuple[float, ...],
                                       tuple[float, ...]]] = []
        self.poses: list[tuple[int, float, float]] = []
        self.ik_answers: dict[int, tuple[float, ...]] = {}
        self.refusals: list[str] = []
        self.received: dict[str, int] = {}
        self._trackers: list[SettleTracker] = []
        self._queue: list[tuple[int, str, Any]] = []  # inputs waiting to be sent (reactive)
        self.goal: tuple[float, float] | None = None
        self.results: list[StepResult] = []
        self._last_end_ns: int | None = None

    # ----------------------------------------------------------------- callbacks

    def _on_joint_state(self, msg) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        self.now_ns = t_ns
        self.joint_samples.append((t_ns, tuple(msg.position), tuple(msg.velocity),
                                   tuple(msg.effort)))
        self._send_due_inputs()

    def _on_pose(self, msg) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        x, y = msg.pose.position.x, msg.pose.position.y
        self.poses.append((t_ns, x, y))
        for tracker in self._trackers:
            tracker.update(t_ns, x, y)

    def _on_ik_solution(self, msg) -> None:
        self.ik_answers[stamp_ns(msg.header.stamp)] = tuple(msg.position)

    def _on_log(self, msg) -> None:
        if msg.name.split('.')[-1] == 'kinematics' and 'not solved' in msg.msg:
            self.refusals.append(msg.msg)

    # ----------------------------------------------------------------- spinning

    def spin_until(self, predicate, wall_timeout: float, what: str) -> None:
        """Spin the executor until ``predicate()``; DriverError after ``wall_timeout`` s."""
        deadline = time.monotonic() + wall_timeout
        spin_once = self.executor.spin_once
        while not predicate():
            if time.monotonic() > deadline:
                raise DriverError(f'timed out after {wall_timeout:.1f} s (wall) waiting for '
                                  f'{what}')
            spin_once(timeout_sec=0.05)

    def spin_for(self, wall_seconds: float) -> None:
        deadline = time.monotonic() + wall_seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_for_sim_time(self, t_ns: int, what: str = '') -> None:
        """Spin until a joint state stamped >= ``t_ns`` arrived."""
        span = (t_ns - (self.now_ns or 0)) / NS_PER_S
        self.spin_until(lambda: self.now_ns is not None and self.now_ns >= t_ns,
                        self._wall_timeout(span),
                        what or f'sim time {t_ns / NS_PER_S:.3f} s')

    def _wall_timeout(self, sim_seconds: float) -> float:
        return 10.0 + self.wall_timeout_factor * max(0.0, sim_seconds)

    def wait_for_first_state(self, wall_timeout: float = 10.0) -> int:
        self.spin_until(lambda: self.now_ns is not None, wall_timeout,
                        f'the first {JOINT_STATES} message')
        return self.now_ns

    def call(self, client, request, wall_timeout: float = 5.0):
        """Call a service without blocking the executor (loops spin_once, rclpy#1371)."""
        name = client.srv_name
        self.spin_until(lambda: client.service_is_ready(), wall_timeout,
                        f'service {name}')
        future = client.call_async(request)
        self.spin_until(future.done, wall_timeout, f'the answer of {name}')
        return future.result()

    def call_service(self, srv_type, name: str, request, wall_timeout: float = 5.0):
        """Call service ``name`` (relative to the namespace) of type ``srv_type``."""
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        return self.call(client, request, wall_timeout)

    def pause_simulation(self, paused: bool) -> str:
        """Pause or resume the simulator (``dynamics/pause``); return its message."""
        from std_srvs.srv import SetBool

        response = self.call_service(SetBool, DYNAMICS_PAUSE, SetBool.Request(data=paused))
        if not response.success:
            raise DriverError(f'{DYNAMICS_PAUSE} failed: {response.message}')
        return response.message

    def step_simulation(self) -> str:
        """Integrate one publish period while paused (``dynamics/step``); wait for its state."""
        from std_srvs.srv import Trigger

        before = self.now_ns
        response = self.call_service(Trigger, DYNAMICS_STEP, Trigger.Request())
        if not response.success:
            raise DriverError(f'{DYNAMICS_STEP} failed: {response.message}')
        self.spin_until(lambda: self.now_ns is not None and self.now_ns != before, 5.0,
                        'the joint state of the stepped period')
        return response.message

    def start_lockstep(self, preload: Sequence[Step] = ()) -> None:
        """Start a lockstep closed loop deterministically, optionally preloading steps.

        The simulator publishes its initial state while it is being built, before the
        controller exists, so nobody answers it and it would integrate the first period after
        its wall-clock lockstep timeout. Instead: pause it, preload the scheduled inputs, step
        that first period (zero torque, as the timeout would), un-pause: from then on every
        period is answered by the controller, and no wall-clock timing changes the simulation
        as long as ``lockstep_timeout`` is longer than any hiccup of the machine.
        """
        self.wait_for_first_state()
        self.pause_simulation(True)
        if preload:
            self.preload(preload)
        self.step_simulation()
        self.pause_simulation(False)

    # ----------------------------------------------------------------- node parameters

    def get_dynamics_parameters(self, names: Sequence[str]) -> dict[str, Any]:
        """Values of the dynamics node's parameters ``names`` (through get_parameters)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        response = self.call(self._get_parameters, GetParameters.Request(names=list(names)))
        values = [parameter_value_to_python(v) for v in response.values]
        return {n: list(v) if isinstance(v, (list, tuple)) or type(v).__name__ == 'array'
                else v for n, v in zip(names, values, strict=True)}

    def arm_params(self):
        """The simulated arm's model (ArmParams) and initial joint positions, from the node."""
        from arm2r.params import ARM_PARAMETERS, arm_params_from_values

        names = [s.name for s in ARM_PARAMETERS]
        values = self.get_dynamics_parameters(names + ['initial_positions', 'publish_rate'])
        return (arm_params_from_values({n: values[n] for n in names}),
                tuple(values['initial_positions']), float(values['publish_rate']))

    def set_mode(self, mode: str) -> None:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        request = SetParameters.Request(parameters=[Parameter(
            name='mode', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                              string_value=mode))])
        response = self.call(self._set_parameters, request)
        result = response.results[0]
        if not result.successful:
            raise DriverError(f'the controller refused mode {mode!r}: {result.reason}')

    # ----------------------------------------------------------------- inputs

    def publish(self, topic: str, message) -> None:
        self._publishers[topic].publish(message)
        self.received[topic] = self.received.get(topic, 0) + 1

    def _send_due_inputs(self) -> None:
        """Reactive mode: send queued inputs a lead before they take effect."""
        if not self._queue or self.now_ns is None:
            return
        lead = seconds_to_ns(DEFAULT_LEAD_S)
        while self._queue and self._queue[0][0] - lead <= self.now_ns:
            _, topic, message = self._queue.pop(0)
            self.publish(topic, message)

    def preload(self, steps: Sequence[Step], batch: int = 5) -> int:
        """Publish every input of ``steps`` now (each step needs ``at``); return the count.

        Meant for a paused simulator: the nodes hold the stamped inputs until the sim time they
        are stamped for. Published in small batches with spinning in between, so no
        subscription queue overflows.
        """
        inputs = []
        for step in steps:
            if step.at is None:
                raise ValueError(f'step {step.name!r} has no start time (at); preload needs '
                                 'every step scheduled')
            if isinstance(step, SetMode):
                raise ValueError('a preloaded scenario cannot switch modes (one mode per bag)')
            inputs += step_inputs(step, seconds_to_ns(step.at))
        for i, (_, topic, message) in enumerate(inputs):
            self.publish(topic, message)
            if (i + 1) % batch == 0:
                self.spin_for(0.01)
        self.spin_for(0.05)
        return len(inputs)

    # ----------------------------------------------------------------- running steps

    def run(self, steps: Sequence[Step], preloaded: bool = False,
            end_s: float | None = None) -> list[StepResult]:
        """Run ``steps`` in order; return one result per step (also kept in ``results``).

        Reactive steps (``at`` None) start when the previous one ended; scheduled ones at
        ``at``. With ``preloaded`` the inputs were already sent (:meth:`preload`) and each step
        lasts until the next one's ``at`` (the last one until ``end_s``).
        """
        if self.now_ns is None:
            self.wait_for_first_state()
        for index, step in enumerate(steps):
            following = steps[index + 1].at if index + 1 < len(steps) else end_s
            until_ns = seconds_to_ns(following) if (preloaded and following is not None) \
                else None
            result = self._run_step(step, preloaded, until_ns)
            self.results.append(result)
            if result.kind != 'mode':
                self._last_end_ns = result.end_ns
        return self.results

    def _start_ns(self, step: Step) -> int:
        if step.at is not None:
            return seconds_to_ns(step.at)
        earliest = self.now_ns + seconds_to_ns(DEFAULT_LEAD_S)
        if self._last_end_ns is None:
            return earliest
        return max(self._last_end_ns + seconds_to_ns(STEP_GAP_S), earliest)

    def _run_step(self, step: Step, preloaded: bool, until_ns: int | None) -> StepResult:
        start_ns = self._start_ns(step)
        if isinstance(step, SetMode):
            if step.mode not in MODES:
                raise ValueError(f'unknown mode {step.mode!r} (one of {", ".join(MODES)})')
            self.set_mode(step.mode)
            return StepResult(step.name, 'mode', True, f'set mode {step.mode}',
                              start_ns=start_ns, end_ns=self.now_ns)
        if not preloaded:
            self._queue += step_inputs(step, start_ns)
            self._queue.sort(key=lambda item: item[0])
            self._send_due_inputs()
        if isinstance(step, ReachTarget):
            return self._reach(step, start_ns, until_ns)
        if isinstance(step, ImpedanceTarget):
            self.goal = (step.x, step.y)
            return self._settle(step.name, 'reach', self.goal, start_ns, step.timeout,
                                until_ns, 'reached')
        if isinstance(step, HoldPose):
            return self._hold(step, start_ns, until_ns)
        if isinstance(step, PushWrench):
            return self._push(step, start_ns, until_ns)
        raise TypeError(f'not a scenario step: {step!r}')

    def _reach(self, step: ReachTarget, start_ns: int, until_ns: int | None) -> StepResult:
        self.wait_for_sim_time(start_ns)
        self.spin_until(lambda: start_ns in self.ik_answers, 10.0,
                        f'the IK answer to {step.name} (stamp {start_ns / NS_PER_S:.3f} s)')
        solution = self.ik_answers[start_ns]
        if not solution:
            reason = self._refusal_reason(step)
            ok = not step.reachable
            if until_ns is not None:
                self.wait_for_sim_time(until_ns)
            return StepResult(step.name, 'refuse', ok,
                              f'refused: {reason}' if ok else f'REFUSED (expected reachable): '
                              f'{reason}', start_ns=start_ns, end_ns=self.now_ns)
        self.goal = (step.x, step.y)
        result = self._settle(step.name, 'reach', self.goal, start_ns, step.timeout, until_ns,
                              'reached')
        if not step.reachable:
            result.ok = False
            result.result = 'NOT REFUSED (expected out of reach), ' + result.result
            result.kind = 'refuse'
        return result

    def _refusal_reason(self, step: ReachTarget) -> str:
        """The kinematics node's reason (its /rosout warning), waited for up to 1 s wall."""
        coordinates = f'({step.x:.4f}, {step.y:.4f})'

        def found() -> str | None:
            for text in reversed(self.refusals):
                if coordinates in text:
                    return text
            return None

        try:
            self.spin_until(lambda: found() is not None, 1.0, 'the refusal reason on /rosout')
        except DriverError:
            return 'empty IK answer (no reason logged on /rosout)'
        text = found()
        match = _REFUSAL_RE.search(text)
        return f'{match["key"]}: {match["text"]}' if match else text

    def _settle(self, name: str, kind: str, goal: tuple[float, float], start_ns: int,
                timeout: float, until_ns: int | None, verb: str) -> StepResult:
        tracker = SettleTracker(goal, start_ns)
        for t_ns, x, y in self.poses:
            tracker.update(t_ns, x, y)
        self._trackers.append(tracker)
        window = seconds_to_ns(SETTLE_WINDOW_S)
        deadline_ns = start_ns + seconds_to_ns(timeout) if until_ns is None else until_ns
        try:
            if until_ns is None:
                self.spin_until(
                    lambda: tracker.settled_for_ns() >= window or
                    (tracker.last_ns or 0) >= deadline_ns,
                    self._wall_timeout(timeout), f'{name} to settle')
            else:
                self.spin_until(lambda: (tracker.last_ns or 0) >= until_ns,
                                self._wall_timeout((until_ns - start_ns) / NS_PER_S),
                                f'the end of {name}')
        finally:
            self._trackers.remove(tracker)
        error = tracker.last_error
        ok = error is not None and error < TOLERANCE_M and tracker.inside_since_ns is not None
        text = verb if ok else (f'MISSED (error {1e3 * error:.2f} mm after {timeout:g} s)'
                                if error is not None else 'MISSED (no end-effector pose)')
        return StepResult(name, kind, ok, text, None if error is None else 1e3 * error,
                          tracker.settling_s if ok else None, start_ns, tracker.last_ns or 0)

    def _hold(self, step: HoldPose, start_ns: int, until_ns: int | None) -> StepResult:
        goal = self.goal
        if goal is None:
            self.wait_for_sim_time(start_ns)
            goal = (self.poses[-1][1], self.poses[-1][2])
        tracker = SettleTracker(goal, start_ns)
        self._trackers.append(tracker)
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        try:
            self.spin_until(lambda: (tracker.last_ns or 0) >= end_ns,
                            self._wall_timeout(step.duration), f'the end of {step.name}')
        finally:
            self._trackers.remove(tracker)
        worst = 1e3 * tracker.max_error
        ok = tracker.max_error < TOLERANCE_M
        text = (f'held for {step.duration:g} s, largest error {worst:.4f} mm' if ok
                else f'DRIFTED: largest error {worst:.3f} mm in {step.duration:g} s')
        return StepResult(step.name, 'hold', ok, text, 1e3 * (tracker.last_error or 0.0), None,
                          start_ns, tracker.last_ns or 0)

    def _push(self, step: PushWrench, start_ns: int, until_ns: int | None) -> StepResult:
        self.wait_for_sim_time(start_ns)
        start = self._pose_at(start_ns)
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        end = self._pose_at(end_ns)
        fx, fy, _ = step.phases[0]
        norm = math.hypot(fx, fy) or 1.0
        along = ((end[0] - start[0]) * fx + (end[1] - start[1]) * fy) / norm
        speed = self._speed_at(end_ns)
        ok = along > TOLERANCE_M
        text = (f'pushed: moved {1e3 * along:.1f} mm along F = ({fx:g}, {fy:g}) N, '
                f'speed at the end {1e3 * speed:.2f} mm/s')
        if not ok:
            text = 'NOT MOVED along the force: ' + text
        self.goal = None  # after the push the controller holds wherever the arm stopped
        return StepResult(step.name, 'push', ok, text, None, None, start_ns, end_ns)

    def _pose_at(self, t_ns: int) -> tuple[float, float]:
        self.spin_until(lambda: bool(self.poses) and self.poses[-1][0] >= t_ns, 5.0,
                        f'the end-effector pose at {t_ns / NS_PER_S:.3f} s')
        for stamp, x, y in reversed(self.poses):
            if stamp <= t_ns:
                return x, y
        return self.poses[0][1], self.poses[0][2]

    def _speed_at(self, t_ns: int) -> float:
        before = [pose for pose in self.poses if pose[0] <= t_ns][-2:]
        if len(before) < 2 or before[1][0] == before[0][0]:
            return 0.0
        (t0, x0, y0), (t1, x1, y1) = before
        return math.hypot(x1 - x0, y1 - y0) / ((t1 - t0) / NS_PER_S)

    # ----------------------------------------------------------------- evaluation

    def joint_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t_ns, q, qd, effort) of every joint state received, as arrays."""
        samples = self.joint_samples
        t = np.array([s[0] for s in samples], dtype=np.int64)
        q = np.array([s[1] for s in samples], dtype=float).reshape(-1, 2)
        qd = np.array([s[2] for s in samples], dtype=float).reshape(-1, 2)
        effort = np.array([s[3] for s in samples], dtype=float).reshape(-1, 2)
        return t, q, qd, effort

    def destroy(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


# =============================================================================================
# The demo


@dataclass
class DemoReport:
    results: list[StepResult]
    energy: EnergyBalance
    sim_seconds: float
    wall_seconds: float
    scenario_wall_seconds: float
    bag_path: Path
    plot_path: Path | None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results) and bool(self.results)

    @property
    def real_time_factor(self) -> float:
        return self.sim_seconds / self.scenario_wall_seconds if self.scenario_wall_seconds else 0.0


def format_table(results: Sequence[StepResult]) -> str:
    """The per-step table (mode switches are left out: the next row's step shows the mode)."""
    header = ('step', 'error [mm]', 'settling [s]', 'result')
    rows = [r.row() for r in results if r.kind != 'mode']
    rows = [(name, error, settling, result) for name, result, error, settling in rows]
    widths = [max(len(header[i]), *(len(row[i]) for row in rows)) for i in range(3)]

    def line(cells) -> str:
        return '  '.join((cells[0].ljust(widths[0]), cells[1].rjust(widths[1]),
                          cells[2].rjust(widths[2]), cells[3]))

    out = [line(header), '  '.join('-' * w for w in widths) + '  ' + '-' * 6]
    out += [line(row) for row in rows]
    return '\n'.join(out)


def format_report(report: DemoReport, real_time: bool) -> str:
    e = report.energy
    lines = [
        '',
        'arm2r demo: ' + ('real time' if real_time else 'lockstep (as fast as the loop runs)'),
        '',
        format_table(report.results),
        '',
        f'energy balance over {e.samples} joint states ({report.sim_seconds:.2f} s sim):',
        f'  work of the applied torques       W  = {e.work:+.6f} J',
        f'  change of mechanical energy       dE = {e.delta_energy:+.6f} J',
        f'  dissipated by friction/damping    D  = {e.dissipated:+.6f} J',
        f'  residual W - dE - D                  = {e.residual:+.3e} J '
        f'({e.relative_residual:.1e} of |W| + |dE| + |D|)'
        + (f'; {e.gaps} missing samples skipped' if e.gaps else ''),
        '',
        f'wall time {report.wall_seconds:.2f} s (scenario {report.scenario_wall_seconds:.2f} s '
        f'for {report.sim_seconds:.2f} s of sim time: real-time factor '
        f'{report.real_time_factor:.2f})',
        f'bag: {report.bag_path}' + (f', plot: {report.plot_path}' if report.plot_path else ''),
    ]
    lines += report.notes
    lines.append('result: ' + ('OK, every target reached and the unreachable one refused'
                               if report.ok else 'FAILED (see the rows in capitals above)'))
    return '\n'.join(lines)


def run_demo(output: Path, real_time: bool = False, context=None,
             ros_args: Sequence[str] = (), steps: Sequence[Step] | None = None) -> DemoReport:
    """Run the demo scenario (an rclpy context must be initialised); return the report."""
    from arm2r.bag.tool import BagRecorder, plot_bag
    from arm2r.ros.bringup import build_nodes
    from arm2r.kinematics import forward_kinematics
    from arm2r.ros.common import make_executor

    wall_start = time.monotonic()
    output.mkdir(parents=True, exist_ok=True)
    bag_path = output / 'demo.mcap'
    plot_path = output / 'demo.png'
    for stale in (bag_path, plot_path):
        stale.unlink(missing_ok=True)
    executor = make_executor(context)
    # The driver before the nodes: it then receives the simulator's initial state (t = 0).
    driver = ScenarioDriver(executor, context,
                            wall_timeout_factor=3.0 if not real_time else 1.5)
    if real_time:
        overrides = {'dynamics': {'real_time_factor': 1.0}}
    else:  # deterministic lockstep (see ScenarioDriver.start_lockstep)
        overrides = {'dynamics': {'lockstep_timeout': LOCKSTEP_TIMEOUT_S}}
    nodes = build_nodes(context=context, overrides=overrides, lockstep=not real_time,
                        ros_args=list(ros_args))
    for node in nodes:
        executor.add_node(node)
    # The recorder subscribes to topics that have a publisher: after the nodes and the driver.
    recorder = BagRecorder(str(bag_path), topics=['/' + t.lstrip('/') for t in RECORDED_TOPICS],
                           context=context, discovery_period=0.1)
    executor.add_node(recorder)
    notes: list[str] = []
    try:
        p, q0, publish_rate = driver.arm_params()
        home = tuple(float(v) for v in forward_kinematics(p, q0))
        if steps is None:
            steps = demo_steps(home)
        sim_start = driver.wait_for_first_state()
        scenario_wall = time.monotonic()
        if not real_time:
            driver.start_lockstep()
        results = driver.run(steps)
        scenario_wall = time.monotonic() - scenario_wall
        sim_seconds = (driver.now_ns - sim_start) / NS_PER_S
        t, q, qd, effort = driver.joint_arrays()
        energy = energy_balance(p, t, q, qd, effort, round(NS_PER_S / publish_rate))
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        driver.destroy()
        executor.remove_node(recorder)
        recorder.close()
        recorder.destroy_node()
        executor.shutdown()
    try:
        plot_bag(str(bag_path), str(plot_path), joint_topic='/' + JOINT_STATES, l1=p.l1, l2=p.l2)
    except Exception as err:  # the plot is a by-product: report, do not lose the table
        notes.append(f'note: plotting {bag_path} failed: {err}')
        plot_path = None
    return DemoReport(results, energy, sim_seconds, time.monotonic() - wall_start,
                      scenario_wall, bag_path, plot_path, notes)


DESCRIPTION = """\
The arm2r demo: simulates the planar 2R arm (dynamics, kinematics and torque controller nodes
in one process) and drives it through a scripted scenario over its ROS interfaces: IK targets
(one outside the workspace, refused), a pose held against gravity, a push with a force target in
wrench mode, Cartesian impedance moves, and back home. Records the run to OUTPUT/demo.mcap,
plots it to OUTPUT/demo.png and prints per target the result, the final error and the settling
time, the energy balance of the simulation, the wall time and the real-time factor.
Exit code 0 only if every reachable target was reached within 1 mm and the unreachable one
was refused."""


def _add_arguments(parser) -> None:
    parser.add_argument('--real-time', action='store_true',
                        help='run the simulator free at real-time speed (to watch it in RViz '
                             'or Foxglove: kinematics/markers) instead of lockstep')
    parser.add_argument('--output', default='out', metavar='DIR',
                        help='directory for demo.mcap and demo.png (default: out/)')


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``demo``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    from arm2r.ros.bringup import ros_arguments
    from arm2r.ros.common import parse_cli

    wall_start = time.monotonic()
    options, ros_argv = parse_cli('demo', DESCRIPTION, argv, add_arguments=_add_arguments)
    if not options.real_time:
        # Everything runs in this process: unless told otherwise, keep other ROS processes on
        # this domain (another demo, say) from mixing their joint states into this run.
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'OFF')
    context = Context()
    rclpy.init(args=list(ros_argv), context=context)
    try:
        report = run_demo(Path(options.output), real_time=options.real_time, context=context,
                          ros_args=ros_arguments(ros_argv))
    except (KeyboardInterrupt, ExternalShutdownException):
        print('demo: interrupted', file=sys.stderr)
        return 130
    except (DriverError, ValueError) as err:
        print(f'demo: error: {err}', file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown(context=context)
    report.wall_seconds = time.monotonic() - wall_start
    print(format_report(report, options.real_time))
    return 0 if report.ok else 1


if __name__ == '__main__':
    sys.exit(main())
