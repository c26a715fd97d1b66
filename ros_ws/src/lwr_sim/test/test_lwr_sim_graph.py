"""Graph tests of the real /lwr_sim node: moves, ground truth, cancel, busy and bad goals, bursts of
goals and the claim on the arm."""

import json
import math
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from lwr_sim import kinematics as kin
from targeting_core import se3
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_conversions import matrix_to_pose_msg, matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import MoveToPose
from targeting_interfaces.srv import CheckReach, ClaimArm

pytestmark = pytest.mark.graph

Result = MoveToPose.Result
PARAMS = {"time_scale": 0.01, "kinematic_error.seed": 3, "feedback_rate": 200.0,  # feedback in 30 ms moves
          "claim_lease_s": 1.0}


@pytest.fixture
def robot(ros, launch):
    """The node (time_scale 0.01), a client node with the action client and topic buffers."""
    process = launch("lwr_sim", "lwr_sim", params=PARAMS)
    node = ros.node("lwr_sim_test")
    client = SafeActionClient(node, MoveToPose, "/lwr/move_to_pose")
    joints = ros.collect(node, JointState, "/joint_states")
    tcp = ros.collect(node, PoseStamped, "/lwr/tcp_pose")
    truth = ros.collect(node, PoseStamped, "/lwr/ground_truth/tcp_pose")
    if not client.wait_for_server(timeout_sec=30.0):
        pytest.fail(f"/lwr/move_to_pose did not come up:\n{process.log()}")
    ros.wait_until(lambda: joints and tcp and truth, timeout=20.0, what="first state messages")
    yield ros, client, joints, tcp, truth, process
    assert process.returncode is None, f"lwr_sim died:\n{process.log()}"


def _goal(base_T_tcp, frame="lwr_base", duration_scale=0.0):
    goal = MoveToPose.Goal(target=matrix_to_pose_stamped(base_T_tcp, frame), duration_scale=duration_scale)
    return goal


def _send(ros, client, goal, feedback=None, timeout=20.0):
    handle = ros.wait(client.send_goal_async(goal, feedback_callback=feedback), timeout)
    assert handle.accepted
    return handle, ros.wait(handle.get_result_async(), timeout).result


def _fresh(ros, buffer, after):
    """The first message of ``buffer`` received after index ``after``."""
    ros.wait_until(lambda: len(buffer) > after, timeout=5.0, what="a fresh message")
    return buffer[-1]


def test_move_reaches_the_pose_and_ground_truth_shows_the_modelled_error(robot):
    ros, client, joints, tcp, truth, _ = robot
    state = joints[-1]
    assert list(state.name) == list(kin.JOINT_NAMES) and len(state.velocity) == 7
    np.testing.assert_allclose(state.position, kin.READY, atol=1e-12)
    assert tcp[-1].header.frame_id == "lwr_base" == truth[-1].header.frame_id

    target = kin.READY_BASE_T_TCP @ se3.make_pose(se3.axis_angle_rotation([1, 0, 0], math.radians(15)),
                                                  [0.04, -0.03, 0.05])
    feedback = []
    _, result = _send(ros, client, _goal(target), feedback.append)
    assert result.status == Result.REACHED, result.message
    assert 0.0 < result.duration < 1.0  # time_scale 0.01 of a few seconds
    assert result.ik_residual_translation_mm < 1e-3
    np.testing.assert_allclose(pose_stamped_to_matrix(result.final_tcp_pose), target, atol=1e-6)
    progress = [f.feedback.progress for f in feedback]  # during the motion; its end is the result
    assert progress and all(0.0 < p < 1.0 for p in progress) and progress == sorted(progress)

    n_tcp, n_truth = len(tcp), len(truth)
    believed = pose_stamped_to_matrix(_fresh(ros, tcp, n_tcp))
    actual = pose_stamped_to_matrix(_fresh(ros, truth, n_truth))
    position_mm, angle_deg = kin.pose_difference(believed, target)
    assert position_mm < 1e-3 and angle_deg < 1e-4
    # Ground truth = the true model (same seed) at the final joints, up to repeatability.
    true_robot = kin.LwrKinematics.with_errors(seed=PARAMS["kinematic_error.seed"])
    expected = true_robot.forward(np.array(result.final_joint_positions))
    scatter_mm, scatter_deg = kin.pose_difference(actual, expected)
    assert scatter_mm < 0.1 and scatter_deg < 0.01
    error_mm, error_deg = kin.pose_difference(actual, believed)
    assert 0.2 < error_mm < 5.0 and 0.2 < error_deg < 3.0
    np.testing.assert_allclose(_fresh(ros, joints, len(joints)).position, result.final_joint_positions,
                               atol=1e-12)


