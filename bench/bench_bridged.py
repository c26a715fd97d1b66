"""The standard boundaries' cost: time per goal on the bridged graph (config/bridged_sim.yaml:
robot_bridge over lwr_sim's FollowJointTrajectory, igtl_tracker over tracker_sim's OpenIGTLink)
against the direct graph (config/default.yaml), side by side in one run with the same targets,
and the OpenIGTLink stream's added latency and loss at 100 and 400 Hz.

Latency: tracker_sim publishes each frame on its own topic and over OpenIGTLink; /igtl_tracker's
copy (remapped beside it) arrives here later by the added latency, per frame matched by stamp
(to the µs OpenIGTLink keeps). Loss: frames seen on the direct topic that never arrived bridged.
"""

from __future__ import annotations

import contextlib
import pathlib
import socket
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row, graph_goal

CONFIG_DIR = pathlib.Path(__file__).resolve().parents[1] / "ros_ws" / "src" / "targeting_bringup" / "config"
VARIANTS = (("direct", "default.yaml", ("lwr_sim", "tracker_sim", "targeting")),
            ("bridged", "bridged_sim.yaml", ("lwr_sim", "tracker_sim", "robot_bridge", "igtl_tracker", "targeting")))
RATIO_TARGET = 1.2
STREAM_RATES_HZ = (100.0, 400.0)
REMAPS = {f"/tracker/{name}": f"/igtl/tracker/{name}" for name in ("tool/pose", "base_drf/pose", "status")}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class ConfigGraph(contextlib.ExitStack):
    """A Graph of ``nodes`` from ``config`` on a private domain, every node ready, with the
    ``client``, ``scene`` and ``true_base_T_tcp`` that :func:`bench.common.graph_goal` uses."""

    def __init__(self, run_dir, config: pathlib.Path, nodes: tuple[str, ...], extra_params: dict) -> None:
        super().__init__()
        from graph_harness import READY_LINES, RosHarness, private_domain, wait_for_line
        from targeting_bringup.graph import Graph
        from tracker_sim.scene import load_scene

        self.scene = load_scene()
        try:
            domain = self.enter_context(private_domain())
            graph = Graph(nodes=nodes, config=config, run_dir=run_dir, extra_params=extra_params, log=lambda _m: None)
            self.callback(graph.stop)
            graph.start(timeout=90.0)
            for name in graph.names:
                wait_for_line(pathlib.Path(run_dir) / "logs" / f"{name}.log", READY_LINES[name], 60.0,
                              check=graph.check_alive)
            self.client = self.enter_context(RosHarness(domain, "bench_bridged")).client
        except BaseException:
            self.close()
            raise

    def true_base_T_tcp(self, timeout: float = 10.0):
        from targeting_bringup.graph_runner import true_base_T_tcp
        from targeting_core.ros_conversions import stamp_to_seconds

        return true_base_T_tcp(self.client, stamp_to_seconds(self.client.now()), timeout)


def goal_times(name: str, config: str, nodes: tuple[str, ...], goals: int) -> tuple[list[float], list[tuple]]:
    """Wall times and outcomes of ``goals`` goals (seeded: the same targets on every graph)."""
    from targeting_bringup.graph_runner import publish_true_calibration

    port = free_port()
    extra = {"tracker_sim": {"igtl_port": port}, "igtl_tracker": {"port": port}} if name == "bridged" else {}
    with tempfile.TemporaryDirectory() as run_dir, ConfigGraph(run_dir, CONFIG_DIR / config, nodes, extra) as live:
        publish_true_calibration(live.client, live.scene, subscribers=1)
        home = live.true_base_T_tcp(20.0)
        rng = np.random.default_rng(5)
        outcomes, walls = [], []
        for _ in range(goals):
            outcome, wall = graph_goal(live, home, rng)
            outcomes.append(outcome)
            walls.append(wall)
    return walls, outcomes


