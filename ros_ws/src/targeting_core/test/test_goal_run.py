"""Unit tests of targeting_core.goal_run: one goal's run on a real FrameBuffer and a fake robot
link that drives a simulated cell (no ROS graph, no sleeps). Each motion of the fake robot moves
the cell and delivers the tracker frames the tool and the base DRF then give, stamped after the
motion's end on a fake node clock; outcomes are judged against the cell's truth."""

import dataclasses
import math
import types

import numpy as np
import pytest
from geometry_msgs.msg import Point, PointStamped

from targeting_core import goal_run, law, line, se3
from targeting_core.adaptive import AdaptiveLaw
from targeting_core.alignment import RollScore, candidate_flange_poses
from targeting_core.cell import ReferencedCell
from targeting_core.contract import BASE_DRF, LOCALIZER, PATIENT_DRF, DrfVisibility, Law, Status
from targeting_core.frame_buffer import DrfReport, FrameBuffer
from targeting_core.goal_kinds import GoalDefaults, LineGoal, PoseGoal
from targeting_core.goal_run import GoalRun, RunLimits
from targeting_core.loop import PaperLaw, TargetingAborted
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting

PERIOD_S = 0.01
FRAMES_PER_MOTION = 80
"""Frames the tracker delivers after each motion: a whole measurement's (the goals' max_samples)."""
TOOL_T_TIP = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, 0.0], 0.8), [0.01, -0.08, -0.12])
DRF_NORMAL = np.array([0.0, 0.0, -1.0])
LIMITS = RunLimits(envelope_mm=30.0, envelope_deg=20.0, max_target_distance_mm=2000.0, tool_pose_timeout=0.5,
                   settle_time=0.0, tool_drf_normal=DRF_NORMAL)
DEFAULTS = GoalDefaults(settle_samples=10, max_samples=FRAMES_PER_MOTION, confidence=0.95, max_correction_mm=50.0,
                        max_correction_deg=20.0, divergence_window=5, point_estimate=False, law=Law.PAPER,
                        tool_T_tip=lambda: TOOL_T_TIP)
TOLERANCE_MM, TOLERANCE_DEG = 0.8, 0.2


def all_reachable(base_T_tcps):
    return types.SimpleNamespace(reachable=[True] * len(base_T_tcps), joint_margin_deg=[30.0] * len(base_T_tcps),
                                 messages=[""] * len(base_T_tcps))


class FakeRobot:
    """The robot link as GoalRun uses it (``wait_still``, ``base_T_tcp``, ``move``,
    ``check_reach``), on a :class:`ReferencedCell`; the tracker's frames go into ``frames``."""

    def __init__(self, cell: ReferencedCell, frames: FrameBuffer, reach=all_reachable, on_move=None) -> None:
        self.cell = cell
        self.frames = frames
        self.reach = reach
        self.on_move = on_move
        self.clock_s = 100.0
        self.last_stamp_s = self.clock_s
        self.moves: list[np.ndarray] = []
        self.envelopes = []
        self.reach_asked: list[np.ndarray] = []
        self.polls = 0
        frames.set_status(DrfReport("tool", DrfVisibility.OK), cell.noise,
                          {BASE_DRF: (DrfReport(BASE_DRF, DrfVisibility.OK), cell.reference_noise)})
        self.deliver()

    def now(self) -> float:
        return self.clock_s

    def deliver(self) -> None:
        """The tool's and the base DRF's frames of the FRAMES_PER_MOTION tracker frames after now."""
        tools = self.cell.measure(FRAMES_PER_MOTION, True).loc_T_tool
        drfs = self.cell.noisy(self.cell.loc_T_base @ self.cell.base_T_drf, FRAMES_PER_MOTION)
        for k, (loc_T_tool, loc_T_drf) in enumerate(zip(tools, drfs, strict=True)):
            stamp = self.clock_s + (k + 1) * PERIOD_S
            self.frames.add_reference(BASE_DRF, stamp, loc_T_drf)
            self.frames.add_tool(stamp, loc_T_tool)
        self.last_stamp_s = stamp

    def wait_still(self, after: float, check):
        check()
        return after, self.cell.base_T_tcp.copy()

    def base_T_tcp(self) -> np.ndarray:
        self.polls += 1
        return self.cell.base_T_tcp.copy()

    def check_reach(self, base_T_tcps):
        self.reach_asked.append(np.array(base_T_tcps))
        return self.reach(base_T_tcps)

    def move(self, base_T_tcp_next, cancelled, envelope) -> float:
        self.moves.append(np.array(base_T_tcp_next))
        self.envelopes.append(envelope)
        self.cell.move(base_T_tcp_next)
        if self.on_move is not None:
            self.on_move(self)
        self.clock_s = self.last_stamp_s + 1.0  # the motion's end
        self.deliver()
        return 0.5 + 0.1 * len(self.moves)


