"""The ``/targeting`` node: the IterativeTargeting action server.

A thin adapter around :func:`targeting_core.loop.run_targeting`: it measures the tool by
averaging fresh tracker poses taken after the robot stopped, moves the robot through
``/lwr/move_to_pose`` and mirrors every iteration onto ``/targeting/iteration`` and every
outcome onto ``/targeting/result`` so that recordings hold the whole history.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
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

from targeting_core import adaptive, contract, law, line, se3
from targeting_core.alignment import (
    Alignment,
    LineTarget,
    RollScore,
    alignment_from_goal,
    candidate_flange_poses,
    tip_noise,
)
from targeting_core.contract import BASE_DRF, LOCALIZER, LWR_BASE, PATIENT_DRF, Status
from targeting_core.loop import (
    Iteration,
    Outcome,
    PaperLaw,
    TargetingAborted,
    ToolFrames,
    config_from_goal,
    run_targeting,
)
from targeting_core.measurement import FrameNoise, MeasurementError, average_frames
from targeting_core.reference import ReferenceWatch
from targeting_core.ros_actions import PromptActionServer, SafeActionClient
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_msg_to_matrix,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_core.ros_node import Param, PolledSubscriptions, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import (
    LatchedMarkers,
    StaticTransforms,
    TransformBroadcaster,
    axes,
    color,
    line_list,
    points,
    transform_stamped,
)
from targeting_core.safety import Envelope, GoalEnvelope, target_distance_problem
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting, MoveToPose
from targeting_interfaces.msg import DrfStatus, HandEyeCalibration, TargetingIteration, TargetingResult, TrackerStatus
from targeting_interfaces.srv import CheckReach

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
    Param("confidence", contract.CONFIDENCE, "Default confidence of the CONVERGED claim", 0.51, 0.9999),
    Param("stopping_rule", "bound", "'bound': CONVERGED when the confidence bounds are within tolerance; 'point': "
          "the paper's rule (settle_samples frames, point estimates), kept for comparison"),
    Param("default_law", adaptive.AdaptiveLaw.name, "Correction law of a goal whose law is LAW_DEFAULT: 'adaptive' (X_hat learnt from "
          "the goal's own moves, targeting_core.adaptive) or 'paper' (the paper's law, the calibration in force)"),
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
TARGET_TF_RATE_HZ = 10.0
"""Rate at which the running goal's ``target`` is re-sent on /tf (a tf listener needs it fresh)."""
GUIDE_AXIS_M = (0.08, 0.12)
"""The guide's axis as drawn: this far behind and ahead of the tip along its z [m]."""


