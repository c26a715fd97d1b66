"""The /calibration node: samples (tracker + robot), AX = YB solving, save/load, and the
automatic calibration action.

A thin adapter: :func:`calibration.procedure.auto_calibrate` runs the automatic calibration,
and this node supplies its world — motions through MoveToPose, samples averaged from the
tracker streams once the robot is still — and serves single samples, solving, save and load
around :mod:`calibration.sampling`, :mod:`calibration.procedure` and :mod:`calibration.storage`.
Waits for data are on one condition that every subscription notifies (no sleep polling);
motions wait on the action client's responses. The node subscribes to the tracker and the
robot only while a sample or an automatic calibration runs
(:class:`targeting_core.ros_node.OnDemandSubscriptions`): idle, it costs no CPU.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState

from calibration import planning, procedure, sampling, solvers, storage
from calibration.procedure import Canceled, MotionFailed, ProcedureConfig, SolverOptions
from targeting_core import contract, se3
from targeting_core.ros_actions import PromptActionServer, SafeActionClient
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_core.ros_node import OnDemandSubscriptions, Param, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import StaticTransforms, transform_stamped
from targeting_interfaces.action import AutoCalibrate, MoveToPose
from targeting_interfaces.msg import HandEyeCalibration, TrackerStatus
from targeting_interfaces.srv import AddSample, ComputeCalibration, LoadCalibration, SaveCalibration

BUFFER_FRAMES = 1000
CANCEL_CHECK_S = 0.05
"""Longest wait between looks at a goal's cancel state: rclpy marks a goal canceling only
after the cancel callback returned, so no callback can notify that moment."""
FRESH_TCP_S = 2.0
"""auto_calibrate starts from a flange pose received at most this long ago."""
STATUS_WAIT_S = 1.0
"""A sample request waits this long at most for the tracker's status (its frame rate), right
after the node subscribed."""
ROBOT_SERVER_TIMEOUT_S = 5.0
ROBOT_GOAL_TIMEOUT_S = 10.0

_DEFAULTS, _NOISE, _WORKSPACE = ProcedureConfig(), solvers.NoiseModel(), planning.Workspace()
PARAMS = (
    Param("frames_per_sample", 20, "tracker frames averaged per sample", 1, 1000),
    Param("sample_timeout", 5.0, "give up on a sample after this long [s]", 0.1, 600.0),
    Param("still_velocity_threshold", 1e-3, "robot is still when every joint is slower than this [rad/s]",
          0.0, 1.0),
    Param("still_duration", 0.2, "how long the robot must have been still [s]", 0.0, 10.0),
    Param("invisible_frames", 5, "consecutive tracker frames without a DRF before a sample is refused",
          1, 1000),
    Param("default_method", _DEFAULTS.method, f"solver when none is given: {', '.join(solvers.METHODS)}"),
    Param("reject_outliers", _DEFAULTS.solver.reject_outliers,
          "drop samples whose noise-whitened residual is an outlier"),
    Param("outlier_threshold", _DEFAULTS.solver.outlier_threshold,
          "outlier threshold on the whitened residual norm (x robust noise scale)", 1.0, 100.0),
    Param("robust_loss", "", "robust loss of 'refined': '', 'huber' or 'cauchy'"),
    Param("tracker_noise_mm", _NOISE.tracker_translation_mm, "per-axis tracker position noise of a DRF pose [mm]",
          1e-4, 100.0),
    Param("tracker_noise_deg", _NOISE.tracker_rotation_deg, "per-axis tracker rotation noise of a DRF pose [deg]",
          1e-5, 10.0),
    Param("robot_noise_mm", _NOISE.robot_translation_mm, "per-axis noise of the reported flange position [mm]",
          0.0, 100.0),
    Param("robot_noise_deg", _NOISE.robot_rotation_deg, "per-axis noise of the reported flange rotation [deg]",
          0.0, 10.0),
    Param("base_drf_noise_scale", 1.0, "base DRF pose noise as a multiple of tracker_noise_mm/deg (1: both DRFs "
          "alike, 0: noise on the relative pose only); 'refined' starts from this model and estimates it", 0.0, 100.0),
    Param("pose_count", _DEFAULTS.pose_count, "auto_calibrate: poses planned when the goal says 0", 3, 500),
    Param("rotation_range_deg", _DEFAULTS.rotation_range_deg,
          "auto_calibrate: rotation amplitude about the flange [deg]", 1.0, 89.0),
    Param("translation_range_mm", _DEFAULTS.translation_range_mm,
          "auto_calibrate: translation amplitude per axis [mm]", 0.0, 500.0),
    Param("seed", _DEFAULTS.seed, "auto_calibrate: seed of the pose plan when the goal says 0", 0, 2 ** 31 - 1),
    Param("workspace_min", _WORKSPACE.minimum, "lowest flange position allowed [m] (x, y, z)"),
    Param("workspace_max", _WORKSPACE.maximum, "highest flange position allowed [m] (x, y, z)"),
    Param("move_duration_scale", 0.0, "duration_scale sent with each motion (0: the robot's own time_scale)",
          0.0, 100.0),
    Param("motion_timeout", 60.0, "give up on one robot motion after this long [s]", 1.0, 3600.0),
    Param("return_to_start", _DEFAULTS.return_to_start, "auto_calibrate: move back to the start pose at the end"),
    Param("calibration_file", "", "calibration YAML loaded and published at start (optional)"),
)


NOISE_PARAMS = ("tracker_noise_mm", "tracker_noise_deg", "base_drf_noise_scale", "robot_noise_mm", "robot_noise_deg")


def noise_model(p: dict) -> solvers.NoiseModel:
    """The configured noise model from the node's parameter values; CalibrationError (a
    ValueError: the node does not start) names the parameters and the bad entry."""
    scale = p["base_drf_noise_scale"]
    try:
        return solvers.NoiseModel(p["tracker_noise_mm"], p["tracker_noise_deg"], p["robot_noise_mm"],
                                  p["robot_noise_deg"], base_drf_translation_mm=scale * p["tracker_noise_mm"],
                                  base_drf_rotation_deg=scale * p["tracker_noise_deg"])
    except solvers.CalibrationError as exc:
        values = ", ".join(f"{name}={p[name]}" for name in NOISE_PARAMS)
        raise solvers.CalibrationError(f"parameters {values}: {exc}") from None


def fill_noise(msg: HandEyeCalibration, result: solvers.CalibrationResult | None) -> HandEyeCalibration:
    """The noise fields of ``msg``: the model ``result`` was weighted with, its per-block
    scales and noise scale; NaN without a result (a calibration loaded from a file)."""
    nan = float("nan")
    model = result.noise if result is not None else None
    drf_mm, drf_deg = model.base_drf_mm_deg() if model is not None else (nan, nan)
    msg.noise_estimated = bool(result is not None and result.noise_estimated)
    msg.tracker_noise_mm = float(model.tracker_translation_mm) if model is not None else nan
    msg.tracker_noise_deg = float(model.tracker_rotation_deg) if model is not None else nan
    msg.base_drf_noise_mm, msg.base_drf_noise_deg = float(drf_mm), float(drf_deg)
    msg.robot_noise_mm = float(model.robot_translation_mm) if model is not None else nan
    msg.robot_noise_deg = float(model.robot_rotation_deg) if model is not None else nan
    msg.noise_scale = float(result.noise_scale) if result is not None else nan
    for block in solvers.NOISE_BLOCKS:
        setattr(msg, f"{block}_noise_scale", float(result.noise_scales.get(block, nan)) if result is not None else nan)
    return msg


def calibration_msg(calibration: storage.StoredCalibration, stamp,
                    result: solvers.CalibrationResult | None = None) -> HandEyeCalibration:
    """HandEyeCalibration message of a stored calibration, with the noise model of the
    ``result`` it was computed as (NaN noise fields without one)."""
    msg = HandEyeCalibration()
    msg.header.stamp = stamp
    msg.header.frame_id = contract.BASE_DRF
    msg.tcp_t_tool = matrix_to_pose_msg(calibration.tcp_T_tool)
    msg.drf_t_base = matrix_to_pose_msg(calibration.drf_T_base)
    msg.method = calibration.method
    msg.sample_count = int(calibration.sample_count)
    msg.rejected_count = len(calibration.rejected_samples)
    msg.translation_rms_mm = float(calibration.translation_rms_mm)
    msg.rotation_rms_deg = float(calibration.rotation_rms_deg)
    msg.tcp_t_tool_translation_std_mm = float(calibration.tcp_T_tool_translation_std_mm)
    msg.tcp_t_tool_rotation_std_deg = float(calibration.tcp_T_tool_rotation_std_deg)
    msg.drf_t_base_translation_std_mm = float(calibration.drf_T_base_translation_std_mm)
    msg.drf_t_base_rotation_std_deg = float(calibration.drf_T_base_rotation_std_deg)
    msg.condition_score = float(calibration.condition_score)
    return fill_noise(msg, result)


def _never() -> bool:
    return False


def _since(buffer, t_start: float, receipt: int, older: int = 0) -> list:
    """The entries of ``buffer`` (in receipt order) received at or after ``t_start``, plus the
    ``older`` ones before them: walks back from the newest, so a wait costs the window only."""
    taken = []
    for entry in reversed(buffer):
        if entry[receipt] < t_start:
            if older <= 0:
                break
            older -= 1
        taken.append(entry)
    taken.reverse()
    return taken


class CalibrationNode(Node):
    """Services /calibration/{add_sample, compute, save, load}, action
    /calibration/auto_calibrate, topic /calibration/hand_eye."""

    def __init__(self):
        super().__init__("calibration")
        p = declare_parameters(self, PARAMS)
        self.frames_per_sample = p["frames_per_sample"]
        self.sample_timeout = p["sample_timeout"]
        self.still_velocity = p["still_velocity_threshold"]
        self.still_duration = p["still_duration"]
        self.invisible_frames = p["invisible_frames"]
        self.move_duration_scale = p["move_duration_scale"]
        self.motion_timeout = p["motion_timeout"]
        if p["robust_loss"] not in ("", "huber", "cauchy"):
            raise ValueError(f"robust_loss must be '', 'huber' or 'cauchy', got '{p['robust_loss']}'")
        self.solver = SolverOptions(
            noise_model(p),
            robust_loss=p["robust_loss"] or None, reject_outliers=p["reject_outliers"],
            outlier_threshold=p["outlier_threshold"])
        self.config = ProcedureConfig(
            pose_count=p["pose_count"], rotation_range_deg=p["rotation_range_deg"],
            translation_range_mm=p["translation_range_mm"], seed=p["seed"], method=p["default_method"],
            workspace=planning.Workspace(tuple(p["workspace_min"]), tuple(p["workspace_max"])),
            return_to_start=p["return_to_start"], solver=self.solver)

        self._data = threading.Condition()     # buffers and state; notified by every message
        self._busy = threading.Lock()          # one sampling / calibration job at a time
        self._drf = collections.deque(maxlen=BUFFER_FRAMES)    # (stamp, pose, receipt)
        self._tool = collections.deque(maxlen=BUFFER_FRAMES)
        self._tcp = collections.deque(maxlen=BUFFER_FRAMES)
        self._joints = collections.deque(maxlen=BUFFER_FRAMES)  # (receipt, positions, velocities)
        self._status = collections.deque(maxlen=BUFFER_FRAMES)  # (receipt, TrackerStatus)
        self._bad_input: dict[str, str] = {}
        self.samples: list[storage.Sample] = []
        self.calibration: storage.StoredCalibration | None = None
        self.result: solvers.CalibrationResult | None = None   # what self.calibration was computed as, if it was

        sub_group = MutuallyExclusiveCallbackGroup()
        serve_group = ReentrantCallbackGroup()
        client_group = MutuallyExclusiveCallbackGroup()   # rclpy action clients are not thread-safe
        streams = [(PoseStamped, topic, lambda m, b=buffer, f=frame, w=what: self._on_pose(m, b, f, w), topic_qos(topic))
                   for topic, buffer, frame, what in (
                       (contract.TRACKER_BASE_DRF_POSE, self._drf, contract.LOCALIZER, "base DRF"),
                       (contract.TRACKER_TOOL_POSE, self._tool, contract.LOCALIZER, "tool"),
                       (contract.LWR_TCP_POSE, self._tcp, contract.LWR_BASE, "robot tcp"))]
        streams += [(TrackerStatus, contract.TRACKER_STATUS, self._on_status, topic_qos(contract.TRACKER_STATUS)),
                    (JointState, contract.JOINT_STATES, self._on_joints, topic_qos(contract.JOINT_STATES))]
        self._streams = OnDemandSubscriptions(self, streams, callback_group=sub_group, on_open=self._clear_buffers)
        self._hand_eye_pub = self.create_publisher(HandEyeCalibration, contract.CALIBRATION_HAND_EYE,
                                                   topic_qos(contract.CALIBRATION_HAND_EYE))
        # Y_hat and X_hat in the tree (docs/design.md §9): base_drf -> lwr_base, lwr_tcp -> tool_model.
        self._tf_static = StaticTransforms(self)
        for srv_type, name, callback in (
                (AddSample, contract.CALIBRATION_ADD_SAMPLE, self._on_add_sample),
                (ComputeCalibration, contract.CALIBRATION_COMPUTE, self._on_compute),
                (SaveCalibration, contract.CALIBRATION_SAVE, self._on_save),
                (LoadCalibration, contract.CALIBRATION_LOAD, self._on_load)):
            self.create_service(srv_type, name, callback, callback_group=serve_group)
        self._move_client = SafeActionClient(self, MoveToPose, contract.MOVE_TO_POSE, callback_group=client_group)
        self._auto_server = PromptActionServer(
            self, AutoCalibrate, contract.AUTO_CALIBRATE, self._execute_auto,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,   # malformed goals get a message in the result
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
            handle_accepted_callback=lambda handle: handle.execute(), callback_group=serve_group,
            result_timeout=10,
            failure_result=lambda message: AutoCalibrate.Result(
                success=False, message=f"automatic calibration failed: {message}"))

        if p["calibration_file"]:
            try:
                self._load(p["calibration_file"])
                self.get_logger().info(f"loaded {p['calibration_file']}")
            except storage.StorageError as exc:
                self.get_logger().error(f"calibration_file: {exc}")
        self.get_logger().info("calibration ready")

    # ------------------------------------------------------------------ subscriptions

    def _clear_buffers(self) -> None:
        with self._data:
            for buffer in (self._drf, self._tool, self._tcp, self._joints, self._status):
                buffer.clear()

    def _on_pose(self, msg: PoseStamped, buffer, frame: str, what: str) -> None:
        try:
            pose = pose_stamped_to_matrix(msg, expected_frame=frame, name=what)
        except se3.PoseError as exc:
            if self._bad_input.get(what) != str(exc):
                self.get_logger().warning(f"ignoring {what} pose: {exc}")
                self._bad_input[what] = str(exc)
            return
        with self._data:
            buffer.append((stamp_to_seconds(msg.header.stamp), pose, time.monotonic()))
            self._data.notify_all()

    def _on_status(self, msg: TrackerStatus) -> None:
        with self._data:
            self._status.append((time.monotonic(), msg))
            self._data.notify_all()

    def _on_joints(self, msg: JointState) -> None:
        positions = np.asarray(msg.position, dtype=float)
        velocities = np.asarray(msg.velocity, dtype=float)
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
            return
        with self._data:
            self._joints.append((time.monotonic(), positions, velocities))
            self._data.notify_all()

    def _wait_for(self, predicate: Callable[[], object], deadline: float,
                  should_cancel: Callable[[], bool] = _never):
        """Wait on the data condition until ``predicate()`` (called with it held) is truthy or
        ``deadline`` (monotonic) passed; returns its last value, raises Canceled."""
        with self._data:
            while True:
                value = predicate()
                if value:
                    return value
                if should_cancel():
                    raise Canceled()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return value
                self._data.wait(min(remaining, CANCEL_CHECK_S))

    # ------------------------------------------------------------------ sampling

    def _still(self, duration: float) -> bool:
        now = time.monotonic()
        joints = _since(self._joints, now - duration, receipt=0, older=1)
        return sampling.is_still(joints, now, duration, self.still_velocity)

    def _take_sample(self, frames: int, timeout: float, should_cancel: Callable[[], bool] = _never) -> storage.Sample:
        """Wait for stillness, collect ``frames`` tracker frames, average; SamplingError says why not."""
        deadline = time.monotonic() + timeout
        if not self._wait_for(lambda: self._still(self.still_duration), deadline, should_cancel):
            if not self._joints:
                raise sampling.SamplingError(f"no {contract.JOINT_STATES} received: "
                                             "cannot tell whether the robot is still")
            raise sampling.SamplingError(f"the robot is moving (joint speed above {self.still_velocity:g} rad/s "
                                         f"within the last {self.still_duration:g} s)")
        t_start = time.monotonic()

        def window():
            drf = [(s, pose) for s, pose, _ in _since(self._drf, t_start, receipt=2)]
            tool = [(s, pose) for s, pose, _ in _since(self._tool, t_start, receipt=2)]
            statuses = [m for _, m in _since(self._status, t_start, receipt=0)]
            return (drf, tool, statuses, len(sampling.pair_by_stamp(drf, tool)[0]),
                    sampling.visibility_problem(statuses, self.invisible_frames))

        def ready():
            taken = window()
            return taken if taken[3] >= frames or taken[4] else None

        taken = self._wait_for(ready, deadline, should_cancel)
        if taken is None:
            with self._data:
                _, _, statuses, paired, _ = window()
                last_status = self._status[-1][0] if self._status else None
            if statuses:
                hint = ""
            elif last_status is not None:
                hint = f"; the last {contract.TRACKER_STATUS} came {time.monotonic() - last_status:.2f} s ago"
            else:
                hint = f"; no {contract.TRACKER_STATUS} received either: is the tracker running?"
            raise sampling.SamplingError(f"timed out after {timeout:g} s with {paired} of {frames} tracker "
                                         f"frames seeing both DRFs{hint}")
        drf, tool, _, _, problem = taken
        if problem:
            raise sampling.SamplingError(problem)
        with self._data:
            still = self._still(time.monotonic() - t_start)
            tcp = [(s, pose) for s, pose, _ in self._tcp]
        if not still:
            raise sampling.SamplingError("the robot moved while the sample was taken")
        return sampling.average_sample(drf, tool, tcp, frames)

    def _frames_take_s(self, frames: int, wait_s: float) -> tuple[float, float] | None:
        """(shortest time ``frames`` tracker frames take [s], the tracker's rate [Hz]) from the
        latest tracker status (waiting up to ``wait_s`` for one), None when none came."""
        self._wait_for(lambda: self._status, time.monotonic() + wait_s)
        with self._data:
            rate = self._status[-1][1].frame_rate_hz if self._status else 0.0
        return (frames / rate, rate) if rate > 0 and math.isfinite(rate) else None

    def _on_add_sample(self, request: AddSample.Request, response: AddSample.Response):
        frames = int(request.frames) or self.frames_per_sample
        response.sample_count = len(self.samples)
        if not (math.isfinite(request.timeout) and request.timeout >= 0.0):
            response.message = f"timeout must be finite and >= 0 (0: the node's sample_timeout), got {request.timeout}"
            return response
        if frames > BUFFER_FRAMES:
            response.message = f"frames must be at most {BUFFER_FRAMES} (the frames kept per DRF), got {frames}"
            return response
        timeout = float(request.timeout) or self.sample_timeout
        if not self._busy.acquire(blocking=False):
            response.message = "busy: another sample or an automatic calibration is running"
            return response
        try:
            with self._streams:
                take = self._frames_take_s(frames, STATUS_WAIT_S)
                if take is not None and timeout < take[0]:
                    response.message = (f"sample refused: timeout {timeout:g} s is too short: {frames} frames take "
                                        f"at least {take[0]:.3g} s at the tracker's {take[1]:g} Hz")
                    self.get_logger().warning(response.message)
                    return response
                sample = self._take_sample(frames, timeout)
        except sampling.SamplingError as exc:
            response.message = f"sample refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        finally:
            self._busy.release()
        with self._data:
            self.samples.append(sample)
            response.index = len(self.samples) - 1
            response.sample_count = len(self.samples)
        response.success = True
        response.drf_spread_mm = sample.drf_spread_mm
        response.tool_spread_mm = sample.tool_spread_mm
        response.tool_rotation_spread_deg = sample.tool_rotation_spread_deg
        response.drf_t_tool = matrix_to_pose_msg(sample.drf_T_tool)
        response.base_t_tcp = matrix_to_pose_msg(sample.base_T_tcp)
        response.message = (f"sample {response.index} stored ({frames} frames, tool spread "
                            f"{sample.tool_spread_mm:.3f} mm / {sample.tool_rotation_spread_deg:.4f} deg)")
        self.get_logger().info(response.message)
        return response

    # ------------------------------------------------------------------ solving

    def _store(self, result: solvers.CalibrationResult) -> None:
        """Make ``result`` the calibration in force and publish it."""
        stored = storage.StoredCalibration.from_result(result, time.time())
        with self._data:
            self.calibration, self.result = stored, result
        self._publish()
        self.get_logger().info(f"calibration computed: {result.summary()}")

    def _publish(self) -> HandEyeCalibration | None:
        if self.calibration is None:
            return None
        msg = calibration_msg(self.calibration, self.get_clock().now().to_msg(), self.result)
        self._hand_eye_pub.publish(msg)
        self._tf_static.set_many([
            transform_stamped(contract.BASE_DRF, contract.LWR_BASE, self.calibration.drf_T_base, msg.header.stamp),
            transform_stamped(contract.LWR_TCP, contract.TOOL_MODEL, self.calibration.tcp_T_tool, msg.header.stamp)])
        return msg

    def _on_compute(self, request: ComputeCalibration.Request, response: ComputeCalibration.Response):
        with self._data:
            samples = list(self.samples)
        try:
            result = procedure.solve(samples, request.method.strip() or self.config.method, self.solver)
        except solvers.CalibrationError as exc:
            response.message = f"calibration failed with {len(samples)} samples: {exc}"
            self.get_logger().warning(response.message)
            return response
        self._store(result)
        response.success = True
        response.message = result.summary()
        response.calibration = calibration_msg(self.calibration, self.get_clock().now().to_msg(), result)
        response.translation_residuals_mm = [float(v) for v in result.translation_residuals_mm]
        response.rotation_residuals_deg = [float(v) for v in result.rotation_residuals_deg]
        response.rejected_samples = [int(i) for i in result.rejected_samples]
        if request.clear_samples:
            with self._data:
                self.samples = []
        return response

    # ------------------------------------------------------------------ files

    def _save(self, path: str) -> str:
        with self._data:
            calibration, samples = self.calibration, list(self.samples)
        if calibration is None and not samples:
            raise storage.StorageError("nothing to save: no calibration and no samples yet")
        return str(storage.save(path, calibration, samples))

    def _load(self, path: str) -> tuple[storage.StoredCalibration | None, list[storage.Sample],
                                        HandEyeCalibration | None]:
        """Replace the samples (and the calibration, if the file has one: then published)."""
        calibration, samples = storage.load(path)
        with self._data:
            self.samples = samples
            if calibration is not None:
                self.calibration, self.result = calibration, None
        return calibration, samples, self._publish() if calibration is not None else None

    def _on_save(self, request: SaveCalibration.Request, response: SaveCalibration.Response):
        if not request.path.strip():
            response.message = "path is empty"
            return response
        try:
            response.path = self._save(request.path.strip())
        except storage.StorageError as exc:
            response.message = str(exc)
            return response
        response.success = True
        response.message = f"saved to {response.path}"
        return response

    def _on_load(self, request: LoadCalibration.Request, response: LoadCalibration.Response):
        if not request.path.strip():
            response.message = "path is empty"
            return response
        try:
            calibration, samples, msg = self._load(request.path.strip())
        except storage.StorageError as exc:
            response.message = str(exc)
            self.get_logger().warning(f"load refused: {exc}")
            return response
        except Exception as exc:  # noqa: BLE001 - a request must never take the node down
            response.message = f"cannot load {request.path.strip()}: internal error: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
            return response
        response.success = True
        if calibration is None:
            response.message = f"{len(samples)} samples loaded; the file holds no calibration (run compute)"
            return response
        response.calibration = msg
        response.message = f"loaded {calibration.method} calibration and {len(samples)} samples, published"
        return response

    # ------------------------------------------------------------------ auto_calibrate

    def _wait_future(self, future, timeout: float, should_cancel: Callable[[], bool]):
        """The result of a robot-client future, None after ``timeout`` s; raises Canceled."""
        deadline = time.monotonic() + timeout
        while not self._move_client.wait(future, min(max(0.0, deadline - time.monotonic()), CANCEL_CHECK_S)):
            if should_cancel():
                raise Canceled()
            if time.monotonic() > deadline:
                return None
        return future.result()

    def _move(self, base_T_tcp: np.ndarray, should_cancel: Callable[[], bool]) -> None:
        """Move the flange through MoveToPose; MotionFailed says why it did not get there."""
        if not self._move_client.wait_for_server(timeout_sec=ROBOT_SERVER_TIMEOUT_S):
            raise MotionFailed(f"{contract.MOVE_TO_POSE} is not available")
        goal = MoveToPose.Goal(
            target=matrix_to_pose_stamped(base_T_tcp, contract.LWR_BASE, self.get_clock().now().to_msg()),
            duration_scale=float(self.move_duration_scale))
        handle = self._wait_future(self._move_client.send_goal_async(goal), ROBOT_GOAL_TIMEOUT_S, should_cancel)
        if handle is None or not handle.accepted:
            raise MotionFailed("the robot did not accept the motion")
        try:
            wrapped = self._wait_future(handle.get_result_async(), self.motion_timeout, should_cancel)
        except Canceled:
            handle.cancel_goal_async()
            raise
        if wrapped is None:
            handle.cancel_goal_async()
            raise MotionFailed(f"the motion did not finish within {self.motion_timeout:g} s")
        result = wrapped.result
        if result.status != MoveToPose.Result.REACHED:
            raise MotionFailed(f"robot refused or failed (status {result.status}): {result.message}")

    def _start_pose(self) -> np.ndarray | None:
        """The flange pose now; right after bringup the first one may still be on its way."""
        def fresh():  # (stamp, pose, receipt) or None
            latest = self._tcp[-1] if self._tcp else None
            return latest if latest is not None and time.monotonic() - latest[2] <= FRESH_TCP_S else None

        latest = self._wait_for(fresh, time.monotonic() + self.sample_timeout)
        return latest[1] if latest else None

    def _execute_auto(self, goal_handle):
        result = AutoCalibrate.Result()
        if not self._busy.acquire(blocking=False):
            result.message = "busy: another sample or an automatic calibration is running"
            goal_handle.abort()
            return result
        try:
            with self._streams:
                outcome = self._auto(goal_handle)
        except Exception as exc:  # a terminal state whatever happens; the node keeps serving
            result.message = f"automatic calibration failed: {type(exc).__name__}: {exc}"
            self.get_logger().error(result.message)
            goal_handle.abort()
            return result
        finally:
            self._busy.release()
        result.message = outcome.message
        result.poses_planned = outcome.poses_planned
        result.poses_sampled, result.poses_skipped = len(outcome.samples), len(outcome.skipped)
        if outcome.succeeded:
            result.calibration = calibration_msg(self.calibration, self.get_clock().now().to_msg(), outcome.result)
            save_path = goal_handle.request.save_path.strip()
            try:
                result.saved_path = self._save(save_path) if save_path else ""
            except storage.StorageError as exc:
                result.message += f"; NOT saved: {exc}"
                goal_handle.abort()
                return result
            result.success = True
            goal_handle.succeed()
        elif outcome.status == procedure.Status.CANCELED and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def _auto(self, goal_handle) -> procedure.Outcome:
        goal = goal_handle.request
        config = self.config.for_goal(goal.pose_count, goal.rotation_range_deg, goal.translation_range_mm,
                                      goal.seed, goal.method)

        def should_cancel() -> bool:
            return goal_handle.is_cancel_requested

        def on_progress(progress: procedure.Progress) -> None:
            goal_handle.publish_feedback(AutoCalibrate.Feedback(**dataclasses.asdict(progress)))

        start = self._start_pose()
        self.get_logger().info(f"auto_calibrate: {config.pose_count} poses, +-{config.rotation_range_deg:g} deg, "
                               f"+-{config.translation_range_mm:g} mm, seed {config.seed}, method {config.method}")
        outcome = procedure.auto_calibrate(
            start, config, move=lambda base_T_tcp: self._move(base_T_tcp, should_cancel),
            sample=lambda: self._take_sample(self.frames_per_sample, self.sample_timeout, should_cancel),
            should_cancel=should_cancel, on_progress=on_progress)
        if outcome.status in (procedure.Status.SUCCEEDED, procedure.Status.FAILED):
            with self._data:
                self.samples = list(outcome.samples)
        if outcome.result is not None:
            self._store(outcome.result)
        if outcome.return_problem:
            self.get_logger().warning(f"auto_calibrate: not back at the start pose: {outcome.return_problem}")
        if outcome.status == procedure.Status.CANCELED:
            self.get_logger().info("auto_calibrate: canceled")
        elif not outcome.succeeded:
            self.get_logger().warning(f"auto_calibrate: {outcome.message}")
        return outcome


def main(args=None):
    run_node(CalibrationNode, args, num_threads=6)


if __name__ == "__main__":
    main()
