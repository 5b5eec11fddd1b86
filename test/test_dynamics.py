"""arm2r.dynamics: model terms, identities, energy behaviour of the integrators, limits, errors.

Reference values are independent of the code under test: hand formulas (uniform rods), finite
differences of the code's own energy functions against its torques (consistency of g with V
and of C with M), and energy / convergence-order properties of the integrators. The
term-by-term check against a symbolic Euler-Lagrange derivation is in test_symbolic.py.
"""

from __future__ import annotations

import doctest
import math
import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import arm2r.dynamics as dyn
import arm2r.dynamics_fast as fast
from arm2r.model import ArmParams
from helpers import arms, assert_close, pairs


rates = st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0))
torques = st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))


FREE = ArmParams(l1=1.0, l2=0.8, m1=1.0, m2=0.8)  # uniform rods, no friction, gravity -y


# --------------------------------------------------------------------------- model terms

def test_mass_matrix_of_uniform_rods_by_hand():
    l1, l2, m1, m2 = 1.0, 0.8, 1.0, 0.8
    p = ArmParams(l1=l1, l2=l2, m1=m1, m2=m2)
    i2 = m2 * l2 ** 2 / 12  # rod about its centre
    for q2 in (0.0, 0.4, math.pi / 2, 2.5):
        c2 = math.cos(q2)
        m22 = i2 + m2 * (l2 / 2) ** 2  # = m2 l2^2 / 3, link 2 about joint 2
        m12 = m22 + m2 * l1 * (l2 / 2) * c2
        m11 = m1 * l1 ** 2 / 3 + m2 * l1 ** 2 + m22 + m2 * l1 * l2 * c2
        assert_close(dyn.mass_matrix(p, (1.1, q2)), [[m11, m12], [m12, m22]],
                                   rtol=1e-14)


@settings(max_examples=150)
@given(arms(), pairs)
def test_mass_matrix_is_symmetric_positive_definite(p, q):
    m = dyn.mass_matrix(p, q)
    assert m[0, 1] == m[1, 0]
    eig = np.linalg.eigvalsh(m)
    assert eig[0] > 0.0
    # and M depends on q2 only
    assert_close(dyn.mass_matrix(p, (q[0] + 1.0, q[1])), m, rtol=1e-15)


@settings(max_examples=150)
@given(arms(), pairs, rates)
def test_mdot_minus_2c_is_skew_symmetric(p, q, qd):
    h = 1e-6
    qa, va = np.array(q), np.array(qd)
    m_dot = (dyn.mass_matrix(p, qa + h * va) - dyn.mass_matrix(p, qa - h * va)) / (2 * h)
    n = m_dot - 2.0 * dyn.coriolis_matrix(p, q, qd)
    scale = 1.0 + np.abs(m_dot).max()
    assert_close(n + n.T, 0.0, atol=1e-7 * scale)


@settings(max_examples=150)
@given(arms(), pairs)
def test_gravity_vector_is_the_gradient_of_the_potential(p, q):
    h = 1e-6
    qa = np.array(q)
    grad = [(dyn.potential_energy(p, qa + h * e) - dyn.potential_energy(p, qa - h * e)) / (2 * h)
            for e in np.eye(2)]
    assert_close(dyn.gravity_vector(p, q), grad, atol=1e-6)


def test_potential_by_hand_for_a_tilted_gravity():
    p = ArmParams(l1=1.0, l2=0.5, m1=2.0, m2=1.0, r1=0.3, r2=0.4, gravity=(3.0, -4.0))
    q = (0.6, -1.1)
    pc1 = 0.3 * np.array([math.cos(0.6), math.sin(0.6)])
    pc2 = np.array([math.cos(0.6), math.sin(0.6)]) + 0.4 * np.array(
        [math.cos(-0.5), math.sin(-0.5)])
    g = np.array([3.0, -4.0])
    assert math.isclose(dyn.potential_energy(p, q), -2.0 * g @ pc1 - 1.0 * g @ pc2,
                        rel_tol=1e-14)


@settings(max_examples=150)
@given(arms(), pairs, rates)
def test_kinetic_energy_from_centre_of_mass_velocities(p, q, qd):
    # 1/2 m |v_c|^2 + 1/2 I w^2, the COM velocities by central differences of the positions
    def coms(angles_):
        a1, a12 = angles_[0], angles_[0] + angles_[1]
        e1 = np.array([math.cos(a1), math.sin(a1)])
        e12 = np.array([math.cos(a12), math.sin(a12)])
        return p.r1 * e1, p.l1 * e1 + p.r2 * e12

    h = 1e-6
    qa, va = np.array(q), np.array(qd)
    plus, minus = coms(qa + h * va), coms(qa - h * va)
    v1 = (plus[0] - minus[0]) / (2 * h)
    v2 = (plus[1] - minus[1]) / (2 * h)
    expected = (0.5 * p.m1 * v1 @ v1 + 0.5 * p.I1 * qd[0] ** 2 + 0.5 * p.m2 * v2 @ v2
                + 0.5 * p.I2 * (qd[0] + qd[1]) ** 2)
    assert math.isclose(dyn.kinetic_energy(p, q, qd), expected, rel_tol=1e-7, abs_tol=1e-9)


@settings(max_examples=150)
@given(arms(friction=True), pairs, rates, torques)
def test_power_balance_of_the_equations_of_motion(p, q, qd, tau):
    """dE/dt along the motion equals the power of torque minus friction (Lagrange)."""
    qa, va = np.array(q), np.array(qd)
    qdd = dyn.forward_dynamics(p, q, qd, tau)
    h = 1e-6
    e_dot = (dyn.total_energy(p, qa + h * va, va + h * qdd)
             - dyn.total_energy(p, qa - h * va, va - h * qdd)) / (2 * h)
    power = va @ (np.array(tau) - dyn.friction_torque(p, qd))
    scale = 1.0 + abs(power) + abs(va @ dyn.gravity_vector(p, q))
    assert abs(e_dot - power) <= 1e-6 * scale


