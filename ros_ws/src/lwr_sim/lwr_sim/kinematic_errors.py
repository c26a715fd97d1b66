"""The true robot's kinematic errors (numpy only: no ROS, no Pinocchio): their parameters,
and their sizing so that their median effect on the flange pose over a workspace sample is a
requested position and orientation error.

:func:`lwr_sim.kinematics.sample_kinematic_errors` sizes them on the LWR 4+ model; the sizing
here sees the model only through the median errors it reports for candidate errors.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from targeting_core import se3

__all__ = ["KinematicErrors", "pose_difference", "check_magnitudes", "scaled_errors", "MedianErrors"]

MedianErrors = Callable[["KinematicErrors"], tuple[float, float]]
"""Median flange position [mm] and orientation [deg] error that errors cause over a workspace sample."""

@dataclasses.dataclass(frozen=True)
class KinematicErrors:
    """Differences of the true robot from the nominal model.

    ``joint_offsets`` [rad] are added to the commanded joints; ``joint_placement_twists``
    (7, 6) and ``tcp_placement_twist`` (6,) are twists (v [m], omega [rad]) right-multiplied
    onto the URDF joint placements and the flange placement.
    """

    joint_offsets: np.ndarray
    joint_placement_twists: np.ndarray
    tcp_placement_twist: np.ndarray
    seed: int | None = None
    median_position_error_mm: float = 0.0
    median_orientation_error_deg: float = 0.0

    @staticmethod
    def zero() -> KinematicErrors:
        return KinematicErrors(np.zeros(7), np.zeros((7, 6)), np.zeros(6))

    @property
    def is_zero(self) -> bool:
        return not (np.any(self.joint_offsets) or np.any(self.joint_placement_twists)
                    or np.any(self.tcp_placement_twist))

    def describe(self) -> dict:
        """The error parameters in mm and degrees, for logs and reports."""
        return {
            "seed": self.seed,
            "median_position_error_mm": round(self.median_position_error_mm, 4),
            "median_orientation_error_deg": round(self.median_orientation_error_deg, 4),
            "joint_offsets_deg": np.degrees(self.joint_offsets).round(4).tolist(),
            "joint_placement_translation_mm": (self.joint_placement_twists[:, :3] * 1e3).round(4).tolist(),
            "joint_placement_rotation_deg": np.degrees(self.joint_placement_twists[:, 3:]).round(4).tolist(),
            "tcp_placement_translation_mm": (self.tcp_placement_twist[:3] * 1e3).round(4).tolist(),
            "tcp_placement_rotation_deg": np.degrees(self.tcp_placement_twist[3:]).round(4).tolist(),
        }


def pose_difference(a_T_b: np.ndarray, a_T_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(|p_b - p_c| [mm], angle between the rotations [deg])``, batched."""
    a_T_b, a_T_c = np.asarray(a_T_b, dtype=float), np.asarray(a_T_c, dtype=float)
    position_mm = np.linalg.norm(a_T_b[..., :3, 3] - a_T_c[..., :3, 3], axis=-1) * 1e3
    rel = np.swapaxes(a_T_b[..., :3, :3], -1, -2) @ a_T_c[..., :3, :3]
    return position_mm, se3.rotation_angle_deg(rel)

# Relative sizes of the error parameters before scaling (rotational: rad, translational: m).
# Rotational errors sit mostly at the wrist and the flange mounting (little lever arm), the
# proximal joints carry about 2 % of them each: otherwise 1 deg at the flange would mean
# ~10 mm at the flange, far from the paper's 1 mm / 1 deg robot.
_OFFSET_WEIGHTS = np.array([0.02, 0.02, 0.03, 0.03, 0.15, 0.20, 0.30])
_TWIST_WEIGHTS = np.array([0.02, 0.02, 0.03, 0.03, 0.15, 0.20, 0.30])
_TCP_ROTATION_WEIGHT = 1.0
_LENGTH_WEIGHTS = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5])
_TCP_TRANSLATION_WEIGHT = 0.5


