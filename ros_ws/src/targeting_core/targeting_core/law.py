"""The iterative targeting law of Comparetti et al. (2014), pure numpy (no ROS).

One place for the maths that the ``/targeting`` node (through ``targeting_core.loop``) and
the batch robustness study (``targeting_core.sweep``) both rely on. Every function accepts a
leading batch shape ``(..., 4, 4)``. Names follow docs/design.md §3 "Frames and notation":

* ``tcp_T_tool_hat`` = X̂, the hand-eye calibration in use; the true one is ``tcp_T_tool`` = X
  and ``X̂ = X @ N`` with N the calibration error (the paper's eq. 2, written in our
  directions);
* ``tool_T_target`` = R_j, the residual ``inv(loc_T_tool_j) @ loc_T_target`` measured after
  move j;
* ``tcp_T_tcp_next`` = Ĉ_j, the correction, so that ``base_T_tcp_{j+1} = base_T_tcp_j @ Ĉ_j``.

Lengths are metres unless a function says otherwise (``length_unit_m=False`` means the poses
carry millimetres, as in the paper's simulation); angles are degrees in names ending in
``_deg`` and radians elsewhere.
"""

from __future__ import annotations

import numpy as np

from targeting_core import se3

__all__ = [
    "TRISECTRIX", "correction", "next_base_T_tcp", "within_tolerance",
    "clamp_correction", "inject_calibration_error", "spectral_radius",
    "convergence_limit_deg", "linear_iterations",
]

#: The paper's rotation axis for N, B_0^θ and T^θ: the trisectrix of the first octant.
TRISECTRIX = np.ones(3) / np.sqrt(3.0)


def _gain_array(gain) -> np.ndarray:
    gain = np.asarray(gain, dtype=float)
    if not np.all(np.isfinite(gain)) or np.any(gain <= 0.0) or np.any(gain > 1.0):
        raise ValueError(f"gain must be in (0, 1], got {gain.tolist()}")
    return gain


def correction(tcp_T_tool_hat: np.ndarray, tool_T_target: np.ndarray, gain=1.0) -> np.ndarray:
    """The corrective move ``tcp_T_tcp_next = (X̂ R_j X̂⁻¹)^k`` (paper eq. 5, gain k in (0, 1]).

    The residual R_j is measured in the tool frame; conjugating it by the calibration X̂
    re-expresses the same rigid motion in the TCP frame, which is what the robot can be told
    to do (eq. 4 with X replaced by its estimate). ``^k`` scales the screw motion
    (``se3.power``); k = 1 is the paper's law.
    """
    gain = _gain_array(gain)
    tcp_T_tool_hat = np.asarray(tcp_T_tool_hat, dtype=float)
    tcp_T_tcp_next = tcp_T_tool_hat @ np.asarray(tool_T_target, dtype=float) @ se3.inverse(tcp_T_tool_hat)
    if np.all(gain == 1.0):
        return tcp_T_tcp_next
    return se3.power(tcp_T_tcp_next, gain)


def next_base_T_tcp(base_T_tcp: np.ndarray, tcp_T_tool_hat: np.ndarray,
                    tool_T_target: np.ndarray, gain=1.0) -> np.ndarray:
    """The next commanded flange pose ``B_{j+1} = B_j @ Ĉ_j`` (eqs. 3 and 6), re-orthonormalised
    so that a long chain of corrections does not drift off SE(3)."""
    tcp_T_tcp_next = correction(tcp_T_tool_hat, tool_T_target, gain)
    return se3.normalize_pose(np.asarray(base_T_tcp, dtype=float) @ tcp_T_tcp_next)


def within_tolerance(tool_T_target: np.ndarray, tol_mm: float, tol_deg: float,
                     length_unit_m: bool = True) -> np.ndarray:
    """The paper's stop test: ‖translation(R_j)‖ < tol_mm and angle(R_j) < tol_deg (strict),
    the errors A^d and A^θ of ``se3.distance_mm_deg``.

    Returns a bool array of the batch shape (a 0-d array for one pose, usable in ``if``).
    """
    error_mm, error_deg = se3.distance_mm_deg(tool_T_target, length_unit_m=length_unit_m)
    return np.asarray((error_mm < tol_mm) & (error_deg < tol_deg))


