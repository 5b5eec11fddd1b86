"""Time in arm2r: integer nanoseconds, as ``builtin_interfaces/Time`` and rosbag2 keep it.

Sim time and every stamp are integers of ns (exact: period k of the simulator is stamped
``k * period_ns``); floats of seconds appear only in parameters and in text for people.

Example:
    >>> seconds_to_ns(0.001)
    1000000
    >>> format_seconds(1_500_000_000), format_seconds(20_000_000), format_seconds(0)
    ('1.5 s', '0.02 s', '0 s')
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Seconds (float) -> integer nanoseconds, rounded to nearest (parameters, timeouts)."""
    return int(round(seconds * NS_PER_S))


def format_seconds(ns: int) -> str:
    """Integer ns as seconds for a log line or a reason: at most 9 decimals, no trailing zeros."""
    return f'{ns / NS_PER_S:.9f}'.rstrip('0').rstrip('.') + ' s'


__all__ = ['NS_PER_S', 'format_seconds', 'seconds_to_ns']
