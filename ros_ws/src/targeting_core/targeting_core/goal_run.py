"""One goal's run through :func:`targeting_core.loop.run_targeting` (ROS-free): the loop's
``measure`` and ``move`` on the frame buffer and the robot link, the safety checks before and
during the motions, the roll scores of a line goal, and the timings each iteration records.

The world comes in as objects with narrow interfaces (as the loop's callables do): ``frames``
is a :class:`targeting_core.frame_buffer.FrameBuffer`, ``robot`` offers ``wait_still``,
``move`` and ``check_reach`` (:class:`targeting_core.ros_robot.RobotLink`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from targeting_core import law, line, se3
from targeting_core.alignment import RollScore, candidate_flange_poses, tip_noise
from targeting_core.contract import BASE_DRF, LOCALIZER, LWR_BASE, Status
from targeting_core.goal_kinds import GoalKind
from targeting_core.loop import Iteration, Outcome, TargetingAborted, ToolFrames, run_targeting
from targeting_core.measurement import average_frames
from targeting_core.plan import segment_clearance_m
from targeting_core.reference import ReferenceWatch
from targeting_core.safety import Envelope, GoalEnvelope, target_distance_problem

GUIDE_AXIS = np.array([0.0, 0.0, 1.0])
"""The guide's axis in the tip frame (``tool_T_tip``'s z)."""


@dataclasses.dataclass(frozen=True)
class RunLimits:
    """The safety limits and waits of a run, from /targeting's parameters (described there)."""

    envelope_mm: float
    envelope_deg: float
    max_target_distance_mm: float
    tool_pose_timeout: float
    settle_time: float
    tool_drf_normal: np.ndarray


@dataclasses.dataclass
class Timings:
    """What the iteration being reported cost [s]."""

    measure_time: float = 0.0
    move_time: float = 0.0
    motion_duration: float = 0.0


