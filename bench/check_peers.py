"""Do arm2r and the peer engines compute the same physics? Prints max differences.

Our evidence that the benchmark compares like with like, and an independent check of the core:
Pinocchio (ABA, frame kinematics/Jacobian) and MuJoCo (mj_forward, RK4 mj_step) evaluate the
same 2R arm (bench/peers.py) at random states, for the default ArmParams and a few random ones
(other lengths, masses, COMs, inertias, gravity directions). Differences are
``|ours - theirs| / max(1, |theirs|)`` (absolute for values of order 1, relative above).

Run: .venv/bin/python bench/check_peers.py [--states N]  (exit code 1 if a tolerance is missed)
Not part of ``make test``: the peers are bench-only dependencies.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(1, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import floors  # noqa: E402
import peers  # noqa: E402

from arm2r.model import ArmParams  # noqa: E402

DT = 0.001

#: Agreement required (scaled difference, see module docstring).
TOLERANCES = {
    'forward dynamics vs pinocchio aba': 1e-10,
    'forward dynamics vs mujoco mj_forward qacc': 1e-10,
    'inverse dynamics vs pinocchio rnea': 1e-10,
    'mass matrix vs pinocchio crba': 1e-12,
    'one RK4 step (step_scalar) vs mujoco mj_step RK4': 1e-9,
    'one RK4 step (step, one state) vs mujoco mj_step RK4': 1e-9,
    'batch RK4 step (step, (N,2)) vs mujoco mj_step RK4': 1e-9,
    'forward kinematics vs pinocchio frame placement': 1e-12,
    'Jacobian vs pinocchio frame Jacobian': 1e-12,
    'IK: pinocchio FK of both branches vs target': 1e-9,
    'bench floor forward dynamics vs pinocchio aba': 1e-10,
    'bench floor RK4 step vs mujoco mj_step RK4': 1e-9,
}


def random_params(rng: np.random.Generator) -> ArmParams:
    l1, l2 = rng.uniform(0.2, 2.0, 2)
    m1, m2 = rng.uniform(0.1, 5.0, 2)
    angle = rng.uniform(-math.pi, math.pi)
    g = rng.uniform(0.0, 20.0)
    return ArmParams(
        l1=float(l1), l2=float(l2), m1=float(m1), m2=float(m2),
        r1=float(rng.uniform(0.0, l1)), r2=float(rng.uniform(0.0, l2)),
        I1=float(rng.uniform(0.001, 0.5)), I2=float(rng.uniform(0.001, 0.5)),
        gravity=(g * math.cos(angle), g * math.sin(angle)))


def _scaled(ours, theirs) -> float:
    ours = np.asarray(ours, dtype=float)
    theirs = np.asarray(theirs, dtype=float)
    return float(np.max(np.abs(ours - theirs) / np.maximum(1.0, np.abs(theirs))))


def _module(name: str):
    try:
        return importlib.import_module(name)
    except Exception:  # noqa: BLE001 - the check reports what it could not run
        return None


def agreement(params: list[ArmParams], n_states: int, seed: int = 1) -> dict[str, float | None]:
    """Max scaled difference per check over all params x states; None = could not run."""
    import pinocchio as pin

    kin = _module('arm2r.kinematics')
    dyn = _module('arm2r.dynamics')
    worst: dict[str, float | None] = dict.fromkeys(TOLERANCES, 0.0)

    def record(name: str, value: float) -> None:
        if worst[name] is not None:
            worst[name] = max(worst[name], value)

    rng = np.random.default_rng(seed)
    for p in params:
        model, data, frame = peers.pinocchio_model(p)
        mj_model, mj_data = peers.mujoco_model(p, DT)
        qs = rng.uniform(-math.pi, math.pi, (n_states, 2))
        qds = rng.uniform(-5.0, 5.0, (n_states, 2))
        taus = rng.uniform(-20.0, 20.0, (n_states, 2))
        mj_next = np.empty((n_states, 4))
        for i in range(n_states):
            q, qd, tau = qs[i], qds[i], taus[i]
            qdd_pin = pin.aba(model, data, q, qd, tau).copy()
            qn, qdn = peers.mujoco_rk4_step(mj_model, mj_data, q, qd, tau)
            mj_next[i, :2], mj_next[i, 2:] = qn, qdn
            record('bench floor forward dynamics vs pinocchio aba',
                   _scaled(floors.forward_dynamics(p, *q, *qd, *tau), qdd_pin))
            record('bench floor RK4 step vs mujoco mj_step RK4',
                   _scaled(floors.rk4_step(p, *q, *qd, *tau, DT), mj_next[i]))
            if dyn is not None:
                record('forward dynamics vs pinocchio aba',
                       _scaled(dyn.forward_dynamics(p, q, qd, tau), qdd_pin))
                record('forward dynamics vs mujoco mj_forward qacc',
                       _scaled(dyn.forward_dynamics(p, q, qd, tau),
                               peers.mujoco_forward_dynamics(mj_model, mj_data, q, qd, tau)))
                qdd = rng.uniform(-50.0, 50.0, 2)
                record('inverse dynamics vs pinocchio rnea',
                       _scaled(dyn.inverse_dynamics(p, q, qd, qdd),
                               pin.rnea(model, data, q, qd, qdd)))
                record('mass matrix vs pinocchio crba',
                       _scaled(dyn.mass_matrix(p, q), _symmetric_crba(pin, model, data, q)))
                if hasattr(dyn, 'step_scalar'):
                    record('one RK4 step (step_scalar) vs mujoco mj_step RK4',
                           _scaled(dyn.step_scalar(p, *q, *qd, *tau, DT), mj_next[i]))
                else:
                    worst['one RK4 step (step_scalar) vs mujoco mj_step RK4'] = None
                q1, qd1 = dyn.step(p, q, qd, tau, DT)
                record('one RK4 step (step, one state) vs mujoco mj_step RK4',
                       _scaled(np.concatenate([q1, qd1]), mj_next[i]))
            if kin is not None:
                pin.framesForwardKinematics(model, data, q)
                record('forward kinematics vs pinocchio frame placement',
                       _scaled(kin.forward_kinematics(p, q), data.oMf[frame].translation[:2]))
                jac = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
                record('Jacobian vs pinocchio frame Jacobian',
                       _scaled(kin.jacobian(p, q), jac[:2, :]))
                # A reachable target: the end effector of a random configuration.
                target = data.oMf[frame].translation[:2].copy()
                sol = kin.inverse_kinematics(p, float(target[0]), float(target[1]))
                if not bool(sol.reachable):
                    record('IK: pinocchio FK of both branches vs target', math.inf)
                for branch in (sol.elbow_up, sol.elbow_down):
                    pin.framesForwardKinematics(model, data, np.asarray(branch, dtype=float))
                    record('IK: pinocchio FK of both branches vs target',
                           _scaled(data.oMf[frame].translation[:2], target))
        if dyn is not None:
            qn, qdn = dyn.step(p, qs, qds, taus, DT)
            record('batch RK4 step (step, (N,2)) vs mujoco mj_step RK4',
                   _scaled(np.concatenate([qn, qdn], axis=1), mj_next))
    if dyn is None:
        for name in TOLERANCES:
            if not name.startswith(('bench floor', 'forward kin', 'Jacobian', 'IK')):
                worst[name] = None
    if kin is None:
        for name in ('forward kinematics vs pinocchio frame placement',
                     'Jacobian vs pinocchio frame Jacobian',
                     'IK: pinocchio FK of both branches vs target'):
            worst[name] = None
    return worst


def _symmetric_crba(pin, model, data, q) -> np.ndarray:
    m = pin.crba(model, data, q).copy()
    # crba fills the upper triangle only.
    return np.triu(m) + np.triu(m, 1).T


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--states', type=int, default=2000, help='random states per model')
    parser.add_argument('--models', type=int, default=5, help='random ArmParams besides default')
    args = parser.parse_args(argv)
    import mujoco
    import pinocchio

    rng = np.random.default_rng(2024)
    params = [ArmParams()] + [random_params(rng) for _ in range(args.models)]
    print(f'pinocchio {pinocchio.__version__}, mujoco {mujoco.__version__}; '
          f'{len(params)} models x {args.states} random states')
    worst = agreement(params, args.states)
    failed = False
    for name, value in worst.items():
        tol = TOLERANCES[name]
        if value is None:
            status = 'NOT RUN (arm2r function missing)'
        elif value <= tol:
            status = 'ok'
        else:
            status, failed = 'FAILED', True
        shown = '-' if value is None else f'{value:.2e}'
        print(f'{name:55s} max diff {shown:>9s}  (tolerance {tol:.0e})  {status}')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
