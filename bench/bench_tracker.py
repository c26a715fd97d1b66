"""tracker_sim: model evaluation rate, the node's sustained frame rate and latency across
processes, and its CPU use at 100 Hz.

* Model: ``Optotrak.measure`` for both DRFs of the default scene (markers, noise, volume,
  visibility, Kabsch fit, statuses), frames per second of one core; the stream with half the
  noise variance drifting; the node's status fill per frame (``fill_status``: both DRFs with
  the cached predicted pose covariance, as at 400 Hz) and one uncached covariance.
* Node: the real ``/tracker_sim`` started with scripts/run on its own ROS domain at each
  frame rate setting, fed 100 Hz ground truth from this process, which also receives
  ``/tracker/status`` and ``/tracker/tool/pose`` on a single-threaded executor. The
  sustained rate is counted on the node's frame numbers (frames actually taken) over its
  measurement stamps, so a receiver that misses frames does not lower it; latency is the
  arrival time here minus the measurement stamp (same clock), so it includes this
  receiver's own Python delay.
* CPU: user + system time of the node process at the default 100 Hz over a few seconds.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import tempfile
import threading
import time

import numpy as np

from bench.common import Row

NAME = "tracker_sim"


def model_rows(quick: bool) -> list[Row]:
    from tracker_sim.optotrak import Optotrak, TrackerStream
    from tracker_sim.scene import load_scene

    scene = load_scene()
    tracker = Optotrak(scene.bodies, scene.tracker, seed=0)
    poses = scene.true_body_poses(scene.ready_base_T_tcp)
    n = 2000 if quick else 10000
    for _ in range(200):
        tracker.measure(poses)
    times = np.empty(n)
    for i in range(n):
        start = time.perf_counter()
        tracker.measure(poses)
        times[i] = time.perf_counter() - start
    stream = TrackerStream(tracker)
    stream_times = np.empty(n)
    for i in range(n):
        start = time.perf_counter()
        stream.next_frame(i * 0.0025, poses)
        stream_times[i] = time.perf_counter() - start
    stream_rate = 1.0 / float(np.median(stream_times))
    rate = 1.0 / float(np.median(times))
    drifting = dataclasses.replace(scene.tracker, noise_correlation_time_s=0.5, noise_correlated_fraction=0.5)
    drift_stream = TrackerStream(Optotrak(scene.bodies, drifting, seed=0))
    drift_times = np.empty(n)
    frames = []
    for i in range(n):
        start = time.perf_counter()
        frames.append(drift_stream.next_frame(i * 0.0025, poses))
        drift_times[i] = time.perf_counter() - start
    drift_rate = 1.0 / float(np.median(drift_times))
    fill_us, covariance_us, recomputed = _status_fill_us(scene, frames)
    return [
        Row(NAME, "model evaluation rate, both DRFs (median frame)", rate, "Hz", ">= 1000 Hz", bool(rate >= 1000.0),
            f"{n} frames, median {np.median(times) * 1e6:.0f} us, p99 {np.percentile(times, 99) * 1e6:.0f} us"),
        Row(NAME, "stream evaluation rate (model + frame bookkeeping, median frame)", stream_rate, "Hz",
            ">= 1000 Hz", bool(stream_rate >= 1000.0),
            f"mean over the run {n / stream_times.sum():.0f} Hz (includes pauses of a busy machine)"),
        Row(NAME, "stream evaluation rate with drifting noise (fraction 0.5, 0.5 s)", drift_rate, "Hz",
            ">= 1000 Hz", bool(drift_rate >= 1000.0),
            f"median {np.median(drift_times) * 1e6:.0f} us against {np.median(stream_times) * 1e6:.0f} us white"),
        Row(NAME, "status fill per frame at 400 Hz (both DRFs, cached pose covariance)", fill_us, "us",
            "< 100 us", bool(fill_us < 100.0),
            f"mean over {n} frames; {recomputed} covariances recomputed ({covariance_us:.0f} us each, median), "
            f"a frame is {1e6 / 400:.0f} us"),
    ]


def _status_fill_us(scene, frames) -> tuple[float, float, int]:
    """Mean cost [us] of the node's status fill per frame, median cost of one covariance, and
    how many the cache computed, over frames taken 2.5 ms apart."""
    from builtin_interfaces.msg import Time as TimeMsg

    from tracker_sim.optotrak import PoseCovarianceCache, predicted_pose_covariance
    from tracker_sim.tracker_sim_node import fill_status, make_status

    covariances = PoseCovarianceCache(scene.bodies, scene.tracker)
    msg, stamp = make_status(400.0, scene.tracker), TimeMsg()
    start = time.perf_counter()
    for frame in frames:
        fill_status(msg, frame, stamp, covariances)
    fill_us = (time.perf_counter() - start) / len(frames) * 1e6
    pose = frames[-1].bodies[1].loc_T_body
    single = np.empty(200)
    for i in range(len(single)):
        start = time.perf_counter()
        predicted_pose_covariance(scene.tool, pose, scene.tracker)
        single[i] = time.perf_counter() - start
    return fill_us, float(np.median(single)) * 1e6, covariances.recomputed


class _Receiver:
    """Ground truth out at 100 Hz, status and tool poses in, on one executor thread."""

    def __init__(self, domain_id: int, base_T_tcp: np.ndarray) -> None:
        from geometry_msgs.msg import PoseStamped

        from targeting_core import contract
        from targeting_core.ros_client import GraphClient
        from targeting_core.ros_conversions import matrix_to_pose_stamped
        from targeting_interfaces.msg import TrackerStatus

        self.client = GraphClient("bench_tracker", domain_id=domain_id, num_threads=1, polled=False)
        node = self.client.node
        self.lock = threading.Lock()
        self.status: list[tuple[int, int]] = []  # (frame_number, stamp ns)
        self.tool: list[tuple[int, int]] = []  # (arrival ns, stamp ns)
        publisher = node.create_publisher(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, 10)
        node.create_timer(0.01, lambda: publisher.publish(
            matrix_to_pose_stamped(base_T_tcp, contract.LWR_BASE, self.client.now())))

        def on_status(msg):
            with self.lock:
                self.status.append((msg.frame_number, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))

        def on_tool(msg):
            arrival = time.time_ns()
            with self.lock:
                self.tool.append((arrival, msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))

        self.client.subscribe(TrackerStatus, contract.TRACKER_STATUS, on_status, 100)
        self.client.subscribe(PoseStamped, contract.TRACKER_TOOL_POSE, on_tool, contract.SENSOR_DATA)

    def clear(self) -> None:
        with self.lock:
            self.status.clear()
            self.tool.clear()

    def snapshot(self):
        with self.lock:
            return list(self.status), list(self.tool)

    def close(self) -> None:
        self.client.close()


def _cpu_seconds(pid: int) -> float:
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _run_node(rate_hz: float, window_s: float, base_T_tcp: np.ndarray, attempts: int = 2) -> dict:
    """Start the node at ``rate_hz``, measure for ``window_s``; returns the figures. A start
    whose streams never connect (discovery on a very busy machine) is retried once."""
    for attempt in range(attempts):
        try:
            return _run_node_once(rate_hz, window_s, base_T_tcp)
        except TimeoutError:
            if attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


def _wait_streaming(process, receiver: _Receiver, rate_hz: float) -> None:
    """Until 50 tool poses have arrived, then until the node's stamps on them say half a second
    more has passed: past start-up. TimeoutError when they never connect."""
    from graph_harness import wait_until

    def poses():
        if process.returncode is not None:
            raise RuntimeError(f"tracker_sim at {rate_hz:g} Hz exited: {process.log()[-500:]}")
        return receiver.snapshot()[1]

    try:
        wait_until(lambda: len(poses()) >= 50, 30.0, "50 tool poses", period=0.05)
    except TimeoutError:
        status, _ = receiver.snapshot()
        raise TimeoutError(f"tracker_sim at {rate_hz:g} Hz: no tool poses after 30 s "
                           f"({len(status)} statuses received; last {status[-1:]})") from None
    wait_until(lambda: (tool := poses())[-1][1] - tool[49][1] >= 0.5e9, 30.0, "0.5 s of tool poses", period=0.05)


def _run_node_once(rate_hz: float, window_s: float, base_T_tcp: np.ndarray) -> dict:
    from graph_harness import NodeProcess, private_domain, ros_args

    with private_domain() as domain_id:
        log = pathlib.Path(tempfile.mkdtemp(prefix="bench_tracker_")) / f"tracker_sim_{rate_hz:g}.log"
        process = NodeProcess("tracker_sim", "tracker_sim", ros_args({"frame_rate_hz": float(rate_hz)}),
                              dict(os.environ), log)
        receiver = _Receiver(domain_id, base_T_tcp)
        try:
            _wait_streaming(process, receiver, rate_hz)
            receiver.clear()
            cpu_start, wall_start = _cpu_seconds(process.process.pid), time.monotonic()
            time.sleep(window_s)  # the measurement window
            cpu = (_cpu_seconds(process.process.pid) - cpu_start) / (time.monotonic() - wall_start)
            status, tool = receiver.snapshot()
        finally:
            receiver.close()
            process.stop()
    numbers = np.array([n for n, _ in status])
    stamps = np.array([s for _, s in status]) * 1e-9
    span = stamps[-1] - stamps[0]
    latency_ms = np.array([(a - s) * 1e-6 for a, s in tool])
    return {
        "rate": (numbers[-1] - numbers[0]) / span,
        "received": len(status) / (numbers[-1] - numbers[0] + 1),
        "tool_rate": len(tool) / window_s,
        "p50": float(np.median(latency_ms)), "p99": float(np.percentile(latency_ms, 99)),
        "cpu": cpu * 100.0, "frames": int(numbers[-1] - numbers[0] + 1),
    }


def node_rows(quick: bool) -> list[Row]:
    from tracker_sim.scene import load_scene

    ready = load_scene().ready_base_T_tcp
    window = 2.0 if quick else 4.0
    rows = []
    at_100 = _run_node(100.0, window, ready)
    rows.append(Row(NAME, "node CPU use at 100 Hz", at_100["cpu"], "% of a core", "", None,
                    f"achieved {at_100['rate']:.1f} Hz over {window:.0f} s"))
    sustained = 0.0
    settings = (400.0, 1000.0) if quick else (400.0, 1000.0, 1500.0, 2000.0)
    for setting in settings:
        result = _run_node(setting, window, ready)
        ok = result["rate"] >= 0.98 * setting
        if ok:
            sustained = setting
        note = (f"{result['frames']} frames; statuses received here {result['received'] * 100:.0f} %, tool poses "
                f"{result['tool_rate']:.0f}/s; node CPU {result['cpu']:.0f} % of a core")
        rows.append(Row(NAME, f"node frame rate at {setting:g} Hz setting", result["rate"], "Hz",
                        f">= {0.98 * setting:g} Hz", bool(ok), note))
        if setting == 400.0:
            rows.append(Row(NAME, "tool pose latency at 400 Hz, p99 (stamp to arrival in another process)",
                            result["p99"], "ms", "< 2 ms", bool(result["p99"] < 2.0),
                            f"median {result['p50']:.2f} ms; includes the receiver's Python executor"))
    rows.append(Row(NAME, "highest frame rate setting sustained (within 2 %)", sustained, "Hz", ">= 400 Hz",
                    bool(sustained >= 400.0), "settings tried: " + ", ".join(f"{s:g}" for s in settings)))
    return rows


def run(quick: bool = False) -> list[Row]:
    return model_rows(quick) + node_rows(quick)


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
