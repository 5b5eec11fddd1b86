"""The scenario driver: a node that plays scripted steps through the arm's ROS interfaces.

Used by ``make demo`` (:mod:`arm2r.demo`) and ``make bags`` (:mod:`arm2r.scenarios`). A scenario
is data: a list of step dataclasses (:class:`ReachTarget`, :class:`HoldPose`, :class:`SetMode`,
:class:`PushWrench`, :class:`ImpedanceTarget`, :class:`FourierJoints`,
:class:`FollowTrajectory`) that :class:`ScenarioDriver` runs, through the nodes' topics and
services only (docs/NODES.md):

* ``kinematics/ik_request`` (geometry_msgs/PoseStamped): Cartesian targets reached through IK
  in the controller's ``joint`` mode (bringup wires the IK answer to the controller's joint
  target); a target outside the workspace must be refused, with its reason;
* ``torque_controller/target_wrench`` (geometry_msgs/WrenchStamped): a stream of force targets
  in ``wrench`` mode;
* ``torque_controller/target_pose`` (geometry_msgs/PoseStamped): Cartesian impedance targets in
  ``cartesian`` mode;
* ``torque_controller/target_joints`` (sensor_msgs/JointState): a stream of joint targets in
  ``joint`` mode (an excitation for identification; needs a controller whose target_joints is
  not remapped to the IK answer);
* ``torque_controller/joint_trajectory`` (trajectory_msgs/JointTrajectory): one trajectory in
  ``joint`` mode, tracked by computed torque (the ROS input MoveIt and ros2_control users send);
* the controller's ``mode`` through the standard ``torque_controller/set_parameters`` service;
  ``dynamics/pause``, ``dynamics/step`` and ``dynamics/get_parameters``;
* it reads ``joint_states``, ``kinematics/end_effector_pose`` and ``kinematics/ik_solution``
  (and ``/rosout`` for the kinematics node's reason when it refuses a target).

Time: every input the driver sends is stamped with the sim time at which it takes effect
(docs/NODES.md#time-and-stamps: a node holds a target until it processes the joint state with
that stamp). The driver's *now* is the stamp of the latest joint state it received; a reactive
step (``at=None``) starts ``STEP_GAP_S`` after the previous step ended, and its inputs are sent
``DEFAULT_LEAD_S`` before they take effect. A step with an explicit ``at`` (sim seconds) is
scheduled in advance; :mod:`arm2r.scenarios` preloads a whole scenario that way while the
simulator is paused, which makes its bags replayable exactly.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from arm2r.ros.common import ns_to_stamp, stamp_to_ns
from arm2r.stamps import NS_PER_S, seconds_to_ns

#: A reached target is within this distance of the requested end-effector position (m).
TOLERANCE_M = 1e-3
#: A reactive step starts this long (sim time) after the previous step ended, so its inputs,
#: sent ``DEFAULT_LEAD_S`` ahead, reach the nodes before they process the joint state they are
#: stamped for, and the sim time at which a step starts does not depend on wall-clock timing.
STEP_GAP_S = 0.1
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
TARGET_JOINTS = 'torque_controller/target_joints'
TARGET_TRAJECTORY = 'torque_controller/joint_trajectory'
COMMANDS = 'effort_controller/commands'
CONTROLLER_SET_PARAMETERS = 'torque_controller/set_parameters'
DYNAMICS_GET_PARAMETERS = 'dynamics/get_parameters'
DYNAMICS_PAUSE = 'dynamics/pause'
DYNAMICS_STEP = 'dynamics/step'
FRAME = 'base_link'
MODES = ('joint', 'wrench', 'cartesian')
#: Every topic of a scenario run: the closed loop, the driver's inputs, the kinematics outputs.
SCENARIO_TOPICS = (JOINT_STATES, '/clock', COMMANDS, IK_REQUEST, IK_SOLUTION, EE_POSE, EE_TWIST,
                   TARGET_WRENCH, TARGET_POSE)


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


@dataclass(frozen=True)
class FourierJoints:
    """A stream of joint targets along a Fourier series (``joint`` mode), for identification.

    ``q_i(t) = offsets_i + sum_k amplitudes[i][k] sin(2 pi frequencies_k t + phases[i][k])``
    (rad, relative angles; frequencies in Hz, t in s from the step's start), one JointState
    every 1/``rate`` sim seconds for ``duration`` s (each a goal the controller re-plans its
    minimum-jerk path to, so the arm follows a smoothed, slightly delayed copy), then the
    last target is held. ``joint_names`` as the controller's.
    """

    name: str
    offsets: tuple[float, float]
    frequencies: tuple[float, ...]
    amplitudes: tuple[tuple[float, ...], tuple[float, ...]]
    phases: tuple[tuple[float, ...], tuple[float, ...]]
    duration: float
    rate: float = 20.0
    joint_names: tuple[str, str] = ('joint1', 'joint2')
    at: float | None = None

    def positions(self, t) -> np.ndarray:
        """The series at times ``t`` (s, shape (N,)): (N, 2) rad."""
        arg = (2.0 * math.pi * np.asarray(self.frequencies) * np.asarray(t, float)[:, None, None]
               + np.asarray(self.phases))
        return np.asarray(self.offsets) + np.sum(np.asarray(self.amplitudes) * np.sin(arg), -1)

    def times(self) -> np.ndarray:
        """Target times from the step's start (s): 0, 1/rate, ..., duration."""
        return np.arange(round(self.duration * self.rate) + 1) / self.rate


@dataclass(frozen=True)
class FollowTrajectory:
    """One JointTrajectory (``joint`` mode) stamped with the step's start: ``points`` of
    (time_from_start s, positions rad, velocities rad/s) in ``joint_names`` order; the step
    checks the arm at each point's due time (``point_tolerance`` rad) and at the end
    (``end_tolerance`` rad), ``settle`` sim seconds after the last point."""

    name: str
    points: tuple[tuple[float, tuple[float, float], tuple[float, float]], ...]
    joint_names: tuple[str, str] = ('joint1', 'joint2')
    point_tolerance: float = 2e-3
    end_tolerance: float = 1e-4
    settle: float = 1.0
    at: float | None = None

    @property
    def duration(self) -> float:
        return self.points[-1][0] + self.settle


Step = (ReachTarget | HoldPose | SetMode | PushWrench | ImpedanceTarget | FourierJoints
        | FollowTrajectory)


def step_inputs(step: Step, start_ns: int) -> list[tuple[int, str, Any]]:
    """The stamped messages a step sends: [(stamp_ns, topic, message)], in stamp order."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState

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
    if isinstance(step, FourierJoints):
        out = []
        for offset, q in zip(step.times(), step.positions(step.times()), strict=True):
            msg = JointState()
            t_ns = start_ns + seconds_to_ns(float(offset))
            msg.header.stamp = ns_to_stamp(t_ns)
            msg.name = list(step.joint_names)
            msg.position = [float(q[0]), float(q[1])]
            out.append((t_ns, TARGET_JOINTS, msg))
        return out
    if isinstance(step, FollowTrajectory):
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=list(step.joint_names))
        msg.header.stamp = ns_to_stamp(start_ns)
        for t, q, v in step.points:
            sec, nanosec = divmod(seconds_to_ns(t), NS_PER_S)
            msg.points.append(JointTrajectoryPoint(
                positions=[float(x) for x in q], velocities=[float(x) for x in v],
                time_from_start=Duration(sec=sec, nanosec=nanosec)))
        return [(start_ns, TARGET_TRAJECTORY, msg)]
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
    kind: str  # reach | refuse | hold | push | mode | excite | trajectory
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
        from trajectory_msgs.msg import JointTrajectory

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
            TARGET_JOINTS: self.node.create_publisher(JointState, TARGET_JOINTS, reliable),
            TARGET_TRAJECTORY: self.node.create_publisher(JointTrajectory, TARGET_TRAJECTORY,
                                                          reliable),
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
        t_ns = stamp_to_ns(msg.header.stamp)
        self.now_ns = t_ns
        self.joint_samples.append((t_ns, tuple(msg.position), tuple(msg.velocity),
                                   tuple(msg.effort)))
        self._send_due_inputs()

    def _on_pose(self, msg) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        x, y = msg.pose.position.x, msg.pose.position.y
        self.poses.append((t_ns, x, y))
        for tracker in self._trackers:
            tracker.update(t_ns, x, y)

    def _on_ik_solution(self, msg) -> None:
        self.ik_answers[stamp_to_ns(msg.header.stamp)] = tuple(msg.position)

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
        if isinstance(step, FourierJoints):
            return self._excite(step, start_ns, until_ns)
        if isinstance(step, FollowTrajectory):
            return self._follow(step, start_ns, until_ns)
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

    def _excite(self, step: FourierJoints, start_ns: int, until_ns: int | None) -> StepResult:
        """Run the stream to its end; report each joint's range of motion and peak effort."""
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        t, q, _, effort = self.joint_arrays()
        inside = (t >= start_ns) & (t <= end_ns)
        span = np.ptp(q[inside], axis=0) if inside.any() else np.zeros(2)
        peak = np.max(np.abs(effort[inside]), axis=0) if inside.any() else np.zeros(2)
        wanted = np.ptp(step.positions(step.times()), axis=0)
        # the minimum-jerk smoothing shrinks the motion a little, never by half
        ok = bool(np.all(span > 0.5 * wanted))
        text = (f'excited: joint ranges {span[0]:.2f}, {span[1]:.2f} rad (targets '
                f'{wanted[0]:.2f}, {wanted[1]:.2f}), peak effort {peak[0]:.1f}, {peak[1]:.1f} '
                f'N m')
        return StepResult(step.name, 'excite', ok, text if ok else 'NOT MOVED: ' + text, None,
                          None, start_ns, end_ns)

    def _follow(self, step: FollowTrajectory, start_ns: int, until_ns: int | None
                ) -> StepResult:
        """Run the trajectory to its end (+ settle); the joint error at each point's due time
        and the largest one from the last point on (rad, max over the joints)."""
        last_ns = start_ns + seconds_to_ns(step.points[-1][0])
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        t, q, _, _ = self.joint_arrays()
        at_points = []
        for time_s, positions, _ in step.points:
            due = t == start_ns + seconds_to_ns(time_s)
            at_points.append(float(np.max(np.abs(q[due] - positions))) if due.any()
                             else math.inf)
        after = t >= last_ns
        end = float(np.max(np.abs(q[after] - step.points[-1][1]))) if after.any() else math.inf
        ok = max(at_points) <= step.point_tolerance and end <= step.end_tolerance
        text = (f'followed {len(step.points)} points: largest joint error at a point '
                f'{1e3 * max(at_points):.4f} mrad, from the end on {1e3 * end:.5f} mrad')
        return StepResult(step.name, 'trajectory', ok, text if ok else 'MISSED: ' + text, None,
                          None, start_ns, end_ns)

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