@dataclasses.dataclass(frozen=True)
class Report:
    """What a reported iteration showed: its index, the run's timings, the robot polls made so
    far (one per further look of a measurement) and the law's X̂."""

    index: int
    timings: goal_run.Timings
    polls: int
    tcp_T_tool_hat: np.ndarray


@dataclasses.dataclass
class Setup:
    cell: ReferencedCell
    robot: FakeRobot
    run: GoalRun
    target: np.ndarray
    reports: list


def pose_setup(target_in=LOCALIZER, mm: float = 20.0, deg: float = 5.0, limits: RunLimits = LIMITS,
               cancelled=lambda: False, seed: int = 3, calibration_error_deg: float = 0.0,
               **robot_options) -> Setup:
    """A pose goal ``mm`` / ``deg`` from the tool's start (in ``target_in``'s frame) on a fresh
    cell, run from its calibration off by ``calibration_error_deg``."""
    cell = ReferencedCell(seed=seed)
    loc_T_target = cell.target_near_start(mm, deg)
    frame_T_loc = np.eye(4)
    if target_in == BASE_DRF:
        frame_T_loc = se3.inverse(cell.loc_T_base @ cell.base_T_drf)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(frame_T_loc @ loc_T_target, target_in),
                                   translation_tolerance_mm=TOLERANCE_MM, rotation_tolerance_deg=TOLERANCE_DEG,
                                   max_iterations=10)
    kind = PoseGoal(goal)
    kind.set_up(DEFAULTS)
    robot = FakeRobot(cell, FrameBuffer((BASE_DRF, PATIENT_DRF)), **robot_options)
    reports = []

    def report(run, it):
        reports.append(Report(it.index, dataclasses.replace(run.timings), robot.polls, it.tcp_T_tool_hat))

    tcp_T_tool_hat = law.inject_calibration_error(cell.tcp_T_tool, calibration_error_deg, np.ones(3))
    run = GoalRun(kind, robot.frames, robot, limits, tcp_T_tool_hat, cancelled, robot.now, report)
    return Setup(cell, robot, run, loc_T_target, reports)


def run_paper(setup: Setup):
    return setup.run.run(PaperLaw(setup.run.tcp_T_tool_hat))


# ------------------------------------------------------------------ pose goals


def test_a_pose_goal_converges_on_the_cells_truth():
    setup = pose_setup()
    assert setup.run.far_target_problem() == ""
    outcome = run_paper(setup)
    assert outcome.status == Status.CONVERGED, outcome.message
    assert 1 <= outcome.iterations == len(setup.robot.moves) <= 4
    error_mm, error_deg = setup.cell.true_error(setup.target)
    assert error_mm < TOLERANCE_MM and error_deg < TOLERANCE_DEG
    assert [report.index for report in setup.reports] == list(range(outcome.iterations + 1))
    # The target was checked for reach once, through the calibration, before the first motion.
    assert len(setup.robot.reach_asked) == 1 and setup.robot.reach_asked[0].shape == (1, 4, 4)


def test_a_pose_goal_held_in_a_drf_converges_in_that_frame():
    setup = pose_setup(BASE_DRF)
    assert setup.run.kind.frame == BASE_DRF
    outcome = run_paper(setup)
    assert outcome.status == Status.CONVERGED, outcome.message
    error_mm, error_deg = setup.cell.true_error(setup.target)
    assert error_mm < TOLERANCE_MM and error_deg < TOLERANCE_DEG


