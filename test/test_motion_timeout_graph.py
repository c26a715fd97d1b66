"""A goal that gives up on a motion stops the arm: with motions slower than /targeting's
motion_timeout the goal ends ROBOT_FAILED saying the robot was stopped, the arm is still within
1 s, and the next motion is not refused as busy (before, the arm went on for the whole motion
and every later goal failed "robot: busy")."""

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from graph_harness import LiveGraph, wait_until
from targeting_bringup.graph_runner import move_to
from targeting_core import contract
from targeting_core.contract import Status
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix, stamp_to_seconds
from targeting_interfaces.action import IterativeTargeting

pytestmark = pytest.mark.graph

SLOW = {"lwr_sim": {"time_scale": 3.0}, "targeting": {"motion_timeout": 1.0}}
"""Every motion takes at least 9 s; /targeting gives up on one after 1 s."""


def test_a_motion_timeout_stops_the_arm_and_frees_it(tmp_path):
    with LiveGraph(tmp_path / "run", nodes=("lwr_sim", "tracker_sim", "targeting"), extra_params=SLOW) as graph:
        graph.publish_true_calibration()
        client = graph.client
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(graph.target_near(), contract.LOCALIZER,
                                                                     client.now()))
        outcome = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=60.0)
        ended = stamp_to_seconds(client.now())
        assert outcome.result.status == Status.ROBOT_FAILED, outcome.result.message
        assert "robot motion: no answer within 1.0 s; the robot was stopped" in outcome.result.message
        state = wait_until(lambda: (m := client.latest(JointState, contract.JOINT_STATES))
                           and stamp_to_seconds(m.header.stamp) > ended + 1.0 and m, 10.0, "a joint state 1 s later")
        assert float(np.max(np.abs(state.velocity))) < 1e-3, "the arm is still moving after the goal gave up"
        # The arm is free: a motion to where it stands now is accepted and reached, not refused as busy.
        here = pose_stamped_to_matrix(client.latest(PoseStamped, contract.LWR_TCP_POSE), contract.LWR_BASE)
        reached, message = move_to(client, here, timeout=60.0)
        assert reached, message
