"""The nodes' stream helpers over the real middleware. OnDemandSubscriptions: a stream opened
and closed many times while messages flow at a high rate leaves the executor spinning (rclpy
7.1.6's executor dies when a subscription's QoS event handler is destroyed while it builds its
wait set) and delivers messages only while it is held. PolledSubscriptions: every message of a
burst arrives, in order, on streams added at start and later; none after close. "None after
close" is shown with markers published after closing, which a still-open control subscription
receives and the closed one never does."""

import threading
import time

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Header, UInt32

from targeting_core.ros_node import OnDemandSubscriptions, PolledSubscriptions

pytestmark = pytest.mark.graph

TOPIC = "/probe/stream"
AFTER_CLOSE = "after_close"
"""frame_id of the stream's messages published once every hold has been released."""


def _markers(messages) -> int:
    return sum(m.header.frame_id == AFTER_CLOSE for m in messages)


def _publish_until(stop: threading.Event, publisher, marked: threading.Event) -> None:
    """Publish PoseStamped as fast as a 0.5 ms pause allows; marked ones once ``marked`` is set."""
    plain, marker = PoseStamped(), PoseStamped(header=Header(frame_id=AFTER_CLOSE))
    while not stop.is_set():
        publisher.publish(marker if marked.is_set() else plain)
        time.sleep(0.0005)


def test_streams_open_and_close_under_traffic_and_the_executor_keeps_spinning(ros):
    publisher = ros.node("on_demand_pub").create_publisher(PoseStamped, TOPIC, qos_profile_sensor_data)
    received, opened = [], []
    streams = OnDemandSubscriptions(ros.node("on_demand_sub"), [(PoseStamped, TOPIC, received.append,
                                                                 qos_profile_sensor_data)],
                                    on_open=lambda: opened.append(len(received)))
    stop, marked = threading.Event(), threading.Event()
    thread = threading.Thread(target=_publish_until, args=(stop, publisher, marked), daemon=True)
    thread.start()
    try:
        for _ in range(40):
            with streams, streams:  # nested holds: one subscription
                assert streams.open
                before = len(received)
                ros.wait_until(lambda before=before: len(received) > before + 5, 5.0, what="messages while open")
            assert not streams.open
        assert len(opened) == 40  # on_open once per first hold
        control = ros.collect(ros.node("on_demand_control"), PoseStamped, TOPIC, qos_profile_sensor_data)
        ros.wait_until(lambda: control, 10.0, what="the control subscription matching")
        marked.set()
        ros.wait_until(lambda: _markers(control) >= 50, 10.0, what="markers on the control subscription")
        assert _markers(received) == 0, "messages arrived with no subscription held"
        assert ros.executor is not None and ros.client._thread.is_alive()
        with streams:  # and it still opens
            ros.wait_until(lambda: _markers(received) > 5, 5.0, what="markers once reopened")
    finally:
        stop.set()
        thread.join(timeout=2.0)


def test_polled_streams_deliver_every_message_in_order_and_stop_at_close(ros):
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node = ros.node("polled_pub")
    first = node.create_publisher(UInt32, "/probe/first", qos)
    second = node.create_publisher(UInt32, "/probe/second", qos)
    got_first, got_second, got_control = [], [], []
    polled = PolledSubscriptions(node, "polled_probe_inputs",
                                 [(UInt32, "/probe/first", lambda m: got_first.append(m.data), qos)])
    polled.add(UInt32, "/probe/second", lambda m: got_second.append(m.data), qos)
    control = PolledSubscriptions(node, "polled_probe_control",
                                  [(UInt32, "/probe/first", lambda m: got_control.append(m.data), qos)])
    try:
        try:
            ros.wait_until(lambda: first.get_subscription_count() == 2 and second.get_subscription_count(), 10.0,
                           what="the polled subscriptions matching")
            for i in range(500):  # a burst far faster than the 4 ms poll
                first.publish(UInt32(data=i))
                second.publish(UInt32(data=1000 + i))
            ros.wait_until(lambda: len(got_first) == 500 and len(got_second) == 500, 10.0,
                           what="every message of the burst")
            assert got_first == list(range(500)) and got_second == list(range(1000, 1500))
        finally:
            polled.close()
        for marker in range(9000, 9005):  # one at a time: each taken in a later poll of the control
            first.publish(UInt32(data=marker))
            ros.wait_until(lambda marker=marker: marker in got_control, 10.0, what=f"marker {marker} on the control")
        assert got_first == list(range(500)), "a closed polled stream took messages"
    finally:
        control.close()


def test_graph_client_latest_and_collect_are_polled_and_answer(ros):
    """The client's first latest() creates its polled helper while holding its own lock (it
    deadlocked once); collect() sees a whole burst."""
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    publisher = ros.node("latest_pub").create_publisher(UInt32, "/probe/latest", qos)
    stop = threading.Event()

    def publish():
        i = 0
        while not stop.is_set():
            publisher.publish(UInt32(data=i))
            i += 1
            time.sleep(0.002)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        assert isinstance(ros.client.latest(UInt32, "/probe/latest", timeout=10.0, qos=qos).data, int)
        received = ros.client.collect(UInt32, "/probe/latest", qos=qos)
        ros.wait_until(lambda: len(received) > 50, 10.0, what="a burst through collect()")
        numbers = [m.data for m in received[:50]]
        assert numbers == list(range(numbers[0], numbers[0] + 50)), "a polled collect() lost messages"
    finally:
        stop.set()
        thread.join(timeout=2.0)
