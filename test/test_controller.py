"""TorqueController (arm2r.controller) without DDS or rclpy: modes, targets, stamps, the hold.

Expected torques are written out by hand here (the notes' absolute-angle statics and the
gravity torque dV/dq), not computed with arm2r.control or arm2r.dynamics.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from helpers import assert_close, fk_by_hand

from arm2r.controller import (
    MAX_JOINTS,
    MAX_PENDING,
    ControllerConfig,
    RecordingLog,
    TorqueController,
    frame_reason,
    match_joint_names,
    sizes_reason,
    trajectory_sizes_reason,
)
from arm2r.model import ArmParams

S = 1_000_000_000
MS = 1_000_000
ARM = ArmParams()  # the default arm model: l1 = 1, l2 = 0.8, m1 = 1, m2 = 0.8, uniform rods
KP, KD = (100.0, 50.0), (25.0, 6.0)  # the default gains
REST = (0.0, 0.0)


# --------------------------------------------------------------------------- hand formulas

def statics(q, force, p: ArmParams = ARM) -> np.ndarray:
    """J(q)^T F from the notes: T1 = -l1 Fx sin th1 + l1 Fy cos th1 (absolute angles)."""
    th1, th2 = q[0], q[0] + q[1]
    fx, fy = force
    t1 = -p.l1 * fx * math.sin(th1) + p.l1 * fy * math.cos(th1)
    t2 = -p.l2 * fx * math.sin(th2) + p.l2 * fy * math.cos(th2)
    return np.array([t1 + t2, t2])


def gravity(q, p: ArmParams = ARM) -> np.ndarray:
    """g = dV/dq of V = -m1 gvec . p_c1 - m2 gvec . p_c2."""
    gx, gy = p.gravity
    th1, th2 = q[0], q[0] + q[1]
    a = -gx * math.sin(th1) + gy * math.cos(th1)
    b = -gx * math.sin(th2) + gy * math.cos(th2)
    return np.array([-p.m1 * p.r1 * a - p.m2 * (p.l1 * a + p.r2 * b), -p.m2 * p.r2 * b])


def hold_torque(q, qd, q_hold, kp=KP, kd=KD) -> np.ndarray:
    """The pose hold: Kp (q_hold - q) - Kd qd + g(q)."""
    return np.array([kp[i] * (q_hold[i] - q[i]) - kd[i] * qd[i] for i in (0, 1)]) + gravity(q)


def controller(**values) -> TorqueController:
    return TorqueController(ControllerConfig.from_values(values))


def levels(c: TorqueController, level: str) -> list[str]:
    assert isinstance(c.log, RecordingLog)
    return [text for lv, text in c.log.records if lv == level]


# --------------------------------------------------------------------------- the hold

def test_holds_the_first_position_exactly():
    c = controller()
    first = (0.3, 0.9)
    assert_close(c.on_joint_state(5 * S, first, (0.2, -0.1)), hold_torque(first, (0.2, -0.1),
                                                                           first), atol=1e-12)
    assert c.hold_position == first and c.active == 'hold'
    for k, (q, qd) in enumerate([((0.35, 0.8), (0.1, -0.3)), ((0.2, 1.0), (-0.4, 0.5))]):
        tau = c.on_joint_state(5 * S + (k + 1) * 10 * MS, q, qd)
        assert type(tau) is tuple and len(tau) == 2
        assert_close(tau, hold_torque(q, qd, first), atol=1e-12)


def test_mode_switch_holds_the_pose_measured_at_the_switch():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.set_mode('wrench') is None and c.mode == 'wrench' and c.config.mode == 'wrench'
    q1 = (0.31, 0.88)
    assert_close(c.on_joint_state(10 * MS, q1, REST), gravity(q1), atol=1e-12)
    q2, qd2 = (0.33, 0.86), (0.2, 0.1)
    assert_close(c.on_joint_state(20 * MS, q2, qd2), hold_torque(q2, qd2, q1), atol=1e-12)
    # A switch by configuration does the same.
    assert c.configure(ControllerConfig.from_values({'mode': 'cartesian'})) is None
    assert c.mode == 'cartesian'
    assert_close(c.on_joint_state(30 * MS, q2, qd2), gravity(q2) - np.multiply(KD, qd2),
                 atol=1e-12)
    q3 = (0.4, 0.8)
    assert_close(c.on_joint_state(40 * MS, q3, REST), hold_torque(q3, REST, q2), atol=1e-12)
    assert any('mode wrench -> cartesian' in t for t in levels(c, 'info'))


def test_unknown_mode_and_joint_names_change_are_refused():
    c = controller()
    assert 'not one of' in c.set_mode('position')
    assert c.mode == 'joint'
    reason = c.configure(ControllerConfig.from_values({'joint_names': ['a', 'b']}))
    assert 'read-only' in reason and c.config.joint_names == ('joint1', 'joint2')


def test_gain_change_applies_from_the_next_joint_state():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.configure(ControllerConfig.from_values({'kp': [10.0, 5.0], 'kd': [1.0, 2.0]})) \
        is None
    q, qd = (0.4, 0.9), (0.5, -0.5)
    assert_close(c.on_joint_state(10 * MS, q, qd),
                 hold_torque(q, qd, (0.3, 0.9), (10.0, 5.0), (1.0, 2.0)), atol=1e-12)


# --------------------------------------------------------------------------- joint targets

def test_joint_target_path_starts_at_its_effective_time():
    c = controller(max_joint_velocity=1.0)
    q = (0.3, 0.9)
    c.on_joint_state(2 * S, q, REST)
    assert c.offer_joint_target(3 * S, (1.3, 0.4)) is None  # 1 s after the first state
    assert c.pending_targets == 1
    c.on_joint_state(3 * S - 1, q, REST)
    assert c.reference_path.qf.tolist() == list(q)  # not yet
    # At its first instant the move is at rest at q: zero error, the torque is g(q).
    assert_close(c.on_joint_state(3 * S, q, REST), gravity(q), atol=1e-12)
    path = c.reference_path
    assert path.qf.tolist() == [1.3, 0.4] and c.pending_targets == 0
    assert path.t0 == 1.0  # its stamp, in seconds since the first joint state
    assert path.duration == 15.0 / 8.0 * 1.0  # rest-to-rest: 15/8 max |h| / v_max
    assert c.active.startswith('joint target [1.3, 0.4] rad')
    # Stamp 0: effective at the next joint state, whose stamp starts the path.
    assert c.offer_joint_target(0, (0.0, 0.0)) is None
    c.on_joint_state(3 * S + 20 * MS, q, REST)
    assert c.reference_path.t0 == pytest.approx(1.02, abs=1e-12)
    assert c.reference_path.qf.tolist() == [0.0, 0.0]


def test_late_joint_target_gives_the_same_commands_as_one_on_time():
    goal, q = (1.0, 0.2), (0.3, 0.9)
    runs = []
    for late in (False, True):
        c = controller()
        c.on_joint_state(990 * MS, q, REST)
        if not late:
            c.offer_joint_target(1 * S, goal)
        c.on_joint_state(1 * S, q, REST)
        if late:
            c.offer_joint_target(1 * S, goal)
        runs.append([c.on_joint_state(1 * S + k * 10 * MS, q, REST) for k in range(1, 30)])
    assert runs[0] == runs[1]
    assert not np.allclose(runs[0][-1], gravity(q), atol=1e-3)  # the move is under way


def test_far_joint_target_moves_smoothly_without_a_torque_spike():
    """Closed loop with a plant in the test (the core's RK4 step), 100 Hz control."""
    from arm2r.dynamics import step

    c = controller(max_joint_velocity=1.0)
    q, qd = np.array([0.3, 0.9]), np.zeros(2)
    goal = (2.8, -1.6)  # 2.5 rad away on both joints: a naive PD step would ask 250 N m
    taus = [c.on_joint_state(0, tuple(q), tuple(qd))]
    assert c.offer_joint_target(0, goal) is None
    t_ns = 0
    for _ in range(600):  # 6 s: the move takes 15/8 * 2.5 / 1 = 4.69 s
        for _ in range(10):
            q, qd = step(ARM, q, qd, taus[-1], 0.001)
        t_ns += 10 * MS
        taus.append(c.on_joint_state(t_ns, (float(q[0]), float(q[1])),
                                     (float(qd[0]), float(qd[1]))))
    taus = np.array(taus)
    assert_close(q, goal, atol=2e-3)
    # Bound: weight (|g_i| <= (m1 r1 + m2 (l1 + r2)) |gvec| for joint 1, m2 r2 |gvec| for 2)
    # plus inertia times the path's peak acceleration 10/sqrt(3) h/T^2 (M11 <= 2.0 kg m^2,
    # row sums <= 2.6, 0.7), plus 1 N m for tracking error. Far below max_effort (50, 25).
    h, duration = 2.5, 15.0 / 8.0 * 2.5
    peak_acc = 10.0 / math.sqrt(3.0) * h / duration ** 2
    bound = np.array([(0.5 + 0.8 * 1.4) * 9.81 + 2.6 * peak_acc + 1.0,
                      0.8 * 0.4 * 9.81 + 0.7 * peak_acc + 1.0])
    assert np.all(np.max(np.abs(taus), axis=0) <= bound), (np.max(np.abs(taus), axis=0), bound)
    assert np.max(np.abs(np.diff(taus, axis=0))) < 0.5


def test_joint_target_outside_the_limits_or_not_finite_is_rejected():
    c = controller(q2_max=2.0)
    c.on_joint_state(S, (0.3, 0.9), REST)
    assert c.offer_joint_target(0, (0.1, 2.5)) == (
        'joint2 target 2.5 rad is outside the joint limits [-3.141592653589793, 2.0] rad')
    assert c.offer_joint_target(0, (math.nan, 0.0)) == 'non-finite position [nan, 0.0]'
    assert c.pending_targets == 0


# --------------------------------------------------------------------------- the schedule

def test_out_of_order_target_older_than_the_one_in_force_is_superseded():
    c = controller(mode='wrench')
    q = (0.3, 0.9)
    c.on_joint_state(10 * S, q, REST)
    c.offer_wrench(0, (1.0, 0.0))  # in force from 10.01 s
    expected = statics(q, (1.0, 0.0)) + gravity(q)
    assert_close(c.on_joint_state(10 * S + 10 * MS, q, REST), expected, atol=1e-12)
    # Stamped 9.8 s: not stale (0.21 s old), but older than the wrench in force.
    assert c.offer_wrench(9_800 * MS, (0.0, 9.0)) is None
    assert_close(c.on_joint_state(10 * S + 20 * MS, q, REST), expected, atol=1e-12)
    assert c.superseded_targets == 1 and c.pending_targets == 0
    # After a mode switch the hold is in force from the switch: older targets are superseded.
    c.set_mode('cartesian')
    c.on_joint_state(10 * S + 30 * MS, q, REST)
    assert c.offer_pose_target(10 * S + 25 * MS, (1.0, 1.0)) is None
    assert_close(c.on_joint_state(10 * S + 40 * MS, q, REST), gravity(q), atol=1e-12)
    assert c.superseded_targets == 2


def test_target_for_an_inactive_mode_is_discarded_when_it_takes_effect():
    c = controller()  # joint mode
    q = (0.3, 0.9)
    c.on_joint_state(0, q, REST)
    assert c.offer_wrench(0, (5.0, 5.0)) is None and c.pending_targets == 1
    assert_close(c.on_joint_state(10 * MS, q, REST), gravity(q), atol=1e-12)
    assert c.pending_targets == 0
    assert any('took effect in joint mode: ignored' in t for t in levels(c, 'debug'))
    # It is gone: switching to wrench mode later holds, it does not apply the old wrench.
    c.set_mode('wrench')
    c.on_joint_state(20 * MS, q, REST)
    assert_close(c.on_joint_state(30 * MS, q, REST), gravity(q), atol=1e-12)


def test_stamp_zero_is_the_next_joint_state_and_a_future_stamp_waits_for_it():
    c = controller(mode='wrench', target_timeout=2.0)
    q = (0.3, 0.9)
    c.on_joint_state(S, q, REST)
    assert c.offer_wrench(2 * S, (4.0, 0.0)) is None
    assert c.offer_wrench(0, (0.0, 1.0)) is None
    assert_close(c.on_joint_state(S + 10 * MS, q, REST), statics(q, (0.0, 1.0)) + gravity(q),
                 atol=1e-12)
    assert_close(c.on_joint_state(2 * S - 1, q, REST), statics(q, (0.0, 1.0)) + gravity(q),
                 atol=1e-12)
    assert_close(c.on_joint_state(2 * S, q, REST), statics(q, (4.0, 0.0)) + gravity(q),
                 atol=1e-12)


def test_the_target_queues_are_scanned_only_while_something_was_offered(monkeypatch):
    from arm2r.schedule import TargetSchedule

    looks = [0]
    size = TargetSchedule.__len__

    def counted(self: TargetSchedule) -> int:
        looks[0] += 1
        return size(self)
    monkeypatch.setattr(TargetSchedule, '__len__', counted)

    def state(t_ns: int) -> tuple[tuple[float, float] | str | None, int]:
        """The command and how many times a queue was looked at for it."""
        looks[0] = 0
        return c.on_joint_state(t_ns, q, REST), looks[0]

    c = controller(mode='wrench', target_timeout=2.0)
    q = (0.3, 0.9)
    assert [state(S + k * MS)[1] for k in range(3)] == [0, 0, 0], 'nothing offered'
    assert c.offer_wrench(S + 10 * MS, (4.0, 0.0)) is None
    assert state(S + 5 * MS)[1] > 0  # not yet due: still queued, looked at again
    tau, seen = state(S + 10 * MS)
    assert seen > 0
    assert_close(tau, statics(q, (4.0, 0.0)) + gravity(q), atol=1e-12)
    assert state(S + 11 * MS)[1] == 0, 'the queues were seen empty'
    # A refused offer (too far ahead) leaves them empty: at most one more look.
    assert c.offer_wrench(100 * S, (1.0, 0.0)) is not None
    state(S + 12 * MS)
    assert state(S + 13 * MS)[1] == 0
    assert c.offer_wrench(0, (0.0, 1.0)) is None  # and the next offer is taken
    assert_close(state(S + 14 * MS)[0], statics(q, (0.0, 1.0)) + gravity(q), atol=1e-12)
    assert state(S + 15 * MS)[1] == 0


def test_stale_and_far_future_stamps_are_rejected_with_the_reason():
    c = controller(mode='wrench', target_timeout=0.5, max_target_lead=10.0)
    c.on_joint_state(20 * S, (0.3, 0.9), REST)
    assert c.offer_wrench(19 * S, (1.0, 0.0)) == (
        'stale stamp 19 s: 1 s older than now (20 s), more than target_timeout 0.5 s')
    assert c.offer_pose_target(31 * S, (1.0, 0.0)) == (
        'future stamp 31 s: 11 s ahead of now (20 s), more than max_target_lead 10 s')
    assert c.offer_joint_target(19_500 * MS, (0.0, 0.0)) is None  # exactly target_timeout old
    assert c.offer_wrench(-1, (1.0, 0.0)) == 'negative stamp -1 ns'
    assert c.pending_targets == 1


def test_targets_before_the_first_joint_state_are_checked_at_it():
    rejected = []
    c = TorqueController(ControllerConfig.from_values({'mode': 'wrench'}),
                         reject=lambda mode, reason: rejected.append((mode, reason)))
    assert c.offer_wrench(800 * MS, (0.0, 3.0)) is None
    assert c.offer_wrench(200 * MS, (5.0, 0.0)) is None  # no *now* yet: accepted for now
    q = (0.3, 0.9)
    # At 1 s the 0.2 s stamp is 0.8 s old (> target_timeout 0.5 s): rejected then; the 0.8 s
    # one applies from the first joint state on.
    assert_close(c.on_joint_state(S, q, REST), statics(q, (0.0, 3.0)) + gravity(q), atol=1e-12)
    assert len(rejected) == 1 and rejected[0][0] == 'wrench'
    assert rejected[0][1].startswith('stale stamp 0.2 s')
    # Without a callback the late rejections are kept on the controller.
    c = controller()
    c.offer_joint_target(100 * MS, (0.0, 0.0))
    c.on_joint_state(S, q, REST)
    assert [m for m, _ in c.rejections] == ['joint']


def test_pending_queue_is_bounded():
    c = controller(max_target_lead=3600.0)
    c.on_joint_state(S, (0.3, 0.9), REST)
    for k in range(MAX_PENDING):
        assert c.offer_joint_target((100 + k) * S, (0.5, 0.5)) is None
    assert 'queue full' in c.offer_joint_target(2000 * S, (0.5, 0.5))
    assert c.offer_wrench(0, (1.0, 0.0)) is None  # one queue per mode
    assert c.pending_targets == MAX_PENDING + 1


def test_default_max_target_lead_is_ten_seconds():
    c = controller()
    c.on_joint_state(S, (0.3, 0.9), REST)
    assert c.offer_joint_target(11 * S, (0.5, 0.5)) is None
    assert c.offer_joint_target(11 * S + 1, (0.5, 0.5)).startswith('future stamp')


def test_far_future_targets_are_evicted_by_present_ones():
    rejected = []
    c = TorqueController(ControllerConfig.from_values({'max_target_lead': 3600.0}),
                         reject=lambda mode, reason: rejected.append((mode, reason)))
    q = (0.3, 0.9)
    c.on_joint_state(S, q, REST)
    for k in range(MAX_PENDING):
        assert c.offer_joint_target((2000 + k) * S, (0.5, 0.5)) is None
    assert c.offer_joint_target(0, (1.3, 0.9)) is None  # present: evicts the 2999 s one
    c.on_joint_state(S + 10 * MS, q, REST)
    assert c.reference_path.qf.tolist() == [1.3, 0.9]
    assert c.evicted_targets == 1 and c.pending_targets == MAX_PENDING - 1
    assert rejected == [('joint', rejected[0][1])] and 'stamp 2999 s' in rejected[0][1]
    assert rejected[0][1].startswith('evicted from the full pending queue')
    # The queue is full again: the next present target evicts too, logged once per episode.
    assert c.offer_joint_target(1_500 * MS, (0.5, 0.5)) is None
    assert c.offer_joint_target(0, (1.0, 0.9)) is None
    c.on_joint_state(S + 20 * MS, q, REST)
    assert c.evicted_targets == 2 and len(rejected) == 2 and 'stamp 2998 s' in rejected[1][1]
    assert sum('evict' in t for t in levels(c, 'warning')) == 1


# --------------------------------------------------------------------------- one simulator

def test_a_state_far_ahead_is_another_sources_when_there_are_two():
    """A stray publisher with wall-clock stamps (a node not on sim time) next to a simulation:
    its stamps are ~1.8e9 s, far ahead of sim time. Followed, it took the controller over (the
    live arm fell 0.5-1 m: every live state then looked old). Not more than MAX_FOLLOWED_STEP_NS
    ahead is the followed simulator's next state."""
    from arm2r.controller import MAX_FOLLOWED_STEP_NS

    assert MAX_FOLLOWED_STEP_NS == 10 * S
    c = controller(mode='wrench')
    q_live = (0.3, 0.9)
    c.on_joint_state(5 * S, q_live, REST)
    wall = 1_797_536_000 * S
    reason = c.on_joint_state(wall, (2.0, -1.0), REST, single_source=False)
    assert reason == ('joint state from another source: stamp 1797536000 s is more than 10 s '
                      'after 5 s, the last accepted (joint_states has more than one publisher)')
    assert c.now_ns == 5 * S and c.hold_position == q_live and c.foreign_states == 1
    q = (0.31, 0.88)  # the live simulator's next state is followed
    assert_close(c.on_joint_state(5 * S + 10 * MS, q, REST, single_source=False),
                 hold_torque(q, REST, q_live), atol=1e-12)
    assert c.on_joint_state(15 * S + 10 * MS, q, REST, single_source=False) is not None
    # With one publisher a jump ahead is just time passing (a paused simulator's next state).
    assert not isinstance(c.on_joint_state(wall, q, REST), str)


def test_state_not_after_the_last_one_is_another_sources_when_there_are_two():
    c = controller(mode='wrench')
    q_live = (0.3, 0.9)
    c.on_joint_state(5 * S, q_live, REST)
    assert c.offer_wrench(6 * S, (1.0, 0.0)) is None
    for stamp in (1 * S, 5 * S):  # a replay of old stamps, a second simulator in step
        reason = c.on_joint_state(stamp, (-1.0, 0.2), (3.0, 1.0), single_source=False)
        assert reason == (f'joint state from another source: stamp {stamp // S} s is not after '
                          '5 s, the last accepted (joint_states has more than one publisher)')
    # Nothing changed: no restart, the same hold, the pending target, the time.
    assert c.foreign_states == 2 and c.time_jumps_back == 0 and c.states_processed == 1
    assert c.hold_position == q_live and c.pending_targets == 1 and c.now_ns == 5 * S
    q = (0.31, 0.88)
    assert_close(c.on_joint_state(5 * S + 10 * MS, q, REST, single_source=False),
                 hold_torque(q, REST, q_live), atol=1e-12)
    assert_close(c.on_joint_state(6 * S, q, REST, single_source=False),
                 statics(q, (1.0, 0.0)) + gravity(q), atol=1e-12)


def test_the_source_count_is_asked_only_for_a_state_that_does_not_follow():
    c = controller()
    asked: list[int] = []
    publishers = [2]

    def single_source() -> bool:
        asked.append(publishers[0])
        return publishers[0] <= 1

    c.on_joint_state(5 * S, (0.3, 0.9), REST, single_source)
    for k in range(1, 4):  # each follows the last: the count is not needed
        assert not isinstance(c.on_joint_state(5 * S + k * MS, (0.3, 0.9), REST,
                                               single_source), str)
    assert asked == []
    reason = c.on_joint_state(1 * S, (-1.0, 0.2), REST, single_source)
    assert asked == [2] and reason.startswith('joint state from another source')
    assert c.foreign_states == 1 and c.now_ns == 5 * S + 3 * MS
    publishers[0] = 1  # one publisher again: time going back is a restart
    q = (-1.0, 0.2)
    assert_close(c.on_joint_state(1 * S, q, REST, single_source), gravity(q), atol=1e-12)
    assert asked == [2, 1] and c.time_jumps_back == 1 and c.foreign_states == 1


def test_time_going_back_with_one_publisher_is_still_a_restart():
    c = controller()
    c.on_joint_state(5 * S, (0.3, 0.9), REST)
    q = (-1.0, 0.2)
    assert_close(c.on_joint_state(1 * S, q, REST, single_source=True), gravity(q), atol=1e-12)
    assert c.time_jumps_back == 1 and c.hold_position == q and c.foreign_states == 0


def test_once_the_followed_source_is_quiet_time_going_back_is_a_restart():
    """A killed simulator stays a matched publisher until its DDS lease ends: the restarted
    one's states, stamped from zero, must be followed once the old one has gone quiet."""
    c = controller()
    c.on_joint_state(5 * S, (0.3, 0.9), REST)
    assert isinstance(c.on_joint_state(4 * S, (0.3, 0.9), REST, single_source=False), str)
    assert not c.check_stale(0.4)  # within state_timeout 0.5 s: still followed
    assert isinstance(c.on_joint_state(4 * S, (0.3, 0.9), REST, single_source=False), str)
    assert c.check_stale(0.6)
    q = (-1.0, 0.2)
    assert_close(c.on_joint_state(10 * MS, q, REST, single_source=False), gravity(q),
                 atol=1e-12)
    assert c.time_jumps_back == 1 and c.hold_position == q and not c.stale
    assert c.foreign_states == 2


def test_a_replay_next_to_a_quiet_simulator_is_still_another_source():
    """Quiet is not alone: a starved simulator next to a bag replay (two nodes publishing) is
    not restarted by the replay's earlier stamps; its own next state is followed again."""
    c = controller()
    q_live = (0.3, 0.9)
    c.on_joint_state(5 * S, q_live, REST)
    assert c.check_stale(0.6)
    asked = []

    def one_simulator() -> bool:
        asked.append(True)
        return False  # the live simulator and the bag player

    reason = c.on_joint_state(1 * S, (-1.0, 0.2), REST, single_source=False,
                              one_simulator=one_simulator)
    assert isinstance(reason, str) and reason.startswith('joint state from another source')
    assert asked and c.foreign_states == 1 and c.time_jumps_back == 0 and c.stale
    assert c.now_ns == 5 * S
    assert_close(c.on_joint_state(5 * S + 10 * MS, q_live, REST, single_source=False,
                                  one_simulator=one_simulator), gravity(q_live), atol=1e-12)
    assert not c.stale and c.time_jumps_back == 0 and len(asked) == 1


# --------------------------------------------------------------------------- message checks

def test_a_huge_or_duplicated_name_list_is_refused_in_short():
    names = [f'j{k}' for k in range(29_999)] + ['j29998']
    reason = sizes_reason(names, [0.0] * 30_000, [])
    assert reason == f'30000 names, 30000 positions, 0 velocities: at most {MAX_JOINTS} each'
    assert 'velocities' in sizes_reason(['joint1', 'joint2'], [0.0] * 2, [0.0] * 65)
    assert sizes_reason(['joint1', 'joint2'], [0.0] * 64, [0.0] * 64) is None
    long_name = 'n' * 1_000_000
    assert sizes_reason(['joint1', long_name], [0.0] * 2, [0.0] * 2) == (
        'a joint name of 1000000 characters (at most 256)')
    # Within the bounds the duplicate check is one pass with a set; the reason stays short.
    at_the_end = [f'j{k}' for k in range(63)] + ['j5']
    reason = match_joint_names(at_the_end, ('joint1', 'joint2'))
    assert reason.startswith("duplicate joint name 'j5' in ['j0', 'j1', 'j2', 'j3', ...")
    assert '(64 names)' in reason and len(reason) < 200
    big = ['x' * 256, 'y' * 256]
    reason = match_joint_names(big, ('joint1', 'joint2'))
    assert 'do not match' in reason and len(reason) < 200
    assert match_joint_names(['joint2', 'joint1'], ('joint1', 'joint2')) == (1, 0)
    assert 'do not match' in match_joint_names(['joint1'], ('joint1', 'joint2'))


def test_a_huge_frame_id_is_refused_by_its_length():
    assert frame_reason('') is None and frame_reason('base_link') is None
    assert frame_reason('f' * 10_000_000) == (
        'frame_id of 10000000 characters is not base_link (or empty)')
    reason = frame_reason('m' * 256)
    assert reason.startswith("frame_id 'mmmm") and '(256 chars)' in reason and len(reason) < 120


def test_time_going_back_drops_pending_targets_and_holds():
    c = controller(mode='wrench')
    c.on_joint_state(5 * S, (0.3, 0.9), REST)
    c.offer_wrench(6 * S, (1.0, 0.0))
    c.offer_wrench(0, (2.0, 0.0))
    q, qd = (0.2, 0.8), (0.1, 0.2)
    assert_close(c.on_joint_state(1 * S, q, qd), gravity(q) - np.multiply(KD, qd), atol=1e-12)
    assert c.pending_targets == 0 and c.time_jumps_back == 1 and c.hold_position == q
    assert c.now_ns == 1 * S
    assert any('went back from 5 s to 1 s' in t and 'dropped 2 pending' in t
               for t in levels(c, 'warning'))
    # Targets stamped after the restart work as on a fresh controller.
    c.offer_wrench(1_100 * MS, (0.0, 2.0))
    assert_close(c.on_joint_state(1_100 * MS, q, REST), statics(q, (0.0, 2.0)) + gravity(q),
                 atol=1e-12)


# --------------------------------------------------------------------------- wrench, cartesian

def test_wrench_law_with_and_without_gravity_compensation():
    c = controller(mode='wrench')
    c.on_joint_state(0, (0.0, 0.0), REST)
    c.offer_wrench(0, (3.0, -7.5))
    for k, q in enumerate([(0.3, 0.9), (-1.2, 2.0), (2.5, -0.4), (0.0, 0.0)]):
        tau = c.on_joint_state((k + 1) * 10 * MS, q, (0.4, -0.2))
        assert_close(tau, statics(q, (3.0, -7.5)) + gravity(q), atol=1e-12)
    c.configure(ControllerConfig.from_values({'mode': 'wrench', 'gravity_compensation': False}))
    assert_close(c.on_joint_state(60 * MS, (0.7, 0.1), REST), statics((0.7, 0.1), (3.0, -7.5)),
                 atol=1e-12)
    assert c.offer_wrench(0, (math.inf, 0.0)) == 'non-finite force (inf, 0.0)'


def test_wrench_timeout_falls_back_to_the_hold_once_and_a_new_wrench_resumes():
    c = controller(mode='wrench', target_timeout=0.1)
    q = (0.3, 0.9)
    c.on_joint_state(S, q, REST)
    c.offer_wrench(0, (0.0, 10.0))
    wrench = statics(q, (0.0, 10.0)) + gravity(q)
    assert_close(c.on_joint_state(S + 10 * MS, q, REST), wrench, atol=1e-12)
    # 0.1 s after the wrench took effect it still applies; beyond that the pose is held.
    assert_close(c.on_joint_state(S + 110 * MS, q, REST), wrench, atol=1e-12)
    q_late = (0.32, 0.9)
    assert_close(c.on_joint_state(S + 120 * MS, q_late, REST), gravity(q_late), atol=1e-12)
    assert c.wrench_timeouts == 1 and c.active == 'hold' and c.hold_position == q_late
    q_now = (0.33, 0.91)
    assert_close(c.on_joint_state(S + 130 * MS, q_now, REST), hold_torque(q_now, REST, q_late),
                 atol=1e-12)
    assert c.wrench_timeouts == 1  # logged once per episode
    assert len([t for t in levels(c, 'warning') if t.startswith('no wrench for')]) == 1
    c.offer_wrench(0, (2.0, 0.0))
    assert_close(c.on_joint_state(S + 140 * MS, q, REST), statics(q, (2.0, 0.0)) + gravity(q),
                 atol=1e-12)


def test_cartesian_mode_is_a_spring_at_the_end_effector():
    c = controller(mode='cartesian')
    q = (0.7, -1.1)
    c.on_joint_state(0, q, REST)
    x = fk_by_hand(ARM.l1, ARM.l2, q)
    assert c.offer_pose_target(0, x) is None
    assert_close(c.on_joint_state(10 * MS, q, REST), gravity(q), atol=1e-12)
    c.offer_pose_target(0, (x[0] + 0.1, x[1]))  # K = 200 N/m: 20 N along +x
    assert_close(c.on_joint_state(20 * MS, q, REST), statics(q, (20.0, 0.0)) + gravity(q),
                 atol=1e-9)
    assert c.active == f'pose {[x[0] + 0.1, x[1]]!r} m'
    assert c.offer_pose_target(0, (0.0, math.nan)) == 'non-finite position (0.0, nan)'


# --------------------------------------------------------------------------- output

def test_commands_are_clamped_and_a_non_finite_one_is_none():
    c = controller(max_effort=[5.0, 2.0])
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.on_joint_state(10 * MS, (-0.7, 0.9), REST) == (5.0, 2.0)  # 100 N m asked
    assert c.on_joint_state(20 * MS, (1.3, 1.9), REST) == (-5.0, -2.0)
    # Finite but absurd: kp (0.3 - 1e308) = -inf and kd (0 + 1e308) = +inf sum to NaN.
    assert c.on_joint_state(30 * MS, (1e308, 0.9), (-1e308, 0.0)) is None
    assert c.internal_errors == 1 and c.states_processed == 4
    assert any(t.startswith('non-finite command') for t in levels(c, 'error'))
    assert_close(c.on_joint_state(40 * MS, (0.3, 0.9), REST), np.minimum(gravity((0.3, 0.9)),
                                                                        (5.0, 2.0)), atol=1e-12)


def test_stale_hook_says_it_once_and_the_next_joint_state_resumes():
    c = controller(state_timeout=0.5)
    assert not c.check_stale(0.5) and not c.stale  # not beyond the timeout
    assert c.check_stale(0.6) and c.stale
    assert c.check_stale(5.0)
    warnings = levels(c, 'warning')
    assert len(warnings) == 1 and warnings[0].startswith('no joint state received yet')
    assert 'not commanding until joint states resume' in warnings[0]
    q = (0.3, 0.9)
    assert_close(c.on_joint_state(2 * S, q, REST), gravity(q), atol=1e-12)
    assert not c.stale and 'joint states resumed at t = 2 s' in levels(c, 'info')
    assert c.check_stale(0.75)
    assert levels(c, 'warning')[-1].startswith('no joint state for 0.75 s')


def test_config_rejects_bad_combinations_by_name():
    with pytest.raises(ValueError, match="'kd'"):
        ControllerConfig.from_values({'kd': [1.0, -2.0]})
    with pytest.raises(ValueError, match="'max_effort'"):
        ControllerConfig.from_values({'max_effort': [10.0, 10.0], 'tau2_max': 5.0})
    with pytest.raises(ValueError, match='not one of'):
        ControllerConfig.from_values({'mode': 'position'})
    assert ControllerConfig.from_values({'mode': 'cartesian'}).mode == 'cartesian'


# --------------------------------------------------------------------------- trajectories

#: A 5-point trajectory over 4 s from (0.3, 0.9) rad with velocities (cubic): time_from_start
#: (ns), positions, velocities (rad/s), accelerations (none), in the arm's joint order.
TRAJ_POINTS = [(800 * MS * (k + 1), (0.3 + 0.25 * math.sin(k + 1), 0.9 - 0.2 * (k + 1)),
                (0.0, 0.0) if k == 4 else (0.06 * math.cos(k + 1), -0.2), ())
               for k in range(5)]
NAMES = ['joint1', 'joint2']


def swapped(points):
    """The same points with the joints listed as joint2, joint1."""
    return [(t, p[::-1], v[::-1], a[::-1]) for t, p, v, a in points]


def fly(c: TorqueController, q, until_ns: int, t_ns: int = 0, qd=REST, physics_ms: int = 1):
    """Close the loop with the RK4 plant (arm2r.dynamics.step_scalar), 10 ms per joint state;
    yields (t_ns, q) of each state before it is answered."""
    from arm2r.dynamics import step_scalar

    tau = c.on_joint_state(t_ns, q, qd)
    while t_ns < until_ns:
        for _ in range(10 // physics_ms):
            q1, q2, v1, v2 = step_scalar(c.config.arm, q[0], q[1], qd[0], qd[1], tau[0],
                                         tau[1], physics_ms * 1e-3)
            q, qd = (q1, q2), (v1, v2)
        t_ns += 10 * MS
        yield t_ns, q, qd
        tau = c.on_joint_state(t_ns, q, qd)


def test_trajectory_is_tracked_through_its_points_and_ends_on_the_last():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, ['joint2', 'joint1'], swapped(TRAJ_POINTS)) is None
    assert c.trajectory_state == 'running'
    states = {t: (q, qd) for t, q, qd in fly(c, (0.3, 0.9), 6 * S)}
    for t, pos, _, _ in TRAJ_POINTS:  # at each due time the arm is at the point (2 mrad)
        assert_close(states[t][0], pos, atol=2e-3)
    assert_close(states[4 * S][0], TRAJ_POINTS[-1][1], atol=1e-4)
    assert_close(states[6 * S][0], TRAJ_POINTS[-1][1], atol=1e-6)
    assert c.trajectory_state == 'reached'
    assert c.trajectory_aborts == 0


def test_computed_torque_law_by_hand():
    # No gravity, no friction, q2 = pi/2, at rest: tau = M(q) u, u = Kp e + Kd edot + qdd_ref.
    c = controller(gravity=[0.0, 0.0], trajectory_kp=[400.0, 100.0], trajectory_kd=[40.0, 10.0])
    q = (0.0, math.pi / 2)
    c.on_joint_state(0, q, REST)
    # Linear from the start state to (0.1, pi/2) at 1 s: at 0.5 s q_ref = (0.05, pi/2),
    # qd_ref = (0.1, 0), qdd_ref = 0: u = (400 * 0.05 + 40 * 0.1, 0) = (24, 0).
    assert c.offer_trajectory(0, NAMES, [(S, (0.1, math.pi / 2), (), ())]) is None
    tau = c.on_joint_state(500 * MS, q, REST)
    # M11 = I1 + I2 + m1 r1^2 + m2 (l1^2 + r2^2) = 1/12 + 0.64 * 0.8 / 12 + 0.25 + 0.928,
    # M21 = I2 + m2 r2^2 = 0.0426667 + 0.128 (uniform rods, c2 = 0).
    m11 = 1.0 / 12 + 0.8 * 0.64 / 12 + 0.25 + 0.8 * 1.16
    m21 = 0.8 * 0.64 / 12 + 0.8 * 0.16
    assert_close(tau, (m11 * 24.0, m21 * 24.0), atol=1e-9)


def test_trajectory_names_in_any_order_give_the_same_commands():
    a, b = controller(), controller()
    for c, names, points in ((a, NAMES, TRAJ_POINTS), (b, NAMES[::-1], swapped(TRAJ_POINTS))):
        c.on_joint_state(0, (0.3, 0.9), REST)
        assert c.offer_trajectory(0, names, points) is None
    for t in (300 * MS, 1700 * MS, 3900 * MS):
        assert a.on_joint_state(t, (0.5, 0.4), (0.1, -0.2)) == \
            b.on_joint_state(t, (0.5, 0.4), (0.1, -0.2))


@pytest.mark.parametrize(('names', 'points', 'expected'), [
    (['joint1', 'elbow'], TRAJ_POINTS, "do not match joint_names ['joint1', 'joint2']"),
    (['joint1'], TRAJ_POINTS, 'do not match joint_names'),
    (['joint1', 'joint1'], TRAJ_POINTS, "duplicate joint name 'joint1'"),
    (NAMES, [(S, (0.1, 0.2), (), ()), (S, (0.2, 0.2), (), ())],
     'time_from_start does not increase at point 1'),
    (NAMES, [(S, (math.nan, 0.2), (), ())], 'nan'),
    (NAMES, [(S, (0.1, 0.2, 0.3), (), ())], 'point 0 has 3 positions for 2 joints'),
    (NAMES, [(S, (0.1, 0.2), (1.0,), ())], 'point 0 has 1 velocities for 2 joints'),
    (NAMES, [(S, (0.1, 9.0), (), ())], 'limit'),
    (NAMES, [], 'point'),
], ids=['unknown', 'missing', 'duplicate', 'not-increasing', 'nan', 'positions', 'velocities',
        'limits', 'empty'])
def test_bad_trajectories_are_rejected_with_the_reason(names, points, expected):
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    reason = c.offer_trajectory(0, names, points)
    assert reason is not None and expected.lower() in reason.lower(), reason
    assert c.trajectory is None and c.trajectory_state == ''
    assert c.on_joint_state(10 * MS, (0.3, 0.9), REST) == pytest.approx(tuple(gravity((0.3, 0.9))))


def test_huge_trajectory_is_refused_before_any_per_point_work():
    class Untouchable:
        def __getitem__(self, _):
            raise AssertionError('a point was read')

        def __iter__(self):
            raise AssertionError('the points were iterated')

        def __len__(self):
            return 10_001

    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, Untouchable()) == '10001 points: at most 10000'
    assert trajectory_sizes_reason(['j'] * 100_000, []) == \
        f'100000 names, 0 positions, 0 velocities: at most {MAX_JOINTS} each'


