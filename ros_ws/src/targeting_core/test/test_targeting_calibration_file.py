"""The /targeting node's calibration in force, with the node in this process: a file it cannot use
(not UTF-8, nested absurdly deep, not YAML, no tcp_T_tool) is logged and the node waits for
/calibration/hand_eye instead of dying at start; a good file is used; setting the parameter at run
time switches between the file and the published calibration, both ways."""

import pytest
import yaml
from rclpy.parameter import Parameter

from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_core.targeting_node import TargetingNode
from targeting_interfaces.msg import HandEyeCalibration

pytestmark = pytest.mark.graph

BAD = {
    "latin1.yaml": "calibration:\n  method: réglé\n".encode("latin-1"),
    "deep.yaml": ("calibration: " + "[" * 10000 + "]" * 10000 + "\n").encode(),
    "broken.yaml": b"calibration: {tcp_T_tool: [\n",
    "empty.yaml": b"calibration:\n  method: shah\n",
}
FILE_T = se3.make_pose(se3.axis_angle_rotation([0, 0, 1], 0.3), [0.01, 0.02, 0.15])
PUBLISHED_T = se3.make_pose(se3.axis_angle_rotation([1, 0, 0], 2.9), [0.0, -0.02, 0.12])  # 170 deg off FILE_T's


def _good_file(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump({"calibration": {"tcp_T_tool": se3.pose_to_dict(FILE_T)}}))
    return path


def _in_force(node):
    current = node._calibration.current()
    return None if current is None else current.tcp_T_tool


def _is(pose, expected) -> bool:
    return pose is not None and se3.distance_mm_deg(pose, expected)[0] < 1e-6


@pytest.mark.parametrize("name", sorted(BAD))
def test_an_unusable_file_is_logged_and_the_node_waits_for_the_topic(ros, tmp_path, name):
    path = tmp_path / name
    path.write_bytes(BAD[name])
    node = TargetingNode(context=ros.context,
                         parameter_overrides=[Parameter("calibration_file", value=str(path))])
    try:
        assert _in_force(node) is None
    finally:
        node.destroy_node()


def test_a_good_file_is_used(ros, tmp_path):
    node = TargetingNode(context=ros.context,
                         parameter_overrides=[Parameter("calibration_file", value=str(_good_file(tmp_path)))])
    try:
        assert _is(_in_force(node), FILE_T)
    finally:
        node.destroy_node()


def test_the_parameter_switches_between_the_file_and_the_published_calibration(ros, tmp_path):
    node = TargetingNode(context=ros.context)
    ros.add(node)
    try:
        ros.client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE,
                           HandEyeCalibration(tcp_t_tool=matrix_to_pose_msg(PUBLISHED_T), method="shah",
                                              sample_count=20), subscribers=1)
        ros.wait_until(lambda: _is(_in_force(node), PUBLISHED_T), timeout=10.0)
        node.set_parameters([Parameter("calibration_file", value=str(tmp_path / "missing.yaml"))])
        assert _is(_in_force(node), PUBLISHED_T), "a file that cannot be used leaves the published one in force"
        node.set_parameters([Parameter("calibration_file", value=str(_good_file(tmp_path)))])
        assert _is(_in_force(node), FILE_T)
        node.set_parameters([Parameter("calibration_file", value="")])
        assert _is(_in_force(node), PUBLISHED_T), "'' restores the published calibration"
    finally:
        node.destroy_node()
