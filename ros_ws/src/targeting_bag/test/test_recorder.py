"""The /recorder node in its own process: what it writes, and how it ends (SIGINT, SIGTERM,
SIGKILL). Messages are published by the test with the real interface types."""

import pathlib
import signal
import time

import pytest
from action_msgs.msg import GoalStatus, GoalStatusArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader

from targeting_bag import bagfile
from targeting_core import contract
from targeting_interfaces.msg import HandEyeCalibration, TargetingIteration, TargetingResult

pytestmark = pytest.mark.graph

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATUS = contract.action_status_topic(contract.ITERATIVE_TARGETING)


def _iteration(j: int) -> TargetingIteration:
    msg = TargetingIteration(goal_id="ab" * 16, iteration=j, translation_error_mm=10.0 / (j + 1),
                             rotation_error_deg=1.0 / (j + 1), injected_calibration_error_deg=30.0,
                             gain=1.0, clamped=(j == 0))
    msg.header.frame_id = "localizer"
    msg.target.header.frame_id = "localizer"
    msg.target.pose.position.x = 0.1
    msg.target.pose.orientation.w = 1.0
    msg.measured_tool_pose.pose.position.x = 0.1 + 0.01 / (j + 1)
    msg.measured_tool_pose.pose.orientation.w = 1.0
    return msg


class Publishers:
    """The test's publishers, one per topic, with the graph's QoS."""

    def __init__(self, ros):
        self.node = ros.node("recorder_test_publisher")
        self.hand_eye = self.node.create_publisher(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, LATCHED)
        calibration = HandEyeCalibration(method="shah", sample_count=12)
        calibration.tcp_t_tool.orientation.w = 1.0
        calibration.drf_t_base.orientation.w = 1.0
        self.hand_eye.publish(calibration)  # before the recorder exists: latched
        self.tool = self.node.create_publisher(PoseStamped, contract.TRACKER_TOOL_POSE, qos_profile_sensor_data)
        self.iteration = self.node.create_publisher(TargetingIteration, contract.TARGETING_ITERATION, 10)
        self.result = self.node.create_publisher(TargetingResult, contract.TARGETING_RESULT, 10)
        self.status = self.node.create_publisher(GoalStatusArray, STATUS, LATCHED)

    def wait_matched(self, ros, bag):
        """Wait until the recorder subscribed to every topic and receives the best-effort one
        (discovery is not symmetric: the first best-effort samples can be lost). The warm-up
        poses carry frame_id 'warmup'."""
        pubs = [self.hand_eye, self.tool, self.iteration, self.result, self.status]
        ros.wait_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout=30.0,
                       what="the recorder subscribing to every test topic")
        warmup = PoseStamped()
        warmup.header.frame_id = "warmup"
        warmup.pose.orientation.w = 1.0

        def received():
            self.tool.publish(warmup)
            return _metadata_count(bag, contract.TRACKER_TOOL_POSE) > 0
        ros.wait_until(received, timeout=15.0, period=0.05, what="the recorder receiving poses")

    def publish_batch(self, n_poses: int, n_iterations: int) -> None:
        for i in range(n_poses):
            pose = PoseStamped()
            pose.header.frame_id = "localizer"
            pose.pose.position.x = float(i)
            pose.pose.orientation.w = 1.0
            self.tool.publish(pose)
            time.sleep(0.0025)  # 400 Hz, the tracker's rate
        for j in range(n_iterations):
            self.iteration.publish(_iteration(j))
        status = GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_EXECUTING)])
        self.status.publish(status)


def _start(launch, bag: pathlib.Path, **params):
    return launch("targeting_bag", "recorder", params={
        "output": str(bag), "flush_period": 0.1, "seed": "1234", "run_config": "scene: default",
        **params})


def _metadata_count(bag: pathlib.Path, topic: str | None = None) -> int:
    """Messages the recorder has flushed so far (on ``topic``, or in all)."""
    meta = bagfile._read_metadata(bag)
    if not meta:
        return -1
    if topic is None:
        return int(meta["message_count"])
    return sum(int(t["message_count"]) for t in meta["topics_with_message_count"]
               if t["topic_metadata"]["name"] == topic)


