"""Helpers for tests that spin rclpy nodes (import: from ros_helpers import spin_until)."""

from __future__ import annotations

import time
from typing import Callable


def spin_until(executor, predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` (wall s) passes.

    Loops spin_once instead of spin_until_future_complete (rclpy#1371: that one gets slower
    with each call on rclpy 7.1).
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True