def test_trajectory_before_the_first_state_waits_for_it_and_is_checked_then():
    c = controller()
    assert c.offer_trajectory(0, NAMES, [(S, (0.3, 9.0), (), ())]).startswith(
        'point 0 joint2 position 9 rad is outside its limits')
    assert c.offer_trajectory(2 * S, NAMES, [(S, (0.5, 0.9), (), ())]) is None
    assert c.trajectory is None
    c.on_joint_state(S, (0.3, 0.9), REST)
    # Held from the first state's position until its start at 2 s, then linear over 1 s.
    assert c.trajectory.sample(2500 * MS)[0] == pytest.approx((0.4, 0.9))
    assert c.trajectory_state == 'running'
    late = controller()
    assert late.offer_trajectory(S, NAMES, [(S, (0.5, 0.9), (), ())]) is None
    late.on_joint_state(5 * S, (0.3, 0.9), REST)  # it ended at 2 s: refused late
    assert late.trajectory is None
    assert late.rejections[-1] == ('trajectory', 'ends in the past: start 1 s + 1 s is before '
                                   'now 5 s')


def test_trajectory_outside_joint_mode_is_refused():
    c = controller()
    c.set_mode('wrench')
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) == \
        'a trajectory is followed in joint mode only (mode is wrench)'


