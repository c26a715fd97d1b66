"""The adaptive law's estimator and the law in the loop (ROS-free)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from targeting_core import adaptive, law, se3
from targeting_core.cell import SimulatedCell
from targeting_core.contract import Law, Status
from targeting_core.loop import LoopConfig, run_targeting

X = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.3], 0.7), [0.0, 0.05, 0.1])
SIGMA_ROT = math.radians(0.02)
SIGMA_T = 0.02e-3


def _random_motion(rng, angle_deg=5.0, length_m=0.02, axis=None):
    axis = rng.normal(size=3) if axis is None else axis
    return se3.make_pose(se3.axis_angle_rotation(axis, math.radians(angle_deg)), rng.normal(size=3) * length_m)


def _noisy(pose, rng, sigma_rot=SIGMA_ROT, sigma_t=SIGMA_T):
    return pose @ se3.se3_exp(np.concatenate([rng.normal(size=3) * sigma_t, rng.normal(size=3) * sigma_rot]))


def _error(a, b):
    mm, deg = se3.distance_mm_deg(a, b)
    return float(mm), float(deg)


@pytest.mark.parametrize(("name", "n_theta_deg"), [("wls", 5.0), ("ekf", 5.0), ("wls", 40.0), ("wls", 150.0)])
def test_known_x_recovered_from_noisy_motions(name, n_theta_deg):
    """Ten noisy motion pairs of 5 deg: X to about what the noise allows (each pair's axis is
    known to ~sqrt(2) 0.02 deg / 5 deg = 0.3 deg, ten of them to ~0.1 deg); both designs from
    a small prior error, the chosen one from any."""
    rng = np.random.default_rng(3)
    prior = law.inject_calibration_error(X, n_theta_deg, rng.normal(size=3))
    estimator = adaptive.ESTIMATORS[name](prior, math.radians(1.0), 2e-3)
    for _ in range(10):
        a = _random_motion(rng)
        b = _noisy(se3.inverse(X) @ a @ X, rng)
        assert estimator.add(a, b, math.sqrt(2) * SIGMA_ROT, 2 * SIGMA_T)[0]
    mm, deg = _error(estimator.estimate[0], X)
    assert deg < 0.25 and mm < 1.0, (mm, deg)


def test_wls_recovers_a_gross_error_from_two_pairs():
    """The closed-form rotation does not linearise: 150 deg off, two pairs suffice (the EKF,
    linearised at the wrong estimate, does not get there)."""
    rng = np.random.default_rng(5)
    prior = law.inject_calibration_error(X, 150.0, rng.normal(size=3))
    wls = adaptive.HandEyeEstimator(prior, math.radians(1.0), 2e-3)
    ekf = adaptive.EkfHandEye(prior, math.radians(1.0), 2e-3)
    for _ in range(2):
        a = _random_motion(rng)
        b = _noisy(se3.inverse(X) @ a @ X, rng)
        wls.add(a, b, math.sqrt(2) * SIGMA_ROT, 2 * SIGMA_T)
        ekf.add(a, b, math.sqrt(2) * SIGMA_ROT, 2 * SIGMA_T)
    assert _error(wls.estimate[0], X)[1] < 0.6  # two pairs: ~0.3 deg each (see above)
    assert wls.informed()[0] and wls.demoted[0]
    assert _error(ekf.estimate[0], X)[1] > 10.0


def test_pure_translations_leave_the_translation_unchanged():
    """Pure translations say nothing about t_X: a prior 3 mm off stays 3 mm off, exactly,
    and its rotation (consistent with them) stays too; no NaN."""
    rng = np.random.default_rng(7)
    prior = X @ se3.translation_pose([3e-3, 0.0, 0.0])
    prior = se3.make_pose(X[:3, :3], prior[:3, 3])
    estimator = adaptive.HandEyeEstimator(prior, math.radians(1.0), 2e-3)
    for _ in range(6):
        a = se3.translation_pose(rng.normal(size=3) * 0.02)
        estimator.add(a, se3.inverse(X) @ a @ X, SIGMA_ROT, SIGMA_T)
    assert np.all(np.isfinite(estimator.estimate))
    np.testing.assert_allclose(estimator.estimate[0], prior, atol=1e-9)


def test_one_rotation_axis_leaves_the_rotation_about_it_unchanged():
    """Motions about one axis line fix X but for a screw Z about that line (``A Z X = Z X B``
    for every Z commuting with A): a prior off by such a screw, 20 deg and 5 mm, stays as it
    is; no NaN."""
    rng = np.random.default_rng(11)
    axis_tcp = np.array([0.2, -0.4, 1.0]) / np.linalg.norm([0.2, -0.4, 1.0])
    screw = se3.make_pose(se3.axis_angle_rotation(axis_tcp, math.radians(20.0)), 5e-3 * axis_tcp)
    prior = screw @ X
    estimator = adaptive.HandEyeEstimator(prior, math.radians(1.0), 2e-3)
    for _ in range(6):
        a = se3.make_pose(se3.axis_angle_rotation(axis_tcp, math.radians(rng.uniform(3, 10))))
        estimator.add(a, se3.inverse(X) @ a @ X, SIGMA_ROT, SIGMA_T)
    assert np.all(np.isfinite(estimator.estimate))
    assert not estimator.informed()[0]
    assert _error(estimator.estimate[0], prior)[1] < 1e-6


def test_a_pair_that_breaks_the_screw_invariants_is_gated():
    """A tool motion 2 deg larger than the flange's (the robot did not move as reported)
    cannot satisfy AX = XB for any X: rejected, the estimate unchanged."""
    rng = np.random.default_rng(13)
    estimator = adaptive.HandEyeEstimator(X, math.radians(1.0), 2e-3)
    a = _random_motion(rng)
    b = se3.inverse(X) @ a @ X @ se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], math.radians(2.0)))
    assert not estimator.add(a, b, SIGMA_ROT, SIGMA_T)[0]
    np.testing.assert_allclose(estimator.estimate[0], X)


def test_bad_input_is_refused():
    with pytest.raises(adaptive.AdaptiveError):
        adaptive.HandEyeEstimator(np.full((4, 4), np.nan), 0.01, 1e-3)
    estimator = adaptive.HandEyeEstimator(X, 0.01, 1e-3)
    with pytest.raises(adaptive.AdaptiveError):
        estimator.add(np.eye(4), np.eye(4), -1.0, 1e-5)
    with pytest.raises(adaptive.AdaptiveError):
        adaptive.AdaptiveCorrection(X[None], 0.01, 1e-3, estimator="nope")
    with pytest.raises(adaptive.AdaptiveError):
        adaptive.AdaptiveLaw(X, prior_rotation_deg=0.0)


def test_fallback_restores_the_previous_estimate():
    """An informed estimate updated by a pair after which the error surely grew goes back to
    the estimate before that pair: here a motion that fits another X (3 deg off; its screw
    invariants agree, so no gate catches it) moves the estimate, then the error grows."""
    rng = np.random.default_rng(17)
    state = adaptive.AdaptiveCorrection(X[None], math.radians(1.0), 2e-3)
    base = np.eye(4)
    tool = se3.make_pose(se3.axis_angle_rotation([0, 1, 0], 0.3), [0.1, 0.2, 1.5]) @ X
    for _ in range(4):
        state.observe(tool, base, SIGMA_ROT, SIGMA_T, np.array([False]))
        motion = _random_motion(rng)
        base, tool = base @ motion, tool @ se3.inverse(X) @ motion @ X
    state.observe(tool, base, SIGMA_ROT, SIGMA_T, np.array([False]))
    informed = state.estimate.copy()
    other = X @ se3.make_pose(se3.axis_angle_rotation([0, 0, 1], math.radians(3.0)))
    motion = _random_motion(rng)
    base, tool = base @ motion, tool @ se3.inverse(other) @ motion @ other
    state.observe(tool, base, SIGMA_ROT, SIGMA_T, np.array([False]))
    assert _error(state.estimate[0], informed[0])[1] > 0.1
    motion = _random_motion(rng)
    base, tool = base @ motion, tool @ se3.inverse(X) @ motion @ X
    state.observe(tool, base, SIGMA_ROT, SIGMA_T, np.array([True]))
    np.testing.assert_allclose(state.estimate, informed)
    assert state.fallbacks[0] == 1
    state.observe(tool, base, SIGMA_ROT, SIGMA_T, np.array([True]))  # no update since: nothing to undo
    assert state.fallbacks[0] == 1


@pytest.mark.parametrize("n_theta_deg", [0.0, 40.0, 90.0, 150.0])
def test_adaptive_loop_converges_truly_where_the_paper_cannot(n_theta_deg):
    """Ten goals on the simulated cell (noise, a 1 mm / 1 deg flange error, random N axes):
    every one CONVERGED and truly within tolerance, median moves within the issue's targets.
    The bound rule allows 1 - 0.999 false claims per goal: P(any of 10 false) < 1 %."""
    rng = np.random.default_rng(int(n_theta_deg) + 1)
    config = LoopConfig()
    moves = []
    for i in range(10):
        cell = SimulatedCell(seed=int(n_theta_deg) * 100 + i, repeatability_mm=0.05)
        x_hat = law.inject_calibration_error(cell.tcp_T_tool, n_theta_deg, rng.normal(size=3))
        target = cell.target_near_start(mm=rng.uniform(5, 30), deg=rng.uniform(1, 8), axis=rng.normal(size=3))
        outcome = run_targeting(target, x_hat, config, cell.measure, cell.move,
                                correction_law=adaptive.AdaptiveLaw(x_hat))
        assert outcome.status == Status.CONVERGED, outcome.message
        mm, deg = cell.true_error(target)
        assert mm < config.tolerance_mm and deg < config.tolerance_deg
        assert outcome.law == Law.ADAPTIVE
        assert abs(outcome.calibration_correction_deg - n_theta_deg) < 3.0
        moves.append(outcome.iterations)
    assert np.median(moves) <= {0.0: 2, 40.0: 4, 90.0: 6, 150.0: 8}[n_theta_deg]


def test_paper_law_is_the_default_and_unchanged():
    """Without a law the loop runs the paper's: same moves as PaperLaw given explicitly."""
    outcomes = []
    for law_given in (False, True):
        cell = SimulatedCell(seed=3)
        x_hat = law.inject_calibration_error(cell.tcp_T_tool, 30.0)
        target = cell.target_near_start()
        from targeting_core.loop import PaperLaw
        outcomes.append(run_targeting(target, x_hat, LoopConfig(), cell.measure, cell.move,
                                      correction_law=PaperLaw(x_hat) if law_given else None))
    assert outcomes[0].iterations == outcomes[1].iterations
    assert outcomes[0].translation_error_history_mm == outcomes[1].translation_error_history_mm
    assert outcomes[0].law == Law.PAPER and outcomes[0].calibration_correction_deg == 0.0


