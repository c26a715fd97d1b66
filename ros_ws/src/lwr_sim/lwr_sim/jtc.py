"""ros2_controllers' joint_trajectory_controller (JTC) semantics for FollowJointTrajectory goals:
validation, spline interpolation, tolerances and the simulated arm's tracking of the setpoint
(no ROS).

Interpolation is JTC's ``splines`` method over the segments start state → point 0 → … →
point n−1 (times ``t_k = time_from_start``), chosen per segment by the fields both ends carry:

- positions only: linear, ``q(t) = q_a + (q_b − q_a) t / T``;
- positions and velocities: cubic Hermite, ``q = c0 + c1 t + c2 t^2 + c3 t^3`` with
  ``c2 = (3Δ − (2v_a + v_b) T) / T^2``, ``c3 = (−2Δ + (v_a + v_b) T) / T^3``, ``Δ = q_b − q_a``;
- with accelerations too: quintic matching position, velocity and acceleration at both ends.

The start state is the arm's current (actual) state, as JTC with its default
``interpolate_from_desired_state: false``; a point 0 at ``time_from_start`` 0 is taken at once
(no start segment). After the last point the setpoint holds it. The simulated arm follows the
setpoint ``tracking_delay_s`` late, ``q_actual(τ) = q_desired(τ − delay)`` (a position servo's
command latency), so path and goal tolerances are checked against a motion that differs from
the setpoint by about ``velocity × delay``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["SUCCESSFUL", "INVALID_GOAL", "INVALID_JOINTS", "OLD_HEADER_TIMESTAMP", "PATH_TOLERANCE_VIOLATED",
           "GOAL_TOLERANCE_VIOLATED", "TrajectoryGoalError", "GoalPoint", "JointLimits", "Tolerances",
           "SplineTrajectory", "TrackedMotion", "Verdict", "validate", "resolve_tolerances", "check_tolerances"]

# FollowJointTrajectory.Result error codes (control_msgs).
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5

START_JUMP_RAD = 1e-3
"""A point 0 at time_from_start 0 must be this close to the current joints (the arm cannot jump)."""

VELOCITY_SAMPLES = 32
"""Samples per segment at which the interpolated velocity and position are checked against the limits."""

ERASE = -1.0
"""JointTolerance's value that erases a default tolerance (0 keeps the default)."""


class TrajectoryGoalError(ValueError):
    """A FollowJointTrajectory goal this controller refuses; ``code`` is the Result error code."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclasses.dataclass(frozen=True)
class GoalPoint:
    """One trajectory_msgs/JointTrajectoryPoint in the goal's joint order ([rad], [rad/s], [rad/s^2], [s])."""

    time_s: float
    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    effort: Sequence[float] = ()


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """The controller's joints and their URDF limits [rad], [rad/s]."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray


@dataclasses.dataclass(frozen=True)
class Tolerances:
    """Per joint (rows in controller order) position, velocity, acceleration tolerances (columns);
    0 = not checked. ``goal_time_s`` 0 = wait for the goal tolerance without a deadline (JTC)."""

    path: np.ndarray
    goal: np.ndarray
    goal_time_s: float


def _finite(values, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise TrajectoryGoalError(INVALID_GOAL, f"{what} holds NaN or inf: {array.tolist()}")
    return array


def _joint_order(joint_names: Sequence[str], limits: JointLimits) -> np.ndarray:
    """Index into the goal's vectors for every controller joint; all joints, each once (no partial goals)."""
    names = list(joint_names)
    unknown = [n for n in names if n not in limits.names]
    if unknown:
        raise TrajectoryGoalError(INVALID_JOINTS, f"unknown joints {unknown}; the controller's joints are "
                                  f"{list(limits.names)}")
    if len(set(names)) != len(names):
        raise TrajectoryGoalError(INVALID_JOINTS, f"joint_names repeats a joint: {names}")
    missing = [n for n in limits.names if n not in names]
    if missing:
        raise TrajectoryGoalError(INVALID_JOINTS, f"missing joints {missing}: a goal must name all of "
                                  f"{list(limits.names)}")
    return np.array([names.index(n) for n in limits.names])


def _field(point: GoalPoint, name: str, i: int, order: np.ndarray, optional: bool) -> np.ndarray | None:
    values = getattr(point, name)
    if optional and len(values) == 0:
        return None
    if len(values) != len(order):
        raise TrajectoryGoalError(INVALID_GOAL, f"points[{i}].{name} has {len(values)} values for "
                                  f"{len(order)} joints")
    return _finite(values, f"points[{i}].{name}")[order]


