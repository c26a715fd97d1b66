"""The ``/tracker_sim`` node: a simulated NDI Optotrak Certus watching the DRFs and the pointer.

Subscribes to the true flange pose ``/lwr/ground_truth/tcp_pose`` (frame ``lwr_base``),
computes the true DRF poses from the scene file (``loc_T_tool = loc_T_drf @ drf_T_base @
base_T_tcp @ tcp_T_tool``) and the pointer's from the simulated hand (``loc_T_pointer =
loc_T_patient @ patient_T_pointer(t)``, :mod:`tracker_sim.hand`, driven by the ``hand_*``
parameters at run time), runs the marker-level model of :mod:`tracker_sim.optotrak` every
frame and publishes

* ``/tracker/base_drf/pose``, ``/tracker/tool/pose`` and, with a patient and a pointer in the
  scene, ``/tracker/patient_drf/pose`` and ``/tracker/pointer/pose`` (PoseStamped, frame
  ``localizer``, sensor-data QoS, stamped with the measurement time), only for a body whose pose
  was fitted;
* ``/tracker/status`` (TrackerStatus) every frame, whether or not anything was fitted: per
  DRF its visibility and the predicted covariance of one frame's pose, and the tracker's
  noise figures (frame rate, correlation time and share of the drifting marker noise) that
  a consumer needs to know how much averaging frames helps.

Without fresh ground truth of the robot (none received within ``ground_truth_timeout_s``, or
only rejected messages) the robot's DRFs (base_drf, tool) are not published and report
NO_GROUND_TRUTH with the reason; the patient DRF and the pointer, which the robot does not
carry, are measured all the same. An old pose is never repeated (except by the injected
``fault_freeze_*`` fault).
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import math
import threading
import time

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from targeting_core import contract, se3
from targeting_core.contract import BASE_DRF, LOCALIZER, LWR_BASE, PATIENT_DRF, POINTER, TOOL, DrfVisibility
from targeting_core.ros_conversions import pose_stamped_to_matrix
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_core.ros_tf import (
    LatchedMarkers,
    TransformBroadcaster,
    color,
    fill_transform,
    line_list,
    sphere,
    transform_stamped,
)
from targeting_interfaces.msg import DrfStatus, TrackerStatus
from tracker_sim.camera import CameraMove
from tracker_sim.hand import MAX_MISTOUCH_MM, MAX_TREMOR_MM, MODES, Hand, HandError, HandSettings
from tracker_sim.igtl_out import PlusLikeServer
from tracker_sim.optotrak import (
    BodyMeasurement,
    FaultConfig,
    Frame,
    MeasurementVolume,
    Optotrak,
    PoseCovarianceCache,
    TrackerConfig,
    TrackerStream,
)
from tracker_sim.scene import Scene, load_scene

POSE_TOPICS = {BASE_DRF: contract.TRACKER_BASE_DRF_POSE, TOOL: contract.TRACKER_TOOL_POSE,
               PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE, POINTER: contract.TRACKER_POINTER_POSE}
ROBOT_BODIES = (BASE_DRF, TOOL)
"""The bodies measured only with the robot's ground truth (the robot's DRFs)."""


def tracker_parameters(tracker: TrackerConfig) -> tuple[Param, ...]:
    """The node's parameters; the tracker model's defaults come from the scene file."""
    volume = tracker.volume
    return (
        Param("frame_rate_hz", 100.0, "tracker frame rate [Hz]", 1.0, 4000.0, read_only=True),
        Param("latency_ms", 0.0, "measurement-to-publication latency [ms]: each frame measures the robot "
              "as it was this long ago and is stamped with that time", 0.0, 200.0, read_only=True),
        Param("ground_truth_timeout_s", 0.25, "ground truth older than this (by arrival) is stale: no pose "
              "is published and the status says NO_GROUND_TRUTH [s]", 0.001, 60.0, read_only=True),
        Param("noise_lateral_mm", tracker.noise_lateral_mm,
              "per-axis RMS marker noise across the view (x, y) [mm]", 0.0, 10.0, read_only=True),
        Param("noise_depth_mm", tracker.noise_depth_mm, "RMS marker noise along the viewing axis (z) [mm]",
              0.0, 10.0, read_only=True),
        Param("noise_correlation_time_s", tracker.noise_correlation_time_s, "correlation time of the "
              "drifting share of the marker noise (an AR(1) process per marker coordinate) [s]; 0: white",
              0.0, 60.0, read_only=True),
        Param("noise_correlated_fraction", tracker.noise_correlated_fraction, "share of the marker noise "
              "variance that drifts with noise_correlation_time_s (0..1; the total stays noise_*_mm)",
              0.0, 1.0, read_only=True),
        Param("resolution_mm", tracker.resolution_mm, "quantisation step of marker coordinates [mm]; 0: none",
              0.0, 1.0, read_only=True),
        Param("visibility_cone_deg", tracker.visibility_cone_deg, "markers are lost beyond this angle "
              "between their emission axis and the camera [deg]", 1.0, 90.0, read_only=True),
        Param("max_marker_residual_mm", tracker.max_marker_residual_mm,
              "markers fitting worse are rejected as outliers [mm]", 0.01, 100.0, read_only=True),
        Param("volume_near_m", volume.near_m, "near limit of the measurement volume along the viewing "
              "axis [m]", 0.01, 100.0, read_only=True),
        Param("volume_far_m", volume.far_m, "far limit of the measurement volume [m]", 0.02, 100.0,
              read_only=True),
        Param("volume_half_angle_horizontal_deg", volume.half_angle_horizontal_deg,
              "horizontal (localizer x) half-angle of the volume [deg]", 0.1, 89.9, read_only=True),
        Param("volume_half_angle_vertical_deg", volume.half_angle_vertical_deg,
              "vertical (localizer y) half-angle of the volume [deg]", 0.1, 89.9, read_only=True),
        Param("seed", 0, "seed of the noise and fault generators (same seed, same measurements)",
              0, 2 ** 31 - 1, read_only=True),
        Param("fault_dropout_probability", 0.0, "probability that a frame is lost entirely (fault "
              "injection; 0: off)", 0.0, 1.0, read_only=True),
        Param("fault_outlier_probability", 0.0, "per marker and frame: probability of a reflection far "
              "from the marker (fault injection; 0: off)", 0.0, 1.0, read_only=True),
        Param("fault_outlier_min_mm", 5.0, "smallest outlier displacement [mm]", 0.0, 10000.0, read_only=True),
        Param("fault_outlier_max_mm", 50.0, "largest outlier displacement [mm]", 0.0, 10000.0, read_only=True),
        Param("fault_freeze_after_s", 0.0, "freeze the stream (repeat the last frame verbatim) this long "
              "after the first frame (fault injection; 0: off) [s]", 0.0, 1e6, read_only=True),
        Param("fault_freeze_duration_s", 0.0, "how long the freeze lasts; 0: for good [s]", 0.0, 1e6,
              read_only=True),
        Param("igtl_port", 0, "also serve the measured poses as a PLUS-like OpenIGTLink server on this port "
              "(127.0.0.1; TRANSFORMs ToolToTracker, BaseToTracker, PatientToTracker, PointerToTracker in mm); "
              "0: off", 0, 65535, read_only=True),
        Param("publish_topics", True, "publish the tracker topics (/tracker/*/pose, /tracker/status); false: "
              "the measured poses leave only over OpenIGTLink (igtl_port), as from a real tracker", read_only=True),
        *CAMERA_MOVE_PARAMETERS,
    )


CAMERA_MOVE_PARAMETERS = (
    Param("fault_camera_move_after_s", 0.0, "bumped camera (fault injection): the localizer jumps once "
          "relative to the world this long after the fault_camera_move_* parameters were set (at start or "
          "at run time) [s]", 0.0, 1e6),
    Param("fault_camera_move_mm", 0.0, "distance of that jump, along a seeded random direction; 0 mm and "
          "0 deg: off [mm]", 0.0, 1000.0),
    Param("fault_camera_move_deg", 0.0, "angle of that jump, about a seeded random axis through the "
          "camera [deg]", 0.0, 180.0),
)
"""Settable at run time (tracker_sim.camera.CameraMove)."""


def hand_parameters(scene: Scene) -> tuple[Param, ...]:
    """The simulated hand's parameters, settable at run time (``hand_<field>`` of
    :class:`tracker_sim.hand.HandSettings`); the tremor defaults to the scene's."""
    tremor_mm = scene.pointer_setup.tremor_mm if scene.pointer_setup is not None else 0.0
    return (
        Param("hand_mode", "away", f"what the simulated hand does with the pointer: {' | '.join(MODES)} (away: "
              "out of view; pivot: tip in the divot, the handle sweeping a cone; touch: tip on hand_fiducial)"),
        Param("hand_fiducial", "", "the scene fiducial the tip touches in hand_mode touch"),
        Param("hand_tremor_mm", tremor_mm, "RMS magnitude of the tip's 3-D tremor while touching [mm]", 0.0,
              MAX_TREMOR_MM),
        Param("hand_mistouch_fiducial", "", "fault injection: the fiducial touched off its point ('': none)"),
        Param("hand_mistouch_mm", 0.0, "how far off that fiducial the tip is placed, tangent to the head [mm]",
              0.0, MAX_MISTOUCH_MM),
    )


