"""The ``/robot_bridge`` node: the project's robot contract over any arm that offers a
FollowJointTrajectory controller, ``/joint_states`` and a URDF.

It serves ``/lwr/move_to_pose`` (IK on the URDF's nominal chain, then one quintic joint path sent
to the controller, its feedback and cancel forwarded), ``/lwr/check_reach`` and
``/lwr/claim_arm``, and publishes ``/lwr/tcp_pose`` (the chain's forward kinematics of every joint
state). The arm's ``base_link`` is the contract's ``lwr_base``. Kinematics in
:mod:`robot_bridge.chain`, timing and messages in :mod:`robot_bridge.motion`; this is the adapter.
"""

from __future__ import annotations

import math
import pathlib
import threading
import time

import numpy as np
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from geometry_msgs.msg import PoseStamped
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from robot_bridge.chain import ArmChain, ChainError, IkStatus
from robot_bridge.motion import (
    MotionError,
    controller_failure,
    duration_problem,
    joints_from_state,
    motion_duration,
    quintic_path,
)
from targeting_core import contract, se3
from targeting_core.arm_claim import ArmClaim
from targeting_core.ros_actions import REQUEST_QOS, PromptActionServer, SafeActionClient
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_msg_to_matrix, pose_stamped_to_matrix
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_interfaces.action import MoveToPose
from targeting_interfaces.srv import CheckReach, ClaimArm

Result = MoveToPose.Result
MAX_REACH_POSES = 1000
"""Most poses one /lwr/check_reach request may ask about."""
CANCEL_WAIT_S = 2.0
"""How long a cancel waits for the controller to confirm the arm stopped."""

PARAMETERS = (
    Param("trajectory_action", contract.LWR_FOLLOW_JOINT_TRAJECTORY,
          "The arm's control_msgs/FollowJointTrajectory action (lbr_fri_ros2_stack: "
          f"{contract.LBR_FOLLOW_JOINT_TRAJECTORY})", read_only=True),
    Param("joint_names", [""], "The controller's joints in its order ([''] = the URDF chain's from base_link to "
          f"tip_link; lbr_fri_ros2_stack: {', '.join(contract.LBR_JOINT_NAMES)})", read_only=True),
    Param("base_link", contract.LWR_BASE, f"URDF link that is the contract's {contract.LWR_BASE} "
          "(lbr_fri_ros2_stack: lbr_link_0)", read_only=True),
    Param("tip_link", contract.LWR_TCP, f"URDF link that is the contract's {contract.LWR_TCP} "
          "(lbr_fri_ros2_stack: lbr_link_ee)", read_only=True),
    Param("robot_description_file", "", "URDF file ('' = the arm's robot_description_topic)", read_only=True),
    Param("joint_states_topic", contract.JOINT_STATES,
          f"The arm's sensor_msgs/JointState topic (lbr_fri_ros2_stack: {contract.LBR_JOINT_STATES})", read_only=True),
    Param("robot_description_topic", contract.ROBOT_DESCRIPTION,
          f"The arm's URDF topic, std_msgs/String, transient local (lbr_fri_ros2_stack: "
          f"{contract.LBR_ROBOT_DESCRIPTION})", read_only=True),
    Param("time_scale", 1.0, "Motion time multiplier: 1.0 = real time, tests use ~0.01", 1e-4, 100.0),
    Param("velocity_scaling", 0.2, "Fraction of the URDF's joint speed limits a motion may use", 0.01, 1.0),
    Param("min_motion_duration", 3.0, "Shortest motion [s] in real time, before time_scale", 0.0, 60.0),
    Param("max_motion_duration", 3600.0, "Longest motion after scaling [s]; longer goals are INVALID_GOAL",
          1.0, 86400.0),
    Param("ik_limit_margin_deg", 1.0, "IK solutions stay this far inside the joint limits [deg]", 0.0, 20.0),
    Param("goal_tolerance_rad", 0.001, "Per-joint goal tolerance sent to the controller [rad] (0 = its own)",
          0.0, 1.0),
    Param("goal_time_tolerance", 0.5, "How late the controller may reach the goal [s] (sent with the goal)",
          0.0, 60.0),
    Param("controller_timeout", 1.0, "How long the controller's action may be unseen before a goal fails [s]",
          0.05, 60.0),
    Param("joint_state_timeout", 1.0, f"Oldest {contract.JOINT_STATES} a motion may start from [s]", 0.01, 60.0),
    Param("feedback_rate", 20.0, "Most MoveToPose feedback per second [Hz]", 0.1, 1000.0),
    Param("claim_lease_s", 3.0, f"A claim ({contract.LWR_CLAIM_ARM}) lapses this long after its last renewal [s]",
          0.1, 60.0, read_only=True),
)


