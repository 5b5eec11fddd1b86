"""Core figures: arm2r's kinematics and dynamics vs Pinocchio and MuJoCo on the same 2R model.

Each function returns a list of :class:`report.Row`. A core module that is not importable yet
(or lacks a function) gives a row saying what is missing instead of a number.
"""

from __future__ import annotations

import importlib
import time

import numpy as np

import floors
import peers
import timing
from report import Row, Target

from arm2r.model import ArmParams

DT = 0.001
# One fixed, generic state (no singularity, non-zero velocities and torques) for per-call times.
Q = (0.3, 0.9)
QD = (0.5, -1.0)
TAU = (1.0, 2.0)
TARGET = (1.0, 0.5)  # reachable IK target (m)


def _module(name: str):
    try:
        return importlib.import_module(name), ''
    except Exception as err:  # noqa: BLE001 - reported as a row, the bench goes on
        return None, f'{name} not importable: {type(err).__name__}: {err}'


def _missing(section: str, name: str, unit: str, why: str, target: Target | None = None,
             better: str = 'lower') -> Row:
    return Row(section, name, unit, target=target, better=better, note=f'MISSING: {why}')


def _peer_namespace(p: ArmParams) -> dict:
    import mujoco
    import pinocchio as pin

    model, data, frame = peers.pinocchio_model(p)
    mj_model, mj_data = peers.mujoco_model(p, DT)
    mj_data.qpos[:] = Q
    mj_data.qvel[:] = QD
    mj_data.qfrc_applied[:] = TAU
    return {
        'pin': pin, 'model': model, 'data': data, 'frame': frame,
        'LWA': pin.LOCAL_WORLD_ALIGNED, 'mujoco': mujoco, 'mj_model': mj_model,
        'mj_data': mj_data, 'q': np.array(Q), 'qd': np.array(QD), 'tau': np.array(TAU),
        'p': p, 'floors': floors, 'dt': DT, 'q_t': Q, 'qd_t': QD, 'tau_t': TAU,
        'x': TARGET[0], 'y': TARGET[1]}


