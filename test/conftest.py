"""Shared test fixtures: DDS isolation per test session, one rclpy context, an executor.

Isolation: every pytest session takes its own ROS_DOMAIN_ID, chosen by holding an exclusive
file lock (/tmp/arm2r-domain-<id>.lock) for the session's lifetime, so two sessions on one host
(a developer's and CI's, or two helpers') never share a domain. Discovery stays on localhost.
Subprocesses started by tests inherit both variables.
"""

from __future__ import annotations

import fcntl
import os

import pytest
from hypothesis import settings

# Seeded, reproducible property tests; no per-example deadline (CI machines are noisy).
settings.register_profile('arm2r', derandomize=True, deadline=None, print_blob=True)
settings.load_profile('arm2r')

_domain_lock = None


def _claim_domain_id() -> int:
    global _domain_lock
    # 0 is the default every ad-hoc `ros2` shell uses; stay off it.
    for domain_id in range(1, 102):
        path = f'/tmp/arm2r-domain-{domain_id}.lock'
        handle = open(path, 'w')  # noqa: SIM115 - held open for the session
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _domain_lock = handle
        return domain_id
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..101 (every lock file is held)')


def pytest_configure(config: pytest.Config) -> None:
    os.environ['ROS_DOMAIN_ID'] = str(_claim_domain_id())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated on Jazzy, warns


def pytest_report_header(config: pytest.Config) -> str:
    return f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID")} (per-session lock)'


@pytest.fixture(scope='session')
def ros_context():
    """One rclpy context for the whole session (init once, as rclpy's own tests do)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context):
    """A fresh single-threaded executor per test; nodes added to it are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()
