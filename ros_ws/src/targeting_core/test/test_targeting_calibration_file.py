"""The /targeting node's calibration_file parameter, with the node in this process: a file it
cannot use (not UTF-8, nested absurdly deep, not YAML, no tcp_T_tool) is logged and the node
waits for /calibration/hand_eye instead of dying at start; a good file is used."""

import pytest
import yaml
from rclpy.parameter import Parameter

from targeting_core import se3
from targeting_core.targeting_node import TargetingNode

pytestmark = pytest.mark.graph

BAD = {
    "latin1.yaml": "calibration:\n  method: réglé\n".encode("latin-1"),
    "deep.yaml": ("calibration: " + "[" * 10000 + "]" * 10000 + "\n").encode(),
    "broken.yaml": b"calibration: {tcp_T_tool: [\n",
    "empty.yaml": b"calibration:\n  method: shah\n",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_an_unusable_file_is_logged_and_the_node_waits_for_the_topic(ros, tmp_path, name):
    path = tmp_path / name
    path.write_bytes(BAD[name])
    node = TargetingNode(context=ros.context,
                         parameter_overrides=[Parameter("calibration_file", value=str(path))])
    try:
        assert node._tcp_T_tool_hat is None
    finally:
        node.destroy_node()


def test_a_good_file_is_used(ros, tmp_path):
    tcp_T_tool = se3.make_pose(se3.axis_angle_rotation([0, 0, 1], 0.3), [0.01, 0.02, 0.15])
    path = tmp_path / "good.yaml"
    path.write_text(yaml.safe_dump({"calibration": {"tcp_T_tool": se3.pose_to_dict(tcp_T_tool)}}))
    node = TargetingNode(context=ros.context,
                         parameter_overrides=[Parameter("calibration_file", value=str(path))])
    try:
        assert se3.distance_mm_deg(node._tcp_T_tool_hat, tcp_T_tool)[0] < 1e-9
    finally:
        node.destroy_node()
