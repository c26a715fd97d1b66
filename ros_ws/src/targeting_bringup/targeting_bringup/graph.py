"""Start, watch and stop the node graph: one process per node, as ``ros2 launch`` would.

:class:`Graph` is used by ``scripts/bringup``, ``make demo`` and the graph tests. Each node
runs from its installed executable with ``--ros-args --params-file CONFIG`` (one ROS
parameter file holds every node's section), its output in ``RUN_DIR/logs/NODE.log``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import datetime
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable

from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory

from targeting_core import contract


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """One node of the graph and what it must offer before it counts as up."""

    name: str
    package: str
    executable: str
    topics: tuple[str, ...] = ()
    services: tuple[str, ...] = ()
    actions: tuple[str, ...] = ()
    switched: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """``(parameter, names)``: offers of the above that the node drops when its boolean
    ``parameter`` is false (the simulators' ``serve_pose_interface``, ``publish_topics``)."""

    def offers(self, params: dict) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
        """The topics, services and actions the node offers with its parameters ``params``."""
        off = {name for parameter, names in self.switched if params.get(parameter, True) is False for name in names}
        return tuple(tuple(n for n in names if n not in off) for names in (self.topics, self.services, self.actions))


NODES: dict[str, NodeSpec] = {spec.name: spec for spec in [
    NodeSpec("lwr_sim", contract.NODE_PACKAGES["lwr_sim"], "lwr_sim",
             topics=(contract.JOINT_STATES, contract.LWR_TCP_POSE, contract.LWR_GROUND_TRUTH_TCP_POSE),
             actions=(contract.MOVE_TO_POSE, contract.LWR_FOLLOW_JOINT_TRAJECTORY),
             switched=(("serve_pose_interface", (contract.LWR_TCP_POSE, contract.MOVE_TO_POSE)),)),
    NodeSpec("tracker_sim", contract.NODE_PACKAGES["tracker_sim"], "tracker_sim",
             topics=(contract.TRACKER_STATUS,), switched=(("publish_topics", (contract.TRACKER_STATUS,)),)),
    NodeSpec("robot_bridge", contract.NODE_PACKAGES["robot_bridge"], "robot_bridge",
             topics=(contract.LWR_TCP_POSE,), services=(contract.CHECK_REACH, contract.LWR_CLAIM_ARM),
             actions=(contract.MOVE_TO_POSE,)),
    NodeSpec("igtl_tracker", contract.NODE_PACKAGES["igtl_tracker"], "igtl_tracker",
             topics=(contract.TRACKER_STATUS,)),
    NodeSpec("igtl_server", contract.NODE_PACKAGES["igtl_server"], "igtl_server"),
    NodeSpec("calibration", contract.NODE_PACKAGES["calibration"], "calibration",
             topics=(contract.CALIBRATION_HAND_EYE,),
             services=(contract.CALIBRATION_ADD_SAMPLE, contract.CALIBRATION_COMPUTE),
             actions=(contract.AUTO_CALIBRATE,)),
    NodeSpec("registration", contract.NODE_PACKAGES["registration"], "registration",
             topics=(contract.REGISTRATION_RESULT,),
             services=(contract.REGISTRATION_TOUCH, contract.REGISTRATION_COMPUTE),
             actions=(contract.REGISTRATION_PIVOT_CALIBRATE,)),
    NodeSpec("targeting", contract.NODE_PACKAGES["targeting"], "targeting",
             topics=(contract.TARGETING_ITERATION, contract.TARGETING_RESULT),
             actions=(contract.ITERATIVE_TARGETING,)),
    NodeSpec("recorder", contract.NODE_PACKAGES["recorder"], "recorder"),
]}
PROBE_NAME = "_bringup_probe"
START_ORDER = ("recorder", "lwr_sim", "tracker_sim", "robot_bridge", "igtl_tracker", "calibration", "registration",
               "targeting", "igtl_server")
STOP_ORDER = ("igtl_server", "targeting", "registration", "calibration", "igtl_tracker", "robot_bridge",
              "tracker_sim", "lwr_sim", "recorder")
DEFAULT_NODES = ("lwr_sim", "tracker_sim", "calibration", "registration", "targeting")
"""What ``scripts/bringup`` and ``make demo`` start with a config that names no nodes (the
recorder comes with a record folder)."""
BRINGUP_SECTION = "bringup"
"""The config's section for the launcher, not a node: ``bringup: {ros__parameters: {nodes: [...]}}``
names the nodes that config runs (no node is named so, so the nodes ignore it)."""


def config_nodes(config: pathlib.Path) -> tuple[str, ...]:
    """The nodes a config names in its :data:`BRINGUP_SECTION`, else :data:`DEFAULT_NODES`."""
    section = _config_sections(config).get(BRINGUP_SECTION) or {}
    nodes = (section.get("ros__parameters") or {}).get("nodes")
    if nodes is None:
        return DEFAULT_NODES
    if not isinstance(nodes, list) or not all(isinstance(n, str) and n for n in nodes):
        raise ValueError(f"{config}: {BRINGUP_SECTION}.ros__parameters.nodes must be a list of node names, "
                         f"got {nodes!r}")
    return tuple(nodes)


def _config_sections(config: pathlib.Path) -> dict:
    """The parameter file's top-level sections (node name: section)."""
    import yaml

    sections = yaml.safe_load(pathlib.Path(config).read_text()) or {}
    if not isinstance(sections, dict):
        raise ValueError(f"{config}: not a ROS parameter file (its top level is no mapping)")
    return sections


def default_config() -> pathlib.Path:
    """The default scene's parameter file, installed with targeting_bringup."""
    return pathlib.Path(get_package_share_directory("targeting_bringup")) / "config" / "default.yaml"


def executable_path(spec: NodeSpec) -> pathlib.Path:
    try:
        prefix = get_package_prefix(spec.package)
    except PackageNotFoundError as exc:
        raise RuntimeError(f"package {spec.package!r} of node {spec.name!r} is not built (run make setup)") from exc
    path = pathlib.Path(prefix) / "lib" / spec.package / spec.executable
    if not path.exists():
        raise RuntimeError(f"node {spec.name!r}: no executable {path.name!r} in package {spec.package!r}")
    return path


class NodeDied(RuntimeError):
    """A node of the graph exited while the graph was meant to be up."""


RESPAWN_DELAY_S = 1.0
"""Wait before restarting a node that died within this long of its start (a node that dies at
once does not spin); one that ran longer is restarted at once."""
STANDBY_READY = "]: standby: "
"""The log line of a standby recorder that is subscribed and may be told to take over."""


class Graph:
    """The running node graph. Use as a context manager, or call start()/stop().

    With ``respawn`` > 0, :meth:`supervise` restarts a node that died after the graph was up,
    at most ``respawn`` times per node (like launch's ``respawn``), logging each restart. A
    recorder writing a known bag then has a warm standby (``recorder_N``, already subscribed and
    buffering): when the recorder dies, the standby takes over at once with a new bag
    ``BAG_N`` that starts where the dead one's last flush ended, instead of a cold start that
    would lose seconds of every topic."""

    def __init__(self, nodes: Iterable[str] | None = None,
                 config: pathlib.Path | None = None, run_dir: pathlib.Path | None = None,
                 record_dir: pathlib.Path | None = None, extra_params: dict[str, dict] | None = None,
                 log=print, respawn: int = 0) -> None:
        if respawn < 0:
            raise ValueError(f"respawn must be >= 0 restarts per node, got {respawn}")
        self.config = pathlib.Path(config) if config else default_config()
        if not self.config.is_file():
            raise FileNotFoundError(f"config file {self.config} does not exist")
        names = list(config_nodes(self.config) if nodes is None else nodes)
        if record_dir is not None and "recorder" not in names:
            names.append("recorder")
        unknown = [n for n in names if n not in NODES]
        if unknown:
            raise ValueError(f"unknown node(s) {unknown}; known: {sorted(NODES)}")
        self.names = [n for n in START_ORDER if n in names]
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        self.run_dir = pathlib.Path(run_dir) if run_dir else pathlib.Path.cwd() / "runs" / stamp
        self.record_dir = pathlib.Path(record_dir) if record_dir else None
        self.bag_path = self.record_dir / f"targeting_{stamp}" if self.record_dir else None
        self.extra_params = extra_params or {}
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}
        self._log = log
        self.respawn = int(respawn)
        self.restarts: dict[str, int] = {}
        self._died_at: dict[str, float] = {}
        self._started_at: dict[str, float] = {}
        self._log_paths: dict[str, pathlib.Path] = {}
        self._standby: subprocess.Popen | None = None
        """The recorder's warm replacement (with respawn and a known bag path)."""

    # ------------------------------------------------------------------ lifecycle

    def start(self, timeout: float = 60.0) -> Graph:
        """Start every node and wait until all are up; on any failure stop those started."""
        try:
            self._start(timeout)
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self, timeout: float) -> None:
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)
        for name in self.names:
            self._spawn(name)
        self.wait_until_up(timeout)

    def _launch(self, name: str, params: dict, log_name: str, extra_args: tuple[str, ...] = ()) -> subprocess.Popen:
        """Start node ``name``'s executable with the config, ``extra_args`` and ``params``, its
        output in ``logs/LOG_NAME.log`` (appended to on a restart)."""
        args = [str(executable_path(NODES[name])), "--ros-args", "--params-file", str(self.config), *extra_args]
        for key, value in params.items():
            args += ["-p", f"{key}:={_yaml_value(value)}"]
        if log_name in self._logs:
            self._logs[log_name].close()
        path = self.run_dir / "logs" / f"{log_name}.log"
        log = open(path, "a" if log_name in self._logs else "w")
        self._logs[log_name] = log
        self._log_paths[log_name] = path
        return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env=dict(os.environ), preexec_fn=_die_with_parent())

    def _recorder_output(self, restart: int) -> str | None:
        """The bag of the recorder's ``restart``-th start (a restart writes a new bag beside the
        first, which stays readable); None when the recorder names its own."""
        base = self.extra_params.get("recorder", {}).get("output") or self.bag_path
        if base is None:
            return None
        return f"{base}_{restart}" if restart else str(base)

    def _spawn(self, name: str) -> None:
        params = dict(self.extra_params.get(name, {}))
        if name == "recorder" and self._recorder_output(0) is not None:
            if self.record_dir is not None:
                self.record_dir.mkdir(parents=True, exist_ok=True)
            params["output"] = self._recorder_output(self.restarts.get(name, 0))
        self.processes[name] = self._launch(name, params, name)
        self._started_at[name] = time.monotonic()
        self._log(f"started {name} (pid {self.processes[name].pid})")
        if name == "recorder":
            self._spawn_standby()

    def _spawn_standby(self) -> None:
        """A standby for the recorder's next restart, if it has one left and a known bag."""
        restart = self.restarts.get("recorder", 0) + 1
        if self._standby is not None or restart > self.respawn or self._recorder_output(0) is None:
            return
        node = f"recorder_{restart}"
        params = {**self.extra_params.get("recorder", {}), "standby": True,
                  "output": self._recorder_output(restart), "follows": self._recorder_output(restart - 1)}
        remap = ("-r", f"recorder:__node:={node}")  # the node only, not its unspun _inputs helper
        self._standby = self._launch("recorder", params, node, (*remap, *self._config_as(node)))
        self._started_at[node] = time.monotonic()
        self._log(f"started {node}, standby of the recorder (pid {self._standby.pid})")

    def _config_as(self, node: str) -> tuple[str, ...]:
        """``--params-file`` of the config's recorder section for the renamed node ``node``."""
        import yaml

        section = _config_sections(self.config).get("recorder")
        if not section:
            return ()
        path = self.run_dir / "logs" / f"{node}.params.yaml"
        path.write_text(yaml.safe_dump({node: section}))
        return ("--params-file", str(path))

    def supervise(self) -> None:
        """Restart the nodes that died, at most ``respawn`` times each: at once, or after
        :data:`RESPAWN_DELAY_S` if one died that soon after its start; a dead recorder is
        replaced by its standby. Raise NodeDied naming a node past its limit (or any dead
        node without ``respawn``)."""
        if self.respawn == 0:
            self.check_alive()
            return
        self._supervise_standby()
        now = time.monotonic()
        for name, proc in list(self.processes.items()):
            code = proc.poll()
            if code is None:
                continue
            done = self.restarts.get(name, 0)
            if done >= self.respawn:
                raise NodeDied(f"node {name} exited with code {code} after {done} restart(s), the limit "
                               f"(--respawn {self.respawn}); last log lines:\n" + self.tail(name))
            if name == "recorder" and self._standby_takes_over(code):
                continue
            died = self._died_at.setdefault(name, now)
            delay = RESPAWN_DELAY_S if died - self._started_at.get(name, died) < RESPAWN_DELAY_S else 0.0
            if died == now:
                self._log(f"{name} exited with code {code}: restarting it "
                          f"{f'in {delay:g} s' if delay else 'now'} (restart {done + 1} of {self.respawn})")
            if now - died >= delay:
                del self._died_at[name]
                self.restarts[name] = done + 1
                self._spawn(name)

    def _standby_takes_over(self, code: int) -> bool:
        """The dead recorder's standby, once it is ready, made the recorder (SIGUSR1); True
        if the standby has it (or will, once ready), False if there is none to take over."""
        standby = self._standby
        if standby is None or standby.poll() is not None:
            return False
        node = f"recorder_{self.restarts.get('recorder', 0) + 1}"
        if STANDBY_READY not in _read(self._log_paths[node]):
            return True  # still starting: sooner ready than a new recorder
        os.kill(standby.pid, signal.SIGUSR1)
        self._logs.pop("recorder").close()
        self._logs["recorder"] = self._logs.pop(node)
        self._log_paths["recorder"] = self._log_paths[node]
        self.processes["recorder"], self._standby = standby, None
        self._started_at["recorder"] = time.monotonic()
        self.restarts["recorder"] = self.restarts.get("recorder", 0) + 1
        self._log(f"recorder exited with code {code}: {node} took over (restart {self.restarts['recorder']} "
                  f"of {self.respawn}), recording to {self._recorder_output(self.restarts['recorder'])}")
        self._spawn_standby()
        return True

    def _supervise_standby(self) -> None:
        """Replace a standby that died (after :data:`RESPAWN_DELAY_S`; its own limit: ``respawn``)."""
        if self._standby is None or self._standby.poll() is None:
            return
        done = self.restarts.get("recorder_standby", 0)
        self._log(f"the recorder's standby exited with code {self._standby.returncode}"
                  + ("; starting another" if done < self.respawn else "; no standby any more (limit reached)"))
        self._standby = None
        if done < self.respawn:
            self.restarts["recorder_standby"] = done + 1
            self._spawn_standby()

    def wait_until_up(self, timeout: float) -> None:
        """Block until every node's topics, services and actions are visible on the graph."""
        from targeting_core.ros_client import GraphClient

        probe = GraphClient(PROBE_NAME, num_threads=1)
        deadline = time.monotonic() + timeout
        refresh = time.monotonic() + 15.0
        pending = {name: NODES[name].offers(self.node_params(name)) for name in self.names}
        try:
            while pending:
                self.check_alive()
                nodes, topics, services = probe.graph()
                for name, (want_topics, want_services, want_actions) in list(pending.items()):
                    ok = (name in nodes and all(t in topics for t in want_topics)
                          and all(s in services for s in want_services)
                          and all(f"{a}/_action/send_goal" in services for a in want_actions))
                    if ok:
                        self._log(f"{name} is up")
                        del pending[name]
                if pending and time.monotonic() > deadline:
                    raise TimeoutError(f"not up after {timeout:.0f} s: {', '.join(pending)} "
                                       f"(see logs in {self.run_dir / 'logs'})")
                if pending and nodes <= {PROBE_NAME} and time.monotonic() > refresh:
                    # A probe that has discovered nothing at all for 15 s missed the
                    # announcements (seen on overloaded machines): start a fresh participant.
                    probe.close()
                    probe = GraphClient(PROBE_NAME, num_threads=1)
                    refresh = time.monotonic() + 15.0
                time.sleep(0.1)
        finally:
            probe.close()
        self._log(f"graph is up: {', '.join(self.names)} (logs in {self.run_dir / 'logs'})")

    def node_params(self, name: str) -> dict:
        """Node ``name``'s parameters as started: its config section, then ``extra_params``."""
        section = _config_sections(self.config).get(name) or {}
        return {**(section.get("ros__parameters") or {}), **self.extra_params.get(name, {})}

    def check_alive(self) -> None:
        """Raise NodeDied naming the first node that exited."""
        for name, proc in self.processes.items():
            code = proc.poll()
            if code is not None:
                raise NodeDied(f"node {name} exited with code {code}; last log lines:\n"
                               + self.tail(name))

    def tail(self, name: str, lines: int = 15) -> str:
        path = self._log_paths.get(name, self.run_dir / "logs" / f"{name}.log")
        return "\n".join(_read(path).splitlines()[-lines:]) or "(no log)"

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Stop the nodes in order (recorder last): SIGINT, then SIGKILL after ``timeout``."""
        codes = {}
        for name in STOP_ORDER:
            proc = self.processes.get(name)
            if proc is None:
                continue
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self._log(f"{name} did not stop within {timeout:.0f} s: killing it")
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(5.0)
                except ProcessLookupError:
                    pass
            codes[name] = proc.returncode
            self._logs[name].close()
        self.processes.clear()
        if self._standby is not None:
            _stop_process(self._standby, timeout)
            self._standby = None
        for log in self._logs.values():
            log.close()
        return codes

    def __enter__(self) -> Graph:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _read(path: pathlib.Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


PR_SET_PDEATHSIG = 1
"""prctl(2) option: the signal a process gets when the thread that started it ends."""


def _die_with_parent():
    """A ``preexec_fn`` that has a node get SIGTERM (a clean stop: the recorder closes its bag)
    when the launcher dies, even by SIGKILL: a killed ``make bench`` or test left its nodes running
    on, a core busy for an hour. Only from the main thread (the death signal follows the starting
    thread, and a worker thread ending must not stop the graph) and only on Linux."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return None
    libc = ctypes.CDLL(None, use_errno=True)

    def set_death_signal() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)

    return set_death_signal