def test_a_path_tolerance_violation_holds_the_measured_position():
    c = controller(path_tolerance=[0.01, 0.0])
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    stuck = (0.25, 0.9)  # the arm did not follow: joint1 0.05 rad from the reference
    c.on_joint_state(10 * MS, stuck, REST)
    assert c.trajectory_state.startswith('aborted at 0.01 s: path tolerance exceeded: joint1')
    assert c.trajectory_aborts == 1
    assert any('holding the current position' in w for w in levels(c, 'warning'))
    # The hold: at the held position and at rest the command is g(q) (no error, no motion).
    for t in (20 * MS, 3 * S, 10 * S):
        assert c.on_joint_state(t, stuck, REST) == pytest.approx(tuple(gravity(stuck)), abs=1e-9)
    assert c.trajectory_aborts == 1


def test_an_abort_is_told_while_its_hold_is_in_force_and_once_after():
    c = controller(path_tolerance=[0.01, 0.01])
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    assert c.take_trajectory_warning() is None
    c.on_joint_state(10 * MS, (0.25, 0.9), REST)
    assert c.take_trajectory_warning().startswith('aborted at 0.01 s: path tolerance')
    assert c.take_trajectory_warning() is not None  # the hold is in force
    c.set_mode('wrench')
    c.on_joint_state(20 * MS, (0.25, 0.9), REST)
    assert c.take_trajectory_warning() is None  # the hold ended, the abort was told
    c.set_mode('joint')
    c.on_joint_state(30 * MS, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    c.on_joint_state(40 * MS, (0.25, 0.9), REST)  # aborted, then replaced before it is told
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    assert c.take_trajectory_warning().startswith('aborted at 0.04 s')  # told once
    assert c.take_trajectory_warning() is None  # a new trajectory runs
    assert c.trajectory_aborts == 2


def test_effort_is_refused_and_fields_converts_each_point():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, [(S, (0.4, 0.9), (), (), (1.0, 2.0))]) == \
        'effort is not supported (positions, velocities and accelerations only)'
    seen = []

    def fields(point):
        seen.append(point)
        return (point['t'], point['q'], (), (), ())

    assert c.offer_trajectory(0, NAMES, [{'t': S, 'q': (0.4, 0.9)}], fields) is None
    assert seen == [{'t': S, 'q': (0.4, 0.9)}]
    assert c.trajectory.final_positions == (0.4, 0.9)