def test_an_unreachable_target_is_invalid_before_any_move():
    def nowhere(base_T_tcps):
        return types.SimpleNamespace(reachable=[False], joint_margin_deg=[0.0], messages=["joint 4 beyond its limit"])

    setup = pose_setup(reach=nowhere)
    outcome = run_paper(setup)
    assert outcome.status == Status.INVALID_GOAL
    assert "out of the robot's reach through the calibration" in outcome.message
    assert "joint 4 beyond its limit" in outcome.message
    assert setup.robot.moves == [] and outcome.iterations == 0
    # What was asked is the flange that would carry the tool onto the target through X̂.
    it = setup.run.kind.last
    expected = it.base_T_tcp @ setup.cell.tcp_T_tool @ it.tool_T_target @ se3.inverse(setup.cell.tcp_T_tool)
    np.testing.assert_allclose(setup.robot.reach_asked[0][0], expected, atol=1e-9)


def test_a_far_target_is_refused_by_far_target_problem():
    far = pose_setup(mm=2500.0, deg=0.0)
    assert "farther than the robot can move the tool (max_target_distance_mm 2000)" in far.run.far_target_problem()
    held = pose_setup(BASE_DRF, mm=2500.0, deg=0.0)
    problem = held.run.far_target_problem()
    assert "from the origin of base_drf" in problem and "max_target_distance_mm 2000" in problem
    assert pose_setup(BASE_DRF).run.far_target_problem() == ""


def test_a_target_beyond_the_distance_limit_at_the_first_measurement_is_invalid():
    setup = pose_setup(limits=dataclasses.replace(LIMITS, max_target_distance_mm=10.0))
    outcome = run_paper(setup)
    assert outcome.status == Status.INVALID_GOAL and "max_target_distance_mm 10" in outcome.message
    assert setup.robot.moves == [] and setup.robot.reach_asked == []


def test_a_tool_measured_outside_the_envelope_ends_diverged_before_the_next_command():
    def knocked(robot):  # the tool slips on the flange: 60 mm off the goal's path
        robot.cell.tcp_T_tcp_true = robot.cell.tcp_T_tcp_true @ se3.make_pose(np.eye(3), [0.06, 0.0, 0.0])

    setup = pose_setup(on_move=knocked)
    outcome = run_paper(setup)
    assert outcome.status == Status.DIVERGED
    assert "left the safety envelope" in outcome.message and "as the tracker measured it" in outcome.message
    assert len(setup.robot.moves) == 1  # the second command was never sent


def test_every_motion_carries_the_goals_envelope_which_holds_its_commands_and_refuses_others():
    setup = pose_setup()
    outcome = run_paper(setup)
    assert outcome.status == Status.CONVERGED, outcome.message
    robot = setup.robot
    assert len(robot.envelopes) == len(robot.moves) >= 1
    assert all(envelope is robot.envelopes[0] for envelope in robot.envelopes)  # the paper law keeps X̂
    envelope = robot.envelopes[0]
    assert all(envelope.flange_problem(command) == "" for command in robot.moves)
    astray = robot.moves[0] @ se3.make_pose(np.eye(3), [0.0, 0.0, 0.1])
    assert "left the safety envelope" in envelope.flange_problem(astray)
    np.testing.assert_array_equal(envelope.commanded.tcp_T_tool, setup.cell.tcp_T_tool)


def test_a_cancel_during_a_motion_ends_the_goal_canceled_with_one_move():
    requested = []

    def cancel(robot):
        requested.append(True)

    setup = pose_setup(on_move=cancel, cancelled=lambda: bool(requested))
    outcome = run_paper(setup)
    assert outcome.status == Status.CANCELED
    assert len(setup.robot.moves) == 1


def test_check_cancel_raises_canceled_once_the_client_asked():
    asked = []
    setup = pose_setup(cancelled=lambda: bool(asked))
    setup.run.check_cancel()
    asked.append(True)
    with pytest.raises(TargetingAborted, match="canceled by the client") as caught:
        setup.run.check_cancel()
    assert caught.value.status == Status.CANCELED
    with pytest.raises(TargetingAborted) as caught:  # the robot's and the frames' waits end with it
        setup.run.measure(10, True)
    assert caught.value.status == Status.CANCELED


