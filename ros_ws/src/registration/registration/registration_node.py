"""The /registration node: pivot calibration of the tracked pointer, fiducials touched with it,
and the paired-point registration of the planning images to the patient (DESIGN.md §10).

A thin adapter: the tracker's pointer, patient-DRF and status streams
(:mod:`registration.ros_streams`, subscribed only while a job runs) feed
:mod:`registration.touching` (pairing, averaging, stillness, the session of touches) and
:mod:`registration.solvers` (pivot calibration, registration, the outlier test). The touch
service and the pivot action wait for their tracker window in the executor's reentrant group,
so the node keeps serving meanwhile (one job at a time; compute runs beside it).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node

from registration import solvers, touching
from registration.ros_messages import patient_T_image_m, result_msg
from registration.ros_streams import Canceled, TrackerStreams
from registration.solvers import RegistrationError
from targeting_core import contract
from targeting_core.ros_actions import PromptActionServer
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import StaticTransforms
from targeting_interfaces.action import PivotCalibrate
from targeting_interfaces.msg import RegistrationResult
from targeting_interfaces.srv import ComputeRegistration, TouchFiducial

MAX_WINDOW_S = 60.0
"""Longest pivot or touch window a request may ask for [s]."""
STATUS_WAIT_S = 2.0
"""A job waits this long at most for the first tracker status after it subscribed."""
FEEDBACK_PERIOD_S = 0.25

PARAMS = (
    Param("pivot_duration_s", 5.0, "pivot calibration: how long poses are collected when the goal says 0 [s]",
          0.5, MAX_WINDOW_S),
    Param("pivot_min_frames", 50, "pivot calibration: fewest pointer poses it is solved from", 10, 100000),
    Param("touch_duration_s", 1.0, "touch: averaging window when the request says 0 [s]", 0.05, MAX_WINDOW_S),
    Param("touch_settle_s", 0.2, "touch: frames received this soon after the request are dropped (the hand "
          "may still be settling) [s]", 0.0, 10.0),
    Param("touch_min_frames", 20, "touch: fewest frames seeing both the pointer and the patient DRF", 1, 100000),
    Param("still_spread_mm", 1.0, "touch: refused when the tip moved more: its RMS spread about its mean beyond "
          "the tracker's stated noise (a 0.2 mm tremor measures 0.1-0.4 mm, a 4 mm slip 1.2 mm) [mm]", 0.01, 100.0),
    Param("outlier_false_alarm", solvers.DEFAULT_FALSE_ALARM, "compute: the rate at which the outlier test "
          "calls a good set of fiducials bad (a fiducial is named only when the set fails)", 1e-9, 0.49),
    Param("pointer_tip_error_mm", 0.25, "RMS 3-D error of pointer_tip_mm [mm] (its share of the FLE)", 0.0, 10.0),
)
TIP_PARAM = Param("pointer_tip_mm", [], "the pointer's tip in the pointer frame, x y z [mm], when known without a "
                  "pivot calibration (its manufacturer's figure); []: none, pivot-calibrate first. Setting it "
                  "replaces the tip in use (and drops the touches made with the old one)")


def declare_tip_parameter(node) -> list:
    """Declare :data:`TIP_PARAM` with dynamic typing (rclpy types an empty list default as a byte
    array and would then refuse three doubles; :func:`registration.touching.tip_from_parameter`
    checks the value instead)."""
    descriptor = TIP_PARAM.descriptor()
    descriptor.dynamic_typing = True
    value = node.declare_parameter(TIP_PARAM.name, TIP_PARAM.default, descriptor).value
    node.get_logger().info(f"parameter {TIP_PARAM.name} = {value}")
    return value


def _duration(requested: float, default: float, what: str) -> float:
    """A request's window [s] (0: ``default``); ValueError naming ``what`` when not usable."""
    if not (math.isfinite(requested) and 0.0 <= requested <= MAX_WINDOW_S):
        raise ValueError(f"{what} must be finite, in [0, {MAX_WINDOW_S:g}] s (0: the node's default), got "
                         f"{requested}")
    return float(requested) or float(default)


