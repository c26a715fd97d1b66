"""Synthetic plan runs with a known truth, for tests (ROS-free): a registration on
``/registration/result`` and AlignTrajectory goals on lines planned in ``image``, run in
``patient_drf`` through the registration in force, the way ``scripts/plan`` runs a Slicer plan.

The true frames are a :class:`~targeting_bag.synthetic.Truth` with the patient's parts
(:func:`plan_truth`). A goal ends with the guide's true tip where its spec puts it relative to the
planned line (as planned through the *estimated* registration); the ground truth
``/lwr/ground_truth/tcp_pose`` is the flange pose that puts it there,
``base_T_tcp_true = inv(patient_T_loc @ loc_T_drf @ drf_T_base) @ patient_T_tip_true @ inv(tcp_T_tool @ tool_T_tip)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from targeting_bag import bagfile
from targeting_bag.plan_view import ALIGN_ACTION
from targeting_bag.synthetic import CONFIDENCE, Truth, default_truth, header, message, pose_msg, pose_stamped
from targeting_core import contract, se3
from targeting_core.line import Line, tip_pose_on_line

HEAD_RADIUS_MM = 90.0


def _apply(a_T_b: np.ndarray, points_b) -> np.ndarray:
    """Points ``(3,)`` or ``(n, 3)`` in ``b`` mapped into ``a``: ``R p + t``."""
    return np.asarray(points_b, dtype=float) @ a_T_b[:3, :3].T + a_T_b[:3, 3]


def plan_truth() -> Truth:
    """:func:`~targeting_bag.synthetic.default_truth` with a patient DRF 1.9 m from the tracker,
    a guide 0.1 m beyond the tool, the image space turned generically in the patient DRF and the
    head's centre."""
    truth = default_truth()
    return dataclasses.replace(
        truth,
        loc_T_patient=se3.make_pose(se3.axis_angle_rotation([0.9, -0.3, 0.1], np.radians(160.0)),
                                    [-0.11, 0.36, 1.94]),
        tool_T_tip=se3.make_pose(se3.axis_angle_rotation([0.2, 1.0, 0.0], np.radians(30.0)), [0.01, -0.02, 0.1]),
        patient_T_image=se3.make_pose(se3.axis_angle_rotation([-0.5, 0.1, -0.35], np.radians(65.0)),
                                      [0.129, 0.019, -0.0896]),
        head_center_m=np.array([0.1555, 0.053, -0.0843]))


def head_center_image_mm(truth: Truth) -> np.ndarray:
    """The head's centre in ``image`` through the true registration [mm]."""
    return _apply(se3.inverse(truth.patient_T_image), truth.head_center_m) * 1e3


def head_fiducials_mm(truth: Truth, count: int = 8, seed: int = 3) -> dict[str, np.ndarray]:
    """``count`` fiducials ``F1..`` on the head sphere's upper part (image z > 0, elevations
    15–75°), true places in ``image`` [mm]."""
    rng = np.random.default_rng(seed)
    azimuth = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False) + rng.uniform(-0.3, 0.3, count)
    elevation = np.radians(rng.uniform(15.0, 75.0, count))
    directions = np.column_stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                  np.sin(elevation)])
    centre = head_center_image_mm(truth)
    return {f"F{k + 1}": centre + HEAD_RADIUS_MM * d for k, d in enumerate(directions)}


def registration_message(typestore, t_s: float, patient_T_image_est: np.ndarray, image_mm: dict[str, np.ndarray],
                         patient_mm: dict[str, np.ndarray], fle_mm: float, outlier: str = "", text: str = ""):
    """A RegistrationResult of the estimate ``patient_T_image_est`` (m) and the fiducials' image
    and touched places (mm, by name), its residuals ``|patient_T_image_est @ image - patient|``,
    FRE (their RMS) and ``fle_from_fre_mm = sqrt(N / (N - 2)) FRE``."""
    names = list(image_mm)
    image = np.array([image_mm[n] for n in names], dtype=float)
    patient = np.array([patient_mm[n] for n in names], dtype=float)
    residuals = np.linalg.norm(_apply(patient_T_image_est, image * 1e-3) * 1e3 - patient, axis=1)
    fre = float(np.sqrt(np.mean(residuals ** 2)))
    return message(typestore, contract.TOPICS_BY_NAME[contract.REGISTRATION_RESULT].msgtype,
                   header=header(typestore, t_s, contract.PATIENT_DRF),
                   child_frame_id=contract.IMAGE, patient_t_image=pose_msg(typestore, patient_T_image_est),
                   fre_mm=fre, fiducial_names=names, residuals_mm=residuals, image_fiducials_mm=image.reshape(-1),
                   patient_fiducials_mm=patient.reshape(-1), fle_mm=float(fle_mm),
                   fle_from_fre_mm=fre * float(np.sqrt(len(names) / (len(names) - 2))), outlier=outlier,
                   message=text or (f"{outlier}: the set fails the outlier test" if outlier
                                   else "the set passes the outlier test"),
                   pointer_t_tip_mm=np.array([1.5, -2.0, 165.0]))


