"""A scenario as data: its steps, the stamped inputs they send, and how each step is judged.

ROS-free. :class:`arm2r.ros.driver.ScenarioDriver` plays the steps through the nodes' topics and
services (docs/NODES.md); everything it decides without ROS is here: the step dataclasses
(:class:`ReachTarget`, :class:`HoldPose`, :class:`SetMode`, :class:`PushWrench`,
:class:`ImpedanceTarget`, :class:`FourierJoints`, :class:`FollowTrajectory`), the inputs a
step sends (:func:`step_inputs`, plain values the driver turns into messages), when a step
starts (:func:`step_start_ns`) and the verdict on what the arm did (:class:`SettleTracker`
and the ``*_result`` functions, each returning a :class:`StepResult`).

Time: every input is stamped with the sim time (integer ns) at which it takes effect; a node
holds it until it processes the joint state with that stamp (docs/NODES.md#time-and-stamps).
Positions are m in ``base_link``, joint angles rad (relative), forces N, efforts N m.

Example:
    >>> [(i.stamp_ns, i.topic, i.values) for i in step_inputs(ReachTarget('a', 1.0, 0.5), 7)]
    [(7, 'kinematics/ik_request', (1.0, 0.5))]
    >>> step_start_ns(HoldPose('h', 1.0), now_ns=0, last_end_ns=2_000_000_000)
    2100000000
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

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
# The steps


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


# =============================================================================================
# What a step sends, and when it starts


class StepInput(NamedTuple):
    """One stamped input of a step, as plain values (the driver makes the message).

    ``values`` by topic: :data:`IK_REQUEST`, :data:`TARGET_POSE`: (x, y) m;
    :data:`TARGET_WRENCH`: (fx, fy) N; :data:`TARGET_JOINTS`: (joint names, (q1, q2) rad);
    :data:`TARGET_TRAJECTORY`: (joint names, ((time_from_start ns, positions, velocities), ...)).
    """

    stamp_ns: int
    topic: str
    values: tuple


def step_inputs(step: Step, start_ns: int) -> list[StepInput]:
    """The stamped inputs a step starting at ``start_ns`` sends, in stamp order."""
    if isinstance(step, ReachTarget):
        return [StepInput(start_ns, IK_REQUEST, (float(step.x), float(step.y)))]
    if isinstance(step, ImpedanceTarget):
        return [StepInput(start_ns, TARGET_POSE, (float(step.x), float(step.y)))]
    if isinstance(step, FourierJoints):
        names = tuple(step.joint_names)
        return [StepInput(start_ns + seconds_to_ns(float(offset)), TARGET_JOINTS,
                          (names, (float(q[0]), float(q[1]))))
                for offset, q in zip(step.times(), step.positions(step.times()), strict=True)]
    if isinstance(step, FollowTrajectory):
        points = tuple((seconds_to_ns(t), tuple(map(float, q)), tuple(map(float, v)))
                       for t, q, v in step.points)
        return [StepInput(start_ns, TARGET_TRAJECTORY, (tuple(step.joint_names), points))]
    if isinstance(step, PushWrench):
        period_ns = seconds_to_ns(1.0 / step.rate)
        forces = []
        for fx, fy, duration in step.phases:
            forces += [(float(fx), float(fy))] * max(1, round(duration * step.rate))
        forces.append((0.0, 0.0))  # end the push: from here the arm only carries itself
        return [StepInput(start_ns + k * period_ns, TARGET_WRENCH, force)
                for k, force in enumerate(forces)]
    return []


def preload_inputs(steps: Sequence[Step]) -> list[StepInput]:
    """Every input of a scenario scheduled in advance; ValueError unless each step has ``at``
    and none switches the mode (a preloaded bag keeps one mode)."""
    inputs = []
    for step in steps:
        if step.at is None:
            raise ValueError(f'step {step.name!r} has no start time (at); preload needs '
                             'every step scheduled')
        if isinstance(step, SetMode):
            raise ValueError('a preloaded scenario cannot switch modes (one mode per bag)')
        inputs += step_inputs(step, seconds_to_ns(step.at))
    return inputs


def step_start_ns(step: Step, now_ns: int, last_end_ns: int | None) -> int:
    """When a step takes effect (sim ns): its ``at``, else ``STEP_GAP_S`` after the previous
    step ended, but never sooner than ``DEFAULT_LEAD_S`` after ``now_ns``."""
    if step.at is not None:
        return seconds_to_ns(step.at)
    earliest = now_ns + seconds_to_ns(DEFAULT_LEAD_S)
    if last_end_ns is None:
        return earliest
    return max(last_end_ns + seconds_to_ns(STEP_GAP_S), earliest)


# =============================================================================================
# Verdicts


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


_REFUSAL_RE = re.compile(r'not solved \((?P<key>[\w-]+)\): (?P<text>.*)$', re.DOTALL)


def refusal_reason(log_text: str) -> str:
    """``key: text`` from the kinematics node's ``not solved (key): text`` warning; the whole
    line when it has another shape."""
    match = _REFUSAL_RE.search(log_text)
    return f'{match["key"]}: {match["text"]}' if match else log_text


def settle_result(name: str, kind: str, tracker: SettleTracker, timeout: float,
                  verb: str) -> StepResult:
    """A reach: ok when the last error is below :data:`TOLERANCE_M` and stayed inside."""
    error = tracker.last_error
    ok = error is not None and error < TOLERANCE_M and tracker.inside_since_ns is not None
    text = verb if ok else (f'MISSED (error {1e3 * error:.2f} mm after {timeout:g} s)'
                            if error is not None else 'MISSED (no end-effector pose)')
    return StepResult(name, kind, ok, text, None if error is None else 1e3 * error,
                      tracker.settling_s if ok else None, tracker.start_ns, tracker.last_ns or 0)


def hold_result(step: HoldPose, tracker: SettleTracker) -> StepResult:
    """A hold: ok when the largest error over the step stayed below :data:`TOLERANCE_M`."""
    worst = 1e3 * tracker.max_error
    ok = tracker.max_error < TOLERANCE_M
    text = (f'held for {step.duration:g} s, largest error {worst:.4f} mm' if ok
            else f'DRIFTED: largest error {worst:.3f} mm in {step.duration:g} s')
    return StepResult(step.name, 'hold', ok, text, 1e3 * (tracker.last_error or 0.0), None,
                      tracker.start_ns, tracker.last_ns or 0)


def pose_at(poses: Sequence[tuple[int, float, float]], t_ns: int) -> tuple[float, float]:
    """The end-effector (x, y) of the last of ``poses`` [(stamp ns, x, y)] stamped <= t_ns
    (the first one when all are later)."""
    for stamp, x, y in reversed(poses):
        if stamp <= t_ns:
            return x, y
    return poses[0][1], poses[0][2]


def speed_at(poses: Sequence[tuple[int, float, float]], t_ns: int) -> float:
    """End-effector speed (m/s) between the last two of ``poses`` stamped <= t_ns (0 without)."""
    before = [pose for pose in poses if pose[0] <= t_ns][-2:]
    if len(before) < 2 or before[1][0] == before[0][0]:
        return 0.0
    (t0, x0, y0), (t1, x1, y1) = before
    return math.hypot(x1 - x0, y1 - y0) / ((t1 - t0) / NS_PER_S)


def push_result(step: PushWrench, start: tuple[float, float], end: tuple[float, float],
                speed: float, start_ns: int, end_ns: int) -> StepResult:
    """A push: ok when the end effector moved more than :data:`TOLERANCE_M` along the first
    phase's force, from ``start`` to ``end`` (m); ``speed`` (m/s) at the end is reported."""
    fx, fy, _ = step.phases[0]
    norm = math.hypot(fx, fy) or 1.0
    along = ((end[0] - start[0]) * fx + (end[1] - start[1]) * fy) / norm
    ok = along > TOLERANCE_M
    text = (f'pushed: moved {1e3 * along:.1f} mm along F = ({fx:g}, {fy:g}) N, '
            f'speed at the end {1e3 * speed:.2f} mm/s')
    return StepResult(step.name, 'push', ok, text if ok else 'NOT MOVED along the force: ' + text,
                      None, None, start_ns, end_ns)


