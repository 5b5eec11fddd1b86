"""arm2r.kinematics: FK/IK round trips, branches, boundaries, Jacobians, DLS, statics, errors.

Expected values come from hand formulas written here (the notes' absolute-angle equations,
geometry) or finite differences, never from the code under test.
"""

from __future__ import annotations

import doctest
import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import arm2r.kinematics as kin
from arm2r.kinematics import IKReason
from arm2r.model import ArmParams
from helpers import angles, assert_close, pairs
from helpers import arms as any_arms
from helpers import fk_by_hand as fk_of_lengths

rates = st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0))


def arms():
    return any_arms(uniform=True)  # kinematics depends on the lengths only


@st.composite
def reachable_targets(draw):
    """An arm and a target drawn in polar coordinates inside its annulus (boundaries included)."""
    p = draw(arms())
    u = draw(st.floats(0.0, 1.0))
    r = p.reach_min + u * (p.reach_max - p.reach_min)
    assume(r > 0.0)  # the base of an l1 = l2 arm (q1 free) is tested separately
    a = draw(angles)
    return p, r * math.cos(a), r * math.sin(a)


def fk_by_hand(p: ArmParams, q) -> tuple[float, float]:
    return fk_of_lengths(p.l1, p.l2, q)


def wrapped_difference(a, b):
    return np.abs(np.remainder(np.asarray(a) - np.asarray(b) + math.pi, 2 * math.pi) - math.pi)


# --------------------------------------------------------------------------- forward kinematics

@pytest.mark.parametrize(('q', 'expected'), [
    ((0.0, 0.0), (1.8, 0.0)),
    ((math.pi / 2, 0.0), (0.0, 1.8)),
    ((0.0, math.pi / 2), (1.0, 0.8)),
    ((math.pi / 2, -math.pi / 2), (0.8, 1.0)),
    ((0.0, math.pi), (0.2, 0.0)),
])
def test_forward_kinematics_known_poses(q, expected):
    p = ArmParams(l1=1.0, l2=0.8)
    assert_close(kin.forward_kinematics(p, q), expected, atol=1e-15)


@given(arms(), pairs)
def test_forward_kinematics_matches_notes_absolute_formula(p, q):
    assert_close(kin.forward_kinematics(p, q), fk_by_hand(p, q), atol=1e-14)
    assert_close(kin.forward_kinematics_scalar(p, *q), fk_by_hand(p, q),
                               atol=1e-14)


@given(arms(), st.lists(pairs, min_size=1, max_size=5))
def test_forward_kinematics_fast_path_is_the_shared_formula(p, qs):
    batch = kin.forward_kinematics(p, np.array(qs))  # the array-namespace form
    scale = 2.5e-16 * (p.l1 + p.l2)  # numpy's and math's sine may differ in the last bit
    for i, q in enumerate(qs):
        assert_close(kin.forward_kinematics(p, q), batch[i], atol=scale)
        assert_close(kin.forward_kinematics_scalar(p, *q), batch[i], atol=scale)
        assert kin.forward_kinematics(p, q).tolist() == list(kin.forward_kinematics_scalar(p, *q))


def test_batch_fk_spanning_several_blocks_keeps_its_shape():
    p = ArmParams(l1=1.0, l2=0.8)
    q = np.random.default_rng(3).uniform(-4.0, 4.0, (2 * kin.BLOCK + 5, 2))
    by_hand = np.stack([np.cos(q[:, 0]) + 0.8 * np.cos(q[:, 0] + q[:, 1]),
                        np.sin(q[:, 0]) + 0.8 * np.sin(q[:, 0] + q[:, 1])], axis=-1)
    assert_close(kin.forward_kinematics(p, q), by_hand, atol=1e-14)
    assert_close(kin.forward_kinematics(p, q[:12].reshape(3, 2, 2, 2)),
                 by_hand[:12].reshape(3, 2, 2, 2), atol=1e-14)
    assert kin.forward_kinematics(p, np.zeros((0, 2))).shape == (0, 2)


@given(arms(), pairs)
def test_elbow_is_l1_from_base_and_l2_from_end_effector(p, q):
    elbow = kin.elbow_position(p, q)
    end = kin.forward_kinematics(p, q)
    assert math.isclose(float(np.hypot(*elbow)), p.l1, rel_tol=1e-14)
    assert math.isclose(float(np.hypot(*(end - elbow))), p.l2, rel_tol=1e-12)
    # link 2 points along the end-effector yaw q1 + q2
    yaw = kin.end_effector_yaw(q)
    assert_close(end - elbow, (p.l2 * math.cos(yaw), p.l2 * math.sin(yaw)),
                               atol=1e-14)


@given(pairs)
def test_absolute_relative_conversions_invert_each_other(q):
    theta = kin.absolute_from_relative(q)
    assert theta[0] == q[0] and theta[1] == q[0] + q[1]
    assert_close(kin.relative_from_absolute(theta), q, atol=1e-15)
    tau = kin.relative_torque_from_absolute(q)
    assert tuple(tau) == (q[0] + q[1], q[1])
    assert_close(kin.absolute_torque_from_relative(tau), q, atol=1e-15)


def test_wrap_angle_into_half_open_interval():
    assert kin.wrap_angle(-math.pi) == math.pi
    assert kin.wrap_angle(math.pi) == math.pi
    assert math.isclose(kin.wrap_angle(2.5 * math.pi), 0.5 * math.pi)
    w = kin.wrap_angle(np.array([-3 * math.pi, 3 * math.pi, 0.1, -7.0]))
    assert np.all((w > -math.pi) & (w <= math.pi))
    assert_close(w, [math.pi, math.pi, 0.1, -7.0 + 2 * math.pi], atol=1e-12)


