"""Graph test: /targeting takes the robot back as soon as it is restarted. lwr_sim, tracker_sim
and targeting run in their own processes; lwr_sim is killed, restarted, and a goal sent 1 s
after the restart converges (it ended ROBOT_FAILED "no /joint_states for 4.8 s" while the new
robot was still starting: the silence was counted from the old robot's last message)."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from targeting_bringup.graph import default_config
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_msg, matrix_to_pose_stamped
from targeting_interfaces.action import IterativeTargeting
from targeting_interfaces.msg import HandEyeCalibration
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph
Result = IterativeTargeting.Result
CONFIG = ("--ros-args", "--params-file", str(default_config()))
ROBOT = {"time_scale": 0.02}
# robot_server_timeout bounds how long a goal waits for a robot that is not there: generous,
# since a node takes 3 s to start here and up to 12 s on a loaded machine. tool_pose_timeout is
# the default (2 s); the goals' tolerances are loose enough for the first 30 frames to decide.
TARGETING = {"settle_samples": 30, "tool_pose_timeout": 2.0, "robot_state_timeout": 1.0,
             "robot_server_timeout": 30.0}
TOLERANCES = {"translation_tolerance_mm": 2.0, "rotation_tolerance_deg": 0.5}


def test_a_goal_sent_while_the_robot_restarts_converges(ros, launch):
    scene = load_scene()
    robot = launch("lwr_sim", "lwr_sim", params=ROBOT, args=CONFIG)
    tracker = launch("tracker_sim", "tracker_sim", args=CONFIG)
    targeting = launch("targeting_core", "targeting", params=TARGETING, args=CONFIG)
    client = ros.client
    joints = client.collect(JointState, contract.JOINT_STATES)
    calibration = HandEyeCalibration(method="scene-truth", tcp_t_tool=matrix_to_pose_msg(scene.tcp_T_tool),
                                     drf_t_base=matrix_to_pose_msg(scene.drf_T_base))

    def goal(offset_mm, angle_deg):
        base_T_tcp = scene.ready_base_T_tcp @ se3.make_pose(
            se3.axis_angle_rotation([0.3, 1.0, 0.2], math.radians(angle_deg)), np.asarray(offset_mm) * 1e-3)
        target = scene.loc_T_base @ base_T_tcp @ scene.tcp_T_tool
        return IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER), **TOLERANCES)

    try:
        client.latest(PoseStamped, contract.TRACKER_TOOL_POSE, timeout=40.0)
        client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, calibration, subscribers=1, timeout=40.0)
        first = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal((10, -5, 5), 3.0),
                                 timeout=60.0, server_timeout=40.0).result
        assert first.status == Result.CONVERGED, first.message

        robot.signal(signal.SIGKILL)
        robot.process.wait(10.0)
        time.sleep(3.0)  # with the 1 s below, longer than robot_state_timeout + tool_pose_timeout
        restarted = launch("lwr_sim", "lwr_sim", params=ROBOT, args=CONFIG)
        count = len(joints)
        time.sleep(1.0)
        assert len(joints) == count, "the restarted robot came up within 1 s: the goal would not wait for it"
        sent = time.monotonic()
        outcome = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal((-5, 10, 0), 2.0),
                                   timeout=90.0)
        assert outcome.result.status == Result.CONVERGED, outcome.result.message
        assert len(joints) > count and time.monotonic() - sent < 60.0
    except BaseException:
        print("---- targeting log ----\n" + targeting.log()[-4000:])
        raise
    for process in (restarted, tracker, targeting):
        assert process.returncode is None, process.log()[-2000:]
