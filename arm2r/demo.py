"""The main job (``make demo``): the simulated arm driven through a scripted scenario.

``python -m arm2r.demo`` (``ros2 run arm2r demo``) runs, in one process with one executor, the
three nodes of :func:`arm2r.ros.bringup.build_nodes` on the default configuration, an
in-process bag recorder (:class:`arm2r.bag.record.BagRecorder`) writing the whole run to
``<output>/demo.mcap``, and the :class:`arm2r.ros.driver.ScenarioDriver` playing the steps of
:func:`demo_steps` through the nodes' ROS interfaces only: IK targets (one outside the
workspace, refused with its reason), a pose held against gravity, a push with a force target in
``wrench`` mode, Cartesian impedance moves, back home, and a JointTrajectory from there
(:data:`arm2r.scenarios.TRAJECTORY`, 5 points over 4 s, computed-torque tracking).

By default the simulator runs in lockstep (as fast as the closed loop goes, with a long
``lockstep_timeout`` and a deterministic start, see
:meth:`~arm2r.ros.driver.ScenarioDriver.start_lockstep`, so the printed numbers are the same on
every run), isolated from other processes (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` unless that
variable is set). ``--real-time`` runs it free at real-time speed, visible to other processes,
so the arm can be watched in RViz or Foxglove (the kinematics node's ``kinematics/markers``).

Then the step "identify, reload, track" (:func:`identify_reload_track`, in process, no DDS:
the core :class:`~arm2r.simulator.Simulator` and :class:`~arm2r.controller.TorqueController`
in lockstep, a fraction of a second): the base parameters are identified from the shipped
``bags/excitation.mcap`` (recorded from an arm whose true parameters differ from the defaults,
:data:`arm2r.scenarios.TRUE_ARM`), written to ``<output>/identified.yaml``, that file is
loaded back as the controller's parameters, and the same joint moves on the true arm are run
with the default and with the identified model in the controller: tracking error to the
controller's own minimum-jerk reference and the gravity-hold error at the end, in mm at the
end effector.

At the end the demo plots the bag to ``<output>/demo.png`` (:func:`arm2r.bag.plot.plot_bag`)
and prints a table: per step reached / refused (with the reason) / held / pushed, the final
end-effector error in mm and the settling time (from the moment the target takes effect until
the error stays below 1 mm), the energy balance of the run (:func:`energy_balance`), the wall
time and the real-time factor. Exit code 0 only when every reachable target was reached within
1 mm, the pose was held within 1 mm, the push moved the arm along the force, the unreachable
target was refused and the identified model held the true arm within 0.1 mm.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arm2r.scenario_steps import (
    JOINT_STATES,
    SCENARIO_TOPICS,
    HoldPose,
    ImpedanceTarget,
    PushWrench,
    ReachTarget,
    SetMode,
    Step,
    StepResult,
)
from arm2r.scenarios import TRAJECTORY
from arm2r.stamps import NS_PER_S

#: Wall seconds the lockstep simulator waits for the controller's answer before integrating
#: anyway: long, so a loaded machine cannot change what is simulated (every period is answered).
LOCKSTEP_TIMEOUT_S = 2.0
#: The excitation bag the identification step reads (``make bags``).
EXCITATION_BAG = Path(__file__).resolve().parents[1] / 'bags' / 'excitation.mcap'
#: The tracking comparison: the start pose held HOLD_S s (gravity hold), then joint targets
#: (takes effect at s, q1 rad, q2 rad), until TRACK_END_S.
HOLD_S = 1.5
TRACK_TARGETS = ((1.6, 0.9, 0.2), (3.1, -0.3, 1.5))
TRACK_END_S = 4.6
#: The identified model must hold the true arm this close (mm, issue 14).
HOLD_BAR_MM = 0.1


def demo_steps(home: tuple[float, float]) -> list[Step]:
    """The scripted scenario of ``make demo``; ``home`` = end-effector position at start (m).

    For the default arm (l1 = 1.0 m, l2 = 0.8 m: reach 0.2 .. 1.8 m).
    """
    return [
        ReachTarget('reach A', 1.2, 0.3),
        ReachTarget('reach B', 0.4, 1.1),
        ReachTarget('reach C', -0.6, 0.9),
        ReachTarget('unreachable D', 2.0, 0.5, reachable=False),
        HoldPose('hold C vs gravity', 1.0),
        SetMode('wrench'),
        PushWrench('push +x', ((2.0, 0.0, 0.3), (-2.0, 0.0, 0.3))),
        SetMode('cartesian'),
        ImpedanceTarget('impedance E', -0.35, 1.0),
        ImpedanceTarget('impedance F', -0.2, 1.1),
        SetMode('joint'),
        ReachTarget('home', home[0], home[1]),
        # From home (the start pose (0.3, 0.9) rad of the default arm) through 5 points.
        dataclasses.replace(TRAJECTORY, name='joint trajectory', at=None),
    ]


@dataclass
class EnergyBalance:
    """Energy balance of a run from its joint states (J).

    ``work``: work of the applied joint torques, the sum over publish periods of
    tau . (q_k - q_{k-1}) (exact: the simulator holds the torque over each period and reports
    it in the effort of the joint state that ends the period). ``delta_energy``: change of
    kinetic + potential energy (core ``total_energy``). ``dissipated``: the friction power
    qd . friction(qd) integrated over each period (see :func:`energy_balance`).
    ``residual = work - delta_energy - dissipated``: what the simulator's integration error
    (plus the quadrature error, plus anything lost at a hard stop) leaves over.
    """

    work: float
    delta_energy: float
    dissipated: float
    samples: int
    gaps: int

    @property
    def residual(self) -> float:
        return self.work - self.delta_energy - self.dissipated

    @property
    def relative_residual(self) -> float:
        scale = abs(self.work) + abs(self.delta_energy) + abs(self.dissipated)
        return abs(self.residual) / scale if scale > 0 else 0.0


# Gauss-Legendre nodes and weights on [0, 1] (4 points: exact for polynomials of degree 7).
_GAUSS_NODES = 0.5 + 0.5 * np.array([-0.8611363115940526, -0.3399810435848563,
                                     0.3399810435848563, 0.8611363115940526])
_GAUSS_WEIGHTS = 0.5 * np.array([0.3478548451374538, 0.6521451548625461,
                                 0.6521451548625461, 0.3478548451374538])


def energy_balance(p, t_ns: np.ndarray, q: np.ndarray, qd: np.ndarray,
                   effort: np.ndarray, period_ns: int | None = None) -> EnergyBalance:
    """Energy balance (see :class:`EnergyBalance`) of samples t (n,) ns, q, qd, effort (n, 2).

    ``effort[k]`` is the torque applied over (t[k-1], t[k]]. Dissipation per period of length
    h: the joint velocity inside the period is the cubic Hermite interpolant of qd and qdd at
    both ends (qdd from the core ``forward_dynamics`` with that period's torque), and the
    friction power qd . friction(qd) is integrated over it with 4-point Gauss-Legendre, so the
    quadrature error is O(h^5) per period instead of the trapezoid's O(h^3) (at 100 Hz the
    trapezoid rule alone would dominate the residual during fast moves). A gap (a missing
    sample, detected with ``period_ns``) is counted; the sums then skip that period.

    Example (no torque, no friction, at rest: nothing happens):
        >>> from arm2r.model import ArmParams
        >>> z = np.zeros((3, 2))
        >>> b = energy_balance(ArmParams(), np.array([0, 10, 20]), z + [0.0, 0.0], z, z)
        >>> b.samples, b.gaps, round(b.residual, 12)
        (3, 0, 0.0)

    """
    from arm2r.dynamics import forward_dynamics, friction_torque, total_energy

    t_ns = np.asarray(t_ns, dtype=np.int64)
    q, qd, effort = (np.asarray(a, dtype=float).reshape(-1, 2) for a in (q, qd, effort))
    if len(t_ns) < 2:
        return EnergyBalance(0.0, 0.0, 0.0, len(t_ns), 0)
    steps = np.diff(t_ns)
    contiguous = np.ones(len(steps), dtype=bool) if period_ns is None else steps == period_ns
    h = (steps / NS_PER_S)[:, None]
    tau = effort[1:]
    work_terms = np.einsum('ij,ij->i', tau, np.diff(q, axis=0))
    a0 = np.asarray(forward_dynamics(p, q[:-1], qd[:-1], tau))
    a1 = np.asarray(forward_dynamics(p, q[1:], qd[1:], tau))
    s = _GAUSS_NODES[None, :, None]
    v0, v1 = qd[:-1, None, :], qd[1:, None, :]
    ha0, ha1 = (h * a0)[:, None, :], (h * a1)[:, None, :]
    velocity = ((2 * s**3 - 3 * s**2 + 1) * v0 + (s**3 - 2 * s**2 + s) * ha0
                + (-2 * s**3 + 3 * s**2) * v1 + (s**3 - s**2) * ha1)
    power = np.einsum('pgj,pgj->pg', velocity, np.asarray(friction_torque(p, velocity)))
    dissipation_terms = h[:, 0] * (power @ _GAUSS_WEIGHTS)
    delta_terms = np.diff(np.asarray(total_energy(p, q, qd)))
    return EnergyBalance(
        work=float(np.sum(work_terms[contiguous])),
        delta_energy=float(np.sum(delta_terms[contiguous])),
        dissipated=float(np.sum(dissipation_terms[contiguous])),
        samples=len(t_ns), gaps=int(np.count_nonzero(~contiguous)))



# =============================================================================================
# Identify, reload, track


@dataclass
class TrackingRun:
    """Joint moves of the true arm under one controller model, errors at the end effector
    (mm): ``rms_mm``/``max_mm`` between the arm and the controller's minimum-jerk reference
    over the moves, ``hold_mm`` the largest distance from the start pose while it is held
    (the first ``HOLD_S`` s: the controller's gravity model against the true arm's; after a
    move the true arm's Coulomb friction, steep around zero speed, makes the last
    tenth of a millimetre take seconds, which would measure the friction, not the model)."""

    model: str
    rms_mm: float
    max_mm: float
    hold_mm: float


def track(true_values: dict, controller_values: dict, model: str,
          targets=TRACK_TARGETS, end_s: float = TRACK_END_S) -> TrackingRun:
    """Run ``targets`` on the arm of ``true_values`` (simulator parameters) with a controller
    on ``controller_values`` (its parameters, incl. the arm model), both core classes in
    lockstep: each state is answered before the next period is integrated."""
    from arm2r.controller import ControllerConfig, TorqueController
    from arm2r.kinematics import forward_kinematics
    from arm2r.simulator import DynamicsConfig, Simulator
    from arm2r.stamps import seconds_to_ns

    sim = Simulator(DynamicsConfig.from_values({**true_values, 'lockstep': True}))
    ctrl = TorqueController(ControllerConfig.from_values(controller_values))
    p = sim.config.arm
    for at, q1, q2 in targets:
        reason = ctrl.offer_joint_target(seconds_to_ns(at), (q1, q2))
        if reason is not None:
            raise ValueError(f'joint target ({q1}, {q2}) refused: {reason}')
    errors = []
    start = np.asarray(forward_kinematics(p, (sim.q1, sim.q2)))
    hold = 0.0
    while sim.t_ns <= seconds_to_ns(end_s):
        q, qd = (sim.q1, sim.q2), (sim.qd1, sim.qd2)
        tau = ctrl.on_joint_state(sim.t_ns, q, qd)
        path = ctrl.reference_path
        if sim.t_ns <= seconds_to_ns(HOLD_S):
            hold = max(hold, float(np.hypot(*(np.asarray(forward_kinematics(p, q)) - start))))
        elif path is not None:
            ref = path.sample(sim.t_ns / NS_PER_S)[0]
            errors.append(np.hypot(*(np.asarray(forward_kinematics(p, q))
                                     - np.asarray(forward_kinematics(p, ref)))))
        if tau is None or not sim.command(*tau, answers_ns=sim.t_ns):
            raise ValueError(f'the lockstep loop stopped at t = {sim.t_ns / NS_PER_S} s')
    e = 1e3 * np.asarray(errors)
    return TrackingRun(model, float(np.sqrt(np.mean(e ** 2))), float(e.max()), 1e3 * hold)


@dataclass
class IdentifyReport:
    """What :func:`identify_reload_track` found; ``lines`` is its printed section."""

    ok: bool
    lines: list[str]
    runs: list[TrackingRun] = field(default_factory=list)
    relative_errors: dict[str, float] = field(default_factory=dict)


def identify_reload_track(output: Path, bag: Path = EXCITATION_BAG) -> IdentifyReport:
    """Identify the arm of ``bag``, write ``output/identified.yaml``, load it back as the
    controller's parameters and compare tracking with the default and the identified model."""
    import yaml

    from arm2r.bag.identify import applied_torque, known_arm, params_yaml, read_joint_states
    from arm2r.bag.mcap_io import BagError
    from arm2r.identification import base_parameters, identify
    from arm2r.params import arm_params_from_values
    from arm2r.scenarios import SCENARIOS, TRUE_ARM

    title = f'identify, reload, track ({bag.name}: an arm the controller has not seen):'
    try:
        samples = read_joint_states(bag)
    except (BagError, OSError) as err:
        # an installed package ships no bags/: the step is skipped, not failed
        return IdentifyReport(True, [title, f'  SKIPPED: {err} (make bags)'])
    t, q, qd, tau, held = applied_torque(samples)
    known = known_arm(samples)
    result = identify(known, t, q, qd, tau, effort_hold=held)
    truth = base_parameters(arm_params_from_values(TRUE_ARM))
    rel = {n: float(abs(v - w) / abs(w))
           for n, v, w in zip(result.names, result.theta, truth, strict=True)}
    path = output / 'identified.yaml'
    path.write_text(params_yaml(result.arm_params, f'arm2r demo: identified from {bag.name}'))
    reloaded = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    true_values = {**SCENARIOS['excitation'].overrides['dynamics'],
                   'initial_positions': [0.3, 0.9]}
    runs = [track(true_values, {}, 'default'), track(true_values, reloaded, 'identified')]
    ok = runs[1].hold_mm < HOLD_BAR_MM and runs[1].rms_mm < runs[0].rms_mm
    lines = [title, f'  {len(t)} samples, condition number {result.condition_number:.3g}; '
             'largest error of a base parameter against the true arm: '
             f'{100.0 * max(rel.values()):.3f} % ({max(rel, key=rel.get)})',
             f"  wrote {path}; reloaded as the controller's arm model",
             f'  {"controller model":18s} {"tracking RMS [mm]":>18s} {"max [mm]":>9s} '
             f'{"gravity hold [mm]":>18s}']
    lines += [f'  {r.model:18s} {r.rms_mm:18.4f} {r.max_mm:9.3f} {r.hold_mm:18.5f}'
              for r in runs]
    if not ok:
        lines.append(f'  FAILED: the identified model must hold within {HOLD_BAR_MM} mm and '
                     'track better than the default')
    return IdentifyReport(ok, lines, runs, rel)