@dataclasses.dataclass
class TrajectorySpec:
    """One planned trajectory in ``image`` [mm] and where its goal leaves the true guide: the tip
    ``lateral_offset_mm`` off the planned line along its x axis and the axis tilted by
    ``tilt_deg`` about that x axis (the line as planned through the estimated registration)."""

    name: str
    entry_image_mm: tuple[float, float, float]
    target_image_mm: tuple[float, float, float]
    lateral_offset_mm: float = 0.0
    tilt_deg: float = 0.0
    target_error_bound_mm: float = 0.4
    """The targeting's upper bound of the target point's distance from the axis, at :data:`CONFIDENCE`."""
    tolerance_mm: float = 0.7
    standoff_mm: float = 10.0


@dataclasses.dataclass
class LineGoalTruth:
    """What a synthetic line goal really did."""

    goal_id: str
    name: str
    end_s: float
    patient_T_tip_true: np.ndarray
    target_patient_m: np.ndarray
    """The planned target point in ``patient_drf`` (through the estimated registration)."""


def _point_stamped(typestore, xyz_m: np.ndarray, t_s: float):
    point = message(typestore, "geometry_msgs/msg/Point", **dict(zip("xyz", map(float, xyz_m), strict=True)))
    return message(typestore, "geometry_msgs/msg/PointStamped", header=header(typestore, t_s, contract.PATIENT_DRF),
                   point=point)


def simulate_plan_run(trajectories: list[TrajectorySpec], truth: Truth, patient_T_image_est: np.ndarray,
                      start_s: float = 2.0, typestore=None) -> tuple[list[tuple[str, float, object]],
                                                                    list[LineGoalTruth]]:
    """Messages ``(topic, time_s, msg)`` of one CONVERGED AlignTrajectory goal per trajectory
    (one measurement each, 2 s apart from ``start_s``; goal ids from the names) and what really
    happened; the registration's own message is :func:`registration_message`'s."""
    ts = typestore or bagfile.make_typestore()
    base_T_patient = se3.inverse(se3.inverse(truth.loc_T_patient) @ truth.loc_T_drf @ truth.drf_T_base)
    tcp_T_tip = truth.tcp_T_tool @ truth.tool_T_tip
    out: list[tuple[str, float, object]] = []
    goals: list[LineGoalTruth] = []
    for k, spec in enumerate(trajectories):
        t = start_s + 2.0 * k
        goal_id = (f"{k:02d}" + spec.name.encode().hex()).ljust(32, "0")[:32]  # unique while the names are
        entry, target = (_apply(patient_T_image_est, np.asarray(p, dtype=float) * 1e-3)
                         for p in (spec.entry_image_mm, spec.target_image_mm))
        patient_T_tip = tip_pose_on_line(Line(entry, target, spec.standoff_mm * 1e-3), 0.0)
        patient_T_tip_true = patient_T_tip @ se3.make_pose(
            se3.axis_angle_rotation([1.0, 0.0, 0.0], np.radians(spec.tilt_deg)), [spec.lateral_offset_mm * 1e-3, 0, 0])
        base_T_tcp_true = base_T_patient @ patient_T_tip_true @ se3.inverse(tcp_T_tip)
        out.append((contract.LWR_GROUND_TRUTH_TCP_POSE, t + 0.05,
                    pose_stamped(ts, base_T_tcp_true, contract.LWR_BASE, t + 0.05)))
        tool = pose_stamped(ts, patient_T_tip @ se3.inverse(truth.tool_T_tip), contract.PATIENT_DRF, t + 0.3)
        out.append((contract.TARGETING_ITERATION, t + 0.3, message(
            ts, "targeting_interfaces/msg/TargetingIteration",
            header=header(ts, t + 0.3, contract.PATIENT_DRF),
            goal_id=goal_id, iteration=0, action=ALIGN_ACTION, measured_tool_pose=tool,
            target=pose_stamped(ts, patient_T_tip, contract.PATIENT_DRF, t + 0.3), gain=1.0,
            confidence=CONFIDENCE)))
        end = t + 0.4
        out.append((contract.TARGETING_RESULT, end, message(
            ts, "targeting_interfaces/msg/TargetingResult",
            header=header(ts, end, contract.PATIENT_DRF),
            goal_id=goal_id, status=int(contract.Status.CONVERGED), status_name=contract.Status.CONVERGED.name,
            message="synthetic line goal", translation_tolerance_mm=spec.tolerance_mm, rotation_tolerance_deg=0.1,
            gain=1.0, target=pose_stamped(ts, patient_T_tip, contract.PATIENT_DRF, end), duration=0.4,
            confidence=CONFIDENCE, action=ALIGN_ACTION, trajectory=spec.name, entry=_point_stamped(ts, entry, end),
            target_point=_point_stamped(ts, target, end), target_error_bound_mm=spec.target_error_bound_mm,
            entry_error_bound_mm=spec.target_error_bound_mm, angle_error_bound_deg=0.05)))
        goals.append(LineGoalTruth(goal_id, spec.name, end, patient_T_tip_true, target))
    return out, goals