def test_cancel_stops_the_arm_and_a_second_goal_is_busy(robot):
    ros, client, joints, tcp, _, _ = robot
    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.0, 0.12, -0.06]
    # duration_scale 3.0: a motion of about 9 s (slow enough that a busy machine cannot
    # finish it before the cancel arrives), canceled early.
    handle = ros.wait(client.send_goal_async(_goal(target, duration_scale=3.0)))
    assert handle.accepted
    ros.wait_until(lambda: np.max(np.abs(joints[-1].velocity)) > 1e-4, timeout=5.0, what="motion")
    _, busy = _send(ros, client, _goal(kin.READY_BASE_T_TCP))
    assert busy.status == Result.BUSY and "busy" in busy.message

    ros.wait(handle.cancel_goal_async())
    result = ros.wait(handle.get_result_async()).result
    assert result.status == Result.CANCELED and "stopped" in result.message
    assert 0.0 < result.duration < 9.0
    stopped = np.array(result.final_joint_positions)
    after = len(joints)
    ros.wait_until(lambda: len(joints) >= after + 20, timeout=5.0, what="20 joint states after the stop")
    np.testing.assert_allclose(joints[-1].position, stopped, atol=1e-12)  # it stays there
    assert np.max(np.abs(joints[-1].velocity)) == 0.0
    position_mm, _ = kin.pose_difference(pose_stamped_to_matrix(tcp[-1]), target)
    assert position_mm > 1.0  # it did not finish the motion


def test_bad_goals_are_rejected_with_messages_and_the_node_keeps_serving(robot):
    ros, client, _, _, _, process = robot
    far = kin.READY_BASE_T_TCP.copy()
    far[:3, 3] = [1.5, 0.0, 0.4]
    _, result = _send(ros, client, _goal(far))
    assert result.status == Result.UNREACHABLE and "out of reach" in result.message
    np.testing.assert_allclose(result.final_joint_positions, kin.READY, atol=1e-12)  # did not move

    wrong_frame = _goal(kin.READY_BASE_T_TCP, frame="localizer")
    _, result = _send(ros, client, wrong_frame)
    assert result.status == Result.INVALID_GOAL and "frame_id" in result.message

    nan_goal = _goal(kin.READY_BASE_T_TCP)
    nan_goal.target.pose.position.x = math.nan
    _, result = _send(ros, client, nan_goal)
    assert result.status == Result.INVALID_GOAL and "not finite" in result.message

    bad_quaternion = _goal(kin.READY_BASE_T_TCP)
    bad_quaternion.target.pose.orientation.w = 0.5
    _, result = _send(ros, client, bad_quaternion)
    assert result.status == Result.INVALID_GOAL and "unit quaternion" in result.message

    bad_scale = _goal(kin.READY_BASE_T_TCP, duration_scale=-1.0)
    _, result = _send(ros, client, bad_scale)
    assert result.status == Result.INVALID_GOAL and "duration_scale" in result.message

    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [-0.05, 0.05, 0.0]
    _, result = _send(ros, client, _goal(target))
    assert result.status == Result.REACHED, result.message
    assert "invalid goal" in process.log()