def validate(joint_names: Sequence[str], points: Sequence[GoalPoint], limits: JointLimits,
             q_start: np.ndarray, qd_start: np.ndarray, start_stamp_s: float = 0.0,
             now_s: float = 0.0) -> SplineTrajectory:
    """The goal's trajectory in controller joint order from the current state, or
    :class:`TrajectoryGoalError` with JTC's code: joints → INVALID_JOINTS; no points, times not
    strictly increasing, sizes, NaN/inf, effort, a nonzero final velocity, positions or velocities
    beyond the limits → INVALID_GOAL; a stamped trajectory that ends before ``now_s`` →
    OLD_HEADER_TIMESTAMP."""
    order = _joint_order(joint_names, limits)
    if not points:
        raise TrajectoryGoalError(INVALID_GOAL, "empty trajectory: no points")
    times = _finite([p.time_s for p in points], "time_from_start")
    if times[0] < 0.0:
        raise TrajectoryGoalError(INVALID_GOAL, f"points[0].time_from_start is negative: {times[0]} s")
    if np.any(np.diff(times) <= 0.0):
        i = int(np.argmax(np.diff(times) <= 0.0))
        raise TrajectoryGoalError(INVALID_GOAL, f"time_from_start not strictly increasing: points[{i}] at "
                                  f"{times[i]} s, points[{i + 1}] at {times[i + 1]} s")
    if start_stamp_s != 0.0 and start_stamp_s + times[-1] < now_s:
        raise TrajectoryGoalError(OLD_HEADER_TIMESTAMP, f"the trajectory starts at header.stamp {start_stamp_s:.3f} s "
                                  f"and ends {now_s - start_stamp_s - times[-1]:.3f} s before now")
    rows = []
    for i, point in enumerate(points):
        if len(point.effort):
            raise TrajectoryGoalError(INVALID_GOAL, f"points[{i}].effort is set: this controller commands "
                                      "positions only")
        rows.append(tuple(_field(point, name, i, order, optional)
                          for name, optional in (("positions", False), ("velocities", True),
                                                 ("accelerations", True))))
    if rows[-1][1] is not None and np.any(np.abs(rows[-1][1]) > np.finfo(np.float32).eps):
        raise TrajectoryGoalError(INVALID_GOAL, f"the last point's velocities are not zero: {rows[-1][1].tolist()}")
    trajectory = SplineTrajectory.from_points(times, rows, q_start, qd_start)
    _check_limits(trajectory, limits)
    return trajectory


def _check_limits(trajectory: SplineTrajectory, limits: JointLimits) -> None:
    """Every setpoint within the position limits and every velocity within the URDF's, on a grid of
    :data:`VELOCITY_SAMPLES` per segment; a point 0 at time 0 must be where the arm is."""
    jump = np.abs(trajectory.positions[1] - trajectory.positions[0])
    if trajectory.times[1] == 0.0 and np.any(jump > START_JUMP_RAD):
        j = int(np.argmax(jump))
        raise TrajectoryGoalError(INVALID_GOAL, f"points[0] at time_from_start 0 is {math.degrees(jump[j]):.3f} deg "
                                  f"from the current position of {limits.names[j]}; the arm cannot jump "
                                  f"(at most {math.degrees(START_JUMP_RAD):.3f} deg)")
    for k in range(1, len(trajectory.times)):
        t0, t1 = trajectory.times[k - 1], trajectory.times[k]
        if t1 <= t0:
            continue
        q, qd, _ = _evaluate(trajectory.coefficients[k - 1], np.linspace(0.0, t1 - t0, VELOCITY_SAMPLES + 1))
        where = f"between points[{k - 2}] and points[{k - 1}]" if k > 1 else "from the current state to points[0]"
        outside = (q < limits.lower - 1e-12) | (q > limits.upper + 1e-12)
        if np.any(outside):
            i, j = (int(v[0]) for v in np.nonzero(outside))
            raise TrajectoryGoalError(INVALID_GOAL, f"{limits.names[j]} reaches {math.degrees(q[i, j]):.3f} deg "
                                      f"{where}, beyond its limits [{math.degrees(limits.lower[j]):.1f}, "
                                      f"{math.degrees(limits.upper[j]):.1f}] deg")
        ratio = np.max(np.abs(qd), axis=0) / limits.velocity
        if np.any(ratio > 1.0 + 1e-9):
            j = int(np.argmax(ratio))
            raise TrajectoryGoalError(INVALID_GOAL, f"{limits.names[j]} needs {ratio[j] * limits.velocity[j]:.3f} "
                                      f"rad/s {where}, beyond its velocity limit {limits.velocity[j]:.3f} rad/s")


