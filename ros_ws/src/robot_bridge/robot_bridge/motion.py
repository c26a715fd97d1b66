"""What the bridge decides without ROS: a motion's duration and its joint-space path as timed
points for a FollowJointTrajectory controller, a MoveToPose goal's duration checks, the joints
of a joint state in the chain's order, and the words for a controller's error codes.

The path is a rest-to-rest quintic ``q(t) = q0 + s(t/T) (q1 - q0)`` with
``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, sampled with positions, velocities and
accelerations so that joint_trajectory_controller's quintic spline between the points is the
same curve. Its peak joint speed is ``15/8 |q1 - q0| / T``, so the shortest ``T`` within the
speed limits ``v`` scaled by ``f`` is ``max_i 15/8 |dq_i| / (f v_i)``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["MotionError", "TimedPath", "motion_duration", "quintic_path", "duration_problem",
           "joints_from_state", "controller_failure", "PEAK_VELOCITY_FACTOR", "MIN_TIME_SCALE",
           "ERROR_CODE_NAMES"]

PEAK_VELOCITY_FACTOR = 15.0 / 8.0
"""Peak of ds/dtau of the quintic."""
MIN_TIME_SCALE = 1e-4
"""The smallest motion time multiplier a goal may ask for (0 means the node's)."""
POINT_PERIOD_S = 0.05
"""Time between the points of a path (at most: a path has at least MIN_POINTS)."""
MIN_POINTS = 5
MAX_POINTS = 200

ERROR_CODE_NAMES = {0: "SUCCESSFUL", -1: "INVALID_GOAL", -2: "INVALID_JOINTS", -3: "OLD_HEADER_TIMESTAMP",
                    -4: "PATH_TOLERANCE_VIOLATED", -5: "GOAL_TOLERANCE_VIOLATED"}
"""control_msgs/action/FollowJointTrajectory's Result error codes by value."""


class MotionError(ValueError):
    """A motion or a joint state the bridge cannot use (one-line reason)."""


@dataclasses.dataclass(frozen=True)
class TimedPath:
    """Points of a joint-space path: ``times`` (n,) [s] after the start, strictly increasing and
    > 0, ``positions``, ``velocities``, ``accelerations`` (n, dof)."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def motion_duration(q_start, q_goal, velocity_limits, velocity_scaling: float, min_duration: float = 0.0) -> float:
    """Shortest quintic duration [s] within ``velocity_scaling * velocity_limits``, at least
    ``min_duration``."""
    dq = np.abs(np.asarray(q_goal, dtype=float) - np.asarray(q_start, dtype=float))
    limits = np.asarray(velocity_limits, dtype=float) * velocity_scaling
    if not (velocity_scaling > 0.0 and np.all(limits > 0.0)):
        raise MotionError(f"velocity limits and scaling must be > 0, got {limits.tolist()}")
    return max(float(min_duration), float(np.max(PEAK_VELOCITY_FACTOR * dq / limits)))


def quintic_path(q_start, q_goal, duration: float) -> TimedPath:
    """The quintic from ``q_start`` to ``q_goal`` in ``duration`` s as points every
    :data:`POINT_PERIOD_S` or closer (``MIN_POINTS`` to ``MAX_POINTS``), the last at ``duration``
    with zero velocity and acceleration. The start itself is no point: the controller starts
    from where the arm is."""
    q0, q1 = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)
    if q0.shape != q1.shape or q0.ndim != 1:
        raise MotionError(f"start {q0.shape} and goal {q1.shape} must be joint vectors of one length")
    if not (math.isfinite(duration) and duration > 0.0):
        raise MotionError(f"duration must be finite and > 0, got {duration}")
    n = min(MAX_POINTS, max(MIN_POINTS, math.ceil(duration / POINT_PERIOD_S)))
    tau = np.arange(1, n + 1) / n
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    ds = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / duration
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration ** 2
    delta = q1 - q0
    return TimedPath(times=tau * duration, positions=q0 + s[:, None] * delta, velocities=ds[:, None] * delta,
                     accelerations=dds[:, None] * delta)


def duration_problem(duration_scale: float, time_scale: float, motion_s: float, max_duration_s: float) -> str:
    """Why a goal's ``duration_scale`` (0 = the node's ``time_scale``) cannot time a motion of
    ``motion_s`` real seconds ('' if it can): it must be 0 or >= :data:`MIN_TIME_SCALE` and
    the scaled motion no longer than ``max_duration_s``."""
    if not (math.isfinite(duration_scale) and duration_scale >= 0.0):
        return f"duration_scale must be finite and >= 0, got {duration_scale}"
    if 0.0 < duration_scale < MIN_TIME_SCALE:
        return (f"duration_scale {duration_scale:g} is below the smallest time scale {MIN_TIME_SCALE:g} "
                "(0 means the node's time_scale)")
    scale, name = (duration_scale, "duration_scale") if duration_scale > 0.0 else (time_scale, "time_scale")
    if scale * motion_s > max_duration_s:
        return (f"{name} {scale:g} makes this motion last {scale * motion_s:.3g} s, longer than the limit of "
                f"{max_duration_s:g} s (max_motion_duration)")
    return ""


def joints_from_state(names, positions, joint_names) -> np.ndarray:
    """The positions of ``joint_names`` from a joint state's ``names`` and ``positions`` (any
    order, other joints ignored)."""
    if len(names) != len(positions):
        raise MotionError(f"joint state has {len(names)} names but {len(positions)} positions")
    by_name = dict(zip(names, positions, strict=True))
    missing = [n for n in joint_names if n not in by_name]
    if missing:
        raise MotionError(f"joint state lacks {', '.join(missing)} (it has {', '.join(names) or 'no joints'})")
    q = np.array([by_name[n] for n in joint_names], dtype=float)
    if not np.all(np.isfinite(q)):
        raise MotionError(f"joint state holds non-finite positions: {q.tolist()}")
    return q


def controller_failure(action: str, error_code: int, error_string: str) -> str:
    """The message of a trajectory the controller ended unsuccessfully: names the controller,
    its code and its own words."""
    name = ERROR_CODE_NAMES.get(int(error_code), f"error code {int(error_code)}")
    return f"robot failed: controller {action} ended the trajectory {name}: {error_string or 'no reason given'}"
