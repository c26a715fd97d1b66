"""The targeting loop against a simulated cell (ROS-free): an inaccurate robot, a noisy
tracker and a perturbed calibration, as in the paper's experiments; accuracy judged against
the cell's truth."""

import math

import numpy as np
import pytest

from targeting_core import law, se3
from targeting_core.cell import SimulatedCell as Cell
from targeting_core.loop import LoopConfig, Status, TargetingAborted, config_from_goal, run_targeting

NOISE_FREE = (0.0,) * 6


def SimulatedCell(seed=0, noise=True, robot_error_mm=1.0, robot_error_deg=1.0):
    """The shared simulated cell with the Certus-like tool noise, or none."""
    if noise:
        return Cell(seed=seed, robot_error_mm=robot_error_mm, robot_error_deg=robot_error_deg)
    return Cell(seed=seed, frame_sigma=NOISE_FREE, robot_error_mm=robot_error_mm, robot_error_deg=robot_error_deg)


def test_converges_with_exact_calibration_and_robot_error():
    cell = SimulatedCell()
    target = cell.target_near_start()
    outcome = run_targeting(target, cell.tcp_T_tool, LoopConfig(), cell.measure, cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message
    # Robot error is a fixed flange offset: the tracker closes the loop in a couple of moves.
    assert 1 <= outcome.iterations <= 3
    assert outcome.translation_error_bound_mm < 0.8 and outcome.rotation_error_bound_deg < 0.05
    assert outcome.translation_error_mm <= outcome.translation_error_bound_mm
    assert outcome.rotation_error_deg <= outcome.rotation_error_bound_deg
    assert len(outcome.translation_error_history_mm) == outcome.iterations + 1
    assert outcome.confidence == 0.95 and 10 <= outcome.samples <= 320 and outcome.frames == cell.frames_taken
    t_err_mm, r_err_deg = cell.true_error(target)
    assert t_err_mm < 0.8 and r_err_deg < 0.05


def test_zero_iterations_when_already_on_target():
    cell = SimulatedCell()
    outcome = run_targeting(cell.loc_T_tool_true(), cell.tcp_T_tool, LoopConfig(), cell.measure, cell.move)
    assert outcome.status == Status.CONVERGED and outcome.iterations == 0 and cell.moves == []


@pytest.mark.parametrize("n_deg", [20.0, 40.0, 55.0])
def test_iterations_grow_with_calibration_error_as_the_theory_says(n_deg):
    cell = SimulatedCell(noise=False, robot_error_mm=0.0, robot_error_deg=0.0)
    target = cell.target_near_start(mm=30.0, deg=10.0)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, n_deg, (1, 1, 1))
    outcome = run_targeting(target, x_hat, LoopConfig(max_iterations=200), cell.measure, cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message
    # Rotation error contracts by rho = 2 sin(N/2) per move: iterations ~ log(e0/tol)/log(1/rho).
    rho = 2 * math.sin(math.radians(n_deg) / 2)
    predicted = math.log(10.0 / 0.05) / math.log(1 / rho)
    assert outcome.iterations <= 2.0 * predicted + 5
    assert outcome.iterations >= 0.5 * predicted - 2


def test_beyond_sixty_degrees_the_loop_diverges():
    cell = SimulatedCell(noise=False, robot_error_mm=0.0, robot_error_deg=0.0)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, 75.0, (1, 1, 1))
    outcome = run_targeting(cell.target_near_start(), x_hat, LoopConfig(max_correction_deg=180.0,
                            max_correction_mm=1000.0), cell.measure, cell.move)
    assert outcome.status == Status.DIVERGED, outcome.message
    assert outcome.translation_error_history_mm[-1] > outcome.translation_error_history_mm[0] or \
        outcome.rotation_error_history_deg[-1] > outcome.rotation_error_history_deg[0]


def test_max_iterations_is_reported_with_the_moves_made():
    cell = SimulatedCell(noise=False, robot_error_mm=0.0, robot_error_deg=0.0)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, 50.0, (1, 1, 1))
    outcome = run_targeting(cell.target_near_start(), x_hat, LoopConfig(max_iterations=3), cell.measure, cell.move)
    assert outcome.status == Status.MAX_ITERATIONS
    assert outcome.iterations == 3 == len(cell.moves)
    assert len(outcome.rotation_error_history_deg) == 4


def test_noise_and_gain_still_converge():
    cell = SimulatedCell(seed=4)
    target = cell.target_near_start()
    outcome = run_targeting(target, law.inject_calibration_error(cell.tcp_T_tool, 30.0),
                            LoopConfig(gain=0.7), cell.measure, cell.move)
    assert outcome.status == Status.CONVERGED, outcome.message
    t_err_mm, r_err_deg = cell.true_error(target)
    assert t_err_mm < 0.8 and r_err_deg < 0.05