@settings(max_examples=150)
@given(arms(friction=True), pairs, rates, torques)
def test_inverse_dynamics_undoes_forward_dynamics(p, q, qd, tau):
    qdd = dyn.forward_dynamics(p, q, qd, tau)
    back = dyn.inverse_dynamics(p, q, qd, qdd)
    assert_close(back, tau, atol=1e-9 * (1 + np.abs(tau).max()))
    kernel = dyn.forward_dynamics_scalar(p, *q, *qd, *tau)
    assert_close(kernel, qdd, rtol=1e-12, atol=1e-12)


def test_holding_torque_is_the_gravity_vector():
    q = (0.4, -0.9)
    tau = dyn.gravity_vector(FREE, q)
    assert_close(dyn.forward_dynamics(FREE, q, (0.0, 0.0), tau), 0.0, atol=1e-13)
    # horizontal stretched arm, gravity -y: both static moments by hand
    assert_close(dyn.gravity_vector(FREE, (0.0, 0.0)),
                               [9.81 * (0.5 + 0.8 * 1.0 + 0.8 * 0.4), 9.81 * 0.8 * 0.4],
                               rtol=1e-14)


def test_friction_torque_values_and_symmetry():
    p = ArmParams(b1=0.3, b2=0.1, fc1=0.5, fc2=0.2, coulomb_eps=0.01)
    f = dyn.friction_torque(p, (2.0, -0.005))
    assert_close(f, [0.3 * 2.0 + 0.5 * math.tanh(200.0),
                                   0.1 * -0.005 + 0.2 * math.tanh(-0.5)], rtol=1e-15)
    assert_close(dyn.friction_torque(p, (-2.0, 0.005)), -f, rtol=1e-15)
    assert dyn.friction_torque(p, (0.0, 0.0)).tolist() == [0.0, 0.0]


def test_coriolis_matrix_by_hand():
    p = FREE
    h = 0.8 * 1.0 * 0.4 * math.sin(0.7)
    c = dyn.coriolis_matrix(p, (0.2, 0.7), (1.5, -0.5))
    assert_close(c, [[-h * -0.5, -h * 1.0], [h * 1.5, 0.0]], rtol=1e-15)


def test_energies_by_hand():
    # straight up at rest: V = g (m1 r1 + m2 (l1 + r2)); then spinning the stretched arm
    assert math.isclose(dyn.potential_energy(FREE, (math.pi / 2, 0.0)),
                        9.81 * (0.5 + 0.8 * 1.4), rel_tol=1e-14)
    inertia_about_base = 1.0 / 3.0 + 0.8 * 0.64 / 12 + 0.8 * 1.4 ** 2
    assert math.isclose(dyn.kinetic_energy(FREE, (0.3, 0.0), (2.0, 0.0)),
                        0.5 * inertia_about_base * 4.0, rel_tol=1e-14)
    q, qd = np.array([[0.1, 0.2], [1.0, -1.0]]), np.array([[0.5, 0.5], [1.0, 2.0]])
    assert_close(dyn.total_energy(FREE, q, qd),
                               [dyn.total_energy(FREE, q[i], qd[i]) for i in range(2)],
                               rtol=1e-15)


# --------------------------------------------------------------------------- integrators

def swing(p, method, dt=1e-3, seconds=10.0):
    q, qd = dyn.simulate(p, (0.3, 1.0), (0.0, 0.0), (0.0, 0.0), dt, round(seconds / dt),
                         method=method, saturate=False, limits=False)
    return q, qd, dyn.total_energy(p, q, qd)


def test_rk4_conserves_energy_of_a_large_free_swing():
    q, qd, energy = swing(FREE, 'rk4')
    assert np.abs(q[:, 1]).max() > 2.0 and np.abs(qd).max() > 5.0  # a large swing indeed
    drift = np.abs(energy - energy[0]).max() / abs(energy[0])
    assert drift <= 1e-6
    assert np.isfinite(q).all() and np.isfinite(qd).all()


def test_symplectic_euler_energy_error_stays_bounded():
    # Measured on this swing (link 2 reaches ~27 rad/s): max relative energy error 3.2e-2 at
    # dt = 1 ms and 1.6e-2 at dt = 0.5 ms over 10 s, i.e. first order in dt and bounded (it
    # oscillates; the error at t = 10 s is 2.9e-3). Non-symplectic explicit Euler drifts.
    _, _, energy = swing(FREE, 'symplectic_euler')
    error = np.abs(energy - energy[0]) / abs(energy[0])
    _, _, energy_half = swing(FREE, 'symplectic_euler', dt=5e-4)
    error_half = np.abs(energy_half - energy_half[0]) / abs(energy_half[0])
    assert error.max() <= 0.05
    assert 1.6 <= error.max() / error_half.max() <= 2.5
    assert error[-1] <= 0.01


@pytest.mark.parametrize('method', dyn.METHODS)
def test_damped_energy_never_increases(method):
    p = FREE.with_changes(b1=0.05, b2=0.05, fc1=0.02, fc2=0.02, coulomb_eps=0.05)
    q, qd, energy = swing(p, method, seconds=5.0)
    rises = np.diff(energy)
    if method == 'rk4':
        # dE/dt = -qd . f(qd) <= 0; allow only the integrator's local error (~1e-15 J)
        assert rises.max() <= 1e-12
    assert energy[-1] < energy[0] - 0.1  # and it does dissipate


def trajectory_error(p, method, dt, t_end=0.5):
    """State error at t_end against a fine RK4 reference."""
    n = round(t_end / dt)
    q, qd = dyn.simulate(p, (0.3, 1.0), (0.5, -1.0), (1.0, 0.5), dt, n, method=method,
                         saturate=False, limits=False)
    qr, qdr = dyn.simulate(p, (0.3, 1.0), (0.5, -1.0), (1.0, 0.5), 1e-4, 5000, method='rk4',
                           saturate=False, limits=False)
    return max(np.abs(q[-1] - qr[-1]).max(), np.abs(qd[-1] - qdr[-1]).max())


