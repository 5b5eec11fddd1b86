"""arm2r benchmark (`make bench`): every figure next to its anchor, measured in the same run.

Prints one table (figure | ours | anchor | ours/anchor | target | met) and writes the same rows,
with the raw measurements, machine and versions, to out/bench.json. Targets are reported, never
asserted: the exit code is 0 unless the bench itself failed (a physics disagreement with the
peers is such a failure: a benchmark of different physics is meaningless).

Sections (see bench/README.md for what each figure means):
  agreement  arm2r vs Pinocchio/MuJoCo on random states (bench/check_peers.py, fewer states)
  scalar     per-call FK, Jacobian, IK, forward dynamics (vs pin aba), RK4 step (vs mj_step)
  batch      batch RK4 rollout per arm-step (vs MuJoCo one arm), batch IK solutions/s
  ros        lockstep loop (1, 2 and 3 processes: cycles/s, loop period p50/p99), 1 kHz real
             time, IK round trip, each vs the bare rclpy ping-pong, for both executors; every
             case in its own process and ROS_DOMAIN_ID
  bags       record and play throughput of JointState

Usage: .venv/bin/python bench/run.py [--sections scalar,batch,...] [--quick] [--out FILE]
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import os
import platform
import subprocess
import sys
import time
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(1, ROOT)

import check_peers  # noqa: E402
import core_bench  # noqa: E402
from domain import private_domain  # noqa: E402
from report import Row, Target, format_table  # noqa: E402

from arm2r.model import ArmParams  # noqa: E402

SECTIONS = ('agreement', 'scalar', 'batch', 'ros', 'bags')
EXECUTORS = ('single', 'events')
EXECUTOR_LABEL = {'single': 'SingleThreadedExecutor', 'events': 'EventsExecutor'}
ROS_CASE_TIMEOUT_S = 60.0


# --------------------------------------------------------------------------- agreement

def agreement_rows(n_states: int) -> tuple[list[Row], bool]:
    import numpy as np

    rng = np.random.default_rng(11)
    params = [ArmParams()] + [check_peers.random_params(rng) for _ in range(2)]
    worst = check_peers.agreement(params, n_states)
    rows = []
    ok = True
    for name, value in worst.items():
        tol = check_peers.TOLERANCES[name]
        rows.append(Row('agreement with the peers (max scaled difference)', name, '',
                        ours=value, target=Target('value', '<=', tol, f'<= {tol:.0e}'),
                        note='' if value is not None else 'MISSING: arm2r function absent'))
        if value is not None and value > tol:
            ok = False
    return rows, ok


# --------------------------------------------------------------------------- ROS

def run_case(case: str, executor: str, duration: float) -> dict[str, Any]:
    """One ROS case in a fresh process and domain; retried once (fresh domain) if it failed.

    A failed first try is kept in the result (``first_try``), so a flaky case is visible.
    """
    result = _run_case_once(case, executor, duration)
    if 'error' in result or result.get('rate', 1.0) == 0.0:
        retry = _run_case_once(case, executor, duration)
        retry['first_try'] = result
        return retry
    return result


def _run_case_once(case: str, executor: str, duration: float) -> dict[str, Any]:
    with private_domain() as env:
        env['PYTHONPATH'] = os.pathsep.join(
            [ROOT] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
        cmd = [sys.executable, os.path.join(HERE, 'ros_bench.py'), case, '--executor', executor,
               '--duration', str(duration)]
        try:
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True,
                                  timeout=ROS_CASE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            return {'error': f'timed out after {ROS_CASE_TIMEOUT_S:.0f} s'}
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith('{')]
        if not lines:
            tail = (proc.stderr.strip().splitlines() or ['no output'])[-1]
            return {'error': f'exit code {proc.returncode}: {tail}'}
        result = json.loads(lines[-1])
        result['domain_id'] = int(env['ROS_DOMAIN_ID'])
        return result


ROS_CASES = ('pingpong-1proc', 'lockstep-1proc', 'lockstep-1proc-wallclock', 'pingpong-2proc',
             'lockstep-2proc', 'pingpong-3proc', 'lockstep-3proc', 'realtime-bare',
             'realtime-1khz', 'ik-bare', 'ik-roundtrip')
#: Lockstep case -> (its ping-pong anchor case, words for the row names, anchor name).
LOOP_CASES = {
    'lockstep-1proc': ('pingpong-1proc', 'one process', 'bare ping-pong, 1 process'),
    'lockstep-2proc': ('pingpong-2proc', 'two processes', 'bare ping-pong, 2 processes'),
    'lockstep-3proc': ('pingpong-3proc', 'three processes', 'bare ping-pong, 3 processes'),
}
#: The figure deciding which round of a case is kept, and whether larger is better.
ROUND_KEY = {'realtime-1khz': ('p99_s', False), 'realtime-bare': ('p99_s', False),
             'ik-bare': ('p50_s', False),
             'ik-roundtrip': ('p50_s', False)}


def _best_round(case: str, tries: list[dict[str, Any]]) -> dict[str, Any]:
    key, larger = ROUND_KEY.get(case, ('rate', True))
    good = [t for t in tries if isinstance(t.get(key), (int, float))]
    if not good:
        return tries[-1]
    best = max(good, key=lambda t: t[key]) if larger else min(good, key=lambda t: t[key])
    return {**best, 'rounds': tries}


def ros_rows(duration: float, raw: dict[str, Any], rounds: int = 2) -> list[Row]:
    """ROS rows; every case runs ``rounds`` times, interleaved with its anchor case (ours,
    anchor, ours, anchor...), and the best round of each is kept: the machine is shared, and
    a busy spell then spoils one round of both instead of all of one."""
    rows: list[Row] = []
    for ex in EXECUTORS:
        label = EXECUTOR_LABEL[ex]
        sec = f'ROS, {label}'
        tries: dict[str, list[dict[str, Any]]] = {case: [] for case in ROS_CASES}
        for _ in range(rounds):
            for case in ROS_CASES:
                tries[case].append(run_case(case, ex, duration))
        r = {case: _best_round(case, t) for case, t in tries.items()}
        raw[ex] = r

        def value(case: str, key: str, r=r) -> float | None:
            return r[case].get(key)

        def err(*cases: str, r=r) -> str:
            return '; '.join(f'{c}: {r[c]["error"]}' for c in cases if 'error' in r[c])

        def period_rows(case: str, r=r, sec=sec) -> list[Row]:
            anchor, words, anchor_name = LOOP_CASES[case]
            out = []
            for q in ('p50', 'p99'):
                note = ''
                if q == 'p99':
                    note = err(case, anchor) or (
                        f'max {r[case]["max_s"] * 1e3:.2f} ms (anchor '
                        f'{r[anchor]["max_s"] * 1e3:.2f} ms); period = wall time between '
                        'consecutive joint_states publishes, recorded at the publisher'
                        if 'max_s' in r[case] and 'max_s' in r[anchor] else '')
                out.append(Row(
                    sec, f'lockstep loop, {words}: loop period {q}', 's',
                    ours=value(case, f'{q}_s'), anchor=value(anchor, f'{q}_s'),
                    anchor_name=anchor_name, note=note))
            return out

        rows.append(Row(
            sec, 'lockstep loop, one process: cycles/s', '1/s',
            ours=value('lockstep-1proc', 'rate'), anchor=value('pingpong-1proc', 'rate'),
            anchor_name='bare ping-pong, 1 process', better='higher',
            target=Target('value', '>=', 2000.0, 'ours >= 2000/s'),
            note=err('lockstep-1proc', 'pingpong-1proc')))
        rows.append(Row(
            sec, 'lockstep loop, one process: cycle time', 's',
            ours=value('lockstep-1proc', 'cycle_s'), anchor=value('pingpong-1proc', 'cycle_s'),
            anchor_name='bare ping-pong, 1 process',
            target=Target('ratio', '<=', 1.3, 'ratio <= 1.3')))
        rows.append(Row(
            sec, 'lockstep loop, one process, controller use_sim_time false: cycle time', 's',
            ours=value('lockstep-1proc-wallclock', 'cycle_s'),
            anchor=value('pingpong-1proc', 'cycle_s'), anchor_name='bare ping-pong, 1 process',
            note=err('lockstep-1proc-wallclock') or (
                'diagnostic, not the shipped config: the difference to the row above is '
                "what the controller's use_sim_time (/clock subscription) costs per cycle")))
        rows.extend(period_rows('lockstep-1proc'))
        rows.append(Row(
            sec, 'lockstep loop, two processes: cycles/s', '1/s',
            ours=value('lockstep-2proc', 'rate'), anchor=value('pingpong-2proc', 'rate'),
            anchor_name='bare ping-pong, 2 processes', better='higher',
            note=err('lockstep-2proc', 'pingpong-2proc')))
        rows.extend(period_rows('lockstep-2proc'))
        kin_rate = value('lockstep-3proc', 'kinematics_rate')
        rows.append(Row(
            sec, 'lockstep loop, three processes: cycles/s', '1/s',
            ours=value('lockstep-3proc', 'rate'), anchor=value('pingpong-3proc', 'rate'),
            anchor_name='bare ping-pong, 3 processes', better='higher',
            note=err('lockstep-3proc', 'pingpong-3proc') or (
                'dynamics, kinematics, controller each in a process; anchor: bare sim + bare '
                'controller + a bare node answering each JointState with one PoseStamped'
                + (f'; kinematics processed {kin_rate:,.0f} joint_states/s'
                   if kin_rate is not None else ''))))
        rows.extend(period_rows('lockstep-3proc'))
        rt, bare = r['realtime-1khz'], r['realtime-bare']
        rt_err = err('realtime-1khz', 'realtime-bare')
        bare_name = 'bare rclpy 1 kHz timer + bare controller, same layout'
        rows.append(Row(
            sec, '1 kHz real time: achieved joint_states rate', '1/s', ours=rt.get('rate'),
            anchor=bare.get('rate'), anchor_name=bare_name, better='higher',
            note=rt_err or (
                f'sim/wall {rt["sim_rate"]:.4f}; {rt["messages"]} messages; a late tick skips '
                'the slots it missed (both)')))
        rows.append(Row(
            sec, '1 kHz real time: p99 joint_states period', 's', ours=rt.get('p99_s'),
            anchor=bare.get('p99_s'), anchor_name=bare_name,
            target=Target('ratio', '<=', 1.2, 'ratio <= 1.2'),
            note=rt_err or (
                f'recorded at the publisher; p50 {rt["p50_s"] * 1e3:.3f} ms (anchor '
                f'{bare["p50_s"] * 1e3:.3f}), max {rt["max_s"] * 1e3:.2f} ms (anchor '
                f'{bare["max_s"] * 1e3:.2f}); received in another process: p99 '
                f'{rt["recv_p99_s"] * 1e3:.2f} ms (anchor {bare["recv_p99_s"] * 1e3:.2f})')))
        rows.append(Row(
            sec, '1 kHz real time: controller answer, p99 after its state', 's',
            ours=rt.get('answer_p99_s'), anchor=bare.get('answer_p99_s'),
            anchor_name='bare controller (no control law)',
            target=Target('value', '<=', 1e-3, 'ours <= 1 ms (the period)'),
            note=rt_err or (f'p50 {rt["answer_p50_s"] * 1e6:.0f} us (anchor '
                            f'{bare["answer_p50_s"] * 1e6:.0f} us); '
                            f'{rt["answered"]:.3f} commands per state')))
        for q, key in (('p50', 'p50_s'), ('p99', 'p99_s')):
            rows.append(Row(
                sec, f'IK request -> solution round trip, {q}', 's',
                ours=value('ik-roundtrip', key), anchor=value('ik-bare', key),
                anchor_name='bare echo, same messages',
                note=err('ik-roundtrip', 'ik-bare') if q == 'p50' else ''))
    return rows


# --------------------------------------------------------------------------- bags

def bag_rows(n_messages: int, raw: dict[str, Any]) -> list[Row]:
    """Bag figures: bench/bench_bag.py (the bag helper's measure()) when present, with anchors
    measured here; otherwise this bench's own record/play cases (ros_bench.py)."""
    sec = 'bags (JointState)'
    try:
        bench_bag = importlib.import_module('bench_bag')
    except ModuleNotFoundError:
        bench_bag = None
    rows: list[Row] = []
    if bench_bag is not None and hasattr(bench_bag, 'measure'):
        with private_domain() as env:
            previous = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID',
                                                       'ROS_AUTOMATIC_DISCOVERY_RANGE')}
            os.environ.update({k: env[k] for k in previous})
            try:
                result = bench_bag.measure(n_messages)
            except Exception as err:  # noqa: BLE001 - reported as a row
                result = {'error': f'{type(err).__name__}: {err}'}
            finally:
                for k, v in previous.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        raw['bench_bag'] = result
        try:
            import bag_anchor
            anchor = bag_anchor.measure(n_messages)
        except Exception as err:  # noqa: BLE001
            anchor = {'error': f'{type(err).__name__}: {err}'}
        raw['mcap_anchor'] = anchor
        # bench_bag's play figure divides by the player's whole wall time (its wait for the
        # subscriber and for the last acks included); this case times the publishing alone,
        # next to a bare publish loop of the same serialised bytes (the anchor of both).
        play = run_case('bag-play', 'single', float(n_messages))
        raw['ros_bench'] = {'bag-play': play}
        rows.extend(_bench_bag_rows(sec, result, anchor, play.get('anchor_rate')))
        rows.append(Row(sec, 'play, flood: publish rate, first to last publish', '1/s',
                        ours=play.get('rate'), anchor=play.get('anchor_rate'),
                        anchor_name=play.get('anchor_name', ''), better='higher',
                        note=play.get('error', '') or play.get('note', '')))
        return rows
    result = {}
    for case in ('bag-record', 'bag-play'):
        result[case] = run_case(case, 'single', float(n_messages))
    raw['ros_bench'] = result
    for case, name in (('bag-record', 'record, flood: messages/s'),
                       ('bag-play', 'play, flood: publish rate, first to last publish')):
        res = result[case]
        rows.append(Row(sec, name, '1/s', ours=res.get('rate'),
                        anchor=res.get('anchor_rate'), anchor_name=res.get('anchor_name', ''),
                        better='higher', note=res.get('error', '') or res.get('note', '')))
    return rows


