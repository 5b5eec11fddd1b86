"""arm2r.ros.process: an executable's signals from its first import, and the heap policy that
gives a huge message's memory back. Each case runs in a fresh interpreter (signals and malloc
settings are per process); none needs DDS but the last, which runs a node through run_node."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _python(code: str, env: dict[str, str] | None = None, timeout: float = 60.0
            ) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', textwrap.dedent(code)], cwd=REPO, text=True,
                          capture_output=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))


# Allocates and frees a 10 MiB block four times and prints how much stays resident (MiB).
# glibc raises its mmap threshold to the size of the first block freed (and the heap's trim
# threshold to twice that), so without a fixed threshold the later blocks come from the heap
# and stay resident.
_HEAP = """
import sys
from arm2r.ros import process
def rss():
    with open('/proc/self/status') as status:
        return next(int(l.split()[1]) for l in status if l.startswith('VmRSS:')) / 1024
print(process.return_large_blocks() if sys.argv[1] == 'fix' else 'unset')
base = rss()
for _ in range(4):
    block = b'y' * (10 << 20)
    del block
print(f'{rss() - base:.1f}')
"""


def _kept_mib(mode: str, env: dict[str, str] | None = None) -> tuple[str, float]:
    from arm2r.ros.process import MALLOC_ENV

    clean = {k: v for k, v in os.environ.items() if k not in MALLOC_ENV}
    result = subprocess.run([sys.executable, '-c', _HEAP, mode], cwd=REPO, text=True,
                            capture_output=True, timeout=60, env=dict(clean, **(env or {})))
    assert result.returncode == 0, result.stderr
    answer, kept = result.stdout.split()
    return answer, float(kept)


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc and /proc')
def test_a_freed_huge_block_goes_back_to_the_os():
    """What a 10 MB message leaves behind once it is rejected and freed: nothing with the fixed
    threshold, a whole block without it (the control: glibc's dynamic threshold, else this test
    would test nothing)."""
    assert _kept_mib('fix') == ('True', pytest.approx(0.0, abs=2.0))
    answer, kept = _kept_mib('unset')
    assert answer == 'unset' and kept >= 8.0


@pytest.mark.parametrize('env', [
    {'MALLOC_MMAP_THRESHOLD_': str(16 << 20), 'MALLOC_TRIM_THRESHOLD_': str(32 << 20)},
    {'GLIBC_TUNABLES': 'glibc.malloc.mmap_threshold=16777216:'
                       'glibc.malloc.trim_threshold=33554432'}])
def test_thresholds_set_in_the_environment_are_left_as_they_are(env):
    """glibc's malloc tuned from the environment stays as it was set: with these thresholds
    the 10 MiB blocks come from the heap and stay resident (set over, they would not)."""
    answer, kept = _kept_mib('fix', env)
    assert answer == 'False' and kept >= 8.0


_STARTING = """
import os, signal, sys
sys.argv[0] = {argv0!r}  # as the console script of that name
import arm2r  # installs the stop handler first thing (arm2r.ros.process)
os.kill(os.getpid(), signal.SIGINT)  # lands while the executable is still importing
import time
time.sleep(5)
print('still running')
"""


def test_a_signal_while_an_executable_imports_is_a_quiet_exit_0():
    """Ctrl-C while ``dynamics_node`` still loads numpy and rclpy: there is nothing to shut
    down, so the process ends at once, exit 0, no KeyboardInterrupt traceback."""
    result = _python(_STARTING.format(argv0='dynamics_node'), timeout=20)
    assert (result.returncode, result.stdout, result.stderr) == (0, '', '')


def test_a_library_user_keeps_the_keyboard_interrupt():
    """``import arm2r`` in a process that is not an arm2r executable (a test, a notebook)
    leaves SIGINT to Python: KeyboardInterrupt, as that program expects."""
    result = _python(_STARTING.format(argv0='my_script.py'), timeout=20)
    assert result.returncode in (1, -signal.SIGINT) and 'KeyboardInterrupt' in result.stderr
    assert 'still running' not in result.stdout


_NODE = """
import sys
import rclpy
from rclpy.node import Node
from arm2r.ros.common import run_node
def rss():
    with open('/proc/self/status') as status:
        return next(int(l.split()[1]) for l in status if l.startswith('VmRSS:')) / 1024