# =============================================================================================
# The demo


@dataclass
class DemoReport:
    results: list[StepResult]
    energy: EnergyBalance
    sim_seconds: float
    wall_seconds: float
    scenario_wall_seconds: float
    bag_path: Path
    plot_path: Path | None
    notes: list[str] = field(default_factory=list)
    identification: IdentifyReport | None = None

    @property
    def ok(self) -> bool:
        identified = self.identification is None or self.identification.ok
        return all(r.ok for r in self.results) and bool(self.results) and identified

    @property
    def real_time_factor(self) -> float:
        return self.sim_seconds / self.scenario_wall_seconds if self.scenario_wall_seconds else 0.0


def format_table(results: Sequence[StepResult]) -> str:
    """The per-step table (mode switches are left out: the next row's step shows the mode)."""
    header = ('step', 'error [mm]', 'settling [s]', 'result')
    rows = [r.row() for r in results if r.kind != 'mode']
    rows = [(name, error, settling, result) for name, result, error, settling in rows]
    widths = [max(len(header[i]), *(len(row[i]) for row in rows)) for i in range(3)]

    def line(cells) -> str:
        return '  '.join((cells[0].ljust(widths[0]), cells[1].rjust(widths[1]),
                          cells[2].rjust(widths[2]), cells[3]))

    out = [line(header), '  '.join('-' * w for w in widths) + '  ' + '-' * 6]
    out += [line(row) for row in rows]
    return '\n'.join(out)


