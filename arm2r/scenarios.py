"""Scenario bags (``make bags``): small, deterministic recordings of the real nodes.

``python -m arm2r.scenarios --out bags [NAME ...]`` records, for each scenario of
:data:`SCENARIOS`, the nodes of :func:`arm2r.ros.bringup.build_nodes` (or the simulator alone) in
lockstep with the in-process :class:`arm2r.bag.record.BagRecorder`, to ``<out>/<name>.mcap``:

* ``free_fall``: the simulator alone, no controller: the arm starts horizontal at rest and falls
  (lockstep with a 1 ms lockstep timeout, so the loop runs without commands: zero torque).
* ``reach``: joint mode, IK requests on ``kinematics/ik_request`` (one out of reach, refused).
* ``wrench_push``: wrench mode from the start, streams of force targets on
  ``torque_controller/target_wrench``.
* ``impedance``: cartesian mode, pose targets on ``torque_controller/target_pose``.
* ``excitation``: the simulator and the controller only (no kinematics), joint mode, one
  trajectory_msgs/JointTrajectory (:data:`EXCITATION`: 600 points with velocities over 60 s,
  a periodic Fourier series, :class:`FourierExcitation`) on ``torque_controller/joint_trajectory``,
  tracked by computed torque; the simulated arm is :data:`TRUE_ARM` (non-uniform links,
  friction on) while the controller keeps the default model: the bag ``bag identify`` is tested
  on (issue 14).
* ``trajectory``: joint mode, one trajectory_msgs/JointTrajectory (:data:`TRAJECTORY`, 5 points
  with velocities over 4 s) on ``torque_controller/joint_trajectory``, tracked by computed
  torque (issue 12).

Why joint targets through the controller rather than torques straight to the simulator: the
targets are known in advance, so they are preloaded stamped like every other scenario's inputs
(deterministic, replayable), the controller's feedback keeps the arm on the series within its
joint and effort limits whatever the true arm is, and the recorded efforts are what a real
controller applies (an open-loop torque series would let the unknown arm drift).

Determinism, so that a bag can be replayed and compared to 1e-9 (test/test_bag_replay.py):

* every input is stamped with the sim time at which it takes effect; the nodes hold a future
  stamp until they process the joint state with that stamp (docs/NODES.md);
* the recording itself works like a replay: the simulator is paused, every input of the
  scenario is published (:class:`arm2r.ros.driver.ScenarioDriver` preloads the scenario's
  steps), one period is stepped (``dynamics/step``: the controller has not seen the initial
  state, so that period has zero torque, as a lockstep timeout would), and the simulator is
  un-paused;
* one controller mode per bag (no runtime switch), and a long ``lockstep_timeout`` for
  closed-loop scenarios, so no wall-clock timing can change what is simulated;
* the configuration is stored in the bag as an MCAP metadata record named
  :data:`METADATA_NAME` (values are JSON): ``nodes``, ``mode``, ``overrides`` (the scenario's
  parameters over config/arm2r.yaml), ``parameters`` (every node's complete parameter values
  at start, so a replay does not depend on the YAML), ``initial_positions``,
  ``initial_velocities``, ``input_topics``, ``steps``, ``end_time``.

Recorded topics: ``/joint_states``, ``/clock``, ``/effort_controller/commands``, the scenario's
input topic, and the kinematics outputs (``end_effector_pose``, ``end_effector_twist``,
``ik_solution``); not the markers (size). Log times are sim time: the recorder runs with
``use_sim_time`` (``bag record --use-sim-time``), so each message is logged at the recorded
/clock's time when it arrived (a message can be logged one period before its stamp: /clock and
the message reach the recorder in either order), and ``bag play --clock`` or a Foxglove timeline
shows the simulated seconds, not the lockstep run's shorter wall time.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from arm2r.scenario_steps import (
    COMMANDS,
    EE_POSE,
    EE_TWIST,
    IK_REQUEST,
    IK_SOLUTION,
    JOINT_STATES,
    TARGET_JOINTS,
    TARGET_POSE,
    TARGET_TRAJECTORY,
    TARGET_WRENCH,
    FollowTrajectory,
    FourierJoints,
    ImpedanceTarget,
    PushWrench,
    ReachTarget,
    Step,
    StepResult,
)
from arm2r.stamps import seconds_to_ns

METADATA_NAME = 'arm2r.scenario'
FORMAT_VERSION = '1'
#: Wall seconds the simulator waits for a controller answer before integrating anyway. Long in
#: closed-loop scenarios: in a recording every period is answered, and a timeout firing on a
#: loaded machine would change the simulated torque.
CLOSED_LOOP_LOCKSTEP_TIMEOUT = 2.0
#: Parameters rclpy itself declares on every node that a replay must not set.
_NOT_REPLAYED = ('start_type_description_service',)


@dataclass(frozen=True)
class Scenario:
    """One bag: which nodes, which controller mode, parameter overrides, timed steps, end."""

    name: str
    description: str
    mode: str | None  # the controller mode; None = the simulator alone
    steps: tuple[Step, ...]
    end: float  # sim seconds
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    #: closed loop without the kinematics node (the controller's own target_joints input)
    without_kinematics: bool = False

    @property
    def nodes(self) -> tuple[str, ...]:
        if self.mode is None:
            return ('dynamics',)
        if self.without_kinematics:
            return ('dynamics', 'torque_controller')
        return ('dynamics', 'kinematics', 'torque_controller')

    @property
    def input_topics(self) -> tuple[str, ...]:
        topics = []
        for step in self.steps:
            topic = {ReachTarget: IK_REQUEST, PushWrench: TARGET_WRENCH,
                     ImpedanceTarget: TARGET_POSE, FourierJoints: TARGET_JOINTS,
                     FollowTrajectory: TARGET_TRAJECTORY}[type(step)]
            if topic not in topics:
                topics.append(topic)
        return tuple(topics)

    @property
    def recorded_topics(self) -> tuple[str, ...]:
        if self.mode is None:
            return (JOINT_STATES, '/clock')
        if 'kinematics' not in self.nodes:
            return (JOINT_STATES, '/clock', COMMANDS) + self.input_topics
        outputs = (EE_POSE, EE_TWIST) + ((IK_SOLUTION,) if IK_REQUEST in self.input_topics
                                         else ())
        return (JOINT_STATES, '/clock', COMMANDS) + self.input_topics + outputs

    def node_overrides(self) -> dict[str, dict[str, Any]]:
        """Parameter overrides per node (over config/arm2r.yaml), incl. the lockstep wiring."""
        out = {name: dict(values) for name, values in self.overrides.items()}
        dynamics = out.setdefault('dynamics', {})
        dynamics['lockstep'] = True
        if self.mode is not None:
            dynamics.setdefault('lockstep_timeout', CLOSED_LOOP_LOCKSTEP_TIMEOUT)
            out.setdefault('torque_controller', {})['mode'] = self.mode
        return out


@dataclass(frozen=True)
class FourierExcitation:
    """A periodic excitation for identification, as JointTrajectory points (issue 14).

    ``q_i(t) = q_i(0) + e(t) (s_i(t) - s_i(0))``, ``s_i(t) = sum_k a_ik sin(2 pi f_k t +
    phi_ik)`` (rad; f in Hz, t in s from the trajectory's start), with the envelope ``e(t)`` a
    quintic smoothstep from 0 to 1 over the first ``ramp`` seconds and back to 0 over the last
    ``ramp``, so the arm starts and ends at rest at ``q(0)`` (a JointTrajectory must end at
    rest; a start with the series' full speed kicked the torque range up by half). Periodic:
    every f_k a multiple of ``1 / period``, so a longer run adds periods rather than rarer phase
    alignments (the torque range, and with it a noise of 1 % of the range, stays that of one
    period). Velocities ``qd = e' (s - s(0)) + e s'`` (rad/s).
    """

    offsets: tuple[float, float]
    frequencies: tuple[float, ...]
    amplitudes: tuple[tuple[float, ...], tuple[float, ...]]
    phases: tuple[tuple[float, ...], tuple[float, ...]]
    duration: float
    ramp: float = 2.0
    rate: float = 10.0  # points per second

    def sample(self, t) -> tuple[Any, Any]:
        """``(q, qd)`` at times ``t`` (s, shape (N,)): (N, 2) rad and rad/s."""
        import numpy as np

        t = np.asarray(t, float)
        w = 2.0 * math.pi * np.asarray(self.frequencies)
        amp, phase = np.asarray(self.amplitudes), np.asarray(self.phases)
        arg = w * t[:, None, None] + phase
        s = np.sum(amp * np.sin(arg), -1) - np.sum(amp * np.sin(phase), -1)
        sd = np.sum(amp * w * np.cos(arg), -1)
        up, up_rate = _smoothstep(t / self.ramp)
        down, down_rate = _smoothstep((self.duration - t) / self.ramp)
        e = (up * down)[:, None]
        e_rate = ((up_rate * down - up * down_rate) / self.ramp)[:, None]
        return np.asarray(self.offsets) + e * s, e_rate * s + e * sd

    def points(self) -> tuple[tuple[float, tuple[float, float], tuple[float, float]], ...]:
        """(time_from_start s, positions, velocities) every 1/rate s from 1/rate to duration
        (the last at rest), rounded to 1e-12 (the bag stores what the test recomputes)."""
        times = [k / self.rate for k in range(1, round(self.duration * self.rate) + 1)]
        q, qd = self.sample(times)
        return tuple((t, (round(float(a), 12), round(float(b), 12)),
                      (round(float(c), 12), round(float(d), 12)))
                     for t, (a, b), (c, d) in zip(times, q, qd, strict=True))


def _smoothstep(x):
    """``(S(x), S'(x))`` of ``S = 10 x^3 - 15 x^4 + 6 x^5`` on [0, 1] (0 before, 1 after)."""
    import numpy as np

    x = np.clip(x, 0.0, 1.0)
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x), 30.0 * x * x * (1.0 - x) ** 2


#: The simulated arm of the excitation scenario: parameters no node defaults to (links not
#: uniform rods, heavier link 1, COM of link 2 inboard, viscous and Coulomb friction).
TRUE_ARM = {'m1': 1.4, 'm2': 0.9, 'r1': 0.42, 'r2': 0.33, 'I1': 0.15, 'I2': 0.035,
            'b1': 0.3, 'b2': 0.15, 'fc1': 0.4, 'fc2': 0.2}
#: Period 10 s (0.1 to 0.4 Hz), amplitudes and phases from a random search minimising the
#: standard errors of b1, fc1, b2, fc2 per second (ordinary least squares with the true
#: accelerations, effort noise 1 % of each joint's range): per second of data a 3.1 times
#: smaller standard error on b1 than the former 4-frequency series, mostly by a smaller torque
#: range (18 N m instead of 37 on joint 1: the noise is 1 % of it). Peak efforts about a third
#: of tau_max, q2 within +-1.6 rad (test_bag_identify, test_scenarios). 60 s: every base
#: parameter within 5 % with the noise of issue 14 (standard errors of 1.2 % at most,
#: test_bag_identify; docs/derivation.md section 8).
EXCITATION_SERIES = FourierExcitation(
    offsets=(-0.49, 1.12), frequencies=(0.1, 0.2, 0.3, 0.4),
    amplitudes=((0.27, 0.54, 0.49, 0.46), (0.96, 0.23, 0.54, 0.41)),
    phases=((0.3, 3.17, 3.04, 2.22), (5.68, 0.83, 1.27, 2.04)), duration=60.0)
#: Tracked by computed torque with the default model (not the true arm): the joint error was
#: 1.9 mrad at most at the points and 0.19 mrad from the end on (the nodes' trajectory gains);
#: the tolerances only catch a trajectory that was not followed.
EXCITATION = FollowTrajectory('excitation', EXCITATION_SERIES.points(), point_tolerance=0.01,
                              end_tolerance=0.005, settle=1.0, at=0.1)


#: 5 points over 4 s from the default initial position (0.3, 0.9) rad, with velocities (a
#: cubic spline), at rest at the last; the bar of issue 12 is 2 mrad at the points, 0.1 mrad
#: from the end on.
TRAJECTORY = FollowTrajectory(
    'trajectory', tuple((0.8 * (k + 1), (round(0.3 + 0.25 * math.sin(k + 1), 6),
                                         round(0.9 - 0.2 * (k + 1), 6)),
                         (0.0, 0.0) if k == 4 else (round(0.06 * math.cos(k + 1), 6), -0.2))
                        for k in range(5)), at=0.5)


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario(
        'free_fall',
        'the simulator alone (no controller, zero torque): the arm starts horizontal at rest '
        'and falls under gravity, a damped double pendulum',
        mode=None, steps=(), end=3.0,
        overrides={'dynamics': {'initial_positions': [0.0, 0.0], 'lockstep_timeout': 0.001}}),
    Scenario(
        'reach',
        'joint mode: IK requests to three reachable targets and one out of reach (refused, '
        'empty IK answer); the IK answer drives the controller joint target',
        mode='joint', end=8.0, steps=(
            ReachTarget('reach A', 1.2, 0.3, at=0.1),
            ReachTarget('reach B', 0.4, 1.1, at=2.5),
            ReachTarget('unreachable', 2.0, 0.5, reachable=False, at=4.9),
            ReachTarget('reach C', -0.6, 0.9, at=5.0),
        )),
    Scenario(
        'wrench_push',
        'wrench mode from the start: two pushes, each a 20 Hz stream of force targets '
        '(accelerate, brake, then zero force) after which the controller holds the pose',
        mode='wrench', end=5.0, steps=(
            PushWrench('push +x', ((1.0, 0.0, 0.3), (-1.0, 0.0, 0.3)), at=0.1),
            PushWrench('push -y', ((0.0, -1.0, 0.3), (0.0, 1.0, 0.3)), at=2.5),
        )),
    Scenario(
        'impedance',
        'cartesian mode: Cartesian impedance to three pose targets',
        mode='cartesian', end=6.0, steps=(
            ImpedanceTarget('impedance E', 1.15, 0.95, at=0.1),
            ImpedanceTarget('impedance F', 1.05, 0.95, at=2.1),
            ImpedanceTarget('impedance G', 1.15, 1.1, at=4.1),
        )),
    Scenario(
        'excitation',
        'identification excitation: the simulator (an arm with non-uniform links and friction) '
        'and the controller (default model) in joint mode, one JointTrajectory of 600 points '
        'along a periodic Fourier series for 60 s, tracked by computed torque',
        mode='joint', end=61.5, steps=(EXCITATION,), without_kinematics=True,
        overrides={'dynamics': {**TRUE_ARM, 'initial_positions':
                                list(EXCITATION_SERIES.offsets)}}),
    Scenario(
        'trajectory',
        'joint mode: one JointTrajectory of 5 points with velocities over 4 s on '
        'torque_controller/joint_trajectory, tracked by computed torque, then held',
        mode='joint', end=5.5, steps=(TRAJECTORY,)),
)}