def joint_arrays(samples: Sequence[tuple[int, Sequence[float], Sequence[float],
                                         Sequence[float]]]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_ns, q, qd, effort) arrays of joint-state samples [(stamp ns, q, qd, effort)]."""
    t = np.array([s[0] for s in samples], dtype=np.int64)
    q = np.array([s[1] for s in samples], dtype=float).reshape(-1, 2)
    qd = np.array([s[2] for s in samples], dtype=float).reshape(-1, 2)
    effort = np.array([s[3] for s in samples], dtype=float).reshape(-1, 2)
    return t, q, qd, effort


def excite_result(step: FourierJoints, t: np.ndarray, q: np.ndarray, effort: np.ndarray,
                  start_ns: int, end_ns: int) -> StepResult:
    """An excitation: ok when each joint's range of motion over the step is more than half
    the series' range (the minimum-jerk smoothing shrinks the motion a little, never by half);
    reports the ranges (rad) and the peak efforts (N m)."""
    inside = (t >= start_ns) & (t <= end_ns)
    span = np.ptp(q[inside], axis=0) if inside.any() else np.zeros(2)
    peak = np.max(np.abs(effort[inside]), axis=0) if inside.any() else np.zeros(2)
    wanted = np.ptp(step.positions(step.times()), axis=0)
    ok = bool(np.all(span > 0.5 * wanted))
    text = (f'excited: joint ranges {span[0]:.2f}, {span[1]:.2f} rad (targets '
            f'{wanted[0]:.2f}, {wanted[1]:.2f}), peak effort {peak[0]:.1f}, {peak[1]:.1f} '
            f'N m')
    return StepResult(step.name, 'excite', ok, text if ok else 'NOT MOVED: ' + text, None,
                      None, start_ns, end_ns)


def follow_result(step: FollowTrajectory, t: np.ndarray, q: np.ndarray, start_ns: int,
                  end_ns: int) -> StepResult:
    """A trajectory: the joint error (rad, max over the joints) at each point's due time must
    be <= ``point_tolerance`` and every one from the last point on <= ``end_tolerance``; a
    point with no joint state at its due time counts as infinite."""
    last_ns = start_ns + seconds_to_ns(step.points[-1][0])
    at_points = []
    for time_s, positions, _ in step.points:
        due = t == start_ns + seconds_to_ns(time_s)
        at_points.append(float(np.max(np.abs(q[due] - positions))) if due.any() else math.inf)
    after = t >= last_ns
    end = float(np.max(np.abs(q[after] - step.points[-1][1]))) if after.any() else math.inf
    ok = max(at_points) <= step.point_tolerance and end <= step.end_tolerance
    text = (f'followed {len(step.points)} points: largest joint error at a point '
            f'{1e3 * max(at_points):.4f} mrad, from the end on {1e3 * end:.5f} mrad')
    return StepResult(step.name, 'trajectory', ok, text if ok else 'MISSED: ' + text, None,
                      None, start_ns, end_ns)


__all__ = [
    'COMMANDS', 'CONTROLLER_SET_PARAMETERS', 'DEFAULT_LEAD_S', 'DYNAMICS_GET_PARAMETERS',
    'DYNAMICS_PAUSE', 'DYNAMICS_STEP', 'EE_POSE', 'EE_TWIST', 'FRAME', 'IK_REQUEST',
    'IK_SOLUTION', 'JOINT_STATES', 'MODES', 'SCENARIO_TOPICS', 'SETTLE_WINDOW_S', 'STEP_GAP_S',
    'TARGET_JOINTS', 'TARGET_POSE', 'TARGET_TRAJECTORY', 'TARGET_WRENCH', 'TOLERANCE_M',
    'FollowTrajectory', 'FourierJoints', 'HoldPose', 'ImpedanceTarget', 'PushWrench',
    'ReachTarget', 'SetMode', 'SettleTracker', 'Step', 'StepInput', 'StepResult', 'excite_result',
    'follow_result', 'hold_result', 'joint_arrays', 'pose_at', 'preload_inputs', 'push_result',
    'refusal_reason', 'settle_result', 'speed_at', 'step_inputs', 'step_start_ns',
]
