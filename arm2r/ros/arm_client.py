"""The arm's ROS interfaces seen from outside: a node that sends, listens and calls services.

:class:`ArmClient` keeps everything the arm publishes (joint states, end-effector poses, IK
answers, the kinematics node's refusals on /rosout), spins the executor of the nodes under test
while it waits for a sim time or a service answer, and wraps the services a scenario needs
(``dynamics/pause``, ``dynamics/step``, ``dynamics/get_parameters``, the controller's
``set_parameters``). :class:`arm2r.ros.driver.ScenarioDriver` runs scenario steps on it. Topic and
service names are relative to the namespace (docs/NODES.md).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import Log, Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from arm2r.params import ARM_PARAMETERS, arm_params_from_values
from arm2r.ros.common import stamp_to_ns
from arm2r.scenario_steps import (
    CONTROLLER_SET_PARAMETERS, DYNAMICS_GET_PARAMETERS, DYNAMICS_PAUSE, DYNAMICS_STEP, EE_POSE,
    IK_REQUEST, IK_SOLUTION, JOINT_STATES, TARGET_JOINTS, TARGET_POSE, TARGET_TRAJECTORY,
    TARGET_WRENCH, joint_arrays,
)
from arm2r.stamps import NS_PER_S

#: The message type of each input topic the client publishes.
INPUT_TYPES = {IK_REQUEST: PoseStamped, TARGET_POSE: PoseStamped, TARGET_WRENCH: WrenchStamped,
               TARGET_JOINTS: JointState, TARGET_TRAJECTORY: JointTrajectory}


class DriverError(RuntimeError):
    """The scenario could not be driven (a node did not answer in time, a service failed)."""


class ArmClient:
    """A node (``scenario_driver``) on the arm's topics and services, and what it received.

    The node is added to ``executor``; the nodes under test must be spun by the same executor
    (the client spins it while it waits). Everything received is kept: ``joint_states``
    samples (for the energy balance), end-effector poses, IK answers, refusals.
    :meth:`joint_state_received` and :meth:`pose_received` are the hooks a subclass extends.

    Args:
        executor: the executor spinning the arm's nodes.
        context: rclpy context.
        namespace: the arm's namespace (None: the root).
        wall_timeout_factor: wall seconds allowed per sim second of a wait, plus 10 s.
    """

    def __init__(self, executor, context=None, namespace: str | None = None,
                 wall_timeout_factor: float = 3.0) -> None:
        kwargs: dict[str, Any] = {'context': context}
        if namespace is not None:
            kwargs['namespace'] = namespace
        self.node = Node('scenario_driver', **kwargs)
        self.executor = executor
        self.wall_timeout_factor = wall_timeout_factor
        executor.add_node(self.node)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._publishers = {topic: self.node.create_publisher(cls, topic, reliable)
                            for topic, cls in INPUT_TYPES.items()}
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

    # ----------------------------------------------------------------- callbacks

    def _on_joint_state(self, msg) -> None:
        self.joint_state_received(stamp_to_ns(msg.header.stamp), tuple(msg.position),
                                  tuple(msg.velocity), tuple(msg.effort))

    def joint_state_received(self, t_ns: int, q: tuple, qd: tuple, effort: tuple) -> None:
        """A joint state stamped ``t_ns``: the client's now; kept."""
        self.now_ns = t_ns
        self.joint_samples.append((t_ns, q, qd, effort))

    def _on_pose(self, msg) -> None:
        self.pose_received(stamp_to_ns(msg.header.stamp), msg.pose.position.x,
                           msg.pose.position.y)

    def pose_received(self, t_ns: int, x: float, y: float) -> None:
        """An end-effector pose (m, base_link) stamped ``t_ns``: kept."""
        self.poses.append((t_ns, x, y))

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
                        self.wall_timeout(span),
                        what or f'sim time {t_ns / NS_PER_S:.3f} s')

    def wall_timeout(self, sim_seconds: float) -> float:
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
        response = self.call_service(SetBool, DYNAMICS_PAUSE, SetBool.Request(data=paused))
        if not response.success:
            raise DriverError(f'{DYNAMICS_PAUSE} failed: {response.message}')
        return response.message

    def step_simulation(self) -> str:
        """Integrate one publish period while paused (``dynamics/step``); wait for its state."""
        before = self.now_ns
        response = self.call_service(Trigger, DYNAMICS_STEP, Trigger.Request())
        if not response.success:
            raise DriverError(f'{DYNAMICS_STEP} failed: {response.message}')
        self.spin_until(lambda: self.now_ns is not None and self.now_ns != before, 5.0,
                        'the joint state of the stepped period')
        return response.message

    # ----------------------------------------------------------------- node parameters

    def get_dynamics_parameters(self, names: Sequence[str]) -> dict[str, Any]:
        """Values of the dynamics node's parameters ``names`` (through get_parameters)."""
        response = self.call(self._get_parameters, GetParameters.Request(names=list(names)))
        values = [parameter_value_to_python(v) for v in response.values]
        return {n: list(v) if isinstance(v, (list, tuple)) or type(v).__name__ == 'array'
                else v for n, v in zip(names, values, strict=True)}

    def arm_params(self):
        """The simulated arm's model (ArmParams) and initial joint positions, from the node."""
        names = [s.name for s in ARM_PARAMETERS]
        values = self.get_dynamics_parameters(names + ['initial_positions', 'publish_rate'])
        return (arm_params_from_values({n: values[n] for n in names}),
                tuple(values['initial_positions']), float(values['publish_rate']))

    def set_mode(self, mode: str) -> None:
        request = SetParameters.Request(parameters=[Parameter(
            name='mode', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                              string_value=mode))])
        response = self.call(self._set_parameters, request)
        result = response.results[0]
        if not result.successful:
            raise DriverError(f'the controller refused mode {mode!r}: {result.reason}')

    def publish(self, topic: str, message) -> None:
        self._publishers[topic].publish(message)
        self.received[topic] = self.received.get(topic, 0) + 1

    def joint_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t_ns, q, qd, effort) of every joint state received, as arrays."""
        return joint_arrays(self.joint_samples)

    def destroy(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()


__all__ = ['INPUT_TYPES', 'ArmClient', 'DriverError']
