"""AlignTrajectory's reduction to the tip-frame pose loop (ROS-free): goal validation, the
tolerance mapping, the roll choice, and the whole loop against a simulated cell with a patient
DRF, judged on the true line errors."""

import math

import numpy as np
import pytest

from targeting_core import se3
from targeting_core.alignment import (
    MIN_VISIBILITY_MARGIN_DEG,
    ROLL_CANDIDATES,
    ROLL_HYSTERESIS_DEG,
    LineTarget,
    RollScore,
    alignment_from_goal,
    candidate_flange_poses,
    tip_noise,
)
from targeting_core.cell import ReferencedCell
from targeting_core.line import Line, line_errors, roll_of, tip_pose_on_line
from targeting_core.loop import LoopConfig, Status, TargetingAborted, ToolFrames, run_targeting
from targeting_core.measurement import error_bounds

TOOL_T_TIP = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, 0.0], 0.8), [0.01, -0.08, -0.12])


def _alignment(**changes):
    fields = dict(entry_frame="patient_drf", entry_m=[0.0, 0.0, 0.0], target_frame="patient_drf",
                  target_m=[0.0, 0.01, 0.06], standoff_mm=10.0)
    fields.update(changes)
    return alignment_from_goal(**fields)


@pytest.mark.parametrize("changes, words", [
    ({"entry_frame": "tool", "target_frame": "tool"}, "not one of"),
    ({"target_frame": "localizer"}, "one frame"),
    ({"target_m": [0.0, 0.0, 0.0]}, "coincide"),
    ({"entry_m": [math.nan, 0.0, 0.0]}, "NaN"),
    ({"standoff_mm": -1.0}, "standoff"),
    ({"standoff_mm": math.inf}, "standoff_mm must be finite"),
    ({"distance_tolerance_mm": -0.5}, "distance_tolerance_mm must be > 0"),
    ({"angle_tolerance_deg": math.nan}, "angle_tolerance_deg must be > 0"),
    ({"distance_tolerance_mm": 0.05, "angle_tolerance_deg": 1.0}, "leaves no room"),
    ({"angle_tolerance_deg": 90.0}, "angle_tolerance_deg must be < 90"),
    ({"angle_tolerance_deg": 200.0}, "angle_tolerance_deg must be < 90"),  # its sine widened the pose tolerance
])
def test_bad_goals_are_invalid_with_the_reason(changes, words):
    with pytest.raises(TargetingAborted, match=words) as caught:
        _alignment(**changes)
    assert caught.value.status == Status.INVALID_GOAL


def test_defaults_and_the_pose_tolerances():
    alignment = _alignment()
    tolerances = (alignment.distance_tolerance_mm, alignment.angle_tolerance_deg, alignment.depth_tolerance_mm)
    assert tolerances == (0.8, 0.05, 2.0)
    tolerance_mm, tolerance_deg = alignment.pose_tolerances()
    lever_mm = 10.0 + math.hypot(10.0, 60.0)
    assert tolerance_mm == pytest.approx(0.8 - lever_mm * math.sin(math.radians(0.05)))
    assert tolerance_deg == 0.05


def test_the_pose_claim_implies_the_line_claims_exactly():
    """Tip poses anywhere inside the pose tolerances (up to their edges), random directions:
    every line error within its tolerance, with no first-order slack."""
    rng = np.random.default_rng(1)
    alignment = _alignment(standoff_mm=25.0, target_m=[0.02, -0.01, 0.08])
    tolerance_mm, tolerance_deg = alignment.pose_tolerances()
    planned = tip_pose_on_line(alignment.line, 0.7)
    worst = np.zeros(4)
    for _ in range(1000):
        # Rotation and translation at 90-100 % of their tolerances, random directions.
        offset = se3.make_pose(
            se3.axis_angle_rotation(_unit(rng), math.radians(tolerance_deg) * rng.uniform(0.9, 1.0)),
            _unit(rng) * tolerance_mm * 1e-3 * rng.uniform(0.9, 1.0))
        errors = line_errors(planned @ offset, alignment.line)
        worst = np.maximum(worst, [errors.entry_mm, errors.target_mm, errors.angle_deg, abs(errors.depth_mm)])
    assert worst[0] < 0.8 and worst[1] < 0.8 and worst[2] < 0.05 and worst[3] < 2.0
    assert worst[1] > 0.7  # the mapping is tight, not loose