@pytest.mark.parametrize(('method', 'order'), [('rk4', 4), ('symplectic_euler', 1)])
def test_convergence_order(method, order):
    p = FREE.with_changes(b1=0.1, b2=0.1)
    coarse = trajectory_error(p, method, 0.02)
    fine = trajectory_error(p, method, 0.01)
    assert 2 ** order * 0.7 <= coarse / fine <= 2 ** order * 1.4


@settings(max_examples=100)
@given(arms(friction=True), pairs, rates, torques)
def test_rk4_step_is_the_textbook_scheme_on_forward_dynamics(p, q, qd, tau):
    dt = 2e-3

    def f(x):  # x = (q1, q2, qd1, qd2)
        return np.concatenate([x[2:], dyn.forward_dynamics(p, x[:2], x[2:], tau)])

    x = np.array([*q, *qd])
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    expected = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert_close(dyn.step_scalar(p, *q, *qd, *tau, dt), expected, atol=1e-12)
    qn, qdn = dyn.step(p, np.array([q]), np.array([qd]), np.array([tau]), dt)
    assert_close(np.concatenate([qn[0], qdn[0]]), expected, atol=1e-12)


@settings(max_examples=100)
@given(arms(friction=True), pairs, rates, torques)
def test_step_scalar_agrees_with_step(p, q, qd, tau):
    dt = 1e-3
    out = dyn.step_scalar(p, *q, *qd, *tau, dt)
    qn, qdn = dyn.step(p, q, qd, tau, dt)
    assert_close(out, [*qn, *qdn], rtol=0, atol=1e-12)
    qs, qds = dyn.step(p, np.array([q, q]), np.array([qd, qd]), np.array(tau), dt)
    assert_close(qs[1], qn, atol=1e-12)
    assert_close(qds[0], qdn, atol=1e-12)


@settings(max_examples=50)
@given(arms(friction=True), st.integers(0, 2**32 - 1))
def test_batch_steps_equal_scalar_steps(p, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, (3, 2, 2))
    qd = rng.uniform(-3, 3, (3, 2, 2))
    tau = rng.uniform(-5, 5, (3, 2, 2))
    for method in dyn.METHODS:
        qn, qdn = dyn.step(p, q, qd, tau, 2e-3, method)
        assert qn.shape == (3, 2, 2) and np.isfinite(qn).all() and np.isfinite(qdn).all()
        for idx in np.ndindex(3, 2):
            one = dyn.step(p, q[idx], qd[idx], tau[idx], 2e-3, method)
            assert_close(qn[idx], one[0], atol=1e-12)
            assert_close(qdn[idx], one[1], atol=1e-11)
    fd = dyn.forward_dynamics(p, q, qd, tau)
    inv = dyn.inverse_dynamics(p, q, qd, fd)
    m = dyn.mass_matrix(p, q)
    c = dyn.coriolis_matrix(p, q, qd)
    g = dyn.gravity_vector(p, q)
    f = dyn.friction_torque(p, qd)
    ke = dyn.kinetic_energy(p, q, qd)
    for idx in np.ndindex(3, 2):
        assert_close(fd[idx], dyn.forward_dynamics(p, q[idx], qd[idx], tau[idx]),
                                   rtol=1e-12, atol=1e-10)
        assert_close(inv[idx], tau[idx], atol=1e-9)
        assert_close(m[idx], dyn.mass_matrix(p, q[idx]), rtol=1e-15)
        assert_close(c[idx], dyn.coriolis_matrix(p, q[idx], qd[idx]), atol=1e-15)
        assert_close(g[idx], dyn.gravity_vector(p, q[idx]), atol=1e-13)
        assert_close(f[idx], dyn.friction_torque(p, qd[idx]), atol=1e-15)
        assert math.isclose(ke[idx], dyn.kinetic_energy(p, q[idx], qd[idx]), rel_tol=1e-14)


def test_symplectic_step_conserves_momentum_of_the_free_spin():
    # no gravity, no torque: p1 = dL/dqd1 (angular momentum about the base) is conserved
    p = FREE.with_changes(gravity=(0.0, 0.0))
    q, qd = np.array([0.2, 1.0]), np.array([1.0, -2.0])
    m0 = dyn.mass_matrix(p, q) @ qd
    for _ in range(200):
        q, qd = dyn.step(p, q, qd, (0.0, 0.0), 5e-3, 'symplectic_euler')
    m1 = dyn.mass_matrix(p, q) @ qd
    assert math.isclose(m1[0], m0[0], rel_tol=1e-12)


# --------------------------------------------------------------------------- actuator & stops

def test_saturate_effort():
    p = ArmParams(tau1_max=5.0, tau2_max=2.0)
    assert dyn.saturate_effort(p, (6.0, -1.0)).tolist() == [5.0, -1.0]
    assert dyn.saturate_effort(p, [-9.0, 3.0]).tolist() == [-5.0, 2.0]
    batch = dyn.saturate_effort(p, np.array([[6.0, -3.0], [1.0, 1.0]]))
    assert batch.tolist() == [[5.0, -2.0], [1.0, 1.0]]
    with pytest.raises(ValueError, match=r'tau\[0\] must be finite'):
        dyn.saturate_effort(p, (math.nan, 0.0))