# --------------------------------------------------------------------------- inverse kinematics

@settings(max_examples=200)
@given(reachable_targets())
def test_fk_of_ik_returns_the_target_on_both_branches(case):
    p, x, y = case
    sol = kin.inverse_kinematics(p, x, y)
    assert sol.reachable and sol.reason == IKReason.OK and sol.message == ''
    for q in (sol.elbow_up, sol.elbow_down):
        assert_close(fk_by_hand(p, q), (x, y), rtol=0, atol=1e-12)
        assert -math.pi < q[0] <= math.pi
    assert sol.elbow_up[1] <= 0.0 <= sol.elbow_down[1]


@settings(max_examples=200)
@given(arms(), angles, st.floats(0.01, math.pi - 0.01), st.booleans())
def test_ik_of_fk_recovers_the_configuration_on_its_branch(p, q1, q2_abs, up):
    q = (q1, -q2_abs if up else q2_abs)
    x, y = fk_by_hand(p, q)
    sol = kin.inverse_kinematics(p, x, y)
    got = sol.elbow_up if up else sol.elbow_down
    # sensitivity of q to the target grows like 1 / sin q2 near the singular poses
    assert np.all(wrapped_difference(got, q) < 1e-9 / math.sin(q2_abs))


@given(reachable_targets())
def test_elbow_up_lies_counter_clockwise_of_the_base_target_line(case):
    p, x, y = case
    sol = kin.inverse_kinematics(p, x, y)
    for q, sign in ((sol.elbow_up, 1.0), (sol.elbow_down, -1.0)):
        ex, ey = p.l1 * math.cos(q[0]), p.l1 * math.sin(q[0])
        cross = x * ey - y * ex  # > 0: elbow counter-clockwise of the target direction
        assert sign * cross >= -1e-12


def test_elbow_up_is_above_a_target_on_the_x_axis():
    p = ArmParams(l1=1.0, l2=1.0)
    sol = kin.inverse_kinematics(p, 1.0, 0.0)
    # equilateral geometry: link 1 at +60 deg, link 2 turned by -120 deg
    assert_close(sol.elbow_up, (math.pi / 3, -2 * math.pi / 3), atol=1e-15)
    assert_close(sol.elbow_down, (-math.pi / 3, 2 * math.pi / 3), atol=1e-15)


def test_inverse_kinematics_scalar_kernel_matches_solution():
    p = ArmParams(l1=1.0, l2=0.8)
    q1u, q2u, q1d, q2d, reason = kin.inverse_kinematics_scalar(p, 0.7, -0.9)
    sol = kin.inverse_kinematics(p, 0.7, -0.9)
    assert (q1u, q2u) == tuple(sol.elbow_up) and (q1d, q2d) == tuple(sol.elbow_down)
    assert reason == 0
    assert kin.inverse_kinematics_scalar(p, 5.0, 0.0)[4] == IKReason.BEYOND_REACH


@pytest.mark.parametrize(('l1', 'l2'), [(1.0, 0.8), (0.5, 1.5), (1.0, 1.0)])
@pytest.mark.parametrize('direction', [0.0, 0.7, math.pi, -2.0])
def test_boundary_targets_solve_exactly(l1, l2, direction):
    p = ArmParams(l1=l1, l2=l2)
    c, s = math.cos(direction), math.sin(direction)
    for radius, q2 in ((l1 + l2, 0.0), (abs(l1 - l2), math.pi)):
        for scale in (1.0, 1.0 + 2e-13, 1.0 - 2e-13):
            x, y = radius * scale * c, radius * scale * s
            sol = kin.inverse_kinematics(p, x, y)
            if radius == 0.0:
                continue  # l1 == l2: the inner boundary is the base (tested below)
            assert sol.reachable, (radius, scale, sol.message)
            # q2 itself is only determined to ~sqrt(eps) there (r is flat in q2 at 0 and pi)
            assert abs(sol.elbow_down[1] - q2) < 1e-5 and sol.elbow_up[1] == -sol.elbow_down[1]
            for q in (sol.elbow_up, sol.elbow_down):
                assert_close(fk_by_hand(p, q), (x, y), rtol=0, atol=1e-12)
    # exactly on the boundary along an axis, and just outside within the tolerance: exact poses
    for x, expected in ((l1 + l2, (0.0, 0.0)), ((l1 + l2) * (1 + 5e-13), (0.0, 0.0)),
                        (-(l1 + l2), (math.pi, 0.0))):
        sol = kin.inverse_kinematics(p, x, 0.0)
        assert sol.reachable
        assert tuple(sol.elbow_down) == expected and tuple(sol.elbow_up) == expected


