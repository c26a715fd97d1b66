"""AX = YB hand-eye / robot-world calibration solvers (numpy only, no ROS).

The equation, with the frame names of the design (Comparetti et al. 2014)::

    drf_T_tool_i = drf_T_base @ base_T_tcp_i @ tcp_T_tool        (A_i = Y B_i X)

``drf_T_tool_i = inv(loc_T_drf_i) @ loc_T_tool_i`` comes from the tracker and
``base_T_tcp_i`` from the robot; the unknowns are X = ``tcp_T_tool`` (hand-eye) and
Y = ``drf_T_base`` (robot-world). Translations are in metres.

Methods (``METHODS``):

* ``"shah"`` -- Shah 2013: Kronecker-product null space for both rotations, then linear
  least squares for both translations.
* ``"li"`` -- Li, Wang & Wu 2010 (dual quaternions and Kronecker product): rotations and
  translations of X and Y from one linear system of 24 unknowns; the rotations are then
  projected onto SO(3) and the translations re-solved with them.
* ``"tsai"``, ``"park"``, ``"daniilidis"`` -- classic AX = XB solvers on the relative motions
  ``B_j^-1 B_i X = X A_j^-1 A_i`` (Tsai & Lenz 1989, Park & Martin 1994, Daniilidis 1999);
  Y is then the average of ``A_i X^-1 B_i^-1``.
* ``"refined"`` -- Levenberg-Marquardt over X and Y on SE(3) (right perturbations,
  :mod:`calibration.refinement`), started from the better of shah / li. The residual of
  sample i is ``log(inv(Y B_i X) @ A_i)``, expressed in the tool frame, and it is whitened
  with the covariance that the noise actually gives it (:mod:`calibration.noise`):
  body-frame noise of the tool DRF plus the base DRF's body-frame noise carried over its
  lever arm (``Ad(inv(A_i))``), plus the robot's. Residuals in the localizer frame would
  instead multiply the rotation noise by the ~2 m camera distance. The noise model is
  estimated from the residuals (REML variance components, alternated with the solution,
  starting from the configured model and kept where the data cannot tell), so a wrong
  configured model costs little accuracy; with ``calibrate(..., estimate_noise=False)`` it
  stays fixed. An optional robust loss (Huber, Cauchy) down-weights bad samples.

:func:`solve_axyb` is the plain API of the design; :func:`calibrate` adds per-sample
residuals, uncertainty, outlier rejection and a conditioning score.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from calibration import refinement
from calibration.errors import CalibrationError
from calibration.noise import NOISE_BLOCKS, NoiseModel
from targeting_core import se3

__all__ = [
    "METHODS", "CLOSED_FORM_METHODS", "MAX_SAMPLES", "CalibrationError", "NoiseModel", "NOISE_BLOCKS",
    "CalibrationResult", "solve_axyb", "calibrate", "sample_residuals", "condition_score", "check_samples",
]

METHODS = ("shah", "li", "tsai", "park", "daniilidis", "refined")
"""Every method name accepted by :func:`solve_axyb` and :func:`calibrate`."""
CLOSED_FORM_METHODS = ("shah", "li", "tsai", "park", "daniilidis")
ROBUST_LOSSES = (None, "huber", "cauchy")

MIN_SAMPLES = 3
MAX_SAMPLES = 1000
"""Most samples one calibration takes: twice the largest automatic plan (the node's pose_count
allows 500). The pairwise AX = XB terms grow as n^2: at 1000 samples the slowest method (tsai,
outlier rejection on) takes about 4 s and 330 MB here, at 2000 15 s and 1.2 GB, and 100,000
(a file of aliases) would ask for 37 GiB; so a request stays prompt and the node alive."""
MAX_REJECTED = 20
"""Most outliers one calibration rejects (each one re-solves the problem), whatever
max_rejected_fraction allows: a set with more is a bad set, not a few bad samples."""
MAX_PAIRS = 20_000
"""Most pose pairs the AX = XB methods and the checks use: every pair of up to 200 samples."""
MIN_MOTION_DEG = 2.0
"""The largest rotation between any two robot poses must reach this, or the data says nothing."""
MIN_AXIS_SPREAD = 0.03
"""sqrt(lambda2 / lambda1) of the relative rotation vectors' scatter below this: parallel axes."""
MAX_PAIR_ROTATION_DEG = 170.0
"""AX = XB methods ignore relative motions rotating more than this (axis sign ambiguous)."""
MIN_PAIR_ROTATION_DEG = 0.5
"""AX = XB methods ignore relative motions rotating less than this (axis undefined)."""
_CHI6_MEDIAN = 2.3126
"""Median of a chi distribution with 6 degrees of freedom (whitened 6-D residual norm)."""