def format_report(report: DemoReport, real_time: bool) -> str:
    e = report.energy
    lines = [
        '',
        'arm2r demo: ' + ('real time' if real_time else 'lockstep (as fast as the loop runs)'),
        '',
        format_table(report.results),
        '',
        f'energy balance over {e.samples} joint states ({report.sim_seconds:.2f} s sim):',
        f'  work of the applied torques       W  = {e.work:+.6f} J',
        f'  change of mechanical energy       dE = {e.delta_energy:+.6f} J',
        f'  dissipated by friction/damping    D  = {e.dissipated:+.6f} J',
        f'  residual W - dE - D                  = {e.residual:+.3e} J '
        f'({e.relative_residual:.1e} of |W| + |dE| + |D|)'
        + (f'; {e.gaps} missing samples skipped' if e.gaps else ''),
        '',
        f'wall time {report.wall_seconds:.2f} s (scenario {report.scenario_wall_seconds:.2f} s '
        f'for {report.sim_seconds:.2f} s of sim time: real-time factor '
        f'{report.real_time_factor:.2f})',
        f'bag: {report.bag_path}' + (f', plot: {report.plot_path}' if report.plot_path else ''),
    ]
    if report.identification is not None:
        lines += [''] + report.identification.lines + ['']
    lines += report.notes
    lines.append('result: ' + ('OK, every target reached and the unreachable one refused'
                               if report.ok else 'FAILED (see the rows in capitals above)'))
    return '\n'.join(lines)


