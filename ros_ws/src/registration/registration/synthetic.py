"""Simulated registrations and pivot calibrations with known truth, and the Monte Carlo studies
that validate :mod:`registration.solvers` and :mod:`registration.tre` against it (numpy only,
no ROS). ``scripts/ros python -m registration.synthetic`` prints the figures that
docs/registration.md quotes; the package's tests assert them.

The head is a sphere of :data:`HEAD_RADIUS_MM` about the image origin, +z up; fiducials sit on its
upper part (elevations :data:`FIDUCIAL_ELEVATION_DEG` and more), at least
:data:`FIDUCIAL_MIN_GAP_MM` apart. Localisation errors are isotropic Gaussians, the stated FLE
split at random between the images and the touches. The pointer carries four markers
(:data:`POINTER_MARKERS_MM`, its DRF) and its tip at :data:`POINTER_TIP_MM`; the tracker adds
:data:`MARKER_NOISE_MM` (x, y, z of the localizer, z the viewing axis) to every marker and fits
the pose, as a marker tracker does.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from registration import solvers, tre
from targeting_core import se3

__all__ = ["HEAD_RADIUS_MM", "FIDUCIAL_ELEVATION_DEG", "FIDUCIAL_MIN_GAP_MM", "POINTER_MARKERS_MM",
           "POINTER_TIP_MM", "MARKER_NOISE_MM", "DIVOT_LOC_MM", "head_fiducials", "head_targets_mm",
           "random_pose", "localised", "TreStudy", "tre_study", "pivot_motion", "measured_poses",
           "PivotStudy", "pivot_study", "OutlierStudy", "outlier_study", "main"]

HEAD_RADIUS_MM = 90.0
FIDUCIAL_ELEVATION_DEG = 15.0
"""Fiducials lie at this elevation over the head's equator or higher (the scalp a surgeon reaches)."""
FIDUCIAL_MIN_GAP_MM = 20.0
POINTER_MARKERS_MM = np.array([[0.0, 62.0, 0.0], [48.0, 18.0, 0.0], [-9.0, -41.0, 0.0], [-44.0, 25.0, 0.0]])
"""The pointer DRF's markers in its frame [mm] (a planar, non-symmetric layout; normal +z)."""
POINTER_TIP_MM = np.array([4.0, -18.0, -165.0])
"""The true tip in the pointer frame [mm]: the shaft runs away from the marker plane."""
MARKER_NOISE_MM = np.array([0.1, 0.1, 0.15])
"""RMS marker noise per localizer axis [mm] (lateral, lateral, depth), as tracker_sim's default."""
DIVOT_LOC_MM = np.array([40.0, 120.0, 1900.0])
"""The divot in the localizer frame [mm], ~1.9 m in front of the tracker."""