@dataclasses.dataclass
class CalibrationResult:
    """X, Y and how good they are. Residuals are of ``inv(Y B_i X) @ A_i`` (tool frame)."""

    tcp_T_tool: np.ndarray
    drf_T_base: np.ndarray
    method: str
    sample_count: int                    # samples given
    used_samples: list[int]              # indices the solution was computed from
    rejected_samples: list[int]          # indices rejected as outliers
    translation_residuals_mm: np.ndarray  # per sample given (rejected ones included)
    rotation_residuals_deg: np.ndarray
    translation_rms_mm: float            # over the used samples
    rotation_rms_deg: float
    normalized_residuals: np.ndarray     # per sample: noise-whitened 6-D residual norm
    covariance: np.ndarray               # 12x12 of (X twist, Y twist), right perturbations
    tcp_T_tool_translation_std_mm: float
    tcp_T_tool_rotation_std_deg: float
    drf_T_base_translation_std_mm: float
    drf_T_base_rotation_std_deg: float
    condition_score: float               # 1 = ideal spread of rotation axes, 0 = degenerate
    noise_scale: float                   # sqrt(chi2 / dof) under the configured model: ~1 when it is right
    iterations: int = 0                  # LM iterations ("refined" only)
    noise: NoiseModel = NoiseModel()     # the model the weights, normalized residuals and covariance use
    noise_estimated: bool = False        # noise was estimated from the residuals ("refined")
    noise_scales: dict[str, float] = dataclasses.field(default_factory=dict)
    """Per block of NOISE_BLOCKS: the 1-sigma of ``noise`` over the configured one (inf where
    only the estimate has that noise, NaN where neither has)."""

    def summary(self) -> str:
        """One line for logs and users."""
        return (f"{self.method}: {len(self.used_samples)}/{self.sample_count} samples, "
                f"RMS {self.translation_rms_mm:.3f} mm / {self.rotation_rms_deg:.4f} deg, "
                f"X +-{self.tcp_T_tool_translation_std_mm:.3f} mm / {self.tcp_T_tool_rotation_std_deg:.4f} deg, "
                f"Y +-{self.drf_T_base_translation_std_mm:.3f} mm / {self.drf_T_base_rotation_std_deg:.4f} deg, "
                f"condition {self.condition_score:.2f}, rejected {self.rejected_samples}"
                + (f", noise estimated x{_scales_text(self.noise_scales)}" if self.noise_estimated else ""))


def _scales_text(scales: dict[str, float]) -> str:
    return "/".join(f"{scales.get(name, math.nan):.2f}" for name in NOISE_BLOCKS)


# --------------------------------------------------------------------------- validation

