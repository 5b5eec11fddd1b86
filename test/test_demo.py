"""The demo (`make demo`): the whole scenario as a subprocess, plus its evaluation helpers."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
REACHABLE = ('reach A', 'reach B', 'reach C', 'impedance E', 'impedance F', 'home')
ROW = re.compile(r'^(?P<name>.+?)\s{2,}(?P<error>\d+\.\d+)?\s*(?P<settling>\d+\.\d+)?\s*'
                 r'(?P<result>(reached|refused|held|pushed|MISSED|REFUSED|NOT|DRIFTED).*)$')


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo')
    process = subprocess.run([sys.executable, '-m', 'arm2r.demo', '--output', str(out)],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
    return process, out


def _rows(stdout: str) -> dict[str, dict[str, str]]:
    rows = {}
    for line in stdout.splitlines():
        match = ROW.match(line)
        if match:
            rows[match['name'].strip()] = match.groupdict()
    return rows


def test_demo_exits_0_and_writes_the_bag_and_the_plot(demo_run):
    from arm2r.bag import bag_summary

    process, out = demo_run
    assert process.returncode == 0, process.stdout[-3000:] + process.stderr[-3000:]
    bag = out / 'demo.mcap'
    summary = bag_summary(bag)
    assert summary.complete
    for topic in ('/joint_states', '/clock', '/effort_controller/commands',
                  '/kinematics/ik_request', '/kinematics/ik_solution',
                  '/kinematics/end_effector_pose', '/torque_controller/target_wrench',
                  '/torque_controller/target_pose'):
        assert summary.topics[topic].count > 0, topic
    png = (out / 'demo.png').read_bytes()
    assert png.startswith(b'\x89PNG') and len(png) > 10_000


def test_demo_table_has_every_target_within_1_mm_and_the_refusal(demo_run):
    process, _ = demo_run
    rows = _rows(process.stdout)
    for name in REACHABLE:
        assert name in rows, f'no row for {name} in\n{process.stdout}'
        assert rows[name]['result'] == 'reached'
        assert float(rows[name]['error']) < 1.0  # mm
        assert float(rows[name]['settling']) > 0.0
    refused = rows['unreachable D']['result']
    assert refused.startswith('refused: beyond_reach')
    assert rows['hold C vs gravity']['result'].startswith('held')
    assert float(rows['hold C vs gravity']['error']) < 1.0
    assert rows['push +x']['result'].startswith('pushed: moved')
    assert 'result: OK' in process.stdout


def test_demo_energy_balance_closes(demo_run):
    process, _ = demo_run
    values = {}
    for key in ('W', 'dE', 'D'):
        match = re.search(rf'\s{key}\s+=\s+([+-][\d.]+) J', process.stdout)
        assert match, f'no {key} line'
        values[key] = float(match[1])
    residual = float(re.search(r'residual W - dE - D\s+=\s+([+-][\d.e+-]+) J',
                               process.stdout)[1])
    assert values['D'] > 0.0  # the joints are damped (b1 = b2 = 0.05 N m s/rad)
    assert abs(values['W'] - values['dE'] - values['D'] - residual) < 2e-6  # printed rounding
    assert abs(residual) < 1e-4 * (abs(values['W']) + abs(values['D']))
    match = re.search(r'real-time factor ([\d.]+)', process.stdout)
    assert match and float(match[1]) > 0.0


def test_help_describes_the_options(capsys):
    from arm2r.demo import main

    with pytest.raises(SystemExit) as exit_info:
        main(['demo', '--help'])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert '--real-time' in text and '--output' in text


def test_real_time_mode_runs_a_short_scenario(ros_context, tmp_path):
    """--real-time: free-running simulator at real_time_factor 1 (not lockstep)."""
    from arm2r.demo import run_demo
    from arm2r.scenario_steps import ReachTarget

    report = run_demo(tmp_path, real_time=True, context=ros_context,
                      steps=[ReachTarget('near', 1.1, 1.0, timeout=3.0)])
    assert [r.name for r in report.results] == ['near']
    assert report.results[0].ok, f'{report.results[0].result}; {_timeline(report.bag_path)}'
    assert report.results[0].error_mm < 1.0
    # Paced at real time: never faster than the wall clock (lockstep runs several times faster
    # here; a loaded machine can only make the factor smaller, so this bound cannot flake).
    assert report.real_time_factor < 1.2
    assert (tmp_path / 'demo.mcap').is_file()


def _timeline(bag: Path) -> str:
    """For a failure message: at which sim time (the latest recorded joint state's, s) the IK
    request and its answer were recorded, the first non-zero effort, and how often the loop
    lost its 10 ms pace (late ticks: stamp steps over one period, each skipped slot run on
    the last torque)."""
    import importlib

    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    def seconds(ns: int | None) -> str:
        return '-' if ns is None else f'{ns / 1e9:.3f}'

    now, gap, late, told = None, 0, 0, []
    with open(bag, 'rb') as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if not (channel.topic.endswith('/joint_states') or '/ik_' in channel.topic):
                continue
            package, _, name = schema.name.partition('/msg/')
            msg = deserialize_message(
                message.data, getattr(importlib.import_module(f'{package}.msg'), name))
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if channel.topic.endswith('/joint_states'):
                if now is not None:
                    gap = max(gap, stamp - now)
                    late += stamp - now > 10**7  # slots the free-running pacer skipped
                    if any(msg.effort) and not any(t.startswith('effort') for t in told):
                        told.append(f'effort from {seconds(stamp)}')
                now = stamp
            elif '/ik_' in channel.topic:
                answer = f' {list(msg.position)}' if channel.topic.endswith('solution') else ''
                told.append(f'{channel.topic} stamped {seconds(stamp)} at {seconds(now)}{answer}')
    return (f'{told}; the last state at {seconds(now)}; {late} stamp steps over 10 ms, the '
            f'largest {gap / 1e6} ms')


def test_settle_tracker_measures_when_the_error_stays_below_tolerance():
    from arm2r.scenario_steps import SettleTracker

    tracker = SettleTracker((1.0, 0.0), start_ns=100)
    # errors (m): before the start (ignored), 5 mm, 0.5 mm, 2 mm (leaves), 0.2 mm, 0.1 mm
    samples = [(50, 1.0, 0.0), (100, 1.005, 0.0), (200, 1.0005, 0.0), (300, 1.0, 0.002),
               (400, 0.9998, 0.0), (500, 1.0, 0.0001)]
    for t, x, y in samples:
        tracker.update(t, x, y)
    assert tracker.inside_since_ns == 400
    assert tracker.settling_s == pytest.approx(300e-9)
    assert tracker.settled_for_ns() == 100
    assert tracker.last_error == pytest.approx(1e-4)
    assert tracker.max_error == pytest.approx(5e-3)


def test_energy_balance_of_a_constant_torque_simulation():
    """Constant torque: W = tau . (q_end - q_0) exactly, and W = dE + D up to RK4 error."""
    from arm2r.demo import energy_balance
    from arm2r.dynamics import simulate
    from arm2r.model import ArmParams

    p = ArmParams(b1=0.3, b2=0.2)
    tau = np.array([4.0, -1.0])
    q, qd = simulate(p, (0.2, 0.5), (0.0, 0.0), tau, 0.001, 2000)
    every = slice(None, None, 10)  # joint states at 100 Hz
    t_ns = np.arange(len(q))[every] * 1_000_000
    effort = np.tile(tau, (len(t_ns), 1))
    balance = energy_balance(p, t_ns, q[every], qd[every], effort, 10_000_000)
    assert balance.gaps == 0
    assert balance.work == pytest.approx(float(tau @ (q[-1] - q[0])), rel=1e-12)
    assert balance.dissipated > 0.1
    assert abs(balance.residual) < 1e-6 * balance.dissipated
    # A missing sample is detected and its period skipped.
    holed = energy_balance(p, np.delete(t_ns, 5), np.delete(q[every], 5, axis=0),
                           np.delete(qd[every], 5, axis=0), effort[1:], 10_000_000)
    assert holed.gaps == 1


def test_demo_identify_reload_track_section(demo_run):
    process, out = demo_run
    text = process.stdout
    assert 'identify, reload, track (excitation.mcap' in text, text[-2000:]
    runs = {m[1]: (float(m[2]), float(m[4])) for m in re.finditer(
        r'^  (default|identified)\s+(\d+\.\d+)\s+(\d+\.\d+)\s+(\d+\.\d+)$', text, re.M)}
    assert set(runs) == {'default', 'identified'}, text[-2000:]
    assert runs['identified'][1] < 0.1  # gravity hold, mm
    assert runs['default'][1] > 1.0
    assert runs['identified'][0] < runs['default'][0]  # tracking RMS, mm
    assert (out / 'identified.yaml').read_text().startswith('# arm2r demo: identified from')


def test_identify_reload_track_compares_the_models_on_the_true_arm(tmp_path):
    """Without DDS: the identified model holds the unseen arm within 0.1 mm; the default one
    sags (its gravity model is ~15 % light) and tracks worse."""
    from arm2r.demo import identify_reload_track

    report = identify_reload_track(tmp_path)
    assert report.ok, report.lines
    default, identified = report.runs
    assert (default.model, identified.model) == ('default', 'identified')
    assert identified.hold_mm < 0.1 < 1.0 < default.hold_mm
    assert identified.rms_mm < 0.5 * default.rms_mm
    assert max(report.relative_errors.values()) < 0.01


def test_identify_reload_track_without_the_bag_says_so(tmp_path):
    from arm2r.demo import identify_reload_track

    report = identify_reload_track(tmp_path, bag=tmp_path / 'missing.mcap')
    assert report.ok and not report.runs  # skipped (an installed package ships no bags/)
    assert 'SKIPPED' in report.lines[1] and 'make bags' in report.lines[1]
