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


def call_service(executor, client, request, timeout: float = 20.0, resend_s: float = 2.0):
    """Call a service and spin until its response; None if none came within ``timeout``.

    For idempotent requests only (reset, pause, get/set parameters): a request with no
    response after ``resend_s`` is sent again. DDS may report a server as ready
    (service_is_ready) before the server has matched this client's response reader, and a
    response sent in that window is lost for good (seen once in CI: a ~/reset of a node in
    another process that never answered in 20 s; the race is described in
    ros2/rmw_cyclonedds#74 and #187, the same discovery order applies to Fast DDS).
    """
    deadline = time.monotonic() + timeout
    if not spin_until(executor, client.service_is_ready, timeout):
        return None
    while True:
        future = client.call_async(request)
        left = deadline - time.monotonic()
        if spin_until(executor, future.done, max(0.0, min(resend_s, left))):
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            return None


def wait_exit(proc, timeout: float = 10.0) -> str:
    """The stderr of a subprocess.Popen (text pipes) once it has exited; killed, and the
    timeout raised, if it has not exited within ``timeout`` s."""
    import subprocess

    try:
        return proc.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise


def interrupt(proc, timeout: float = 10.0) -> str:
    """SIGINT ``proc`` and :func:`wait_exit` for it."""
    import signal

    proc.send_signal(signal.SIGINT)
    return wait_exit(proc, timeout)
