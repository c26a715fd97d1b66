"""Unit tests of targeting_core.goal_kinds: PoseGoal and LineGoal set up from real
IterativeTargeting / AlignTrajectory goals (defaults, INVALID_GOAL naming the field), and the
feedback, result and recorded fields they build (message classes only, no ROS graph)."""

import dataclasses
import math
import re

import numpy as np
import pytest
from geometry_msgs.msg import Point, PointStamped

from targeting_core import contract, line, se3
from targeting_core.alignment import LineTarget, alignment_from_goal
from targeting_core.contract import BASE_DRF, LOCALIZER, PATIENT_DRF, Law, Status
from targeting_core.goal_kinds import GoalDefaults, LineGoal, PoseGoal, goal_kind, line_fields
from targeting_core.loop import Iteration, Outcome, TargetingAborted
from targeting_core.measurement import error_bounds
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting
from targeting_interfaces.msg import TargetingIteration, TargetingResult

TOOL_T_TIP = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, 0.0], 0.8), [0.01, -0.08, -0.12])
TARGET = se3.make_pose(se3.axis_angle_rotation([0.2, -0.4, 1.0], 0.6), [0.12, -0.03, 1.95])
ENTRY_M, TARGET_M = (0.02, 0.01, 0.0), (0.025, 0.015, 0.06)
LINE_FIELDS = ("entry_error_mm", "target_error_mm", "angle_error_deg", "depth_error_mm")
BOUND_FIELDS = ("entry_error_bound_mm", "target_error_bound_mm", "angle_error_bound_deg", "depth_error_bound_mm")


def defaults(**changes) -> GoalDefaults:
    """Node defaults unlike the contract's, so a resolved 0 field shows where it came from."""
    fields = dict(settle_samples=12, max_samples=200, confidence=0.9, max_correction_mm=40.0,
                  max_correction_deg=15.0, divergence_window=4, point_estimate=False, law=Law.PAPER,
                  tool_T_tip=lambda: TOOL_T_TIP)
    fields.update(changes)
    return GoalDefaults(**fields)


def pose_goal(frame: str = LOCALIZER, target: np.ndarray = TARGET, **fields) -> IterativeTargeting.Goal:
    return IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, frame), **fields)


def stamped_point(xyz, frame: str) -> PointStamped:
    point = PointStamped(point=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])))
    point.header.frame_id = frame
    return point


def line_goal(frame: str = PATIENT_DRF, entry=ENTRY_M, target=TARGET_M, **fields) -> AlignTrajectory.Goal:
    fields.setdefault("standoff_mm", 10.0)
    return AlignTrajectory.Goal(entry=stamped_point(entry, frame), target_point=stamped_point(target, frame),
                                **fields)


def set_up(kind, goal_defaults: GoalDefaults | None = None):
    kind.set_up(goal_defaults or defaults())
    return kind


def an_iteration(frame_T_tip: np.ndarray, frame_T_target: np.ndarray, index: int = 3) -> Iteration:
    """A measurement of ``frame_T_tip`` steering to ``frame_T_target``, with made-up figures."""
    tool_T_target = se3.inverse(frame_T_tip) @ frame_T_target
    covariance = np.diag([1e-9, 2e-9, 3e-9, 1e-7, 2e-7, 3e-7])
    bounds = error_bounds(tool_T_target, covariance, 0.02, 0.03)
    return Iteration(index, frame_T_tip, tool_T_target, se3.make_pose(np.eye(3), [0.5, 0.0, 0.4]),
                     bounds.translation_mm, bounds.rotation_deg, bounds, 57, covariance, clamped=True)


OUTCOME = Outcome(Status.MAX_ITERATIONS, "not within tolerance", iterations=4, translation_error_mm=1.25,
                  rotation_error_deg=0.125, translation_error_history_mm=[5.0, 2.5, 1.25],
                  rotation_error_history_deg=[1.0, 0.5, 0.125], translation_error_bound_mm=1.5,
                  rotation_error_bound_deg=0.25, confidence=0.97, samples=80, frames=400,
                  calibration_correction_deg=0.75)


# ------------------------------------------------------------------ PoseGoal set-up


