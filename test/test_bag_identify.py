"""`bag identify` (arm2r.bag.identify) on the shipped excitation bag and on refused bags.

The truth is the simulated arm stored in the bag's scenario record (the dynamics node's
parameters), through the base-parameter definitions of docs/derivation.md section 8 written
out by hand here; the estimator sees only the joint states and efforts.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from arm2r.bag.identify import (
    applied_torque, known_arm, params_yaml, read_joint_states, run_identify, validate,
)
from arm2r.bag.mcap_io import BagError, BagWriter
from arm2r.identification import base_parameters, identify

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'excitation.mcap'
#: The arm of arm2r.scenarios' excitation scenario, as stated in its issue: non-uniform links,
#: friction on (the test checks the bag's stored parameters against it).
TRUE_ARM = {'m1': 1.4, 'm2': 0.9, 'r1': 0.42, 'r2': 0.33, 'I1': 0.15, 'I2': 0.035,
            'b1': 0.3, 'b2': 0.15, 'fc1': 0.4, 'fc2': 0.2}
ARM_NAMES = ['l1', 'l2', 'm1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2']


def _truth() -> np.ndarray:
    """(a1, a2, a3, kg1, kg2, b1, b2, fc1, fc2) of the arm the bag's simulator ran."""
    import json

    from arm2r.bag import BagReader

    reader = BagReader(BAG)
    for _ in reader.messages():
        pass
    v = json.loads(reader.metadata['arm2r.scenario']['parameters'])['dynamics']
    l1, m1, m2, r1, r2, i1, i2 = (v[k] for k in ('l1', 'm1', 'm2', 'r1', 'r2', 'I1', 'I2'))
    assert min(r1, r2, i1, i2) > 0.0  # not the uniform-rod defaults
    a3 = i2 + m2 * r2 ** 2
    return np.array([i1 + m1 * r1 ** 2 + m2 * l1 ** 2 + a3, m2 * l1 * r2, a3,
                     m1 * r1 + m2 * l1, m2 * r2, v['b1'], v['b2'], v['fc1'], v['fc2']])


@pytest.fixture(scope='module')
def bag_data():
    samples = read_joint_states(BAG)
    known = known_arm(samples)
    t, q, qd, tau, held = applied_torque(samples)
    result = identify(known, t, q, qd, tau, effort_hold=held)
    return samples, known, (t, q, qd, tau), result


def test_excitation_bag_every_base_parameter_within_1_percent(bag_data):
    samples, known, _, result = bag_data
    truth = _truth()
    assert np.all(truth > 0.0)  # friction on: every parameter has a relative error
    rel = np.abs(result.theta - truth) / truth
    assert np.all(rel < 0.01), dict(zip(result.names, rel.round(5), strict=True))
    # the estimator got the known lengths and gravity from the bag, not the truth's masses
    assert (known.m1, known.m2) == (1.0, 0.8)
    torque_range = np.ptp(samples.effort, axis=0)
    assert np.all(np.array(result.residual_rms) < 1e-3 * torque_range)


def test_excitation_stays_inside_the_joint_and_effort_limits(bag_data):
    samples, known, _, _ = bag_data
    assert np.all(np.abs(samples.effort) < 0.8 * np.array([known.tau1_max, known.tau2_max]))
    assert np.all(samples.q[:, 1] > known.q2_min) and np.all(samples.q[:, 1] < known.q2_max)
    assert np.all(np.ptp(samples.q, axis=0) > 1.5)  # both joints move far (rad)


def test_resimulation_with_the_truth_reproduces_the_bag_and_identified_beats_default(bag_data):
    from arm2r.params import arm_params_from_values

    samples, known, (t, q, qd, tau), result = bag_data
    truth = _truth()
    true_arm = arm_params_from_values(TRUE_ARM)
    assert np.allclose(base_parameters(true_arm), truth, rtol=1e-12)  # the arm of the bag
    exact = validate(true_arm, t, q, qd, tau)
    # the same RK4 steps the simulator took: nothing but rounding differs
    assert exact.q_max < 1e-9 and exact.qd_max < 1e-7
    identified = validate(result.arm_params, t, q, qd, tau)
    default = validate(known, t, q, qd, tau)
    assert identified.q_rms < 1e-2
    assert default.q_rms > 10.0 * identified.q_rms


def _identified_values(tmp_path, bag_data) -> dict:
    _, _, _, result = bag_data
    path = tmp_path / 'identified.yaml'
    path.write_text(params_yaml(result.arm_params, 'test'))
    loaded = yaml.safe_load(path.read_text())
    return loaded['/**']['ros__parameters']


