"""Unit tests of the noise model and of its estimation in "refined": what a model means,
bad models refused, the REML terms, recovery of the true noise, accuracy against the closed
forms when the configured model is wrong."""

import math

import numpy as np
import pytest

from calibration import noise, refinement, solvers, synthetic
from calibration.noise import NOISE_BLOCKS, NoiseModel
from targeting_core import se3

DEFAULT = NoiseModel()
BOTH_DRFS = NoiseModel(0.15, 0.05)
RELATIVE_POSE = NoiseModel.relative_pose_only(0.15, 0.05)
ROBOT_DOMINATED = NoiseModel(0.03, 0.01, 0.15, 0.05)
"""The three data models of the study (bench/bench_calibration_noise.py), at its low level."""


def _exact(seed: int, n_poses: int = 20):
    return synthetic.make_dataset(seed, n_poses=n_poses, tracker_translation_noise_mm=0.0,
                                  tracker_rotation_noise_deg=0.0)


def _noisy(model: NoiseModel, seed: int, n_poses: int = 20):
    exact = _exact(seed, n_poses)
    drf_T_tool, base_T_tcp = model.perturb(exact.drf_T_tool, exact.base_T_tcp, np.random.default_rng(seed + 7))
    return exact, drf_T_tool, base_T_tcp


def _errors(tcp_T_tool, drf_T_base, exact) -> tuple[float, float, float, float]:
    """X rotation deg, X translation mm, Y rotation deg, Y translation mm."""
    x_mm, x_deg = se3.distance_mm_deg(exact.tcp_T_tool, tcp_T_tool)
    y_mm, y_deg = se3.distance_mm_deg(exact.drf_T_base, drf_T_base)
    return float(x_deg), float(x_mm), float(y_deg), float(y_mm)


# ---------------------------------------------------------------------- the model

@pytest.mark.parametrize("field, value", [
    ("tracker_translation_mm", -0.1), ("tracker_rotation_deg", math.nan), ("robot_translation_mm", -1.0),
    ("robot_rotation_deg", math.inf), ("base_drf_translation_mm", math.nan), ("base_drf_rotation_deg", -0.01),
    ("tracker_translation_mm", "0.15 mm"), ("robot_rotation_deg", None)])
def test_bad_noise_model_is_refused_naming_the_entry(field, value):
    with pytest.raises(solvers.CalibrationError, match=f"noise model: {field} "):
        NoiseModel(**{field: value})


def test_noise_model_without_translation_or_rotation_noise_is_refused():
    with pytest.raises(solvers.CalibrationError, match="no translation noise"):
        NoiseModel(0.0, 0.05)
    with pytest.raises(solvers.CalibrationError, match="no rotation noise"):
        NoiseModel.relative_pose_only(0.15, 0.0)
    robot_only = NoiseModel(0.0, 0.0, 0.2, 0.1, 0.0, 0.0)       # a valid model: the robot's noise alone
    assert robot_only.block_variances().tolist() == pytest.approx([0.04, 0.0, 0.0, 0.01])
    exact = _exact(1)
    with pytest.raises(solvers.CalibrationError, match="NoiseModel"):
        solvers.calibrate(exact.drf_T_tool, exact.base_T_tcp, noise=(0.15, 0.05))


def test_model_entries_and_blocks():
    assert DEFAULT.base_drf_mm_deg() == (0.15, 0.05)            # both DRFs alike unless told otherwise
    assert RELATIVE_POSE.base_drf_mm_deg() == (0.0, 0.0)
    assert DEFAULT.block_variances() == pytest.approx([2 * 0.15 ** 2, 0.05 ** 2, 0.05 ** 2, 0.0])
    assert np.allclose(DEFAULT.base_drf_covariance(), DEFAULT.tracker_covariance())
    assert np.allclose(RELATIVE_POSE.base_drf_covariance(), 0.0)
    # with_block_variances scales every translation noise alike and sets the rotations.
    model = NoiseModel(0.1, 0.02, 0.2, 0.03, 0.3, 0.04).with_block_variances([4 * 0.14, 0.05 ** 2, 0.0, 0.01 ** 2])
    assert (model.tracker_translation_mm, model.robot_translation_mm, model.base_drf_translation_mm) == \
        pytest.approx((0.2, 0.4, 0.6))
    assert (model.tracker_rotation_deg, model.base_drf_rotation_deg, model.robot_rotation_deg) == \
        pytest.approx((0.05, 0.0, 0.01))
    scales = model.block_scales(NoiseModel(0.1, 0.02, 0.2, 0.0, 0.3, 0.04))
    assert list(scales) == list(NOISE_BLOCKS)
    assert scales["translation"] == pytest.approx(2.0) and scales["tracker_rotation"] == pytest.approx(2.5)
    assert scales["base_drf_rotation"] == 0.0 and scales["robot_rotation"] == math.inf
    assert math.isnan(RELATIVE_POSE.block_scales(RELATIVE_POSE)["base_drf_rotation"])


