"""Marker-level model of an NDI Optotrak Certus-like optical tracker (numpy only, no ROS).

Each dynamic reference frame (DRF) is a rigid body of active markers. One tracker frame:

1. the true marker positions in the ``localizer`` frame (``loc_T_body @ marker``);
2. which markers count: inside the measurement volume (a frustum with near and far limits)
   and facing the tracker within the visibility cone (angle between the marker's emission
   axis and its line of sight to the camera);
3. per-marker Gaussian noise, anisotropic as the Certus is (lateral x/y and depth z of the
   localizer frame), optionally with a share of its variance drifting (an AR(1) process per
   marker coordinate, the low-frequency noise averaging does not remove), optional outlier
   reflections (fault injection), quantisation to the tracker's resolution;
4. a weighted Kabsch fit of the rigid body to the markers seen (at least three), with
   leave-one-out rejection of markers whose residual exceeds ``max_marker_residual_mm``;
5. a status per DRF: OK, PARTIALLY_VISIBLE, NOT_VISIBLE or OUT_OF_VOLUME, with a message.

:class:`TrackerStream` wraps the model with what happens between frames: frame numbers,
a missing ground truth (NO_GROUND_TRUTH), frame dropouts and a frozen stream.

Everything is vectorised over the bodies and markers of a frame (no per-marker Python
loops), so a frame with two DRFs costs well under a millisecond. Lengths are metres unless
a name says ``_mm``; the localizer frame follows the Optotrak convention: z is the viewing
axis, pointing away from the camera into the scene, the camera sits at the origin.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

from targeting_core.contract import DrfVisibility

__all__ = [
    "RigidBody", "MeasurementVolume", "TrackerConfig", "FaultConfig",
    "BodyMeasurement", "Frame", "Optotrak", "TrackerStream", "fit_rigid",
    "predicted_pose_covariance", "PoseCovarianceCache",
]

MM = 1e-3
"""Metres per millimetre."""


# --------------------------------------------------------------------------- configuration

@dataclasses.dataclass(frozen=True)
class RigidBody:
    """A DRF: marker positions ``(n, 3)`` [m] in its own frame and their emission axes.

    ``normals`` are unit vectors ``(n, 3)`` (the direction each active marker emits in; a
    planar DRF has one normal for all markers). Validated: at least three finite,
    non-collinear markers.
    """

    name: str
    markers: np.ndarray
    normals: np.ndarray

    def __post_init__(self) -> None:
        markers = np.array(self.markers, dtype=float)
        if markers.ndim != 2 or markers.shape[1] != 3 or markers.shape[0] < 3:
            raise ValueError(f"rigid body '{self.name}': markers must be an (n >= 3, 3) array, "
                             f"got shape {markers.shape}")
        if not np.all(np.isfinite(markers)):
            raise ValueError(f"rigid body '{self.name}': marker positions must be finite")
        normals = np.array(self.normals, dtype=float)
        normals = np.broadcast_to(normals, markers.shape).copy() if normals.shape == (3,) else normals
        if normals.shape != markers.shape or not np.all(np.isfinite(normals)):
            raise ValueError(f"rigid body '{self.name}': normals must be one finite (3,) vector "
                             f"or one per marker, got shape {normals.shape}")
        norms = np.linalg.norm(normals, axis=1)
        if np.any(norms < 1e-9):
            raise ValueError(f"rigid body '{self.name}': a marker normal is the zero vector")
        centred = markers - markers.mean(axis=0)
        singular = np.linalg.svd(centred, compute_uv=False)
        if singular[1] < 1e-3 * max(singular[0], 1e-12) or singular[0] < 1e-6:
            raise ValueError(f"rigid body '{self.name}': markers are (nearly) collinear or "
                             f"coincident; a pose cannot be fitted to them")
        markers.setflags(write=False)
        normals = normals / norms[:, None]
        normals.setflags(write=False)
        object.__setattr__(self, "markers", markers)
        object.__setattr__(self, "normals", normals)

    @property
    def marker_count(self) -> int:
        return int(self.markers.shape[0])

    def marker_distances(self) -> np.ndarray:
        """Sorted pairwise marker distances [m] (a non-symmetric layout has distinct ones)."""
        diff = self.markers[:, None, :] - self.markers[None, :, :]
        upper = np.triu_indices(self.marker_count, k=1)
        return np.sort(np.linalg.norm(diff, axis=-1)[upper])


@dataclasses.dataclass(frozen=True)
class MeasurementVolume:
    """A frustum along the localizer z axis: depth in ``[near_m, far_m]`` and within the
    horizontal (x) and vertical (y) half-angles of the viewing axis."""

    near_m: float = 1.5
    far_m: float = 6.0
    half_angle_horizontal_deg: float = 25.0
    half_angle_vertical_deg: float = 20.0

    def __post_init__(self) -> None:
        if not (0.0 < self.near_m < self.far_m) or not math.isfinite(self.far_m):
            raise ValueError(f"measurement volume: need 0 < near_m < far_m, got "
                             f"near_m={self.near_m}, far_m={self.far_m}")
        for name in ("half_angle_horizontal_deg", "half_angle_vertical_deg"):
            value = getattr(self, name)
            if not (0.0 < value < 90.0):
                raise ValueError(f"measurement volume: {name} must be in (0, 90), got {value}")

    def contains(self, loc_points: np.ndarray) -> np.ndarray:
        """Boolean array ``(...)``: which points ``(..., 3)`` (localizer frame) are inside."""
        p = np.asarray(loc_points, dtype=float)
        depth = p[..., 2]
        return ((depth >= self.near_m) & (depth <= self.far_m)
                & (np.abs(p[..., 0]) <= depth * math.tan(math.radians(self.half_angle_horizontal_deg)))
                & (np.abs(p[..., 1]) <= depth * math.tan(math.radians(self.half_angle_vertical_deg))))

    def describe_outside(self, loc_point: np.ndarray) -> str:
        """Why one point is outside, e.g. ``'depth 1.20 m < near limit 1.50 m'``."""
        x, y, z = (float(v) for v in loc_point)
        if z < self.near_m:
            return f"depth {z:.2f} m < near limit {self.near_m:.2f} m"
        if z > self.far_m:
            return f"depth {z:.2f} m > far limit {self.far_m:.2f} m"
        horizontal = math.degrees(math.atan2(abs(x), z))
        if horizontal > self.half_angle_horizontal_deg:
            return f"{horizontal:.1f} deg off-axis horizontally > {self.half_angle_horizontal_deg:.1f} deg"
        vertical = math.degrees(math.atan2(abs(y), z))
        return f"{vertical:.1f} deg off-axis vertically > {self.half_angle_vertical_deg:.1f} deg"


@dataclasses.dataclass(frozen=True)
class TrackerConfig:
    """The tracker's measurement model (Certus-like defaults)."""

    noise_lateral_mm: float = 0.1
    """Per-axis RMS marker noise across the view (localizer x and y) [mm]."""
    noise_depth_mm: float = 0.15
    """RMS marker noise along the viewing axis (localizer z) [mm]."""
    resolution_mm: float = 0.01
    """Marker coordinates are quantised to this step [mm]; 0 disables quantisation."""
    visibility_cone_deg: float = 42.0
    """A marker is seen only if its emission axis is within this angle of the camera."""
    volume: MeasurementVolume = dataclasses.field(default_factory=MeasurementVolume)
    max_marker_residual_mm: float = 0.5
    """Markers whose fit residual exceeds this are rejected as outliers (leave-one-out)."""
    min_markers: int = 3
    """Fewest markers a pose is fitted from (3 is the minimum for a rigid body)."""
    noise_correlation_time_s: float = 0.0
    """Correlation time of the drifting share of the marker noise [s]; 0: all noise is white."""
    noise_correlated_fraction: float = 0.0
    """Share (0..1) of each marker coordinate's noise variance that drifts: an AR(1) process
    with ``noise_correlation_time_s``; the total variance stays ``noise_*_mm ** 2``."""

    def __post_init__(self) -> None:
        for name in ("noise_lateral_mm", "noise_depth_mm", "resolution_mm", "noise_correlation_time_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"tracker: {name} must be finite and >= 0, got {value}")
        if not (0.0 <= self.noise_correlated_fraction <= 1.0):
            raise ValueError(f"tracker: noise_correlated_fraction must be in [0, 1], got "
                             f"{self.noise_correlated_fraction}")
        if not (0.0 < self.visibility_cone_deg <= 90.0):
            raise ValueError(f"tracker: visibility_cone_deg must be in (0, 90], got {self.visibility_cone_deg}")
        if not (self.max_marker_residual_mm > 0.0):
            raise ValueError(f"tracker: max_marker_residual_mm must be > 0, got {self.max_marker_residual_mm}")
        if int(self.min_markers) < 3:
            raise ValueError(f"tracker: min_markers must be >= 3, got {self.min_markers}")

    @property
    def sigma_m(self) -> np.ndarray:
        """Per-axis marker noise ``(3,)`` [m] in the localizer frame."""
        return np.array([self.noise_lateral_mm, self.noise_lateral_mm, self.noise_depth_mm]) * MM

    @property
    def drifts(self) -> bool:
        """Whether a share of the noise is correlated in time (a zero correlation time is white)."""
        return self.noise_correlated_fraction > 0.0 and self.noise_correlation_time_s > 0.0


@dataclasses.dataclass(frozen=True)
class FaultConfig:
    """Fault injection, every fault off by default; random faults use the stream's seed."""

    dropout_probability: float = 0.0
    """Probability that a whole frame is lost (nothing published, frame number skips)."""
    outlier_probability: float = 0.0
    """Per seen marker and frame: probability of a reflection measured far from the marker."""
    outlier_min_mm: float = 5.0
    outlier_max_mm: float = 50.0
    """An outlier is displaced by a uniform distance in [min, max] in a random direction."""
    freeze_after_s: float = 0.0
    """Seconds after the first frame at which the stream freezes (repeats the last frame
    verbatim, as a hung driver does); 0 disables the freeze."""
    freeze_duration_s: float = 0.0
    """How long the freeze lasts; 0 means until the end."""

    def __post_init__(self) -> None:
        for name in ("dropout_probability", "outlier_probability"):
            value = getattr(self, name)
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"faults: {name} must be in [0, 1], got {value}")
        if not (0.0 <= self.outlier_min_mm <= self.outlier_max_mm):
            raise ValueError(f"faults: need 0 <= outlier_min_mm <= outlier_max_mm, got "
                             f"{self.outlier_min_mm}, {self.outlier_max_mm}")
        for name in ("freeze_after_s", "freeze_duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"faults: {name} must be finite and >= 0, got {value}")


# --------------------------------------------------------------------------- results

@dataclasses.dataclass(frozen=True)
class BodyMeasurement:
    """One DRF in one frame. ``loc_T_body`` is None unless a pose was fitted."""

    name: str
    status: DrfVisibility
    loc_T_body: np.ndarray | None
    markers_seen: int
    markers_total: int
    fit_rms_mm: float
    message: str = ""
    marker_positions: np.ndarray | None = None
    """Measured marker positions ``(n, 3)`` [m], NaN where a marker was not seen."""
    marker_used: np.ndarray | None = None
    """Which markers ``(n,)`` contributed to the fit."""

    @property
    def visible(self) -> bool:
        return self.loc_T_body is not None


@dataclasses.dataclass(frozen=True)
class Frame:
    """One tracker frame: its number, measurement time and one result per DRF."""

    frame_number: int
    time_s: float
    bodies: tuple[BodyMeasurement, ...]
    frozen: bool = False

    def __getitem__(self, name: str) -> BodyMeasurement:
        for body in self.bodies:
            if body.name == name:
                return body
        raise KeyError(f"no rigid body '{name}' in this frame (have {[b.name for b in self.bodies]})")


# --------------------------------------------------------------------------- fitting

def fit_rigid(model_points: np.ndarray, measured_points: np.ndarray,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted Kabsch fit, batched: the pose ``a_T_b`` minimising
    ``sum_i w_i |a_T_b @ model_i - measured_i|^2``.

    ``model_points`` and ``measured_points`` are ``(..., n, 3)``, ``weights`` ``(..., n)``
    (0/1 masks select markers; None means all). Returns ``(a_T_b (..., 4, 4), residual
    distances (..., n) for every point, ok (...))`` where ``ok`` is False for fits with
    fewer than three weighted points or a degenerate (collinear) point set.
    """
    model = np.asarray(model_points, dtype=float)
    measured = np.asarray(measured_points, dtype=float)
    if weights is None:
        w = np.ones(np.broadcast_shapes(model.shape[:-1], measured.shape[:-1]))
    else:
        w = np.asarray(weights, dtype=float)
    count = (w > 0.0).sum(axis=-1)
    wsum = w.sum(axis=-1, keepdims=True)
    wn = (w / np.where(wsum == 0.0, 1.0, wsum))[..., None, :]  # (..., 1, n)
    # matmul instead of reductions: fewer numpy calls, which dominate at this size.
    centroid_model = (wn @ model)[..., 0, :]
    centroid_meas = (wn @ measured)[..., 0, :]
    cross = np.swapaxes(model - centroid_model[..., None, :], -1, -2) @ \
        ((measured - centroid_meas[..., None, :]) * np.swapaxes(wn, -1, -2))
    u, singular, vt = np.linalg.svd(cross)
    v, ut = np.swapaxes(vt, -1, -2), np.swapaxes(u, -1, -2)
    rot = v @ ut
    # Reflection guard: force det(R) = +1 by flipping the axis of the smallest singular value.
    reflected = np.linalg.det(rot) < 0.0
    if reflected.any():
        d = np.ones(cross.shape[:-2] + (3,))
        d[..., 2] = np.where(reflected, -1.0, 1.0)
        rot = (v * d[..., None, :]) @ ut
    trans = centroid_meas - (rot @ centroid_model[..., :, None])[..., 0]
    pose = np.zeros(rot.shape[:-2] + (4, 4))
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = trans
    pose[..., 3, 3] = 1.0
    diff = model @ np.swapaxes(rot, -1, -2) + (trans[..., None, :] - measured)
    residual = np.sqrt((diff * diff).sum(axis=-1))
    ok = (count >= 3) & (singular[..., 1] > 1e-9 * np.maximum(singular[..., 0], 1e-300))
    return pose, residual, ok


def predicted_pose_covariance(body: RigidBody, loc_T_body: np.ndarray, config: TrackerConfig,
                              used: np.ndarray | None = None) -> np.ndarray:
    """Linearised covariance ``(6, 6)`` of the fitted pose error ``inv(loc_T_true) @
    loc_T_fitted`` as a twist ``(v [m], omega [rad])`` in the body frame, for the
    (unweighted) Kabsch fit of ``used`` markers under the tracker's anisotropic noise.

    The fit is least squares with Jacobian ``J_i = R B_i``, ``B_i = [I, -[m_i]x]``, per marker,
    so the covariance is ``(J^T J)^-1 J^T Sigma J (J^T J)^-1`` with ``Sigma`` the per-marker
    noise (plus the quantisation variance ``resolution^2 / 12``); ``J^T J = sum B_i^T B_i``
    and ``J^T Sigma J = sum B_i^T (R^T Sigma_i R) B_i``, the noise turned into the body frame.
    """
    rot = np.asarray(loc_T_body, dtype=float)[:3, :3]
    markers = body.markers if used is None else body.markers[np.asarray(used, dtype=bool)]
    basis = np.zeros((len(markers), 3, 6))
    basis[:, 0, 0] = basis[:, 1, 1] = basis[:, 2, 2] = 1.0
    basis[:, 0, 4], basis[:, 0, 5] = markers[:, 2], -markers[:, 1]
    basis[:, 1, 3], basis[:, 1, 5] = -markers[:, 2], markers[:, 0]
    basis[:, 2, 3], basis[:, 2, 4] = markers[:, 1], -markers[:, 0]
    variance = config.sigma_m ** 2 + (config.resolution_mm * MM) ** 2 / 12.0
    noise_body = (rot.T * variance) @ rot
    flat = basis.reshape(-1, 6)
    normal_inv = np.linalg.inv(flat.T @ flat)
    return normal_inv @ (flat.T @ (noise_body @ basis).reshape(-1, 6)) @ normal_inv


class PoseCovarianceCache:
    """:func:`predicted_pose_covariance` of each fitted DRF, frame by frame, recomputed only
    when it can have changed: the set of markers used differs, the pose turned by more than
    ``max_rotation_deg`` since (the covariance depends on the orientation, not the position),
    or ``max_age_s`` of frame time passed (or the time went back). A still DRF at 400 Hz
    recomputes once in 80 frames, so the status costs little at the full rate.
    """

    def __init__(self, bodies: Sequence[RigidBody], config: TrackerConfig, max_rotation_deg: float = 1.0,
                 max_age_s: float = 0.2) -> None:
        self.bodies = {body.name: body for body in bodies}
        self.config = config
        self.max_age_s = max_age_s
        # cos(angle) of R_a^T R_b is (trace - 1) / 2, and trace(R_a^T R_b) = sum(R_a * R_b).
        self._min_trace = 1.0 + 2.0 * math.cos(math.radians(max_rotation_deg))
        self._entries: dict[str, tuple[bytes, list[float], float, np.ndarray]] = {}
        self.recomputed = 0
        """How many covariances were computed (a figure for tests and benchmarks)."""

    def covariance(self, measurement: BodyMeasurement, time_s: float) -> np.ndarray | None:
        """The (6, 6) covariance for one DRF of one frame measured at ``time_s``, None if no
        pose was fitted. The array returned is shared and read-only."""
        loc_T_body = measurement.loc_T_body
        if loc_T_body is None:
            return None
        used = measurement.marker_used
        key = b"" if used is None else used.tobytes()
        (r0, r1, r2, _), (r3, r4, r5, _), (r6, r7, r8, _), _ = loc_T_body.tolist()
        entry = self._entries.get(measurement.name)
        if entry is not None:
            entry_key, (e0, e1, e2, e3, e4, e5, e6, e7, e8), entry_time, cov = entry
            # Plain floats: numpy's per-call overhead would be most of a frame's cost here.
            trace = r0 * e0 + r1 * e1 + r2 * e2 + r3 * e3 + r4 * e4 + r5 * e5 + r6 * e6 + r7 * e7 + r8 * e8
            if entry_key == key and entry_time <= time_s < entry_time + self.max_age_s and trace >= self._min_trace:
                return cov
        cov = predicted_pose_covariance(self.bodies[measurement.name], loc_T_body, self.config, used)
        cov = 0.5 * (cov + cov.T)
        cov.setflags(write=False)
        self._entries[measurement.name] = (key, [r0, r1, r2, r3, r4, r5, r6, r7, r8], float(time_s), cov)
        self.recomputed += 1
        return cov


# --------------------------------------------------------------------------- the tracker

class Optotrak:
    """The measurement model for a fixed set of rigid bodies.

    ``measure(loc_T_bodies, time_s)`` takes the true poses ``(k, 4, 4)`` of the k bodies (in
    the order given at construction) and returns one :class:`BodyMeasurement` per body. The
    random generators are seeded: the same seed and inputs give the same measurements.

    With a correlated share of the noise (``TrackerConfig.drifts``) every marker coordinate
    carries a drift ``d`` beside its white noise: stationary from the first frame
    (``d ~ N(0, f σ²)``) and from one frame to the next ``d ← ρ d + sqrt(1 - ρ²) sqrt(f) σ z``
    with ``ρ = exp(-Δt / τ)`` over the frames' times, so its lag correlation is
    ``exp(-Δt / τ)`` whatever the spacing; the white share has variance ``(1 - f) σ²``.
    """

    def __init__(self, bodies: Sequence[RigidBody], config: TrackerConfig | None = None,
                 faults: FaultConfig | None = None, seed: int | None = 0) -> None:
        if not bodies:
            raise ValueError("Optotrak needs at least one rigid body")
        names = [b.name for b in bodies]
        if len(set(names)) != len(names):
            raise ValueError(f"rigid body names must be unique, got {names}")
        self.bodies = tuple(bodies)
        self.config = config or TrackerConfig()
        self.faults = faults or FaultConfig()
        # Separate streams: switching a fault or the drift on does not change the white noise
        # sequence (spawn's first two children are those of spawn(2), the streams before the drift).
        noise_seq, fault_seq, drift_seq = np.random.SeedSequence(seed).spawn(3)
        self._noise_rng = np.random.default_rng(noise_seq)
        self._fault_rng = np.random.default_rng(fault_seq)
        self._drift_rng = np.random.default_rng(drift_seq)
        k, n_max = len(bodies), max(b.marker_count for b in bodies)
        self._exists = np.zeros((k, n_max), dtype=bool)
        self._markers = np.zeros((k, n_max, 3))
        self._normals = np.zeros((k, n_max, 3))
        for i, body in enumerate(bodies):
            n = body.marker_count
            self._exists[i, :n] = True
            self._markers[i, :n] = body.markers
            self._normals[i, :n] = body.normals
            # Padding copies a real marker so padded fits stay well conditioned; weight 0.
            self._markers[i, n:] = body.markers[0]
            self._normals[i, n:] = body.normals[0]
        self._totals = self._exists.sum(axis=1)
        self._cos_cone = math.cos(math.radians(self.config.visibility_cone_deg))
        self._sigma = self.config.sigma_m
        if self.config.drifts:
            fraction = self.config.noise_correlated_fraction
            self._sigma = self.config.sigma_m * math.sqrt(1.0 - fraction)
            self._sigma_drift = self.config.sigma_m * math.sqrt(fraction)
        self._drift: np.ndarray | None = None
        self._drift_time_s = 0.0
        volume = self.config.volume
        self._tan_xy = np.array([math.tan(math.radians(volume.half_angle_horizontal_deg)),
                                 math.tan(math.radians(volume.half_angle_vertical_deg))])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)

    def _as_poses(self, loc_T_bodies) -> np.ndarray:
        if isinstance(loc_T_bodies, Mapping):
            loc_T_bodies = [loc_T_bodies[name] for name in self.names]
        poses = np.asarray(loc_T_bodies, dtype=float)
        if poses.shape != (len(self.bodies), 4, 4):
            raise ValueError(f"expected {len(self.bodies)} poses of shape (4, 4), got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("true body poses must be finite")
        return poses

    def true_marker_positions(self, loc_T_bodies) -> np.ndarray:
        """True marker positions ``(k, n_max, 3)`` in the localizer frame (padded rows repeat
        marker 0)."""
        poses = self._as_poses(loc_T_bodies)
        return (np.einsum("kij,knj->kni", poses[:, :3, :3], self._markers) + poses[:, None, :3, 3])

    def marker_view_angles_deg(self, loc_T_bodies) -> np.ndarray:
        """Angle ``(k, n_max)`` between each marker's emission axis and its line of sight to
        the camera [deg]; a marker is seen only below the visibility cone."""
        poses = self._as_poses(loc_T_bodies)
        points = self.true_marker_positions(poses)
        normals = np.einsum("kij,knj->kni", poses[:, :3, :3], self._normals)
        to_camera = -points / np.linalg.norm(points, axis=-1, keepdims=True)
        return np.degrees(np.arccos(np.clip(np.sum(normals * to_camera, axis=-1), -1.0, 1.0)))

    def _drift_at(self, time_s: float | None, shape: tuple[int, ...]) -> np.ndarray:
        """The correlated share of the marker noise ``shape`` [m] at ``time_s`` (class docstring).

        Without a time the frame stands outside any sequence: an independent draw from the
        stationary distribution, leaving the process where it was. A time before the last
        frame's (a restarted clock) starts the process afresh.
        """
        step = self._drift_rng.standard_normal(shape) * self._sigma_drift
        if time_s is None:
            return step
        if self._drift is None or time_s < self._drift_time_s:
            self._drift = step
        else:
            rho = math.exp(-(time_s - self._drift_time_s) / self.config.noise_correlation_time_s)
            self._drift = rho * self._drift + math.sqrt(1.0 - rho * rho) * step
        self._drift_time_s = float(time_s)
        return self._drift

    def measure(self, loc_T_bodies, time_s: float | None = None) -> tuple[BodyMeasurement, ...]:
        """Simulate one frame for the bodies' true poses (sequence or name -> pose mapping),
        measured at ``time_s`` [s] (needed only for the drift to run on between frames)."""
        cfg = self.config
        poses = self._as_poses(loc_T_bodies)
        rot, trans = poses[:, :3, :3], poses[:, :3, 3]
        rot_t = np.swapaxes(rot, -1, -2)
        true = self._markers @ rot_t + trans[:, None, :]
        normals = self._normals @ rot_t
        cos_view = -np.sum(normals * true, axis=-1) / np.sqrt(np.sum(true * true, axis=-1))
        depth = true[..., 2]
        in_volume = ((depth >= cfg.volume.near_m) & (depth <= cfg.volume.far_m) & self._exists
                     & (np.abs(true[..., :2]) <= depth[..., None] * self._tan_xy).all(axis=-1))
        facing = cos_view >= self._cos_cone
        seen = in_volume & facing

        measured = true + self._noise_rng.standard_normal(true.shape) * self._sigma
        if cfg.drifts:
            measured += self._drift_at(time_s, true.shape)
        if self.faults.outlier_probability > 0.0:
            outlier = seen & (self._fault_rng.random(seen.shape) < self.faults.outlier_probability)
            direction = self._fault_rng.standard_normal(true.shape)
            direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
            size = self._fault_rng.uniform(self.faults.outlier_min_mm, self.faults.outlier_max_mm,
                                           seen.shape) * MM
            measured = measured + np.where(outlier[..., None], direction * size[..., None], 0.0)
        if cfg.resolution_mm > 0.0:
            step = cfg.resolution_mm * MM
            measured = np.rint(measured * (1.0 / step)) * step

        used = seen.copy()
        fit_pose, residual, ok = fit_rigid(self._markers, measured, used)
        threshold = cfg.max_marker_residual_mm * MM
        rejected = np.zeros_like(used)
        too_far = used & (residual > threshold)
        if too_far.any():  # rare path: only frames with outliers
            for i in np.flatnonzero(ok & too_far.any(axis=1)):
                fit_pose[i], residual[i], ok[i], used[i], rejected[i] = self._reject_outliers(
                    self._markers[i], measured[i], used[i], threshold)

        # Per-body summaries in one go, then plain Python per body (k is 2).
        n_used = used.sum(axis=1)
        rms_mm = np.sqrt((residual * residual * used).sum(axis=1) / np.maximum(n_used, 1)) / MM
        positions = measured.copy()
        positions[~seen] = np.nan
        n_seen = seen.sum(axis=1).tolist()
        n_in_volume = in_volume.sum(axis=1).tolist()
        n_used, rms_mm, ok = n_used.tolist(), rms_mm.tolist(), ok.tolist()
        any_rejected = rejected.any(axis=1).tolist()
        results = []
        for i, body in enumerate(self.bodies):
            n = body.marker_count
            if n_used[i] == n and ok[i]:  # the common case: every marker seen and fitted
                results.append(BodyMeasurement(body.name, DrfVisibility.OK, fit_pose[i], n, n, rms_mm[i], "",
                                               positions[i, :n], used[i, :n]))
                continue
            reasons = self._reasons(i, n, in_volume[i, :n], facing[i, :n], cos_view[i, :n],
                                    true[i, :n], rejected[i, :n] if any_rejected[i] else None)
            if ok[i] and n_used[i] >= cfg.min_markers:
                results.append(BodyMeasurement(body.name, DrfVisibility.PARTIALLY_VISIBLE, fit_pose[i],
                                               n_used[i], n, rms_mm[i], "; ".join(reasons),
                                               positions[i, :n], used[i, :n]))
                continue
            if n_in_volume[i] < cfg.min_markers:
                status = DrfVisibility.OUT_OF_VOLUME
            else:
                status = DrfVisibility.NOT_VISIBLE
                if n_seen[i] >= cfg.min_markers:
                    reasons.append(f"the {n_seen[i]} markers seen do not fit the rigid body within "
                                   f"{cfg.max_marker_residual_mm:.2f} mm")
                else:
                    reasons.append(f"only {n_seen[i]} markers seen, {cfg.min_markers} needed for a pose")
            results.append(BodyMeasurement(body.name, status, None, 0, n, float("nan"),
                                           "; ".join(reasons), positions[i, :n], np.zeros(n, dtype=bool)))
        return tuple(results)

    def _reject_outliers(self, model: np.ndarray, measured: np.ndarray, used: np.ndarray,
                         threshold: float):
        """Drop the marker whose removal leaves the best fit, until every residual is within
        ``threshold`` or only ``min_markers`` remain (then the fit is refused)."""
        used = used.copy()
        rejected = np.zeros_like(used)
        while True:
            pose, residual, ok = fit_rigid(model, measured, used)
            if not ok or not np.any(used & (residual > threshold)):
                return pose, residual, bool(ok), used, rejected
            if np.count_nonzero(used) <= self.config.min_markers:
                return pose, residual, False, used, rejected
            candidates = np.flatnonzero(used)
            masks = np.repeat(used[None, :], len(candidates), axis=0)
            masks[np.arange(len(candidates)), candidates] = False
            _, cand_residual, cand_ok = fit_rigid(model[None], measured[None], masks)
            cand_rms = np.sqrt(np.sum(np.where(masks, cand_residual ** 2, 0.0), axis=1)
                               / np.maximum(masks.sum(axis=1), 1))
            cand_rms[~cand_ok] = np.inf
            drop = candidates[int(np.argmin(cand_rms))]
            used[drop] = False
            rejected[drop] = True

    def _reasons(self, i, n, in_volume, facing, cos_view, true, rejected) -> list[str]:
        """Why some markers of body ``i`` did not count, one phrase per cause."""
        cfg = self.config
        reasons = []
        outside = np.flatnonzero(~in_volume)
        if outside.size:
            reasons.append(f"{outside.size} of {n} markers outside the measurement volume "
                           f"({cfg.volume.describe_outside(true[outside[0]])})")
        away = np.flatnonzero(in_volume & ~facing)
        if away.size:
            worst = float(np.degrees(np.arccos(np.clip(np.min(cos_view[away]), -1.0, 1.0))))
            reasons.append(f"{away.size} of {n} markers face away from the tracker "
                           f"(up to {worst:.1f} deg > visibility cone {cfg.visibility_cone_deg:.1f} deg)")
        if rejected is not None:
            idx = np.flatnonzero(rejected)
            reasons.append(f"marker{'s' if idx.size > 1 else ''} {', '.join(map(str, idx.tolist()))} "
                           f"rejected as outlier{'s' if idx.size > 1 else ''} (residual > "
                           f"{cfg.max_marker_residual_mm:.2f} mm)")
        return reasons


# --------------------------------------------------------------------------- the stream

class TrackerStream:
    """Frame sequencing around an :class:`Optotrak`: what a driver delivers frame by frame.

    ``next_frame(time_s, loc_T_bodies)`` returns the :class:`Frame` to publish, or None when
    the frame is dropped (fault injection; the frame number still advances, so consumers
    see the gap). ``loc_T_bodies=None`` means the simulator has no fresh ground truth: every
    DRF gets NO_GROUND_TRUTH with ``reason`` and no pose. While a freeze is active (fault
    injection) the last frame delivered is returned again verbatim with ``frozen=True``,
    the way a hung driver repeats itself; it is the only way an old pose is ever repeated.
    The frames' times drive the drift of a correlated noise share (:class:`Optotrak`).
    """

    def __init__(self, optotrak: Optotrak) -> None:
        self.optotrak = optotrak
        self.faults = optotrak.faults
        self.frame_number = 0
        self._start_s: float | None = None
        self._last: Frame | None = None
        self._rng = np.random.default_rng(np.random.SeedSequence(
            optotrak._fault_rng.integers(2 ** 63)))

    def frozen_at(self, time_s: float) -> bool:
        """Whether the injected freeze covers ``time_s`` (needs a first frame)."""
        if self.faults.freeze_after_s <= 0.0 or self._start_s is None:
            return False
        elapsed = time_s - self._start_s
        if elapsed < self.faults.freeze_after_s:
            return False
        return self.faults.freeze_duration_s <= 0.0 or \
            elapsed < self.faults.freeze_after_s + self.faults.freeze_duration_s

    def next_frame(self, time_s: float, loc_T_bodies=None, reason: str = "no ground truth") -> Frame | None:
        if self._start_s is None:
            self._start_s = float(time_s)
        if self._last is not None and self.frozen_at(time_s):
            return dataclasses.replace(self._last, frozen=True)
        self.frame_number += 1
        if self.faults.dropout_probability > 0.0 and self._rng.random() < self.faults.dropout_probability:
            return None
        if loc_T_bodies is None:
            bodies = tuple(BodyMeasurement(b.name, DrfVisibility.NO_GROUND_TRUTH, None, 0, b.marker_count,
                                           float("nan"), reason) for b in self.optotrak.bodies)
        else:
            bodies = self.optotrak.measure(loc_T_bodies, time_s)
        self._last = Frame(self.frame_number, float(time_s), bodies)
        return self._last