def test_check_reach_answers_every_pose_without_moving(robot):
    """A batch of good, far, NaN and non-unit poses: one answer each, the bad ones unreachable
    with the reason, the arm still at READY, and the node serves a motion afterwards."""
    ros, client, joints, _, _, _ = robot
    node = ros.node("check_reach_probe")
    service = node.create_client(CheckReach, "/lwr/check_reach")
    assert service.wait_for_service(timeout_sec=10.0)
    near = kin.READY_BASE_T_TCP.copy()
    near[:3, 3] += [0.02, -0.03, 0.01]
    far = kin.READY_BASE_T_TCP.copy()
    far[:3, 3] = [1e300, 0.0, 0.4]
    poses = [matrix_to_pose_msg(m) for m in (kin.READY_BASE_T_TCP, near, far, near)]
    poses.append(matrix_to_pose_msg(near))
    poses[3].position.y = math.nan
    poses[4].orientation.w = 3.0
    response = ros.wait(service.call_async(CheckReach.Request(poses=poses)), timeout=10.0)
    assert list(response.reachable) == [True, True, False, False, False]
    assert len(response.joint_margin_deg) == len(response.residual_mm) == len(response.messages) == 5
    assert response.joint_margin_deg[0] > 36.0 and response.residual_mm[1] < 1e-3
    assert response.messages[0] == response.messages[1] == ""
    assert "out of reach" in response.messages[2] and math.isnan(response.joint_margin_deg[2])
    assert "not finite" in response.messages[3] and "unit quaternion" in response.messages[4]
    np.testing.assert_allclose(joints[-1].position, kin.READY, atol=1e-12)

    too_many = ros.wait(service.call_async(CheckReach.Request(poses=[poses[0]] * 1001)), timeout=10.0)
    assert not any(too_many.reachable) and "at most 1000" in too_many.messages[0]
    _, result = _send(ros, client, _goal(near))
    assert result.status == Result.REACHED, result.message


def _rate_hz(buffer, seconds=1.0):
    """Messages per second arriving in ``buffer`` over the next ``seconds``."""
    before = len(buffer)
    time.sleep(seconds)
    return (len(buffer) - before) / seconds


def test_absurd_durations_are_refused_and_the_node_keeps_publishing(robot):
    """duration_scale 1e300 once wedged the node (the trajectory overflowed in the publisher
    thread, every later goal read REACHED); a motion longer than an hour, or a time scale
    below the node's own lower bound, is an INVALID_GOAL naming the field and its limit."""
    ros, client, joints, _, _, _ = robot
    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.03, -0.02, 0.01]
    for scale, limit in ((1e300, "3600"), (1e6, "3600"), (1e-300, "0.0001")):
        _, result = _send(ros, client, _goal(target, duration_scale=scale))
        assert result.status == Result.INVALID_GOAL, (scale, result.status, result.message)
        assert "duration_scale" in result.message and limit in result.message, result.message
        np.testing.assert_allclose(result.final_joint_positions, kin.READY, atol=1e-12)  # did not move
    assert _rate_hz(joints) > 40.0  # 100 Hz nominal; a wedged publisher sends nothing
    _, result = _send(ros, client, _goal(target))
    assert result.status == Result.REACHED, result.message


