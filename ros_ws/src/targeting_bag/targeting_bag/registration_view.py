"""A bag's image-to-patient registration and the surgeon's error at each planned target (ROS-free).

A plan in ``image`` runs as AlignTrajectory goals in ``patient_drf``: its points re-expressed
through the registration in force, ``target_patient = patient_T_image_est @ target_image``. The
registration in force for a goal is the last ``/registration/result`` recorded before the goal's
``/targeting/result``; every AlignTrajectory goal in ``patient_drf`` that ended after one is taken
as planned in ``image``. Per such goal, with ``t = inv(patient_T_image_est) @ target_patient``
(image, mm) and the planned direction ``d`` in image axes:

* ``predicted_tre_mm``: the RMS TRE at t (Fitzpatrick, West & Maurer 1998;
  :func:`registration.tre.predicted_tre_mm`), and ``tre_bound_mm`` its 95 % bound on |TRE|;
* ``lateral_tre_bound_mm``: the bound of the TRE across d at the goal's confidence, and
  ``total_target_error_bound_mm``: that combined with the targeting's ``target_error_bound_mm``
  (:func:`registration.tre.total_target_error_bound_mm`, the rule ``scripts/plan`` uses);
* with the ground truth (the scene's true ``patient_T_image`` and the true guide tip at the goal's
  last measurement): ``true_tre_mm = |patient_T_image_est @ t - patient_T_image_true @ t|`` and
  ``true_total_target_error_mm``: the distance of the true target ``patient_T_image_true @ t``
  from the true guide axis (the z axis of ``patient_T_tip_true``).

Per registration: FRE, the residual per fiducial, the FLE, the outlier, and the predicted and (with
the truth) true TRE at each fiducial's image place and at the head's centre (the scene's phantom,
placed in ``image`` through the estimate like a planned point). Poses here are in mm (as
``scripts/register --json`` writes ``patient_T_image``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from registration import tre
from registration.solvers import RegistrationError
from targeting_bag.plan_view import ALIGN_ACTION
from targeting_bag.truth import SceneTruth
from targeting_core import contract, se3

TRE_CONFIDENCE = 0.95
"""The confidence of ``tre_bound_mm`` (the issue's "predicted TRE with its 95 % bound")."""


def _apply(a_T_b: np.ndarray, points_b) -> np.ndarray:
    """Points ``(3,)`` or ``(n, 3)`` in ``b`` mapped into ``a``: ``R p + t``."""
    return np.asarray(points_b, dtype=float) @ a_T_b[:3, :3].T + a_T_b[:3, 3]


def _mm(a_T_b_m: np.ndarray) -> np.ndarray:
    """A pose in metres as a pose in millimetres."""
    out = np.array(a_T_b_m, dtype=float)
    out[:3, 3] *= 1e3
    return out


def _distance_from_axis_mm(frame_T_tip: np.ndarray, point_mm: np.ndarray) -> float:
    """Distance [mm] of a point from the z axis of ``frame_T_tip`` (both in mm)."""
    in_tip = _apply(se3.inverse(frame_T_tip), point_mm)
    return float(np.linalg.norm(in_tip[:2]))


# ----------------------------------------------------------------------------- plain inputs

@dataclasses.dataclass(frozen=True)
class Registration:
    """One ``/registration/result``, as plain data (mm)."""

    time_s: float
    patient_T_image_mm: np.ndarray
    names: tuple[str, ...]
    image_mm: np.ndarray               # (n, 3): the fiducials' image places
    patient_mm: np.ndarray             # (n, 3): their touched places in patient_drf
    residuals_mm: np.ndarray           # (n,)
    fre_mm: float
    fle_mm: float
    fle_from_fre_mm: float
    outlier: str = ""
    message: str = ""
    pointer_t_tip_mm: tuple[float, ...] = ()


@dataclasses.dataclass(frozen=True)
class LineGoal:
    """One AlignTrajectory goal's outcome, as plain data."""

    index: int
    goal_id: str
    trajectory: str
    status: str
    frame: str
    end_s: float
    entry_m: np.ndarray                # the planned line in ``frame`` [m]
    target_m: np.ndarray
    target_error_bound_mm: float       # the targeting's bound of the target's distance from the axis
    confidence: float | None           # of that bound (None: the bag does not say; 0 is none)
    patient_T_tip_true: np.ndarray | None = None
    """The true guide tip at the goal's last measurement (m; None: no ground truth)."""


def registration_from_msg(time_s: float, msg) -> Registration:
    """The plain :class:`Registration` of a RegistrationResult received at ``time_s``."""
    p, q = msg.patient_t_image.position, msg.patient_t_image.orientation
    return Registration(
        time_s, _mm(se3.pose_from_xyz_quat([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])), tuple(msg.fiducial_names),
        np.asarray(msg.image_fiducials_mm, dtype=float).reshape(-1, 3),
        np.asarray(msg.patient_fiducials_mm, dtype=float).reshape(-1, 3),
        np.asarray(msg.residuals_mm, dtype=float), float(msg.fre_mm), float(msg.fle_mm), float(msg.fle_from_fre_mm),
        msg.outlier, msg.message, tuple(float(v) for v in msg.pointer_t_tip_mm))


# ----------------------------------------------------------------------------- the records

@dataclasses.dataclass
class FiducialRecord:
    """One fiducial of a registration."""

    name: str
    image_mm: list[float]
    patient_mm: list[float]
    residual_mm: float
    predicted_tre_mm: float | None
    true_tre_mm: float | None


@dataclasses.dataclass
class RegistrationRecord:
    """One registration found in the bag."""

    index: int
    time_s: float
    fre_mm: float
    residuals_mm: dict[str, float]     # name -> mm
    fle_mm: float
    fle_from_fre_mm: float
    outlier: str                       # empty: the set is clean
    message: str
    patient_T_image: list[list[float]]  # 4x4, mm (as scripts/register --json)
    pointer_t_tip_mm: list[float]
    fiducials: list[FiducialRecord]
    predicted_tre_head_center_mm: float | None = None
    tre_bound_head_center_mm: float | None = None    # at TRE_CONFIDENCE
    true_tre_head_center_mm: float | None = None


@dataclasses.dataclass
class TrajectoryError:
    """The surgeon's error at one AlignTrajectory goal's target (module docstring)."""

    goal: int                          # the goal's index in the analysis
    goal_id: str
    trajectory: str
    status: str
    registration: int                  # index of the registration in force
    target_image_mm: list[float]
    confidence: float                  # of the lateral and total bounds: the goal's
    predicted_tre_mm: float
    tre_bound_mm: float                # at TRE_CONFIDENCE
    lateral_tre_bound_mm: float        # the TRE across the planned line
    target_error_bound_mm: float       # the targeting's alone
    total_target_error_bound_mm: float | None   # None: no targeting bound
    true_tre_mm: float | None = None
    true_total_target_error_mm: float | None = None
    within_bound: bool | None = None   # true total <= its bound


@dataclasses.dataclass
class RegistrationView:
    """The bag's registrations and the error at each target planned through them."""

    registrations: list[RegistrationRecord]
    trajectories: list[TrajectoryError]
    note: str = ""
    """What could not be computed, and why."""


# ----------------------------------------------------------------------------- the computation

def describe_registration(index: int, registration: Registration, patient_T_image_true_mm: np.ndarray | None,
                          head_center_mm: np.ndarray | None) -> RegistrationRecord:
    """The record of one registration: its own figures, the predicted TRE at each fiducial and at
    the head's centre (patient_drf, mm; None: unknown) and, with the true pose, the true TRE there,
    ``|patient_T_image_est @ p - patient_T_image_true @ p|``. Raises RegistrationError for
    fiducials the TRE model cannot take."""
    est = registration.patient_T_image_mm
    image = registration.image_mm
    points = image if head_center_mm is None else np.vstack(
        [image, _apply(se3.inverse(est), head_center_mm)])
    predicted = tre.predicted_tre_mm(image, registration.fle_mm, points)
    true = None if patient_T_image_true_mm is None else np.linalg.norm(
        _apply(est, points) - _apply(patient_T_image_true_mm, points), axis=1)
    fiducials = [FiducialRecord(name, image[k].tolist(), registration.patient_mm[k].tolist(),
                                float(registration.residuals_mm[k]), float(predicted[k]),
                                None if true is None else float(true[k]))
                 for k, name in enumerate(registration.names)]
    record = RegistrationRecord(
        index, registration.time_s, registration.fre_mm,
        {f.name: f.residual_mm for f in fiducials}, registration.fle_mm, registration.fle_from_fre_mm,
        registration.outlier, registration.message, est.tolist(), list(registration.pointer_t_tip_mm), fiducials)
    if head_center_mm is not None:
        record.predicted_tre_head_center_mm = float(predicted[-1])
        record.tre_bound_head_center_mm = float(tre.tre_bound_mm(image, registration.fle_mm, points[-1],
                                                                 TRE_CONFIDENCE))
        record.true_tre_head_center_mm = None if true is None else float(true[-1])
    return record


def trajectory_error(goal: LineGoal, index: int, registration: Registration,
                     patient_T_image_true_mm: np.ndarray | None) -> TrajectoryError:
    """The error at one goal's target (module docstring); ``index``: the registration's. The goal's
    line must be in ``patient_drf``. As ``scripts/plan`` reports it: the bounds at the goal's
    confidence (the contract's default when the bag does not say), no total bound for a goal
    without a targeting bound (one that failed before measuring)."""
    est = registration.patient_T_image_mm
    image_T_patient = se3.inverse(est)
    target = _apply(image_T_patient, np.asarray(goal.target_m, dtype=float) * 1e3)
    direction = image_T_patient[:3, :3] @ (np.asarray(goal.target_m, dtype=float) - goal.entry_m)
    fiducials, fle = registration.image_mm, registration.fle_mm
    confidence = goal.confidence or contract.CONFIDENCE
    bound = goal.target_error_bound_mm
    total = tre.total_target_error_bound_mm(fiducials, fle, target, direction, bound, confidence) \
        if np.isfinite(bound) and bound > 0.0 else None
    error = TrajectoryError(
        goal.index, goal.goal_id, goal.trajectory, goal.status, index, target.tolist(), confidence,
        float(tre.predicted_tre_mm(fiducials, fle, target)),
        float(tre.tre_bound_mm(fiducials, fle, target, TRE_CONFIDENCE)),
        float(tre.lateral_tre_bound_mm(fiducials, fle, target, direction, confidence)), bound, total)
    if patient_T_image_true_mm is not None:
        true_target = _apply(patient_T_image_true_mm, target)
        error.true_tre_mm = float(np.linalg.norm(_apply(est, target) - true_target))
        if goal.patient_T_tip_true is not None:
            error.true_total_target_error_mm = _distance_from_axis_mm(_mm(goal.patient_T_tip_true), true_target)
            if total is not None:
                error.within_bound = error.true_total_target_error_mm <= total
    return error


def registration_view(registrations: list[Registration], goals: list[LineGoal],
                      patient_T_image_true_m: np.ndarray | None = None, head_center_m: np.ndarray | None = None,
                      truth_note: str = "") -> RegistrationView | None:
    """The view of a bag's registrations (by time) and line goals; None without a registration.
    ``truth_note``: why there is no ground truth (then the true values are None)."""
    if not registrations:
        return None
    registrations = sorted(registrations, key=lambda r: r.time_s)
    true_mm = None if patient_T_image_true_m is None else _mm(patient_T_image_true_m)
    center = None if head_center_m is None else np.asarray(head_center_m, dtype=float) * 1e3
    notes = [truth_note] if truth_note else []
    records, usable = [], []
    for k, registration in enumerate(registrations):
        try:
            records.append(describe_registration(k, registration, true_mm, center))
            usable.append(k)
        except RegistrationError as exc:
            notes.append(f"registration {k + 1} at {registration.time_s:.1f} s not used: {exc}")
    trajectories = _trajectory_errors(goals, registrations, usable, true_mm, notes)
    return RegistrationView(records, trajectories, "; ".join(notes))


def _trajectory_errors(goals: list[LineGoal], registrations: list[Registration], usable: list[int],
                       true_mm: np.ndarray | None, notes: list[str]) -> list[TrajectoryError]:
    """The error of every goal in ``patient_drf`` that ended after a usable registration (the
    last such is in force); the others counted in ``notes``."""
    trajectories, early, elsewhere = [], 0, 0
    for goal in goals:
        before = [k for k in usable if registrations[k].time_s <= goal.end_s]
        if goal.frame != contract.PATIENT_DRF:
            elsewhere += 1
        elif not before:
            early += 1
        else:
            try:
                trajectories.append(trajectory_error(goal, before[-1], registrations[before[-1]], true_mm))
            except RegistrationError as exc:
                notes.append(f"line goal G{goal.index + 1} ({goal.trajectory}) not assessed: {exc}")
    if early:
        notes.append(f"{early} line goal(s) ended before any registration")
    if elsewhere:
        notes.append(f"{elsewhere} line goal(s) not in {contract.PATIENT_DRF}: no registration error")
    return trajectories


# ----------------------------------------------------------------------------- from the bag

class RegistrationCollector:
    """Fed the bag's messages in order (:func:`targeting_bag.analysis.analyse_bag`); :meth:`view`
    builds the :class:`RegistrationView`."""

    TOPICS = (contract.REGISTRATION_RESULT,)

    def __init__(self) -> None:
        self._registrations: list[Registration] = []
        self._results: list[tuple[float, Any]] = []
        self._last_iteration: dict[str, tuple[int, float, Any]] = {}

    def add_registration(self, time_s: float, msg) -> None:
        self._registrations.append(registration_from_msg(time_s, msg))

    def add_result(self, time_s: float, msg) -> None:
        if getattr(msg, "action", "") == ALIGN_ACTION:
            self._results.append((time_s, msg))

    def add_iteration(self, time_s: float, msg) -> None:
        if getattr(msg, "action", "") != ALIGN_ACTION:
            return
        last = self._last_iteration.get(msg.goal_id)
        if last is None or (int(msg.iteration), time_s) >= last[:2]:
            self._last_iteration[msg.goal_id] = (int(msg.iteration), time_s, msg)

    def view(self, goal_index: dict[str, int], scene: SceneTruth | None, truth_note: str,
             true_tip: Callable[[float, Any], np.ndarray | None]) -> RegistrationView | None:
        """The view; ``goal_index``: the analysis' index of each goal; ``scene``: the truth (None:
        none, ``truth_note`` says why); ``true_tip(time_s, iteration_msg)``: the true
        ``patient_T_tip`` then (None: no ground truth, ``truth_note`` says why)."""
        if not self._registrations:
            return None
        true_pose = None if scene is None else scene.patient_T_image
        if scene is None:
            note = f"true TRE not computed: {truth_note or 'no scene given'}"
        elif true_pose is None:
            note = f"true TRE not computed: the scene {scene.path} has no frames.patient_T_image"
        else:
            note = f"true total target error not computed: {truth_note}" if truth_note else ""
        goals = []
        for time_s, msg in self._results:
            last = self._last_iteration.get(msg.goal_id)
            confidence = float(getattr(msg, "confidence", 0.0))
            goals.append(LineGoal(
                goal_index.get(msg.goal_id, -1), msg.goal_id, msg.trajectory,
                msg.status_name or contract.status_name(int(msg.status)),
                msg.entry.header.frame_id, time_s, _point(msg.entry), _point(msg.target_point),
                float(msg.target_error_bound_mm), confidence if 0.0 < confidence < 1.0 else None,
                true_tip(last[1], last[2]) if true_pose is not None and last is not None else None))
        return registration_view(self._registrations, goals, true_pose,
                                 None if scene is None else scene.head_center_m, note)


def _point(msg) -> np.ndarray:
    return np.array([msg.point.x, msg.point.y, msg.point.z], dtype=float)


# ----------------------------------------------------------------------------- the figure

def plot_registration(view: RegistrationView, path) -> object:
    """Per line goal: the registration's predicted RMS TRE at the target, its 95 % bound (bar) and
    the true TRE (cross); the total target error bound (bar, the targeting's alone a tick) and
    the true total target error (cross)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = view.trajectories
    x = np.arange(len(rows))
    labels = [f"{t.trajectory or t.goal_id[:8]}\nG{t.goal + 1}" for t in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.5, 4.4), constrained_layout=True)
    left.bar(x, [t.tre_bound_mm for t in rows], width=0.6, color="#c6dbef", label="95 % bound of |TRE|")
    left.plot(x, [t.predicted_tre_mm for t in rows], "o", color="#2171b5", label="predicted RMS TRE")
    right.bar(x, [np.nan if t.total_target_error_bound_mm is None else t.total_target_error_bound_mm
                  for t in rows], width=0.6, color="#fdd0a2", label="total target error bound")
    right.plot(x, [t.target_error_bound_mm for t in rows], "_", color="#a63603", ms=18, mew=2,
               label="targeting's bound alone")
    for ax, key, what in ((left, "true_tre_mm", "true TRE"), (right, "true_total_target_error_mm", "true total error")):
        true = [getattr(t, key) for t in rows]
        if any(v is not None for v in true):
            ax.plot(x, [np.nan if v is None else v for v in true], "x", color="black", ms=8, mew=2, label=what)
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_ylim(0.0, ax.get_ylim()[1] * 1.3)  # room for the legend above the bars
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    left.set_ylabel("target registration error [mm]")
    left.set_title("registration at each planned target", fontsize=9)
    right.set_ylabel("true target to true guide axis [mm]")
    confidences = sorted({t.confidence for t in rows if t.confidence is not None})
    right.set_title("total target error (registration and targeting)"
                    + (f", bounds at {', '.join(f'{c:.0%}' for c in confidences)}" if confidences else ""), fontsize=9)
    fig.suptitle("The surgeon's error: predicted vs true")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
