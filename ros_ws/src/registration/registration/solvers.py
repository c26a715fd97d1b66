"""Paired-point registration, its outlier test, and pivot calibration of a tracked pointer (no ROS).

Points are ``(n, 3)`` arrays and poses 4x4 matrices in millimetres (as Slicer stores points;
the rest of the project carries metres). Frames (docs/design.md, DESIGN §10): ``image`` (the
planning images), ``patient_drf``, ``pointer`` (the pointer's DRF), ``pointer_tip``, and the
tracker's ``localizer`` (``loc``).

* :func:`register_paired_points` -- the rigid least squares ``patient_T_image`` of paired points
  (Arun, Huang & Blostein 1987 with Umeyama's 1991 reflection fix) and its FRE.
* :func:`outlier_test` -- a χ² test of the FRE against the stated FLE, and the fiducial whose
  exclusion lowers the residual most, named when the set fails it; :func:`fle_from_fre_mm`.
* :func:`pivot_calibration` / :func:`pivot_fit` -- the pointer's tip from poses pivoted about a
  divot (linear least squares), refusing motions that cannot determine it.
* The TRE model and the bounds are :mod:`registration.tre` (re-exported here).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

from registration.errors import RegistrationError
from registration.tre import (
    check_fiducials,
    check_fle_mm,
    lateral_tre_bound_mm,
    lateral_tre_covariance_mm2,
    norm_quantile,
    predicted_tre_mm,
    targeting_sigma_mm,
    total_target_error_bound_mm,
    tre_bound_mm,
    tre_covariance_mm2,
)
from targeting_core import se3

__all__ = [
    "RegistrationError", "fit_rigid", "register_paired_points", "fiducial_residuals_mm", "fle_from_fre_mm",
    "OutlierTest", "outlier_test", "DEFAULT_FALSE_ALARM", "PivotFit", "pivot_fit", "pivot_calibration",
    "rotation_spread_deg", "MIN_PIVOT_POSES", "MIN_PIVOT_ROTATION_DEG", "MIN_PIVOT_AXIS_DEG",
    "predicted_tre_mm", "tre_covariance_mm2", "tre_bound_mm", "norm_quantile", "lateral_tre_covariance_mm2",
    "lateral_tre_bound_mm", "targeting_sigma_mm", "total_target_error_bound_mm",
]

DEFAULT_FALSE_ALARM = 0.01
"""Probability that the outlier test fails a set whose errors are as the stated FLE says."""
MIN_PIVOT_POSES = 20
"""Fewest poses a pivot calibration takes (the fit has 6 unknowns; ~20 s of pivoting gives 2000)."""
MIN_PIVOT_ROTATION_DEG = 10.0
"""Least rotation spread (the largest angle of any pose from the mean orientation) a pivot needs:
the tip's error scales as the pose noise / (sqrt(n) x the rotation in radians), so a spread of
a few degrees turns 0.1 mm of noise into millimetres."""
MIN_PIVOT_AXIS_DEG = 3.0
"""Least RMS rotation about the axes across the tip's worst-determined direction (:class:`PivotFit`):
below it the motion is (nearly) about one axis and the tip along that axis is unobservable."""


# ------------------------------------------------------------------------------ registration

def fit_rigid(image: np.ndarray, patient: np.ndarray) -> np.ndarray:
    """Least squares ``patient_T_image`` of paired points ``(..., n, 3)``, batched and unchecked
    (:func:`register_paired_points` checks its points first): the SVD of the
    cross-covariance ``H = Σ x̃_i ỹ_iᵀ = U S Vᵀ`` gives ``R = V diag(1, 1, det(V Uᵀ)) Uᵀ``
    (the reflection fix), and ``t = ȳ - R x̄``."""
    image_mean, patient_mean = image.mean(axis=-2), patient.mean(axis=-2)
    cross = np.swapaxes(image - image_mean[..., None, :], -1, -2) @ (patient - patient_mean[..., None, :])
    u, _, vt = np.linalg.svd(cross)
    v, ut = np.swapaxes(vt, -1, -2), np.swapaxes(u, -1, -2)
    flip = np.ones(cross.shape[:-2] + (3,))
    flip[..., 2] = np.sign(np.linalg.det(v @ ut))
    rot = (v * flip[..., None, :]) @ ut
    return se3.make_pose(rot, patient_mean - np.einsum("...ij,...j->...i", rot, image_mean))


def _sum_squares(patient_T_image: np.ndarray, image: np.ndarray, patient: np.ndarray) -> np.ndarray:
    diff = se3.transform_points(patient_T_image, image) - patient
    return np.sum(diff * diff, axis=(-1, -2))


def _check_pairs(image_mm, patient_mm) -> tuple[np.ndarray, np.ndarray]:
    image = check_fiducials(image_mm, "image_mm")
    patient = np.asarray(patient_mm, dtype=float)
    if patient.shape != image.shape:
        raise RegistrationError(f"patient_mm: expected the shape of image_mm {image.shape}, got {patient.shape}")
    return image, check_fiducials(patient, "patient_mm")


def register_paired_points(image_mm, patient_mm) -> tuple[np.ndarray, float]:
    """``(patient_T_image, fre_mm)``: the rigid transform (4x4, mm) minimising
    ``Σ_i |patient_T_image @ image_i - patient_i|²`` over paired points ``(n, 3)`` [mm], and the
    fiducial registration error ``FRE = sqrt(mean_i |patient_T_image @ image_i - patient_i|²)``.
    Raises :class:`RegistrationError` for mismatched shapes, fewer than 3 points, NaN or
    infinity, coincident or collinear points (in either set)."""
    image, patient = _check_pairs(image_mm, patient_mm)
    patient_T_image = fit_rigid(image, patient)
    return patient_T_image, math.sqrt(float(_sum_squares(patient_T_image, image, patient)) / len(image))


def fiducial_residuals_mm(patient_T_image, image_mm, patient_mm) -> np.ndarray:
    """Per fiducial ``|patient_T_image @ image_i - patient_i|`` [mm] ``(n,)``."""
    image = np.asarray(image_mm, dtype=float)
    return np.linalg.norm(se3.transform_points(np.asarray(patient_T_image, float), image)
                          - np.asarray(patient_mm, dtype=float), axis=-1)


def fle_from_fre_mm(fre_mm: float, n: int) -> float:
    """The RMS FLE that an FRE over n fiducials implies, from ``E[FRE²] = (1 - 2/N) FLE²``
    (Fitzpatrick, West & Maurer 1998): ``FLE = sqrt(N / (N - 2)) FRE``."""
    fre = float(fre_mm)
    if not math.isfinite(fre) or fre < 0.0:
        raise RegistrationError(f"fre_mm must be finite and >= 0, got {fre_mm}")
    if int(n) != n or n < 3:
        raise RegistrationError(f"need at least 3 fiducials to estimate the FLE, got {n}")
    return math.sqrt(n / (n - 2.0)) * fre


@dataclasses.dataclass(frozen=True)
class OutlierTest:
    """The outcome of :func:`outlier_test`. ``statistic`` is ``Σ_i |residual_i|² / (FLE²/3)``,
    χ² with ``dof = 3N - 6`` for a set whose errors are as stated; ``p_value`` its upper tail;
    ``outlier`` the name of the fiducial whose exclusion lowers the residual most, named only when
    ``p_value < false_alarm``; ``fre_without_mm`` the FRE without it (None when clean)."""

    outlier: str | None
    statistic: float
    dof: int
    p_value: float
    false_alarm: float
    fre_mm: float
    fre_without_mm: float | None
    message: str


def _leave_one_out(image: np.ndarray, patient: np.ndarray) -> np.ndarray:
    """Sum of squared residuals of the fit without fiducial i, for every i ``(N,)``."""
    n = len(image)
    keep = ~np.eye(n, dtype=bool)
    image_sub = np.broadcast_to(image, (n, n, 3))[keep].reshape(n, n - 1, 3)
    patient_sub = np.broadcast_to(patient, (n, n, 3))[keep].reshape(n, n - 1, 3)
    return _sum_squares(fit_rigid(image_sub, patient_sub), image_sub, patient_sub)


def outlier_test(names: Sequence[str], image_mm, patient_mm, fle_mm: float,
                 false_alarm: float = DEFAULT_FALSE_ALARM) -> OutlierTest:
    """Test the fit of paired fiducials against the stated RMS 3-D FLE ``fle_mm`` (image and
    touching combined) and name an outlier.

    With isotropic Gaussian errors of per-axis variance σ² = FLE²/3, ``Σ_i |res_i|² / σ²`` is χ² with
    3N - 6 degrees of freedom, so ``E[FRE²] = (1 - 2/N) FLE²`` (Fitzpatrick 1998). The set fails
    when that statistic's upper tail is below ``false_alarm`` (the rate at which a good set fails);
    the outlier is then the fiducial whose exclusion drops ``Σ |res|²`` most (leave-one-out; with 3
    fiducials none can be named)."""
    image, patient = _check_pairs(image_mm, patient_mm)
    names = [str(name) for name in names]
    if len(names) != len(image):
        raise RegistrationError(f"names: expected {len(image)} names, one per fiducial, got {len(names)}")
    fle = check_fle_mm(fle_mm)
    if fle == 0.0:
        raise RegistrationError("fle_mm must be > 0 for the outlier test")
    if not 0.0 < false_alarm < 0.5:
        raise RegistrationError(f"false_alarm must be in (0, 0.5), got {false_alarm}")
    n = len(image)
    total = float(_sum_squares(fit_rigid(image, patient), image, patient))
    fre, dof = math.sqrt(total / n), 3 * n - 6
    statistic = total / (fle ** 2 / 3.0)
    p_value = float(stats.chi2.sf(statistic, dof))
    verdict = (f"FRE {fre:.2f} mm vs {math.sqrt(1.0 - 2.0 / n) * fle:.2f} mm expected from FLE {fle:.2f} mm "
               f"(chi2 {statistic:.1f} on {dof} dof, p = {p_value:.2g})")
    if p_value >= false_alarm:
        return OutlierTest(None, statistic, dof, p_value, false_alarm, fre, None,
                           f"clean: {verdict} >= {false_alarm:g}")
    if n < 4:
        return OutlierTest(None, statistic, dof, p_value, false_alarm, fre, None,
                           f"the set fails: {verdict} < {false_alarm:g}, but 3 fiducials cannot name an outlier")
    without = _leave_one_out(image, patient)
    worst = int(np.argmax(total - without))
    fre_without = math.sqrt(float(without[worst]) / (n - 1))
    return OutlierTest(names[worst], statistic, dof, p_value, false_alarm, fre, fre_without,
                       f"{names[worst]} is an outlier: {verdict} < {false_alarm:g}; "
                       f"without {names[worst]} the FRE is {fre_without:.2f} mm")


# ------------------------------------------------------------------------------ pivot calibration

@dataclasses.dataclass(frozen=True)
class PivotFit:
    """A pivot calibration: the tip in the pointer frame and the divot in the localizer [mm], the
    RMS residual ``sqrt(mean_i |R_i p_tip + t_i - p_pivot|²)``, the tip's covariance [mm²] from the
    residual, the rotation spread (:func:`rotation_spread_deg`) and the RMS rotation about the axes
    across the tip's worst-determined direction ``weak_axis`` (pointer frame)."""

    pointer_t_tip_mm: np.ndarray
    loc_t_pivot_mm: np.ndarray
    rms_mm: float
    tip_covariance_mm2: np.ndarray
    rotation_deg: float
    axis_rotation_deg: float
    weak_axis: np.ndarray
    poses: int

    @property
    def tip_error_mm(self) -> float:
        """RMS 3-D error of the calibrated tip, ``sqrt(trace(tip_covariance_mm2))`` [mm]: the
        pointer's share of the FLE of a touch (at most: a tip error common to all touches made in
        one orientation is a translation that the registration absorbs)."""
        return math.sqrt(float(np.trace(self.tip_covariance_mm2)))


