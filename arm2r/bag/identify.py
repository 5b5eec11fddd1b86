"""``bag identify``: the base dynamic parameters of the arm from a joint_states bag.

ROS-free apart from the CDR decoding (``rclpy.serialization``, imported inside
:func:`read_joint_states`). Reads ``sensor_msgs/JointState`` samples with
:mod:`arm2r.bag.mcap_io`, estimates the base parameters with :func:`arm2r.identification.identify`,
re-simulates the recorded torques with the identified model (:func:`validate`), writes a
parameter file the nodes load as is (:func:`params_yaml`) and optionally plots the filtered
measured vs predicted torque (:func:`plot_torques`).

Conventions: relative joint angles (rad), rad/s, N m, header stamps in integer ns (sim time).
The effort of a sample is, by default (``effort='period'``), the torque applied over the
period that ENDED at its stamp, as arm2r's simulator publishes it (docs/NODES.md#dynamics);
``effort='sample'`` takes it as the effort at the stamp, linear between samples (a measured
current). Only the joint order of the first message is used; every message must name the
same two joints.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from arm2r import dynamics
from arm2r.bag.mcap_io import BagError, BagReader
from arm2r.identification import IdentificationResult, identify
from arm2r.model import ArmParams

JOINT_STATE = 'sensor_msgs/msg/JointState'
#: The arm parameters the written file sets (arm2r.params.ARM_PARAMETERS names); gravity, the
#: joint and effort limits stay the user's.
WRITTEN = ('l1', 'l2', 'm1', 'm2', 'r1', 'r2', 'I1', 'I2', 'b1', 'b2', 'fc1', 'fc2')
#: Known quantities taken from a scenario bag's stored dynamics parameters when present.
_KNOWN = ('l1', 'l2', 'gravity', 'q1_min', 'q1_max', 'q2_min', 'q2_max', 'tau1_max',
          'tau2_max')
EFFORT_MODELS = ('period', 'sample')


@dataclass(frozen=True)
class JointSamples:
    """Joint states of one topic: ``t`` (N,) s from the first stamp, ``q``, ``qd``,
    ``effort`` (N, 2) rad, rad/s, N m; ``names`` the joint order; ``known`` the arm
    parameters a scenario bag stores (lengths, gravity, limits; {} otherwise)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    names: tuple[str, str]
    known: dict


def _known_parameters(reader: BagReader) -> dict:
    raw = reader.metadata.get('arm2r.scenario', {}).get('parameters')
    if not raw:
        return {}
    try:
        values = json.loads(raw).get('dynamics', {})
    except (ValueError, AttributeError):
        return {}
    return {k: values[k] for k in _KNOWN if k in values}


def bag_file(path: str | os.PathLike) -> str:
    """``path``, or the one ``.mcap`` file of a rosbag2 bag directory (``metadata.yaml`` +
    one storage file); BagError for a directory of none or several (a split bag)."""
    if not os.path.isdir(path):
        return str(path)
    files = sorted(f for f in os.listdir(path) if f.endswith('.mcap'))
    if len(files) != 1:
        raise BagError(f'{path} is a directory with {len(files)} .mcap files (need one: '
                       'a split bag is not supported)')
    return os.path.join(str(path), files[0])


