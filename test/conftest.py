"""Shared test fixtures: DDS isolation per test session, one rclpy context, an executor.

Isolation: every pytest session takes its own ROS_DOMAIN_ID, chosen by holding an exclusive
file lock (/tmp/arm2r-domain-<id>.lock) for the session's lifetime, so two sessions on one host
(a developer's and CI's, or two helpers') never share a domain. Discovery stays on localhost.
Subprocesses started by tests inherit both variables.
"""

from __future__ import annotations

import fcntl
import inspect
import os

import pytest
from hypothesis import settings

# Seeded, reproducible property tests; no per-example deadline (CI machines are noisy).
settings.register_profile('arm2r', derandomize=True, deadline=None, print_blob=True)
# make test-fast (ARM2R_TEST_FAST=1): the same seeded examples, the first 25 of each test.
settings.register_profile('arm2r-fast', parent=settings.get_profile('arm2r'), max_examples=25)
settings.load_profile('arm2r-fast' if os.environ.get('ARM2R_TEST_FAST') == '1' else 'arm2r')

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
    config.addinivalue_line(
        'markers', 'dds: joins the ROS graph or starts a process (set by conftest; '
        "make test-fast deselects them with -m 'not dds')")
    os.environ['ROS_DOMAIN_ID'] = str(_claim_domain_id())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)  # deprecated on Jazzy, warns


#: Fixtures that put a test on the ROS graph (DDS).
DDS_FIXTURES = frozenset({'ros_context', 'executor'})


def _starts_process(function, depth: int = 2) -> bool:
    """True when ``function``, or a module-level function of its module it calls (``depth``
    levels down), uses ``subprocess``."""
    code = getattr(function, '__code__', None)
    if code is None:
        return False
    if 'subprocess' in code.co_names:
        return True
    if depth == 0:
        return False
    module_globals = getattr(function, '__globals__', {})
    return any(_starts_process(module_globals.get(name), depth - 1)
               for name in code.co_names if inspect.isfunction(module_globals.get(name)))


def _joins_graph(item: pytest.Item) -> bool:
    if DDS_FIXTURES.intersection(getattr(item, 'fixturenames', ())):
        return True
    if _starts_process(getattr(item, 'function', None)):
        return True
    info = getattr(item, '_fixtureinfo', None)
    definitions = info.name2fixturedefs.values() if info is not None else ()
    return any(_starts_process(d.func) for defs in definitions for d in defs)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``dds`` every test that joins the ROS graph or starts a process (``make test-fast``
    runs the others: ``pytest -m 'not dds'``). A test joins the graph through the ros_context /
    executor fixtures; one that uses ``subprocess`` (itself, through a helper of its module or a
    fixture) starts an executable, a node or a build.
    """
    for item in items:
        if _joins_graph(item):
            item.add_marker(pytest.mark.dds)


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
