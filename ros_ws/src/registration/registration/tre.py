"""Target registration error of a paired-point rigid registration, and its bounds (no ROS).

Model (Fitzpatrick, West & Maurer 1998; Fitzpatrick & West 2001): N fiducials ``x_i`` (image
space, mm) are localised with independent, zero-mean, isotropic errors of the same RMS 3-D
magnitude FLE on both sides (image and patient errors add: ``FLE² = FLE_image² + FLE_patient²``)
and registered by rigid least squares. To first order the TRE at a point r -- where the
registration puts r minus where r truly is, in image axes -- is Gaussian with zero mean and
covariance ::

    Σ(r) = σ² (I / N + [r̃]× Λ⁻¹ [r̃]×ᵀ),   σ² = FLE² / 3,   r̃ = r - x̄,
    Λ = Σ_i [x̃_i]×ᵀ [x̃_i]× = Σ_i (|x̃_i|² I - x̃_i x̃_iᵀ),   x̃_i = x_i - x̄,

the translation error (σ²/N) I and the rotation error σ² Λ⁻¹ about the centroid being
uncorrelated because the fiducials are centred (:func:`tre_jacobian` is the linear map behind
it). Its trace is FWM 1998's expected squared TRE (:func:`predicted_tre_mm`) ::

    <TRE²(r)> ≈ (<FLE²> / N) (1 + (1/3) Σ_k d_k² / f_k²),

``d_k`` the distance of r from the k-th principal axis of the fiducials and ``f_k`` the RMS
distance of the fiducials from that axis.

Bounds are quantiles of the norm of a zero-mean Gaussian (:func:`norm_quantile`): ``|e|²`` is
the generalized chi-square ``Σ_j λ_j z_j²`` (λ_j the covariance's eigenvalues), whose CDF is
one smooth integral over an angle (the smallest eigenvalue's term integrated out in closed form)
inverted by safeguarded Newton. A guide tube on a planned line suffers the lateral part only:
the target's distance from the guide axis is the TRE's component across the axis
(:func:`lateral_tre_bound_mm`); :func:`total_target_error_bound_mm` adds the robot's targeting
error to it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special, stats

from registration.errors import RegistrationError
from targeting_core import se3

__all__ = [
    "MIN_FIDUCIALS", "MAX_FIDUCIALS", "MIN_SEPARATION_MM", "COLLINEAR_RATIO", "check_fiducials", "check_fle_mm",
    "predicted_tre_mm", "tre_jacobian", "tre_covariance_mm2", "norm_quantile", "tre_bound_mm",
    "lateral_basis", "lateral_tre_covariance_mm2", "lateral_tre_bound_mm", "targeting_sigma_mm",
    "total_target_error_bound_mm",
]

MIN_FIDUCIALS = 3
MAX_FIDUCIALS = 1000
"""Most fiducials one registration takes (a real one has 4-12; the pairwise check is O(N²))."""
MIN_SEPARATION_MM = 1.0
"""Two fiducials closer than this are one fiducial given twice (a duplicated markup or touch)."""
COLLINEAR_RATIO = 0.01
"""Fiducials whose second principal RMS extent is below this share of the first lie on a line:
the rotation about that line is undetermined."""
_AZIMUTHS = 96
_CHUNK = 2048


# ------------------------------------------------------------------------------ checks

def _as_points(points_mm, name: str) -> np.ndarray:
    points = np.asarray(points_mm, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise RegistrationError(f"{name}: expected an (n, 3) array of points, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        rows = sorted(set(np.argwhere(~np.isfinite(points))[:, 0].tolist()))
        raise RegistrationError(f"{name}: NaN or infinite coordinates at point(s) {rows[:10]}")
    return points


def check_fiducials(points_mm, name: str = "fiducials") -> np.ndarray:
    """``points_mm`` as an ``(n, 3)`` float array, or :class:`RegistrationError` naming what is wrong:
    the shape, fewer than :data:`MIN_FIDUCIALS` or more than :data:`MAX_FIDUCIALS` points, NaN or
    infinity, two points closer than :data:`MIN_SEPARATION_MM` (coincident), or all points on a
    line (second principal RMS extent below :data:`COLLINEAR_RATIO` of the first)."""
    points = _as_points(points_mm, name)
    n = len(points)
    if not MIN_FIDUCIALS <= n <= MAX_FIDUCIALS:
        raise RegistrationError(f"{name}: need {MIN_FIDUCIALS} to {MAX_FIDUCIALS} points, got {n}")
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1) + np.diag(np.full(n, np.inf))
    i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    if gaps[i, j] < MIN_SEPARATION_MM:
        raise RegistrationError(f"{name}: points {min(i, j)} and {max(i, j)} coincide ({gaps[i, j]:.3f} mm apart; "
                                f"fiducials must be >= {MIN_SEPARATION_MM:g} mm apart)")
    extent = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) / math.sqrt(n)
    if extent[1] < COLLINEAR_RATIO * extent[0]:
        raise RegistrationError(f"{name}: points are collinear (RMS {extent[1]:.3f} mm off their line over "
                                f"{extent[0]:.1f} mm along it): the rotation about the line is undetermined")
    return points


def check_fle_mm(fle_mm: float) -> float:
    """``fle_mm`` as a float, or :class:`RegistrationError` unless finite and >= 0."""
    fle = float(fle_mm)
    if not math.isfinite(fle) or fle < 0.0:
        raise RegistrationError(f"fle_mm must be finite and >= 0, got {fle_mm}")
    return fle


def _check_confidence(confidence: float) -> float:
    c = float(confidence)
    if not 0.0 < c < 1.0:
        raise RegistrationError(f"confidence must be in (0, 1), got {confidence}")
    return c


def _query_points(points_mm) -> np.ndarray:
    points = np.asarray(points_mm, dtype=float)
    if points.shape[-1:] != (3,):
        raise RegistrationError(f"points_mm: expected shape (..., 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise RegistrationError("points_mm: NaN or infinite coordinates")
    return points


# ------------------------------------------------------------------------------ the TRE model

def predicted_tre_mm(image_fiducials_mm, fle_mm: float, points_mm) -> np.ndarray:
    """Predicted RMS TRE [mm] at ``points_mm`` ``(..., 3)`` (image, mm) of a registration on
    ``image_fiducials_mm`` ``(N, 3)`` with RMS 3-D FLE ``fle_mm`` (Fitzpatrick, West & Maurer 1998) ::

        TRE_rms(r) = sqrt( (FLE² / N) (1 + (1/3) Σ_{k=1..3} d_k² / f_k²) ),

    d_k the distance of r from principal axis k of the fiducials (through their centroid) and
    f_k the fiducials' RMS distance from that axis. Returns shape ``points.shape[:-1]``."""
    fiducials = check_fiducials(image_fiducials_mm, "image_fiducials_mm")
    fle = check_fle_mm(fle_mm)
    points = _query_points(points_mm)
    n = len(fiducials)
    centroid = fiducials.mean(axis=0)
    centred = fiducials - centroid
    _, axes = np.linalg.eigh(centred.T @ centred)           # columns: principal axes
    along_fid = centred @ axes                                # (N, 3) coordinates on the axes
    f2 = (np.sum(along_fid ** 2, axis=1, keepdims=True) - along_fid ** 2).mean(axis=0)
    along_pt = (points - centroid) @ axes
    d2 = np.sum(along_pt ** 2, axis=-1, keepdims=True) - along_pt ** 2
    return np.sqrt(fle ** 2 / n * (1.0 + np.sum(d2 / f2, axis=-1) / 3.0))


