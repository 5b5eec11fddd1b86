"""arm2r.ik: the IK request policy (branch choice, unreachable targets, joint limits), no DDS.

Expected angles come from the geometry by hand (helpers.fk_by_hand, the law of cosines written
here), never from the code under test.
"""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import arm2r.ik
from arm2r.ik import (
    RESTART_QUIET_S,
    FollowedClock,
    ForceArrow,
    IKRequests,
    JointSample,
    KinematicsConfig,
    answer_frame,
    check_frame,
    check_ik_request,
    check_wrench,
    parse_joint_state,
    solve_ik_request,
)
from arm2r import kinematics as kin
from arm2r.kinematics import equivalent_within_limits
from arm2r.model import ArmParams
from helpers import angles, assert_close, fk_by_hand

P = ArmParams(l1=1.0, l2=0.8)
NS = 1_000_000_000


def elbow_angle(p: ArmParams, x: float, y: float) -> float:
    """|q2| by the law of cosines."""
    return math.acos((x * x + y * y - p.l1 ** 2 - p.l2 ** 2) / (2 * p.l1 * p.l2))


def by_hand_branches(p: ArmParams, x: float, y: float):
    """(up, down) by the law of cosines and atan2 (q1 in (-pi, pi] for these targets)."""
    out = []
    for q2 in (-elbow_angle(p, x, y), elbow_angle(p, x, y)):
        q1 = math.atan2(y, x) - math.atan2(p.l2 * math.sin(q2), p.l1 + p.l2 * math.cos(q2))
        out.append((q1, q2))
    return tuple(out)


@pytest.mark.parametrize('branch', ['up', 'down'])
def test_fixed_branches_reach_the_target_on_their_side(branch):
    answer = solve_ik_request(P, 1.0, 0.6, branch, (0.0, 0.0))
    assert answer.reason == 'ok' and answer.text == '' and answer.clamped_to is None
    assert_close(fk_by_hand(P.l1, P.l2, answer.q), (1.0, 0.6), atol=1e-12)
    expected_q2 = elbow_angle(P, 1.0, 0.6) * (-1.0 if branch == 'up' else 1.0)
    assert answer.q[1] == pytest.approx(expected_q2, abs=1e-12)


@settings(max_examples=50)
@given(angles, st.floats(0.05, math.pi - 0.05), st.booleans())
def test_nearest_returns_the_configuration_it_starts_near(q1, q2_abs, up):
    q = (q1, -q2_abs if up else q2_abs)
    x, y = fk_by_hand(P.l1, P.l2, q)
    answer = solve_ik_request(P, x, y, 'nearest', (q[0] + 0.01, q[1] - 0.01))
    assert answer.reason == 'ok'
    assert_close(answer.q, q, atol=1e-8 / math.sin(q2_abs))


def test_answer_takes_the_short_way_round_within_the_limits():
    # down solution of (1.0, 0.8) is (0, pi/2); from q1 = 6.0 the equivalent 2 pi is nearer
    answer = solve_ik_request(P, 1.0, 0.8, 'down', (6.0, 0.0))
    assert_close(answer.q, (2 * math.pi, math.pi / 2), atol=1e-12)
    # with q1 limited to [-1, 4] the same start has to come back to 0
    narrow = P.with_changes(q1_min=-1.0, q1_max=4.0)
    assert_close(solve_ik_request(narrow, 1.0, 0.8, 'down', (6.0, 0.0)).q,
                 (0.0, math.pi / 2), atol=1e-12)


def test_nearest_does_not_wrap_the_elbow():
    # the case of the tracker: from (1.4175, 3.1) to FK(0, 2.9) the elbow moves 0.2 rad, not 6
    x, y = fk_by_hand(P.l1, P.l2, (0.0, 2.9))
    answer = solve_ik_request(P, x, y, 'nearest', (1.4175, 3.1))
    assert_close(answer.q, (0.0, 2.9), atol=1e-9)


