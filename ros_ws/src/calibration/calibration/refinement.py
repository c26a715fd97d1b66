"""The "refined" method of :mod:`calibration.solvers` (numpy only, no ROS): Levenberg-Marquardt
over X = ``tcp_T_tool`` and Y = ``drf_T_base`` on SE(3), its noise-whitened residuals, the noise
model estimated alternately with X and Y (:func:`refine_noise`), and the covariance of the result.
"""

from __future__ import annotations

import math

import numpy as np

from calibration import noise as noise_blocks
from calibration.noise import NoiseModel
from targeting_core import se3

MAX_NOISE_ROUNDS = 10
"""Rounds of (estimate the noise model, re-solve X and Y) at most in "refined"."""
NOISE_TOLERANCE = 0.01
"""The rounds end once no block's 1-sigma moves by more than this fraction of its kind's total
(weights 1 % off change X and Y by far less than their uncertainty)."""


def residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base) -> np.ndarray:
    """``log(inv(Y B_i X) @ A_i)`` per sample, (n, 6) (v [m], omega [rad]) in the tool frame."""
    predicted = drf_T_base @ base_T_tcp @ tcp_T_tool
    return se3.se3_log(se3.inverse(predicted) @ drf_T_tool)


def information(drf_T_tool, tcp_T_tool, noise: NoiseModel) -> np.ndarray:
    """Per-sample inverse covariance (n, 6, 6) of the tool-frame residual twist."""
    return np.linalg.inv(noise.residual_covariance(drf_T_tool, tcp_T_tool))


def jacobian(base_T_tcp, tcp_T_tool) -> np.ndarray:
    """(n, 6, 12) derivative of the residuals by right perturbations X exp(dx), Y exp(dy):
    to first order the residual moves by ``-dx - Ad(inv(B_i X)) dy``."""
    jac = np.zeros((len(base_T_tcp), 6, 12))
    jac[:, :, :6] = -np.eye(6)
    jac[:, :, 6:] = -se3.adjoint(se3.inverse(base_T_tcp @ tcp_T_tool))
    return jac


def normal_equations(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, info, weights):
    """Gauss-Newton normal equations for right perturbations of X and Y."""
    res = residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
    jac = jacobian(base_T_tcp, tcp_T_tool)
    weighted_jac = (info * weights[:, None, None]) @ jac
    stacked_jac = jac.reshape(-1, 12)
    hessian = stacked_jac.T @ weighted_jac.reshape(-1, 12)
    gradient = weighted_jac.reshape(-1, 12).T @ res.reshape(-1)
    return res, hessian, gradient


def mahalanobis(res: np.ndarray, info: np.ndarray) -> np.ndarray:
    """Per-sample whitened norm ``sqrt(r^T info r)`` of residual twists ``res``."""
    return np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", res, info, res), 0.0))


def whitened_norms(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, noise: NoiseModel) -> np.ndarray:
    """Per-sample noise-whitened residual norm of X and Y under ``noise``."""
    res = residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
    return mahalanobis(res, information(drf_T_tool, tcp_T_tool, noise))