def _as_poses(poses, name: str) -> np.ndarray:
    try:
        arr = np.asarray(poses, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{name}: not an array of 4x4 poses ({exc})") from exc
    if arr.ndim == 2:
        arr = arr[None]
    try:
        return se3.validate_pose(arr, name=name, atol=1e-5)
    except se3.PoseError as exc:
        raise CalibrationError(str(exc)) from exc


def _pair_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pose pairs ``(i, j)``, i < j: all of them up to MAX_PAIRS, else MAX_PAIRS of them
    drawn once with a fixed seed (the same set for the same n), so that the pairwise terms of
    a large sample set cost no more than those of ~200 samples."""
    if n * (n - 1) // 2 <= MAX_PAIRS:
        i, j = np.triu_indices(n, k=1)
        return i, j
    rng = np.random.default_rng(n)
    i = rng.integers(0, n, 2 * MAX_PAIRS)
    j = rng.integers(0, n, 2 * MAX_PAIRS)
    keep = np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1)[i != j], axis=0)
    keep = keep[np.sort(rng.permutation(len(keep))[:MAX_PAIRS])]
    return keep[:, 0], keep[:, 1]


def _relative_rotation_vectors(base_T_tcp: np.ndarray) -> np.ndarray:
    i, j = _pair_indices(len(base_T_tcp))
    rel = np.swapaxes(base_T_tcp[j, :3, :3], -1, -2) @ base_T_tcp[i, :3, :3]
    return se3.so3_log(rel)


def _axis_spread(rotation_vectors: np.ndarray) -> tuple[float, float, float]:
    """Eigenvalues (descending) of the scatter of the rotation vectors."""
    scatter = rotation_vectors.T @ rotation_vectors
    lam = np.sort(np.clip(np.linalg.eigvalsh(scatter), 0.0, None))[::-1]
    return float(lam[0]), float(lam[1]), float(lam[2])


def condition_score(base_T_tcp) -> float:
    """Conditioning of a pose set from the spread of its relative rotation axes.

    ``(sqrt(l2/l1) + sqrt(l3/l1)) / 2`` of the eigenvalues of ``sum w w^T`` over the relative
    rotation vectors ``w`` of all pose pairs: 1 when the axes are spread evenly in 3-D, about
    0.5 or less when they lie in a plane (still solvable), 0 when they are all parallel.
    """
    base_T_tcp = _as_poses(base_T_tcp, "base_T_tcp")
    if len(base_T_tcp) < 2:
        return 0.0
    l1, l2, l3 = _axis_spread(_relative_rotation_vectors(base_T_tcp))
    if l1 <= 0.0:
        return 0.0
    return 0.5 * (math.sqrt(l2 / l1) + math.sqrt(l3 / l1))


def check_samples(drf_T_tool, base_T_tcp) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(drf_T_tool, base_T_tcp)`` arrays, or :class:`CalibrationError` saying
    what is missing (count, NaN / non-rigid, motion size, axis diversity)."""
    drf_T_tool = _as_poses(drf_T_tool, "drf_T_tool")
    base_T_tcp = _as_poses(base_T_tcp, "base_T_tcp")
    if len(drf_T_tool) != len(base_T_tcp):
        raise CalibrationError(f"got {len(drf_T_tool)} drf_T_tool but {len(base_T_tcp)} base_T_tcp "
                               "samples; they must pair up")
    n = len(drf_T_tool)
    if n > MAX_SAMPLES:
        raise CalibrationError(f"{n} samples: a calibration takes at most {MAX_SAMPLES} samples "
                               "(its work grows as the square of the count)")
    if n < MIN_SAMPLES:
        raise CalibrationError(f"need at least {MIN_SAMPLES} samples (poses with rotations about "
                               f"at least two different axes), got {n}")
    rotvecs = _relative_rotation_vectors(base_T_tcp)
    angles_deg = np.degrees(np.linalg.norm(rotvecs, axis=-1))
    if angles_deg.max() < MIN_MOTION_DEG:
        raise CalibrationError(f"motions too small: the robot poses differ by at most "
                               f"{angles_deg.max():.3f} deg of rotation (need > {MIN_MOTION_DEG} deg, "
                               "ideally tens of degrees)")
    l1, l2, _ = _axis_spread(rotvecs)
    if math.sqrt(l2 / l1) < MIN_AXIS_SPREAD:
        axis = np.linalg.eigh(rotvecs.T @ rotvecs)[1][:, -1]
        raise CalibrationError("rotations all about (nearly) parallel axes "
                               f"(about {np.round(axis, 3).tolist()} in the flange frame): X and Y are "
                               "not determined; rotate the flange about at least two different axes")
    return drf_T_tool, base_T_tcp


# --------------------------------------------------------------------------- helpers

def _vec(m: np.ndarray) -> np.ndarray:
    """Column-major vec of ``(..., 3, 3)``."""
    return np.swapaxes(m, -1, -2).reshape(m.shape[:-2] + (9,))


def _unvec(v: np.ndarray) -> np.ndarray:
    return np.swapaxes(v.reshape(v.shape[:-1] + (3, 3)), -1, -2)


def _recover_y(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray, tcp_T_tool: np.ndarray) -> np.ndarray:
    """Y as the average of ``A_i X^-1 B_i^-1``."""
    drf_T_base_i = drf_T_tool @ se3.inverse(tcp_T_tool) @ se3.inverse(base_T_tcp)
    return se3.average_poses(drf_T_base_i)


def _solve_translations(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray,
                        tool_R_tcp: np.ndarray, drf_R_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares translations of Z = X^-1 and Y given their rotations:
    ``R_A t_Z - t_Y = R_Y t_B - t_A`` (the translation part of ``A Z = Y B``)."""
    n = len(drf_T_tool)
    rot_a = drf_T_tool[:, :3, :3]
    lhs = np.concatenate([rot_a, np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2).reshape(3 * n, 6)
    rhs = (np.einsum("ij,nj->ni", drf_R_base, base_T_tcp[:, :3, 3]) - drf_T_tool[:, :3, 3]).reshape(-1)
    sol = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return sol[:3], sol[3:]


def _from_z_y(tool_R_tcp, tool_t_tcp, drf_R_base, drf_t_base):
    tool_T_tcp = se3.make_pose(tool_R_tcp, tool_t_tcp)
    return se3.inverse(tool_T_tcp), se3.make_pose(drf_R_base, drf_t_base)


# --------------------------------------------------------------------------- AX = YB closed forms

_AMBIGUOUS = ("the rotations do not determine X and Y uniquely (for example only half turns about "
              "two axes); add poses rotated by other angles about other axes")

def _shah(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shah 2013. With Z = X^-1: ``R_A R_Z = R_Y R_B`` is linear in vec(R_Z), vec(R_Y)."""
    n = len(drf_T_tool)
    eye = np.eye(3)
    rot_a, rot_b = drf_T_tool[:, :3, :3], base_T_tcp[:, :3, :3]
    k_z = np.einsum("ij,nkl->nikjl", eye, rot_a).reshape(n, 9, 9)            # kron(I, R_A)
    k_y = -np.einsum("nji,kl->nikjl", rot_b, eye).reshape(n, 9, 9)           # -kron(R_B^T, I)
    system = np.concatenate([k_z, k_y], axis=2).reshape(9 * n, 18)
    _, sing, vt = np.linalg.svd(system, full_matrices=False)
    if sing[-2] < 1e-6 * sing[0]:
        raise CalibrationError(_AMBIGUOUS)
    v = vt[-1]
    rz, ry = _unvec(v[:9]), _unvec(v[9:])
    det = np.linalg.det(rz)
    scale = np.sign(det) / abs(det) ** (1.0 / 3.0)
    tool_R_tcp, drf_R_base = se3.orthonormalize(scale * rz), se3.orthonormalize(scale * ry)
    t_z, t_y = _solve_translations(drf_T_tool, base_T_tcp, tool_R_tcp, drf_R_base)
    return _from_z_y(tool_R_tcp, t_z, drf_R_base, t_y)


def _li(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Li, Wang & Wu 2010: rotations and translations together, 24 unknowns
    (vec R_Z, vec R_Y, t_Z, t_Y), 12 equations per sample."""
    n = len(drf_T_tool)
    eye = np.eye(3)
    rot_a, rot_b = drf_T_tool[:, :3, :3], base_T_tcp[:, :3, :3]
    t_a, t_b = drf_T_tool[:, :3, 3], base_T_tcp[:, :3, 3]
    system = np.zeros((n, 12, 24))
    system[:, :9, :9] = np.einsum("ij,nkl->nikjl", eye, rot_a).reshape(n, 9, 9)
    system[:, :9, 9:18] = -np.einsum("nji,kl->nikjl", rot_b, eye).reshape(n, 9, 9)
    # R_A t_Z - t_Y - R_Y t_B = -t_A, with R_Y t_B = kron(t_B^T, I) vec(R_Y)
    system[:, 9:, 9:18] = -np.einsum("nj,ik->nijk", t_b, eye).reshape(n, 3, 9)
    system[:, 9:, 18:21] = rot_a
    system[:, 9:, 21:24] = -eye
    rhs = np.zeros((n, 12))
    rhs[:, 9:] = -t_a
    sol, _, rank, _ = np.linalg.lstsq(system.reshape(12 * n, 24), rhs.reshape(-1), rcond=1e-9)
    if rank < 24:
        raise CalibrationError(_AMBIGUOUS)
    tool_R_tcp, drf_R_base = se3.orthonormalize(_unvec(sol[:9])), se3.orthonormalize(_unvec(sol[9:18]))
    t_z, t_y = _solve_translations(drf_T_tool, base_T_tcp, tool_R_tcp, drf_R_base)
    return _from_z_y(tool_R_tcp, t_z, drf_R_base, t_y)


# --------------------------------------------------------------------------- AX = XB closed forms

def _relative_motions(drf_T_tool: np.ndarray, base_T_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(M, N)`` with ``M X = X N``: M = B_j^-1 B_i (flange), N = A_j^-1 A_i (tool).

    Pairs rotating less than MIN_PAIR_ROTATION_DEG or more than MAX_PAIR_ROTATION_DEG are
    left out; raises when too little remains.
    """
    i, j = _pair_indices(len(base_T_tcp))
    motion_m = se3.inverse(base_T_tcp[j]) @ base_T_tcp[i]
    motion_n = se3.inverse(drf_T_tool[j]) @ drf_T_tool[i]
    angle_deg = se3.rotation_angle_deg(motion_m)
    near_half_turn = angle_deg > MAX_PAIR_ROTATION_DEG
    keep = (angle_deg >= MIN_PAIR_ROTATION_DEG) & ~near_half_turn
    usable = keep.sum() >= 2
    if usable:
        _, l2, _ = _axis_spread(se3.so3_log(motion_m[keep, :3, :3]))
        l1 = _axis_spread(se3.so3_log(motion_m[keep, :3, :3]))[0]
        usable = math.sqrt(l2 / l1) >= MIN_AXIS_SPREAD
    if not usable:
        if near_half_turn.any():
            raise CalibrationError(
                f"{int(near_half_turn.sum())} of {len(angle_deg)} relative rotations are near 180 deg "
                f"(> {MAX_PAIR_ROTATION_DEG} deg), where the AX = XB methods cannot tell the rotation axis' "
                "sign, and the others do not determine X; use 'shah', 'li' or 'refined', or smaller rotations")
        raise CalibrationError("the relative motions do not rotate about at least two different axes")
    return motion_m[keep], motion_n[keep]


def _axxb_translation(motion_m: np.ndarray, motion_n: np.ndarray, tcp_R_tool: np.ndarray) -> np.ndarray:
    """``(R_M - I) t_X = R_X t_N - t_M`` in the least-squares sense."""
    lhs = (motion_m[:, :3, :3] - np.eye(3)).reshape(-1, 3)
    rhs = (np.einsum("ij,nj->ni", tcp_R_tool, motion_n[:, :3, 3]) - motion_m[:, :3, 3]).reshape(-1)
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def _tsai(motion_m: np.ndarray, motion_n: np.ndarray) -> np.ndarray:
    """Tsai & Lenz 1989 with modified Rodrigues vectors ``P = 2 sin(theta / 2) axis``."""
    p_m = 2.0 * se3.quat_from_matrix(motion_m[:, :3, :3])[:, :3]
    p_n = 2.0 * se3.quat_from_matrix(motion_n[:, :3, :3])[:, :3]
    lhs = se3.skew(p_m + p_n).reshape(-1, 3)
    rhs = (p_n - p_m).reshape(-1)
    p_prime = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    p_x = 2.0 * p_prime / math.sqrt(1.0 + p_prime @ p_prime)
    sq = p_x @ p_x
    tcp_R_tool = ((1.0 - 0.5 * sq) * np.eye(3)
                  + 0.5 * (np.outer(p_x, p_x) + math.sqrt(max(4.0 - sq, 0.0)) * se3.skew(p_x)))
    tcp_R_tool = se3.orthonormalize(tcp_R_tool)
    return se3.make_pose(tcp_R_tool, _axxb_translation(motion_m, motion_n, tcp_R_tool))


def _park(motion_m: np.ndarray, motion_n: np.ndarray) -> np.ndarray:
    """Park & Martin 1994: ``log R_M = R_X log R_N``, solved as orthogonal Procrustes
    (equal to their ``(M^T M)^-1/2 M^T`` whenever that exists)."""
    alpha = se3.so3_log(motion_m[:, :3, :3])
    beta = se3.so3_log(motion_n[:, :3, :3])
    u, _, vt = np.linalg.svd(alpha.T @ beta)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    tcp_R_tool = u @ d @ vt
    return se3.make_pose(tcp_R_tool, _axxb_translation(motion_m, motion_n, tcp_R_tool))


def _dual_quat(a_T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit dual quaternion ``(real, dual)`` in (w, x, y, z) order."""
    q = se3.quat_from_matrix(a_T_b[..., :3, :3])
    real = np.concatenate([q[..., 3:], q[..., :3]], axis=-1)
    t_quat = np.concatenate([np.zeros(a_T_b.shape[:-2] + (1,)), a_T_b[..., :3, 3]], axis=-1)
    return real, 0.5 * _quat_mul(t_quat, real)


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    return np.concatenate([pw * qw - np.sum(pv * qv, axis=-1, keepdims=True),
                           pw * qv + qw * pv + np.cross(pv, qv)], axis=-1)


def _daniilidis(motion_m: np.ndarray, motion_n: np.ndarray) -> np.ndarray:
    """Daniilidis 1999: the dual quaternion ``x`` with ``m x = x n`` from the 2-D null space
    of a 6k x 8 system, fixed by |x_real| = 1 and x_real . x_dual = 0."""
    m_r, m_d = _dual_quat(motion_m)
    n_r, n_d = _dual_quat(motion_n)
    flip = np.sign(np.sum(m_r[:, :1] * n_r[:, :1], axis=-1))
    flip[flip == 0] = 1.0
    n_r, n_d = n_r * flip[:, None], n_d * flip[:, None]
    k = len(motion_m)
    system = np.zeros((k, 6, 8))
    a, b, a_d, b_d = m_r[:, 1:], n_r[:, 1:], m_d[:, 1:], n_d[:, 1:]
    system[:, :3, 0] = a - b
    system[:, :3, 1:4] = se3.skew(a + b)
    system[:, 3:, 0] = a_d - b_d
    system[:, 3:, 1:4] = se3.skew(a_d + b_d)
    system[:, 3:, 4] = a - b
    system[:, 3:, 5:8] = se3.skew(a + b)
    vt = np.linalg.svd(system.reshape(6 * k, 8), full_matrices=False)[2]
    v1, v2 = vt[-2], vt[-1]
    u1, w1, u2, w2 = v1[:4], v1[4:], v2[:4], v2[4:]
    # lambda1 v1 + lambda2 v2 with real . dual = 0 and |real| = 1.
    qa, qb, qc = u1 @ w1, u1 @ w2 + u2 @ w1, u2 @ w2
    best = None
    if abs(qa) >= abs(qc):      # solve for s = lambda1 / lambda2
        roots = np.roots([qa, qb, qc]) if abs(qa) > 1e-15 else np.array([-qc / qb])
        pairs = [(s, 1.0) for s in roots.real]
    else:                       # solve for s = lambda2 / lambda1
        roots = np.roots([qc, qb, qa])
        pairs = [(1.0, s) for s in roots.real]
    for l1, l2 in pairs:
        norm2 = np.sum((l1 * u1 + l2 * u2) ** 2)
        if best is None or norm2 > best[0]:
            best = (norm2, l1, l2)
    norm2, l1, l2 = best
    scale = 1.0 / math.sqrt(norm2)
    real = scale * (l1 * u1 + l2 * u2)
    dual = scale * (l1 * w1 + l2 * w2)
    conj = real * np.array([1.0, -1.0, -1.0, -1.0])
    trans = 2.0 * _quat_mul(dual, conj)[1:]
    rot = se3.matrix_from_quat(np.concatenate([real[1:], real[:1]]))
    return se3.make_pose(rot, trans)


_AXXB = {"tsai": _tsai, "park": _park, "daniilidis": _daniilidis}


# --------------------------------------------------------------------------- public API

def _solve(drf_T_tool, base_T_tcp, method, noise, robust_loss, robust_scale, estimate_noise=True):
    """(X, Y, iterations, noise model used) by ``method`` on validated samples."""
    if method == "shah":
        return (*_shah(drf_T_tool, base_T_tcp), 0, noise)
    if method == "li":
        return (*_li(drf_T_tool, base_T_tcp), 0, noise)
    if method in _AXXB:
        motion_m, motion_n = _relative_motions(drf_T_tool, base_T_tcp)
        tcp_T_tool = _AXXB[method](motion_m, motion_n)
        return tcp_T_tool, _recover_y(drf_T_tool, base_T_tcp, tcp_T_tool), 0, noise
    return _refined(drf_T_tool, base_T_tcp, noise, robust_loss, robust_scale, estimate_noise)


def _refined(drf_T_tool, base_T_tcp, noise, robust_loss, robust_scale, estimate_noise):
    """"refined", started from the closed form (shah or li) with the lower weighted cost."""
    starts, errors = [], []
    for start in (_shah, _li):
        try:
            starts.append(start(drf_T_tool, base_T_tcp))
        except CalibrationError as exc:
            errors.append(str(exc))
    if not starts:
        raise CalibrationError(errors[0])
    info = refinement.information(drf_T_tool, starts[0][0], noise)
    costs = [np.sum(refinement.mahalanobis(refinement.residual_twists(drf_T_tool, base_T_tcp, x, y), info) ** 2)
             for x, y in starts]
    x0, y0 = starts[int(np.argmin(costs))]
    if estimate_noise:
        return refinement.refine_noise(drf_T_tool, base_T_tcp, x0, y0, noise, robust_loss, robust_scale)
    return (*refinement.refine(drf_T_tool, base_T_tcp, x0, y0, noise, robust_loss, robust_scale), noise)


def _check_method(method: str, robust_loss) -> str:
    name = (method or "").strip().lower()
    if name not in METHODS:
        raise CalibrationError(f"unknown method '{method}'; choose one of {', '.join(METHODS)}")
    if robust_loss not in ROBUST_LOSSES:
        raise CalibrationError(f"unknown robust loss '{robust_loss}'; choose None, 'huber' or 'cauchy'")
    return name


def solve_axyb(drf_T_tool, base_T_tcp, method: str = "shah") -> tuple[np.ndarray, np.ndarray]:
    """Solve ``drf_T_tool_i = drf_T_base @ base_T_tcp_i @ tcp_T_tool`` for
    ``(tcp_T_tool, drf_T_base)``; arrays (n, 4, 4) in metres. Raises CalibrationError on
    degenerate or invalid input. ``"refined"`` starts from the default :class:`NoiseModel`
    and estimates the noise from the residuals."""
    name = _check_method(method, None)
    drf_T_tool, base_T_tcp = check_samples(drf_T_tool, base_T_tcp)
    tcp_T_tool, drf_T_base, _, _ = _solve(drf_T_tool, base_T_tcp, name, NoiseModel(), None, 3.0)
    return tcp_T_tool, drf_T_base


def sample_residuals(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base) -> tuple[np.ndarray, np.ndarray]:
    """Per sample ``(translation mm, rotation deg)`` of ``inv(Y B_i X) @ A_i``."""
    drf_T_tool = np.asarray(drf_T_tool, dtype=float).reshape(-1, 4, 4)
    base_T_tcp = np.asarray(base_T_tcp, dtype=float).reshape(-1, 4, 4)
    return se3.distance_mm_deg(drf_T_base @ base_T_tcp @ tcp_T_tool, drf_T_tool)


def calibrate(drf_T_tool, base_T_tcp, method: str = "refined", noise: NoiseModel | None = None,
              robust_loss: str | None = None, robust_scale: float = 3.0,
              reject_outliers: bool = False, outlier_threshold: float = 5.0,
              max_rejected_fraction: float = 0.25, estimate_noise: bool = True) -> CalibrationResult:
    """Solve AX = YB by ``method`` and say how good the result is.

    ``noise`` weights "refined" and scales the normalized residuals; with ``estimate_noise``
    "refined" starts from it and estimates the model from the residuals (the result's
    ``noise``, ``noise_scales``, and the 1-sigma of X and Y under it). With
    ``reject_outliers`` the sample whose noise-whitened residual is largest is dropped and
    the problem re-solved while that residual exceeds ``outlier_threshold`` times
    max(1, robust noise scale), up to ``max_rejected_fraction`` of the samples (MAX_REJECTED
    at most); when the noise is estimated, that sample is judged by the solution and noise model estimated
    without it, so it cannot hide by inflating the noise. ``robust_loss`` ("huber",
    "cauchy"; threshold ``robust_scale`` in whitened units) applies to "refined".
    """
    name = _check_method(method, robust_loss)
    noise = noise or NoiseModel()
    if not isinstance(noise, NoiseModel):
        raise CalibrationError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    estimating = estimate_noise and name == "refined"
    drf_T_tool, base_T_tcp = check_samples(drf_T_tool, base_T_tcp)
    n = len(drf_T_tool)
    used = np.arange(n)
    rejected: list[int] = []
    max_rejected = min(int(max_rejected_fraction * n), MAX_REJECTED)

    def solve(indices):
        return _solve(drf_T_tool[indices], base_T_tcp[indices], name, noise, robust_loss, robust_scale,
                      estimating)

    def whitened(solution):
        tcp_T_tool, drf_T_base, _, model = solution
        return refinement.whitened_norms(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base, model)

    solution = solve(used)
    while True:
        dist = whitened(solution)
        if not reject_outliers or len(rejected) >= max_rejected or len(used) <= MIN_SAMPLES:
            break
        worst = used[int(np.argmax(dist[used]))]
        candidate = used[used != worst]
        if not estimating and dist[worst] <= outlier_threshold * max(
                1.0, float(np.median(dist[used])) / _CHI6_MEDIAN):
            break
        try:
            check_samples(drf_T_tool[candidate], base_T_tcp[candidate])
        except CalibrationError:
            break           # dropping it would leave a degenerate set: keep it
        without = solve(candidate)
        if estimating:
            dist_without = whitened(without)
            scale = max(1.0, float(np.median(dist_without[candidate])) / _CHI6_MEDIAN)
            if dist_without[worst] <= outlier_threshold * scale:
                break
        rejected.append(int(worst))
        used, solution = candidate, without

    tcp_T_tool, drf_T_base, iterations, model = solution
    trans_mm, rot_deg = sample_residuals(drf_T_tool, base_T_tcp, tcp_T_tool, drf_T_base)
    cov, noise_scale = refinement.covariance(drf_T_tool[used], base_T_tcp[used], tcp_T_tool, drf_T_base,
                                             noise, model, estimating)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return CalibrationResult(
        tcp_T_tool=tcp_T_tool, drf_T_base=drf_T_base, method=name, sample_count=n,
        used_samples=[int(i) for i in used], rejected_samples=sorted(rejected),
        translation_residuals_mm=trans_mm, rotation_residuals_deg=rot_deg,
        translation_rms_mm=float(np.sqrt(np.mean(trans_mm[used] ** 2))),
        rotation_rms_deg=float(np.sqrt(np.mean(rot_deg[used] ** 2))),
        normalized_residuals=dist, covariance=cov,
        tcp_T_tool_translation_std_mm=float(np.linalg.norm(std[0:3]) * 1e3),
        tcp_T_tool_rotation_std_deg=float(np.degrees(np.linalg.norm(std[3:6]))),
        drf_T_base_translation_std_mm=float(np.linalg.norm(std[6:9]) * 1e3),
        drf_T_base_rotation_std_deg=float(np.degrees(np.linalg.norm(std[9:12]))),
        condition_score=condition_score(base_T_tcp[used]), noise_scale=noise_scale,
        iterations=iterations, noise=model, noise_estimated=estimating,
        noise_scales=model.block_scales(noise))