def test_joint_limits_exclude_a_branch_and_nearest_falls_back():
    elbow_down_only = P.with_changes(q2_min=0.0)
    up = solve_ik_request(elbow_down_only, 1.0, 0.6, 'up', (0.0, 0.0))
    assert up.q is None and up.reason == 'joint_limits'
    assert 'no up solution inside the joint limits' in up.text
    # from q2 = -1 the up branch is nearer, but outside the limits: down is the answer
    nearest = solve_ik_request(elbow_down_only, 1.0, 0.6, 'nearest', (0.5, -1.0))
    assert nearest.reason == 'ok' and nearest.q[1] == pytest.approx(elbow_angle(P, 1.0, 0.6))


@pytest.mark.parametrize(('target', 'reason', 'fragment'), [
    ((2.5, 0.0), 'beyond_reach', 'beyond the reach'),
    ((0.1, 0.05), 'inside_inner', 'inside the inner radius'),
    ((0.0, 0.0), 'at_origin', 'at the base'),
    ((math.nan, 0.0), 'non_finite', 'not finite'),
    ((0.0, math.inf), 'non_finite', 'not finite'),
])
@pytest.mark.parametrize('unreachable', ['reject', 'clamp'])
def test_unreachable_targets(target, reason, fragment, unreachable):
    answer = solve_ik_request(P, *target, 'nearest', (0.0, 0.0), unreachable)
    if unreachable == 'reject' or reason == 'non_finite':
        assert answer.q is None and answer.reason == reason and fragment in answer.text
        assert answer.clamped_to is None
        return
    # clamped: the nearest point of the annulus, by hand (the base goes to (|l1 - l2|, 0))
    r = math.hypot(*target)
    rc = min(max(r, 0.2), 1.8)
    point = (rc * target[0] / r, rc * target[1] / r) if r > 0 else (0.2, 0.0)
    assert answer.reason == 'ok'
    assert_close(answer.clamped_to, point, atol=1e-12)
    assert_close(fk_by_hand(P.l1, P.l2, answer.q), point, atol=1e-9)


@pytest.mark.parametrize(('target', 'q2'), [((5.0, 0.0), 0.0), ((-3.0, 4.0), 0.0),
                                         ((0.0, -0.1), math.pi), ((0.03, 0.04), math.pi)])
def test_clamped_targets_are_solved_exactly_stretched_or_folded(target, q2):
    # q2 exactly 0 (or +-pi): a joint limit there does not reject the clamped answer
    limited = P.with_changes(q2_min=0.0)
    answer = solve_ik_request(limited, *target, 'nearest', (0.0, 1.0), 'clamp')
    assert answer.reason == 'ok' and answer.q[1] == q2


@pytest.mark.parametrize(('branch', 'q_now', 'expected'), [
    ('nearest', (1.2, 3.0), (1.2, math.pi)),
    ('nearest', (-0.4, -2.0), (-0.4, -math.pi)),
    ('up', (1.2, -3.0), (0.0, -math.pi)),
    # -pi and pi are one pose, both inside [-pi, pi]: the elbow does not swing through 0
    ('up', (1.2, 3.0), (0.0, math.pi)),
    ('down', (6.0, 0.0), (2 * math.pi, math.pi)),
])
def test_base_of_an_equal_link_arm_is_answered_folded(branch, q_now, expected):
    p = ArmParams(l1=0.6, l2=0.6)
    answer = solve_ik_request(p, 0.0, 0.0, branch, q_now)
    assert answer.reason == 'ok'
    assert_close(answer.q, expected, atol=1e-12)
    assert_close(fk_by_hand(p.l1, p.l2, answer.q), (0.0, 0.0), atol=1e-12)


def test_bad_arguments_are_value_errors_naming_them():
    with pytest.raises(ValueError, match='^branch'):
        solve_ik_request(P, 1.0, 0.5, 'left', (0.0, 0.0))
    with pytest.raises(ValueError, match='^unreachable'):
        solve_ik_request(P, 1.0, 0.5, 'up', (0.0, 0.0), 'ignore')
    with pytest.raises(ValueError, match='^x must be a real number'):
        solve_ik_request(P, '1.0', 0.5, 'up', (0.0, 0.0))
    with pytest.raises(ValueError, match='^q_current'):
        solve_ik_request(P, 1.0, 0.5, 'up', (math.nan, 0.0))
    with pytest.raises(ValueError, match='^q_current'):
        solve_ik_request(P, 1.0, 0.5, 'up', np.zeros((3, 2)))