def test_a_moved_base_drf_ends_a_localizer_goal_reference_moved():
    def bump(robot):  # the camera is knocked: the base DRF moves in the localizer frame
        robot.cell.bump()

    setup = pose_setup(on_move=bump)
    outcome = run_paper(setup)
    assert outcome.status == Status.REFERENCE_MOVED
    assert "base_drf moved" in outcome.message and "the robot holds its pose" in outcome.message
    assert len(setup.robot.moves) == 1


def test_a_drf_held_goal_is_not_watched_for_the_base_drf():
    setup = pose_setup(BASE_DRF, on_move=lambda robot: robot.cell.bump())
    outcome = run_paper(setup)
    assert outcome.status == Status.CONVERGED, outcome.message


def test_timings_are_the_reported_iterations_own_and_reset_after_each(monkeypatch):
    ticks = iter(range(10_000))
    monkeypatch.setattr(goal_run, "time", types.SimpleNamespace(monotonic=lambda: float(next(ticks))))
    setup = pose_setup()
    outcome = run_paper(setup)
    assert outcome.status == Status.CONVERGED, outcome.message
    assert outcome.iterations >= 1
    polls_before = 0
    for report in setup.reports:
        timings = report.timings
        looks = 1 + report.polls - polls_before  # one fresh take, then one per further look
        polls_before = report.polls
        assert timings.measure_time == looks  # one tick per measure call, this measurement's only
        if report.index == 0:
            assert (timings.move_time, timings.motion_duration) == (0.0, 0.0)
        else:
            assert timings.move_time == 1.0
            assert timings.motion_duration == pytest.approx(0.5 + 0.1 * report.index)  # the fake's motion time
    assert (setup.run.timings.move_time, setup.run.timings.motion_duration) == (0.0, 0.0)


# ------------------------------------------------------------------ line goals


def _point(xyz, frame: str) -> PointStamped:
    point = PointStamped(point=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])))
    point.header.frame_id = frame
    return point


def line_setup(reach=all_reachable, fixed_roll: bool = False, shift_m=(0.002, -0.001, 0.0), keep_out=None):
    """A line goal in the localizer ``shift_m`` (tip frame) from the tip's start (the loop runs on
    the tip); ``keep_out(loc_p_tip_start, loc_T_planned, entry) -> (center, radius_mm)``."""
    cell = ReferencedCell(seed=5)
    # The camera 0.5 m farther away, so that the tool is inside the tracker's stated volume.
    cell.loc_T_base = se3.make_pose(np.eye(3), [0.0, 0.0, 0.5]) @ cell.loc_T_base
    loc_T_tip = cell.loc_T_tool_true() @ TOOL_T_TIP
    offset = se3.make_pose(se3.axis_angle_rotation([1.0, 0.5, 0.0], math.radians(1.0)), shift_m)
    loc_T_planned = loc_T_tip @ offset
    entry = loc_T_planned[:3, 3] + 0.01 * loc_T_planned[:3, 2]
    target = entry + 0.06 * loc_T_planned[:3, 2]
    goal = AlignTrajectory.Goal(entry=_point(entry, LOCALIZER), target_point=_point(target, LOCALIZER),
                                standoff_mm=10.0, distance_tolerance_mm=1.5, angle_tolerance_deg=0.3,
                                depth_tolerance_mm=2.0, max_iterations=10, fixed_roll=fixed_roll)
    if keep_out is not None:
        center, radius_mm = keep_out(loc_T_tip[:3, 3], loc_T_planned, entry)
        goal.keep_out_center = Point(x=float(center[0]), y=float(center[1]), z=float(center[2]))
        goal.keep_out_radius_mm = float(radius_mm)
    kind = LineGoal(goal)
    kind.set_up(DEFAULTS)
    robot = FakeRobot(cell, FrameBuffer((BASE_DRF, PATIENT_DRF)), reach=reach)
    run = GoalRun(kind, robot.frames, robot, LIMITS, cell.tcp_T_tool @ TOOL_T_TIP, lambda: False, robot.now,
                  lambda _run, _it: None)
    return cell, robot, run