def _evaluate(c: np.ndarray, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations of the polynomial ``c`` (6, joints) at ``s`` (Horner);
    ``s`` scalar or 1-D (then rows are samples)."""
    s = np.asarray(s, dtype=float)[..., None] if np.ndim(s) else float(s)
    q = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
    qd = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])))
    qdd = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]))
    return q, qd, qdd


def _segment_coefficients(ta: float, tb: float, a: tuple, b: tuple) -> np.ndarray:
    """Polynomial coefficients (6, n_joints) in ``t − ta`` of one segment, by JTC's rule."""
    qa, va, aa = a
    qb, vb, ab = b
    T = tb - ta
    c = np.zeros((6, len(qa)))
    c[0] = qa
    if T <= 0.0:
        return c
    delta = qb - qa
    if va is None or vb is None:
        c[1] = delta / T
    elif aa is None or ab is None:
        c[1] = va
        c[2] = (3.0 * delta - (2.0 * va + vb) * T) / T**2
        c[3] = (-2.0 * delta + (va + vb) * T) / T**3
    else:
        c[1], c[2] = va, aa / 2.0
        c[3] = (20.0 * delta - (8.0 * vb + 12.0 * va) * T - (3.0 * aa - ab) * T**2) / (2.0 * T**3)
        c[4] = (-30.0 * delta + (14.0 * vb + 16.0 * va) * T + (3.0 * aa - 2.0 * ab) * T**2) / (2.0 * T**4)
        c[5] = (12.0 * delta - 6.0 * (vb + va) * T + (ab - aa) * T**2) / (2.0 * T**5)
    return c


@dataclasses.dataclass(frozen=True)
class SplineTrajectory:
    """The setpoint: knots ``times`` (0 = the start state, then every point), ``positions``
    (n+1, joints) and one coefficient block (6, joints) per segment."""

    times: np.ndarray
    positions: np.ndarray
    coefficients: tuple[np.ndarray, ...]

    @classmethod
    def from_points(cls, times: np.ndarray, rows: list[tuple], q_start: np.ndarray,
                    qd_start: np.ndarray) -> SplineTrajectory:
        """Segments from the start state (velocity ``qd_start`` where point 0 has velocities,
        zero acceleration where it has accelerations, as JTC) through ``rows`` = (q, v|None, a|None)."""
        q_start = np.asarray(q_start, dtype=float)
        first = rows[0]
        start = (q_start, None if first[1] is None else np.asarray(qd_start, dtype=float),
                 None if first[2] is None else np.zeros_like(q_start))
        knots = [start, *rows]
        all_times = np.concatenate([[0.0], times])
        coefficients = tuple(_segment_coefficients(all_times[k], all_times[k + 1], knots[k], knots[k + 1])
                             for k in range(len(rows)))
        return cls(all_times, np.array([k[0] for k in knots]), coefficients)

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Setpoint positions, velocities, accelerations at ``t`` [s] after the start (held at the
        start state before 0 and at the last point after the end)."""
        if t <= 0.0:
            return self.positions[0].copy(), np.zeros(self.positions.shape[1]), np.zeros(self.positions.shape[1])
        if t >= self.times[-1]:
            return self.positions[-1].copy(), np.zeros(self.positions.shape[1]), np.zeros(self.positions.shape[1])
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return _evaluate(self.coefficients[k], t - self.times[k])


@dataclasses.dataclass(frozen=True)
class TrackedMotion:
    """The simulated arm on a trajectory: wall time ``t`` [s] after the goal's start maps to
    trajectory time ``τ = (t − start_delay_s) / time_scale``; the arm is ``delay_s`` (in τ)
    behind the setpoint. Duck-types lwr_sim's QuinticTrajectory (``sample``, ``phase``,
    ``duration``) so that the node runs it as its one motion."""

    trajectory: SplineTrajectory
    delay_s: float
    time_scale: float
    start_delay_s: float = 0.0

    def trajectory_time(self, t: float) -> float:
        return (t - self.start_delay_s) / self.time_scale

    @property
    def duration(self) -> float:
        """Wall time until the arm is at rest on the last point [s]."""
        return self.start_delay_s + (self.trajectory.end_time + self.delay_s) * self.time_scale

    def desired(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.trajectory.sample(tau)

    def actual(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arm at trajectory time ``tau`` (derivatives per trajectory second)."""
        return self.trajectory.sample(tau - self.delay_s)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The arm's joints, velocities, accelerations at wall time ``t`` (per wall second, as
        /joint_states reports them)."""
        q, qd, qdd = self.actual(self.trajectory_time(t))
        return q, qd / self.time_scale, qdd / self.time_scale**2

    def phase(self, t: float) -> tuple[float, float, float]:
        """Fraction of the arm's motion time elapsed (blends the repeatability scatter)."""
        total = self.trajectory.end_time + self.delay_s
        s = 1.0 if total <= 0.0 else min(1.0, max(0.0, self.trajectory_time(t) / total))
        return s, 0.0, 0.0

    def progress(self, t: float) -> float:
        return self.phase(t)[0]