def test_equivalent_within_limits():
    assert equivalent_within_limits(-3.0, 3.0, -7.0, 7.0) == pytest.approx(-3.0 + 2 * math.pi)
    assert equivalent_within_limits(-3.0, 3.0, -7.0, 3.1) == pytest.approx(-3.0)
    assert math.isnan(equivalent_within_limits(0.5, 0.0, 1.0, 2.0))
    assert equivalent_within_limits(0.5, 0.0, -1.0, 1.0) == 0.5
    # a reference far outside the limits still finds the representative inside them
    assert equivalent_within_limits(0.5, 100.0, -1.0, 1.0) == 0.5
    # infinite limits: the nearest turn, however far
    assert equivalent_within_limits(0.5, 100.0, -math.inf, math.inf) == pytest.approx(
        0.5 + 16 * 2 * math.pi)
    # at a limit within the tolerance: clipped onto it
    assert equivalent_within_limits(math.pi + 1e-10, 3.0, -math.pi, math.pi) == math.pi
    # arrays broadcast against per-joint limits, with the same values as floats
    a = np.array([[-3.0, 0.5], [2.9, -2.9]])
    ref = np.array([[3.0, 0.0], [-3.0, 3.1]])
    got = equivalent_within_limits(a, ref, np.array([-7.0, -math.pi]), np.array([7.0, math.pi]))
    for i in range(2):
        for j in range(2):
            one = equivalent_within_limits(float(a[i, j]), float(ref[i, j]),
                                           (-7.0, -math.pi)[j], (7.0, math.pi)[j])
            assert got[i, j] == one
    assert_close(got, [[-3.0 + 2 * math.pi, 0.5], [2.9 - 2 * math.pi, -2.9]], atol=1e-15)


def reference_solve(p: ArmParams, x: float, y: float, branch: str, q_now, unreachable: str):
    """solve_ik_request's policy composed from the public array-API functions (inverse_kinematics,
    clamp_to_workspace, select_branch, equivalent_within_limits): the fast float path must give
    the same answer, bit for bit, and the same text."""
    solution = kin.inverse_kinematics(p, x, y)
    clamped = None
    if not solution.reachable and unreachable == 'clamp' and \
            solution.reason is not kin.IKReason.NON_FINITE:
        clamped = kin.clamp_to_workspace(p, x, y)
        nudge = 0.5 * kin.BOUNDARY_TOLERANCE
        scale = 1.0 + nudge if solution.reason is kin.IKReason.BEYOND_REACH else 1.0 - nudge
        solution = kin.inverse_kinematics(p, clamped[0] * scale, clamped[1] * scale)
    if not solution.reachable:
        return None, solution.reason.name.lower(), solution.message, clamped
    up = tuple(solution.elbow_up.tolist())
    down = tuple(solution.elbow_down.tolist())
    if branch == 'nearest':
        up_first = kin.select_branch(solution, 'nearest', q_now, p=p).tolist() == list(up)
        if (clamped if clamped is not None else (x, y)) == (0.0, 0.0):
            up, down = (q_now[0], up[1]), (q_now[0], down[1])
        candidates = [up, down] if up_first else [down, up]
    else:
        candidates = [up if branch == 'up' else down]
    bounds = ((p.q1_min, p.q1_max), (p.q2_min, p.q2_max))
    for branch_q in candidates:
        q = tuple(equivalent_within_limits(branch_q[i], q_now[i], *bounds[i]) for i in (0, 1))
        if not (math.isnan(q[0]) or math.isnan(q[1])):
            return q, 'ok', '', clamped
    return None, 'joint_limits', f'(branches {candidates})', clamped


