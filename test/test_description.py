"""arm2r.description without DDS: which model a node computes with, the mismatch, frame_prefix.

Expected models are ArmParams written here; the URDF texts are arm2r.urdf's (tested against the
shipped file in test_urdf_model.py).
"""

from __future__ import annotations

import pytest

from arm2r.controller import ControllerConfig
from arm2r.description import ModelSource, check_frame_prefix, prefixed_frame
from arm2r.ik import KinematicsConfig
from arm2r.model import ArmParams
from arm2r.urdf import robot_description


def test_parameters_until_a_description_arrives_then_the_description():
    source = ModelSource(KinematicsConfig.from_values)
    assert source.build({'l1': 1.1}).arm.l1 == 1.1
    assert source.status()['model'] == 'parameters (no robot_description received yet)'
    config = source.offer(robot_description(ArmParams(l1=1.2, fc2=0.3)), {'l1': 1.1})
    assert (config.arm.l1, config.arm.r1, config.arm.fc2) == (1.2, 0.6, 0.3)
    assert source.status()['model'] == 'robot_description'
    assert source.error is None  # the parameters are not in use: no ERROR
    assert 'l1 1.1 vs 1.2' in source.mismatch


def test_gravity_stays_the_parameter_and_a_runtime_parameter_keeps_the_description():
    source = ModelSource(KinematicsConfig.from_values)
    source.offer(robot_description(ArmParams(l1=1.2)), {})
    config = source.build({'gravity': [0.0, -1.62], 'l1': 2.0, 'branch': 'up'})
    assert (config.arm.gravity, config.arm.l1, config.branch) == ((0.0, -1.62), 1.2, 'up')


def test_parameters_mode_uses_its_own_model_and_the_mismatch_is_an_error():
    source = ModelSource(KinematicsConfig.from_values)
    values = {'model_source': 'parameters', 'b1': 0.05}
    config = source.offer(robot_description(ArmParams(b1=0.05)), values)
    assert config.arm.b1 == 0.05 and source.error is None  # the same model: no error
    config = source.offer(robot_description(ArmParams(b1=0.07)), values)
    assert config.arm.b1 == 0.05
    assert source.error == ('model_source parameters and robot_description differ: models '
                            'differ: b1 0.05 vs 0.07')
    assert source.status()['model_mismatch'] == 'models differ: b1 0.05 vs 0.07'
    # the parameters changed to agree: the error clears
    assert source.build({**values, 'b1': 0.07}).arm.b1 == 0.07 and source.error is None


@pytest.mark.parametrize('text, reason', [
    ('', 'not XML'),
    ('<robot/>', "joint 'joint1' found 0 times"),
    (robot_description(ArmParams(), joint_names=('a', 'b')), "joint 'joint1' found 0 times"),
    (robot_description(ArmParams()).replace('effort="50.0"', 'effort="-1"'), 'tau1_max'),
    (12, 'must be text'),
])
def test_a_bad_description_is_refused_and_the_model_kept(text, reason):
    source = ModelSource(KinematicsConfig.from_values)
    source.offer(robot_description(ArmParams(l2=0.7)), {})
    result = source.offer(text, {})
    assert isinstance(result, str) and reason in result and '\n' not in result, result
    assert source.build({}).arm.l2 == 0.7
    assert (source.accepted, source.refused) == (1, 1)


def test_the_node_builders_cross_checks_cover_the_description():
    source = ModelSource(ControllerConfig.from_values)
    reason = source.offer(robot_description(ArmParams(tau2_max=20.0)), {})
    assert reason.startswith("robot_description refused: parameter 'max_effort'"), reason
    assert 'tau2_max = 20.0' in reason
    assert source.fields is None and source.build({}).arm.tau2_max == 25.0
    # with max_effort inside the described limit it is accepted
    config = source.offer(robot_description(ArmParams(tau2_max=20.0)),
                          {'max_effort': [50.0, 20.0]})
    assert config.arm.tau2_max == 20.0
    # a later parameter change beyond the description's limit is refused, naming why
    with pytest.raises(ValueError, match='with the robot_description model'):
        source.build({'max_effort': [50.0, 25.0]})


def test_the_joint_names_select_the_urdf_joints():
    source = ModelSource(KinematicsConfig.from_values)
    values = {'joint_names': ['shoulder', 'elbow']}
    text = robot_description(ArmParams(l1=1.4), joint_names=('shoulder', 'elbow'))
    assert source.offer(text, values).arm.l1 == 1.4


def test_bad_model_source_and_frame_prefix_values():
    source = ModelSource(KinematicsConfig.from_values)
    with pytest.raises(ValueError, match="'model_source' = 'yaml'"):
        source.build({'model_source': 'yaml'})
    for prefix in ('left arm/', 'left_arm', '/left_arm/', 'a//', '1a/', 'x/' * 101):
        with pytest.raises(ValueError, match='frame_prefix'):
            check_frame_prefix(prefix)
    assert check_frame_prefix('') == ''
    assert prefixed_frame('cell_1/left_arm/') == 'cell_1/left_arm/base_link'
    config = KinematicsConfig.from_values({'frame_prefix': 'right_arm/'})
    assert config.frame == 'right_arm/base_link'


def test_parameters_mode_is_never_blocked_by_the_description():
    """In parameters mode a description the node's cross-checks would refuse is still compared
    (the mismatch names it), and it blocks no parameter change."""
    source = ModelSource(ControllerConfig.from_values)
    values = {'model_source': 'parameters'}
    config = source.offer(robot_description(ArmParams(tau1_max=40.0)), values)
    assert config.arm.tau1_max == 50.0
    assert source.mismatch == 'models differ: tau1_max 50.0 vs 40.0'
    assert source.build({**values, 'max_effort': [50.0, 25.0]}).max_effort == (50.0, 25.0)
