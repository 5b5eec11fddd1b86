"""Identification of the base parameters (arm2r.identification), without DDS.

The data come from arm2r.dynamics.simulate of an arm the estimator is not given (non-uniform
links, viscous and Coulomb friction), tracking a Fourier-series joint trajectory with a PD law
whose gravity model is the default arm's; the truth is that arm's ArmParams, through the
base-parameter definitions written out by hand here (_by_hand).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from helpers import arms, assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

from arm2r import dynamics
from arm2r.identification import (
    BASE_NAMES, base_parameters, filtered_regression, identify, physical_parameters, regressor,
)
from arm2r import identification
from arm2r.model import ArmParams

TRUE = ArmParams(l1=1.0, l2=0.8, m1=2.0, m2=1.2, r1=0.35, r2=0.45, I1=0.2, I2=0.05,
                 b1=1.0, b2=0.5, fc1=1.5, fc2=0.8, coulomb_eps=0.05,
                 tau1_max=500.0, tau2_max=500.0)
#: What the estimator knows: lengths, gravity, eps; masses, COM, inertias, friction default.
KNOWN = ArmParams(l1=1.0, l2=0.8, coulomb_eps=0.05, tau1_max=500.0, tau2_max=500.0)
DT = 2e-3
STEPS = 20000
FREQS = np.array([0.2, 0.45, 0.7, 1.0]) * 2.0 * math.pi
AMP = np.array([[0.6, 0.3, 0.2, 0.1], [0.5, 0.4, 0.25, 0.1]])
PHASE = np.array([[0.0, 1.0, 2.0, 0.5], [0.0, 2.0, 4.0, 1.0]])
OFFSET = np.array([0.0, 0.3])
GAINS_P = np.array([60.0, 30.0])
GAINS_D = np.array([10.0, 5.0])


def _by_hand(p: ArmParams) -> np.ndarray:
    """theta from the definitions in docs/derivation.md section 8 (a1, a2, a3, kg1, kg2, ...)."""
    a3 = p.I2 + p.m2 * p.r2 ** 2
    return np.array([p.I1 + p.m1 * p.r1 ** 2 + p.m2 * p.l1 ** 2 + a3, p.m2 * p.l1 * p.r2, a3,
                     p.m1 * p.r1 + p.m2 * p.l1, p.m2 * p.r2, p.b1, p.b2, p.fc1, p.fc2])


def _reference(t):
    """Fourier joint trajectory q_r(t) (rad) and its rate (rad/s); t scalar or (N,)."""
    arg = FREQS * np.asarray(t)[..., None, None] + PHASE
    q = OFFSET + np.sum(AMP * np.sin(arg), axis=-1)
    qd = np.sum(AMP * FREQS * np.cos(arg), axis=-1)
    return q, qd


NOMINAL = ArmParams()


def _pd(t, q, qd):
    q_r, qd_r = _reference(t)
    return GAINS_P * (q_r - q) + GAINS_D * (qd_r - qd) + dynamics.gravity_vector(NOMINAL, q)


@pytest.fixture(scope='module')
def run():
    """(t, q, qd, tau): the simulated run, tau the torque held over each step."""
    q0, qd0 = _reference(0.0)
    q, qd = dynamics.simulate(TRUE, q0, qd0, _pd, DT, STEPS)
    t = np.arange(STEPS + 1) * DT
    tau = _pd(t, q, qd)
    return t, q, qd, tau


# --------------------------------------------------------------------------- the linear model

def test_doctests():
    import doctest

    import arm2r.identification

    result = doctest.testmod(arm2r.identification)
    assert result.attempted >= 3 and result.failed == 0


def test_core_module_does_not_import_rclpy():
    code = ('import sys, arm2r.identification; '
            'sys.exit(1 if any(m.split(".")[0] == "rclpy" for m in sys.modules) else 0)')
    assert subprocess.run([sys.executable, '-c', code], check=False).returncode == 0


def test_base_parameters_are_the_definitions():
    assert_close(base_parameters(TRUE), _by_hand(TRUE), rtol=1e-15)
    assert BASE_NAMES == ('a1', 'a2', 'a3', 'kg1', 'kg2', 'b1', 'b2', 'fc1', 'fc2')


@settings(max_examples=60, deadline=None)
@given(p=arms(friction=True), data=st.data())
def test_regressor_times_theta_is_inverse_dynamics(p, data):
    state = st.floats(-20.0, 20.0)
    q, qd, qdd = (np.array(data.draw(st.lists(st.tuples(state, state), min_size=1,
                                              max_size=5)))
                  for _ in range(3))
    n = min(len(q), len(qd), len(qdd))
    q, qd, qdd = q[:n], qd[:n], qdd[:n]
    y = regressor(p, q, qd, qdd)
    assert y.shape == (n, 2, 9)
    expected = dynamics.inverse_dynamics(p, q, qd, qdd)
    scale = 1.0 + np.abs(expected).max()
    assert_close(y @ _by_hand(p), expected, atol=1e-12 * scale)
    assert_close(regressor(p, q[0], qd[0], qdd[0]) @ _by_hand(p), expected[0],
                 atol=1e-12 * scale)


def test_filtered_equation_holds_on_a_simulated_run(run):
    t, q, qd, tau = run
    yf, tauf = filtered_regression(KNOWN, t, q, qd, tau, 20.0, effort_hold=True)
    residual = tauf - yf @ _by_hand(TRUE)
    assert np.abs(residual).max() < 1e-4 * np.ptp(tau, axis=0).max()
    # the filter is not trivial: the filtered torque differs from the torque
    assert np.abs(tauf - tau).max() > 0.1 * np.ptp(tau, axis=0).max()


# --------------------------------------------------------------------------- estimation

def test_noise_free_run_identifies_every_base_parameter_within_1_percent(run):
    t, q, qd, tau = run
    truth = _by_hand(TRUE)
    result = identify(KNOWN, t, q, qd, tau, effort_hold=True)
    assert result.names == BASE_NAMES
    assert_close(result.theta, truth, rtol=0.01)
    torque_range = np.ptp(tau, axis=0)
    assert np.all(np.array(result.residual_rms) < 1e-3 * torque_range)
    # the unfiltered torque residual, with the true accelerations of the run
    qdd = dynamics.forward_dynamics(TRUE, q, qd, tau)
    predicted = regressor(KNOWN, q, qd, qdd) @ result.theta
    rms = np.sqrt(np.mean((predicted - tau) ** 2, axis=0))
    assert np.all(rms < 1e-3 * torque_range)
    assert 1.0 <= result.condition_number < 100.0
    assert result.warnings == ()
    assert result.samples == len(t)


def test_noisy_run_within_5_percent_and_errors_covered_by_3_sigma(run):
    t, q, qd, tau = run
    rng = np.random.default_rng(0)
    torque_range = np.ptp(tau, axis=0)
    q_noisy = q + rng.normal(0.0, 1e-4, q.shape)
    tau_noisy = tau + rng.normal(0.0, 1.0, tau.shape) * 0.01 * torque_range
    truth = _by_hand(TRUE)
    result = identify(KNOWN, t, q_noisy, qd, tau_noisy, effort_hold=True)
    assert_close(result.theta, truth, rtol=0.05)
    error = np.abs(result.theta - truth)
    assert np.all(error <= 3.0 * result.standard_errors), error / result.standard_errors
    # the standard errors are not vacuous: each is below 2 % of its parameter
    assert np.all(result.standard_errors < 0.02 * truth)
    # the per-joint noise the weights came from sees the effort noise (filtered: smaller)
    assert np.all(np.array(result.noise_std) < 0.01 * torque_range)
    assert np.all(np.array(result.noise_std) > 1e-4 * torque_range)


def test_non_uniform_samples():
    """A controller with a jittery period: samples 1 to 4 steps apart, its torque held
    between them (effort_hold)."""
    rng = np.random.default_rng(1)
    steps = 12000
    instants = np.cumsum(rng.integers(1, 5, steps // 2))
    instants = np.concatenate(([0], instants[instants < steps]))
    held = {'tau': None, 'next': 0}
    samples = []

    def torque(t, q, qd):
        i = round(t / DT)
        if i == instants[held['next']]:
            held['tau'] = _pd(t, q, qd)
            samples.append((t, q, qd, held['tau']))
            held['next'] = min(held['next'] + 1, len(instants) - 1)
        return held['tau']

    q0, qd0 = _reference(0.0)
    dynamics.simulate(TRUE, q0, qd0, torque, DT, int(instants[-1]) + 1)
    t, q, qd, tau = (np.array(x) for x in zip(*samples, strict=True))
    assert len(t) == len(instants) and np.ptp(np.diff(t)) > 2.5 * DT
    result = identify(KNOWN, t, q, qd, tau, effort_hold=True)
    assert_close(result.theta, _by_hand(TRUE), rtol=0.01)


def _held_run(p: ArmParams, hold: int, steps: int):
    """(t, q, qd, tau) of the PD run with the torque held over ``hold`` physics steps (a
    controller at 1 / (hold DT)), sampled where the torque changes."""
    held = {'tau': None}
    samples = []

    def torque(t, q, qd):
        if round(t / DT) % hold == 0:
            held['tau'] = _pd(t, q, qd)
            samples.append((t, q, qd, held['tau']))
        return held['tau']

    q0, qd0 = _reference(0.0)
    dynamics.simulate(p, q0, qd0, torque, DT, steps)
    return tuple(np.array(x) for x in zip(*samples, strict=True))


def test_sub_steps_remove_the_bias_of_sparse_samples():
    """100 Hz samples (the simulator's rate): with the columns interpolated linearly between
    samples (substeps=1), cos(q2) qd1, s2 qd1^2 and the gravity terms are off by O(h^2) and b1
    comes out 7.7e-4 off; evaluated at 4 points per interval, 5e-5 (no noise, no Coulomb
    friction, whose kinks between samples are a separate, smaller error)."""
    p = TRUE.with_changes(fc1=0.0, fc2=0.0)
    t, q, qd, tau = _held_run(p, 5, 15000)
    assert len(t) == 3000 and np.allclose(np.diff(t), 0.01)
    truth = _by_hand(p)
    fine = identify(KNOWN, t, q, qd, tau, effort_hold=True)
    coarse = identify(KNOWN, t, q, qd, tau, effort_hold=True, substeps=1)
    assert abs(fine.theta[5] - truth[5]) < 2e-4 * truth[5]
    assert abs(coarse.theta[5] - truth[5]) > 4e-4 * truth[5]
    assert_close(fine.theta[:7], truth[:7], rtol=3e-4)


def test_sub_steps_follow_the_cubic_whose_slope_is_qd():
    """q(t) = 1 + 2 t - t^2 + 0.5 t^3 sampled with its exact rate on an uneven grid: the states
    inserted between the samples are the cubic's (Hermite with slopes qd: exact for cubics),
    so the filtered regressor equals that of the samples given at every quarter step."""
    t = np.cumsum(np.r_[0.0, np.tile([0.01, 0.02, 0.015], 40)])
    fine_t = np.concatenate([np.linspace(a, b, 4, endpoint=False) for a, b in
                             zip(t[:-1], t[1:], strict=True)] + [t[-1:]])

    def state(x):
        q = np.stack((1.0 + 2.0 * x - x * x + 0.5 * x ** 3, 0.3 - x + 0.2 * x ** 3), axis=-1)
        qd = np.stack((2.0 - 2.0 * x + 1.5 * x * x, -1.0 + 0.6 * x * x), axis=-1)
        return q, qd

    q, qd = state(t)
    fq, fqd = state(fine_t)
    tau = np.stack((np.sin(t), np.cos(t)), axis=-1)
    # qd is quadratic, interpolated linearly: compare with qd's own chords at the sub-points
    chords = np.concatenate([qd[k] + (fine_t[4 * k:4 * k + 4, None] - t[k]) / (t[k + 1] - t[k])
                             * (qd[k + 1] - qd[k]) for k in range(len(t) - 1)] + [qd[-1:]])
    held_tau = np.concatenate([np.repeat(tau[:-1], 4, axis=0), tau[-1:]])
    yf, tf = filtered_regression(KNOWN, t, q, qd, tau, 20.0, True)
    yf_fine, tf_fine = filtered_regression(KNOWN, fine_t, fq, chords, held_tau, 20.0, True,
                                           substeps=1)
    assert_close(yf, yf_fine[::4], atol=1e-12)
    assert_close(tf, tf_fine[::4], atol=1e-12)
    assert np.abs(fq[1:-1:4] - (0.75 * q[:-1] + 0.25 * q[1:])).max() > 1e-7  # not the chord


def test_filtering_in_chunks_changes_nothing(run, monkeypatch):
    t, q, qd, tau = run
    whole = filtered_regression(KNOWN, t, q, qd, tau, 20.0, True)
    monkeypatch.setattr(identification, 'CHUNK', 777)
    chunked = filtered_regression(KNOWN, t, q, qd, tau, 20.0, True)
    assert len(t) > 10 * 777
    assert np.array_equal(whole[0], chunked[0]) and np.array_equal(whole[1], chunked[1])


def _joint_2_held(q2: float, gravity=(0.0, -9.81), swing: float = 0.0, eps: float = 0.05):
    """A run in which joint 2 stays at q2 (or swings by ``swing`` rad over the run's 12 s):
    tau from the inverse dynamics of the motion."""
    p = TRUE.with_changes(gravity=gravity, coulomb_eps=eps)
    t = np.arange(6001) * DT
    q_r, qd_r = _reference(t)
    arg = FREQS * t[:, None] + PHASE[0]
    q1dd = -np.sum(AMP[0] * FREQS ** 2 * np.sin(arg), axis=-1)
    rate = 2.0 * math.pi / t[-1]
    q = np.stack((q_r[:, 0], q2 + swing * np.sin(rate * t)), axis=-1)
    qd = np.stack((qd_r[:, 0], swing * rate * np.cos(rate * t)), axis=-1)
    qdd = np.stack((q1dd, -swing * rate ** 2 * np.sin(rate * t)), axis=-1)
    return p, t, q, qd, dynamics.inverse_dynamics(p, q, qd, qdd)


def test_no_motion_in_joint_2_is_refused_naming_what_is_not_excited():
    p, t, q, qd, tau = _joint_2_held(0.7)
    with pytest.raises(ValueError, match=r'does not excite b2, fc2: joint 2 does not move'):
        identify(KNOWN, t, q, qd, tau)


def test_slow_joint_2_is_warned_about_its_friction_pair():
    """Joint 2 moves 0.06 rad at most 0.03 rad/s, far below coulomb_eps = 5 rad/s: tanh(qd2/eps)
    is nearly proportional to qd2, so b2 and fc2 are barely told apart."""
    p, t, q, qd, tau = _joint_2_held(0.7, swing=0.06, eps=5.0)
    result = identify(KNOWN.with_changes(coulomb_eps=5.0), t, q, qd, tau)
    assert result.warnings, result.condition_number
    assert result.warnings[0].startswith('poorly excited: b2, fc2 (condition number')
    assert result.condition_number > 1e3
    # the well excited parameters are still found
    assert_close(result.theta[:6], _by_hand(p)[:6], rtol=1e-3)


def test_zero_gravity_is_refused_naming_the_static_moments():
    p, t, q, qd, tau = _joint_2_held(0.7, gravity=(0.0, 0.0))
    q = q.copy()
    q[:, 1] += 0.3 * np.sin(3.0 * t)
    qd = qd.copy()
    qd[:, 1] = 0.9 * np.cos(3.0 * t)
    known = KNOWN.with_changes(gravity=(0.0, 0.0))
    with pytest.raises(ValueError, match=r'does not excite kg1, kg2: the regressor is rank'):
        identify(known, t, q, qd, tau)


def test_bad_inputs_are_named():
    t = np.arange(100) * DT
    q = np.zeros((100, 2))
    with pytest.raises(ValueError, match='t must be strictly increasing'):
        identify(KNOWN, t[::-1], q, q, q)
    with pytest.raises(ValueError, match=r'qd must have shape \(N, 2\)'):
        identify(KNOWN, t, q, q[:50], q)
    with pytest.raises(ValueError, match='too few samples'):
        identify(KNOWN, t[:10], q[:10], q[:10], q[:10])
    with pytest.raises(ValueError, match='bandwidth must be > 0'):
        identify(KNOWN, t, q, q, q, bandwidth=0.0)
    moving = (t, q + np.arange(100)[:, None] * 0.01, q + 1.0, q)
    for bad in (0, 65, 2.5, True, '4'):
        with pytest.raises(ValueError, match='substeps must be an integer from 1 to 64'):
            identify(KNOWN, *moving, substeps=bad)
    with pytest.raises(ValueError, match='masses must be > 0 kg'):
        physical_parameters(_by_hand(TRUE), KNOWN, masses=(0.0, 1.0))
    with pytest.raises(ValueError, match='masses.1. must be a real number'):
        physical_parameters(_by_hand(TRUE), KNOWN, masses=(1.0, '2'))


# --------------------------------------------------------------------------- physical map

@settings(max_examples=100, deadline=None)
@given(p=arms(friction=True))
def test_known_masses_round_trip(p):
    params, warns = physical_parameters(_by_hand(p), p.with_changes(m1=1.0, m2=1.0),
                                        masses=(p.m1, p.m2))
    assert warns == []
    for name in ('m1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        assert_close(getattr(params, name), getattr(p, name),
                     rtol=1e-9, atol=1e-9 * (p.m1 + p.m2) * (p.l1 + p.l2) ** 2)


@settings(max_examples=100, deadline=None)
@given(p=arms(friction=True))
def test_without_masses_a_consistent_arm_with_the_same_base_parameters(p):
    params, warns = physical_parameters(_by_hand(p), KNOWN.with_changes(l1=p.l1, l2=p.l2,
                                                                        gravity=p.gravity))
    assert warns == []
    assert params.m1 > 0.0 and params.m2 > 0.0
    assert 0.0 <= params.r1 <= params.l1 and 0.0 <= params.r2 <= params.l2
    assert params.I1 >= 0.0 and params.I2 >= 0.0
    assert_close(_by_hand(params), _by_hand(p), rtol=1e-9, atol=1e-12)


def test_identified_arm_params_reproduce_the_run(run):
    t, q, qd, tau = run
    result = identify(KNOWN, t, q, qd, tau, effort_hold=True, masses=(TRUE.m1, TRUE.m2))
    arm = result.arm_params
    for name in ('r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        assert_close(getattr(arm, name), getattr(TRUE, name), rtol=0.01)
    assert (arm.l1, arm.l2, arm.gravity, arm.coulomb_eps) == (1.0, 0.8, (0.0, -9.81), 0.05)
    assert_close(dynamics.gravity_vector(arm, q[::500]), dynamics.gravity_vector(TRUE, q[::500]),
                 atol=1e-3 * np.ptp(tau))


def test_inconsistent_base_parameters_are_projected_with_warnings():
    theta = _by_hand(TRUE)
    theta[2] = -0.1  # a3 = I2 + m2 r2^2 < 0: no arm has it
    theta[6] = -0.2  # b2 < 0
    params, warns = physical_parameters(theta, KNOWN, masses=(2.0, 1.2))
    assert any('I2 + m2 r2^2' in w for w in warns)
    assert any(w.startswith('b2 = ') for w in warns)
    assert params.b2 == 0.0 and params.I2 >= 0.0 and params.r2 <= params.l2
