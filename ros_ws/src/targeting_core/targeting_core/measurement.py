"""A tool measurement with its uncertainty, and confidence bounds of the targeting errors (ROS-free).

The loop stops on a claim about the patient — "the tool is within 0.8 mm and 0.05° of the
target" — so every measurement carries the covariance of its mean, and the stopping rule
looks at the upper confidence bounds of the errors, not at their point estimates
(``docs/design.md`` §"Stopping rule").

Conventions. A measured pose ``loc_T_tool_hat = loc_T_tool @ exp(ε)`` with ε a twist
``(v [m], ω [rad])`` in the tool frame (the convention of
:func:`tracker_sim.optotrak.predicted_pose_covariance`). The residual the loop sees is
``R̂ = inv(loc_T_tool_hat) @ loc_T_target = exp(-ε) @ R``, so the true residual is
``R = exp(ε) @ R̂``: to first order its translation is ``t̂ + ε_v - [t̂]× ε_ω`` and its rotation
vector ``r̂ + ε_ω``. Each true error vector is therefore Gaussian about the measured one, and
the norm of a 3-D Gaussian is a non-central chi (3 degrees of freedom) — whose CDF has a
closed form, :func:`chi3_cdf`.

Bounds. Given the measured error vector x̂ and the covariance of the measurement, the true
error vector is x ~ N(x̂, σ²I): its norm is a non-central chi with non-centrality ‖x̂‖/σ,
and the bounds are that distribution's quantiles. Unlike a bound that treats the truth as a
fixed unknown (Neyman's, which collapses to 0 for an observation smaller than the noise),
these never claim more precision than the measurement has: at x̂ = 0 the upper bound is σ
times the central chi's quantile — which matters because the loop's own correction makes
the next residual small whatever the tracker's drift hides. A full covariance Σ is replaced
by the isotropic σ² = λ_max(Σ) that dominates it (conservative; the Monte-Carlo test of the
loop checks the resulting rate of false claims against the truth).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.special import ndtr

from targeting_core import se3

_SQRT_2PI = math.sqrt(2.0 * math.pi)


class MeasurementError(ValueError):
    """Frames or a noise model that cannot make a measurement (too few, NaN, not positive)."""


# ------------------------------------------------------------------------- the tracker's noise


@dataclasses.dataclass(frozen=True)
class FrameNoise:
    """What the tracker states about the noise of one frame of a DRF pose.

    ``frame_covariance`` (6, 6): covariance of one frame's pose error as a twist
    ``(v [m], ω [rad])`` in the DRF frame. A share ``correlated_fraction`` of it is an AR(1)
    process with ``correlation_time_s`` (drift, low-frequency components), which averaging
    over a short window does not remove; the rest is white. ``frame_period_s`` is the time
    between frames.
    """

    frame_covariance: np.ndarray
    frame_period_s: float
    correlation_time_s: float = 0.0
    correlated_fraction: float = 0.0

    def __post_init__(self) -> None:
        cov = np.asarray(self.frame_covariance, dtype=float)
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            raise MeasurementError(f"frame covariance must be a finite 6x6 matrix, got shape {cov.shape}")
        if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() < -1e-18:
            raise MeasurementError("frame covariance is not positive semi-definite")
        if not (math.isfinite(self.frame_period_s) and self.frame_period_s > 0.0):
            raise MeasurementError(f"frame period must be > 0 s, got {self.frame_period_s}")
        if not (math.isfinite(self.correlation_time_s) and self.correlation_time_s >= 0.0):
            raise MeasurementError(f"correlation time must be >= 0 s, got {self.correlation_time_s}")
        if not (0.0 <= self.correlated_fraction <= 1.0):
            raise MeasurementError(f"correlated fraction must be in [0, 1], got {self.correlated_fraction}")
        object.__setattr__(self, "frame_covariance", 0.5 * (cov + cov.T))

    def variance_factor(self, samples: int) -> float:
        """Var(mean of ``samples`` consecutive frames) / Var(one frame)."""
        white = (1.0 - self.correlated_fraction) / samples
        if self.correlated_fraction == 0.0:
            return white
        if self.correlation_time_s == 0.0:
            return white + self.correlated_fraction / samples
        return white + self.correlated_fraction * ar1_mean_variance(
            samples, math.exp(-self.frame_period_s / self.correlation_time_s))

    def covariance_of_mean(self, samples: int) -> np.ndarray:
        """Covariance of the mean of ``samples`` consecutive frames."""
        return self.frame_covariance * self.variance_factor(samples)


def ar1_mean_variance(samples: int, rho: float) -> float:
    """Variance of the mean of ``samples`` consecutive values of a unit-variance AR(1)
    process with lag-1 correlation ``rho``: ``(1/n) [1 + 2 Σ_k (1 - k/n) ρ^k]``."""
    n = int(samples)
    if rho <= 0.0 or n == 1:
        return 1.0 / n
    if rho >= 1.0:
        return 1.0
    return (1.0 / n) * ((1.0 + rho) / (1.0 - rho) - 2.0 * rho * (1.0 - rho ** n) / (n * (1.0 - rho) ** 2))


# ------------------------------------------------------------------------------ measurements


@dataclasses.dataclass(frozen=True)
class Measurement:
    """The mean of a run of frames and the covariance of that mean (tool frame, (v, ω))."""

    loc_T_tool: np.ndarray
    covariance: np.ndarray
    samples: int
    spread_mm: float
    """RMS distance of the frames' positions from the mean [mm] (a health figure)."""


