"""igtl_bridge.link over real sockets on 127.0.0.1: a pyigtl server's TRANSFORMs reach
IgtlClient in mm; a killed server is reported lost and the client reconnects when it returns."""

import queue
import socket
import time

import numpy as np
import pytest

from igtl_bridge.link import IgtlClient, TransformServer
from igtl_bridge.stream import Backoff, pose_from_matrix_mm
from targeting_core import se3


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Recorder:
    def __init__(self):
        self.messages, self.links = queue.Queue(), queue.Queue()

    def on_message(self, message, arrival_s):
        self.messages.put(message)

    def on_link(self, connected, text):
        self.links.put((connected, text))

    def link(self, timeout=5.0):
        return self.links.get(timeout=timeout)


def wait_connected(server: TransformServer, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not server._server.is_connected():
        assert time.monotonic() < deadline, "the client never connected"
        time.sleep(0.01)


@pytest.fixture
def port():
    return free_port()


def test_transforms_arrive_in_mm_and_a_lost_server_is_reconnected(port):
    recorder = Recorder()
    client = IgtlClient("127.0.0.1", port, recorder.on_message, recorder.on_link, Backoff(0.05, 0.2))
    client.start()
    try:
        connected, text = recorder.link()
        assert not connected and text.startswith("cannot connect")  # no server yet
        server = TransformServer(port)
        while not recorder.link()[0]:
            pass
        wait_connected(server)
        loc_T_tool = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, 0.2], 0.8), [0.12, -0.34, 1.56])
        assert server.send([("ToolToTracker", loc_T_tool)], 1700000000.25)
        message = recorder.messages.get(timeout=5.0)
        assert (message.message_type, message.device_name) == ("TRANSFORM", "ToolToTracker")
        assert message.metadata == {"TransformStatus": "OK"}
        assert message.timestamp == pytest.approx(1700000000.25, abs=1e-6)
        np.testing.assert_allclose(message.matrix[:3, 3], [120.0, -340.0, 1560.0], atol=1e-3)  # mm
        np.testing.assert_allclose(pose_from_matrix_mm(message.matrix, "ToolToTracker"), loc_T_tool, atol=1e-6)

        server.close()
        connected, text = recorder.link()
        assert not connected and text == "lost: connection closed by the server"
        assert not client.connected
        server = TransformServer(port)  # the server returns on the same port
        deadline = time.monotonic() + 5.0
        while not recorder.link(timeout=5.0)[0]:
            assert time.monotonic() < deadline
        wait_connected(server)
        assert server.send([("ToolToTracker", loc_T_tool)], 1700000001.0)
        assert recorder.messages.get(timeout=5.0).timestamp == pytest.approx(1700000001.0, abs=1e-6)
        server.close()
    finally:
        client.stop()
    assert not client._thread.is_alive()


def test_nothing_is_queued_without_a_client(port):
    server = TransformServer(port)
    try:
        assert not server.send([("ToolToTracker", np.eye(4))], 1.0)
    finally:
        server.close()