def test_residual_covariance_is_what_the_perturbation_gives():
    """The four blocks against Monte Carlo: each DRF pose and the flange pose perturbed in its
    body frame, residuals at the true X and Y. Whitened by the model, their covariance is I
    (20000 draws: each entry within 5 standard errors of its value)."""
    model = NoiseModel(0.3, 0.1, 0.25, 0.12, 0.2, 0.08)
    exact = _exact(4, n_poses=3)
    draws = 20000
    rng = np.random.default_rng(0)
    for i in range(3):
        drf_T_tool, base_T_tcp = model.perturb(np.repeat(exact.drf_T_tool[i:i + 1], draws, axis=0),
                                               np.repeat(exact.base_T_tcp[i:i + 1], draws, axis=0), rng)
        res = refinement.residual_twists(drf_T_tool, base_T_tcp, exact.tcp_T_tool, exact.drf_T_base)
        cov = model.residual_covariance(exact.drf_T_tool[i], exact.tcp_T_tool)[0]
        whitening = np.linalg.inv(np.linalg.cholesky(cov))
        white = res @ whitening.T
        assert np.abs(white.T @ white / draws - np.eye(6)).max() < 5 * math.sqrt(2.0 / draws)
        assert np.abs(white.mean(axis=0)).max() < 5 / math.sqrt(draws)


def test_reml_terms_match_the_dense_formulas():
    """Per-sample REML terms against the 6n x 6n matrices: F_kl = tr(P C_k P C_l) / 2,
    q_k = r^T P C_k P r / 2 (prior included), and the score q - F theta is the gradient of
    the log-likelihood."""
    exact, drf_T_tool, base_T_tcp = _noisy(NoiseModel(0.3, 0.1, 0.2, 0.05), 3, n_poses=6)
    tcp_T_tool, drf_T_base = solvers.solve_axyb(drf_T_tool, base_T_tcp, "li")
    res = refinement.residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
    jac = refinement.jacobian(base_T_tcp, tcp_T_tool)
    blocks = noise.block_matrices(drf_T_tool, tcp_T_tool)
    theta, prior, prior_dof = np.array([0.03, 0.002, 0.001, 0.0005]), np.array([0.02, 0.003, 0.002, 0.0]), 6.0
    size = 6 * len(res)

    def dense(per_sample):
        out = np.zeros((size, size))
        for i, block in enumerate(per_sample):
            out[6 * i:6 * i + 6, 6 * i:6 * i + 6] = block
        return out

    c = [dense(b) for b in blocks]
    sigma, sigma_prior = np.tensordot(theta, np.array(c), axes=1), np.tensordot(prior, np.array(c), axes=1)
    w = np.linalg.inv(sigma)
    j, r = jac.reshape(size, 12), res.reshape(size)
    p = w - w @ j @ np.linalg.inv(j.T @ w @ j) @ j.T @ w
    share = prior_dof / size
    fisher = np.array([[0.5 * np.trace(p @ ck @ p @ cl) + 0.5 * share * np.trace(w @ ck @ w @ cl) for cl in c]
                       for ck in c])
    q = np.array([0.5 * r @ p @ ck @ p @ r + 0.5 * share * np.trace(w @ ck @ w @ sigma_prior) for ck in c])
    objective = -0.5 * (np.linalg.slogdet(sigma)[1] * (1 + share) + np.linalg.slogdet(j.T @ w @ j)[1]
                        + r @ p @ r + share * np.trace(w @ sigma_prior))
    got_objective, got_fisher, got_q = noise._reml(theta, res, jac, blocks, prior, prior_dof, True)
    assert got_fisher == pytest.approx(fisher, rel=1e-9)
    assert got_q == pytest.approx(q, rel=1e-9)
    assert got_objective == pytest.approx(objective, rel=1e-12)
    step = 1e-9
    gradient = [(noise._reml(theta + step * e, res, jac, blocks, prior, prior_dof, False)[0]
                 - noise._reml(theta - step * e, res, jac, blocks, prior, prior_dof, False)[0]) / (2 * step)
                for e in np.eye(4)]
    assert got_q - got_fisher @ theta == pytest.approx(gradient, rel=1e-5)