def test_written_yaml_passes_every_node_parameter_check(tmp_path, bag_data):
    from arm2r.controller import ControllerConfig
    from arm2r.params import ARM_PARAMETERS, check_values
    from arm2r.simulator import DynamicsConfig

    values = _identified_values(tmp_path, bag_data)
    assert sorted(values) == sorted(ARM_NAMES)
    assert all(isinstance(v, float) for v in values.values())
    check_values(ARM_PARAMETERS, values)
    config = DynamicsConfig.from_values(values)
    assert config.arm.m2 == values['m2'] and config.arm.fc1 == values['fc1']
    ControllerConfig.from_values(values)


def _hold_error_mm(controller_values: dict, hold_s: float = 15.0) -> float:
    """Largest end-effector distance (mm) from the start over the last 3 s of a gravity hold:
    the true arm simulated in lockstep with the controller (core classes, in process)."""
    from arm2r.controller import ControllerConfig, TorqueController
    from arm2r.simulator import DynamicsConfig, Simulator
    from helpers import fk_by_hand

    sim = Simulator(DynamicsConfig.from_values({**TRUE_ARM, 'lockstep': True,
                                                'initial_positions': [0.3, 0.9]}))
    ctrl = TorqueController(ControllerConfig.from_values(controller_values))
    start = fk_by_hand(1.0, 0.8, (sim.q1, sim.q2))
    worst = 0.0
    while sim.t_ns < hold_s * 1e9:
        tau = ctrl.on_joint_state(sim.t_ns, (sim.q1, sim.q2), (sim.qd1, sim.qd2))
        assert sim.command(*tau, answers_ns=sim.t_ns)
        if sim.t_ns > (hold_s - 3.0) * 1e9:
            x, y = fk_by_hand(1.0, 0.8, (sim.q1, sim.q2))
            worst = max(worst, 1e3 * math.hypot(x - start[0], y - start[1]))
    return worst


def test_gravity_hold_with_the_identified_parameters_within_0_1_mm(tmp_path, bag_data):
    identified = _hold_error_mm(_identified_values(tmp_path, bag_data))
    default = _hold_error_mm({})
    print(f'hold error: identified {identified:.4g} mm, default {default:.4g} mm')
    assert identified < 0.1
    assert default > 1.0  # the default model's gravity is off by ~15 %: the hold sags


def test_nodes_load_the_written_yaml(ros_context, tmp_path, bag_data):
    from arm2r.ros.bringup import config_file
    from arm2r.ros.dynamics_node import DynamicsNode
    from arm2r.ros.torque_controller_node import TorqueControllerNode

    values = _identified_values(tmp_path, bag_data)
    args = ['--ros-args', '--params-file', str(config_file()), '--params-file',
            str(tmp_path / 'identified.yaml')]
    for cls in (DynamicsNode, TorqueControllerNode):
        node = cls(context=ros_context, cli_args=args)
        try:
            got = {n: node.get_parameter(n).value for n in ARM_NAMES}
        finally:
            node.destroy_node()
        assert got == values


