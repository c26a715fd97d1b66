"""The /calibration node: samples (tracker + robot), AX = YB solving, save/load, and the
automatic calibration action.

A thin adapter: :func:`calibration.procedure.auto_calibrate` runs the automatic calibration,
and this node supplies its world — motions through MoveToPose (:mod:`calibration.ros_motion`),
samples averaged from the tracker streams once the robot is still
(:mod:`calibration.ros_streams`) — and serves single samples, solving, save and load around
:mod:`calibration.procedure` and :mod:`calibration.storage`.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import rclpy
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from calibration import planning, procedure, sampling, solvers, state, storage
from calibration.procedure import ProcedureConfig, SolverOptions
from calibration.ros_messages import calibration_msg
from calibration.ros_motion import RobotMotion
from calibration.ros_streams import BUFFER_FRAMES, SampleStreams
from targeting_core import contract
from targeting_core.ros_actions import PromptActionServer
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import StaticTransforms, transform_stamped
from targeting_interfaces.action import AutoCalibrate
from targeting_interfaces.msg import HandEyeCalibration
from targeting_interfaces.srv import AddSample, ComputeCalibration, LoadCalibration, SaveCalibration

STATUS_WAIT_S = 1.0
"""A sample request waits this long at most for the tracker's status (its frame rate), right
after the node subscribed."""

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
    Param("estimate_noise", _DEFAULTS.solver.estimate_noise, "'refined' estimates the noise model from the "
          "residuals, starting from the configured one (false: it weighs with the configured model as it is)"),
    Param("calibration_file", "", "calibration YAML loaded and published at start (optional)"),
    Param("restore_state", True, "keep the calibration in force in state_file and restore it at start after "
          "the node was killed (false: neither)"),
    Param("state_file", "", "where the calibration in force is kept ('': $XDG_STATE_HOME/keyhole-targeting/"
          "calibration_domain<ROS_DOMAIN_ID>.yaml); removed when the node stops cleanly"),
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


def solver_options(p: dict) -> SolverOptions:
    """The solver options of the node's parameter values (CalibrationError / ValueError: the
    node does not start)."""
    if p["robust_loss"] not in ("", "huber", "cauchy"):
        raise ValueError(f"robust_loss must be '', 'huber' or 'cauchy', got '{p['robust_loss']}'")
    return SolverOptions(noise_model(p), robust_loss=p["robust_loss"] or None, reject_outliers=p["reject_outliers"],
                         outlier_threshold=p["outlier_threshold"], estimate_noise=p["estimate_noise"])


class CalibrationNode(Node):
    """Services /calibration/{add_sample, compute, save, load}, action
    /calibration/auto_calibrate, topic /calibration/hand_eye."""

    def __init__(self):
        super().__init__("calibration")
        p = declare_parameters(self, PARAMS)
        self.frames_per_sample = p["frames_per_sample"]
        self.sample_timeout = p["sample_timeout"]
        self.solver = solver_options(p)
        self.config = ProcedureConfig(
            pose_count=p["pose_count"], rotation_range_deg=p["rotation_range_deg"],
            translation_range_mm=p["translation_range_mm"], seed=p["seed"], method=p["default_method"],
            workspace=planning.Workspace(tuple(p["workspace_min"]), tuple(p["workspace_max"])),
            return_to_start=p["return_to_start"], solver=self.solver)

        self._state = threading.Lock()         # samples, calibration and result
        self._busy = threading.Lock()          # one sampling / calibration job at a time
        self._solving = threading.Lock()       # one compute request at a time (each may take seconds)
        self.samples: list[storage.Sample] = []
        self.calibration: storage.StoredCalibration | None = None
        self.state_path = state.state_path(p["state_file"]) if p["restore_state"] else None

        serve_group = ReentrantCallbackGroup()
        self._streams = SampleStreams(self, p["still_velocity_threshold"], p["still_duration"], p["invisible_frames"],
                                      callback_group=MutuallyExclusiveCallbackGroup())
        # rclpy action clients are not thread-safe: the robot client has a group of its own.
        self._robot = RobotMotion(self, p["move_duration_scale"], p["motion_timeout"],
                                  callback_group=MutuallyExclusiveCallbackGroup())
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
        self._auto_server = PromptActionServer(
            self, AutoCalibrate, contract.AUTO_CALIBRATE, self._execute_auto,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,   # malformed goals get a message in the result
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
            handle_accepted_callback=lambda handle: handle.execute(), callback_group=serve_group,
            result_timeout=10,
            failure_result=lambda message: AutoCalibrate.Result(
                success=False, message=f"automatic calibration failed: {message}"))

        if not self._restore() and p["calibration_file"]:
            try:
                self._load(p["calibration_file"])
                self.get_logger().info(f"loaded {p['calibration_file']}")
            except storage.StorageError as exc:
                self.get_logger().error(f"calibration_file: {exc}")
        self.get_logger().info("calibration ready")

    # ------------------------------------------------------------------ state

    def _restore(self) -> bool:
        """Load the state file a killed node left behind, if there is one; True if it held a
        calibration (then in force and published)."""
        if self.state_path is None or not self.state_path.exists():
            return False
        try:
            calibration, samples, _ = self._load(self.state_path)
        except storage.StorageError as exc:
            self.get_logger().error(f"state file not restored: {exc}")
            return False
        if calibration is None:
            self.get_logger().info(f"restored {len(samples)} samples from {self.state_path}")
            return False
        self.get_logger().info(f"restored the calibration in force from {self.state_path} (the node was not "
                               f"stopped cleanly): {calibration.method}, {len(samples)} samples")
        return True

    def _persist(self) -> None:
        """Write the calibration in force and the samples to the state file."""
        if self.state_path is None:
            return
        with self._state:
            calibration, samples = self.calibration, list(self.samples)
        try:
            storage.save(self.state_path, calibration, samples)
        except storage.StorageError as exc:
            self.get_logger().warning(f"calibration in force not kept for a restart: {exc}")

    def destroy_node(self):
        """A clean stop (the context shut down by a signal) removes the state file: the next
        session starts without this calibration. A crash leaves it for the restart."""
        if self.state_path is not None and not rclpy.ok():
            self.state_path.unlink(missing_ok=True)
        return super().destroy_node()

    # ------------------------------------------------------------------ sampling

    def _on_add_sample(self, request: AddSample.Request, response: AddSample.Response):
        frames = int(request.frames) or self.frames_per_sample
        response.sample_count = len(self.samples)
        if response.sample_count >= solvers.MAX_SAMPLES:
            response.message = (f"sample refused: {response.sample_count} samples stored, the most a calibration "
                                "takes (compute with clear_samples, or load a file)")
            return response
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
                take = self._streams.frames_take_s(frames, STATUS_WAIT_S)
                if take is not None and timeout < take[0]:
                    response.message = (f"sample refused: timeout {timeout:g} s is too short: {frames} frames take "
                                        f"at least {take[0]:.3g} s at the tracker's {take[1]:g} Hz")
                    self.get_logger().warning(response.message)
                    return response
                sample = self._streams.take_sample(frames, timeout)
        except sampling.SamplingError as exc:
            response.message = f"sample refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        finally:
            self._busy.release()
        with self._state:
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
        with self._state:
            self.calibration = stored
        self._publish()
        self._persist()
        self.get_logger().info(f"calibration computed: {result.summary()}")

    def _publish(self) -> HandEyeCalibration | None:
        if self.calibration is None:
            return None
        msg = calibration_msg(self.calibration, self.get_clock().now().to_msg())
        self._hand_eye_pub.publish(msg)
        self._tf_static.set_many([
            transform_stamped(contract.BASE_DRF, contract.LWR_BASE, self.calibration.drf_T_base, msg.header.stamp),
            transform_stamped(contract.LWR_TCP, contract.TOOL_MODEL, self.calibration.tcp_T_tool, msg.header.stamp)])
        return msg

    def _on_compute(self, request: ComputeCalibration.Request, response: ComputeCalibration.Response):
        if not self._solving.acquire(blocking=False):
            response.message = "busy: another compute request is running"
            return response
        try:
            return self._compute(request, response)
        except Exception as exc:  # noqa: BLE001 - a request must never take the node down
            response.success = False
            response.message = f"calibration failed: internal error: {type(exc).__name__}: {_one_line(exc)}"
            self.get_logger().error(response.message)
            return response
        finally:
            self._solving.release()

    def _compute(self, request: ComputeCalibration.Request, response: ComputeCalibration.Response):
        with self._state:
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
        response.calibration = calibration_msg(self.calibration, self.get_clock().now().to_msg())
        response.translation_residuals_mm = [float(v) for v in result.translation_residuals_mm]
        response.rotation_residuals_deg = [float(v) for v in result.rotation_residuals_deg]
        response.rejected_samples = [int(i) for i in result.rejected_samples]
        if request.clear_samples:
            with self._state:
                self.samples = []
        return response

    # ------------------------------------------------------------------ files

    def _save(self, path: str) -> str:
        with self._state:
            calibration, samples = self.calibration, list(self.samples)
        if calibration is None and not samples:
            raise storage.StorageError("nothing to save: no calibration and no samples yet")
        return str(storage.save(path, calibration, samples))

    def _load(self, path: str) -> tuple[storage.StoredCalibration | None, list[storage.Sample],
                                        HandEyeCalibration | None]:
        """Replace the samples (and the calibration, if the file has one: then published)."""
        calibration, samples = storage.load(path)
        with self._state:
            self.samples = samples
            if calibration is not None:
                self.calibration = calibration
        msg = self._publish() if calibration is not None else None
        self._persist()
        return calibration, samples, msg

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
            result.calibration = calibration_msg(self.calibration, self.get_clock().now().to_msg())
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

        start = self._streams.start_pose(self.sample_timeout)
        self.get_logger().info(f"auto_calibrate: {config.pose_count} poses, +-{config.rotation_range_deg:g} deg, "
                               f"+-{config.translation_range_mm:g} mm, seed {config.seed}, method {config.method}")
        outcome = procedure.auto_calibrate(
            start, config, move=lambda base_T_tcp: self._robot.move(base_T_tcp, should_cancel),
            sample=lambda: self._streams.take_sample(self.frames_per_sample, self.sample_timeout, should_cancel),
            should_cancel=should_cancel, on_progress=on_progress)
        if outcome.status in (procedure.Status.SUCCEEDED, procedure.Status.FAILED):
            with self._state:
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


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:197] + "..."


def main(args=None):
    run_node(CalibrationNode, args, num_threads=6)


if __name__ == "__main__":
    main()
