"""urdf/arm2r.urdf matches the model: every number checked against the YAML and ArmParams.

Independent of the node code: the URDF is parsed with xml.etree, the YAML with PyYAML.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from helpers import fk_by_hand

from arm2r.model import ArmParams
from arm2r.params import ARM_PARAMETERS

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def robot() -> ET.Element:
    root = ET.parse(REPO / 'urdf' / 'arm2r.urdf').getroot()
    assert root.tag == 'robot' and root.get('name') == 'arm2r'
    return root


@pytest.fixture(scope='module')
def model() -> dict:
    """The arm model of config/arm2r.yaml (the /** section, rod defaults resolved by hand)."""
    data = yaml.safe_load((REPO / 'config' / 'arm2r.yaml').read_text())
    values = dict(data['/**']['ros__parameters'])
    for i in (1, 2):
        if values[f'r{i}'] < 0:
            values[f'r{i}'] = values[f'l{i}'] / 2.0
        if values[f'I{i}'] < 0:
            values[f'I{i}'] = values[f'm{i}'] * values[f'l{i}'] ** 2 / 12.0
    return values


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def _link(robot: ET.Element, name: str) -> ET.Element:
    found = robot.findall(f"link[@name='{name}']")
    assert len(found) == 1, f'link {name} defined {len(found)} times'
    return found[0]


def _joint(robot: ET.Element, name: str) -> ET.Element:
    found = robot.findall(f"joint[@name='{name}']")
    assert len(found) == 1, f'joint {name} defined {len(found)} times'
    return found[0]


def test_yaml_defaults_are_the_documented_arm():
    """The shipped YAML, ArmParams and the parameter specs agree on the model (brief values)."""
    data = yaml.safe_load((REPO / 'config' / 'arm2r.yaml').read_text())
    values = data['/**']['ros__parameters']
    specs = {s.name: s.default for s in ARM_PARAMETERS}
    p = ArmParams()
    expected = {'l1': 1.0, 'l2': 0.8, 'm1': 1.0, 'm2': 0.8, 'tau1_max': 50.0, 'tau2_max': 25.0,
                'q1_min': -2 * math.pi, 'q1_max': 2 * math.pi,
                'q2_min': -math.pi, 'q2_max': math.pi}
    for name, value in expected.items():
        assert values[name] == pytest.approx(value, abs=1e-15), name
        assert specs[name] == pytest.approx(value, abs=1e-15), name
        assert getattr(p, name) == pytest.approx(value, abs=1e-15), name
    assert values['r1'] < 0 and values['r2'] < 0 and values['I1'] < 0 and values['I2'] < 0


def test_links_and_tree(robot):
    assert sorted(link.get('name') for link in robot.findall('link')) == [
        'base_link', 'ee', 'link1', 'link2']
    tree = {j.get('name'): (j.get('type'), j.find('parent').get('link'),
                            j.find('child').get('link')) for j in robot.findall('joint')}
    assert tree == {
        'joint1': ('revolute', 'base_link', 'link1'),
        'joint2': ('revolute', 'link1', 'link2'),
        'ee_joint': ('fixed', 'link2', 'ee'),
    }


def test_joint_frames_axes_limits_and_friction(robot, model):
    joint1, joint2, tool = (_joint(robot, n) for n in ('joint1', 'joint2', 'ee_joint'))
    assert _floats(joint1.find('origin').get('xyz')) == [0.0, 0.0, 0.0]
    assert _floats(joint2.find('origin').get('xyz')) == pytest.approx([model['l1'], 0.0, 0.0])
    assert _floats(tool.find('origin').get('xyz')) == pytest.approx([model['l2'], 0.0, 0.0])
    for joint in (joint1, joint2, tool):
        assert _floats(joint.find('origin').get('rpy')) == [0.0, 0.0, 0.0]
    for i, joint in ((1, joint1), (2, joint2)):
        assert _floats(joint.find('axis').get('xyz')) == [0.0, 0.0, 1.0]
        limit = joint.find('limit')
        assert float(limit.get('lower')) == pytest.approx(model[f'q{i}_min'], abs=1e-15)
        assert float(limit.get('upper')) == pytest.approx(model[f'q{i}_max'], abs=1e-15)
        assert float(limit.get('effort')) == model[f'tau{i}_max']
        assert float(limit.get('velocity')) > 0.0
        dynamics = joint.find('dynamics')
        assert float(dynamics.get('damping')) == model[f'b{i}']
        assert float(dynamics.get('friction')) == model[f'fc{i}']


def test_inertials_are_uniform_rods(robot, model):
    p = ArmParams()
    for i in (1, 2):
        inertial = _link(robot, f'link{i}').find('inertial')
        mass = float(inertial.find('mass').get('value'))
        assert mass == model[f'm{i}'] == getattr(p, f'm{i}')
        com = _floats(inertial.find('origin').get('xyz'))
        assert com == pytest.approx([model[f'r{i}'], 0.0, 0.0], abs=1e-15)
        assert com[0] == pytest.approx(getattr(p, f'r{i}'), abs=1e-15)
        assert _floats(inertial.find('origin').get('rpy')) == [0.0, 0.0, 0.0]
        inertia = {k: float(v) for k, v in inertial.find('inertia').attrib.items()}
        rod = model[f'm{i}'] * model[f'l{i}'] ** 2 / 12.0
        assert inertia['izz'] == pytest.approx(rod, rel=1e-15)
        assert inertia['izz'] == pytest.approx(getattr(p, f'I{i}'), rel=1e-15)
        assert inertia['iyy'] == pytest.approx(rod, rel=1e-15)
        assert inertia['ixy'] == inertia['ixz'] == inertia['iyz'] == 0.0
        assert 0.0 < inertia['ixx'] < 1e-2  # thin rod: only its radius


def test_visual_cylinders_lie_along_x(robot, model):
    for i in (1, 2):
        visual = _link(robot, f'link{i}').find('visual')
        cylinder = visual.find('geometry/cylinder')
        assert float(cylinder.get('length')) == model[f'l{i}']
        assert _floats(visual.find('origin').get('xyz')) == pytest.approx(
            [model[f'l{i}'] / 2.0, 0.0, 0.0])
        # pitch pi/2 turns the cylinder's z axis onto x
        assert _floats(visual.find('origin').get('rpy')) == pytest.approx(
            [0.0, math.pi / 2.0, 0.0], abs=1e-15)


@pytest.mark.parametrize('q', [(0.3, 0.9), (-2.0, 1.5), (3.0, -2.5)])
def test_tool_frame_is_the_end_effector(robot, model, q):
    """Chaining the URDF joint frames (planar rotations about z) gives l1 c1 + l2 c12."""
    x = y = heading = 0.0
    for name, angle in (('joint1', q[0]), ('joint2', q[1]), ('ee_joint', 0.0)):
        ox, oy, _ = _floats(_joint(robot, name).find('origin').get('xyz'))
        x += ox * math.cos(heading) - oy * math.sin(heading)
        y += ox * math.sin(heading) + oy * math.cos(heading)
        heading += angle
    assert (x, y) == pytest.approx(fk_by_hand(model['l1'], model['l2'], q), abs=1e-12)
