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


#: While joint_states has more than one publisher, the followed simulator's next state is at
#: most this far (sim time) after the last accepted one: one publish period (10 ms by default,
#: 10 s at the slowest publish_rate of 0.1 Hz) or a ~/reset's jump of one period.
MAX_FOLLOWED_STEP_NS = 10 * NS_PER_S


def foreign_state_reason(stamp_ns: int, last_ns: int) -> str | None:
    """One simulator followed among several joint_states publishers, by stamps alone (ns).

    None when a state stamped ``stamp_ns`` can be the followed source's next after the last
    accepted one, ``last_ns``: ``0 < stamp_ns - last_ns <= MAX_FOLLOWED_STEP_NS``. Else the
    rejection reason: it is another source's, a replay or a second simulator (at or before the
    last accepted), or a publisher of wall-clock stamps next to a simulation (far after it).
    Ask only while the topic has more than one publisher and the followed one is not quiet
    (with one publisher a stamp going back is a restarted simulator).

    Example:
        >>> foreign_state_reason(2_000_000, 1_000_000) is None
        True
        >>> foreign_state_reason(1_000_000, 2_000_000)
        'joint state from another source: stamp 0.001 s is not after 0.002 s, the last accepted (joint_states has more than one publisher)'
    """  # noqa: E501 - the doctest output line cannot be wrapped
    step = stamp_ns - last_ns
    if 0 < step <= MAX_FOLLOWED_STEP_NS:
        return None
    how = 'not after' if step <= 0 else f'more than {format_seconds(MAX_FOLLOWED_STEP_NS)} after'
    return (f'joint state from another source: stamp {format_seconds(stamp_ns)} is {how} '
            f'{format_seconds(last_ns)}, the last accepted (joint_states has more than one '
            'publisher)')


__all__ = ['MAX_FOLLOWED_STEP_NS', 'NS_PER_S', 'foreign_state_reason', 'format_seconds',
           'seconds_to_ns']
