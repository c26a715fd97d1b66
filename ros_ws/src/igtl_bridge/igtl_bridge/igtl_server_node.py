"""The ``/igtl_server`` node: the graph's live state to an OpenIGTLink client such as Slicer.

Serves on ``port`` (default 18945, beside PLUS's 18944) TRANSFORMs in millimetres, header v2
with ``TransformStatus`` OK, each stamped with the tool frame's time (:mod:`igtl_bridge.live_state`):
``ToolToTracker`` (every /tracker/tool/pose), ``GuideTipToImage`` (the guide tip of the default
tool definition in ``image`` while /registration/result holds a registration) and
``TargetToTracker`` (the running goal's target from /targeting/iteration, until its
/targeting/result). Without a client connected nothing is queued.
"""

from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node

from igtl_bridge.link import TransformServer
from igtl_bridge.live_state import LiveState
from targeting_core import contract, se3
from targeting_core.contract import LOCALIZER, PATIENT_DRF
from targeting_core.line import load_tool_definition
from targeting_core.ros_conversions import pose_msg_to_matrix, pose_stamped_to_matrix, stamp_to_seconds
from targeting_core.ros_node import Param, declare_parameters, run_node, topic_qos
from targeting_interfaces.msg import RegistrationResult, TargetingIteration, TargetingResult

PARAMETERS = (
    Param("port", contract.IGTL_SERVER_PORT, "OpenIGTLink port to serve on (127.0.0.1)", 1, 65535, read_only=True),
    Param("tool_file", "", "tool definition YAML (tool_T_tip); empty: targeting_core's default", read_only=True),
    Param("pairing_s", 0.05, "the patient DRF pose used for the tip is at most this much older than the "
          "tool's [s]", 0.0, 10.0, read_only=True),
)


class IgtlServerNode(Node):
    """Thin adapter: topics into :class:`LiveState`, its transforms out through :class:`TransformServer`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("igtl_server", **kwargs)
        p = declare_parameters(self, PARAMETERS)
        self.state = LiveState(load_tool_definition(p["tool_file"] or None).tool_T_tip, p["pairing_s"])
        self.server = TransformServer(int(p["port"]))
        self.sent = 0
        sub = self.create_subscription
        sub(PoseStamped, contract.TRACKER_TOOL_POSE, self._on_tool, topic_qos(contract.TRACKER_TOOL_POSE))
        sub(PoseStamped, contract.TRACKER_PATIENT_DRF_POSE, self._on_patient,
            topic_qos(contract.TRACKER_PATIENT_DRF_POSE))
        sub(RegistrationResult, contract.REGISTRATION_RESULT, self._on_registration,
            topic_qos(contract.REGISTRATION_RESULT))
        sub(TargetingIteration, contract.TARGETING_ITERATION, self._on_iteration,
            topic_qos(contract.TARGETING_ITERATION))
        sub(TargetingResult, contract.TARGETING_RESULT, lambda _msg: self.state.set_target(None),
            topic_qos(contract.TARGETING_RESULT))
        self.get_logger().info(f"igtl_server: serving on 127.0.0.1:{self.server.port}")

    def destroy_node(self) -> None:
        self.server.close()
        super().destroy_node()

    def _pose(self, msg: PoseStamped, name: str):
        try:
            return pose_stamped_to_matrix(msg, LOCALIZER, name)
        except se3.PoseError as exc:
            self.get_logger().warning(f"ignoring {name}: {exc}", throttle_duration_sec=5.0)
            return None

    def _on_tool(self, msg: PoseStamped) -> None:
        loc_T_tool = self._pose(msg, contract.TRACKER_TOOL_POSE)
        if loc_T_tool is not None:
            stamp_s = stamp_to_seconds(msg.header.stamp)
            self.sent += self.server.send(self.state.transforms(stamp_s, loc_T_tool), stamp_s)

    def _on_patient(self, msg: PoseStamped) -> None:
        loc_T_patient = self._pose(msg, contract.TRACKER_PATIENT_DRF_POSE)
        if loc_T_patient is not None:
            self.state.set_patient(stamp_to_seconds(msg.header.stamp), loc_T_patient)

    def _on_registration(self, msg: RegistrationResult) -> None:
        if msg.header.frame_id != PATIENT_DRF or msg.child_frame_id != contract.IMAGE:
            self.get_logger().warning(f"ignoring a registration of {msg.child_frame_id!r} in {msg.header.frame_id!r}")
            return
        self.state.set_registration(pose_msg_to_matrix(msg.patient_t_image, "patient_t_image"))
        self.get_logger().info(f"registration in force (FRE {msg.fre_mm:.3f} mm): sending "
                               f"{contract.IGTL_GUIDE_TIP_TO_IMAGE}")

    def _on_iteration(self, msg: TargetingIteration) -> None:
        target = self._pose(msg.target, "/targeting/iteration target")
        if target is not None:
            self.state.set_target(target)


def main(args=None) -> None:
    run_node(IgtlServerNode, args, num_threads=1, startup_errors=(ValueError, OSError))


if __name__ == "__main__":
    main()
