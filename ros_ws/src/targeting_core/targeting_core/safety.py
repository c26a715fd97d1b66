"""The safety envelope of a goal and the plausibility of its target, ROS-free.

A goal moves the tool from where it is at the start towards its target. However wrong the
calibration or the law, every commanded tool pose must stay inside an envelope around that
straight path: within ``radius_mm`` of the segment from the start position to the target
position, and within ``angle_deg`` of the geodesic (the shortest rotation) from the start
orientation to the target orientation. The paper's law with a calibration error N^θ beyond
60° spirals away from the target (``law.spectral_radius`` > 1); the envelope stops it before
the arm has wandered far.

Poses are the tool as the robot model places it, ``base_T_tool = base_T_tcp @ X̂``, so the
envelope is where the tool goes, whatever the hand-eye offset. The target end is fixed at the
goal's first measurement: ``base_T_tool_start @ tool_T_target``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from targeting_core import se3

__all__ = ["SafetyError", "Envelope", "GoalEnvelope", "target_distance_problem"]


class SafetyError(ValueError):
    """An envelope that cannot be built (bad poses or limits)."""


@dataclasses.dataclass(frozen=True)
class Envelope:
    """A tube of ``radius_mm`` around the segment between two tool positions and a cone of
    ``angle_deg`` around the geodesic between their orientations (poses in metres)."""

    base_T_start: np.ndarray
    base_T_end: np.ndarray
    radius_mm: float
    angle_deg: float
    tcp_T_tool: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    """The tool on the flange (X̂), for :meth:`flange_problem`."""
    free_axis: np.ndarray | None = None
    """An axis of the tool frame whose rotation is free (a line goal's guide axis, its roll
    about it chosen and re-chosen): the angle is then that of the axis from the arc its
    direction sweeps, not of the whole orientation from the geodesic."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0
                and math.isfinite(self.angle_deg) and 0 < self.angle_deg <= 180):
            raise SafetyError(f"envelope must be > 0 mm and in (0, 180] deg, got {self.radius_mm} mm, "
                              f"{self.angle_deg} deg")
        for name in ("base_T_start", "base_T_end", "tcp_T_tool"):
            try:
                object.__setattr__(self, name, se3.validate_pose(np.array(getattr(self, name), dtype=float), name))
            except se3.PoseError as exc:
                raise SafetyError(str(exc)) from None
        if self.free_axis is not None:
            axis = np.asarray(self.free_axis, dtype=float)
            norm = float(np.linalg.norm(axis)) if axis.shape == (3,) and np.all(np.isfinite(axis)) else 0.0
            if norm == 0.0:
                raise SafetyError(f"free axis must be a finite nonzero 3-vector, got {self.free_axis!r}")
            object.__setattr__(self, "free_axis", axis / norm)

    @classmethod
    def around_goal(cls, base_T_tcp_start: np.ndarray, tcp_T_tool_hat: np.ndarray, tool_T_target: np.ndarray,
                    radius_mm: float, angle_deg: float, free_axis: np.ndarray | None = None) -> Envelope:
        """The envelope of a goal from its first measurement: the tool model at the start and
        the target reached from it through the calibration."""
        base_T_tool = np.asarray(base_T_tcp_start, dtype=float) @ np.asarray(tcp_T_tool_hat, dtype=float)
        return cls(base_T_tool, base_T_tool @ np.asarray(tool_T_target, dtype=float), radius_mm, angle_deg,
                   np.asarray(tcp_T_tool_hat, dtype=float), free_axis)

    def deviation(self, base_T_tool: np.ndarray) -> tuple[float, float]:
        """``(distance from the segment [mm], angle from the geodesic [deg])`` of a tool pose."""
        pose = np.asarray(base_T_tool, dtype=float)
        p, a, b = pose[:3, 3], self.base_T_start[:3, 3], self.base_T_end[:3, 3]
        ab = b - a
        length2 = float(ab @ ab)
        s = 0.0 if length2 == 0.0 else min(max(float((p - a) @ ab) / length2, 0.0), 1.0)
        distance_mm = float(np.linalg.norm(p - (a + s * ab))) * 1e3
        if self.free_axis is not None:
            return distance_mm, self._axis_angle_from_arc(pose[:3, :3] @ self.free_axis)
        return distance_mm, self._angle_from_geodesic(pose[:3, :3])

    def _axis_angle_from_arc(self, direction: np.ndarray) -> float:
        """The angle of a direction from the great-circle arc the free axis sweeps from its start
        direction to its end direction [deg]."""
        u0, u1 = self.base_T_start[:3, :3] @ self.free_axis, self.base_T_end[:3, :3] @ self.free_axis
        d = direction / np.linalg.norm(direction)

        def angle(u: np.ndarray, v: np.ndarray) -> float:
            return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(u @ v))

        to_ends = min(angle(u0, d), angle(u1, d))
        normal = np.cross(u0, u1)
        if np.linalg.norm(normal) < 1e-12:
            return math.degrees(to_ends)
        normal /= np.linalg.norm(normal)
        foot = d - (d @ normal) * normal
        if np.linalg.norm(foot) < 1e-12:
            return math.degrees(to_ends)
        foot /= np.linalg.norm(foot)
        on_arc = abs(angle(u0, foot) + angle(foot, u1) - angle(u0, u1)) < 1e-9
        return math.degrees(math.asin(min(abs(float(d @ normal)), 1.0)) if on_arc else to_ends)

    def _angle_from_geodesic(self, rotation: np.ndarray) -> float:
        """Closed form: with unit quaternions, the geodesic is ``q(φ) = (cos φ, sin φ n)`` for
        φ in [0, θ/2] relative to the start, and the angle to ``q_a`` is ``2 acos |q(φ)·q_a|``,
        so the closest point maximises ``|a cos φ + b sin φ|`` (a = w_a, b = n·v_a): at an end
        of the interval or where ``tan φ = b / a``."""
        r0 = self.base_T_start[:3, :3]
        omega = se3.so3_log(r0.T @ self.base_T_end[:3, :3])
        theta = float(np.linalg.norm(omega))
        x, y, z, w = se3.quat_from_matrix(r0.T @ rotation)
        a = float(w)
        b = float(np.dot(omega / theta, (x, y, z))) if theta > 0.0 else 0.0
        candidates = [0.0, theta / 2]
        peak = math.atan2(b, a)
        for phi in (peak - math.pi, peak, peak + math.pi):
            if 0.0 < phi < theta / 2:
                candidates.append(phi)
        best = max(abs(a * math.cos(phi) + b * math.sin(phi)) for phi in candidates)
        return math.degrees(2.0 * math.acos(min(best, 1.0)))

    def problem(self, base_T_tool: np.ndarray) -> str:
        """Why ``base_T_tool`` is outside the envelope, or '' when it is inside."""
        distance_mm, angle_deg = self.deviation(base_T_tool)
        if distance_mm <= self.radius_mm and angle_deg <= self.angle_deg:
            return ""
        return (f"left the safety envelope: tool {distance_mm:.1f} mm / {angle_deg:.1f} deg from the straight "
                f"path from its start to the target (envelope {self.radius_mm:g} mm / {self.angle_deg:g} deg)")


    def flange_problem(self, base_T_tcp: np.ndarray) -> str:
        """:meth:`problem` of the tool carried by a flange pose."""
        return self.problem(np.asarray(base_T_tcp, dtype=float) @ self.tcp_T_tool)


