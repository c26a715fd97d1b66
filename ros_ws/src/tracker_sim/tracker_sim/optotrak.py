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
loops), so a frame with two DRFs costs well under a millisecond. The bodies, volume, model
and faults are :mod:`tracker_sim.tracker_config`'s, the fit and its predicted covariance
:mod:`tracker_sim.pose_fit`'s; this module re-exports them. Lengths and the localizer frame
are as in :mod:`tracker_sim.tracker_config`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from targeting_core.contract import DrfVisibility
from tracker_sim.pose_fit import fit_rigid, predicted_pose_covariance
from tracker_sim.tracker_config import MM, FaultConfig, MeasurementVolume, RigidBody, TrackerConfig

__all__ = [
    "RigidBody", "MeasurementVolume", "TrackerConfig", "FaultConfig",
    "BodyMeasurement", "Frame", "Optotrak", "TrackerStream", "fit_rigid",
    "predicted_pose_covariance", "PoseCovarianceCache",
]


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


# --------------------------------------------------------------------------- the covariance cache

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

class _Counts(NamedTuple):
    """Per-body figures of one frame, as plain lists (indexing numpy per body costs more)."""

    seen: list[int]
    in_volume: list[int]
    used: list[int]
    rms_mm: list[float]
    ok: list[bool]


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

    def measure(self, loc_T_bodies, time_s: float | None = None,
                unmeasured: Mapping[str, tuple[DrfVisibility, str]] | None = None) -> tuple[BodyMeasurement, ...]:
        """Simulate one frame for the bodies' true poses (sequence or name -> pose mapping),
        measured at ``time_s`` [s] (needed only for the drift to run on between frames).

        ``unmeasured`` names bodies whose true pose is unknown this frame (no robot pose for the
        tool, the pointer put away), each with the status and message to report; their entries
        in ``loc_T_bodies`` are ignored and no pose is reported for them. Their noise is drawn all the same,
        so the other bodies' measurements do not depend on which bodies are unmeasured."""
        unmeasured = unmeasured or {}
        poses = self._as_poses(loc_T_bodies)
        true, cos_view, in_volume, facing = self._view(poses)
        seen = in_volume & facing
        measured = self._measured(true, seen, time_s)
        fit_pose, residual, ok, used, rejected = self._fit(measured, seen)

        # Per-body summaries in one go, then plain Python per body (k is 2).
        n_used = used.sum(axis=1)
        rms_mm = np.sqrt((residual * residual * used).sum(axis=1) / np.maximum(n_used, 1)) / MM
        positions = measured.copy()
        positions[~seen] = np.nan
        counts = _Counts(seen.sum(axis=1).tolist(), in_volume.sum(axis=1).tolist(), n_used.tolist(),
                         rms_mm.tolist(), ok.tolist())
        any_rejected = rejected.any(axis=1).tolist()
        results = []
        for i, body in enumerate(self.bodies):
            n = body.marker_count
            if body.name in unmeasured:
                status, message = unmeasured[body.name]
                results.append(BodyMeasurement(body.name, status, None, 0, n, float("nan"), message))
                continue
            if counts.used[i] == n and counts.ok[i]:  # the common case: every marker seen and fitted
                results.append(BodyMeasurement(body.name, DrfVisibility.OK, fit_pose[i], n, n, counts.rms_mm[i], "",
                                               positions[i, :n], used[i, :n]))
                continue
            reasons = self._reasons(i, n, in_volume[i, :n], facing[i, :n], cos_view[i, :n],
                                    true[i, :n], rejected[i, :n] if any_rejected[i] else None)
            results.append(self._degraded(i, body, counts, reasons, fit_pose[i], positions[i, :n], used[i, :n]))
        return tuple(results)

    def _view(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """True marker positions ``(k, n_max, 3)``, the cosine of each marker's view angle, and
        which markers are inside the volume and face the camera ``(k, n_max)``."""
        rot, trans = poses[:, :3, :3], poses[:, :3, 3]
        rot_t = np.swapaxes(rot, -1, -2)
        true = self._markers @ rot_t + trans[:, None, :]
        normals = self._normals @ rot_t
        cos_view = -np.sum(normals * true, axis=-1) / np.sqrt(np.sum(true * true, axis=-1))
        depth = true[..., 2]
        volume = self.config.volume
        in_volume = ((depth >= volume.near_m) & (depth <= volume.far_m) & self._exists
                     & (np.abs(true[..., :2]) <= depth[..., None] * self._tan_xy).all(axis=-1))
        return true, cos_view, in_volume, cos_view >= self._cos_cone

    def _measured(self, true: np.ndarray, seen: np.ndarray, time_s: float | None) -> np.ndarray:
        """The marker positions as measured: noise (white, then drift), outliers, quantisation."""
        cfg = self.config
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
        return measured

    def _fit(self, measured: np.ndarray, seen: np.ndarray):
        """The fit of every body to its seen markers, refitted without outliers where a
        residual exceeds ``max_marker_residual_mm``: ``(pose, residual, ok, used, rejected)``."""
        used = seen.copy()
        fit_pose, residual, ok = fit_rigid(self._markers, measured, used)
        threshold = self.config.max_marker_residual_mm * MM
        rejected = np.zeros_like(used)
        too_far = used & (residual > threshold)
        if too_far.any():  # rare path: only frames with outliers
            for i in np.flatnonzero(ok & too_far.any(axis=1)):
                fit_pose[i], residual[i], ok[i], used[i], rejected[i] = self._reject_outliers(
                    self._markers[i], measured[i], used[i], threshold)
        return fit_pose, residual, ok, used, rejected

    def _degraded(self, i: int, body: RigidBody, counts: _Counts, reasons: list[str], fit_pose: np.ndarray,
                  positions: np.ndarray, used: np.ndarray) -> BodyMeasurement:
        """The measurement of body ``i`` when not every marker counted: PARTIALLY_VISIBLE if a
        pose was still fitted, else OUT_OF_VOLUME or NOT_VISIBLE with the reason."""
        cfg = self.config
        n = body.marker_count
        if counts.ok[i] and counts.used[i] >= cfg.min_markers:
            return BodyMeasurement(body.name, DrfVisibility.PARTIALLY_VISIBLE, fit_pose, counts.used[i], n,
                                   counts.rms_mm[i], "; ".join(reasons), positions, used)
        if counts.in_volume[i] < cfg.min_markers:
            status = DrfVisibility.OUT_OF_VOLUME
        else:
            status = DrfVisibility.NOT_VISIBLE
            if counts.seen[i] >= cfg.min_markers:
                reasons.append(f"the {counts.seen[i]} markers seen do not fit the rigid body within "
                               f"{cfg.max_marker_residual_mm:.2f} mm")
            else:
                reasons.append(f"only {counts.seen[i]} markers seen, {cfg.min_markers} needed for a pose")
        return BodyMeasurement(body.name, status, None, 0, n, float("nan"), "; ".join(reasons), positions,
                               np.zeros(n, dtype=bool))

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

    def next_frame(self, time_s: float, loc_T_bodies=None, reason: str = "no ground truth",
                   unmeasured: Mapping[str, tuple[DrfVisibility, str]] | None = None) -> Frame | None:
        """The next frame (class docstring); ``unmeasured`` as in :meth:`Optotrak.measure`."""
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
            bodies = self.optotrak.measure(loc_T_bodies, time_s, unmeasured)
        self._last = Frame(self.frame_number, float(time_s), bodies)
        return self._last