def run_demo(output: Path, real_time: bool = False, context=None,
             ros_args: Sequence[str] = (), steps: Sequence[Step] | None = None) -> DemoReport:
    """Run the demo scenario (an rclpy context must be initialised); return the report."""
    from arm2r.bag.plot import plot_bag
    from arm2r.bag.record import BagRecorder
    from arm2r.kinematics import forward_kinematics
    from arm2r.ros.bringup import build_nodes
    from arm2r.ros.common import make_executor
    from arm2r.ros.driver import ScenarioDriver

    wall_start = time.monotonic()
    output.mkdir(parents=True, exist_ok=True)
    bag_path = output / 'demo.mcap'
    plot_path = output / 'demo.png'
    for stale in (bag_path, plot_path):
        stale.unlink(missing_ok=True)
    executor = make_executor(context)
    # The driver before the nodes: it then receives the simulator's initial state (t = 0).
    driver = ScenarioDriver(executor, context,
                            wall_timeout_factor=3.0 if not real_time else 1.5)
    if real_time:
        overrides = {'dynamics': {'real_time_factor': 1.0}}
    else:  # deterministic lockstep (see ScenarioDriver.start_lockstep)
        overrides = {'dynamics': {'lockstep_timeout': LOCKSTEP_TIMEOUT_S}}
    nodes = build_nodes(context=context, overrides=overrides, lockstep=not real_time,
                        ros_args=list(ros_args))
    for node in nodes:
        executor.add_node(node)
    # The recorder subscribes to topics that have a publisher: after the nodes and the driver.
    recorder = BagRecorder(str(bag_path), topics=['/' + t.lstrip('/') for t in SCENARIO_TOPICS],
                           context=context, discovery_period=0.1)
    executor.add_node(recorder)
    notes: list[str] = []
    try:
        p, q0, publish_rate = driver.arm_params()
        home = tuple(float(v) for v in forward_kinematics(p, q0))
        if steps is None:
            steps = demo_steps(home)
        sim_start = driver.wait_for_first_state()
        scenario_wall = time.monotonic()
        if not real_time:
            driver.start_lockstep()
        results = driver.run(steps)
        scenario_wall = time.monotonic() - scenario_wall
        sim_seconds = (driver.now_ns - sim_start) / NS_PER_S
        t, q, qd, effort = driver.joint_arrays()
        energy = energy_balance(p, t, q, qd, effort, round(NS_PER_S / publish_rate))
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        driver.destroy()
        executor.remove_node(recorder)
        recorder.close()
        recorder.destroy_node()
        executor.shutdown()
    try:
        plot_bag(str(bag_path), str(plot_path), joint_topic='/' + JOINT_STATES, l1=p.l1, l2=p.l2)
    except Exception as err:  # the plot is a by-product: report, do not lose the table
        notes.append(f'note: plotting {bag_path} failed: {err}')
        plot_path = None
    identification = identify_reload_track(output)
    return DemoReport(results, energy, sim_seconds, time.monotonic() - wall_start,
                      scenario_wall, bag_path, plot_path, notes, identification)


