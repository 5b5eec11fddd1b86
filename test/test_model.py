"""ArmParams: defaults, derived rod values, validation messages."""

import math

import pytest

from arm2r.model import ArmParams


def test_uniform_rod_defaults():
    p = ArmParams(l1=2.0, l2=1.0, m1=3.0, m2=1.5)
    assert p.r1 == 1.0 and p.r2 == 0.5
    assert math.isclose(p.I1, 3.0 * 4.0 / 12.0)
    assert math.isclose(p.I2, 1.5 * 1.0 / 12.0)
    assert p.gravity == (0.0, -9.81)
    assert p.reach_max == 3.0 and p.reach_min == 1.0


def test_explicit_non_uniform_values_kept():
    p = ArmParams(l1=1.0, r1=0.3, I1=0.01)
    assert (p.r1, p.I1) == (0.3, 0.01)


@pytest.mark.parametrize(('field', 'value', 'fragment'), [
    ('l1', 0.0, 'l1 must be > 0'),
    ('l2', -0.5, 'l2 must be > 0'),
    ('m1', 0.0, 'm1 must be > 0'),
    ('m2', float('nan'), 'm2 must be finite'),
    ('I1', -1e-3, 'I1 must be >= 0'),
    ('r1', 1.5, 'r1 must be in [0, l1'),
    ('r2', -0.1, 'r2 must be in [0, l2'),
    ('b1', -1.0, 'b1 must be >= 0'),
    ('tau1_max', 0.0, 'tau1_max must be > 0'),
    ('l1', float('inf'), 'l1 must be finite'),
    ('m1', 'heavy', 'm1 must be a real number'),
    ('m1', True, 'm1 must be a real number'),
])
def test_invalid_field_named_in_error(field, value, fragment):
    with pytest.raises(ValueError, match='ArmParams.' + fragment.replace('[', r'\[')) as err:
        ArmParams(**{field: value})
    assert repr(value) in str(err.value)


def test_invalid_gravity_and_crossed_limits():
    with pytest.raises(ValueError, match='gravity must be finite'):
        ArmParams(gravity=(0.0, float('inf')))
    with pytest.raises(ValueError, match='gravity must be a pair'):
        ArmParams(gravity=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match='q2_min must be < q2_max'):
        ArmParams(q2_min=1.0, q2_max=-1.0)


def test_infinite_position_limits_mean_no_limit():
    p = ArmParams(q1_min=-math.inf, q1_max=math.inf)
    assert math.isinf(p.q1_max)


def test_with_changes_recomputes_rod_values_only_when_defaulted():
    p = ArmParams(l1=1.0, m1=1.0)
    q = p.with_changes(l1=2.0)
    assert q.r1 == 1.0 and math.isclose(q.I1, 4.0 / 12.0)
    custom = ArmParams(l1=1.0, r1=0.2)
    assert custom.with_changes(l1=2.0).r1 == 0.2
    with pytest.raises(ValueError, match='l2 must be > 0'):
        p.with_changes(l2=0.0)


def test_singular_mass_matrix_rejected():
    # point mass of link 1 at joint 1 and a point-mass link 2: M is singular at q2 = 0
    with pytest.raises(ValueError, match='non-singular mass matrix'):
        ArmParams(r1=0.0, I1=0.0, I2=0.0)
    ArmParams(r1=0.0, I1=0.0, I2=1e-3)  # a little inertia on link 2 makes it regular
