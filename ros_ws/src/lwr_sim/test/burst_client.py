"""Send N MoveToPose goals at once to /lwr/move_to_pose and print what came back as JSON: a
client process of its own for test_lwr_sim_graph's burst test (a burst sent from the test
process itself leaves that process deaf to the next test's topics; see that test).

Usage: python burst_client.py N  (the goals' motion takes about 9 s; the one that moves is canceled)."""

import json
import sys
import threading
import time

import rclpy
from rclpy.executors import MultiThreadedExecutor

from lwr_sim import kinematics as kin
from lwr_sim.lwr_sim_node import REQUEST_QOS
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import MoveToPose


def _wait(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def main(count: int) -> dict:
    node = rclpy.create_node("burst_client")
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        return _burst(node, count)
    finally:
        executor.shutdown(timeout_sec=5.0)
        spinner.join(timeout=5.0)
        node.destroy_node()


def _burst(node, count: int) -> dict:
    # The client's queues as deep as the node's: a queue of 10 loses answers to a burst too.
    client = SafeActionClient(node, MoveToPose, "/lwr/move_to_pose", goal_service_qos_profile=REQUEST_QOS,
                              result_service_qos_profile=REQUEST_QOS, cancel_service_qos_profile=REQUEST_QOS)
    if not client.wait_for_server(timeout_sec=20.0):
        return {"error": "no server"}
    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.0, 0.06, -0.03]
    goal = MoveToPose.Goal(target=matrix_to_pose_stamped(target, "lwr_base"), duration_scale=3.0)
    started = time.monotonic()
    sent = [client.send_goal_async(goal) for _ in range(count)]
    report = {"answered": 0, "accepted": 0, "statuses": [], "messages": [], "pending_results": 0}
    if not _wait(lambda: all(future.done() for future in sent), 10.0):
        report["answered"] = sum(future.done() for future in sent)
        return report
    handles = [future.result() for future in sent]
    report.update(answered=count, accepted=sum(handle.accepted for handle in handles))
    results = [handle.get_result_async() for handle in handles if handle.accepted]
    _wait(lambda: sum(future.done() for future in results) >= len(results) - 1, 10.0)
    report["answered_s"] = time.monotonic() - started
    for future in results:
        if future.done():
            report["statuses"].append(future.result().result.status)
            report["messages"].append(future.result().result.message)
    moving = [handle for handle, future in zip(handles, results, strict=True) if not future.done()]
    report["pending_results"] = len(moving)
    for handle in moving:
        client.wait(handle.cancel_goal_async(), 5.0)
        result = handle.get_result_async()
        report["canceled_status"] = result.result().result.status if client.wait(result, 10.0) else None
    return report


if __name__ == "__main__":
    rclpy.init()
    try:
        print(json.dumps(main(int(sys.argv[1]))), flush=True)
    finally:
        rclpy.try_shutdown()