def test_a_pose_goals_zero_fields_resolve_to_the_defaults():
    kind = set_up(PoseGoal(pose_goal()))
    config = kind.config
    assert (config.tolerance_mm, config.tolerance_deg) == (contract.TOLERANCE_MM, contract.TOLERANCE_DEG)
    assert (config.max_iterations, config.gain) == (contract.MAX_ITERATIONS, contract.GAIN)
    assert config.confidence == 0.9  # GoalDefaults.confidence, not contract.CONFIDENCE
    assert (config.min_samples, config.max_samples) == (12, 200)
    assert (config.max_correction_mm, config.max_correction_deg, config.divergence_window) == (40.0, 15.0, 4)
    assert config.point_estimate is False
    assert kind.law == Law.PAPER
    assert kind.frame == LOCALIZER
    np.testing.assert_allclose(kind.frame_T_target, TARGET, atol=1e-12)
    assert kind.tolerances() == (contract.TOLERANCE_MM, contract.TOLERANCE_DEG)


def test_a_pose_goals_own_fields_override_the_defaults():
    goal = pose_goal(BASE_DRF, translation_tolerance_mm=0.5, rotation_tolerance_deg=0.1, max_iterations=7,
                     gain=0.5, confidence=0.99, settle_samples=20, max_samples=40,
                     law=IterativeTargeting.Goal.LAW_ADAPTIVE)
    kind = set_up(PoseGoal(goal), defaults(point_estimate=True))
    config = kind.config
    assert (config.tolerance_mm, config.tolerance_deg, config.max_iterations, config.gain) == (0.5, 0.1, 7, 0.5)
    assert (config.confidence, config.min_samples, config.max_samples) == (0.99, 20, 40)
    assert config.point_estimate is True
    assert kind.law == Law.ADAPTIVE and kind.frame == BASE_DRF
    assert kind.tolerances() == (0.5, 0.1)


def test_max_samples_never_falls_below_the_goals_settle_samples():
    config = set_up(PoseGoal(pose_goal(settle_samples=500))).config
    assert (config.min_samples, config.max_samples) == (500, 500)


@pytest.mark.parametrize("node_law", [Law.PAPER, Law.ADAPTIVE])
def test_law_default_resolves_to_the_nodes_law(node_law):
    for kind in (PoseGoal(pose_goal(law=IterativeTargeting.Goal.LAW_DEFAULT)), LineGoal(line_goal(law=0))):
        assert set_up(kind, defaults(law=node_law)).law == node_law
    explicit = PoseGoal(pose_goal(law=IterativeTargeting.Goal.LAW_PAPER))
    assert set_up(explicit, defaults(law=Law.ADAPTIVE)).law == Law.PAPER


def _nan_target():
    goal = pose_goal()
    goal.target.pose.position.y = math.nan
    return goal


@pytest.mark.parametrize("kind, make, words", [
    (PoseGoal, lambda: pose_goal("tool"), "target frame_id 'tool' is not one of localizer, base_drf, patient_drf"),
    (PoseGoal, lambda: pose_goal(law=7), "law 7 is none of LAW_DEFAULT=0"),
    (PoseGoal, lambda: pose_goal(confidence=contract.CONFIDENCE_RANGE[0]), "confidence must be in"),
    (PoseGoal, lambda: pose_goal(confidence=1.0), "confidence must be in"),
    (PoseGoal, lambda: pose_goal(confidence=math.nan), "confidence must be in"),
    (PoseGoal, _nan_target, "target: position is not finite"),
    (PoseGoal, lambda: pose_goal(gain=1.5), "gain must be in"),
    (LineGoal, lambda: line_goal("tool"), "entry frame_id 'tool' is not one of"),
    (LineGoal, lambda: line_goal(entry=(math.nan, 0.0, 0.0)), "line: entry contains NaN"),
    (LineGoal, lambda: line_goal(law=9), "law 9 is none of"),
    (LineGoal, lambda: line_goal(confidence=0.3), "confidence must be in"),
    (LineGoal, lambda: line_goal(standoff_mm=-2.0), "standoff"),
])
def test_a_bad_goal_is_invalid_naming_the_field(kind, make, words):
    with pytest.raises(TargetingAborted) as caught:
        kind(make()).set_up(defaults())
    assert caught.value.status == Status.INVALID_GOAL
    assert words in caught.value.message


def test_a_confidence_at_the_top_of_the_range_is_valid():
    high = contract.CONFIDENCE_RANGE[1]
    assert set_up(PoseGoal(pose_goal(confidence=high))).config.confidence == high


def broken_tool_tip():
    """A ``tool_T_tip`` parameter that does not parse, as the node reports it."""
    raise TargetingAborted(Status.INVALID_GOAL, "tool_T_tip / tool_drf_normal: not a unit quaternion")