@pytest.mark.parametrize(('target', 'reason', 'fragment'), [
    ((2.1, 0.0), IKReason.BEYOND_REACH,
     'target (2.100, 0.000) is 2.100 m from the base, beyond the reach l1+l2 = 1.800 m'),
    ((0.0, -0.1), IKReason.INSIDE_INNER,
     'target (0.000, -0.100) is 0.100 m from the base, inside the inner radius |l1-l2| = 0.200 m'),
    ((0.0, 0.0), IKReason.AT_ORIGIN, 'is at the base'),
    ((math.nan, 0.5), IKReason.NON_FINITE, 'not finite'),
    ((0.5, math.inf), IKReason.NON_FINITE, 'not finite'),
    ((1.8 * (1 + 1e-9), 0.0), IKReason.BEYOND_REACH,
     '1.8000000018 m from the base, beyond the reach l1+l2 = 1.8 m'),
])
def test_unreachable_targets_are_reported_with_a_reason_and_finite_angles(target, reason,
                                                                            fragment):
    p = ArmParams(l1=1.0, l2=0.8)
    sol = kin.inverse_kinematics(p, *target)
    assert not sol.reachable
    assert sol.reason is reason
    assert fragment in sol.message
    assert np.isfinite(sol.elbow_up).all() and np.isfinite(sol.elbow_down).all()


@given(arms(), st.floats(0.0, 10.0), angles)
def test_unreachable_placeholders_reach_the_clamped_point(p, r, a):
    x, y = r * math.cos(a), r * math.sin(a)
    sol = kin.inverse_kinematics(p, x, y)
    # the nearest point of the annulus, by hand
    rc = min(max(r, p.reach_min), p.reach_max)
    nearest = (rc * math.cos(a), rc * math.sin(a)) if r > 0 else (p.reach_min, 0.0)
    assert_close(kin.clamp_to_workspace(p, x, y), nearest, atol=1e-12)
    for q in (sol.elbow_up, sol.elbow_down):
        assert_close(fk_by_hand(p, q), nearest, atol=1e-12)


def test_tiny_target_of_equal_links_is_an_ordinary_reachable_one():
    p = ArmParams(l1=0.7, l2=0.7)
    tiny = kin.inverse_kinematics(p, 1e-9, 0.0)
    assert tiny.reachable
    assert_close(fk_by_hand(p, tiny.elbow_up), (1e-9, 0.0), atol=1e-15)


def test_huge_finite_target_is_beyond_reach_pointing_at_it():
    p = ArmParams()
    sol = kin.inverse_kinematics(p, -1e200, 1e200)
    assert sol.reason is IKReason.BEYOND_REACH
    assert_close(sol.elbow_down, (3 * math.pi / 4, 0.0), atol=1e-15)


def test_non_finite_target_gives_zero_placeholders():
    sol = kin.inverse_kinematics(ArmParams(), math.nan, math.nan)
    assert sol.elbow_up.tolist() == [0.0, 0.0] and sol.elbow_down.tolist() == [0.0, 0.0]


def test_ik_accepts_numpy_scalars_and_ints():
    p = ArmParams(l1=1.0, l2=1.0)
    a = kin.inverse_kinematics(p, np.float64(1.0), 1)
    b = kin.inverse_kinematics(p, 1.0, 1.0)
    assert a.elbow_up.tolist() == b.elbow_up.tolist() and a.reachable is True
    with pytest.raises(ValueError, match='x must be a real number, not str'):
        kin.inverse_kinematics(p, 'left', 1.0)


@settings(max_examples=30)
@given(arms(), st.integers(0, 2**32 - 1))
def test_batch_ik_equals_scalar_ik_entry_by_entry(p, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.2, 1.2, (7, 5)) * p.reach_max
    y = rng.uniform(-1.2, 1.2, (7, 5)) * p.reach_max
    # special entries: the base, non-finite, exact boundaries, an overflowing square
    x[0, 0], y[0, 0] = 0.0, 0.0
    x[0, 1], y[0, 1] = math.nan, 1.0
    x[0, 2], y[0, 2] = math.inf, -math.inf
    x[0, 3], y[0, 3] = p.reach_max, 0.0
    x[0, 4], y[0, 4] = 0.0, -p.reach_min
    x[1, 0], y[1, 0] = 3e200, -1e200
    x[1, 1], y[1, 1] = -p.reach_max, -0.0
    sol = kin.inverse_kinematics(p, x, y)
    assert sol.elbow_up.shape == (7, 5, 2) and sol.reason.shape == (7, 5)
    for i in range(7):
        for j in range(5):
            one = kin.inverse_kinematics(p, float(x[i, j]), float(y[i, j]))
            assert_close(sol.elbow_up[i, j], one.elbow_up, atol=1e-12)
            assert_close(sol.elbow_down[i, j], one.elbow_down, atol=1e-12)
            assert sol.reason[i, j] == one.reason
            assert sol.reachable[i, j] == one.reachable
    assert np.isfinite(sol.elbow_up).all() and np.isfinite(sol.elbow_down).all()
    assert np.all((sol.elbow_up[..., 0] > -math.pi) & (sol.elbow_up[..., 0] <= math.pi))
    n_bad = int((~sol.reachable).sum())
    first = '(0, 0)' if p.reach_min > 1e-12 * p.reach_max else '(0, 1)'  # the base: a hole?
    assert sol.message.startswith(f'{n_bad} of 35 targets unreachable; first at index {first}')