def read_joint_states(path: str | os.PathLike, topic: str = 'joint_states') -> JointSamples:
    """The JointState samples of ``topic`` ('/' added) in ``path``; BagError with one line if
    the topic is missing, a message lacks two velocities or efforts, or stamps go back."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    topic = '/' + topic.lstrip('/')
    path = bag_file(path)
    try:
        reader = BagReader(path)
    except OSError as exc:
        raise BagError(f'cannot read {path}: {exc.strerror or exc}') from None
    stamps, rows = [], []
    names: tuple[str, ...] | None = None
    found_types = {}
    for channel, _, _, data in reader.messages():
        found_types[channel.topic] = channel.type_name
        if channel.topic != topic:
            continue
        if channel.type_name != JOINT_STATE:
            raise BagError(f'{topic} in {path} is {channel.type_name}, not {JOINT_STATE}')
        msg = deserialize_message(data, JointState)
        index = len(stamps)
        if names is None:
            names = tuple(msg.name)
            if len(names) != 2:
                raise BagError(f'{topic}: message 0 names {len(names)} joints (need 2)')
        order = [list(msg.name).index(n) if n in msg.name else -1 for n in names]
        if -1 in order or len(msg.name) != 2:
            raise BagError(f'{topic}: message {index} names {list(msg.name)[:4]}, not '
                           f'{list(names)}')
        for field in ('position', 'velocity', 'effort'):
            if len(getattr(msg, field)) != 2:
                raise BagError(f'{topic}: message {index} has {len(getattr(msg, field))} '
                               f'{field} values (need 2): no {field}, cannot identify')
        stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        rows.append([getattr(msg, f)[i] for f in ('position', 'velocity', 'effort')
                     for i in order])
    if reader.error:
        raise BagError(f'{path}: {reader.error}')
    if not stamps:
        have = ', '.join(sorted(found_types)) or 'none'
        raise BagError(f'no messages on {topic} in {path} (topics: {have})')
    ns = np.array(stamps, dtype=np.int64)
    back = np.flatnonzero(np.diff(ns) <= 0)
    if back.size:
        raise BagError(f'{topic}: stamps do not increase at message {int(back[0]) + 1} '
                       '(a reset or a second source?): record one continuous run')
    data = np.array(rows, dtype=float)
    if not np.all(np.isfinite(data)):
        raise BagError(f'{topic}: non-finite position, velocity or effort')
    return JointSamples((ns - ns[0]) * 1e-9, data[:, 0:2], data[:, 2:4], data[:, 4:6],
                        names, _known_parameters(reader))


def known_arm(samples: JointSamples, l1: float | None = None,
              l2: float | None = None) -> ArmParams:
    """What identification takes as known: lengths, gravity and limits from the command line,
    else from the bag's scenario record, else the defaults of config/arm2r.yaml."""
    from arm2r.params import arm_params_from_values

    values = dict(samples.known)
    if l1 is not None:
        values['l1'] = l1
    if l2 is not None:
        values['l2'] = l2
    try:
        return arm_params_from_values(values)
    except ValueError as exc:
        raise BagError(str(exc)) from None


def applied_torque(samples: JointSamples, effort: str = 'period'):
    """``(t, q, qd, tau, held)`` for :func:`identify`: with ``effort='period'`` the torque
    held from sample k to k+1 is the effort published at k+1 (the last sample is dropped);
    with ``'sample'`` the efforts as recorded, linear between samples."""
    if effort not in EFFORT_MODELS:
        raise BagError(f'--effort must be one of {", ".join(EFFORT_MODELS)} (got {effort!r})')
    if effort == 'sample':
        return samples.t, samples.q, samples.qd, samples.effort, False
    return samples.t[:-1], samples.q[:-1], samples.qd[:-1], samples.effort[1:], True


@dataclass(frozen=True)
class Validation:
    """Re-simulation of the recorded torques: from the recorded state at the start of every
    ``window`` seconds, :func:`arm2r.dynamics.simulate` runs the held torques to the window's
    end; ``q_max``/``q_rms`` (rad) and ``qd_max``/``qd_rms`` (rad/s) over every sample."""

    window: float
    windows: int
    q_max: float
    q_rms: float
    qd_max: float
    qd_rms: float


