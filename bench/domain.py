"""A private ROS_DOMAIN_ID per measurement, held by a file lock (as test/conftest.py does).

The lock files are the ones the test sessions use (/tmp/arm2r-domain-<id>.lock), so a bench
run and a test run on the same host never share a domain. The bench scans from the top (101)
down, the tests from 1 up, so they rarely even contend for a lock.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator


#: Domains this process used last, avoided by the next claims: a new process in a domain that
#: other processes left a moment ago was sometimes not matched by discovery with
#: EventsExecutor (measured: about 1 run in 4), a fresh domain always was.
_recent: list[int] = []
RECENT_KEPT = 8


@contextlib.contextmanager
def private_domain() -> Iterator[dict[str, str]]:
    """Yield an environment (a copy of os.environ) with a locked, unused ROS_DOMAIN_ID."""
    candidates = [d for d in range(101, 0, -1) if d not in _recent]
    candidates += [d for d in _recent if d not in candidates]
    for domain_id in candidates:
        path = f'/tmp/arm2r-domain-{domain_id}.lock'
        handle = open(path, 'w')  # noqa: SIM115 - held for the measurement
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _recent.append(domain_id)
        if len(_recent) > RECENT_KEPT:
            del _recent[:len(_recent) - RECENT_KEPT]
        try:
            env = dict(os.environ)
            env['ROS_DOMAIN_ID'] = str(domain_id)
            env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
            env.pop('ROS_LOCALHOST_ONLY', None)
            yield env
        finally:
            handle.close()
        return
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..101 (every lock file is held)')