def stream_figures(rate_hz: float, seconds: float) -> tuple[list[float], int, int]:
    """tracker_sim at ``rate_hz`` with its topics and OpenIGTLink, /igtl_tracker remapped beside
    it: (added latency per matched frame [s], frames seen direct, of those never bridged)."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    from graph_harness import NodeProcess, RosHarness, private_domain, ros_args
    from targeting_core.ros_conversions import matrix_to_pose_stamped
    from tracker_sim.scene import load_scene

    port = free_port()
    with tempfile.TemporaryDirectory() as tmp, private_domain() as domain, RosHarness(domain, "bench_stream") as ros:
        import os

        env = dict(os.environ)
        node = ros.node("bench_stream_truth")
        truth = node.create_publisher(PoseStamped, "/lwr/ground_truth/tcp_pose", 10)
        ready = load_scene().ready_base_T_tcp
        node.create_timer(0.01, lambda: truth.publish(matrix_to_pose_stamped(ready, "lwr_base",
                                                                             node.get_clock().now().to_msg())))
        arrivals: dict[str, dict[int, float]] = {"direct": {}, "bridged": {}}

        def on(kind):
            def record(msg):
                micros = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + 500) // 1000
                arrivals[kind].setdefault(micros, time.perf_counter())
            return record

        node.create_subscription(PoseStamped, "/tracker/tool/pose", on("direct"), qos_profile_sensor_data)
        node.create_subscription(PoseStamped, "/igtl/tracker/tool/pose", on("bridged"), qos_profile_sensor_data)
        processes = [NodeProcess("tracker_sim", "tracker_sim",
                                 ros_args({"frame_rate_hz": rate_hz, "igtl_port": port, "seed": 3}),
                                 env, pathlib.Path(tmp) / "tracker_sim.log"),
                     NodeProcess("igtl_bridge", "igtl_tracker", ros_args({"port": port}, REMAPS), env,
                                 pathlib.Path(tmp) / "igtl_tracker.log")]
        try:
            for process in processes:
                process.wait_ready(60.0)
            ros.wait_until(lambda: len(arrivals["bridged"]) > 20, timeout=30.0, what="bridged tool poses")
            time.sleep(0.5)
            arrivals["direct"].clear()
            arrivals["bridged"].clear()
            time.sleep(seconds)
        finally:
            for process in processes:
                process.stop()
        direct = dict(arrivals["direct"])
        bridged = dict(arrivals["bridged"])
    # The last 0.2 s of direct frames may still have been on their way over the bridge.
    cutoff = max(direct) - 200_000 if direct else 0
    counted = [stamp for stamp in direct if stamp <= cutoff]
    latencies = [bridged[s] - direct[s] for s in counted if s in bridged]
    return latencies, len(counted), sum(1 for s in counted if s not in bridged)


def run(quick: bool = False) -> list[Row]:
    goals = 3 if quick else 8
    rows, means = [], {}
    for name, config, nodes in VARIANTS:
        walls, outcomes = goal_times(name, config, nodes, goals)
        converged = sum(1 for outcome in outcomes if outcome[0] == 0)
        means[name] = statistics.mean(walls)
        rows.append(Row("bridged", f"{name}: wall time per goal", means[name], "s",
                        note=f"config/{config}; {goals} seeded goals, {converged} converged, mean "
                             f"{statistics.mean(o[1] for o in outcomes):.1f} moves, true error max "
                             f"{max(o[3] for o in outcomes):.3f} mm / {max(o[4] for o in outcomes):.4f} deg"))
    ratio = means["bridged"] / means["direct"]
    rows.append(Row("bridged", "bridged / direct time per goal", ratio, "x", f"<= {RATIO_TARGET:g}",
                    ratio <= RATIO_TARGET, "measured side by side in this run, same targets"))
    for rate_hz in STREAM_RATES_HZ:
        latencies, seen, lost = stream_figures(rate_hz, 4.0 if quick else 10.0)
        latency_ms = np.asarray(latencies) * 1e3
        rows.append(Row("bridged", f"OpenIGTLink added latency p99 at {rate_hz:g} Hz",
                        float(np.percentile(latency_ms, 99)) if len(latency_ms) else float("nan"), "ms",
                        note=f"median {float(np.median(latency_ms)) if len(latency_ms) else float('nan'):.2f} ms "
                             f"over {len(latencies)} frames: /igtl_tracker's pose after tracker_sim's own"))
        rows.append(Row("bridged", f"OpenIGTLink loss at {rate_hz:g} Hz", 100.0 * lost / max(seen, 1), "%",
                        note=f"{lost} of {seen} frames seen on tracker_sim's topic never arrived through "
                             "OpenIGTLink and /igtl_tracker"))
    return rows
