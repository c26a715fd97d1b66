"""Quintic joint-space trajectories: all joints start and stop together, at rest, with zero
acceleration at both ends (no ROS).

``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` for ``tau = t / T`` in [0, 1]; its peak velocity
is ``15/8`` of the mean velocity (at ``tau = 1/2``) and its peak acceleration
``10 / sqrt(3)`` times ``|dq| / T^2``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["QuinticTrajectory", "motion_duration", "duration_scale_problem", "scaled_duration_problem",
           "PEAK_VELOCITY_FACTOR", "MIN_TIME_SCALE", "MAX_MOTION_DURATION_S"]

PEAK_VELOCITY_FACTOR = 15.0 / 8.0
"""Peak of ds/dtau: a quintic of duration T over dq peaks at 1.875 |dq| / T."""

MIN_TIME_SCALE = 1e-4
"""The smallest motion time multiplier (10,000 times faster than real time)."""

MAX_MOTION_DURATION_S = 3600.0
"""The longest motion a goal may ask for once scaled [s]: an hour; the longest real motion
of the arm at its slowest velocity scaling takes a few minutes."""


def scaled_duration_problem(scale: float, motion_s: float, max_duration_s: float, name: str,
                            what: str = "this motion") -> str:
    """Why ``scale`` times a motion of ``motion_s`` seconds is too long ('' if it is not);
    ``name`` is the scale's name in the message."""
    duration = scale * motion_s
    if duration <= max_duration_s:
        return ""
    return (f"{name} {scale:g} makes {what} last {duration:.3g} s, longer than the limit of "
            f"{max_duration_s:g} s (max_motion_duration)")


def duration_scale_problem(duration_scale: float, shortest_motion_s: float = 0.0,
                           max_duration_s: float = MAX_MOTION_DURATION_S) -> str:
    """Why a MoveToPose goal's ``duration_scale`` is refused ('' if it is not): it must be 0
    (the node's time scale) or at least :data:`MIN_TIME_SCALE`, and must not stretch the
    shortest motion the node makes (``shortest_motion_s``) beyond ``max_duration_s``."""
    if not (math.isfinite(duration_scale) and duration_scale >= 0.0):
        return f"duration_scale must be finite and >= 0, got {duration_scale}"
    if 0.0 < duration_scale < MIN_TIME_SCALE:
        return (f"duration_scale {duration_scale:g} is below the smallest time scale {MIN_TIME_SCALE:g} "
                "(0 means the node's time_scale)")
    return scaled_duration_problem(duration_scale, shortest_motion_s, max_duration_s, "duration_scale",
                                   f"even the shortest motion ({shortest_motion_s:g} s)")


def motion_duration(q_start: np.ndarray, q_goal: np.ndarray, velocity_limits: np.ndarray,
                    velocity_scaling: float = 1.0, min_duration: float = 0.0) -> float:
    """Shortest duration [s] of a quintic from ``q_start`` to ``q_goal`` whose peak joint
    velocities stay within ``velocity_scaling * velocity_limits``, but at least
    ``min_duration``."""
    dq = np.abs(np.asarray(q_goal, dtype=float) - np.asarray(q_start, dtype=float))
    limits = np.asarray(velocity_limits, dtype=float) * velocity_scaling
    if not (velocity_scaling > 0 and np.all(limits > 0)):
        raise ValueError("velocity limits and scaling must be > 0")
    return max(float(min_duration), float(np.max(PEAK_VELOCITY_FACTOR * dq / limits)))


@dataclasses.dataclass(frozen=True)
class QuinticTrajectory:
    """Rest-to-rest quintic from ``q_start`` to ``q_goal`` in ``duration`` seconds."""

    q_start: np.ndarray
    q_goal: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_start", np.asarray(self.q_start, dtype=float).copy())
        object.__setattr__(self, "q_goal", np.asarray(self.q_goal, dtype=float).copy())
        if self.q_start.shape != self.q_goal.shape:
            raise ValueError(f"start {self.q_start.shape} and goal {self.q_goal.shape} differ in shape")
        if not (self.duration >= 0 and math.isfinite(self.duration)):
            raise ValueError(f"duration must be finite and >= 0, got {self.duration}")

    def phase(self, t: float) -> tuple[float, float, float]:
        """``(s, ds/dt, d2s/dt2)`` at time ``t`` (clamped to [0, duration])."""
        if self.duration <= 0.0 or t >= self.duration:
            return 1.0, 0.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        tau = t / self.duration
        tau2 = tau * tau
        s = tau2 * tau * (10.0 - 15.0 * tau + 6.0 * tau2)
        ds = 30.0 * tau2 * (1.0 - tau) ** 2 / self.duration
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / self.duration / self.duration
        return s, ds, dds

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions, velocities and accelerations at time ``t`` [s]."""
        s, ds, dds = self.phase(t)
        delta = self.q_goal - self.q_start
        return self.q_start + s * delta, ds * delta, dds * delta

    def progress(self, t: float) -> float:
        """Fraction of the duration elapsed at ``t``, in [0, 1]."""
        if self.duration <= 0.0:
            return 1.0
        return min(1.0, max(0.0, t / self.duration))
