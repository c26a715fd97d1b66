"""Unit tests of targeting_core.plan: the plan file, each bad-plan case, and the moves between
trajectories (retreat, approach, the path around the head)."""

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from targeting_core import line as ln
from targeting_core import plan as pl
from targeting_core import se3

GOOD = {
    "frame": "patient_drf",
    "standoff_mm": 10.0,
    "head": {"center_mm": [0.0, 0.0, 0.0], "radius_mm": 90.0},
    "trajectories": [
        {"name": "L-HIPP", "entry_mm": [0.0, 90.0, 0.0], "target_mm": [0.0, 30.0, -20.0]},
        {"name": "R-HIPP", "entry_mm": [0.0, -63.64, 63.64], "target_mm": [0.0, -20.0, 0.0], "standoff_mm": 12.0},
    ],
}


def _with(path, value):
    data = copy.deepcopy(GOOD)
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def test_good_plan():
    plan = pl.plan_from_dict(GOOD)
    assert plan.frame == "patient_drf" and plan.names == ["L-HIPP", "R-HIPP"] and len(plan) == 2
    first, second = plan.trajectories
    np.testing.assert_allclose(first.line.entry, [0.0, 0.09, 0.0])
    assert first.line.standoff_m == pytest.approx(0.010) and second.line.standoff_m == pytest.approx(0.012)
    assert plan.head.radius_m == pytest.approx(0.09)
    again = pl.plan_from_dict(pl.plan_to_dict(plan))
    np.testing.assert_allclose(again.trajectories[1].line.target, second.line.target)


@pytest.mark.parametrize("path, value, words", [
    (("frame",), KeyError, "missing field 'frame'"),
    (("frame",), "camera", "frame: unknown frame 'camera'"),
    (("head",), KeyError, "missing field 'head'"),
    (("head", "radius_mm"), KeyError, "head: missing field 'radius_mm'"),
    (("head", "radius_mm"), 0.0, "head: radius_mm must be finite and > 0"),
    (("head", "center_mm"), [0.0, math.nan, 0.0], "head: center_mm contains NaN"),
    (("head", "colour"), "red", "head: unknown field"),
    (("trajectories",), [], "trajectories must be a non-empty list"),
    (("trajectories",), KeyError, "missing field 'trajectories'"),
    (("standoff_mm",), -1.0, "standoff_mm must be finite and >= 0"),
    (("extra",), 1, "unknown field"),
    (("trajectories", 0, "entry_mm"), KeyError, "trajectory 'L-HIPP': missing field 'entry_mm'"),
    (("trajectories", 0, "target_mm"), KeyError, "trajectory 'L-HIPP': missing field 'target_mm'"),
    (("trajectories", 0, "name"), KeyError, "trajectory 1: missing field 'name'"),
    (("trajectories", 0, "name"), "", "trajectory 1: name must not be empty"),
    (("trajectories", 0, "name"), "   ", "trajectory 1: name must not be empty"),
    (("trajectories", 0, "name"), 7, "trajectory 1: name must be a string, got 7"),
    (("trajectories", 1, "name"), "L-HIPP", "trajectory 2: name: duplicate trajectory name 'L-HIPP'"),
    (("trajectories", 1, "name"), "L-HIPP ", "trajectory 2: name: duplicate trajectory name 'L-HIPP'"),
    (("trajectories", 1, "name"), "\tL-HIPP", "trajectory 2: name: duplicate trajectory name 'L-HIPP'"),
    (("trajectories", 1, "name"), "R-\nHIPP", "trajectory 2: name must be printable characters on one line"),
    (("trajectories", 1, "name"), "R-HIPP\x00", "trajectory 2: name must be printable"),
    (("trajectories", 1, "name"), "R" * 41, "trajectory 2: name must be at most 40 characters, got 41"),
    (("trajectories", 0, "entry_mm"), [0.0, math.nan, 0.0], "trajectory 'L-HIPP': entry_mm contains NaN"),
    (("trajectories", 0, "target_mm"), [0.0, "x", 0.0], "trajectory 'L-HIPP': target_mm must be 3 numbers"),
    (("trajectories", 0, "entry_mm"), [0.0, 90.0], "trajectory 'L-HIPP': entry_mm must be 3 numbers"),
    (("trajectories", 0, "target_mm"), [0.0, 90.0, 0.0], "trajectory 'L-HIPP': target_mm: entry = target"),
    (("trajectories", 0, "entry_mm"), [0.0, 50.0, 0.0], "trajectory 'L-HIPP': entry_mm: entry 40.0 mm inside"),
    (("trajectories", 0, "target_mm"), [0.0, 130.0, 0.0], "trajectory 'L-HIPP': target_mm: target 40.0 mm outside"),
    (("trajectories", 1, "standoff_mm"), -2.0, "trajectory 'R-HIPP': standoff_mm must be finite and >= 0"),
    (("trajectories", 1, "standoff_mm"), "far", "trajectory 'R-HIPP': standoff_mm must be a number"),
    (("trajectories", 1, "depth"), 3, "trajectory 'R-HIPP': unknown field"),
    (("trajectories", 1), "R-HIPP", "trajectory 2 must be a mapping"),
])
def test_bad_plans_are_refused_naming_trajectory_and_field(path, value, words):
    with pytest.raises(pl.PlanError, match=words.replace("(", r"\(")):
        pl.plan_from_dict(_with(path, value), "plan.yaml")