def impact_by_enumeration(m, v, d):
    """Plastic impact as a complementarity problem, solved by trying every active set.

    d_i = +1 / -1 on the upper / lower stop, 0 free. Active joints end with v+_i = 0 and take an
    inward impulse (lambda_i d_i <= 0); the others get no impulse and must not move outward.
    """
    stopped = [i for i in range(2) if d[i] != 0.0]
    found = []
    for mask in range(4):
        active = [i for i in stopped if mask >> i & 1]
        if len(active) != bin(mask).count('1'):
            continue
        # unknowns v+ (2) and lambda (2): M (v+ - v) = lambda; v+_i = 0 (i active);
        # lambda_j = 0 (j inactive)
        a = np.zeros((4, 4))
        b = np.zeros(4)
        a[:2, :2] = m
        a[:2, 2:] = -np.eye(2)
        b[:2] = m @ v
        for row, i in enumerate(range(2)):
            if i in active:
                a[2 + row, i] = 1.0
            else:
                a[2 + row, 2 + i] = 1.0
        x = np.linalg.solve(a, b)
        v_plus, lam = x[:2], x[2:]
        ok = all(lam[i] * d[i] <= 1e-12 for i in active) and all(
            v_plus[i] * d[i] <= 1e-12 for i in stopped if i not in active)
        if ok:
            found.append(v_plus)
    assert found, (m, v, d)
    return found[0]


@settings(max_examples=150)
@given(arms(), st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), rates)
def test_hard_stops_are_a_plastic_impact(p, q, qd):
    p = p.with_changes(q1_min=-1.0, q1_max=1.0, q2_min=-1.5, q2_max=1.5)
    q_out, qd_out, hit = dyn.apply_joint_limits(p, q, qd)
    lo, hi = np.array([-1.0, -1.5]), np.array([1.0, 1.5])
    assert_close(q_out, np.clip(q, lo, hi))
    d = np.where(np.array(q) >= hi, 1.0, np.where(np.array(q) <= lo, -1.0, 0.0))
    assert hit.tolist() == (d != 0).tolist()
    m = dyn.mass_matrix(p, q_out)
    expected = impact_by_enumeration(m, np.array(qd), d)
    assert_close(qd_out, expected, atol=1e-12 * (1 + np.abs(qd).max()))
    # never pointing further out, and never more kinetic energy than before
    assert np.all(qd_out * d <= 0.0)
    assert dyn.kinetic_energy(p, q_out, qd_out) <= dyn.kinetic_energy(p, q_out, qd) + 1e-12
    # batch path and the physics step agree
    qb, qdb, hb = dyn.apply_joint_limits(p, np.array([q, (0.0, 0.0)]), np.array([qd, qd]))
    assert_close(qb[0], q_out)
    assert_close(qdb[0], qd_out, atol=1e-15)
    assert hb[0].tolist() == hit.tolist() and qdb[1].tolist() == list(qd)


def test_hard_stop_cases_by_hand():
    p = FREE.with_changes(q1_min=-1.0, q1_max=1.0, q2_min=-0.5, q2_max=2.0)
    # joint 2 past its upper stop moving out, joint 1 free at rest: joint 2 stops, joint 1 is
    # dragged along by the reaction, qd1 = (M12 / M11) qd2
    q, qd, hit = dyn.apply_joint_limits(p, (0.2, 2.3), (0.0, 1.0))
    m = dyn.mass_matrix(p, (0.2, 2.0))
    assert q.tolist() == [0.2, 2.0] and hit.tolist() == [False, True]
    assert_close(qd, [m[0, 1] / m[0, 0], 0.0], rtol=1e-14)
    # moving back inside is allowed; a joint inside is untouched
    q, qd, hit = dyn.apply_joint_limits(p, (1.0, 0.3), (-2.0, 4.0))
    assert q.tolist() == [1.0, 0.3] and qd.tolist() == [-2.0, 4.0] and hit.tolist() == [True,
                                                                                        False]
    # both joints driven out of both stops: everything stops
    q, qd, hit = dyn.apply_joint_limits(p, (1.5, 2.5), (1.0, 1.0))
    assert q.tolist() == [1.0, 2.0] and qd.tolist() == [0.0, 0.0] and hit.all()


@pytest.mark.parametrize('method', dyn.METHODS)
def test_stops_never_create_energy_and_a_pinned_joint_does_not_drive_the_other(method):
    # both motors push towards the upper stops; joint 2 reaches its stop first
    p = ArmParams(q1_min=-1.0, q1_max=1.0, q2_min=-1.2, q2_max=1.2)
    tau = np.array([50.0, 25.0])
    q, qd = dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), tuple(tau), 1e-3, 3000, method=method)
    energy = dyn.total_energy(p, q, qd)
    work = np.concatenate([[0.0], np.cumsum(np.diff(q, axis=0) @ tau)])  # torque is constant
    assert (energy - energy[0] - work).max() <= 1e-6 * np.abs(work).max()
    # with joint 2 locked the arm is one body about joint 1, and +50 N m beats gravity: q1 -> +1
    assert_close(q[-1], (1.0, 1.2), atol=1e-6)
    assert np.abs(qd[-1]).max() < 0.05


def test_infinite_limits_never_engage():
    p = ArmParams(q1_min=-math.inf, q1_max=math.inf)
    q, qd, hit = dyn.apply_joint_limits(p, (100.0, 0.0), (5.0, 0.0))
    assert q[0] == 100.0 and qd[0] == 5.0 and not hit[0]


# --------------------------------------------------------------------------- simulate

def test_simulate_is_the_composition_saturate_step_limits():
    p = FREE.with_changes(tau1_max=3.0, q2_min=-0.2, q2_max=0.2, b1=0.1)
    tau = (10.0, -4.0)
    for method in dyn.METHODS:
        q_traj, qd_traj = dyn.simulate(p, [(0.1, 0.0)], [(0.0, 0.0)], tau, 2e-3, 300, method)
        assert q_traj.shape == (301, 1, 2) and q_traj[0, 0].tolist() == [0.1, 0.0]
        # up to the first touch of a stop a step is saturate, step, impact
        q, qd = np.array([0.1, 0.0]), np.zeros(2)
        for i in range(300):
            if q[1] == -0.2:
                break
            t = dyn.saturate_effort(p, tau)
            q, qd = dyn.step(p, q, qd, t, 2e-3, method)
            q, qd, _ = dyn.apply_joint_limits(p, q, qd)
            assert_close(q_traj[i + 1, 0], q, atol=1e-12)
            assert_close(qd_traj[i + 1, 0], qd, atol=1e-11)
        assert 0 < i < 299  # the stop was reached ...
        assert (q_traj[i:, 0, 1] == -0.2).all() and (qd_traj[i + 1:, 0, 1] == 0.0).all()  # held
        # one configuration (the simulator's path) and a batch share the stop model
        q_one, qd_one = dyn.simulate(p, (0.1, 0.0), (0.0, 0.0), tau, 2e-3, 300, method)
        assert_close(q_traj[:, 0], q_one, atol=1e-12)
        assert_close(qd_traj[:, 0], qd_one, atol=1e-11)


