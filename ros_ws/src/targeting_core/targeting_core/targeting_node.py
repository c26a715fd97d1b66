"""The ``/targeting`` node: the IterativeTargeting and AlignTrajectory action servers.

Wiring around :func:`targeting_core.loop.run_targeting`: the tracker's streams fill a
:class:`~targeting_core.frame_buffer.FrameBuffer`, the robot is one
:class:`~targeting_core.ros_robot.RobotLink`, each goal is a
:mod:`~targeting_core.goal_kinds` object run by a :class:`~targeting_core.goal_run.GoalRun`, and
its scene is drawn by :class:`~targeting_core.ros_scene.GoalScene`. Every iteration is mirrored
onto ``/targeting/iteration`` and every outcome onto ``/targeting/result`` so that recordings
hold the whole history.
"""

from __future__ import annotations

import functools
import math
import threading
import uuid

import numpy as np
import yaml
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState

from targeting_core import adaptive, contract, law, line, se3
from targeting_core.calibration_in_force import CalibrationInForce, HandEye
from targeting_core.contract import BASE_DRF, LOCALIZER, LWR_BASE, PATIENT_DRF, Law, Status
from targeting_core.frame_buffer import DrfReport, FrameBuffer
from targeting_core.goal_kinds import GoalDefaults, GoalKind, LineGoal, PoseGoal, goal_kind, line_fields
from targeting_core.goal_run import GoalRun, RunLimits
from targeting_core.loop import Iteration, Outcome, PaperLaw, TargetingAborted
from targeting_core.measurement import FrameNoise, MeasurementError
from targeting_core.ros_actions import PromptActionServer
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_msg_to_matrix,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_core.ros_node import Param, PolledSubscriptions, declare_parameters, run_node, topic_qos
from targeting_core.ros_robot import RobotLimits, RobotLink
from targeting_core.ros_scene import GoalScene
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting
from targeting_interfaces.msg import DrfStatus, HandEyeCalibration, TargetingIteration, TargetingResult, TrackerStatus

DEFAULT_TOOL = line.load_tool_definition()
"""The default tool (targeting_core/config/default_tool.yaml): the parameters' defaults."""
REFERENCE_TOPICS = {BASE_DRF: contract.TRACKER_BASE_DRF_POSE, PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE}
"""The DRFs a target may be held in, or whose stillness a localizer target relies on."""

