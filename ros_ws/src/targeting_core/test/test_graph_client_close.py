"""GraphClient.close under traffic: the callbacks in flight finish before anything is destroyed,
so no task prints "exception never retrieved ... cannot use Destroyable" and no spinning thread
dies (rclpy 7.1.6's executor shutdown does not wait for them; before the fix 12 of 30 closes
printed it)."""

import gc
import threading

import pytest
from geometry_msgs.msg import PoseStamped

from targeting_core import contract
from targeting_core.ros_client import GraphClient
from targeting_interfaces.action import IterativeTargeting

pytestmark = pytest.mark.graph

CLOSES = 12


def test_closing_under_traffic_leaves_no_unretrieved_exception(ros_domain, capfd):
    stop = threading.Event()
    with GraphClient("publisher", domain_id=ros_domain) as publisher:
        def stream():
            msg = PoseStamped()
            while not stop.is_set():
                publisher.publish(PoseStamped, contract.TRACKER_TOOL_POSE, msg)
                stop.wait(0.005)

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        try:
            for index in range(CLOSES):
                with GraphClient(f"closing_{index}", domain_id=ros_domain, polled=False) as client:
                    client.latest(PoseStamped, contract.TRACKER_TOOL_POSE, timeout=10.0)
                    client.action(IterativeTargeting, contract.ITERATIVE_TARGETING)
                    assert client._thread.is_alive()
                gc.collect()
        finally:
            stop.set()
            thread.join()
    err = capfd.readouterr().err
    assert "never retrieved" not in err and "Traceback" not in err, err[-2000:]
