"""A plan made on the images, run on the patient: the registration in force, the plan
re-expressed through it, and the error at each target that a surgeon lives with (ROS-free).

A plan in ``image`` (a Slicer markups file, DESIGN.md §10) reaches the robot only through the
registration ``patient_T_image``: :func:`patient_plan` re-expresses it in ``patient_drf``, where
AlignTrajectory runs it. The goal's own errors then measure the targeting alone (the guide
against the *registered* line); :func:`surgeon_errors` adds the registration, per trajectory:

* ``predicted_tre_mm`` — the registration's RMS TRE at the target point
  (:func:`registration.tre.predicted_tre_mm`, Fitzpatrick, West & Maurer 1998);
* ``total_target_error_bound_mm`` — a bound, at the goal's confidence, on the target point's
  distance from the guide axis, registration included
  (:func:`registration.tre.total_target_error_bound_mm`: the TRE across the line plus the goal's
  own target bound);

and, with ground truth, :func:`true_surgeon_errors`:

* ``true_tre_mm`` = |patient_T_image_est · t − patient_T_image_true · t| for the target t;
* ``true_total_target_error_mm`` — the true target point's distance from the true guide axis.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from registration import tre
from targeting_core import contract, se3
from targeting_core import plan as pl

__all__ = ["Registration", "patient_plan", "surgeon_errors", "true_surgeon_errors", "SURGEON_FIELDS",
           "TRUE_SURGEON_FIELDS", "achieved_lines_mm"]

SURGEON_FIELDS = ("predicted_tre_mm", "total_target_error_bound_mm")
TRUE_SURGEON_FIELDS = ("true_tre_mm", "true_total_target_error_mm")


@dataclasses.dataclass(frozen=True)
class Registration:
    """The image-to-patient registration in force (as ``/registration/result`` carries it)."""

    patient_T_image: np.ndarray
    """4x4, metres."""
    image_fiducials_mm: np.ndarray
    """(n, 3), the fiducials' image places."""
    fle_mm: float
    """RMS 3-D fiducial localisation error the TRE model assumes."""
    fre_mm: float

    def image_T_patient(self) -> np.ndarray:
        return se3.inverse(self.patient_T_image)


def patient_plan(plan: pl.Plan, registration: Registration) -> pl.Plan:
    """``plan`` (in ``image``) in ``patient_drf`` through the registration; PlanError when the
    plan is in another frame."""
    if plan.frame != contract.IMAGE:
        raise pl.PlanError(f"the plan is in {plan.frame}, not {contract.IMAGE}")
    return pl.plan_in_frame(plan, contract.PATIENT_DRF, registration.patient_T_image)


def _point_mm(pose_m: np.ndarray, point_m: np.ndarray) -> np.ndarray:
    return (pose_m[:3, :3] @ point_m + pose_m[:3, 3]) * 1e3


def surgeon_errors(registration: Registration, trajectory: pl.Trajectory, targeting_bound_mm: float,
                   confidence: float) -> dict:
    """The predicted figures of one trajectory of an ``image`` plan (module docstring); the
    total bound is left out (None) when the goal gave no targeting bound (it failed)."""
    target_mm = trajectory.line.target * 1e3
    axis = trajectory.line.target - trajectory.line.entry
    predicted = float(np.squeeze(tre.predicted_tre_mm(registration.image_fiducials_mm, registration.fle_mm, target_mm)))
    total = None
    if np.isfinite(targeting_bound_mm) and targeting_bound_mm > 0.0:
        total = tre.total_target_error_bound_mm(registration.image_fiducials_mm, registration.fle_mm, target_mm,
                                                axis, targeting_bound_mm, contract.resolve_confidence(confidence))
    return {"predicted_tre_mm": predicted, "total_target_error_bound_mm": total}


def true_surgeon_errors(registration: Registration, patient_T_image_true: np.ndarray, trajectory: pl.Trajectory,
                        patient_T_tip_true: np.ndarray) -> dict:
    """The true figures of one trajectory of an ``image`` plan, from the scene's
    ``patient_T_image`` and the true tip pose in ``patient_drf`` (module docstring)."""
    target_true_mm = _point_mm(patient_T_image_true, trajectory.line.target)
    true_tre = float(np.linalg.norm(_point_mm(registration.patient_T_image, trajectory.line.target) - target_true_mm))
    tip_mm = patient_T_tip_true[:3, 3] * 1e3
    axis = patient_T_tip_true[:3, 2]
    offset = target_true_mm - tip_mm
    total = float(np.linalg.norm(offset - (offset @ axis) * axis))
    return {"true_tre_mm": true_tre, "true_total_target_error_mm": total}


def achieved_lines_mm(trajectory: pl.Trajectory, image_T_tip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The guide's achieved line in ``image`` [mm] for a Slicer line: the points of the guide
    axis (``image_T_tip``, metres) nearest the planned entry and target."""
    tip = image_T_tip[:3, 3]
    axis = image_T_tip[:3, 2]

    def nearest(point: np.ndarray) -> np.ndarray:
        return (tip + ((point - tip) @ axis) * axis) * 1e3

    return nearest(trajectory.line.entry), nearest(trajectory.line.target)