def _warmups(bag: pathlib.Path) -> int:
    with bagfile.open_bag(bag) as opened:
        return sum(1 for m in opened.messages([contract.TRACKER_TOOL_POSE])
                   if m.msg.header.frame_id == "warmup")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_records_every_topic_and_closes_cleanly(ros, launch, tmp_path, sig):
    pubs = Publishers(ros)
    bag = tmp_path / "run"
    recorder = _start(launch, bag)
    pubs.wait_matched(ros, bag)
    pubs.publish_batch(n_poses=40, n_iterations=4)
    converged = contract.Status.CONVERGED
    result = TargetingResult(goal_id="ab" * 16, status=int(converged), status_name=converged.name, iterations=3,
                             translation_error_mm=0.2, rotation_error_deg=0.01)
    pubs.result.publish(result)
    expected = {contract.TRACKER_TOOL_POSE: 40, contract.TARGETING_ITERATION: 4, contract.TARGETING_RESULT: 1,
                contract.CALIBRATION_HAND_EYE: 1, STATUS: 1}
    ros.wait_until(lambda: _metadata_count(bag) >= sum(expected.values()) + _warmups(bag),
                   timeout=15.0, what="the recorder flushing every message")
    expected[contract.TRACKER_TOOL_POSE] += _warmups(bag)
    recorder.signal(sig)
    recorder.process.wait(15.0)
    assert recorder.returncode == 0, recorder.log()
    assert "closed" in recorder.log()

    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert reader.storage.metadata.custom["seed"] == "1234"
        assert reader.storage.metadata.custom["run_config"] == "scene: default"
        assert reader.storage.metadata.custom["git_describe"]
        assert reader.storage.metadata.custom[bagfile.STATE_KEY] == "closed"
        assert sum(1 for _ in reader.messages()) == sum(expected.values())
    for topic, n in expected.items():
        assert counts[topic] == n, topic
    # No publisher of the joint states: their topic is empty, but still there.
    assert len(counts) == len(contract.TOPICS) and counts[contract.JOINT_STATES] == 0
    assert types[contract.TARGETING_ITERATION] == "targeting_interfaces/msg/TargetingIteration"
    assert types[STATUS] == "action_msgs/msg/GoalStatusArray"
    assert qos[contract.TRACKER_TOOL_POSE].reliability == QosReliability.BEST_EFFORT
    assert qos[contract.CALIBRATION_HAND_EYE].durability == QosDurability.TRANSIENT_LOCAL
    assert qos[contract.TARGETING_RESULT].reliability == QosReliability.RELIABLE

    with bagfile.open_bag(bag) as opened:
        assert not opened.cut_short
        iterations = [m.msg for m in opened.messages([contract.TARGETING_ITERATION])]
        poses = [m.msg.pose.position.x for m in opened.messages([contract.TRACKER_TOOL_POSE])
                 if m.msg.header.frame_id == "localizer"]
    assert [m.iteration for m in iterations] == [0, 1, 2, 3]
    assert iterations[1].translation_error_mm == pytest.approx(5.0)
    assert iterations[0].clamped and not iterations[1].clamped
    assert iterations[2].target.pose.position.x == pytest.approx(0.1)
    assert poses == [float(i) for i in range(40)]


def test_sigkill_leaves_a_bag_readable_up_to_its_last_flush(ros, launch, tmp_path):
    pubs = Publishers(ros)
    bag = tmp_path / "killed"
    recorder = _start(launch, bag, flush_period=0.1)
    pubs.wait_matched(ros, bag)
    pubs.publish_batch(n_poses=30, n_iterations=3)
    ros.wait_until(lambda: _metadata_count(bag) >= 30 + 3 + 1 + 1 + _warmups(bag), timeout=15.0,
                   what="the flush of every message")
    warmups = _warmups(bag)
    flushed = 30 + 3 + 1 + 1 + warmups
    recorder.signal(signal.SIGKILL)
    recorder.process.wait(10.0)
    assert recorder.returncode == -signal.SIGKILL

    with Reader(bag) as reader:  # rosbags itself, no salvage
        assert reader.storage.metadata.custom[bagfile.STATE_KEY] == "recording"
        read = [(c.topic, ts) for c, ts, _ in reader.messages()]
    assert len(read) == flushed
    assert bagfile.last_flushed_ns(bag) == max(ts for _, ts in read)  # where a standby takes over
    assert sum(1 for topic, _ in read if topic == contract.TRACKER_TOOL_POSE) == 30 + warmups
    with bagfile.open_bag(bag) as opened:
        assert "did not close" in opened.cut_short_reason
        assert len(list(opened.messages())) == flushed


def test_refuses_an_existing_bag_and_unknown_topics(launch, tmp_path):
    existing = tmp_path / "exists"
    existing.mkdir()
    recorder = _start(launch, existing)
    recorder.process.wait(30.0)
    assert recorder.returncode == 2
    assert "exists already" in recorder.log()
    recorder = _start(launch, tmp_path / "other", topics=["/no/such/topic"])
    recorder.process.wait(30.0)
    assert recorder.returncode == 2
    assert "no known type" in recorder.log()