targets = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([0.0, -0.0, math.nan, math.inf]))
limits = st.sampled_from([(-2 * math.pi, 2 * math.pi, -math.pi, math.pi),
                          (-1.0, 4.0, 0.0, math.pi), (-math.inf, math.inf, -3.0, -0.5),
                          (0.5, 0.6, -math.pi, math.pi)])


@settings(max_examples=400, deadline=None)
@given(st.floats(0.1, 2.0), st.floats(0.1, 2.0), st.booleans(), targets, targets,
       st.tuples(st.floats(-10.0, 10.0), st.floats(-4.0, 4.0)), st.sampled_from(
           ['up', 'down', 'nearest']), st.sampled_from(['reject', 'clamp']), limits)
def test_the_float_path_is_the_array_api_composition(l1, l2, equal, x, y, q_now, branch,
                                                     unreachable, lim):
    p = ArmParams(l1=l1, l2=l1 if equal else l2, q1_min=lim[0], q1_max=lim[1], q2_min=lim[2],
                  q2_max=lim[3])
    q, reason, text, clamped = reference_solve(p, x, y, branch, q_now, unreachable)
    answer = solve_ik_request(p, x, y, branch, q_now, unreachable)
    assert (answer.q, answer.reason, answer.clamped_to) == (q, reason, clamped)
    assert text in answer.text


def test_the_scalar_equivalent_kernel_is_the_public_function():
    rng = np.random.default_rng(7)
    cases = [(float(a), float(ref), float(lo), hi) for a, ref, lo, width in rng.uniform(
        (-20, -20, -10, 0), (20, 20, 10, 15), (2000, 4)) for hi in (lo + width, math.inf)]
    cases += [(0.5, 0.0, -math.inf, math.inf), (1e300, -1e300, -math.inf, math.inf),
              (1.7e308, -1.7e308, -math.inf, math.inf), (-0.0, 0.0, -math.pi, math.pi),
              (math.pi, -math.pi, -math.pi, math.pi), (math.pi + 1e-10, 3.0, -math.pi, math.pi),
              (0.5, 0.0, 1.0, 2.0), (3 * math.pi, 0.0, -math.pi, math.pi)]
    # the nearest representative on a limit, just inside, just outside; large angles
    cases += [(a, 0.0, lo, hi) for a in (1.0, 1.0 + 2 * math.pi, 999.0, 1001.0, -1e5)
              for lo, hi in ((1.0, 2.0), (1.0 + 1e-12, 2.0), (1.0 - 1e-12, 1.0), (0.0, 1.0),
                             (-3.0, 3.0), (1001.0, 1100.0))]
    for a, ref, lo, hi in cases:
        one = kin.equivalent_within_limits_scalar(a, ref, lo, hi)
        expected = equivalent_within_limits(a, ref, lo, hi)
        assert repr(one) == repr(expected)  # bit for bit, -0.0 and nan included


def test_docstring_examples():
    result = doctest.testmod(arm2r.ik)
    assert result.attempted >= 6 and result.failed == 0


# --------------------------------------------------------------------------- the request queue

def config(**values) -> KinematicsConfig:
    return KinematicsConfig.from_values(values)


def test_requests_are_answered_at_their_joint_state_from_its_angles():
    requests = IKRequests(config(branch='nearest'))
    assert requests.offer(0, 'now', (1.0, 0.6), now_ns=NS) is None
    assert requests.offer(3 * NS, 'later', (1.0, 0.6), now_ns=NS) is None
    assert len(requests) == 2
    up, down = by_hand_branches(P, 1.0, 0.6)
    answers, expired = requests.answer_due(2 * NS, up)  # near up: the zero stamp is due
    assert [r for r, _ in answers] == ['now'] and expired == []
    assert_close(answers[0][1].q, up, atol=1e-12)
    answers, _ = requests.answer_due(3 * NS, down)  # the stamped one, near down
    assert [r for r, _ in answers] == ['later']
    assert_close(answers[0][1].q, down, atol=1e-12)
    assert requests.solved == 2 and requests.unsolved == {} and len(requests) == 0