def _inertia(centred: np.ndarray) -> np.ndarray:
    """Λ = Σ_i (|x̃_i|² I - x̃_i x̃_iᵀ) of centred points ``(N, 3)``."""
    return np.sum(centred ** 2) * np.eye(3) - centred.T @ centred


def tre_jacobian(image_fiducials_mm, point_mm) -> np.ndarray:
    """The first-order map ``J`` ``(3, N, 3)`` from the fiducials' localisation errors to the TRE
    at one point: ``e(r) = Σ_i J[:, i, :] @ w_i``, with ``w_i = R̂ᵀ v_i - u_i`` (image axes; u_i
    the image-side error of fiducial i, v_i its patient-side error) and e(r) = ``inv(T) @ T̂ @ r - r``.
    Linearising the least squares fit ``T̂ = T exp(δ)`` about the truth gives a translation
    ``mean(w_i)`` at the centroid and a rotation ``δθ = -Λ⁻¹ Σ_i [x̃_i]×ᵀ w_i``, hence ::

        J_i(r) = I / N + [r̃]× Λ⁻¹ [x̃_i]×ᵀ."""
    fiducials = check_fiducials(image_fiducials_mm, "image_fiducials_mm")
    point = _query_points(point_mm)
    if point.shape != (3,):
        raise RegistrationError(f"point_mm: expected one point (3,), got shape {point.shape}")
    centroid = fiducials.mean(axis=0)
    centred = fiducials - centroid
    lever = se3.skew(point - centroid) @ np.linalg.inv(_inertia(centred))
    blocks = np.eye(3) / len(fiducials) + lever @ np.swapaxes(se3.skew(centred), -1, -2)   # (N, 3, 3)
    return np.transpose(blocks, (1, 0, 2))