def scalar_rows(p: ArmParams, repeats: int = 15) -> list[Row]:
    """Per-call cost of one configuration: FK, Jacobian, IK, forward dynamics, one RK4 step.

    Many short repeats (20 ms each), interleaved, best kept: a busy spell of the shared
    machine then spoils some repeats of every timer instead of all repeats of one.
    """
    sec = 'core, scalar (per call)'
    ns = _peer_namespace(p)
    kin, kin_err = _module('arm2r.kinematics')
    dyn, dyn_err = _module('arm2r.dynamics')
    ns.update(kin=kin, dyn=dyn)
    rows: list[Row] = []

    def measure(stmts: dict[str, str]) -> dict[str, float]:
        return timing.side_by_side({k: timing.make_timer(s, ns) for k, s in stmts.items()},
                                   repeats=repeats, budget=0.02)

    # Forward kinematics.
    stmts = {'anchor': 'pin.framesForwardKinematics(model, data, q); data.oMf[frame].translation',
             'floor': 'floors.forward_kinematics(p, 0.3, 0.9)'}
    if kin is not None:
        stmts['ours'] = 'kin.forward_kinematics(p, q)'
        if hasattr(kin, 'forward_kinematics_scalar'):
            stmts['kernel'] = 'kin.forward_kinematics_scalar(p, 0.3, 0.9)'
    t = measure(stmts)
    rows.append(Row(
        sec, 'forward kinematics: forward_kinematics(p, q), q ndarray(2,)', 's',
        ours=t.get('ours'), anchor=t['anchor'],
        anchor_name='pin framesForwardKinematics + oMf', note=_notes(t, kin_err)))

    # Jacobian.
    stmts = {'anchor': 'pin.computeFrameJacobian(model, data, q, frame, LWA)',
             'floor': 'floors.jacobian(p, 0.3, 0.9)'}
    if kin is not None:
        stmts['ours'] = 'kin.jacobian(p, q)'
    t = measure(stmts)
    rows.append(Row(sec, 'Jacobian: jacobian(p, q)', 's', ours=t.get('ours'), anchor=t['anchor'],
                    anchor_name='pin computeFrameJacobian', note=_notes(t, kin_err)))

    # Inverse kinematics: no analytic IK in the peers; the anchor is the plain-Python floor.
    stmts = {'anchor': 'floors.inverse_kinematics(p, x, y)', 'noop': 'floors.noop(p, x, y)'}
    if kin is not None:
        stmts['ours'] = 'kin.inverse_kinematics(p, x, y)'
        if hasattr(kin, 'inverse_kinematics_scalar'):
            stmts['kernel'] = 'kin.inverse_kinematics_scalar(p, x, y)'
    t = measure(stmts)
    rows.append(Row(
        sec, 'IK: inverse_kinematics(p, x, y), both branches', 's', ours=t.get('ours'),
        anchor=t['anchor'], anchor_name='bare-Python 1-branch IK',
        target=Target('value', '<=', 2e-6, 'ours <= 2 us'), note=_notes(t, kin_err)))

    # Forward dynamics vs Pinocchio ABA.
    stmts = {'anchor': 'pin.aba(model, data, q, qd, tau)',
             'floor': 'floors.forward_dynamics(p, 0.3, 0.9, 0.5, -1.0, 1.0, 2.0)'}
    if dyn is not None:
        stmts['ours'] = 'dyn.forward_dynamics(p, q, qd, tau)'
        stmts['tuples'] = 'dyn.forward_dynamics(p, q_t, qd_t, tau_t)'
        if hasattr(dyn, 'forward_dynamics_scalar'):
            stmts['kernel'] = 'dyn.forward_dynamics_scalar(p, 0.3, 0.9, 0.5, -1.0, 1.0, 2.0)'
    t = measure(stmts)
    rows.append(Row(
        sec, 'forward dynamics: forward_dynamics(p, q, qd, tau), ndarray(2,)', 's',
        ours=t.get('ours'), anchor=t['anchor'], anchor_name='pin aba',
        target=Target('ratio', '<=', 0.7, 'ratio <= 0.7'), note=_notes(t, dyn_err)))
    kernel = t.pop('kernel', None)
    rows.append(Row(
        sec, 'forward dynamics kernel: forward_dynamics_scalar(p, 6 floats)', 's',
        ours=kernel, anchor=t['anchor'], anchor_name='pin aba',
        target=Target('ratio', '<=', 0.7, 'ratio <= 0.7'),
        note='' if kernel is not None else 'MISSING: arm2r.dynamics.forward_dynamics_scalar'))
    rows.append(_over_kernel_row(
        sec, 'forward dynamics: array API over its kernel, forward_dynamics(ndarray(2,) x 3) - '
        'forward_dynamics_scalar', t.get('ours'), kernel, 'forward_dynamics_scalar',
        Target('value', '<=', 0.3e-6, 'ours <= 0.3 us')))

    # One RK4 step vs MuJoCo mj_step (RK4 integrator, dt = 1 ms).
    stmts = {'anchor': 'mujoco.mj_step(mj_model, mj_data)',
             'floor': 'floors.rk4_step(p, 0.3, 0.9, 0.5, -1.0, 1.0, 2.0, dt)'}
    if dyn is not None:
        if hasattr(dyn, 'step_scalar'):
            stmts['ours'] = 'dyn.step_scalar(p, 0.3, 0.9, 0.5, -1.0, 1.0, 2.0, dt)'
        stmts['arrays'] = 'dyn.step(p, q, qd, tau, dt)'
        if hasattr(dyn, 'physics_step_scalar'):
            stmts['physics'] = 'dyn.physics_step_scalar(p, 0.3, 0.9, 0.5, -1.0, 1.0, 2.0, dt)'
    t = measure(stmts)
    rows.append(Row(
        sec, 'one RK4 step: step_scalar(p, q1, q2, qd1, qd2, tau1, tau2, dt)', 's',
        ours=t.get('ours'), anchor=t['anchor'], anchor_name='mj_step RK4',
        target=Target('ratio', '<=', 0.8, 'ratio <= 0.8'),
        note=_notes(t, dyn_err or ('' if 'ours' in t else 'arm2r.dynamics.step_scalar missing'),
                    arrays_label='step(p, q, qd, tau, dt) on ndarray(2,)')))
    rows.append(_over_kernel_row(
        sec, 'one RK4 step: array API over its kernel, step(ndarray(2,) x 3, dt) - step_scalar',
        t.get('arrays'), t.get('ours'), 'step_scalar'))
    return rows


def _over_kernel_row(sec: str, name: str, api: float | None, kernel: float | None,
                     kernel_name: str, target: Target | None = None) -> Row:
    """The argument handling of an array function: its per-call time minus its float kernel's,
    both from the same interleaved measurement (the kernel is the anchor)."""
    if api is None or kernel is None:
        return Row(sec, name, 's', target=target, note='MISSING: a function of the pair')
    return Row(sec, name, 's', ours=api - kernel, anchor=kernel,
               anchor_name=f'{kernel_name} (the kernel, same run)', target=target,
               note=f'array call {api * 1e6:.2f} us, kernel {kernel * 1e6:.2f} us')


