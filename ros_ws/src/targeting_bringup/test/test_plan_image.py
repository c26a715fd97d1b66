"""A plan in image run through a registration: the plan re-expressed, and the surgeon's error
per trajectory (targeting_bringup.plan_image, plan_records.surgeon_table)."""

import numpy as np
import pytest

from registration import tre
from targeting_bringup import plan_image, plan_records
from targeting_core import contract, se3
from targeting_core import plan as pl
from targeting_core.line import Line, tip_pose_on_line

FIDUCIALS_MM = np.array([[-60.0, -20.0, 70.0], [65.0, -25.0, 75.0], [-50.0, 55.0, 100.0], [60.0, 45.0, 95.0],
                         [0.0, -65.0, 70.0], [5.0, 50.0, 120.0]])
PATIENT_T_IMAGE = se3.make_pose(se3.axis_angle_rotation(np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]),
                                                        np.radians(70.0)), np.array([0.12, 0.02, -0.09]))


def _image_plan() -> pl.Plan:
    head = pl.Head(np.array([0.0015, 0.021, 0.038]), 0.09)
    line = Line(head.center_m + np.array([0.0, 0.0, 0.09]), head.center_m + np.array([0.01, 0.0, 0.02]), 0.01)
    return pl.Plan(contract.IMAGE, head, (pl.Trajectory("L-HIPP", line),))


def _registration(patient_T_image=PATIENT_T_IMAGE) -> plan_image.Registration:
    return plan_image.Registration(patient_T_image, FIDUCIALS_MM, 0.3, 0.25)


def test_a_plan_in_image_moves_to_patient_drf_with_its_head():
    plan = _image_plan()
    moved = plan_image.patient_plan(plan, _registration())
    assert moved.frame == contract.PATIENT_DRF
    expected = PATIENT_T_IMAGE[:3, :3] @ plan.trajectories[0].line.target + PATIENT_T_IMAGE[:3, 3]
    np.testing.assert_allclose(moved.trajectories[0].line.target, expected, atol=1e-12)
    np.testing.assert_allclose(moved.head.center_m, PATIENT_T_IMAGE[:3, :3] @ plan.head.center_m
                               + PATIENT_T_IMAGE[:3, 3], atol=1e-12)


def test_only_a_plan_in_image_goes_through_the_registration():
    plan = pl.Plan(contract.PATIENT_DRF, _image_plan().head, _image_plan().trajectories)
    with pytest.raises(pl.PlanError, match="not image"):
        plan_image.patient_plan(plan, _registration())


def test_predicted_figures_are_the_tre_models_at_the_target():
    trajectory = _image_plan().trajectories[0]
    fields = plan_image.surgeon_errors(_registration(), trajectory, 0.4, 0.95)
    target_mm = trajectory.line.target * 1e3
    predicted = float(np.squeeze(tre.predicted_tre_mm(FIDUCIALS_MM, 0.3, target_mm)))
    assert fields["predicted_tre_mm"] == pytest.approx(predicted)
    axis = trajectory.line.target - trajectory.line.entry
    lateral = float(np.squeeze(tre.lateral_tre_bound_mm(FIDUCIALS_MM, 0.3, target_mm, axis)))
    # The total bounds the sum of two independent errors: more than either alone, less than both added.
    assert max(0.4, lateral) < fields["total_target_error_bound_mm"] < 0.4 + lateral


def test_a_failed_goal_has_no_total_bound():
    fields = plan_image.surgeon_errors(_registration(), _image_plan().trajectories[0], 0.0, 0.95)
    assert fields["total_target_error_bound_mm"] is None and fields["predicted_tre_mm"] > 0.0


def test_true_figures_from_a_registration_with_a_known_error():
    trajectory = _image_plan().trajectories[0]
    shift_mm = np.array([0.3, -0.4, 0.0])  # the registration puts every image point this far off, in patient_drf
    estimated = se3.translation_pose(shift_mm * 1e-3) @ PATIENT_T_IMAGE
    registration = _registration(estimated)
    # The guide exactly on the registered line: the whole true total error is the shift across the axis.
    registered_line = plan_image.patient_plan(_image_plan(), registration).trajectories[0].line
    patient_T_tip = tip_pose_on_line(registered_line, 0.3)
    fields = plan_image.true_surgeon_errors(registration, PATIENT_T_IMAGE, trajectory, patient_T_tip)
    assert fields["true_tre_mm"] == pytest.approx(0.5, abs=1e-9)
    axis = patient_T_tip[:3, 2]
    across = shift_mm - (shift_mm @ axis) * axis
    assert fields["true_total_target_error_mm"] == pytest.approx(np.linalg.norm(across), abs=1e-9)


def test_the_achieved_line_of_a_guide_on_the_plan_is_the_plan():
    trajectory = _image_plan().trajectories[0]
    entry_mm, target_mm = plan_image.achieved_lines_mm(trajectory, tip_pose_on_line(trajectory.line, 1.0))
    np.testing.assert_allclose(entry_mm, trajectory.line.entry * 1e3, atol=1e-9)
    np.testing.assert_allclose(target_mm, trajectory.line.target * 1e3, atol=1e-9)


def test_the_surgeon_table_counts_the_bounds_that_held():
    records = [{"name": "A", "predicted_tre_mm": 0.2, "total_target_error_bound_mm": 0.6, "true_tre_mm": 0.1,
                "true_total_target_error_mm": 0.3},
               {"name": "B", "predicted_tre_mm": 0.25, "total_target_error_bound_mm": 0.5, "true_tre_mm": 0.3,
                "true_total_target_error_mm": 0.7},
               {"name": "C", "predicted_tre_mm": 0.25, "total_target_error_bound_mm": None}]
    lines = plan_records.surgeon_table(records)
    assert lines[0] == plan_records.SURGEON_HEADER and len(lines) == 2 + 3 + 1
    assert "n/a" in lines[4]
    assert lines[-1].startswith("true total target error within its bound for 1/2; median 0.500 mm, max 0.700 mm")
    assert plan_records.surgeon_table([{"name": "A", "status": "CONVERGED"}]) == []