def _stop_process(proc: subprocess.Popen, timeout: float) -> None:
    """SIGINT to the process group, SIGKILL after ``timeout``."""
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5.0)
    except ProcessLookupError:
        pass


def _yaml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_yaml_value(v) for v in value) + "]"
    return str(value)


def watch(graph: Graph, stop_event: threading.Event, period: float = 0.2) -> None:
    """Return when ``stop_event`` is set; raise NodeDied if a node exits before that (and, with
    respawn, is past its restart limit)."""
    while not stop_event.wait(period):
        graph.supervise()


def main(argv: list[str] | None = None) -> int:
    """``scripts/bringup``: start the graph and keep it up until Ctrl-C / SIGTERM."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="scripts/bringup",
        description="Start the keyhole-targeting node graph (each node its own process), wait "
                    "until every node's topics, services and actions are up, and keep it running "
                    "until Ctrl-C or SIGTERM, then stop the nodes in order (recorder last). "
                    "Exits non-zero, naming the node, if any node dies (with --respawn: once a node "
                    "died more often than it may be restarted).")
    parser.add_argument("--config", type=pathlib.Path, default=None,
                        help="ROS parameter file with a section per node (default: the installed "
                             "targeting_bringup/config/default.yaml)")
    parser.add_argument("--record", type=pathlib.Path, metavar="DIR", default=None,
                        help="also start /recorder, writing an MCAP bag into DIR (relative: to the current "
                             "directory)")
    parser.add_argument("--nodes", default=None,
                        help="comma-separated nodes to start (default: the config's "
                             f"{BRINGUP_SECTION}.ros__parameters.nodes, else {','.join(DEFAULT_NODES)}; "
                             f"known: {','.join(START_ORDER)}; 'recorder' is added by --record)")
    parser.add_argument("--run-dir", type=pathlib.Path, default=None,
                        help="folder for node logs (default: runs/TIMESTAMP under the current directory, "
                             "not the repository's; the path is printed at start)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the graph (default 60)")
    parser.add_argument("--respawn", type=int, nargs="?", const=3, default=0, metavar="LIMIT",
                        help="restart a node that dies after the graph is up, at most LIMIT times per node "
                             "(default without the option: never; --respawn alone: 3); with --record, a "
                             "standby recorder is kept subscribed to take over a dead one's recording at once")
    args = parser.parse_args(argv)

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        nodes = None if args.nodes is None else [n.strip() for n in args.nodes.split(",") if n.strip()]
        graph = Graph(nodes=nodes, config=args.config,
                      run_dir=args.run_dir, record_dir=args.record,
                      log=lambda m: print(f"[bringup] {m}", flush=True), respawn=args.respawn)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        return 2
    try:
        graph.start(timeout=args.timeout)
        print(f"[bringup] ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
              f"discovery={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}; Ctrl-C to stop", flush=True)
        print(f"[bringup] node logs in {graph.run_dir.resolve()}", flush=True)
        if graph.bag_path:
            print(f"[bringup] recording to {graph.bag_path}", flush=True)
        watch(graph, stop)
        print("[bringup] stopping", flush=True)
        codes = graph.stop()
        print(f"[bringup] stopped: {codes}", flush=True)
        return 0
    except (NodeDied, TimeoutError, RuntimeError) as exc:
        print(f"bringup: {exc}", file=sys.stderr, flush=True)
        graph.stop()
        return 1


if __name__ == "__main__":
    sys.exit(main())