class TargetingNode(Node):
    """Iterative targeting action server (one goal at a time)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("targeting", **kwargs)
        declare_parameters(self, PARAMETERS)

        self._lock = threading.Condition()
        self._busy = False
        self._tcp_T_tool_hat: np.ndarray | None = None
        self._calibration_std: tuple[float, float] = (adaptive.DEFAULT_PRIOR_DEG, adaptive.DEFAULT_PRIOR_MM)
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
        # The reference DRFs' frames by stamp (paired with the tool's frames of the same tracker
        # frame), their stated noise and status.
        self._reference_frames: dict[str, collections.OrderedDict[float, np.ndarray]] = {
            name: collections.OrderedDict() for name in REFERENCE_TOPICS}
        self._reference_noise: dict[str, FrameNoise | None] = dict.fromkeys(REFERENCE_TOPICS)
        self._reference_status: dict[str, DrfStatus | None] = dict.fromkeys(REFERENCE_TOPICS)

        self._actions = ReentrantCallbackGroup()
        self.create_subscription(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, self._on_calibration,
                                 topic_qos(contract.CALIBRATION_HAND_EYE), callback_group=MutuallyExclusiveCallbackGroup())
        streams = [(PoseStamped, contract.TRACKER_TOOL_POSE, self._on_tool_pose),
                   *((PoseStamped, topic, functools.partial(self._on_reference_pose, name))
                     for name, topic in REFERENCE_TOPICS.items()),
                   (TrackerStatus, contract.TRACKER_STATUS, self._on_tracker_status),
                   (PoseStamped, contract.LWR_TCP_POSE, self._on_tcp_pose),
                   (JointState, contract.JOINT_STATES, self._on_joint_state)]
        # Polled, not spun: six 100 Hz streams cost the executor most of a core.
        self._streams = PolledSubscriptions(self, f"{self.get_name()}_inputs",
                                            [(t, topic, cb, topic_qos(topic)) for t, topic, cb in streams])
        # A deeper queue than the contract's 10: a burst of iterations must not drop one.
        self._iteration_pub = self.create_publisher(TargetingIteration, contract.TARGETING_ITERATION, 100)
        self._result_pub = self.create_publisher(TargetingResult, contract.TARGETING_RESULT,
                                                 topic_qos(contract.TARGETING_RESULT))
        self._robot = SafeActionClient(self, MoveToPose, contract.MOVE_TO_POSE, callback_group=self._actions)
        self._reach = self.create_client(CheckReach, contract.CHECK_REACH, callback_group=self._actions)
        self._server = PromptActionServer(
            self, IterativeTargeting, contract.ITERATIVE_TARGETING,
            execute_callback=self._execute, goal_callback=self._on_goal,
            cancel_callback=self._on_cancel, handle_accepted_callback=self._on_accepted,
            callback_group=self._actions, result_timeout=30,
            failure_result=lambda message: IterativeTargeting.Result(status=Status.ROBOT_FAILED, message=message))
        self._align_server = PromptActionServer(
            self, AlignTrajectory, contract.ALIGN_TRAJECTORY,
            execute_callback=self._execute, goal_callback=self._on_goal,
            cancel_callback=self._on_cancel, handle_accepted_callback=self._on_accepted,
            callback_group=self._actions, result_timeout=30,
            failure_result=lambda message: AlignTrajectory.Result(status=Status.ROBOT_FAILED, message=message))

        # The scene (docs/design.md §9): the running goal's target on /tf, tool -> tip on
        # /tf_static, the goal's markers.
        self._tf = TransformBroadcaster(self)
        self._tf_static = StaticTransforms(self)
        self._markers = LatchedMarkers(self)
        self._goal_target: tuple[str, np.ndarray] | None = None
        self._tool_path: list[np.ndarray] = []
        self.create_timer(1.0 / TARGET_TF_RATE_HZ, self._send_goal_target)
        try:
            self.publish_tool_tip(self._tool_T_tip())
        except TargetingAborted as exc:
            self.get_logger().error(f"{contract.TOOL} -> {contract.TIP} not published: {exc.message}")

        calibration_file = self.get_parameter("calibration_file").value
        if calibration_file:
            self._load_calibration_file(calibration_file)
        self.get_logger().info(f"ready: actions {contract.ITERATIVE_TARGETING}, {contract.ALIGN_TRAJECTORY}")

    # ------------------------------------------------------------------ inputs

    def destroy_node(self) -> None:
        self._streams.close()
        super().destroy_node()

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
        std = (msg.tcp_t_tool_rotation_std_deg, msg.tcp_t_tool_translation_std_mm)
        with self._lock:
            self._tcp_T_tool_hat = tcp_T_tool
            self._calibration_source = f"{contract.CALIBRATION_HAND_EYE} ({msg.method}, {msg.sample_count} samples)"
            # The adaptive law's prior: the calibration's own 1-sigma where it states one.
            self._calibration_std = tuple(v if math.isfinite(v) and v > 0 else default for v, default in
                                          zip(std, (adaptive.DEFAULT_PRIOR_DEG, adaptive.DEFAULT_PRIOR_MM), strict=True))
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
        references = {name: (getattr(msg, name), self._stated_noise(getattr(msg, name), msg)) for name in REFERENCE_TOPICS}
        with self._lock:
            self._tool_status = msg.tool
            if noise is not None:
                self._tool_noise = noise
            for name, (status, reference_noise) in references.items():
                self._reference_status[name] = status
                if reference_noise is not None:
                    self._reference_noise[name] = reference_noise

    def _stated_noise(self, drf: DrfStatus, msg: TrackerStatus) -> FrameNoise | None:
        """A DRF's per-frame noise as the tracker states it, or None where it states none."""
        covariance = np.asarray(drf.pose_covariance, dtype=float).reshape(6, 6)
        if not (drf.visible and np.any(covariance) and msg.frame_rate_hz > 0):
            return None
        try:
            return FrameNoise(covariance, 1.0 / msg.frame_rate_hz, msg.noise_correlation_time_s,
                              msg.noise_correlated_fraction)
        except MeasurementError as exc:
            self.get_logger().warn(f"ignoring the tracker's noise figure of {drf.name}: {exc}", throttle_duration_sec=5.0)
            return None

    def _on_reference_pose(self, name: str, msg: PoseStamped) -> None:
        try:
            loc_T_reference = pose_stamped_to_matrix(msg, LOCALIZER, f"{name} pose")
        except se3.PoseError as exc:
            self.get_logger().warn(f"ignoring {name} pose: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            frames = self._reference_frames[name]
            frames[stamp_to_seconds(msg.header.stamp)] = loc_T_reference
            while len(frames) > 2 * contract.SAMPLES_LIMIT:
                frames.popitem(last=False)
            self._lock.notify_all()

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

    def _execute(self, handle):
        """One IterativeTargeting or AlignTrajectory goal (the same loop; docs/design.md
        §"AlignTrajectory") to its result."""
        goal_id = uuid.UUID(bytes=bytes(handle.goal_id.uuid)).hex
        goal = handle.request
        injected_deg = float(self.get_parameter("injected_calibration_error_deg").value)
        axis = np.asarray(self.get_parameter("injected_calibration_error_axis").value, dtype=float)
        context = GoalContext(align=isinstance(goal, AlignTrajectory.Goal))
        try:
            outcome, config = self._run(handle, goal, goal_id, injected_deg, axis, context)
        except Exception as exc:  # a bug must still end the goal, and the node must go on
            self.get_logger().error(f"targeting goal {goal_id} failed unexpectedly: {exc!r}")
            outcome, config = Outcome(Status.ROBOT_FAILED, f"internal error: {exc!r}"), None
        finally:
            with self._lock:
                self._busy = False

        if isinstance(goal, AlignTrajectory.Goal):
            bounds = context.line_bounds()
            result = AlignTrajectory.Result(
                status=int(outcome.status), message=outcome.message, iterations=outcome.iterations,
                roll_deg=context.roll_deg(), samples=outcome.samples, confidence=outcome.confidence,
                calibration_correction_deg=outcome.calibration_correction_deg, **line_fields(bounds, bounds=True))
        else:
            result = IterativeTargeting.Result(
                status=int(outcome.status), message=outcome.message, iterations=outcome.iterations,
                translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
                translation_error_history_mm=[float(v) for v in outcome.translation_error_history_mm],
                rotation_error_history_deg=[float(v) for v in outcome.rotation_error_history_deg],
                translation_error_bound_mm=outcome.translation_error_bound_mm,
                rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
                samples=outcome.samples, frames=outcome.frames,
                calibration_correction_deg=outcome.calibration_correction_deg)
        self._publish_result(goal_id, goal, outcome, config, injected_deg, axis, context)
        if outcome.law != PaperLaw.name and outcome.tcp_T_tool_hat is not None:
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
        if outcome.status == Status.CONVERGED:
            handle.succeed()
        elif outcome.status == Status.CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return result

    def _run(self, handle, goal, goal_id: str, injected_deg: float, axis: np.ndarray, context: GoalContext):
        try:
            if isinstance(goal, AlignTrajectory.Goal):
                context.alignment = self._alignment(goal)
                context.frame = context.alignment.frame
                context.tool_T_tip = self._tool_T_tip()
                tolerance_mm, tolerance_deg = context.alignment.pose_tolerances()
                settle_samples = max_samples = 0
            else:
                context.frame = self._goal_frame(goal.target.header.frame_id)
                tolerance_mm, tolerance_deg = goal.translation_tolerance_mm, goal.rotation_tolerance_deg
                settle_samples, max_samples = goal.settle_samples, goal.max_samples
            min_samples = int(settle_samples) or int(self.get_parameter("settle_samples").value)
            max_samples = int(max_samples) or max(int(self.get_parameter("max_samples").value), min_samples)
            config = config_from_goal(
                tolerance_mm, tolerance_deg, goal.max_iterations,
                goal.gain, goal.confidence or float(self.get_parameter("confidence").value),
                max_correction_mm=self.get_parameter("max_correction_mm").value,
                max_correction_deg=self.get_parameter("max_correction_deg").value,
                divergence_window=self.get_parameter("divergence_window").value,
                min_samples=min_samples, max_samples=max_samples,
                point_estimate=self._point_estimate_rule())
            goal_law = self.goal_law(goal.law)
            if context.alignment is None:
                loc_T_target = pose_stamped_to_matrix(goal.target, context.frame, "target")
        except TargetingAborted as exc:
            return Outcome(exc.status, exc.message), None
        except se3.PoseError as exc:
            return Outcome(Status.INVALID_GOAL, str(exc)), None
        if context.alignment is None:
            self.publish_goal_markers(context.frame, loc_T_target)
        else:
            plan = context.alignment.line
            loc_T_target = line.tip_pose_on_line(plan, 0.0)  # the roll is chosen at the first measurement
            self.publish_tool_tip(context.tool_T_tip)
            self.publish_goal_markers(context.frame, loc_T_target, plan.entry, plan.target, goal.name)
        with self._lock:
            tcp_T_tool_hat, source = self._tcp_T_tool_hat, self._calibration_source
        if tcp_T_tool_hat is None:
            return Outcome(Status.NO_CALIBRATION,
                           "no hand-eye calibration: run scripts/calibrate (or publish "
                           f"{contract.CALIBRATION_HAND_EYE}, or set the calibration_file parameter)"), config
        if injected_deg != 0.0:
            tcp_T_tool_hat = law.inject_calibration_error(tcp_T_tool_hat, injected_deg, axis)
        if context.tool_T_tip is not None:
            tcp_T_tool_hat = tcp_T_tool_hat @ context.tool_T_tip  # the loop runs on the tip (alignment module)
        self.get_logger().info(
            f"goal {goal_id[:8]}: {context.describe(loc_T_target)}, "
            f"tol {config.tolerance_mm:.4g} mm / {config.tolerance_deg:.4g} deg at {config.confidence:.2%}, "
            f"frames {config.min_samples}..{config.max_samples}, gain {config.gain}, "
            f"calibration from {source}, injected N {injected_deg} deg")

        problem = self._far_target(context.frame, loc_T_target)
        if problem:
            return Outcome(Status.INVALID_GOAL, problem), config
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
            frames = self._measure_in_frame(count, fresh, state, handle, context)
            state["measure_time"] += time.monotonic() - started
            return frames

        def move(base_T_tcp_next):
            latest = state["iteration"]
            if state.get("envelope") is None:
                state["envelope"] = self._safe_start(latest.base_T_tcp, tcp_T_tool_hat, latest.loc_T_tool,
                                                     latest.tool_T_target)
                state["first"] = latest
            elif problem := state["envelope"].measured_problem(latest.loc_T_tool):
                raise TargetingAborted(Status.DIVERGED, f"{problem}; the robot holds its pose")
            if latest.tcp_T_tool_hat is not None and not np.array_equal(
                    latest.tcp_T_tool_hat, state["envelope"].commanded.tcp_T_tool):
                # The adaptive law learnt X̂: the commanded tool model is judged through it.
                first = state["first"]
                state["envelope"] = dataclasses.replace(state["envelope"], commanded=Envelope.around_goal(
                    first.base_T_tcp, latest.tcp_T_tool_hat, first.tool_T_target,
                    float(self.get_parameter("envelope_mm").value), float(self.get_parameter("envelope_deg").value)))
            started = time.monotonic()
            state["motion_duration"] = self._move(base_T_tcp_next, handle, state["envelope"])
            state["move_time"] = time.monotonic() - started
            state["motion_end"] = self._now()

        def on_iteration(it: Iteration):
            state["iteration"] = context.last = it
            self._publish_iteration(handle, goal_id, goal, it, config, injected_deg, state)
            state["move_time"] = state["motion_duration"] = 0.0

        correction_law = self.correction_law(goal_law, tcp_T_tool_hat)
        state.update(law=goal_law, x_hat_0=tcp_T_tool_hat, context=context)
        if context.alignment is not None:
            scorer = None if goal.fixed_roll else functools.partial(self._score_rolls, state, context, tcp_T_tool_hat)
            context.line_target = LineTarget(context.alignment.line, scorer)
        context.watch = ReferenceWatch(BASE_DRF) if context.frame == LOCALIZER else None
        state["motion_end"] = self._now()
        outcome = run_targeting(context.line_target or loc_T_target, tcp_T_tool_hat, config, measure, move,
                                on_iteration, should_cancel=lambda: handle.is_cancel_requested,
                                correction_law=correction_law)
        if context.tool_T_tip is not None and outcome.tcp_T_tool_hat is not None:
            outcome = dataclasses.replace(outcome, tcp_T_tool_hat=outcome.tcp_T_tool_hat @ se3.inverse(context.tool_T_tip))
        return outcome, config

    def goal_law(self, code: int) -> contract.Law:
        """The law a goal runs: its ``law`` field, or the parameter ``default_law`` for
        LAW_DEFAULT; INVALID_GOAL for anything else."""
        if code not in {v.value for v in contract.Law}:
            raise TargetingAborted(Status.INVALID_GOAL, f"law {code} is none of LAW_DEFAULT, LAW_PAPER, LAW_ADAPTIVE")
        if code != contract.Law.DEFAULT:
            return contract.Law(code)
        name = self.get_parameter("default_law").value
        if name not in (PaperLaw.name, adaptive.AdaptiveLaw.name):
            raise TargetingAborted(Status.INVALID_GOAL, f"parameter default_law is {name!r}: "
                                   f"{adaptive.AdaptiveLaw.name!r} or {PaperLaw.name!r}")
        return contract.Law.ADAPTIVE if name == adaptive.AdaptiveLaw.name else contract.Law.PAPER

    def correction_law(self, goal_law: contract.Law, tcp_T_tool_hat: np.ndarray):
        """The loop's law object of a goal, started from ``tcp_T_tool_hat`` (for the adaptive
        law with the calibration's stated 1-sigma as its prior)."""
        if goal_law == contract.Law.PAPER:
            return PaperLaw(tcp_T_tool_hat)
        with self._lock:
            rotation_deg, translation_mm = self._calibration_std
        return adaptive.AdaptiveLaw(tcp_T_tool_hat, rotation_deg, translation_mm,
                                    probe_mm=PROBE_OF_ENVELOPE * float(self.get_parameter("envelope_mm").value),
                                    probe_deg=PROBE_OF_ENVELOPE * float(self.get_parameter("envelope_deg").value))

    def _point_estimate_rule(self) -> bool:
        rule = self.get_parameter("stopping_rule").value
        if rule not in ("bound", "point"):
            raise TargetingAborted(Status.INVALID_GOAL, f"parameter stopping_rule is {rule!r}: 'bound' or 'point'")
        return rule == "point"

    @staticmethod
    def _goal_frame(frame_id: str) -> str:
        if frame_id not in contract.GOAL_FRAMES:
            raise TargetingAborted(Status.INVALID_GOAL,
                                   f"target frame_id {frame_id!r} is not one of {', '.join(contract.GOAL_FRAMES)}")
        return frame_id

    @staticmethod
    def _alignment(goal: AlignTrajectory.Goal) -> Alignment:
        def xyz(point) -> list[float]:
            return [float(point.x), float(point.y), float(point.z)]

        return alignment_from_goal(goal.entry.header.frame_id, xyz(goal.entry.point), goal.target_point.header.frame_id,
                                   xyz(goal.target_point.point), goal.standoff_mm, goal.distance_tolerance_mm,
                                   goal.angle_tolerance_deg, goal.depth_tolerance_mm)

    def _tool_T_tip(self) -> np.ndarray:
        """The ``tool_T_tip`` parameter, checked (INVALID_GOAL naming it)."""
        try:
            return line.tool_definition_from_dict(
                {"tool_T_tip": list(self.get_parameter("tool_T_tip").value),
                 "drf_normal": list(self.get_parameter("tool_drf_normal").value)}, "parameters").tool_T_tip
        except line.LineError as exc:
            raise TargetingAborted(Status.INVALID_GOAL, f"tool_T_tip / tool_drf_normal: {exc}") from None

    def _measure_in_frame(self, count: int, fresh: bool, state: dict, handle, context: GoalContext) -> ToolFrames:
        """The loop's ``measure``: tool frames (tip frames for AlignTrajectory) paired with the
        target's DRF frame by frame; for a localizer target the base DRF's frames of the same
        measurement are watched instead (REFERENCE_MOVED when it moved beyond its noise)."""
        held = context.frame != LOCALIZER
        frames = self._measure(count, fresh, state["motion_end"], handle, context.frame if held else BASE_DRF, held)
        state["base_T_tcp"] = frames.base_T_tcp
        if held:
            state["loc_T_frame"] = average_frames(frames.loc_T_reference, frames.reference_noise).loc_T_tool
        else:
            if fresh:
                state["watched"] = []
            if frames.loc_T_reference is not None:
                state["watched"].append(frames.loc_T_reference)
            if state["watched"] and context.watch is not None:
                moved = context.watch.check(np.concatenate(state["watched"]), frames.reference_noise)
                if moved:
                    raise TargetingAborted(Status.REFERENCE_MOVED, f"{moved}; the robot holds its pose")
            frames = dataclasses.replace(frames, loc_T_reference=None, reference_noise=None)
            state["loc_T_frame"] = np.eye(4)
        if context.tool_T_tip is not None:
            frames = dataclasses.replace(frames, loc_T_tool=frames.loc_T_tool @ context.tool_T_tip,
                                         noise=tip_noise(frames.noise, context.tool_T_tip))
        return frames

    def _score_rolls(self, state: dict, context: GoalContext, tcp_T_tip_hat: np.ndarray, frame_T_tip: np.ndarray,
                     candidates: list[np.ndarray]) -> list[RollScore]:
        """AlignTrajectory's roll scores (alignment.LineTarget): the tool DRF's visibility margin
        at each candidate tip pose (the tracker's stated cone and volume, line.visibility_margin_deg)
        and the arm's joint margin there from :data:`contract.CHECK_REACH`."""
        tip_T_tool = se3.inverse(context.tool_T_tip)
        normal = np.asarray(self.get_parameter("tool_drf_normal").value, dtype=float)
        visibility = [line.visibility_margin_deg(state["loc_T_frame"] @ candidate @ tip_T_tool, normal,
                                                 volume=line.ViewVolume()) for candidate in candidates]
        flanges = candidate_flange_poses(state["base_T_tcp"], tcp_T_tip_hat, frame_T_tip, candidates)
        answer = self._reach_answer(flanges)
        return [RollScore(margin, float(joint) if reachable else None, why)
                for margin, reachable, joint, why in zip(visibility, answer.reachable, answer.joint_margin_deg,
                                                         answer.messages, strict=True)]

    def _reach_answer(self, base_T_tcps: np.ndarray) -> CheckReach.Response:
        """:data:`contract.CHECK_REACH` for flange poses; ROBOT_FAILED when it does not answer."""
        wait = float(self.get_parameter("robot_server_timeout").value)
        if not self._reach.wait_for_service(timeout_sec=wait):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH} is not available")
        done = threading.Event()
        future = self._reach.call_async(CheckReach.Request(poses=[matrix_to_pose_msg(p) for p in base_T_tcps]))
        future.add_done_callback(lambda _future: done.set())
        answer = future.result() if done.wait(wait + 5.0) else None
        if answer is None or len(answer.reachable) != len(base_T_tcps):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH}: no answer")
        return answer

    # ------------------------------------------------------------------ measurement and motion

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _measure(self, count: int, fresh: bool, after: float, handle, reference: str | None = None,
                 required: bool = True) -> ToolFrames:
        """``count`` consecutive tool frames: the first ones stamped after the robot settled
        (``fresh``), or the ones that follow the frames taken last; with a ``reference`` DRF
        its frames of the same tracker frames (:meth:`_paired`)."""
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
            chosen: list[int] = []
            scanned = None
            while True:
                if self._next_frame is None and fresh:
                    self._next_frame = self._first_frame_after(start)
                first = self._next_frame if self._next_frame is not None else self._tool_count
                if scanned is None or scanned < first:
                    chosen, scanned = [], first
                scanned = self._scan_frames(scanned, count, reference if required else None, chosen)
                available = len(chosen)
                if available >= count:
                    break
                self._check_cancel(handle)
                self._lock.wait(timeout=0.05)
                if self._tool_count != seen and available > 0:
                    seen = self._tool_count
                    deadline = time.monotonic() + timeout + period
                if time.monotonic() > deadline:
                    paired = f" paired with {reference} ({self._reference_says(reference)})" if required else ""
                    raise TargetingAborted(
                        Status.TOOL_NOT_VISIBLE,
                        f"only {max(available, 0)} of {count} fresh tool frames{paired}: none for {timeout:.1f} s; "
                        f"{self._tracker_says()}; the robot holds its pose")
            offset = self._tool_count - len(self._tool_frames)
            if min(first, chosen[0]) < offset:
                raise TargetingAborted(Status.TOOL_NOT_VISIBLE, "tool frames arrived faster than they were taken")
            frames = np.stack([self._tool_frames[i - offset][1] for i in chosen])
            stamps = [self._tool_frames[i - offset][0] for i in chosen]
            self._next_frame = chosen[-1] + 1
            paired = self._paired(reference, stamps, required, handle, period) if reference else None
            if noise is None and not self._noise_warned:
                self._noise_warned = True
                self.get_logger().warn("the tracker states no noise figure for the tool: the error bounds rest "
                                       "on the frames' own scatter")
            reference_noise = self._reference_noise[reference] if reference else None
        return ToolFrames(frames, base_T_tcp, noise, paired, reference_noise)

    def _scan_frames(self, start: int, count: int, reference: str | None, chosen: list[int]) -> int:
        """Append to ``chosen`` the absolute indices of tool frames from ``start`` on, up to
        ``count`` in all; returns the index to go on from. With a ``reference`` only frames whose
        tracker frame brought that DRF's pose too: one the DRF has a newer frame than is skipped
        (the DRF was not fitted in it, or its message was lost), the scan waits at one it may yet
        bring. The caller holds the lock."""
        offset = self._tool_count - len(self._tool_frames)
        i = max(start, offset)
        if reference is None:
            take = max(min(count - len(chosen), self._tool_count - i), 0)
            chosen.extend(range(i, i + take))
            return i + take
        frames = self._reference_frames[reference]
        newest = next(reversed(frames)) if frames else -math.inf
        while i < self._tool_count and len(chosen) < count:
            stamp = self._tool_frames[i - offset][0]
            if stamp in frames:
                chosen.append(i)
            elif stamp >= newest:
                break
            i += 1
        return i

    def _reference_says(self, name: str) -> str:
        status = self._reference_status[name]
        if status is None or status.status not in {v.value for v in contract.DrfVisibility}:
            return "no tracker status received"
        return (f"tracker reports {name} {contract.DrfVisibility(status.status).name}"
                f"{': ' + status.message if status.message else ''}")

    def _paired(self, name: str, stamps: list[float], required: bool, handle, period: float) -> np.ndarray | None:
        """The ``name`` DRF's frames stamped like the tool's ``stamps`` (one tracker frame each;
        the caller holds the lock). A DRF frame may arrive just after the tool's, so this waits
        until the DRF has a frame past the last stamp (or a few frame periods). ``required``:
        every frame (:meth:`_usable_frames` chose such frames) or TOOL_NOT_VISIBLE; else the
        frames found (None if none)."""
        frames = self._reference_frames[name]
        deadline = time.monotonic() + 5.0 * period + 0.1
        while not all(stamp in frames for stamp in stamps):
            newest = next(reversed(frames), -math.inf) if frames else -math.inf
            if newest > stamps[-1] or time.monotonic() > deadline:
                break
            self._check_cancel(handle)
            self._lock.wait(timeout=0.01)
        found = [frames[stamp] for stamp in stamps if stamp in frames]
        if required and len(found) < len(stamps):
            raise TargetingAborted(Status.TOOL_NOT_VISIBLE,
                                   f"the target's reference {name} was seen in {len(found)} of the tool's {len(stamps)} "
                                   f"frames ({self._reference_says(name)}); the robot holds its pose")
        return np.stack(found) if found else None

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
        """A goal that starts while the robot is silent (restarting, say) or before its first
        state reached this node (just started) waits up to robot_server_timeout for its joint
        states and flange pose: the silence before the goal is not the robot's failure, and the
        goal goes on as soon as they flow."""
        limit = float(self.get_parameter("robot_state_timeout").value)
        wait = float(self.get_parameter("robot_server_timeout").value)
        deadline = time.monotonic() + wait

        def silent() -> bool:
            return time.monotonic() - self._joint_received > limit or self._base_T_tcp is None

        with self._lock:
            if silent():
                self.get_logger().info(f"robot silent for {time.monotonic() - self._joint_received:.1f} s: "
                                       f"waiting up to {wait:g} s for {contract.JOINT_STATES}")
            while silent():
                self._check_cancel(handle)
                if time.monotonic() > deadline:
                    self._check_robot_alive()
                self._lock.wait(timeout=0.05)

    def _wait_future(self, future, handle, timeout: float, what: str, cancel_robot=None, watch=None):
        """The result of a robot-client future; checks the robot, the cancel request, the
        timeout and ``watch()`` (a reason to stop the robot, or '') every 20 ms meanwhile."""
        deadline = time.monotonic() + timeout
        while not self._robot.wait(future, 0.02):
            self._check_robot_alive()
            problem = watch() if watch is not None else ""
            if problem:
                if cancel_robot is not None:
                    cancel_robot()
                raise TargetingAborted(Status.DIVERGED, f"{problem}; the robot was stopped")
            if handle.is_cancel_requested:
                if cancel_robot is not None:
                    cancel_robot()
                raise TargetingAborted(Status.CANCELED, "canceled by the client; the robot was stopped")
            if time.monotonic() > deadline:
                raise TargetingAborted(Status.ROBOT_FAILED, f"{what}: no answer within {timeout:.1f} s")
        return future.result()

    def _far_target(self, frame: str, frame_T_target: np.ndarray) -> str:
        """Why a goal's target is absurdly far, checked before anything moves or is measured (a
        target 1e300 m away broke the measurement's numerics): in the localizer, from the latest
        tool frame; in a DRF's frame, from the DRF, which is in the cell with the tool."""
        limit = float(self.get_parameter("max_target_distance_mm").value)
        if frame != LOCALIZER:
            return target_distance_problem(frame_T_target, limit, f"the origin of {frame}")
        with self._lock:
            latest = self._tool_frames[-1][1] if self._tool_frames else None
        return "" if latest is None else target_distance_problem(se3.inverse(latest) @ frame_T_target, limit)

    def _safe_start(self, base_T_tcp: np.ndarray, tcp_T_tool_hat: np.ndarray, frame_T_tool: np.ndarray,
                    tool_T_target: np.ndarray) -> GoalEnvelope:
        """Before a goal's first move, from its first measurement (the reported flange pose, the
        measured tool pose in the target's frame and the residual ``tool_T_target``): refuse an
        absurdly far target, then one the arm cannot reach through the calibration (IK on the
        nominal model via :data:`contract.CHECK_REACH` of ``base_T_tcp @ X̂ @ tool_T_target @
        X̂⁻¹``), both INVALID_GOAL with the reason; returns the goal's safety envelope (checked
        on every command by :meth:`_move`, on every measurement by the goal's ``move``)."""
        problem = target_distance_problem(tool_T_target, float(self.get_parameter("max_target_distance_mm").value))
        if problem:
            raise TargetingAborted(Status.INVALID_GOAL, problem)
        base_T_tcp_target = law.next_base_T_tcp(base_T_tcp, tcp_T_tool_hat, tool_T_target)
        wait = float(self.get_parameter("robot_server_timeout").value)
        if not self._reach.wait_for_service(timeout_sec=wait):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH} is not available")
        done = threading.Event()
        future = self._reach.call_async(CheckReach.Request(poses=[matrix_to_pose_msg(base_T_tcp_target)]))
        future.add_done_callback(lambda _future: done.set())
        if not done.wait(wait + 5.0) or future.result() is None or len(future.result().reachable) != 1:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH}: no answer")
        answer = future.result()
        if not answer.reachable[0]:
            flange_mm = np.round(base_T_tcp_target[:3, 3] * 1e3, 1).tolist()
            raise TargetingAborted(Status.INVALID_GOAL, f"target out of the robot's reach through the calibration "
                                   f"(flange at {flange_mm} mm in {LWR_BASE}): {answer.messages[0]}")
        return GoalEnvelope.from_first_measurement(base_T_tcp, tcp_T_tool_hat, frame_T_tool, tool_T_target,
                                                   float(self.get_parameter("envelope_mm").value),
                                                   float(self.get_parameter("envelope_deg").value))

    def _move(self, base_T_tcp_next: np.ndarray, handle, envelope: GoalEnvelope | None = None) -> float:
        """Command one motion and wait for it; returns the motion time the robot reported.
        With an ``envelope`` (:meth:`_safe_start`), a command outside it is never sent and a
        motion whose reported flange pose leaves it is stopped: DIVERGED."""
        if envelope is not None:
            problem = envelope.flange_problem(base_T_tcp_next)
            if problem:
                raise TargetingAborted(Status.DIVERGED, f"{problem}; the robot holds its pose")
        if not self._robot.wait_for_server(timeout_sec=float(self.get_parameter("robot_server_timeout").value)):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot action server {contract.MOVE_TO_POSE} is not available")
        goal = MoveToPose.Goal(target=matrix_to_pose_stamped(base_T_tcp_next, LWR_BASE, self.get_clock().now().to_msg()))
        motion_timeout = float(self.get_parameter("motion_timeout").value)
        sent = self._robot.send_goal_async(goal)

        def cancel_sent():  # a cancel before the robot answered: stop the motion it may still accept
            if self._robot.wait(sent, 2.0) and sent.result().accepted:
                self._robot.wait(sent.result().cancel_goal_async(), 2.0)

        robot_handle = self._wait_future(sent, handle, motion_timeout, "robot goal", cancel_sent)
        if not robot_handle.accepted:
            raise TargetingAborted(Status.ROBOT_FAILED, "the robot rejected the motion goal")

        def cancel_robot():
            self._robot.wait(robot_handle.cancel_goal_async(), 2.0)

        def watch() -> str:
            with self._lock:
                reported = self._base_T_tcp
            return envelope.flange_problem(reported[1]) if envelope is not None and reported is not None else ""

        response = self._wait_future(robot_handle.get_result_async(), handle, motion_timeout,
                                     "robot motion", cancel_robot, watch)
        result = response.result
        if response.status != GoalStatus.STATUS_SUCCEEDED or result.status != MoveToPose.Result.REACHED:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot: {result.message or 'motion failed'}")
        return float(result.duration)

    # ------------------------------------------------------------------ the scene

    def publish_tool_tip(self, tool_T_tip: np.ndarray) -> None:
        """``tool → tip`` on /tf_static (re-sent when it changes) and the guide's axis, drawn
        in ``tip`` along its z, on :data:`contract.MARKERS`."""
        self._tf_static.set(contract.TOOL, contract.TIP, tool_T_tip)
        segment = np.array([[[0.0, 0.0, -GUIDE_AXIS_M[0]], [0.0, 0.0, GUIDE_AXIS_M[1]]]])
        self._markers.set("guide_axis", [line_list("guide_axis", 0, contract.TIP, segment, color(1.0, 0.85, 0.0))],
                          self.get_clock().now().to_msg())

    def publish_goal_markers(self, frame_id: str, frame_T_target: np.ndarray, entry: np.ndarray | None = None,
                             target_point: np.ndarray | None = None, name: str = "") -> None:
        """Show the goal that is starting: ``frame_id → target`` on /tf while it runs (re-sent
        at :data:`TARGET_TF_RATE_HZ`) and its markers on :data:`contract.MARKERS` until the next
        goal: the target's axes and, for a line goal, the ``entry`` and ``target_point`` (3,)
        and the line through them, all in ``frame_id`` [m]. ``frame_T_target`` is the planned
        tool pose (IterativeTargeting) or the planned tip pose on the line (AlignTrajectory);
        ``name`` (a plan's trajectory) labels the markers."""
        frame_T_target = np.asarray(frame_T_target, dtype=float)
        with self._lock:
            self._goal_target = (frame_id, frame_T_target)
        self._send_goal_target()
        ns = "goal" if not name else f"goal/{name}"
        markers = axes(ns, 0, frame_id, frame_T_target)
        if entry is not None and target_point is not None:
            line = np.array([entry, target_point], dtype=float)
            markers.append(points(ns, 3, frame_id, line, color(0.95, 0.2, 0.6)))
            markers.append(line_list(ns, 4, frame_id, line[None], color(0.95, 0.2, 0.6, 0.8)))
        for ns_old in [n for n in self._markers.namespaces if n.startswith("goal") and n != ns]:
            self._markers.clear(ns_old, self.get_clock().now().to_msg())
        self._markers.set(ns, markers, self.get_clock().now().to_msg())
        self._tool_path = []

    def _publish_tool_path(self, loc_T_tool: np.ndarray) -> None:
        """The running goal's measured tool positions, one per iteration, as a line in
        ``localizer`` on :data:`contract.MARKERS` (cleared when the next goal starts)."""
        self._tool_path.append(np.asarray(loc_T_tool, dtype=float)[:3, 3])
        path = np.array(self._tool_path)
        markers = [points("tool_path", 0, LOCALIZER, path, color(0.58, 0.4, 0.74), 0.003)]
        if len(path) > 1:
            markers.append(line_list("tool_path", 1, LOCALIZER, np.stack([path[:-1], path[1:]], axis=1),
                                     color(0.58, 0.4, 0.74), 0.0015))
        self._markers.set("tool_path", markers, self.get_clock().now().to_msg())

    def _send_goal_target(self) -> None:
        with self._lock:
            target = self._goal_target if self._busy else None
        if target is not None:
            self._tf.send([transform_stamped(target[0], contract.TARGET, target[1], self.get_clock().now().to_msg())])

    # ------------------------------------------------------------------ outputs

    def _publish_iteration(self, handle, goal_id, goal, it: Iteration, config, injected_deg, timing: dict) -> None:
        stamp = self.get_clock().now().to_msg()
        context: GoalContext = timing["context"]
        x_hat = it.tcp_T_tool_hat if it.tcp_T_tool_hat is not None else timing["x_hat_0"]
        x_hat_0 = timing["x_hat_0"]
        if context.tool_T_tip is not None:  # the loop's X_hat is the tip's (X_hat @ tool_T_tip)
            x_hat, x_hat_0 = (v @ se3.inverse(context.tool_T_tip) for v in (x_hat, x_hat_0))
        measured = matrix_to_pose_stamped(context.frame_T_tool(it.loc_T_tool), context.frame, stamp)
        reported = matrix_to_pose_stamped(it.base_T_tcp, LWR_BASE, stamp)
        commanded = (matrix_to_pose_stamped(it.base_T_tcp_next, LWR_BASE, stamp)
                     if it.base_T_tcp_next is not None else reported)
        errors = context.line_errors(it)
        if context.alignment is not None:
            handle.publish_feedback(AlignTrajectory.Feedback(iteration=it.index, roll_deg=context.roll_deg(),
                                                             **line_fields(errors)))
            target = matrix_to_pose_stamped(it.loc_T_tool @ it.tool_T_target, context.frame, stamp)
        else:
            handle.publish_feedback(IterativeTargeting.Feedback(
                iteration=it.index, translation_error_mm=it.translation_error_mm,
                rotation_error_deg=it.rotation_error_deg, measured_tool_pose=measured,
                commanded_tcp_pose=commanded, clamped=it.clamped,
                translation_error_bound_mm=it.bounds.translation_upper_mm,
                rotation_error_bound_deg=it.bounds.rotation_upper_deg, samples=it.samples))
            target = goal.target
        msg = TargetingIteration(
            goal_id=goal_id, iteration=it.index, translation_error_mm=it.translation_error_mm,
            rotation_error_deg=it.rotation_error_deg, target=target, measured_tool_pose=measured,
            reported_tcp_pose=reported, commanded_tcp_pose=commanded, clamped=it.clamped,
            injected_calibration_error_deg=injected_deg, gain=config.gain,
            tool_samples_spread_mm=it.spread_mm, samples=it.samples,
            translation_error_bound_mm=it.bounds.translation_upper_mm,
            rotation_error_bound_deg=it.bounds.rotation_upper_deg,
            translation_error_lower_mm=it.bounds.translation_lower_mm,
            rotation_error_lower_deg=it.bounds.rotation_lower_deg, confidence=config.confidence,
            law=int(timing["law"]),
            calibration_correction_deg=float(se3.rotation_angle_deg(se3.inverse(x_hat_0) @ x_hat)),
            hand_eye_estimate=matrix_to_pose_msg(x_hat),
            measure_time=timing["measure_time"],
            move_time=timing["move_time"], motion_duration=timing["motion_duration"],
            action=context.action(), roll_deg=context.roll_deg(), **line_fields(errors))
        msg.header.stamp = stamp
        msg.header.frame_id = context.frame
        self._iteration_pub.publish(msg)
        self._publish_tool_path(it.loc_T_tool)

    def _publish_result(self, goal_id, goal, outcome: Outcome, config, injected_deg, axis,
                        context: GoalContext) -> None:
        align = isinstance(goal, AlignTrajectory.Goal)
        stamp = self.get_clock().now().to_msg()
        if not align:
            target = goal.target
        elif context.last is not None:
            target = matrix_to_pose_stamped(context.last.loc_T_tool @ context.last.tool_T_target, context.frame, stamp)
        else:
            target = PoseStamped()
            target.header.frame_id = goal.entry.header.frame_id
        msg = TargetingResult(
            goal_id=goal_id, status=int(outcome.status), status_name=outcome.status.name,
            message=outcome.message, iterations=outcome.iterations,
            translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
            translation_tolerance_mm=config.tolerance_mm if config else getattr(goal, "translation_tolerance_mm", 0.0),
            rotation_tolerance_deg=config.tolerance_deg if config else getattr(goal, "rotation_tolerance_deg", 0.0),
            gain=config.gain if config else goal.gain, injected_calibration_error_deg=injected_deg,
            injected_calibration_error_axis=[float(v) for v in axis[:3]] if axis.size >= 3 else [0.0] * 3,
            target=target, duration=outcome.duration,
            translation_error_bound_mm=outcome.translation_error_bound_mm,
            rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
            samples=outcome.samples, frames=outcome.frames,
            law=int(contract.Law.ADAPTIVE if outcome.law == adaptive.AdaptiveLaw.name else contract.Law.PAPER),
            calibration_correction_deg=outcome.calibration_correction_deg, action=context.action(),
            **(dict(trajectory=goal.name, entry=goal.entry, target_point=goal.target_point, roll_deg=context.roll_deg(),
                    **line_fields(context.line_bounds(), bounds=True)) if align else {}))
        msg.header.stamp = stamp
        msg.header.frame_id = context.frame
        self._result_pub.publish(msg)


