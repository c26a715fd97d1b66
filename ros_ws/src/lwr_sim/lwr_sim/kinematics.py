"""KUKA LWR 4+ kinematics with Pinocchio: forward kinematics, damped-least-squares inverse
kinematics, and a "true" robot whose kinematics differ from the nominal model (no ROS).

The robot controller believes the nominal model built from the URDF. The real arm follows a
slightly different one: joint zero offsets, link placement (length/twist) errors and a flange
mounting error, drawn from a seed and scaled so that over the SEEG-like workspace the true
flange pose differs from the nominal one by a configured median position and orientation
error (default: the paper's 1.18 mm / 0.95 deg "technical accuracy" of its LWR 4+).

The errors themselves and their sizing are :mod:`lwr_sim.kinematic_errors`' (re-exported here).

Frames: ``lwr_base`` (mounting flange on the table, z up, x forward) and ``lwr_tcp`` (the tool
flange). Poses are 4x4 arrays ``base_T_tcp`` in metres; joint vectors are radians, ordered
``lwr_joint_1..7``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
import threading

import numpy as np
import pinocchio as pin
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from scipy.linalg.lapack import dposv as _dposv

from lwr_sim.kinematic_errors import KinematicErrors, check_magnitudes, pose_difference, scaled_errors
from targeting_core import se3
from targeting_core.contract import LWR_TCP

__all__ = [
    "JOINT_NAMES", "READY_DEG", "READY", "READY_BASE_T_TCP",
    "IkStatus", "IkResult", "Reach", "KinematicErrors", "LwrKinematics", "default_urdf_path",
    "sample_workspace_poses", "sample_kinematic_errors", "pose_difference",
]

JOINT_NAMES = tuple(f"lwr_joint_{i}" for i in range(1, 8))

READY_DEG = (0.0, -27.5, 0.0, 83.0, 0.0, -69.5, 0.0)
"""The "ready" configuration [deg]: elbow up, flange about (0.550, 0.000, 0.451) m in
``lwr_base`` with the flange z-axis pointing straight down (flange x-axis along -x of the
base), at least 37 deg from every joint limit."""
READY = np.radians(READY_DEG)
READY.setflags(write=False)

READY_BASE_T_TCP = np.array([
    [-1.0, 0.0, 0.0, 0.5500016],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, -1.0, 0.4507235],
    [0.0, 0.0, 0.0, 1.0],
])
"""Nominal forward kinematics of :data:`READY` (rounded to 0.1 um; the unit tests check it)."""
READY_BASE_T_TCP.setflags(write=False)

URDF_NAME = "lwr4plus.urdf"

_EYE3 = np.eye(3)
_EYE6 = np.eye(6)
_ZERO7 = np.zeros(7)

# Workspace of the SEEG-like targets (scene geometry shared with tracker_sim and calibration).
WORKSPACE_X = (0.45, 0.65)
WORKSPACE_Y = (-0.15, 0.15)
WORKSPACE_Z = (0.35, 0.50)
WORKSPACE_TILT_DEG = 20.0
WORKSPACE_SPIN_DEG = 30.0


def default_urdf_path() -> pathlib.Path:
    """The installed URDF (``share/lwr_sim/urdf/lwr4plus.urdf``), or the source tree's copy
    when the package is used without being installed."""
    try:
        path = pathlib.Path(get_package_share_directory("lwr_sim")) / "urdf" / URDF_NAME
        if path.is_file():
            return path
    except PackageNotFoundError:
        pass
    path = pathlib.Path(__file__).resolve().parents[1] / "urdf" / URDF_NAME
    if not path.is_file():
        raise FileNotFoundError(f"LWR 4+ URDF not found (looked for share/lwr_sim/urdf/{URDF_NAME} "
                                f"and {path}); run 'make setup'")
    return path


# --------------------------------------------------------------------------- results

class IkStatus:
    """Outcome of :meth:`LwrKinematics.inverse` (strings, so they print well)."""

    REACHED = "reached"
    UNREACHABLE = "unreachable"        # outside the workspace or no convergence
    JOINT_LIMITS = "joint_limits"      # the solver ended against joint limits
    INVALID = "invalid"                # the target is not a rigid transform


@dataclasses.dataclass(frozen=True)
class IkResult:
    """Inverse-kinematics result. ``q`` is the solution, or the best configuration reached."""

    success: bool
    q: np.ndarray
    translation_residual_mm: float
    rotation_residual_deg: float
    iterations: int
    status: str
    reason: str


@dataclasses.dataclass(frozen=True)
class Reach:
    """Whether the arm can reach one flange pose (:meth:`LwrKinematics.reach`)."""

    reachable: bool
    joint_margin_deg: float
    """Smallest distance of a joint of the solution from its limit [deg]; NaN if unreachable."""
    residual_mm: float
    """IK translation residual on this model [mm]; NaN when the solver did not run."""
    message: str
    """Why not reachable; empty when reachable."""


def _target_problem(base_T_tcp: np.ndarray) -> str:
    """What is wrong with a target pose ('' if it is a rigid transform). Cheaper than
    ``se3.validate_pose`` (this runs on every IK call)."""
    if base_T_tcp.shape != (4, 4):
        return f"expected a 4x4 pose, got shape {base_T_tcp.shape}"
    if not np.isfinite(base_T_tcp).all():
        return "contains NaN or infinite values"
    rotation = base_T_tcp[:3, :3]
    if (np.abs(rotation.T @ rotation - _EYE3).max() > 1e-6 or np.linalg.det(rotation) < 0
            or np.abs(base_T_tcp[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9):
        return "not a rigid transform (rotation not orthonormal with det +1, or bottom row not 0 0 0 1)"
    return ""


def _starts(q_seed: np.ndarray, lower: np.ndarray, upper: np.ndarray, restarts: int):
    """Start configurations: the seed, then READY, then deterministic pseudo-random ones."""
    first = np.clip(q_seed, lower, upper)
    yield first
    if restarts <= 0:
        return
    ready = np.clip(READY, lower, upper)
    if np.max(np.abs(ready - first)) > 1e-6:
        yield ready
    rng = np.random.default_rng(20140901)
    mid, half = (lower + upper) / 2, (upper - lower) / 2
    for _ in range(restarts - 1):
        yield mid + half * rng.uniform(-0.8, 0.8, 7)


# --------------------------------------------------------------------------- the model

class LwrKinematics:
    """Forward and inverse kinematics of one LWR 4+ (nominal, or with kinematic errors).

    Thread-safe: every call that touches the Pinocchio data holds an internal lock.
    """

    def __init__(self, urdf_path: str | pathlib.Path | None = None,
                 errors: KinematicErrors | None = None) -> None:
        self.urdf_path = pathlib.Path(urdf_path) if urdf_path else default_urdf_path()
        model = pin.buildModelFromUrdf(str(self.urdf_path))
        names = tuple(model.names[1:])
        if names != JOINT_NAMES:
            raise ValueError(f"{self.urdf_path}: expected joints {JOINT_NAMES}, got {names}")
        if not model.existFrame(LWR_TCP):
            raise ValueError(f"{self.urdf_path}: no frame '{LWR_TCP}'")
        self.errors = errors if errors is not None else KinematicErrors.zero()
        self._tcp_id = model.getFrameId(LWR_TCP)
        for i in range(7):
            model.jointPlacements[i + 1] = model.jointPlacements[i + 1] * pin.exp6(
                np.asarray(self.errors.joint_placement_twists[i], dtype=float))
        frame = model.frames[self._tcp_id]
        frame.placement = frame.placement * pin.exp6(np.asarray(self.errors.tcp_placement_twist, dtype=float))
        model.frames[self._tcp_id] = frame
        self._model = model
        self._data = model.createData()
        self._offsets = np.asarray(self.errors.joint_offsets, dtype=float).copy()
        self._lock = threading.Lock()
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(model.velocityLimit, dtype=float)
        for arr in (self.lower, self.upper, self.velocity_limits):
            arr.setflags(write=False)
        # Geometry for the fast reachability test: shoulder centre, arm lengths, flange length.
        self._shoulder = np.array(self._placement_at_zero(2)[:3, 3])
        elbow, wrist = self._placement_at_zero(4)[:3, 3], self._placement_at_zero(6)[:3, 3]
        self._upper_arm = float(np.linalg.norm(elbow - self._shoulder))
        self._forearm = float(np.linalg.norm(wrist - elbow))
        self._flange = float(np.linalg.norm(self.forward(np.zeros(7))[:3, 3] - wrist))
        elbow_max = min(abs(self.lower[3]), abs(self.upper[3]))
        self._reach_max = self._upper_arm + self._forearm
        self._reach_min = math.sqrt(self._upper_arm ** 2 + self._forearm ** 2
                                    + 2 * self._upper_arm * self._forearm * math.cos(elbow_max))

    # ------------------------------------------------------------------ constructors

    @classmethod
    def nominal(cls, urdf_path: str | pathlib.Path | None = None) -> LwrKinematics:
        """The model the robot controller believes (the URDF as published)."""
        return cls(urdf_path)

    @classmethod
    def with_errors(cls, seed: int = 7, position_mm: float = 1.18, orientation_deg: float = 0.95,
                    urdf_path: str | pathlib.Path | None = None) -> LwrKinematics:
        """A true robot: the nominal model with seeded kinematic errors whose median effect
        over the workspace is ``position_mm`` / ``orientation_deg`` (0 / 0 = a perfect arm)."""
        return cls(urdf_path, sample_kinematic_errors(seed, position_mm, orientation_deg, urdf_path))

    # ------------------------------------------------------------------ properties

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES

    @property
    def is_nominal(self) -> bool:
        return self.errors.is_zero

    @property
    def reach_m(self) -> tuple[float, float]:
        """Smallest and largest shoulder-to-wrist distance the arm can realise [m]."""
        return self._reach_min, self._reach_max

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def limit_margin(self, q: np.ndarray) -> np.ndarray:
        """Per joint, the distance to the nearer joint limit [rad] (negative outside)."""
        q = np.asarray(q, dtype=float)
        return np.minimum(q - self.lower, self.upper - q)

    # ------------------------------------------------------------------ forward kinematics

    def _placement_at_zero(self, joint: int) -> np.ndarray:
        with self._lock:
            pin.forwardKinematics(self._model, self._data, self._offsets * 0.0)
            return self._data.oMi[joint].homogeneous.copy()

    def forward(self, q: np.ndarray) -> np.ndarray:
        """``base_T_tcp`` (4x4) of joints ``q`` (7,), or (n, 4, 4) for ``q`` of shape (n, 7)."""
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (7,):
            raise ValueError(f"expected 7 joint positions, got shape {q.shape}")
        if q.ndim == 1:
            with self._lock:
                return self._fk(q).homogeneous
        out = np.empty(q.shape[:-1] + (4, 4))
        flat_q, flat_out = q.reshape(-1, 7), out.reshape(-1, 4, 4)
        with self._lock:
            for i, qi in enumerate(flat_q):
                flat_out[i] = self._fk(qi).homogeneous
        return out

    def _fk(self, q: np.ndarray) -> pin.SE3:
        """Flange placement (lock held by the caller)."""
        pin.forwardKinematics(self._model, self._data, q + self._offsets)
        return pin.updateFramePlacement(self._model, self._data, self._tcp_id)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6, 7) of the flange: rows (v, omega) in ``lwr_base`` axes,
        linear velocity of the flange origin."""
        q = np.asarray(q, dtype=float)
        with self._lock:
            return pin.computeFrameJacobian(self._model, self._data, q + self._offsets,
                                            self._tcp_id, pin.LOCAL_WORLD_ALIGNED).copy()

    # ------------------------------------------------------------------ inverse kinematics

    def inverse(self, base_T_tcp_target: np.ndarray, q_seed: np.ndarray | None = None, *,
                tolerance_mm: float = 1e-4, tolerance_deg: float = 1e-5,
                max_iterations: int = 60, restarts: int = 8, limit_margin_deg: float = 0.0,
                posture_gain: float = 0.2) -> IkResult:
        """Joints that put the flange at ``base_T_tcp_target`` (6-DoF), warm-started at
        ``q_seed`` (default: READY).

        Damped least squares (Levenberg-Marquardt damping) on the SE(3) log error, with
        joints that would cross a limit clamped and removed from the step, and a null-space
        task that pulls the redundant elbow motion towards ``q_seed`` (stay near the current
        posture). If the warm start does not converge, the solver restarts from READY and
        from deterministic pseudo-random configurations (``restarts`` in all).
        ``limit_margin_deg`` keeps the solution that far inside the joint limits.
        """
        q_seed = READY if q_seed is None else np.asarray(q_seed, dtype=float)
        if q_seed.shape != (7,) or not np.all(np.isfinite(q_seed)):
            raise ValueError(f"q_seed must be 7 finite joint positions, got {q_seed!r}")
        target_m = np.asarray(base_T_tcp_target, dtype=float)
        problem = _target_problem(target_m)
        if problem:
            return IkResult(False, q_seed.copy(), math.nan, math.nan, 0, IkStatus.INVALID,
                            f"base_T_tcp_target: {problem}")
        rotation = target_m[:3, :3]
        if np.abs(rotation.T @ rotation - _EYE3).max() > 1e-12:
            rotation = se3.orthonormalize(rotation)
        target = pin.SE3(rotation, target_m[:3, 3].copy())

        margin = math.radians(limit_margin_deg)
        lower, upper = self.lower + margin, self.upper - margin
        if np.any(lower >= upper):
            raise ValueError(f"limit_margin_deg={limit_margin_deg} leaves no joint range")

        out_of_reach = self._out_of_reach(target, q_seed)
        if out_of_reach is not None:
            return out_of_reach

        tol_m, tol_rad = tolerance_mm * 1e-3, math.radians(tolerance_deg)
        best = None
        total_iterations = 0
        with self._lock:
            for attempt, start in enumerate(_starts(q_seed, lower, upper, restarts)):
                q, err_t, err_r, iters, hit_limits = self._solve(
                    target, start, q_seed, lower, upper, tol_m, tol_rad, max_iterations, posture_gain)
                total_iterations += iters
                if err_t <= tol_m and err_r <= tol_rad:
                    return IkResult(True, q, err_t * 1e3, math.degrees(err_r), total_iterations,
                                    IkStatus.REACHED,
                                    "reached" if attempt == 0 else f"reached (restart {attempt})")
                score = err_t + 0.1 * err_r
                if best is None or score < best[0]:
                    best = (score, q, err_t, err_r, hit_limits, attempt + 1)
        _, q, err_t, err_r, hit_limits, starts = best
        residual = f"best residual {err_t * 1e3:.3f} mm / {math.degrees(err_r):.3f} deg"
        if hit_limits.any():
            names = ", ".join(JOINT_NAMES[i] for i in np.flatnonzero(hit_limits))
            return IkResult(False, q, err_t * 1e3, math.degrees(err_r), total_iterations,
                            IkStatus.JOINT_LIMITS,
                            f"no solution within the joint limits ({names} at its limit), {residual}")
        return IkResult(False, q, err_t * 1e3, math.degrees(err_r), total_iterations,
                        IkStatus.UNREACHABLE, f"no convergence from {starts} starts, {residual}")

    def _out_of_reach(self, target: pin.SE3, q_seed: np.ndarray) -> IkResult | None:
        """The failure of a target the arm cannot reach whatever its joints, judged by the
        shoulder-wrist distance alone (with 5 mm slack: the true model's lengths differ a
        little, and the solver decides close to the boundary); None if it may be reachable."""
        wrist = target.translation - self._flange * target.rotation[:, 2]
        reach = float(np.linalg.norm(wrist - self._shoulder))
        if reach > self._reach_max + 5e-3:
            return IkResult(False, q_seed.copy(), math.nan, math.nan, 0, IkStatus.UNREACHABLE,
                            f"target out of reach: wrist centre {reach * 1e3:.1f} mm from the shoulder, "
                            f"the arm reaches {self._reach_max * 1e3:.1f} mm")
        if reach < self._reach_min - 5e-3:
            return IkResult(False, q_seed.copy(), math.nan, math.nan, 0, IkStatus.JOINT_LIMITS,
                            f"target too close to the shoulder: wrist centre {reach * 1e3:.1f} mm away, "
                            f"the elbow limit allows no less than {self._reach_min * 1e3:.1f} mm")
        return None

    def reach(self, base_T_tcp: np.ndarray, q_seed: np.ndarray | None = None, *,
              limit_margin_deg: float = 0.0) -> Reach:
        """Can the flange be put at ``base_T_tcp`` (IK from ``q_seed``, no motion)? The same
        solve a motion from ``q_seed`` would do, so ``reachable`` predicts its outcome."""
        ik = self.inverse(base_T_tcp, q_seed, limit_margin_deg=limit_margin_deg)
        if not ik.success:
            return Reach(False, math.nan, ik.translation_residual_mm, f"{ik.status}: {ik.reason}")
        margin = math.degrees(float(np.min(self.limit_margin(ik.q))))
        return Reach(True, margin, ik.translation_residual_mm, "")

    def _solve(self, target: pin.SE3, q0: np.ndarray, q_rest: np.ndarray, lower: np.ndarray,
               upper: np.ndarray, tol_m: float, tol_rad: float, max_iterations: int,
               posture_gain: float):
        """One damped-least-squares run from ``q0`` (lock held by the caller). Returns
        ``(q, translation error [m], rotation error [rad], iterations, joints at a limit)``.

        Written for speed (about 20 small numpy/Pinocchio calls per iteration): the damped
        normal equations are solved with LAPACK's Cholesky ``dposv``; the posture task
        ``z = k (q_rest - q)`` is projected into the null space as ``z - J^T A^-1 J z``.
        """
        model, data, fid, offsets = self._model, self._data, self._tcp_id, self._offsets
        q = q0.copy()
        rest = np.clip(q_rest, lower, upper)
        rhs = np.empty((6, 2))
        best_score, stall = math.inf, 0
        err_t = err_r = math.inf
        iteration = 0
        for iteration in range(max_iterations + 1):
            q_eff = q + offsets
            pin.forwardKinematics(model, data, q_eff)
            tcp_M_target = pin.updateFramePlacement(model, data, fid).actInv(target)
            err = pin.log6(tcp_M_target).vector
            p = tcp_M_target.translation
            w = err[3:]
            err_t, err_r = math.sqrt(p @ p), math.sqrt(w @ w)
            if (err_t <= tol_m and err_r <= tol_rad) or iteration == max_iterations:
                break
            score = err_t + 0.1 * err_r
            if score < best_score * 0.999:
                best_score, stall = score, 0
            else:
                stall += 1
                if stall >= 8:
                    break
            # Jacobian of log6(tcp_M_target) (Pinocchio's IK recipe, sign folded into the step).
            jac = pin.Jlog6(tcp_M_target.inverse()) @ pin.computeFrameJacobian(
                model, data, q_eff, fid, pin.LOCAL)
            normal = jac @ jac.T
            normal.flat[::7] += 1e-3 * float(err @ err) + 1e-10
            # The posture task's second-order effect on the flange would slow the final
            # convergence to linear: switch it off once the flange is within 10 um / 1 mrad.
            z = posture_gain * (rest - q) if (err_t > 1e-5 or err_r > 1e-3) else _ZERO7
            rhs[:, 0] = err
            rhs[:, 1] = jac @ z
            _, y, info = _dposv(normal, rhs)
            dq = jac.T @ (y[:, 0] - y[:, 1]) + z
            step = max(dq.max(), -dq.min())
            if step > 0.5:
                dq *= 0.5 / step
            q_new = q + dq
            crossing = (q_new < lower) | (q_new > upper)
            if crossing.any() or info != 0:
                q_new = self._clamped_step(jac, err, z, q, lower, upper, crossing)
            q = q_new
        at_limit = (q <= lower + 1e-9) | (q >= upper - 1e-9)
        return q, err_t, err_r, iteration, at_limit

    @staticmethod
    def _clamped_step(jac, err, z, q, lower, upper, crossing):
        """The step with joints that would cross a limit removed (repeated while new
        joints cross), then clipped to the limits."""
        free = ~crossing
        for _ in range(7):
            jf = jac * free
            normal = jf @ jf.T + (1e-3 * float(err @ err) + 1e-8) * _EYE6
            zf = z * free
            y = np.linalg.solve(normal, np.stack([err, jf @ zf], axis=1))
            dq = (jf.T @ (y[:, 0] - y[:, 1]) + zf) * free
            step = np.abs(dq).max()
            if step > 0.5:
                dq *= 0.5 / step
            q_new = q + dq
            crossing = free & ((q_new < lower) | (q_new > upper))
            if not crossing.any():
                break
            free &= ~crossing
        return np.clip(q_new, lower, upper)

    # ------------------------------------------------------------------ repeatability

    def repeatability_offset(self, q: np.ndarray, repeatability_mm: float,
                             rng: np.random.Generator) -> np.ndarray:
        """A random joint perturbation [rad] that moves the flange by a small random
        displacement: per axis N(0, (repeatability_mm / 3)^2) (ISO 9283 repeatability is about
        3 sigma) and a rotation of N(0, sigma / 0.3 m) per axis."""
        if repeatability_mm <= 0:
            return np.zeros(7)
        sigma_m = repeatability_mm * 1e-3 / 3.0
        twist = np.concatenate([rng.normal(0.0, sigma_m, 3), rng.normal(0.0, sigma_m / 0.3, 3)])
        return np.linalg.pinv(self.jacobian(q), rcond=1e-6) @ twist


