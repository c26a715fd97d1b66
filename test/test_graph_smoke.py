"""Smoke test of the built interfaces over the real middleware: an IterativeTargeting action
server in a child process and the project's client (GraphClient, whose action client closes
rclpy 7.1.6's lost-response race) exchange a goal, feedback and a result."""

import sys
import textwrap

import pytest

from targeting_core.ros_client import GoalRejected
from targeting_interfaces.action import IterativeTargeting

pytestmark = pytest.mark.graph

SERVER = textwrap.dedent("""
    import time
    import rclpy
    from rclpy.action import ActionServer, GoalResponse
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
    from rclpy.node import Node
    from targeting_interfaces.action import IterativeTargeting

    class Echo(Node):
        def __init__(self):
            super().__init__("smoke_server")
            self._server = ActionServer(
                self, IterativeTargeting, "/targeting/iterative_targeting", self.execute,
                goal_callback=self.on_goal, result_timeout=10)

        def on_goal(self, goal):
            ok = goal.target.header.frame_id == "localizer"
            return GoalResponse.ACCEPT if ok else GoalResponse.REJECT

        def execute(self, handle):
            goal = handle.request
            # Feedback published before the client's feedback reader is matched is lost:
            # wait for it (discovery can lag the goal service on a busy machine).
            deadline = time.monotonic() + 10.0
            while (self.count_subscribers("/targeting/iterative_targeting/_action/feedback") == 0
                   and time.monotonic() < deadline):
                time.sleep(0.05)
            time.sleep(0.3)  # discovery says "subscribed" a little before the reader is matched
            for j in range(3):
                fb = IterativeTargeting.Feedback(iteration=j, translation_error_mm=10.0 / (j + 1))
                fb.measured_tool_pose = goal.target
                handle.publish_feedback(fb)
                time.sleep(0.05)
            handle.succeed()
            return IterativeTargeting.Result(
                status=IterativeTargeting.Result.CONVERGED, message="echo", iterations=2,
                translation_error_mm=goal.target.pose.position.x * 1000.0,
                translation_error_history_mm=[10.0, 5.0, goal.translation_tolerance_mm])

    rclpy.init()
    node = Echo()
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
""")


def test_action_round_trip_across_processes(ros, tmp_path, ros_domain):
    import os
    import signal
    import subprocess

    script = tmp_path / "server.py"
    script.write_text(SERVER)
    server = subprocess.Popen([sys.executable, str(script)], env=dict(os.environ))
    try:
        client = ros.client
        goal = IterativeTargeting.Goal(translation_tolerance_mm=0.8)
        goal.target.header.frame_id = "localizer"
        goal.target.pose.position.x = 0.25
        goal.target.pose.orientation.w = 1.0
        feedback = []
        outcome = client.send_goal(IterativeTargeting, "/targeting/iterative_targeting", goal, timeout=30.0,
                                   server_timeout=20.0, on_feedback=feedback.append)
        result = outcome.result
        assert result.status == IterativeTargeting.Result.CONVERGED
        assert result.translation_error_mm == pytest.approx(250.0)
        assert list(result.translation_error_history_mm) == [10.0, 5.0, 0.8]
        # Feedback is volatile: one published before the client's reader is matched is gone,
        # so ask for what arrived to be a correct, ordered tail of the three sent.
        ros.wait_until(lambda: len(feedback) >= 1, timeout=5.0, what="feedback")
        iterations = [f.iteration for f in feedback]
        assert iterations == list(range(3 - len(iterations), 3))
        assert all(f.measured_tool_pose.pose.position.x == 0.25 for f in feedback)

        bad = IterativeTargeting.Goal()
        bad.target.header.frame_id = "lwr_base"
        with pytest.raises(GoalRejected):
            client.send_goal(IterativeTargeting, "/targeting/iterative_targeting", bad, timeout=30.0)
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(5)