@pytest.mark.parametrize("n_theta_deg", [0.0, 90.0, 150.0])
def test_probing_keeps_a_far_goal_inside_the_safety_envelope(n_theta_deg):
    """A target 80 mm and 15 deg away, the node's envelope (30 mm, 20 deg) and probe limits
    (0.6 of it): with any N the tool, as the tracker measures it, never leaves the envelope
    around its straight path, and the goal converges truly."""
    from targeting_core.safety import Envelope

    rng = np.random.default_rng(int(n_theta_deg) + 9)
    cell = SimulatedCell(seed=int(n_theta_deg) + 5, repeatability_mm=0.05)
    x_hat = law.inject_calibration_error(cell.tcp_T_tool, n_theta_deg, rng.normal(size=3))
    target = cell.target_near_start(mm=80.0 / 1.118, deg=15.0, axis=rng.normal(size=3))
    envelope = Envelope(cell.loc_T_tool_true(), target, 30.0, 20.0)
    seen = []

    def measure(count, fresh):
        frames = cell.measure(count, fresh)
        seen.append(envelope.deviation(cell.loc_T_tool_true()))
        return frames

    config = LoopConfig(max_correction_mm=1000.0, max_correction_deg=180.0)
    outcome = run_targeting(target, x_hat, config, measure, cell.move,
                            correction_law=adaptive.AdaptiveLaw(x_hat, probe_mm=18.0, probe_deg=12.0))
    assert outcome.status == Status.CONVERGED, outcome.message
    mm, deg = cell.true_error(target)
    assert mm < config.tolerance_mm and deg < config.tolerance_deg
    assert max(d for d, _ in seen) < 30.0 and max(a for _, a in seen) < 20.0, seen
    assert outcome.iterations <= 8  # the target at 150 deg; probing costs a move or two