def _bench_bag_rows(sec: str, r: dict[str, Any], mcap: dict[str, Any],
                    bare_play: float | None) -> list[Row]:
    if 'error' in r:
        return [Row(sec, 'bag tool throughput', '1/s',
                    note=f'MISSING: bench/bench_bag.py measure() failed: {r["error"]}')]
    n = r.get('n_messages')
    flood = r.get('publish_flood_msgs_per_s')

    def kept(prefix: str) -> str:
        got, sent = r.get(f'{prefix}_received'), r.get(f'{prefix}_sent')
        return f'{got} of {sent} received' if got is not None else ''

    mcap_err = f'mcap anchor failed: {mcap["error"]}' if 'error' in mcap else ''
    return [
        Row(sec, f'write {n} messages to a file (no ROS)', '1/s',
            ours=r.get('write_msgs_per_s'), anchor=mcap.get('write_msgs_per_s'),
            anchor_name='mcap Writer, zstd, same chunk size', better='higher',
            note=mcap_err or f'{r.get("write_bytes_per_message", 0):.1f} bytes per message'),
        Row(sec, 'read and check every record (no ROS)', '1/s',
            ours=r.get('read_msgs_per_s'), anchor=mcap.get('read_msgs_per_s'),
            anchor_name='mcap reader, CRCs validated', better='higher', note=mcap_err),
        Row(sec, 'record, flood, recorder on SingleThreadedExecutor', '1/s',
            ours=r.get('record_flood_msgs_per_s'), anchor=flood,
            anchor_name='publish rate of the flood', better='higher',
            note=kept('record_flood') + ' (reliable, depth 1000: the rest is overwritten)'),
        Row(sec, 'record, flood, recorder on EventsExecutor', '1/s',
            ours=r.get('record_flood_events_msgs_per_s'), anchor=flood,
            anchor_name='publish rate of the flood', better='higher',
            note=kept('record_flood_events')),
        Row(sec, 'record at 1 kHz', '1/s', ours=r.get('record_1khz_msgs_per_s'),
            anchor=1000.0, anchor_name='nominal', better='higher', note=kept('record_1khz')),
        Row(sec, 'play, flood (rate 1e6): published / PlayResult.wall_time', '1/s',
            ours=r.get('play_flood_msgs_per_s'), anchor=bare_play,
            anchor_name='bare publish(bytes) loop', better='higher',
            note=kept('play_flood') + '; wall_time includes waiting for the recorder to '
            'subscribe and for the last acks'),
        Row(sec, 'play at 1 kHz (rate 1)', '1/s', ours=r.get('play_1khz_msgs_per_s'),
            anchor=1000.0, anchor_name='nominal', better='higher',
            note=kept('play_1khz') + (
                f'; p99 lateness {r["play_1khz_p99_lateness_s"] * 1e3:.2f} ms'
                if 'play_1khz_p99_lateness_s' in r else '')),
    ]


