"""SE(3) toolkit shared by every package (numpy only, no ROS).

Conventions
-----------
* A pose ``a_T_b`` is a 4x4 homogeneous matrix: the pose of frame b expressed in frame a,
  so ``a_T_b @ b_T_c == a_T_c``. Functions accept a leading batch shape ``(..., 4, 4)``.
* Quaternions are ``(x, y, z, w)``, the order of ``geometry_msgs/Quaternion``.
* Twists (the SE(3) logarithm) are ``(v, omega)``: linear part first, as in Pinocchio's
  ``Motion`` and Sophus' ``SE3::log``. :func:`hat` makes the 4x4 se(3) matrix of a twist and
  :func:`skew` the 3x3 so(3) matrix of a rotation vector; :func:`vee` inverts both (it
  reads the shape), and :func:`adjoint` is the 6x6 matrix of ``xi -> vee(T hat(xi) T^-1)``.
* Poses compose with ``@``; the motion between two poses is ``b_T_c = inverse(a_T_b) @ a_T_c``.
* Angles are radians and lengths are whatever unit the translations carry (metres inside
  ROS messages); helpers that report in degrees or millimetres say so in their name.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "identity", "make_pose", "rotation", "translation", "inverse",
    "transform_points", "skew", "hat", "vee", "adjoint", "so3_exp", "so3_log", "rotation_angle",
    "rotation_angle_deg", "se3_exp", "se3_log", "power", "axis_angle_rotation",
    "translation_pose", "orthonormalize", "normalize_pose",
    "quat_from_matrix", "matrix_from_quat", "pose_from_xyz_quat", "xyz_quat_from_pose",
    "pose_to_dict", "pose_from_dict", "average_quaternions", "average_poses",
    "distance_mm_deg", "is_rigid", "validate_pose", "validate_quaternion",
    "PoseError",
]

_SMALL = 1e-8

SERIES_BELOW_RAD = 1e-2
"""Below this rotation angle the left Jacobian's coefficients are taken from their Taylor series
(truncation < 1e-16 there): their closed forms cancel, and (1 - θ sin θ / (2 (1 - cos θ))) / θ² in
se3_log had a relative error of order 1 at θ = 1e-4 (a power of a near-translation off by 1e-8 m)."""


class PoseError(ValueError):
    """An array that should be a rigid transform (or unit quaternion) is not one."""


# --------------------------------------------------------------------------- construction

def identity(batch: int | tuple[int, ...] | None = None) -> np.ndarray:
    """The identity pose, optionally with a batch shape."""
    if batch is None:
        return np.eye(4)
    shape = (batch,) if isinstance(batch, int) else tuple(batch)
    return np.broadcast_to(np.eye(4), shape + (4, 4)).copy()


def make_pose(rotation_matrix: np.ndarray | None = None,
              translation_vector: np.ndarray | None = None) -> np.ndarray:
    """Pose from a rotation ``(..., 3, 3)`` and a translation ``(..., 3)`` (either may be None)."""
    rot = np.eye(3) if rotation_matrix is None else np.asarray(rotation_matrix, dtype=float)
    trans = np.zeros(3) if translation_vector is None else np.asarray(translation_vector, dtype=float)
    batch = np.broadcast_shapes(rot.shape[:-2], trans.shape[:-1])
    pose = np.zeros(batch + (4, 4))
    pose[..., :3, :3] = rot
    pose[..., :3, 3] = trans
    pose[..., 3, 3] = 1.0
    return pose


def rotation(a_T_b: np.ndarray) -> np.ndarray:
    """Rotation block ``(..., 3, 3)`` (a view)."""
    return np.asarray(a_T_b)[..., :3, :3]


def translation(a_T_b: np.ndarray) -> np.ndarray:
    """Translation ``(..., 3)`` (a view)."""
    return np.asarray(a_T_b)[..., :3, 3]


def inverse(a_T_b: np.ndarray) -> np.ndarray:
    """``b_T_a`` computed in closed form (transpose of the rotation), batched."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    rot_t = np.swapaxes(a_T_b[..., :3, :3], -1, -2)
    return make_pose(rot_t, -np.einsum("...ij,...j->...i", rot_t, a_T_b[..., :3, 3]))