# --------------------------------------------------------------------------- workspace + errors

def sample_workspace_poses(n: int, seed: int = 0) -> np.ndarray:
    """``n`` flange poses (n, 4, 4) in the SEEG-like workspace: positions uniform in the box
    x 0.45..0.65, y -0.15..0.15, z 0.35..0.50 m, the flange z-axis tilted up to 20 deg from
    straight down, and spun up to +-30 deg about it relative to the ready orientation."""
    rng = np.random.default_rng(seed)
    lo = np.array([WORKSPACE_X[0], WORKSPACE_Y[0], WORKSPACE_Z[0]])
    hi = np.array([WORKSPACE_X[1], WORKSPACE_Y[1], WORKSPACE_Z[1]])
    position = rng.uniform(lo, hi, (n, 3))
    azimuth = rng.uniform(0.0, 2 * math.pi, n)
    # Uniform over the spherical cap: cos(tilt) uniform in [cos(20 deg), 1].
    tilt = np.arccos(rng.uniform(math.cos(math.radians(WORKSPACE_TILT_DEG)), 1.0, n))
    spin = np.radians(rng.uniform(-WORKSPACE_SPIN_DEG, WORKSPACE_SPIN_DEG, n))
    axis = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(n)], axis=-1)
    tilt_rotation = se3.so3_exp(axis * tilt[:, None])
    spin_rotation = se3.so3_exp(np.array([0.0, 0.0, 1.0]) * spin[:, None])
    rotation = tilt_rotation @ READY_BASE_T_TCP[:3, :3] @ spin_rotation
    return se3.make_pose(rotation, position)