class Huge(Node):
    # Holds and frees 10 MiB strings as a rejected 10 MB frame_id does, then stops.
    def __init__(self):
        super().__init__('huge_frees')
        self.create_timer(0.05, self.tick)
        self.n = 0
    def tick(self):
        text = 'x' * (10 << 20)
        del text
        self.n += 1
        if self.n == 1:
            self.base = rss()
        elif self.n == 4:
            print(f'{rss() - self.base:.1f}', flush=True)
            rclpy.shutdown()
sys.exit(run_node(Huge, sys.argv))
"""


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='glibc and /proc')
@pytest.mark.parametrize('executor', ['single', 'events'])
def test_run_node_gives_freed_huge_blocks_back(executor):
    """Every executable's run_node sets the heap policy before rclpy starts: the node's
    10 MiB strings, once freed, leave nothing resident (10 MiB each without it). The node
    ends with rclpy.shutdown() from its callback: exit 0 on either executor (the
    EventsExecutor raises ExternalShutdownException out of spin_once)."""
    # in this session's ROS_DOMAIN_ID (conftest)
    result = _python(_NODE, env={'ARM2R_EXECUTOR': executor})
    assert result.returncode == 0, result.stderr[-2000:]
    assert float(result.stdout.split()[-1]) == pytest.approx(0.0, abs=2.0)


_STOPPED = """
import atexit, sys
from rclpy.node import Node
from arm2r.ros.common import run_node
atexit.register(print, 'interpreter teardown ran', flush=True)
class Ticking(Node):
    def __init__(self):
        super().__init__('ticking')
        self.create_timer(0.01, self.tick)
        self.said = False
    def tick(self):
        if not self.said:
            print('spinning', flush=True)
            self.said = True
        print('tick')  # stays in the pipe's buffer until the exit flushes it
sys.exit(run_node(Ticking, sys.argv))
"""


def test_a_signalled_node_ends_after_its_bounded_shutdown_without_the_teardown():
    """After SIGINT the nodes and the context are destroyed (bounded), stdout is flushed and
    the process ends with exit 0 there: the interpreter's teardown, which no bound covers
    (250-500 ms on a loaded machine), and its atexit handlers do not run."""
    process = subprocess.Popen([sys.executable, '-c', _STOPPED], cwd=REPO, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert process.stdout.readline().strip() == 'spinning'
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=20)
    finally:
        process.kill()
    assert process.returncode == 0, err[-2000:]
    assert 'tick' in out and 'interpreter teardown ran' not in out
    assert 'Traceback' not in err


_EARLIEST = """
import os, signal, sys
class SignalOnImport:
    # Sends SIGINT the moment arm2r.ros.process imports `threading` (a fresh interpreter has not
    # loaded it yet): inside the executable's own first import, before StopSignals exists.
    def find_spec(self, name, path=None, target=None):
        if name == 'threading':
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, SignalOnImport())
sys.argv[0] = 'dynamics_node'
import arm2r
print('not reached')
"""


def test_a_signal_during_the_executables_first_import_is_a_quiet_exit_0():
    """The first handler is in place before arm2r.ros.process imports anything but os, sys and
    signal's C half: a signal while it imports the rest ends the process, exit 0, silently
    (it was a KeyboardInterrupt traceback, exit -2, in a window of ~8 ms at load 5-7)."""
    assert 'threading' not in _python('import sys; print(sorted(sys.modules))').stdout
    result = _python(_EARLIEST, timeout=20)
    assert (result.returncode, result.stdout, result.stderr) == (0, '', '')
