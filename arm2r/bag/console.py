"""What the ``bag`` commands show a person: status lines, sizes, ``bag info`` text, signals.

ROS-free: the recorder and player nodes (:mod:`arm2r.bag.record`, :mod:`arm2r.bag.play`) and the
command line (:mod:`arm2r.bag.cli`) write through a :class:`Console`; the nodes hand it a
fallback (their ROS logger) for the warnings of a run without a stream.

Example:
    >>> human_size(512), human_size(27750)
    ('512 B', '27.1 KiB')
    >>> progress_text(1.0, 4.0, 2.0)
    '[########......................]  25%    2.0 / 8.0 s (x2)'
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable
from typing import TextIO

from arm2r.bag.mcap_io import BagSummary
from arm2r.stamps import NS_PER_S


def human_size(size: float) -> str:
    """``27.1 KiB`` style size (bytes, binary units), as ros2 bag info prints it."""
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.0f} {unit}' if unit == 'B' else f'{size:.1f} {unit}'
        size /= 1024.0
    return f'{size:.1f} GiB'


def progress_text(elapsed: float, total: float, rate: float, width: int = 30) -> str:
    """A replay's progress bar: ``elapsed`` of ``total`` wall s at ``rate``, shown in bag s."""
    fraction = 1.0 if total <= 0 else min(1.0, elapsed / total)
    filled = int(round(fraction * width))
    return (f'[{"#" * filled}{"." * (width - filled)}] {fraction:4.0%} '
            f'{elapsed * rate:6.1f} / {total * rate:.1f} s (x{rate:g})')


class Console:
    """One-line messages (``bag <command>: ...``) and a throttled status line on a stream.

    On a terminal the status line is redrawn in place; otherwise each update is a new line, so a
    pipe or a log file (or a test reading stderr) sees every update. With no stream, messages
    are dropped and :meth:`warn` goes to ``fallback`` (a node's ROS logger).
    """

    def __init__(self, command: str, stream: TextIO | None,
                 fallback: Callable[[str], object] | None = None) -> None:
        self.command = command
        self.stream = stream
        self.fallback = fallback
        self.tty = bool(stream is not None and hasattr(stream, 'isatty') and stream.isatty())
        self._status_shown = False
        self._last_status = None

    def say(self, text: str) -> None:
        if self.stream is None:
            return
        self._end_status()
        self.stream.write(f'bag {self.command}: {text}\n')
        self.stream.flush()

    def warn(self, text: str) -> None:
        """A ``warning:`` line on the stream, or ``fallback(text)`` when there is none."""
        if self.stream is not None:
            self.say(f'warning: {text}')
        elif self.fallback is not None:
            self.fallback(text)

    def status(self, text: str, *, changed: bool = True) -> None:
        if self.stream is None or (not changed and not self.tty) or text == self._last_status:
            return
        self._last_status = text
        if self.tty:
            self.stream.write(f'\r{text}\x1b[K')
            self._status_shown = True
        else:
            self.stream.write(f'bag {self.command}: {text}\n')
        self.stream.flush()

    def _end_status(self) -> None:
        if self._status_shown:
            self.stream.write('\n')
            self._status_shown = False

    def close(self) -> None:
        if self.stream is not None:
            self._end_status()
            self.stream.flush()


class StopFlag:
    """SIGINT/SIGTERM set a flag the spin loop checks, so a signal never lands mid-write.

    A second SIGINT raises KeyboardInterrupt (the user insists). Handlers are installed only
    from the main thread (Python's rule) and :meth:`restore` puts the previous ones back.
    """

    def __init__(self) -> None:
        self.is_set = False
        self.signal_name = ''
        self._previous: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:
        if self.is_set and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.is_set = True
        self.signal_name = signal.Signals(signum).name

    def install(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


def format_time(stamp_ns: int) -> str:
    """A log time (ns since the epoch) as local date and time plus exact seconds."""
    seconds, nanoseconds = divmod(stamp_ns, NS_PER_S)
    local = time.strftime('%b %e %Y %H:%M:%S', time.localtime(seconds))
    return f'{local}.{nanoseconds:09d} ({seconds}.{nanoseconds:09d})'


def format_info(summary: BagSummary) -> str:
    """``ros2 bag info``-style text for a :class:`BagSummary` (plus rate per topic)."""
    files = summary.files or [summary.path]
    lines = [f'Files:             {files[0]}'] + [' ' * 19 + name for name in files[1:]] + [
        f'Bag size:          {human_size(summary.size_bytes)}',
        'Storage id:        mcap',
    ]
    if summary.ros_distro:
        lines.append(f'ROS Distro:        {summary.ros_distro}')
    lines += [
        f'Profile:           {summary.profile or "(none)"}',
        f'Library:           {summary.library or "(none)"}',
        f'Compression:       {summary.compression or "none"} ({summary.chunk_count} chunks)',
        f'Duration:          {summary.duration_ns / NS_PER_S:.9f}s',
    ]
    if summary.start_ns is not None:
        lines += [f'Start:             {format_time(summary.start_ns)}',
                  f'End:               {format_time(summary.end_ns)}']
    lines.append(f'Messages:          {summary.message_count}')
    label = 'Topic information: '
    if not summary.topics:
        lines.append(label + '(no topics)')
    width = max((len(t) for t in summary.topics), default=0)
    type_width = max((len(t.type_name) for t in summary.topics.values()), default=0)
    for index, topic in enumerate(summary.topics.values()):
        frequency = topic.frequency_hz
        rate = '-' if frequency is None else f'{frequency:.2f} Hz'
        lines.append(
            (label if index == 0 else ' ' * len(label))
            + f'Topic: {topic.topic:<{width}} | Type: {topic.type_name:<{type_width}} | '
            f'Count: {topic.count} | Frequency: {rate} | '
            f'Serialization Format: {topic.message_encoding}')
    return '\n'.join(lines)


__all__ = ['Console', 'StopFlag', 'format_info', 'format_time', 'human_size', 'progress_text']
