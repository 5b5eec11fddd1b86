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
    with pytest.raises(ValueError, match=r'gravity(\[1\])? must be finite'):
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


def test_huge_and_tiny_links_are_judged_by_the_mass_matrix_not_by_overflow():
    # 1e77 m links: every derived constant is a finite float, so the arm is valid (before: an
    # OverflowError from (l1 + l2)**4 in the singularity check)
    big = ArmParams(l1=1e77, l2=1e77)
    assert big.reach_max == 2e77
    # links so long that det M overflows: a ValueError naming the field, not OverflowError
    with pytest.raises(ValueError, match='ArmParams.l1'):
        ArmParams(l1=1e200, l2=1e200)
    # a 1e-12 m link 2 on a 1 m link 1: det M > 0 (min over q: (I1 + m1 r1^2)(I2 + m2 r2^2)
    # + m2 l1^2 I2, about 0.47 of (I1 + m1 r1^2 + m2 l1^2)(I2 + m2 r2^2)): regular (before:
    # called singular by an absolute bound)
    tiny = ArmParams(l1=1.0, l2=1e-12)
    assert tiny.l2 == 1e-12
    ArmParams(l1=1e-9, l2=1e-9, m1=1e-6, m2=1e-6)  # scale-free: a tiny uniform arm is regular


@pytest.mark.parametrize('gravity', [('0.3', -9.81), (True, -9.81), (0.0, 10**400)])
def test_gravity_components_are_numbers(gravity):
    # strings and bools are not numbers; an integer beyond the float range is out of range
    with pytest.raises(ValueError, match='ArmParams.gravity'):
        ArmParams(gravity=gravity)


@pytest.mark.parametrize('value', [10**400, -10**400])
def test_integers_beyond_the_float_range_are_a_value_error(value):
    with pytest.raises(ValueError, match='ArmParams.l1'):
        ArmParams(l1=value)


def _count_builds(p):
    _count_builds.calls += 1
    return (p.l1, _count_builds.calls)


_count_builds.calls = 0


def test_derived_data_is_made_once_per_params_and_kept_with_them():
    p = ArmParams(l1=1.5)
    first = p.derived(_count_builds)
    assert p.derived(_count_builds) is first and _count_builds.calls == 1
    twin = ArmParams(l1=1.5)  # equal, but its own derived data
    assert twin == p and hash(twin) == hash(p) and twin.derived(_count_builds) is not first
    changed = p.with_changes(l1=2.0)  # a new object: derived afresh from its values
    assert changed.derived(_count_builds)[0] == 2.0 and _count_builds.calls == 3
    assert 'derived' not in repr(p)
