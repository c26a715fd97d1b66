"""The ``/targeting`` node: the IterativeTargeting action server.

A thin adapter around :func:`targeting_core.loop.run_targeting`: it measures the tool by
averaging fresh tracker poses taken after the robot stopped, moves the robot through
``/lwr/move_to_pose`` and mirrors every iteration onto ``/targeting/iteration`` and every
outcome onto ``/targeting/result`` so that recordings hold the whole history.
"""

from __future__ import annotations

import collections
import math
import threading
import time
import uuid

import numpy as np
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState

from targeting_core import contract, law, se3
from targeting_core.contract import LOCALIZER, LWR_BASE, Status
from targeting_core.loop import Iteration, Outcome, TargetingAborted, ToolFrames, config_from_goal, run_targeting
from targeting_core.measurement import FrameNoise, MeasurementError
from targeting_core.ros_actions import PromptActionServer, SafeActionClient
from targeting_core.ros_conversions import (
    matrix_to_pose_stamped,
    pose_msg_to_matrix,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_interfaces.action import IterativeTargeting, MoveToPose
from targeting_interfaces.msg import DrfStatus, HandEyeCalibration, TargetingIteration, TargetingResult, TrackerStatus

PARAMETERS = (
    Param("calibration_file", "", f"Calibration YAML to use instead of {contract.CALIBRATION_HAND_EYE} ('' = topic)"),
    Param("settle_samples", contract.SETTLE_SAMPLES, "Fewest fresh tool frames in a measurement", 1,
          contract.SAMPLES_LIMIT),
    Param("max_samples", contract.MAX_SAMPLES, "Most fresh tool frames in one measurement before correcting with "
          "what there is", 1, contract.SAMPLES_LIMIT),
    Param("confidence", contract.CONFIDENCE, "Default confidence of the CONVERGED claim", 0.51, 0.9999),
    Param("stopping_rule", "bound", "'bound': CONVERGED when the confidence bounds are within tolerance; 'point': "
          "the paper's rule (settle_samples frames, point estimates), kept for comparison"),
    Param("settle_time", 0.0, "Wait after the robot stopped before sampling [s]", 0.0, 10.0),
    Param("tool_pose_timeout", 2.0, "No fresh tool pose within this ends the goal TOOL_NOT_VISIBLE [s]", 0.01, 60.0),
    Param("still_velocity", 1e-3, "Joint speed below which the robot counts as still [rad/s]", 0.0, 1.0),
    Param("motion_timeout", 60.0, "A motion not finished within this ends the goal ROBOT_FAILED [s]", 0.1, 3600.0),
    Param("robot_state_timeout", 1.0, f"No {contract.JOINT_STATES} for this long ends the goal ROBOT_FAILED [s]", 0.05, 60.0),
    Param("robot_server_timeout", 5.0, f"Wait for the robot ({contract.JOINT_STATES} at a goal's start, "
          f"{contract.MOVE_TO_POSE}) to appear [s]", 0.0, 60.0),
    Param("max_correction_mm", 50.0, "Clamp of one correction's translation [mm]", 0.01, 1000.0),
    Param("max_correction_deg", 20.0, "Clamp of one correction's rotation [deg]", 0.001, 180.0),
    Param("divergence_window", 5, "Consecutive error increases that end the goal DIVERGED", 1, 1000),
    Param("injected_calibration_error_deg", 0.0,
          "Paper's experiment knob: N^theta, the X_hat used is X_hat @ N [deg]", -180.0, 180.0),
    Param("injected_calibration_error_axis", [1.0, 1.0, 1.0],
          "Axis of N in the tool frame (normalised; default the trisectrix)"),
)


class TargetingNode(Node):
    """Iterative targeting action server (one goal at a time)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("targeting", **kwargs)
        declare_parameters(self, PARAMETERS)

        self._lock = threading.Condition()
        self._busy = False
        self._tcp_T_tool_hat: np.ndarray | None = None
        self._calibration_source = ""
        # Tool frames as they arrive, and how many arrived in all (an absolute frame index).
        self._tool_frames: collections.deque[tuple[float, np.ndarray]] = collections.deque(
            maxlen=2 * contract.SAMPLES_LIMIT)
        self._tool_count = 0
        self._next_frame: int | None = None
        self._tool_noise: FrameNoise | None = None
        self._noise_warned = False
        self._tool_status: DrfStatus | None = None
        self._base_T_tcp: tuple[float, np.ndarray] | None = None
        self._joint_speed = math.inf
        self._joint_stamp = 0.0
        self._joint_received = time.monotonic()  # silence counts from the start

        sensors = MutuallyExclusiveCallbackGroup()
        self._actions = ReentrantCallbackGroup()
        inputs = ((PoseStamped, contract.TRACKER_TOOL_POSE, self._on_tool_pose),
                  (TrackerStatus, contract.TRACKER_STATUS, self._on_tracker_status),
                  (PoseStamped, contract.LWR_TCP_POSE, self._on_tcp_pose),
                  (JointState, contract.JOINT_STATES, self._on_joint_state),
                  (HandEyeCalibration, contract.CALIBRATION_HAND_EYE, self._on_calibration))
        for msg_type, topic, callback in inputs:
            self.create_subscription(msg_type, topic, callback, topic_qos(topic), callback_group=sensors)
        # A deeper queue than the contract's 10: a burst of iterations must not drop one.
        self._iteration_pub = self.create_publisher(TargetingIteration, contract.TARGETING_ITERATION, 100)
        self._result_pub = self.create_publisher(TargetingResult, contract.TARGETING_RESULT,
                                                 topic_qos(contract.TARGETING_RESULT))
        self._robot = SafeActionClient(self, MoveToPose, contract.MOVE_TO_POSE, callback_group=self._actions)
        self._server = PromptActionServer(
            self, IterativeTargeting, contract.ITERATIVE_TARGETING,
            execute_callback=self._execute, goal_callback=self._on_goal,
            cancel_callback=self._on_cancel, handle_accepted_callback=self._on_accepted,
            callback_group=self._actions, result_timeout=30,
            failure_result=lambda message: IterativeTargeting.Result(status=Status.ROBOT_FAILED, message=message))

        calibration_file = self.get_parameter("calibration_file").value
        if calibration_file:
            self._load_calibration_file(calibration_file)
        self.get_logger().info(f"ready: action {contract.ITERATIVE_TARGETING}")

    # ------------------------------------------------------------------ inputs

    def _load_calibration_file(self, path: str) -> None:
        try:
            with open(path) as handle:
                data = yaml.safe_load(handle)
            # The calibration node's file (scripts/calibrate --output) nests it under "calibration".
            tcp_T_tool = se3.pose_from_dict(data.get("calibration", data)["tcp_T_tool"])
        except (OSError, ValueError, RecursionError, yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
            # ValueError: se3.PoseError, and UnicodeDecodeError of a file that is not UTF-8
            self.get_logger().error(f"cannot use calibration file {path!r}: {exc}; "
                                    f"waiting for {contract.CALIBRATION_HAND_EYE} instead")
            return
        with self._lock:
            self._tcp_T_tool_hat = tcp_T_tool
            self._calibration_source = f"file {path}"
        self.get_logger().info(f"calibration loaded from {path}")

    def _on_calibration(self, msg: HandEyeCalibration) -> None:
        if self.get_parameter("calibration_file").value and self._tcp_T_tool_hat is not None:
            return
        try:
            tcp_T_tool = pose_msg_to_matrix(msg.tcp_t_tool, "tcp_T_tool")
        except se3.PoseError as exc:
            self.get_logger().error(f"ignoring malformed calibration on {contract.CALIBRATION_HAND_EYE}: {exc}")
            return
        with self._lock:
            self._tcp_T_tool_hat = tcp_T_tool
            self._calibration_source = f"{contract.CALIBRATION_HAND_EYE} ({msg.method}, {msg.sample_count} samples)"
        self.get_logger().info(f"calibration received: {self._calibration_source}")

    def _on_tool_pose(self, msg: PoseStamped) -> None:
        try:
            loc_T_tool = pose_stamped_to_matrix(msg, LOCALIZER, "tool pose")
        except se3.PoseError as exc:
            self.get_logger().warn(f"ignoring tool pose: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self._tool_frames.append((stamp_to_seconds(msg.header.stamp), loc_T_tool))
            self._tool_count += 1
            self._lock.notify_all()

    def _on_tracker_status(self, msg: TrackerStatus) -> None:
        noise = None
        covariance = np.asarray(msg.tool.pose_covariance, dtype=float).reshape(6, 6)
        if msg.tool.visible and np.any(covariance) and msg.frame_rate_hz > 0:
            try:
                noise = FrameNoise(covariance, 1.0 / msg.frame_rate_hz, msg.noise_correlation_time_s,
                                   msg.noise_correlated_fraction)
            except MeasurementError as exc:
                self.get_logger().warn(f"ignoring the tracker's noise figure: {exc}", throttle_duration_sec=5.0)
        with self._lock:
            self._tool_status = msg.tool
            if noise is not None:
                self._tool_noise = noise

    def _on_tcp_pose(self, msg: PoseStamped) -> None:
        try:
            base_T_tcp = pose_stamped_to_matrix(msg, LWR_BASE, "tcp pose")
        except se3.PoseError as exc:
            self.get_logger().warn(f"ignoring robot pose: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self._base_T_tcp = (stamp_to_seconds(msg.header.stamp), base_T_tcp)
            self._lock.notify_all()

    def _on_joint_state(self, msg: JointState) -> None:
        with self._lock:
            self._joint_speed = float(np.max(np.abs(msg.velocity))) if len(msg.velocity) else 0.0
            self._joint_stamp = stamp_to_seconds(msg.header.stamp)
            self._joint_received = time.monotonic()
            self._lock.notify_all()

    # ------------------------------------------------------------------ action callbacks

    def _on_goal(self, goal: IterativeTargeting.Goal) -> GoalResponse:
        with self._lock:
            if self._busy:
                self.get_logger().warn("rejecting goal: another targeting goal is running")
                return GoalResponse.REJECT
            self._busy = True
        return GoalResponse.ACCEPT

    def _on_cancel(self, _handle) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _on_accepted(self, handle) -> None:
        handle.execute()

    def _execute(self, handle) -> IterativeTargeting.Result:
        goal_id = uuid.UUID(bytes=bytes(handle.goal_id.uuid)).hex
        goal = handle.request
        injected_deg = float(self.get_parameter("injected_calibration_error_deg").value)
        axis = np.asarray(self.get_parameter("injected_calibration_error_axis").value, dtype=float)
        try:
            outcome, config = self._run(handle, goal, goal_id, injected_deg, axis)
        except Exception as exc:  # a bug must still end the goal, and the node must go on
            self.get_logger().error(f"targeting goal {goal_id} failed unexpectedly: {exc!r}")
            outcome, config = Outcome(Status.ROBOT_FAILED, f"internal error: {exc!r}"), None
        finally:
            with self._lock:
                self._busy = False

        result = IterativeTargeting.Result(
            status=int(outcome.status), message=outcome.message, iterations=outcome.iterations,
            translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
            translation_error_history_mm=[float(v) for v in outcome.translation_error_history_mm],
            rotation_error_history_deg=[float(v) for v in outcome.rotation_error_history_deg],
            translation_error_bound_mm=outcome.translation_error_bound_mm,
            rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
            samples=outcome.samples, frames=outcome.frames)
        self._publish_result(goal_id, goal, outcome, config, injected_deg, axis)
        summary = f"goal {goal_id[:8]}: {outcome.status.name}: {outcome.message}"
        if outcome.status == Status.CONVERGED:
            self.get_logger().info(summary)
        else:
            self.get_logger().warn(summary)
        if outcome.status == Status.CONVERGED:
            handle.succeed()
        elif outcome.status == Status.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return result

    def _run(self, handle, goal, goal_id: str, injected_deg: float, axis: np.ndarray):
        try:
            min_samples = int(goal.settle_samples) or int(self.get_parameter("settle_samples").value)
            max_samples = int(goal.max_samples) or max(int(self.get_parameter("max_samples").value), min_samples)
            config = config_from_goal(
                goal.translation_tolerance_mm, goal.rotation_tolerance_deg, goal.max_iterations,
                goal.gain, goal.confidence or float(self.get_parameter("confidence").value),
                max_correction_mm=self.get_parameter("max_correction_mm").value,
                max_correction_deg=self.get_parameter("max_correction_deg").value,
                divergence_window=self.get_parameter("divergence_window").value,
                min_samples=min_samples, max_samples=max_samples,
                point_estimate=self._point_estimate_rule())
            loc_T_target = pose_stamped_to_matrix(goal.target, LOCALIZER, "target")
        except TargetingAborted as exc:
            return Outcome(exc.status, exc.message), None
        except se3.PoseError as exc:
            return Outcome(Status.INVALID_GOAL, str(exc)), None
        with self._lock:
            tcp_T_tool_hat, source = self._tcp_T_tool_hat, self._calibration_source
        if tcp_T_tool_hat is None:
            return Outcome(Status.NO_CALIBRATION,
                           "no hand-eye calibration: run scripts/calibrate (or publish "
                           f"{contract.CALIBRATION_HAND_EYE}, or set the calibration_file parameter)"), config
        if injected_deg != 0.0:
            tcp_T_tool_hat = law.inject_calibration_error(tcp_T_tool_hat, injected_deg, axis)
        self.get_logger().info(
            f"goal {goal_id[:8]}: target {np.round(loc_T_target[:3, 3] * 1e3, 2).tolist()} mm, "
            f"tol {config.tolerance_mm} mm / {config.tolerance_deg} deg at {config.confidence:.2%}, "
            f"frames {config.min_samples}..{config.max_samples}, gain {config.gain}, "
            f"calibration from {source}, injected N {injected_deg} deg")

        try:
            self._wait_for_robot(handle)
        except TargetingAborted as exc:
            return Outcome(exc.status, exc.message), config
        state = {"motion_end": 0.0, "measure_time": 0.0, "move_time": 0.0,
                 "motion_duration": 0.0}

        def measure(count: int, fresh: bool) -> ToolFrames:
            started = time.monotonic()
            if fresh:
                state["measure_time"] = 0.0
            frames = self._measure(count, fresh, state["motion_end"], handle)
            state["measure_time"] += time.monotonic() - started
            return frames

        def move(base_T_tcp_next):
            started = time.monotonic()
            state["motion_duration"] = self._move(base_T_tcp_next, handle)
            state["move_time"] = time.monotonic() - started
            state["motion_end"] = self._now()

        def on_iteration(it: Iteration):
            self._publish_iteration(handle, goal_id, goal, it, config, injected_deg, state)
            state["move_time"] = state["motion_duration"] = 0.0

        state["motion_end"] = self._now()
        outcome = run_targeting(loc_T_target, tcp_T_tool_hat, config, measure, move, on_iteration,
                                should_cancel=lambda: handle.is_cancel_requested)
        return outcome, config

    def _point_estimate_rule(self) -> bool:
        rule = self.get_parameter("stopping_rule").value
        if rule not in ("bound", "point"):
            raise TargetingAborted(Status.INVALID_GOAL, f"parameter stopping_rule is {rule!r}: 'bound' or 'point'")
        return rule == "point"

    # ------------------------------------------------------------------ measurement and motion

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _measure(self, count: int, fresh: bool, after: float, handle) -> ToolFrames:
        """``count`` consecutive tool frames: the first ones stamped after the robot settled
        (``fresh``), or the ones that follow the frames taken last."""
        timeout = float(self.get_parameter("tool_pose_timeout").value)
        still = float(self.get_parameter("still_velocity").value)
        settle = float(self.get_parameter("settle_time").value)
        deadline = time.monotonic() + timeout + settle
        with self._lock:
            if fresh:
                # The robot must be still, and its reported pose newer than the end of the motion.
                while not (self._joint_speed <= still and self._joint_stamp >= after
                           and self._base_T_tcp is not None and self._base_T_tcp[0] >= after):
                    self._check_cancel(handle)
                    if time.monotonic() - self._joint_received > 1.0 + timeout:
                        self._check_robot_alive()
                    if time.monotonic() > deadline:
                        raise TargetingAborted(Status.ROBOT_FAILED,
                                               "robot state not received or robot not still "
                                               f"within {timeout + settle:.1f} s (is /lwr_sim running?)")
                    self._lock.wait(timeout=0.05)
                start = max(after, self._base_T_tcp[0]) + settle
                self._next_frame = self._first_frame_after(start)
            base_T_tcp = self._base_T_tcp[1]
            noise = self._tool_noise
            period = noise.frame_period_s if noise is not None else 0.01
            # tool_pose_timeout bounds the wait for the *next* fresh frame, not for the whole
            # batch: a starved tracker that delivers slowly but steadily is still seen.
            deadline = time.monotonic() + timeout + settle + period
            seen = self._tool_count
            while True:
                if self._next_frame is None and fresh:
                    self._next_frame = self._first_frame_after(start)
                first = self._next_frame if self._next_frame is not None else self._tool_count
                available = self._tool_count - first
                if available >= count:
                    break
                self._check_cancel(handle)
                self._lock.wait(timeout=0.05)
                if self._tool_count != seen and available > 0:
                    seen = self._tool_count
                    deadline = time.monotonic() + timeout + period
                if time.monotonic() > deadline:
                    raise TargetingAborted(
                        Status.TOOL_NOT_VISIBLE,
                        f"only {max(available, 0)} of {count} fresh tool frames: none for {timeout:.1f} s; "
                        f"{self._tracker_says()}; the robot holds its pose")
            offset = self._tool_count - len(self._tool_frames)
            if first < offset:
                raise TargetingAborted(Status.TOOL_NOT_VISIBLE, "tool frames arrived faster than they were taken")
            frames = np.stack([self._tool_frames[i - offset][1] for i in range(first, first + count)])
            self._next_frame = first + count
            if noise is None and not self._noise_warned:
                self._noise_warned = True
                self.get_logger().warn("the tracker states no noise figure for the tool: the error bounds rest "
                                       "on the frames' own scatter")
        return ToolFrames(frames, base_T_tcp, noise)

    def _first_frame_after(self, start: float) -> int | None:
        """The absolute index of the first tool frame stamped at or after ``start``, or None
        while none has arrived (caller holds the lock)."""
        offset = self._tool_count - len(self._tool_frames)
        for i in range(len(self._tool_frames) - 1, -1, -1):
            if self._tool_frames[i][0] < start:
                return offset + i + 1 if i + 1 < len(self._tool_frames) else None
        return offset if self._tool_frames else None

    def _tracker_says(self) -> str:
        status = self._tool_status
        if status is None or status.status not in {v.value for v in contract.DrfVisibility}:
            return "no tracker status received"
        return (f"tracker reports tool {contract.DrfVisibility(status.status).name}"
                f" ({status.markers_seen}/{status.markers_total} markers"
                f"{': ' + status.message if status.message else ''})")

    def _check_cancel(self, handle) -> None:
        if handle.is_cancel_requested:
            raise TargetingAborted(Status.CANCELED, "canceled by the client")

    def _check_robot_alive(self) -> None:
        silent = time.monotonic() - self._joint_received
        limit = float(self.get_parameter("robot_state_timeout").value)
        if silent > limit:
            raise TargetingAborted(Status.ROBOT_FAILED,
                                   f"robot silent: no {contract.JOINT_STATES} for {silent:.1f} s (is /lwr_sim running?)")

    def _wait_for_robot(self, handle) -> None:
        """A goal that starts while the robot is silent (restarting, say) waits up to
        robot_server_timeout for its joint states: the silence before the goal is not the robot's
        failure, and the goal goes on as soon as they flow again."""
        limit = float(self.get_parameter("robot_state_timeout").value)
        wait = float(self.get_parameter("robot_server_timeout").value)
        deadline = time.monotonic() + wait
        with self._lock:
            if time.monotonic() - self._joint_received > limit:
                self.get_logger().info(f"robot silent for {time.monotonic() - self._joint_received:.1f} s: "
                                       f"waiting up to {wait:g} s for {contract.JOINT_STATES}")
            while time.monotonic() - self._joint_received > limit:
                self._check_cancel(handle)
                if time.monotonic() > deadline:
                    self._check_robot_alive()
                self._lock.wait(timeout=0.05)

    def _wait_future(self, future, handle, timeout: float, what: str, cancel_robot=None):
        """The result of a robot-client future; checks the robot, the cancel request and the
        timeout every 20 ms meanwhile."""
        deadline = time.monotonic() + timeout
        while not self._robot.wait(future, 0.02):
            self._check_robot_alive()
            if handle.is_cancel_requested:
                if cancel_robot is not None:
                    cancel_robot()
                raise TargetingAborted(Status.CANCELED, "canceled by the client; the robot was stopped")
            if time.monotonic() > deadline:
                raise TargetingAborted(Status.ROBOT_FAILED, f"{what}: no answer within {timeout:.1f} s")
        return future.result()

    def _move(self, base_T_tcp_next: np.ndarray, handle) -> float:
        """Command one motion and wait for it; returns the motion time the robot reported."""
        if not self._robot.wait_for_server(timeout_sec=float(self.get_parameter("robot_server_timeout").value)):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot action server {contract.MOVE_TO_POSE} is not available")
        goal = MoveToPose.Goal(target=matrix_to_pose_stamped(base_T_tcp_next, LWR_BASE, self.get_clock().now().to_msg()))
        motion_timeout = float(self.get_parameter("motion_timeout").value)
        robot_handle = self._wait_future(self._robot.send_goal_async(goal), handle, motion_timeout,
                                         "robot goal")
        if not robot_handle.accepted:
            raise TargetingAborted(Status.ROBOT_FAILED, "the robot rejected the motion goal")

        def cancel_robot():
            self._robot.wait(robot_handle.cancel_goal_async(), 2.0)

        response = self._wait_future(robot_handle.get_result_async(), handle, motion_timeout,
                                     "robot motion", cancel_robot)
        result = response.result
        if response.status != GoalStatus.STATUS_SUCCEEDED or result.status != MoveToPose.Result.REACHED:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot: {result.message or 'motion failed'}")
        return float(result.duration)

    # ------------------------------------------------------------------ outputs

    def _publish_iteration(self, handle, goal_id, goal, it: Iteration, config, injected_deg, timing: dict) -> None:
        stamp = self.get_clock().now().to_msg()
        measured = matrix_to_pose_stamped(it.loc_T_tool, LOCALIZER, stamp)
        reported = matrix_to_pose_stamped(it.base_T_tcp, LWR_BASE, stamp)
        commanded = (matrix_to_pose_stamped(it.base_T_tcp_next, LWR_BASE, stamp)
                     if it.base_T_tcp_next is not None else reported)
        handle.publish_feedback(IterativeTargeting.Feedback(
            iteration=it.index, translation_error_mm=it.translation_error_mm,
            rotation_error_deg=it.rotation_error_deg, measured_tool_pose=measured,
            commanded_tcp_pose=commanded, clamped=it.clamped,
            translation_error_bound_mm=it.bounds.translation_upper_mm,
            rotation_error_bound_deg=it.bounds.rotation_upper_deg, samples=it.samples))
        msg = TargetingIteration(
            goal_id=goal_id, iteration=it.index, translation_error_mm=it.translation_error_mm,
            rotation_error_deg=it.rotation_error_deg, target=goal.target, measured_tool_pose=measured,
            reported_tcp_pose=reported, commanded_tcp_pose=commanded, clamped=it.clamped,
            injected_calibration_error_deg=injected_deg, gain=config.gain,
            tool_samples_spread_mm=it.spread_mm, samples=it.samples,
            translation_error_bound_mm=it.bounds.translation_upper_mm,
            rotation_error_bound_deg=it.bounds.rotation_upper_deg,
            translation_error_lower_mm=it.bounds.translation_lower_mm,
            rotation_error_lower_deg=it.bounds.rotation_lower_deg, confidence=config.confidence,
            measure_time=timing["measure_time"],
            move_time=timing["move_time"], motion_duration=timing["motion_duration"])
        msg.header.stamp = stamp
        msg.header.frame_id = LOCALIZER
        self._iteration_pub.publish(msg)

    def _publish_result(self, goal_id, goal, outcome: Outcome, config, injected_deg, axis) -> None:
        msg = TargetingResult(
            goal_id=goal_id, status=int(outcome.status), status_name=outcome.status.name,
            message=outcome.message, iterations=outcome.iterations,
            translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
            translation_tolerance_mm=config.tolerance_mm if config else goal.translation_tolerance_mm,
            rotation_tolerance_deg=config.tolerance_deg if config else goal.rotation_tolerance_deg,
            gain=config.gain if config else goal.gain, injected_calibration_error_deg=injected_deg,
            injected_calibration_error_axis=[float(v) for v in axis[:3]] if axis.size >= 3 else [0.0] * 3,
            target=goal.target, duration=outcome.duration,
            translation_error_bound_mm=outcome.translation_error_bound_mm,
            rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
            samples=outcome.samples, frames=outcome.frames)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = LOCALIZER
        self._result_pub.publish(msg)


def main(args=None) -> None:
    run_node(TargetingNode, args)


if __name__ == "__main__":
    main()
