"""Unit tests of the automatic calibration procedure against the simulated cell (no ROS):
the recovered X and Y against the truth, skipped poses and their reasons, cancel, invalid
goals and samples that do not determine X and Y."""

import numpy as np
import pytest

from calibration import planning, procedure, sampling, solvers, synthetic
from calibration.procedure import ProcedureConfig, Status
from targeting_core import se3


def _errors(estimate, truth):
    """(mm, deg) between an estimate and the truth."""
    return (float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) * 1e3),
            float(se3.rotation_angle_deg(se3.inverse(truth) @ estimate)))


def _run(cell, config=None, **kwargs):
    progress = []
    outcome = procedure.auto_calibrate(cell.base_T_tcp.copy(), config or ProcedureConfig(), cell.move, cell.sample,
                                       on_progress=progress.append, **kwargs)
    return outcome, progress


def test_noise_free_cell_gives_the_true_x_and_y():
    cell = synthetic.SimulatedCell(0, frame_noise_mm=0.0, frame_noise_deg=0.0)
    outcome, _ = _run(cell)
    assert outcome.status == Status.SUCCEEDED, outcome.message
    for estimate, truth in ((outcome.result.tcp_T_tool, cell.tcp_T_tool),
                            (outcome.result.drf_T_base, cell.drf_T_base)):
        assert max(_errors(estimate, truth)) < 1e-6


def test_recovers_x_and_y_visits_the_plan_and_returns_to_start():
    cell = synthetic.SimulatedCell(1)
    start = cell.base_T_tcp.copy()
    config = ProcedureConfig(seed=4)
    outcome, progress = _run(cell, config)
    assert outcome.succeeded, outcome.message
    assert outcome.message.startswith("refined: 20/20 samples") and not outcome.skipped
    # Per-frame noise 0.5 mm / 0.2 deg averaged over 20 frames: errors of a few tenths.
    x_mm, x_deg = _errors(outcome.result.tcp_T_tool, cell.tcp_T_tool)
    y_mm, y_deg = _errors(outcome.result.drf_T_base, cell.drf_T_base)
    assert x_mm < 1.0 and x_deg < 0.12 and y_mm < 1.2 and y_deg < 0.12, (x_mm, x_deg, y_mm, y_deg)

    plan = planning.plan_poses(start, 20, 25.0, 100.0, seed=4)
    assert outcome.poses_planned == 20 and len(outcome.samples) == 20
    assert np.allclose(cell.sampled, plan)                  # the first sampled where it stood
    assert np.allclose(cell.moves, [*plan[1:], start])      # ... then moved to each, and back
    assert np.allclose([s.base_T_tcp for s in outcome.samples], plan)

    states = [(p.pose_index, p.state) for p in progress]
    assert states[:3] == [(0, "sampling"), (0, "sampled"), (1, "moving")]
    assert states[-1] == (19, "computing") and progress[-1].poses_sampled == 20
    assert all(p.poses_planned == 20 and p.poses_skipped == 0 for p in progress)


def test_unreachable_and_invisible_poses_are_skipped_with_their_reasons():
    start = synthetic.default_cell()["base_T_tcp_ready"]
    plan = planning.plan_poses(start, 20, 25.0, 100.0, seed=2)
    reach_m, view_deg = 0.80, 21.0
    probe = synthetic.SimulatedCell(0)
    unreachable, invisible = set(), set()
    for index, pose in enumerate(plan):
        probe.base_T_tcp = pose
        if np.linalg.norm(pose[:3, 3]) > reach_m:
            unreachable.add(index)
        elif probe.view_angle_deg() > view_deg:
            invisible.add(index)
    assert len(unreachable) >= 2 and len(invisible) >= 2    # the limits exercise both

    cell = synthetic.SimulatedCell(3, reach_m=reach_m, max_view_angle_deg=view_deg)
    outcome, progress = _run(cell, ProcedureConfig(seed=2))
    assert outcome.succeeded, outcome.message
    assert {s.index for s in outcome.skipped} == unreachable | invisible
    for skip in outcome.skipped:
        assert ("out of reach" in skip.reason) == (skip.index in unreachable)
        assert ("not visible" in skip.reason) == (skip.index in invisible)
    assert len(outcome.samples) == 20 - len(outcome.skipped)
    assert f"; {len(outcome.skipped)} skipped: pose {outcome.skipped[0].index}: " in outcome.message
    assert outcome.message.count("pose ") == min(len(outcome.skipped), procedure.REPORTED_SKIPS)
    skipped_feedback = [p for p in progress if p.state == "skipped"]
    assert [p.pose_index for p in skipped_feedback] == [s.index for s in outcome.skipped]
    assert [p.poses_skipped for p in skipped_feedback] == list(range(1, len(outcome.skipped) + 1))
    x_mm, x_deg = _errors(outcome.result.tcp_T_tool, cell.tcp_T_tool)
    assert x_mm < 1.5 and x_deg < 0.15


