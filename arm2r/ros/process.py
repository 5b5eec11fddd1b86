"""The life of an arm2r executable's process: its ROS arguments, its signals, its exit.

* :func:`check_ros_args` validates the ``--ros-args`` section before rcl sees it, so a missing
  or malformed ``--params-file``, a ``-p`` without ``:=`` or an unknown flag is one line and
  exit code 1 (rcl would print its own log line and raise a multi-line error).
* :class:`StopSignals` turns SIGINT and SIGTERM into a flag the spin loop polls. Nothing is
  raised from the handler, so a signal that lands inside an executor callback (in C++ on the
  EventsExecutor) can neither abort the process (``terminate called ... KeyboardInterrupt``)
  nor shut the context down under a callback that is publishing. rclpy's own handlers are
  therefore not installed (``SignalHandlerOptions.NO``). Before it exists (this module's own
  imports), a first handler ends a starting executable at once, exit code 0.
* :func:`hard_exit_after` bounds the shutdown: if destroying the nodes and the context (DDS
  participant teardown) does not finish in time, the process flushes its output and exits with
  the code it was going to return (Fast DDS can hang in ``destroy_participant``).
* :func:`return_large_blocks` keeps glibc's mmap threshold fixed, so the memory of a huge
  message (a peer's 10 MB string) goes back to the OS once it is rejected.

Example:
    >>> check_ros_args(['prog', '--ros-args', '-p', 'dt:=0.002', '-r', '__ns:=/left'])
    >>> check_ros_args(['prog', '--ros-args', '-p', 'dt'])
    Traceback (most recent call last):
    ...
    ValueError: --ros-args: '-p dt' must be name:=value (e.g. -p dt:=0.002)
"""

from __future__ import annotations

# This module loads first in every executable, and until a handler is in place a signal is
# Python's KeyboardInterrupt: the first one is installed before anything else is imported.
import os
import sys

import _signal  # signal's C half, loaded by every interpreter (`signal` costs ~3 ms of enums)

#: The console scripts of setup.py that run :func:`arm2r.ros.common.run_node` (``ros2 run arm2r
#: <name>``, ``.venv/bin/<name>``); ``bag`` and ``demo`` handle their signals themselves.
EXECUTABLES = ('dynamics_node', 'kinematics_node', 'torque_controller_node', 'bringup')


def started_as_executable() -> bool:
    """True when this process is one of :data:`EXECUTABLES`: its console script, or ``python -m
    arm2r.ros.<module>``."""
    argv = getattr(sys, 'orig_argv', sys.argv)
    if '-m' in argv[1:-1]:
        return argv[argv.index('-m') + 1].removeprefix('arm2r.ros.') in EXECUTABLES
    return os.path.basename(sys.argv[0]) in EXECUTABLES


def _exit_at_once(signum: int, frame: object) -> None:
    os._exit(0)  # still importing: nothing to shut down or flush


#: Python's own handlers, which the early one stands in for until StopSignals is installed.
_PYTHON_HANDLERS = {_signal.SIGINT: _signal.getsignal(_signal.SIGINT),
                    _signal.SIGTERM: _signal.getsignal(_signal.SIGTERM)}
if started_as_executable() and _PYTHON_HANDLERS[_signal.SIGINT] is _signal.default_int_handler:
    try:  # until catch_signals_from_start (below) replaces them with StopSignals
        _signal.signal(_signal.SIGINT, _exit_at_once)
        _signal.signal(_signal.SIGTERM, _exit_at_once)
    except ValueError:  # not the main thread: catch_signals_from_start skips it too
        pass

import signal  # noqa: E402
import threading  # noqa: E402
from collections.abc import Sequence  # noqa: E402

#: ROS argument flags that take a value (rcl's arguments.c, Jazzy).
_WITH_VALUE = {
    '-p': 'name:=value', '--param': 'name:=value', '-r': 'from:=to', '--remap': 'from:=to',
    '--params-file': 'FILE', '-e': 'ENCLAVE', '--enclave': 'ENCLAVE',
    '--log-level': 'LEVEL', '--log-file-name': 'NAME', '--log-config-file': 'FILE',
}
_FLAGS = {
    '--enable-rosout-logs', '--disable-rosout-logs', '--enable-stdout-logs',
    '--disable-stdout-logs', '--enable-external-lib-logs', '--disable-external-lib-logs',
}
_EXAMPLES = {'-p': '-p dt:=0.002', '--param': '--param dt:=0.002',
             '-r': '-r __ns:=/left_arm', '--remap': '--remap __ns:=/left_arm'}


def _ros_sections(argv: Sequence[str]) -> list[list[str]]:
    sections, current = [], None
    for arg in argv:
        if arg == '--ros-args':
            current = []
            sections.append(current)
        elif arg == '--':
            current = None
        elif current is not None:
            current.append(arg)
    return sections