def validate(params: ArmParams, t, q, qd, tau, window: float = 1.0,
             physics_dt: float = 1e-3) -> Validation:
    """Re-simulate ``tau`` (held from sample k to k+1, N m) with ``params`` in windows of
    ``window`` s from the recorded state; the joint-state error against ``q``, ``qd``.

    Windows, because an open-loop replay of a pendulum over tens of seconds amplifies any
    difference (even rounding) without bound; each step of ``h_k`` is split into
    ``ceil(h_k / physics_dt)`` RK4 steps (the simulator's physics step, 1 ms by default).
    """
    t, q, qd, tau = (np.asarray(a, float) for a in (t, q, qd, tau))
    err_q, err_qd = [], []
    start, windows = 0, 0
    while start < len(t) - 1:
        stop = int(np.searchsorted(t, t[start] + window - 1e-12, side='right'))
        stop = min(max(stop, start + 2), len(t))
        state_q, state_qd = q[start], qd[start]
        for k in range(start, stop - 1):
            h = t[k + 1] - t[k]
            n = max(1, math.ceil(h / physics_dt - 1e-9))
            qs, qds = dynamics.simulate(params, state_q, state_qd, tau[k], h / n, n)
            state_q, state_qd = qs[-1], qds[-1]
            err_q.append(state_q - q[k + 1])
            err_qd.append(state_qd - qd[k + 1])
        windows += 1
        start = stop - 1
    eq, eqd = np.abs(np.array(err_q)), np.abs(np.array(err_qd))
    return Validation(window, windows, float(eq.max()), float(np.sqrt(np.mean(eq ** 2))),
                      float(eqd.max()), float(np.sqrt(np.mean(eqd ** 2))))


def params_yaml(params: ArmParams, header: str = '') -> str:
    """A ``--params-file`` for every node: ``/**: ros__parameters:`` with :data:`WRITTEN`."""
    lines = [f'# {line}' for line in header.splitlines()]
    lines += ['/**:', '  ros__parameters:']
    lines += [f'    {name}: {float(getattr(params, name))!r}' for name in WRITTEN]
    return '\n'.join(lines) + '\n'


def report(result: IdentificationResult, identified: Validation | None = None,
           baseline: Validation | None = None) -> str:
    """The printed summary: base parameters with standard errors, condition number, torque
    residual per joint, warnings, and the re-simulation errors with the identified model and
    with the model known before (``baseline``: the defaults of config/arm2r.yaml)."""
    lines = ['base parameters (value +- standard error):']
    for name, value, se in zip(result.names, result.theta, result.standard_errors, strict=True):
        rel = f'{100.0 * se / abs(value):.3g} %' if value != 0.0 else '-'
        lines.append(f'  {name:4s} {value:14.8g} +- {se:.3g}  ({rel})')
    lines.append(f'condition number {result.condition_number:.4g} ({result.samples} samples)')
    lines.append('torque residual RMS (filtered): joint 1 {:.4g} N m, joint 2 {:.4g} N m'
                 .format(*result.residual_rms))
    p = result.arm_params
    lines.append('physical parameters: ' + ', '.join(
        f'{n} {float(getattr(p, n)):.6g}' for n in WRITTEN[2:]))
    for label, v in (('the identified model', identified),
                     ('the default model (config/arm2r.yaml)', baseline)):
        if v is not None:
            lines.append(f're-simulated with {label} ({v.windows} windows of '
                         f'{v.window:g} s): |q| max {v.q_max:.3g} rad (RMS {v.q_rms:.3g}), '
                         f'|qd| max {v.qd_max:.3g} rad/s (RMS {v.qd_rms:.3g})')
    lines += [f'warning: {w}' for w in result.warnings]
    return '\n'.join(lines)


def plot_torques(path: str | os.PathLike, result: IdentificationResult, t, q, qd, tau,
                 held: bool, bandwidth: float, known: ArmParams) -> str:
    """Filtered measured vs predicted torque per joint to the PNG ``path``; the line to print
    (a clear one if matplotlib is not installed)."""
    try:
        import matplotlib
    except ImportError:
        return f'bag identify: matplotlib is not installed, no plot written ({path})'
    matplotlib.use('Agg')
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from arm2r.identification import filtered_regression

    yf, tf = filtered_regression(known, t, q, qd, tau, bandwidth, held)
    predicted = yf @ result.theta
    fig = Figure(figsize=(9, 6))
    FigureCanvasAgg(fig)
    for j in (0, 1):
        ax = fig.add_subplot(2, 1, j + 1)
        ax.plot(t, tf[:, j], label='measured (filtered)', lw=1.5)
        ax.plot(t, predicted[:, j], '--', label='predicted Yf theta', lw=1.0)
        ax.plot(t, tf[:, j] - predicted[:, j], label='residual', lw=0.8)
        ax.set_ylabel(f'tau{j + 1} (N m)')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    ax.set_xlabel('t (s)')
    fig.suptitle(f'torque, both sides filtered by w^2/(s+w)^2, w = {bandwidth:g} rad/s')
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise BagError(f'cannot write {path}: {exc.strerror or exc}') from None
    return f'bag identify: wrote {path}'


