"""Fixtures shared by every test: isolated ROS domains, an in-process rclpy harness and
node processes (see test/graph_harness.py)."""

import os
import pathlib
import sys
import warnings

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent / "test"))  # test/ is no package
import graph_harness as harness


@pytest.fixture(autouse=True)
def private_state(monkeypatch, tmp_path_factory):
    """Every test's nodes keep their state (the calibration node's calibration in force) in a
    folder of the test's own: a node killed by one test never hands its state to the next."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("state")))


@pytest.fixture
def ros_domain(monkeypatch):
    """An exclusive ROS_DOMAIN_ID with localhost-only discovery, exported for the test.

    Before the domain is released, any process the test started and left running is
    killed (with a warning): a later test leasing the same domain would hear it."""
    lease = harness.DomainLease()
    shm_before = harness.shm_snapshot()
    children_before = set(harness.child_pids(os.getpid()))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    yield lease.domain_id
    leaked = [pid for pid in harness.child_pids(os.getpid(), running_only=True) if pid not in children_before]
    if leaked:
        harness.kill_processes(leaked)
        warnings.warn(f"killed {len(leaked)} process(es) left running on ROS domain {lease.domain_id}",
                      stacklevel=2)
    harness.remove_new_shm(shm_before)
    lease.release()


@pytest.fixture
def ros(ros_domain):
    """A RosHarness (a GraphClient: private rclpy context + spinning executor) on the
    test's domain."""
    with harness.RosHarness(ros_domain) as ros_harness:
        yield ros_harness


@pytest.fixture
def launch(ros_domain, tmp_path):
    """Factory: launch(package, executable, params={...}) -> NodeProcess, stopped at teardown
    (``.wait_ready()`` blocks until the node has logged its readiness line)."""
    processes = []

    def start(package, executable, params=None, remaps=None, args=()):
        env = dict(os.environ)
        log = tmp_path / f"{package}.{executable}.{len(processes)}.log"
        proc = harness.NodeProcess(package, executable, [*args, *harness.ros_args(params, remaps)], env, log)
        processes.append(proc)
        return proc

    yield start
    for proc in reversed(processes):
        proc.stop()


def pytest_sessionfinish(session, exitstatus):
    """Safety net: no node started by a test outlives the run, even after a failed teardown."""
    harness.kill_processes(harness.child_pids(os.getpid()))