def test_line_bounds_follow_from_the_pose_bounds_and_cover_the_true_errors():
    """The reported line bounds are the ones the pose claim implies: whenever the pose bounds
    are within the pose tolerances, the line bounds are within the line tolerances (no
    CONVERGED goal reports a line bound over its tolerance); and they cover the true line
    errors at least at the pose bounds' joint level 1 - alpha. Expected misses <= 40 of 2000
    (alpha 0.02; the bounds are conservative, so far fewer): more than 80 has probability
    below 1e-8."""
    rng = np.random.default_rng(3)
    alignment = _alignment(standoff_mm=20.0, target_m=[0.01, 0.0, 0.07])
    tolerance_mm, tolerance_deg = alignment.pose_tolerances()
    planned = tip_pose_on_line(alignment.line, 0.3)
    covariance = np.diag(np.square([5e-5] * 3 + [math.radians(0.008)] * 3))
    chol = np.linalg.cholesky(covariance)
    spread = np.array([1e-4] * 3 + [math.radians(0.01)] * 3)
    misses = claims = 0
    for _ in range(2000):
        true = planned @ se3.se3_exp(rng.normal(size=6) * spread)
        measured = true @ se3.se3_exp(chol @ rng.normal(size=6))
        target = tip_pose_on_line(alignment.line, roll_of(measured, alignment.line))
        pose_bounds = error_bounds(se3.inverse(measured) @ target, covariance, 0.01, 0.01)
        bounds = alignment.line_bounds(measured, covariance, pose_bounds)
        assert bounds.alpha == pytest.approx(0.02)
        truth = line_errors(true, alignment.line)
        misses += not (truth.entry_mm <= bounds.entry_upper_mm and truth.target_mm <= bounds.target_upper_mm
                       and truth.angle_deg <= bounds.angle_upper_deg and abs(truth.depth_mm) <= bounds.depth_upper_mm)
        if pose_bounds.within(tolerance_mm, tolerance_deg):
            claims += 1
            assert bounds.within(alignment.distance_tolerance_mm, alignment.angle_tolerance_deg,
                                 alignment.depth_tolerance_mm)
    assert misses <= 80
    assert claims > 200  # the implication was exercised


