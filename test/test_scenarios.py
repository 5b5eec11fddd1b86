"""The shipped scenario bags (bags/*.mcap, made by `make bags`): size, topics, metadata, content,
and that recording a scenario again gives the same joint states (1e-9)."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BAG_DIR = ROOT / 'bags'
PERIOD_NS = 10_000_000  # the default publish_rate, 100 Hz
LOOP = {'/joint_states', '/clock', '/effort_controller/commands',
        '/kinematics/end_effector_pose', '/kinematics/end_effector_twist'}
EXPECTED = {
    # bag: (controller mode, topics, (input topic, number of inputs) or None)
    'free_fall': (None, {'/joint_states', '/clock'}, None),
    'reach': ('joint', LOOP | {'/kinematics/ik_request', '/kinematics/ik_solution'},
              ('/kinematics/ik_request', 4)),
    # two pushes of (6 + 6 force targets at 20 Hz for 0.3 s each + 1 zero force)
    'wrench_push': ('wrench', LOOP | {'/torque_controller/target_wrench'},
                    ('/torque_controller/target_wrench', 26)),
    'impedance': ('cartesian', LOOP | {'/torque_controller/target_pose'},
                  ('/torque_controller/target_pose', 3)),
    # no kinematics node: one JointTrajectory (600 points over 60 s)
    'excitation': ('joint', {'/joint_states', '/clock', '/effort_controller/commands',
                             '/torque_controller/joint_trajectory'},
                   ('/torque_controller/joint_trajectory', 1)),
    # one JointTrajectory (5 points over 4 s), with the kinematics node
    'trajectory': ('joint', LOOP | {'/torque_controller/joint_trajectory'},
                   ('/torque_controller/joint_trajectory', 1)),
}


def _path(name: str) -> Path:
    path = BAG_DIR / f'{name}.mcap'
    assert path.is_file(), f'{path} missing: run `make bags`'
    return path


def _metadata(path: Path) -> dict[str, str]:
    from arm2r.bag import BagReader

    reader = BagReader(path)
    for _ in reader.messages():
        pass
    return reader.metadata.get('arm2r.scenario', {})


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _decoded(path: Path, topic: str, cls) -> list:
    from rclpy.serialization import deserialize_message

    from arm2r.bag import read_messages

    return [deserialize_message(data, cls) for _, _, _, data in read_messages(path, [topic])]


def _joint_states(path: Path) -> dict[int, tuple]:
    from sensor_msgs.msg import JointState

    return {_stamp(m): (tuple(m.position), tuple(m.velocity), tuple(m.effort))
            for m in _decoded(path, '/joint_states', JointState)}


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_bag_is_small_complete_and_has_the_expected_topics(name):
    from arm2r.bag import bag_summary

    path = _path(name)
    assert path.stat().st_size < 1_000_000
    summary = bag_summary(path)
    assert summary.complete, summary.error
    assert set(summary.topics) == EXPECTED[name][1]
    assert all(t.count > 0 for t in summary.topics.values()), summary.topics
    inputs = EXPECTED[name][2]
    if inputs is not None:
        assert summary.topics[inputs[0]].count == inputs[1]


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_metadata_holds_the_scenario_configuration(name):
    raw = _metadata(_path(name))
    assert raw, 'no arm2r.scenario metadata record'
    for key in ('name', 'nodes', 'mode', 'overrides', 'parameters', 'initial_positions',
                'initial_velocities', 'input_topics', 'steps', 'end_time'):
        assert key in raw, key
    meta = {k: json.loads(v) for k, v in raw.items()
            if k not in ('name', 'description', 'replay', 'format_version')}
    mode, _, inputs = EXPECTED[name]
    assert raw['name'] == name
    assert meta['mode'] == mode
    dynamics = meta['parameters']['dynamics']
    assert dynamics['lockstep'] is True
    assert meta['initial_positions'] == dynamics['initial_positions']
    assert meta['initial_velocities'] == dynamics['initial_velocities']
    if mode is None:
        assert meta['nodes'] == ['dynamics']
        assert set(meta['parameters']) == {'dynamics'}
        assert meta['input_topics'] == []
    else:
        nodes = {'dynamics', 'torque_controller'} | (
            set() if name == 'excitation' else {'kinematics'})
        assert set(meta['nodes']) == set(meta['parameters']) == nodes
        assert meta['parameters']['torque_controller']['mode'] == mode
        assert meta['overrides']['torque_controller']['mode'] == mode
        assert meta['input_topics'] == [inputs[0]]


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_joint_states_are_one_contiguous_run_covering_the_scenario(name):
    path = _path(name)
    stamps = sorted(_joint_states(path))
    end_time = json.loads(_metadata(path)['end_time'])
    assert stamps[0] <= 2 * PERIOD_NS
    assert stamps[-1] >= round(end_time * 1e9)
    assert {b - a for a, b in itertools.pairwise(stamps)} == {PERIOD_NS}


@pytest.mark.parametrize('name', ['reach', 'wrench_push', 'impedance', 'excitation'])
def test_inputs_are_stamped_after_the_first_recorded_state(name):
    """Replayable: each input takes effect at a stamp the replayed simulation still has ahead."""
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    path = _path(name)
    topic = EXPECTED[name][2][0]
    cls = (WrenchStamped if 'wrench' in topic else JointState if 'joints' in topic
           else JointTrajectory if 'trajectory' in topic else PoseStamped)
    first = min(_joint_states(path))
    stamps = [_stamp(m) for m in _decoded(path, topic, cls)]
    assert stamps == sorted(stamps)
    assert min(stamps) > first


def test_reach_bag_reaches_its_targets_and_refuses_the_unreachable_one():
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    path = _path('reach')
    requests = _decoded(path, '/kinematics/ik_request', PoseStamped)
    answers = {_stamp(m): list(m.position)
               for m in _decoded(path, '/kinematics/ik_solution', JointState)}
    assert sorted(answers) == sorted(_stamp(r) for r in requests)
    empty = [r for r in requests if not answers[_stamp(r)]]
    assert [(e.pose.position.x, e.pose.position.y) for e in empty] == [(2.0, 0.5)]
    poses = _decoded(path, '/kinematics/end_effector_pose', PoseStamped)
    final = poses[-1].pose.position
    assert math.hypot(final.x - (-0.6), final.y - 0.9) < 1e-3


def test_impedance_bag_ends_at_its_last_target():
    from geometry_msgs.msg import PoseStamped

    path = _path('impedance')
    targets = _decoded(path, '/torque_controller/target_pose', PoseStamped)
    last = targets[-1].pose.position
    final = _decoded(path, '/kinematics/end_effector_pose', PoseStamped)[-1].pose.position
    assert math.hypot(final.x - last.x, final.y - last.y) < 1e-3


def test_wrench_push_moves_the_end_effector_along_the_force():
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    path = _path('wrench_push')
    wrenches = _decoded(path, '/torque_controller/target_wrench', WrenchStamped)
    first_push = [w for w in wrenches if w.wrench.force.x > 0]
    assert first_push and all(w.wrench.force.y == 0.0 for w in first_push)
    poses = {_stamp(p): p.pose.position
             for p in _decoded(path, '/kinematics/end_effector_pose', PoseStamped)}
    start = _stamp(first_push[0])
    before = poses[max(s for s in poses if s <= start)]
    after = poses[min(s for s in poses if s >= start + 600_000_000)]  # end of the 2-phase push
    # Pushed along +x by more than 2 cm (the motion is M_x^-1 F, not parallel to F: the arm's
    # Cartesian inertia is anisotropic, so only the component along F is checked).
    assert after.x - before.x > 0.02


def test_excitation_bag_runs_an_unseen_arm_along_its_fourier_trajectory():
    """The simulated arm is not the controller's (non-uniform, friction on); the one
    JointTrajectory holds the series q(t) = q(0) + e(t) (s(t) - s(0)), s = sum a sin(2 pi f t +
    phi), e a quintic smoothstep in and out over 2 s, computed here by hand with its rate, and
    the arm follows it (computed torque with the default model: within 5 mrad)."""
    import numpy as np
    from trajectory_msgs.msg import JointTrajectory

    path = _path('excitation')
    params = json.loads(_metadata(path)['parameters'])
    sim, ctrl = params['dynamics'], params['torque_controller']
    for name in ('m1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        assert sim[name] != ctrl[name], name
    assert min(sim['fc1'], sim['fc2'], sim['r1'], sim['I1']) > 0.0
    (msg,) = _decoded(path, '/torque_controller/joint_trajectory', JointTrajectory)
    assert _stamp(msg) == 100_000_000 and list(msg.joint_names) == ['joint1', 'joint2']
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    assert len(t) == 600 and np.allclose(t, 0.1 * np.arange(1, 601), atol=1e-12)
    f = 2 * np.pi * np.array([0.1, 0.2, 0.3, 0.4])
    a = np.array([[0.27, 0.54, 0.49, 0.46], [0.96, 0.23, 0.54, 0.41]])
    phi = np.array([[0.3, 3.17, 3.04, 2.22], [5.68, 0.83, 1.27, 2.04]])
    s = np.sum(a * np.sin(f * t[:, None, None] + phi), -1) - np.sum(a * np.sin(phi), -1)
    sd = np.sum(a * f * np.cos(f * t[:, None, None] + phi), -1)
    x_in, x_out = np.clip(t / 2.0, 0, 1), np.clip((60.0 - t) / 2.0, 0, 1)
    e = (10 * x_in ** 3 - 15 * x_in ** 4 + 6 * x_in ** 5) * (10 * x_out ** 3 - 15 * x_out ** 4
                                                              + 6 * x_out ** 5)
    ed = (30 * x_in ** 2 * (1 - x_in) ** 2 * (10 * x_out ** 3 - 15 * x_out ** 4 + 6 * x_out ** 5)
          - 30 * x_out ** 2 * (1 - x_out) ** 2 * (10 * x_in ** 3 - 15 * x_in ** 4
                                                  + 6 * x_in ** 5)) / 2.0
    start = np.array([-0.49, 1.12])
    positions = np.array([p.positions for p in msg.points])
    velocities = np.array([p.velocities for p in msg.points])
    assert np.allclose(positions, start + e[:, None] * s, atol=1e-11)
    assert np.allclose(velocities, ed[:, None] * s + e[:, None] * sd, atol=1e-11)
    assert np.allclose(sim['initial_positions'], start, atol=1e-12)
    states = _joint_states(path)
    due = [states[100_000_000 + round(1e9 * x)][0] for x in t]
    assert np.abs(np.array(due) - positions).max() < 5e-3
    q = np.array([states[k][0] for k in sorted(states)])
    effort = np.array([states[k][2] for k in sorted(states)])
    assert np.all(np.abs(effort) < 0.8 * np.array([sim['tau1_max'], sim['tau2_max']]))
    assert np.all(np.ptp(q, axis=0) > 0.95 * np.ptp(positions, axis=0))


def test_free_fall_starts_horizontal_at_rest_and_loses_energy():
    import numpy as np

    from arm2r.dynamics import total_energy
    from arm2r.params import arm_params_from_values

    path = _path('free_fall')
    meta = json.loads(_metadata(path)['parameters'])['dynamics']
    p = arm_params_from_values(meta)
    states = _joint_states(path)
    ordered = [states[s] for s in sorted(states)]
    q = np.array([s[0] for s in ordered])
    qd = np.array([s[1] for s in ordered])
    effort = np.array([s[2] for s in ordered])
    assert meta['initial_positions'] == [0.0, 0.0]
    assert np.all(effort == 0.0)  # no controller: zero torque throughout
    assert abs(q[0, 0]) < 1e-2 and abs(qd[0, 0]) < 0.2  # one period after the start at rest
    assert q[:, 0].min() < -1.0  # it fell
    energy = total_energy(p, q, qd)
    assert np.all(np.diff(energy) <= 1e-9)  # damping only takes energy out
    assert energy[-1] < energy[0] - 0.1


def test_recording_again_gives_the_same_joint_states(ros_context, tmp_path):
    """`make bags` is deterministic: the reach scenario recorded again matches the shipped bag."""
    from arm2r.scenarios import SCENARIOS, record_scenario

    recording = record_scenario(SCENARIOS['reach'], tmp_path / 'reach.mcap', ros_context)
    assert all(r.ok for r in recording.results), [r.result for r in recording.results]
    shipped = _joint_states(_path('reach'))
    fresh = _joint_states(recording.path)
    end_ns = round(SCENARIOS['reach'].end * 1e9)
    common = sorted(set(shipped) & set(fresh))
    assert common[0] == min(shipped) == min(fresh)
    assert common[-1] >= end_ns
    worst = max(abs(a - b) for s in common
                for fa, fb in zip(shipped[s], fresh[s], strict=True)
                for a, b in zip(fa, fb, strict=True))
    assert worst <= 1e-9


def test_unknown_scenario_name_is_an_error(tmp_path, capsys):
    from arm2r.scenarios import main

    with pytest.raises(SystemExit) as exit_info:
        main(['--out', str(tmp_path), 'no_such_scenario'])
    assert exit_info.value.code == 2
    assert 'no_such_scenario' in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_bag_opens_with_the_rosbags_package(name):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from arm2r.bag import bag_summary

    store = get_typestore(Stores.ROS2_JAZZY)
    path = _path(name)
    count = 0
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
            count += 1
    assert count == bag_summary(path).message_count
