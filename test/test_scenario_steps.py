"""The scenario steps as data (arm2r.scenario_steps): their stamped inputs, start times and
verdicts, without DDS or rclpy (the driver that plays them is tested in test_demo.py and
test_scenarios.py)."""

from __future__ import annotations

import doctest
import math

import numpy as np
import pytest

from arm2r import scenario_steps as st

S = 1_000_000_000
MS = 1_000_000


def test_doctests():
    assert doctest.testmod(st).failed == 0


def test_a_push_streams_each_phase_at_its_rate_then_a_zero_force():
    step = st.PushWrench('push', phases=((3.0, 0.0, 0.1), (0.0, -2.0, 0.05)), rate=20.0)
    inputs = st.step_inputs(step, 1 * S)
    assert [i.stamp_ns for i in inputs] == [1 * S + k * 50 * MS for k in range(4)]
    assert {i.topic for i in inputs} == {st.TARGET_WRENCH}
    assert [i.values for i in inputs] == [(3.0, 0.0), (3.0, 0.0), (0.0, -2.0), (0.0, 0.0)]


def test_fourier_joints_send_the_series_at_each_target_time():
    step = st.FourierJoints('ex', offsets=(0.1, -0.2), frequencies=(0.5,),
                            amplitudes=((0.3,), (0.0,)), phases=((0.0,), (0.0,)),
                            duration=1.0, rate=2.0)
    inputs = st.step_inputs(step, 0)
    assert [i.stamp_ns for i in inputs] == [0, 500 * MS, 1 * S]
    names, q = inputs[1].values
    assert names == ('joint1', 'joint2')
    # q1(0.5 s) = 0.1 + 0.3 sin(2 pi 0.5 0.5) = 0.1 + 0.3 sin(pi / 2)
    assert q == pytest.approx((0.4, -0.2), abs=1e-15)


def test_a_trajectory_is_one_input_with_its_points_in_ns():
    step = st.FollowTrajectory('t', points=((0.5, (1.0, 2.0), (0.0, 0.0)),
                                            (1.25, (1.5, 2.5), (0.1, 0.2))))
    (item,) = st.step_inputs(step, 3 * S)
    assert (item.stamp_ns, item.topic) == (3 * S, st.TARGET_TRAJECTORY)
    assert item.values == (('joint1', 'joint2'),
                           ((500 * MS, (1.0, 2.0), (0.0, 0.0)),
                            (1250 * MS, (1.5, 2.5), (0.1, 0.2))))
    assert step.duration == 2.25


def test_preload_needs_every_step_scheduled_and_one_mode():
    scheduled = [st.ReachTarget('a', 1.0, 0.0, at=0.5), st.ImpedanceTarget('b', 0.9, 0.1, at=2)]
    assert [(i.stamp_ns, i.topic) for i in st.preload_inputs(scheduled)] == [
        (500 * MS, st.IK_REQUEST), (2 * S, st.TARGET_POSE)]
    with pytest.raises(ValueError, match="step 'c' has no start time"):
        st.preload_inputs([st.HoldPose('c', 1.0)])
    with pytest.raises(ValueError, match='cannot switch modes'):
        st.preload_inputs([st.SetMode('wrench', at=1.0)])


def test_a_reactive_step_starts_a_gap_after_the_previous_one_but_never_in_the_past():
    hold = st.HoldPose('h', 1.0)
    assert st.step_start_ns(hold, now_ns=5 * S, last_end_ns=None) == 5 * S + 20 * MS
    assert st.step_start_ns(hold, now_ns=5 * S, last_end_ns=5 * S) == 5 * S + 100 * MS
    assert st.step_start_ns(hold, now_ns=9 * S, last_end_ns=5 * S) == 9 * S + 20 * MS
    assert st.step_start_ns(st.HoldPose('h', 1.0, at=1.5), 9 * S, 5 * S) == 1500 * MS


def test_settle_tracker_and_its_verdict():
    tracker = st.SettleTracker((1.0, 0.0), start_ns=1 * S)
    tracker.update(0, 1.0, 0.0)  # before the start: ignored
    for t_ms, x in ((1000, 1.5), (1100, 1.0005), (1200, 1.0002), (1400, 1.0001)):
        tracker.update(t_ms * MS, x, 0.0)
    assert tracker.inside_since_ns == 1100 * MS
    assert tracker.settled_for_ns() == 300 * MS
    result = st.settle_result('near', 'reach', tracker, 6.0, 'reached')
    assert (result.ok, result.result, result.start_ns, result.end_ns) == (
        True, 'reached', 1 * S, 1400 * MS)
    assert result.error_mm == pytest.approx(0.1)
    assert result.settling_s == pytest.approx(0.1)
    tracker.update(1500 * MS, 1.01, 0.0)
    missed = st.settle_result('near', 'reach', tracker, 6.0, 'reached')
    assert not missed.ok and missed.result == 'MISSED (error 10.00 mm after 6 s)'
    empty = st.settle_result('far', 'reach', st.SettleTracker((0, 0), 0), 1.0, 'reached')
    assert not empty.ok and empty.result == 'MISSED (no end-effector pose)'


