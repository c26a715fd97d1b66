"""Fixtures shared by every test: isolated ROS domains, an in-process rclpy harness and
node processes (see targeting_core.testing)."""

import os
import warnings

import pytest

from targeting_core import testing


@pytest.fixture
def ros_domain(monkeypatch):
    """An exclusive ROS_DOMAIN_ID with localhost-only discovery, exported for the test.

    Before the domain is released, any process the test started and left running is
    killed (with a warning): a later test leasing the same domain would hear it."""
    lease = testing.DomainLease()
    shm_before = testing.shm_snapshot()
    children_before = set(testing.child_pids(os.getpid()))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    yield lease.domain_id
    leaked = [pid for pid in testing.child_pids(os.getpid(), running_only=True) if pid not in children_before]
    if leaked:
        testing.kill_processes(leaked)
        warnings.warn(f"killed {len(leaked)} process(es) left running on ROS domain {lease.domain_id}",
                      stacklevel=2)
    testing.remove_new_shm(shm_before)
    lease.release()


@pytest.fixture
def ros(ros_domain):
    """A RosHarness (a GraphClient: private rclpy context + spinning executor) on the
    test's domain."""
    with testing.RosHarness(ros_domain) as harness:
        yield harness


@pytest.fixture
def launch(ros_domain, tmp_path):
    """Factory: launch(package, executable, params={...}) -> NodeProcess, stopped at teardown."""
    processes = []

    def start(package, executable, params=None, remaps=None, args=()):
        env = dict(os.environ)
        log = tmp_path / f"{package}.{executable}.{len(processes)}.log"
        proc = testing.NodeProcess(package, executable,
                                   [*args, *testing.ros_args(params, remaps)], env, log)
        processes.append(proc)
        return proc

    yield start
    for proc in reversed(processes):
        proc.stop()


def pytest_collection_modifyitems(config, items):
    """Graph tests run real processes over real DDS on a small shared machine, where a
    scheduler stall can starve one of them for a moment: each gets one retry, which pytest
    reports ("R" / "rerun" in the summary) so that a flaky test stays visible. Pure tests
    are never retried."""
    for item in items:
        if item.get_closest_marker("graph") is not None and item.get_closest_marker("flaky") is None:
            item.add_marker(pytest.mark.flaky(reruns=1, reruns_delay=1))


def pytest_sessionfinish(session, exitstatus):
    """Safety net: no node started by a test outlives the run, even after a failed teardown."""
    testing.kill_processes(testing.child_pids(os.getpid()))
