"""What the /registration node decides from tracker frames, and the session it keeps (no ROS).

* :func:`pair_by_stamp` pairs pointer and patient-DRF frames of the same tracker frame;
  :func:`tip_positions_mm` puts the pointer's tip into ``patient_drf``:
  ``patient_t_tip = inv(loc_T_patient) @ loc_T_pointer @ pointer_t_tip``.
* :func:`average_touch` turns a window of tip positions into one :class:`Touch`: frames of the
  settling hand dropped, the pointer's stillness checked, the mean and its uncertainty.
* :class:`Session` holds the pointer's tip (:class:`PointerTip`) and the touched fiducials by
  name, and registers them to their image places (:meth:`Session.register`).

The FLE the registration states (``Registration.fle_mm``, the RMS magnitude of the combined
3-D fiducial localisation error that the TRE model of :mod:`registration.solvers` assumes) adds
the independent errors of the two localisations of each fiducial, on the images and by touch::

    fle² = image_fle² + tip_error² + mean_i(touch_error_i²)

``tip_error²`` is E|δ|² of the pointer's tip in the pointer frame (the pivot fit's covariance
trace, or the stated error of a tip given as a parameter): the pointer meets each fiducial at
its own orientation R_i, so R_i δ varies from fiducial to fiducial like a localisation error.
``touch_error_i²`` is E|mean − true|² of touch i's averaged tip (:func:`average_touch`).
Poses here carry millimetres (``to_mm``), as the solvers take them.
"""

from __future__ import annotations

import array
import dataclasses
import math

import numpy as np

from registration import solvers
from registration.solvers import RegistrationError
from targeting_core import se3

__all__ = ["PointerTip", "Registration", "Session", "Touch", "TrackerNoise", "average_touch", "combined_fle_mm",
           "pair_by_stamp", "scatter_variance_of_mean_mm2", "tip_frame_variance_mm2", "tip_from_parameter",
           "tip_positions_mm", "to_mm"]

SCATTER_BATCHES = 4
"""Batches a touch's window is cut into to estimate its mean's error from the scatter."""


def to_mm(a_T_b: np.ndarray) -> np.ndarray:
    """Poses ``(..., 4, 4)`` in metres as the same poses in millimetres."""
    scaled = np.array(a_T_b, dtype=float)
    scaled[..., :3, 3] *= 1e3
    return scaled


