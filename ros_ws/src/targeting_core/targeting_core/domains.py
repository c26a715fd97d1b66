"""Private ROS domains: an exclusive ``ROS_DOMAIN_ID`` per graph on this machine, and the
Fast DDS shared-memory files that the graph's killed processes leave behind.

A domain is leased with a file lock, so concurrent graphs (a sweep, a test run, a benchmark)
never meet on one. :func:`private_domain` leases one, exports it to the environment that
processes started inside it inherit, and cleans up after them. ROS-free (standard library
only): the graph runner and the graph-test harness both use it.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import pathlib
import tempfile
from collections.abc import Iterator

DOMAIN_RANGE = range(30, 230)
_LOCK_DIR = pathlib.Path(tempfile.gettempdir()) / "keyhole-targeting-ros-domains"
_SHM = pathlib.Path("/dev/shm")
EXPORTED = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
"""The environment variables :func:`private_domain` sets (and restores on exit)."""


class DomainLease:
    """An exclusive ROS domain ID, held by a lock file until :meth:`release`.

    Successive leases of one process take successive domains (not the first free one again): a
    node some earlier lease left running on its domain never meets the next lease's graph
    (a second /targeting there once took a test's goal)."""

    _leases = itertools.count()

    def __init__(self) -> None:
        _LOCK_DIR.mkdir(exist_ok=True)
        start = (os.getpid() * 7 + next(DomainLease._leases)) % len(DOMAIN_RANGE)
        for offset in range(len(DOMAIN_RANGE)):
            domain = DOMAIN_RANGE[(start + offset) % len(DOMAIN_RANGE)]
            handle = open(_LOCK_DIR / f"{domain}.lock", "w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            self.domain_id, self._handle = domain, handle
            return
        raise RuntimeError(f"no free ROS domain ID in {DOMAIN_RANGE}")

    def release(self) -> None:
        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def shm_snapshot() -> set[str]:
    """Names of Fast DDS shared-memory files now in /dev/shm."""
    if not _SHM.is_dir():
        return set()
    return {p.name for p in _SHM.iterdir() if "fastrtps" in p.name or "fastdds" in p.name}


def _shm_used_by(proc: pathlib.Path) -> set[str]:
    """The /dev/shm files that process ``proc`` (a /proc entry) has mapped or open."""
    used = set()
    for line in (proc / "maps").read_text().splitlines():
        if "/dev/shm/" in line:
            used.add(line.rsplit("/dev/shm/", 1)[1].split(" ")[0])
    for fd in (proc / "fd").iterdir():
        target = os.readlink(fd)
        if target.startswith("/dev/shm/"):
            used.add(target[len("/dev/shm/"):])
    return used


def shm_in_use() -> set[str]:
    """Names of /dev/shm files that some live process has open or mapped."""
    used: set[str] = set()
    for proc in pathlib.Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                used |= _shm_used_by(proc)
            except OSError:
                continue
    return used


def _is_port(name: str) -> bool:
    """A Fast DDS listening port's file (``fastrtps_port<N>``, its ``_el`` lock, its semaphore)."""
    return "fastrtps_port" in name or "fastdds_port" in name


def remove_new_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS shared-memory segments that appeared since ``before`` and that no live
    process uses (those of nodes killed by the test); returns their names. Files of other
    running participants — another test run on this machine — are never touched, and neither
    are port files: a process's Fast DDS keeps its ports by name after its participants are gone
    and reopens them for the next one, so removing them (while unmapped) cut every later
    participant of that process off its shared-memory traffic ("open_and_lock_file failed")."""
    stale = {name for name in shm_snapshot() - before if not _is_port(name)}
    if not stale:
        return []
    stale -= shm_in_use()
    removed = []
    for name in sorted(stale):
        try:
            (_SHM / name).unlink()
            removed.append(name)
        except FileNotFoundError:
            pass
    return removed


@contextlib.contextmanager
def private_domain() -> Iterator[int]:
    """Lease a domain and export it, with localhost-only discovery, to ``os.environ`` (which
    processes started inside inherit); yields its ID. On exit: remove the shared-memory
    files those processes left, release the domain and restore the environment."""
    lease = DomainLease()
    shm_before = shm_snapshot()
    saved = {key: os.environ.get(key) for key in EXPORTED}
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        yield lease.domain_id
    finally:
        remove_new_shm(shm_before)
        lease.release()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