def test_batch_ik_spanning_several_blocks_and_broadcasting():
    p = ArmParams(l1=1.0, l2=0.8)
    n = 3 * kin.BLOCK + 17
    a = np.linspace(-math.pi, math.pi, n)
    r = np.linspace(0.0, 2.0, n)
    x, y = r * np.cos(a), r * np.sin(a)
    sol = kin.inverse_kinematics(p, x, y)
    ok = sol.reachable
    assert ok.any() and not ok.all()
    expected_ok = (r >= 0.2 * (1 - 1e-12)) & (r <= 1.8 * (1 + 1e-12))
    np.testing.assert_array_equal(ok, expected_ok)
    for q in (sol.elbow_up[ok], sol.elbow_down[ok]):
        e = np.stack([np.cos(q[:, 0]) + 0.8 * np.cos(q.sum(1)),
                      np.sin(q[:, 0]) + 0.8 * np.sin(q.sum(1))], axis=-1)
        assert_close(e, np.stack([x[ok], y[ok]], -1), atol=1e-12)
    # y broadcast against x
    b = kin.inverse_kinematics(p, np.array([1.0, 1.2]), 0.3)
    assert b.elbow_up.shape == (2, 2) and b.reachable.all() and b.message == ''


def test_all_unreachable_batch_and_empty_batch():
    p = ArmParams(l1=1.0, l2=0.8)
    sol = kin.inverse_kinematics(p, np.full(4, 5.0), np.zeros(4))
    assert (sol.reason == IKReason.BEYOND_REACH).all()
    assert_close(sol.elbow_down, np.zeros((4, 2)), atol=0)
    empty = kin.inverse_kinematics(p, np.zeros(0), np.zeros(0))
    assert empty.elbow_up.shape == (0, 2) and empty.message == ''


# --------------------------------------------------------------------------- branch selection

def test_select_branch_up_down_and_errors():
    p = ArmParams(l1=1.0, l2=0.8)
    sol = kin.inverse_kinematics(p, 1.0, 0.8)
    assert kin.select_branch(sol, 'up').tolist() == sol.elbow_up.tolist()
    assert kin.select_branch(sol, 'down').tolist() == sol.elbow_down.tolist()
    picked = kin.select_branch(sol, 'up')
    picked[0] = 99.0  # a copy: the solution is unchanged
    assert sol.elbow_up[0] != 99.0
    with pytest.raises(ValueError, match="branch must be 'up', 'down' or 'nearest'"):
        kin.select_branch(sol, 'elbow_up')
    with pytest.raises(ValueError, match='needs q_current'):
        kin.select_branch(sol, 'nearest')


def test_nearest_branch_minimises_the_largest_wrapped_joint_move():
    p = ArmParams(l1=1.0, l2=1.0)
    sol = kin.inverse_kinematics(p, 1.0, 0.0)  # up (pi/3, -2pi/3), down (-pi/3, 2pi/3)
    # near the down branch in the plain sense
    assert kin.select_branch(sol, 'nearest', (-0.9, 2.0)).tolist() == sol.elbow_down.tolist()
    # q2 = -2pi/3 + 2pi is the down angle plus 2pi... but 2pi/3 - 2pi = -4pi/3 equals -2pi/3 + ...
    # q_current (pi/3 + 2pi, -2pi/3 - 2pi) is the up branch one turn away on both joints:
    # wrapping makes its move zero.
    q_far = (math.pi / 3 + 2 * math.pi, -2 * math.pi / 3 - 2 * math.pi)
    assert kin.select_branch(sol, 'nearest', q_far).tolist() == sol.elbow_up.tolist()
    # largest single-joint move, not the sum: up moves (0.5, 0.5), down moves (0.1, 0.9)
    sol2 = kin.IKSolution(np.array([0.5, 0.5]), np.array([-0.1, 0.1 + 0.9]), True,
                          IKReason.OK, '')
    assert kin.select_branch(sol2, 'nearest', (0.0, 0.1)).tolist() == [0.5, 0.5]


def move_within_limits(p: ArmParams, branch, q_now) -> float:
    """Largest joint move from q_now to a 2 pi-equivalent of branch inside the limits (by
    enumeration of turns)."""
    worst = 0.0
    for angle, now, lo, hi in ((branch[0], q_now[0], p.q1_min, p.q1_max),
                               (branch[1], q_now[1], p.q2_min, p.q2_max)):
        inside = [angle + 2 * math.pi * n for n in range(-5, 6)
                  if lo - 1e-9 <= angle + 2 * math.pi * n <= hi + 1e-9]
        worst = max(worst, min((abs(c - now) for c in inside), default=math.inf))
    return worst


@settings(max_examples=30)
@given(st.integers(0, 2**32 - 1))
def test_batch_nearest_equals_scalar_nearest(seed):
    p = ArmParams(l1=1.0, l2=0.8)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 1.5, 12)
    y = rng.uniform(-1.5, 1.5, 12)
    qc = rng.uniform(-7.0, 7.0, (12, 2))
    picked = kin.select_branch(kin.inverse_kinematics(p, x, y), 'nearest', qc)
    for i in range(12):
        one = kin.select_branch(kin.inverse_kinematics(p, float(x[i]), float(y[i])), 'nearest',
                                qc[i])
        assert_close(picked[i], one, atol=1e-12)
        sol = kin.inverse_kinematics(p, float(x[i]), float(y[i]))
        move = [move_within_limits(p, b, qc[i]) for b in (sol.elbow_up, sol.elbow_down)]
        assert move_within_limits(p, one, qc[i]) == pytest.approx(min(move), abs=1e-12)


# --------------------------------------------------------------------------- Jacobians

def central_difference(f, x, h):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


@given(arms(), pairs)
def test_jacobian_matches_central_differences_of_fk(p, q):
    numeric = central_difference(lambda v: fk_by_hand(p, v), q, 1e-6)
    assert_close(kin.jacobian(p, q), numeric, atol=1e-8)