def check_ros_args(argv: Sequence[str]) -> None:
    """Raise ValueError (one line) for a ``--ros-args`` section rcl would refuse."""
    for args in _ros_sections(argv):
        i = 0
        while i < len(args):
            flag = args[i]
            if flag in _FLAGS:
                i += 1
                continue
            if flag not in _WITH_VALUE:
                raise ValueError(f'--ros-args: unknown argument {flag!r} (see '
                                 f'https://docs.ros.org/en/jazzy/How-To-Guides/'
                                 f'Node-arguments.html)')
            if i + 1 >= len(args):
                raise ValueError(f'--ros-args: {flag} needs a value ({_WITH_VALUE[flag]})')
            value = args[i + 1]
            if flag in ('-p', '--param', '-r', '--remap'):
                name, sep, _ = value.partition(':=')
                if not sep or not name:
                    raise ValueError(f'--ros-args: {flag + " " + value!r} must be '
                                     f'{_WITH_VALUE[flag]} (e.g. {_EXAMPLES[flag]})')
            elif flag == '--params-file':
                check_params_file(value)
            i += 2


def check_params_file(path: str) -> None:
    """Raise ValueError (one line) unless ``path`` is a readable ROS 2 parameters YAML file:
    a mapping of node names to ``{ros__parameters: {...}}``."""
    from pathlib import Path

    import yaml

    file = Path(path)
    if not file.is_file():
        raise ValueError(f'--params-file {path}: no such file')
    try:
        data = yaml.safe_load(file.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f'--params-file {path}: cannot be read ({err})') from None
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(err, 'problem', None) or type(err).__name__
        raise ValueError(f'--params-file {path}: not valid YAML{where}: {problem}') from None
    if data is None:
        return
    if not isinstance(data, dict):
        raise ValueError(f'--params-file {path}: must map node names to '
                         f'{{ros__parameters: ...}} (got {type(data).__name__})')
    _check_sections(path, data, depth=0)


def _check_sections(path: str, data: dict, depth: int) -> None:
    # A section is a node ({ros__parameters: {...}}) or a namespace level holding sections.
    for key, section in data.items():
        ok = isinstance(section, dict) and depth < 16
        if ok and 'ros__parameters' in section:
            ok = isinstance(section['ros__parameters'], dict | None)
        elif ok:
            _check_sections(path, section, depth + 1)
        if not ok:
            raise ValueError(f'--params-file {path}: section {str(key)[:80]!r} must hold '
                             f'ros__parameters: {{name: value, ...}}')


class StopSignals:
    """SIGINT / SIGTERM recorded as a flag (``is_set``), never raised; a context manager that
    installs the handlers and restores the previous ones.

    Further signals change nothing: Ctrl-C on ``ros2 launch`` reaches each node twice (from
    the terminal's process group and forwarded by launch), and the bounded shutdown
    (:func:`hard_exit_after`) already guarantees the exit.
    """

    def __init__(self, exit_at_once: bool = False) -> None:
        self.event = threading.Event()
        self.signal_name = ''
        #: True while there is nothing to shut down (the process is still importing): a
        #: signal then ends the process at once, exit code 0.
        self.exit_at_once = exit_at_once
        self._previous: dict[int, object] = {}

    @property
    def is_set(self) -> bool:
        return self.event.is_set()

    def _handler(self, signum: int, frame: object) -> None:
        if self.exit_at_once:
            flush_and_exit(0)
        if self.event.is_set():
            return
        self.signal_name = signal.Signals(signum).name
        self.event.set()

    def __enter__(self) -> StopSignals:
        if not self._previous:  # entered once (catch_signals_from_start, then run_node)
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


#: The stop flag of this process once :func:`catch_signals_from_start` installed it.
EARLY_STOP: StopSignals | None = None


def catch_signals_from_start() -> None:
    """In an arm2r executable, record SIGINT / SIGTERM as a stop flag from the first import on.

    A Ctrl-C while the process still imports numpy and rclpy (~1-3 s on a loaded machine)
    would otherwise end it with a KeyboardInterrupt traceback and exit status -2; until
    :func:`arm2r.ros.common.run_node` starts ROS, a signal ends the process at once with exit
    code 0 (there is nothing to shut down yet). A library user's process (tests, notebooks)
    keeps its own handlers.
    """
    global EARLY_STOP
    if EARLY_STOP is None and threading.current_thread() is threading.main_thread() \
            and started_as_executable():
        EARLY_STOP = StopSignals(exit_at_once=True).__enter__()
        for signum, previous in EARLY_STOP._previous.items():
            if previous is _exit_at_once:  # what leaving StopSignals restores: Python's own
                EARLY_STOP._previous[signum] = _PYTHON_HANDLERS[signum]