def test_a_pose_goal_needs_no_tool_tip():
    kind = set_up(PoseGoal(pose_goal()), defaults(tool_T_tip=broken_tool_tip))
    assert kind.tool_T_tip is None
    measured = se3.make_pose(np.eye(3), [0.1, 0.2, 0.3])
    assert np.array_equal(kind.frame_T_tool(measured), measured)
    assert kind.loop_target(None) is kind.frame_T_target


# ------------------------------------------------------------------ LineGoal set-up


def test_a_line_goal_runs_on_the_tip_against_the_alignments_pose_tolerances():
    goal = line_goal(distance_tolerance_mm=1.0, angle_tolerance_deg=0.1, depth_tolerance_mm=1.5,
                     max_iterations=9, name="left frontal")
    kind = set_up(LineGoal(goal))
    alignment = alignment_from_goal(PATIENT_DRF, ENTRY_M, PATIENT_DRF, TARGET_M, 10.0, 1.0, 0.1, 1.5)
    assert kind.frame == PATIENT_DRF
    assert (kind.alignment.distance_tolerance_mm, kind.alignment.angle_tolerance_deg,
            kind.alignment.depth_tolerance_mm) == (1.0, 0.1, 1.5)
    np.testing.assert_array_equal(kind.alignment.line.entry, alignment.line.entry)
    np.testing.assert_array_equal(kind.alignment.line.target, alignment.line.target)
    assert kind.alignment.line.standoff_m == pytest.approx(0.01)
    assert (kind.config.tolerance_mm, kind.config.tolerance_deg) == alignment.pose_tolerances()
    assert kind.tolerances() == alignment.pose_tolerances()
    assert kind.config.tolerance_mm < 1.0  # the lever to the target point costs some of the distance
    assert (kind.config.max_iterations, kind.config.confidence, kind.config.min_samples) == (9, 0.9, 12)
    assert np.array_equal(kind.tool_T_tip, TOOL_T_TIP)
    np.testing.assert_allclose(kind.frame_T_target, line.tip_pose_on_line(alignment.line, 0.0))
    tip = se3.make_pose(np.eye(3), [0.0, 0.0, 0.05])
    np.testing.assert_allclose(kind.frame_T_tool(tip), tip @ se3.inverse(TOOL_T_TIP), atol=1e-12)
    scene = kind.scene()
    assert sorted(scene) == ["entry", "name", "target_point"] and scene["name"] == "left frontal"
    np.testing.assert_array_equal(scene["entry"], ENTRY_M)
    np.testing.assert_array_equal(scene["target_point"], TARGET_M)


def test_a_line_goals_zero_tolerances_are_the_contracts():
    kind = set_up(LineGoal(line_goal()))
    alignment = kind.alignment
    assert (alignment.distance_tolerance_mm, alignment.angle_tolerance_deg, alignment.depth_tolerance_mm) == (
        contract.TOLERANCE_MM, contract.TOLERANCE_DEG, contract.DEPTH_TOLERANCE_MM)
    assert kind.tolerances() == alignment.pose_tolerances()
    assert kind.law == Law.PAPER


def test_a_line_goal_is_refused_for_a_bad_tool_tip_parameter():
    with pytest.raises(TargetingAborted, match="tool_T_tip") as caught:
        LineGoal(line_goal()).set_up(defaults(tool_T_tip=broken_tool_tip))
    assert caught.value.status == Status.INVALID_GOAL


def test_a_fixed_roll_line_goal_steers_without_a_scorer():
    def scorer(_frame_T_tip, _candidates):
        raise AssertionError("not called here")

    chosen = set_up(LineGoal(line_goal())).loop_target(scorer)
    fixed = set_up(LineGoal(line_goal(fixed_roll=True))).loop_target(scorer)
    assert isinstance(chosen, LineTarget) and chosen.scorer is scorer
    assert isinstance(fixed, LineTarget) and fixed.scorer is None


# ------------------------------------------------------------------ what the kinds report


