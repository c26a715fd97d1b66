"""The kinematic chain of any arm from its URDF, with Pinocchio: forward kinematics from
``base_link`` to ``tip_link``, damped-least-squares inverse kinematics and the reach test on
that nominal model (no ROS).

The arm is the serial chain of 1-DoF joints (revolute or prismatic, with limits) between the
two links; every other joint of the URDF (a gripper's, a second arm's) is held at zero. Poses
are 4x4 arrays ``base_T_tip`` in metres; joint vectors follow :attr:`ArmChain.joint_names`.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _dposv

__all__ = ["ChainError", "IkStatus", "IkResult", "Reach", "ArmChain"]

_EYE3 = np.eye(3)


class ChainError(ValueError):
    """A URDF, link or joint list that does not make an arm chain (one-line reason)."""


class IkStatus:
    """Outcome of :meth:`ArmChain.inverse` (strings, so they print well)."""

    REACHED = "reached"
    UNREACHABLE = "unreachable"        # no convergence from any start
    JOINT_LIMITS = "joint_limits"      # the best solve ended against joint limits
    INVALID = "invalid"                # the target is not a rigid transform


@dataclasses.dataclass(frozen=True)
class IkResult:
    """Inverse-kinematics result; ``q`` is the solution, or the best configuration reached."""

    success: bool
    q: np.ndarray
    translation_residual_mm: float
    rotation_residual_deg: float
    status: str
    reason: str


@dataclasses.dataclass(frozen=True)
class Reach:
    """Whether the tip can be put at one pose (:meth:`ArmChain.reach`)."""

    reachable: bool
    joint_margin_deg: float
    """Smallest distance of a joint of the solution from its limit [deg]; NaN if unreachable."""
    residual_mm: float
    """IK translation residual [mm]; NaN when the solver did not run."""
    message: str
    """Why not reachable; empty when reachable."""


def rigid_problem(a_T_b: np.ndarray) -> str:
    """What keeps ``a_T_b`` from being a rigid transform ('' if nothing)."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    if a_T_b.shape != (4, 4):
        return f"expected a 4x4 pose, got shape {a_T_b.shape}"
    if not np.isfinite(a_T_b).all():
        return "contains NaN or infinite values"
    rotation = a_T_b[:3, :3]
    if (np.abs(rotation.T @ rotation - _EYE3).max() > 1e-6 or np.linalg.det(rotation) < 0
            or np.abs(a_T_b[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9):
        return "not a rigid transform (rotation not orthonormal with det +1, or bottom row not 0 0 0 1)"
    return ""


def _link_frame(model: pin.Model, link: str, role: str) -> int:
    if not link or not model.existFrame(link, pin.BODY):
        raise ChainError(f"{role} {link!r} is not a link of the URDF")
    return model.getFrameId(link, pin.BODY)


def _ancestors(model: pin.Model, joint: int) -> list[int]:
    """Joint ids from the root (excluded) down to ``joint``."""
    chain = []
    while joint > 0:
        chain.append(joint)
        joint = model.parents[joint]
    return chain[::-1]


def _chain_joints(model: pin.Model, base: int, tip: int) -> list[int]:
    """The joints that move ``tip`` relative to ``base``: those above the tip but not above the base."""
    above_base = _ancestors(model, model.frames[base].parentJoint)
    above_tip = _ancestors(model, model.frames[tip].parentJoint)
    if above_tip[:len(above_base)] != above_base:
        raise ChainError(f"link {model.frames[base].name!r} is not on the path from the root to "
                         f"{model.frames[tip].name!r}: base_link must be an ancestor of tip_link")
    return above_tip[len(above_base):]


class ArmChain:
    """Forward and inverse kinematics of the chain ``base_link`` .. ``tip_link`` of a URDF.

    ``joint_names`` empty: the chain's joints in URDF order; otherwise exactly the chain's joints,
    in the order the controller uses. Thread-safe (one lock around the Pinocchio data).
    """

    def __init__(self, urdf_xml: str, base_link: str, tip_link: str, joint_names=()) -> None:
        try:
            full = pin.buildModelFromXML(urdf_xml)
        except (RuntimeError, ValueError) as exc:
            raise ChainError(f"the URDF does not parse: {str(exc).strip().splitlines()[0]}") from None
        base, tip = _link_frame(full, base_link, "base_link"), _link_frame(full, tip_link, "tip_link")
        chain = _chain_joints(full, base, tip)
        chain_names = [full.names[j] for j in chain]
        names = tuple(joint_names) or tuple(chain_names)
        if len(set(names)) != len(names):
            raise ChainError(f"joint_names {list(names)} name a joint twice")
        if sorted(names) != sorted(chain_names):
            raise ChainError(f"joint_names {list(names)} are not the joints between {base_link} and "
                             f"{tip_link}: {chain_names}")
        for j in chain:
            if full.joints[j].nq != 1 or full.joints[j].nv != 1:
                raise ChainError(f"joint {full.names[j]} has {full.joints[j].nq} position variables: only "
                                 "revolute and prismatic joints with limits make a chain")
        locked = [j for j in range(1, full.njoints) if j not in chain]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.joint_names = names
        self.base_link, self.tip_link = base_link, tip_link
        self._model, self._data = model, model.createData()
        self._base_id = model.getFrameId(base_link, pin.BODY)
        self._tip_id = model.getFrameId(tip_link, pin.BODY)
        # Pinocchio's q is in URDF order; _order maps it to joint_names (q_names = q_pin[_order]).
        pin_names = [model.names[j] for j in range(1, model.njoints)]
        self._order = np.array([pin_names.index(n) for n in names])
        self._inverse_order = np.argsort(self._order)
        self.lower = np.array(model.lowerPositionLimit, dtype=float)[self._order]
        self.upper = np.array(model.upperPositionLimit, dtype=float)[self._order]
        self.velocity_limits = np.array(model.velocityLimit, dtype=float)[self._order]
        for i, name in enumerate(names):
            if not (np.isfinite(self.lower[i]) and np.isfinite(self.upper[i]) and self.lower[i] < self.upper[i]):
                raise ChainError(f"joint {name} has no finite position limits in the URDF")
            if not (np.isfinite(self.velocity_limits[i]) and self.velocity_limits[i] > 0.0):
                raise ChainError(f"joint {name} has no velocity limit > 0 in the URDF")
        for arr in (self.lower, self.upper, self.velocity_limits):
            arr.setflags(write=False)
        self._lock = threading.Lock()
        with self._lock:
            pin.framesForwardKinematics(model, self._data, pin.neutral(model))
            self._root_M_base = self._data.oMf[self._base_id].copy()  # fixed: no chain joint moves it
            self._shoulder = self._data.oMi[1].translation.copy()  # the first joint's origin: fixed too
        # An upper bound of the tip's distance from the first joint: the lengths of the links
        # between the joint origins and to the tip, plus the prismatic joints' travel.
        lengths = [np.linalg.norm(model.jointPlacements[j].translation) for j in range(2, model.njoints)]
        travel = [max(abs(model.lowerPositionLimit[j - 1]), abs(model.upperPositionLimit[j - 1]))
                  for j in range(1, model.njoints) if model.joints[j].shortname().startswith("JointModelP")]
        self.reach_m = float(sum(lengths) + np.linalg.norm(model.frames[self._tip_id].placement.translation)
                             + sum(travel))
        """Largest distance of the tip from the first joint's origin [m] (an upper bound)."""

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def within_limits(self, q, margin: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def limit_margin(self, q) -> np.ndarray:
        """Per joint, the distance to the nearer limit [rad or m] (negative outside)."""
        q = np.asarray(q, dtype=float)
        return np.minimum(q - self.lower, self.upper - q)

    def _check_q(self, q, name: str = "q") -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.dof,) or not np.all(np.isfinite(q)):
            raise ChainError(f"{name} must be {self.dof} finite joint positions, got {q.tolist()}")
        return q

    def forward(self, q) -> np.ndarray:
        """``base_T_tip`` (4x4) of joints ``q``: ``root_T_base^-1 @ root_T_tip``."""
        q_pin = self._check_q(q)[self._inverse_order]
        with self._lock:
            pin.forwardKinematics(self._model, self._data, q_pin)
            root_M_tip = pin.updateFramePlacement(self._model, self._data, self._tip_id)
            return self._root_M_base.actInv(root_M_tip).homogeneous

    def inverse(self, base_T_tip_target, q_seed, *, tolerance_mm: float = 1e-4, tolerance_deg: float = 1e-5,
                max_iterations: int = 60, restarts: int = 8, limit_margin_deg: float = 0.0,
                posture_gain: float = 0.2) -> IkResult:
        """Joints that put the tip at ``base_T_tip_target``, warm-started at ``q_seed``.

        Damped least squares on the SE(3) log error ``e = log6(tip_M_target)``:
        ``dq = J^T (J J^T + lambda I)^-1 e + N z`` with ``lambda = 1e-3 |e|^2``, ``J`` the
        Jacobian of ``e``, a posture task ``z = k (q_seed - q)`` projected into the null space
        ``N = I - J^T (J J^T + lambda I)^-1 J`` (a redundant arm stays near its posture), and joints
        that would cross a limit removed from the step. Restarts from deterministic pseudo-random
        configurations when the warm start fails. ``limit_margin_deg`` keeps the solution that
        far inside the limits (a prismatic joint takes the same number in metres per radian).
        A target beyond :attr:`reach_m` of the first joint fails at once, without a solve.
        """
        q_seed = self._check_q(q_seed, "q_seed")
        target = np.asarray(base_T_tip_target, dtype=float)
        if problem := rigid_problem(target):
            return IkResult(False, q_seed.copy(), math.nan, math.nan, IkStatus.INVALID, f"target: {problem}")
        margin = math.radians(limit_margin_deg)
        lower, upper = self.lower + margin, self.upper - margin
        if np.any(lower >= upper):
            raise ChainError(f"limit_margin_deg {limit_margin_deg} leaves no joint range")
        rotation = target[:3, :3]
        if np.abs(rotation.T @ rotation - _EYE3).max() > 1e-12:
            u, _, vt = np.linalg.svd(rotation)
            rotation = u @ vt
        root_M_target = self._root_M_base * pin.SE3(rotation, target[:3, 3].copy())
        distance = float(np.linalg.norm(root_M_target.translation - self._shoulder))
        if distance > self.reach_m + 1e-3:
            return IkResult(False, q_seed.copy(), math.nan, math.nan, IkStatus.UNREACHABLE,
                            f"target out of reach: {distance * 1e3:.1f} mm from the first joint, the arm "
                            f"reaches at most {self.reach_m * 1e3:.1f} mm")
        lo_pin, hi_pin = lower[self._inverse_order], upper[self._inverse_order]
        seed_pin = q_seed[self._inverse_order]
        tol_m, tol_rad = tolerance_mm * 1e-3, math.radians(tolerance_deg)
        rng = np.random.default_rng(20140901)
        best = None
        with self._lock:
            for attempt in range(max(1, restarts)):
                start = np.clip(seed_pin, lo_pin, hi_pin) if attempt == 0 else rng.uniform(
                    lo_pin + 0.1 * (hi_pin - lo_pin), hi_pin - 0.1 * (hi_pin - lo_pin))
                q, err_t, err_r, at_limit = self._solve(root_M_target, start, seed_pin, lo_pin, hi_pin,
                                                        tol_m, tol_rad, max_iterations, posture_gain)
                if err_t <= tol_m and err_r <= tol_rad:
                    return IkResult(True, q[self._order], err_t * 1e3, math.degrees(err_r), IkStatus.REACHED,
                                    "reached" if attempt == 0 else f"reached (restart {attempt})")
                score = err_t + 0.1 * err_r
                if best is None or score < best[0]:
                    best = (score, q, err_t, err_r, at_limit)
        _, q, err_t, err_r, at_limit = best
        residual = f"best residual {err_t * 1e3:.3f} mm / {math.degrees(err_r):.3f} deg"
        names = [self._model.names[i + 1] for i in np.flatnonzero(at_limit)]
        if names:
            return IkResult(False, q[self._order], err_t * 1e3, math.degrees(err_r), IkStatus.JOINT_LIMITS,
                            f"no solution within the joint limits ({', '.join(names)} at its limit), {residual}")
        return IkResult(False, q[self._order], err_t * 1e3, math.degrees(err_r), IkStatus.UNREACHABLE,
                        f"no convergence from {max(1, restarts)} starts, {residual}")

    def reach(self, base_T_tip, q_seed, *, limit_margin_deg: float = 0.0) -> Reach:
        """Can the tip be put at ``base_T_tip``? The same solve a motion from ``q_seed`` does."""
        ik = self.inverse(base_T_tip, q_seed, limit_margin_deg=limit_margin_deg)
        if not ik.success:
            return Reach(False, math.nan, ik.translation_residual_mm, f"{ik.status}: {ik.reason}")
        return Reach(True, math.degrees(float(np.min(self.limit_margin(ik.q)))), ik.translation_residual_mm, "")

    def _solve(self, root_M_target, q0, q_rest, lower, upper, tol_m, tol_rad, max_iterations, posture_gain):
        """One damped-least-squares run in Pinocchio's joint order (lock held by the caller).
        Returns ``(q, translation error [m], rotation error [rad], joints at a limit)``."""
        model, data, fid = self._model, self._data, self._tip_id
        n = model.nq
        q = q0.copy()
        rest = np.clip(q_rest, lower, upper)
        rhs = np.empty((6, 2))
        zero = np.zeros(n)
        best_score, stall = math.inf, 0
        err_t = err_r = math.inf
        for iteration in range(max_iterations + 1):
            pin.forwardKinematics(model, data, q)
            tip_M_target = pin.updateFramePlacement(model, data, fid).actInv(root_M_target)
            err = pin.log6(tip_M_target).vector
            err_t, err_r = float(np.linalg.norm(tip_M_target.translation)), float(np.linalg.norm(err[3:]))
            if (err_t <= tol_m and err_r <= tol_rad) or iteration == max_iterations:
                break
            score = err_t + 0.1 * err_r
            if score < best_score * 0.999:
                best_score, stall = score, 0
            else:
                stall += 1
                if stall >= 8:
                    break
            jac = pin.Jlog6(tip_M_target.inverse()) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            normal = jac @ jac.T
            normal.flat[::7] += 1e-3 * float(err @ err) + 1e-10
            # The posture task would slow the last iterations to linear: off within 10 um / 1 mrad.
            z = posture_gain * (rest - q) if (err_t > 1e-5 or err_r > 1e-3) else zero
            rhs[:, 0], rhs[:, 1] = err, jac @ z
            _, y, info = _dposv(normal, rhs)
            dq = jac.T @ (y[:, 0] - y[:, 1]) + z
            step = float(np.abs(dq).max())
            if step > 0.5:
                dq *= 0.5 / step
            q_new = q + dq
            crossing = (q_new < lower) | (q_new > upper)
            if crossing.any() or info != 0:
                q_new = _clamped_step(jac, err, z, q, lower, upper, crossing)
            q = q_new
        return q, err_t, err_r, (q <= lower + 1e-9) | (q >= upper - 1e-9)


def _clamped_step(jac, err, z, q, lower, upper, crossing):
    """The step with joints that would cross a limit removed (repeated while new ones cross),
    then clipped to the limits."""
    free = ~crossing
    q_new = q
    for _ in range(q.size):
        jf = jac * free
        normal = jf @ jf.T + (1e-3 * float(err @ err) + 1e-8) * np.eye(6)
        zf = z * free
        y = np.linalg.solve(normal, np.stack([err, jf @ zf], axis=1))
        dq = (jf.T @ (y[:, 0] - y[:, 1]) + zf) * free
        step = float(np.abs(dq).max())
        if step > 0.5:
            dq *= 0.5 / step
        q_new = q + dq
        crossing = free & ((q_new < lower) | (q_new > upper))
        if not crossing.any():
            break
        free &= ~crossing
    return np.clip(q_new, lower, upper)
