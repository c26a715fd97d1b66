"""The MCAP recorder: raw write speed of the bag writer, and the /recorder node under the
graph's heaviest load (tracker poses of both DRFs and the tracker status at 400 Hz, the
robot's joint states and both TCP poses at 100 Hz), in its own process: messages lost, the
recorder's CPU use, bag growth; then how long the analysis of a recorded run takes."""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
import subprocess
import tempfile
import time

from bench.common import Row

TRACKER_HZ = 400.0
ROBOT_HZ = 100.0
FIRST_MEASURED = 10_000_000
"""Index of the first message counted (after the warm-up)."""


def _writer_rate(folder: pathlib.Path, n: int, compression: str) -> tuple[float, float]:
    """Messages/s and bytes/message writing PoseStamped through CrashSafeWriter, flushing
    every 200 messages (0.5 s of one 400 Hz stream)."""
    from targeting_bag import bagfile, synthetic, topics
    from targeting_core import contract

    ts = bagfile.make_typestore()
    import numpy as np

    raw = bytes(ts.serialize_cdr(synthetic.pose_stamped(ts, np.eye(4), contract.LOCALIZER, 1.0),
                                 "geometry_msgs/msg/PoseStamped"))
    path = folder / f"writer_{compression}"
    writer = bagfile.CrashSafeWriter(path, compression=compression)
    writer.open()
    spec = contract.TOPICS_BY_NAME[contract.TRACKER_TOOL_POSE]
    conn = writer.add_connection(spec.name, spec.msgtype, typestore=ts,
                                 offered_qos_profiles=[topics.rosbags_qos(spec.qos)])
    start = time.perf_counter()
    for i in range(n):
        writer.write(conn, 1_000_000 * i, raw)
        if i % 200 == 199:
            writer.flush()
    writer.close()
    elapsed = time.perf_counter() - start
    size = sum(p.stat().st_size for p in path.iterdir())
    return n / elapsed, size / n


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its children that were waited for (s)."""
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _recorder_under_load(folder: pathlib.Path, seconds: float) -> dict[str, float]:
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    from targeting_bag import bagfile
    from targeting_core import contract, testing
    from targeting_core.ros_client import GraphClient
    from targeting_core.ros_node import qos_profile
    from targeting_interfaces.msg import TrackerStatus

    lease = testing.DomainLease()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    bag = folder / "load"
    log = open(folder / "recorder.log", "w")
    root = pathlib.Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([str(root / "scripts" / "run"), "targeting_bag", "recorder", "--ros-args",
                             "-p", f"output:={bag}"], env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    client = GraphClient("bench_recorder_load", domain_id=lease.domain_id)
    try:
        node = client.node
        pubs = {
            topic: node.create_publisher(msg_type, topic, qos) for topic, msg_type, qos in (
                (contract.TRACKER_TOOL_POSE, PoseStamped, qos_profile(contract.SENSOR_DATA)),
                (contract.TRACKER_BASE_DRF_POSE, PoseStamped, qos_profile(contract.SENSOR_DATA)),
                (contract.TRACKER_STATUS, TrackerStatus, qos_profile(contract.SENSOR_DATA)),
                (contract.JOINT_STATES, JointState, 100),
                (contract.LWR_TCP_POSE, PoseStamped, 100),
                (contract.LWR_GROUND_TRUTH_TCP_POSE, PoseStamped, 100))
        }
        client.wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), timeout=60.0,
                       what="the recorder subscribing")
        time.sleep(1.0)
        # Pre-built messages: the publisher's own cost should not limit the load.
        pose = PoseStamped()
        pose.header.frame_id = contract.LOCALIZER
        pose.pose.orientation.w = 1.0
        status = TrackerStatus()
        joints = JointState(name=[f"lwr_joint_{i}" for i in range(1, 8)], position=[0.1] * 7,
                            velocity=[0.0] * 7, effort=[0.0] * 7)
        def publish_tick(k: int, counts: dict | None) -> None:
            pose.pose.position.x = float(k)
            for name in (contract.TRACKER_TOOL_POSE, contract.TRACKER_BASE_DRF_POSE):
                pubs[name].publish(pose)
            status.frame_number = k
            pubs[contract.TRACKER_STATUS].publish(status)
            sent = [contract.TRACKER_TOOL_POSE, contract.TRACKER_BASE_DRF_POSE, contract.TRACKER_STATUS]
            if k % int(TRACKER_HZ / ROBOT_HZ) == 0:
                for name in (contract.LWR_TCP_POSE, contract.LWR_GROUND_TRUTH_TCP_POSE):
                    pubs[name].publish(pose)
                joints.position[0] = float(k)
                pubs[contract.JOINT_STATES].publish(joints)
                sent += [contract.LWR_TCP_POSE, contract.LWR_GROUND_TRUTH_TCP_POSE, contract.JOINT_STATES]
            if counts is not None:
                for name in sent:
                    counts[name] += 1

        # Warm-up until the recorder has received every topic (discovery on a loaded machine
        # can take seconds); only the messages after it are counted, by their index.
        deadline = time.monotonic() + 60.0
        k = 0
        while time.monotonic() < deadline:
            publish_tick(k, None)
            k += 1
            time.sleep(1.0 / TRACKER_HZ)
            if k % 100 == 0:
                meta = bagfile._read_metadata(bag) or {}
                got = {t["topic_metadata"]["name"] for t in meta.get("topics_with_message_count", [])
                       if t["message_count"]}
                if set(pubs) <= got:
                    break
        published = {name: 0 for name in pubs}
        cpu_start, wall_start = _cpu_seconds(proc.pid), time.monotonic()
        period = 1.0 / TRACKER_HZ
        ticks = int(seconds * TRACKER_HZ)
        for i in range(ticks):
            delay = wall_start + i * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publish_tick(FIRST_MEASURED + i, published)
        wall = time.monotonic() - wall_start
        time.sleep(1.0)
        cpu = _cpu_seconds(proc.pid) - cpu_start
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(30.0)
    finally:
        client.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
        log.close()
        lease.release()
    recorded = {name: 0 for name in published}
    with bagfile.open_bag(bag) as opened:
        for record in opened.messages(list(published)):
            msg = record.msg
            index = (msg.frame_number if record.topic == contract.TRACKER_STATUS else
                     msg.position[0] if record.topic == contract.JOINT_STATES else msg.pose.position.x)
            if index >= FIRST_MEASURED:
                recorded[record.topic] += 1
    size = sum(p.stat().st_size for p in bag.iterdir())
    total_pub = sum(published.values())
    total_rec = sum(recorded.get(name, 0) for name in published)
    return {"published": total_pub, "recorded": total_rec, "rate": total_pub / wall,
            "cpu_percent": 100.0 * cpu / wall, "mib_per_min": size / wall * 60.0 / 2**20,
            "wall": wall}


def _analysis_time(folder: pathlib.Path) -> tuple[float, float, int]:
    from targeting_bag import analysis, synthetic

    messages, goals, truth = synthetic.simulate_run(
        [synthetic.GoalSpec(n) for n in (0.0, 20.0, 40.0)], tracker_rate_hz=TRACKER_HZ)
    bag = folder / "analysed"
    synthetic.write_bag(bag, messages)
    scene = folder / "scene.yaml"
    scene.write_text(truth.scene_yaml())
    start = time.perf_counter()
    result = analysis.analyse_bag(bag, analysis.load_scene_truth(scene))
    elapsed = time.perf_counter() - start
    assert [g.iterations for g in result.goals] == [g.iterations for g in goals]
    return elapsed, sum(p.stat().st_size for p in bag.iterdir()) / 2**20, len(messages)


def run(quick: bool) -> list[Row]:
    folder = pathlib.Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    rows = []
    try:
        n = 20_000 if quick else 100_000
        for compression in ("zstd", "none"):
            rate, per_msg = _writer_rate(folder, n, compression)
            rows.append(Row("recorder", f"bag writer, PoseStamped, {compression}", rate, "msg/s",
                            note=f"{per_msg:.0f} B/msg on disk, flush every 200 msgs"))
        load = _recorder_under_load(folder, 3.0 if quick else 10.0)
        lost = load["published"] - load["recorded"]
        rows.append(Row("recorder", "messages lost at 400 Hz tracker + 100 Hz robot", lost, "msgs",
                        "0", lost == 0,
                        f"{load['recorded']:.0f} of {load['published']:.0f} recorded, "
                        f"{load['rate']:.0f} msg/s offered for {load['wall']:.1f} s"))
        rows.append(Row("recorder", "recorder CPU at that load", load["cpu_percent"], "% of a core",
                        "< 50", load["cpu_percent"] < 50.0))
        rows.append(Row("recorder", "bag growth at that load", load["mib_per_min"], "MiB/min",
                        note="zstd chunks"))
        elapsed, mib, count = _analysis_time(folder)
        rows.append(Row("recorder", "analyse a 3-goal run with 400 Hz tracker data", elapsed, "s",
                        "< 5", elapsed < 5.0, f"{mib:.2f} MiB bag, {count} messages"))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return rows


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
