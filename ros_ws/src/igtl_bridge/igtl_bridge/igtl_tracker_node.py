"""The ``/igtl_tracker`` node: a PLUS-like OpenIGTLink stream as the tracker topics.

Connects to ``host:port`` (default 127.0.0.1:18944, PlusServer's), takes the TRANSFORMs named
by ``transform_names`` (``body=DeviceName``; default :data:`contract.IGTL_TRANSFORM_NAMES`) and
publishes each as the body's PoseStamped (metres, frame ``localizer``, sensor-data QoS),
stamped with the message's timestamp (``stamp_source`` ``message``; PLUS stamps with the
frame's acquisition time on the system clock) or its arrival (``arrival``). ``/tracker/status``
follows every frame (a new timestamp) and at least every ``status_period_s``: per body OK, or
NOT_VISIBLE with why (stale, marked invalid by PLUS, never received, the connection lost);
``frame_rate_hz`` as measured. OpenIGTLink does not carry the tracker's noise: the per-frame
pose σ is the ``frame_sigma`` parameter (default the simulated Certus's tool figures,
:data:`targeting_core.cell.CERTUS_TOOL_FRAME_SIGMA`) and fills ``pose_covariance`` of visible bodies.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from igtl_bridge.link import IgtlClient
from igtl_bridge.stream import Backoff, IgtlError, TrackerStream, parse_name_map, pose_covariance
from targeting_core import contract
from targeting_core.cell import CERTUS_TOOL_FRAME_SIGMA
from targeting_core.contract import BASE_DRF, LOCALIZER, PATIENT_DRF, POINTER, TOOL, DrfVisibility
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_interfaces.msg import TrackerStatus

POSE_TOPICS = {BASE_DRF: contract.TRACKER_BASE_DRF_POSE, TOOL: contract.TRACKER_TOOL_POSE,
               PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE, POINTER: contract.TRACKER_POINTER_POSE}
STAMP_SOURCES = ("message", "arrival")
NO_COVARIANCE = np.zeros(36)

PARAMETERS = (
    Param("host", "127.0.0.1", "OpenIGTLink server to connect to (a PlusServer)", read_only=True),
    Param("port", contract.IGTL_DEFAULT_PORT, "its port", 1, 65535, read_only=True),
    Param("transform_names", [f"{body}={name}" for body, name in contract.IGTL_TRANSFORM_NAMES.items()],
          "TRANSFORM device name of each body, 'body=DeviceName'", read_only=True),
    Param("stamp_source", "message", "stamp of the poses: message (the TRANSFORM's timestamp) | arrival",
          read_only=True),
    Param("stale_after_s", 0.1, "a body whose last transform arrived longer ago is NOT_VISIBLE [s]", 0.001, 60.0,
          read_only=True),
    Param("status_period_s", 0.05, "longest time between two /tracker/status messages [s]", 0.005, 10.0,
          read_only=True),
    Param("frame_sigma", list(CERTUS_TOOL_FRAME_SIGMA), "per-frame 1-sigma of every body's pose, v [m] and "
          "omega [rad] in the body's frame (OpenIGTLink does not carry it)", read_only=True),
    Param("noise_correlation_time_s", 0.0, "stated correlation time of the tracker noise [s]", 0.0, 60.0,
          read_only=True),
    Param("noise_correlated_fraction", 0.0, "stated share of the noise variance that drifts", 0.0, 1.0,
          read_only=True),
    Param("reconnect_initial_s", 0.1, "first delay before reconnecting [s] (doubles up to reconnect_max_s)",
          0.001, 60.0, read_only=True),
    Param("reconnect_max_s", 2.0, "longest delay between reconnection attempts [s]", 0.001, 600.0, read_only=True),
)


class IgtlTrackerNode(Node):
    """Thin adapter: :class:`IgtlClient` messages through :class:`TrackerStream` to topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__("igtl_tracker", **kwargs)
        p = declare_parameters(self, PARAMETERS)
        if p["stamp_source"] not in STAMP_SOURCES:
            raise IgtlError(f"stamp_source {p['stamp_source']!r} is none of {', '.join(STAMP_SOURCES)}")
        self._stamp_from_message = p["stamp_source"] == "message"
        names = parse_name_map(list(p["transform_names"]), tuple(POSE_TOPICS))
        self._covariance = pose_covariance(p["frame_sigma"])
        self._lock = threading.Lock()
        self.stream = TrackerStream(names, p["stale_after_s"])
        self._link_problem = f"no OpenIGTLink connection to {p['host']}:{p['port']} yet"
        self._pose_pubs = {body: self.create_publisher(PoseStamped, POSE_TOPICS[body], topic_qos(POSE_TOPICS[body]))
                           for body in names}
        self._status_pub = self.create_publisher(TrackerStatus, contract.TRACKER_STATUS,
                                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self._status = TrackerStatus()
        self._status.header.frame_id = LOCALIZER
        self._status.noise_correlation_time_s = float(p["noise_correlation_time_s"])
        self._status.noise_correlated_fraction = float(p["noise_correlated_fraction"])
        self._last_stamp = TimeMsg()
        self._last_status_s = 0.0
        self._status_period_s = p["status_period_s"]
        self.create_timer(self._status_period_s, self._on_timer)
        self.client = IgtlClient(p["host"], int(p["port"]), self._on_message, self._on_link,
                                 Backoff(p["reconnect_initial_s"], p["reconnect_max_s"]))
        self.get_logger().info(f"igtl_tracker: {self.client.address}, transforms {names}, stamps from "
                               f"{p['stamp_source']}, stale after {p['stale_after_s']:g} s")
        self.client.start()

    def destroy_node(self) -> None:
        self.client.stop()
        super().destroy_node()

    def _on_link(self, connected: bool, text: str) -> None:
        with self._lock:
            self._link_problem = "" if connected else f"OpenIGTLink connection to {self.client.address} lost ({text})"
        if connected:
            self.get_logger().info(f"OpenIGTLink {text}")
        else:
            self.get_logger().warning(f"OpenIGTLink {self.client.address}: {text}; retrying with backoff",
                                      throttle_duration_sec=5.0)
        self._publish_status()

    def _on_message(self, message, arrival_s: float) -> None:
        if message.message_type != "TRANSFORM":
            return
        try:
            with self._lock:
                received = self.stream.receive(message.device_name, message.matrix, message.timestamp,
                                               message.metadata, arrival_s)
        except IgtlError as exc:
            self.get_logger().warning(f"ignoring a TRANSFORM: {exc}", throttle_duration_sec=5.0)
            return
        if received is None:
            return
        if received.new_frame:
            self._publish_status()  # the frame before this one is complete
        if received.loc_T_body is not None:
            stamp = self._stamp(received.stamp_s)
            msg = PoseStamped(pose=matrix_to_pose_msg(received.loc_T_body))
            msg.header.frame_id, msg.header.stamp = LOCALIZER, stamp
            self._pose_pubs[received.body].publish(msg)

    def _stamp(self, stamp_s: float) -> TimeMsg:
        """The pose's stamp; a message timestamp is rounded to the microsecond (a float of
        epoch seconds holds no more), so the bodies of one frame share it exactly."""
        if self._stamp_from_message:
            micros = round(stamp_s * 1e6)
            stamp = TimeMsg(sec=micros // 1_000_000, nanosec=(micros % 1_000_000) * 1000)
        else:
            stamp = self.get_clock().now().to_msg()
        self._last_stamp = stamp
        return stamp

    def _on_timer(self) -> None:
        if time.monotonic() - self._last_status_s >= 0.8 * self._status_period_s:
            self._publish_status()

    def _publish_status(self) -> None:
        now = time.monotonic()
        with self._lock:
            msg = self._status
            msg.header.stamp = self._last_stamp if self.stream.frame_number else self.get_clock().now().to_msg()
            msg.frame_number = self.stream.frame_number
            msg.frame_rate_hz = self.stream.rate.hz()
            for body in POSE_TOPICS:
                drf = getattr(msg, body)
                drf.name = body
                if body in self.stream.names:
                    visibility, text = self.stream.report(body, now, self._link_problem)
                else:
                    visibility, text = DrfVisibility.NOT_VISIBLE, f"no transform name for {body}"
                drf.status, drf.message = int(visibility), text
                drf.visible = visibility == DrfVisibility.OK
                drf.fit_rms_mm = float("nan")
                drf.pose_covariance = self._covariance if drf.visible else NO_COVARIANCE
            self._last_status_s = now
            self._status_pub.publish(msg)


def main(args=None) -> None:
    run_node(IgtlTrackerNode, args, num_threads=2, startup_errors=(ValueError, OSError))


if __name__ == "__main__":
    main()