def test_nonnegative_quadratic_minimum():
    """The scoring target: against every face of the orthant."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        g = rng.normal(size=(4, 4)) * rng.uniform(0.01, 100.0, 4)
        matrix = g @ g.T + 1e-6 * np.trace(g @ g.T) * np.eye(4)
        vector = rng.normal(size=4)
        x = noise._nonnegative_quadratic_min(matrix, vector)
        assert np.all(x >= 0)
        gradient = matrix @ x - vector                       # KKT: zero where free, >= 0 where at 0
        scale = np.abs(vector).max()
        assert np.all(np.abs(gradient[x > 0]) < 1e-9 * scale) and np.all(gradient[x == 0] > -1e-9 * scale)


# ---------------------------------------------------------------------- estimation

def _scaled(model: NoiseModel, scales) -> NoiseModel:
    return model.with_block_variances(model.block_variances() * np.square(scales))


RECOVERY = {
    # name: (configured, truth, samples, blocks checked within 20 %)
    "both DRFs": (DEFAULT, _scaled(DEFAULT, [1.4, 0.7, 1.3, 0.0]), 400,
                  ("translation", "tracker_rotation", "base_drf_rotation")),
    "both DRFs, configured relative pose only": (RELATIVE_POSE, _scaled(DEFAULT, [1.2, 1.2, 0.8, 0.0]), 300,
                                                 ("translation", "tracker_rotation", "base_drf_rotation")),
    "relative pose only": (DEFAULT, NoiseModel.relative_pose_only(0.25, 0.04), 200,
                           ("translation", "tracker_rotation")),
    "robot dominated": (DEFAULT, ROBOT_DOMINATED, 450, ("translation", "robot_rotation")),
}
"""Each data model's blocks against a configured model that is off. Not checked: blocks the
truth lacks (asserted small instead) and, robot dominated, the tracker's rotation blocks (a
fifth of the robot's: far below what 450 samples resolve next to it)."""
Z_MARGIN = 4.5
"""20 % is at least this many predicted standard deviations of every checked 1-sigma:
a two-sided failure rate below 7e-6 per block and data set."""


@pytest.mark.parametrize("name", list(RECOVERY))
def test_estimated_noise_recovers_the_true_blocks(name):
    configured, truth, samples, checked = RECOVERY[name]
    exact, drf_T_tool, base_T_tcp = _noisy(truth, 900 + samples, n_poses=samples)
    result = solvers.calibrate(drf_T_tool, base_T_tcp, noise=configured)
    assert result.noise_estimated and list(result.noise_scales) == list(NOISE_BLOCKS)
    # The test's size: the REML information at the truth predicts each 1-sigma's spread.
    res = refinement.residual_twists(drf_T_tool, base_T_tcp, exact.tcp_T_tool, exact.drf_T_base)
    jac = refinement.jacobian(base_T_tcp, exact.tcp_T_tool)
    true_var = truth.block_variances()
    present = true_var > 0
    _, information, _ = noise.estimate_block_variances(
        res, jac, noise.block_matrices(drf_T_tool, exact.tcp_T_tool), true_var, configured.block_variances(),
        free=present, max_steps=0)
    sd_var = np.sqrt(np.diag(np.linalg.inv(information[np.ix_(present, present)])))
    relative_sd = dict(zip(np.array(NOISE_BLOCKS)[present], sd_var / (2 * true_var[present]), strict=True))
    estimated = result.noise.block_variances()
    for k, block in enumerate(NOISE_BLOCKS):
        if block in checked:
            assert 0.2 >= Z_MARGIN * relative_sd[block], (block, relative_sd[block])
            assert math.sqrt(estimated[k] / true_var[k]) == pytest.approx(1.0, abs=0.2), block
            expected_scale = math.sqrt(true_var[k] / configured.block_variances()[k]) \
                if configured.block_variances()[k] > 0 else math.inf
            assert result.noise_scales[block] == pytest.approx(expected_scale, rel=0.2)
        elif not present[k]:
            assert estimated[k] <= (0.2 * 0.05) ** 2, block       # below a fifth of the default 0.05 deg


