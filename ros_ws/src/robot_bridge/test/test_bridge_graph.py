"""Graph tests of robot_bridge on lwr_sim's real FollowJointTrajectory server (real processes).

lwr_sim runs with ``serve_pose_interface`` false, so MoveToPose, CheckReach and ``/lwr/tcp_pose``
come from the bridge alone, and with its kinematic errors and scatter off, so the true flange
pose (``/lwr/ground_truth/tcp_pose``) must be the nominal target itself. One test drives the
arm under lwr_sim's own names (reach, a 5 cm move judged on the truth, a cancel, then the
controller killed mid-goal); the other under lbr_fri_ros2_stack's names through a relay
(:mod:`lbr_relay`), the bridge configured by parameters only.
"""

import math
import pathlib
import signal
import sys
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy._rclpy_pybind11 import NodeNameNonExistentError
from rclpy.action import get_action_server_names_and_types_by_node
from sensor_msgs.msg import JointState

sys.path.insert(0, str(pathlib.Path(__file__).parent))  # test/ is no package
from lbr_relay import LbrRelay

from lwr_sim import kinematics as kin
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_msg, matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import MoveToPose
from targeting_interfaces.srv import CheckReach

pytestmark = pytest.mark.graph

Result = MoveToPose.Result
PERFECT_ARM = {"time_scale": 0.02, "serve_pose_interface": False, "kinematic_error.position_mm": 0.0,
               "kinematic_error.orientation_deg": 0.0, "repeatability_mm": 0.0}
BRIDGE_READY = "]: ready: "
# Bounds on the true flange's distance to the target: IK converges to ~1e-6 mm and the
# controller holds the last point exactly, so 10 um / 0.001 deg is three orders of margin.
TRUTH_TOLERANCE_MM, TRUTH_TOLERANCE_DEG = 0.01, 0.001
FAULT_BOUND_S = 3.0
"""Longest a MoveToPose may take to fail once its controller is killed: the bridge's
joint_state_timeout (1 s) and a margin for this loaded machine, well short of the 3 s motion
and of the middleware's lease (a killed server stays on the graph for seconds)."""


def target_5cm_away() -> np.ndarray:
    """The ready pose moved 50 mm (0, 40, -30 mm in lwr_base) and tilted 5 deg about the flange."""
    tilt = se3.axis_angle_rotation(np.array([0.3, 1.0, 0.2]), math.radians(5.0))
    return se3.make_pose(kin.READY_BASE_T_TCP[:3, :3] @ tilt, kin.READY_BASE_T_TCP[:3, 3] + [0.0, 0.04, -0.03])


def interfaces_of(node, name: str) -> set[str]:
    """Topics published, services and action servers of the node ``/name`` (none while it is
    not discovered yet)."""
    try:
        topics = {t for t, _ in node.get_publisher_names_and_types_by_node(name, "/")}
        services = {s for s, _ in node.get_service_names_and_types_by_node(name, "/")}
        actions = {a for a, _ in get_action_server_names_and_types_by_node(node, name, "/")}
    except NodeNameNonExistentError:
        return set()
    return topics | services | actions


def wait_for_interfaces(ros, node, name: str, expected: set[str]) -> set[str]:
    """The interfaces of ``/name`` once they include ``expected``."""
    return ros.wait_until(lambda: expected <= (found := interfaces_of(node, name)) and found, timeout=10.0,
                          what=f"{', '.join(sorted(expected))} of /{name} on the graph")


def start_bridge(launch, params=None):
    bridge = launch("robot_bridge", "robot_bridge", params=params)
    bridge.wait_for_line(BRIDGE_READY, timeout=60.0)  # logged once the URDF made a chain
    return bridge


def check_reach(ros, pose: np.ndarray):
    return ros.client.call(CheckReach, contract.CHECK_REACH, CheckReach.Request(poses=[matrix_to_pose_msg(pose)]))


def move_and_check_truth(ros, truth: list, target: np.ndarray) -> None:
    """MoveToPose to ``target`` ends REACHED and the true flange then sits on it."""
    outcome = ros.client.send_goal(MoveToPose, contract.MOVE_TO_POSE,
                                   MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE)), 30.0)
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED and outcome.result.status == Result.REACHED, \
        outcome.result.message
    n = len(truth)
    ros.wait_until(lambda: len(truth) > n + 5, timeout=5.0, what="true flange poses after the move")
    error_mm, error_deg = se3.distance_mm_deg(pose_stamped_to_matrix(truth[-1]), target)
    assert error_mm < TRUTH_TOLERANCE_MM and error_deg < TRUTH_TOLERANCE_DEG, (error_mm, error_deg)


def start_slow_move(ros, joints: list, target: np.ndarray):
    """Send a MoveToPose at time_scale 1 (3 s) and return its handle once the arm moves."""
    client = ros.client.action(MoveToPose, contract.MOVE_TO_POSE)
    handle = ros.wait(client.send_goal_async(MoveToPose.Goal(
        target=matrix_to_pose_stamped(target, contract.LWR_BASE))), 10.0)
    assert handle.accepted
    start = np.array(joints[-1].position)
    ros.wait_until(lambda: np.max(np.abs(np.array(joints[-1].position) - start)) > math.radians(0.5),
                   timeout=5.0, what="the arm moving")
    return handle