def test_a_pose_goals_feedback_and_result_carry_the_iteration_and_the_outcome():
    goal = pose_goal()
    kind = set_up(PoseGoal(goal))
    it = an_iteration(se3.make_pose(np.eye(3), [0.1, 0.0, 1.9]), TARGET)
    measured = matrix_to_pose_stamped(it.loc_T_tool, LOCALIZER)
    commanded = matrix_to_pose_stamped(it.base_T_tcp, contract.LWR_BASE)
    feedback = kind.feedback(it, measured, commanded)
    assert isinstance(feedback, IterativeTargeting.Feedback)
    assert (feedback.iteration, feedback.samples, feedback.clamped) == (3, 57, True)
    assert (feedback.translation_error_mm, feedback.rotation_error_deg) == (it.translation_error_mm,
                                                                            it.rotation_error_deg)
    assert feedback.translation_error_bound_mm == it.bounds.translation_upper_mm
    assert feedback.rotation_error_bound_deg == it.bounds.rotation_upper_deg
    assert feedback.measured_tool_pose == measured and feedback.commanded_tcp_pose == commanded

    result = kind.result(OUTCOME)
    assert isinstance(result, IterativeTargeting.Result)
    assert (result.status, result.message, result.iterations) == (Status.MAX_ITERATIONS, OUTCOME.message, 4)
    assert (result.translation_error_mm, result.rotation_error_deg) == (1.25, 0.125)
    assert list(result.translation_error_history_mm) == [5.0, 2.5, 1.25]
    assert list(result.rotation_error_history_deg) == [1.0, 0.5, 0.125]
    assert (result.translation_error_bound_mm, result.rotation_error_bound_deg) == (1.5, 0.25)
    assert (result.confidence, result.samples, result.frames, result.calibration_correction_deg) == (
        0.97, 80, 400, 0.75)
    assert kind.iteration_target(it, None) is goal.target
    assert kind.record_fields(None) == {"target": goal.target}
    assert PoseGoal.failure("robot gone").status == Status.ROBOT_FAILED


def test_a_line_goal_reports_nan_line_fields_before_any_iteration():
    kind = set_up(LineGoal(line_goal(name="plan 1")))
    result = kind.result(OUTCOME)
    assert isinstance(result, AlignTrajectory.Result)
    assert all(math.isnan(getattr(result, name)) for name in (*LINE_FIELDS, *BOUND_FIELDS, "roll_deg"))
    assert (result.status, result.iterations, result.samples, result.confidence) == (
        Status.MAX_ITERATIONS, 4, 80, 0.97)
    assert result.calibration_correction_deg == 0.75
    fields = kind.record_fields(None)
    assert fields["target"].header.frame_id == PATIENT_DRF
    assert (fields["trajectory"], fields["entry"], fields["target_point"]) == (
        "plan 1", kind.goal.entry, kind.goal.target_point)
    assert all(math.isnan(fields[name]) for name in (*LINE_FIELDS, *BOUND_FIELDS, "roll_deg"))
    TargetingResult(**fields)  # every field is one of the recorded message's


def _measured_line_goal():
    """A line goal whose loop measured the tip off its target at a roll of about 30 deg."""
    kind = set_up(LineGoal(line_goal(name="plan 2")))
    target = kind.loop_target(None)
    plan = kind.alignment.line
    on_line = line.tip_pose_on_line(plan, math.radians(30.0))
    frame_T_tip = on_line @ se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], 0.002), [3e-4, -2e-4, 1e-4])
    target(frame_T_tip, True)  # the roll the measured tip has
    it = an_iteration(frame_T_tip, on_line)
    kind.last = it
    return kind, it


def test_a_line_goals_feedback_carries_the_iterations_line_errors_and_roll():
    kind, it = _measured_line_goal()
    feedback = kind.feedback(it, None, None)
    assert isinstance(feedback, AlignTrajectory.Feedback)
    errors = line.line_errors(it.loc_T_tool, kind.alignment.line)
    assert feedback.iteration == it.index
    assert feedback.roll_deg == pytest.approx(30.0)
    assert [getattr(feedback, name) for name in LINE_FIELDS] == pytest.approx(
        [errors.entry_mm, errors.target_mm, errors.angle_deg, errors.depth_mm])
    assert errors.entry_mm > 0.1  # the fields are the iteration's, not zeros