def test_zero_blocks_stay_zero_unless_the_data_demand_them():
    """The default model has no robot noise: on tracker-like data it stays at zero."""
    for seed in range(5):
        _, drf_T_tool, base_T_tcp = _noisy(BOTH_DRFS, 40 + seed)
        result = solvers.calibrate(drf_T_tool, base_T_tcp)
        assert result.noise.robot_rotation_deg == 0.0 and math.isnan(result.noise_scales["robot_rotation"])


@pytest.mark.parametrize("model", [BOTH_DRFS, RELATIVE_POSE, ROBOT_DOMINATED], ids=["both", "relative", "robot"])
def test_refined_is_never_worse_than_shah_or_li(model):
    """Medians of 40 trials (20 samples, the default model configured): refined against the
    better of shah and li on each of the four errors. 1.35 is 3.5 standard deviations of
    that ratio's spread between 40-trial batches (the worst: X translation, robot dominated,
    where refined and li are close), so a failure is a regression, not chance."""
    errors = {"refined": [], "shah": [], "li": []}
    for trial in range(40):
        exact, drf_T_tool, base_T_tcp = _noisy(model, 2000 + trial)
        for method in errors:
            errors[method].append(_errors(*solvers.solve_axyb(drf_T_tool, base_T_tcp, method), exact))
    median = {method: np.median(values, axis=0) for method, values in errors.items()}
    closed_form = np.minimum(median["shah"], median["li"])
    assert np.all(median["refined"] <= 1.35 * closed_form), (median["refined"], closed_form)
    if model is not ROBOT_DOMINATED:      # elsewhere refined is clearly better on the rotations
        assert np.all(median["refined"][[0, 2]] < 0.9 * closed_form[[0, 2]])


def test_relative_pose_data_no_longer_cost_x_translation_and_the_uncertainty_follows():
    """The case of the issue: only the relative pose is noisy, at 0.5 mm / 0.2 deg; the
    default model believes the base DRF's lever arm dominates the translation residuals and
    is 3-4x too small. Over 30 data sets: estimated, refined's median X translation error is
    below 0.9 of the fixed model's (typically 0.63; 4 standard deviations of the ratio's
    spread), and the reported 1-sigma of X and Y matches the RMS error within 0.55-1.8
    (typically 0.93-0.99; a 1-sigma from the configured model unscaled would be ~0.3)."""
    model = NoiseModel.relative_pose_only(0.5, 0.2)
    fixed, estimated, predicted = [], [], []
    for trial in range(30):
        exact, drf_T_tool, base_T_tcp = _noisy(model, 3000 + trial)
        fixed.append(_errors(*_solution(solvers.calibrate(drf_T_tool, base_T_tcp, estimate_noise=False)), exact))
        result = solvers.calibrate(drf_T_tool, base_T_tcp)
        estimated.append(_errors(*_solution(result), exact))
        predicted.append((result.tcp_T_tool_rotation_std_deg, result.tcp_T_tool_translation_std_mm,
                          result.drf_T_base_rotation_std_deg, result.drf_T_base_translation_std_mm))
    assert np.median(estimated, axis=0)[1] < 0.9 * np.median(fixed, axis=0)[1]
    ratio = np.median(predicted, axis=0) / np.sqrt(np.mean(np.square(estimated), axis=0))
    assert np.all((0.55 < ratio) & (ratio < 1.8)), ratio


def _solution(result):
    return result.tcp_T_tool, result.drf_T_base


def test_fixed_model_is_kept_when_asked_and_for_closed_forms():
    _, drf_T_tool, base_T_tcp = _noisy(RELATIVE_POSE, 5)
    fixed = solvers.calibrate(drf_T_tool, base_T_tcp, estimate_noise=False)
    assert not fixed.noise_estimated and fixed.noise == DEFAULT
    assert fixed.noise_scales["translation"] == 1.0 and math.isnan(fixed.noise_scales["robot_rotation"])
    assert "noise estimated" not in fixed.summary()
    estimated = solvers.calibrate(drf_T_tool, base_T_tcp)
    assert estimated.noise_estimated and estimated.noise != DEFAULT
    assert estimated.noise.base_drf_rotation_deg < 0.5 * DEFAULT.tracker_rotation_deg
    assert "noise estimated x" in estimated.summary()
    assert estimated.noise_scale == pytest.approx(fixed.noise_scale, rel=0.1)     # against the configured model
    shah = solvers.calibrate(drf_T_tool, base_T_tcp, method="shah")
    assert not shah.noise_estimated and shah.noise == DEFAULT
    assert np.allclose(shah.tcp_T_tool, solvers.solve_axyb(drf_T_tool, base_T_tcp, "shah")[0])