PARAMETERS = (
    Param("calibration_file", "", f"Calibration YAML to use instead of {contract.CALIBRATION_HAND_EYE} ('' = topic)"),
    Param("settle_samples", contract.SETTLE_SAMPLES, "Fewest fresh tool frames in a measurement", 1,
          contract.SAMPLES_LIMIT),
    Param("max_samples", contract.MAX_SAMPLES, "Most fresh tool frames in one measurement before correcting with "
          "what there is", 1, contract.SAMPLES_LIMIT),
    Param("confidence", contract.CONFIDENCE, "Default confidence of the CONVERGED claim (contract.CONFIDENCE_RANGE)",
          *contract.CONFIDENCE_RANGE),
    Param("stopping_rule", "bound", "'bound': CONVERGED when the confidence bounds are within tolerance; 'point': "
          "the paper's rule (settle_samples frames, point estimates), kept for comparison"),
    Param("default_law", Law.ADAPTIVE.label, "Correction law of a goal whose law is LAW_DEFAULT: "
          f"'{Law.ADAPTIVE.label}' (X_hat learnt from the goal's own moves, targeting_core.adaptive) or "
          f"'{Law.PAPER.label}' (the paper's law, the calibration in force)"),
    Param("settle_time", 0.0, "Wait after the robot stopped before sampling [s]", 0.0, 10.0),
    Param("tool_pose_timeout", 2.0, "No fresh tool pose within this ends the goal TOOL_NOT_VISIBLE [s]", 0.01, 60.0),
    Param("still_velocity", 1e-3, "Joint speed below which the robot counts as still [rad/s]", 0.0, 1.0),
    Param("motion_timeout", 60.0, "A motion not finished within this ends the goal ROBOT_FAILED [s]", 0.1, 3600.0),
    Param("robot_state_timeout", 1.0, f"No {contract.JOINT_STATES} for this long ends the goal ROBOT_FAILED [s]",
          0.05, 60.0),
    Param("robot_server_timeout", 5.0, f"Wait for the robot ({contract.JOINT_STATES} at a goal's start, "
          f"{contract.MOVE_TO_POSE}) to appear [s]", 0.0, 60.0),
    Param("max_correction_mm", 50.0, "Clamp of one correction's translation [mm]", 0.01, 1000.0),
    Param("max_correction_deg", 20.0, "Clamp of one correction's rotation [deg]", 0.001, 180.0),
    Param("divergence_window", 5, "Consecutive error increases that end the goal DIVERGED", 1, 1000),
    Param("injected_calibration_error_deg", 0.0,
          "Paper's experiment knob: N^theta, the X_hat used is X_hat @ N [deg]", -180.0, 180.0),
    Param("envelope_mm", 30.0, "Safety envelope: every commanded tool pose stays this close to the straight path "
          "from the goal's start to its target, or the goal ends DIVERGED [mm]", 0.1, 10000.0),
    Param("envelope_deg", 20.0, "Safety envelope: and this close to the shortest rotation from the start "
          "orientation to the target's [deg]", 0.1, 180.0),
    Param("max_target_distance_mm", 2000.0, "A target farther than this from the tool is INVALID_GOAL at the "
          f"first measurement, before {contract.CHECK_REACH} [mm]", 1.0, 100000.0),
    Param("injected_calibration_error_axis", [1.0, 1.0, 1.0],
          "Axis of N in the tool frame (normalised; default the trisectrix)"),
    Param("tool_T_tip", DEFAULT_TOOL.tool_T_tip_xyz_quat, "The guide's tip in the tool frame, x y z [m] qx qy qz qw "
          "(z along the guide; the tool's manufacturer data, default the default tool's)"),
    Param("tool_drf_normal", [float(v) for v in DEFAULT_TOOL.drf_normal], "The tool DRF's marker normal in the tool "
          "frame (AlignTrajectory scores a roll by the DRF's visibility margin)"),
)

PROBE_OF_ENVELOPE = 0.6
"""The adaptive law's corrections before it learnt from a motion move the tool at most this share of
the safety envelope (``adaptive.AdaptiveLaw`` probe limits): a first move made with a
calibration off by any N^θ stays inside it, with room for the robot's own error."""
STOPPING_RULES = ("bound", "point")
CALIBRATION_WAIT_S = 1.0
"""A goal that finds no calibration waits this long for one: a calibration just published may be
acknowledged by the middleware a moment before this node has stored it."""


