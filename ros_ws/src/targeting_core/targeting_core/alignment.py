"""AlignTrajectory as the pose loop in the tip frame (ROS-free): the goal's line, the pose
tolerances that make the line's claims hold, the per-measurement target on the line with the
roll chosen to keep the tool in view and the arm off its limits.

The reduction (``docs/design.md`` §"AlignTrajectory"). The loop of
:func:`targeting_core.loop.run_targeting` runs unchanged on the guide's tip: tool frames become
tip frames (``loc_T_tip = loc_T_tool @ tool_T_tip``, their covariance through the adjoint of
``tip_T_tool``), the calibration ``X̂`` becomes ``X̂ @ tool_T_tip``, and the target is the tip
pose on the line (:class:`LineTarget`, a :data:`targeting_core.loop.TargetHook`) whose roll is
re-chosen at each measurement. The pose rule's tolerances are chosen so that its claim implies
the line's (:func:`pose_tolerances`), exactly, not to first order.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from targeting_core import contract, se3
from targeting_core.contract import Status
from targeting_core.line import (
    Line,
    LineError,
    LineErrorBounds,
    choose_roll,
    line_error_bounds,
    roll_candidates,
    roll_of,
    tip_pose_on_line,
)
from targeting_core.loop import TargetingAborted
from targeting_core.measurement import ErrorBounds, FrameNoise

MAX_ANGLE_TOLERANCE_DEG = 90.0
"""An angle tolerance must stay below this: :meth:`Alignment.pose_tolerances` rests on the sine of
the angle growing with it (beyond 180° a negative sine widened the pose tolerance)."""
ROLL_CANDIDATES = 36
"""Rolls tried about the line at each measurement (every 10°, starting at the current one)."""
ROLL_HYSTERESIS_DEG = 5.0
"""The guide keeps its current roll unless another one's score is better by this much: a roll
changed at every measurement would keep the residual's rotation from settling."""
MIN_VISIBILITY_MARGIN_DEG = 3.0
"""A roll is feasible only with the tool DRF this far inside the visibility cone and the volume:
its markers, ~50 mm from its origin at ~2 m, see the camera up to ~1.5° off the origin's line
of sight (:func:`targeting_core.line.visibility_margin_deg`)."""


@dataclasses.dataclass(frozen=True)
class Alignment:
    """A validated AlignTrajectory goal: the line in ``frame`` and the line's tolerances."""

    frame: str
    line: Line
    distance_tolerance_mm: float
    angle_tolerance_deg: float
    depth_tolerance_mm: float

    @property
    def target_lever_mm(self) -> float:
        """How far ahead of the tip the target point lies (standoff + depth) [mm]."""
        return (self.line.standoff_m + self.line.depth_m) * 1e3

    def pose_tolerances(self) -> tuple[float, float]:
        """``(tolerance_mm, tolerance_deg)`` of the tip pose that imply the line's tolerances.

        With the true tip ‖t‖ from its target and its axis at angle a from the line (a ≤ the
        residual's rotation angle), a point of the line s ahead of the tip lies at most
        ``‖t‖ + s sin a`` from the axis, and the depth error is at most ``‖t‖``. So
        ``‖t‖ < distance_tolerance − (standoff + depth) sin(angle_tolerance)`` (the target point
        is the farthest), ``‖t‖ < depth_tolerance`` and ``angle < angle_tolerance`` give every
        line error within its tolerance."""
        tolerance_mm = min(self.distance_tolerance_mm
                           - self.target_lever_mm * math.sin(math.radians(self.angle_tolerance_deg)),
                           self.depth_tolerance_mm)
        return tolerance_mm, self.angle_tolerance_deg

    def line_bounds(self, frame_T_tip: np.ndarray, tip_covariance: np.ndarray, pose_bounds: ErrorBounds
                    ) -> LineErrorBounds:
        """The line errors of a measured tip pose with the upper bounds its pose bounds imply.

        The argument of :meth:`pose_tolerances` run forwards: with the true tip within
        ``translation_upper_mm`` of its target and its axis within ``rotation_upper_deg``, the
        entry and target points lie within ``t + s sin a`` of the axis (s their distance
        ahead of the tip), the angle within ``a`` and the depth within ``t``. These hold
        together whenever the pose bounds do (at ``pose_bounds.alpha``), so a CONVERGED goal's
        line bounds are inside the line tolerances exactly when its claim is. The lower bounds
        are the line errors' own (:func:`targeting_core.line.line_error_bounds` at a quarter of
        that alpha each); they only describe."""
        direct = line_error_bounds(frame_T_tip, tip_covariance, self.line, min(pose_bounds.alpha / 4.0, 0.49))
        t_mm = pose_bounds.translation_upper_mm
        sin_a = math.sin(math.radians(min(pose_bounds.rotation_upper_deg, 90.0)))
        standoff_mm = self.line.standoff_m * 1e3
        return dataclasses.replace(direct, entry_upper_mm=t_mm + standoff_mm * sin_a,
                                   target_upper_mm=t_mm + self.target_lever_mm * sin_a,
                                   angle_upper_deg=pose_bounds.rotation_upper_deg, depth_upper_mm=t_mm,
                                   alpha=pose_bounds.alpha)