def step_record(step: Step) -> dict[str, Any]:
    """A step as JSON-able data (its dataclass fields plus its type name)."""
    return {'type': type(step).__name__, **asdict(step)}


def node_parameters(node) -> dict[str, Any]:
    """Every parameter value of a node (JSON-able), except rclpy's own start-up switches."""
    values = {}
    for name, parameter in sorted(node.get_parameters_by_prefix('').items()):
        if name in _NOT_REPLAYED or parameter.value is None:
            continue
        value = parameter.value
        if not isinstance(value, (bool, int, float, str)):
            value = list(value)
        values[name] = value
    return values


def build_scenario_nodes(scenario: Scenario, context=None, overrides=None) -> list:
    """The nodes of a scenario, built with ``overrides`` (default: the scenario's own).

    Closed-loop scenarios use :func:`arm2r.ros.bringup.build_nodes`; the simulator-alone one a
    :class:`~arm2r.ros.dynamics_node.DynamicsNode` on the same package config file.
    """
    from rclpy.parameter import Parameter

    from arm2r.ros.bringup import build_nodes, config_file
    from arm2r.ros.dynamics_node import DynamicsNode

    from arm2r.ros.torque_controller_node import TorqueControllerNode

    overrides = scenario.node_overrides() if overrides is None else overrides
    if 'kinematics' in scenario.nodes:
        return list(build_nodes(context=context, overrides=overrides, lockstep=True))
    classes = {'dynamics': DynamicsNode, 'torque_controller': TorqueControllerNode}
    # as bringup: only the simulator is the clock
    sim_time = {'dynamics': False, 'torque_controller': True}
    nodes = []
    for name in scenario.nodes:
        values = {**overrides.get('/**', {}), **overrides.get(name, {}),
                  'use_sim_time': sim_time[name]}
        nodes.append(classes[name](
            context=context, cli_args=['--ros-args', '--params-file', str(config_file())],
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]))
    return nodes


