"""Stamp scheduling of input targets (ROS-free): when does a stamped target take effect?

The rule (the JointTrajectoryController convention, see docs/NODES.md): a target's
``header.stamp`` is the time it starts to apply, zero means "now".

* A node's *now* is the stamp of the latest joint state it processed (sim time, integer ns), so
  a closed loop in lockstep and a bag replay are deterministic.
* Stamp 0: effective at the next joint state (the next :meth:`TargetSchedule.due` call).
* Stamp ``s > 0``: held in a bounded pending queue sorted by stamp and effective at the first
  joint state with stamp ``>= s`` (a stamp already in the past, but not stale, is therefore
  effective at the next joint state).
* Rejected on arrival, with a reason string: a stamp older than ``now - target_timeout`` (stale),
  a stamp more than ``max_lead`` ahead of now (future), a negative stamp, and a full queue
  (``max_pending``) when the target is not nearer than every pending one.
* Eviction: far-future stamps cannot block present ones. When the queue is full, a target that
  takes effect before the farthest-future pending one evicts it (the farthest stamp, the latest
  arrival among equal stamps); the evicted target is counted in ``evicted`` and handed to
  :meth:`TargetSchedule.take_expired` with the reason (so a node can still answer it).
* Before the first joint state there is no *now*: stamped targets are queued without the
  stale/future checks, and the stale check is applied when the first joint state is processed;
  those expired entries are kept for :meth:`TargetSchedule.take_expired` (a node must be able to
  answer every request, e.g. the kinematics node's IK requests).

The queue holds any payload (the controller's wrench/joint/pose targets, the kinematics node's
IK requests). It is the single implementation of these rules for every node.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Iterator
from typing import Generic, TypeVar

from arm2r.stamps import format_seconds, seconds_to_ns

PayloadT = TypeVar('PayloadT')


class TargetSchedule(Generic[PayloadT]):
    """Pending stamped targets, released in stamp order as the node's time advances.

    Args:
        target_timeout_ns: a stamp older than ``now - target_timeout_ns`` is stale (ns, >= 0).
        max_lead_ns: a stamp more than ``max_lead_ns`` after now is rejected (ns, >= 0).
        max_pending: bound of the pending queue (targets offered but not yet due).

    ``offer`` returns None when the target is accepted, else the reason (a sentence naming the
    numbers) and the target is not kept. ``due(now_ns)`` returns the payloads that take effect at
    a joint state stamped ``now_ns``, in effective-time order: stamped targets by stamp
    (ties in arrival order), then the zero-stamp ones (effective *now*) in arrival order. The
    last element is therefore the one in force after this joint state.

    Example:
        >>> s = TargetSchedule(target_timeout_ns=500_000_000, max_lead_ns=3_600_000_000_000)
        >>> s.offer(2_000_000_000, 'b', now_ns=1_000_000_000) is None
        True
        >>> s.offer(0, 'a', now_ns=1_000_000_000) is None
        True
        >>> s.due(1_001_000_000)
        ['a']
        >>> s.due(2_000_000_000)
        ['b']
        >>> s.offer(100_000_000, 'old', now_ns=2_000_000_000)
        'stale stamp 0.1 s: 1.9 s older than now (2 s), more than target_timeout 0.5 s'

    """

    def __init__(self, target_timeout_ns: int, max_lead_ns: int, max_pending: int = 1000) -> None:
        if max_pending < 1:
            raise ValueError(f'max_pending must be >= 1 (got {max_pending!r})')
        self.target_timeout_ns = int(target_timeout_ns)
        self.max_lead_ns = int(max_lead_ns)
        self.max_pending = int(max_pending)
        # (stamp_ns, arrival sequence, payload); sorted; the unique sequence number keeps the
        # payloads (possibly not comparable) out of the comparisons.
        self._stamped: list[tuple[int, int, PayloadT]] = []
        self._immediate: list[PayloadT] = []
        self._sequence = itertools.count()
        self._expired: list[tuple[int, PayloadT, str]] = []
        #: Targets evicted from the full queue by nearer ones (they are in take_expired too).
        self.evicted = 0
        # Sequence numbers of stamped entries queued with no *now* (before the first joint
        # state, or after restart_time()): their stamps are checked at the next due().
        self._unchecked: set[int] = set()

    def __len__(self) -> int:
        """Number of targets offered and not yet due."""
        return len(self._stamped) + len(self._immediate)

    def __iter__(self) -> Iterator[PayloadT]:
        """The pending payloads in the order they would take effect (zero stamps last)."""
        yield from (entry[2] for entry in self._stamped)
        yield from self._immediate

    @property
    def next_stamp_ns(self) -> int | None:
        """Stamp of the earliest pending stamped target, or None."""
        return self._stamped[0][0] if self._stamped else None

    def check(self, stamp_ns: int, now_ns: int | None) -> str | None:
        """The reason a target stamped ``stamp_ns`` would be rejected now, or None if accepted.

        Checks the stamp only (not the queue bound); ``now_ns`` None = no joint state yet.
        """
        if stamp_ns < 0:
            return f'negative stamp {stamp_ns} ns'
        if stamp_ns == 0 or now_ns is None:
            return None
        if stamp_ns < now_ns - self.target_timeout_ns:
            return (f'stale stamp {format_seconds(stamp_ns)}: '
                    f'{format_seconds(now_ns - stamp_ns)} older than now '
                    f'({format_seconds(now_ns)}), more than target_timeout '
                    f'{format_seconds(self.target_timeout_ns)}')
        if stamp_ns > now_ns + self.max_lead_ns:
            return (f'future stamp {format_seconds(stamp_ns)}: '
                    f'{format_seconds(stamp_ns - now_ns)} ahead of now '
                    f'({format_seconds(now_ns)}), more than max_target_lead '
                    f'{format_seconds(self.max_lead_ns)}')
        return None

    def offer(self, stamp_ns: int, payload: PayloadT, now_ns: int | None) -> str | None:
        """Queue ``payload`` to take effect at ``stamp_ns`` (0 = next joint state).

        Returns None if accepted, else the rejection reason (nothing is kept). Into a full
        queue, a target effective before the farthest-future pending one is accepted and evicts
        that one (module docstring).
        """
        reason = self.check(stamp_ns, now_ns)
        if reason is not None:
            return reason
        if len(self) >= self.max_pending:
            reason = self._evict_for(stamp_ns, now_ns)
            if reason is not None:
                return reason
        if stamp_ns == 0:
            self._immediate.append(payload)
        else:
            sequence = next(self._sequence)
            bisect.insort(self._stamped, (stamp_ns, sequence, payload))
            if now_ns is None:
                self._unchecked.add(sequence)
        return None

    def _evict_for(self, stamp_ns: int, now_ns: int | None) -> str | None:
        """Make room for a target stamped ``stamp_ns`` in the full queue, or say why not.

        The farthest-future stamped entry is evicted when the new target takes effect before it
        (a zero stamp takes effect at ``now_ns``; before the first joint state at time 0).
        """
        effective_ns = stamp_ns or (now_ns or 0)
        if not self._stamped or effective_ns >= self._stamped[-1][0]:
            return (f'pending target queue full ({self.max_pending} targets waiting; '
                    f'earliest stamp {format_seconds(self.next_stamp_ns or 0)})')
        far_ns, sequence, payload = self._stamped.pop()
        self._unchecked.discard(sequence)
        self.evicted += 1
        self._expired.append((far_ns, payload, (
            f'evicted from the full pending queue ({self.max_pending} targets) by a target '
            f'effective at {format_seconds(effective_ns)}: its stamp '
            f'{format_seconds(far_ns)} was the farthest ahead')))
        return None

    def due(self, now_ns: int) -> list[PayloadT]:
        """Remove and return the payloads effective at a joint state stamped ``now_ns``.

        Stamped targets with stamp <= now_ns in stamp order, then the zero-stamp ones. Targets
        queued with no *now* (before the first joint state) whose stamp is stale or too far
        ahead of ``now_ns`` are moved to :meth:`take_expired` instead.
        """
        if self._unchecked:
            self._expire_unchecked(now_ns)
        split = bisect.bisect_right(self._stamped, (now_ns, float('inf')))
        ready = [entry[2] for entry in self._stamped[:split]]
        del self._stamped[:split]
        ready.extend(self._immediate)
        self._immediate.clear()
        return ready

    def _expire_unchecked(self, now_ns: int) -> None:
        keep = []
        for stamp_ns, sequence, payload in self._stamped:
            reason = self.check(stamp_ns, now_ns) if sequence in self._unchecked else None
            if reason is None:
                keep.append((stamp_ns, sequence, payload))
            else:
                self._expired.append((stamp_ns, payload, reason))
        self._stamped = keep
        self._unchecked.clear()

    def take_expired(self) -> list[tuple[int, PayloadT, str]]:
        """Remove and return (stamp_ns, payload, reason) of the targets dropped since the last
        call: stale or too far ahead when checked late by :meth:`due`, or evicted from the full
        queue by :meth:`offer`."""
        expired, self._expired = self._expired, []
        return expired

    def clear(self) -> list[PayloadT]:
        """Drop every pending target (e.g. after a time jump backwards); return them."""
        dropped = list(self)
        self._stamped.clear()
        self._immediate.clear()
        self._unchecked.clear()
        return dropped

    def restart_time(self) -> None:
        """After a clock reset: check every pending stamp again against the next ``due`` now."""
        self._unchecked = {sequence for _, sequence, _ in self._stamped}


#: seconds_to_ns is re-exported for arm2r.ros.kinematics_node, which imports it from here.
__all__ = ['TargetSchedule', 'seconds_to_ns']