@functools.lru_cache(maxsize=4)
def _workspace_joints(urdf_path: str, n: int = 200) -> np.ndarray:
    """Nominal IK solutions of ``n`` fixed workspace poses (the error-sizing sample)."""
    nominal = LwrKinematics(urdf_path)
    joints = []
    for base_T_tcp in sample_workspace_poses(n, seed=4242):
        result = nominal.inverse(base_T_tcp, READY)
        if result.success:
            joints.append(result.q)
    return np.array(joints)


def sample_kinematic_errors(seed: int = 7, position_mm: float = 1.18, orientation_deg: float = 0.95,
                            urdf_path: str | pathlib.Path | None = None) -> KinematicErrors:
    """Seeded kinematic errors whose median effect over the workspace (200 fixed poses of
    :func:`sample_workspace_poses`) is ``position_mm`` and ``orientation_deg``
    (:func:`lwr_sim.kinematic_errors.scaled_errors` on this model)."""
    check_magnitudes(position_mm, orientation_deg)
    if position_mm == 0 and orientation_deg == 0:
        return dataclasses.replace(KinematicErrors.zero(), seed=seed)
    path = str(urdf_path) if urdf_path else str(default_urdf_path())
    joints = _workspace_joints(path)
    nominal_poses = LwrKinematics(path).forward(joints)

    def median_errors(errors: KinematicErrors) -> tuple[float, float]:
        position_mm, angle_deg = pose_difference(nominal_poses, LwrKinematics(path, errors).forward(joints))
        return float(np.median(position_mm)), float(np.median(angle_deg))

    return scaled_errors(seed, position_mm, orientation_deg, median_errors)