def run_identify(path, topic: str = 'joint_states', output: str | None = None,
                 masses: Sequence[float] | None = None, plot: str | None = None,
                 bandwidth: float = 20.0, effort: str = 'period', window: float = 1.0,
                 l1: float | None = None, l2: float | None = None) -> tuple[str, ...]:
    """Everything ``bag identify`` does; returns the lines to print. BagError for every
    refusal (no topic, no velocities or efforts, too short, not exciting enough)."""
    samples = read_joint_states(path, topic)
    known = known_arm(samples, l1, l2)
    t, q, qd, tau, held = applied_torque(samples, effort)
    if not np.any(tau):
        raise BagError(f'{path}: every effort on {topic} is zero: without an applied torque '
                       'the scale of the parameters cannot be seen (record a driven run)')
    if not window > 0.0:
        raise BagError(f'--window must be > 0 s (got {window})')
    try:
        result = identify(known, t, q, qd, tau, bandwidth=bandwidth, effort_hold=held,
                          masses=None if masses is None else tuple(masses))
    except ValueError as exc:
        raise BagError(f'{path}: {exc}') from None
    lines = [report(result, validate(result.arm_params, t, q, qd, tau, window),
                    validate(known, t, q, qd, tau, window))]
    if output:
        theta = ', '.join(f'{n} {v:.9g}' for n, v in zip(result.names, result.theta,
                                                           strict=True))
        header = (f'arm2r bag identify {os.path.basename(str(path))} ({topic}); base '
                  f'parameters: {theta}')
        try:
            with open(output, 'w', encoding='utf-8') as stream:
                stream.write(params_yaml(result.arm_params, header))
        except OSError as exc:
            raise BagError(f'cannot write {output}: {exc.strerror or exc}') from None
        lines.append(f'bag identify: wrote {output} (load with --ros-args --params-file '
                     f'{output})')
    if plot:
        lines.append(plot_torques(plot, result, t, q, qd, tau, held, bandwidth, known))
    return tuple(lines)


def add_parser(commands) -> None:
    """Register ``identify`` on the ``bag`` tool's subparsers."""
    sub = commands.add_parser('identify', help="identify the arm's base dynamic parameters "
                              'from joint states with efforts')
    sub.add_argument('file', help='an .mcap file')
    sub.add_argument('--topic', default='joint_states',
                     help='sensor_msgs/JointState topic (default joint_states)')
    sub.add_argument('-o', '--output', metavar='YAML',
                     help='write the identified arm as a --params-file for the nodes')
    sub.add_argument('--masses', nargs=2, type=float, metavar=('M1', 'M2'),
                     help='known link masses (kg); else centres of mass are taken mid-link')
    sub.add_argument('--plot', metavar='PNG', help='measured vs predicted torque per joint')
    sub.add_argument('--bandwidth', type=float, default=20.0, metavar='RAD_S',
                     help='filter bandwidth w (rad/s, default 20)')
    sub.add_argument('--effort', choices=EFFORT_MODELS, default='period',
                     help='period: effort = torque over the period ending at the stamp '
                     "(arm2r's simulator, default); sample: effort at the stamp")
    sub.add_argument('--window', type=float, default=1.0, metavar='S',
                     help='re-simulation window (s, default 1)')
    sub.add_argument('--l1', type=float, help="link 1 length (m; default: the bag's "
                     'scenario record, else 1.0)')
    sub.add_argument('--l2', type=float, help='link 2 length (m; default: as l1, else 0.8)')
    sub.set_defaults(func=_run)


def _run(args, ros_argv) -> int:
    for line in run_identify(args.file, args.topic, args.output, args.masses, args.plot,
                             args.bandwidth, args.effort, args.window, args.l1, args.l2):
        print(line)
    return 0