@given(arms(), pairs)
def test_jacobian_is_the_notes_absolute_jacobian_times_s(p, q):
    th1, th2 = q[0], q[0] + q[1]
    # notes' eq. (2) with the link lengths restored: d(x, y)/d(theta1, theta2)
    j_abs = np.array([[-p.l1 * math.sin(th1), -p.l2 * math.sin(th2)],
                      [p.l1 * math.cos(th1), p.l2 * math.cos(th2)]])
    s = np.array([[1.0, 0.0], [1.0, 1.0]])  # d theta / d q
    assert_close(kin.jacobian_absolute(p, (th1, th2)), j_abs, atol=1e-15)
    assert_close(kin.jacobian(p, q), j_abs @ s, atol=1e-14)


@given(arms(), pairs, rates)
def test_jacobian_dot_matches_central_differences_along_qd(p, q, qd):
    h = 1e-6
    qa, va = np.array(q), np.array(qd)
    numeric = (kin.jacobian(p, qa + h * va) - kin.jacobian(p, qa - h * va)) / (2 * h)
    assert_close(kin.jacobian_dot(p, q, qd), numeric, atol=1e-7)


@given(arms(), pairs, rates)
def test_end_effector_velocity_is_the_derivative_of_fk(p, q, qd):
    h = 1e-6
    qa, va = np.array(q), np.array(qd)
    numeric = (np.array(fk_by_hand(p, qa + h * va)) - np.array(fk_by_hand(p, qa - h * va))) / (
        2 * h)
    assert_close(kin.end_effector_velocity(p, q, qd), numeric, atol=1e-7)


def test_jacobian_determinant_is_l1_l2_sin_q2():
    p = ArmParams(l1=1.3, l2=0.4)
    for q2 in (0.0, 0.3, math.pi / 2, math.pi, -2.0):
        j = kin.jacobian(p, (0.7, q2))
        assert math.isclose(float(np.linalg.det(j)), 1.3 * 0.4 * math.sin(q2), abs_tol=1e-15)


# --------------------------------------------------------------------------- velocity IK (DLS)

def dls_by_svd(jac, xd, damping):
    """Reference: J^T (J J^T + le^2 I)^-1 xd with le^2 = max(0, lambda^2 - sigma_min^2)."""
    sigma_min = np.linalg.svd(jac, compute_uv=False)[-1]
    le2 = max(0.0, damping ** 2 - sigma_min ** 2)
    return jac.T @ np.linalg.solve(jac @ jac.T + le2 * np.eye(2), xd)


@given(arms(), pairs, rates)
def test_joint_velocity_is_exact_inverse_away_from_singularities(p, q, xd):
    j = kin.jacobian(p, q)
    if np.linalg.svd(j, compute_uv=False)[-1] < kin.DEFAULT_DLS_DAMPING:
        return  # damped region, tested below
    qd = kin.joint_velocity(p, q, xd)
    assert_close(j @ qd, xd, atol=1e-9 * (1 + np.linalg.norm(qd)))


@given(arms(), angles, st.floats(-0.05, 0.05), rates, st.floats(0.001, 0.2))
def test_joint_velocity_near_singularity_is_damped_and_bounded(p, q1, q2, xd, damping):
    q = (q1, q2)
    qd = kin.joint_velocity(p, q, xd, damping=damping)
    j = kin.jacobian(p, q)
    assert_close(qd, dls_by_svd(j, np.array(xd), damping),
                               atol=1e-9 * (1 + np.linalg.norm(qd)))
    # gain sigma / (sigma^2 + le^2) <= 1 / lambda in every direction
    assert np.linalg.norm(qd) <= np.linalg.norm(xd) / damping * (1 + 1e-9)


def test_joint_velocity_at_exact_singularity_and_zero_damping():
    p = ArmParams(l1=1.0, l2=0.8)
    qd = kin.joint_velocity(p, (0.0, 0.0), (0.0, 1.0))
    # stretched along +x: the feasible +y motion is all there (rotate the whole arm), minus damping
    assert qd[0] > 0 and np.isfinite(qd).all()
    with pytest.raises(ValueError, match='singular'):
        kin.joint_velocity(p, (0.0, 0.0), (0.0, 1.0), damping=0.0)
    with pytest.raises(ValueError, match='singular'):
        kin.joint_velocity(p, np.zeros((3, 2)), (0.0, 1.0), damping=0.0)
    with pytest.raises(ValueError, match='damping must be'):
        kin.joint_velocity(p, (0.0, 0.5), (0.0, 1.0), damping=-1.0)
    exact = kin.joint_velocity(p, (0.0, 0.5), (0.3, 1.0), damping=0.0)
    assert_close(np.linalg.solve(kin.jacobian(p, (0.0, 0.5)), (0.3, 1.0)), exact,
                               atol=1e-13)


@settings(max_examples=30)
@given(st.integers(0, 2**32 - 1))
def test_batch_velocity_kinematics_equal_scalar(seed):
    p = ArmParams(l1=0.9, l2=0.6)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, (4, 3, 2))
    q[0, 0, 1] = 0.0  # one exact singularity
    v = rng.uniform(-2, 2, (4, 3, 2))
    qd = kin.joint_velocity(p, q, v)
    xd = kin.end_effector_velocity(p, q, v)
    jd = kin.jacobian_dot(p, q, v)
    for idx in np.ndindex(4, 3):
        assert_close(qd[idx], kin.joint_velocity(p, q[idx], v[idx]), atol=1e-12)
        assert_close(xd[idx], kin.end_effector_velocity(p, q[idx], v[idx]),
                                   atol=1e-14)
        assert_close(jd[idx], kin.jacobian_dot(p, q[idx], v[idx]), atol=1e-14)