def robust(d: np.ndarray, loss: str | None, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ``(rho(d), IRLS weight)`` of whitened residual norms ``d``."""
    if loss is None:
        return 0.5 * d ** 2, np.ones_like(d)
    if loss == "huber":
        inside = d <= scale
        rho = np.where(inside, 0.5 * d ** 2, scale * (d - 0.5 * scale))
        return rho, np.where(inside, 1.0, scale / np.maximum(d, 1e-300))
    rho = 0.5 * scale ** 2 * np.log1p((d / scale) ** 2)       # cauchy
    return rho, 1.0 / (1.0 + (d / scale) ** 2)


def refine(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, noise: NoiseModel,
           robust_loss: str | None, robust_scale: float, max_iterations: int = 50):
    """Levenberg-Marquardt on SE(3) x SE(3); returns (X, Y, iterations)."""
    info = information(drf_T_tool, tcp_T_tool, noise)

    def cost_of(x_pose, y_pose):
        d = mahalanobis(residual_twists(drf_T_tool, base_T_tcp, x_pose, y_pose), info)
        return float(np.sum(robust(d, robust_loss, robust_scale)[0]))

    cost = cost_of(tcp_T_tool, drf_T_base)
    damping = 1e-4
    iterations = 0
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        res = residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
        weights = robust(mahalanobis(res, info), robust_loss, robust_scale)[1]
        _, hessian, gradient = normal_equations(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base,
                                                info, weights)
        improved = False
        for _ in range(10):
            lhs = hessian + damping * np.diag(np.diag(hessian))
            step = -np.linalg.solve(lhs, gradient)
            x_new = tcp_T_tool @ se3.se3_exp(step[:6])
            y_new = drf_T_base @ se3.se3_exp(step[6:])
            new_cost = cost_of(x_new, y_new)
            if new_cost <= cost:
                improved = True
                break
            damping *= 10.0
        if not improved:
            break
        relative_drop = (cost - new_cost) / max(cost, 1e-300)
        tcp_T_tool, drf_T_base, cost = x_new, y_new, new_cost
        damping = max(damping / 10.0, 1e-9)
        if relative_drop < 1e-10 or np.max(np.abs(step)) < 1e-12:
            break
    return tcp_T_tool, drf_T_base, iterations


def refine_noise(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, noise: NoiseModel,
                 robust_loss: str | None, robust_scale: float):
    """"refined" with the noise model estimated: REML block variances at the current X and Y
    (from the closed-form start on; robust weights scale each sample's covariance), X and Y
    re-solved with them, until the estimate no longer moves. Returns (X, Y, LM iterations,
    estimated model)."""
    model, iterations = None, 0
    for _ in range(MAX_NOISE_ROUNDS):
        res = residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
        weights = None if robust_loss is None else robust(
            mahalanobis(res, information(drf_T_tool, tcp_T_tool, model or noise)), robust_loss, robust_scale)[1]
        estimate = noise_blocks.estimate(noise, model or noise, res, jacobian(base_T_tcp, tcp_T_tool),
                                         drf_T_tool, tcp_T_tool, weights, test_zero_blocks=model is None)
        if model is not None and settled(model, estimate):
            break           # X and Y are already solved with (nearly) this model
        model = estimate
        tcp_T_tool, drf_T_base, more = refine(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, model,
                                              robust_loss, robust_scale)
        iterations += more
    return tcp_T_tool, drf_T_base, iterations, model


def settled(before: NoiseModel, after: NoiseModel) -> bool:
    """No block's 1-sigma moved by more than NOISE_TOLERANCE of its kind's (translation,
    rotation) total."""
    old, new = np.sqrt(before.block_variances()), after.block_variances()
    total = np.array([math.sqrt(new[0])] + [math.sqrt(new[1:].sum())] * 3)
    return bool(np.max(np.abs(np.sqrt(new) - old) / total) < NOISE_TOLERANCE)


def covariance(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, configured: NoiseModel,
               used: NoiseModel, estimated: bool) -> tuple[np.ndarray, float]:
    """First-order covariance of (X, Y) twists under the ``used`` model, and the a-posteriori
    noise factor sqrt(chi2 / dof) of the ``configured`` one, which scales the covariance
    unless the model was estimated (then it already fits the residuals)."""
    n = len(drf_T_tool)
    dof = 6 * n - 12
    res = residual_twists(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
    chi2 = float(np.sum(mahalanobis(res, information(drf_T_tool, tcp_T_tool, configured)) ** 2))
    noise_scale = math.sqrt(chi2 / dof) if dof > 0 else float("nan")
    _, hessian, _ = normal_equations(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base,
                                     information(drf_T_tool, tcp_T_tool, used), np.ones(n))
    try:
        cov = np.linalg.inv(hessian)
    except np.linalg.LinAlgError:
        return np.full((12, 12), np.nan), noise_scale
    return cov * (noise_scale ** 2 if dof > 0 and not estimated else 1.0), noise_scale
