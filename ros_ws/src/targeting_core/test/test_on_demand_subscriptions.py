"""OnDemandSubscriptions over the real middleware: a stream opened and closed many times while
messages flow at a high rate leaves the executor spinning (rclpy 7.1.6's executor dies when a
subscription's QoS event handler is destroyed while it builds its wait set) and delivers
messages only while it is held."""

import threading
import time

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import qos_profile_sensor_data

from targeting_core.ros_node import OnDemandSubscriptions

pytestmark = pytest.mark.graph

TOPIC = "/probe/stream"


def _wait_until(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_streams_open_and_close_under_traffic_and_the_executor_keeps_spinning(ros):
    publisher = ros.node("on_demand_pub").create_publisher(PoseStamped, TOPIC, qos_profile_sensor_data)
    received, opened = [], []
    streams = OnDemandSubscriptions(ros.node("on_demand_sub"), [(PoseStamped, TOPIC, received.append,
                                                                 qos_profile_sensor_data)],
                                    on_open=lambda: opened.append(len(received)))
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            publisher.publish(PoseStamped())
            time.sleep(0.0005)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        for _ in range(40):
            with streams, streams:  # nested holds: one subscription
                assert streams.open
                before = len(received)
                assert _wait_until(lambda before=before: len(received) > before + 5, 5.0), "no messages while open"
            assert not streams.open
        assert len(opened) == 40  # on_open once per first hold
        time.sleep(0.3)  # in flight when the last one closed
        settled = len(received)
        time.sleep(0.3)
        assert len(received) == settled, "messages arrived with no subscription held"
        assert ros.executor is not None and ros.client._thread.is_alive()
        with streams:  # and it still opens
            assert _wait_until(lambda: len(received) > settled + 5, 5.0)
    finally:
        stop.set()
        thread.join(timeout=2.0)