def flush_and_exit(code: int) -> None:
    """Flush stdout / stderr and end the process now (no interpreter teardown)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001, S110 - a closed pipe must not keep us alive
            pass
    os._exit(code)


class _ExitBound:
    """The two clocks of :func:`hard_exit_after`; ``cancel()`` stops both."""

    def __init__(self, timer: threading.Timer, c_timer: object | None) -> None:
        self._timer = timer
        self._c_timer = c_timer

    def cancel(self) -> None:
        self._timer.cancel()
        if self._c_timer is not None:
            _cancel_c_exit_timer(self._c_timer)
        else:
            import faulthandler

            faulthandler.cancel_dump_traceback_later()


def hard_exit_after(seconds: float, code: int) -> _ExitBound:
    """End the process with ``code`` after ``seconds`` unless cancelled (call ``cancel()`` on
    the result when the shutdown finished).

    A daemon timer thread does it, flushing stdout and stderr first; it needs the GIL, and a
    teardown hung in C while holding the GIL would stop it too. So a second clock, 0.5 s later,
    needs no Python at all: a POSIX timer whose expiry starts a thread in C that calls
    ``_exit(code)`` (:func:`_c_exit_timer`). Where there is none (not glibc), faulthandler's C
    watchdog ends the process instead, with exit code 1.
    """
    timer = threading.Timer(seconds, flush_and_exit, args=(code,))
    timer.daemon = True
    timer.start()
    c_timer = _c_exit_timer(seconds + 0.5, code)
    if c_timer is None:
        import faulthandler

        global _DEVNULL
        if _DEVNULL is None:
            _DEVNULL = open(os.devnull, 'w')  # noqa: SIM115 - kept for the process's life
        faulthandler.dump_traceback_later(seconds + 0.5, exit=True, file=_DEVNULL)
    return _ExitBound(timer, c_timer)


def _c_exit_timer(seconds: float, code: int) -> object | None:
    """A timer_create(2) timer on CLOCK_MONOTONIC with SIGEV_THREAD notification whose function
    is libc's ``_exit`` and whose value is ``code``: after ``seconds`` glibc calls
    ``_exit(code)`` from a new thread, whatever holds the GIL. None where that cannot be set
    up. The struct layouts are glibc's on 64-bit Linux (``struct sigevent``: 64 bytes)."""
    import ctypes

    class SigevThread(ctypes.Structure):
        _fields_ = [('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p)]

    class SigevUnion(ctypes.Union):
        _fields_ = [('pad', ctypes.c_int * 12), ('thread', SigevThread)]

    class Sigevent(ctypes.Structure):
        _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int),
                    ('notify', ctypes.c_int), ('un', SigevUnion)]

    class Timespec(ctypes.Structure):
        _fields_ = [('sec', ctypes.c_long), ('nsec', ctypes.c_long)]

    class Itimerspec(ctypes.Structure):
        _fields_ = [('interval', Timespec), ('value', Timespec)]

    sigev_thread, clock_monotonic = 2, 1  # glibc's signal.h, time.h
    if not sys.platform.startswith('linux') or ctypes.sizeof(Sigevent) != 64 or \
            ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    try:
        libc = ctypes.CDLL(None)
        event = Sigevent(value=code or None, notify=sigev_thread)
        event.un.thread.function = ctypes.cast(libc._exit, ctypes.c_void_p).value
        timer_id = ctypes.c_void_p()
        if libc.timer_create(clock_monotonic, ctypes.byref(event), ctypes.byref(timer_id)):
            return None
        whole = int(seconds)
        when = Itimerspec(value=Timespec(whole, int((seconds - whole) * 1e9)))
        if libc.timer_settime(timer_id, 0, ctypes.byref(when), None):
            libc.timer_delete(timer_id)
            return None
    except (OSError, AttributeError):
        return None
    return timer_id


def _cancel_c_exit_timer(timer_id: object) -> None:
    import ctypes

    ctypes.CDLL(None).timer_delete(timer_id)


_DEVNULL = None

#: Bytes from which glibc serves an allocation with its own mmap (and unmaps it when freed):
#: glibc's own initial value, kept fixed (:func:`return_large_blocks`).
MMAP_THRESHOLD = 128 * 1024
#: The environment variables that set these thresholds from outside (glibc's own names).
MALLOC_ENV = ('MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_', 'GLIBC_TUNABLES')


def return_large_blocks(threshold: int = MMAP_THRESHOLD) -> bool:
    """Fix glibc's mmap threshold at ``threshold`` bytes, so every freed block of that size or
    more goes back to the OS; True when set, False where there is nothing to set (not glibc)
    or the user set the thresholds in the environment (:data:`MALLOC_ENV`, left as they are).

    Why: glibc raises the threshold to the size of each mmapped block freed (up to 32 MiB), so
    after one 10 MB message (Fast DDS's reassembly, rclpy's C copy, the Python object) every
    later one is served from the heap, whose freed top is kept: measured +10 MiB more resident
    memory per huge message size seen (docs/reliability.md). A node's own messages are < 1 kB,
    far below the threshold: nothing in its loop pays an mmap.
    """
    import ctypes

    if any(name in os.environ for name in MALLOC_ENV):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's malloc.h
    return mallopt(m_mmap_threshold, threshold) == 1 and \
        mallopt(m_trim_threshold, 2 * threshold) == 1


__all__ = ['EARLY_STOP', 'EXECUTABLES', 'MALLOC_ENV', 'MMAP_THRESHOLD', 'StopSignals',
           'catch_signals_from_start', 'check_params_file', 'started_as_executable',
           'check_ros_args', 'flush_and_exit', 'hard_exit_after', 'return_large_blocks']