def rotation_spread_deg(loc_T_pointer) -> float:
    """The largest angle [deg] between any pose's orientation ``(n, 4, 4)`` (or ``(n, 3, 3)``) and
    their mean (Markley's quaternion average)."""
    rot = np.asarray(loc_T_pointer, dtype=float)[..., :3, :3]
    mean = se3.matrix_from_quat(se3.average_quaternions(se3.quat_from_matrix(rot)))
    return float(np.max(se3.rotation_angle_deg(np.swapaxes(mean, -1, -2) @ rot)))


def _check_poses(loc_T_pointer) -> np.ndarray:
    poses = np.asarray(loc_T_pointer, dtype=float)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise RegistrationError(f"loc_T_pointer: expected an (n, 4, 4) array of poses, got shape {poses.shape}")
    try:
        se3.validate_pose(poses, "loc_T_pointer")
    except se3.PoseError as exc:
        raise RegistrationError(str(exc)) from exc
    if len(poses) < MIN_PIVOT_POSES:
        raise RegistrationError(f"pivot calibration needs at least {MIN_PIVOT_POSES} poses, got {len(poses)}: "
                                f"the pointer was not seen long enough")
    return poses


def pivot_fit(loc_T_pointer) -> PivotFit:
    """Pivot calibration with its diagnostics. The tip ``p`` (pointer frame) rests in a divot ``q``
    (localizer) while the pointer pivots, so for every pose ``R_i p + t_i = q``: the linear least
    squares ``[R_i  -I] [p; q] = -t_i`` over all poses. Eliminating q leaves the normal matrix
    ``M = Σ_i (R_i - R̄)ᵀ (R_i - R̄)`` for p; ``sqrt(λ_min(M) / n)`` is the RMS rotation about the
    axes across its eigenvector, the direction in which p is worst determined (for rotations about
    one axis only, that axis: p along it is unobservable). The tip's covariance is
    ``s² [(AᵀA)⁻¹]_pp`` with ``s² = Σ_i |res_i|² / (3n - 6)``.

    Raises :class:`RegistrationError` for bad poses, fewer than :data:`MIN_PIVOT_POSES`, a rotation
    spread below :data:`MIN_PIVOT_ROTATION_DEG`, or an RMS rotation across the weakest direction
    below :data:`MIN_PIVOT_AXIS_DEG`."""
    poses = _check_poses(loc_T_pointer)
    n = len(poses)
    rot, trans = poses[:, :3, :3], poses[:, :3, 3]
    spread = rotation_spread_deg(rot)
    if spread < MIN_PIVOT_ROTATION_DEG:
        raise RegistrationError(f"too little rotation for a pivot calibration: the orientations spread "
                                f"{spread:.1f} deg < {MIN_PIVOT_ROTATION_DEG:g} deg; pivot the pointer further")
    centred = rot - rot.mean(axis=0)
    eig, vecs = np.linalg.eigh(np.einsum("nji,njk->ik", centred, centred))
    axis_deg = math.degrees(math.sqrt(max(float(eig[0]), 0.0) / n))
    weak = vecs[:, 0] * np.sign(vecs[np.argmax(np.abs(vecs[:, 0])), 0])
    if axis_deg < MIN_PIVOT_AXIS_DEG:
        shown = ", ".join(f"{value:.2f}" for value in np.round(weak, 2) + 0.0)      # + 0.0: no "-0.00"
        raise RegistrationError(f"rotation about a single axis only: the tip along pointer axis ({shown}) is "
                                f"unobservable ({axis_deg:.1f} deg RMS about the axes across it < "
                                f"{MIN_PIVOT_AXIS_DEG:g} deg); "
                                f"tilt the pointer in two directions")
    design = np.concatenate([rot, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    solution, *_ = np.linalg.lstsq(design, -trans.reshape(3 * n), rcond=None)
    tip, pivot = solution[:3], solution[3:]
    residual = np.einsum("nij,j->ni", rot, tip) + trans - pivot
    squares = float(np.sum(residual * residual))
    covariance = squares / (3 * n - 6) * np.linalg.inv(design.T @ design)[:3, :3]
    return PivotFit(tip, pivot, math.sqrt(squares / n), covariance, spread, axis_deg, weak, n)


def pivot_calibration(loc_T_pointer) -> tuple[np.ndarray, np.ndarray, float]:
    """``(pointer_t_tip_mm, loc_t_pivot_mm, rms_mm)`` from poses ``loc_T_pointer`` ``(n, 4, 4)`` [mm]
    of a pointer pivoted about a divot: :func:`pivot_fit` without the diagnostics."""
    fit = pivot_fit(loc_T_pointer)
    return fit.pointer_t_tip_mm, fit.loc_t_pivot_mm, fit.rms_mm
