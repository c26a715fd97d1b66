"""Poses from markers (numpy only, no ROS): the weighted Kabsch fit of a rigid body to its
measured markers, and the linearised covariance of that fit under the tracker's noise.
"""

from __future__ import annotations

import numpy as np

from tracker_sim.tracker_config import MM, RigidBody, TrackerConfig

__all__ = ["fit_rigid", "predicted_pose_covariance"]


def fit_rigid(model_points: np.ndarray, measured_points: np.ndarray,
              weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted Kabsch fit, batched: the pose ``a_T_b`` minimising
    ``sum_i w_i |a_T_b @ model_i - measured_i|^2``.

    ``model_points`` and ``measured_points`` are ``(..., n, 3)``, ``weights`` ``(..., n)``
    (0/1 masks select markers; None means all). Returns ``(a_T_b (..., 4, 4), residual
    distances (..., n) for every point, ok (...))`` where ``ok`` is False for fits with
    fewer than three weighted points or a degenerate (collinear) point set.
    """
    model = np.asarray(model_points, dtype=float)
    measured = np.asarray(measured_points, dtype=float)
    if weights is None:
        w = np.ones(np.broadcast_shapes(model.shape[:-1], measured.shape[:-1]))
    else:
        w = np.asarray(weights, dtype=float)
    count = (w > 0.0).sum(axis=-1)
    wsum = w.sum(axis=-1, keepdims=True)
    wn = (w / np.where(wsum == 0.0, 1.0, wsum))[..., None, :]  # (..., 1, n)
    # matmul instead of reductions: fewer numpy calls, which dominate at this size.
    centroid_model = (wn @ model)[..., 0, :]
    centroid_meas = (wn @ measured)[..., 0, :]
    cross = np.swapaxes(model - centroid_model[..., None, :], -1, -2) @ \
        ((measured - centroid_meas[..., None, :]) * np.swapaxes(wn, -1, -2))
    u, singular, vt = np.linalg.svd(cross)
    v, ut = np.swapaxes(vt, -1, -2), np.swapaxes(u, -1, -2)
    rot = v @ ut
    # Reflection guard: force det(R) = +1 by flipping the axis of the smallest singular value.
    reflected = np.linalg.det(rot) < 0.0
    if reflected.any():
        d = np.ones(cross.shape[:-2] + (3,))
        d[..., 2] = np.where(reflected, -1.0, 1.0)
        rot = (v * d[..., None, :]) @ ut
    trans = centroid_meas - (rot @ centroid_model[..., :, None])[..., 0]
    pose = np.zeros(rot.shape[:-2] + (4, 4))
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = trans
    pose[..., 3, 3] = 1.0
    diff = model @ np.swapaxes(rot, -1, -2) + (trans[..., None, :] - measured)
    residual = np.sqrt((diff * diff).sum(axis=-1))
    ok = (count >= 3) & (singular[..., 1] > 1e-9 * np.maximum(singular[..., 0], 1e-300))
    return pose, residual, ok


def predicted_pose_covariance(body: RigidBody, loc_T_body: np.ndarray, config: TrackerConfig,
                              used: np.ndarray | None = None) -> np.ndarray:
    """Linearised covariance ``(6, 6)`` of the fitted pose error ``inv(loc_T_true) @
    loc_T_fitted`` as a twist ``(v [m], omega [rad])`` in the body frame, for the
    (unweighted) Kabsch fit of ``used`` markers under the tracker's anisotropic noise.

    The fit is least squares with Jacobian ``J_i = R B_i``, ``B_i = [I, -[m_i]x]``, per marker,
    so the covariance is ``(J^T J)^-1 J^T Sigma J (J^T J)^-1`` with ``Sigma`` the per-marker
    noise (plus the quantisation variance ``resolution^2 / 12``); ``J^T J = sum B_i^T B_i``
    and ``J^T Sigma J = sum B_i^T (R^T Sigma_i R) B_i``, the noise turned into the body frame.
    """
    rot = np.asarray(loc_T_body, dtype=float)[:3, :3]
    markers = body.markers if used is None else body.markers[np.asarray(used, dtype=bool)]
    basis = np.zeros((len(markers), 3, 6))
    basis[:, 0, 0] = basis[:, 1, 1] = basis[:, 2, 2] = 1.0
    basis[:, 0, 4], basis[:, 0, 5] = markers[:, 2], -markers[:, 1]
    basis[:, 1, 3], basis[:, 1, 5] = -markers[:, 2], markers[:, 0]
    basis[:, 2, 3], basis[:, 2, 4] = markers[:, 1], -markers[:, 0]
    variance = config.sigma_m ** 2 + (config.resolution_mm * MM) ** 2 / 12.0
    noise_body = (rot.T * variance) @ rot
    flat = basis.reshape(-1, 6)
    normal_inv = np.linalg.inv(flat.T @ flat)
    return normal_inv @ (flat.T @ (noise_body @ basis).reshape(-1, 6)) @ normal_inv