def alignment_from_goal(entry_frame: str, entry_m: Sequence[float], target_frame: str, target_m: Sequence[float],
                        standoff_mm: float, distance_tolerance_mm: float = 0.0, angle_tolerance_deg: float = 0.0,
                        depth_tolerance_mm: float = 0.0) -> Alignment:
    """The goal's fields (0 tolerances mean the defaults) as an :class:`Alignment`; raises
    TargetingAborted(INVALID_GOAL) naming what is wrong."""
    def invalid(message: str) -> TargetingAborted:
        return TargetingAborted(Status.INVALID_GOAL, message)

    if entry_frame not in contract.GOAL_FRAMES:
        raise invalid(f"entry frame_id {entry_frame!r} is not one of {', '.join(contract.GOAL_FRAMES)}")
    if target_frame != entry_frame:
        raise invalid(f"entry and target_point must be in one frame, got {entry_frame!r} and {target_frame!r}")
    tolerances = {"distance_tolerance_mm": distance_tolerance_mm or contract.TOLERANCE_MM,
                  "angle_tolerance_deg": angle_tolerance_deg or contract.TOLERANCE_DEG,
                  "depth_tolerance_mm": depth_tolerance_mm or contract.DEPTH_TOLERANCE_MM}
    for name, value in tolerances.items():
        if not (math.isfinite(value) and value > 0.0):
            raise invalid(f"{name} must be > 0, got {value}")
    if tolerances["angle_tolerance_deg"] >= MAX_ANGLE_TOLERANCE_DEG:
        raise invalid(f"angle_tolerance_deg must be < {MAX_ANGLE_TOLERANCE_DEG:g}, got "
                      f"{tolerances['angle_tolerance_deg']} (a guide that far off is not on the line)")
    if not math.isfinite(standoff_mm):
        raise invalid(f"standoff_mm must be finite, got {standoff_mm}")
    try:
        line = Line(entry_m, target_m, standoff_mm * 1e-3).validate()
    except LineError as exc:
        raise invalid(f"line: {exc}") from None
    alignment = Alignment(entry_frame, line, **tolerances)
    tolerance_mm, _ = alignment.pose_tolerances()
    if tolerance_mm <= 0.0:
        raise invalid(f"distance_tolerance_mm {alignment.distance_tolerance_mm:g} leaves no room at the target point "
                      f"{alignment.target_lever_mm:.0f} mm from the tip for an angle of "
                      f"{alignment.angle_tolerance_deg:g} deg")
    return alignment


def tip_noise(noise: FrameNoise | None, tool_T_tip: np.ndarray) -> FrameNoise | None:
    """The tracker's per-frame noise of the tool, carried to the tip frame (``ε_tip =
    Ad(tip_T_tool) ε_tool``)."""
    if noise is None:
        return None
    adj = se3.adjoint(se3.inverse(tool_T_tip))
    return dataclasses.replace(noise, frame_covariance=adj @ noise.frame_covariance @ adj.T)


def candidate_flange_poses(base_T_tcp: np.ndarray, tcp_T_tip_hat: np.ndarray, frame_T_tip: np.ndarray,
                           frame_T_tip_candidates: Sequence[np.ndarray]) -> np.ndarray:
    """The flange poses that would put the tip at each candidate, as the robot believes it
    (through ``X̂ @ tool_T_tip``) from where it is now: ``base_T_tcp @ X̂ @ tip_T_candidate @ X̂⁻¹``."""
    tip_T_frame = se3.inverse(frame_T_tip)
    tip_hat_T_tcp = se3.inverse(tcp_T_tip_hat)
    return np.stack([base_T_tcp @ tcp_T_tip_hat @ tip_T_frame @ candidate @ tip_hat_T_tcp
                     for candidate in frame_T_tip_candidates])


@dataclasses.dataclass(frozen=True)
class RollScore:
    """What a roll offers: the tool DRF's visibility margin there [deg], the arm's smallest joint
    margin (None: unreachable; ``inf``: not known) [deg] and why not reachable."""

    visibility_margin_deg: float
    joint_margin_deg: float | None
    reason: str = ""

    def value(self) -> float | None:
        """The margin to the nearest failure (larger is better), or None when infeasible."""
        if self.joint_margin_deg is None or not self.visibility_margin_deg >= MIN_VISIBILITY_MARGIN_DEG:
            return None
        return min(self.visibility_margin_deg, self.joint_margin_deg)


RollScorer = Callable[[np.ndarray, list[np.ndarray]], list[RollScore]]
"""``(frame_T_tip measured, frame_T_tip candidates) -> scores``, supplied by the node (the
visibility model and ``/lwr/check_reach``)."""


class LineTarget:
    """The tip's target on the line, a :data:`targeting_core.loop.TargetHook`.

    At the first look of each measurement it scores :data:`ROLL_CANDIDATES` rolls, the current
    one first, and keeps the current roll unless another is better by
    :data:`ROLL_HYSTERESIS_DEG` or the current one is infeasible; with ``scorer`` None (the
    fixed-roll baseline) it always keeps it. A kept roll is the measured tip's own
    (:func:`targeting_core.line.roll_of`), re-read at every look, so the residual has no roll
    component; a chosen roll is held until the next measurement. No feasible roll ends the goal:
    INVALID_GOAL when no roll is in the robot's reach (as a pose target out of reach is), else
    TOOL_NOT_VISIBLE.
    """

    def __init__(self, line: Line, scorer: RollScorer | None) -> None:
        self.line = line.validate()
        self.scorer = scorer
        self._held: float | None = None
        self.roll_rad: float | None = None
        """The roll of the last target [rad]."""
        self.score: RollScore | None = None

    def __call__(self, frame_T_tip: np.ndarray, first_look: bool) -> np.ndarray:
        if first_look:
            self._held = None if self.scorer is None else self._choose(frame_T_tip)
        roll = self._held if self._held is not None else roll_of(frame_T_tip, self.line)
        self.roll_rad = roll
        return tip_pose_on_line(self.line, roll)

    def _choose(self, frame_T_tip: np.ndarray) -> float | None:
        current = roll_of(frame_T_tip, self.line)
        candidates = current + roll_candidates(ROLL_CANDIDATES)
        poses = [tip_pose_on_line(self.line, float(roll)) for roll in candidates]
        scores = self.scorer(frame_T_tip, poses)
        if len(scores) != len(poses):
            raise TargetingAborted(Status.ROBOT_FAILED, f"roll scores: {len(scores)} for {len(poses)} rolls")
        values = [score.value() for score in scores]
        step = 2.0 * math.pi / ROLL_CANDIDATES

        def by_roll(frame_T_candidate: np.ndarray) -> float | None:
            index = round(((roll_of(frame_T_candidate, self.line) - current) % (2.0 * math.pi)) / step)
            return values[index % ROLL_CANDIDATES]

        try:
            best_roll, best_value = choose_roll(self.line, candidates, by_roll)
        except LineError:
            raise TargetingAborted(*self._infeasible(scores)) from None
        if values[0] is not None and best_value - values[0] < ROLL_HYSTERESIS_DEG:
            self.score = scores[0]
            return None
        self.score = scores[int(round(((best_roll - current) % (2.0 * math.pi)) / step)) % ROLL_CANDIDATES]
        return best_roll

    @staticmethod
    def _infeasible(scores: list[RollScore]) -> tuple[Status, str]:
        reachable = [s for s in scores if s.joint_margin_deg is not None]
        if not reachable:
            reasons = sorted({s.reason for s in scores if s.reason})
            return Status.INVALID_GOAL, ("line out of the robot's reach: no roll about it is reachable "
                                         f"({len(scores)} tried)" + (f": {'; '.join(reasons[:3])}" if reasons else ""))
        best = max(s.visibility_margin_deg for s in reachable)
        return Status.TOOL_NOT_VISIBLE, (f"no roll about the line keeps the tool DRF in view: best visibility margin "
                                         f"{best:.1f} deg of {len(reachable)} reachable rolls (at least "
                                         f"{MIN_VISIBILITY_MARGIN_DEG:g} deg needed); the robot holds its pose")


__all__ = ["Alignment", "LineTarget", "MIN_VISIBILITY_MARGIN_DEG", "ROLL_CANDIDATES", "ROLL_HYSTERESIS_DEG",
           "RollScore", "RollScorer", "alignment_from_goal", "candidate_flange_poses", "tip_noise"]