class RegistrationNode(Node):
    """Action /registration/pivot_calibrate, services /registration/{touch, compute}, topic
    /registration/result and ``patient_drf -> image`` on /tf_static."""

    def __init__(self):
        super().__init__("registration")
        p = declare_parameters(self, PARAMS)
        tip = touching.tip_from_parameter(declare_tip_parameter(self), p["pointer_tip_error_mm"])
        self._state = threading.Lock()   # the session
        self._busy = threading.Lock()    # one pivot or touch at a time
        self._session = touching.Session(tip)
        serve_group = ReentrantCallbackGroup()
        self._streams = TrackerStreams(self, callback_group=MutuallyExclusiveCallbackGroup())
        self._result_pub = self.create_publisher(RegistrationResult, contract.REGISTRATION_RESULT,
                                                 topic_qos(contract.REGISTRATION_RESULT))
        self._tf_static = StaticTransforms(self)
        self.create_service(TouchFiducial, contract.REGISTRATION_TOUCH, self._on_touch, callback_group=serve_group)
        self.create_service(ComputeRegistration, contract.REGISTRATION_COMPUTE, self._on_compute,
                            callback_group=serve_group)
        self._pivot_server = PromptActionServer(
            self, PivotCalibrate, contract.REGISTRATION_PIVOT_CALIBRATE, self._execute_pivot,
            goal_callback=lambda _goal: GoalResponse.ACCEPT,   # malformed goals get a message in the result
            cancel_callback=lambda _handle: CancelResponse.ACCEPT,
            handle_accepted_callback=lambda handle: handle.execute(), callback_group=serve_group,
            result_timeout=10,
            failure_result=lambda message: PivotCalibrate.Result(success=False,
                                                                 message=f"pivot calibration failed: {message}"))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.get_logger().info("registration ready: " + (
            f"pointer tip {_xyz(tip.pointer_t_tip_mm)} mm from {tip.source}" if tip else
            f"pointer not calibrated yet ({contract.REGISTRATION_PIVOT_CALIBRATE})"))

    def _param(self, name: str):
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ parameters

    def _check_parameters(self, parameters) -> SetParametersResult:
        values = {p.name: p.value for p in parameters}
        if "pointer_tip_mm" in values:
            try:
                touching.tip_from_parameter(values["pointer_tip_mm"], self._param("pointer_tip_error_mm"))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        names = {p.name for p in parameters}
        if names & {"pointer_tip_mm", "pointer_tip_error_mm"}:
            tip = touching.tip_from_parameter(self._param("pointer_tip_mm"), self._param("pointer_tip_error_mm"))
            if tip is not None:
                self._use_tip(tip)

    def _use_tip(self, tip: touching.PointerTip) -> str:
        """Make ``tip`` the pointer's; says which touches it dropped."""
        with self._state:
            dropped = self._session.set_tip(tip)
        note = f"; touches made with the old tip dropped: {', '.join(dropped)}" if dropped else ""
        self.get_logger().info(f"pointer tip {_xyz(tip.pointer_t_tip_mm)} mm from {tip.source}{note}")
        return note

    # ------------------------------------------------------------------ pivot calibration

    def _execute_pivot(self, goal_handle):
        result = PivotCalibrate.Result()
        try:
            duration = _duration(goal_handle.request.duration_s, self._param("pivot_duration_s"), "duration_s")
        except ValueError as exc:
            return self._pivot_failed(goal_handle, result, str(exc))
        if not self._busy.acquire(blocking=False):
            return self._pivot_failed(goal_handle, result, "busy: another pivot calibration or touch is running")
        try:
            with self._streams:
                window = self._collect(duration, 0.0, goal_handle)
        except Canceled:
            result.message = "pivot calibration canceled"
            goal_handle.canceled()
            return result
        except RegistrationError as exc:
            return self._pivot_failed(goal_handle, result, str(exc))
        finally:
            self._busy.release()
        return self._solve_pivot(goal_handle, result, window, duration)

    def _collect(self, duration: float, settle: float, goal_handle=None):
        """The tracker window of a job: from the first status after subscribing (+ ``settle``) for
        ``duration``; a goal's feedback and cancel are served meanwhile."""
        first = self._streams.first_status(STATUS_WAIT_S)
        if first is None:
            raise RegistrationError(f"no {contract.TRACKER_STATUS} within {STATUS_WAIT_S:g} s: is the tracker "
                                    "running?")
        start = max(first, time.monotonic()) + settle
        if goal_handle is None:
            return self._streams.window(start, start + duration)
        last = [time.monotonic()]

        def feedback(window) -> None:
            if time.monotonic() - last[0] >= FEEDBACK_PERIOD_S:
                last[0] = time.monotonic()
                poses = np.array([pose for _, pose in window.pointer]).reshape(-1, 4, 4)
                goal_handle.publish_feedback(PivotCalibrate.Feedback(
                    frames=len(poses), rotation_deg=_rotation_spread_deg(poses)))

        return self._streams.window(start, start + duration, lambda: goal_handle.is_cancel_requested, feedback)

    def _solve_pivot(self, goal_handle, result, window, duration: float):
        poses = touching.to_mm(np.array([pose for _, pose in window.pointer]).reshape(-1, 4, 4))
        result.frames = len(poses)
        result.rotation_deg = _rotation_spread_deg(poses)
        minimum = self._param("pivot_min_frames")
        if len(poses) < minimum:
            problem = window.pointer_problem()
            return self._pivot_failed(goal_handle, result, (
                f"pointer not seen: {len(poses)} poses on {contract.TRACKER_POINTER_POSE} in {duration:g} s, "
                f"{minimum} needed" + (f" ({problem})" if problem else "")))
        try:
            pivot = solvers.pivot_fit(poses)
        except RegistrationError as exc:
            return self._pivot_failed(goal_handle, result, str(exc))
        tip = touching.PointerTip(np.asarray(pivot.pointer_t_tip_mm, dtype=float), pivot.tip_error_mm ** 2,
                                  f"pivot calibration ({len(poses)} poses, RMS {pivot.rms_mm:.3f} mm)")
        note = self._use_tip(tip)
        result.success = True
        result.pointer_t_tip_mm = [float(v) for v in tip.pointer_t_tip_mm]
        result.loc_t_pivot_mm = [float(v) for v in pivot.loc_t_pivot_mm]
        result.rms_mm = float(pivot.rms_mm)
        result.message = (f"pivot calibration: tip {_xyz(tip.pointer_t_tip_mm)} mm in {contract.POINTER} "
                          f"(+-{math.sqrt(tip.variance_mm2):.3f} mm RMS), RMS residual {pivot.rms_mm:.3f} mm, "
                          f"{len(poses)} poses over {result.rotation_deg:.1f} deg{note}")
        self.get_logger().info(result.message)
        goal_handle.succeed()
        return result

    def _pivot_failed(self, goal_handle, result, message: str):
        result.success = False
        result.message = f"pivot calibration failed: {message}"
        self.get_logger().warning(result.message)
        goal_handle.abort()
        return result

    # ------------------------------------------------------------------ touch

    def _on_touch(self, request: TouchFiducial.Request, response: TouchFiducial.Response):
        try:
            touch = self._touch(request)
        except (RegistrationError, ValueError) as exc:
            response.message = f"touch refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        except Exception as exc:  # noqa: BLE001 - a request must never take the node down
            response.message = f"touch failed: internal error: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
            return response
        with self._state:
            replaced = self._session.store(touch)
        response.success = True
        response.patient_mm = [float(v) for v in touch.patient_mm]
        response.spread_mm = touch.spread_mm
        response.frames = touch.frames
        response.message = (f"{touch.name} {'re-touched' if replaced else 'touched'} at {_xyz(touch.patient_mm)} mm "
                            f"in {contract.PATIENT_DRF} ({touch.frames} frames, spread {touch.spread_mm:.3f} mm RMS "
                            f"of which {touch.motion_mm:.3f} mm beyond the tracker's noise; the mean "
                            f"+-{math.sqrt(touch.variance_mm2):.3f} mm RMS)")
        self.get_logger().info(response.message)
        return response

    def _touch(self, request: TouchFiducial.Request) -> touching.Touch:
        name = request.name.strip()
        if not name:
            raise RegistrationError("the fiducial's name is empty")
        duration = _duration(request.duration_s, self._param("touch_duration_s"), "duration_s")
        with self._state:
            tip = self._session.tip
        if tip is None:
            raise RegistrationError(f"the pointer is not calibrated: run {contract.REGISTRATION_PIVOT_CALIBRATE} "
                                    "or set the pointer_tip_mm parameter")
        if not self._busy.acquire(blocking=False):
            raise RegistrationError("busy: another pivot calibration or touch is running")
        try:
            with self._streams:
                window = self._collect(duration, self._param("touch_settle_s"))
        finally:
            self._busy.release()
        _, loc_T_pointer, loc_T_patient = touching.pair_by_stamp(window.pointer, window.patient)
        minimum = self._param("touch_min_frames")
        if len(loc_T_pointer) < minimum:
            problem = window.pointer_problem() or window.patient_problem()
            raise RegistrationError(f"{name}: pointer or patient DRF not seen: {len(loc_T_pointer)} frames with both "
                                    f"in {duration:g} s, {minimum} needed" + (f" ({problem})" if problem else ""))
        tips = touching.tip_positions_mm(touching.to_mm(loc_T_patient), touching.to_mm(loc_T_pointer),
                                         tip.pointer_t_tip_mm)
        touch = touching.average_touch(name, tips, self._param("still_spread_mm"), minimum,
                                       self._tracker_noise(window, tip, tips))
        with self._state:
            if self._session.tip is not tip:
                raise RegistrationError(f"{name}: the pointer's tip changed during the touch: touch it again")
        return touch

    @staticmethod
    def _tracker_noise(window, tip: touching.PointerTip, tips: np.ndarray) -> touching.TrackerNoise:
        """The tracker's stated noise of the window's tip (none when it states none)."""
        pointer, patient = window.frame_noise("pointer"), window.frame_noise("patient_drf")
        if pointer is None or patient is None:
            return touching.TrackerNoise()
        return touching.TrackerNoise(touching.tip_frame_variance_mm2(
            pointer.frame_covariance, patient.frame_covariance, tip.pointer_t_tip_mm, tips.mean(axis=0)),
            pointer.variance_factor(len(tips)))

    # ------------------------------------------------------------------ compute

    def _on_compute(self, request: ComputeRegistration.Request, response: ComputeRegistration.Response):
        try:
            with self._state:
                registration = self._session.register(list(request.names), list(request.image_mm),
                                                      float(request.image_fle_mm), self._param("outlier_false_alarm"))
        except RegistrationError as exc:
            response.message = f"registration refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        except Exception as exc:  # noqa: BLE001 - a request must never take the node down
            response.message = f"registration failed: internal error: {type(exc).__name__}: {exc}"
            self.get_logger().error(response.message)
            return response
        msg = result_msg(registration, self.get_clock().now().to_msg())
        self._result_pub.publish(msg)
        self._tf_static.set(contract.PATIENT_DRF, contract.IMAGE, patient_T_image_m(registration), msg.header.stamp)
        response.success = True
        response.message = registration.summary()
        response.result = msg
        self.get_logger().info(f"registration published: {response.message}")
        return response


def _rotation_spread_deg(loc_T_pointer: np.ndarray) -> float:
    return solvers.rotation_spread_deg(loc_T_pointer) if len(loc_T_pointer) > 1 else 0.0


def _xyz(values) -> str:
    return " ".join(f"{float(v):.3f}" for v in values)


def main(args=None):
    run_node(RegistrationNode, args, num_threads=5)


if __name__ == "__main__":
    main()
