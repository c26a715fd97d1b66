"""Unit tests of plans in ``image`` (targeting_core.plan): Slicer markups plans, the head sphere
fitted to their entries, and plans re-expressed in another frame (plan_in_frame)."""

import math

import numpy as np
import pytest

from targeting_core import markups as mk
from targeting_core import plan as pl
from targeting_core import se3

CENTER_MM = np.array([1.5, 21.0, 38.0])
RADIUS_MM = 90.0


def _on_head(elevation_deg, azimuth_deg, depth_mm=0.0):
    """A point ``depth_mm`` below the head's surface at this elevation and azimuth [mm]."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    return CENTER_MM + (RADIUS_MM - depth_mm) * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                                                          math.sin(e)])


def _lines(places):
    """Lines from (elevation, azimuth) entries towards targets 50 mm deep below them."""
    return tuple(mk.LineMarkup(f"T{i}", _on_head(e, a), _on_head(0.8 * e, a, 50.0)) for i, (e, a) in enumerate(places))


PLACES = ((30, 10), (45, 80), (60, 170), (35, 250), (50, 300), (65, 20))


def test_a_markups_plan_is_in_image_with_the_head_fitted_to_its_entries(tmp_path):
    path = mk.write_lines(tmp_path / "plan.mrk.json", _lines(PLACES))
    plan = pl.load_plan(path)
    assert plan.frame == "image" and plan.names == [f"T{i}" for i in range(6)] and plan.path == path
    np.testing.assert_allclose(plan.head.center_m * 1e3, CENTER_MM, atol=1e-9)
    assert plan.head.radius_m * 1e3 == pytest.approx(RADIUS_MM, abs=1e-9)
    first = plan.trajectories[0].line
    np.testing.assert_allclose(first.entry * 1e3, _on_head(30, 10), atol=1e-12)
    assert first.standoff_m == pytest.approx(pl.MARKUPS_STANDOFF_MM * 1e-3)


def test_head_and_standoff_can_be_given(tmp_path):
    path = mk.write_lines(tmp_path / "plan.mrk.json", _lines(PLACES[:2]))
    head = pl.Head(CENTER_MM * 1e-3, 0.091)
    plan = pl.load_plan(path, head=head, standoff_mm=4.0)
    assert plan.head.radius_m == pytest.approx(0.091) and plan.trajectories[1].line.standoff_m == pytest.approx(0.004)


def test_the_fit_is_within_its_tolerance_for_entries_near_the_sphere():
    """Entries up to 1 mm off the sphere (a seeded draw) still give a head within 1 mm of it."""
    rng = np.random.default_rng(7)
    entries_mm = np.array([_on_head(e, a) for e, a in PLACES * 2]) + rng.uniform(-1.0, 1.0, (12, 3)) / math.sqrt(3)
    head = pl.head_from_entries(entries_mm * 1e-3)
    assert np.linalg.norm(head.center_m * 1e3 - CENTER_MM) < 1.0 and abs(head.radius_m * 1e3 - RADIUS_MM) < 1.0


@pytest.mark.parametrize("entries, words", [
    ([_on_head(30, a) for a in (0, 90, 180)], "head: a sphere fitted to the entries needs at least 4, got 3; give the"),
    ([_on_head(30, a) for a in (0, 70, 150, 230, 300)],
     "head: the entries lie within 0.0 mm RMS of one plane (at least 5 mm needed to fit a sphere)"),
    ([*(_on_head(e, a) for e, a in PLACES[:5]), _on_head(40, 200, depth_mm=6.0)],
     "head: the entries are not on one sphere: one is"),
])
def test_a_head_that_cannot_be_fitted_is_refused(entries, words):
    with pytest.raises(pl.PlanError, match="^plan.mrk.json: " + words.replace("(", r"\(").replace(")", r"\)")):
        pl.head_from_entries(np.array(entries) * 1e-3, "plan.mrk.json")


def test_a_plan_on_a_cap_of_entries_too_far_off_refuses_naming_the_tolerance():
    entries = [*(_on_head(e, a) for e, a in PLACES[:5]), _on_head(40, 200, depth_mm=6.0)]
    with pytest.raises(pl.PlanError) as raised:
        pl.head_from_entries(np.array(entries) * 1e-3)
    assert f"tolerance {pl.HEAD_FIT_TOLERANCE_MM:g} mm" in str(raised.value)


def test_plan_checks_apply_to_markups_plans(tmp_path):
    """A target outside the given head is refused naming the trajectory, as for a YAML plan."""
    lines = (*_lines(PLACES[:1]), mk.LineMarkup("FAR", _on_head(40, 40), _on_head(40, 40, depth_mm=-30.0)))
    path = mk.write_lines(tmp_path / "plan.mrk.json", lines)
    with pytest.raises(pl.PlanError, match=r"plan.mrk.json: trajectory 'FAR': target_mm: target 30.0 mm outside"):
        pl.load_plan(path, head=pl.Head(CENTER_MM * 1e-3, RADIUS_MM * 1e-3))


def test_markups_errors_reach_the_caller_as_plan_errors(tmp_path):
    path = tmp_path / "plan.mrk.json"
    path.write_text("{}")
    with pytest.raises(pl.PlanError, match="plan.mrk.json: not a Slicer markups file"):
        pl.load_plan(path)


def test_a_yaml_plan_refuses_a_head_or_standoff_from_the_caller(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text("frame: image\n")
    with pytest.raises(pl.PlanError, match="head and standoff_mm are given only with a markups plan"):
        pl.load_plan(path, head=pl.Head(CENTER_MM * 1e-3, 0.09))
    with pytest.raises(pl.PlanError, match="head and standoff_mm are given only with a markups plan"):
        pl.load_plan(path, standoff_mm=3.0)


def test_a_yaml_plan_may_be_in_image():
    plan = pl.plan_from_dict({"frame": "image", "head": {"center_mm": CENTER_MM.tolist(), "radius_mm": RADIUS_MM},
                              "trajectories": [{"name": "T", "entry_mm": _on_head(30, 0).tolist(),
                                                "target_mm": CENTER_MM.tolist()}]})
    assert plan.frame == "image" and "image" in pl.PLAN_FRAMES


def _moved(a_T_b, point_b):
    return se3.transform_points(a_T_b, point_b[None])[0]


def _pose():
    return se3.make_pose(se3.axis_angle_rotation(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 2.1),
                         np.array([0.129, 0.019, -0.090]))


def test_plan_in_frame_moves_points_and_head_together(tmp_path):
    plan = pl.load_plan(mk.write_lines(tmp_path / "plan.mrk.json", _lines(PLACES)))
    patient_T_image = _pose()
    moved = pl.plan_in_frame(plan, "patient_drf", patient_T_image)
    assert moved.frame == "patient_drf" and moved.names == plan.names and moved.path == plan.path
    for before, after in zip(plan.trajectories, moved.trajectories, strict=True):
        np.testing.assert_allclose(after.line.entry, _moved(patient_T_image, before.line.entry),
                                   atol=1e-15)
        np.testing.assert_allclose(after.line.target, _moved(patient_T_image, before.line.target),
                                   atol=1e-15)
        assert after.line.standoff_m == before.line.standoff_m
        assert moved.head.distance_outside_m(after.line.entry) == pytest.approx(
            plan.head.distance_outside_m(before.line.entry), abs=1e-12)
    np.testing.assert_allclose(moved.head.center_m, _moved(patient_T_image, plan.head.center_m),
                               atol=1e-15)
    assert moved.head.radius_m == plan.head.radius_m
    back = pl.plan_in_frame(moved, "image", se3.inverse(patient_T_image))
    np.testing.assert_allclose(back.trajectories[3].line.target, plan.trajectories[3].line.target, atol=1e-15)


@pytest.mark.parametrize("frame, pose, words", [
    ("camera", np.eye(4), "frame: unknown frame 'camera'"),
    ("patient_drf", np.diag([1.0, 1.0, -1.0, 1.0]), "patient_drf_T_image: not a rigid transform"),
    ("patient_drf", np.full((4, 4), math.nan), "patient_drf_T_image: contains NaN"),
    ("patient_drf", np.eye(3), "patient_drf_T_image: expected shape"),
    ("patient_drf", np.stack([np.eye(4)] * 2), r"patient_drf_T_image: expected one pose \(4, 4\), got \(2, 4, 4\)"),
])
def test_plan_in_frame_refuses_a_bad_frame_or_pose(tmp_path, frame, pose, words):
    plan = pl.load_plan(mk.write_lines(tmp_path / "plan.mrk.json", _lines(PLACES)))
    with pytest.raises(pl.PlanError, match=words):
        pl.plan_in_frame(plan, frame, pose)
