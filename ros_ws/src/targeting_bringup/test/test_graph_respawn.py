"""The launcher's respawn (targeting_bringup.graph.Graph.supervise, as ``scripts/bringup --record
--respawn`` runs it): a recorder SIGKILLed in the middle of a 100 Hz stream is replaced by its warm
standby, which records on in a new bag from where the dead one's last flush ended; the cut bag
still reads."""

import os
import signal
import time

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from graph_harness import wait_for_line
from targeting_bag import bagfile
from targeting_bringup.graph import STANDBY_READY, Graph
from targeting_core import contract

pytestmark = pytest.mark.graph

HZ = 100.0
FIRST = 1000
"""Index of the first message of the measured stream (the warm-up's are below it)."""
LOSS_BOUND_S = 1.0
"""Issue 24 asks for <= 0.5 s (measured by make bench); a cold respawn lost 1.9 s."""


class _Stream:
    """A tracker pose and the joint states, each message carrying its index."""

    def __init__(self, node) -> None:
        self.pose_pub = node.create_publisher(PoseStamped, contract.TRACKER_TOOL_POSE, qos_profile_sensor_data)
        self.joints_pub = node.create_publisher(JointState, contract.JOINT_STATES, 100)

    def subscribers(self) -> int:
        return min(self.pose_pub.get_subscription_count(), self.joints_pub.get_subscription_count())

    def publish(self, index: int) -> None:
        pose = PoseStamped()
        pose.header.frame_id = contract.LOCALIZER
        pose.pose.position.x = float(index)
        pose.pose.orientation.w = 1.0
        self.pose_pub.publish(pose)
        self.joints_pub.publish(JointState(name=["lwr_joint_1"], position=[float(index)]))


def _indices(bag) -> dict[str, set[int]]:
    found = {contract.TRACKER_TOOL_POSE: set(), contract.JOINT_STATES: set()}
    with bagfile.open_bag(bag) as opened:
        for record in opened.messages(list(found)):
            value = record.msg.position[0] if record.topic == contract.JOINT_STATES else record.msg.pose.position.x
            found[record.topic].add(int(value))
    return found


def _longest_hole(held: set[int], first: int, last: int) -> int:
    longest = run = 0
    for i in range(first, last + 1):
        run = 0 if i in held else run + 1
        longest = max(longest, run)
    return longest


def _recorded(bag) -> int:
    meta = bagfile._read_metadata(bag)
    return int(meta["message_count"]) if meta else 0


def test_a_sigkilled_recorder_is_replaced_with_under_a_second_lost_and_its_bag_reads(ros, tmp_path):
    stream = _Stream(ros.node("respawn_test_stream"))
    with Graph(nodes=("recorder",), run_dir=tmp_path / "run", record_dir=tmp_path / "bags", respawn=1,
               log=lambda _m: None) as graph:
        wait_for_line(graph.run_dir / "logs" / "recorder_1.log", STANDBY_READY, 60.0)
        ros.wait_until(lambda: stream.subscribers() >= 2, timeout=30.0, what="the recorder and its standby subscribing")
        warm = iter(range(FIRST))

        def recording():
            stream.publish(next(warm))
            return _recorded(graph.bag_path) > 0
        ros.wait_until(recording, timeout=9.0, period=0.01, what="the recorder recording")
        start = time.monotonic()
        for i in range(int(2.5 * HZ)):  # killed at 1 s, then 1.5 s more
            time.sleep(max(0.0, start + i / HZ - time.monotonic()))
            stream.publish(FIRST + i)
            if i == int(HZ):
                os.killpg(graph.processes["recorder"].pid, signal.SIGKILL)
            if i % 20 == 0:  # bringup's watch period, 0.2 s
                graph.supervise()
        assert graph.restarts == {"recorder": 1}
    new_bag = graph.record_dir / f"{graph.bag_path.name}_1"
    cut = _indices(graph.bag_path)
    new = _indices(new_bag) if new_bag.exists() else {topic: set() for topic in cut}  # a cold start may not be up
    for topic in cut:
        assert any(k >= FIRST + HZ // 2 for k in cut[topic]), f"{topic}: the cut bag lost its last flushes"
        hole_s = _longest_hole(cut[topic] | new[topic], FIRST, FIRST + int(2.5 * HZ) - 1) / HZ
        assert hole_s <= LOSS_BOUND_S, f"{topic}: {hole_s:.2f} s lost across the respawn"
        # The new bag starts where the cut one ends: at most a few boundary messages in both.
        assert len(cut[topic] & new[topic]) <= 10, f"{topic}: {len(cut[topic] & new[topic])} messages in both bags"
    with bagfile.open_bag(graph.bag_path) as opened:
        assert opened.cut_short and "did not close" in opened.cut_short_reason
        assert sum(1 for _ in opened.messages()) == sum(len(v) for v in cut.values()) > 0
    took_over = (graph.run_dir / "logs" / "recorder_1.log").read_text()
    assert "standby taking over: " in took_over and f"after the last one {graph.bag_path} flushed" in took_over
