"""Test harness for graph tests: isolated ROS domains, in-process rclpy, node processes.

Used through the pytest fixtures of the repository's ``conftest.py``:

* ``ros_domain`` — an exclusive ``ROS_DOMAIN_ID`` for the test (a file lock, so parallel
  pytest runs on one machine never share one), exported with localhost-only discovery.
* ``ros`` — a :class:`RosHarness`: a :class:`~targeting_core.ros_client.GraphClient` on
  that domain (private context, executor thread) with helpers to add nodes and to wait on
  futures and conditions.
* ``launch`` — starts ``scripts/run PACKAGE EXECUTABLE`` processes on the domain; every
  process is stopped (SIGINT, then SIGKILL) at teardown and its log kept in ``tmp_path``.

Fast DDS shared-memory files created during the test are removed after it.
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import signal
import subprocess
import tempfile
from collections.abc import Callable
from typing import Any

REPO_ROOT = pathlib.Path(os.environ.get("KEYHOLE_TARGETING_ROOT", pathlib.Path(__file__).resolve().parents[4]))
DOMAIN_RANGE = range(30, 230)
_LOCK_DIR = pathlib.Path(tempfile.gettempdir()) / "keyhole-targeting-ros-domains"
_SHM = pathlib.Path("/dev/shm")


class DomainLease:
    """An exclusive ROS domain ID, held by a lock file until :meth:`release`."""

    def __init__(self) -> None:
        _LOCK_DIR.mkdir(exist_ok=True)
        start = (os.getpid() * 7) % len(DOMAIN_RANGE)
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


def shm_in_use() -> set[str]:
    """Names of /dev/shm files that some live process has open or mapped."""
    used: set[str] = set()
    for proc in pathlib.Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / "maps").read_text().splitlines():
                if "/dev/shm/" in line:
                    used.add(line.rsplit("/dev/shm/", 1)[1].split(" ")[0])
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    used.add(target[len("/dev/shm/"):])
        except OSError:
            continue
    return used


def remove_new_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS shared-memory files that appeared since ``before`` and that no live
    process uses (those of nodes killed by the test); returns their names. Files of other
    running participants — another test run on this machine — are never touched."""
    stale = shm_snapshot() - before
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


class RosHarness:
    """A :class:`~targeting_core.ros_client.GraphClient` on the test's domain, with the
    helpers graph tests use: nodes of their own in its context, waits that raise
    TimeoutError, and subscriptions on a given node. ``client`` offers the rest (goals,
    service calls, parameters, latest messages)."""

    def __init__(self, domain_id: int) -> None:
        from targeting_core.ros_client import GraphClient

        self.client = GraphClient("ros_harness", domain_id=domain_id, num_threads=4)

    @property
    def context(self):
        return self.client.context

    @property
    def executor(self):
        return self.client.executor

    def __enter__(self) -> RosHarness:
        return self

    def __exit__(self, *_exc) -> None:
        self.shutdown()

    def node(self, name: str, **kwargs: Any):
        """A new rclpy Node in this context, already added to the executor."""
        from rclpy.node import Node

        node = Node(name, context=self.context, **kwargs)
        self.add(node)
        return node

    def add(self, node) -> None:
        """Spin an existing node (created with ``context=harness.context``) until shutdown."""
        self.client.add_node(node)

    def wait(self, future, timeout: float = 10.0):
        """Result of an rclpy future, raising TimeoutError after ``timeout`` seconds."""
        return self._timing_out(self.client.wait, future, timeout)

    def wait_until(self, predicate: Callable[[], Any], timeout: float = 10.0, period: float = 0.02,
                   what: str = "condition"):
        """Poll ``predicate`` until it returns a truthy value, which is returned; TimeoutError
        after ``timeout`` seconds."""
        return self._timing_out(self.client.wait_until, predicate, timeout, what, period)

    @staticmethod
    def _timing_out(wait, *args):
        from targeting_core.ros_client import GraphError

        try:
            return wait(*args)
        except GraphError as exc:
            raise TimeoutError(str(exc)) from None

    def collect(self, node, msg_type, topic: str, qos=10) -> list:
        """Subscribe ``node`` to ``topic`` and return the list that received messages fill."""
        received: list = []
        node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def shutdown(self) -> None:
        """Stop the executor, then destroy the nodes, their clients and the context."""
        self.client.close()