def test_cli_prints_the_estimate_and_writes_yaml_and_plot(tmp_path):
    out, png = tmp_path / 'id.yaml', tmp_path / 'id.png'
    result = subprocess.run([sys.executable, '-m', 'arm2r.bag.cli', 'identify', str(BAG),
                             '-o', str(out), '--plot', str(png)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    text = result.stdout
    for word in ('a1', 'a2', 'a3', 'kg1', 'kg2', 'b1', 'b2', 'fc1', 'fc2', '+-',
                 'condition number', 'torque residual RMS', 're-simulated with the identified'):
        assert word in text, word
    assert sorted(yaml.safe_load(out.read_text())['/**']['ros__parameters']) == sorted(ARM_NAMES)
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


# --------------------------------------------------------------------------- refusals

def _write_bag(path, t, q, qd, effort, topic='/joint_states'):
    """A bag of JointStates: t (N,) s, q/qd/effort (N, 2) or None for an empty field."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    with BagWriter(str(path)) as bag:
        bag.add_channel(topic, 'sensor_msgs/msg/JointState')
        for k, tk in enumerate(t):
            msg = JointState()
            ns = round(tk * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            msg.name = ['joint1', 'joint2']
            msg.position = [float(x) for x in q[k]]
            msg.velocity = [] if qd is None else [float(x) for x in qd[k]]
            msg.effort = [] if effort is None else [float(x) for x in effort[k]]
            bag.write(topic, serialize_message(msg), ns)
    return path


def _joint1_only(n=1000, dt=0.01):
    """Joint 1 swinging, joint 2 held still at 0.5 rad; efforts of the inverse dynamics."""
    from arm2r.dynamics import inverse_dynamics
    from arm2r.model import ArmParams

    t = np.arange(n) * dt
    w = 2.0 * math.pi * 0.4
    q = np.stack((0.3 + 0.8 * np.sin(w * t), np.full(n, 0.5)), axis=-1)
    qd = np.stack((0.8 * w * np.cos(w * t), np.zeros(n)), axis=-1)
    qdd = np.stack((-0.8 * w * w * np.sin(w * t), np.zeros(n)), axis=-1)
    return t, q, qd, inverse_dynamics(ArmParams(), q, qd, qdd)


def test_no_motion_in_joint_2_is_refused_naming_what_is_not_excited(tmp_path):
    path = _write_bag(tmp_path / 'j1.mcap', *_joint1_only())
    with pytest.raises(BagError) as err:
        run_identify(path)
    text = str(err.value)
    assert 'does not excite b2, fc2' in text and 'joint 2 does not move' in text


def test_missing_efforts_and_velocities_are_refused(tmp_path):
    t, q, qd, effort = _joint1_only(100)
    with pytest.raises(BagError, match='0 effort values .*no effort'):
        run_identify(_write_bag(tmp_path / 'e.mcap', t, q, qd, None))
    with pytest.raises(BagError, match='0 velocity values .*no velocity'):
        run_identify(_write_bag(tmp_path / 'v.mcap', t, q, None, effort))


def test_too_short_no_topic_and_zero_effort_are_refused(tmp_path):
    t, q, qd, effort = _joint1_only(10)
    with pytest.raises(BagError, match='too few samples'):
        run_identify(_write_bag(tmp_path / 's.mcap', t, q, qd, effort))
    with pytest.raises(BagError, match=r'no messages on /states .*topics: /joint_states'):
        run_identify(tmp_path / 's.mcap', topic='states')
    with pytest.raises(BagError, match='every effort .* is zero'):
        run_identify(ROOT / 'bags' / 'free_fall.mcap')


def test_cli_refusal_is_one_line_exit_1(tmp_path):
    path = _write_bag(tmp_path / 'j1.mcap', *_joint1_only())
    result = subprocess.run([sys.executable, '-m', 'arm2r.bag.cli', 'identify', str(path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('bag identify: error: '), result.stderr
    assert 'b2, fc2' in lines[0] and not result.stdout


def test_noisy_bag_within_5_percent_and_errors_within_3_sigma(bag_data):
    """Issue 14's second bar: position noise 1e-4 rad and effort noise 1 % of each joint's
    range added to the bag's samples (the velocities as recorded, as in test_identification):
    every base parameter within 5 % and within 3 reported standard errors of the truth.

    The bar rests on the excitation (arm2r.scenarios.EXCITATION: 60 s of a periodic series
    with a torque range of 18 N m on joint 1); the former 30 s series (36 N m) gave b1 12 % and
    fc1 6 % off with this seed, standard errors 4.8 % and 2.8 %. The standard errors must also
    be small enough to mean something: each below 1.5 % of its parameter."""
    samples, known, (t, q, qd, tau), _ = bag_data
    rng = np.random.default_rng(14)
    q_noisy = q + rng.normal(0.0, 1e-4, q.shape)
    tau_noisy = tau + rng.normal(0.0, 1.0, tau.shape) * 0.01 * np.ptp(samples.effort, axis=0)
    result = identify(known, t, q_noisy, qd, tau_noisy, effort_hold=True)
    truth = _truth()
    error = result.theta - truth
    named = dict(zip(result.names, (error / truth).round(4), strict=True))
    assert np.all(np.abs(error) < 0.05 * truth), named
    assert np.all(np.abs(error) < 3.0 * result.standard_errors), (
        dict(zip(result.names, (error / result.standard_errors).round(2), strict=True)))
    assert np.all(result.standard_errors < 0.015 * truth), result.standard_errors / truth


def test_known_masses_give_the_true_centres_of_mass_and_inertias(tmp_path):
    out = tmp_path / 'm.yaml'
    run_identify(BAG, output=str(out), masses=(TRUE_ARM['m1'], TRUE_ARM['m2']))
    values = yaml.safe_load(out.read_text())['/**']['ros__parameters']
    for name in ('m1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2'):
        assert abs(values[name] - TRUE_ARM[name]) < 0.02 * TRUE_ARM[name], name


def test_rosbag2_directory_is_read_through_its_one_mcap_file(tmp_path):
    import shutil

    bag_dir = tmp_path / 'run'
    bag_dir.mkdir()
    shutil.copy(BAG, bag_dir / 'run_0.mcap')
    (bag_dir / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    assert len(read_joint_states(bag_dir).t) == len(read_joint_states(BAG).t)
    shutil.copy(BAG, bag_dir / 'run_1.mcap')
    with pytest.raises(BagError, match='2 .mcap files'):
        read_joint_states(bag_dir)