# --------------------------------------------------------------------------- main

def environment() -> dict[str, Any]:
    info: dict[str, Any] = {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'python': platform.python_version(), 'machine': platform.machine(),
        'cpus': os.cpu_count(), 'load_average': list(os.getloadavg()),
    }
    try:
        info['cpu'] = next(ln.split(':', 1)[1].strip() for ln in open('/proc/cpuinfo')
                           if ln.startswith('model name'))
    except (OSError, StopIteration):
        pass
    for module in ('numpy', 'pinocchio', 'mujoco', 'rclpy'):
        try:
            mod = importlib.import_module(module)
            info[module] = getattr(mod, '__version__', 'installed')
        except Exception:  # noqa: BLE001
            info[module] = None
    if info.get('rclpy') == 'installed':
        from importlib.metadata import PackageNotFoundError, version
        try:
            info['rclpy'] = version('ros-jazzy-rclpy')
        except PackageNotFoundError:
            pass
    try:
        info['git_commit'] = subprocess.run(
            ['git', 'rev-parse', '--short', 'HEAD'], cwd=ROOT, capture_output=True, text=True,
            timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description='arm2r benchmark (see bench/README.md)')
    parser.add_argument('--sections', default=','.join(SECTIONS),
                        help=f'comma-separated subset of {",".join(SECTIONS)}')
    parser.add_argument('--quick', action='store_true',
                        help='shorter runs (N = 1e5 instead of 1e6, 1 s ROS cases)')
    parser.add_argument('--out', default=os.path.join(ROOT, 'out', 'bench.json'))
    args = parser.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(',') if s.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f'unknown section(s) {", ".join(unknown)} '
                     f'(choose from {", ".join(SECTIONS)})')

    started = time.perf_counter()
    p = ArmParams()
    rows: list[Row] = []
    raw: dict[str, Any] = {}
    physics_ok = True
    timings: dict[str, float] = {}
    for section in sections:
        t0 = time.perf_counter()
        print(f'[bench] {section} ...', file=sys.stderr, flush=True)
        if section == 'agreement':
            new, physics_ok = agreement_rows(100 if args.quick else 300)
        elif section == 'scalar':
            new = core_bench.scalar_rows(p, repeats=5 if args.quick else 15)
        elif section == 'batch':
            sizes = (10 ** 4, 10 ** 5) if args.quick else (10 ** 4, 10 ** 6)
            new = core_bench.batch_rows(p, sizes=sizes, ik_size=10 ** 5 if args.quick else 10 ** 6)
        elif section == 'ros':
            raw['ros'] = {}
            new = ros_rows(1.0 if args.quick else 2.0, raw['ros'], rounds=1 if args.quick else 2)
        else:
            raw['bags'] = {}
            new = bag_rows(2000 if args.quick else 20000, raw['bags'])
        rows.extend(new)
        timings[section] = time.perf_counter() - t0

    table = format_table(rows)
    env = environment()
    total = time.perf_counter() - started
    print()
    print(f'arm2r bench, {env["date"]}, commit {env.get("git_commit", "?")}, '
          f'{env.get("cpu", "?")} x{env["cpus"]}, load {env["load_average"][0]:.2f}; '
          f'numpy {env["numpy"]}, pinocchio {env["pinocchio"]}, mujoco {env["mujoco"]}, '
          f'rclpy {env["rclpy"]}; {total:.0f} s')
    print(table)
    met = [r for r in rows if r.target is not None and r.met is not None]
    print(f'\ntargets met: {sum(bool(r.met) for r in met)} of {len(met)} measured '
          f'({sum(r.target is not None for r in rows)} with a target)')
    if not physics_ok:
        print('\nERROR: arm2r and the peer engines disagree (see the agreement rows): the '
              'speed comparison is of different physics', file=sys.stderr)

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, 'w') as f:
        json.dump({'environment': env, 'seconds': timings, 'rows': [r.as_json() for r in rows],
                   'raw': raw, 'table': table}, f, indent=2, default=str)
    print(f'\nwrote {args.out}')
    return 0 if physics_ok else 1


if __name__ == '__main__':
    sys.exit(main())