HAND_PARAMETER_NAMES = tuple(f"hand_{field.name}" for field in dataclasses.fields(HandSettings))


def quat_xyzw(rotation_matrix: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of one rotation matrix, in plain Python floats.

    Same result as ``se3.quat_from_matrix`` (Shepperd's method) for a single matrix, about
    40 times faster: at 400 Hz the batched numpy version would cost a third of a frame.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = rotation_matrix[:3, :3].tolist()
    trace = m00 + m11 + m22
    if trace >= m00 and trace >= m11 and trace >= m22:
        r = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = ((m21 - m12) / r, (m02 - m20) / r, (m10 - m01) / r, 0.25 * r)
    elif m00 >= m11 and m00 >= m22:
        r = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = (0.25 * r, (m01 + m10) / r, (m02 + m20) / r, (m21 - m12) / r)
    elif m11 >= m22:
        r = 2.0 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        q = ((m01 + m10) / r, 0.25 * r, (m12 + m21) / r, (m02 - m20) / r)
    else:
        r = 2.0 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        q = ((m02 + m20) / r, (m12 + m21) / r, 0.25 * r, (m10 - m01) / r)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[3] < 0.0 else 1.0
    return tuple(sign * c / norm for c in q)


def fill_pose_stamped(msg: PoseStamped, a_T_b: np.ndarray, stamp: TimeMsg) -> PoseStamped:
    """Write a 4x4 pose and a stamp into an existing PoseStamped (no allocations)."""
    msg.header.stamp = stamp
    position, orientation = msg.pose.position, msg.pose.orientation
    position.x, position.y, position.z = a_T_b[:3, 3].tolist()
    orientation.x, orientation.y, orientation.z, orientation.w = quat_xyzw(a_T_b)
    return msg


def frustum_edges(volume: MeasurementVolume) -> np.ndarray:
    """The 12 edges ``(12, 2, 3)`` [m] of the measurement volume in ``localizer``."""
    tan_h = math.tan(math.radians(volume.half_angle_horizontal_deg))
    tan_v = math.tan(math.radians(volume.half_angle_vertical_deg))
    signs = ((1, 1), (-1, 1), (-1, -1), (1, -1))
    near, far = ([[sx * d * tan_h, sy * d * tan_v, d] for sx, sy in signs] for d in (volume.near_m, volume.far_m))
    rings = [[ring[i], ring[(i + 1) % 4]] for ring in (near, far) for i in range(4)]
    return np.array(rings + [[near[i], far[i]] for i in range(4)])


NO_COVARIANCE = np.zeros(36)
NO_COVARIANCE.setflags(write=False)


def make_status(frame_rate_hz: float, tracker: TrackerConfig, absent: tuple[str, ...] = ()) -> TrackerStatus:
    """The TrackerStatus the node reuses every frame, with what does not change: frame, body
    names, the tracker's noise figures, and the bodies ``absent`` from the scene (NOT_VISIBLE,
    no markers, for good)."""
    msg = TrackerStatus()
    msg.header.frame_id = LOCALIZER
    msg.frame_rate_hz = float(frame_rate_hz)
    msg.noise_correlation_time_s = float(tracker.noise_correlation_time_s)
    msg.noise_correlated_fraction = float(tracker.noise_correlated_fraction)
    for name in POSE_TOPICS:
        drf = getattr(msg, name)
        drf.name, drf.pose_covariance = name, NO_COVARIANCE
        if name in absent:
            drf.status, drf.fit_rms_mm, drf.message = DrfVisibility.NOT_VISIBLE, float("nan"), f"no {name} in the scene"
    return msg


def fill_drf_status(msg: DrfStatus, body: BodyMeasurement, covariance: np.ndarray | None) -> DrfStatus:
    """Write one DRF's result into a reused DrfStatus; ``covariance`` (6, 6) is the predicted
    covariance of its pose (row-major into ``pose_covariance``), None without a pose (zeros)."""
    msg.status = int(body.status)
    msg.visible = body.visible
    msg.markers_seen = body.markers_seen
    msg.markers_total = body.markers_total
    msg.fit_rms_mm = float(body.fit_rms_mm)
    msg.message = body.message
    msg.pose_covariance = NO_COVARIANCE if covariance is None else covariance.reshape(36)
    return msg


def fill_status(msg: TrackerStatus, frame: Frame, stamp: TimeMsg, covariances: PoseCovarianceCache) -> TrackerStatus:
    """Write one frame into the reused status from :func:`make_status`; the covariances come
    from the cache (measured cost of a frame: see bench/bench_tracker.py)."""
    msg.header.stamp = stamp
    msg.frame_number = frame.frame_number
    for body in frame.bodies:
        fill_drf_status(getattr(msg, body.name), body, covariances.covariance(body, frame.time_s))
    return msg


class TrackerSimNode(Node):
    """Thin adapter: ground truth in, :class:`TrackerStream` frames out as messages."""

    def __init__(self, **kwargs) -> None:
        super().__init__("tracker_sim", **kwargs)
        scene_file = declare_parameters(self, [Param(
            "scene_file", "", "scene YAML with the true loc_T_drf, drf_T_base, tcp_T_tool, marker geometry "
            "and noise model; empty: the default share/tracker_sim/config/scene.yaml", read_only=True)])
        scene = load_scene(scene_file["scene_file"] or None)
        p = declare_parameters(self, tracker_parameters(scene.tracker))
        self.frame_rate_hz = p["frame_rate_hz"]
        self.latency_s = p["latency_ms"] * 1e-3
        self.ground_truth_timeout_s = p["ground_truth_timeout_s"]
        tracker = {name: p[name] for name in ("noise_lateral_mm", "noise_depth_mm", "noise_correlation_time_s",
                                              "noise_correlated_fraction", "resolution_mm",
                                              "visibility_cone_deg", "max_marker_residual_mm")}
        tracker["volume"] = MeasurementVolume(
            near_m=p["volume_near_m"], far_m=p["volume_far_m"],
            half_angle_horizontal_deg=p["volume_half_angle_horizontal_deg"],
            half_angle_vertical_deg=p["volume_half_angle_vertical_deg"])
        seed = p["seed"]
        faults = FaultConfig(
            dropout_probability=p["fault_dropout_probability"],
            outlier_probability=p["fault_outlier_probability"],
            outlier_min_mm=p["fault_outlier_min_mm"], outlier_max_mm=p["fault_outlier_max_mm"],
            freeze_after_s=p["fault_freeze_after_s"], freeze_duration_s=p["fault_freeze_duration_s"])
        self.scene = scene.with_tracker(**tracker)
        self._loc_T_base = self.scene.loc_T_base
        self._loc_T_drf = self.scene.loc_T_drf
        self._tcp_T_tool = self.scene.tcp_T_tool
        self.optotrak = Optotrak(self.scene.tracked_bodies, self.scene.tracker, faults, seed=seed)
        self.stream = TrackerStream(self.optotrak)
        self.camera = CameraMove(seed)
        self._camera_lock = threading.Lock()
        self._arm_camera_move(p["fault_camera_move_after_s"], p["fault_camera_move_mm"], p["fault_camera_move_deg"])
        self._seed = seed
        hand = declare_parameters(self, hand_parameters(self.scene))
        self._hand = Hand(self.scene, self._hand_settings(hand), seed)  # a bad setting ends the start
        self.get_logger().info(self._hand.describe())
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        # Ground truth: (stamp [s], pose) in arrival order, plus the arrival time of the last one.
        self._gt_stamps: collections.deque[float] = collections.deque(maxlen=1024)
        self._gt_poses: collections.deque[np.ndarray] = collections.deque(maxlen=1024)
        self._gt_arrival = -math.inf
        self._gt_rejected = ""
        self._last_status = {body.name: None for body in self.scene.tracked_bodies}
        self._last_logged = {body.name: -math.inf for body in self.scene.tracked_bodies}
        # Reused messages: publish() serialises synchronously, so filling one object per
        # topic every frame is safe and avoids constructing messages at 400 Hz.
        self._pose_msgs = {name: PoseStamped() for name in POSE_TOPICS}
        for msg in self._pose_msgs.values():
            msg.header.frame_id = LOCALIZER
        tracked = {body.name for body in self.scene.tracked_bodies}
        self._status_msg = make_status(self.frame_rate_hz, self.scene.tracker,
                                       tuple(name for name in POSE_TOPICS if name not in tracked))
        self.covariances = PoseCovarianceCache(self.scene.tracked_bodies, self.scene.tracker)

        self.publish_topics = p["publish_topics"]
        self._pose_pubs = {name: self.create_publisher(PoseStamped, topic, topic_qos(topic))
                           for name, topic in POSE_TOPICS.items() if name in tracked and self.publish_topics}
        # Reliable with a deep queue: a reliable subscriber sees every status change; the
        # contract's sensor-data subscribers are matched by it too.
        status_qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self._status_pub = (self.create_publisher(TrackerStatus, contract.TRACKER_STATUS, status_qos)
                            if self.publish_topics else None)
        self.create_subscription(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, self._on_ground_truth,
                                 topic_qos(contract.TRACKER_TOOL_POSE))
        # Frames come from a dedicated thread on an absolute schedule rather than an rclpy
        # timer: a timer drops every tick that a busy moment delays, a schedule catches up,
        # so the average rate holds as long as a frame costs less than its period.
        self._gt_lock = threading.Lock()
        self._stop = threading.Event()
        self.frames_skipped = 0
        self._frame_thread = threading.Thread(target=self._frame_loop, name="tracker_frames", daemon=True)
        self._start_scene()
        self.igtl = PlusLikeServer(p["igtl_port"]) if p["igtl_port"] else None
        if self.igtl is not None:
            self.get_logger().info(f"OpenIGTLink: serving the measured poses on 127.0.0.1:{self.igtl.port}")
        if not self.publish_topics:
            self.get_logger().info("publish_topics false: no tracker topics, "
                                   + ("OpenIGTLink only" if self.igtl else "and no igtl_port: nothing is served"))

        self.get_logger().info(
            f"tracker_sim: scene {self.scene.path}, frame rate {self.frame_rate_hz:g} Hz, latency "
            f"{self.latency_s * 1e3:g} ms, ground-truth timeout {self.ground_truth_timeout_s:g} s, "
            f"noise {tracker['noise_lateral_mm']:g}/{tracker['noise_lateral_mm']:g}/"
            f"{tracker['noise_depth_mm']:g} mm (x/y/z), of its variance a share "
            f"{tracker['noise_correlated_fraction']:g} drifting with correlation time "
            f"{tracker['noise_correlation_time_s']:g} s, resolution {tracker['resolution_mm']:g} mm, "
            f"visibility cone {tracker['visibility_cone_deg']:g} deg, volume {tracker['volume']}, "
            f"outlier threshold {tracker['max_marker_residual_mm']:g} mm, seed {seed}, faults {faults}; "
            f"bodies {[(b.name, b.marker_count) for b in self.scene.tracked_bodies]}")
        self._frame_thread.start()

    def _start_scene(self) -> None:
        """The measured DRFs on /tf (one TransformStamped per DRF, reused), the measurement
        volume and the phantom head (in ``patient_drf``, if the scene has one) on
        :data:`contract.MARKERS` (docs/design.md §9)."""
        self._tf = TransformBroadcaster(self)
        self._tf_msgs: dict[str, object] = {}
        self._markers = LatchedMarkers(self)
        stamp = self.get_clock().now().to_msg()
        self._markers.set("measurement_volume", [line_list(
            "measurement_volume", 0, LOCALIZER, frustum_edges(self.scene.tracker.volume),
            color(0.3, 0.6, 1.0, 0.6), 0.004)], stamp)
        phantom = self.scene.phantom
        if phantom is not None:
            self._markers.set("head_phantom", [sphere("head_phantom", 0, contract.PATIENT_DRF, phantom.center,
                                                      2.0 * phantom.radius_m, color(0.95, 0.8, 0.7, 0.5))], stamp)

    def _send_transforms(self, frame: Frame, stamp: TimeMsg) -> None:
        """``localizer → DRF`` of every DRF measured in this frame, stamped with its time;
        a DRF not seen is absent."""
        transforms = []
        for body in frame.bodies:
            if body.loc_T_body is None:
                continue
            msg = self._tf_msgs.get(body.name)
            if msg is None:
                msg = self._tf_msgs[body.name] = transform_stamped(LOCALIZER, body.name, np.eye(4))
            transforms.append(fill_transform(msg, body.loc_T_body, stamp, quat_xyzw(body.loc_T_body)))
        self._tf.send(transforms)

    def destroy_node(self) -> None:
        self._stop.set()
        if self._frame_thread.is_alive() and threading.current_thread() is not self._frame_thread:
            self._frame_thread.join(timeout=2.0)
        if self.igtl is not None:
            self.igtl.close()
        super().destroy_node()

    def _frame_loop(self) -> None:
        """Run :meth:`_on_frame` every period. Late frames are taken at once (catching up);
        after a stall of more than 0.1 s the schedule restarts and the frames that could not
        be taken are counted in ``frames_skipped`` and logged. Frame numbers count the frames
        actually taken, so their rate is the rate the node sustains."""
        period = 1.0 / self.frame_rate_hz
        next_time = time.monotonic()
        while not self._stop.is_set():
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0.0:
                if self._stop.wait(delay):
                    break
            elif delay < -max(0.1, 2.0 * period):
                lost = int(-delay / period)
                self.frames_skipped += lost
                next_time = time.monotonic()
                self.get_logger().warning(f"frame loop stalled for {-delay:.3f} s: {lost} frames not taken "
                                          f"({self.frames_skipped} so far)", throttle_duration_sec=5.0)
            try:
                self._on_frame()
            except Exception as exc:  # never let one bad frame end the stream
                if self._stop.is_set() or not self.context.ok():
                    break  # shutting down: publishers are gone
                self.get_logger().error(f"frame failed: {exc!r}", throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ the bumped camera

    def _arm_camera_move(self, after_s: float, distance_mm: float, angle_deg: float) -> None:
        with self._camera_lock:
            armed = self.camera.arm(time.monotonic(), after_s, distance_mm, angle_deg)
        if armed:
            self.get_logger().warning(f"fault: the camera will jump {distance_mm:g} mm / {angle_deg:g} deg "
                                      f"relative to the world in {after_s:g} s")

    def _on_parameters_set(self, parameters) -> None:
        if any(param.name in {p.name for p in CAMERA_MOVE_PARAMETERS} for param in parameters):
            self._arm_camera_move(*(float(self.get_parameter(p.name).value) for p in CAMERA_MOVE_PARAMETERS))
        if any(param.name in HAND_PARAMETER_NAMES for param in parameters):
            self._set_hand(self._hand_settings({name: self.get_parameter(name).value for name in HAND_PARAMETER_NAMES}))

    # ------------------------------------------------------------------ the simulated hand

    @staticmethod
    def _hand_settings(values: dict) -> HandSettings:
        return HandSettings(**{name.removeprefix("hand_"): value for name, value in values.items()
                               if name in HAND_PARAMETER_NAMES})

    def _check_parameters(self, parameters) -> SetParametersResult:
        """Refuse, at set time, a hand setting the scene cannot carry out (naming the parameter)."""
        changes = {param.name.removeprefix("hand_"): param.value for param in parameters
                   if param.name in HAND_PARAMETER_NAMES}
        if changes:
            try:
                dataclasses.replace(self._hand.settings, **changes).check(self.scene)
            except HandError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _set_hand(self, settings: HandSettings) -> None:
        """Swap in the hand for ``settings``; the frame thread takes it at its next frame."""
        try:
            hand = Hand(self.scene, settings, self._seed)
        except HandError as exc:  # refused at set time already; never leave the old hand half-changed
            self.get_logger().error(f"hand not changed: {exc}")
            return
        self._hand = hand
        self.get_logger().info(hand.describe())

    def _camera_moved(self, loc_T_bodies: np.ndarray | None) -> np.ndarray | None:
        """The bodies' true poses seen from where the camera now is (it may jump this frame)."""
        with self._camera_lock:
            jump = self.camera.update(time.monotonic())
            loc_now_T_loc_scene = self.camera.loc_now_T_loc_scene
        if jump is not None:
            self.get_logger().warning(f"fault: the camera jumped {jump.distance_mm:g} mm / {jump.angle_deg:g} deg "
                                      "relative to the world")
        return None if loc_T_bodies is None else loc_now_T_loc_scene @ loc_T_bodies

    # ------------------------------------------------------------------ ground truth

    def _on_ground_truth(self, msg: PoseStamped) -> None:
        try:
            base_T_tcp = pose_stamped_to_matrix(msg, expected_frame=LWR_BASE,
                                                name=contract.LWR_GROUND_TRUTH_TCP_POSE)
        except se3.PoseError as exc:
            self._gt_rejected = str(exc)
            self.get_logger().warning(f"rejected ground truth: {exc}", throttle_duration_sec=2.0)
            return
        stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._gt_lock:
            if self._gt_stamps and stamp_s < self._gt_stamps[-1]:
                # Out of order (or a restarted publisher): start the history afresh.
                self._gt_stamps.clear()
                self._gt_poses.clear()
            self._gt_stamps.append(stamp_s)
            self._gt_poses.append(base_T_tcp)
            self._gt_arrival = time.monotonic()
            self._gt_rejected = ""

    def _ground_truth_at(self, time_s: float) -> tuple[np.ndarray | None, str]:
        """The true flange pose at measurement time ``time_s``, or None and why not."""
        with self._gt_lock:
            return self._ground_truth_locked(time_s)

    def _ground_truth_locked(self, time_s: float) -> tuple[np.ndarray | None, str]:
        if not self._gt_poses:
            why = f"no ground truth received on {contract.LWR_GROUND_TRUTH_TCP_POSE}"
            return None, why + (f" (last message rejected: {self._gt_rejected})" if self._gt_rejected else "")
        age = time.monotonic() - self._gt_arrival
        if age > self.ground_truth_timeout_s:
            why = (f"ground truth on {contract.LWR_GROUND_TRUTH_TCP_POSE} is stale: last accepted message "
                   f"{age:.3f} s ago (timeout {self.ground_truth_timeout_s:g} s)")
            return None, why + (f"; last message rejected: {self._gt_rejected}" if self._gt_rejected else "")
        if self.latency_s == 0.0:
            return self._gt_poses[-1], ""
        stamps = self._gt_stamps
        index = bisect.bisect_right(stamps, time_s)
        if index == 0:
            return None, (f"no ground truth as old as the measurement time (latency "
                          f"{self.latency_s * 1e3:g} ms exceeds the buffered history)")
        if index == len(stamps):
            return self._gt_poses[-1], ""
        t0, t1 = stamps[index - 1], stamps[index]
        pose0, pose1 = self._gt_poses[index - 1], self._gt_poses[index]
        alpha = 0.0 if t1 <= t0 else (time_s - t0) / (t1 - t0)
        rot = pose0[:3, :3] @ se3.so3_exp(alpha * se3.so3_log(pose0[:3, :3].T @ pose1[:3, :3]))
        return se3.make_pose(rot, (1.0 - alpha) * pose0[:3, 3] + alpha * pose1[:3, 3]), ""

    # ------------------------------------------------------------------ frames

    def _on_frame(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        meas_ns = now_ns - int(round(self.latency_s * 1e9))
        meas_s = meas_ns * 1e-9
        base_T_tcp, reason = self._ground_truth_at(meas_s)
        hand = self._hand
        patient_T_pointer = hand.patient_T_pointer(meas_s)  # the hand moves on the tracker's frame time
        unmeasured = {}
        if base_T_tcp is None:
            unmeasured = {name: (DrfVisibility.NO_GROUND_TRUTH, reason) for name in ROBOT_BODIES}
        if patient_T_pointer is None and self.scene.pointer is not None:
            unmeasured[POINTER] = (DrfVisibility.NOT_VISIBLE, hand.away_reason)
        loc_T_bodies = self._camera_moved(self.scene.true_tracked_poses(base_T_tcp, patient_T_pointer))
        frame = self.stream.next_frame(meas_s, loc_T_bodies, reason, unmeasured)
        if frame is None:  # injected dropout: this frame never reaches the bus
            return
        stamp = TimeMsg(sec=meas_ns // 1_000_000_000, nanosec=meas_ns % 1_000_000_000)
        if self.publish_topics:
            for body in frame.bodies:
                if body.loc_T_body is not None:
                    self._pose_pubs[body.name].publish(
                        fill_pose_stamped(self._pose_msgs[body.name], body.loc_T_body, stamp))
            self._status_pub.publish(fill_status(self._status_msg, frame, stamp, self.covariances))
        self._send_transforms(frame, stamp)
        if self.igtl is not None:
            self.igtl.send_frame({body.name: body.loc_T_body for body in frame.bodies}, meas_ns * 1e-9)
        for body in frame.bodies:
            if body.status != self._last_status[body.name]:
                self._log_transition(body.name, body.status, body.message)

    def _log_transition(self, name: str, status: DrfVisibility, message: str) -> None:
        """Log a DRF's status change, at most once a second per DRF (flicker at the edge of
        the visibility cone would otherwise flood the log); the status topic has them all."""
        now = time.monotonic()
        if now - self._last_logged[name] < 1.0:
            return
        self._last_logged[name] = now
        self._last_status[name] = status
        text = f"{name}: {status.name}" + (f" ({message})" if message else "")
        if status in (DrfVisibility.OK, DrfVisibility.PARTIALLY_VISIBLE):
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)


def main(args=None) -> None:
    # Frames come from the node's own thread: one executor thread is enough. A bad scene file or
    # parameter ends the start with the reason.
    run_node(TrackerSimNode, args, num_threads=1, startup_errors=(Exception,))


if __name__ == "__main__":
    main()