def _unit(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def test_tip_noise_is_the_tool_noise_seen_from_the_tip():
    rng = np.random.default_rng(2)
    cov = np.diag(np.square([5e-5, 5e-5, 7e-5, 2e-3, 2e-3, 1e-3]))
    twists = rng.normal(size=(20000, 6)) @ np.linalg.cholesky(cov).T
    tip_twists = se3.se3_log(se3.inverse(TOOL_T_TIP) @ se3.se3_exp(twists) @ TOOL_T_TIP)
    from targeting_core.measurement import FrameNoise
    predicted = tip_noise(FrameNoise(cov, 0.01), TOOL_T_TIP).frame_covariance
    assert np.allclose(np.diag(np.cov(tip_twists.T)), np.diag(predicted), rtol=0.05)
    assert tip_noise(None, TOOL_T_TIP) is None


def test_candidate_flange_poses_move_the_tip_there_through_the_calibration():
    base_T_tcp = se3.make_pose(se3.axis_angle_rotation([1, 0, 0], math.pi), [0.5, 0.0, 0.4])
    tcp_T_tip = se3.make_pose(se3.axis_angle_rotation([0, 1, 1], 0.3), [0.0, 0.0, 0.2])
    frame_T_base = se3.make_pose(se3.axis_angle_rotation([0, 0, 1], 1.0), [1.0, 2.0, 0.0])
    frame_T_tip = frame_T_base @ base_T_tcp @ tcp_T_tip
    candidate = se3.make_pose(se3.axis_angle_rotation([1, 2, 3], 0.2), [1.1, 2.0, 0.3])
    (flange,) = candidate_flange_poses(base_T_tcp, tcp_T_tip, frame_T_tip, [candidate])
    assert np.allclose(frame_T_base @ flange @ tcp_T_tip, candidate)


def _line_scores(good_roll_rad: float, width_deg: float = 60.0):
    """Visibility falls off away from ``good_roll_rad``; every roll reachable with 30° margin."""
    def scorer(_frame_T_tip, poses):
        scores = []
        for pose in poses:
            off = math.degrees(abs((roll_of(pose, line) - good_roll_rad + math.pi) % (2 * math.pi) - math.pi))
            scores.append(RollScore(20.0 - 20.0 * off / width_deg, 30.0))
        return scores
    line = Line([0.0, 0.0, 0.0], [0.0, 0.0, 0.05], 0.01)
    return line, scorer


def test_the_roll_is_kept_when_good_enough_and_changed_when_not():
    line, scorer = _line_scores(good_roll_rad=0.0)
    target = LineTarget(line, scorer)
    near = tip_pose_on_line(line, math.radians(2.0))
    # 2 deg off the best roll: the score is within the hysteresis, so the measured roll is kept.
    assert 20.0 * 2.0 / 60.0 < ROLL_HYSTERESIS_DEG
    assert roll_of(target(near, True), line) == pytest.approx(math.radians(2.0))
    far = tip_pose_on_line(line, math.radians(90.0))  # beyond the visibility: must turn
    chosen = roll_of(target(far, True), line)
    assert abs(chosen) < math.radians(1e-6)
    later = tip_pose_on_line(line, math.radians(85.0))  # a later look of that measurement keeps the choice
    assert roll_of(target(later, False), line) == pytest.approx(chosen)


def test_the_fixed_roll_baseline_keeps_the_measured_roll():
    line, _ = _line_scores(0.0)
    target = LineTarget(line, None)
    pose = tip_pose_on_line(line, 2.0)
    assert roll_of(target(pose, True), line) == pytest.approx(2.0)


def test_no_feasible_roll_ends_the_goal_with_its_status():
    line, _ = _line_scores(0.0)
    hidden = LineTarget(line, lambda _t, poses: [RollScore(MIN_VISIBILITY_MARGIN_DEG - 1.0, 30.0)] * len(poses))
    with pytest.raises(TargetingAborted, match="keeps the tool DRF in view") as caught:
        hidden(tip_pose_on_line(line, 0.0), True)
    assert caught.value.status == Status.TOOL_NOT_VISIBLE
    unreachable = LineTarget(line, lambda _t, poses: [RollScore(20.0, None, "joint 4 at its limit")] * len(poses))
    with pytest.raises(TargetingAborted, match="out of the robot's reach.*joint 4") as caught:
        unreachable(tip_pose_on_line(line, 0.0), True)
    assert caught.value.status == Status.INVALID_GOAL


class TipCell(ReferencedCell):
    """The referenced cell seen at the guide's tip, as the node reduces AlignTrajectory."""

    def measure_tip(self, count: int, fresh: bool) -> ToolFrames:
        taken = self.measure_in_patient(count, fresh)
        return ToolFrames(taken.loc_T_tool @ TOOL_T_TIP, taken.base_T_tcp, tip_noise(taken.noise, TOOL_T_TIP),
                          taken.loc_T_reference, taken.reference_noise)

    def patient_T_tip_true(self) -> np.ndarray:
        return se3.inverse(self.loc_T_patient) @ self.loc_T_tool_true() @ TOOL_T_TIP


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_alignment_converges_with_true_line_errors_within_tolerance_through_a_camera_bump(seed):
    cell = TipCell(seed=seed, bump_after_moves=1)
    # A line whose tip pose is ~20 mm / 8 deg from where the tip is now, at some other roll.
    start = cell.patient_T_tip_true() @ se3.make_pose(se3.axis_angle_rotation([1.0, -0.4, 0.2], math.radians(8.0)),
                                                        [0.01, 0.015, -0.005])
    direction = start[:3, 2]
    entry = start[:3, 3] + 0.012 * direction
    alignment = _alignment(entry_m=entry, target_m=entry + 0.07 * direction, standoff_mm=12.0)
    tolerance_mm, tolerance_deg = alignment.pose_tolerances()
    good = roll_of(start, alignment.line) + 1.0
    line, scorer = alignment.line, _line_scores(good)[1]
    target = LineTarget(line, scorer)
    outcome = run_targeting(target, cell.tcp_T_tool @ TOOL_T_TIP,
                            LoopConfig(tolerance_mm=tolerance_mm, tolerance_deg=tolerance_deg),
                            cell.measure_tip, cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message
    errors = line_errors(cell.patient_T_tip_true(), line)
    assert errors.entry_mm < 0.8 and errors.target_mm < 0.8 and errors.angle_deg < 0.05 and abs(errors.depth_mm) < 2.0
    # The roll was turned towards the good one (it started 57 deg off), to within the hysteresis
    # (score 20 - off / 3: ROLL_HYSTERESIS_DEG x 3 deg) plus half the candidates' spacing.
    off = abs((roll_of(cell.patient_T_tip_true(), line) - good + math.pi) % (2 * math.pi) - math.pi)
    assert math.degrees(off) < 3 * ROLL_HYSTERESIS_DEG + 0.5 * 360 / ROLL_CANDIDATES + 1.0
