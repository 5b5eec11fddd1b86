"""arm2r.urdf: robot_description from ArmParams and back, against the shipped URDF and YAML."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from helpers import arms
from hypothesis import given

from arm2r.model import ArmParams
from arm2r.params import arm_params_from_values
from arm2r.urdf import (
    MAX_URDF_CHARS,
    URDF_FIELDS,
    arm_params_from_urdf,
    model_mismatch,
    robot_description,
)

REPO = Path(__file__).resolve().parents[1]
SHIPPED = (REPO / 'urdf' / 'arm2r.urdf').read_text()


def _yaml_model() -> ArmParams:
    data = yaml.safe_load((REPO / 'config' / 'arm2r.yaml').read_text())
    return arm_params_from_values(dict(data['/**']['ros__parameters']))


def test_the_shipped_urdf_is_the_model_of_the_shipped_yaml():
    assert model_mismatch(arm_params_from_urdf(SHIPPED), _yaml_model()) is None


def test_the_generated_description_is_the_model_of_the_shipped_yaml():
    assert model_mismatch(arm_params_from_urdf(robot_description(_yaml_model())),
                          arm_params_from_urdf(SHIPPED)) is None


@given(arms(friction=True))
def test_round_trip_is_exact(p):
    q = arm_params_from_urdf(robot_description(p), gravity=p.gravity,
                             coulomb_eps=p.coulomb_eps)
    for name in URDF_FIELDS:
        assert getattr(q, name) == getattr(p, name), name  # repr() of a float round-trips
    assert model_mismatch(p, q) is None


def test_the_numbers_sit_where_a_urdf_reader_looks():
    p = ArmParams(l1=1.25, l2=0.5, m1=2.0, m2=0.75, r1=0.4, r2=0.1, I1=0.3, I2=0.02, b2=0.7,
                  fc1=0.2, q2_min=-2.5, tau2_max=12.0)
    root = ET.fromstring(robot_description(p, joint_names=('shoulder', 'elbow')))
    elbow = root.find("joint[@name='elbow']")
    assert elbow.find('origin').get('xyz') == '1.25 0 0'
    assert elbow.find('limit').get('lower') == '-2.5'
    assert elbow.find('limit').get('effort') == '12.0'
    assert elbow.find('dynamics').get('damping') == '0.7'
    assert root.find("joint[@name='shoulder']/dynamics").get('friction') == '0.2'
    assert root.find("joint[@name='ee_joint']/origin").get('xyz') == '0.5 0 0'
    link2 = root.find("link[@name='link2']/inertial")
    assert link2.find('mass').get('value') == '0.75'
    assert link2.find('origin').get('xyz') == '0.1 0 0'
    assert link2.find('inertia').get('izz') == '0.02'


def test_model_mismatch_names_the_fields():
    a = ArmParams(r1=0.4, I1=0.1, r2=0.3, I2=0.05)  # not rods: with_changes keeps them
    text = model_mismatch(a, a.with_changes(l1=1.2, b2=0.3))
    assert text == 'models differ: l1 1.0 vs 1.2, b2 0.0 vs 0.3'
    more = model_mismatch(a, a.with_changes(l1=1.2, l2=0.5, m1=2.0, m2=3.0))
    assert more.endswith(', m1 1.0 vs 2.0 and 1 more')


@pytest.mark.parametrize('text, reason', [
    ('x' * (MAX_URDF_CHARS + 1), 'characters, more than'),
    ('<robot', 'is not XML'),
    ('<model/>', 'the root element is <model>'),
    ('<robot name="a"/>', "joint 'joint1' found 0 times"),
    (SHIPPED.replace('type="revolute"', 'type="prismatic"', 1), "is 'prismatic'"),
    (SHIPPED.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1 0"/>', 1), 'axis must be 0 0 1'),
    (SHIPPED.replace('<mass value="1.0"/>', '<mass value="heavy"/>'), 'link1 mass must be a'),
    (SHIPPED.replace('<mass value="1.0"/>', '<mass value="-1.0"/>'), 'ArmParams.m1 must be > 0'),
])
def test_a_bad_description_is_one_short_reason(text, reason):
    with pytest.raises(ValueError) as err:
        arm_params_from_urdf(text)
    assert reason in str(err.value)
    assert len(str(err.value)) < 300