def pair_by_stamp(first: list[tuple[float, np.ndarray]], second: list[tuple[float, np.ndarray]],
                  tolerance_s: float = 1e-4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames of two bodies measured in the same tracker frame (stamps within ``tolerance_s``):
    ``(stamps, first poses, second poses)`` in the order of ``first``."""
    second_by_stamp = {round(t / tolerance_s): pose for t, pose in second}
    stamps, first_poses, second_poses = [], [], []
    for t, pose in first:
        match = second_by_stamp.get(round(t / tolerance_s))
        if match is not None:
            stamps.append(t)
            first_poses.append(pose)
            second_poses.append(match)
    return (np.array(stamps, dtype=float), np.array(first_poses, dtype=float).reshape(-1, 4, 4),
            np.array(second_poses, dtype=float).reshape(-1, 4, 4))


def tip_positions_mm(loc_T_patient_mm: np.ndarray, loc_T_pointer_mm: np.ndarray,
                     pointer_t_tip_mm: np.ndarray) -> np.ndarray:
    """The tip in ``patient_drf`` per frame, ``(n, 3)`` [mm]:
    ``inv(loc_T_patient) @ loc_T_pointer @ pointer_t_tip``."""
    patient_T_pointer = se3.inverse(np.asarray(loc_T_patient_mm, dtype=float)) @ np.asarray(loc_T_pointer_mm, float)
    return patient_T_pointer[..., :3, :3] @ np.asarray(pointer_t_tip_mm, dtype=float) + patient_T_pointer[..., :3, 3]


def _point_variance_m2(covariance: np.ndarray, point_m: np.ndarray) -> float:
    """E|δp|² of a point ``p`` fixed in a body whose pose error is the twist ``(v, ω)`` of
    ``covariance`` in the body frame: ``δp = v + ω × p = J ξ``, ``J = [I, -[p]×]``, so
    ``E|δp|² = tr(J Σ Jᵀ)``."""
    jacobian = np.hstack([np.eye(3), -se3.skew(np.asarray(point_m, dtype=float))])
    return float(np.trace(jacobian @ np.asarray(covariance, dtype=float).reshape(6, 6) @ jacobian.T))


def tip_frame_variance_mm2(pointer_covariance: np.ndarray, patient_covariance: np.ndarray,
                           pointer_t_tip_mm: np.ndarray, patient_t_tip_mm: np.ndarray) -> float:
    """E|δ|² of one frame's tip in ``patient_drf`` [mm²] from the tracker's stated per-frame pose
    covariances (6x6, twist ``(v [m], ω [rad])`` in each DRF's own frame): the pointer's error
    moves the tip as a point of the pointer, the patient DRF's error moves the frame it is
    expressed in (the tip as a point of ``patient_drf``, sign aside); independent, so the
    variances add (rotation does not change a trace)."""
    return 1e6 * (_point_variance_m2(pointer_covariance, np.asarray(pointer_t_tip_mm, float) * 1e-3)
                  + _point_variance_m2(patient_covariance, np.asarray(patient_t_tip_mm, float) * 1e-3))


@dataclasses.dataclass(frozen=True)
class PointerTip:
    """The pointer's tip in the pointer frame and E|error|² of it [mm²], with where it came from."""

    pointer_t_tip_mm: np.ndarray
    variance_mm2: float
    source: str


def tip_from_parameter(values, error_mm: float) -> PointerTip | None:
    """The tip a parameter states (``pointer_tip_mm``: [] for none, or x y z [mm]; a list, tuple
    or array as rclpy gives it) with RMS 3-D error ``error_mm``; ValueError naming what is wrong."""
    items = list(values) if isinstance(values, (list, tuple, array.array)) else None
    if items == []:
        return None
    if items is None or len(items) != 3 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in items):
        raise ValueError(f"pointer_tip_mm must be [] or 3 finite numbers x y z [mm], got "
                         f"{values if items is None else items!r}")
    return PointerTip(np.array(items, dtype=float), float(error_mm) ** 2, "parameter pointer_tip_mm")


@dataclasses.dataclass(frozen=True)
class Touch:
    """One fiducial touched: the tip's mean place in ``patient_drf`` over the window."""

    name: str
    patient_mm: np.ndarray
    spread_mm: float
    """RMS distance of the frames' tips from their mean [mm]."""
    frames: int
    variance_mm2: float
    """E|mean − true|² of the averaged tip [mm²] (:func:`average_touch`)."""
    motion_mm: float = 0.0
    """The tip's RMS spread beyond the tracker's stated noise [mm] (the hand's tremor, a slip)."""


def scatter_variance_of_mean_mm2(tips_mm: np.ndarray, batches: int = SCATTER_BATCHES) -> float:
    """E|mean − true|² of the mean of a window of tips ``(n, 3)`` [mm], by batch means: the window
    cut into ``k = batches`` consecutive batches with means ``m_j``,
    ``E|mean − true|² ≈ Σ_j |m_j − m̄|² / (k (k − 1))``. Model-free: right for white noise, and for
    a hand's tremor whatever its spectrum (an oscillation of a few Hz averages out within a batch,
    which an AR(1) model would take for a slow drift and overstate a hundredfold); low for noise
    correlated over a good part of a batch (0.6 of the truth for AR(1) noise of lag-1 correlation
    0.9 in batches of 25 frames). 0 for fewer than two frames per batch."""
    tips = np.asarray(tips_mm, dtype=float).reshape(-1, 3)
    per_batch = len(tips) // batches
    if per_batch < 2:
        return 0.0
    means = tips[len(tips) - per_batch * batches:].reshape(batches, per_batch, 3).mean(axis=1)
    return float(np.sum((means - means.mean(axis=0)) ** 2)) / (batches * (batches - 1))


@dataclasses.dataclass(frozen=True)
class TrackerNoise:
    """What the tracker states about a touch's window: E|δ|² of one frame's tip [mm²] and the
    averaging factor ``Var(mean of the window) / Var(one frame)`` (1/n for white noise; more
    when part of the noise drifts, :meth:`targeting_core.measurement.FrameNoise.variance_factor`)."""

    frame_variance_mm2: float = 0.0
    mean_factor: float = 0.0

    @property
    def variance_of_mean_mm2(self) -> float:
        return self.frame_variance_mm2 * self.mean_factor


def average_touch(name: str, patient_t_tips_mm: np.ndarray, still_spread_mm: float, min_frames: int,
                  tracker: TrackerNoise = TrackerNoise()) -> Touch:
    """The mean tip of a window of frames ``(n, 3)`` [mm] in ``patient_drf`` as one touch.

    Refused (RegistrationError) with fewer than ``min_frames`` frames, or when the pointer was
    not still: the tip's motion, its RMS distance from the mean beyond the tracker's own noise
    (``sqrt(max(spread² − tracker.frame_variance_mm2, 0))``), above ``still_spread_mm``. The
    mean's error ``E|mean − true|²`` is the larger of the tracker's figure for the window
    (:attr:`TrackerNoise.variance_of_mean_mm2`, which counts the noise's drift) and the frames'
    own scatter (the hand's tremor, which the tracker does not know of:
    :func:`scatter_variance_of_mean_mm2`)."""
    tips = np.asarray(patient_t_tips_mm, dtype=float).reshape(-1, 3)
    if len(tips) < min_frames:
        raise RegistrationError(f"touch {name}: only {len(tips)} tracker frames saw both the pointer and the "
                                f"patient DRF, {min_frames} needed")
    if not np.all(np.isfinite(tips)):
        raise RegistrationError(f"touch {name}: the tip positions contain NaN or infinite values")
    mean = tips.mean(axis=0)
    spread_mm = float(np.sqrt(np.mean(np.sum((tips - mean) ** 2, axis=1))))
    motion_mm = math.sqrt(max(spread_mm ** 2 - tracker.frame_variance_mm2, 0.0))
    if motion_mm > still_spread_mm:
        raise RegistrationError(
            f"touch {name}: the pointer is not still (tip spread {spread_mm:.3f} mm RMS over {len(tips)} frames, "
            f"{motion_mm:.3f} mm beyond the tracker's noise of {math.sqrt(tracker.frame_variance_mm2):.3f} mm: more "
            f"than still_spread_mm {still_spread_mm:g})")
    variance = max(tracker.variance_of_mean_mm2, scatter_variance_of_mean_mm2(tips))
    return Touch(name, mean, spread_mm, len(tips), variance, motion_mm)


def combined_fle_mm(image_fle_mm: float, tip: PointerTip, touches: list[Touch]) -> float:
    """``sqrt(image_fle² + tip_error² + mean_i(touch_error_i²))`` (the module docstring)."""
    touch_mm2 = float(np.mean([t.variance_mm2 for t in touches])) if touches else 0.0
    return math.sqrt(image_fle_mm ** 2 + tip.variance_mm2 + touch_mm2)


@dataclasses.dataclass(frozen=True)
class Registration:
    """A computed registration: ``patient_T_image`` (4x4, mm) and what it was made of."""

    names: tuple[str, ...]
    image_mm: np.ndarray
    patient_mm: np.ndarray
    patient_T_image: np.ndarray
    fre_mm: float
    residuals_mm: np.ndarray
    fle_mm: float
    fle_from_fre_mm: float
    outlier: str
    """The fiducial called an outlier; '' when the set is clean."""
    message: str
    pointer_t_tip_mm: np.ndarray

    def summary(self) -> str:
        worst = int(np.argmax(self.residuals_mm))
        return (f"FRE {self.fre_mm:.3f} mm over {len(self.names)} fiducials (largest residual "
                f"{self.residuals_mm[worst]:.3f} mm at {self.names[worst]}), FLE {self.fle_mm:.3f} mm; {self.message}")


def _image_points(names, image_mm, image_fle_mm) -> tuple[tuple[str, ...], np.ndarray]:
    """The request's names and image points ``(n, 3)``, or RegistrationError saying what is wrong."""
    names = tuple(str(n).strip() for n in names)
    if len(names) < 3:
        raise RegistrationError(f"{len(names)} fiducial(s) given: a rigid registration needs at least 3")
    if any(not n for n in names):
        raise RegistrationError("a fiducial name is empty")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise RegistrationError(f"fiducial name(s) given twice: {', '.join(repeated)}")
    flat = np.asarray(image_mm, dtype=float).ravel()
    if flat.size != 3 * len(names):
        raise RegistrationError(f"image_mm holds {flat.size} values for {len(names)} fiducials: 3 per fiducial "
                                f"(x y z) needed, {3 * len(names)}")
    bad = [names[i] for i in np.flatnonzero(~np.all(np.isfinite(flat.reshape(-1, 3)), axis=1))]
    if bad:
        raise RegistrationError(f"image place of {', '.join(bad)} is not finite (NaN or infinite)")
    if not (math.isfinite(image_fle_mm) and image_fle_mm >= 0.0):
        raise RegistrationError(f"image_fle_mm must be finite and >= 0, got {image_fle_mm}")
    return names, flat.reshape(-1, 3)


class Session:
    """The registration session: the pointer's tip and the fiducials touched with it, by name.

    A new tip drops the touches made with the old one (their places used the old tip).
    Not thread-safe: the node holds a lock around it."""

    def __init__(self, tip: PointerTip | None = None) -> None:
        self.tip = tip
        self.touches: dict[str, Touch] = {}

    def set_tip(self, tip: PointerTip) -> list[str]:
        """Make ``tip`` the pointer's; returns the names of the touches dropped."""
        dropped = sorted(self.touches)
        self.tip, self.touches = tip, {}
        return dropped

    def store(self, touch: Touch) -> bool:
        """Keep ``touch`` under its name; True when it replaced an earlier touch."""
        replaced = touch.name in self.touches
        self.touches[touch.name] = touch
        return replaced

    def register(self, names, image_mm, image_fle_mm: float,
                 false_alarm: float = solvers.DEFAULT_FALSE_ALARM) -> Registration:
        """Pair the request's fiducials by name with their touches, register, test for an outlier
        (:func:`registration.solvers.outlier_test` at ``false_alarm`` against the combined FLE).

        ``image_mm`` are 3n values (x y z per fiducial, the order of ``names``); RegistrationError
        names what is wrong (too few, repeated or untouched names, shapes, NaN, a degenerate set)."""
        if self.tip is None:
            raise RegistrationError("the pointer is not calibrated yet: nothing can have been touched")
        names, image = _image_points(names, image_mm, image_fle_mm)
        untouched = [n for n in names if n not in self.touches]
        if untouched:
            touched = ", ".join(sorted(self.touches)) or "none"
            raise RegistrationError(f"not touched: {', '.join(untouched)} (touched: {touched})")
        touches = [self.touches[n] for n in names]
        patient = np.array([t.patient_mm for t in touches])
        patient_T_image, fre_mm = solvers.register_paired_points(image, patient)
        fle_mm = combined_fle_mm(image_fle_mm, self.tip, touches)
        test = solvers.outlier_test(names, image, patient, fle_mm, false_alarm)
        return Registration(names, image, patient, patient_T_image, float(fre_mm),
                            solvers.fiducial_residuals_mm(patient_T_image, image, patient), fle_mm,
                            solvers.fle_from_fre_mm(fre_mm, len(names)), test.outlier or "", test.message,
                            np.array(self.tip.pointer_t_tip_mm, dtype=float))