def test_bridge_drives_lwr_sim_cancels_and_survives_the_controller(ros, launch):
    arm = launch("lwr_sim", "lwr_sim", params=PERFECT_ARM).wait_ready()
    start_bridge(launch)
    node = ros.node("bridge_test")
    truth = ros.collect(node, PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE)
    joints = ros.collect(node, JointState, contract.JOINT_STATES)
    # lwr_sim serves only the standard interface; the project's robot contract is the bridge's.
    lwr_sim = wait_for_interfaces(ros, node, "lwr_sim", {
        contract.LWR_FOLLOW_JOINT_TRAJECTORY, contract.JOINT_STATES, contract.ROBOT_DESCRIPTION,
        contract.LWR_GROUND_TRUTH_TCP_POSE})
    assert not {contract.MOVE_TO_POSE, contract.CHECK_REACH, contract.LWR_CLAIM_ARM, contract.LWR_TCP_POSE} & lwr_sim
    wait_for_interfaces(ros, node, "robot_bridge", {contract.MOVE_TO_POSE, contract.CHECK_REACH,
                                                    contract.LWR_CLAIM_ARM, contract.LWR_TCP_POSE})

    ready = check_reach(ros, kin.READY_BASE_T_TCP)
    assert ready.reachable == [True] and ready.residual_mm[0] < 1e-3, ready.messages
    target = target_5cm_away()
    move_and_check_truth(ros, truth, target)

    # Real time from here: a cancel mid-motion stops the arm short of the ready pose.
    ros.client.set_parameters("lwr_sim", {"time_scale": 1.0})
    handle = start_slow_move(ros, joints, kin.READY_BASE_T_TCP)
    ros.wait(handle.cancel_goal_async(), 5.0)
    canceled = ros.wait(handle.get_result_async(), 10.0)
    assert canceled.status == GoalStatus.STATUS_CANCELED and canceled.result.status == Result.CANCELED, \
        canceled.result.message
    n = len(joints)
    ros.wait_until(lambda: len(joints) > n + 20, timeout=5.0, what="joint states after the cancel")
    held = np.array(joints[-1].position)
    n = len(joints)
    ros.wait_until(lambda: len(joints) > n + 20, timeout=5.0, what="joint states while held")
    np.testing.assert_allclose(joints[-1].position, held, atol=1e-12)
    flange_mm, _ = se3.distance_mm_deg(pose_stamped_to_matrix(truth[-1]), kin.READY_BASE_T_TCP)
    assert 1.0 < flange_mm < 49.0  # stopped between the 5 cm target and the ready pose

    # The controller killed mid-goal: the goal fails naming it within a bound, the bridge serves on.
    handle = start_slow_move(ros, joints, target)
    arm.signal(signal.SIGKILL)
    killed_at = time.monotonic()
    failed = ros.wait(handle.get_result_async(), FAULT_BOUND_S + 2.0)
    took_s = time.monotonic() - killed_at
    assert failed.status == GoalStatus.STATUS_ABORTED and failed.result.status == Result.CANCELED
    assert failed.result.message.startswith(f"robot failed: controller {contract.LWR_FOLLOW_JOINT_TRAJECTORY} "
                                            "lost during the motion"), failed.result.message
    assert took_s < FAULT_BOUND_S, (took_s, failed.result.message)
    after = check_reach(ros, kin.READY_BASE_T_TCP)  # answers, and says why it cannot judge now
    assert after.reachable == [False] and contract.JOINT_STATES in after.messages[0], after.messages


def test_bridge_drives_the_arm_under_lbr_names_by_parameters_only(ros, launch):
    launch("lwr_sim", "lwr_sim", params=PERFECT_ARM).wait_ready()
    relay = LbrRelay(ros.node("lbr_relay"))
    ros.wait_until(lambda: relay.description_published, timeout=20.0, what="the URDF relayed under LBR names")
    start_bridge(launch, params={
        "trajectory_action": contract.LBR_FOLLOW_JOINT_TRAJECTORY, "joint_names": list(contract.LBR_JOINT_NAMES),
        "base_link": "lbr_link_0", "tip_link": "lbr_link_ee", "joint_states_topic": contract.LBR_JOINT_STATES,
        "robot_description_topic": contract.LBR_ROBOT_DESCRIPTION})
    node = ros.node("lbr_test")
    truth = ros.collect(node, PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE)
    ros.wait_until(lambda: truth, timeout=10.0, what="true flange poses")
    ready = check_reach(ros, kin.READY_BASE_T_TCP)
    assert ready.reachable == [True] and ready.residual_mm[0] < 1e-3, ready.messages
    move_and_check_truth(ros, truth, target_5cm_away())
    assert relay.goals_relayed == 1  # the motion went through the LBR-named controller