def loewner_max(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest covariance (in the Loewner order) that is at least both ``a`` and ``b``
    along every direction of ``b``'s eigenbasis after whitening by ``b``; ``b`` positive
    definite (otherwise ``a`` is returned)."""
    try:
        chol = np.linalg.cholesky(b)
    except np.linalg.LinAlgError:
        return a
    inv = np.linalg.inv(chol)
    w, v = np.linalg.eigh(inv @ a @ inv.T)
    return chol @ (v * np.maximum(w, 1.0)) @ v.T @ chol.T


SMALL_SCATTER_RAD = 0.01
"""Frames within this rotation of their mean take the first-order path of
:func:`_mean_and_deviations` (its error is O(θ²) relative: below 1e-4 here)."""


def _mean_and_deviations(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean pose of frames of a still tool and each frame's twist from it (tool frame).

    The rotation mean is the chordal one (the rotation nearest the sum of the frames'
    rotations); the deviations are first order — the skew part of ``R̄ᵀ R_i`` and ``R̄ᵀ(t_i − t̄)``
    — which the tracker's scatter of a few milliradians makes exact to ~1e-5; a scatter past
    :data:`SMALL_SCATTER_RAD` takes the exact Markley mean and SE(3) logarithm instead.
    """
    u, _, vt = np.linalg.svd(frames[:, :3, :3].sum(axis=0))
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    relative = np.einsum("ji,njk->nik", rotation, frames[:, :3, :3])
    omega = 0.5 * np.stack([relative[:, 2, 1] - relative[:, 1, 2], relative[:, 0, 2] - relative[:, 2, 0],
                            relative[:, 1, 0] - relative[:, 0, 1]], axis=-1)
    if np.max(np.abs(omega)) > SMALL_SCATTER_RAD:
        loc_T_mean = se3.average_poses(frames)
        return loc_T_mean, se3.se3_log(se3.inverse(loc_T_mean) @ frames)
    position = frames[:, :3, 3].mean(axis=0)
    v = (frames[:, :3, 3] - position) @ rotation
    return se3.make_pose(rotation, position), np.concatenate([v, omega], axis=-1)


def average_frames(loc_T_tools: np.ndarray, noise: FrameNoise | None = None) -> Measurement:
    """The mean pose of frames ``(n, 4, 4)`` and the covariance of that mean.

    The covariance is estimated from the frames' scatter in the tangent space at the mean,
    divided by an effective sample size from their lag-1 autocorrelation, and floored by the
    tracker's own figure for ``n`` frames (``noise``) so that a few frames cannot look precise
    by chance and a correlated component the window cannot see is still counted.
    """
    frames = np.asarray(loc_T_tools, dtype=float)
    if frames.ndim != 3 or frames.shape[1:] != (4, 4) or len(frames) == 0:
        raise MeasurementError(f"frames must be (n, 4, 4) with n >= 1, got shape {frames.shape}")
    if not np.all(np.isfinite(frames)):
        raise MeasurementError("frames contain NaN or infinite values")
    n = len(frames)
    loc_T_mean, deviations = _mean_and_deviations(frames)
    spread_mm = float(np.sqrt(np.mean(np.sum((frames[:, :3, 3] - loc_T_mean[:3, 3]) ** 2, axis=-1)))) * 1e3
    floor = noise.covariance_of_mean(n) if noise is not None else None
    if n >= 3:
        centred = deviations - deviations.mean(axis=0)
        scatter = centred.T @ centred / (n - 1)
        power = np.sum(centred ** 2, axis=0)
        lagged = np.sum(centred[1:] * centred[:-1], axis=0)
        rho = float(np.clip(np.mean(np.divide(lagged, power, out=np.zeros(6), where=power > 0)), 0.0, 0.95))
        covariance = scatter / (n * (1.0 - rho) / (1.0 + rho))
        if floor is not None:
            covariance = loewner_max(covariance, floor)
    elif floor is not None:
        covariance = floor
    else:
        raise MeasurementError(f"{n} frame(s) without the tracker's noise figure: the uncertainty is unknown")
    return Measurement(loc_T_mean, covariance, n, spread_mm)


# ------------------------------------------------------------------------------------ bounds


def chi3_cdf(q, r):
    """P(‖x‖ ≤ q) for x ~ N(μ, I₃) with ‖μ‖ = r (non-central chi, 3 degrees of freedom):
    ``Φ(q − r) + Φ(q + r) − 1 − (φ(q − r) − φ(q + r)) / r``, its limit the central chi at r = 0."""
    q = np.maximum(np.asarray(q, dtype=float), 0.0)
    r = np.maximum(np.asarray(r, dtype=float), 0.0)
    small = r < 1e-6
    rs = np.where(small, 1.0, r)
    phi = lambda z: np.exp(-0.5 * z * z) / _SQRT_2PI  # noqa: E731
    general = ndtr(q - rs) + ndtr(q + rs) - 1.0 - (phi(q - rs) - phi(q + rs)) / rs
    central = 2.0 * ndtr(q) - 1.0 - 2.0 * q * phi(q)
    return np.clip(np.where(small, central, general), 0.0, 1.0)


def _chi3_cdf_scalar(q: float, r: float) -> float:
    """:func:`chi3_cdf` for one pair, in plain floats (the loop evaluates it ~10^5 times in a
    Monte-Carlo run; numpy's per-call overhead would dominate)."""
    q = max(q, 0.0)
    if r < 1e-6:
        value = math.erf(q / math.sqrt(2.0)) - 2.0 * q * math.exp(-0.5 * q * q) / _SQRT_2PI
    else:
        a, b = q - r, q + r
        value = (0.5 * (math.erfc(-a / math.sqrt(2.0)) + math.erfc(-b / math.sqrt(2.0))) - 1.0
                 - (math.exp(-0.5 * a * a) - math.exp(-0.5 * b * b)) / (_SQRT_2PI * r))
    return min(max(value, 0.0), 1.0)


def _quantile_scalar(r: float, level: float) -> float:
    """The q with :func:`chi3_cdf` (q, r) = level: Newton's method on the closed-form density
    ``(q/r) [φ(q − r) − φ(q + r)]``, kept inside a shrinking bracket (bisection where Newton
    would leave it), to 1e-10."""
    lo, hi = 0.0, r + 12.0
    q = min(max(r + math.sqrt(2.0) * _erfinv_approx(2.0 * level - 1.0), 0.5), hi)
    for _ in range(100):
        value = _chi3_cdf_scalar(q, r) - level
        if value < 0.0:
            lo = q
        else:
            hi = q
        if r < 1e-6:
            density = 2.0 * q * q * math.exp(-0.5 * q * q) / _SQRT_2PI
        else:
            density = q / r * (math.exp(-0.5 * (q - r) ** 2) - math.exp(-0.5 * (q + r) ** 2)) / _SQRT_2PI
        step = q - value / density if density > 1e-300 else 0.5 * (lo + hi)
        q_next = step if lo < step < hi else 0.5 * (lo + hi)
        if abs(q_next - q) < 1e-10 or hi - lo < 1e-10:
            return q_next
        q = q_next
    return q


def _erfinv_approx(x: float) -> float:
    """erf⁻¹ to ~2e-3 (Winitzki): a starting point for Newton only."""
    x = min(max(x, -0.999999), 0.999999)
    a = 0.147
    ln = math.log(1.0 - x * x)
    first = 2.0 / (math.pi * a) + ln / 2.0
    return math.copysign(math.sqrt(math.sqrt(first * first - ln / a) - first), x)


def norm_bound(observed: float, sigma: float, alpha: float, upper: bool = True) -> float:
    """One bound of :func:`norm_bounds`, for scalars: the upper (``1 - alpha`` quantile) or the
    lower (``alpha`` quantile)."""
    if sigma <= 0.0:
        return observed
    return _quantile_scalar(observed / sigma, 1.0 - alpha if upper else alpha) * sigma


def _quantile(r, level, iterations: int = 60):
    """The q with chi3_cdf(q, r) = level, batched (bisection)."""
    r = np.asarray(r, dtype=float)
    lo = np.zeros_like(r)
    hi = r + 12.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = chi3_cdf(mid, r) < level
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def norm_bounds(observed, sigma, alpha):
    """Lower and upper bounds of ‖x‖ for x ~ N(x̂, σ²I₃) given ‖x̂‖ = ``observed``: the
    ``alpha`` and ``1 - alpha`` quantiles of a non-central chi (3 degrees of freedom,
    non-centrality ‖x̂‖/σ) times σ; batched. σ = 0 gives the observation itself."""
    observed = np.asarray(observed, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    safe = np.where(sigma > 0.0, sigma, 1.0)
    scaled = observed / safe
    lower = _quantile(scaled, alpha) * safe
    upper = _quantile(scaled, 1.0 - alpha) * safe
    exact = sigma <= 0.0
    return np.where(exact, observed, lower), np.where(exact, observed, upper)


@dataclasses.dataclass(frozen=True)
class ErrorBounds:
    """The errors of one residual and their confidence bounds; ``alpha`` is the chance that
    either true error lies outside its bounds' side that a decision used."""

    translation_mm: float
    rotation_deg: float
    translation_lower_mm: float
    translation_upper_mm: float
    rotation_lower_deg: float
    rotation_upper_deg: float
    translation_sigma_mm: float
    rotation_sigma_deg: float
    alpha: float

    def within(self, tolerance_mm: float, tolerance_deg: float) -> bool:
        """Both upper bounds inside the tolerances: the claim the loop may make."""
        return self.translation_upper_mm < tolerance_mm and self.rotation_upper_deg < tolerance_deg

    def outside(self, tolerance_mm: float, tolerance_deg: float) -> bool:
        """A lower bound beyond its tolerance: surely out, correct now."""
        return self.translation_lower_mm >= tolerance_mm or self.rotation_lower_deg >= tolerance_deg


def residual_covariances(tool_T_target: np.ndarray, covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Covariances (3, 3) of the true residual's translation [m²] and rotation vector [rad²]
    given the measured residual and the covariance of the tool measurement (module docstring)."""
    t_hat = tool_T_target[:3, 3]
    jac_t = np.hstack([np.eye(3), -se3.skew(t_hat)])
    return jac_t @ covariance @ jac_t.T, covariance[3:, 3:]


def error_bounds(tool_T_target: np.ndarray, covariance: np.ndarray, alpha_translation: float,
                 alpha_rotation: float) -> ErrorBounds:
    """Point errors and bounds of the residual ``tool_T_target`` measured with ``covariance``
    (6, 6) of the tool pose (tool frame): the translation's at ``1 - alpha_translation``, the
    rotation's at ``1 - alpha_rotation``, so that both hold together with probability at
    least ``1 - alpha_translation - alpha_rotation``."""
    for alpha in (alpha_translation, alpha_rotation):
        if not 0.0 < alpha < 1.0:
            raise MeasurementError(f"alpha must be in (0, 1), got {alpha}")
    cov_t, cov_r = residual_covariances(tool_T_target, covariance)
    sigma_t = math.sqrt(max(float(np.linalg.eigvalsh(cov_t)[-1]), 0.0))
    sigma_r = math.sqrt(max(float(np.linalg.eigvalsh(cov_r)[-1]), 0.0))
    error_mm, error_deg = (float(v) for v in se3.distance_mm_deg(tool_T_target))
    error_m, error_rad = error_mm * 1e-3, math.radians(error_deg)
    return ErrorBounds(error_mm, error_deg,
                       norm_bound(error_m, sigma_t, alpha_translation, upper=False) * 1e3,
                       norm_bound(error_m, sigma_t, alpha_translation) * 1e3,
                       math.degrees(norm_bound(error_rad, sigma_r, alpha_rotation, upper=False)),
                       math.degrees(norm_bound(error_rad, sigma_r, alpha_rotation)),
                       sigma_t * 1e3, math.degrees(sigma_r), alpha_translation + alpha_rotation)


__all__ = ["ErrorBounds", "FrameNoise", "Measurement", "MeasurementError", "ar1_mean_variance",
           "average_frames", "chi3_cdf", "error_bounds", "loewner_max", "norm_bound", "norm_bounds",
           "residual_covariances"]
