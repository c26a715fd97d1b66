"""CPU per received message: streams spun by rclpy's executors vs. taken by a polling thread.

The nodes read six 100 Hz streams (tracker poses, status, robot state). Side by side in one
run, against one publisher of five PoseStamped streams at 100 Hz: a subscriber process whose
subscriptions a MultiThreadedExecutor spins (the node's executor, with the services every
node carries), one whose SingleThreadedExecutor spins them, and one that takes them with
``targeting_core.ros_node.PolledSubscriptions``. Each reports its own CPU time per message
received (user + system, ``resource.getrusage``) and the rate it received. Every subscriber has
the polled streams' queue of 100 (``ros_node.POLLED_DEPTH``): sensor data's 5 lose messages to
a poll that a busy machine delays by 50 ms.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

from bench.common import Row

TOPICS = [f"/bench_executor/stream_{i}" for i in range(5)]
RATE_HZ = 100.0
MODES = ("multi_threaded", "single_threaded", "polled")


def _subscriber(mode: str, seconds: float) -> dict:
    """Run in a child process: subscribe to TOPICS the ``mode`` way, report CPU per message."""
    import resource

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from std_srvs.srv import Trigger

    from graph_harness import wait_until
    from targeting_core.ros_conversions import pose_stamped_to_matrix
    from targeting_core.ros_node import PolledSubscriptions, deepened, tune_interpreter

    tune_interpreter()
    rclpy.init()
    node = Node(f"bench_executor_{mode}")
    count = [0]

    def on_pose(msg) -> None:
        pose_stamped_to_matrix(msg)
        count[0] += 1

    for i in range(10):  # a node's usual load of services besides its streams
        node.create_service(Trigger, f"~/service_{i}", lambda _req, res: res)
    qos = deepened(qos_profile_sensor_data)
    executor = SingleThreadedExecutor() if mode == "single_threaded" else MultiThreadedExecutor(num_threads=4)
    executor.add_node(node)
    if mode == "polled":
        polled = PolledSubscriptions(node, f"bench_executor_{mode}_inputs",
                                     [(PoseStamped, topic, on_pose, qos) for topic in TOPICS])
    else:
        for topic in TOPICS:
            node.create_subscription(PoseStamped, topic, on_pose, qos)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    wait_until(lambda: count[0] >= RATE_HZ * len(TOPICS), 30.0, "a second of every stream")  # matched, flowing
    count[0] = 0
    before, started = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    time.sleep(seconds)  # the measurement window
    after, elapsed = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - started
    received = count[0]
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if mode == "polled":
        polled.close()
    return {"mode": mode, "received_hz": received / elapsed, "cpu_share": cpu_s / elapsed,
            "cpu_ms_per_message": 1e3 * cpu_s / max(received, 1)}


def _publish(stop: threading.Event) -> None:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_executor_publisher", context=context)
    publishers = [node.create_publisher(PoseStamped, topic, qos_profile_sensor_data) for topic in TOPICS]
    msg = PoseStamped()
    msg.pose.orientation.w = 1.0
    period, deadline = 1.0 / RATE_HZ, time.monotonic()
    while not stop.is_set():
        for publisher in publishers:
            publisher.publish(msg)
        deadline += period
        time.sleep(max(deadline - time.monotonic(), 0.0))
    node.destroy_node()
    rclpy.shutdown(context=context)


def run(quick: bool = False) -> list[Row]:
    from graph_harness import private_domain

    seconds = 4.0 if quick else 10.0
    results = {}
    with private_domain():
        stop = threading.Event()
        publisher = threading.Thread(target=_publish, args=(stop,), daemon=True)
        publisher.start()
        try:
            for mode in MODES:
                out = subprocess.run([sys.executable, "-m", "bench.bench_executor", "--subscriber", mode, str(seconds)],
                                     capture_output=True, text=True, check=True, timeout=60 + seconds)
                results[mode] = json.loads(out.stdout.strip().splitlines()[-1])
        finally:
            stop.set()
            publisher.join(timeout=5.0)
    expected_hz = RATE_HZ * len(TOPICS)
    rows = [Row("executor", f"CPU per message, {mode.replace('_', '-')}", r["cpu_ms_per_message"], "ms", "", None,
                f"{r['received_hz']:.0f}/{expected_hz:.0f} msg/s received, {100 * r['cpu_share']:.0f} % of a core")
            for mode, r in results.items()]
    ratio = results["multi_threaded"]["cpu_ms_per_message"] / results["polled"]["cpu_ms_per_message"]
    rows.append(Row("executor", "CPU per message, multi-threaded executor / polled", ratio, "x", ">= 3",
                    ratio >= 3.0 and results["polled"]["received_hz"] >= 0.95 * expected_hz,
                    "same publisher, same run; polled must also receive every message"))
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--subscriber":
        print(json.dumps(_subscriber(sys.argv[2], float(sys.argv[3]))), flush=True)
        os._exit(0)  # rclpy's threads need not be joined
    for row in run(quick="--quick" in sys.argv):
        print(row)
