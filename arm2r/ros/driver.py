"""The scenario driver: a node that plays scripted steps through the arm's ROS interfaces.

Used by ``make demo`` (:mod:`arm2r.demo`) and ``make bags`` (:mod:`arm2r.scenarios`). A scenario
is data (:mod:`arm2r.scenario_steps`, ROS-free: the steps, the inputs they send, the verdicts)
that :class:`ScenarioDriver` runs through the nodes' topics and services only (docs/NODES.md):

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

from collections.abc import Sequence

from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectoryPoint

from arm2r.ros.arm_client import INPUT_TYPES, ArmClient, DriverError
from arm2r.ros.common import ns_to_stamp
from arm2r.scenario_steps import (
    DEFAULT_LEAD_S, FRAME, IK_REQUEST, MODES, SETTLE_WINDOW_S, TARGET_JOINTS, TARGET_POSE,
    TARGET_WRENCH, FollowTrajectory, FourierJoints, HoldPose, ImpedanceTarget, PushWrench,
    ReachTarget, SetMode, SettleTracker, Step, StepInput, StepResult, excite_result,
    follow_result, hold_result, pose_at, preload_inputs, push_result, refusal_reason,
    settle_result, speed_at, step_inputs, step_start_ns,
)
from arm2r.stamps import NS_PER_S, seconds_to_ns


def input_message(item: StepInput):
    """The stamped ROS message of a step's input (:class:`arm2r.scenario_steps.StepInput`)."""
    msg = INPUT_TYPES[item.topic]()
    msg.header.stamp = ns_to_stamp(item.stamp_ns)
    if item.topic in (IK_REQUEST, TARGET_POSE):
        msg.header.frame_id = FRAME
        msg.pose.position.x, msg.pose.position.y = item.values
        msg.pose.orientation.w = 1.0
    elif item.topic == TARGET_WRENCH:
        msg.header.frame_id = FRAME
        msg.wrench.force.x, msg.wrench.force.y = item.values
    elif item.topic == TARGET_JOINTS:
        msg.name, msg.position = list(item.values[0]), list(item.values[1])
    else:  # TARGET_TRAJECTORY
        msg.joint_names = list(item.values[0])
        for t_ns, q, v in item.values[1]:
            sec, nanosec = divmod(t_ns, NS_PER_S)
            msg.points.append(JointTrajectoryPoint(
                positions=list(q), velocities=list(v),
                time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


class ScenarioDriver(ArmClient):
    """Runs scenario steps (:mod:`arm2r.scenario_steps`) on the arm through its interfaces.

    An :class:`~arm2r.ros.arm_client.ArmClient` (same arguments) that also sends each step's
    stamped inputs (queued and sent ``DEFAULT_LEAD_S`` ahead, or all preloaded), waits in sim
    time for the step to play out, and judges it; ``results`` keeps one
    :class:`~arm2r.scenario_steps.StepResult` per step run.
    """

    def __init__(self, executor, context=None, namespace: str | None = None,
                 wall_timeout_factor: float = 3.0) -> None:
        super().__init__(executor, context, namespace, wall_timeout_factor)
        self._trackers: list[SettleTracker] = []
        self._queue: list[StepInput] = []  # inputs waiting to be sent (reactive)
        self.goal: tuple[float, float] | None = None
        self.results: list[StepResult] = []
        self._last_end_ns: int | None = None

    def joint_state_received(self, t_ns: int, q: tuple, qd: tuple, effort: tuple) -> None:
        super().joint_state_received(t_ns, q, qd, effort)
        self._send_due_inputs()

    def pose_received(self, t_ns: int, x: float, y: float) -> None:
        super().pose_received(t_ns, x, y)
        for tracker in self._trackers:
            tracker.update(t_ns, x, y)

    # ----------------------------------------------------------------- inputs

    def _send_due_inputs(self) -> None:
        """Reactive mode: send queued inputs a lead before they take effect."""
        if not self._queue or self.now_ns is None:
            return
        lead = seconds_to_ns(DEFAULT_LEAD_S)
        while self._queue and self._queue[0].stamp_ns - lead <= self.now_ns:
            item = self._queue.pop(0)
            self.publish(item.topic, input_message(item))

    def preload(self, steps: Sequence[Step], batch: int = 5) -> int:
        """Publish every input of ``steps`` now (each step needs ``at``); return the count.

        Meant for a paused simulator: the nodes hold the stamped inputs until the sim time they
        are stamped for. Published in small batches with spinning in between, so no
        subscription queue overflows.
        """
        inputs = preload_inputs(steps)
        for i, item in enumerate(inputs):
            self.publish(item.topic, input_message(item))
            if (i + 1) % batch == 0:
                self.spin_for(0.01)
        self.spin_for(0.05)
        return len(inputs)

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

    def _run_step(self, step: Step, preloaded: bool, until_ns: int | None) -> StepResult:
        start_ns = step_start_ns(step, self.now_ns, self._last_end_ns)
        if isinstance(step, SetMode):
            if step.mode not in MODES:
                raise ValueError(f'unknown mode {step.mode!r} (one of {", ".join(MODES)})')
            self.set_mode(step.mode)
            return StepResult(step.name, 'mode', True, f'set mode {step.mode}',
                              start_ns=start_ns, end_ns=self.now_ns)
        if not preloaded:
            self._queue += step_inputs(step, start_ns)
            self._queue.sort(key=lambda item: item.stamp_ns)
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
        return refusal_reason(found())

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
                    self.wall_timeout(timeout), f'{name} to settle')
            else:
                self.spin_until(lambda: (tracker.last_ns or 0) >= until_ns,
                                self.wall_timeout((until_ns - start_ns) / NS_PER_S),
                                f'the end of {name}')
        finally:
            self._trackers.remove(tracker)
        return settle_result(name, kind, tracker, timeout, verb)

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
                            self.wall_timeout(step.duration), f'the end of {step.name}')
        finally:
            self._trackers.remove(tracker)
        return hold_result(step, tracker)

    def _push(self, step: PushWrench, start_ns: int, until_ns: int | None) -> StepResult:
        self.wait_for_sim_time(start_ns)
        start = self._pose_at(start_ns)
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        end = self._pose_at(end_ns)
        self.goal = None  # after the push the controller holds wherever the arm stopped
        return push_result(step, start, end, speed_at(self.poses, end_ns), start_ns, end_ns)

    def _excite(self, step: FourierJoints, start_ns: int, until_ns: int | None) -> StepResult:
        """Run the stream to its end; report each joint's range of motion and peak effort."""
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        t, q, _, effort = self.joint_arrays()
        return excite_result(step, t, q, effort, start_ns, end_ns)

    def _follow(self, step: FollowTrajectory, start_ns: int, until_ns: int | None
                ) -> StepResult:
        """Run the trajectory to its end (+ settle), then judge it (follow_result)."""
        end_ns = start_ns + seconds_to_ns(step.duration) if until_ns is None else until_ns
        self.wait_for_sim_time(end_ns, f'the end of {step.name}')
        t, q, _, _ = self.joint_arrays()
        return follow_result(step, t, q, start_ns, end_ns)

    def _pose_at(self, t_ns: int) -> tuple[float, float]:
        self.spin_until(lambda: bool(self.poses) and self.poses[-1][0] >= t_ns, 5.0,
                        f'the end-effector pose at {t_ns / NS_PER_S:.3f} s')
        return pose_at(self.poses, t_ns)


__all__ = ['ScenarioDriver', 'input_message']