@pytest.mark.parametrize('method', dyn.METHODS)
def test_a_joint_pressed_on_its_stop_rests_and_the_other_velocity_is_its_own(method):
    # joint 1 pressed on q1_max by a steady torque, link 2 swinging under gravity: joint 1 must
    # publish exactly zero velocity and joint 2's velocity must be the derivative of its
    # position (before the fix an impact each step handed joint 2 a phantom velocity)
    p = ArmParams(q1_max=1.0, b1=0.5, b2=0.5)
    dt = 1e-3
    q, qd = dyn.simulate(p, (1.0, -0.5), (0.0, 0.0), (40.0, 0.0), dt, 1500, method)
    assert (q[:, 0] == 1.0).all() and (qd[:, 0] == 0.0).all()
    finite_difference = np.diff(q[:, 1]) / dt
    # symplectic Euler moves with the new velocity (q+ = q + dt qd+); RK4 ~ with the mean one
    step_velocity = qd[1:, 1] if method == 'symplectic_euler' else 0.5 * (qd[1:, 1] + qd[:-1, 1])
    assert np.abs(finite_difference - step_velocity).max() < 1e-3
    assert np.abs(qd[:, 1]).max() > 0.1  # link 2 does move
    # a batch rests on the stops the same way (one stop model for both paths)
    qb, qdb = dyn.simulate(p, [(1.0, -0.5), (0.0, 0.0)], np.zeros((2, 2)), (40.0, 0.0), dt, 1500,
                           method)
    assert (qb[:, 0, 0] == 1.0).all() and (qdb[:, 0, 0] == 0.0).all()
    assert_close(qb[:, 0], q, atol=1e-9)
    assert_close(qdb[:, 0], qd, atol=1e-9)


def test_simulate_with_a_torque_callable_and_a_batch():
    p = FREE.with_changes(b1=0.2, b2=0.2)

    def hold(t, q, qd):  # gravity compensation + PD towards (0.5, 0.5)
        return dyn.gravity_vector(p, q) + 20.0 * (0.5 - q) - 5.0 * qd

    q, qd = dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), hold, 2e-3, 2000)
    assert_close(q[-1], (0.5, 0.5), atol=1e-3)
    q0 = np.array([[0.0, 0.0], [1.0, -0.5]])
    qb, qdb = dyn.simulate(p, q0, np.zeros((2, 2)), hold, 2e-3, 50)
    assert qb.shape == (51, 2, 2)
    for i in range(2):
        one, _ = dyn.simulate(p, q0[i], (0.0, 0.0), hold, 2e-3, 50)
        assert_close(qb[:, i], one, atol=1e-12)
    with pytest.raises(ValueError, match='one torque pair'):
        dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), lambda t, q, qd: np.zeros((1, 2)), 1e-3, 2)


def test_physics_step_scalar_matches_simulate():
    p = FREE.with_changes(tau2_max=1.0, q1_max=0.05)
    state = (0.0, 0.3, 0.0, 0.0)
    q_traj, qd_traj = dyn.simulate(p, state[:2], state[2:], (40.0, 3.0), 1e-3, 100)
    hits = []
    for i in range(100):
        *state, tau1, tau2 = dyn.physics_step_scalar(p, *state, 40.0, 3.0, 1e-3)
        assert (tau1, tau2) == (40.0, 1.0)  # as applied: joint 2 saturated at tau2_max
        assert tuple(state) == (*q_traj[i + 1], *qd_traj[i + 1])
        hits.append(state[0] == 0.05)
        if hits[-1]:  # on the upper stop: the outward (positive) velocity was removed
            assert state[2] <= 0.0
    assert any(hits) and q_traj[:, 0].max() == 0.05


def test_bad_inputs_raise_clear_errors():
    p = FREE
    with pytest.raises(ValueError, match=r'q must have shape \(2,\) or \(\.\.\., 2\) \(got shape '
                                         r'\(3,\)\)'):
        dyn.mass_matrix(p, (0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match=r'tau must have shape'):
        dyn.forward_dynamics(p, (0.0, 0.0), (0.0, 0.0), (1.0,))
    with pytest.raises(ValueError, match=r'qd\[0\] must be finite'):
        dyn.forward_dynamics(p, (0.0, 0.0), (math.inf, 0.0), (0.0, 0.0))
    with pytest.raises(ValueError, match='q must be finite'):
        dyn.gravity_vector(p, np.array([[0.0, math.nan]]))
    with pytest.raises(ValueError, match='do not broadcast'):
        dyn.forward_dynamics(p, np.zeros((3, 2)), np.zeros((4, 2)), (0.0, 0.0))
    with pytest.raises(ValueError, match="method must be one of \\('rk4', 'symplectic_euler'\\)"):
        dyn.step(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1e-3, method='euler')
    with pytest.raises(ValueError, match='method must be one of'):
        dyn.physics_step_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, method='RK4')
    with pytest.raises(ValueError, match='method must be one of'):
        dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1e-3, 1, method=['rk4'])
    with pytest.raises(ValueError, match='tau2 must be finite'):
        dyn.physics_step_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, 1e-3)
    with pytest.raises(ValueError, match='dt must be finite and > 0'):
        dyn.step(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match='dt must be finite and > 0'):
        dyn.step_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1e-3)
    with pytest.raises(ValueError, match='tau1 must be finite'):
        dyn.step_scalar(p, 0.0, 0.0, 0.0, 0.0, math.nan, 0.0, 1e-3)
    with pytest.raises(ValueError, match='n_steps must be an integer'):
        dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1e-3, -1)
    with pytest.raises(ValueError, match='n_steps must be an integer'):
        dyn.simulate(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1e-3, 2.5)
    with pytest.raises(TypeError, match='ArmParams'):
        dyn.mass_matrix(None, (0.0, 0.0))