@dataclass
class Recording:
    """What :func:`record_scenario` wrote."""

    path: Path
    results: list[StepResult]
    metadata: dict[str, str]
    messages: int
    size_bytes: int
    wall_seconds: float


def scenario_metadata(scenario: Scenario, nodes: Sequence) -> dict[str, str]:
    """The metadata record (string values, JSON-encoded) describing a scenario's bag."""
    parameters = {node.get_name(): node_parameters(node) for node in nodes}
    dynamics = parameters['dynamics']
    return {
        'format_version': FORMAT_VERSION,
        'name': scenario.name,
        'description': scenario.description,
        'nodes': json.dumps(list(scenario.nodes)),
        'mode': json.dumps(scenario.mode),
        'overrides': json.dumps(scenario.node_overrides(), sort_keys=True),
        'parameters': json.dumps(parameters, sort_keys=True),
        'initial_positions': json.dumps(dynamics['initial_positions']),
        'initial_velocities': json.dumps(dynamics['initial_velocities']),
        'input_topics': json.dumps(['/' + t for t in scenario.input_topics]),
        'steps': json.dumps([step_record(s) for s in scenario.steps]),
        'end_time': json.dumps(scenario.end),
        'replay': ('build the nodes with "parameters" (lockstep), pause the simulator '
                   '(dynamics/pause), publish every message of "input_topics" and wait until '
                   'they were received, step one period (dynamics/step), un-pause, run until '
                   'the last joint_states stamp'),
    }


