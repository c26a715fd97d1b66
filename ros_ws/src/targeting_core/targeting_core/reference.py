"""The reference DRF of a goal (ROS-free): targets held in a DRF's frame, and the watch that
says when the frame a target is held in moved.

A target in ``base_drf`` or ``patient_drf`` is re-expressed from every tracker frame: the
loop measures ``ref_T_tool_i = inv(loc_T_ref_i) @ loc_T_tool_i`` frame by frame (both poses
from the same tracker frame), so a camera that moves between or during measurements cancels
out, and judges the residual ``inv(ref_T_tool) @ ref_T_target``.

Noise. With ``loc_T_ref_hat = loc_T_ref @ exp(η)`` (η in the reference frame) and
``loc_T_tool_hat = loc_T_tool @ exp(ε)`` (ε in the tool frame), to first order
``ref_T_tool_hat = ref_T_tool @ exp(ε − Ad(tool_T_ref) η)``: the relative pose's covariance in
the tool frame is ``Σ_tool + Ad(tool_T_ref) Σ_ref Ad(tool_T_ref)ᵀ`` (the DRFs' marker noises
are independent). Its rotation part reaches the translation through the lever arm between
the two DRFs; the stopping rule sees it because the tracker's stated per-frame covariance of
the reference (``DrfStatus.pose_covariance``) enters the floor of the measurement
(:func:`relative_noise`).

A target in ``localizer`` is fixed to the camera instead: if the camera is bumped, the
target moves with it relative to the patient and the robot. :class:`ReferenceWatch` compares
the base DRF's pose in each measurement (the robot is still then) with its pose in the goal's
first one: a difference beyond their joint noise means the localizer moved relative to the
robot, and the goal ends REFERENCE_MOVED.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.stats import chi2

from targeting_core import se3
from targeting_core.contract import LOCALIZER
from targeting_core.measurement import FrameNoise, Measurement, MeasurementError, average_frames


def relative_frames(loc_T_reference: np.ndarray, loc_T_tool: np.ndarray) -> np.ndarray:
    """``ref_T_tool`` per tracker frame, from frames ``(n, 4, 4)`` of both DRFs taken together."""
    loc_T_reference = np.asarray(loc_T_reference, dtype=float)
    loc_T_tool = np.asarray(loc_T_tool, dtype=float)
    if loc_T_reference.shape != loc_T_tool.shape:
        raise MeasurementError(f"reference frames {loc_T_reference.shape} do not pair with tool frames "
                               f"{loc_T_tool.shape}")
    return se3.inverse(loc_T_reference) @ loc_T_tool


def relative_noise(tool_noise: FrameNoise | None, reference_noise: FrameNoise | None,
                   tool_T_reference: np.ndarray) -> FrameNoise | None:
    """The per-frame noise of ``ref_T_tool`` (tool frame; module docstring), or None unless the
    tracker states both DRFs' noise. The drift figures are the tool's (one tracker)."""
    if tool_noise is None or reference_noise is None:
        return None
    adj = se3.adjoint(tool_T_reference)
    covariance = tool_noise.frame_covariance + adj @ reference_noise.frame_covariance @ adj.T
    return dataclasses.replace(tool_noise, frame_covariance=covariance)


REFERENCE_MOVED_ALPHA = 1e-6
"""Chance that one comparison of :class:`ReferenceWatch` calls a still reference moved (the
χ² test's level). ``/targeting`` compares at every look of a measurement: at the defaults (6
looks, up to 101 measurements) at most 606 comparisons, so fewer than 1 goal in 1,000 ends
REFERENCE_MOVED by chance even at the iteration limit (a typical goal makes ~20)."""


class ReferenceWatch:
    """Whether a DRF that should be still in the tracker's frame (the base DRF: the camera and
    the robot base are both fixed to the world) moved since the first measurement.

    Each :meth:`check` averages the DRF's frames of one measurement and tests the twist
    ``log(inv(loc_T_ref_0) @ loc_T_ref_j)`` against zero with a χ² test (6 degrees of freedom)
    in the covariance ``Σ_0 + Σ_j`` of the two means (each floored by the tracker's stated
    noise, drift included); ``alpha`` is the test's level.
    """

    def __init__(self, name: str, alpha: float = REFERENCE_MOVED_ALPHA) -> None:
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        self.name = name
        self.threshold = float(chi2.isf(alpha, 6))
        self.first: Measurement | None = None

    def check(self, loc_T_reference: np.ndarray, noise: FrameNoise | None) -> str | None:
        """None while the reference is where it was; else what moved, in words."""
        current = average_frames(loc_T_reference, noise)
        if self.first is None:
            self.first = current
            return None
        twist = se3.se3_log(se3.inverse(self.first.loc_T_tool) @ current.loc_T_tool)
        # Both covariances in their own mean's frame; the two frames differ by the move only.
        covariance = self.first.covariance + current.covariance
        covariance = covariance + 1e-12 * np.trace(covariance) * np.eye(6)
        statistic = float(twist @ np.linalg.solve(covariance, twist))
        if statistic <= self.threshold:
            return None
        moved_mm, moved_deg = (float(v) for v in se3.distance_mm_deg(self.first.loc_T_tool, current.loc_T_tool))
        return (f"{self.name} moved {moved_mm:.2f} mm / {moved_deg:.3f} deg in the {LOCALIZER} frame since the "
                f"goal's first measurement (chi2 {statistic:.0f} > {self.threshold:.0f}, beyond its noise): the "
                "camera or the robot base was moved; the target is held in the camera's frame")


__all__ = ["REFERENCE_MOVED_ALPHA", "ReferenceWatch", "relative_frames", "relative_noise"]