def test_a_line_goals_result_and_record_carry_the_last_iterations_line_bounds():
    kind, it = _measured_line_goal()
    bounds = kind.alignment.line_bounds(it.loc_T_tool, it.covariance, it.bounds)
    expected = {"entry_error_mm": bounds.errors.entry_mm, "target_error_mm": bounds.errors.target_mm,
                "angle_error_deg": bounds.errors.angle_deg, "depth_error_mm": bounds.errors.depth_mm,
                "entry_error_bound_mm": bounds.entry_upper_mm, "target_error_bound_mm": bounds.target_upper_mm,
                "angle_error_bound_deg": bounds.angle_upper_deg, "depth_error_bound_mm": bounds.depth_upper_mm}
    result = kind.result(OUTCOME)
    assert {name: getattr(result, name) for name in expected} == pytest.approx(expected)
    assert result.roll_deg == pytest.approx(30.0)
    fields = kind.record_fields(None)
    assert {name: fields[name] for name in expected} == pytest.approx(expected)
    target = pose_stamped_to_matrix(fields["target"], PATIENT_DRF)
    np.testing.assert_allclose(target, it.loc_T_tool @ it.tool_T_target, atol=1e-9)
    assert fields["trajectory"] == "plan 2" and fields["roll_deg"] == pytest.approx(30.0)


def test_goal_kind_picks_the_class_by_the_goals_type():
    pose, align = pose_goal(), line_goal()
    assert type(goal_kind(pose)) is PoseGoal and goal_kind(pose).goal is pose
    assert type(goal_kind(align)) is LineGoal and goal_kind(align).goal is align
    assert (PoseGoal.action, LineGoal.action) == ("iterative_targeting", "align_trajectory")


# ------------------------------------------------------------------ line_fields


def test_line_fields_without_values_are_nan_and_name_message_fields():
    plain, bounded = line_fields(None), line_fields(None, bounds=True)
    assert tuple(plain) == LINE_FIELDS and tuple(bounded) == LINE_FIELDS + BOUND_FIELDS
    assert all(math.isnan(v) for v in bounded.values())
    TargetingIteration(**plain)
    AlignTrajectory.Feedback(**plain)
    AlignTrajectory.Result(**bounded)


def test_line_fields_of_errors_and_of_bounds():
    errors = line.LineErrors(0.25, 0.5, 0.125, -0.75)
    assert line_fields(errors) == dict(zip(LINE_FIELDS, (0.25, 0.5, 0.125, -0.75), strict=True))
    no_bounds = line_fields(errors, bounds=True)
    assert [no_bounds[name] for name in LINE_FIELDS] == [0.25, 0.5, 0.125, -0.75]
    assert all(math.isnan(no_bounds[name]) for name in BOUND_FIELDS)
    kind, it = _measured_line_goal()
    bounds = dataclasses.replace(kind.line_bounds(), entry_upper_mm=1.5, target_upper_mm=2.5,
                                 angle_upper_deg=0.375, depth_upper_mm=3.5)
    values = line_fields(bounds, bounds=True)
    assert [values[name] for name in BOUND_FIELDS] == [1.5, 2.5, 0.375, 3.5]
    assert values["entry_error_mm"] == bounds.errors.entry_mm
    assert line_fields(bounds)["depth_error_mm"] == bounds.errors.depth_mm


def _direction() -> np.ndarray:
    direction = np.asarray(TARGET_M, dtype=float) - np.asarray(ENTRY_M, dtype=float)
    return direction / np.linalg.norm(direction)


@pytest.mark.parametrize("center_shift_mm, radius_mm, words", [
    (40.0, 90.0, "entry 50.0 mm inside the keep-out sphere"),  # the entry deep inside the head
    (-95.0, 90.0, "tip's place before the entry (standoff 10 mm) is inside the keep-out sphere"),
    (90.0, -5.0, "keep_out_radius_mm must be > 0"),
    (90.0, float("nan"), "keep_out_radius_mm must be > 0"),
])
def test_a_keep_out_sphere_the_plan_cannot_respect_is_an_invalid_goal(center_shift_mm, radius_mm, words):
    center = np.asarray(ENTRY_M, dtype=float) + center_shift_mm * 1e-3 * _direction()
    goal = line_goal(keep_out_center=Point(x=float(center[0]), y=float(center[1]), z=float(center[2])),
                     keep_out_radius_mm=radius_mm)
    with pytest.raises(TargetingAborted, match=re.escape(words)) as caught:
        set_up(LineGoal(goal))
    assert caught.value.status == Status.INVALID_GOAL


def test_an_entry_on_the_keep_out_spheres_surface_is_taken():
    center = np.asarray(ENTRY_M, dtype=float) + 0.09 * _direction()
    kind = set_up(LineGoal(line_goal(keep_out_center=Point(x=float(center[0]), y=float(center[1]),
                                                          z=float(center[2])), keep_out_radius_mm=90.0)))
    assert kind.keep_out.radius_m == pytest.approx(0.09)
    assert set_up(LineGoal(line_goal())).keep_out is None
