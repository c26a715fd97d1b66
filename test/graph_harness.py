"""The graph harness of the tests and benchmarks: isolated ROS domains, in-process rclpy, node
processes and whole graphs, and waits on events — a node's readiness line in its log, a
service, an action server, a message — that raise TimeoutError at their deadline.

Used through the pytest fixtures of the repository's ``conftest.py``:

* ``ros_domain`` — an exclusive ``ROS_DOMAIN_ID`` for the test
  (:class:`targeting_core.domains.DomainLease`), exported with localhost-only discovery.
* ``ros`` — a :class:`RosHarness`: a :class:`~targeting_core.ros_client.GraphClient` on that
  domain (private context, executor thread) with helpers to add nodes and to wait.
* ``launch`` — starts ``scripts/run PACKAGE EXECUTABLE`` processes (:class:`NodeProcess`) on
  the domain; every process is stopped (SIGINT, then SIGKILL) at teardown, its log kept in
  ``tmp_path``.

:class:`LiveGraph` runs a :class:`targeting_bringup.graph.Graph` on a private domain with a
RosHarness beside it, for module-scoped graph tests and the benchmarks. Fast DDS
shared-memory files that killed nodes leave are removed after each (:mod:`targeting_core.domains`).
Lives outside the packages: nothing installed imports it.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import subprocess
import warnings
from collections.abc import Callable
from typing import Any

from targeting_core.domains import DomainLease, private_domain, remove_new_shm, shm_snapshot

REPO_ROOT = pathlib.Path(os.environ.get("KEYHOLE_TARGETING_ROOT", pathlib.Path(__file__).resolve().parents[1]))
READY_LINES = {
    "lwr_sim": "]: ready: ",
    "targeting": "]: ready: ",
    "calibration": "]: calibration ready",
    "registration": "]: registration ready",
    "tracker_sim": "]: tracker_sim: scene ",
    "recorder": "]: recording ",
    "robot_bridge": "]: ready: ",
    "igtl_tracker": "]: igtl_tracker: ",
    "igtl_server": "]: igtl_server: serving on ",
}
"""The log line that each node writes when it has finished starting, by executable name
(rclpy's log format: ``[INFO] [stamp] [node]: message``)."""
CALIBRATION_RECEIVED = "]: calibration received: "
"""/targeting's log line once it has stored a calibration from /calibration/hand_eye."""

__all__ = ["CALIBRATION_RECEIVED", "default_sigint", "READY_LINES", "REPO_ROOT", "DomainLease", "LiveGraph",
           "NodeProcess", "RosHarness", "TwoHosts", "child_pids", "count_lines", "kill_processes", "private_domain",
           "remove_new_shm", "ros_args", "shm_snapshot", "wait_for_line", "wait_until"]


def default_sigint() -> None:
    """A ``preexec_fn`` for a program a test will Ctrl-C: SIGINT back to its default. A background
    job of a non-interactive shell (``make test &``, nohup) ignores SIGINT, and an ignored signal
    is inherited through exec, so the program would never see the test's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# ------------------------------------------------------------------ waiting

def _timing_out(wait, *args):
    """``wait(*args)``, its GraphError a TimeoutError (the harness' waits all raise that)."""
    from targeting_core.ros_client import GraphError

    try:
        return wait(*args)
    except GraphError as exc:
        raise TimeoutError(str(exc)) from None


def wait_until(predicate: Callable[[], Any], timeout: float, what: str = "condition", period: float = 0.02):
    """Poll ``predicate`` until it returns a truthy value, which is returned; TimeoutError
    after ``timeout`` seconds."""
    from targeting_core.ros_client import GraphClient

    return _timing_out(GraphClient.wait_until, predicate, timeout, what, period)


def _read(path: pathlib.Path) -> str:
    try:
        return path.read_text(errors="replace")
    except FileNotFoundError:
        return ""


def wait_for_line(path: pathlib.Path, text: str, timeout: float, after: int = 0,
                  check: Callable[[], None] | None = None) -> str:
    """The text of log file ``path`` once it holds ``text`` more than ``after`` times (count
    them first with :func:`count_lines` to wait for a new one). ``check`` is called on every
    poll and raises when the writer died; TimeoutError, with the log's tail, at the deadline."""
    def holds():
        log = _read(path)
        if log.count(text) > after:
            return log
        if check is not None:
            check()
        return None

    try:
        return wait_until(holds, timeout, f"{path.name}: {text!r}", period=0.05)
    except TimeoutError as exc:
        raise TimeoutError(f"{exc}; log ends:\n{_read(path)[-3000:]}") from None


def count_lines(path: pathlib.Path, text: str) -> int:
    """How often ``text`` is in log file ``path`` now (the ``after`` of :func:`wait_for_line`)."""
    return _read(path).count(text)


# ------------------------------------------------------------------ rclpy in the test process

class _Closing:
    """``with`` support: :meth:`close` on exit."""

    def __enter__(self):
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


class RosHarness(_Closing):
    """A :class:`~targeting_core.ros_client.GraphClient` on the test's domain, with the
    helpers graph tests use: nodes of their own in its context, waits that raise
    TimeoutError, and subscriptions on a given node. ``client`` offers the rest (goals,
    service calls, parameters, latest messages)."""

    def __init__(self, domain_id: int, name: str = "ros_harness") -> None:
        from targeting_core.ros_client import GraphClient

        self.client = GraphClient(name, domain_id=domain_id, num_threads=4)

    @property
    def context(self):
        return self.client.context

    @property
    def executor(self):
        return self.client.executor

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
        return _timing_out(self.client.wait, future, timeout)

    def wait_until(self, predicate: Callable[[], Any], timeout: float = 10.0, period: float = 0.02,
                   what: str = "condition"):
        """Poll ``predicate`` until it returns a truthy value, which is returned; TimeoutError
        after ``timeout`` seconds."""
        return wait_until(predicate, timeout, what, period)

    def wait_for_service(self, srv_type, name: str, timeout: float = 10.0):
        """The client's (cached) service client of ``name`` once the service is available."""
        service = self.client.service(srv_type, name)
        if not service.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"no service {name} within {timeout:g} s")
        return service

    def wait_for_action_server(self, action_type, name: str, timeout: float = 10.0):
        """The client's (cached) action client of ``name`` once its server is available."""
        action = self.client.action(action_type, name)
        if not action.wait_for_server(timeout_sec=timeout):
            raise TimeoutError(f"no action server {name} within {timeout:g} s")
        return action

    def wait_for_message(self, msg_type, topic: str, timeout: float = 10.0, qos=None):
        """A message of ``topic`` (the newest once one has come; QoS as GraphClient.subscribe)."""
        return _timing_out(self.client.latest, msg_type, topic, timeout, qos)

    def collect(self, node, msg_type, topic: str, qos=10) -> list:
        """Subscribe ``node`` to ``topic`` and return the list that received messages fill."""
        received: list = []
        node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def close(self) -> None:
        """Stop the executor, then destroy the nodes, their clients and the context."""
        self.client.close()


# ------------------------------------------------------------------ node processes

class NodeProcess:
    """One node started with ``scripts/run``; its output goes to a log file."""

    def __init__(self, package: str, executable: str, args: list[str], env: dict[str, str],
                 log_path: pathlib.Path) -> None:
        self.name = f"{package}/{executable}"
        self.executable = executable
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

    def wait_for_line(self, text: str, timeout: float = 30.0, after: int = 0) -> str:
        """The log once it holds ``text`` more than ``after`` times; RuntimeError if the node exits first."""
        return wait_for_line(self.log_path, text, timeout, after, self._check_running)

    def wait_ready(self, timeout: float = 60.0) -> NodeProcess:
        """Block until the node has logged its readiness line (:data:`READY_LINES`)."""
        self.wait_for_line(READY_LINES[self.executable], timeout)
        return self

    def _check_running(self) -> None:
        if self.process.poll() is not None:
            raise RuntimeError(f"{self.name} exited with code {self.process.returncode}:\n{self.log()[-3000:]}")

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


# ------------------------------------------------------------------ a whole graph

class LiveGraph(_Closing):
    """A :class:`targeting_bringup.graph.Graph` on a private domain, every node up (its
    topics, services and actions seen) and ready (its readiness line logged), with a
    :class:`RosHarness` on the same domain. Use as a context manager, or call :meth:`close`
    (it stops the graph, removes its shared-memory files and restores the environment)."""

    def __init__(self, run_dir: pathlib.Path, nodes=("lwr_sim", "tracker_sim", "calibration", "targeting"),
                 extra_params: dict[str, dict] | None = None, record_dir: pathlib.Path | None = None,
                 timeout: float = 60.0, client_name: str = "ros_harness") -> None:
        from targeting_bringup.graph import Graph
        from tracker_sim.scene import load_scene

        self.scene = load_scene()
        self._stack = contextlib.ExitStack()
        children_before = set(child_pids(os.getpid()))
        self._stack.callback(self._kill_leftovers, children_before)
        try:
            self.domain_id = self._stack.enter_context(private_domain())
            self.graph = Graph(nodes=nodes, run_dir=run_dir, record_dir=record_dir, extra_params=extra_params,
                               log=lambda _message: None)
            self._stack.callback(self.graph.stop)
            self.graph.start(timeout=timeout)
            for name in self.graph.names:
                wait_for_line(self.log_path(name), READY_LINES[name], timeout, check=self.graph.check_alive)
            self.ros = self._stack.enter_context(RosHarness(self.domain_id, client_name))
        except BaseException:
            self._stack.close()
            raise

    def _kill_leftovers(self, children_before: set[int]) -> None:
        """Processes started while the graph ran and still running once it stopped (a script a
        failed test left behind) are killed, with a warning: they would be on a domain a later
        lease may take."""
        leaked = [pid for pid in child_pids(os.getpid(), running_only=True) if pid not in children_before]
        if leaked:
            kill_processes(leaked)
            warnings.warn(f"killed {len(leaked)} process(es) left running by a LiveGraph's test", stacklevel=2)

    @property
    def client(self):
        return self.ros.client

    def log_path(self, name: str) -> pathlib.Path:
        return self.graph.run_dir / "logs" / f"{name}.log"

    def publish_true_calibration(self, subscribers: int = 1, timeout: float = 60.0) -> None:
        """The scene's true X and Y on /calibration/hand_eye; returns once /targeting has
        logged that it stored them."""
        from targeting_bringup.graph_runner import publish_true_calibration

        path = self.log_path("targeting")
        before = count_lines(path, CALIBRATION_RECEIVED)
        publish_true_calibration(self.client, self.scene, subscribers, timeout)
        wait_for_line(path, CALIBRATION_RECEIVED, timeout, after=before, check=self.graph.check_alive)

    def true_base_T_tcp(self, timeout: float = 10.0):
        """The simulator's true flange pose from a ground-truth message stamped after now."""
        from targeting_bringup.graph_runner import true_base_T_tcp
        from targeting_core.ros_conversions import stamp_to_seconds

        return true_base_T_tcp(self.client, stamp_to_seconds(self.client.now()), timeout)

    def target_near(self, offset_mm=(20.0, -15.0, 10.0), angle_deg: float = 8.0, axis=(0.3, 1.0, 0.2)):
        """``loc_T_target``: the tool where the flange would be after moving ``offset_mm`` and
        turning ``angle_deg`` about ``axis`` (both in the flange frame) from where it is now."""
        import math

        import numpy as np

        from targeting_core import se3

        base_T_tcp = self.true_base_T_tcp() @ se3.make_pose(
            se3.axis_angle_rotation(np.asarray(axis, dtype=float), math.radians(angle_deg)),
            np.asarray(offset_mm, dtype=float) * 1e-3)
        return self.scene.loc_T_tool(base_T_tcp)

    def close(self) -> None:
        self._stack.close()


# ------------------------------------------------------------------ two hosts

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
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._created.clear()


# ------------------------------------------------------------------ processes left behind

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
