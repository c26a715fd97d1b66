"""The MCAP recorder: raw write speed of the bag writer, and the /recorder node under the
graph's heaviest load (tracker poses of both DRFs and the tracker status at 400 Hz, the
robot's joint states and both TCP poses at 100 Hz), in its own process: messages lost, the
recorder's CPU use, bag growth; then how long the analysis of a recorded run takes."""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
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


def _recorded_counts(bag: pathlib.Path) -> dict[str, int]:
    """Messages per topic in the bag's metadata, as of the recorder's last flush."""
    from targeting_bag import bagfile

    meta = bagfile._read_metadata(bag) or {}
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta.get("topics_with_message_count", [])}


class _Load:
    """The graph's heaviest load, published from this process: both DRFs' poses and the tracker
    status at TRACKER_HZ, joint states and both TCP poses at ROBOT_HZ (pre-built messages: the
    publisher's own cost should not limit the load). ``sent`` counts what each topic got."""

    def __init__(self, node, robot_every: int = int(TRACKER_HZ / ROBOT_HZ)) -> None:
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        from targeting_core import contract
        from targeting_core.ros_node import qos_profile
        from targeting_interfaces.msg import TrackerStatus

        self.tracker_topics = (contract.TRACKER_TOOL_POSE, contract.TRACKER_BASE_DRF_POSE)
        self.robot_topics = (contract.LWR_TCP_POSE, contract.LWR_GROUND_TRUTH_TCP_POSE)
        self.status_topic, self.joints_topic = contract.TRACKER_STATUS, contract.JOINT_STATES
        sensor = qos_profile(contract.SENSOR_DATA)
        self.pubs = {topic: node.create_publisher(msg_type, topic, qos) for topic, msg_type, qos in (
            *((topic, PoseStamped, sensor) for topic in self.tracker_topics),
            (self.status_topic, TrackerStatus, sensor), (self.joints_topic, JointState, 100),
            *((topic, PoseStamped, 100) for topic in self.robot_topics))}
        self.sent = {topic: 0 for topic in self.pubs}
        self.robot_every = robot_every
        """The robot's topics are published every this many ticks."""
        self.pose = PoseStamped()
        self.pose.header.frame_id = contract.LOCALIZER
        self.pose.pose.orientation.w = 1.0
        self.status = TrackerStatus()
        self.joints = JointState(name=[f"lwr_joint_{i}" for i in range(1, 8)], position=[0.1] * 7,
                                 velocity=[0.0] * 7, effort=[0.0] * 7)

    def matched(self, subscribers: int = 1) -> bool:
        return all(p.get_subscription_count() >= subscribers for p in self.pubs.values())

    def tick(self, k: int) -> None:
        """Tick ``k`` (a message's index, in its pose x, frame number or first joint)."""
        self.pose.pose.position.x = float(k)
        self.status.frame_number = k
        self._publish(self.tracker_topics, self.pose)
        self._publish((self.status_topic,), self.status)
        if k % self.robot_every == 0:
            self.joints.position[0] = float(k)
            self._publish(self.robot_topics, self.pose)
            self._publish((self.joints_topic,), self.joints)

    def _publish(self, topics, msg) -> None:
        for topic in topics:
            self.pubs[topic].publish(msg)
            self.sent[topic] += 1


def _warm_up(load: _Load, bag: pathlib.Path, timeout: float = 60.0) -> None:
    """Publish until the recorder has recorded every topic (discovery on a loaded machine can
    take seconds); only the messages after it are counted, by their index."""
    deadline = time.monotonic() + timeout
    k = 0
    while time.monotonic() < deadline:
        load.tick(k)
        k += 1
        time.sleep(1.0 / TRACKER_HZ)
        if k % 100 == 0 and all(_recorded_counts(bag).get(topic) for topic in load.pubs):
            return


def _publish_measured(load: _Load, seconds: float) -> float:
    """``seconds`` of load at TRACKER_HZ ticks from FIRST_MEASURED; returns the wall time taken."""
    wall_start, period = time.monotonic(), 1.0 / TRACKER_HZ
    for i in range(int(seconds * TRACKER_HZ)):
        delay = wall_start + i * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        load.tick(FIRST_MEASURED + i)
    return time.monotonic() - wall_start


