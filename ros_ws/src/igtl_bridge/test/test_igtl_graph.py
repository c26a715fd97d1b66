"""tracker_sim's OpenIGTLink server and /igtl_tracker across processes: a pyigtl client
written here receives PLUS-named TRANSFORMs in mm matching tracker_sim's topics; /igtl_tracker
over the same server republishes them; tracker_sim killed: the status names the lost
connection, and the poses come back when the server returns."""

import socket
import time

import numpy as np
import pyigtl
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data

from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.msg import DrfStatus, TrackerStatus
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph

REMAPS = {f"/tracker/{name}": f"/igtl/tracker/{name}"
          for name in ("tool/pose", "base_drf/pose", "patient_drf/pose", "pointer/pose", "status")}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def micros(msg) -> int:
    """The stamp to the microsecond (OpenIGTLink's float timestamp of epoch seconds holds no more)."""
    return (ns(msg) + 500) // 1000


def start_truth(ros):
    """/lwr/ground_truth/tcp_pose at 100 Hz at the scene's ready pose, as lwr_sim publishes it."""
    node = ros.node("igtl_graph_truth")
    pub = node.create_publisher(PoseStamped, "/lwr/ground_truth/tcp_pose", 10)
    ready = load_scene().ready_base_T_tcp
    node.create_timer(0.01, lambda: pub.publish(matrix_to_pose_stamped(ready, "lwr_base",
                                                                         node.get_clock().now().to_msg())))
    return node


def test_plus_like_stream_in_and_out(ros, launch):
    port = free_port()
    node = start_truth(ros)
    sim_tool = ros.collect(node, PoseStamped, "/tracker/tool/pose", qos_profile_sensor_data)
    bridged_tool = ros.collect(node, PoseStamped, "/igtl/tracker/tool/pose", qos_profile_sensor_data)
    bridged_status = ros.collect(node, TrackerStatus, "/igtl/tracker/status", 100)
    sim_params = {"frame_rate_hz": 100.0, "seed": 3, "ground_truth_timeout_s": 0.5, "igtl_port": port}
    sim = launch("tracker_sim", "tracker_sim", params=sim_params)
    ros.wait_until(lambda: len(sim_tool) > 10, timeout=30.0, what="tracker_sim's tool poses")

    # A plain pyigtl client: ToolToTracker in mm, stamped as the topic's pose of that frame.
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    try:
        messages = []
        deadline = time.monotonic() + 10.0
        while len(messages) < 5 and time.monotonic() < deadline:
            message = client.wait_for_message("ToolToTracker", timeout=1.0)
            if message is not None:
                messages.append(message)
        assert len(messages) == 5, "no ToolToTracker from tracker_sim"
        assert client.wait_for_message("BaseToTracker", timeout=2.0) is not None
    finally:
        client.stop()
    by_stamp = {ns(msg): pose_stamped_to_matrix(msg) for msg in list(sim_tool)}
    matched = 0
    for message in messages:
        assert message.metadata.get("TransformStatus") == "OK"
        stamp_ns = min(by_stamp, key=lambda s: abs(s - message.timestamp * 1e9))
        assert abs(stamp_ns - message.timestamp * 1e9) < 1e3  # the same frame, within 1 µs
        expected_mm = by_stamp[stamp_ns] * np.array([1, 1, 1, 1000.0])  # translation column in mm
        # float32 on the wire: 2^-24 relative, 1e-4 mm at 1.5 m
        np.testing.assert_allclose(message.matrix[:3, 3], expected_mm[:3, 3], atol=2e-4)
        np.testing.assert_allclose(message.matrix[:3, :3], expected_mm[:3, :3], atol=1e-6)
        matched += 1
    assert matched == 5

    # /igtl_tracker over the same server (it connects once the client above has gone).
    launch("igtl_bridge", "igtl_tracker", params={"port": port}, remaps=REMAPS)
    ros.wait_until(lambda: len(bridged_tool) > 20, timeout=30.0, what="igtl_tracker's tool poses")
    bridged_now = list(bridged_tool)[-20:]
    time.sleep(0.1)  # tracker_sim's topic copies of those frames have arrived too
    sim_by_stamp = {micros(msg): pose_stamped_to_matrix(msg) for msg in list(sim_tool)}
    pairs = [(sim_by_stamp[micros(msg)], pose_stamped_to_matrix(msg, "localizer"))
             for msg in bridged_now if micros(msg) in sim_by_stamp]
    # this test's best-effort receiver may miss a few messages of either stream
    assert len(pairs) >= 10, "the bridged poses carry no stamp of tracker_sim's frames"
    for sim_pose, bridged in pairs:
        np.testing.assert_allclose(bridged[:3, 3], sim_pose[:3, 3], atol=2e-7)  # metres again, not mm
        np.testing.assert_allclose(bridged[:3, :3], sim_pose[:3, :3], atol=1e-6)
    status = bridged_status[-1]
    assert status.tool.status == DrfStatus.OK and status.tool.visible and status.base_drf.visible
    assert status.pointer.status == DrfStatus.NOT_VISIBLE  # the hand keeps it away: never sent
    assert 50.0 < status.frame_rate_hz < 150.0 and np.any(status.tool.pose_covariance)

    sim.stop()
    lost = ros.wait_until(lambda: [s for s in list(bridged_status)[-5:] if "lost" in s.tool.message],
                          timeout=10.0, what="a status naming the lost connection")
    assert f"OpenIGTLink connection to 127.0.0.1:{port} lost" in lost[-1].tool.message
    assert lost[-1].tool.status == DrfStatus.NOT_VISIBLE and not lost[-1].tool.visible
    count = len(bridged_tool)
    launch("tracker_sim", "tracker_sim", params=sim_params)
    ros.wait_until(lambda: len(bridged_tool) > count + 20, timeout=30.0, what="poses after the server returned")
    ros.wait_until(lambda: bridged_status[-1].tool.status == DrfStatus.OK, timeout=5.0, what="tool OK again")