def test_request_outcomes_are_counted_by_reason():
    requests = IKRequests(config(unreachable='clamp', q2_min=0.0, branch='up'))
    for name, target in (('hole', (0.0, -0.1)), ('nan', (math.nan, 0.0)), ('ok', (1.0, 0.6))):
        assert requests.offer(0, name, target, now_ns=None) is None
    answers, _ = requests.answer_due(NS, (0.0, 0.0))
    reasons = {r: a.reason for r, a in answers}
    # clamped onto the inner circle: folded, q2 = -pi is pi inside q2 >= 0; 'up' of (1.0, 0.6)
    # has q2 < 0: outside
    assert reasons == {'hole': 'ok', 'nan': 'non_finite', 'ok': 'joint_limits'}
    assert requests.clamped == 1 and requests.solved == 1
    assert requests.unsolved == {'non_finite': 1, 'joint_limits': 1}
    assert requests.totals() == {'ik_solved': 1, 'ik_clamped': 1, 'ik_unsolved': 2,
                                 'ik_pending': 0}


def test_rejections_and_expiry_come_back_as_reasons():
    requests = IKRequests(config(target_timeout=0.5, max_target_lead=10.0))
    assert 'stale stamp' in requests.offer(NS, 'old', (1.0, 0.6), now_ns=5 * NS)
    assert 'future stamp' in requests.offer(100 * NS, 'far', (1.0, 0.6), now_ns=5 * NS)
    # queued before the first joint state, stale by then: expired with the reason, not counted
    fresh = IKRequests(config(target_timeout=0.5))
    assert fresh.offer(NS, 'early', (1.0, 0.6), now_ns=None) is None
    answers, expired = fresh.answer_due(5 * NS, (0.0, 0.0))
    assert answers == [] and [r for r, _ in expired] == ['early']
    assert 'stale stamp' in expired[0][1]
    assert fresh.solved == 0 and fresh.unsolved == {}


def test_a_full_queue_evicts_the_farthest_request_and_hands_it_back_for_its_answer():
    requests = IKRequests(config())
    now = 5 * NS
    for k in range(1000):  # the queue bound: far-future requests fill it
        assert requests.offer(now + (100 + k) * NS, k, (1.0, 0.6), now_ns=now) is None
    assert requests.take_expired() == []
    assert 'queue full' in requests.offer(now + 2000 * NS, 'farther', (1.0, 0.6), now_ns=now)
    assert requests.offer(0, 'now', (1.0, 0.6), now_ns=now) is None  # not blocked
    (evicted, reason), = requests.take_expired()
    assert evicted == 999 and reason.startswith('evicted from the full pending queue')
    answers, expired = requests.answer_due(now + NS, (0.0, 0.0))
    assert [r for r, _ in answers] == ['now'] and expired == [] and len(requests) == 999


def test_a_clock_reset_answers_every_pending_request_empty():
    requests = IKRequests(config())
    requests.offer(7 * NS, 'a', (1.0, 0.6), now_ns=5 * NS)
    requests.offer(0, 'b', (1.0, 0.6), now_ns=5 * NS)
    dropped = requests.drop_all()
    assert [r for r, _ in dropped] == ['a', 'b']
    assert all(a.q is None and a.reason == 'clock_jumped_back' for _, a in dropped)
    assert requests.unsolved == {'clock_jumped_back': 2} and len(requests) == 0


def test_configure_changes_the_policy_and_the_timeouts():
    requests = IKRequests(config(branch='up'))
    requests.configure(config(branch='down', target_timeout=2.0))
    requests.offer(0, 'r', (1.0, 0.6), now_ns=None)
    (_, answer), = requests.answer_due(NS, (0.0, 0.0))[0]
    assert answer.q[1] > 0.0  # down
    assert requests.offer(NS, 'one second old', (1.0, 0.6), now_ns=2 * NS) is None


# --------------------------------------------------------------------------- the force arrow