def target_distance_problem(origin_T_target: np.ndarray, limit_mm: float, origin: str = "the tool") -> str:
    """Why a target is absurdly far from ``origin`` (farther than ``limit_mm``), or ''."""
    translation = np.asarray(origin_T_target, dtype=float)[:3, 3]
    scale = float(np.max(np.abs(translation)))
    distance_mm = scale * float(np.linalg.norm(translation / scale)) * 1e3 if scale > 0 else 0.0
    if distance_mm <= limit_mm:
        return ""
    return (f"target {distance_mm:.4g} mm from {origin}, farther than the robot can move the tool "
            f"(max_target_distance_mm {limit_mm:g})")


@dataclasses.dataclass(frozen=True)
class GoalEnvelope:
    """A goal's envelope twice: around the tool model the robot is commanded to (through X̂),
    checked before every command, and around the tool the tracker measures, checked at every
    measurement. With a wrong X̂ the two differ (the tool's lever on a rotating flange is not
    where X̂ puts it); the measured one is where the tool truly went, at most one correction
    after it left."""

    commanded: Envelope
    measured: Envelope

    @classmethod
    def from_first_measurement(cls, base_T_tcp: np.ndarray, tcp_T_tool_hat: np.ndarray, frame_T_tool: np.ndarray,
                               tool_T_target: np.ndarray, radius_mm: float, angle_deg: float,
                               free_axis: np.ndarray | None = None) -> GoalEnvelope:
        """From the goal's first measurement: the reported flange pose, the measured tool pose
        (in the frame of the goal's target) and the residual ``tool_T_target``; ``free_axis``
        as :attr:`Envelope.free_axis`."""
        frame_T_tool = np.asarray(frame_T_tool, dtype=float)
        return cls(Envelope.around_goal(base_T_tcp, tcp_T_tool_hat, tool_T_target, radius_mm, angle_deg, free_axis),
                   Envelope(frame_T_tool, frame_T_tool @ np.asarray(tool_T_target, dtype=float), radius_mm, angle_deg,
                            free_axis=free_axis))

    def flange_problem(self, base_T_tcp: np.ndarray) -> str:
        """Why a commanded flange pose is outside (the tool model it carries), or ''."""
        return self.commanded.flange_problem(base_T_tcp)

    def measured_problem(self, frame_T_tool: np.ndarray) -> str:
        """Why a measured tool pose is outside, or ''."""
        problem = self.measured.problem(frame_T_tool)
        return f"{problem}, as the tracker measured it" if problem else ""
