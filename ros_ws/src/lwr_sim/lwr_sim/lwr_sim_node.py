"""The ``/lwr_sim`` node: a simulated KUKA LWR 4+ that is as inaccurate as a real one.

It serves ``/lwr/move_to_pose`` (IK on the nominal model, then a quintic joint trajectory) and
FollowJointTrajectory (:mod:`lwr_sim.ros_trajectory_server`; the two share the one motion),
and publishes ``/joint_states``, ``/lwr/tcp_pose`` (nominal FK: what the robot believes) and
``/lwr/ground_truth/tcp_pose`` (FK of the true model with its kinematic errors and the
per-motion repeatability scatter: for the tracker simulation and evaluation only).
With ``serve_pose_interface`` false it is an arm behind a standard controller only: no
MoveToPose, CheckReach, ClaimArm or ``/lwr/tcp_pose`` (robot_bridge serves those over its
FollowJointTrajectory); the trajectory action, joint states, URDF and ground truth stay.
All kinematics live in :mod:`lwr_sim.kinematics`; this file is the ROS adapter.
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from lwr_sim import ros_trajectory_server, urdf_tree
from lwr_sim.kinematics import (
    JOINT_NAMES,
    READY,
    IkStatus,
    LwrKinematics,
    default_urdf_path,
    sample_kinematic_errors,
)
from lwr_sim.trajectory import (
    MAX_MOTION_DURATION_S,
    MIN_TIME_SCALE,
    QuinticTrajectory,
    duration_scale_problem,
    motion_duration,
    scaled_duration_problem,
)
from targeting_core import contract, se3
from targeting_core.arm_claim import ArmClaim
from targeting_core.ros_actions import REQUEST_QOS, PromptActionServer
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_msg_to_matrix, pose_stamped_to_matrix
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import StaticTransforms, TransformBroadcaster, fill_transform, transform_stamped
from targeting_interfaces.action import MoveToPose
from targeting_interfaces.srv import CheckReach, ClaimArm

Result = MoveToPose.Result

MAX_REACH_POSES = 1000
"""Most poses one /lwr/check_reach request may ask about (about 1 ms of IK each)."""

PARAMETERS = (
    Param("time_scale", 1.0,
          "Motion time multiplier: 1.0 = real time (a correction takes about 3 s), tests use ~0.01",
          MIN_TIME_SCALE, 100.0),
    Param("joint_state_rate", 100.0, f"Rate of {contract.JOINT_STATES} [Hz]", 1.0, 1000.0, read_only=True),
    Param("tcp_pose_rate", 100.0,
          f"Rate of {contract.LWR_TCP_POSE} and {contract.LWR_GROUND_TRUTH_TCP_POSE} [Hz]", 1.0, 1000.0,
          read_only=True),
    Param("feedback_rate", 20.0, "Rate of MoveToPose feedback [Hz]", 0.1, 1000.0),
    Param("initial_joint_positions", READY.tolist(),
          "Start configuration lwr_joint_1..7 [rad] (default: the ready pose, flange "
          "at (0.550, 0, 0.451) m pointing down)", read_only=True),
    Param("velocity_scaling", 0.2, "Fraction of the joint speed limits a motion may use", 0.01, 1.0),
    Param("min_motion_duration", 3.0, "Shortest motion [s] in real time, before time_scale", 0.0, 60.0),
    Param("max_motion_duration", MAX_MOTION_DURATION_S,
          "Longest motion a goal may ask for, after duration_scale or time_scale [s]; longer ones are "
          "INVALID_GOAL", 1.0, 86400.0),
    Param("ik_limit_margin_deg", 1.0, "IK solutions stay this far inside the joint limits [deg]", 0.0, 20.0),
    Param("claim_lease_s", 3.0, f"A claim on the arm ({contract.LWR_CLAIM_ARM}) lapses this long after its last "
          "renewal [s]", 0.1, 60.0, read_only=True),
    Param("kinematic_error.seed", 7, "Seed of the true robot's kinematic errors", 0, 2**31 - 1, read_only=True),
    Param("kinematic_error.position_mm", 1.18,
          "Median true-vs-nominal flange position error over the workspace [mm] (0 and 0: perfect robot)",
          0.0, 100.0, read_only=True),
    Param("kinematic_error.orientation_deg", 0.95,
          "Median true-vs-nominal flange orientation error over the workspace [deg]", 0.0, 10.0, read_only=True),
    Param("repeatability_mm", 0.05,
          "Flange scatter of every executed motion, about 3 sigma per axis [mm] (LWR 4+: 0.05)", 0.0, 10.0),
    Param("repeatability_seed", 11, "Seed of the repeatability scatter (-1: different on every start)",
          read_only=True),
    Param("urdf_path", "", "URDF of the robot ('' = the installed share/lwr_sim/urdf/lwr4plus.urdf)",
          read_only=True),
    Param("serve_pose_interface", True,
          f"Serve {contract.MOVE_TO_POSE}, {contract.CHECK_REACH}, {contract.LWR_CLAIM_ARM} and publish "
          f"{contract.LWR_TCP_POSE} (false: robot_bridge serves them over {contract.LWR_FOLLOW_JOINT_TRAJECTORY})",
          read_only=True),
)


class LwrSimNode(Node):
    """Simulated LWR 4+: one motion at a time, state published at fixed rates."""

    def __init__(self, **kwargs) -> None:
        super().__init__("lwr_sim", **kwargs)
        declare_parameters(self, PARAMETERS + ros_trajectory_server.PARAMETERS)
        param = lambda name: self.get_parameter(name).value  # noqa: E731

        urdf = param("urdf_path") or None
        # The tree first: a URDF that does not parse ends the start with the XML's reason.
        self._tree = urdf_tree.load(urdf or default_urdf_path())
        self._nominal = LwrKinematics.nominal(urdf)
        errors = sample_kinematic_errors(int(param("kinematic_error.seed")),
                                         float(param("kinematic_error.position_mm")),
                                         float(param("kinematic_error.orientation_deg")), urdf)
        self._true = LwrKinematics(self._nominal.urdf_path, errors)
        self.get_logger().info(f"URDF {self._nominal.urdf_path}")
        self.get_logger().info(f"true-robot kinematic errors: {json.dumps(errors.describe())}")

        q0 = np.asarray(param("initial_joint_positions"), dtype=float)
        if q0.shape != (7,) or not np.all(np.isfinite(q0)) or not self._nominal.within_limits(q0):
            raise ValueError(f"initial_joint_positions must be 7 finite angles within the joint limits "
                             f"[rad], got {q0.tolist()}")
        seed = int(param("repeatability_seed"))
        self._rng = np.random.default_rng(None if seed < 0 else seed)

        # Motion state, guarded by _lock. The joints are a function of time while a trajectory
        # runs; _scatter_* are the repeatability joint offsets of the true arm, blended along
        # the trajectory from the previous motion's to this motion's. _last_good is the last
        # state computed, where a motion whose state cannot be computed stops (_fault says why).
        self._lock = threading.Lock()
        self._q_hold = q0.copy()
        self._trajectory: QuinticTrajectory | None = None
        self._t0 = 0.0
        self._scatter_from = self._scatter_to = self._true.repeatability_offset(
            q0, float(param("repeatability_mm")), self._rng)
        self._last_good = (self._q_hold.copy(), self._scatter_to)
        self._fault: str | None = None
        self._busy = False
        self._claim = ArmClaim(float(param("claim_lease_s")))

        self._joint_pub = self.create_publisher(JointState, contract.JOINT_STATES,
                                                topic_qos(contract.JOINT_STATES))
        serve_pose_interface = bool(param("serve_pose_interface"))
        self._tcp_pub = (self.create_publisher(PoseStamped, contract.LWR_TCP_POSE, topic_qos(contract.LWR_TCP_POSE))
                         if serve_pose_interface else None)
        self._truth_pub = self.create_publisher(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE,
                                                topic_qos(contract.LWR_GROUND_TRUTH_TCP_POSE))
        # The links in the tree (docs/design.md §9): the URDF as the model, fixed joints once,
        # moving joints with every joint state (the nominal model: what the robot believes).
        self._description_pub = self.create_publisher(String, contract.ROBOT_DESCRIPTION,
                                                      topic_qos(contract.ROBOT_DESCRIPTION))
        self._description_pub.publish(String(data=self._tree.text))
        self._tf_static = StaticTransforms(self)
        self._tf_static.set_many(transform_stamped(parent, child, pose, self.get_clock().now().to_msg())
                                 for parent, child, pose in self._tree.fixed_transforms())
        self._tf = TransformBroadcaster(self)
        self._link_msgs = [transform_stamped(j.parent, j.child, np.eye(4)) for j in self._tree.moving]
        # State is published from a dedicated thread on absolute deadlines rather than by
        # executor timers: steadier rates and less CPU than rclpy's executor wake-ups.
        self._periods = (1.0 / float(param("joint_state_rate")), 1.0 / float(param("tcp_pose_rate")))
        self._stopping = threading.Event()
        self._publisher_thread = threading.Thread(target=self._publish_loop, name="lwr_sim_state",
                                                  daemon=True)
        if serve_pose_interface:
            self._serve_pose_interface()
        self._trajectory_server = ros_trajectory_server.TrajectoryServer(self)
        self._publisher_thread.start()
        ready = self._nominal.forward(q0)
        served = (f"actions {contract.MOVE_TO_POSE}, {contract.LWR_FOLLOW_JOINT_TRAJECTORY}, service "
                  f"{contract.CHECK_REACH}, {contract.LWR_CLAIM_ARM}" if serve_pose_interface else
                  f"action {contract.LWR_FOLLOW_JOINT_TRAJECTORY} only (serve_pose_interface false)")
        self.get_logger().info(
            f"ready: {served}; "
            f"flange at "
            f"{np.round(ready[:3, 3] * 1e3, 2).tolist()} mm (nominal), "
            f"{np.round(self._true.forward(q0)[:3, 3] * 1e3, 2).tolist()} mm (true)")

    def _serve_pose_interface(self) -> None:
        """The project's own robot interface: MoveToPose, CheckReach, ClaimArm."""
        self._server = PromptActionServer(
            self, MoveToPose, contract.MOVE_TO_POSE, execute_callback=self._execute,
            goal_callback=self._on_goal, cancel_callback=self._on_cancel,
            handle_accepted_callback=self._on_accepted, callback_group=ReentrantCallbackGroup(),
            result_timeout=10, failure_result=self._failure_result)
        self.create_service(CheckReach, contract.CHECK_REACH, self._check_reach, qos_profile=REQUEST_QOS,
                            callback_group=ReentrantCallbackGroup())
        self.create_service(ClaimArm, contract.LWR_CLAIM_ARM, self._claim_arm, qos_profile=REQUEST_QOS,
                            callback_group=ReentrantCallbackGroup())

    # ------------------------------------------------------------------ state

    def _state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Current joints, joint velocities and the true arm's scatter offsets."""
        with self._lock:
            return self._state_locked(time.monotonic())

    def _state_locked(self, now: float):
        if self._trajectory is None:
            return self._q_hold.copy(), np.zeros(7), self._scatter_to
        t = now - self._t0
        try:
            q, qd, _ = self._trajectory.sample(t)
            s, _, _ = self._trajectory.phase(t)
            scatter = self._scatter_from + s * (self._scatter_to - self._scatter_from)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(scatter))):
                raise FloatingPointError("joint state not finite")
        except Exception as exc:  # noqa: BLE001 - whatever broke, the arm stops and the state stays published
            self._halt_locked(f"the motion's state at t = {t:.3f} s failed: {type(exc).__name__}: {exc}")
            return self._q_hold.copy(), np.zeros(7), self._scatter_to
        self._last_good = (q, scatter)
        return q, qd, scatter

    def _halt_locked(self, reason: str) -> bool:
        """Stop a running motion at the last state computed, recording ``reason`` for its goal;
        returns whether a motion was stopped (caller holds the lock)."""
        if self._trajectory is None:
            return False
        q, scatter = self._last_good
        self._trajectory = None
        self._q_hold = q.copy()
        self._scatter_from = self._scatter_to = scatter
        self._fault = reason
        self.get_logger().error(f"{reason}; the arm stopped where it was")
        return True

    def _stop(self) -> np.ndarray:
        """Stop where the arm is now (cancel, shutdown); returns the joints."""
        with self._lock:
            q, _, scatter = self._state_locked(time.monotonic())
            self._trajectory = None
            self._q_hold = q
            self._scatter_from = self._scatter_to = scatter
            return q.copy()

    def _publish_loop(self) -> None:
        """Publish joints and poses at their rates until :meth:`destroy_node`. A deadline
        missed by more than a period is dropped, not caught up. A publication that fails
        stops the arm (it would move unobserved) and the loop goes on."""
        publishers = (self._publish_joints, self._publish_poses)
        deadlines = [time.monotonic()] * 2
        while not self._stopping.is_set():
            now = time.monotonic()
            for i, publish in enumerate(publishers):
                if now >= deadlines[i]:
                    try:
                        publish()
                    except Exception as exc:  # noqa: BLE001 - the state must keep flowing
                        if self._stopping.is_set() or not self.context.ok():
                            return  # shutdown races: stop quietly
                        reason = f"publishing the state failed: {type(exc).__name__}: {exc}"
                        with self._lock:
                            halted = self._halt_locked(reason)
                        if not halted:
                            self.get_logger().error(reason, throttle_duration_sec=5.0)
                    deadlines[i] += self._periods[i]
                    if deadlines[i] < now - self._periods[i]:
                        deadlines[i] = now + self._periods[i]
            self._stopping.wait(max(0.0, min(deadlines) - time.monotonic()))

    def destroy_node(self) -> None:
        self._stopping.set()
        if self._publisher_thread.is_alive():
            self._publisher_thread.join(timeout=2.0)
        super().destroy_node()

    def _publish_joints(self) -> None:
        q, qd, _ = self._state()
        msg = JointState(name=list(JOINT_NAMES), position=q.tolist(), velocity=qd.tolist())
        msg.header.stamp = self.get_clock().now().to_msg()
        self._joint_pub.publish(msg)
        links = self._tree.joint_transforms(dict(zip(JOINT_NAMES, msg.position, strict=True)))
        self._tf.send([fill_transform(link, pose, msg.header.stamp)
                       for link, (_, _, pose) in zip(self._link_msgs, links, strict=True)])

    def _publish_poses(self) -> None:
        q, _, scatter = self._state()
        stamp = self.get_clock().now().to_msg()
        if self._tcp_pub is not None:
            self._tcp_pub.publish(matrix_to_pose_stamped(self._nominal.forward(q), contract.LWR_BASE, stamp))
        self._truth_pub.publish(matrix_to_pose_stamped(self._true.forward(q + scatter), contract.LWR_BASE, stamp))

    # ------------------------------------------------------------------ reach

    def _check_reach(self, request, response):
        """IK on the nominal model from the current joints for every pose, no motion; a pose
        that is not a rigid transform is unreachable with the reason."""
        poses = list(request.poses)
        response.reachable, response.joint_margin_deg, response.residual_mm, response.messages = [], [], [], []
        if len(poses) > MAX_REACH_POSES:
            message = f"invalid request: {len(poses)} poses, at most {MAX_REACH_POSES} per request"
            self.get_logger().warning(f"check_reach: {message}")
            response.reachable = [False] * len(poses)
            response.joint_margin_deg = response.residual_mm = [math.nan] * len(poses)
            response.messages = [message] * len(poses)
            return response
        q_seed = self._state()[0]
        margin = float(self.get_parameter("ik_limit_margin_deg").value)
        for i, pose in enumerate(poses):
            try:
                reach = self._nominal.reach(pose_msg_to_matrix(pose, f"poses[{i}]"), q_seed, limit_margin_deg=margin)
            except se3.PoseError as exc:
                reach = None
                message = f"invalid pose: {exc}"
            except Exception as exc:  # noqa: BLE001 - one pose's failure is its answer, never the node's
                reach = None
                message = f"internal error: {type(exc).__name__}: {exc}"
                self.get_logger().error(f"check_reach poses[{i}]: {message}")
            if reach is None:
                response.reachable.append(False)
                response.joint_margin_deg.append(math.nan)
                response.residual_mm.append(math.nan)
                response.messages.append(message)
                continue
            response.reachable.append(reach.reachable)
            response.joint_margin_deg.append(float(reach.joint_margin_deg))
            response.residual_mm.append(float(reach.residual_mm))
            response.messages.append(reach.message)
        return response

    # ------------------------------------------------------------------ claim

    def _claim_arm(self, request, response):
        """Take, renew or give up the claim on the arm (:mod:`targeting_core.arm_claim`)."""
        with self._lock:
            now = time.monotonic()
            self._log_lapsed_claim(now)
            claim = self._claim.release if request.release else self._claim.claim
            answer = claim(request.owner, now)
        response.granted, response.holder, response.message = answer.granted, answer.holder, answer.message
        response.lease_s = self._claim.lease_s
        if not answer.granted:
            self.get_logger().warning(f"claim_arm: {'release' if request.release else 'claim'} refused: "
                                      f"{answer.message}")
        elif answer.message != "renewed":
            self.get_logger().info(f"claim_arm: {answer.message}")
        return response

    def _log_lapsed_claim(self, now: float) -> None:
        """Say so when a claim ran out without its holder renewing it (caller holds the lock)."""
        if lapsed := self._claim.expired_holder(now):
            self.get_logger().warning(f"claim_arm: the claim of {lapsed} lapsed: no renewal within "
                                      f"{self._claim.lease_s:g} s")

    def _take_arm(self, owner: str) -> str:
        """Start a motion for ``owner``: '' when it may run, else why not (claimed, busy)."""
        with self._lock:
            now = time.monotonic()
            self._log_lapsed_claim(now)
            if refusal := self._claim.refusal(owner, now):
                return refusal
            if self._busy:
                return "busy: another motion is running; goal rejected"
            self._busy = True
        return ""

    # ------------------------------------------------------------------ action

    def _on_goal(self, goal_request) -> GoalResponse:
        # Every goal is accepted so that malformed, concurrent or foreign ones end with a status
        # and a message saying why (INVALID_GOAL, BUSY), which a plain rejection cannot carry;
        # those end at once, so a burst of goals holds no executor thread for long.
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        goal_handle.execute()

    def _on_cancel(self, goal_handle) -> CancelResponse:
        self.get_logger().info("cancel requested: stopping the arm where it is")
        return CancelResponse.ACCEPT

    def _result(self, status: int, message: str, q: np.ndarray, ik=None, duration: float = 0.0):
        result = Result(status=status, message=message, final_joint_positions=[float(v) for v in q],
                        duration=float(duration))
        result.final_tcp_pose = matrix_to_pose_stamped(self._nominal.forward(q), contract.LWR_BASE,
                                                       self.get_clock().now().to_msg())
        if ik is not None and math.isfinite(ik.translation_residual_mm):
            result.ik_residual_translation_mm = float(ik.translation_residual_mm)
            result.ik_residual_rotation_deg = float(ik.rotation_residual_deg)
        return result

    def _fail(self, goal_handle, status: int, message: str, q=None, ik=None):
        self.get_logger().warning(f"move_to_pose: {message}")
        goal_handle.abort()
        return self._result(status, message, self._state()[0] if q is None else q, ik)

    def _failure_result(self, message: str):
        """The result of a goal that raised (PromptActionServer's guard, ``message`` starts
        "internal error"): its motion was stopped. MoveToPose has no FAILED status (the
        interface is frozen): CANCELED with the goal aborted, never REACHED."""
        return Result(status=Result.CANCELED, message=f"{message}; the arm holds where it is",
                      final_joint_positions=[float(v) for v in self._state()[0]])

    def _execute(self, goal_handle):
        goal = goal_handle.request
        try:
            base_T_tcp_target = pose_stamped_to_matrix(goal.target, expected_frame=contract.LWR_BASE, name="target")
            problem = duration_scale_problem(goal.duration_scale,
                                             float(self.get_parameter("min_motion_duration").value),
                                             float(self.get_parameter("max_motion_duration").value))
            if problem:
                raise se3.PoseError(problem)
        except se3.PoseError as exc:
            return self._fail(goal_handle, Result.INVALID_GOAL, f"invalid goal: {exc}")
        if refusal := self._take_arm(goal.owner):
            return self._fail(goal_handle, Result.BUSY, refusal)
        try:
            return self._move(goal_handle, base_T_tcp_target, goal.duration_scale)
        except BaseException:
            self._stop()  # the goal failed: its motion must not run on unattended
            raise
        finally:
            with self._lock:
                self._busy = False

    def _move(self, goal_handle, base_T_tcp_target: np.ndarray, duration_scale: float):
        param = lambda name: self.get_parameter(name).value  # noqa: E731
        q_start = self._state()[0]
        ik = self._nominal.inverse(base_T_tcp_target, q_start,
                                   limit_margin_deg=float(param("ik_limit_margin_deg")))
        if not ik.success:
            status = Result.JOINT_LIMITS if ik.status == IkStatus.JOINT_LIMITS else Result.UNREACHABLE
            return self._fail(goal_handle, status, f"{ik.status}: {ik.reason}", q_start, ik)

        scale = duration_scale if duration_scale > 0.0 else float(param("time_scale"))
        real_duration = motion_duration(q_start, ik.q, self._nominal.velocity_limits,
                                        float(param("velocity_scaling")), float(param("min_motion_duration")))
        too_long = scaled_duration_problem(scale, real_duration, float(param("max_motion_duration")),
                                           "duration_scale" if duration_scale > 0.0 else "time_scale")
        if too_long:
            return self._fail(goal_handle, Result.INVALID_GOAL, f"invalid goal: {too_long}", q_start, ik)
        duration = scale * real_duration
        scatter = self._true.repeatability_offset(ik.q, float(param("repeatability_mm")), self._rng)
        trajectory = QuinticTrajectory(q_start, ik.q, duration)
        with self._lock:
            q_now, _, self._scatter_from = self._state_locked(time.monotonic())
            self._last_good = (q_now, self._scatter_from)
            self._scatter_to = scatter
            self._trajectory = trajectory
            self._fault = None
            self._t0 = time.monotonic()
            t0 = self._t0
        self.get_logger().info(f"moving: {duration:.3f} s, max joint change "
                               f"{math.degrees(np.max(np.abs(ik.q - q_start))):.2f} deg")

        # Feedback at feedback_rate from one period in (progress 0 says nothing); the end of
        # the motion is the result (rclpy clients drop feedback that arrives after it).
        feedback_period = 1.0 / float(param("feedback_rate"))
        next_feedback = feedback_period
        while True:
            if goal_handle.is_cancel_requested:
                q = self._stop()
                goal_handle.canceled()
                elapsed = time.monotonic() - t0
                self.get_logger().info(f"canceled after {elapsed:.3f} s of {duration:.3f} s")
                return self._result(Result.CANCELED, f"canceled after {elapsed:.3f} s of {duration:.3f} s; "
                                    "the arm stopped where it was", q, ik, elapsed)
            if not self.context.ok():
                q = self._stop()
                goal_handle.abort()
                return self._result(Result.CANCELED, "node shutting down; the arm stopped", q, ik)
            with self._lock:
                fault = self._fault if self._trajectory is None else None
            elapsed = time.monotonic() - t0
            if fault is not None:
                goal_handle.abort()
                return self._result(Result.CANCELED, f"internal error: motion stopped after {elapsed:.3f} s of "
                                    f"{duration:.3f} s: {fault}; the arm stopped where it was", self._state()[0], ik,
                                    elapsed)
            if elapsed >= duration:
                break
            if elapsed >= next_feedback:
                q, _, _ = self._state()
                goal_handle.publish_feedback(MoveToPose.Feedback(
                    progress=trajectory.progress(elapsed), joint_positions=q.tolist(),
                    time_remaining=max(0.0, duration - elapsed)))
                next_feedback = elapsed + feedback_period
            time.sleep(min(0.005, feedback_period, max(0.0, duration - elapsed)))

        with self._lock:
            self._trajectory = None
            self._q_hold = ik.q.copy()
            self._scatter_from = self._scatter_to
        result = self._result(Result.REACHED, f"reached (IK residual {ik.translation_residual_mm:.2e} mm / "
                              f"{ik.rotation_residual_deg:.2e} deg)", ik.q, ik, duration)
        goal_handle.succeed()
        return result


def main(args=None) -> None:
    # UrdfError is a ValueError.
    run_node(LwrSimNode, args, num_threads=6, startup_errors=(ValueError, FileNotFoundError))


if __name__ == "__main__":
    main()
