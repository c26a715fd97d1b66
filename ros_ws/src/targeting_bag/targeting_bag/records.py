"""What the analysis of a recorded run finds, as plain records (ROS-free): per goal
(:class:`GoalRecord`), per iteration of it (:class:`IterationRecord`), the calibration in
force (:class:`CalibrationRecord`) and the whole bag (:class:`Analysis`)."""

from __future__ import annotations

import dataclasses

from targeting_bag.cell_view import CellView
from targeting_bag.plan_view import PlanView
from targeting_bag.registration_view import RegistrationView
from targeting_bag.truth import TruthCheck

NO_RESULT = "NO_RESULT"
"""The status of a goal the bag holds iterations of but no result (a recording cut off)."""


@dataclasses.dataclass
class IterationRecord:
    """One measurement j of a goal."""

    iteration: int
    time_s: float                      # reception time, seconds from the bag's start
    translation_error_mm: float        # as the tracker saw it
    rotation_error_deg: float
    true_translation_error_mm: float | None
    true_rotation_error_deg: float | None
    clamped: bool
    tool_in_target_mm: list[float]     # measured tool position in the target frame [mm]
    true_tool_in_target_mm: list[float] | None
    tool_samples_spread_mm: float
    samples: int | None                # tracker frames in the measurement
    translation_error_bound_mm: float | None   # upper confidence bounds of the errors
    rotation_error_bound_deg: float | None
    translation_error_lower_mm: float | None   # lower confidence bounds
    rotation_error_lower_deg: float | None
    confidence: float | None           # of the bounds
    measure_time_s: float | None       # wall time of the measurement, if the message has it
    move_time_s: float | None          # wall time of the move before it, if the message has it
    interval_s: float | None           # time since the previous measurement of this goal


@dataclasses.dataclass
class CalibrationRecord:
    """The hand-eye calibration last published before the goal started."""

    method: str
    sample_count: int
    translation_rms_mm: float
    rotation_rms_deg: float
    tcp_T_tool: dict                   # X_hat as {"position", "orientation"} (m, xyzw)
    drf_T_base: dict                   # Y_hat
    x_error_mm: float | None           # |translation(inv(X_true) @ X_hat)| against the scene
    x_error_deg: float | None
    y_error_mm: float | None
    y_error_deg: float | None


@dataclasses.dataclass
class GoalRecord:
    """One targeting goal: its outcome and its iterations."""

    index: int
    goal_id: str
    status: str
    message: str
    has_result: bool
    iterations: int                    # corrective moves made
    translation_error_mm: float | None
    rotation_error_deg: float | None
    true_translation_error_mm: float | None
    true_rotation_error_deg: float | None
    translation_tolerance_mm: float | None
    rotation_tolerance_deg: float | None
    translation_error_bound_mm: float | None   # upper confidence bounds of the final errors
    rotation_error_bound_deg: float | None
    confidence: float | None           # of the bounds (None: the bag does not say)
    samples: int | None                # tracker frames in the final measurement
    frames: int | None                 # tracker frames over the whole goal
    truly_within: bool | None          # true errors within the tolerances (None: unknown)
    gain: float | None
    injected_calibration_error_deg: float | None
    injected_calibration_error_axis: list[float] | None
    target_mm: list[float] | None      # target position in the localizer frame [mm]
    target_orientation_xyzw: list[float] | None
    start_s: float
    duration_s: float | None           # as the targeting node reported it, else from the times
    mean_iteration_time_s: float | None
    calibration: CalibrationRecord | None
    history: list[IterationRecord]
    action: str = ""                   # "iterative_targeting" or "align_trajectory" ("" : the bag does not say)
    trajectory: str = ""               # AlignTrajectory: the plan trajectory's name


@dataclasses.dataclass
class Analysis:
    """Everything :func:`analyse_bag` found in a bag."""

    bag: str
    cut_short: bool
    cut_short_reason: str
    duration_s: float
    message_counts: dict[str, int]
    metadata: dict[str, str]
    scene: str | None
    true_error_note: str
    goals: list[GoalRecord]
    truth_check: TruthCheck
    cell: CellView | None = None
    """The cell from the bag's /tf, /tf_static and markers (:mod:`targeting_bag.cell_view`)."""
    cell_note: str = ""
    """Why there is no (complete) view of the cell, e.g. a bag recorded before /tf."""
    plan: PlanView | None = None
    """The AlignTrajectory goals grouped by plan trajectory (:mod:`targeting_bag.plan_view`)."""
    registration: RegistrationView | None = None
    """The registrations and the surgeon's error at each planned target (:mod:`targeting_bag.registration_view`)."""

    def goal(self, goal_id: str) -> GoalRecord:
        return next(g for g in self.goals if g.goal_id == goal_id)