def test_hold_verdict_is_the_largest_error():
    tracker = st.SettleTracker((0.0, 1.0), start_ns=0)
    tracker.update(0, 0.0, 1.0)
    tracker.update(10 * MS, 0.0, 1.0009)
    assert st.hold_result(st.HoldPose('h', 2.0), tracker).ok
    tracker.update(20 * MS, 0.002, 1.0)
    drifted = st.hold_result(st.HoldPose('h', 2.0), tracker)
    assert not drifted.ok and drifted.result == 'DRIFTED: largest error 2.000 mm in 2 s'


def test_push_verdict_measures_the_motion_along_the_force():
    poses = [(0, 1.0, 0.0), (1 * S, 1.0, 0.02), (2 * S, 1.0, 0.05)]
    assert st.pose_at(poses, 1500 * MS) == (1.0, 0.02)
    assert st.pose_at(poses, -1) == (1.0, 0.0)
    assert st.speed_at(poses, 2 * S) == pytest.approx(0.03)
    assert st.speed_at(poses[:1], 2 * S) == 0.0
    step = st.PushWrench('p', phases=((0.0, 4.0, 1.0),))
    moved = st.push_result(step, (1.0, 0.0), (1.0, 0.05), 0.03, 0, 2 * S)
    assert moved.ok and moved.result.startswith('pushed: moved 50.0 mm along F = (0, 4) N')
    sideways = st.push_result(step, (1.0, 0.0), (1.05, 0.0), 0.0, 0, 2 * S)
    assert not sideways.ok and sideways.result.startswith('NOT MOVED along the force')


def test_trajectory_verdict_checks_each_point_at_its_due_time():
    step = st.FollowTrajectory('t', points=((0.5, (1.0, 2.0), (0, 0)), (1.0, (1.5, 2.5), (0, 0))))
    t = np.array([0, 500 * MS, 1 * S, 1500 * MS])
    q = np.array([[0.0, 0.0], [1.001, 2.0], [1.5, 2.5], [1.5, 2.50005]])
    good = st.follow_result(step, t, q, 0, 2 * S)
    assert good.ok, good.result
    assert 'at a point 1.0000 mrad' in good.result
    late = st.follow_result(step, t + 1, q, 0, 2 * S)  # no joint state at the due times
    assert not late.ok and 'inf' in late.result


def test_excitation_verdict_wants_half_the_series_range():
    step = st.FourierJoints('ex', offsets=(0.0, 0.0), frequencies=(1.0,),
                            amplitudes=((0.5,), (0.2,)), phases=((0.0,), (0.0,)),
                            duration=1.0, rate=4.0)  # targets 0, 1/4, ...: range 1.0, 0.4 rad
    t = np.array([0, 1 * S, 2 * S])
    q = np.array([[0.0, 0.0], [0.6, 0.3], [5.0, 5.0]])  # the last is outside the step
    effort = np.array([[1.0, -2.0], [0.5, 3.0], [99.0, 99.0]])
    ok = st.excite_result(step, t, q, effort, 0, 1 * S)
    assert ok.ok and 'joint ranges 0.60, 0.30 rad (targets 1.00, 0.40)' in ok.result
    assert 'peak effort 1.0, 3.0 N m' in ok.result
    small = st.excite_result(step, t, q * 0.5, effort, 0, 1 * S)
    assert not small.ok and small.result.startswith('NOT MOVED')


def test_refusal_reason_and_joint_arrays():
    text = 'IK target (9.0000, 0.0000) not solved (unreachable): 9.0 m is beyond 1.8 m'
    assert st.refusal_reason(text) == 'unreachable: 9.0 m is beyond 1.8 m'
    assert st.refusal_reason('something else') == 'something else'
    t, q, qd, effort = st.joint_arrays([(5, (1.0, 2.0), (0.1, 0.2), (3.0, math.nan))])
    assert t.dtype == np.int64 and t.tolist() == [5]
    assert q.shape == qd.shape == effort.shape == (1, 2)
    assert st.joint_arrays([])[1].shape == (0, 2)