def transform_points(a_T_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points ``(..., n, 3)`` given in frame b, expressed in frame a."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    points_b = np.asarray(points_b, dtype=float)
    return (np.einsum("...ij,...nj->...ni", a_T_b[..., :3, :3], points_b)
            + a_T_b[..., None, :3, 3])


# --------------------------------------------------------------------------- Lie algebra

def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]x`` of ``(..., 3)`` vectors: the so(3) hat."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def hat(xi: np.ndarray) -> np.ndarray:
    """The se(3) matrix ``[[skew(omega), v], [0, 0]]`` ``(..., 4, 4)`` of twists ``(v, omega)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` for ``(..., 3, 3)`` (3-vectors) and of :func:`hat` for
    ``(..., 4, 4)`` (twists ``(v, omega)``); the rotation part is read from the
    skew-symmetric part, so ``m`` may carry a symmetric error."""
    m = np.asarray(m, dtype=float)
    omega = 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2],
                            m[..., 0, 2] - m[..., 2, 0],
                            m[..., 1, 0] - m[..., 0, 1]], axis=-1)
    if m.shape[-2:] == (4, 4):
        return np.concatenate([m[..., :3, 3], omega], axis=-1)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"vee takes (..., 3, 3) or (..., 4, 4) matrices, got shape {m.shape}")
    return omega


def adjoint(a_T_b: np.ndarray) -> np.ndarray:
    """Adjoint ``(..., 6, 6)`` of a pose, ``[[R, [t]x R], [0, R]]`` for twists ``(v, omega)``.

    It carries a twist given in frame b into frame a: ``adjoint(T) @ xi == vee(T hat(xi) T^-1)``,
    so ``T @ se3_exp(xi) @ inverse(T) == se3_exp(adjoint(T) @ xi)``.
    """
    a_T_b = np.asarray(a_T_b, dtype=float)
    rot = a_T_b[..., :3, :3]
    out = np.zeros(a_T_b.shape[:-2] + (6, 6))
    out[..., :3, :3] = rot
    out[..., 3:, 3:] = rot
    out[..., :3, 3:] = skew(a_T_b[..., :3, 3]) @ rot
    return out


# --------------------------------------------------------------------------- SO(3)


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``omega`` (Rodrigues, series near 0)."""
    omega = np.asarray(omega, dtype=float)
    theta2 = np.sum(omega * omega, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2 ** 2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2 ** 2 / 720.0,
                 (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(omega)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def so3_log(rotation_matrix: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix, accurate near 0 and near pi.

    Goes through the (w >= 0) quaternion, whose ``2 atan2(|v|, w)`` form keeps full
    precision at both ends where ``arccos((tr R - 1) / 2)`` does not.
    """
    q = quat_from_matrix(rotation_matrix)
    v, w = q[..., :3], q[..., 3]
    norm_v = np.linalg.norm(v, axis=-1)
    small = norm_v < 1e-7
    safe_norm = np.where(small, 1.0, norm_v)
    # |v| small means w is close to 1: use the series of atan(x)/x with x = |v|/w.
    scale = np.where(small, 2.0 / w * (1.0 - (norm_v / w) ** 2 / 3.0),
                     2.0 * np.arctan2(norm_v, w) / safe_norm)
    return v * scale[..., None]


def rotation_angle(rotation_or_pose: np.ndarray) -> np.ndarray:
    """Axis-angle magnitude in [0, pi] of ``(..., 3, 3)`` rotations or ``(..., 4, 4)`` poses.

    This is the paper's quaternion formula ``2 acos(|w|)``, evaluated as
    ``2 atan2(|v|, |w|)`` so that it stays accurate near 0 and near 180 degrees.
    """
    m = np.asarray(rotation_or_pose, dtype=float)
    q = quat_from_matrix(m[..., :3, :3])
    return 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))


def rotation_angle_deg(rotation_or_pose: np.ndarray) -> np.ndarray:
    """:func:`rotation_angle` in degrees."""
    return np.degrees(rotation_angle(rotation_or_pose))