def record_scenario(scenario: Scenario, path: str | Path, context=None) -> Recording:
    """Record ``scenario`` to ``path`` (overwritten); an rclpy context must be initialised."""
    from arm2r.bag import bag_summary
    from arm2r.bag.record import BagRecorder
    from arm2r.ros.common import make_executor
    from arm2r.ros.driver import ScenarioDriver

    wall_start = time.monotonic()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    executor = make_executor(context)
    # The driver first: it then receives the simulator's initial state (sim time 0).
    driver = ScenarioDriver(executor, context)
    nodes = build_scenario_nodes(scenario, context)
    recorder = None
    try:
        for node in nodes:
            executor.add_node(node)
        metadata = scenario_metadata(scenario, nodes)
        # After the nodes and the driver: every recorded topic has its publisher by now.
        recorder = BagRecorder(str(path), topics=['/' + t.lstrip('/')
                                                  for t in scenario.recorded_topics],
                               context=context, overwrite=True, discovery_period=0.1,
                               use_sim_time=True)
        recorder.writer.add_metadata(METADATA_NAME, metadata)
        executor.add_node(recorder)
        driver.start_lockstep(preload=scenario.steps)
        results = driver.run(scenario.steps, preloaded=True, end_s=scenario.end)
        driver.wait_for_sim_time(seconds_to_ns(scenario.end))
        driver.pause_simulation(True)
        driver.spin_for(0.1)  # the recorder takes the last messages
    finally:
        if recorder is not None:
            recorder.close()
            executor.remove_node(recorder)
            recorder.destroy_node()
        for node in nodes:
            if node in executor.get_nodes():
                executor.remove_node(node)
            node.destroy_node()
        driver.destroy()
        executor.shutdown()
    summary = bag_summary(path)
    return Recording(path, results, metadata, summary.message_count, summary.size_bytes,
                     time.monotonic() - wall_start)


