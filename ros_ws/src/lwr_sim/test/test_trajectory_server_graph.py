"""Graph tests of lwr_sim's FollowJointTrajectory server driven by a plain rclpy ActionClient
with the built control_msgs: a 3-point trajectory ends where it says, refusals and tolerance
violations carry their codes, cancel holds the arm, preemption and the shared motion."""

import math

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from rclpy.action import ActionClient
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectoryPoint

from lwr_sim import kinematics as kin
from targeting_core import contract
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import MoveToPose

pytestmark = pytest.mark.graph

Result = FollowJointTrajectory.Result
TIME_SCALE = 0.05
DELAY_S = 0.02  # the arm's lag behind the setpoint: longer than the 10 ms update period
PARAMS = {"time_scale": TIME_SCALE, "joint_trajectory_controller.action_monitor_rate": 100.0,
          "joint_trajectory_controller.tracking_delay": DELAY_S}


@pytest.fixture
def arm(ros, launch):
    process = launch("lwr_sim", "lwr_sim", params=PARAMS)
    node = ros.node("fjt_test")
    client = ActionClient(node, FollowJointTrajectory, contract.LWR_FOLLOW_JOINT_TRAJECTORY)
    joints = ros.collect(node, JointState, contract.JOINT_STATES)
    if not client.wait_for_server(timeout_sec=30.0):
        pytest.fail(f"{contract.LWR_FOLLOW_JOINT_TRAJECTORY} did not come up:\n{process.log()}")
    ros.wait_until(lambda: joints, timeout=20.0, what="joint states")
    yield ros, node, client, joints
    assert process.returncode is None, f"lwr_sim died:\n{process.log()}"


def goal(points_deg, times_s, names=kin.JOINT_NAMES, **fields):
    """Points as degree offsets from READY at the given time_from_start."""
    points = [JointTrajectoryPoint(positions=(kin.READY[:len(p)] + np.radians(p)).tolist(),
                                   time_from_start=Duration(sec=int(t), nanosec=int(round(t % 1 * 1e9))))
              for p, t in zip(points_deg, times_s, strict=True)]
    request = FollowJointTrajectory.Goal(**fields)
    request.trajectory.joint_names = list(names)
    request.trajectory.points = points
    return request


def send(ros, client, request, feedback=None):
    handle = ros.wait(client.send_goal_async(request, feedback_callback=feedback), 10.0)
    assert handle.accepted
    return handle


def result_of(ros, handle, timeout=20.0):
    return ros.wait(handle.get_result_async(), timeout)


def test_three_points_end_on_the_last_with_feedback(arm):
    ros, _, client, joints = arm
    feedback = []
    last = [6.0, -4.0, 3.0, 8.0, -5.0, 4.0, 10.0]
    handle = send(ros, client, goal([[2.0] * 7, [-2.0] * 7, last], [1.0, 2.0, 3.0],
                                    goal_tolerance=[JointTolerance(name=n, position=1e-6) for n in kin.JOINT_NAMES]),
                  feedback.append)
    response = result_of(ros, handle)
    assert response.status == GoalStatus.STATUS_SUCCEEDED
    assert response.result.error_code == Result.SUCCESSFUL, response.result.error_string
    n = len(joints)
    ros.wait_until(lambda: len(joints) > n + 5, timeout=5.0, what="joint states after the goal")
    np.testing.assert_allclose(joints[-1].position, kin.READY + np.radians(last), atol=1e-9)
    assert len(feedback) >= 5  # 3 s of trajectory in 0.15 s at 100 Hz
    fb = feedback[len(feedback) // 2].feedback
    assert list(fb.joint_names) == list(kin.JOINT_NAMES)
    np.testing.assert_allclose(np.subtract(fb.desired.positions, fb.actual.positions), fb.error.positions, atol=1e-12)
    # The lag: velocity x delay, at most 12 deg/s (the last segment) x 20 ms.
    assert 0.0 < max(abs(e) for e in fb.error.positions) <= math.radians(12.0) * DELAY_S + 1e-12


def test_refusals_and_violations_carry_their_codes(arm):
    ros, _, client, _ = arm
    cases = [
        (goal([[1.0] * 6], [1.0], names=kin.JOINT_NAMES[:6]), Result.INVALID_JOINTS, "missing joints"),
        (goal([[1.0] * 7, [2.0] * 7], [1.0, 1.0]), Result.INVALID_GOAL, "not strictly increasing"),
        (goal([[10.0] * 7], [0.05]), Result.INVALID_GOAL, "velocity limit"),
        (goal([[5.0] * 7], [2.0], path_tolerance=[JointTolerance(name="lwr_joint_4", position=1e-5)]),
         Result.PATH_TOLERANCE_VIOLATED, "lwr_joint_4 position error"),
        (goal([[-5.0] * 7], [2.0], goal_tolerance=[JointTolerance(name="lwr_joint_1", position=1e-7)],
              goal_time_tolerance=Duration(nanosec=1_000_000)), Result.GOAL_TOLERANCE_VIOLATED,
         "goal_time_tolerance exceeding"),
    ]
    for request, code, words in cases:
        response = result_of(ros, send(ros, client, request))
        assert response.status == GoalStatus.STATUS_ABORTED
        assert response.result.error_code == code and words in response.result.error_string, \
            response.result.error_string
    stamped = goal([[1.0] * 7], [1.0])
    stamped.trajectory.header.stamp.sec = 1  # 1970: long over
    response = result_of(ros, send(ros, client, stamped))
    assert response.result.error_code == Result.OLD_HEADER_TIMESTAMP


def test_cancel_holds_the_arm_and_moves_share_the_one_motion(arm):
    ros, node, client, joints = arm
    move = ActionClient(node, MoveToPose, contract.MOVE_TO_POSE)
    assert move.wait_for_server(timeout_sec=10.0)
    first = send(ros, client, goal([[20.0] * 7], [40.0]))  # 2 s wall
    ros.wait_until(lambda: abs(joints[-1].position[0] - kin.READY[0]) > math.radians(1.0), timeout=5.0,
                   what="the arm moving")
    busy = ros.wait(ros.wait(move.send_goal_async(MoveToPose.Goal(
        target=matrix_to_pose_stamped(kin.READY_BASE_T_TCP, contract.LWR_BASE))), 10.0).get_result_async(), 10.0)
    assert busy.result.status == MoveToPose.Result.BUSY, busy.result.message

    second = send(ros, client, goal([[30.0] * 7], [60.0]))  # preempts the first
    preempted = result_of(ros, first)
    assert preempted.status == GoalStatus.STATUS_ABORTED and preempted.result.error_code == Result.INVALID_GOAL
    assert "preempted" in preempted.result.error_string
    ros.wait_until(lambda: joints[-1].position[0] > kin.READY[0] + math.radians(12.0), timeout=5.0,
                   what="the second goal moving on")
    ros.wait(second.cancel_goal_async(), 5.0)
    assert result_of(ros, second).status == GoalStatus.STATUS_CANCELED
    n = len(joints)
    ros.wait_until(lambda: len(joints) > n + 10, timeout=5.0, what="joint states after the cancel")
    held = np.array(joints[-1].position)  # messages in flight at the cancel are behind us now
    n = len(joints)
    ros.wait_until(lambda: len(joints) > n + 20, timeout=5.0, what="joint states while held")
    np.testing.assert_allclose(joints[-1].position, held, atol=1e-12)  # held: not moving
    assert held[0] < kin.READY[0] + math.radians(29.0)  # stopped short of the goal
    assert not any(joints[-1].velocity)