def axis_angle_rotation(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about ``axis`` (normalised here; must not be zero)."""
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(norm < _SMALL):
        raise PoseError("rotation axis must not be the zero vector")
    angle = np.asarray(angle, dtype=float)
    return so3_exp(axis / norm * angle[..., None])


def translation_pose(translation_vector: np.ndarray) -> np.ndarray:
    """Pure-translation pose."""
    return make_pose(None, translation_vector)


def orthonormalize(rotation_matrix: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (polar decomposition by SVD, determinant forced to +1)."""
    m = np.asarray(rotation_matrix, dtype=float)
    u, _, vt = np.linalg.svd(m)
    det = np.linalg.det(u @ vt)
    d = np.ones(m.shape[:-2] + (3,))
    d[..., 2] = np.sign(det) + (det == 0)
    return (u * d[..., None, :]) @ vt


def normalize_pose(a_T_b: np.ndarray) -> np.ndarray:
    """Pose with its rotation re-orthonormalised and its bottom row reset."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    return make_pose(orthonormalize(a_T_b[..., :3, :3]), a_T_b[..., :3, 3])


# --------------------------------------------------------------------------- SE(3) exp / log

def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Pose of the twist ``xi = (v, omega)`` ``(..., 6)``."""
    xi = np.asarray(xi, dtype=float)
    v, omega = xi[..., :3], xi[..., 3:]
    theta2 = np.sum(omega * omega, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < SERIES_BELOW_RAD
    safe = np.where(small, 1.0, theta)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2 ** 2 / 720.0 - theta2 ** 3 / 40320.0,
                 (1.0 - np.cos(safe)) / (safe * safe))
    c = np.where(small, 1.0 / 6.0 - theta2 / 120.0 + theta2 ** 2 / 5040.0 - theta2 ** 3 / 362880.0,
                 (safe - np.sin(safe)) / (safe ** 3))
    k = skew(omega)
    left_jacobian = np.eye(3) + b[..., None, None] * k + c[..., None, None] * (k @ k)
    return make_pose(so3_exp(omega), np.einsum("...ij,...j->...i", left_jacobian, v))


def se3_log(a_T_b: np.ndarray) -> np.ndarray:
    """Twist ``(v, omega)`` with ``se3_exp(se3_log(T)) == T``; rotation angle in [0, pi]."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    omega = so3_log(a_T_b[..., :3, :3])
    theta2 = np.sum(omega * omega, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < SERIES_BELOW_RAD
    safe = np.where(small, 1.0, theta)
    # Coefficient of K^2 in the inverse left Jacobian: (1 - theta sin / (2 (1 - cos))) / theta^2
    d = np.where(small, 1.0 / 12.0 + theta2 / 720.0 + theta2 ** 2 / 30240.0 + theta2 ** 3 / 1209600.0,
                 (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / (safe * safe))
    k = skew(omega)
    inv_left_jacobian = np.eye(3) - 0.5 * k + d[..., None, None] * (k @ k)
    v = np.einsum("...ij,...j->...i", inv_left_jacobian, a_T_b[..., :3, 3])
    return np.concatenate([v, omega], axis=-1)


def power(a_T_b: np.ndarray, k: np.ndarray | float) -> np.ndarray:
    """Fractional power ``exp(k log T)``: the screw motion of T scaled by ``k``."""
    k = np.asarray(k, dtype=float)
    return se3_exp(se3_log(a_T_b) * k[..., None])


# --------------------------------------------------------------------------- quaternions

def quat_from_matrix(rotation_matrix: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (Shepperd's method, batched)."""
    m = np.asarray(rotation_matrix, dtype=float)[..., :3, :3]
    if m.ndim == 2:
        return _quat_from_single_matrix(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    candidates = np.stack([trace, m00, m11, m22], axis=-1)
    choice = np.argmax(candidates, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # Each branch divides by the largest of 4w^2, 4x^2, 4y^2, 4z^2 for conditioning.
    for branch in range(4):
        sel = choice == branch
        if not np.any(sel):
            continue
        s = m[sel]
        a00, a11, a22 = s[:, 0, 0], s[:, 1, 1], s[:, 2, 2]
        if branch == 0:
            r = np.sqrt(np.maximum(1.0 + a00 + a11 + a22, 0.0)) * 2.0
            vals = [(s[:, 2, 1] - s[:, 1, 2]) / r, (s[:, 0, 2] - s[:, 2, 0]) / r,
                    (s[:, 1, 0] - s[:, 0, 1]) / r, 0.25 * r]
        elif branch == 1:
            r = np.sqrt(np.maximum(1.0 + a00 - a11 - a22, 0.0)) * 2.0
            vals = [0.25 * r, (s[:, 0, 1] + s[:, 1, 0]) / r, (s[:, 0, 2] + s[:, 2, 0]) / r,
                    (s[:, 2, 1] - s[:, 1, 2]) / r]
        elif branch == 2:
            r = np.sqrt(np.maximum(1.0 - a00 + a11 - a22, 0.0)) * 2.0
            vals = [(s[:, 0, 1] + s[:, 1, 0]) / r, 0.25 * r, (s[:, 1, 2] + s[:, 2, 1]) / r,
                    (s[:, 0, 2] - s[:, 2, 0]) / r]
        else:
            r = np.sqrt(np.maximum(1.0 - a00 - a11 + a22, 0.0)) * 2.0
            vals = [(s[:, 0, 2] + s[:, 2, 0]) / r, (s[:, 1, 2] + s[:, 2, 1]) / r, 0.25 * r,
                    (s[:, 1, 0] - s[:, 0, 1]) / r]
        q[sel] = np.stack(vals, axis=-1)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def _quat_from_single_matrix(m: np.ndarray) -> np.ndarray:
    """:func:`quat_from_matrix` of one 3x3 matrix in Python floats: the same branches, ~20x
    faster than the batched path for the one-pose-per-message case of the nodes."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    if not all(map(math.isfinite, (m00, m01, m02, m10, m11, m12, m20, m21, m22))):
        return np.full(4, np.nan)
    trace = m00 + m11 + m22
    largest = max(trace, m00, m11, m22)
    if largest == trace:
        r = math.sqrt(max(1.0 + trace, 0.0)) * 2.0
        q = [(m21 - m12) / r, (m02 - m20) / r, (m10 - m01) / r, 0.25 * r]
    elif largest == m00:
        r = math.sqrt(max(1.0 + m00 - m11 - m22, 0.0)) * 2.0
        q = [0.25 * r, (m01 + m10) / r, (m02 + m20) / r, (m21 - m12) / r]
    elif largest == m11:
        r = math.sqrt(max(1.0 - m00 + m11 - m22, 0.0)) * 2.0
        q = [(m01 + m10) / r, 0.25 * r, (m12 + m21) / r, (m02 - m20) / r]
    else:
        r = math.sqrt(max(1.0 - m00 - m11 + m22, 0.0)) * 2.0
        q = [(m02 + m20) / r, (m12 + m21) / r, 0.25 * r, (m10 - m01) / r]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0.0:
        norm = -norm
    return np.array([q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm])


def _matrix_from_single_quat(x: float, y: float, z: float, w: float) -> np.ndarray:
    """:func:`matrix_from_quat` of one quaternion in Python floats (normalised first)."""
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not norm > 0.0:  # zero or NaN: NaN out, as the batched path gives
        return np.full((3, 3), np.nan)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_from_quat(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(x, y, z, w)``; the quaternion is normalised first
    (check it with :func:`validate_quaternion` where a non-unit input is an error)."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.shape == (4,):
        return _matrix_from_single_quat(*q.tolist())
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def pose_from_xyz_quat(xyz: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Pose from a position ``(..., 3)`` and a quaternion ``(..., 4)`` (x, y, z, w)."""
    return make_pose(matrix_from_quat(quat_xyzw), xyz)


def xyz_quat_from_pose(a_T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz, quat_xyzw)`` of a pose; the quaternion has ``w >= 0``."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    return a_T_b[..., :3, 3].copy(), quat_from_matrix(a_T_b[..., :3, :3])


def pose_to_dict(a_T_b: np.ndarray) -> dict:
    """Plain-data form ``{"position": [x, y, z], "orientation": [x, y, z, w]}`` (YAML/JSON)."""
    xyz, quat = xyz_quat_from_pose(a_T_b)
    return {"position": [float(v) for v in xyz], "orientation": [float(v) for v in quat]}


def pose_from_dict(data: dict) -> np.ndarray:
    """Inverse of :func:`pose_to_dict`; the quaternion must be unit (checked)."""
    try:
        xyz = np.asarray(data["position"], dtype=float).reshape(3)
        quat = np.asarray(data["orientation"], dtype=float).reshape(4)
    except (KeyError, TypeError, ValueError) as exc:
        raise PoseError(f"a pose needs 'position' [x, y, z] and 'orientation' [x, y, z, w]: {exc}") from exc
    if not np.all(np.isfinite(xyz)):
        raise PoseError(f"position is not finite: {xyz.tolist()}")
    validate_quaternion(quat)
    return pose_from_xyz_quat(xyz, quat)


def average_quaternions(quats_xyzw: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Markley's average of ``(..., n, 4)`` quaternions: the principal eigenvector of
    ``sum w_i q_i q_i^T``. Insensitive to the sign of each quaternion. Returns ``w >= 0``."""
    q = np.asarray(quats_xyzw, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w = np.ones(q.shape[:-1]) if weights is None else np.broadcast_to(np.asarray(weights, float), q.shape[:-1])
    scatter = np.einsum("...n,...ni,...nj->...ij", w, q, q)
    _, vecs = np.linalg.eigh(scatter)
    mean = vecs[..., :, -1]
    return np.where(mean[..., 3:4] < 0.0, -mean, mean)


def average_poses(poses: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Average of ``(..., n, 4, 4)`` poses: weighted mean translation, Markley rotation."""
    poses = np.asarray(poses, dtype=float)
    w = np.ones(poses.shape[:-2]) if weights is None else np.broadcast_to(np.asarray(weights, float), poses.shape[:-2])
    mean_t = np.einsum("...n,...ni->...i", w, poses[..., :3, 3]) / np.sum(w, axis=-1)[..., None]
    mean_q = average_quaternions(quat_from_matrix(poses[..., :3, :3]), w)
    return pose_from_xyz_quat(mean_t, mean_q)


# --------------------------------------------------------------------------- errors

def distance_mm_deg(a_T_b: np.ndarray, a_T_c: np.ndarray | None = None, *,
                    length_unit_m: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(translation_mm, angle_deg)`` of the pose ``a_T_b``, or with two poses of the motion
    between them, ``b_T_c = inv(a_T_b) @ a_T_c``; batched, symmetric in b and c.

    The translation is the norm of the translation (the paper's A^d) and the angle the
    axis-angle magnitude (its quaternion A^theta, see :func:`rotation_angle`). Poses are in
    metres unless ``length_unit_m=False`` says they carry millimetres.
    """
    a_T_b = np.asarray(a_T_b, dtype=float)
    if a_T_c is None:
        length, rot = np.linalg.norm(a_T_b[..., :3, 3], axis=-1), a_T_b[..., :3, :3]
    else:
        a_T_c = np.asarray(a_T_c, dtype=float)
        # |t(inv(B) C)| = |R_b^T (t_c - t_b)| = |t_c - t_b|: no need to form the product.
        length = np.linalg.norm(a_T_c[..., :3, 3] - a_T_b[..., :3, 3], axis=-1)
        rot = np.swapaxes(a_T_b[..., :3, :3], -1, -2) @ a_T_c[..., :3, :3]
    return length * (1e3 if length_unit_m else 1.0), rotation_angle_deg(rot)


# --------------------------------------------------------------------------- validation

def is_rigid(a_T_b: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Per pose: finite, orthonormal rotation with det +1, bottom row (0, 0, 0, 1)."""
    m = np.asarray(a_T_b, dtype=float)
    if m.shape[-2:] != (4, 4):
        return np.zeros(m.shape[:-2], dtype=bool)
    finite = np.all(np.isfinite(m), axis=(-1, -2))
    m = np.where(finite[..., None, None], m, np.eye(4))
    rot = m[..., :3, :3]
    ortho = np.max(np.abs(np.swapaxes(rot, -1, -2) @ rot - np.eye(3)), axis=(-1, -2)) <= atol
    det_ok = np.abs(np.linalg.det(rot) - 1.0) <= 3 * atol
    bottom = np.max(np.abs(m[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])), axis=-1) <= atol
    return finite & ortho & det_ok & bottom


def validate_pose(a_T_b: np.ndarray, name: str = "pose", atol: float = 1e-6) -> np.ndarray:
    """Return ``a_T_b`` as a float array, or raise :class:`PoseError` saying what is wrong."""
    m = np.asarray(a_T_b, dtype=float)
    if m.ndim < 2 or m.shape[-2:] != (4, 4):
        raise PoseError(f"{name}: expected shape (..., 4, 4), got {m.shape}")
    finite = np.all(np.isfinite(m), axis=(-1, -2))
    if not np.all(finite):
        bad = np.argwhere(~np.atleast_1d(finite)).ravel().tolist()
        raise PoseError(f"{name}: contains NaN or infinite values" + (f" (indices {bad[:10]})" if m.ndim > 2 else ""))
    ok = np.atleast_1d(is_rigid(m, atol))
    if not np.all(ok):
        bad = np.argwhere(~ok).ravel().tolist()
        raise PoseError(f"{name}: not a rigid transform (rotation not orthonormal with det +1, "
                        f"or bottom row not 0 0 0 1)" + (f" at indices {bad[:10]}" if m.ndim > 2 else ""))
    return m


def validate_quaternion(quat_xyzw: np.ndarray, tol: float = 1e-3, name: str = "quaternion") -> np.ndarray:
    """Raise :class:`PoseError` unless the quaternion is finite and of unit norm within ``tol``."""
    q = np.asarray(quat_xyzw, dtype=float)
    if q.shape[-1:] != (4,):
        raise PoseError(f"{name}: expected 4 components (x, y, z, w), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise PoseError(f"{name}: contains NaN or infinite values")
    norm = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(norm - 1.0) > tol):
        raise PoseError(f"{name}: not a unit quaternion (norm {np.atleast_1d(norm).tolist()[:5]}, "
                        f"tolerance {tol})")
    return q