def test_large_corrections_are_clamped_and_reported():
    cell = SimulatedCell(noise=False, robot_error_mm=0.0, robot_error_deg=0.0)
    target = cell.target_near_start(mm=80.0, deg=2.0)
    seen = []
    outcome = run_targeting(target, cell.tcp_T_tool, LoopConfig(max_correction_mm=30.0), cell.measure,
                            cell.move, on_iteration=seen.append)
    assert outcome.status == Status.CONVERGED
    assert seen[0].clamped and not seen[-1].clamped
    step = se3.inverse(cell.moves[0]) @ se3.inverse(se3.inverse(seen[0].base_T_tcp))
    assert np.linalg.norm(se3.translation(se3.inverse(seen[0].base_T_tcp) @ cell.moves[0])) * 1e3 <= 30.0 + 1e-6
    assert step.shape == (4, 4)


def test_aborts_from_the_world_end_the_goal_with_their_status():
    cell = SimulatedCell()

    def occluded(_count, _fresh):
        raise TargetingAborted(Status.TOOL_NOT_VISIBLE, "tool DRF NOT_VISIBLE")

    outcome = run_targeting(cell.target_near_start(), cell.tcp_T_tool, LoopConfig(), occluded, cell.move)
    assert outcome.status == Status.TOOL_NOT_VISIBLE and "NOT_VISIBLE" in outcome.message

    def broken(_pose):
        raise TargetingAborted(Status.ROBOT_FAILED, "robot: unreachable")

    outcome = run_targeting(cell.target_near_start(), cell.tcp_T_tool, LoopConfig(), cell.measure, broken)
    assert outcome.status == Status.ROBOT_FAILED and outcome.iterations == 0
    assert len(outcome.translation_error_history_mm) == 1


def test_cancel_is_checked_every_iteration():
    cell = SimulatedCell(noise=False, robot_error_mm=0.0, robot_error_deg=0.0)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, 50.0)
    outcome = run_targeting(cell.target_near_start(), x_hat, LoopConfig(), cell.measure, cell.move,
                            should_cancel=lambda: len(cell.moves) >= 2)
    assert outcome.status == Status.CANCELED and outcome.iterations == 2


def test_goal_defaults_and_invalid_values():
    config = config_from_goal(0.0, 0.0, 0, 0.0)
    assert (config.tolerance_mm, config.tolerance_deg, config.max_iterations, config.gain,
            config.confidence) == (0.8, 0.05, 100, 1.0, 0.95)
    for args, match in [((-1.0, 0.0, 0, 0.0), "translation tolerance"), ((0.0, math.nan, 0, 0.0), "rotation tolerance"),
                        ((0.0, 181.0, 0, 0.0), "rotation tolerance must be in"),
                        ((0.0, 0.0, 0, 1.5), "gain"), ((0.0, 0.0, 0, -0.2), "gain"),
                        ((0.0, 0.0, 0, 0.0, 0.5), "confidence"), ((0.0, 0.0, 0, 0.0, 0.99999), "confidence"),
                        ((0.0, 0.0, 0, 0.0, math.nan), "confidence")]:
        with pytest.raises(TargetingAborted, match=match) as info:
            config_from_goal(*args)
        assert info.value.status == Status.INVALID_GOAL
    for limits, match in [({"min_samples": 0}, "settle_samples"), ({"min_samples": 2**32 - 1}, "settle_samples"),
                          ({"min_samples": 50, "max_samples": 20}, "max_samples")]:
        with pytest.raises(TargetingAborted, match=match):
            config_from_goal(0.0, 0.0, 0, 0.0, **limits)
    cell = SimulatedCell()
    bad_target = cell.target_near_start()
    bad_target[0, 0] = math.nan
    outcome = run_targeting(bad_target, cell.tcp_T_tool, LoopConfig(), cell.measure, cell.move)
    assert outcome.status == Status.INVALID_GOAL and "NaN" in outcome.message


def test_the_papers_point_estimate_rule_takes_fixed_frames_and_no_bounds():
    cell = SimulatedCell(seed=2)
    seen = []
    config = LoopConfig(min_samples=50, max_samples=50, point_estimate=True)
    outcome = run_targeting(cell.target_near_start(), cell.tcp_T_tool, config, cell.measure, cell.move,
                            on_iteration=seen.append)
    assert outcome.status == Status.CONVERGED, outcome.message
    assert all(it.samples == 50 for it in seen) and cell.frames_taken == 50 * len(seen)
    assert outcome.translation_error_mm < 0.8 and outcome.rotation_error_deg < 0.05