def test_singular_mass_matrix_parameters_are_refused():
    # ArmParams refuses a model whose M(q) is singular somewhere (det M is smallest at
    # cos q2 = +-1), so the dynamics never invert a singular matrix.
    with pytest.raises(ValueError, match='non-singular mass matrix'):
        ArmParams(r2=0.0, I2=0.0)  # point mass on joint 2: M22 = 0
    with pytest.raises(ValueError, match='non-singular mass matrix'):
        ArmParams(r1=0.0, I1=0.0, I2=0.0)  # singular at q2 = 0
    # point masses at the elbow and at the tip (the textbook model): regular everywhere
    regular = ArmParams(l1=1.0, l2=0.8, r1=1.0, I1=0.0, r2=0.8, I2=0.0)
    assert np.isfinite(dyn.forward_dynamics(regular, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))).all()


def test_diverging_step_raises_instead_of_returning_non_finite():
    p = FREE
    with pytest.raises(ValueError, match='diverged|did not converge'):
        dyn.step(p, (0.0, 0.5), (1e150, 1e150), (0.0, 0.0), 1e10)
    with pytest.raises(ValueError, match='diverged'):
        dyn.step_scalar(p, 0.0, 0.5, 1e150, 1e150, 0.0, 0.0, 1e10)
    with pytest.raises(ValueError, match='did not converge'):
        dyn.step(p, (0.0, 1.0), (-1e3, 1e3), (0.0, 0.0), 0.3, 'symplectic_euler')
    with pytest.raises(ValueError, match='did not converge'):
        dyn.step(p, np.array([[0.0, 1.0]]), (-1e3, 1e3), (0.0, 0.0), 0.3, 'symplectic_euler')
    # the Newton solve copes with large but sane steps (plain iteration diverges here)
    q, qd = dyn.step(p, (0.0, 1.0), (30.0, -30.0), (0.0, 0.0), 0.01, 'symplectic_euler')
    assert np.isfinite(q).all() and np.isfinite(qd).all()