def test_names_are_stripped():
    plan = pl.plan_from_dict(_with(("trajectories", 1, "name"), "  R-HIPP \t"))
    assert plan.names == ["L-HIPP", "R-HIPP"]


def test_a_bad_name_never_reaches_the_message():
    """The message names the trajectory by its index, on one line."""
    with pytest.raises(pl.PlanError) as raised:
        pl.plan_from_dict(_with(("trajectories", 1, "name"), "R-HIPP\n| CONVERGED |"), "plan.yaml")
    assert "\n" not in str(raised.value) and str(raised.value).startswith("plan.yaml: trajectory 2: name ")


@pytest.mark.parametrize("path", [("trajectories", 0, "entry_mm"), ("head", "center_mm"), ("frame",),
                                  ("trajectories", 1, "name"), ("standoff_mm",)])
def test_a_huge_value_is_quoted_short(path):
    """A value of a million numbers (or a million-character string) is quoted in at most ~200 characters."""
    value = "x" * 1_000_000 if path[-1] in ("frame", "name") else [[0.5] * 1000] * 1000
    with pytest.raises(pl.PlanError) as raised:
        pl.plan_from_dict(_with(path, value), "plan.yaml")
    assert len(str(raised.value)) < 400 and "\n" not in str(raised.value)


def test_plan_file_errors_are_plan_errors(tmp_path):
    """Reading is targeting_core.share_files' (tested there); here: its errors are PlanErrors."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("frame: [\n")
    with pytest.raises(pl.PlanError, match=f"plan {bad} is not valid YAML: "):
        pl.load_plan(bad)
    with pytest.raises(pl.PlanError, match="must be a mapping"):
        pl.plan_from_dict([1, 2])


# ----------------------------------------------------------------------------------- the moves

HEAD = pl.Head(np.zeros(3), 0.09)
CLEARANCE = 0.03


def test_retreat_backs_out_along_the_axis():
    line = ln.Line([0.0, 0.0, 0.09], [0.0, 0.0, 0.03], 0.01)
    on_line = ln.tip_pose_on_line(line, 0.4)
    point = pl.retreat_point(on_line, HEAD, CLEARANCE)
    np.testing.assert_allclose(point, [0.0, 0.0, 0.12], atol=1e-12)
    inside = se3.translation_pose([0.0, 0.0, -0.05]) @ on_line  # tip 50 mm deep in the head
    np.testing.assert_allclose(pl.retreat_point(inside, HEAD, CLEARANCE), [0.0, 0.0, 0.12], atol=1e-12)
    far = se3.translation_pose([0.0, 0.0, 0.2]) @ on_line
    np.testing.assert_allclose(pl.retreat_point(far, HEAD, CLEARANCE), far[:3, 3])


def test_approach_point_is_on_the_line_outside():
    line = ln.Line([0.0, 0.09, 0.0], [0.0, 0.03, -0.02], 0.01)
    point = pl.approach_point(line, HEAD, CLEARANCE)
    assert np.linalg.norm(point) == pytest.approx(0.12)
    offset = point - line.entry
    assert np.linalg.norm(np.cross(offset, line.direction)) < 1e-12 and offset @ line.direction < 0
    standoff_far = ln.Line([0.0, 0.09, 0.0], [0.0, 0.03, 0.0], 0.05)
    np.testing.assert_allclose(pl.approach_point(standoff_far, HEAD, CLEARANCE), standoff_far.tip_position)
    with pytest.raises(pl.PlanError, match="clearance"):
        pl.approach_point(line, HEAD, 0.0)


def test_segment_clearance():
    assert pl.segment_clearance_m([0.2, 0.0, 0.0], [-0.2, 0.0, 0.0], HEAD) == pytest.approx(-0.09)
    assert pl.segment_clearance_m([0.2, 0.1, 0.0], [-0.2, 0.1, 0.0], HEAD) == pytest.approx(0.01)
    assert pl.segment_clearance_m([0.2, 0.0, 0.0], [0.3, 0.0, 0.0], HEAD) == pytest.approx(0.11)


def test_path_between_neighbours_is_direct():
    half = math.radians(22.5)  # 45 deg apart at 120 mm: the chord keeps 21 mm from the head
    a = 0.12 * np.array([0.0, math.sin(half), math.cos(half)])
    b = 0.12 * np.array([0.0, -math.sin(half), math.cos(half)])
    path = pl.path_around_head(a, b, HEAD, CLEARANCE)
    assert len(path) == 1 and np.allclose(path[0], b)
    wide = pl.path_around_head(0.12 * np.array([0.0, 1.0, 0.0]), 0.12 * np.array([0.0, -1.0, 0.0]), HEAD, CLEARANCE)
    assert 2 <= len(wide) <= 6


unit = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.1)


@given(unit, unit, st.floats(0.0, 0.05), st.floats(0.0, 0.05))
@settings(max_examples=300, deadline=None)
def test_path_around_head_never_passes_through_it(u, v, extra_a, extra_b):
    """From any point to any other on or outside the safety sphere (opposite sides included),
    every straight segment keeps half the clearance, and the path ends at the goal."""
    a = u / np.linalg.norm(u) * (0.12 + extra_a)
    b = v / np.linalg.norm(v) * (0.12 + extra_b)
    path = pl.path_around_head(a, b, HEAD, CLEARANCE)
    np.testing.assert_allclose(path[-1], b)
    assert len(path) <= 8
    for p, q in zip([a, *path[:-1]], path, strict=True):
        assert pl.segment_clearance_m(p, q, HEAD) >= 0.5 * CLEARANCE - 1e-9


def test_path_refuses_a_start_inside():
    with pytest.raises(pl.PlanError, match="retreat first"):
        pl.path_around_head(np.array([0.0, 0.0, 0.08]), np.array([0.0, 0.0, 0.2]), HEAD, CLEARANCE)


def test_transition_from_one_line_to_the_opposite_side():
    """From the tip on a left line to the approach pose of a right one: back out along the
    axis first (orientation kept), then around the head, turning on the way; no segment of
    the tip's path (from the start) passes through the head."""
    left = ln.Line([0.0, 0.09, 0.0], [0.0, 0.02, -0.01], 0.01)
    right = ln.Line([0.0, -0.0636, 0.0636], [0.0, -0.02, 0.0], 0.01)
    here = ln.tip_pose_on_line(left, 0.2)
    approach = ln.tip_pose_on_line(right, -0.5)
    approach[:3, 3] = pl.approach_point(right, HEAD, CLEARANCE)
    poses = pl.transition_poses(here, approach, HEAD, CLEARANCE)
    np.testing.assert_allclose(poses[0][:3, :3], here[:3, :3])
    np.testing.assert_allclose(poses[0][:3, 3], pl.retreat_point(here, HEAD, CLEARANCE))
    np.testing.assert_allclose(poses[-1], approach)
    assert len(poses) >= 3
    angles = [se3.rotation_angle(p[:3, :3].T @ approach[:3, :3]) for p in poses]
    assert all(b <= a + 1e-9 for a, b in zip(angles, angles[1:], strict=False))
    # The first segment keeps the standoff (10 mm along a line off the centre), then the path goes out.
    for a, b in zip([here, *poses[:-1]], poses, strict=True):
        assert pl.segment_clearance_m(a[:3, 3], b[:3, 3], HEAD) >= 0.009
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        assert pl.segment_clearance_m(a[:3, 3], b[:3, 3], HEAD) >= 0.5 * CLEARANCE - 1e-9
    clear = se3.translation_pose([0.0, 0.0, 0.3]) @ here
    assert not np.allclose(pl.transition_poses(clear, approach, HEAD, CLEARANCE)[0][:3, 3], here[:3, 3])