def head_fiducials(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` fiducials ``(count, 3)`` [mm] uniform on the head's upper cap, pairwise at least
    :data:`FIDUCIAL_MIN_GAP_MM` apart (redrawn until they are)."""
    low = math.sin(math.radians(FIDUCIAL_ELEVATION_DEG))
    while True:
        z = rng.uniform(low, 1.0, count)
        phi = rng.uniform(0.0, 2.0 * math.pi, count)
        ring = np.sqrt(1.0 - z * z)
        points = HEAD_RADIUS_MM * np.stack([ring * np.cos(phi), ring * np.sin(phi), z], axis=1)
        gaps = np.linalg.norm(points[:, None] - points[None], axis=-1) + np.diag(np.full(count, np.inf))
        if gaps.min() >= FIDUCIAL_MIN_GAP_MM:
            return points


def head_targets_mm() -> np.ndarray:
    """Points across the head [mm] ``(15, 3)``: the centre (90 mm deep), six at 40 mm from it (50 mm
    deep) along ±x, ±y, ±z, and eight 10 mm under the scalp, four round the equator and two each
    45° above and below it (the lower ones far from every fiducial)."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    ring = [(math.cos(a), math.sin(a), 0.0) for a in np.arange(4) * math.pi / 2 + math.pi / 4]
    s = math.sqrt(0.5)
    tilted = [(s, 0.0, s), (-s, 0.0, s), (0.0, s, -s), (0.0, -s, -s)]
    return np.vstack([np.zeros((1, 3)), 40.0 * axes, 80.0 * np.array(ring + tilted)])


def random_pose(rng: np.random.Generator, translation_mm: float = 300.0) -> np.ndarray:
    """A uniformly random rotation with a translation of up to ``translation_mm`` per axis."""
    quat = rng.normal(size=4)
    return se3.make_pose(se3.matrix_from_quat(quat / np.linalg.norm(quat)),
                         rng.uniform(-translation_mm, translation_mm, 3))


def localised(rng: np.random.Generator, points_mm: np.ndarray, fle_mm, shape=()) -> np.ndarray:
    """``points_mm`` plus isotropic Gaussian errors of RMS 3-D magnitude ``fle_mm``, ``shape + points.shape``."""
    points = np.asarray(points_mm, dtype=float)
    return points + rng.normal(size=tuple(shape) + points.shape) * (np.asarray(fle_mm)[..., None, None] / math.sqrt(3))


# ------------------------------------------------------------------------------ TRE

@dataclasses.dataclass(frozen=True)
class TreStudy:
    """Per configuration (rows) and target point (columns): ``ratio`` = true RMS TRE over the
    draws / :func:`tre.predicted_tre_mm`; ``coverage`` the share of draws with |TRE| within the
    bound at ``confidence``, ``lateral_coverage`` the same across a random axis per point, and
    ``total_coverage`` the total target error (lateral TRE plus a targeting error drawn as the
    isotropic Gaussian of a random bound) within :func:`tre.total_target_error_bound_mm`."""

    ratio: np.ndarray
    coverage: float
    lateral_coverage: float
    total_coverage: float
    registrations: int
    confidence: float


def _draws(rng, fiducials, fle, draws):
    """The TRE ``inv(patient_T_image) @ patient_T_image_hat @ r - r`` ``(draws, P, 3)`` at the
    :func:`head_targets_mm` of ``draws`` registrations of freshly localised copies of ``fiducials``."""
    patient_T_image = random_pose(rng)
    share = rng.uniform(0.0, 1.0)
    image = localised(rng, fiducials, fle * math.sqrt(share), (draws,))
    patient = localised(rng, se3.transform_points(patient_T_image, fiducials), fle * math.sqrt(1.0 - share), (draws,))
    estimate = solvers.fit_rigid(image, patient)
    targets = head_targets_mm()
    placed = se3.transform_points(se3.inverse(patient_T_image) @ estimate,
                                  np.broadcast_to(targets, (draws,) + targets.shape))
    return placed - targets


def tre_study(seed: int = 7, configurations: int = 200, draws: int = 500, confidence: float = 0.95) -> TreStudy:
    """``configurations`` random fiducial sets (6-10 fiducials, FLE uniform in 0.2-0.5 mm), each
    registered ``draws`` times with fresh localisation errors; the TRE at :func:`head_targets_mm`."""
    rng = np.random.default_rng(seed)
    targets = head_targets_mm()
    ratios, inside, inside_lateral, inside_total = [], 0, 0, 0
    for _ in range(configurations):
        fiducials = head_fiducials(rng, int(rng.integers(6, 11)))
        fle = rng.uniform(0.2, 0.5)
        errors = _draws(rng, fiducials, fle, draws)                                  # (draws, P, 3)
        true_rms = np.sqrt(np.mean(np.sum(errors ** 2, axis=-1), axis=0))
        ratios.append(true_rms / tre.predicted_tre_mm(fiducials, fle, targets))
        inside += int(np.sum(np.linalg.norm(errors, axis=-1) <= tre.tre_bound_mm(fiducials, fle, targets, confidence)))
        axes = rng.normal(size=targets.shape)
        basis = tre.lateral_basis(axes)                                               # (P, 2, 3)
        lateral = np.einsum("pij,dpj->dpi", basis, errors)                            # (draws, P, 2)
        bound = tre.lateral_tre_bound_mm(fiducials, fle, targets, axes, confidence)
        inside_lateral += int(np.sum(np.linalg.norm(lateral, axis=-1) <= bound))
        point = int(rng.integers(len(targets)))
        targeting_bound = rng.uniform(0.1, 0.6)
        sigma = tre.targeting_sigma_mm(targeting_bound, confidence)
        total = lateral[:, point] + rng.normal(size=(draws, 2)) * sigma
        total_bound = tre.total_target_error_bound_mm(fiducials, fle, targets[point], axes[point], targeting_bound,
                                                      confidence)
        inside_total += int(np.sum(np.linalg.norm(total, axis=-1) <= total_bound))
    samples = configurations * draws
    return TreStudy(np.array(ratios), inside / (samples * len(targets)), inside_lateral / (samples * len(targets)),
                    inside_total / samples, samples, confidence)


# ------------------------------------------------------------------------------ pivot calibration

def pivot_motion(rng: np.random.Generator, count: int = 200, cone_deg: float = 25.0, spin_deg: float = 10.0,
                 single_axis: bool = False) -> np.ndarray:
    """True poses ``loc_T_pointer`` ``(count, 4, 4)`` [mm] with the tip in :data:`DIVOT_LOC_MM`: the
    markers face the tracker and the shaft tilts up to ``cone_deg`` in any direction (area-uniform
    over the cone) with a roll of up to ``spin_deg`` about it. ``single_axis``: instead, the
    pointer turns by up to ``cone_deg`` about the localizer's y axis through the divot only."""
    loc_R_pointer = se3.axis_angle_rotation([1.0, 0.0, 0.0], math.pi)        # pointer z towards the tracker
    if single_axis:
        angle = np.radians(rng.uniform(-cone_deg, cone_deg, count))
        rot = se3.axis_angle_rotation(np.array([0.0, 1.0, 0.0]), angle) @ loc_R_pointer
    else:
        tilt = np.radians(cone_deg) * np.sqrt(rng.uniform(0.0, 1.0, count))
        azimuth = rng.uniform(0.0, 2.0 * math.pi, count)
        tilt_axis = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(count)], axis=1)
        spin = np.radians(rng.uniform(-spin_deg, spin_deg, count))
        rot = (loc_R_pointer @ se3.so3_exp(tilt_axis * tilt[:, None])
               @ se3.axis_angle_rotation(np.array([0.0, 0.0, 1.0]), spin))
    return se3.make_pose(rot, DIVOT_LOC_MM - rot @ POINTER_TIP_MM)


def measured_poses(rng: np.random.Generator, loc_T_pointer: np.ndarray, noise_mm=MARKER_NOISE_MM) -> np.ndarray:
    """The tracker's poses of the pointer: its markers with Gaussian noise (RMS ``noise_mm`` per
    localizer axis) and the least squares fit of the marker model to them."""
    markers = se3.transform_points(loc_T_pointer, np.broadcast_to(POINTER_MARKERS_MM, (len(loc_T_pointer), 4, 3)))
    noisy = markers + rng.normal(size=markers.shape) * np.asarray(noise_mm, dtype=float)
    return solvers.fit_rigid(np.broadcast_to(POINTER_MARKERS_MM, noisy.shape), noisy)


@dataclasses.dataclass(frozen=True)
class PivotStudy:
    """Per trial: the tip error |p̂ - p| [mm], the fit's RMS residual [mm] and its squared Mahalanobis
    tip error under its own covariance (χ²_3 if the covariance is right); and the pose noise."""

    tip_error_mm: np.ndarray
    rms_mm: np.ndarray
    tip_mahalanobis2: np.ndarray
    position_noise_mm: float
    orientation_noise_deg: float


def pivot_study(seed: int = 11, trials: int = 200, count: int = 200, cone_deg: float = 25.0) -> PivotStudy:
    """``trials`` pivot calibrations of ``count`` poses each at the default noise."""
    rng = np.random.default_rng(seed)
    errors, rms, mahalanobis, position, orientation = [], [], [], [], []
    for _ in range(trials):
        truth = pivot_motion(rng, count, cone_deg)
        measured = measured_poses(rng, truth)
        fit = solvers.pivot_fit(measured)
        delta = fit.pointer_t_tip_mm - POINTER_TIP_MM
        errors.append(float(np.linalg.norm(delta)))
        rms.append(fit.rms_mm)
        mahalanobis.append(float(delta @ np.linalg.solve(fit.tip_covariance_mm2, delta)))
        twist = se3.se3_log(se3.inverse(truth) @ measured)
        position.append(np.mean(np.sum((measured[:, :3, 3] - truth[:, :3, 3]) ** 2, axis=1)))
        orientation.append(np.mean(np.sum(twist[:, 3:] ** 2, axis=1)))
    return PivotStudy(np.array(errors), np.array(rms), np.array(mahalanobis),
                      math.sqrt(float(np.mean(position))), math.degrees(math.sqrt(float(np.mean(orientation)))))


# ------------------------------------------------------------------------------ outliers

@dataclasses.dataclass(frozen=True)
class OutlierStudy:
    """Of ``trials`` sets with one fiducial mis-touched by ``mistouch_mm`` (tangent to the head),
    the share whose outlier is named correctly, ``named``; of as many good sets, the share called
    clean, ``clean``; ``wrong``: the share of bad sets naming another fiducial."""

    named: float
    wrong: float
    clean: float
    trials: int
    mistouch_mm: float
    false_alarm: float


def outlier_study(seed: int = 13, trials: int = 1000, mistouch_mm: float = 3.0,
                  false_alarm: float = solvers.DEFAULT_FALSE_ALARM) -> OutlierStudy:
    """Random sets (6-10 fiducials, FLE 0.2-0.5 mm stated and true), with and without a mis-touch."""
    rng = np.random.default_rng(seed)
    named = wrong = clean = 0
    for _ in range(trials):
        for faulty in (True, False):
            fiducials = head_fiducials(rng, int(rng.integers(6, 11)))
            fle = rng.uniform(0.2, 0.5)
            names = [f"F{i + 1}" for i in range(len(fiducials))]
            patient_T_image = random_pose(rng)
            touched = fiducials.copy()
            bad = int(rng.integers(len(fiducials)))
            if faulty:
                normal = fiducials[bad] / np.linalg.norm(fiducials[bad])
                tangent = np.cross(normal, rng.normal(size=3))
                touched[bad] += mistouch_mm * tangent / np.linalg.norm(tangent)
            share = rng.uniform(0.0, 1.0)
            image = localised(rng, fiducials, fle * math.sqrt(share))
            patient = localised(rng, se3.transform_points(patient_T_image, touched), fle * math.sqrt(1.0 - share))
            found = solvers.outlier_test(names, image, patient, fle, false_alarm).outlier
            if faulty:
                named += found == names[bad]
                wrong += found is not None and found != names[bad]
            else:
                clean += found is None
    return OutlierStudy(named / trials, wrong / trials, clean / trials, trials, mistouch_mm, false_alarm)


def main() -> None:
    """Print the Monte Carlo figures of docs/registration.md."""
    study = tre_study()
    ratio = study.ratio
    print(f"TRE: {study.registrations} registrations ({len(ratio)} fiducial sets x {study.registrations // len(ratio)}"
          f" draws), {ratio.shape[1]} points each")
    print(f"  true / predicted RMS TRE per set and point: min {ratio.min():.3f}, median {np.median(ratio):.3f}, "
          f"max {ratio.max():.3f}; worst |ratio - 1| {np.max(np.abs(ratio - 1.0)):.3f}")
    print(f"  |TRE| within its {study.confidence:.0%} bound: {study.coverage:.4f}; across an axis: "
          f"{study.lateral_coverage:.4f}; total target error within its bound: {study.total_coverage:.4f}")
    pivot = pivot_study()
    print(f"pivot: {len(pivot.tip_error_mm)} calibrations of 200 poses, cone 25 deg; pose noise "
          f"{pivot.position_noise_mm:.3f} mm / {pivot.orientation_noise_deg:.3f} deg RMS (3-D)")
    print(f"  tip error: RMS {math.sqrt(np.mean(pivot.tip_error_mm ** 2)):.3f} mm, "
          f"max {pivot.tip_error_mm.max():.3f} mm, beyond 0.3 mm {np.mean(pivot.tip_error_mm > 0.3):.3f}; "
          f"fit RMS {np.mean(pivot.rms_mm):.3f} mm; mean Mahalanobis² {np.mean(pivot.tip_mahalanobis2):.2f} "
          f"(3 expected)")
    outliers = outlier_study()
    print(f"outliers: {outliers.trials} sets each way, mis-touch {outliers.mistouch_mm:g} mm, false alarm "
          f"{outliers.false_alarm:g}: named {outliers.named:.3f}, wrong name {outliers.wrong:.3f}, "
          f"good sets clean {outliers.clean:.3f}")


if __name__ == "__main__":
    main()
