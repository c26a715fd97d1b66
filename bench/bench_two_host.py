"""What crosses the wire: the tracker stream's latency and loss between two test hosts.

tracker_sim and lwr_sim run in one network namespace, a subscriber in the other, joined by
a veth link (UDP only, discovery on the link's subnet). Latency is the receive time minus
the measurement stamp (one kernel, one clock); loss counts tracker frame numbers that
never arrived on /tracker/status.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import tempfile

from bench.common import Row

REPO = pathlib.Path(__file__).resolve().parents[1]
CONFIG_DIR = REPO / "ros_ws" / "src" / "targeting_bringup" / "config"

RECEIVER = r'''
import json, sys, time
import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from targeting_core import contract
from targeting_core.ros_client import GraphClient, GraphError
from targeting_interfaces.msg import TrackerStatus

duration = float(sys.argv[1])
latencies, frames = [], []
def on_pose(msg):
    latencies.append(time.time() - (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))
with GraphClient("wire_probe", num_threads=1, polled=False) as client:
    client.subscribe(PoseStamped, contract.TRACKER_TOOL_POSE, on_pose, contract.SENSOR_DATA)
    client.subscribe(TrackerStatus, contract.TRACKER_STATUS, lambda m: frames.append(m.frame_number),
                     QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    try:
        client.wait_until(lambda: latencies and frames, timeout=60.0, what="tracker streams")
    except GraphError:
        pass  # reported as nothing received
    latencies.clear(); frames.clear()
    time.sleep(duration)  # the measurement window
    lat = np.array(latencies) * 1e3
    received = set(frames)
span = (max(received) - min(received) + 1) if received else 0
print(json.dumps({"poses": len(lat), "p50_ms": float(np.median(lat)) if len(lat) else float("nan"),
                  "p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
                  "frames_expected": int(span), "frames_received": len(received)}))
'''


def _measure(hosts, env, config: pathlib.Path, duration: float, run_dir: pathlib.Path) -> dict:
    sensors = subprocess.Popen(
        hosts.command(0, [str(REPO / "scripts" / "bringup"), "--config", str(config),
                          "--nodes", "lwr_sim,tracker_sim", "--run-dir", str(run_dir)]),
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        out = subprocess.run(hosts.command(1, [str(REPO / "scripts" / "ros"), "python", "-c", RECEIVER, str(duration)]),
                             env=env, capture_output=True, text=True, timeout=duration + 120)
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
        if not lines:
            raise RuntimeError(f"receiver failed: {out.stderr.strip()[-500:]}")
        return json.loads(lines[-1])
    finally:
        os.killpg(sensors.pid, signal.SIGINT)
        try:
            sensors.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(sensors.pid, signal.SIGKILL)


def run(quick: bool = False) -> list[Row]:
    from graph_harness import DomainLease, TwoHosts

    ok, why = TwoHosts.available()
    if not ok:
        return [Row("two_host", "skipped", 0.0, "", note=why)]
    lease = DomainLease()
    hosts = TwoHosts(tag=f"ktb{os.getpid() % 10000}", index=lease.domain_id % 250)
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               FASTDDS_DEFAULT_PROFILES_FILE=str(CONFIG_DIR / "fastdds_udp_only.xml"))
    env.pop("ROS_STATIC_PEERS", None)
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp_dir:
            tmp = pathlib.Path(tmp_dir)
            for rate in (100.0, 400.0):
                config = tmp / f"config_{rate:g}.yaml"
                text = (CONFIG_DIR / "default.yaml").read_text()
                assert "frame_rate_hz: 100.0" in text
                config.write_text(text.replace("frame_rate_hz: 100.0", f"frame_rate_hz: {rate}"))
                result = _measure(hosts, env, config, 5.0 if quick else 10.0, tmp / f"run_{rate:g}")
                loss = 1.0 - result["frames_received"] / max(1, result["frames_expected"])
                rows += [
                    Row("two_host", f"tool pose latency across the link at {rate:g} Hz, p50", result["p50_ms"], "ms"),
                    Row("two_host", f"tool pose latency across the link at {rate:g} Hz, p99", result["p99_ms"], "ms",
                        target="< 2 ms", met=result["p99_ms"] < 2.0, note="stamp (measurement) to Python callback"),
                    Row("two_host", f"tracker frames lost across the link at {rate:g} Hz", loss * 100.0, "%",
                        note=f"{result['frames_received']}/{result['frames_expected']} status frames received"),
                ]
    finally:
        hosts.close()
        lease.release()
    return rows