def tre_covariance_mm2(image_fiducials_mm, fle_mm: float, points_mm) -> np.ndarray:
    """The TRE's covariance ``(..., 3, 3)`` [mm²] at ``points_mm`` ``(..., 3)``, in image axes
    (first order, isotropic identical FLE; module docstring) ::

        Σ(r) = (FLE² / 3) (I / N + [r̃]× Λ⁻¹ [r̃]×ᵀ).

    Its trace is ``predicted_tre_mm(...)²``. For the error in patient axes rotate by R: ``R Σ Rᵀ``."""
    fiducials = check_fiducials(image_fiducials_mm, "image_fiducials_mm")
    fle = check_fle_mm(fle_mm)
    points = _query_points(points_mm)
    centroid = fiducials.mean(axis=0)
    lever = se3.skew(points - centroid)
    rotational = lever @ np.linalg.inv(_inertia(fiducials - centroid)) @ np.swapaxes(lever, -1, -2)
    return fle ** 2 / 3.0 * (np.eye(3) / len(fiducials) + rotational)


# ------------------------------------------------------------------------------ norm quantiles

def _cdf_and_density(bound: np.ndarray, eig: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P(|e| <= b) and its derivative in b for eigenvalues ``eig`` ``(m, 3)`` = (λ_3, λ_2, λ_1),
    ascending (λ_3 = 0 for a 2-D error). With s²(φ) = λ_1 cos²φ + λ_2 sin²φ, κ = λ_3 / s² and
    ``E(x) = erf(x / √2)``, integrating z_3 out in closed form leaves one smooth periodic integral ::

        P(b) = (2/π) ∫_0^{π/2} [E(b/√λ_3) - exp(-b²/2s²) E(b √(1-κ)/√λ_3) / √(1-κ)] dφ,
        dP/db = (2/π) ∫_0^{π/2} (b/s²) exp(-b²/2s²) E(b √(1-κ)/√λ_3) / √(1-κ) dφ,

    taken by the midpoint rule (geometric convergence for a smooth periodic integrand)."""
    phi = (np.arange(_AZIMUTHS) + 0.5) * (0.5 * math.pi / _AZIMUTHS)
    spread = eig[:, 2:3] * np.cos(phi) ** 2 + eig[:, 1:2] * np.sin(phi) ** 2         # s², (m, Q)
    small = np.maximum(eig[:, :1], 1e-300)
    b = bound[:, None]
    keep = np.maximum(1.0 - small / spread, 0.0)                                     # 1 - κ
    ratio = np.where(keep > 1e-12,
                     special.erf(b * np.sqrt(keep / (2.0 * small))) / np.sqrt(np.maximum(keep, 1e-12)),
                     b * np.sqrt(2.0 / (math.pi * small)))                            # its κ -> 1 limit
    tail = np.exp(-0.5 * b * b / spread)
    cdf = special.erf(bound / np.sqrt(2.0 * small[:, 0])) - np.mean(tail * ratio, axis=1)
    return cdf, np.mean(b / spread * tail * ratio, axis=1)


def _unit_quantile(eig: np.ndarray, confidence: float, dim: int) -> np.ndarray:
    """The quantile for eigenvalues ``(m, 3)`` ascending, normalised to a largest of 1."""
    low = np.full(len(eig), stats.norm.ppf(0.5 + 0.5 * confidence))   # |e| >= sqrt(λ_1) |z_1|
    high = np.full(len(eig), math.sqrt(stats.chi2.ppf(confidence, dim)))  # |e| <= sqrt(λ_1) |z|
    total, square_sum = eig.sum(axis=1), np.sum(eig ** 2, axis=1)
    bound = np.sqrt(square_sum / total * stats.chi2.ppf(confidence, total ** 2 / square_sum))  # Patnaik
    bound = np.clip(bound, low, high)
    for _ in range(60):
        cdf, density = _cdf_and_density(bound, eig)
        miss = cdf - confidence
        active = np.abs(miss) >= 1e-12
        if not np.any(active):
            break
        low, high = np.where(miss < 0.0, bound, low), np.where(miss < 0.0, high, bound)
        step = bound - miss / np.maximum(density, 1e-300)
        step = np.where((step >= low) & (step <= high), step, 0.5 * (low + high))
        bound = np.where(active, step, bound)
    return bound


def norm_quantile(covariance, confidence: float = 0.95) -> np.ndarray:
    """The ``confidence`` quantile of ``|e|`` for ``e ~ N(0, covariance)``, covariance ``(..., k, k)``
    with k = 2 or 3 (zero covariance: 0). ``|e|² = Σ_j λ_j z_j²`` is a generalized chi-square; its
    CDF (:func:`_cdf_and_density`: one angle integral, 96-point midpoint rule, within 1e-10 of
    independent quadratures for eigenvalue ratios down to 1e-8) is inverted to 1e-12 by Newton's
    method inside the exact bracket ``[sqrt(λ_max) q_{χ_1}, sqrt(λ_max) q_{χ_k}]``, started from
    Patnaik's two-moment χ² fit."""
    c = _check_confidence(confidence)
    cov = np.asarray(covariance, dtype=float)
    if cov.ndim < 2 or cov.shape[-1] != cov.shape[-2] or cov.shape[-1] not in (2, 3):
        raise RegistrationError(f"covariance: expected shape (..., k, k) with k = 2 or 3, got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise RegistrationError("covariance: NaN or infinite entries")
    dim = cov.shape[-1]
    eig = np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, -1, -2))).reshape(-1, dim)
    if np.any(eig < -1e-9 * np.maximum(eig[:, -1:], 1e-300)):
        raise RegistrationError("covariance: not positive semi-definite")
    largest = np.maximum(eig[:, -1], 0.0)
    out = np.zeros(len(eig))
    live = np.flatnonzero(largest > 0.0)
    for start in range(0, len(live), _CHUNK):
        rows = live[start:start + _CHUNK]
        unit = np.clip(eig[rows] / largest[rows, None], 0.0, 1.0)
        if dim == 2:
            unit = np.concatenate([np.zeros((len(rows), 1)), unit], axis=1)
        out[rows] = _unit_quantile(unit, c, dim) * np.sqrt(largest[rows])
    return out.reshape(cov.shape[:-2])