def check_magnitudes(position_mm: float, orientation_deg: float) -> None:
    """Raise ValueError unless errors of these median sizes can be asked for: finite, >= 0, and
    no orientation error without a position error."""
    if not (position_mm >= 0 and orientation_deg >= 0 and math.isfinite(position_mm)
            and math.isfinite(orientation_deg)):
        raise ValueError(f"error magnitudes must be finite and >= 0, got {position_mm} mm, {orientation_deg} deg")
    if position_mm == 0 and orientation_deg != 0:
        raise ValueError("an orientation error without any position error is not realisable "
                         "(rotational joint errors always move the flange)")


def scaled_errors(seed: int, position_mm: float, orientation_deg: float,
                  median_errors: MedianErrors) -> KinematicErrors:
    """Seeded errors whose ``median_errors`` are ``position_mm`` (> 0) and ``orientation_deg``.

    The seed picks the direction of the error vector; two scale factors, one for the
    rotational parameters (joint offsets, twist errors, flange rotation) and one for the
    translational ones (link placement and flange translation), are then solved for so that
    the medians match exactly.
    """
    build = _error_direction(seed)
    s_rot = _rotation_scale(build, orientation_deg, median_errors)
    rot_only_mm, _ = median_errors(build(s_rot, 0.0))
    if rot_only_mm >= position_mm:
        raise ValueError(f"orientation error {orientation_deg} deg alone moves the flange by "
                         f"{rot_only_mm:.3f} mm (median); ask for a larger position error")
    errors = build(s_rot, _translation_scale(build, s_rot, position_mm, median_errors))
    med_mm, med_deg = median_errors(errors)
    return dataclasses.replace(errors, median_position_error_mm=med_mm,
                               median_orientation_error_deg=med_deg)


def _error_direction(seed: int) -> Callable[[float, float], KinematicErrors]:
    """The seed's error vector, as errors for a rotational and a translational scale."""
    rng = np.random.default_rng(seed)
    offsets = rng.standard_normal(7) * _OFFSET_WEIGHTS
    twist_rot = np.zeros((7, 3))
    twist_rot[:, :2] = rng.standard_normal((7, 2)) * _TWIST_WEIGHTS[:, None]
    tcp_rot = rng.standard_normal(3) * _TCP_ROTATION_WEIGHT
    lengths = rng.standard_normal((7, 3)) * _LENGTH_WEIGHTS[:, None]
    tcp_trans = rng.standard_normal(3) * _TCP_TRANSLATION_WEIGHT

    def build(s_rot: float, s_trans: float) -> KinematicErrors:
        twists = np.concatenate([lengths * s_trans, twist_rot * s_rot], axis=1)
        return KinematicErrors(offsets * s_rot, twists,
                               np.concatenate([tcp_trans * s_trans, tcp_rot * s_rot]), seed)

    return build


def _rotation_scale(build: Callable[[float, float], KinematicErrors], orientation_deg: float,
                    median_errors: MedianErrors) -> float:
    """Orientation depends only on the rotational parameters and is almost linear in them."""
    s_rot = 0.0
    if orientation_deg > 0:
        s_rot = math.radians(orientation_deg)
        for _ in range(6):
            _, angle = median_errors(build(s_rot, 0.0))
            s_rot *= orientation_deg / angle
    return s_rot


def _translation_scale(build: Callable[[float, float], KinematicErrors], s_rot: float, position_mm: float,
                       median_errors: MedianErrors) -> float:
    """Bisection on the translational scale (the median position error grows with it)."""
    lo, hi = 0.0, position_mm * 1e-3
    while median_errors(build(s_rot, hi))[0] < position_mm:
        hi *= 2.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if median_errors(build(s_rot, mid))[0] < position_mm:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-9:
            break
    return 0.5 * (lo + hi)
