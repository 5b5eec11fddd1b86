"""The ROS-free simulator (arm2r.simulator): sim-time watchdog, lockstep answer rules, foreign
answers, one commanding source, runtime limits, reset, pause and step, faults, runtime
configuration, the free-running pacer, the rate meter and DynamicsConfig.

No DDS and no rclpy here (test_dynamics_node.py checks the wiring). Expected stamps, torques
and counts are hand arithmetic on the defaults (dt 1 ms, publish_rate 100 Hz: a 10 ms period of
10 physics steps; tau1_max 50, tau2_max 25 N m); expected trajectories come from
:func:`arm2r.dynamics.simulate`, the core the simulator must reproduce.
"""

from __future__ import annotations

import doctest
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import assert_close

from arm2r import dynamics
from arm2r import simulator as simulator_module
from arm2r.model import ArmParams
from arm2r.simulator import (
    MAX_RECENT_STAMPS,
    RECENT_STAMPS,
    CommandRefusedError,
    DynamicsConfig,
    Pacer,
    RateMeter,
    Simulator,
)

MS = 1_000_000  # ns
NS = 1_000_000_000
P = 10 * MS  # the default publish period
Q0 = (0.3, 0.9)  # the default initial_positions


class Log:
    """A logger recording (level, message)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, str]] = []

    def info(self, msg: str) -> None:
        self.records.append(('info', msg))

    def warning(self, msg: str) -> None:
        self.records.append(('warning', msg))

    def error(self, msg: str) -> None:
        self.records.append(('error', msg))

    def count(self, text: str) -> int:
        return sum(text in m for _, m in self.records)


def make(**values) -> tuple[Simulator, Log]:
    log = Log()
    return Simulator(DynamicsConfig.from_values(values), log=log, source='cmd'), log


def efforts(sim: Simulator, n: int) -> list[tuple[float, float]]:
    """Advance n periods; the applied torque of each."""
    out = []
    for _ in range(n):
        assert sim.advance()
        out.append((sim.tau1, sim.tau2))
    return out


def reference(p: ArmParams, tau, n_periods: int, q0=Q0, qd0=(0.0, 0.0)):
    q, qd = dynamics.simulate(p, np.array(q0), np.array(qd0), np.array(tau, dtype=float), 0.001,
                              n_periods * 10)
    return q[::10], qd[::10]


def test_import_without_rclpy():
    code = ("import sys; sys.modules['rclpy'] = None; import arm2r.simulator; "
            "assert 'rclpy' not in [m for m in sys.modules if sys.modules[m] is not None]; "
            "print('ok')")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_docstring_examples_hold():
    result = doctest.testmod(simulator_module)
    assert result.attempted >= 8 and result.failed == 0


# --------------------------------------------------------------------------- start, physics

def test_start_state_and_free_fall_equals_simulate():
    sim, _ = make(b1=0.1, fc2=0.05)
    assert (sim.t_ns, sim.q1, sim.q2, sim.qd1, sim.qd2, sim.tau1, sim.tau2) == \
        (0, 0.3, 0.9, 0.0, 0.0, 0.0, 0.0)
    q_ref, qd_ref = reference(ArmParams(b1=0.1, fc2=0.05), (0.0, 0.0), 30)
    for k in range(1, 31):
        assert sim.advance() and sim.t_ns == k * P
        assert_close((sim.q1, sim.q2), q_ref[k], atol=1e-9)
        assert_close((sim.qd1, sim.qd2), qd_ref[k], atol=1e-9)
    assert (sim.physics_steps, sim.periods) == (300, 30)
    assert abs(sim.q1 - Q0[0]) > 0.05  # it really fell


def test_held_torque_is_saturated_and_equals_simulate():
    sim, _ = make(command_timeout=10.0)
    sim.command(80.0, -30.0)
    q_ref, qd_ref = reference(ArmParams(), (80.0, -30.0), 20)  # simulate saturates too
    for k in range(1, 21):
        assert sim.advance()
        assert (sim.tau1, sim.tau2) == (50.0, -25.0)
        assert_close((sim.q1, sim.q2), q_ref[k], atol=1e-9)


def test_hard_stop_holds_q2_at_its_limit():
    sim, _ = make(q2_max=1.2, tau2_max=100.0, command_timeout=10.0)
    sim.command(0.0, 100.0)
    states = [(sim.q2, sim.qd2) for _ in range(40) if sim.advance()]
    assert len(states) == 40 and all(q2 <= 1.2 for q2, _ in states)
    at_stop = [s for s in states if s[0] == 1.2]
    assert len(at_stop) > 10 and all(qd2 == 0.0 for _, qd2 in at_stop)


def test_non_finite_command_raises_and_changes_nothing():
    sim, _ = make(lockstep=True)
    with pytest.raises(ValueError):
        sim.command(math.nan, 1.0)
    assert (sim.commands, sim.has_command, sim.t_ns) == (0, False, 0)


# --------------------------------------------------------------------------- watchdog

def test_watchdog_holds_the_last_command_exactly_command_timeout_of_sim_time():
    # 45 ms: the periods starting at 0..40 ms (age < 45 ms) keep the torque, the one at 50 does
    # not (resolution one period).
    sim, log = make(command_timeout=0.045)
    sim.command(1.0, 0.5)  # at t = 0
    assert efforts(sim, 5) == [(1.0, 0.5)] * 5
    assert not sim.watchdog_timed_out and sim.watchdog_state == 'ok'
    assert efforts(sim, 3) == [(0.0, 0.0)] * 3
    assert sim.watchdog_timed_out and sim.watchdog_trips == 1
    assert sim.watchdog_state == 'timed out: zero torque'
    assert log.count('watchdog: no valid command on cmd for 0.05 s of sim time '
                     '(command_timeout 0.045 s)') == 1
    assert log.count('watchdog') == 1, 'one warning per episode'
    # a command at t = 80 ms ends the episode; a second silence is a second episode
    sim.command(2.0, 1.0)
    assert not sim.watchdog_timed_out
    assert log.count('watchdog: commands resumed at t = 0.08 s') == 1
    assert efforts(sim, 6) == [(2.0, 1.0)] * 5 + [(0.0, 0.0)]
    assert sim.watchdog_trips == 2 and log.count('watchdog: no valid command') == 2


def test_watchdog_boundary_is_inclusive():
    # a command exactly command_timeout old (50 ms, at the period starting at 50 ms) is too old
    sim, _ = make(command_timeout=0.05)
    sim.command(1.0, 0.5)
    assert efforts(sim, 6) == [(1.0, 0.5)] * 5 + [(0.0, 0.0)]


def test_watchdog_counts_from_the_start_without_any_command():
    sim, log = make(command_timeout=0.05)
    assert sim.watchdog_state == 'no command yet'
    efforts(sim, 5)  # periods starting at 0..40 ms: younger than 50 ms, no episode
    assert not sim.watchdog_timed_out and log.records == []
    efforts(sim, 1)  # starts at 50 ms
    assert sim.watchdog_timed_out and sim.watchdog_trips == 1


# --------------------------------------------------------------------------- lockstep

def test_tagged_answer_to_the_last_state_advances_stale_tags_hold():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(3.0, -1.0, answers_ns=0)
    assert (sim.t_ns, sim.tau1, sim.tau2) == (P, 3.0, -1.0)
    assert not sim.command(7.0, 7.0, answers_ns=0)  # stale: the state before
    assert sim.t_ns == P and sim.late_answers == 1 and sim.commands == 2
    # held as the torque all the same: the next (timeout) period applies it
    assert sim.lockstep_timeout()
    assert (sim.t_ns, sim.tau1, sim.tau2) == (2 * P, 7.0, 7.0)
    assert sim.command(1.0, 2.0, answers_ns=2 * P) and sim.t_ns == 3 * P


def test_untagged_late_answer_after_a_timeout_is_skipped_once():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0) and sim.t_ns == P  # the loop is live
    assert sim.lockstep_timeout() and sim.t_ns == 2 * P  # the answer to P was late
    assert not sim.command(2.0, 0.0), 'the late answer to P is skipped'
    assert sim.t_ns == 2 * P
    assert sim.command(3.0, 0.0) and sim.t_ns == 3 * P  # the answer to 2P advances
    assert sim.command(4.0, 0.0) and sim.t_ns == 4 * P  # and the loop runs on aligned
    assert sim.lockstep_timeouts == 1


def test_a_lost_answer_costs_one_timeout_never_a_stall():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0) and sim.t_ns == P
    assert sim.lockstep_timeout() and sim.t_ns == 2 * P  # the answer to P was lost
    assert not sim.command(2.0, 0.0)  # the answer to 2P, taken for the late one: skipped
    assert sim.lockstep_timeout() and sim.t_ns == 3 * P  # one more timeout ...
    assert sim.command(3.0, 0.0) and sim.t_ns == 4 * P  # ... and no skip armed: aligned again
    assert sim.command(4.0, 0.0) and sim.t_ns == 5 * P


def test_start_up_timeout_arms_no_skip():
    # the first state goes out before any controller: its timeout must not skip the first answer
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.lockstep_timeout() and sim.t_ns == P
    assert sim.lockstep_timeout() and sim.t_ns == 2 * P
    assert sim.command(1.0, 0.0) and sim.t_ns == 3 * P


def test_a_tagged_command_clears_the_untagged_skip():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0) and sim.lockstep_timeout()
    assert sim.command(2.0, 0.0, answers_ns=2 * P) and sim.t_ns == 3 * P
    assert sim.command(3.0, 0.0) and sim.t_ns == 4 * P


def test_free_running_commands_never_advance():
    sim, _ = make(command_timeout=10.0)
    assert not sim.command(1.0, 2.0) and not sim.command(1.0, 2.0, answers_ns=0)
    assert sim.t_ns == 0 and sim.commands == 2 and sim.late_answers == 0
    assert efforts(sim, 1) == [(1.0, 2.0)]


# --------------------------------------------------------------------------- foreign answers

def held_torque(sim: Simulator) -> tuple[float, float]:
    """The torque the next period applies (integrates it: a timeout in lockstep)."""
    assert sim.lockstep_timeout() if sim.lockstep else sim.advance()
    return sim.tau1, sim.tau2


@pytest.mark.parametrize('stamp', [P // 2, 2 * P, 10**20, P + 1])
def test_an_answer_to_a_state_never_published_is_refused_and_changes_nothing(stamp):
    # off the publish grid (a replay of another rate), ahead of now, absurd, one ns off
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(3.0, -1.0, answers_ns=0, source='a') and sim.t_ns == P
    with pytest.raises(CommandRefusedError, match=re.escape(
            'foreign answer: stamp ') + r'.* is not among the latest joint states this '
            r'simulator published \(the last 64 are kept; now 0\.01 s\)'):
        sim.command(99.0, 99.0, answers_ns=stamp, source='a')
    assert (sim.t_ns, sim.commands, sim.late_answers, sim.foreign_answers) == (P, 1, 0, 1)
    assert held_torque(sim) == (3.0, -1.0), 'not held'


def test_refused_commands_do_not_adopt_their_source():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    with pytest.raises(CommandRefusedError, match='foreign answer'):
        sim.command(1.0, 1.0, answers_ns=5 * P, source='replay')
    assert sim.commanding_source is None and not sim.has_command
    assert sim.command(2.0, 0.0, answers_ns=0, source='live') and sim.commanding_source == 'live'


def test_the_last_recent_stamps_are_own_answers_older_ones_foreign():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    n = 100
    for _ in range(n):
        assert sim.lockstep_timeout()
    # published: 0, P, ..., n P; kept: the last 64, (n - 63) P .. n P
    assert not sim.command(1.0, 0.0, answers_ns=(n - RECENT_STAMPS + 1) * P)
    assert sim.late_answers == 1 and held_torque(sim) == (1.0, 0.0)
    with pytest.raises(CommandRefusedError, match='foreign answer'):
        sim.command(2.0, 0.0, answers_ns=(n - RECENT_STAMPS + 1) * P)  # one more period: gone
    assert held_torque(sim) == (1.0, 0.0)


def test_answers_to_the_states_a_reset_replaced_are_late_not_foreign():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0, answers_ns=0)
    sim.reset()  # t = 2 P
    assert not sim.command(4.0, 0.0, answers_ns=P) and sim.late_answers == 1
    assert sim.command(5.0, 0.0, answers_ns=2 * P) and sim.t_ns == 3 * P


def test_free_running_keeps_half_a_wall_second_of_stamps_at_its_pace():
    # 1 kHz at 4x real time: 2000 periods in 0.5 s of wall time (lockstep keeps 64)
    sim, _ = make(publish_rate=1000.0, real_time_factor=4.0, command_timeout=100.0)
    for _ in range(2100):
        assert sim.advance()
    assert not sim.command(1.0, 0.0, answers_ns=101 * MS)  # 2000 periods ago: own, late
    with pytest.raises(CommandRefusedError, match='the last 2000 are kept'):
        sim.command(1.0, 0.0, answers_ns=100 * MS)
    # to lockstep: the newest 64 are kept
    sim.configure(DynamicsConfig.from_values({'publish_rate': 1000.0, 'lockstep': True,
                                              'command_timeout': 100.0}))
    assert not sim.command(1.0, 0.0, answers_ns=sim.t_ns - 63 * MS)
    with pytest.raises(CommandRefusedError, match='the last 64 are kept'):
        sim.command(1.0, 0.0, answers_ns=sim.t_ns - 64 * MS)


@pytest.mark.parametrize('values, kept', [
    ({}, RECENT_STAMPS), ({'lockstep': True, 'real_time_factor': 1000.0}, RECENT_STAMPS),
    ({'publish_rate': 1000.0}, 500), ({'publish_rate': 1e4, 'dt': 1e-4}, MAX_RECENT_STAMPS)])
def test_recent_stamps_bounds(values, kept):
    assert simulator_module.recent_stamps(DynamicsConfig.from_values(values)) == kept


# --------------------------------------------------------------------------- commanding source

def test_the_first_source_is_obeyed_others_are_refused_and_change_nothing():
    sim, log = make(lockstep=True, command_timeout=10.0)
    assert sim.command(3.0, -1.0, answers_ns=0, source='/ctl#a') and sim.t_ns == P
    assert log.records == [('info', "commanding source: obeying '/ctl#a' (the first valid "
                                    'command)')]
    # another tagged source answering the same state, and an untagged command
    with pytest.raises(CommandRefusedError) as refused:
        sim.command(50.0, 25.0, answers_ns=P, source='/ctl#b')
    assert str(refused.value) == ("another commanding source: '/ctl#b' is not obeyed, '/ctl#a' "
                                  'is (it commanded 0.01 s ago; command_timeout 10 s)')
    with pytest.raises(CommandRefusedError, match="untagged commands is not obeyed, '/ctl#a'"):
        sim.command(50.0, 25.0)
    assert (sim.t_ns, sim.commands, sim.late_answers, sim.other_source_commands) == (P, 1, 0, 2)
    assert held_torque(sim) == (3.0, -1.0)
    assert sim.counters()['commanding_source'] == '/ctl#a'
    assert sim.command(1.0, 1.0, answers_ns=2 * P, source='/ctl#a') and sim.t_ns == 3 * P


def test_refusals_are_an_error_per_status_period_and_alarm_once_per_episode():
    sim, _ = make(command_timeout=10.0)
    sim.command(1.0, 0.0, source='a')
    assert sim.health() == ([], [])
    alarms = []
    for _ in range(3):
        with pytest.raises(CommandRefusedError) as refused:
            sim.command(2.0, 0.0, source='b')
        alarms.append(refused.value.alarm)
    assert alarms == [True, False, False], 'the first refusal of the episode alarms'
    assert sim.health() == (["another commanding source: 'b' refused, 'a' obeyed"], [])
    with pytest.raises(CommandRefusedError) as refused:
        sim.command(2.0, 0.0, source='b')
    assert not refused.value.alarm, 'the episode goes on: the last period had refusals'
    assert sim.health()[0] and sim.health() == ([], []), 'a period without refusals: ok'
    with pytest.raises(CommandRefusedError) as refused:
        sim.command(2.0, 0.0)
    assert refused.value.alarm, 'a new episode'
    assert sim.health() == (["another commanding source: untagged commands refused, 'a' "
                             'obeyed'], [])


def test_health_reports_faults_and_the_watchdog():
    sim, _ = make(command_timeout=0.01)
    assert sim.advance() and sim.advance()  # the period starting at 10 ms trips
    assert sim.health() == ([], ['watchdog: no command, applying zero torque'])
    sim.internal_errors = 1
    assert sim.health()[0] == ['the state became non-finite: paused (check dt)']


def test_an_untagged_source_excludes_tagged_ones_too():
    sim, _ = make(command_timeout=10.0)
    assert sim.counters()['commanding_source'] == 'none yet'
    sim.command(1.0, 2.0)
    assert sim.counters()['commanding_source'] == 'untagged'
    with pytest.raises(CommandRefusedError, match="'/ctl#a' is not obeyed, untagged commands"):
        sim.command(5.0, 5.0, answers_ns=0, source='/ctl#a')
    assert held_torque(sim) == (1.0, 2.0)
    sim.command(3.0, 4.0)  # untagged commands (any number of ros2 topic pub) stay one source
    assert held_torque(sim) == (3.0, 4.0)


def test_the_next_source_is_adopted_after_command_timeout_of_silence():
    sim, log = make(lockstep=True, command_timeout=0.05)  # 5 periods
    assert sim.command(1.0, 0.0, answers_ns=0, source='a')  # a at t = 0
    for _ in range(3):
        assert sim.lockstep_timeout()
    with pytest.raises(CommandRefusedError, match='it commanded 0.04 s ago'):
        sim.command(2.0, 0.0, answers_ns=4 * P, source='b')
    assert sim.lockstep_timeout() and sim.t_ns == 5 * P  # a silent for exactly 50 ms
    assert sim.command(2.0, 0.0, answers_ns=5 * P, source='b') and sim.t_ns == 6 * P
    assert log.records[-1] == ('info', "commanding source: obeying 'b' ('a' silent for "
                                       '0.05 s)')
    with pytest.raises(CommandRefusedError, match="'a' is not obeyed, 'b' is"):
        sim.command(1.0, 0.0, answers_ns=6 * P, source='a')
    assert sim.counters()['commanding_source'] == 'b'


def test_the_source_outlives_a_reset_and_a_pause():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0, answers_ns=0, source='a')
    sim.reset()
    sim.set_paused(True)
    with pytest.raises(CommandRefusedError, match="'b' is not obeyed"):
        sim.command(2.0, 0.0, answers_ns=sim.t_ns, source='b')
    assert not sim.command(3.0, 0.0, answers_ns=sim.t_ns, source='a')
    assert sim.set_paused(False) and sim.tau1 == 3.0


def test_long_source_names_are_cut_in_the_reason():
    sim, _ = make(command_timeout=10.0)
    sim.command(0.0, 0.0, source='a' * 120)
    with pytest.raises(CommandRefusedError) as refused:
        sim.command(0.0, 0.0, source='b' * 120)
    text = str(refused.value)
    assert f"'{'b' * 47}...' is not obeyed, '{'a' * 47}...' is" in text and len(text) < 200


# --------------------------------------------------------------------------- runtime limits

@pytest.mark.parametrize('values, message', [
    ({'q2_max': 0.5, 'initial_positions': [0.3, 0.2]},
     "parameter 'q2_max' = 0.5 rad would put the current joint 2 position 0.9 rad outside the "
     'joint limits [-3.141592653589793, 0.5] rad'),
    ({'q1_min': 0.5, 'initial_positions': [0.6, 0.9]},
     "parameter 'q1_min' = 0.5 rad would put the current joint 1 position 0.3 rad outside the "
     'joint limits [0.5, 6.283185307179586] rad'),
    ({'q2_min': 1.0, 'q2_max': 2.0, 'initial_positions': [0.3, 1.5]}, "'q2_min' = 1.0 rad")])
def test_limits_that_exclude_the_state_are_refused(values, message):
    sim, _ = make()
    with pytest.raises(ValueError, match=re.escape(message)):
        sim.check_limits(DynamicsConfig.from_values(values))


def test_limits_that_contain_the_state_are_allowed_even_on_the_boundary():
    sim, _ = make()
    sim.check_limits(DynamicsConfig.from_values({'q2_max': 0.9, 'q1_min': 0.3}))
    sim.check_limits(DynamicsConfig.from_values({'q2_min': 0.9, 'q1_max': 0.3}))


# --------------------------------------------------------------------------- reset, pause, step

def test_reset_moves_time_one_period_forward_and_drops_the_command():
    sim, _ = make(lockstep=True, command_timeout=0.05, initial_velocities=[0.5, -0.25])
    assert sim.command(4.0, 2.0) and sim.command(4.0, 2.0) and sim.t_ns == 2 * P
    sim.reset()
    assert (sim.t_ns, sim.q1, sim.q2, sim.qd1, sim.qd2, sim.tau1, sim.tau2) == \
        (3 * P, 0.3, 0.9, 0.5, -0.25, 0.0, 0.0)
    assert sim.resets == 1 and not sim.has_command and sim.watchdog_state == 'no command yet'
    # the command is gone (zero torque), and the watchdog counts from the reset: the periods
    # starting at 30..70 ms are younger than 50 ms, the one at 80 ms trips
    assert [(sim.tau1, sim.tau2) for _ in range(5) if sim.lockstep_timeout()] == \
        [(0.0, 0.0)] * 5
    assert not sim.watchdog_timed_out
    assert sim.lockstep_timeout() and sim.watchdog_timed_out
    sim.reset()  # also ends a watchdog episode
    assert not sim.watchdog_timed_out and sim.t_ns == 10 * P


def test_reset_while_paused_is_a_new_state_and_keeps_the_pause():
    sim, _ = make(lockstep=True)
    sim.set_paused(True)
    sim.reset()
    assert sim.paused and sim.t_ns == P


def test_pause_holds_commands_and_integrates_an_answer_at_unpause():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert not sim.set_paused(True) and sim.paused
    assert not sim.set_paused(True), 'already paused: nothing happens'
    assert not sim.command(3.0, -1.0) and sim.t_ns == 0, 'held, not integrated'
    assert not sim.lockstep_timeout() and sim.lockstep_timeouts == 0
    assert sim.set_paused(False) and not sim.paused
    assert (sim.t_ns, sim.tau1, sim.tau2) == (P, 3.0, -1.0)
    assert not sim.set_paused(True) and not sim.set_paused(False), 'one answer, one period'
    assert sim.t_ns == P


def test_pause_with_a_stale_tag_integrates_nothing_at_unpause():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 1.0, answers_ns=0)
    sim.set_paused(True)
    assert not sim.command(2.0, 2.0, answers_ns=0)  # answers the state before
    assert not sim.set_paused(False) and sim.t_ns == P


def test_pause_in_free_running_holds_and_unpause_integrates_nothing():
    sim, _ = make(command_timeout=10.0)
    sim.set_paused(True)
    assert not sim.command(3.0, -1.0)
    assert not sim.set_paused(False) and sim.t_ns == 0
    assert efforts(sim, 1) == [(3.0, -1.0)]


def test_step_only_while_paused():
    sim, _ = make(command_timeout=10.0)
    assert not sim.step_paused() and sim.t_ns == 0
    sim.set_paused(True)
    assert sim.step_paused() and sim.step_paused() and sim.t_ns == 2 * P and sim.paused


# --------------------------------------------------------------------------- faults

@pytest.mark.parametrize('fault, text', [
    ('raise', 'physics step failed after t = 0.02 s: diverged (injected)'),
    ('nan', 'the state became non-finite after t = 0.02 s')])
def test_non_finite_state_is_dropped_paused_and_counted(monkeypatch, fault, text):
    real_step = dynamics.physics_step_scalar
    calls = []

    def diverging_step(*args):
        calls.append(1)
        if len(calls) < 30:  # the fault comes at the last step of the third period
            return real_step(*args)
        if fault == 'raise':
            raise ValueError('diverged (injected)')
        return (math.nan,) + real_step(*args)[1:]

    monkeypatch.setattr(dynamics, 'physics_step_scalar', diverging_step)
    sim, log = make(lockstep=True, command_timeout=10.0)
    assert sim.command(1.0, 0.0) and sim.command(1.0, 0.0) and sim.t_ns == 2 * P
    before = (sim.t_ns, sim.q1, sim.q2, sim.qd1, sim.qd2, sim.tau1, sim.tau2)
    assert not sim.command(1.0, 0.0)
    assert (sim.t_ns, sim.q1, sim.q2, sim.qd1, sim.qd2, sim.tau1, sim.tau2) == before
    assert sim.paused and sim.internal_errors == 1 and sim.periods == 2
    assert sim.fault == text
    assert log.records[-1][0] == 'error' and log.records[-1][1].startswith(text)


# --------------------------------------------------------------------------- runtime config

def test_runtime_config_applies_from_the_next_period():
    sim, _ = make(lockstep=True, command_timeout=10.0)
    assert sim.command(3.0, -1.0) and sim.t_ns == P
    # 50 Hz: 20 physics steps of 1 ms
    sim.configure(DynamicsConfig.from_values({'lockstep': True, 'publish_rate': 50.0,
                                              'command_timeout': 10.0}))
    assert sim.period_ns == 20 * MS
    assert sim.lockstep_timeout() and sim.t_ns == P + 20 * MS and sim.physics_steps == 30
    # dt 2 ms at 100 Hz: 5 steps of 2 ms
    sim.configure(DynamicsConfig.from_values({'lockstep': True, 'dt': 0.002,
                                              'command_timeout': 10.0}))
    assert sim.lockstep_timeout() and sim.t_ns == 2 * P + 20 * MS and sim.physics_steps == 35


def test_arm_change_resaturates_the_held_command():
    sim, _ = make(command_timeout=10.0)
    sim.command(3.0, -1.0)
    assert efforts(sim, 1) == [(3.0, -1.0)]
    sim.configure(DynamicsConfig.from_values({'tau1_max': 2.0, 'command_timeout': 10.0}))
    assert efforts(sim, 1) == [(2.0, -1.0)]


def test_model_change_acts_from_the_next_period():
    sim, _ = make()
    efforts(sim, 5)
    q5, qd5 = (sim.q1, sim.q2), (sim.qd1, sim.qd2)
    sim.configure(DynamicsConfig.from_values({'m2': 2.0, 'b1': 0.3}))
    efforts(sim, 5)
    q_a, qd_a = reference(ArmParams(), (0.0, 0.0), 5)
    q_b, qd_b = reference(ArmParams(m2=2.0, b1=0.3), (0.0, 0.0), 5, q0=q_a[5], qd0=qd_a[5])
    assert_close(q5, q_a[5], atol=1e-9)
    assert_close(qd5, qd_a[5], atol=1e-9)
    assert_close((sim.q1, sim.q2), q_b[5], atol=1e-9)
    assert_close((sim.qd1, sim.qd2), qd_b[5], atol=1e-9)


def test_mode_switch_to_lockstep_lets_commands_advance():
    sim, _ = make(command_timeout=10.0)
    assert not sim.command(1.0, 1.0)
    sim.configure(DynamicsConfig.from_values({'lockstep': True, 'command_timeout': 10.0}))
    assert sim.command(1.0, 1.0) and sim.t_ns == P


def test_initial_state_change_applies_at_the_next_reset():
    sim, _ = make()
    sim.configure(DynamicsConfig.from_values({'initial_positions': [0.0, 0.5]}))
    assert (sim.q1, sim.q2) == Q0
    sim.reset()
    assert (sim.q1, sim.q2) == (0.0, 0.5)


# --------------------------------------------------------------------------- pacer

def test_pacer_hands_out_due_periods_once():
    pacer = Pacer(0.01, 1.0, now=100.0)
    assert pacer.take(100.005) == (0, 0, False)
    assert pacer.take(100.0102) == (0, 1, False)  # tick 1, 0.2 ms late: on time
    assert pacer.take(100.0102) == (0, 0, False), 'taken periods are not handed out again'
    assert pacer.take(100.0199) == (0, 0, False)  # slot 2 is due at 100.02
    assert pacer.take(100.0200) == (0, 1, False)  # exactly on its slot


def test_pacer_missed_slots_are_skipped_and_later_slots_keep_their_time():
    # 1 kHz: the executor is busy from 3.1 to 6.1 ms, ticks 4 and 5 never run: slots 4 and 5
    # are integrated unpublished, slot 6 is published, slot 7 is due at 7 ms as scheduled
    pacer = Pacer(0.001, 1.0, now=0.0)
    assert [pacer.take(t) for t in (0.0011, 0.0021, 0.0031)] == [(0, 1, False)] * 3
    assert pacer.take(0.0061) == (2, 1, False)
    assert pacer.take(0.0069) == (0, 0, False)
    assert pacer.take(0.0071) == (0, 1, False)


def test_pacer_a_tick_late_by_less_than_a_period_misses_nothing():
    pacer = Pacer(0.001, 1.0, now=0.0)
    assert pacer.take(0.00199) == (0, 1, False)  # tick 1, 0.99 ms late: slot 1 only
    assert pacer.take(0.00201) == (0, 1, False)  # tick 2 on time


def test_pacer_several_periods_per_tick_at_a_high_factor_are_all_published():
    # 1 kHz at 4x: 4 slots per 1 ms tick (MIN_PACE_PERIOD_S), published; a missed tick's 4
    # slots are skipped
    pacer = Pacer(0.001, 4.0, now=0.0)
    assert pacer.wall_period_s == 0.001
    assert pacer.take(0.0011) == (0, 4, False)
    assert pacer.take(0.0021) == (0, 4, False)
    assert pacer.take(0.0041) == (4, 4, False)


def test_pacer_real_time_factor_and_catch_up_bound():
    # 4x: a 10 ms period is due every 2.5 ms of wall time; the bound is 0.1 s of wall time =
    # 40 periods
    pacer = Pacer(0.01, 4.0, now=0.0)
    assert pacer.most == 40
    assert pacer.take(0.0026) == (0, 1, False)
    assert pacer.take(0.0026 + 0.1) == (39, 1, False)  # exactly at the bound: no lag
    assert pacer.take(1.0) == (39, 1, True)  # 359 due: bounded, slip asked


def test_pacer_slip_keeps_the_grid_phase():
    # Anchored at 0 with 1 ms ticks; after a stall the pace slips at 50.7 ms: the schedule
    # counts again from the grid tick at 50 ms, so the next tick (51 ms, 0.1 ms late) is on
    # time for exactly one slot. Anchored at 50.7 ms instead, it would get none and the one
    # after two.
    pacer = Pacer(0.001, 1.0, now=0.0)
    assert pacer.take(0.0507) == (49, 1, False)
    pacer.slip(0.0507)
    assert pacer.take(0.0511) == (0, 1, False)
    assert pacer.take(0.0521) == (0, 1, False)


def test_pacer_bound_is_at_least_one_period():
    pacer = Pacer(1.0, 1.0, now=0.0)  # a 1 s period is longer than the 0.1 s bound
    assert pacer.most == 1
    assert pacer.take(3.5) == (0, 1, True)


def test_pacer_timer_period():
    assert Pacer(0.01, 2.0, now=0.0).wall_period_s == 0.005
    assert Pacer(0.001, 10.0, now=0.0).wall_period_s == 0.001  # MIN_PACE_PERIOD_S


# --------------------------------------------------------------------------- pace ticks

class Published:
    """The states a tick hands to ``publish()``: (stamp ns, q1)."""

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.states: list[tuple[int, float]] = []

    def __call__(self) -> None:
        self.states.append((self.sim.t_ns, self.sim.q1))


def never(deadline: float = 0.0):
    return lambda: deadline  # a clock that never passes the deadline


def test_a_tick_with_missed_slots_publishes_only_the_latest_at_its_slot():
    sim, _ = make()
    twin, _ = make()  # the same arm advanced period by period
    published = Published(sim)
    assert sim.run_tick(2, 1, published, 1.0, never())
    expected = []
    for _ in range(3):
        assert twin.advance()
        expected.append((twin.t_ns, twin.q1))
    assert published.states == expected[2:]  # stamp 3 P: the slot, with the physics to it
    assert sim.periods == 3 and sim.t_ns == 3 * P


def test_missed_slots_are_not_published_stamps_so_no_answer_may_name_them():
    sim, _ = make(command_timeout=10.0)
    assert sim.run_tick(2, 1, Published(sim), 1.0, never())
    assert not sim.command(1.0, 0.0, answers_ns=3 * P)  # the published one: own
    for stamp in (P, 2 * P):
        with pytest.raises(CommandRefusedError, match='foreign answer'):
            sim.command(1.0, 0.0, answers_ns=stamp)


def test_a_tick_publishes_every_due_period():
    sim, _ = make()
    published = Published(sim)
    assert sim.run_tick(0, 4, published, 1.0, never())
    assert [t for t, _ in published.states] == [P, 2 * P, 3 * P, 4 * P]


def test_a_tick_cut_at_its_deadline_publishes_the_state_it_reached():
    sim, _ = make()
    published = Published(sim)
    calls = []

    def clock() -> float:  # passes the deadline (1.0) after the second period
        calls.append(1)
        return 0.0 if len(calls) < 2 else 2.0

    assert not sim.run_tick(5, 1, published, 1.0, clock)
    assert sim.t_ns == 2 * P and [t for t, _ in published.states] == [2 * P]
    assert not sim.command(1.0, 0.0, answers_ns=2 * P)  # published: an answer may name it


def test_a_tick_that_fails_publishes_the_last_good_state(monkeypatch):
    real_step = dynamics.physics_step_scalar
    calls = []

    def diverging_step(*args):  # the third period fails
        calls.append(1)
        return real_step(*args) if len(calls) <= 20 else (math.nan,) + real_step(*args)[1:]

    monkeypatch.setattr(dynamics, 'physics_step_scalar', diverging_step)
    sim, _ = make()
    published = Published(sim)
    assert not sim.run_tick(4, 1, published, 1.0, never())
    assert sim.paused and sim.internal_errors == 1
    assert [t for t, _ in published.states] == [2 * P] and sim.t_ns == 2 * P


# --------------------------------------------------------------------------- rate meter

def test_rate_meter_judges_a_window_below_90_percent_as_slow():
    meter = RateMeter(0.01, 1.0, now=0.0, t_ns=0)
    assert meter.sample(1.0, 90 * P) == (0.9, False)  # exactly 90 %: not slow
    assert meter.sample(2.0, 90 * P + 89 * P) == (0.89, True)
    assert meter.sample(3.0, 179 * P + 100 * P) == (1.0, False)


def test_rate_meter_does_not_judge_a_short_window():
    meter = RateMeter(0.01, 1.0, now=0.0, t_ns=0)
    assert meter.sample(1.0, 100 * P) == (1.0, False)
    # 0.1 s later (an on-demand status): 0 periods, reported as the last window, not judged
    assert meter.sample(1.1, 100 * P) == (1.0, False)
    assert meter.sample(2.0, 190 * P) == (0.9, False)  # judged from 1.0 s, not from 1.1 s


def test_rate_meter_window_holds_fifty_periods():
    meter = RateMeter(1.0, 1.0, now=0.0, t_ns=0)  # 1 s periods: 50 s windows
    assert meter.sample(1.5, 0) == (0.0, False)
    assert meter.sample(49.9, 49 * NS) == (pytest.approx(49 / 49.9), False)
    assert meter.sample(50.0, 40 * NS) == (0.8, True)


def test_rate_meter_without_a_target_or_after_a_restart_is_not_slow():
    meter = RateMeter(0.01, None, now=0.0, t_ns=0)  # lockstep or paused
    assert meter.sample(1.0, P) == (0.01, False)
    meter.restart(0.01, 2.0, now=1.0, t_ns=P)
    assert meter.sample(2.0, 2 * P) == (0.01, True)
    meter.restart(0.01, 2.0, now=2.0, t_ns=2 * P)  # e.g. paused and resumed
    assert meter.slow is False


# --------------------------------------------------------------------------- config

@pytest.mark.parametrize('values, message', [
    ({'dt': 0.0010000001}, "'dt' = 0.0010000001 s must be a whole number of nanoseconds"),
    ({'dt': 1e-6, 'publish_rate': 1.0}, 'at most 100000'),
    ({'dt': 0.001, 'publish_rate': 2000.0}, '0.5 physics steps'),
    ({'I2': 0.0, 'r2': 0.0}, 'non-singular mass matrix'),
    ({'q2_max': 0.5}, "'initial_positions' = [0.3, 0.9]: joint 2 position 0.9 rad is outside"),
    ({'initial_velocities': [0.0, math.inf]}, "'initial_velocities' must be finite"),
    ({'lockstep': 1}, "'lockstep' must be a bool"),
])
def test_config_cross_field_checks(values, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        DynamicsConfig.from_values(values)


def test_config_derived_values():
    c = DynamicsConfig.from_values({'dt': 0.0005, 'publish_rate': 40.0, 'command_timeout': 2})
    assert (c.dt_ns, c.steps_per_publish, c.period_ns) == (500_000, 50, 25_000_000)
    assert c.command_timeout == 2.0 and c.command_timeout_ns == 2_000_000_000
    assert c.joint_names == ('joint1', 'joint2')