def read_scenario_metadata(path: str | Path) -> dict[str, Any]:
    """The :data:`METADATA_NAME` record of a bag, JSON values decoded (KeyError if absent)."""
    from arm2r.bag import BagReader

    reader = BagReader(path)
    for _ in reader.messages():
        pass  # the reader collects the metadata records while streaming the file
    raw = reader.metadata[METADATA_NAME]
    out: dict[str, Any] = {}
    for key, value in raw.items():
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m arm2r.scenarios --out bags [NAME ...]``."""
    import rclpy
    from rclpy.context import Context

    parser = argparse.ArgumentParser(
        prog='scenarios', description='Record the arm2r scenario bags (deterministic, '
        'replayable MCAP files): ' + ', '.join(SCENARIOS) + '.')
    parser.add_argument('--out', default='bags', metavar='DIR',
                        help='output directory (default: bags/)')
    parser.add_argument('names', nargs='*', metavar='NAME',
                        help='scenarios to record (default: all)')
    args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    unknown = [n for n in args.names if n not in SCENARIOS]
    if unknown:
        parser.error(f'unknown scenario(s) {", ".join(unknown)} (have {", ".join(SCENARIOS)})')
    context = Context()
    rclpy.init(args=[], context=context)
    failed = False
    try:
        for name in args.names or list(SCENARIOS):
            recording = record_scenario(SCENARIOS[name], Path(args.out) / f'{name}.mcap',
                                        context)
            bad = [r for r in recording.results if not r.ok]
            failed |= bool(bad)
            print(f'{recording.path}: {recording.messages} messages, '
                  f'{recording.size_bytes / 1024:.1f} KiB, {recording.wall_seconds:.1f} s wall'
                  + ''.join(f'\n  {r.name}: {r.result}' for r in recording.results))
    finally:
        rclpy.try_shutdown(context=context)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