def _notes(t: dict[str, float], missing: str, arrays_label: str = '') -> str:
    parts = []
    if missing:
        parts.append(f'MISSING: {missing}')
    labels = {'kernel': '*_scalar kernel', 'tuples': 'same with tuple inputs',
              'arrays': arrays_label or 'ndarray inputs', 'floor': 'bare-Python floor',
              'noop': 'no-op call of the same signature',
              'physics': 'physics_step_scalar (the simulator step: saturation, RK4, stops)'}
    for key, label in labels.items():
        if key in t:
            parts.append(f'{label} {t[key] * 1e6:.2f} us')
    return '; '.join(parts)


def mujoco_single_arm_step(p: ArmParams) -> dict[str, float]:
    """MuJoCo per-step cost of one arm: C loop (mj_step nstep) and one Python call per step."""
    import mujoco

    model, data = peers.mujoco_model(p, DT)
    data.qpos[:] = Q
    data.qvel[:] = QD
    data.qfrc_applied[:] = TAU
    n = 20000
    c_loop = timing.best_of(lambda: mujoco.mj_step(model, data, nstep=n), 5) / n
    step = mujoco.mj_step

    def python_loop() -> None:
        for _ in range(n):
            step(model, data)
    py_loop = timing.best_of(python_loop, 3) / n
    return {'c_loop': c_loop, 'python_loop': py_loop}


def batch_rows(p: ArmParams, sizes: tuple[int, ...] = (10 ** 4, 10 ** 6),
               ik_size: int = 10 ** 6) -> list[Row]:
    """Batch RK4 rollout per arm-step vs MuJoCo's single-arm step; batch IK solutions/s."""
    sec = 'core, batch'
    rows: list[Row] = []
    mj = mujoco_single_arm_step(p)
    dyn, dyn_err = _module('arm2r.dynamics')
    kin, kin_err = _module('arm2r.kinematics')
    rng = np.random.default_rng(7)
    for n in sizes:
        name = f'batch RK4 rollout, N = {n:.0e} arms: time per arm-step'
        target = Target('ratio', '<=', 1 / 20, 'throughput >= 20x MuJoCo (ratio <= 0.05)')
        if dyn is None:
            rows.append(_missing(sec, name, 's', dyn_err, target))
            continue
        q = rng.uniform(-np.pi, np.pi, (n, 2))
        qd = rng.uniform(-2.0, 2.0, (n, 2))
        tau = rng.uniform(-5.0, 5.0, (n, 2))
        steps = max(3, min(200, 2 * 10 ** 6 // n))

        def rollout(q=q, qd=qd, tau=tau, steps=steps):
            qq, vv = q, qd
            for _ in range(steps):
                qq, vv = dyn.step(p, qq, vv, tau, DT)
            return qq, vv
        rollout()  # warm-up (allocations, caches)
        per_arm_step = timing.best_of(rollout, 3) / (steps * n)
        rows.append(Row(
            sec, name, 's', ours=per_arm_step, anchor=mj['c_loop'],
            anchor_name='mj_step RK4, one arm, C loop', target=target,
            note=(f'{1 / per_arm_step:.3g} arm-steps/s; {steps} steps per rollout; vs MuJoCo '
                  f'one Python call per step ({mj["python_loop"] * 1e6:.2f} us): ratio '
                  f'{per_arm_step / mj["python_loop"]:.3g}')))
    name = f'batch IK, {ik_size:.0e} targets: solutions/s'
    target = Target('value', '>=', 2e7, 'ours >= 2e7/s')
    if kin is None:
        rows.append(_missing(sec, name, '1/s', kin_err, target, better='higher'))
        return rows
    radius = rng.uniform(p.reach_min, p.reach_max, ik_size)
    angle = rng.uniform(-np.pi, np.pi, ik_size)
    x = radius * np.cos(angle)
    y = radius * np.sin(angle)
    kin.inverse_kinematics(p, x[:1000], y[:1000])
    t_batch = timing.best_of(lambda: kin.inverse_kinematics(p, x, y), 3)
    t0 = time.perf_counter()
    for i in range(2000):
        kin.inverse_kinematics(p, float(x[i]), float(y[i]))
    t_scalar = (time.perf_counter() - t0) / 2000
    rows.append(Row(sec, name, '1/s', ours=ik_size / t_batch, anchor=1 / t_scalar,
                    anchor_name='ours, scalar calls in a loop', better='higher', target=target,
                    note=f'{t_batch * 1e3:.1f} ms per batch of {ik_size:.0e}'))
    return rows