# --------------------------------------------------------------------------- statics

@given(arms(), pairs, st.tuples(st.floats(-100, 100), st.floats(-100, 100)))
def test_joint_torque_from_force_is_the_notes_statics_mapped_to_relative_joints(p, q, force):
    l1, l2 = p.l1, p.l2
    Fx, Fy = force
    th1, th2 = q[0], q[0] + q[1]  # the notes' absolute angles
    # The notes, literally:
    T1 = -l1 * Fx * math.sin(th1) + l1 * Fy * math.cos(th1)
    T2 = -l2 * Fx * math.sin(th2) + l2 * Fy * math.cos(th2)
    # virtual work with theta = S q: tau = S^T T
    expected = (T1 + T2, T2)
    assert_close(kin.joint_torque_from_force(p, q, force), expected, atol=1e-12)


@given(arms(), pairs, rates, st.tuples(st.floats(-10, 10), st.floats(-10, 10)))
def test_statics_conserve_power(p, q, qd, force):
    tau = kin.joint_torque_from_force(p, q, force)
    xd = kin.end_effector_velocity(p, q, qd)
    assert math.isclose(float(tau @ np.array(qd)), float(np.dot(force, xd)), abs_tol=1e-10)


# --------------------------------------------------------------------------- workspace clamp

def test_clamp_to_workspace_cases():
    p = ArmParams(l1=1.0, l2=0.8)
    assert kin.clamp_to_workspace(p, 1.0, 0.5) == (1.0, 0.5)
    assert_close(kin.clamp_to_workspace(p, 3.0, 4.0), (1.08, 1.44), atol=1e-15)
    assert_close(kin.clamp_to_workspace(p, -0.06, 0.08), (-0.12, 0.16),
                               atol=1e-15)
    assert kin.clamp_to_workspace(p, 0.0, 0.0) == (pytest.approx(0.2), 0.0)
    xs, ys = kin.clamp_to_workspace(p, np.array([0.0, 3.0, 1.0]), np.array([0.0, 4.0, 0.5]))
    assert_close(xs, [0.2, 1.08, 1.0], atol=1e-15)
    assert_close(ys, [0.0, 1.44, 0.5], atol=1e-15)
    with pytest.raises(ValueError, match='finite'):
        kin.clamp_to_workspace(p, math.nan, 0.0)
    with pytest.raises(ValueError, match='finite'):
        kin.clamp_to_workspace(p, np.array([1.0, math.inf]), 0.0)


# --------------------------------------------------------------------------- shapes and errors

@settings(max_examples=30)
@given(arms(), st.integers(0, 2**32 - 1))
def test_batch_paths_equal_scalar_paths(p, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-4, 4, (2, 3, 2))
    f = rng.uniform(-5, 5, (2, 3, 2))
    fk = kin.forward_kinematics(p, q)
    el = kin.elbow_position(p, q)
    jac = kin.jacobian(p, q)
    tau = kin.joint_torque_from_force(p, q, f)
    yaw = kin.end_effector_yaw(q)
    assert fk.shape == (2, 3, 2) and jac.shape == (2, 3, 2, 2) and yaw.shape == (2, 3)
    for idx in np.ndindex(2, 3):
        assert_close(fk[idx], kin.forward_kinematics(p, q[idx]), atol=1e-15)
        assert_close(el[idx], kin.elbow_position(p, tuple(q[idx])), atol=1e-15)
        assert_close(jac[idx], kin.jacobian(p, list(q[idx])), atol=1e-15)
        assert_close(tau[idx], kin.joint_torque_from_force(p, q[idx], f[idx]),
                                   atol=1e-13)
        assert yaw[idx] == kin.end_effector_yaw(q[idx])
    # a nested list is a batch too, and a single pair broadcasts against a batch
    assert_close(kin.forward_kinematics(p, q[0].tolist()), fk[0], atol=1e-15)
    assert_close(kin.joint_torque_from_force(p, q, (1.0, 2.0))[1, 2],
                               kin.joint_torque_from_force(p, q[1, 2], (1.0, 2.0)), atol=1e-13)


def test_integer_and_float32_inputs_work():
    p = ArmParams(l1=1.0, l2=0.8)
    assert_close(kin.forward_kinematics(p, np.array([0, 0])), (1.8, 0.0))
    assert_close(kin.forward_kinematics(p, np.array([0, 0], np.float32)),
                               (1.8, 0.0))
    assert_close(kin.forward_kinematics(p, (0, 0)), (1.8, 0.0))