@dataclasses.dataclass
class GoalContext:
    """One goal's frames and target as ``_run`` set them up, and its last iteration."""

    align: bool = False
    """An AlignTrajectory goal (else IterativeTargeting)."""
    frame: str = LOCALIZER
    """The frame the target is held in (the loop's frames are in it)."""
    alignment: Alignment | None = None
    """AlignTrajectory: the line and its tolerances (the loop runs on the tip)."""
    line_target: LineTarget | None = None
    tool_T_tip: np.ndarray | None = None
    watch: ReferenceWatch | None = None
    """A localizer target: the base DRF's stillness (REFERENCE_MOVED)."""
    last: Iteration | None = None

    def action(self) -> str:
        return "align_trajectory" if self.align else "iterative_targeting"

    def frame_T_tool(self, frame_T_measured: np.ndarray) -> np.ndarray:
        """The tool pose of a loop pose (the tip's for AlignTrajectory)."""
        return frame_T_measured if self.tool_T_tip is None else frame_T_measured @ se3.inverse(self.tool_T_tip)

    def describe(self, frame_T_target: np.ndarray) -> str:
        if self.alignment is None:
            return f"target {np.round(frame_T_target[:3, 3] * 1e3, 2).tolist()} mm in {self.frame}"
        plan = self.alignment.line
        return (f"line {np.round(plan.entry * 1e3, 2).tolist()} -> {np.round(plan.target * 1e3, 2).tolist()} mm in "
                f"{self.frame}, standoff {plan.standoff_m * 1e3:g} mm, line tolerances "
                f"{self.alignment.distance_tolerance_mm:g} mm / {self.alignment.angle_tolerance_deg:g} deg / depth "
                f"{self.alignment.depth_tolerance_mm:g} mm")

    def line_errors(self, it: Iteration) -> line.LineErrors | None:
        return None if self.alignment is None else line.line_errors(it.loc_T_tool, self.alignment.line)

    def line_bounds(self) -> line.LineErrorBounds | None:
        """The line errors of the last measurement with the bounds its pose bounds imply (the
        ones the stopping rule decided on: :meth:`Alignment.line_bounds`)."""
        if self.alignment is None or self.last is None:
            return None
        return self.alignment.line_bounds(self.last.loc_T_tool, self.last.covariance, self.last.bounds)

    def roll_deg(self) -> float:
        """The roll of the tip's target about the line [deg]; NaN before the first measurement."""
        roll = self.line_target.roll_rad if self.line_target is not None else None
        return math.degrees(roll) if roll is not None else math.nan


def line_fields(values: line.LineErrors | line.LineErrorBounds | None, bounds: bool = False) -> dict[str, float]:
    """The line errors (and with ``bounds`` their upper bounds) as message fields; NaN without."""
    errors = values.errors if isinstance(values, line.LineErrorBounds) else values
    fields = {"entry_error_mm": errors.entry_mm if errors else math.nan,
              "target_error_mm": errors.target_mm if errors else math.nan,
              "angle_error_deg": errors.angle_deg if errors else math.nan,
              "depth_error_mm": errors.depth_mm if errors else math.nan}
    if bounds:
        have = isinstance(values, line.LineErrorBounds)
        fields.update(entry_error_bound_mm=values.entry_upper_mm if have else math.nan,
                      target_error_bound_mm=values.target_upper_mm if have else math.nan,
                      angle_error_bound_deg=values.angle_upper_deg if have else math.nan,
                      depth_error_bound_mm=values.depth_upper_mm if have else math.nan)
    return {name: float(value) for name, value in fields.items()}


def main(args=None) -> None:
    run_node(TargetingNode, args)


if __name__ == "__main__":
    main()
