"""What the optical tracker model measures and how (numpy only, no ROS): the rigid bodies
(DRFs) with their markers, the measurement volume, the measurement model and the injected
faults. :mod:`tracker_sim.optotrak` simulates frames from them.

Lengths are metres unless a name says ``_mm``; the localizer frame follows the Optotrak
convention: z is the viewing axis, pointing away from the camera into the scene, the camera
sits at the origin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["MM", "RigidBody", "MeasurementVolume", "TrackerConfig", "FaultConfig"]

MM = 1e-3
"""Metres per millimetre."""


def _require_finite_non_negative(what: str, config: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(config, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{what}: {name} must be finite and >= 0, got {value}")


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

    def view_angles_deg(self, loc_T_body: np.ndarray) -> np.ndarray:
        """Angle ``(..., n)`` [deg] between each marker's emission axis and its line of sight to
        the camera (at the localizer's origin) for poses ``(..., 4, 4)``: what the visibility cone
        is held against, for many candidate poses at once."""
        pose = np.asarray(loc_T_body, dtype=float)
        rot_t = np.swapaxes(pose[..., :3, :3], -1, -2)
        points = self.markers @ rot_t + pose[..., None, :3, 3]
        normals = self.normals @ rot_t
        cos_view = -np.sum(normals * points, axis=-1) / np.linalg.norm(points, axis=-1)
        return np.degrees(np.arccos(np.clip(cos_view, -1.0, 1.0)))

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


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """The tracker's measurement model (Certus-like defaults); fields by keyword only (nine
    figures of one unit are too easy to swap by position)."""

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
        _require_finite_non_negative("tracker", self, ("noise_lateral_mm", "noise_depth_mm", "resolution_mm",
                                                       "noise_correlation_time_s"))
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
        _require_finite_non_negative("faults", self, ("freeze_after_s", "freeze_duration_s"))