@pytest.mark.parametrize('func', [
    lambda p, q: kin.forward_kinematics(p, q),
    lambda p, q: kin.elbow_position(p, q),
    lambda p, q: kin.jacobian(p, q),
    lambda p, q: kin.jacobian_dot(p, q, (0.0, 0.0)),
    lambda p, q: kin.end_effector_velocity(p, q, (0.0, 0.0)),
    lambda p, q: kin.joint_velocity(p, q, (0.0, 0.0)),
    lambda p, q: kin.joint_torque_from_force(p, q, (0.0, 0.0)),
    lambda p, q: kin.end_effector_yaw(q),
    lambda p, q: kin.absolute_from_relative(q),
])
def test_bad_shapes_and_values_raise_clear_errors(func):
    p = ArmParams()
    with pytest.raises(ValueError, match=r'must have shape \(2,\) or \(\.\.\., 2\) \(got shape '
                                         r'\(3,\)\)'):
        func(p, (0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match=r'must be a pair of numbers or an array of shape'):
        func(p, 0.5)
    with pytest.raises(ValueError, match='must be finite'):
        func(p, (math.nan, 0.0))
    with pytest.raises(ValueError, match='must be finite'):
        func(p, np.array([[0.0, 0.0], [0.0, math.inf]]))
    with pytest.raises(ValueError, match=r'^q must be numbers, not an array of <U1'):
        func(p, ('a', 'b'))


def test_non_broadcasting_batches_and_bad_params():
    p = ArmParams()
    with pytest.raises(ValueError, match='do not broadcast'):
        kin.jacobian_dot(p, np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match='not broadcastable'):
        kin.inverse_kinematics(p, np.zeros(3), np.zeros(4))
    with pytest.raises(TypeError, match='ArmParams'):
        kin.forward_kinematics({'l1': 1.0}, (0.0, 0.0))


def test_derived_constants_follow_the_params_object():
    a = ArmParams(l1=1.0, l2=0.8)
    assert_close(kin.forward_kinematics(a, (0.0, 0.0)), (1.8, 0.0))
    b = a.with_changes(l1=2.0)  # a new object: its own constants
    assert_close(kin.forward_kinematics(b, (0.0, 0.0)), (2.8, 0.0))
    assert_close(kin.forward_kinematics(a, (0.0, 0.0)), (1.8, 0.0))
    for _ in range(100):  # many short-lived params, each correct
        c = ArmParams(l1=0.5, l2=0.5)
        assert_close(kin.forward_kinematics(c, (0.0, 0.0)), (1.0, 0.0))
        assert_close(kin.forward_kinematics_scalar(c, 0.0, 0.0), (1.0, 0.0))


def test_docstring_examples():
    result = doctest.testmod(kin, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 20 and result.failed == 0


MAX = 1.7976931348623157e308


@pytest.mark.parametrize('q', [(MAX, MAX), (1e300, MAX), (-MAX, -1e300)])
def test_finite_angles_whose_sum_overflows_still_give_finite_results(q):
    p = ArmParams(l1=1.0, l2=0.8)
    # math.sin/cos reduce any finite angle exactly; the sum's are the addition theorem's
    c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    c12, s12 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2
    expected = (p.l1 * c1 + p.l2 * c12, p.l1 * s1 + p.l2 * s12)
    assert_close(kin.forward_kinematics(p, q), expected, atol=1e-14)
    assert_close(kin.forward_kinematics(p, np.array([q, q])), [expected] * 2, atol=1e-14)
    assert_close(kin.jacobian(p, q), [[-p.l1 * s1 - p.l2 * s12, -p.l2 * s12],
                                      [p.l1 * c1 + p.l2 * c12, p.l2 * c12]], atol=1e-14)
    tau = kin.joint_torque_from_force(p, q, (1.0, 2.0))
    assert_close(tau, (-expected[1] + 2.0 * expected[0], p.l2 * (2.0 * c12 - s12)), atol=1e-14)
    yaw = kin.end_effector_yaw(q)
    assert math.isfinite(yaw)
    assert math.isclose(math.cos(yaw), c12, abs_tol=1e-15)
    assert math.isclose(math.sin(yaw), s12, abs_tol=1e-15)
    assert np.isfinite(kin.end_effector_yaw(np.array([q, (0.1, 0.2)]))).all()


def test_results_too_large_for_a_float_come_back_as_inf_without_warnings():
    # documented numpy-like behaviour for absurd inputs (1e308 rad/s): callers that publish
    # check isfinite (the nodes count these as internal errors)
    p = ArmParams()
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        for result in (kin.end_effector_velocity(p, (0.1, 0.2), (MAX, MAX)),
                       kin.end_effector_velocity(p, np.array([[0.1, 0.2]]), (MAX, MAX)),
                       kin.jacobian_dot(p, (0.1, 0.2), (MAX, MAX)),
                       kin.joint_torque_from_force(p, np.array([[0.1, 0.2]]), (MAX, -MAX)),
                       kin.joint_velocity(p, (0.1, 0.2), (MAX, MAX)),
                       kin.relative_torque_from_absolute((MAX, MAX)),
                       kin.absolute_from_relative(np.array([MAX, MAX]))):
            assert not np.isfinite(result).all()


# --------------------------------------------------------------------------- fixed defects

def test_nearest_branch_does_not_wrap_the_elbow_across_its_limits():
    # q2 lives in [-pi, pi]: from q2 = 3.1 the elbow reaches -2.9 only the long way (6 rad),
    # so the branch whose q1 move is 1.42 rad is the nearer one.
    p = ArmParams(l1=1.0, l2=0.8)
    sol = kin.inverse_kinematics(p, *fk_by_hand(p, (0.0, 2.9)))
    q_now = (1.4175, 3.1)
    assert_close(sol.elbow_down, (0.0, 2.9), atol=1e-12)
    assert_close(kin.select_branch(sol, 'nearest', q_now, p=p), sol.elbow_down, atol=0.0)
    assert_close(kin.select_branch(sol, 'nearest', q_now), sol.elbow_down, atol=0.0)
    batch = kin.inverse_kinematics(p, np.array([fk_by_hand(p, (0.0, 2.9))[0]]),
                                   np.array([fk_by_hand(p, (0.0, 2.9))[1]]))
    assert_close(kin.select_branch(batch, 'nearest', np.array([q_now]), p=p)[0],
                 sol.elbow_down, atol=1e-12)
    # q1 does wrap when its limits hold the wrapped angle: one turn away is no move at all
    wide = p.with_changes(q1_min=-10.0, q1_max=10.0)
    q_turned = (sol.elbow_up[0] + 2 * math.pi, sol.elbow_up[1] + 0.01)
    assert_close(kin.select_branch(sol, 'nearest', q_turned, p=wide), sol.elbow_up, atol=0.0)
    # ... and not when they do not (q1 limited to [-1, 7]: sol.elbow_up[0] - 2 pi is outside)
    narrow = p.with_changes(q1_min=-1.0, q1_max=7.0)
    q_below = (sol.elbow_up[0] - 2 * math.pi, sol.elbow_up[1])
    assert q_below[0] < -1.0 and sol.elbow_down[0] + 2 * math.pi > 7.0 - 1.0
    moves_up = abs(sol.elbow_up[0] - q_below[0])  # the representative inside is sol.elbow_up
    moves_down = max(abs(sol.elbow_down[0] - q_below[0]), abs(sol.elbow_down[1] - q_below[1]))
    expected = sol.elbow_down if moves_down < moves_up else sol.elbow_up
    assert_close(kin.select_branch(sol, 'nearest', q_below, p=narrow), expected, atol=0.0)


def test_exact_ties_go_to_elbow_up_in_single_and_batch_paths():
    p = ArmParams(l1=1.0, l2=0.8)
    sol = kin.inverse_kinematics(p, 1.2, 0.6)
    mid = (sol.elbow_up + sol.elbow_down) / 2.0
    assert kin.select_branch(sol, 'nearest', mid).tolist() == sol.elbow_up.tolist()
    batch = kin.inverse_kinematics(p, np.array([1.2, 1.2]), np.array([0.6, 0.6]))
    picked = kin.select_branch(batch, 'nearest', np.array([mid, mid]))
    assert picked.tolist() == [sol.elbow_up.tolist()] * 2


def test_base_of_an_equal_link_arm_is_reachable_folded():
    p = ArmParams(l1=0.7, l2=0.7)
    sol = kin.inverse_kinematics(p, 0.0, 0.0)
    assert sol.reachable is True and sol.reason is IKReason.OK and sol.message == ''
    assert sol.elbow_up.tolist() == [0.0, -math.pi]
    assert sol.elbow_down.tolist() == [0.0, math.pi]
    assert_close(fk_by_hand(p, sol.elbow_up), (0.0, 0.0), atol=1e-15)
    batch = kin.inverse_kinematics(p, np.array([0.0, 0.5]), np.array([0.0, 0.0]))
    assert batch.reachable.tolist() == [True, True] and batch.message == ''
    assert batch.elbow_up[0].tolist() == [0.0, -math.pi]
    assert batch.elbow_down[0].tolist() == [0.0, math.pi]
    # with a hole (l1 != l2) the base stays unreachable
    assert kin.inverse_kinematics(ArmParams(l1=1.0, l2=0.8), 0.0, 0.0).reason \
        is IKReason.AT_ORIGIN


@pytest.mark.parametrize(('call', 'name'), [
    (lambda p: kin.forward_kinematics(p, (10**400, 0.0)), 'q'),
    (lambda p: kin.forward_kinematics(p, ('0.3', 0.0)), 'q'),
    (lambda p: kin.forward_kinematics(p, (True, 0.0)), 'q'),
    (lambda p: kin.forward_kinematics(p, np.array([[True, False]])), 'q'),
    (lambda p: kin.forward_kinematics(p, [['0.3', '0.1']]), 'q'),
    (lambda p: kin.jacobian(p, [10**400, 0]), 'q'),
    (lambda p: kin.end_effector_yaw((False, 0.2)), 'q'),
    (lambda p: kin.jacobian_dot(p, (0.0, 0.0), ('1', 0.0)), 'qd'),
    (lambda p: kin.joint_velocity(p, (0.0, 0.5), (0.0, 1.0), damping='0.1'), 'damping'),
    (lambda p: kin.joint_velocity(p, (0.0, 0.5), (0.0, True)), 'xd'),
    (lambda p: kin.joint_torque_from_force(p, np.zeros((3, 2)), [[10**400, 0]]), 'force'),
    (lambda p: kin.inverse_kinematics(p, '0.3', 0.5), 'x'),
    (lambda p: kin.inverse_kinematics(p, 0.3, True), 'y'),
    (lambda p: kin.inverse_kinematics(p, 10**400, 0.5), 'x'),
    (lambda p: kin.inverse_kinematics(p, np.array(['0.3']), 0.5), 'x'),
    (lambda p: kin.inverse_kinematics(p, 0.3, np.array([True])), 'y'),
    (lambda p: kin.clamp_to_workspace(p, '1.0', 0.0), 'x'),
    (lambda p: kin.clamp_to_workspace(p, 0.0, [10**400]), 'y'),
    (lambda p: kin.wrap_angle(True), 'angle'),
    (lambda p: kin.wrap_angle(10**400), 'angle'),
    (lambda p: kin.select_branch(kin.inverse_kinematics(p, 1.0, 0.5), 'nearest', ('0', 0.0)),
     'q_current'),
])
def test_non_numbers_and_out_of_range_integers_are_value_errors_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=rf'^{name}\b'):
        call(ArmParams())
