"""Optional dependencies of the executables: a missing one is one line and exit 1.

The core needs numpy only; ``bag`` and ``demo`` also need the MCAP packages (requirements.txt,
installed by ``make venv``). Their console scripts check here before importing what needs them,
so a user without them reads one line, not a ModuleNotFoundError traceback.

Example:
    >>> missing(['math', 'no_such_module_here'])
    ['no_such_module_here']
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Sequence

#: What ``bag`` and ``demo`` need beyond the core (import names).
BAG_MODULES = ('mcap', 'zstandard')


def missing(modules: Sequence[str]) -> list[str]:
    """The modules of ``modules`` that cannot be imported (checked without importing them)."""
    out = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent package missing, or sys.modules[name] = None
            found = False
        if not found:
            out.append(name)
    return out


def run_with(modules: Sequence[str], prog: str, load_main: Callable[[], Callable[..., int]],
             argv: Sequence[str] | None = None) -> int:
    """``load_main()(argv)`` if every module is importable, else one line on stderr, exit 1."""
    absent = missing(modules)
    if absent:
        print(f'error: {prog} needs the Python package(s) {", ".join(absent)} (pip install -r '
              f'requirements.txt, or make venv)', file=sys.stderr)
        return 1
    return load_main()(argv)


def bag_main(argv: Sequence[str] | None = None) -> int:
    """Console script ``bag`` (:func:`arm2r.bag.cli.main`)."""
    def load():
        from arm2r.bag.cli import main
        return main
    return run_with(BAG_MODULES, 'bag', load, argv)


def demo_main(argv: Sequence[str] | None = None) -> int:
    """Console script ``demo`` (:func:`arm2r.demo.main`)."""
    def load():
        from arm2r.demo import main
        return main
    return run_with(BAG_MODULES, 'demo', load, argv)


__all__ = ['BAG_MODULES', 'bag_main', 'demo_main', 'missing', 'run_with']