def _resolve(default: float, value: float, what: str) -> float:
    """JointTolerance's rule: > 0 replaces the default, 0 keeps it, −1 erases it (0 = unchecked)."""
    if not math.isfinite(value):
        raise TrajectoryGoalError(INVALID_GOAL, f"{what} is not finite: {value}")
    if value > 0.0:
        return value
    if abs(value - ERASE) < np.finfo(np.float32).eps:
        return 0.0
    if value < 0.0:
        raise TrajectoryGoalError(INVALID_GOAL, f"{what} is {value}: a tolerance is > 0, 0 (default) or -1 (erase)")
    return default


def resolve_tolerances(defaults: Tolerances, names: Sequence[str], path, goal, goal_time_s: float) -> Tolerances:
    """The goal's tolerances over ``defaults``; ``path`` and ``goal`` are sequences of
    (joint name, position, velocity, acceleration). Unknown joints are INVALID_JOINTS and illegal
    values INVALID_GOAL (where JTC logs them and falls back to its defaults)."""
    tolerances = {"path": defaults.path.copy(), "goal": defaults.goal.copy()}
    for kind, entries in (("path", path), ("goal", goal)):
        for name, *values in entries:
            if name not in names:
                raise TrajectoryGoalError(INVALID_JOINTS, f"{kind}_tolerance names unknown joint {name!r}; the "
                                          f"controller's joints are {list(names)}")
            row = tolerances[kind][names.index(name)]
            for c, (field, value) in enumerate(zip(("position", "velocity", "acceleration"), values, strict=True)):
                row[c] = _resolve(row[c], float(value), f"{kind}_tolerance of {name} {field}")
    return Tolerances(tolerances["path"], tolerances["goal"],
                      _resolve(defaults.goal_time_s, float(goal_time_s), "goal_time_tolerance"))


@dataclasses.dataclass(frozen=True)
class Verdict:
    """How a goal ends: a Result error code and its error_string."""

    code: int
    message: str


def _violation(error: np.ndarray, tolerance: np.ndarray, names: Sequence[str]) -> str:
    """The first joint whose |error| exceeds a checked (> 0) tolerance, as text ('' if none);
    rows joints, columns position, velocity, acceleration."""
    bad = (tolerance > 0.0) & (np.abs(error) > tolerance)
    if not np.any(bad):
        return ""
    j, c = (int(v[0]) for v in np.nonzero(bad))
    field = ("position", "velocity", "acceleration")[c]
    return f"{names[j]} {field} error {error[j, c]:.6g} beyond tolerance {tolerance[j, c]:.6g}"


def check_tolerances(tau: float, end_time: float, error: np.ndarray, tolerances: Tolerances,
                     names: Sequence[str], first_sample: bool = False) -> Verdict | None:
    """JTC's verdict at trajectory time ``tau`` for the setpoint-minus-arm ``error`` (joints × 3):
    before the last point (and on the first sample) the path tolerance, after it the goal
    tolerance, with ``goal_time_s`` of grace when nonzero; None while the goal runs on."""
    before_end = tau < end_time
    if before_end or first_sample:
        if problem := _violation(error, tolerances.path, names):
            return Verdict(PATH_TOLERANCE_VIOLATED, f"Aborted due to path tolerance violation: {problem} "
                                                    f"at t = {tau:.4f} s")
    if before_end:
        return None
    problem = _violation(error, tolerances.goal, names)
    if not problem:
        return Verdict(SUCCESSFUL, "Goal successfully reached!")
    late = tau - end_time
    if tolerances.goal_time_s != 0.0 and late > tolerances.goal_time_s:
        return Verdict(GOAL_TOLERANCE_VIOLATED, f"Aborted due to goal_time_tolerance exceeding by {late:.6f} seconds: "
                                                f"{problem}")
    return None
