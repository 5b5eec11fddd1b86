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
    # no kinematics node: 30 s of joint targets at 20 Hz, both ends included
    'excitation': ('joint', {'/joint_states', '/clock', '/effort_controller/commands',
                             '/torque_controller/target_joints'},
                   ('/torque_controller/target_joints', 601)),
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

    path = _path(name)
    topic = EXPECTED[name][2][0]
    cls = (WrenchStamped if 'wrench' in topic else JointState if 'joints' in topic
           else PoseStamped)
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


def test_excitation_bag_runs_an_unseen_arm_along_its_fourier_targets():
    """The simulated arm is not the controller's (non-uniform, friction on); the targets are
    the series q(t) = q(0) + sum a sin(2 pi f t + phi) of the scenario, computed here by hand,
    and the arm follows them (the minimum-jerk smoothing delays it by a fraction of a second)."""
    import numpy as np
    from sensor_msgs.msg import JointState

    path = _path('excitation')
    params = json.loads(_metadata(path)['parameters'])
    sim, ctrl = params['dynamics'], params['torque_controller']
    for name in ('m1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        assert sim[name] != ctrl[name], name
    assert min(sim['fc1'], sim['fc2'], sim['r1'], sim['I1']) > 0.0
    targets = _decoded(path, '/torque_controller/target_joints', JointState)
    t = np.array([_stamp(m) for m in targets]) * 1e-9 - 0.1
    f = np.array([0.13, 0.31, 0.53, 0.87])
    a = np.array([[0.55, 0.35, 0.2, 0.08], [0.5, 0.4, 0.25, 0.1]])
    phi = np.array([[0.0, 1.1, 2.3, 0.7], [0.4, 2.0, 4.1, 1.3]])
    series = np.sum(a * np.sin(2 * np.pi * f * t[:, None, None] + phi), -1)
    positions = np.array([m.position for m in targets])
    assert np.allclose(positions - positions[0], series - series[0], atol=1e-12)
    assert np.allclose(positions[0], sim['initial_positions'], atol=1e-12)
    states = _joint_states(path)
    q = np.array([states[s][0] for s in sorted(states)])
    effort = np.array([states[s][2] for s in sorted(states)])
    assert np.all(np.abs(effort) < 0.8 * np.array([sim['tau1_max'], sim['tau2_max']]))
    assert np.all(np.ptp(q, axis=0) > 0.9 * np.ptp(positions, axis=0))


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