def _screw_translation_norm(tcp_T_tcp_next: np.ndarray, scale: np.ndarray) -> np.ndarray:
    return np.linalg.norm(se3.translation(se3.power(tcp_T_tcp_next, scale)), axis=-1)


def clamp_correction(tcp_T_tcp_next: np.ndarray, max_translation_mm: float, max_rotation_deg: float,
                     length_unit_m: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Limit one corrective move: ``(clamped, was_clamped)``.

    A correction whose translation or rotation exceeds the limits is replaced by the same
    screw motion scaled down (``C^s``, largest s in (0, 1] keeping both limits), so the robot
    still moves towards the target along the same screw, only less far. The rotation scales
    exactly with s; the translation of ``C^s`` grows monotonically with s but not linearly
    (it follows the helix), so s is found by bisection where the linear guess is not enough.
    """
    if not (max_translation_mm > 0.0 and max_rotation_deg > 0.0):
        raise ValueError("correction limits must be > 0")
    tcp_T_tcp_next = np.asarray(tcp_T_tcp_next, dtype=float)
    limit_len = max_translation_mm * (1e-3 if length_unit_m else 1.0)
    limit_rad = np.radians(max_rotation_deg)
    length = np.linalg.norm(se3.translation(tcp_T_tcp_next), axis=-1)
    angle = se3.rotation_angle(tcp_T_tcp_next)
    was_clamped = np.asarray((length > limit_len) | (angle > limit_rad))
    if not np.any(was_clamped):
        return tcp_T_tcp_next, was_clamped
    guess = np.minimum(1.0, np.minimum(limit_len / np.maximum(length, 1e-300),
                                       limit_rad / np.maximum(angle, 1e-300)))
    # |t(s)| >= s |t| on the helix: where the linear guess is still too long, bisect on s
    # between a feasible low end (0) and an infeasible high end, and keep the feasible one.
    too_long = was_clamped & (_screw_translation_norm(tcp_T_tcp_next, guess) > limit_len)
    low = np.zeros_like(guess)
    high = guess.copy()
    for _ in range(60 if np.any(too_long) else 0):
        mid = 0.5 * (low + high)
        mid_long = _screw_translation_norm(tcp_T_tcp_next, mid) > limit_len
        high = np.where(too_long & mid_long, mid, high)
        low = np.where(too_long & ~mid_long, mid, low)
    scale = np.where(was_clamped, np.where(too_long, low, guess), 1.0)
    clamped = se3.normalize_pose(se3.power(tcp_T_tcp_next, scale))
    return np.where(was_clamped[..., None, None], clamped, tcp_T_tcp_next), was_clamped


def inject_calibration_error(tcp_T_tool_hat: np.ndarray, angle_deg: float,
                             axis=(1.0, 1.0, 1.0)) -> np.ndarray:
    """``tcp_T_tool_hat @ N``: perturb a calibration by the rotation error N of the paper's
    robustness study (§3: N^θ about the trisectrix (1, 1, 1)/√3 by default), eq. 2."""
    n_pose = se3.make_pose(se3.axis_angle_rotation(np.asarray(axis, dtype=float), np.radians(angle_deg)))
    return np.asarray(tcp_T_tool_hat, dtype=float) @ n_pose


def spectral_radius(n_theta_rad, gain=1.0) -> np.ndarray:
    """Per-move contraction of the linearised law around convergence: ``|1 − k e^{iθ}|``.

    With X = I (eq. 8) the residual obeys ``R_{j+1} = (N R_j N⁻¹)^{-k} R_j``; for small R_j
    with twist ξ this is ``ξ_{j+1} = (I − k Ad_N) ξ_j``. The eigenvalues of Ad_N for a
    rotation by θ are 1 and e^{±iθ}, so the error along N's axis shrinks by |1 − k| and the
    error perpendicular to it by |1 − k e^{iθ}| ≥ |1 − k| (for k = 1: 2 sin(θ/2)).
    """
    theta = np.asarray(n_theta_rad, dtype=float)
    gain = _gain_array(gain)
    return np.sqrt(np.maximum(1.0 - 2.0 * gain * np.cos(theta) + gain * gain, 0.0))


def convergence_limit_deg(gain=1.0) -> np.ndarray:
    """Largest N^θ at which the linearised law still contracts: ``|1 − k e^{iθ}| < 1`` ⇔
    ``cos θ > k / 2``, i.e. 60° for the paper's k = 1."""
    return np.degrees(np.arccos(_gain_array(gain) / 2.0))


def linear_iterations(tool_T_target0: np.ndarray, N: np.ndarray, tol_mm: float = 0.8,
                      tol_deg: float = 0.05, max_iter: int = 100, gain=1.0,
                      length_unit_m: bool = False) -> np.ndarray:
    """Moves the *linearised* law needs from the start residual R_0 (−1 if more than max_iter).

    Iterates ``ξ_{j+1} = (I − k Ad_N) ξ_j`` on the twist of R_0 (see :func:`spectral_radius`)
    and applies the stop test to ``|v_j|`` and ``|ω_j|``. Exact for pure translations with a
    pure-rotation N; a close prediction whenever the start error is small. For a pure
    rotation N (the paper's) the twist splits into modes along N's axis, shrinking by
    |1 − k| per move, and perpendicular to it, shrinking by |1 − k e^{iθ}|, which is evaluated
    in closed form. Default units are the paper's (mm), as in ``targeting_core.sweep``.
    """
    xi = se3.se3_log(np.asarray(tool_T_target0, dtype=float))
    N = np.asarray(N, dtype=float)
    gain = np.asarray(_gain_array(gain), dtype=float)
    tol_len = tol_mm * (1e-3 if length_unit_m else 1.0)
    tol_rad = np.radians(tol_deg)
    if not np.any(se3.translation(N)):
        rotvec = se3.so3_log(se3.rotation(N))
        theta = np.linalg.norm(rotvec, axis=-1)
        axis = rotvec / np.where(theta > 0, theta, 1.0)[..., None]
        v_par = np.einsum("...i,...i->...", xi[..., :3], axis)
        w_par = np.einsum("...i,...i->...", xi[..., 3:], axis)
        v_par2, w_par2 = v_par ** 2, w_par ** 2
        v_perp2 = np.maximum(np.sum(xi[..., :3] ** 2, axis=-1) - v_par2, 0.0)
        w_perp2 = np.maximum(np.sum(xi[..., 3:] ** 2, axis=-1) - w_par2, 0.0)
        rho2 = spectral_radius(theta, gain) ** 2
        mu2 = (1.0 - gain) ** 2
        v_par2, v_perp2, w_par2, w_perp2, rho2, mu2 = np.broadcast_arrays(v_par2, v_perp2, w_par2, w_perp2, rho2, mu2)
        rho2, mu2 = rho2.copy(), mu2.copy()
        result = np.full(v_par2.shape, -1, dtype=int)
        open_ = np.ones(v_par2.shape, dtype=bool)
        par_scale = np.ones(v_par2.shape)
        perp_scale = np.ones(v_par2.shape)
        for j in range(max_iter + 1):
            ok = open_ & (par_scale * v_par2 + perp_scale * v_perp2 < tol_len ** 2) \
                & (par_scale * w_par2 + perp_scale * w_perp2 < tol_rad ** 2)
            result[ok] = j
            open_ &= ~ok
            if not np.any(open_):
                break
            par_scale *= mu2
            perp_scale *= rho2
        return result
    step = np.eye(6) - gain[..., None, None] * se3.adjoint(N)
    batch = np.broadcast_shapes(xi.shape[:-1], step.shape[:-2])
    xi = np.broadcast_to(xi, batch + (6,)).copy()
    result = np.full(batch, -1, dtype=int)
    open_ = np.ones(batch, dtype=bool)
    for j in range(max_iter + 1):
        ok = open_ & (np.linalg.norm(xi[..., :3], axis=-1) < tol_len) & (np.linalg.norm(xi[..., 3:], axis=-1) < tol_rad)
        result[ok] = j
        open_ &= ~ok
        if not np.any(open_):
            break
        xi = np.einsum("...ij,...j->...i", step, xi)
    return result