def test_a_fixed_roll_line_goal_converges_on_the_true_line_and_returns_the_tools_calibration():
    cell, robot, run = line_setup(fixed_roll=True)
    outcome = run.run(PaperLaw(run.tcp_T_tool_hat))
    assert outcome.status == Status.CONVERGED, outcome.message
    alignment = run.kind.alignment
    errors = line.line_errors(cell.loc_T_tool_true() @ TOOL_T_TIP, alignment.line)
    assert errors.entry_mm < 1.5 and errors.target_mm < 1.5 and errors.angle_deg < 0.3 and abs(errors.depth_mm) < 2
    # The loop's X̂ is the tip's; the run hands back the tool's.
    np.testing.assert_allclose(outcome.tcp_T_tool_hat, cell.tcp_T_tool, atol=1e-9)


def test_a_line_goals_roll_scores_combine_visibility_and_the_reach_answer():
    def every_third_unreachable(base_T_tcps):
        n = len(base_T_tcps)
        return types.SimpleNamespace(reachable=[k % 3 != 0 for k in range(n)],
                                     joint_margin_deg=[5.0 + k for k in range(n)],
                                     messages=["" if k % 3 else f"joint {k % 7 + 1} at its limit" for k in range(n)])

    cell, robot, run = line_setup(reach=every_third_unreachable)
    measured = run.measure(10, True)
    frame_T_tip = measured.loc_T_tool[0]
    plan = run.kind.alignment.line
    candidates = [line.tip_pose_on_line(plan, roll) for roll in np.radians([0.0, 40.0, 80.0, 120.0, 200.0, 300.0])]
    scores = run.score_rolls(frame_T_tip, candidates)
    tip_T_tool = se3.inverse(TOOL_T_TIP)
    visibility = [line.visibility_margin_deg(candidate @ tip_T_tool, DRF_NORMAL, volume=line.ViewVolume())
                  for candidate in candidates]
    assert scores == [RollScore(margin, None if k % 3 == 0 else 5.0 + k, f"joint {k % 7 + 1} at its limit"
                                if k % 3 == 0 else "") for k, margin in enumerate(visibility)]
    assert len(set(visibility)) > 1  # the margins differ by roll: each candidate's own
    flanges = candidate_flange_poses(cell.base_T_tcp, run.tcp_T_tool_hat, frame_T_tip, candidates)
    np.testing.assert_allclose(robot.reach_asked[-1], flanges, atol=1e-12)


def test_once_the_adaptive_law_learnt_its_x_hat_the_commands_are_judged_through_it():
    setup = pose_setup(calibration_error_deg=10.0)
    wrong = setup.run.tcp_T_tool_hat
    outcome = setup.run.run(AdaptiveLaw(wrong, probe_mm=18.0, probe_deg=12.0))
    learnt = [report.tcp_T_tool_hat for report in setup.reports]
    assert outcome.status == Status.CONVERGED, outcome.message
    envelopes = setup.robot.envelopes
    assert len(envelopes) >= 2 and not np.array_equal(learnt[-1], wrong)
    for envelope, x_hat in zip(envelopes, learnt, strict=False):
        np.testing.assert_array_equal(envelope.commanded.tcp_T_tool, x_hat)  # the X̂ of that command
        assert envelope.measured is envelopes[0].measured  # the tool's own path stays the goal's start's


def test_a_line_goal_whose_first_move_crosses_the_keep_out_sphere_is_refused_before_moving():
    def between(start, planned, _entry):  # a 5 mm sphere halfway along the tip's 20 mm path
        return 0.5 * (start + planned[:3, 3]), 5.0

    _, robot, run = line_setup(fixed_roll=True, shift_m=(0.02, 0.0, 0.0), keep_out=between)
    outcome = run.run(PaperLaw(run.tcp_T_tool_hat))
    assert outcome.status == Status.INVALID_GOAL, outcome.message
    assert "into the keep-out sphere (the head)" in outcome.message
    assert robot.moves == []


def test_a_line_goal_beside_the_keep_out_sphere_converges_without_entering_it():
    def beyond_entry(_start, planned, entry):  # the head behind the entry, the entry on its surface
        return entry + 0.03 * planned[:3, 2], 30.0

    cell, robot, run = line_setup(fixed_roll=True, keep_out=beyond_entry)
    outcome = run.run(PaperLaw(run.tcp_T_tool_hat))
    assert outcome.status == Status.CONVERGED, outcome.message
    head = run.kind.keep_out
    assert head.distance_outside_m((cell.loc_T_tool_true() @ TOOL_T_TIP)[:3, 3]) > 0.0