class TargetingNode(Node):
    """Iterative targeting action servers (one goal at a time, of either kind)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("targeting", **kwargs)
        declare_parameters(self, PARAMETERS)
        self._lock = threading.Lock()
        self._busy = False
        self._calibration = CalibrationInForce()
        self._noise_warned = False
        self._frames = FrameBuffer(REFERENCE_TOPICS)

        actions = ReentrantCallbackGroup()
        self._robot = RobotLink(self, self._robot_limits, callback_group=actions)
        self.create_subscription(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, self._on_calibration,
                                 topic_qos(contract.CALIBRATION_HAND_EYE),
                                 callback_group=MutuallyExclusiveCallbackGroup())
        streams = [(PoseStamped, contract.TRACKER_TOOL_POSE, self._on_tool_pose),
                   *((PoseStamped, topic, functools.partial(self._on_reference_pose, name))
                     for name, topic in REFERENCE_TOPICS.items()),
                   (TrackerStatus, contract.TRACKER_STATUS, self._on_tracker_status),
                   (PoseStamped, contract.LWR_TCP_POSE, self._robot.on_tcp_pose),
                   (JointState, contract.JOINT_STATES, self._robot.on_joint_state)]
        # Polled, not spun: six 100 Hz streams cost the executor most of a core.
        self._streams = PolledSubscriptions(self, f"{self.get_name()}_inputs",
                                            [(t, topic, cb, topic_qos(topic)) for t, topic, cb in streams])
        # A deeper queue than the contract's 10: a burst of iterations must not drop one.
        self._iteration_pub = self.create_publisher(TargetingIteration, contract.TARGETING_ITERATION, 100)
        self._result_pub = self.create_publisher(TargetingResult, contract.TARGETING_RESULT,
                                                 topic_qos(contract.TARGETING_RESULT))
        self._servers = [PromptActionServer(
            self, action_type, name, execute_callback=self._execute, goal_callback=self._on_goal,
            cancel_callback=lambda _handle: CancelResponse.ACCEPT, handle_accepted_callback=lambda h: h.execute(),
            callback_group=actions, result_timeout=30, failure_result=kind.failure)
            for action_type, name, kind in ((IterativeTargeting, contract.ITERATIVE_TARGETING, PoseGoal),
                                            (AlignTrajectory, contract.ALIGN_TRAJECTORY, LineGoal))]
        self._scene = GoalScene(self)
        try:
            self._scene.show_tool_tip(self._tool_T_tip())
        except TargetingAborted as exc:
            self.get_logger().error(f"{contract.TOOL} -> {contract.TIP} not published: {exc.message}")
        if self._param("calibration_file"):
            self._use_calibration_file(self._param("calibration_file"))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info(f"ready: actions {contract.ITERATIVE_TARGETING}, {contract.ALIGN_TRAJECTORY}")

    def destroy_node(self) -> None:
        self._streams.close()
        super().destroy_node()

    def _param(self, name: str):
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ the calibration in force

    def _use_calibration_file(self, path: str) -> None:
        hand_eye = None
        if path:
            try:
                with open(path) as handle:
                    data = yaml.safe_load(handle)
                # The calibration node's file (scripts/calibrate --output) nests it under "calibration".
                hand_eye = HandEye(se3.pose_from_dict(data.get("calibration", data)["tcp_T_tool"]),
                                   adaptive.DEFAULT_PRIOR_DEG, adaptive.DEFAULT_PRIOR_MM, f"file {path}")
            except (OSError, ValueError, RecursionError, yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
                # ValueError: se3.PoseError, and UnicodeDecodeError of a file that is not UTF-8
                self.get_logger().error(f"cannot use calibration file {path!r}: {exc}")
        line = self._calibration.use_file(path, hand_eye)
        if hand_eye is None and path:
            self.get_logger().warn(line)
        else:
            self.get_logger().info(line)

    def _check_parameters(self, parameters) -> SetParametersResult:
        """Refuse, at set time, values a goal would fail on (naming the parameter and why)."""
        values = {p.name: p.value for p in parameters}
        try:
            if "tool_T_tip" in values or "tool_drf_normal" in values:
                self._tool_T_tip(values.get("tool_T_tip"), values.get("tool_drf_normal"))
            if "injected_calibration_error_axis" in values:
                _injected_axis(values["injected_calibration_error_axis"])
            if "default_law" in values:
                Law.from_label(values["default_law"], allow_default=False)
            if "stopping_rule" in values and values["stopping_rule"] not in STOPPING_RULES:
                raise ValueError(f"stopping_rule is {values['stopping_rule']!r}: one of {', '.join(STOPPING_RULES)}")
        except (TargetingAborted, ValueError) as exc:
            return SetParametersResult(successful=False, reason=getattr(exc, "message", str(exc)))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        for parameter in parameters:
            if parameter.name == "calibration_file":
                self._use_calibration_file(parameter.value)

    def _on_calibration(self, msg: HandEyeCalibration) -> None:
        try:
            tcp_T_tool = pose_msg_to_matrix(msg.tcp_t_tool, "tcp_T_tool")
        except se3.PoseError as exc:
            self.get_logger().error(f"ignoring malformed calibration on {contract.CALIBRATION_HAND_EYE}: {exc}")
            return
        # The adaptive law's prior: the calibration's own 1-sigma where it states one.
        rotation_deg, translation_mm = (
            v if math.isfinite(v) and v > 0 else default for v, default in zip(
                (msg.tcp_t_tool_rotation_std_deg, msg.tcp_t_tool_translation_std_mm),
                (adaptive.DEFAULT_PRIOR_DEG, adaptive.DEFAULT_PRIOR_MM), strict=True))
        source = f"{contract.CALIBRATION_HAND_EYE} ({msg.method}, {msg.sample_count} samples)"
        self.get_logger().info(self._calibration.published(HandEye(tcp_T_tool, rotation_deg, translation_mm, source)))

    # ------------------------------------------------------------------ the tracker's streams

    def _on_tool_pose(self, msg: PoseStamped) -> None:
        try:
            loc_T_tool = pose_stamped_to_matrix(msg, LOCALIZER, "tool pose")
        except se3.PoseError as exc:
            self.get_logger().warn(f"ignoring tool pose: {exc}", throttle_duration_sec=5.0)
            return
        self._frames.add_tool(stamp_to_seconds(msg.header.stamp), loc_T_tool)

    def _on_reference_pose(self, name: str, msg: PoseStamped) -> None:
        try:
            loc_T_reference = pose_stamped_to_matrix(msg, LOCALIZER, f"{name} pose")
        except se3.PoseError as exc:
            self.get_logger().warn(f"ignoring {name} pose: {exc}", throttle_duration_sec=5.0)
            return
        self._frames.add_reference(name, stamp_to_seconds(msg.header.stamp), loc_T_reference)

    def _on_tracker_status(self, msg: TrackerStatus) -> None:
        references = {name: (_report(name, getattr(msg, name)), self._stated_noise(name, getattr(msg, name), msg))
                      for name in REFERENCE_TOPICS}
        self._frames.set_status(_report("tool", msg.tool), self._stated_noise("tool", msg.tool, msg), references)

    def _stated_noise(self, name: str, drf: DrfStatus, msg: TrackerStatus) -> FrameNoise | None:
        """A DRF's per-frame noise as the tracker states it, or None where it states none."""
        covariance = np.asarray(drf.pose_covariance, dtype=float).reshape(6, 6)
        if not (drf.visible and np.any(covariance) and msg.frame_rate_hz > 0):
            return None
        try:
            return FrameNoise(covariance, 1.0 / msg.frame_rate_hz, msg.noise_correlation_time_s,
                              msg.noise_correlated_fraction)
        except MeasurementError as exc:
            self.get_logger().warn(f"ignoring the tracker's noise figure of {name}: {exc}", throttle_duration_sec=5.0)
            return None

    # ------------------------------------------------------------------ goals

    def _on_goal(self, _goal) -> GoalResponse:
        with self._lock:
            if self._busy:
                self.get_logger().warn("rejecting goal: another targeting goal is running")
                return GoalResponse.REJECT
            self._busy = True
        return GoalResponse.ACCEPT

    def _execute(self, handle):
        """One goal of either kind to its result (docs/design.md §"AlignTrajectory")."""
        goal_id = uuid.UUID(bytes=bytes(handle.goal_id.uuid)).hex
        kind = goal_kind(handle.request)
        injected_deg = float(self._param("injected_calibration_error_deg"))
        axis = np.asarray(self._param("injected_calibration_error_axis"), dtype=float)
        try:
            outcome = self._run(handle, kind, goal_id, injected_deg, axis)
        except TargetingAborted as exc:
            outcome = Outcome(exc.status, exc.message)
        except Exception as exc:  # a bug must still end the goal, and the node must go on
            self.get_logger().error(f"targeting goal {goal_id} failed unexpectedly: {exc!r}")
            outcome = Outcome(Status.ROBOT_FAILED, f"internal error: {exc!r}")
        finally:
            self._scene.end()
            with self._lock:
                self._busy = False
        result = kind.result(outcome)
        self._publish_result(goal_id, kind, outcome, injected_deg, axis)
        self._log_outcome(goal_id, outcome)
        if outcome.status == Status.CONVERGED:
            handle.succeed()
        elif outcome.status == Status.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return result

    def _run(self, handle, kind: GoalKind, goal_id: str, injected_deg: float, axis: np.ndarray) -> Outcome:
        try:
            kind.set_up(self._goal_defaults())
        except TargetingAborted as exc:
            return Outcome(exc.status, exc.message)
        self._scene.start(kind.frame, kind.frame_T_target, **kind.scene())
        if kind.tool_T_tip is not None:
            self._scene.show_tool_tip(kind.tool_T_tip)
        hand_eye = self._calibration.current(wait_s=CALIBRATION_WAIT_S)
        if hand_eye is None:
            return Outcome(Status.NO_CALIBRATION,
                           "no hand-eye calibration: run scripts/calibrate (or publish "
                           f"{contract.CALIBRATION_HAND_EYE}, or set the calibration_file parameter)")
        tcp_T_tool_hat = hand_eye.tcp_T_tool
        if injected_deg != 0.0:
            tcp_T_tool_hat = law.inject_calibration_error(tcp_T_tool_hat, injected_deg, _injected_axis(axis))
        if kind.tool_T_tip is not None:
            tcp_T_tool_hat = tcp_T_tool_hat @ kind.tool_T_tip  # the loop runs on the tip (alignment module)
        config = kind.config
        self.get_logger().info(
            f"goal {goal_id[:8]}: {kind.describe()}, "
            f"tol {config.tolerance_mm:.4g} mm / {config.tolerance_deg:.4g} deg at {config.confidence:.2%}, "
            f"frames {config.min_samples}..{config.max_samples}, gain {config.gain}, "
            f"calibration from {hand_eye.source}, injected N {injected_deg} deg")
        run = GoalRun(kind, self._frames, self._robot, self._run_limits(), tcp_T_tool_hat,
                      cancelled=lambda: handle.is_cancel_requested, now=self._now,
                      report=functools.partial(self._publish_iteration, handle, goal_id, injected_deg))
        if problem := run.far_target_problem():
            return Outcome(Status.INVALID_GOAL, problem)
        try:
            self._robot.wait_alive(run.check_cancel)
            claim = self._robot.claim()  # the arm is this goal's until it ends: foreign motions are refused
        except TargetingAborted as exc:
            return Outcome(exc.status, exc.message)
        with claim:
            return run.run(self.correction_law(kind.law, tcp_T_tool_hat, hand_eye))

    def correction_law(self, goal_law: Law, tcp_T_tool_hat: np.ndarray, hand_eye: HandEye):
        """The loop's law object of a goal, started from ``tcp_T_tool_hat`` (for the adaptive
        law with the calibration's stated 1-sigma as its prior)."""
        if goal_law == Law.PAPER:
            return PaperLaw(tcp_T_tool_hat)
        return adaptive.AdaptiveLaw(tcp_T_tool_hat, hand_eye.rotation_std_deg, hand_eye.translation_std_mm,
                                    probe_mm=PROBE_OF_ENVELOPE * float(self._param("envelope_mm")),
                                    probe_deg=PROBE_OF_ENVELOPE * float(self._param("envelope_deg")))

    def _goal_defaults(self) -> GoalDefaults:
        """The node's parameters as a goal's defaults; INVALID_GOAL naming a bad one."""
        rule = self._param("stopping_rule")
        if rule not in STOPPING_RULES:
            raise TargetingAborted(Status.INVALID_GOAL, f"parameter stopping_rule is {rule!r}: "
                                   f"{' or '.join(repr(r) for r in STOPPING_RULES)}")
        try:
            default_law = Law.from_label(self._param("default_law"), allow_default=False)
        except ValueError as exc:
            raise TargetingAborted(Status.INVALID_GOAL, f"parameter default_law: {exc}") from None
        return GoalDefaults(
            settle_samples=int(self._param("settle_samples")), max_samples=int(self._param("max_samples")),
            confidence=float(self._param("confidence")), max_correction_mm=self._param("max_correction_mm"),
            max_correction_deg=self._param("max_correction_deg"),
            divergence_window=self._param("divergence_window"), point_estimate=rule == "point",
            law=default_law, tool_T_tip=self._tool_T_tip)

    def _robot_limits(self) -> RobotLimits:
        return RobotLimits(**{name: float(self._param(name)) for name in (
            "still_velocity", "settle_time", "tool_pose_timeout", "motion_timeout", "robot_state_timeout",
            "robot_server_timeout")})

    def _run_limits(self) -> RunLimits:
        return RunLimits(**{name: float(self._param(name)) for name in (
            "envelope_mm", "envelope_deg", "max_target_distance_mm", "tool_pose_timeout", "settle_time")},
            tool_drf_normal=np.asarray(self._param("tool_drf_normal"), dtype=float))

    def _tool_T_tip(self, tool_T_tip=None, drf_normal=None) -> np.ndarray:
        """The ``tool_T_tip`` parameter (or the values given), checked (INVALID_GOAL naming it)."""
        tool_T_tip = self._param("tool_T_tip") if tool_T_tip is None else tool_T_tip
        drf_normal = self._param("tool_drf_normal") if drf_normal is None else drf_normal
        try:
            return line.tool_definition_from_dict(
                {"tool_T_tip": list(tool_T_tip), "drf_normal": list(drf_normal)}, "parameters").tool_T_tip
        except line.LineError as exc:
            raise TargetingAborted(Status.INVALID_GOAL, f"tool_T_tip / tool_drf_normal: {exc}") from None

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ outputs

    def _log_outcome(self, goal_id: str, outcome: Outcome) -> None:
        if outcome.law != Law.PAPER and outcome.tcp_T_tool_hat is not None:
            xyz, quat = se3.xyz_quat_from_pose(outcome.tcp_T_tool_hat)
            self.get_logger().info(
                f"goal {goal_id[:8]}: learnt hand-eye tcp_T_tool_hat: xyz {np.round(xyz * 1e3, 3).tolist()} mm, "
                f"quaternion xyzw {np.round(quat, 6).tolist()}, {outcome.calibration_correction_deg:.2f} deg "
                "from the calibration the goal started with")
        summary = f"goal {goal_id[:8]}: {outcome.status.name}: {outcome.message}"
        if outcome.status == Status.CONVERGED:
            self.get_logger().info(summary)
        else:
            self.get_logger().warn(summary)

    def _publish_iteration(self, handle, goal_id: str, injected_deg: float, run: GoalRun, it: Iteration) -> None:
        kind, stamp = run.kind, self.get_clock().now().to_msg()
        if run.frames.tool_noise is None and not self._noise_warned:
            self._noise_warned = True
            self.get_logger().warn("the tracker states no noise figure for the tool: the error bounds rest "
                                   "on the frames' own scatter")
        x_hat_0 = run.tcp_T_tool_hat
        x_hat = it.tcp_T_tool_hat if it.tcp_T_tool_hat is not None else x_hat_0
        if kind.tool_T_tip is not None:  # the loop's X_hat is the tip's (X_hat @ tool_T_tip)
            x_hat, x_hat_0 = (v @ se3.inverse(kind.tool_T_tip) for v in (x_hat, x_hat_0))
        measured = matrix_to_pose_stamped(kind.frame_T_tool(it.loc_T_tool), kind.frame, stamp)
        reported = matrix_to_pose_stamped(it.base_T_tcp, LWR_BASE, stamp)
        commanded = (matrix_to_pose_stamped(it.base_T_tcp_next, LWR_BASE, stamp)
                     if it.base_T_tcp_next is not None else reported)
        handle.publish_feedback(kind.feedback(it, measured, commanded))
        bounds, timings = it.bounds, run.timings
        msg = TargetingIteration(
            goal_id=goal_id, iteration=it.index, translation_error_mm=it.translation_error_mm,
            rotation_error_deg=it.rotation_error_deg, target=kind.iteration_target(it, stamp),
            measured_tool_pose=measured, reported_tcp_pose=reported, commanded_tcp_pose=commanded,
            clamped=it.clamped, injected_calibration_error_deg=injected_deg, gain=kind.config.gain,
            tool_samples_spread_mm=it.spread_mm, samples=it.samples,
            translation_error_bound_mm=bounds.translation_upper_mm, rotation_error_bound_deg=bounds.rotation_upper_deg,
            translation_error_lower_mm=bounds.translation_lower_mm, rotation_error_lower_deg=bounds.rotation_lower_deg,
            confidence=kind.config.confidence, law=int(kind.law),
            calibration_correction_deg=float(se3.rotation_angle_deg(se3.inverse(x_hat_0) @ x_hat)),
            hand_eye_estimate=matrix_to_pose_msg(x_hat), measure_time=timings.measure_time,
            move_time=timings.move_time, motion_duration=timings.motion_duration,
            action=kind.action, roll_deg=kind.roll_deg(), **line_fields(kind.line_errors(it)))
        msg.header.stamp = stamp
        msg.header.frame_id = kind.frame
        self._iteration_pub.publish(msg)
        self._scene.add_tool_position(it.loc_T_tool)

    def _publish_result(self, goal_id: str, kind: GoalKind, outcome: Outcome, injected_deg: float,
                        axis: np.ndarray) -> None:
        stamp = self.get_clock().now().to_msg()
        tolerance_mm, tolerance_deg = kind.tolerances()
        msg = TargetingResult(
            goal_id=goal_id, status=int(outcome.status), status_name=outcome.status.name,
            message=outcome.message, iterations=outcome.iterations,
            translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
            translation_tolerance_mm=tolerance_mm, rotation_tolerance_deg=tolerance_deg,
            gain=kind.config.gain if kind.config else kind.goal.gain, injected_calibration_error_deg=injected_deg,
            injected_calibration_error_axis=[float(v) for v in axis[:3]] if axis.size >= 3 else [0.0] * 3,
            duration=outcome.duration, translation_error_bound_mm=outcome.translation_error_bound_mm,
            rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
            samples=outcome.samples, frames=outcome.frames, law=int(outcome.law),
            calibration_correction_deg=outcome.calibration_correction_deg, action=kind.action,
            **kind.record_fields(stamp))
        msg.header.stamp = stamp
        msg.header.frame_id = kind.frame
        self._result_pub.publish(msg)


def _injected_axis(values) -> np.ndarray:
    """The ``injected_calibration_error_axis`` parameter, checked: three finite values, not all 0
    (INVALID_GOAL naming it)."""
    axis = np.asarray(values, dtype=float)
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or not np.any(axis):
        raise TargetingAborted(Status.INVALID_GOAL, "parameter injected_calibration_error_axis must be three finite "
                               f"values, not all 0, got {list(np.atleast_1d(axis))}")
    return axis


def _report(name: str, drf: DrfStatus) -> DrfReport:
    return DrfReport(name, drf.status, drf.markers_seen, drf.markers_total, drf.message)


def main(args=None) -> None:
    run_node(TargetingNode, args)


if __name__ == "__main__":
    main()