def test_a_failing_state_computation_stops_the_motion_and_publishing_goes_on(ros, monkeypatch):
    """The node in this process, its trajectory made to raise mid-motion: the state thread
    logs it, stops the arm where it was and keeps publishing; the goal ends with a failure
    status and a message; once the fault is gone the next goal is REACHED."""
    from rclpy.parameter import Parameter

    from lwr_sim import trajectory
    from lwr_sim.lwr_sim_node import LwrSimNode

    overrides = [Parameter(name, value=value) for name, value in PARAMS.items()]
    node = LwrSimNode(context=ros.context, parameter_overrides=overrides)
    ros.add(node)
    probe = ros.node("lwr_sim_fault_probe")
    client = SafeActionClient(probe, MoveToPose, "/lwr/move_to_pose")
    joints = ros.collect(probe, JointState, "/joint_states")
    assert client.wait_for_server(timeout_sec=20.0)
    ros.wait_until(lambda: joints, timeout=20.0, what="joint states")

    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.0, 0.1, -0.05]
    handle = ros.wait(client.send_goal_async(_goal(target, duration_scale=3.0)))  # about 9 s
    assert handle.accepted
    ros.wait_until(lambda: np.max(np.abs(np.array(joints[-1].position) - kin.READY)) > 1e-3, timeout=5.0,
                   what="motion")

    def overflow(self, t):
        raise OverflowError(34, "Numerical result out of range")

    monkeypatch.setattr(trajectory.QuinticTrajectory, "phase", overflow)
    result = ros.wait(handle.get_result_async(), timeout=10.0).result
    assert result.status not in (Result.REACHED, Result.INVALID_GOAL), (result.status, result.message)
    assert "OverflowError" in result.message and "stopped" in result.message, result.message
    assert result.message.startswith("internal error"), result.message
    assert _rate_hz(joints) > 40.0
    held = np.array(joints[-1].position)
    assert np.max(np.abs(joints[-1].velocity)) == 0.0
    assert np.max(np.abs(held - kin.READY)) > 1e-3  # it stopped on the way, not at the start
    np.testing.assert_allclose(result.final_joint_positions, held, atol=1e-12)

    monkeypatch.undo()

    # An exception in the goal itself (here the IK): CANCELED + aborted, "internal error", never REACHED.
    def broken_inverse(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(kin.LwrKinematics, "inverse", broken_inverse)
    handle, result = _send(ros, client, _goal(target))
    assert result.status == Result.CANCELED and result.message.startswith("internal error: RuntimeError"), (
        result.status, result.message)
    assert ros.wait(handle.get_result_async(), 5.0).status == GoalStatus.STATUS_ABORTED
    monkeypatch.undo()
    _, result = _send(ros, client, _goal(kin.READY_BASE_T_TCP))
    assert result.status == Result.REACHED, result.message
    final = np.array(result.final_joint_positions)
    ros.wait_until(lambda: np.max(np.abs(np.array(joints[-1].position) - final)) < 1e-12, timeout=5.0,
                   what="the arm at the goal's joints")


def test_a_burst_of_fifty_goals_is_answered_at_once_and_one_moves(robot):
    """Issue 24 #13: 50 goals sent at once left 40 unanswered (the node's goal request queue
    kept the last 10). Every one is answered within seconds: one moves, 49 end BUSY at once.
    The burst comes from a client process of its own (burst_client.py): after a burst sent
    from this process, the next test's subscriptions here received nothing (an external
    subscriber did), with the node before this fix too."""
    _, _, joints, _, _, process = robot
    before = len(joints)
    helper = pathlib.Path(__file__).with_name("burst_client.py")
    run = subprocess.run([sys.executable, str(helper), "50"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["answered"] == report["accepted"] == 50, report
    assert report["pending_results"] == 1 and report["answered_s"] < 8.0, report  # one moves
    assert report["statuses"] == [Result.BUSY] * 49, report
    assert all("another motion" in message for message in report["messages"]), report
    assert report["canceled_status"] == Result.CANCELED, report
    assert max(np.max(np.abs(j.velocity)) for j in joints[before:]) > 1e-4  # the one motion ran
    assert process.log().count("moving:") == 1


def _robot_link(node):
    """A RobotLink (the /targeting node's robot link) on ``node``, fed the robot's state."""
    from targeting_core.ros_robot import RobotLimits, RobotLink

    limits = RobotLimits(still_velocity=1e-3, settle_time=0.0, tool_pose_timeout=5.0, motion_timeout=30.0,
                         robot_state_timeout=5.0, robot_server_timeout=10.0)
    link = RobotLink(node, lambda: limits)
    node.create_subscription(JointState, "/joint_states", link.on_joint_state, 10)
    node.create_subscription(PoseStamped, "/lwr/tcp_pose", link.on_tcp_pose, 10)
    return link


def _claim(ros, service, owner, release=False):
    return ros.wait(service.call_async(ClaimArm.Request(owner=owner, release=release)))


def test_a_claimed_arm_refuses_other_owners_and_follows_its_owner(robot):
    """While RobotLink holds the claim (renewed past several leases), another client's goal
    ends BUSY naming the owner and the arm does not move; mid-motion the owner's goal runs to
    its target; after the release the other client is served again."""
    ros, client, joints, _, _, process = robot
    node = ros.node("arm_owner")
    link = _robot_link(node)
    claim = link.claim()
    owner = node.get_fully_qualified_name()
    service = node.create_client(ClaimArm, "/lwr/claim_arm")
    assert service.wait_for_service(timeout_sec=10.0)
    intruder = _claim(ros, service, "/intruder")
    assert not intruder.granted and intruder.holder == owner and owner in intruder.message

    elsewhere = kin.READY_BASE_T_TCP.copy()
    elsewhere[:3, 3] += [0.05, 0.0, 0.0]
    lease_s = PARAMS["claim_lease_s"]
    renewed_until = time.monotonic() + 2.5 * lease_s  # refused throughout: the link renews its claim
    while time.monotonic() < renewed_until:
        _, foreign = _send(ros, client, _goal(elsewhere))
        assert foreign.status == Result.BUSY and f"claimed by {owner}" in foreign.message, foreign.message
        time.sleep(0.1)
    np.testing.assert_allclose(joints[-1].position, kin.READY, atol=1e-12)  # nobody moved it

    ros.client.set_parameters("lwr_sim", {"time_scale": 0.5})  # the link's motion takes 1.5 s
    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.0, -0.05, 0.02]
    motion = {}
    mover = threading.Thread(target=lambda: motion.update(duration=link.move(target, lambda: False)))
    mover.start()
    ros.wait_until(lambda: np.max(np.abs(joints[-1].velocity)) > 1e-4, timeout=5.0, what="the owner's motion")
    _, foreign = _send(ros, client, _goal(elsewhere))
    assert foreign.status == Result.BUSY and f"claimed by {owner}" in foreign.message, foreign.message
    mover.join(timeout=20.0)
    assert motion.get("duration", 0.0) > 1.0, motion
    ros.wait_until(lambda: kin.pose_difference(link.base_T_tcp(), target)[0] < 1e-3, timeout=5.0,
                   what="the flange at the owner's target")

    claim.release()
    _, served = _send(ros, client, _goal(elsewhere, duration_scale=0.01))
    assert served.status == Result.REACHED, served.message
    assert "lapsed" not in process.log()


def test_a_claim_that_is_not_renewed_lapses(robot):
    """A claimant that vanishes (never renews) loses the arm after the lease: the robot says so."""
    ros, client, _, _, _, process = robot
    node = ros.node("claim_probe")
    service = node.create_client(ClaimArm, "/lwr/claim_arm")
    assert service.wait_for_service(timeout_sec=10.0)
    invalid = _claim(ros, service, "")
    assert not invalid.granted and invalid.message.startswith("invalid claim")
    held = _claim(ros, service, "/vanished")
    assert held.granted and held.holder == "/vanished" and held.lease_s == PARAMS["claim_lease_s"]
    assert _claim(ros, service, "/vanished").message == "renewed"
    claimed_at = time.monotonic()
    assert not _claim(ros, service, "/other", release=True).granted  # only the holder releases
    ros.wait_until(lambda: _claim(ros, service, "/successor").granted, timeout=10.0, what="the lapsed claim")
    assert time.monotonic() - claimed_at > 0.9 * PARAMS["claim_lease_s"]
    assert "the claim of /vanished lapsed" in process.log()
    assert _claim(ros, service, "/successor", release=True).granted
    target = kin.READY_BASE_T_TCP.copy()
    target[:3, 3] += [0.0, 0.02, 0.0]
    _, result = _send(ros, client, _goal(target))
    assert result.status == Result.REACHED, result.message