def test_estimated_model_with_outliers_and_robust_loss():
    """Gross errors neither hide behind the noise they inflate nor take the estimate with them."""
    exact = _exact(21)
    data = synthetic.make_dataset(21, outlier_count=3, outlier_error_mm=4.0, tracker_translation_noise_mm=0.0,
                                  tracker_rotation_noise_deg=0.0)
    drf_T_tool, base_T_tcp = RELATIVE_POSE.perturb(data.drf_T_tool, data.base_T_tcp, np.random.default_rng(3))
    rejected = solvers.calibrate(drf_T_tool, base_T_tcp, reject_outliers=True)
    assert rejected.rejected_samples == data.outliers
    assert math.sqrt(rejected.noise.block_variances()[0]) == pytest.approx(0.15, rel=0.35)
    robust = solvers.calibrate(drf_T_tool, base_T_tcp, robust_loss="huber")
    plain = solvers.calibrate(drf_T_tool, base_T_tcp)
    assert robust.noise.block_variances()[0] < plain.noise.block_variances()[0]
    assert _errors(*_solution(robust), exact)[1] < _errors(*_solution(plain), exact)[1]


def _lever_arm_errors(trials: int = 20) -> np.ndarray:
    """Per seeded lever-arm problem (base DRF up to 1.5 m away, noise on the tool-in-DRF pose
    only), the X and Y translation errors [mm] of refined, of refined with the true model
    fixed, and of li: (trials, 6)."""
    errors = []
    true_model = solvers.NoiseModel.relative_pose_only(0.15, 0.05)
    for seed in range(trials):
        data = synthetic.lever_arm_problem(7000 + seed)
        fixed = solvers.calibrate(data.drf_T_tool, data.base_T_tcp, noise=true_model, estimate_noise=False)
        row = []
        for x, y in (solvers.solve_axyb(data.drf_T_tool, data.base_T_tcp, method="refined"),
                     (fixed.tcp_T_tool, fixed.drf_T_base), solvers.solve_axyb(data.drf_T_tool, data.base_T_tcp, "li")):
            row += [np.linalg.norm(x[:3, 3] - data.tcp_T_tool[:3, 3]) * 1e3,
                    np.linalg.norm(y[:3, 3] - data.drf_T_base[:3, 3]) * 1e3]
        errors.append(row)
    return np.array(errors)


def test_refined_with_a_long_lever_arm_is_as_good_as_knowing_the_model():
    """Issue 24 item 7: with the base DRF up to 1.5 m away and only the tool-in-DRF pose noisy,
    the prior kept ~0.01 deg of base DRF rotation (worth ~0.2 mm of translation over the lever
    arm) and refined lost ~10 % to the true model and a figure to OpenCV's LI. The estimate now
    drops a lever-arm block the data do not support: per problem refined matches the true
    model (median ratio within 1 %), and its medians beat li's."""
    errors = _lever_arm_errors()
    ratio_x, ratio_y = np.median(errors[:, 0] / errors[:, 2]), np.median(errors[:, 1] / errors[:, 3])
    assert ratio_x <= 1.01 and ratio_y <= 1.01, (ratio_x, ratio_y)
    medians = np.median(errors, axis=0)
    assert medians[0] <= medians[4] and medians[1] <= medians[5], medians


def test_an_unsupported_base_drf_block_is_dropped_and_a_supported_one_kept():
    lever = synthetic.lever_arm_problem(7100)
    model = solvers.calibrate(lever.drf_T_tool, lever.base_T_tcp).noise
    assert model.base_drf_mm_deg()[1] == 0.0, model          # the data show no base DRF rotation
    both = synthetic.make_dataset(7101, tracker_translation_noise_mm=0.15, tracker_rotation_noise_deg=0.05)
    model = solvers.calibrate(both.drf_T_tool, both.base_T_tcp).noise
    assert 0.02 < model.base_drf_mm_deg()[1] < 0.1, model    # both DRFs noisy: kept