DESCRIPTION = """\
The arm2r demo: simulates the planar 2R arm (dynamics, kinematics and torque controller nodes
in one process) and drives it through a scripted scenario over its ROS interfaces: IK targets
(one outside the workspace, refused), a pose held against gravity, a push with a force target in
wrench mode, Cartesian impedance moves, and back home. Records the run to OUTPUT/demo.mcap,
plots it to OUTPUT/demo.png and prints per target the result, the final error and the settling
time, the energy balance of the simulation, the wall time and the real-time factor. Then
"identify, reload, track": the arm of bags/excitation.mcap identified, written to
OUTPUT/identified.yaml, loaded as the controller's model, and tracking and gravity hold on
that arm compared with the default model. Exit code 0 only if every reachable target was
reached within 1 mm, the unreachable one was refused and the identified model held within
0.1 mm."""


def _add_arguments(parser) -> None:
    parser.add_argument('--real-time', action='store_true',
                        help='run the simulator free at real-time speed (to watch it in RViz '
                             'or Foxglove: kinematics/markers) instead of lockstep')
    parser.add_argument('--output', default='out', metavar='DIR',
                        help='directory for demo.mcap and demo.png (default: out/)')


def main(argv: Sequence[str] | None = None) -> int:
    """Executable ``demo``."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    from arm2r.ros.arm_client import DriverError
    from arm2r.ros.bringup import ros_arguments
    from arm2r.ros.common import parse_cli

    wall_start = time.monotonic()
    options, ros_argv = parse_cli('demo', DESCRIPTION, argv, add_arguments=_add_arguments)
    if not options.real_time:
        # Everything runs in this process: unless told otherwise, keep other ROS processes on
        # this domain (another demo, say) from mixing their joint states into this run.
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'OFF')
    context = Context()
    rclpy.init(args=list(ros_argv), context=context)
    try:
        report = run_demo(Path(options.output), real_time=options.real_time, context=context,
                          ros_args=ros_arguments(ros_argv))
    except (KeyboardInterrupt, ExternalShutdownException):
        print('demo: interrupted', file=sys.stderr)
        return 130
    except (DriverError, ValueError) as err:
        print(f'demo: error: {err}', file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown(context=context)
    report.wall_seconds = time.monotonic() - wall_start
    print(format_report(report, options.real_time))
    return 0 if report.ok else 1


if __name__ == '__main__':
    sys.exit(main())