def _wait_recorded(load: _Load, bag: pathlib.Path, timeout: float = 5.0) -> None:
    """Until the bag holds every message sent (what is lost never comes: at most ``timeout``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        counts = _recorded_counts(bag)
        if all(counts.get(topic, 0) >= sent for topic, sent in load.sent.items()):
            return
        time.sleep(0.1)


def _recorder_under_load(folder: pathlib.Path, seconds: float) -> dict[str, float]:
    from graph_harness import NodeProcess, private_domain, ros_args
    from targeting_core.ros_client import GraphClient

    bag = folder / "load"
    with private_domain() as domain_id:
        recorder = NodeProcess("targeting_bag", "recorder", ros_args({"output": str(bag)}), dict(os.environ),
                               folder / "recorder.log")
        try:
            with GraphClient("bench_recorder_load", domain_id=domain_id) as client:
                load = _Load(client.node)
                client.wait_until(load.matched, timeout=60.0, what="the recorder subscribing")
                _warm_up(load, bag)
                warm = dict(load.sent)
                cpu_start = _cpu_seconds(recorder.process.pid)
                wall = _publish_measured(load, seconds)
                _wait_recorded(load, bag)
                cpu = _cpu_seconds(recorder.process.pid) - cpu_start
        finally:
            recorder.stop(timeout=30.0)
    published = {topic: load.sent[topic] - warm[topic] for topic in load.sent}
    return _load_figures(bag, published, wall, cpu)


RESPAWN_HZ = 100.0
"""Rate of every topic while the recorder is killed and respawned."""


def _indices(bag: pathlib.Path, topics) -> dict[str, list[int]]:
    """The message indices (see :meth:`_Load.tick`) per topic of a bag, cut short or not."""
    from targeting_bag import bagfile
    from targeting_core import contract

    found = {topic: [] for topic in topics}
    with bagfile.open_bag(bag) as opened:
        for record in opened.messages(list(topics)):
            msg = record.msg
            found[record.topic].append(int(msg.frame_number if record.topic == contract.TRACKER_STATUS else
                                           msg.position[0] if record.topic == contract.JOINT_STATES
                                           else msg.pose.position.x))
    return found


def _longest_hole(before: list[int], after: list[int], first: int, last: int) -> int:
    """Most consecutive indices in ``first..last`` that neither bag holds."""
    held, longest, run = set(before) | set(after), 0, 0
    for i in range(first, last + 1):
        run = 0 if i in held else run + 1
        longest = max(longest, run)
    return longest


def _kill_and_respawn(folder: pathlib.Path, seconds: float) -> dict[str, float]:
    """``scripts/bringup --record --respawn``'s recorder SIGKILLed in the middle of a RESPAWN_HZ
    stream of every load topic, supervised as bringup does: the longest run of messages in
    neither bag (max over topics, in seconds), duplicates, and whether the cut bag reads."""
    from graph_harness import private_domain, wait_for_line
    from targeting_bag import bagfile
    from targeting_bringup.graph import STANDBY_READY, Graph
    from targeting_core.ros_client import GraphClient

    with private_domain() as domain_id, Graph(nodes=("recorder",), run_dir=folder / "respawn_run",
                                              record_dir=folder / "respawn", respawn=1, log=lambda _m: None) as graph:
        wait_for_line(graph.run_dir / "logs" / "recorder_1.log", STANDBY_READY, 60.0)
        with GraphClient("bench_recorder_respawn", domain_id=domain_id) as client:
            load = _Load(client.node, robot_every=1)
            client.wait_until(lambda: load.matched(2), timeout=60.0, what="the recorder and its standby subscribing")
            _warm_up(load, graph.bag_path)
            start, period, killed_at = time.monotonic(), 1.0 / RESPAWN_HZ, None
            for i in range(int(2 * seconds * RESPAWN_HZ)):
                delay = start + i * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                load.tick(FIRST_MEASURED + i)
                if killed_at is None and i * period >= seconds:
                    os.killpg(graph.processes["recorder"].pid, signal.SIGKILL)
                    killed_at = i
                if i % int(0.2 * RESPAWN_HZ) == 0:  # bringup's watch period
                    graph.supervise()
            restarted = graph.restarts.get("recorder", 0)
    cut, new = (_indices(graph.bag_path, load.pubs), _indices(pathlib.Path(f"{graph.bag_path}_1"), load.pubs))
    last = FIRST_MEASURED + i
    holes = {t: _longest_hole([k for k in cut[t] if k >= FIRST_MEASURED], new[t], FIRST_MEASURED, last)
             for t in load.pubs}
    with bagfile.open_bag(graph.bag_path) as opened:
        readable = opened.cut_short and sum(1 for _ in opened.messages()) > 0
    return {"gap_s": max(holes.values()) / RESPAWN_HZ, "restarts": restarted, "readable": readable,
            "topics": len(holes),
            "duplicates": sum(len(set(cut[t]) & set(new[t])) for t in load.pubs),
            "cut_messages": sum(len(v) for v in cut.values()), "new_messages": sum(len(v) for v in new.values())}


def _load_figures(bag: pathlib.Path, published: dict[str, int], wall: float, cpu: float) -> dict[str, float]:
    """Published against recorded (messages from FIRST_MEASURED on), rate, CPU and bag growth."""
    from targeting_bag import bagfile
    from targeting_core import contract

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
    return {"published": total_pub, "recorded": sum(recorded.values()), "rate": total_pub / wall,
            "cpu_percent": 100.0 * cpu / wall, "mib_per_min": size / wall * 60.0 / 2**20, "wall": wall}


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
        respawn = _kill_and_respawn(folder, 1.0 if quick else 3.0)
        rows.append(Row("recorder", "longest loss on a topic, recorder SIGKILLed and respawned", respawn["gap_s"], "s",
                        "<= 0.5", respawn["gap_s"] <= 0.5 and respawn["restarts"] == 1,
                        f"{RESPAWN_HZ:.0f} Hz on {respawn['topics']:.0f} topics, bringup --record --respawn; "
                        f"{respawn['duplicates']:.0f} messages in both bags"))
        rows.append(Row("recorder", "the cut bag reads (targeting_bag.bagfile)", float(respawn["readable"]), "bool",
                        "1", bool(respawn["readable"]),
                        f"{respawn['cut_messages']:.0f} messages in it, {respawn['new_messages']:.0f} in the new bag"))
        elapsed, mib, count = _analysis_time(folder)
        rows.append(Row("recorder", "analyse a 3-goal run with 400 Hz tracker data", elapsed, "s",
                        "< 5", elapsed < 5.0, f"{mib:.2f} MiB bag, {count} messages"))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return rows


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
