"""The closed loop against its bare anchor, interleaved: ``loop_ratios.py [--rounds 3]``.

Runs ``ros_bench.py`` cases in pairs, the bare ping-pong anchor and the arm2r lockstep loop
back to back (1, 2 and 3 processes; both executors unless ``--executor``), each case in its
own process and private ROS_DOMAIN_ID (bench/domain.py), ``--rounds`` times, and prints one
markdown row per (processes, executor): the cycle times of each round, the median ratio, and
the load average around the runs. ``--tree DIR`` also runs the lockstep cases of another
checkout (``git worktree add /tmp/benchold <commit>`` with ``.venv`` symlinked) in the same
rounds, for a before/after on one machine state. Cycle time = 1 / cycles per second
(ros_bench.py's ``cycle_s``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from domain import private_domain  # noqa: E402

PAIRS = {1: ('pingpong-1proc', 'lockstep-1proc'), 2: ('pingpong-2proc', 'lockstep-2proc'),
         3: ('pingpong-3proc', 'lockstep-3proc')}


def run_case(tree: str, case: str, kind: str, duration: float) -> float | None:
    """cycle_s of one ros_bench case (None when it failed; one retry, as run.py does)."""
    script = os.path.join(tree, 'bench', 'ros_bench.py')
    for _ in range(2):
        with private_domain() as env:
            out = subprocess.run([sys.executable, script, case, '--executor', kind,
                                  '--duration', str(duration)], env=env, capture_output=True,
                                 text=True, timeout=120, cwd=tree)
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
        result = json.loads(lines[-1]) if lines else {}
        if 'cycle_s' in result:
            return result['cycle_s']
    return None


def _us(values: list[float | None]) -> str:
    return ', '.join('-' if v is None else f'{v * 1e6:.0f}' for v in values)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description='lockstep vs bare, interleaved')
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--duration', type=float, default=3.0)
    parser.add_argument('--executor', choices=('single', 'events', 'both'), default='both')
    parser.add_argument('--processes', default='1,2,3')
    parser.add_argument('--tree', help='another checkout whose lockstep cases run alongside')
    args = parser.parse_args(argv)
    kinds = ('single', 'events') if args.executor == 'both' else (args.executor,)
    here = os.path.dirname(HERE)
    print('| processes | executor | bare (us) | arm2r (us) | ratio (median)'
          + (' | other tree (us) | arm2r / other tree (median)' if args.tree else '')
          + ' | load |')
    print('|---|---|---|---|---|' + ('---|---|' if args.tree else '') + '---|')
    for n in (int(p) for p in args.processes.split(',')):
        anchor, case = PAIRS[n]
        for kind in kinds:
            load0 = os.getloadavg()[0]
            bare, ours, other = [], [], []
            for _ in range(args.rounds):
                bare.append(run_case(here, anchor, kind, args.duration))
                ours.append(run_case(here, case, kind, args.duration))
                if args.tree:
                    other.append(run_case(args.tree, case, kind, args.duration))
            ratios = [o / b for o, b in zip(ours, bare, strict=True) if o and b]
            row = (f'| {n} | {kind} | {_us(bare)} | {_us(ours)} | '
                   f'{statistics.median(ratios):.2f}x' if ratios else '-')
            if args.tree:
                vs = [o / t for o, t in zip(ours, other, strict=True) if o and t]
                row += f' | {_us(other)} | ' + (f'{statistics.median(vs):.2f}' if vs else '-')
            print(row + f' | {load0:.1f}-{os.getloadavg()[0]:.1f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
