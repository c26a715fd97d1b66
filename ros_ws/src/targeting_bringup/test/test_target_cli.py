"""``scripts/target``: its lines (each error with its bound and the frames), and goals the
/targeting node refuses (bad confidence or sample cap) printed as INVALID_GOAL, exit 1."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from targeting_bringup import target
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_msg_to_matrix


def _feedback(**fields):
    values = dict(iteration=3, translation_error_mm=0.123, rotation_error_deg=0.0312,
                  translation_error_bound_mm=0.201, rotation_error_bound_deg=0.048, samples=160,
                  clamped=False)
    return types.SimpleNamespace(**{**values, **fields})


def test_feedback_line_shows_each_error_with_its_bound_and_the_frames():
    assert target.feedback_line(_feedback()) == (
        "iteration   3:     0.123 mm (<= 0.201)   0.0312 deg (<= 0.0480)  160 frames")
    assert target.feedback_line(_feedback(clamped=True)).endswith("160 frames  (correction clamped)")


def test_result_lines_give_bounds_confidence_and_frames_when_measured():
    result = types.SimpleNamespace(message="converged", iterations=2, translation_error_mm=0.05,
                                   rotation_error_deg=0.012, translation_error_bound_mm=0.11,
                                   rotation_error_bound_deg=0.0391, confidence=0.95, samples=80, frames=230)
    assert target.result_lines(contract.Status.CONVERGED, result) == [
        "CONVERGED: converged",
        "  2 corrective moves, final error 0.050 mm (<= 0.110), 0.0120 deg (<= 0.0391) at 95.00% confidence",
        "  230 tracker frames, 80 in the final measurement"]
    refused = types.SimpleNamespace(message="confidence must be in (0.5, 0.9999], got 1.5", iterations=0,
                                    translation_error_mm=math.nan, rotation_error_deg=math.nan,
                                    translation_error_bound_mm=math.nan, rotation_error_bound_deg=math.nan,
                                    confidence=0.0, samples=0, frames=0)
    assert target.result_lines(contract.Status.INVALID_GOAL, refused) == [
        "INVALID_GOAL: confidence must be in (0.5, 0.9999], got 1.5"]


def test_options_reach_the_goal():
    args = target.build_parser().parse_args(["1", "2", "3", "--confidence", "0.99", "--max-samples", "200"])
    assert (args.confidence, args.max_samples, args.settle_samples) == (0.99, 200, 0)
    defaults = target.build_parser().parse_args(["1", "2", "3"])
    assert (defaults.confidence, defaults.max_samples) == (0.0, 0)


BAD_GOALS = [
    (["--confidence", "1.5"], "confidence must be in (0.5, 0.9999], got 1.5"),
    (["--confidence", "0.5"], "confidence must be in (0.5, 0.9999], got 0.5"),
    (["--confidence", "nan"], "confidence must be in (0.5, 0.9999], got nan"),
    (["--settle-samples", "40", "--max-samples", "20"], "max_samples must be in settle_samples (40)"),
]


@pytest.mark.graph
def test_node_refuses_bad_values_and_the_cli_says_which(launch, capsys):
    node = launch("targeting_core", "targeting")  # no calibration needed: goals are checked first
    for options, says in BAD_GOALS:
        code = target.main(["100", "0", "1500", *options, "--server-timeout", "30", "--timeout", "60"])
        out = capsys.readouterr().out
        assert code == 1, (options, out, node.log()[-2000:])
        assert out.startswith("INVALID_GOAL: ") and says in out, (options, out)
        assert "iteration" not in out


class _FakeClient:
    """Stands for GraphClient: the tracker sees the tool at ``loc_T_tool``; goals are kept."""

    def __init__(self, loc_T_tool):
        self.loc_T_tool, self.goals = loc_T_tool, []

    def __enter__(self):
        return self

    def __exit__(self, *_):
        return False

    def now(self):
        return PoseStamped().header.stamp

    def latest(self, msg_type, topic, timeout=10.0, qos=None):
        assert topic == contract.TRACKER_TOOL_POSE
        return matrix_to_pose_stamped(self.loc_T_tool, contract.LOCALIZER, self.now())

    def send_goal(self, action, name, goal, timeout, **_):
        self.goals.append(pose_msg_to_matrix(goal.target.pose))
        result = types.SimpleNamespace(status=int(contract.Status.CONVERGED), message="converged", samples=0)
        return types.SimpleNamespace(result=result)


def test_help_says_angle_deg_is_absolute_unless_relative(capsys):
    with pytest.raises(SystemExit):
        target.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--relative" in text and "absolute" in text and "offset from the tool's current pose" in text


@pytest.mark.parametrize("argv, tool_T_target", [
    (["0", "0", "5", "--relative"], se3.make_pose(np.eye(3), [0.0, 0.0, 0.005])),
    (["0", "0", "0", "--relative", "--angle-deg", "5"],
     se3.make_pose(se3.axis_angle_rotation(np.array([0.0, 0.0, 1.0]), math.radians(5)), [0.0, 0.0, 0.0])),
])
def test_relative_target_is_an_offset_in_the_tool_frame(monkeypatch, capsys, argv, tool_T_target):
    """--angle-deg 5 with --relative turns the tool 5 deg from where it is (absolute, the same
    number set an orientation 148 deg away from the tool's)."""
    loc_T_tool = se3.make_pose(se3.axis_angle_rotation([1.0, 2.0, 0.5], 2.4), [0.1, -0.05, 1.6])
    fake = _FakeClient(loc_T_tool)
    monkeypatch.setattr(target, "GraphClient", lambda *_a, **_k: fake)
    assert target.main(argv) == 0
    np.testing.assert_allclose(fake.goals[0], loc_T_tool @ tool_T_target, atol=1e-9)
    moved = se3.inverse(loc_T_tool) @ fake.goals[0]
    assert math.degrees(se3.rotation_angle(moved[:3, :3])) == pytest.approx(5.0 if "--angle-deg" in argv else 0.0)
    assert "relative to the tool's measured pose" in capsys.readouterr().out