class GoalRun:
    """A goal of kind ``kind`` (set up) run from the calibration ``tcp_T_tool_hat`` (the tip's
    for a line goal) with ``correction_law``; ``cancelled()`` is the client's cancel request,
    ``now()`` the node clock [s], ``report(run, iteration)`` publishes an iteration."""

    def __init__(self, kind: GoalKind, frames, robot, limits: RunLimits, tcp_T_tool_hat: np.ndarray,
                 cancelled: Callable[[], bool], now: Callable[[], float],
                 report: Callable[[GoalRun, Iteration], None]) -> None:
        self.kind = kind
        self.frames = frames
        self.robot = robot
        self.limits = limits
        self.tcp_T_tool_hat = tcp_T_tool_hat
        self.cancelled = cancelled
        self.now = now
        self.report = report
        self.timings = Timings()
        self._motion_end = now()
        self._envelope: GoalEnvelope | None = None
        self._first: Iteration | None = None
        self._latest: Iteration | None = None
        self._base_T_tcp: np.ndarray | None = None
        self._frame_T_reference = np.eye(4)
        self._watched: list[np.ndarray] = []
        self._watch = ReferenceWatch(BASE_DRF) if kind.frame == LOCALIZER else None

    def run(self, correction_law) -> Outcome:
        """The loop to its outcome (its X̂ the tool's again for a line goal)."""
        self._motion_end = self.now()
        target = self.kind.loop_target(self.score_rolls)
        outcome = run_targeting(target, self.tcp_T_tool_hat, self.kind.config, self.measure, self.move,
                                self._on_iteration, should_cancel=self.cancelled, correction_law=correction_law)
        tool_T_tip = self.kind.tool_T_tip
        if tool_T_tip is not None and outcome.tcp_T_tool_hat is not None:
            outcome = dataclasses.replace(outcome, tcp_T_tool_hat=outcome.tcp_T_tool_hat @ se3.inverse(tool_T_tip))
        return outcome

    def check_cancel(self) -> None:
        if self.cancelled():
            raise TargetingAborted(Status.CANCELED, "canceled by the client")

    # ------------------------------------------------------------------ before the first move

    def far_target_problem(self) -> str:
        """Why the goal's target is absurdly far, checked before anything moves or is measured (a
        target 1e300 m away broke the measurement's numerics): in the localizer, from the latest
        tool frame; in a DRF's frame, from the DRF, which is in the cell with the tool."""
        limit = self.limits.max_target_distance_mm
        frame_T_target = self.kind.frame_T_target
        if self.kind.frame != LOCALIZER:
            return target_distance_problem(frame_T_target, limit, f"the origin of {self.kind.frame}")
        latest = self.frames.latest_tool()
        return "" if latest is None else target_distance_problem(se3.inverse(latest) @ frame_T_target, limit)

    def safe_start(self, first: Iteration) -> GoalEnvelope:
        """From the goal's first measurement (the reported flange pose, the measured tool pose in
        the target's frame and the residual ``tool_T_target``): refuse an absurdly far target,
        then one the arm cannot reach through the calibration (IK on the nominal model of
        ``base_T_tcp @ X̂ @ tool_T_target @ X̂⁻¹``), both INVALID_GOAL with the reason; returns
        the goal's safety envelope (checked on every command and every measurement)."""
        problem = target_distance_problem(first.tool_T_target, self.limits.max_target_distance_mm)
        if problem:
            raise TargetingAborted(Status.INVALID_GOAL, problem)
        base_T_tcp_target = law.next_base_T_tcp(first.base_T_tcp, self.tcp_T_tool_hat, first.tool_T_target)
        answer = self.robot.check_reach(base_T_tcp_target[None])
        if not answer.reachable[0]:
            flange_mm = np.round(base_T_tcp_target[:3, 3] * 1e3, 1).tolist()
            raise TargetingAborted(Status.INVALID_GOAL, f"target out of the robot's reach through the calibration "
                                   f"(flange at {flange_mm} mm in {LWR_BASE}): {answer.messages[0]}")
        return GoalEnvelope.from_first_measurement(first.base_T_tcp, self.tcp_T_tool_hat, first.loc_T_tool,
                                                   first.tool_T_target, self.limits.envelope_mm,
                                                   self.limits.envelope_deg, self._free_axis())

    def _free_axis(self) -> np.ndarray | None:
        """A line goal's free roll: its envelope bounds the guide axis (the tip's z), not the roll."""
        return GUIDE_AXIS if self.kind.tool_T_tip is not None else None

    # ------------------------------------------------------------------ the loop's callables

    def measure(self, count: int, fresh: bool) -> ToolFrames:
        """The loop's ``measure``: tool frames (tip frames for a line goal) paired with the target's
        DRF frame by frame; for a localizer target the base DRF's frames of the same measurement
        are watched instead (REFERENCE_MOVED when it moved beyond its noise)."""
        started = time.monotonic()
        if fresh:
            self.timings.measure_time = 0.0
        frames = self._measure(count, fresh)
        self.timings.measure_time += time.monotonic() - started
        return frames

    def _measure(self, count: int, fresh: bool) -> ToolFrames:
        held = self.kind.frame != LOCALIZER
        since = None
        if fresh:
            since, self._base_T_tcp = self.robot.wait_still(self._motion_end, self.check_cancel)
        else:
            self._base_T_tcp = self.robot.base_T_tcp()
        taken = self.frames.take(count, since, self.kind.frame if held else BASE_DRF, held,
                                 self.limits.tool_pose_timeout, self.check_cancel,
                                 patience_s=self.limits.settle_time)
        frames = ToolFrames(taken.loc_T_tool, self._base_T_tcp, taken.noise, taken.loc_T_reference,
                            taken.reference_noise)
        if held:
            self._frame_T_reference = average_frames(frames.loc_T_reference, frames.reference_noise).loc_T_tool
        else:
            frames = self._watched_reference(frames, fresh)
        tool_T_tip = self.kind.tool_T_tip
        if tool_T_tip is not None:
            frames = dataclasses.replace(frames, loc_T_tool=frames.loc_T_tool @ tool_T_tip,
                                         noise=tip_noise(frames.noise, tool_T_tip))
        return frames

    def _watched_reference(self, frames: ToolFrames, fresh: bool) -> ToolFrames:
        """A localizer target: the base DRF's frames join the measurement's watch; the loop sees
        the tool's frames alone."""
        if fresh:
            self._watched = []
        if frames.loc_T_reference is not None:
            self._watched.append(frames.loc_T_reference)
        if self._watched and self._watch is not None:
            moved = self._watch.check(np.concatenate(self._watched), frames.reference_noise)
            if moved:
                raise TargetingAborted(Status.REFERENCE_MOVED, f"{moved}; the robot holds its pose")
        self._frame_T_reference = np.eye(4)
        return dataclasses.replace(frames, loc_T_reference=None, reference_noise=None)

    def move(self, base_T_tcp_next: np.ndarray) -> None:
        """The loop's ``move``: judged against the goal's envelope (built at the first move, and
        through the law's X̂ once it learnt one), then one motion."""
        latest = self._latest
        if self._envelope is None:
            self._envelope = self.safe_start(latest)
            self._first = latest
        elif problem := self._envelope.measured_problem(latest.loc_T_tool):
            raise TargetingAborted(Status.DIVERGED, f"{problem}; the robot holds its pose")
        if latest.tcp_T_tool_hat is not None and not np.array_equal(latest.tcp_T_tool_hat,
                                                                    self._envelope.commanded.tcp_T_tool):
            # The adaptive law learnt X̂: the commanded tool model is judged through it.
            first = self._first
            self._envelope = dataclasses.replace(self._envelope, commanded=Envelope.around_goal(
                first.base_T_tcp, latest.tcp_T_tool_hat, first.tool_T_target, self.limits.envelope_mm,
                self.limits.envelope_deg, self._free_axis()))
        self._check_keep_out(latest, base_T_tcp_next)
        started = time.monotonic()
        self.timings.motion_duration = self.robot.move(base_T_tcp_next, self.cancelled, self._envelope)
        self.timings.move_time = time.monotonic() - started
        self._motion_end = self.now()

    def _check_keep_out(self, latest: Iteration, base_T_tcp_next: np.ndarray) -> None:
        """A line goal's tip never enters its keep-out sphere: the straight tip path from where it
        was measured to where the command takes it (through the law's X̂) must stay outside. At
        the first move the goal asked for a path through the head (INVALID_GOAL: approach from
        outside, as scripts/plan does); later the law did (DIVERGED); the robot holds its pose."""
        head = self.kind.keep_out
        if head is None:
            return
        tcp_T_tip = latest.tcp_T_tool_hat if latest.tcp_T_tool_hat is not None else self.tcp_T_tool_hat
        frame_T_tip = latest.loc_T_tool
        frame_T_tip_next = frame_T_tip @ se3.inverse(latest.base_T_tcp @ tcp_T_tip) @ base_T_tcp_next @ tcp_T_tip
        clearance_mm = segment_clearance_m(frame_T_tip[:3, 3], frame_T_tip_next[:3, 3], head) * 1e3
        if clearance_mm < 0.0:
            status = Status.INVALID_GOAL if latest is self._first else Status.DIVERGED
            raise TargetingAborted(status, f"the move would take the tip {-clearance_mm:.1f} mm into the keep-out "
                                   "sphere (the head); approach the line from outside it; the robot holds its pose")

    def _on_iteration(self, it: Iteration) -> None:
        self._latest = self.kind.last = it
        self.report(self, it)
        self.timings.move_time = self.timings.motion_duration = 0.0

    def score_rolls(self, frame_T_tip: np.ndarray, candidates: list[np.ndarray]) -> list[RollScore]:
        """A line goal's roll scores (:class:`targeting_core.alignment.LineTarget`): the tool DRF's
        visibility margin at each candidate tip pose (the tracker's stated cone and volume,
        :func:`targeting_core.line.visibility_margin_deg`) and the arm's joint margin there."""
        tip_T_tool = se3.inverse(self.kind.tool_T_tip)
        normal = self.limits.tool_drf_normal
        visibility = [line.visibility_margin_deg(self._frame_T_reference @ candidate @ tip_T_tool, normal,
                                                 volume=line.ViewVolume()) for candidate in candidates]
        flanges = candidate_flange_poses(self._base_T_tcp, self.tcp_T_tool_hat, frame_T_tip, candidates)
        answer = self.robot.check_reach(flanges)
        return [RollScore(margin, float(joint) if reachable else None, why)
                for margin, reachable, joint, why in zip(visibility, answer.reachable, answer.joint_margin_deg,
                                                         answer.messages, strict=True)]