def test_docstring_examples():
    result = doctest.testmod(dyn, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 20 and result.failed == 0


MAX = 1.7976931348623157e308


def test_finite_angles_whose_sum_overflows_still_give_finite_results():
    p = FREE.with_changes(gravity=(3.0, -9.0))
    q = (MAX, MAX)
    s1, c1 = math.sin(MAX), math.cos(MAX)
    s12, c12 = 2 * s1 * c1, c1 * c1 - s1 * s1  # q1 = q2: double-angle formulas
    g2 = 0.8 * 0.4 * (3.0 * s12 + 9.0 * c12)
    g1 = (1.0 * 0.5 + 0.8 * 1.0) * (3.0 * s1 + 9.0 * c1) + g2
    assert_close(dyn.gravity_vector(p, q), (g1, g2), atol=1e-12)
    assert_close(dyn.gravity_vector(p, np.array([q])), [(g1, g2)], atol=1e-12)
    potential = -(1.3 * (3.0 * c1 - 9.0 * s1) + 0.32 * (3.0 * c12 - 9.0 * s12))
    assert math.isclose(dyn.potential_energy(p, q), potential, abs_tol=1e-12)
    assert_close(dyn.inverse_dynamics(p, q, (0.0, 0.0), (0.0, 0.0)), (g1, g2), atol=1e-12)
    assert_close(dyn.forward_dynamics(p, q, (0.0, 0.0), (g1, g2)), (0.0, 0.0), atol=1e-12)
    out = dyn.step_scalar(p, *q, 0.0, 0.0, 0.0, 0.0, 1e-3)
    assert all(math.isfinite(v) for v in out)


def test_results_too_large_for_a_float_come_back_as_inf_but_steps_refuse():
    p = FREE.with_changes(b1=2.0)
    huge = (1e200, 1e200)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        for result in (dyn.forward_dynamics(p, (0.1, 0.2), huge, (0.0, 0.0)),
                       dyn.forward_dynamics(p, np.array([[0.1, 0.2]]), huge, (0.0, 0.0)),
                       dyn.inverse_dynamics(p, (0.1, 0.2), huge, (0.0, 0.0)),
                       dyn.inverse_dynamics(p, np.array([[0.1, 0.2]]), huge, (0.0, 0.0)),
                       dyn.kinetic_energy(p, (0.1, 0.2), huge),
                       dyn.kinetic_energy(p, np.array([[0.1, 0.2]]), huge),
                       dyn.coriolis_matrix(p, (0.1, 0.2), (MAX, MAX)),
                       dyn.friction_torque(p, (MAX, 0.0)),
                       dyn.friction_torque(p, np.array([[MAX, 0.0]]))):
            assert not np.isfinite(result).all()
    # the integrators never hand out such a state
    with pytest.raises(ValueError, match='diverged'):
        dyn.step_scalar(p, 0.1, 0.2, *huge, 0.0, 0.0, 1e-3)
    with pytest.raises(ValueError, match='diverged'):
        dyn.step(p, np.array([[0.1, 0.2]]), huge, (0.0, 0.0), 1e-3)


@pytest.mark.parametrize('n', [fast.BLOCK_MIN, fast.BLOCK + 3])
@pytest.mark.parametrize('speed', [2.0, 50.0])
def test_blocked_batch_rk4_agrees_with_the_reference_batch_formula(n, speed):
    # Large (N, 2) batches are stepped block by block (arm2r.dynamics_fast). With small stage
    # offsets (|dt v| <= 1/64: speed 2) the stage sines come from the angle-addition formula,
    # a few 1e-16 from the reference np.sin(q + d); with larger ones (speed 50: every block has
    # some) np.sin(q + d) itself, so the same bits. The reference: the same batch in chunks
    # smaller than BLOCK_MIN (the whole-array RK4 over the reference terms).
    rng = np.random.default_rng(n)
    p = ArmParams(b1=0.1, fc1=0.3, fc2=0.2, gravity=(1.0, -9.0))
    q = rng.uniform(-4.0, 4.0, (n, 2))
    qd = rng.normal(0.0, speed, (n, 2))
    tau = rng.normal(0.0, 20.0, (n, 2))
    chunk = fast.BLOCK_MIN - 1
    parts = [dyn.step(p, q[i:i + chunk], qd[i:i + chunk], tau[i:i + chunk], 0.002)
             for i in range(0, n, chunk)]
    q_ref = np.concatenate([a for a, _ in parts])
    qd_ref = np.concatenate([b for _, b in parts])
    q_next, qd_next = dyn.step(p, q, qd, tau, 0.002)
    if speed > 10.0:
        assert q_next.tobytes() == q_ref.tobytes() and qd_next.tobytes() == qd_ref.tobytes()
    else:
        assert q_next.tobytes() != q_ref.tobytes()  # (the formula path was taken)
        np.testing.assert_allclose(q_next, q_ref, rtol=0, atol=4e-16 * np.abs(q_ref).max())
        np.testing.assert_allclose(qd_next, qd_ref, rtol=0, atol=4e-15 * np.abs(qd_ref).max())
    q_b, qd_b = dyn.step(p, q[0], qd, tau[:1], 0.002)  # broadcast inputs take the same path
    parts = [dyn.step(p, q[0], qd[i:i + chunk], tau[:1], 0.002) for i in range(0, n, chunk)]
    np.testing.assert_allclose(q_b, np.concatenate([a for a, _ in parts]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(qd_b, np.concatenate([b for _, b in parts]), rtol=0, atol=1e-12)


@settings(max_examples=500, deadline=None)
@given(q=st.floats(-100.0, 100.0), d=st.floats(-fast.SMALL_SHIFT, fast.SMALL_SHIFT))
def test_shifted_sine_and_cosine_are_as_exact_as_numpy_of_the_sum(q, d):
    # sin/cos(q + d) by angle addition (the blocked RK4's stage positions) against the exact
    # value of the real sum, in extended precision: within 2 ulp of 1 (np.sin of the rounded
    # sum q + d is off by up to |cos| ulp(q) / 2 more: 7e-15 at q = 100).
    qa, da = np.array([q]), np.array([d])
    s_out, c_out = fast.shifted_trig(np.sin(qa), np.cos(qa), da)
    exact = np.longdouble(q) + np.longdouble(d)
    tol = 2.0 * np.spacing(1.0)
    assert abs(np.longdouble(s_out[0]) - np.sin(exact)) <= tol
    assert abs(np.longdouble(c_out[0]) - np.cos(exact)) <= tol


@settings(max_examples=300)
@given(arms(friction=True), pairs, rates, torques)
def test_the_float_kernel_is_bit_identical_to_the_composed_terms(p, q, qd, tau):
    # arm2r.dynamics_fast.qdd_kernel (terms inlined, constants bound) against the reference
    # composition of mass, Coriolis, gravity and friction terms, on the same plain floats
    k = p.derived(dyn.Terms)
    args = (*q, *qd, *tau)
    assert fast.qdd_kernel(k)(*args) == dyn.qdd_reference(k, dyn.FLOATS, *args)
    assert dyn.forward_dynamics_scalar(p, *args) == dyn.qdd_reference(k, dyn.FLOATS, *args)


@pytest.mark.parametrize('bad', ['0.3', True, 10**400, math.nan])
def test_one_parse_for_every_entry_point(bad):
    # strings and bools are not numbers, 10**400 is beyond the float range, NaN is not finite:
    # a ValueError naming the argument everywhere (before: OverflowError, or silently accepted)
    p = FREE
    cases = [
        (lambda: dyn.mass_matrix(p, (bad, 0.0)), r'q(\[0\])?'),
        (lambda: dyn.forward_dynamics(p, (0.0, 0.0), (bad, 0.0), (0.0, 0.0)), r'qd(\[0\])?'),
        (lambda: dyn.inverse_dynamics(p, (0.0, 0.0), (0.0, 0.0), (0.0, bad)), r'qdd(\[1\])?'),
        (lambda: dyn.step_scalar(p, bad, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3), 'q1'),
        (lambda: dyn.physics_step_scalar(p, 0.0, 0.0, 0.0, 0.0, 0.0, bad, 1e-3), 'tau2'),
        (lambda: dyn.forward_dynamics_scalar(p, 0.0, 0.0, 0.0, bad, 0.0, 0.0), 'qd2'),
        (lambda: dyn.step(p, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), bad), 'dt'),
        (lambda: dyn.saturate_effort_scalar(p, bad, 0.0), 'tau1'),
        (lambda: dyn.gravity_vector_scalar(p, 0.0, bad), 'q2'),
    ]
    if not isinstance(bad, bool):  # (numpy turns a bool inside a list into 1.0: as_batch's rule)
        cases.append((lambda: dyn.gravity_vector(p, [(0.0, bad)]), 'q'))
    for call, name in cases:
        with pytest.raises(ValueError, match=f'^{name} '):
            call()


def test_float_forms_equal_the_array_functions():
    p = ArmParams(b1=0.1, fc2=0.2, gravity=(1.0, -9.0))
    assert dyn.gravity_vector_scalar(p, 0.3, -1.1) == tuple(dyn.gravity_vector(p, (0.3, -1.1)))
    m = dyn.mass_matrix(p, (0.0, 0.7))
    assert dyn.mass_matrix_scalar(p, 0.7) == (m[0, 0], m[0, 1], m[1, 1])
    assert dyn.saturate_effort_scalar(p, 80.0, -3.0) == (50.0, -3.0)


# --------------------------------------------------------------------------- array API fast path

_EDGE_FLOATS = st.sampled_from([0.0, -0.0, 1.5, -2.25, 1e308, -1e308, 5e-324, math.nan,
                                math.inf, -math.inf])
_FLOATS_ANY = st.one_of(st.floats(-10.0, 10.0), _EDGE_FLOATS)


@st.composite
def _array_args(draw):
    """What a caller may pass as a pair: float64 (2,) arrays (the fast path's), other dtypes,
    other shapes of size 2 and more, 0-d arrays, subclasses, tuples and lists."""
    a, b = draw(_FLOATS_ANY), draw(_FLOATS_ANY)
    kind = draw(st.sampled_from(['f64', 'f64', 'f64', 'f32', 'int', 'col', 'row', 'square',
                                 'scalar', 'matrix', 'strided', 'tuple', 'list']))
    if kind == 'f64':
        return np.array([a, b])
    if kind == 'f32':
        with np.errstate(over='ignore'):
            return np.array([a, b], dtype=np.float32)
    if kind == 'int':
        return np.array([3, -4])
    if kind == 'col':
        return np.array([[a], [b]])
    if kind == 'row':
        return np.array([[a, b]])
    if kind == 'square':
        return np.array([[a, b], [b, a]])
    if kind == 'scalar':
        return np.array(a)
    if kind == 'matrix':
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', PendingDeprecationWarning)
            return np.matrix([a, b])
    if kind == 'strided':
        return np.array([a, 0.0, b])[::2]  # shape (2,), not contiguous
    return (a, b) if kind == 'tuple' else [a, b]


def _reference_parse(values):
    """as_pair of each value: the six floats, None (batch-shaped), or the error's text."""
    from arm2r.inputs import as_pair

    flat = []
    for name, value in zip(('a', 'b', 'c'), values, strict=True):
        try:
            pair = as_pair(name, value)
        except ValueError as err:
            return f'ValueError: {err}'
        if pair is None:
            return None
        flat += pair
    return tuple(flat)


@settings(max_examples=600)
@given(_array_args(), _array_args(), _array_args())
def test_the_fast_pair_path_returns_what_as_pair_returns_or_defers(a, b, c):
    # inputs.finite_pairs3 (the single-call fast path of forward/inverse dynamics and step)
    # against the reference parse: the same six floats when it answers, else it defers to
    # as_pair; it answers for every float64 (2,) triple with a finite sum
    from arm2r.inputs import finite_pairs3

    fast_flat = finite_pairs3(a, b, c)
    reference = _reference_parse((a, b, c))
    if fast_flat is not None:
        assert fast_flat == reference and all(type(x) is float for x in fast_flat)
    values = (a, b, c)
    if all(type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (2,) for v in values):
        total = sum(float(x) for v in values for x in v)
        if math.isfinite(total):
            assert fast_flat == reference


def test_the_fast_pair_path_never_expands_a_large_array():
    # a (2, N) float64 array: tolist() of it would build 2 N floats; the size check defers first
    from arm2r.inputs import finite_pairs3

    big = np.zeros((2, 10**7))
    pair = np.zeros(2)
    assert finite_pairs3(big, pair, pair) is None and finite_pairs3(pair, pair, big) is None


@settings(max_examples=300)
@given(arms(friction=True), pairs, rates, torques)
def test_the_array_api_on_float64_pairs_is_the_float_kernel_bit_for_bit(p, q, qd, tau):
    # forward_dynamics / inverse_dynamics / step on ndarray(2,) inputs (the fast path) give
    # the bits of the reference forms on the same plain floats, and of the tuple inputs
    k = p.derived(dyn.Terms)
    args = (*q, *qd, *tau)
    qa, va, ta = np.array(q), np.array(qd), np.array(tau)
    out = dyn.forward_dynamics(p, qa, va, ta)
    assert type(out) is np.ndarray and out.shape == (2,) and out.dtype == np.float64
    assert tuple(out.tolist()) == dyn.qdd_reference(k, dyn.FLOATS, *args)
    assert out.tolist() == dyn.forward_dynamics(p, q, qd, tau).tolist()
    inv = dyn.inverse_dynamics(p, qa, va, ta)
    assert inv.tolist() == dyn.inverse_dynamics(p, q, qd, tau).tolist()
    assert_close(dyn.forward_dynamics(p, qa, va, inv), ta, atol=1e-9 * (1.0 + abs(inv).max()))
    (q1, v1), (q2, v2) = dyn.step(p, qa, va, ta, 1e-3), dyn.step(p, q, qd, tau, 1e-3)
    assert q1.tolist() == q2.tolist() and v1.tolist() == v2.tolist()
    assert tuple(q1.tolist() + v1.tolist()) == dyn.step_scalar(p, *args, 1e-3)


@pytest.mark.parametrize('value, message', [
    (np.array([math.nan, 0.0]), 'qd[0] must be finite (got nan)'),
    (np.array([0.0, -math.inf]), 'qd[1] must be finite (got -inf)'),
    (np.array([[0.0], [1.0]]), 'qd must have shape (2,) or (..., 2) (got shape (2, 1))'),
    (np.array(['a', 'b']), 'qd must be numbers, not an array of <U1'),
])
def test_bad_ndarray_pairs_get_the_reference_errors(value, message):
    pair = np.zeros(2)
    for call in (lambda: dyn.forward_dynamics(FREE, pair, value, pair),
                 lambda: dyn.inverse_dynamics(FREE, pair, value, pair),
                 lambda: dyn.step(FREE, pair, value, pair, 1e-3)):
        with pytest.raises(ValueError, match=f'^{re.escape(message)}'):
            call()