class NodeProcess:
    """One node started with ``scripts/run``; its output goes to a log file."""

    def __init__(self, package: str, executable: str, args: list[str], env: dict[str, str],
                 log_path: pathlib.Path) -> None:
        self.name = f"{package}/{executable}"
        self.log_path = log_path
        self._log = open(log_path, "w")
        self.process = subprocess.Popen(
            [str(REPO_ROOT / "scripts" / "run"), package, executable, *args],
            env=env, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def returncode(self):
        return self.process.poll()

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def signal(self, sig: int) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, sig)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait, then SIGKILL the whole process group; returns the exit code."""
        if self.process.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.process.wait(5.0)
        self._log.close()
        return self.process.returncode


def ros_args(params: dict[str, Any] | None = None, remaps: dict[str, str] | None = None) -> list[str]:
    """``--ros-args -p name:=value ...`` for a parameter dict (lists and bools as YAML)."""
    import yaml

    args: list[str] = []
    for name, value in (params or {}).items():
        text = yaml.safe_dump(value, default_flow_style=True).strip()
        if text.endswith("\n..."):
            text = text[:-4].strip()
        text = text.removesuffix("...").strip()
        args += ["-p", f"{name}:={text}"]
    for src, dst in (remaps or {}).items():
        args += ["-r", f"{src}:={dst}"]
    return ["--ros-args", *args] if args else []


class TwoHosts:
    """Two network namespaces joined by a veth pair: the project's own test hosts.

    Addresses come from a private range that exists only inside the namespaces; the
    namespaces have no other interface, so DDS discovery on the subnet stays on the link.
    Needs root and network-namespace support; :meth:`available` says whether and why not.
    Always call :meth:`close` (it is safe to call on a half-built pair).
    """

    SUBNET = "10.211.{index}.{host}/24"

    def __init__(self, tag: str | None = None, index: int = 0) -> None:
        tag = tag or f"kt{os.getpid() % 100000}"
        self.names = (f"{tag}a", f"{tag}b")
        self.devices = (f"{tag}va", f"{tag}vb")
        self.addresses = tuple(self.SUBNET.format(index=index, host=h) for h in (1, 2))
        self._created: list[str] = []
        try:
            for name in self.names:
                self._ip("netns", "add", name)
                self._created.append(name)
            self._ip("link", "add", self.devices[0], "netns", self.names[0], "type", "veth",
                     "peer", "name", self.devices[1], "netns", self.names[1])
            for name, device, address in zip(self.names, self.devices, self.addresses, strict=True):
                self._ip("-n", name, "addr", "add", address, "dev", device)
                self._ip("-n", name, "link", "set", device, "up")
                self._ip("-n", name, "link", "set", "lo", "up")
                # Multicast (DDS discovery) leaves through the veth: the namespace has no other route.
                self._ip("-n", name, "route", "add", "224.0.0.0/4", "dev", device)
        except Exception:
            self.close()
            raise

    @staticmethod
    def _ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, text=True)

    @staticmethod
    def available() -> tuple[bool, str]:
        """Whether network namespaces can be made here, and the reason if not."""
        if os.geteuid() != 0:
            return False, "network namespaces need root"
        probe = f"ktprobe{os.getpid() % 100000}"
        try:
            subprocess.run(["ip", "netns", "add", probe], check=True, capture_output=True, text=True)
        except FileNotFoundError:
            return False, "the 'ip' command (iproute2) is not installed"
        except subprocess.CalledProcessError as exc:
            return False, f"'ip netns add' is not allowed here: {exc.stderr.strip()}"
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
        return True, ""

    def ip_of(self, host: int) -> str:
        return self.addresses[host].split("/")[0]

    def command(self, host: int, argv: list[str]) -> list[str]:
        """``argv`` run inside host ``host`` (0 or 1)."""
        return ["ip", "netns", "exec", self.names[host], *argv]

    def tx_bytes(self, host: int) -> int:
        """Bytes sent by host ``host`` on the link so far."""
        out = subprocess.run(["ip", "-n", self.names[host], "-s", "link", "show", self.devices[host]],
                             check=True, capture_output=True, text=True).stdout.splitlines()
        tx_line = next(i for i, line in enumerate(out) if line.strip().startswith("TX:"))
        return int(out[tx_line + 1].split()[0])

    def close(self) -> None:
        for name in reversed(self._created):
            subprocess.run(["ip", "netns", "pids", name], capture_output=True)
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._created.clear()


def child_pids(parent: int, running_only: bool = False) -> list[int]:
    """Direct children of process ``parent`` (from /proc); ``running_only`` leaves out
    zombies (exited, not yet reaped)."""
    children = []
    for entry in pathlib.Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # The command name may contain spaces and parentheses: state and ppid follow the last ')'.
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == parent and not (running_only and fields[0] == "Z"):
            children.append(int(entry.name))
    return children


def kill_processes(pids) -> None:
    """SIGKILL each process's group (node processes run in their own), or the process."""
    for pid in pids:
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