class RobotBridgeNode(Node):
    """MoveToPose, CheckReach, ClaimArm and the flange pose over a FollowJointTrajectory arm."""

    def __init__(self, **kwargs) -> None:
        super().__init__("robot_bridge", **kwargs)
        declare_parameters(self, PARAMETERS)
        param = lambda name: self.get_parameter(name).value  # noqa: E731
        self._action_name = _absolute_name(param, "trajectory_action")
        self._joint_topic = _absolute_name(param, "joint_states_topic")
        self._description_topic = _absolute_name(param, "robot_description_topic")
        self._joint_names = tuple(n for n in param("joint_names") if n)
        self._links = (str(param("base_link")), str(param("tip_link")))
        self._lock = threading.Lock()
        self._chain: ArmChain | None = None
        self._joints: tuple[float, np.ndarray] | None = None  # (monotonic time, q) of the last state
        self._busy = False
        self._claim = ArmClaim(float(param("claim_lease_s")))
        group = ReentrantCallbackGroup()
        self._tcp_pub = self.create_publisher(PoseStamped, contract.LWR_TCP_POSE, topic_qos(contract.LWR_TCP_POSE))
        self._trajectory = SafeActionClient(self, FollowJointTrajectory, self._action_name, callback_group=group)
        if path := str(param("robot_description_file")):
            try:
                self._load(pathlib.Path(path).read_text(), f"file {path}")
            except OSError as exc:
                raise ValueError(f"robot_description_file {path}: {exc.strerror}") from None
        else:
            # The contract's QoS for the arm's topics under any name (the URDF latched).
            self.create_subscription(String, self._description_topic, self._on_description,
                                     topic_qos(contract.ROBOT_DESCRIPTION), callback_group=group)
        self.create_subscription(JointState, self._joint_topic, self._on_joints,
                                 topic_qos(contract.JOINT_STATES), callback_group=group)
        self._server = PromptActionServer(
            self, MoveToPose, contract.MOVE_TO_POSE, execute_callback=self._execute,
            goal_callback=lambda _goal: GoalResponse.ACCEPT, cancel_callback=lambda _goal: CancelResponse.ACCEPT,
            handle_accepted_callback=lambda handle: handle.execute(), callback_group=group,
            result_timeout=10, failure_result=self._failure_result)
        self.create_service(CheckReach, contract.CHECK_REACH, self._check_reach, qos_profile=REQUEST_QOS,
                            callback_group=group)
        self.create_service(ClaimArm, contract.LWR_CLAIM_ARM, self._claim_arm, qos_profile=REQUEST_QOS,
                            callback_group=group)

    # ------------------------------------------------------------------ model and state

    def _load(self, urdf_xml: str, source: str) -> None:
        """Build the chain from a URDF; a URDF that makes no chain is refused with the reason."""
        chain = ArmChain(urdf_xml, *self._links, self._joint_names)
        with self._lock:
            self._chain = chain
        self.get_logger().info(
            f"ready: {contract.MOVE_TO_POSE}, {contract.CHECK_REACH}, {contract.LWR_CLAIM_ARM} over "
            f"{self._action_name}; chain {self._links[0]} -> {self._links[1]} from the URDF {source}, joints "
            f"{', '.join(chain.joint_names)}")

    def _on_description(self, msg: String) -> None:
        try:
            self._load(msg.data, f"on {self._description_topic}")
        except ChainError as exc:
            self.get_logger().error(f"{self._description_topic} refused: {exc}")

    def _on_joints(self, msg: JointState) -> None:
        chain = self._chain
        if chain is None:
            return
        try:
            q = joints_from_state(list(msg.name), list(msg.position), chain.joint_names)
        except MotionError as exc:
            self.get_logger().warning(f"ignoring {self._joint_topic}: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self._joints = (time.monotonic(), q)
        self._tcp_pub.publish(matrix_to_pose_stamped(chain.forward(q), contract.LWR_BASE, msg.header.stamp))

    def _current(self) -> tuple[ArmChain, np.ndarray]:
        """The chain and the latest joints; MotionError when either is missing or old."""
        with self._lock:
            chain, joints = self._chain, self._joints
        if chain is None:
            raise MotionError(f"robot failed: no robot model yet (waiting for the URDF on {self._description_topic})")
        limit = float(self.get_parameter("joint_state_timeout").value)
        if joints is None or time.monotonic() - joints[0] > limit:
            age = "none received" if joints is None else f"the last {time.monotonic() - joints[0]:.1f} s ago"
            raise MotionError(f"robot failed: no {self._joint_topic} of the arm within {limit:g} s ({age})")
        return chain, joints[1]

    # ------------------------------------------------------------------ reach and claim

    def _check_reach(self, request, response):
        """IK from the current joints for every pose, no motion; each pose's failure is its answer."""
        n = len(request.poses)
        try:
            if n > MAX_REACH_POSES:
                raise MotionError(f"invalid request: {n} poses, at most {MAX_REACH_POSES} per request")
            chain, q_seed = self._current()
        except MotionError as exc:
            response.reachable, response.messages = [False] * n, [str(exc)] * n
            response.joint_margin_deg = response.residual_mm = [math.nan] * n
            return response
        margin = float(self.get_parameter("ik_limit_margin_deg").value)
        for i, pose in enumerate(request.poses):
            try:
                reach = chain.reach(pose_msg_to_matrix(pose, f"poses[{i}]"), q_seed, limit_margin_deg=margin)
                answer = (reach.reachable, reach.joint_margin_deg, reach.residual_mm, reach.message)
            except se3.PoseError as exc:
                answer = (False, math.nan, math.nan, f"invalid pose: {exc}")
            response.reachable.append(answer[0])
            response.joint_margin_deg.append(float(answer[1]))
            response.residual_mm.append(float(answer[2]))
            response.messages.append(answer[3])
        return response

    def _claim_arm(self, request, response):
        """Take, renew or give up the claim on the arm (:mod:`targeting_core.arm_claim`)."""
        with self._lock:
            ask = self._claim.release if request.release else self._claim.claim
            answer = ask(request.owner, time.monotonic())
        response.granted, response.holder, response.message = answer.granted, answer.holder, answer.message
        response.lease_s = self._claim.lease_s
        if not answer.granted:
            self.get_logger().warning(f"claim_arm refused: {answer.message}")
        return response

    def _take_arm(self, owner: str) -> str:
        """'' when a motion of ``owner`` may start now (it is then busy), else why not."""
        with self._lock:
            if refusal := self._claim.refusal(owner, time.monotonic()):
                return refusal
            if self._busy:
                return "busy: another motion is running; goal rejected"
            self._busy = True
        return ""

    # ------------------------------------------------------------------ MoveToPose

    def _result(self, status: int, message: str, q=None, ik=None, duration: float = 0.0):
        result = Result(status=status, message=message, duration=float(duration))
        chain = self._chain
        if q is None and self._joints is not None:
            q = self._joints[1]
        if q is not None and chain is not None:
            result.final_joint_positions = [float(v) for v in q]
            result.final_tcp_pose = matrix_to_pose_stamped(chain.forward(q), contract.LWR_BASE,
                                                           self.get_clock().now().to_msg())
        if ik is not None and math.isfinite(ik.translation_residual_mm):
            result.ik_residual_translation_mm = float(ik.translation_residual_mm)
            result.ik_residual_rotation_deg = float(ik.rotation_residual_deg)
        return result

    def _fail(self, goal_handle, status: int, message: str, ik=None):
        self.get_logger().warning(f"move_to_pose: {message}")
        goal_handle.abort()
        return self._result(status, message, ik=ik)

    def _failure_result(self, message: str):
        """A goal that raised: aborted, CANCELED (MoveToPose has no FAILED), never REACHED."""
        return self._result(Result.CANCELED, f"{message}; the trajectory was stopped")

    def _execute(self, goal_handle):
        goal = goal_handle.request
        try:
            target = pose_stamped_to_matrix(goal.target, expected_frame=contract.LWR_BASE, name="target")
            if problem := duration_problem(goal.duration_scale, 1.0, 0.0, math.inf):
                raise se3.PoseError(problem)
        except se3.PoseError as exc:
            return self._fail(goal_handle, Result.INVALID_GOAL, f"invalid goal: {exc}")
        if refusal := self._take_arm(goal.owner):
            return self._fail(goal_handle, Result.BUSY, refusal)
        try:
            return self._move(goal_handle, target, goal.duration_scale)
        finally:
            with self._lock:
                self._busy = False

    def _move(self, goal_handle, target: np.ndarray, duration_scale: float):
        param = lambda name: float(self.get_parameter(name).value)  # noqa: E731
        try:
            chain, q_start = self._current()
        except MotionError as exc:
            return self._fail(goal_handle, Result.CANCELED, str(exc))
        ik = chain.inverse(target, q_start, limit_margin_deg=param("ik_limit_margin_deg"))
        if not ik.success:
            status = Result.JOINT_LIMITS if ik.status == IkStatus.JOINT_LIMITS else Result.UNREACHABLE
            return self._fail(goal_handle, status, f"{ik.status}: {ik.reason}", ik)
        real_s = motion_duration(q_start, ik.q, chain.velocity_limits, param("velocity_scaling"),
                                 param("min_motion_duration"))
        if problem := duration_problem(duration_scale, param("time_scale"), real_s, param("max_motion_duration")):
            return self._fail(goal_handle, Result.INVALID_GOAL, f"invalid goal: {problem}", ik)
        duration = (duration_scale or param("time_scale")) * real_s
        if duration <= 0.0:  # already there: nothing to send
            goal_handle.succeed()
            return self._result(Result.REACHED, "reached (already at the target)", q_start, ik)
        if not self._trajectory.wait_for_server(timeout_sec=param("controller_timeout")):
            return self._fail(goal_handle, Result.CANCELED,
                              f"robot failed: controller {self._action_name} is not available", ik)
        return self._follow(goal_handle, chain, self._trajectory_goal(chain, q_start, ik.q, duration), ik, duration)

    def _trajectory_goal(self, chain: ArmChain, q_start, q_goal, duration: float):
        path = quintic_path(q_start, q_goal, duration)
        points = [JointTrajectoryPoint(positions=p.tolist(), velocities=v.tolist(), accelerations=a.tolist(),
                                       time_from_start=_duration(t))
                  for t, p, v, a in zip(path.times, path.positions, path.velocities, path.accelerations, strict=True)]
        tolerance = float(self.get_parameter("goal_tolerance_rad").value)
        return FollowJointTrajectory.Goal(
            trajectory=JointTrajectory(joint_names=list(chain.joint_names), points=points),
            goal_tolerance=[JointTolerance(name=n, position=tolerance) for n in chain.joint_names] if tolerance else [],
            goal_time_tolerance=_duration(float(self.get_parameter("goal_time_tolerance").value)))

    def _forwarder(self, goal_handle, chain: ArmChain, duration: float):
        """A FollowJointTrajectory feedback callback that forwards it as MoveToPose feedback, at
        most ``feedback_rate`` per second: progress from the desired point's time."""
        period = 1.0 / float(self.get_parameter("feedback_rate").value)
        last_feedback = [0.0]

        def forward(message) -> None:
            now = time.monotonic()
            if now - last_feedback[0] < period:
                return
            last_feedback[0] = now
            fb = message.feedback
            elapsed = fb.desired.time_from_start.sec + fb.desired.time_from_start.nanosec * 1e-9
            try:
                q = joints_from_state(list(fb.joint_names), list(fb.actual.positions), chain.joint_names)
            except MotionError:
                return  # a feedback without the chain's joints says nothing the client can use
            goal_handle.publish_feedback(MoveToPose.Feedback(
                progress=min(1.0, max(0.0, elapsed / duration)), joint_positions=q.tolist(),
                time_remaining=max(0.0, duration - elapsed)))

        return forward

    def _follow(self, goal_handle, chain: ArmChain, trajectory_goal, ik, duration: float):
        """Send the path to the controller and wait for its end, forwarding feedback and cancel;
        a controller that refuses, fails or vanishes ends the goal CANCELED with its reason."""
        started = time.monotonic()
        forward = self._forwarder(goal_handle, chain, duration)
        answer_s = float(self.get_parameter("controller_timeout").value)
        sent = self._trajectory.send_goal_async(trajectory_goal, feedback_callback=forward)
        handle = self._wait(sent, goal_handle, answer_s, None)
        if isinstance(handle, str):
            # Canceled or unanswered before the controller accepted: stop what it may still accept.
            if self._trajectory.wait(sent, CANCEL_WAIT_S) and sent.result().accepted:
                self._stop(sent.result())
            if handle == "canceled":
                goal_handle.canceled()
                return self._result(Result.CANCELED, "canceled before the motion started", ik=ik)
            return self._fail(goal_handle, Result.CANCELED, handle, ik)
        if not handle.accepted:
            return self._fail(goal_handle, Result.CANCELED,
                              f"robot failed: controller {self._action_name} rejected the trajectory", ik)
        timeout = duration + float(self.get_parameter("goal_time_tolerance").value) + answer_s
        response = self._wait(handle.get_result_async(), goal_handle, timeout, handle)
        elapsed = time.monotonic() - started
        if isinstance(response, str):
            if response == "canceled":
                goal_handle.canceled()
                return self._result(Result.CANCELED, f"canceled after {elapsed:.3f} s of {duration:.3f} s; the arm "
                                    "stopped where it was", ik=ik, duration=elapsed)
            return self._fail(goal_handle, Result.CANCELED, response, ik)
        code, reason = response.result.error_code, response.result.error_string
        if code != FollowJointTrajectory.Result.SUCCESSFUL:
            return self._fail(goal_handle, Result.CANCELED, controller_failure(self._action_name, code, reason), ik)
        goal_handle.succeed()
        return self._result(Result.REACHED, f"reached (IK residual {ik.translation_residual_mm:.2e} mm / "
                            f"{ik.rotation_residual_deg:.2e} deg)", ik.q, ik, duration)

    def _wait(self, future, goal_handle, timeout: float, trajectory_handle):
        """The future's result, or why there is none: 'canceled' (the client canceled; the
        trajectory was canceled too), the controller lost (its action unseen for
        ``controller_timeout``, or the arm's joint states silent for ``joint_state_timeout``:
        a killed controller stays on the graph for the middleware's lease, seconds), or no
        answer within ``timeout`` (the trajectory is then canceled)."""
        deadline = time.monotonic() + timeout
        gone_since = None
        while not self._trajectory.wait(future, 0.005):
            now = time.monotonic()
            if goal_handle.is_cancel_requested or not self.context.ok():
                self._stop(trajectory_handle)
                return "canceled"
            gone_since = None if self._trajectory.server_is_ready() else gone_since or now
            if lost := self._lost(now, gone_since):
                if trajectory_handle is not None:
                    trajectory_handle.cancel_goal_async()  # in case it still runs; no answer awaited
                return f"robot failed: controller {self._action_name} lost during the motion: {lost}"
            if now > deadline:
                self._stop(trajectory_handle)
                return (f"robot failed: controller {self._action_name}: no answer within {timeout:.2f} s; "
                        "trajectory canceled")
        return future.result()

    def _lost(self, now: float, gone_since: float | None) -> str:
        """Why the controller counts as lost at ``now`` ('' while it does not)."""
        gone_limit = float(self.get_parameter("controller_timeout").value)
        if gone_since is not None and now - gone_since > gone_limit:
            return f"its action unseen for {now - gone_since:.2f} s"
        with self._lock:
            last = self._joints[0] if self._joints is not None else now
        if now - last > float(self.get_parameter("joint_state_timeout").value):
            return f"no {self._joint_topic} for {now - last:.2f} s"
        return ""

    def _stop(self, trajectory_handle) -> None:
        """Cancel the controller's trajectory (the arm stops) and wait for it to confirm."""
        if trajectory_handle is not None:
            self._trajectory.wait(trajectory_handle.cancel_goal_async(), CANCEL_WAIT_S)
            self._trajectory.wait(trajectory_handle.get_result_async(), CANCEL_WAIT_S)


def _absolute_name(param, name: str) -> str:
    """The value of the parameter ``name``, which must be an absolute ROS name."""
    value = str(param(name))
    if not value.startswith("/") or " " in value:
        raise ValueError(f"{name} must be an absolute ROS name, got {value!r}")
    return value


def _duration(seconds: float) -> Duration:
    nanoseconds = round(seconds * 1e9)
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def main(args=None) -> None:
    run_node(RobotBridgeNode, args, num_threads=6, startup_errors=(ValueError, OSError))


if __name__ == "__main__":
    main()
