"""tracker_sim.igtl_out: a frame as PLUS-like TRANSFORMs (names, mm, stamp, valid only), and
a pyigtl client written here (not the project's) receiving them from the server."""

import socket
import time

import numpy as np
import pyigtl
import pytest

from targeting_core import se3
from tracker_sim.igtl_out import PlusLikeServer, frame_messages


def poses():
    return {"tool": se3.make_pose(se3.axis_angle_rotation(np.array([1.0, 0.5, 0.0]), 0.4), [0.1, 0.2, 1.5]),
            "base_drf": se3.make_pose(None, [-0.3, 0.05, 1.8]), "patient_drf": None, "pointer": None}


def test_frame_messages_named_as_plus_in_mm_valid_only():
    messages = frame_messages(poses(), 1700000000.125)
    assert [m.device_name for m in messages] == ["ToolToTracker", "BaseToTracker"]  # unseen bodies not sent
    tool = messages[0]
    assert tool.message_type == "TRANSFORM" and tool.header_version == 2
    assert tool.metadata == {"TransformStatus": "OK"} and tool.timestamp == 1700000000.125
    np.testing.assert_allclose(tool.matrix[:3, 3], [100.0, 200.0, 1500.0], rtol=1e-7)
    np.testing.assert_allclose(tool.matrix[:3, :3], poses()["tool"][:3, :3], atol=1e-7)


def test_a_pyigtl_client_receives_the_frame():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = PlusLikeServer(port)
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
    try:
        deadline = time.monotonic() + 5.0
        while not server.send_frame(poses(), 1700000000.125):
            assert time.monotonic() < deadline, "the pyigtl client never connected"
            time.sleep(0.01)
        message = client.wait_for_message("ToolToTracker", timeout=5.0)
        assert message is not None and message.metadata == {"TransformStatus": "OK"}
        assert message.timestamp == pytest.approx(1700000000.125, abs=1e-6)
        np.testing.assert_allclose(message.matrix[:3, 3], [100.0, 200.0, 1500.0], atol=1e-3)
        assert client.wait_for_message("BaseToTracker", timeout=5.0) is not None
    finally:
        client.stop()
        server.close()
