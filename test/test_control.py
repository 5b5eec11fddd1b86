"""Control laws (arm2r.control) and stamp scheduling (arm2r.schedule), against hand formulas.

Expected values are written out here independently: the notes' absolute-angle statics
(T1 = -l1 Fx sin th1 + l1 Fy cos th1, T2 = -l2 Fx sin th2 + l2 Fy cos th2; tau1 = T1 + T2,
tau2 = T2) and the gravity torque g = dV/dq of V = -m1 gvec.pc1 - m2 gvec.pc2 by hand.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from helpers import assert_close

from arm2r.control import (
    MinimumJerkPath,
    clamp_effort,
    clamp_float,
    illinois,
    impedance_torque,
    pd_gravity_torque,
    pd_gravity_torque_floats,
    wrench_torque,
)
from arm2r.dynamics import gravity_vector, mass_matrix
from arm2r.kinematics import forward_kinematics
from arm2r.model import ArmParams
from arm2r.schedule import TargetSchedule
from arm2r.stamps import NS_PER_S

# --------------------------------------------------------------------------- hand formulas

finite = st.floats(allow_nan=False, allow_infinity=False)
angles = st.floats(-2.0 * math.pi, 2.0 * math.pi)
pairs = st.tuples(angles, angles)


@st.composite
def arms(draw) -> ArmParams:
    l1 = draw(st.floats(0.1, 3.0))
    l2 = draw(st.floats(0.1, 3.0))
    return ArmParams(l1=l1, l2=l2, m1=draw(st.floats(0.1, 10.0)), m2=draw(st.floats(0.1, 10.0)),
                     r1=draw(st.floats(0.0, 1.0)) * l1, r2=draw(st.floats(0.0, 1.0)) * l2,
                     gravity=(draw(st.floats(-20.0, 20.0)), draw(st.floats(-20.0, 20.0))))


def statics_by_hand(p: ArmParams, q, force) -> tuple[float, float]:
    th1, th2 = q[0], q[0] + q[1]
    fx, fy = force
    t1 = -p.l1 * fx * math.sin(th1) + p.l1 * fy * math.cos(th1)
    t2 = -p.l2 * fx * math.sin(th2) + p.l2 * fy * math.cos(th2)
    return t1 + t2, t2


def gravity_by_hand(p: ArmParams, q) -> tuple[float, float]:
    gx, gy = p.gravity
    th1, th2 = q[0], q[0] + q[1]
    # d pc / dq: pc1 = r1 (c1, s1); pc2 = l1 (c1, s1) + r2 (c12, s12).
    d1 = (-math.sin(th1), math.cos(th1))
    d12 = (-math.sin(th2), math.cos(th2))
    g_dot_d1 = gx * d1[0] + gy * d1[1]
    g_dot_d12 = gx * d12[0] + gy * d12[1]
    g1 = -p.m1 * p.r1 * g_dot_d1 - p.m2 * (p.l1 * g_dot_d1 + p.r2 * g_dot_d12)
    g2 = -p.m2 * p.r2 * g_dot_d12
    return g1, g2


def jacobian_by_hand(p: ArmParams, q) -> np.ndarray:
    th1, th2 = q[0], q[0] + q[1]
    return np.array([[-p.l1 * math.sin(th1) - p.l2 * math.sin(th2), -p.l2 * math.sin(th2)],
                     [p.l1 * math.cos(th1) + p.l2 * math.cos(th2), p.l2 * math.cos(th2)]])


def close(a, b, scale: float = 1.0, tol: float = 1e-9) -> bool:
    return np.allclose(a, b, rtol=tol, atol=tol * max(1.0, scale))


# --------------------------------------------------------------------------- wrench

@given(arms(), pairs, st.tuples(st.floats(-100, 100), st.floats(-100, 100)))
def test_wrench_torque_is_jt_f_plus_gravity(p, q, force):
    t1, t2 = statics_by_hand(p, q, force)
    g1, g2 = gravity_by_hand(p, q)
    scale = 100.0 * (p.l1 + p.l2) + 30.0 * (p.m1 + p.m2) * (p.l1 + p.l2)
    assert close(wrench_torque(p, q, force), (t1 + g1, t2 + g2), scale)
    assert close(wrench_torque(p, q, force, gravity_compensation=False), (t1, t2), scale)


def test_wrench_torque_default_arm_numbers():
    p = ArmParams()  # l1 = 1, l2 = 0.8, m1 = 1, m2 = 0.8, rods, g = (0, -9.81)
    # Stretched along +x, pushing up with 10 N: tau = (1.8 * 10, 0.8 * 10) + weight torques
    # g1 = 9.81 (1 * 0.5 + 0.8 * (1 + 0.4)) = 15.8922, g2 = 9.81 * 0.8 * 0.4 = 3.1392.
    np.testing.assert_allclose(wrench_torque(p, (0.0, 0.0), (0.0, 10.0)),
                               (18.0 + 15.8922, 8.0 + 3.1392), rtol=1e-12)


def test_wrench_torque_batch_matches_single():
    p = ArmParams(gravity=(1.0, -9.0))
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, (5, 2))
    f = rng.uniform(-50, 50, (5, 2))
    batch = wrench_torque(p, q, f)
    assert batch.shape == (5, 2)
    for k in range(5):
        np.testing.assert_allclose(batch[k], np.add(statics_by_hand(p, q[k], f[k]),
                                                    gravity_by_hand(p, q[k])), atol=1e-10)


# --------------------------------------------------------------------------- PD + gravity

@given(arms(), pairs, pairs)
def test_pd_at_reference_is_exactly_gravity(p, q, qd):
    tau = pd_gravity_torque(p, q, qd, q, qd, (100.0, 50.0), (20.0, 5.0))
    assert np.array_equal(tau, gravity_vector(p, q))
    assert close(tau, gravity_by_hand(p, q), 100.0)


@given(arms(), pairs, pairs, st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
def test_pd_at_reference_with_feed_forward_is_gravity_plus_inertia(p, q, qd, qdd):
    tau = pd_gravity_torque(p, q, qd, q, qd, 100.0, 20.0, qdd_ref=qdd)
    expected = gravity_vector(p, q) + mass_matrix(p, q) @ np.array(qdd)
    assert close(tau, expected, float(np.max(np.abs(expected))), tol=1e-13)


@given(arms(), pairs, pairs, pairs, pairs)
def test_pd_is_linear_in_the_errors(p, q, qd, q_ref, qd_ref):
    kp, kd = (120.0, 40.0), (15.0, 3.0)
    g = gravity_by_hand(p, q)
    expected = [kp[i] * (q_ref[i] - q[i]) + kd[i] * (qd_ref[i] - qd[i]) + g[i] for i in (0, 1)]
    assert close(pd_gravity_torque(p, q, qd, q_ref, qd_ref, kp, kd), expected, 2000.0)


def test_pd_batch_matches_single():
    p = ArmParams()
    rng = np.random.default_rng(2)
    q, qd, qr, qdr, qddr = (rng.uniform(-2, 2, (4, 2)) for _ in range(5))
    kp, kd = np.array([80.0, 30.0]), np.array([9.0, 2.0])
    batch = pd_gravity_torque(p, q, qd, qr, qdr, kp, kd, qdd_ref=qddr)
    for k in range(4):
        single = pd_gravity_torque(p, tuple(q[k]), tuple(qd[k]), tuple(qr[k]), tuple(qdr[k]),
                                   tuple(kp), tuple(kd), qdd_ref=tuple(qddr[k]))
        np.testing.assert_allclose(batch[k], single, rtol=1e-13, atol=1e-13)


# --------------------------------------------------------------------------- impedance

@given(arms(), pairs)
def test_impedance_at_the_target_at_rest_is_exactly_gravity(p, q):
    x_des = forward_kinematics(p, q)
    tau = impedance_torque(p, q, (0.0, 0.0), x_des, (500.0, 300.0), (40.0, 20.0))
    assert np.array_equal(tau, gravity_vector(p, q))
    assert np.array_equal(
        impedance_torque(p, q, (0.0, 0.0), x_des, 500.0, 40.0, gravity_compensation=False),
        (0.0, 0.0))


@given(arms(), pairs, pairs, st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_impedance_is_spring_damper_through_the_jacobian(p, q, qd, x_des):
    K, D = np.array([300.0, 150.0]), np.array([25.0, 10.0])
    J = jacobian_by_hand(p, q)
    th1, th2 = q[0], q[0] + q[1]
    x = np.array([p.l1 * math.cos(th1) + p.l2 * math.cos(th2),
                  p.l1 * math.sin(th1) + p.l2 * math.sin(th2)])
    force = K * (np.array(x_des) - x) - D * (J @ np.array(qd))
    expected = np.array(statics_by_hand(p, q, force)) + gravity_by_hand(p, q)
    tau = impedance_torque(p, q, qd, x_des, K, D)
    assert close(tau, expected, float(np.max(np.abs(expected))) + 100.0)


def test_impedance_batch_matches_single():
    p = ArmParams()
    rng = np.random.default_rng(3)
    q, qd, xd = rng.uniform(-2, 2, (3, 2)), rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2))
    batch = impedance_torque(p, q, qd, xd, (200.0, 100.0), (10.0, 5.0))
    for k in range(3):
        np.testing.assert_allclose(
            batch[k], impedance_torque(p, tuple(q[k]), tuple(qd[k]), tuple(xd[k]),
                                       (200.0, 100.0), (10.0, 5.0)), rtol=1e-13, atol=1e-12)


# --------------------------------------------------------------------------- clamp

@given(st.tuples(finite, finite), st.tuples(st.floats(0, 1e6), st.floats(0, 1e6)))
def test_clamp_effort_bounds_and_keeps_inside_values(tau, limit):
    out = clamp_effort(tau, limit)
    for i in (0, 1):
        assert -limit[i] <= out[i] <= limit[i]
        if abs(tau[i]) <= limit[i]:
            assert out[i] == tau[i]
        else:
            assert out[i] == math.copysign(limit[i], tau[i])


def test_clamp_effort_keeps_nan_and_handles_batches():
    out = clamp_effort((math.nan, 3.0), (1.0, 1.0))
    assert math.isnan(out[0]) and out[1] == 1.0
    np.testing.assert_array_equal(clamp_effort(np.array([[5.0, -5.0], [0.5, -0.5]]), (1.0, 2.0)),
                                  [[1.0, -2.0], [0.5, -0.5]])


# --------------------------------------------------------------------------- minimum jerk

def sampled(path: MinimumJerkPath, n: int = 1001):
    ts = np.linspace(path.t0, path.t_end, n)
    qs, vs, accs = zip(*(path.sample(t) for t in ts), strict=True)
    return ts, np.array(qs), np.array(vs), np.array(accs)


@given(st.tuples(st.floats(-6, 6), st.floats(-3, 3)),
       st.tuples(st.floats(-6, 6), st.floats(-3, 3)), st.floats(0.1, 5.0), st.floats(0.01, 2.0))
def test_rest_to_rest_duration_boundaries_and_peak(q0, qf, vmax, min_duration):
    path = MinimumJerkPath(q0, qf, vmax, min_duration, t0=1.5)
    dq = max(abs(qf[0] - q0[0]), abs(qf[1] - q0[1]))
    assert path.duration == pytest.approx(max(min_duration, 15.0 / 8.0 * dq / vmax), rel=1e-12)
    q, v, a = path.sample(1.5)
    assert np.array_equal(q, q0) and np.array_equal(v, (0, 0)) and np.array_equal(a, (0, 0))
    q, v, a = path.sample(path.t_end)
    assert np.array_equal(q, qf) and np.array_equal(v, (0, 0)) and np.array_equal(a, (0, 0))
    # Continuity at the end (the polynomial, not the clamp, just before t_end).
    q, v, a = path.sample(path.t_end - 1e-9)
    np.testing.assert_allclose(q, qf, atol=1e-8)
    np.testing.assert_allclose(v, (0, 0), atol=1e-6)
    _, _, vs, _ = sampled(path)
    peak = float(np.max(np.abs(vs)))
    assert peak <= vmax * (1 + 1e-12)
    if path.duration > min_duration:  # the speed limit decided: it is reached at mid-move
        assert peak >= vmax * (1 - 1e-6)


@st.composite
def moving_starts(draw):
    vmax = draw(st.floats(0.2, 3.0))
    q0 = draw(st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
    qf = draw(st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
    v0 = tuple(draw(st.floats(-1.0, 1.0)) * vmax for _ in range(2))
    a0 = tuple(draw(st.floats(-5.0, 5.0)) for _ in range(2))
    return q0, qf, v0, a0, vmax, draw(st.floats(0.01, 1.0))


@given(moving_starts())
def test_moving_start_boundaries_and_speed_limit(case):
    q0, qf, v0, a0, vmax, min_duration = case
    path = MinimumJerkPath(q0, qf, vmax, min_duration, t0=-2.0, v0=v0, a0=a0)
    assert path.duration >= min_duration
    q, v, a = path.sample(-2.0)
    assert np.array_equal(q, q0) and np.array_equal(v, v0) and np.array_equal(a, a0)
    s = path.duration
    eps = 1e-7 * s
    q, v, a = path.sample(-2.0 + s - eps)  # the polynomial reaches (qf, 0, 0)
    np.testing.assert_allclose(q, qf, atol=1e-6)
    np.testing.assert_allclose(v, (0, 0), atol=1e-4 * (1 + vmax))
    _, _, vs, _ = sampled(path)
    peak = np.max(np.abs(vs), axis=0)
    # The reported peak is exact: dense sampling never exceeds it and comes close to it.
    assert np.all(peak <= path.peak_speed * (1 + 1e-12) + 1e-12)
    assert np.all(peak >= path.peak_speed - 1e-3 * (1 + path.peak_speed))
    if path.within_limit:
        assert np.all(peak <= vmax * (1 + 1e-9))
        if path.duration > min_duration:
            # The search stopped at the limit: the duration is not needlessly long.
            assert np.max(path.peak_speed) >= vmax * (1 - 1e-4)


def test_start_accelerating_beyond_the_limit_is_reported():
    path = MinimumJerkPath((0.0, 0.0), (0.1, 0.0), 1.0, 0.05, v0=(1.0, 0.0), a0=(50.0, 0.0))
    assert not path.within_limit
    assert path.peak_speed[0] > 1.0
    q, v, a = path.sample(path.t0)
    assert q.tolist() == [0.0, 0.0] and v.tolist() == [1.0, 0.0] and a.tolist() == [50.0, 0.0]
    assert path.sample(path.t_end)[0].tolist() == [0.1, 0.0]


def test_start_faster_than_the_limit_only_decelerates():
    path = MinimumJerkPath((0.0, 0.0), (2.0, 0.0), 1.0, 0.1, v0=(2.5, 0.0))
    assert path.within_limit
    _, _, vs, _ = sampled(path)
    assert np.max(np.abs(vs[:, 0])) <= 2.5 * (1 + 1e-12)


@given(st.floats(0.05, 0.95), st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_replanning_mid_motion_is_continuous(fraction, new_goal):
    first = MinimumJerkPath((0.0, 0.5), (2.0, -1.0), 1.2, 0.2, t0=10.0)
    t1 = first.t0 + fraction * first.duration
    q1, v1, a1 = first.sample(t1)
    second = MinimumJerkPath(q1, new_goal, 1.2, 0.2, t0=t1, v0=v1, a0=a1)
    q2, v2, a2 = second.sample(t1)
    assert np.array_equal(q2, q1) and np.array_equal(v2, v1) and np.array_equal(a2, a1)
    eps = 1e-6
    before = first.sample(t1 - eps)
    after = second.sample(t1 + eps)
    for k, tol in enumerate((1e-5, 1e-4, 1e-1)):  # jerk is bounded: O(eps) jumps at most
        np.testing.assert_allclose(before[k], after[k], atol=tol)
    if second.within_limit:
        _, _, vs, _ = sampled(second)
        assert np.max(np.abs(vs)) <= 1.2 * (1 + 1e-9)


def test_sample_clamps_time_and_hold_is_constant():
    path = MinimumJerkPath((0.0, 0.0), (1.0, 1.0), 2.0, 0.5, t0=3.0)
    assert path.sample(-100.0)[0].tolist() == [0.0, 0.0]
    end = path.sample(1e6)
    assert end[0].tolist() == [1.0, 1.0] and end[1].tolist() == [0.0, 0.0]
    hold = MinimumJerkPath.hold((0.3, -0.7), t0=5.0)
    for t in (0.0, 5.0, 5.0005, 7.0):
        q, v, a = hold.sample(t)
        assert q.tolist() == [0.3, -0.7] and v.tolist() == [0.0, 0.0] and a.tolist() == [0, 0]


def test_angles_are_not_wrapped():
    path = MinimumJerkPath((3.0, 0.0), (-3.0, 0.0), 1.0, 0.1)
    assert path.duration == pytest.approx(15.0 / 8.0 * 6.0)  # the long way: 6 rad, not 0.28
    assert path.sample(path.t0 + path.duration / 2)[0][0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('kwargs, message', [
    ({'qf': (1.0, math.nan)}, 'non-finite'),
    ({'max_joint_velocity': 0.0}, 'max_joint_velocity'),
    ({'min_duration': 0.0}, 'min_duration'),
    ({'qf': (1.0, 2.0, 3.0)}, 'joints'),
    ({'v0': (math.inf, 0.0)}, 'non-finite'),
])
def test_invalid_path_arguments_raise(kwargs, message):
    args = {'q0': (0.0, 0.0), 'qf': (1.0, 1.0), 'max_joint_velocity': 1.0, 'min_duration': 0.1}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        MinimumJerkPath(**args)


# --------------------------------------------------------------------------- schedule

S = NS_PER_S


def schedule(**kwargs) -> TargetSchedule:
    args = {'target_timeout_ns': S // 2, 'max_lead_ns': 3600 * S}
    args.update(kwargs)
    return TargetSchedule(**args)


def test_zero_stamp_takes_effect_at_the_next_joint_state():
    s = schedule()
    assert s.offer(0, 'a', now_ns=None) is None
    assert s.due(5 * S) == ['a']
    assert s.due(6 * S) == []
    assert s.offer(0, 'b', now_ns=6 * S) is None
    assert len(s) == 1
    assert s.due(6 * S + 1) == ['b']


def test_future_stamp_waits_for_a_joint_state_at_or_after_it():
    s = schedule()
    assert s.offer(2 * S, 'x', now_ns=1 * S) is None
    assert s.due(2 * S - 1) == []
    assert s.next_stamp_ns == 2 * S
    assert s.due(2 * S) == ['x']  # stamp >= target stamp: effective
    assert len(s) == 0


def test_past_stamp_within_timeout_is_due_at_once_and_stale_is_rejected():
    s = schedule()
    now = 10 * S
    assert s.offer(now - S // 2, 'edge', now_ns=now) is None  # exactly target_timeout old
    reason = s.offer(now - S // 2 - 1, 'old', now_ns=now)
    assert reason is not None and reason.startswith('stale stamp') and 'target_timeout' in reason
    assert s.due(now) == ['edge']


def test_far_future_and_negative_stamps_are_rejected():
    s = schedule(max_lead_ns=10 * S)
    assert s.offer(11 * S, 'edge', now_ns=S) is None  # exactly max_lead ahead
    reason = s.offer(11 * S + 1, 'far', now_ns=S)
    assert reason is not None and reason.startswith('future stamp')
    assert 'max_target_lead' in reason
    assert 'negative' in s.offer(-1, 'neg', now_ns=S)
    assert len(s) == 1


def test_queue_is_bounded_and_frees_up():
    s = schedule(max_pending=1000)
    for k in range(1000):
        assert s.offer((k + 10) * S, k, now_ns=S) is None
    reason = s.offer(2000 * S, 'extra', now_ns=S)
    assert reason is not None and 'full' in reason and '1000' in reason
    assert 'full' in s.offer(1009 * S, 'tie', now_ns=S)  # not nearer than the farthest
    assert len(s) == 1000 and s.evicted == 0 and s.take_expired() == []
    assert s.due(10 * S) == [0]
    assert s.offer(2000 * S, 'extra', now_ns=10 * S) is None


def test_full_queue_nearer_target_evicts_the_farthest_future_one():
    s = schedule(max_pending=3)
    now = 1 * S
    for stamp, name in ((9, 'far-a'), (9, 'far-b'), (5, 'mid')):
        assert s.offer(stamp * S, name, now_ns=now) is None
    assert s.offer(2 * S, 'near', now_ns=now) is None  # evicts the later arrival at 9 s
    assert s.evicted == 1 and list(s) == ['near', 'mid', 'far-a']
    (stamp, payload, reason), = s.take_expired()
    assert (stamp, payload) == (9 * S, 'far-b')
    assert reason.startswith('evicted from the full pending queue (3 targets)') and '9 s' in reason
    assert s.offer(0, 'now', now_ns=now) is None  # a zero stamp is effective now: nearest
    assert s.evicted == 2 and [p for _, p, _ in s.take_expired()] == ['far-a']
    assert s.due(5 * S) == ['near', 'mid', 'now']


def test_full_queue_of_present_targets_still_refuses():
    s = schedule(max_pending=2)
    assert s.offer(0, 'a', now_ns=S) is None and s.offer(2 * S, 'b', now_ns=S) is None
    assert s.offer(3 * S, 'later', now_ns=S).startswith('pending target queue full')
    later = 1_200_000_000
    assert s.offer(S, 'past', now_ns=later) is None  # effective at 1 s, before 2 s: evicts b
    # Now 1.2 s is after the farthest pending stamp (1 s): nothing to evict.
    assert s.offer(0, 'c', now_ns=later).startswith('pending target queue full')
    assert s.evicted == 1 and len(s) == 2


def test_eviction_before_the_first_joint_state_drops_the_unchecked_mark():
    s = schedule(max_pending=1)
    assert s.offer(50 * S, 'far', now_ns=None) is None
    assert s.offer(0, 'now', now_ns=None) is None  # effective at time 0 < 50 s
    (_, payload, _), = s.take_expired()
    assert payload == 'far' and s.due(S) == ['now'] and s.take_expired() == []


def test_due_order_is_stamp_order_then_zero_stamps_in_arrival_order():
    s = schedule()
    now = 5 * S
    for stamp, name in ((7, 'c'), (0, 'z1'), (6, 'b1'), (6, 'b2'), (0, 'z2'), (5, 'a')):
        assert s.offer(stamp * S, name, now_ns=now) is None
    assert list(s) == ['a', 'b1', 'b2', 'c', 'z1', 'z2']
    assert s.due(7 * S) == ['a', 'b1', 'b2', 'c', 'z1', 'z2']


def test_targets_queued_before_any_joint_state_are_checked_at_the_first():
    s = schedule()
    assert s.offer(1 * S, 'stale-by-then', now_ns=None) is None
    assert s.offer(20 * S, 'later', now_ns=None) is None
    assert s.due(10 * S) == []
    (stamp, payload, reason), = s.take_expired()
    assert (stamp, payload) == (1 * S, 'stale-by-then') and reason.startswith('stale')
    assert s.take_expired() == []
    assert s.due(20 * S) == ['later']


def test_restart_time_rechecks_pending_stamps_and_clear_drops_them():
    s = schedule(max_lead_ns=10 * S)
    assert s.offer(100 * S, 'far', now_ns=99 * S) is None
    assert s.offer(5 * S, 'near', now_ns=4 * S) is None
    s.restart_time()  # the clock restarted near 0: 100 s is now too far ahead
    assert s.due(1 * S) == []
    (stamp, payload, reason), = s.take_expired()
    assert payload == 'far' and reason.startswith('future stamp')
    assert s.clear() == ['near'] and len(s) == 0


@given(st.lists(st.tuples(st.integers(0, 30), st.integers(0, 3)), max_size=60))
def test_every_accepted_target_is_released_once_never_early(events):
    """Random offers (stamp in 0..30 s) interleaved with joint states advancing 0..3 s."""
    s = schedule(target_timeout_ns=2 * S, max_lead_ns=10 * S, max_pending=20)
    now = 0
    accepted, released, evicted = {}, [], []
    for k, (stamp_s, advance_s) in enumerate(events):
        if s.offer(stamp_s * S, k, now_ns=now) is None:
            accepted[k] = stamp_s * S
        now += advance_s * S
        out = s.due(now)
        assert sorted(out, key=lambda i: accepted[i] or now) == out  # stamp order
        for i in out:
            assert accepted[i] <= now  # never before its stamp
        released += out
        evicted += [payload for _, payload, _ in s.take_expired()]
    released += s.due(now + 100 * S)
    # Every accepted target leaves once: released at its time or evicted by a nearer one.
    assert sorted(released + evicted) == sorted(accepted)
    assert len(evicted) == s.evicted and s.take_expired() == []


def test_float_forms_match_pd_gravity_torque_and_sample():
    # The controller's per-cycle path (pd_gravity_torque_floats, MinimumJerkPath.sample_floats,
    # clamp_float) must give what the array forms give: the same bits as the one-configuration
    # path, and the batch (numpy) path of pd_gravity_torque to rounding.
    rng = np.random.default_rng(21)
    p = ArmParams(gravity=(1.5, -9.0), l1=0.9)
    path = MinimumJerkPath((0.2, -0.4), (1.1, 0.3), max_joint_velocity=0.8, min_duration=0.3,
                           t0=1.0, v0=(0.5, -0.2), a0=(1.0, 0.0))
    for t in [0.5, 1.0, path.t_end, path.t_end + 1.0, *rng.uniform(1.0, path.t_end, 40)]:
        q = tuple(float(v) for v in rng.normal(0.0, 2.0, 2))
        qd = tuple(float(v) for v in rng.normal(0.0, 3.0, 2))
        q_ref, qd_ref, qdd_ref = path.sample(t)
        floats = path.sample_floats(t)
        assert [list(map(float, f)) for f in floats] == [a.tolist() for a in (q_ref, qd_ref,
                                                                               qdd_ref)]
        expected = pd_gravity_torque(p, q, qd, q_ref, qd_ref, (100.0, 50.0), (25.0, 6.0),
                                     qdd_ref).tolist()
        got = pd_gravity_torque_floats(p, *q, *qd, *floats[0], *floats[1], 100.0, 50.0, 25.0,
                                       6.0, tuple(floats[2]))
        assert np.array(got).tobytes() == np.array(expected).tobytes()
        batch = pd_gravity_torque(p, np.array([q]), np.array([qd]), q_ref[None], qd_ref[None],
                                  (100.0, 50.0), (25.0, 6.0), qdd_ref[None])[0]
        assert_close(got, batch, atol=1e-12 * (1.0 + np.max(np.abs(batch))))
        hold = pd_gravity_torque(p, q, qd, (0.3, 0.9), (0.0, 0.0), (100.0, 50.0),
                                 (25.0, 6.0)).tolist()
        got = pd_gravity_torque_floats(p, *q, *qd, 0.3, 0.9, 0.0, 0.0, 100.0, 50.0, 25.0, 6.0,
                                       None)
        assert np.array(got).tobytes() == np.array(hold).tobytes()
        hold_batch = pd_gravity_torque(p, np.array([q]), np.array([qd]), np.array([[0.3, 0.9]]),
                                       np.zeros((1, 2)), (100.0, 50.0), (25.0, 6.0))[0]
        assert_close(got, hold_batch, atol=1e-12 * (1.0 + np.max(np.abs(hold_batch))))
    for value, limit in [(80.0, 50.0), (-80.0, 50.0), (3.0, 25.0), (-0.0, 0.0), (1e308, 1.0)]:
        assert clamp_float(value, limit) == clamp_effort((value, 0.0), (limit, 1.0))[0]
    assert math.isnan(clamp_float(math.nan, 1.0))


def test_illinois_finds_the_bracketed_root_and_keeps_the_bracket():
    # f(x) = x^3 - x - 2 has its one real root at 1.5213797068045676 (Cardano, by hand).
    root = 1.5213797068045676
    x, hi, f_hi = illinois(lambda x: x ** 3 - x - 2.0, 1.0, -2.0, 2.0, 4.0,
                           lambda x0, x, fx, lo, hi, f_hi: abs(x - x0) < 1e-14)
    assert abs(x - root) < 1e-12
    assert hi >= root and f_hi >= 0.0  # the end on the side of the original hi
    # Steps are bounded: a predicate that never holds stops after max_steps evaluations.
    calls = []
    illinois(lambda x: calls.append(x) or x - 0.3, 0.0, -0.3, 1.0, 0.7,
             lambda *_: False, max_steps=7)
    assert len(calls) == 7 and all(0.0 < c < 1.0 for c in calls)


def test_doctests():
    import doctest

    import arm2r.control
    import arm2r.schedule

    for module in (arm2r.control, arm2r.schedule):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__
