"""Joint trajectories (arm2r.trajectory) against hand-derived spline formulas.

Expected values are written out here independently of the module:

* linear: q(t) = qa + (qb - qa) (t - ta) / (tb - ta);
* cubic: the Hermite basis in s = (t - ta) / T, q = h00 qa + h10 T va + h01 qb + h11 T vb with
  h00 = 2s^3 - 3s^2 + 1, h10 = s^3 - 2s^2 + s, h01 = -2s^3 + 3s^2, h11 = s^3 - s^2;
* quintic: the 6x6 boundary-value system (q, qd, qdd at both ends) solved by numpy.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from helpers import assert_close

from arm2r.trajectory import (
    MAX_POINTS,
    MAX_SEGMENTS,
    Tolerances,
    Trajectory,
    TrajectoryPoint,
    validate_points,
)

S = 1_000_000_000  # ns per s, written out here
P = TrajectoryPoint
LIMITS = [(-math.pi, math.pi), (-2.0, 2.0)]


# --------------------------------------------------------------------------- hand formulas

def linear(ta, qa, tb, qb, t):
    return qa + (qb - qa) * (t - ta) / (tb - ta)


def hermite(ta, qa, va, tb, qb, vb, t):
    """(q, qd, qdd) of the cubic Hermite segment at t (times in s)."""
    T = tb - ta
    s = (t - ta) / T
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, \
        s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, \
        3 * s**2 - 2 * s
    e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    q = h00 * qa + h10 * T * va + h01 * qb + h11 * T * vb
    qd = (d00 * qa + d01 * qb) / T + d10 * va + d11 * vb
    qdd = (e00 * qa + e01 * qb) / T**2 + (e10 * va + e11 * vb) / T
    return q, qd, qdd


def quintic(ta, a, tb, b, t):
    """(q, qd, qdd) at t of the quintic with a = (q, qd, qdd) at ta and b at tb (s)."""
    T = tb - ta
    rows = [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
            [1, T, T**2, T**3, T**4, T**5], [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
            [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3]]
    c = np.linalg.solve(np.array(rows, dtype=float), np.array([*a, *b], dtype=float))
    x = t - ta
    q = sum(c[k] * x**k for k in range(6))
    qd = sum(k * c[k] * x**(k - 1) for k in range(1, 6))
    qdd = sum(k * (k - 1) * c[k] * x**(k - 2) for k in range(2, 6))
    return q, qd, qdd


# --------------------------------------------------------------------------- strategies

values = st.floats(-3.0, 3.0)


@st.composite
def point_lists(draw, order=None, min_gap_ns=1_000_000):
    """2-joint points with strictly increasing times (first may be 0, gaps >= ``min_gap_ns``)
    and the fields of ``order`` (1 positions, 3 + velocities, 5 + accelerations; drawn when
    None)."""
    order = draw(st.sampled_from([1, 3, 5])) if order is None else order
    count = draw(st.integers(1, 6))
    gaps = draw(st.lists(st.integers(min_gap_ns, 2 * S), min_size=count, max_size=count))
    first = draw(st.sampled_from([0, gaps[0]]))
    times = [first + sum(gaps[1:k + 1]) for k in range(count)]
    pair = st.tuples(values, values)
    return [P(t, draw(pair), (draw(pair) if t != times[-1] else (0.0, 0.0)) if order >= 3
              else None, draw(pair) if order == 5 else None) for t in times]


# --------------------------------------------------------------------------- sampling

@given(point_lists(), st.tuples(values, values), st.tuples(values, values))
def test_every_point_is_sampled_exactly_with_its_given_derivatives(points, q0, v0):
    traj = Trajectory(0, q0, v0, (0.5, -0.5), points, 0)
    for p in points:
        q, qd, qdd = traj.sample(p.time_from_start_ns)
        assert q == tuple(p.positions)
        if p is points[-1]:
            assert qd == (0.0, 0.0) and qdd == (0.0, 0.0)  # the hold from the end on
        else:
            if p.velocities is not None:
                assert qd == tuple(p.velocities)
            if p.accelerations is not None:
                assert qdd == tuple(p.accelerations)


def test_positions_only_are_linear_segments_from_the_start_position():
    points = [P(1 * S, (1.0, -1.0)), P(3 * S, (2.0, 1.0))]
    traj = Trajectory(0, (0.0, 0.5), (9.0, 9.0), (9.0, 9.0), points, 0)  # start qd unused
    assert traj.order == 1
    for t_ns, (ta, qa, tb, qb) in [(250_000_000, (0, (0.0, 0.5), 1, (1.0, -1.0))),
                                   (1_500_000_000, (1, (1.0, -1.0), 3, (2.0, 1.0))),
                                   (2_999_000_000, (1, (1.0, -1.0), 3, (2.0, 1.0)))]:
        q, qd, qdd = traj.sample(t_ns)
        t = t_ns / S
        assert_close(q, [linear(ta, qa[j], tb, qb[j], t) for j in range(2)], atol=1e-12)
        assert_close(qd, [(qb[j] - qa[j]) / (tb - ta) for j in range(2)], atol=1e-12)
        assert qdd == (0.0, 0.0)


def test_cubic_matches_the_hermite_basis_and_the_given_velocities():
    points = [P(1 * S, (1.0, 1.0), (0.5, 2.0)), P(3 * S, (2.0, -1.0), (0.0, 0.0))]
    traj = Trajectory(0, (0.0, 0.0), (1.0, -1.0), None, points, 0)
    assert traj.order == 3
    knots = [(0.0, (0.0, 0.0), (1.0, -1.0)), (1.0, (1.0, 1.0), (0.5, 2.0)),
             (3.0, (2.0, -1.0), (0.0, 0.0))]
    for (ta, qa, va), (tb, qb, vb) in zip(knots, knots[1:], strict=False):
        for s in (0.1, 0.37, 0.5, 0.9):
            t = ta + s * (tb - ta)
            got = traj.sample(round(t * S))
            t = round(t * S) / S
            for j in range(2):
                want = hermite(ta, qa[j], va[j], tb, qb[j], vb[j], t)
                assert_close([got[0][j], got[1][j], got[2][j]], want, atol=1e-9)
    assert traj.sample(0)[1] == (1.0, -1.0)  # the start state's velocity is the first knot's
    assert traj.sample(1 * S)[1] == (0.5, 2.0)


@given(point_lists(order=3, min_gap_ns=100_000_000))
def test_cubic_is_c1_at_the_knots(points):
    traj = Trajectory(0, (0.0, 0.0), (0.0, 0.0), None, points, 0)
    for p in points[:-1]:
        t = p.time_from_start_ns
        if t == 0:
            continue
        left, right = traj.sample(t - 1), traj.sample(t)
        # One ns before the knot q and qd differ from the knot's by at most 1 ns times their
        # derivative (qdd is linear on a cubic segment, so its value at t - 1 ns bounds it).
        assert_close(left[0], right[0], atol=2e-9 * max(map(abs, left[1])) + 1e-12)
        assert_close(left[1], right[1], atol=2e-9 * max(map(abs, left[2])) + 1e-12)


@given(point_lists(order=5, min_gap_ns=100_000_000))
def test_quintic_is_c2_at_the_knots(points):
    traj = Trajectory(0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), points, 0)
    for p in points[:-1]:
        t = p.time_from_start_ns
        if t == 0:
            continue
        left, right = traj.sample(t - 1), traj.sample(t)
        # q and qd within 1 ns times their derivative; qdd within twice its change over the
        # ns before (the jerk is continuous inside a segment): a jump in qdd is far above that
        jerk = max(abs(a - b) for a, b in zip(traj.sample(t - 2)[2], left[2], strict=True))
        assert_close(left[0], right[0], atol=2e-9 * max(map(abs, left[1])) + 1e-12)
        assert_close(left[1], right[1], atol=2e-9 * max(map(abs, left[2])) + 1e-12)
        assert_close(left[2], right[2], atol=2 * jerk + 1e-9)


def test_quintic_matches_the_boundary_value_solution_and_is_c2():
    points = [P(1 * S, (1.0, 0.5), (0.5, -1.0), (2.0, 0.0)),
              P(2_500_000_000, (-0.5, 1.5), (0.0, 1.0), (0.0, -3.0))]
    start = ((0.2, -0.3), (0.1, 0.4), (-1.0, 1.0))
    traj = Trajectory(0, *start, points, 0, allow_nonzero_end_velocity=True)
    assert traj.order == 5
    knots = [(0.0, start), (1.0, (points[0][1], points[0][2], points[0][3])),
             (2.5, (points[1][1], points[1][2], points[1][3]))]
    for (ta, a), (tb, b) in zip(knots, knots[1:], strict=False):
        for s in (0.05, 0.3, 0.5, 0.77, 0.999):
            t_ns = round((ta + s * (tb - ta)) * S)
            got = traj.sample(t_ns)
            for j in range(2):
                want = quintic(ta, [a[0][j], a[1][j], a[2][j]], tb, [b[0][j], b[1][j], b[2][j]],
                               t_ns / S)
                assert_close([got[0][j], got[1][j], got[2][j]], want, atol=1e-8)
    left, right = traj.sample(1 * S - 1), traj.sample(1 * S)
    assert right == ((1.0, 0.5), (0.5, -1.0), (2.0, 0.0))
    for k in range(3):
        assert_close(left[k], right[k], atol=1e-6)


def test_hold_before_the_start_and_after_the_end():
    points = [P(1 * S, (1.0, 1.0), (1.0, 1.0)), P(2 * S, (2.0, -1.0), (0.5, 0.5))]
    traj = Trajectory(5 * S, (0.3, -0.2), (0.7, 0.7), None, points, 5 * S,
                      allow_nonzero_end_velocity=True)  # still at rest from the end on
    assert traj.end_ns == 7 * S
    assert traj.sample(5 * S - 1) == ((0.3, -0.2), (0.0, 0.0), (0.0, 0.0))
    assert traj.sample(0) == ((0.3, -0.2), (0.0, 0.0), (0.0, 0.0))
    for t in (7 * S, 7 * S + 1, 100 * S):
        assert traj.sample(t) == ((2.0, -1.0), (0.0, 0.0), (0.0, 0.0))
        assert traj.is_done(t)
    assert not traj.is_done(7 * S - 1)


def test_zero_stamp_means_t0_and_a_first_point_at_zero_starts_without_a_segment():
    traj = Trajectory(4 * S, (0.0, 0.0), None, None, [P(0, (1.0, 1.0)), P(1 * S, (2.0, 2.0))], 0)
    assert traj.start_ns == 4 * S
    assert traj.sample(4 * S) == ((1.0, 1.0), (1.0, 1.0), (0.0, 0.0))
    assert traj.sample(4 * S - 1)[0] == (0.0, 0.0)


def test_a_future_stamp_stretches_the_first_segment_from_t0():
    traj = Trajectory(1 * S, (0.0, 0.0), None, None, [P(1 * S, (3.0, -3.0))], 2 * S)
    assert traj.end_ns == 3 * S
    q, _, _ = traj.sample(2 * S)
    assert_close(q, [linear(1, 0.0, 3, 3.0, 2), linear(1, 0.0, 3, -3.0, 2)], atol=1e-12)


def test_a_past_stamp_joins_the_start_to_the_first_point_still_ahead():
    points = [P(0, (9.0, 9.0)), P(1 * S, (8.0, 8.0)), P(4 * S, (1.0, 2.0))]
    traj = Trajectory(2 * S, (0.0, 0.0), None, None, points, 1 * S)  # points due at 1, 2, 5 s
    # point 1 is due at t0 exactly: it starts there; point 0 (1 s) is skipped
    assert traj.sample(2 * S)[0] == (8.0, 8.0)
    q, _, _ = traj.sample(3 * S)
    assert_close(q, [linear(2, 8.0, 5, 1.0, 3), linear(2, 8.0, 5, 2.0, 3)], atol=1e-12)
    late = Trajectory(3 * S, (0.0, 0.0), None, None, points, 1 * S)
    q, _, _ = late.sample(4 * S)
    assert_close(q, [linear(3, 0.0, 5, 1.0, 4), linear(3, 0.0, 5, 2.0, 4)], atol=1e-12)


def test_hold_is_constant():
    traj = Trajectory.hold(2 * S, (0.4, -0.1))
    for t in (0, 2 * S, 3 * S):
        assert traj.sample(t) == ((0.4, -0.1), (0.0, 0.0), (0.0, 0.0))
    assert traj.is_done(2 * S)


# --------------------------------------------------------------------------- replacement

def old_trajectory():
    return Trajectory(0, (0.0, 0.0), None, None,
                      [P(1 * S, (1.0, 2.0)), P(3 * S, (3.0, 0.0)), P(5 * S, (0.0, 0.0))], 0)


def test_replace_from_a_future_start_keeps_the_old_one_until_then():
    old = old_trajectory()
    new_points = [P(1 * S, (-1.0, -1.0)), P(2 * S, (-2.0, 0.5))]
    traj = old.replace_from(new_points, 2 * S, 1_500_000_000)  # J = 2 s, mid-segment of old
    for t in (1_500_000_000, 1_700_000_000, 2 * S - 1):
        assert traj.sample(t) == old.sample(t)
    at_j = old.sample(2 * S)
    assert at_j[0] == (2.0, 1.0)  # hand: halfway from (1, 2) to (3, 0)
    assert traj.sample(2 * S)[0] == at_j[0]
    q, _, _ = traj.sample(2_500_000_000)  # joins the old reference at J to the first new point
    assert_close(q, [linear(2, 2.0, 3, -1.0, 2.5), linear(2, 1.0, 3, -1.0, 2.5)], atol=1e-12)
    assert traj.end_ns == 4 * S
    assert traj.sample(10 * S)[0] == (-2.0, 0.5)


def test_replace_with_a_zero_stamp_takes_effect_now():
    old = old_trajectory()
    traj = old.replace_from([P(1 * S, (0.0, 0.0))], 0, 1 * S)
    assert traj.start_ns == 1 * S
    assert traj.sample(1 * S)[0] == (1.0, 2.0)
    q, _, _ = traj.sample(1_500_000_000)
    assert_close(q, [0.5, 1.0], atol=1e-12)
    assert traj.end_ns == 2 * S


def test_replace_after_the_old_end_holds_the_old_end_until_the_new_start():
    old = old_trajectory()
    traj = old.replace_from([P(0, (1.0, 1.0))], 8 * S, 6 * S)
    for t in (6 * S, 7 * S, 8 * S - 1):
        assert traj.sample(t) == ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert traj.sample(8 * S)[0] == (1.0, 1.0)


def test_replace_from_a_measured_state_and_of_a_hold():
    hold = Trajectory.hold(0, (0.5, 0.5))
    traj = hold.replace_from([P(1 * S, (1.5, 0.5), (0.0, 0.0))], 0, 2 * S,
                             state=((0.4, 0.6), (0.2, 0.0), None))
    assert traj.sample(2 * S)[:2] == ((0.4, 0.6), (0.2, 0.0))
    for j, (qa, va, qb) in enumerate([(0.4, 0.2, 1.5), (0.6, 0.0, 0.5)]):
        want = hermite(2.0, qa, va, 3.0, qb, 0.0, 2.25)
        got = traj.sample(2_250_000_000)
        assert_close([got[0][j], got[1][j], got[2][j]], want, atol=1e-9)
    future = hold.replace_from([P(0, (1.0, 1.0))], 5 * S, 2 * S)
    assert future.sample(3 * S)[0] == (0.5, 0.5)
    assert future.sample(5 * S)[0] == (1.0, 1.0)


@given(point_lists(), point_lists(), st.integers(0, 8 * S), st.integers(0, 4 * S),
       st.integers(0, 10))
def test_replace_samples_the_old_one_before_the_junction_and_joins_it_there(
        old_points, new_points, now_ns, lead_ns, fraction):
    old = Trajectory(0, (0.1, -0.1), (0.0, 0.0), (0.0, 0.0), old_points)
    start_ns = now_ns + lead_ns
    traj = old.replace_from(new_points, start_ns, now_ns)
    for k in range(10):
        t = now_ns + lead_ns * k // 10
        if t < start_ns:
            assert traj.sample(t) == old.sample(t)
    first_due = start_ns + new_points[0].time_from_start_ns
    if first_due > start_ns:  # joined: the reference is continuous at the junction
        assert traj.sample(start_ns)[0] == old.sample(start_ns)[0]
    else:
        assert traj.sample(start_ns)[0] == tuple(new_points[0].positions)
    assert traj.end_ns == start_ns + new_points[-1].time_from_start_ns
    t = start_ns + (traj.end_ns - start_ns) * fraction // 10
    fresh = Trajectory(start_ns, *old.sample(start_ns), new_points, start_ns)
    assert traj.sample(t) == fresh.sample(t)


def test_more_segments_than_the_bound_are_refused():
    old = Trajectory(0, (0.0, 0.0), None, None,
                     [P(k * 1_000_000, (0.0, 0.0)) for k in range(1, MAX_POINTS + 1)])
    new_points = [P(k * 1_000_000, (0.0, 0.0)) for k in range(1, MAX_POINTS + 1)]
    with pytest.raises(ValueError, match=f'{MAX_SEGMENTS + 1} segments to keep: more than '
                                         f'{MAX_SEGMENTS}'):
        old.replace_from(new_points, 11 * S, 0)  # old 10 000 + its hold to 11 s + new 10 000
    assert old.replace_from(new_points, 10 * S, 0).segment_count == MAX_SEGMENTS


def test_replace_refuses_a_trajectory_that_ends_in_the_past():
    with pytest.raises(ValueError, match='ends in the past: start 1 s \\+ 2 s is before now 4 s'):
        old_trajectory().replace_from([P(2 * S, (0.0, 0.0))], 1 * S, 4 * S)


def test_repeated_replacements_forget_the_past():
    traj = old_trajectory()
    for k in range(1, 50):
        traj = traj.replace_from([P(1 * S, (0.01 * k, 0.0)), P(2 * S, (0.0, 0.0))], 0, k * S)
    assert traj.segment_count <= 3  # the segment in force now + the new ones


# --------------------------------------------------------------------------- refusals

def pts(*rows):
    return [P(*r) for r in rows]


@pytest.mark.parametrize('points, reason', [
    ([], 'no points'),
    (5, 'points must be a sequence, not int'),
    (['xy'], 'point 0 must be (time_from_start_ns, positions, velocities, accelerations), '
             'not str'),
    ([(0,)], 'point 0 must be (time_from_start_ns, positions, velocities, accelerations), '
             'not tuple'),
    (pts((-1, (0.0, 0.0))), 'point 0 time_from_start_ns must be >= 0 (got -1)'),
    (pts((True, (0.0, 0.0))), 'point 0 time_from_start_ns must be an integer, not bool (True)'),
    (pts((0.5, (0.0, 0.0))), 'point 0 time_from_start_ns must be an integer, not float (0.5)'),
    (pts((0, (0.0, 0.0)), (0, (1.0, 0.0))),
     'time_from_start does not increase at point 1: 0 s after 0 s'),
    (pts((2 * S, (0.0, 0.0)), (1 * S, (1.0, 0.0))),
     'time_from_start does not increase at point 1: 1 s after 2 s'),
    (pts((0, None)), 'point 0 has no positions'),
    (pts((0, (0.0, 0.0, 0.0))), 'point 0 has 3 positions for 2 joints'),
    (pts((0, (0.0, 0.0)), (1, (0.0,))), 'point 1 has 1 positions for 2 joints'),
    (pts((0, 1.5)), 'point 0 positions must be a sequence of numbers, not float'),
    (pts((0, (0.0, 0.0), (1.0,))), 'point 0 has 1 velocities for 2 joints'),
    (pts((0, (0.0, 0.0), (1.0, 1.0), (1.0, 2.0, 3.0))),
     'point 0 has 3 accelerations for 2 joints'),
    (pts((0, (0.0, 0.0), (1.0, 1.0)), (1, (0.0, 0.0))),
     'point 1 has no velocities but point 0 has them'),
    (pts((0, (0.0, 0.0)), (1, (0.0, 0.0), (1.0, 1.0))),
     'point 1 has velocities but point 0 has none'),
    (pts((0, (0.0, 0.0), (1.0, 1.0), (0.0, 0.0)), (1, (0.0, 0.0), (1.0, 1.0), ())),
     'point 1 has no accelerations but point 0 has them'),
    (pts((0, (0.0, 0.0), (1.0, 1.0)), (1, (0.0, 0.0), (1.0, 1.0), (0.0, 0.0))),
     'point 1 has accelerations but point 0 has none'),
    (pts((0, (0.0, 0.0), None, (1.0, 1.0))),
     'accelerations without velocities: give both or only positions'),
    (pts((0, (0.0, math.nan))), 'point 0 joint2 position must be finite (got nan)'),
    (pts((0, (0.0, 0.0)), (1, (0.0, 0.0))), None),
    (pts((0, (0.0, 0.0), (math.inf, 0.0))), 'point 0 joint1 velocity must be finite (got inf)'),
    (pts((0, (0.0, 0.0), (0.0, 0.0), (0.0, -math.inf))),
     'point 0 joint2 acceleration must be finite (got -inf)'),
    (pts((0, ('0.3', 0.0))), "point 0 joint1 position must be a real number, not str ('0.3')"),
    (pts((0, (0.0, 0.0)), (S, (math.pi, 2.0))), None),  # on the limits: accepted
    (pts((0, (0.0, 0.0), (0.0, 0.0)), (S, (0.0, 0.0), (0.0, 1e-7))), None),
    (pts((0, (0.0, 0.0), (0.0, 0.0)), (S, (0.0, 0.0), (0.0, -0.5))),
     'last point joint2 velocity -0.5 rad/s is not zero (a trajectory ends at rest)'),
    (pts((0, (0.0, 0.0)), (S, (0.0, 2.5))),
     'point 1 joint2 position 2.5 rad is outside its limits [-2, 2] rad'),
    (pts((0, (-3.5, 0.0))),
     'point 0 joint1 position -3.5 rad is outside its limits [-3.14159, 3.14159] rad'),
])
def test_every_refusal_has_its_reason(points, reason):
    assert validate_points(points, 2, limits=LIMITS) == reason
    if reason is not None:
        with pytest.raises(ValueError) as err:
            Trajectory(0, (0.0, 0.0), None, None, points, 0, limits=LIMITS)
        assert str(err.value) == reason


def test_a_moving_end_is_accepted_when_allowed():
    points = pts((0, (0.0, 0.0), (0.0, 0.0)), (S, (1.0, 1.0), (0.5, 0.0)))
    assert validate_points(points, allow_nonzero_end_velocity=True) is None
    traj = Trajectory(0, (0.0, 0.0), None, None, points, allow_nonzero_end_velocity=True)
    assert traj.sample(S) == ((1.0, 1.0), (0.0, 0.0), (0.0, 0.0))


def test_an_empty_velocity_field_is_absent_and_joint_names_appear_in_reasons():
    assert validate_points(pts((0, (0.0, 0.0), (), ()), (1, (1.0, 1.0), None, ()))) is None
    assert validate_points(pts((0, (0.0, math.nan))), joint_names=('shoulder', 'elbow')) == \
        'point 0 elbow position must be finite (got nan)'


def test_too_many_points_are_refused_before_any_per_point_work():
    class Exploding:
        def __getitem__(self, index):
            raise AssertionError('per-point work on a refused trajectory')

        def __len__(self):
            return MAX_POINTS + 1

    assert validate_points(Exploding()) == f'{MAX_POINTS + 1} points: more than {MAX_POINTS}'
    assert validate_points([P(k, (0.0, 0.0)) for k in range(MAX_POINTS)]) is None


def test_ends_in_the_past_only_when_start_and_now_are_given():
    points = pts((0, (0.0, 0.0)), (S, (1.0, 1.0)))
    assert validate_points(points, start_ns=2 * S, now_ns=3 * S) is None  # ends at now exactly
    assert validate_points(points, start_ns=2 * S, now_ns=3 * S + 1) == \
        'ends in the past: start 2 s + 1 s is before now 3.000000001 s'
    assert validate_points(points) is None


def test_a_spline_beyond_the_float_range_is_refused():
    with pytest.raises(ValueError, match='the spline from 0 s to 0.000000001 s is beyond the '
                                         'float range'):
        Trajectory(0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), [P(1, (1e300, 0.0), (0.0, 0.0),
                                                             (0.0, 0.0))])


def test_a_bad_start_state_is_a_named_value_error():
    with pytest.raises(ValueError, match=r'qd\[1\] must be finite \(got nan\)'):
        Trajectory(0, (0.0, 0.0), (0.0, math.nan), None, [P(S, (1.0, 1.0))])
    with pytest.raises(ValueError, match='qdd must have 2 values'):
        Trajectory(0, (0.0, 0.0), None, (0.0,), [P(S, (1.0, 1.0))])


# --------------------------------------------------------------------------- tolerances

def test_path_tolerance():
    tol = Tolerances(path=(0.05, 0.1), goal=(0.0, 0.0))
    assert tol.check_path((0.0, 0.0), (0.05, -0.1)) is None  # on the bound: inside
    assert tol.check_path((0.0, 0.0), (0.06, 0.0)) == \
        'path tolerance exceeded: joint1 error 0.06 rad > 0.05 rad'
    assert tol.check_path((1.0, 0.5), (0.9, 0.3)) == ('path tolerance exceeded: joint1 error '
                                                      '-0.1 rad > 0.05 rad; joint2 error -0.2 '
                                                      'rad > 0.1 rad')
    assert tol.check_path((math.nan, 0.0), (0.0, 0.0)) == \
        'path tolerance exceeded: joint1 error nan rad > 0.05 rad'
    assert Tolerances(path=(0.0, 0.1)).check_path((5.0, 0.0), (0.0, 0.0)) is None  # 0: unchecked


def test_goal_tolerance_and_goal_time():
    traj = Trajectory(0, (0.0, 0.0), None, None, [P(2 * S, (1.0, -1.0))])
    tol = Tolerances(goal=(0.01, 0.02), goal_time_ns=500_000_000, stopped_velocity=0.05,
                     joint_names=('shoulder', 'elbow'))
    assert tol.check_goal(2 * S - 1, (5.0, 5.0), (0.0, 0.0), traj) is None  # still running
    assert tol.check_goal(2 * S, (1.005, -0.985), (0.05, -0.05), traj) == 'reached'
    assert tol.check_goal(2 * S, (1.0, -0.9), (0.0, 0.0), traj) is None  # within goal_time
    assert tol.check_goal(2_500_000_000, (1.0, -0.9), (0.0, 0.0), traj) is None
    assert tol.check_goal(2_500_000_001, (1.0, -0.9), (0.0, 0.0), traj) == (
        'goal not reached 0.500000001 s after the end (goal_time 0.5 s): elbow error -0.1 rad '
        '> 0.02 rad')
    assert tol.check_goal(3 * S, (1.0, -1.0), (0.0, 0.2), traj) == (
        'goal not reached 1 s after the end (goal_time 0.5 s): elbow velocity 0.2 rad/s > '
        '0.05 rad/s')


def test_goal_time_zero_waits_without_limit_and_zero_bounds_are_unchecked():
    traj = Trajectory(0, (0.0, 0.0), None, None, [P(S, (1.0, 1.0))])
    waiting = Tolerances(goal=(0.01, 0.01))
    assert waiting.check_goal(1000 * S, (0.0, 0.0), (0.0, 0.0), traj) is None
    unchecked = Tolerances(stopped_velocity=0.0)
    assert unchecked.check_goal(S, (0.0, 0.0), (3.0, 3.0), traj) == 'reached'


def test_tolerances_refuse_bad_values():
    with pytest.raises(ValueError, match='Tolerances.path must be >= 0'):
        Tolerances(path=(-0.1, 0.0))
    with pytest.raises(ValueError, match=r'Tolerances.goal\[1\] must be finite'):
        Tolerances(goal=(0.0, math.nan))
    with pytest.raises(ValueError, match='one value per joint'):
        Tolerances(path=(0.1,))
    with pytest.raises(ValueError, match='Tolerances.goal_time_ns must be >= 0'):
        Tolerances(goal_time_ns=-1)
    with pytest.raises(ValueError, match='Tolerances.stopped_velocity must be >= 0'):
        Tolerances(stopped_velocity=-0.01)


def test_the_module_does_not_import_rclpy():
    code = 'import sys, arm2r.trajectory; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == 'False'


def test_doctests():
    import doctest

    import arm2r.trajectory

    result = doctest.testmod(arm2r.trajectory)
    assert result.attempted > 0 and result.failed == 0