def test_goal_not_reached_within_goal_time_aborts():
    c = controller(goal_time=0.5, path_tolerance=[0.0, 0.0])
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, [(S, (0.4, 0.9), (), ())]) is None
    c.on_joint_state(S, (0.3, 0.9), REST)  # the end, 0.1 rad short: waits for goal_time
    assert c.trajectory_state == 'running'
    c.on_joint_state(1500 * MS, (0.3, 0.9), REST)
    assert c.trajectory_state == 'running'
    c.on_joint_state(1510 * MS, (0.3, 0.9), REST)
    assert c.trajectory_state.startswith('aborted at 1.51 s: goal not reached')
    assert 'joint1 error 0.1 rad > 0.01 rad' in c.trajectory_state


def test_a_new_trajectory_replaces_the_old_one_from_its_start_time():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, [(2 * S, (0.5, 0.9), (), ())]) is None
    c.on_joint_state(500 * MS, (0.35, 0.9), REST)
    # Starts at 1 s: until then the old one (linear 0.3 -> 0.5 over 2 s), then the new one.
    assert c.offer_trajectory(S, NAMES, [(S, (0.0, 0.9), (), ())]) is None
    traj = c.trajectory
    assert traj.sample(750 * MS)[0] == pytest.approx((0.375, 0.9))
    assert traj.sample(S)[0] == pytest.approx((0.4, 0.9))
    assert traj.sample(1500 * MS)[0] == pytest.approx((0.2, 0.9))  # 0.4 -> 0.0 over 1 s
    assert traj.final_positions == (0.0, 0.9)


