"""Targets held in a DRF frame and the watch for a moved reference, against a simulated cell
with a patient DRF and a camera that can be bumped (ROS-free); judged against the cell's truth."""

import math
import re

import numpy as np
import pytest

from targeting_core import se3
from targeting_core.cell import CERTUS_TOOL_FRAME_SIGMA, ReferencedCell
from targeting_core.loop import LoopConfig, Status, TargetingAborted, run_targeting
from targeting_core.measurement import FrameNoise, average_frames
from targeting_core.reference import REFERENCE_MOVED_ALPHA, ReferenceWatch, relative_frames, relative_noise


def test_a_patient_frame_target_converges_through_a_camera_bump():
    cell = ReferencedCell(seed=3, bump_after_moves=1)
    patient_T_target = se3.inverse(cell.loc_T_patient) @ cell.target_near_start()
    outcome = run_targeting(patient_T_target, cell.tcp_T_tool, LoopConfig(), cell.measure_in_patient, cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message
    assert len(cell.moves) >= 1  # the bump happened during the goal
    error_mm, error_deg = cell.true_error_in_patient(patient_T_target)
    assert error_mm < 0.8 and error_deg < 0.05


def test_a_localizer_target_ends_reference_moved_when_the_camera_is_bumped():
    cell = ReferencedCell(seed=4, bump_after_moves=1)
    outcome = run_targeting(cell.target_near_start(), cell.tcp_T_tool, LoopConfig(), cell.measure_watched,
                            cell.move)
    assert outcome.status == Status.REFERENCE_MOVED, outcome.message
    assert "base_drf moved" in outcome.message and len(cell.moves) == 1


def test_the_watch_stays_quiet_without_a_bump():
    cell = ReferencedCell(seed=5)
    outcome = run_targeting(cell.target_near_start(), cell.tcp_T_tool, LoopConfig(), cell.measure_watched,
                            cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message


def test_the_watch_has_its_stated_false_alarm_rate_and_sees_a_small_jump():
    # 500 comparisons of a still DRF: expected false alarms 500 x 1e-6 = 5e-4, P(any) < 0.05 %.
    cell = ReferencedCell(seed=6)
    loc_T_drf = cell.loc_T_base @ cell.base_T_drf
    watch = ReferenceWatch("base_drf")
    assert watch.check(cell.noisy(loc_T_drf, 10), cell.reference_noise) is None
    alarms = sum(watch.check(cell.noisy(loc_T_drf, 10), cell.reference_noise) is not None for _ in range(500))
    assert alarms == 0 and REFERENCE_MOVED_ALPHA * 500 < 1e-3
    # A 0.3 mm shift (a tenth of the bump) is 6 sigma of a 10-frame mean of the depth axis.
    shifted = se3.translation_pose([0.0, 0.0, 0.3e-3]) @ loc_T_drf
    moved = re.search(r"base_drf moved ([0-9.]+) mm", watch.check(cell.noisy(shifted, 10), cell.reference_noise))
    assert moved and abs(float(moved.group(1)) - 0.3) < 0.1  # a 10-frame mean: ~0.02 mm of noise per axis


def test_relative_noise_is_the_covariance_of_the_paired_frames():
    rng = np.random.default_rng(7)
    cell = ReferencedCell(seed=7)
    loc_T_tool = cell.loc_T_tool_true()
    tool = FrameNoise(np.diag(np.square(CERTUS_TOOL_FRAME_SIGMA)), 0.01)
    reference = FrameNoise(np.diag(np.square(CERTUS_TOOL_FRAME_SIGMA)) * 4.0, 0.01)
    count = 20000
    tool_frames = loc_T_tool @ se3.se3_exp(rng.normal(size=(count, 6)) @ np.linalg.cholesky(tool.frame_covariance).T)
    ref_frames = cell.loc_T_patient @ se3.se3_exp(
        rng.normal(size=(count, 6)) @ np.linalg.cholesky(reference.frame_covariance).T)
    frames = relative_frames(ref_frames, tool_frames)
    patient_T_tool = se3.inverse(cell.loc_T_patient) @ loc_T_tool
    twists = se3.se3_log(se3.inverse(patient_T_tool) @ frames)
    predicted = relative_noise(tool, reference, se3.inverse(patient_T_tool)).frame_covariance
    sampled = np.cov(twists.T)
    # Relative error of a sample variance of 20,000 draws: sqrt(2 / 20000) = 1 %; 5 % is 5 sigma.
    assert np.allclose(np.diag(sampled), np.diag(predicted), rtol=0.05)
    # The lever arm of ~0.3 m carries the reference's rotation noise into the translation.
    assert np.trace(predicted[:3, :3]) > 3 * np.trace(tool.frame_covariance[:3, :3])
    assert relative_noise(tool, None, np.eye(4)) is None


def test_the_stopping_rule_stays_honest_with_a_noisy_reference():
    """One-measurement trials near the tolerance, the reference as noisy as the tool: the claim
    "both true errors within tolerance" is about the patient frame, at 95 %: at most 5 % of the
    stops false. The bound below is that rate plus 4.5 binomial sigmas (exceeded by an honest
    rule with probability < 1e-5); seen: 0 false of 59 stops in 150 trials."""
    rng = np.random.default_rng(8)
    config = LoopConfig()
    cell = ReferencedCell(seed=8)
    stops = false = 0

    def no_move(_):
        raise TargetingAborted(Status.CANCELED, "one measurement per trial")

    for _ in range(150):
        offset = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), math.radians(0.05) * rng.uniform(0, 1.2)),
                               rng.normal(size=3) / math.sqrt(3) * 0.4e-3)
        patient_T_target = se3.inverse(cell.loc_T_patient) @ cell.loc_T_tool_true() @ offset
        outcome = run_targeting(patient_T_target, cell.tcp_T_tool, config, cell.measure_in_patient, no_move)
        if outcome.status == Status.CONVERGED:
            stops += 1
            error_mm, error_deg = cell.true_error_in_patient(patient_T_target)
            false += error_mm >= 0.8 or error_deg >= 0.05
    assert stops > 20
    assert false <= 0.05 * stops + 4.5 * math.sqrt(0.05 * 0.95 * stops)


def test_mismatched_reference_frames_are_refused():
    with pytest.raises(ValueError, match="do not pair"):
        relative_frames(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (4, 1, 1)))
    frames = relative_frames(np.tile(np.eye(4), (3, 1, 1)), np.tile(se3.translation_pose([0.1, 0, 0]), (3, 1, 1)))
    assert np.allclose(average_frames(frames, None).loc_T_tool[:3, 3], [0.1, 0, 0])