def test_force_arrow_is_drawn_from_its_stamp_until_it_expires():
    arrow = ForceArrow()
    assert arrow.end((1.0, 0.0), now_ns=NS, timeout_ns=NS // 2, scale=0.1) is None  # none yet
    arrow.offer(10.0, -5.0, stamp_ns=2 * NS, now_ns=NS)
    assert arrow.end((1.0, 0.0), now_ns=2 * NS, timeout_ns=NS // 2, scale=0.1) == (2.0, -0.5)
    assert arrow.end((1.0, 0.0), now_ns=2 * NS + NS // 2, timeout_ns=NS // 2, scale=0.1) \
        == (2.0, -0.5)  # exactly target_timeout old: still drawn
    assert arrow.end((1.0, 0.0), now_ns=2 * NS + NS // 2 + 1, timeout_ns=NS // 2,
                     scale=0.1) is None
    arrow.offer(1.0, 0.0, stamp_ns=0, now_ns=None)  # before any joint state: from the next one
    assert arrow.end((0.0, 0.0), now_ns=7 * NS, timeout_ns=NS // 2, scale=1.0) == (1.0, 0.0)
    assert arrow.end((0.0, 0.0), now_ns=7 * NS + NS, timeout_ns=NS // 2, scale=1.0) is None
    arrow.offer(0.0, 0.0, stamp_ns=0, now_ns=8 * NS)  # a zero force: nothing to draw
    assert arrow.end((0.0, 0.0), now_ns=8 * NS, timeout_ns=NS, scale=1.0) is None
    arrow.offer(1.0, 1.0, stamp_ns=0, now_ns=8 * NS)
    assert arrow.end((0.0, 0.0), now_ns=8 * NS, timeout_ns=NS, scale=0.0) is None
    arrow.clear()
    assert arrow.end((0.0, 0.0), now_ns=8 * NS, timeout_ns=NS, scale=1.0) is None


# ----------------------------------------------------------------------------- input checks

NAMES = ('joint1', 'joint2')


def test_joint_state_is_reordered_to_joint_names():
    assert parse_joint_state(['joint2', 'joint1'], [0.9, 0.3], [-2.0, 1.0], [], NAMES) == \
        JointSample((0.3, 0.9), (1.0, -2.0))
    assert parse_joint_state(['joint1', 'joint2'], [0.3, 0.9], [], [5.0, 6.0], NAMES) == \
        JointSample((0.3, 0.9), None)


@pytest.mark.parametrize(('names', 'position', 'velocity', 'effort', 'fragment'), [
    (['joint1', 'joint1'], [0.1, 0.2], [], [], "duplicate joint names ['joint1', 'joint1']"),
    (['joint1', 'jointX'], [0.1, 0.2], [], [], "['joint1', 'jointX'] do not match"),
    (['joint1'], [0.1], [], [], 'do not match'),
    (['joint1', 'joint2'], [0.1], [], [], '1 positions for 2 joint names'),
    (['joint1', 'joint2'], [0.1, 0.2], [1.0], [], '1 velocities for 2 joint names'),
    (['joint1', 'joint2'], [0.1, 0.2], [], [1.0, 2.0, 3.0], '3 efforts for 2 joint names'),
    (['joint1', 'joint2'], [0.1, math.nan], [], [], 'non-finite'),
    (['joint1', 'joint2'], [0.1, 0.2], [], [math.inf, 0.0], 'non-finite'),
])
def test_bad_joint_states_have_their_reason(names, position, velocity, effort, fragment):
    reason = parse_joint_state(names, position, velocity, effort, NAMES)
    assert isinstance(reason, str) and fragment in reason


class CountingNames(list):
    """A name list that counts how often its elements are visited (per-element work)."""

    visits = 0

    def __iter__(self):
        for item in super().__iter__():
            CountingNames.visits += 1
            yield item


@pytest.mark.parametrize('field', ['names', 'position', 'velocity', 'effort'])
def test_huge_arrays_are_rejected_by_their_length_alone(field):
    n = 100_000
    arrays = {'names': ['joint1', 'joint2'], 'position': [0.1, 0.2], 'velocity': [],
              'effort': []}
    arrays[field] = CountingNames(['joint1'] * n if field == 'names' else [0.0] * n)
    CountingNames.visits = 0
    reason = parse_joint_state(arrays['names'], arrays['position'], arrays['velocity'],
                               arrays['effort'], NAMES)
    assert reason.startswith('too many entries') and f'{n} ' in reason
    assert '(at most 64 each)' in reason and len(reason) < 120
    assert CountingNames.visits == 0  # no element was looked at


def test_64_entries_are_looked_at_and_the_reason_stays_short():
    names = [f'joint{k}' for k in range(63)] + ['joint1']  # the duplicate at the end
    reason = parse_joint_state(names, [0.0] * 64, [], [], NAMES)
    assert reason.startswith('duplicate joint names') and '(64 names)' in reason
    assert len(reason) < 150


def test_long_joint_names_are_rejected_before_hashing_and_cut_in_the_reason():
    reason = parse_joint_state(['j' * 10_000_000, 'joint2'], [0.0, 0.0], [], [], NAMES)
    assert reason.startswith('joint name of 10000000 characters') and len(reason) < 200
    ok = parse_joint_state(['joint1', 'x' * 256], [0.0, 0.0], [], [], NAMES)
    assert 'do not match' in ok and len(ok) < 200  # 256 is allowed, quoted cut


@pytest.mark.parametrize('frame', ['', 'base_link'])
def test_base_link_or_empty_frames_are_accepted(frame):
    assert check_frame(frame) is None
    assert check_ik_request(frame, (1.0, 0.5, 7.0), (0.0, 0.0, 0.0, 1.0)) is None


@pytest.mark.parametrize('frame', ['world', '/base_link', 'Base_link', 'base_link ',
                                   'base_link' + ' ' * 300, 'x' * 10_000_000])
def test_other_frames_are_rejected_with_a_short_quote(frame):
    reason = check_frame(frame)
    assert reason.startswith("frame_id '") and reason.endswith("is not 'base_link' (or empty)")
    assert len(reason) < 120
    if len(frame) > 40:
        assert f'({len(frame)} chars)' in reason


def test_non_finite_requests_are_rejected_after_the_frame():
    assert 'non-finite pose' in check_ik_request('', (math.nan, 0.0, 0.0), (0, 0, 0, 1))
    assert 'non-finite pose' in check_ik_request('', (1.0, 0.0, 0.0), (0, 0, 0, math.inf))
    assert 'frame_id' in check_ik_request('world', (math.nan, 0.0, 0.0), (0, 0, 0, 1))


def test_an_answer_copies_a_bounded_frame_only():
    assert answer_frame('world') == 'world'
    assert answer_frame('w' * 256) == 'w' * 256
    assert answer_frame('w' * 257) == ''


def test_a_wrench_needs_the_frame_then_six_finite_numbers():
    assert check_wrench('', (1.0, -2.0, 0.0, 0.0, 0.0, 0.5)) is None
    assert check_wrench('', (1.0, math.nan, 0.0, 0.0, 0.0, 0.0)) == 'non-finite wrench'
    assert check_wrench('', (0.0, 0.0, 0.0, 0.0, 0.0, -math.inf)) == 'non-finite wrench'
    assert check_wrench('world', (math.nan,) * 6).startswith("frame_id 'world'")
    assert check_wrench('base_link', (0.0,) * 6, 'left/base_link').startswith('frame_id')


# --------------------------------------------------------------------------- the followed clock

MS = 1_000_000


class Publishers:
    """The matched publisher count, and how often it was asked."""

    def __init__(self, n: int) -> None:
        self.n, self.asked = n, 0

    def __call__(self) -> int:
        self.asked += 1
        return self.n


def test_with_one_publisher_every_stamp_is_followed_and_going_back_is_a_reset():
    clock, one = FollowedClock(), Publishers(1)
    assert clock.now_ns is None
    assert clock.accept(10 * NS, 0.0, one) is None and clock.now_ns == 10 * NS
    assert clock.accept(10 * NS + MS, 0.01, one) is None and clock.jumped_from is None
    assert one.asked == 0  # the stamp followed the rule: the graph is not asked
    assert clock.accept(5 * NS, 0.02, one) is None  # back: a restarted simulator
    assert (clock.now_ns, clock.jumped_from, clock.jumps_back) == (5 * NS, 10 * NS + MS, 1)
    assert clock.accept(5 * NS, 0.03, one) is None and clock.jumped_from is None  # same stamp
    assert clock.accept(2000 * NS, 0.04, one) is None  # far ahead, one publisher: followed


@pytest.mark.parametrize(('stamp', 'how'), [
    (10 * NS, 'is not after 10 s'), (9 * NS, 'is not after 10 s'),
    (20 * NS + 1, 'is more than 10 s after 10 s'),
    (1_797_000_000 * NS, 'is more than 10 s after 10 s')])  # a wall-clock stamp
def test_with_two_publishers_another_sources_stamp_changes_nothing(stamp, how):
    clock, two = FollowedClock(), Publishers(2)
    clock.accept(10 * NS, 0.0, two)
    reason = clock.accept(stamp, 0.1, two)
    assert reason.startswith('joint state from another source: stamp ') and how in reason
    assert 'the last accepted (joint_states has more than one publisher)' in reason
    assert (clock.now_ns, clock.jumped_from, clock.jumps_back, two.asked) == (10 * NS, None, 0, 1)
    assert clock.accept(20 * NS, 0.2, two) is None  # exactly 10 s on: the followed one's


def test_after_half_a_second_without_a_state_the_next_one_is_a_restart_even_with_two():
    clock, two = FollowedClock(), Publishers(2)
    clock.accept(10 * NS, 100.0, two)
    assert clock.accept(NS, 100.0 + RESTART_QUIET_S - 0.01, two) is not None
    assert clock.accept(NS, 100.0 + RESTART_QUIET_S, two) is None
    assert (clock.now_ns, clock.jumped_from, clock.jumps_back) == (NS, 10 * NS, 1)


def test_a_quiet_source_is_restarted_only_when_one_node_publishes():
    # A killed simulator and its restarted self are one node (one name); a replay next to a
    # starved simulator is two, and its earlier stamps stay another source's.
    clock, two, nodes = FollowedClock(), Publishers(2), Publishers(2)
    clock.accept(10 * NS, 100.0, two, nodes)
    reason = clock.accept(NS, 100.0 + RESTART_QUIET_S, two, nodes)
    assert reason is not None and reason.startswith('joint state from another source')
    assert (clock.now_ns, clock.jumps_back, nodes.asked) == (10 * NS, 0, 1)
    assert clock.accept(10 * NS + MS, 100.0 + 2 * RESTART_QUIET_S, two, nodes) is None
    one_node = Publishers(1)
    assert clock.accept(NS, 100.0 + 3 * RESTART_QUIET_S, two, one_node) is None
    assert (clock.now_ns, clock.jumped_from, clock.jumps_back) == (NS, 10 * NS + MS, 1)


values = st.sampled_from([0.25, -1.5, 0.0, math.nan, math.inf, -math.inf, 1e308])


@settings(max_examples=500, deadline=None)
@given(st.lists(st.sampled_from(['joint1', 'joint2', 'joint3', 'j' * 300]), max_size=3),
       st.lists(values, max_size=3), st.lists(values, max_size=3), st.lists(values, max_size=3))
def test_a_joint_state_is_taken_exactly_when_valid(names, position, velocity, effort):
    """Short states go through a brief path: it must accept exactly the valid ones (the rule
    written here by hand) and reorder them, and leave every other one its reason."""
    sample = parse_joint_state(names, position, velocity, effort, NAMES)
    n = len(names)
    valid = (sorted(names) == sorted(NAMES) and len(position) == n
             and len(velocity) in (0, n) and len(effort) in (0, n)
             and all(math.isfinite(v) for v in position + velocity + effort))
    if not valid:
        assert isinstance(sample, str) and sample
        return
    i, j = names.index('joint1'), names.index('joint2')
    assert sample == JointSample((position[i], position[j]),
                                 (velocity[i], velocity[j]) if velocity else None)