def test_a_joint_target_replaces_the_trajectory_and_a_mode_switch_drops_it():
    c = controller()
    c.on_joint_state(0, (0.3, 0.9), REST)
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    assert c.offer_joint_target(S, (0.0, 0.0)) is None
    reference = c.trajectory.sample(S)
    c.on_joint_state(S, (0.3, 0.9), REST)
    assert c.trajectory is None and c.trajectory_state == 'replaced by a joint target'
    assert c.active.startswith('joint target [0.0, 0.0] rad')
    # The move starts from the trajectory's reference at 1 s (continuous), not from the hold.
    q0, v0, _ = c.reference_path.sample(1.0)
    assert_close(q0, reference[0], atol=1e-12)
    assert_close(v0, reference[1], atol=1e-12)
    assert abs(v0[1]) > 0.1  # mid-motion: a restart from rest would differ
    assert c.offer_trajectory(0, NAMES, TRAJ_POINTS) is None
    c.set_mode('wrench')
    c.on_joint_state(2 * S, (0.3, 0.9), REST)
    assert c.trajectory is None


@st.composite
def trajectories(draw):
    """Mostly valid points (increasing times, positions in limits, velocities at every point or
    none, the last at rest), each with a chance of one corruption."""
    n = draw(st.integers(0, 6))
    steps = draw(st.lists(st.integers(1, 2 * S), min_size=n, max_size=n))
    times = [sum(steps[:k + 1]) for k in range(n)]
    with_velocity = draw(st.booleans())
    points = []
    for k, t in enumerate(times):
        q = draw(st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2))
        v = [0.0, 0.0] if k == n - 1 else draw(st.lists(st.floats(-2.0, 2.0), min_size=2,
                                                           max_size=2))
        points.append([t, q, v if with_velocity else [], []])
    if points and draw(st.booleans()):
        k = draw(st.integers(0, n - 1))
        field = draw(st.integers(0, 2))
        bad = draw(st.one_of(st.just(math.nan), st.just(math.inf), st.floats(-1e6, 1e6),
                             st.integers(-2**62, 2**62).map(float)))
        if field == 0:
            points[k][0] = int(bad) if math.isfinite(bad) else -1
        else:
            points[k][field] = draw(st.lists(st.just(bad), max_size=3))
    return [tuple(p) for p in points]


@settings(max_examples=300)
@given(trajectories(),
       st.sampled_from([['joint1', 'joint2'], ['joint2', 'joint1'], ['joint1'], ['a', 'b']]),
       st.integers(0, 3 * S))
def test_any_trajectory_is_accepted_or_refused_with_a_reason_and_commands_stay_finite(
        points, names, start_ns):
    c = controller()
    c.on_joint_state(S, (0.3, 0.9), REST)
    reason = c.offer_trajectory(start_ns, names, points)
    assert reason is None or (isinstance(reason, str) and 0 < len(reason) < 500)
    for t in (S + 10 * MS, 2 * S, 5 * S, 20 * S):
        tau = c.on_joint_state(t, (0.3, 0.9), REST)
        assert tau is not None and all(math.isfinite(v) and abs(v) <= 50.0 for v in tau)


def test_doctests():
    import doctest

    import arm2r.controller

    result = doctest.testmod(arm2r.controller)
    assert result.attempted > 0 and result.failed == 0


def test_import_works_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None\n"
            'import arm2r.controller\n'
            "assert 'rclpy' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
            "print('ok')")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr
