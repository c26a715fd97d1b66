"""The two kinds of /targeting goal behind one protocol: :class:`PoseGoal` (IterativeTargeting,
a tool pose) and :class:`LineGoal` (AlignTrajectory, the guide onto a line, the loop on the
tip: :mod:`targeting_core.alignment`). Each sets itself up from its action goal and the node's
defaults, describes itself, and builds its feedback, its result and its recorded fields; the
node runs either through the same loop.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped

from targeting_core import contract, line, se3
from targeting_core.alignment import Alignment, LineTarget, RollScorer, alignment_from_goal
from targeting_core.contract import Law, Status
from targeting_core.loop import Iteration, LoopConfig, Outcome, TargetingAborted, config_from_goal
from targeting_core.plan import ENTRY_INSIDE_TOLERANCE_MM, Head
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting


@dataclasses.dataclass(frozen=True)
class GoalDefaults:
    """What a goal's 0 fields mean, and the node's limits, from /targeting's parameters."""

    settle_samples: int
    max_samples: int
    confidence: float
    max_correction_mm: float
    max_correction_deg: float
    divergence_window: int
    point_estimate: bool
    law: Law
    """The law of a LAW_DEFAULT goal (never DEFAULT itself)."""
    tool_T_tip: Callable[[], np.ndarray]
    """The ``tool_T_tip`` parameter, checked (raises INVALID_GOAL naming it)."""

    def config(self, tolerance_mm: float, tolerance_deg: float, goal, settle_samples: int = 0,
               max_samples: int = 0) -> LoopConfig:
        """The loop's configuration of a goal: its fields, 0 meaning these defaults."""
        min_samples = int(settle_samples) or self.settle_samples
        return config_from_goal(tolerance_mm, tolerance_deg, goal.max_iterations, goal.gain, goal.confidence,
                                default_confidence=self.confidence, max_correction_mm=self.max_correction_mm,
                                max_correction_deg=self.max_correction_deg, divergence_window=self.divergence_window,
                                min_samples=min_samples,
                                max_samples=int(max_samples) or max(self.max_samples, min_samples),
                                point_estimate=self.point_estimate)

    def goal_law(self, code: int) -> Law:
        """The law a goal runs: its ``law`` field, :attr:`law` for LAW_DEFAULT; INVALID_GOAL otherwise."""
        try:
            law = Law.from_code(code)
        except ValueError as exc:
            raise TargetingAborted(Status.INVALID_GOAL, str(exc)) from None
        return self.law if law == Law.DEFAULT else law


def line_fields(values: line.LineErrors | line.LineErrorBounds | None, bounds: bool = False) -> dict[str, float]:
    """The line errors (and with ``bounds`` their upper bounds) as message fields; NaN without."""
    errors = values.errors if isinstance(values, line.LineErrorBounds) else values
    fields = {"entry_error_mm": errors.entry_mm if errors else math.nan,
              "target_error_mm": errors.target_mm if errors else math.nan,
              "angle_error_deg": errors.angle_deg if errors else math.nan,
              "depth_error_mm": errors.depth_mm if errors else math.nan}
    if bounds:
        have = isinstance(values, line.LineErrorBounds)
        fields.update(entry_error_bound_mm=values.entry_upper_mm if have else math.nan,
                      target_error_bound_mm=values.target_upper_mm if have else math.nan,
                      angle_error_bound_deg=values.angle_upper_deg if have else math.nan,
                      depth_error_bound_mm=values.depth_upper_mm if have else math.nan)
    return {name: float(value) for name, value in fields.items()}


class GoalKind(abc.ABC):
    """The protocol, and what both kinds share. After :meth:`set_up`: :attr:`frame` (the
    frame the target is held in, the loop's frames are in it), :attr:`config`, :attr:`law`,
    :attr:`frame_T_target` (the planned pose the loop starts from); :attr:`last` is the last
    iteration the loop reported."""

    action = ""
    """The ``action`` field of the recorded messages."""
    tool_T_tip: np.ndarray | None = None
    """The loop runs on the tip (LineGoal), else on the tool."""
    keep_out: Head | None = None
    """A sphere the tip never enters (LineGoal: the plan's head), in :attr:`frame`."""

    def __init__(self, goal) -> None:
        self.goal = goal
        self.frame = contract.LOCALIZER
        self.config: LoopConfig | None = None
        self.law = Law.DEFAULT
        self.frame_T_target = np.eye(4)
        self.last: Iteration | None = None

    @abc.abstractmethod
    def set_up(self, defaults: GoalDefaults) -> None:
        """Validate the goal and resolve its defaults; raises TargetingAborted(INVALID_GOAL)."""

    def loop_target(self, scorer: RollScorer | None) -> np.ndarray | LineTarget:
        """What :func:`targeting_core.loop.run_targeting` steers to."""
        return self.frame_T_target

    def scene(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`targeting_core.ros_scene.GoalScene.start`."""
        return {}

    @abc.abstractmethod
    def describe(self) -> str:
        """The goal in one clause of the node's log line."""

    def frame_T_tool(self, frame_T_measured: np.ndarray) -> np.ndarray:
        """The tool pose of a loop pose (the tip's for a LineGoal)."""
        return frame_T_measured if self.tool_T_tip is None else frame_T_measured @ se3.inverse(self.tool_T_tip)

    def roll_deg(self) -> float:
        """The roll of the tip's target about the line [deg]; NaN without one."""
        return math.nan

    def line_errors(self, it: Iteration) -> line.LineErrors | None:
        return None

    def line_bounds(self) -> line.LineErrorBounds | None:
        return None

    @abc.abstractmethod
    def feedback(self, it: Iteration, measured: PoseStamped, commanded: PoseStamped):
        """The action's Feedback of an iteration."""

    @abc.abstractmethod
    def result(self, outcome: Outcome):
        """The action's Result of an outcome."""

    @abc.abstractmethod
    def iteration_target(self, it: Iteration, stamp) -> PoseStamped:
        """The ``target`` of a TargetingIteration."""

    @abc.abstractmethod
    def record_fields(self, stamp) -> dict[str, Any]:
        """The goal's own fields of its TargetingResult (``target``, the line fields)."""

    def tolerances(self) -> tuple[float, float]:
        """The pose tolerances of the TargetingResult (before set-up: the goal's own fields)."""
        return (self.config.tolerance_mm, self.config.tolerance_deg) if self.config else (0.0, 0.0)


class PoseGoal(GoalKind):
    """IterativeTargeting: the tool onto a planned pose in ``localizer`` or a DRF's frame."""

    action = "iterative_targeting"

    @staticmethod
    def failure(message: str) -> IterativeTargeting.Result:
        return IterativeTargeting.Result(status=Status.ROBOT_FAILED, message=message)

    def set_up(self, defaults: GoalDefaults) -> None:
        goal = self.goal
        frame = goal.target.header.frame_id
        if frame not in contract.GOAL_FRAMES:
            raise TargetingAborted(Status.INVALID_GOAL,
                                   f"target frame_id {frame!r} is not one of {', '.join(contract.GOAL_FRAMES)}")
        self.frame = frame
        self.config = defaults.config(goal.translation_tolerance_mm, goal.rotation_tolerance_deg, goal,
                                      goal.settle_samples, goal.max_samples)
        self.law = defaults.goal_law(goal.law)
        try:
            self.frame_T_target = pose_stamped_to_matrix(goal.target, frame, "target")
        except se3.PoseError as exc:
            raise TargetingAborted(Status.INVALID_GOAL, str(exc)) from None

    def describe(self) -> str:
        return f"target {np.round(self.frame_T_target[:3, 3] * 1e3, 2).tolist()} mm in {self.frame}"

    def feedback(self, it: Iteration, measured: PoseStamped, commanded: PoseStamped) -> IterativeTargeting.Feedback:
        return IterativeTargeting.Feedback(
            iteration=it.index, translation_error_mm=it.translation_error_mm,
            rotation_error_deg=it.rotation_error_deg, measured_tool_pose=measured,
            commanded_tcp_pose=commanded, clamped=it.clamped,
            translation_error_bound_mm=it.bounds.translation_upper_mm,
            rotation_error_bound_deg=it.bounds.rotation_upper_deg, samples=it.samples)

    def result(self, outcome: Outcome) -> IterativeTargeting.Result:
        return IterativeTargeting.Result(
            status=int(outcome.status), message=outcome.message, iterations=outcome.iterations,
            translation_error_mm=outcome.translation_error_mm, rotation_error_deg=outcome.rotation_error_deg,
            translation_error_history_mm=[float(v) for v in outcome.translation_error_history_mm],
            rotation_error_history_deg=[float(v) for v in outcome.rotation_error_history_deg],
            translation_error_bound_mm=outcome.translation_error_bound_mm,
            rotation_error_bound_deg=outcome.rotation_error_bound_deg, confidence=outcome.confidence,
            samples=outcome.samples, frames=outcome.frames,
            calibration_correction_deg=outcome.calibration_correction_deg)

    def iteration_target(self, it: Iteration, stamp) -> PoseStamped:
        return self.goal.target

    def record_fields(self, stamp) -> dict[str, Any]:
        return {"target": self.goal.target}

    def tolerances(self) -> tuple[float, float]:
        if self.config is not None:
            return super().tolerances()
        return self.goal.translation_tolerance_mm, self.goal.rotation_tolerance_deg


class LineGoal(GoalKind):
    """AlignTrajectory: the guide's axis onto a planned line, its roll chosen; the loop runs on
    the tip against the pose tolerances that imply the line's (:mod:`targeting_core.alignment`)."""

    action = "align_trajectory"

    def __init__(self, goal) -> None:
        super().__init__(goal)
        self.alignment: Alignment | None = None
        self.line_target: LineTarget | None = None

    @staticmethod
    def failure(message: str) -> AlignTrajectory.Result:
        return AlignTrajectory.Result(status=Status.ROBOT_FAILED, message=message)

    def set_up(self, defaults: GoalDefaults) -> None:
        goal = self.goal
        self.alignment = alignment_from_goal(
            goal.entry.header.frame_id, _xyz(goal.entry.point), goal.target_point.header.frame_id,
            _xyz(goal.target_point.point), goal.standoff_mm, goal.distance_tolerance_mm,
            goal.angle_tolerance_deg, goal.depth_tolerance_mm)
        self.frame = self.alignment.frame
        self.keep_out = _keep_out(goal, self.alignment)
        self.tool_T_tip = defaults.tool_T_tip()
        self.config = defaults.config(*self.alignment.pose_tolerances(), goal)
        self.law = defaults.goal_law(goal.law)
        self.frame_T_target = line.tip_pose_on_line(self.alignment.line, 0.0)  # the roll is chosen at the first look

    def loop_target(self, scorer: RollScorer | None) -> LineTarget:
        self.line_target = LineTarget(self.alignment.line, None if self.goal.fixed_roll else scorer)
        return self.line_target

    def scene(self) -> dict[str, Any]:
        plan = self.alignment.line
        return {"entry": plan.entry, "target_point": plan.target, "name": self.goal.name}

    def describe(self) -> str:
        plan, alignment = self.alignment.line, self.alignment
        return (f"line {np.round(plan.entry * 1e3, 2).tolist()} -> {np.round(plan.target * 1e3, 2).tolist()} mm in "
                f"{self.frame}, standoff {plan.standoff_m * 1e3:g} mm, line tolerances "
                f"{alignment.distance_tolerance_mm:g} mm / {alignment.angle_tolerance_deg:g} deg / depth "
                f"{alignment.depth_tolerance_mm:g} mm")

    def roll_deg(self) -> float:
        roll = self.line_target.roll_rad if self.line_target is not None else None
        return math.degrees(roll) if roll is not None else math.nan

    def line_errors(self, it: Iteration) -> line.LineErrors | None:
        return line.line_errors(it.loc_T_tool, self.alignment.line)

    def line_bounds(self) -> line.LineErrorBounds | None:
        """The line errors of the last measurement with the bounds its pose bounds imply (the
        ones the stopping rule decided on: :meth:`Alignment.line_bounds`)."""
        if self.alignment is None or self.last is None:
            return None
        return self.alignment.line_bounds(self.last.loc_T_tool, self.last.covariance, self.last.bounds)

    def feedback(self, it: Iteration, measured: PoseStamped, commanded: PoseStamped) -> AlignTrajectory.Feedback:
        return AlignTrajectory.Feedback(iteration=it.index, roll_deg=self.roll_deg(),
                                        **line_fields(self.line_errors(it)))

    def result(self, outcome: Outcome) -> AlignTrajectory.Result:
        return AlignTrajectory.Result(
            status=int(outcome.status), message=outcome.message, iterations=outcome.iterations,
            roll_deg=self.roll_deg(), samples=outcome.samples, confidence=outcome.confidence,
            calibration_correction_deg=outcome.calibration_correction_deg,
            **line_fields(self.line_bounds(), bounds=True))

    def iteration_target(self, it: Iteration, stamp) -> PoseStamped:
        return matrix_to_pose_stamped(it.loc_T_tool @ it.tool_T_target, self.frame, stamp)

    def record_fields(self, stamp) -> dict[str, Any]:
        goal = self.goal
        if self.last is not None:
            target = self.iteration_target(self.last, stamp)
        else:
            target = PoseStamped()
            target.header.frame_id = goal.entry.header.frame_id
        return {"target": target, "trajectory": goal.name, "entry": goal.entry, "target_point": goal.target_point,
                "roll_deg": self.roll_deg(), **line_fields(self.line_bounds(), bounds=True)}


def _keep_out(goal: AlignTrajectory.Goal, alignment: Alignment) -> Head | None:
    """The goal's keep-out sphere, checked: its planned tip place outside it, its entry on its
    surface or outside (plan.ENTRY_INSIDE_TOLERANCE_MM); INVALID_GOAL naming what is wrong."""
    radius_mm = goal.keep_out_radius_mm
    if radius_mm == 0.0:
        return None
    center = np.array(_xyz(goal.keep_out_center))
    if not (math.isfinite(radius_mm) and radius_mm > 0.0 and np.all(np.isfinite(center))):
        raise TargetingAborted(Status.INVALID_GOAL, "keep_out_radius_mm must be > 0 (0: none) with a finite "
                               f"keep_out_center, got {radius_mm} mm at {center.tolist()}")
    head = Head(center, radius_mm * 1e-3)
    plan = alignment.line
    inside_mm = -head.distance_outside_m(plan.entry) * 1e3
    if inside_mm > ENTRY_INSIDE_TOLERANCE_MM:
        raise TargetingAborted(Status.INVALID_GOAL, f"entry {inside_mm:.1f} mm inside the keep-out sphere (the head): "
                               "the entry is on its surface")
    if head.distance_outside_m(plan.tip_position) < 0.0:
        raise TargetingAborted(Status.INVALID_GOAL, "the tip's place before the entry (standoff "
                               f"{plan.standoff_m * 1e3:g} mm) is inside the keep-out sphere (the head)")
    return head


def goal_kind(goal) -> GoalKind:
    """The kind of an action goal."""
    return LineGoal(goal) if isinstance(goal, AlignTrajectory.Goal) else PoseGoal(goal)


def _xyz(point) -> list[float]:
    return [float(point.x), float(point.y), float(point.z)]