def tre_bound_mm(image_fiducials_mm, fle_mm: float, points_mm, confidence: float = 0.95) -> np.ndarray:
    """The ``confidence`` bound [mm] on |TRE| at ``points_mm`` ``(..., 3)``: the quantile of the norm
    of the Gaussian of :func:`tre_covariance_mm2` (a 3-D generalized chi, :func:`norm_quantile`)."""
    return norm_quantile(tre_covariance_mm2(image_fiducials_mm, fle_mm, points_mm), confidence)


# ------------------------------------------------------------------------------ across a guide axis

def lateral_basis(axis) -> np.ndarray:
    """Orthonormal rows ``(..., 2, 3)`` spanning the plane perpendicular to ``axis`` ``(..., 3)``."""
    axis = np.asarray(axis, dtype=float)
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    if axis.shape[-1:] != (3,) or not np.all(np.isfinite(axis)) or np.any(length < 1e-12):
        shown = axis.tolist() if axis.size <= 9 else f"shape {axis.shape} with a bad row"
        raise RegistrationError(f"axis: expected finite non-zero 3-vectors, got {shown}")
    axis = axis / length
    helper = np.where(np.abs(axis[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    first = np.cross(axis, helper)
    first /= np.linalg.norm(first, axis=-1, keepdims=True)
    return np.stack([first, np.cross(axis, first)], axis=-2)


def lateral_tre_covariance_mm2(image_fiducials_mm, fle_mm: float, points_mm, axis) -> np.ndarray:
    """The TRE's covariance ``(..., 2, 2)`` [mm²] across ``axis`` (image axes; a guide's direction,
    one for all points or one per point): ``P Σ(r) Pᵀ``, P the basis of :func:`lateral_basis`."""
    basis = lateral_basis(axis)
    cov = tre_covariance_mm2(image_fiducials_mm, fle_mm, points_mm)
    return basis @ cov @ np.swapaxes(basis, -1, -2)


def lateral_tre_bound_mm(image_fiducials_mm, fle_mm: float, points_mm, axis, confidence: float = 0.95) -> np.ndarray:
    """The registration's part of a trajectory's target error: the ``confidence`` bound [mm] on the
    distance of the true point from a guide axis placed through its registered place along the
    registered ``axis``. The placed axis passes through the registered point, so to first order
    that distance is the TRE's component across the axis (the registration's tilt of the axis
    changes it only at second order), and the bound is the 2-D norm quantile of
    :func:`lateral_tre_covariance_mm2`."""
    return norm_quantile(lateral_tre_covariance_mm2(image_fiducials_mm, fle_mm, points_mm, axis), confidence)


def targeting_sigma_mm(bound_mm: float, confidence: float) -> float:
    """σ [mm] per axis of the isotropic 2-D Gaussian whose ``confidence`` bound on the norm is
    ``bound_mm``: ``b = σ sqrt(-2 ln(1 - c))`` (the Rayleigh quantile)."""
    c = _check_confidence(confidence)
    b = float(bound_mm)
    if not math.isfinite(b) or b < 0.0:
        raise RegistrationError(f"targeting bound must be finite and >= 0 mm, got {bound_mm}")
    return b / math.sqrt(-2.0 * math.log1p(-c))


def total_target_error_bound_mm(image_fiducials_mm, fle_mm: float, target_mm, axis, targeting_bound_mm: float,
                                confidence: float = 0.95, targeting_confidence: float | None = None) -> float:
    """The ``confidence`` bound [mm] on a trajectory's total target error: the true target's
    distance from the true guide axis, registration and targeting combined.

    Rule: the two errors are independent (the registration is fixed before the robot moves; the
    targeting error comes from the tracker's noise during the final measurement) and lie in the
    plane across the guide axis, so the total is their 2-D vector sum. The registration's part is
    Gaussian with :func:`lateral_tre_covariance_mm2` at the target; the targeting's part -- known
    only as ``targeting_bound_mm``, the AlignTrajectory result's target distance bound at
    ``targeting_confidence`` (default: ``confidence``) -- is taken as the isotropic 2-D Gaussian
    with that bound (:func:`targeting_sigma_mm`). The sum is Gaussian with covariance
    ``Σ_lat + σ_t² I``, and the bound is its exact norm quantile (:func:`norm_quantile`)."""
    c = _check_confidence(confidence)
    sigma_t = targeting_sigma_mm(targeting_bound_mm, c if targeting_confidence is None else targeting_confidence)
    target = _query_points(target_mm)
    if target.shape != (3,):
        raise RegistrationError(f"target_mm: expected one point (3,), got shape {target.shape}")
    lateral = lateral_tre_covariance_mm2(image_fiducials_mm, fle_mm, target, axis)
    return float(norm_quantile(lateral + sigma_t ** 2 * np.eye(2), c))