def test_cancel_before_a_pose_and_while_moving():
    cell = synthetic.SimulatedCell(0)
    start = cell.base_T_tcp.copy()
    outcome, _ = _run(cell, should_cancel=lambda: len(cell.sampled) >= 3)
    assert outcome.status == Status.CANCELED and outcome.message == "canceled"
    assert len(outcome.samples) == 3 and outcome.result is None
    assert len(cell.moves) == 2 and not np.allclose(cell.base_T_tcp, start)   # not sent back

    def move(base_T_tcp):
        if len(cell.moves) == 5:
            raise procedure.Canceled()
        cell.move(base_T_tcp)

    cell = synthetic.SimulatedCell(0)
    outcome = procedure.auto_calibrate(cell.base_T_tcp.copy(), ProcedureConfig(), move, cell.sample)
    assert outcome.status == Status.CANCELED and len(outcome.samples) == 6 and len(cell.moves) == 5


def test_too_few_samples_and_too_small_motions_fail_with_the_solvers_reason():
    cell = synthetic.SimulatedCell(0, max_view_angle_deg=8.0)
    outcome, progress = _run(cell)
    assert outcome.status == Status.FAILED and outcome.result is None
    assert 0 < len(outcome.samples) < solvers.MIN_SAMPLES
    assert f"calibration failed with {len(outcome.samples)} samples ({len(outcome.skipped)} poses skipped)" \
        in outcome.message
    assert "need at least 3 samples" in outcome.message and "; skipped: pose " in outcome.message
    assert progress[-1].state == "computing"

    cell = synthetic.SimulatedCell(0)
    outcome, _ = _run(cell, ProcedureConfig(rotation_range_deg=1.0, translation_range_mm=0.0))
    assert outcome.status == Status.FAILED and len(outcome.samples) == 20
    assert "motions too small" in outcome.message and "skipped:" not in outcome.message


def test_invalid_goals_touch_nothing():
    def never(*_args):
        raise AssertionError("an invalid goal must not move or sample")

    start = synthetic.default_cell()["base_T_tcp_ready"]
    outcome = procedure.auto_calibrate(None, ProcedureConfig(method="nope"), never, never)
    assert outcome.status == Status.INVALID_GOAL and outcome.poses_planned == 0
    assert outcome.message == ("invalid goal: unknown method 'nope' (choose shah, li, tsai, park, "
                               "daniilidis, refined); no recent /lwr/tcp_pose: is lwr_sim running?")
    outcome = procedure.auto_calibrate(start, ProcedureConfig(pose_count=2), never, never)
    assert outcome.message == "invalid goal: need at least 3 poses to calibrate, got 2"
    bad_start = start.copy()
    bad_start[:3, :3] *= 2.0
    outcome = procedure.auto_calibrate(bad_start, ProcedureConfig(), never, never)
    assert outcome.status == Status.INVALID_GOAL and "start pose" in outcome.message


def test_goal_fields_of_zero_keep_the_defaults():
    defaults = ProcedureConfig(pose_count=12, rotation_range_deg=20.0, translation_range_mm=50.0,
                               seed=7, method="shah")
    assert defaults.for_goal() == defaults
    assert defaults.for_goal(14, 30.0, 80.0, 3, " li ") == ProcedureConfig(
        pose_count=14, rotation_range_deg=30.0, translation_range_mm=80.0, seed=3, method="li")


def test_solve_uses_the_options():
    cell = synthetic.SimulatedCell(5)
    samples = []
    for pose in planning.plan_poses(cell.base_T_tcp, 12, 25.0, 100.0, seed=5):
        cell.move(pose)
        samples.append(cell.sample())
    samples[4].drf_T_tool = samples[4].drf_T_tool @ se3.translation_pose([0.004, 0.0, 0.0])
    kept = procedure.solve(samples, "refined", procedure.SolverOptions(reject_outliers=False))
    dropped = procedure.solve(samples, "refined", procedure.SolverOptions(reject_outliers=True))
    assert kept.rejected_samples == [] and dropped.rejected_samples == [4]
    assert procedure.solve(samples, "shah").method == "shah"
    with pytest.raises(solvers.CalibrationError):
        procedure.solve(samples[:2], "refined")


def test_visibility_problem_names_the_missing_drf():
    from types import SimpleNamespace as Ns

    def status(base_visible, tool_visible):
        return Ns(base_drf=Ns(visible=base_visible, markers_seen=4, markers_total=4, message=""),
                  tool=Ns(visible=tool_visible, markers_seen=1, markers_total=4, message="occluded"))

    assert sampling.visibility_problem([status(True, False)] * 4, 5) is None        # too few yet
    assert sampling.visibility_problem([status(True, False)] * 4 + [status(True, True)], 5) is None
    assert sampling.visibility_problem([status(True, True)] + [status(True, False)] * 5, 5) == \
        "tool DRF not visible (1/4 markers): occluded"
    assert sampling.visibility_problem([status(False, True)] * 5, 5) == \
        "base DRF not visible (4/4 markers): no pose"
