"""The adaptive law: learn the hand-eye X from the goal's own moves while targeting (ROS-free).

Every corrective move is a calibration experiment. The robot reports the flange motion it
made, ``A = inv(base_T_tcp_i) @ base_T_tcp_j``; the tracker sees the tool motion that resulted,
``B = inv(loc_T_tool_i) @ loc_T_tool_j``; the two are related through the true X (the
effective one, the robot's flange error included) by ``A @ X = X @ B`` (AX = XB). The law
keeps an estimate X̂_j, started from the calibration in force, updates it from each new pair
and corrects with it: ``tcp_T_tcp_next = (X̂_j R_j X̂_j⁻¹)^k`` (:func:`targeting_core.law.correction`).
With the true X one correction lands on the target (docs/adaptive_law.md §2).

The estimator (:class:`HandEyeEstimator`, weighted least squares over every pair of the
goal, in closed form). Writing ``a, b`` for the rotation vectors of A and B and ``t_A, t_B``
for their translations, AX = XB splits into

* ``a = R_X b`` (rotation axes map through R_X; the angles agree),
* ``t_A + (R_A − I) t_X = R_X t_B`` (for a pure translation: the directions map through R_X),
* ``(R_A − I) t_X = R_X t_B − t_A`` (the translation of X, linear given R_X).

The rotation maximises ``tr(R_Xᵀ M)`` with ``M = Σ w a bᵀ + Σ w' (t_A + (R_A − I) t̂_X) t_Bᵀ +
λ R_prior``: an orthogonal Procrustes problem solved by one SVD, globally — no linearisation,
so a 150° error is corrected as readily as a 1° one. The translation then solves the normal
equations of the third line plus the prior; two rounds of this alternation are enough (the
coupling is the small lever ``(R_A − I)``). All sums are sufficient statistics (3x3 and 3x3x3
tensors), so a goal of any length costs O(1) per move, batched over cases for the sweep.

Weights are information: a pair's rotation vector enters with ``1/σ²`` of its noise, so a
small rotation (small ``a bᵀ``) says little about R_X, and one the noise swamps (``|b| < 3σ``)
is not used for the rotation at all. What the data do not observe stays at the prior: pure
translations say nothing about t_X, motions about one axis nothing about the rotation about it
(nor t_X along it) — with data consistent with the prior, the estimate stays the prior.

Gates. A pair whose screw invariants disagree — the rotation angles ``|a| ≠ |b|`` or the
pitches ``a·t_A ≠ b·t_B`` (both independent of X) beyond :data:`GATE` σ — is an outlier (the
robot did not move as reported, a tracker glitch) and is dropped. The prior is gated too: the
first pair that contradicts it beyond :data:`GATE` σ demotes it to :data:`DEMOTED_PRIOR_DEG`
(a calibration off by 90° is not a 0.1° calibration). Fallback (never worse than the paper's
law): once the estimate is informed (the data fix R_X to :data:`INFORMED_DEG`), an update
after which the next error grew surely is undone — the estimate and the statistics go back to
before it, and the correction uses the previous estimate.

A second design, :class:`EkfHandEye` (an extended Kalman filter on SO(3) x R³ fed the same
pairs), is kept for the comparison of ``bench/bench_adaptive.py`` and docs/adaptive_law.md §4.
Lengths are whatever unit the poses carry (metres in the loop, millimetres in the sweep);
every σ is given in that unit.
"""

from __future__ import annotations

import math

import numpy as np

from targeting_core import contract, law, se3


class AdaptiveError(ValueError):
    """Bad input to the estimator or the adaptive law (shapes, NaN, non-positive σ)."""


GATE = 4.0
"""Outlier gate in σ of a screw invariant or of the prior's residual (a Gaussian false
rejection rate of 6e-5 per invariant, 1e-3 for the prior's 3-D residual)."""
SWAMPED = 3.0
"""A rotation smaller than this many σ of its noise is not used for R_X."""
DEMOTED_PRIOR_DEG = 30.0
"""1-σ of the prior's rotation once a pair contradicted it (regularises what the data do not
see, no more)."""
DEMOTED_PRIOR_TRANSLATION = 50.0
"""The same for its translation, in units of the prior's own translation σ."""
INFORMED_DEG = 1.0
"""The estimate is informed once its data alone fix R_X to this 1-σ in every direction."""
DEFAULT_PRIOR_DEG = 1.0
"""1-σ of a calibration's rotation when it states none."""
DEFAULT_PRIOR_MM = 2.0
"""1-σ of a calibration's translation when it states none."""
ROBOT_MOTION_FRACTION = 0.02
"""Relative accuracy of a reported flange motion (the kinematic error of a calibrated arm
over a motion of a few degrees and centimetres)."""
ROBOT_ROTATION_SIGMA_DEG = 0.005
ROBOT_TRANSLATION_SIGMA_MM = 0.05
"""Floors of a reported motion's error (the arm's repeatability)."""
_TINY = 1e-12



def _pairs(n: int, tcp_motion, tool_motion, sigma_rot, sigma_t, use):
    """The estimators' common reading of a batch of motion pairs: the checked poses, the floored
    sigmas, ``use`` as a mask, which pairs pass the screw gates (and ``use``), the rotation vectors
    a, b and R_A - I."""
    a_pose, b_pose = _as_poses("tcp motion", tcp_motion, n), _as_poses("tool motion", tool_motion, n)
    sigma_rot = np.maximum(_as_sigma("pair rotation", sigma_rot, n), 1e-12)
    sigma_t = np.maximum(_as_sigma("pair translation", sigma_t, n), 1e-15)
    use = np.ones(n, bool) if use is None else np.asarray(use, bool)
    ok = use & screw_consistent(a_pose, b_pose, sigma_rot, sigma_t)
    a, b = se3.so3_log(a_pose[:, :3, :3]), se3.so3_log(b_pose[:, :3, :3])
    return a_pose, b_pose, sigma_rot, sigma_t, use, ok, a, b, a_pose[:, :3, :3] - np.eye(3)

def _as_poses(name: str, poses, n: int | None = None) -> np.ndarray:
    arr = np.asarray(poses, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4) or (n is not None and arr.shape[0] != n):
        raise AdaptiveError(f"{name}: expected ({n if n is not None else 'n'}, 4, 4), got {np.shape(poses)}")
    if not np.all(np.isfinite(arr)):
        raise AdaptiveError(f"{name}: NaN or infinite values")
    return arr


def _as_sigma(name: str, value, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise AdaptiveError(f"{name}: 1-sigma must be finite and >= 0, got {np.unique(arr)[:3].tolist()}")
    return arr


def kabsch(m: np.ndarray) -> np.ndarray:
    """The rotation R maximising ``tr(Rᵀ M)`` for ``M (..., 3, 3)`` (orthogonal Procrustes)."""
    u, _, vt = np.linalg.svd(m)
    d = np.where(np.linalg.det(u @ vt) < 0.0, -1.0, 1.0)
    return (u * np.stack([np.ones_like(d), np.ones_like(d), d], axis=-1)[..., None, :]) @ vt


def motion_pair(base_T_tcp_i, base_T_tcp_j, loc_T_tool_i, loc_T_tool_j) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)``: the flange motion ``tcp_i_T_tcp_j`` and the tool motion ``tool_i_T_tool_j``."""
    return se3.inverse(base_T_tcp_i) @ base_T_tcp_j, se3.inverse(loc_T_tool_i) @ loc_T_tool_j


def screw_consistent(tcp_motion: np.ndarray, tool_motion: np.ndarray, sigma_rot: np.ndarray,
                     sigma_t: np.ndarray, gate: float = GATE) -> np.ndarray:
    """Whether the pairs' rotation angles and pitches ``a·t`` agree within ``gate`` σ: both are
    invariant under conjugation by any X, so a pair that fails cannot satisfy AX = XB."""
    a = se3.so3_log(tcp_motion[..., :3, :3])
    b = se3.so3_log(tool_motion[..., :3, :3])
    angle_a, angle_b = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    t_a, t_b = tcp_motion[..., :3, 3], tool_motion[..., :3, 3]
    pitch_a, pitch_b = np.einsum("...i,...i->...", a, t_a), np.einsum("...i,...i->...", b, t_b)
    sigma_pitch = np.hypot(angle_b * sigma_t, np.linalg.norm(t_b, axis=-1) * sigma_rot) + _TINY
    return (np.abs(angle_a - angle_b) <= gate * (sigma_rot + _TINY)) & (np.abs(pitch_a - pitch_b) <= gate * sigma_pitch)


class HandEyeEstimator:
    """Weighted least squares of AX = XB over every pair so far, batched over ``n`` cases
    (module docstring). ``estimate`` is ``(n, 4, 4)``; ``prior_rotation_sigma_rad`` and
    ``prior_translation_sigma`` the 1-σ of the calibration it starts from."""

    name = "wls"

    def __init__(self, tcp_T_tool_hat, prior_rotation_sigma_rad, prior_translation_sigma) -> None:
        prior = _as_poses("tcp_T_tool_hat", tcp_T_tool_hat)
        n = prior.shape[0]
        self.n = n
        self.prior = prior.copy()
        self.prior_rot = np.maximum(_as_sigma("prior rotation", prior_rotation_sigma_rad, n), 1e-9)
        self.prior_t = np.maximum(_as_sigma("prior translation", prior_translation_sigma, n), 1e-12)
        self.demoted = np.zeros(n, bool)
        self.m_rot = np.zeros((n, 3, 3))           # Σ w a bᵀ
        self.m_dir = np.zeros((n, 3, 3))           # Σ w' t_A t_Bᵀ
        self.l_dir = np.zeros((n, 3, 3, 3))        # Σ w' (R_A − I)_kl t_B,m
        self.g = np.zeros((n, 3, 3))               # Σ w (R_A − I)ᵀ (R_A − I)
        self.k = np.zeros((n, 3, 3, 3))            # Σ w (R_A − I)_lk t_B,m
        self.c = np.zeros((n, 3))                  # Σ w (R_A − I)ᵀ t_A
        self.pairs = np.zeros(n, int)
        self.estimate = prior.copy()

    _STATE = ("demoted", "m_rot", "m_dir", "l_dir", "g", "k", "c", "pairs", "estimate")

    def snapshot(self) -> dict:
        return {name: getattr(self, name).copy() for name in self._STATE}

    def restore(self, snapshot: dict, which: np.ndarray) -> None:
        """Cases ``which`` go back to ``snapshot``."""
        for name in self._STATE:
            getattr(self, name)[which] = snapshot[name][which]

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        rot = np.where(self.demoted, math.radians(DEMOTED_PRIOR_DEG), self.prior_rot)
        trans = np.where(self.demoted, DEMOTED_PRIOR_TRANSLATION * self.prior_t, self.prior_t)
        return 1.0 / (2.0 * rot ** 2), 1.0 / trans ** 2

    def add(self, tcp_motion, tool_motion, sigma_rot, sigma_t, use=None) -> np.ndarray:
        """Take one pair per case (``use``: which cases have one); returns the pairs accepted
        by the gates, and updates ``estimate``. ``sigma_rot`` [rad] and ``sigma_t`` are the
        1-σ of the pair's rotation vector and translation (both motions' errors together)."""
        n = self.n
        a_pose, b_pose, sigma_rot, sigma_t, use, ok, a, b, ra_i = _pairs(n, tcp_motion, tool_motion, sigma_rot,
                                                                          sigma_t, use)
        t_a, t_b = a_pose[:, :3, 3], b_pose[:, :3, 3]
        angle = np.linalg.norm(a, axis=-1)
        # The prior's gate: does this pair contradict the calibration in force?
        r_p, t_p = self.prior[:, :3, :3], self.prior[:, :3, 3]
        rot_res = a - np.einsum("nij,nj->ni", r_p, b)
        rot_var = sigma_rot ** 2 + np.sum(b * b, -1) * self.prior_rot ** 2
        dir_res = t_a + np.einsum("nij,nj->ni", ra_i, t_p) - np.einsum("nij,nj->ni", r_p, t_b)
        dir_var = sigma_t ** 2 + (angle * self.prior_t) ** 2 + np.sum(t_b * t_b, -1) * self.prior_rot ** 2
        contradicts = ((np.sum(rot_res ** 2, -1) > GATE ** 2 * rot_var)
                       | (np.sum(dir_res ** 2, -1) > GATE ** 2 * dir_var))
        self.demoted |= ok & contradicts

        w_rot = np.where(ok & (np.linalg.norm(b, axis=-1) >= SWAMPED * sigma_rot), 1.0 / sigma_rot ** 2, 0.0)
        self.m_rot += w_rot[:, None, None] * a[:, :, None] * b[:, None, :]
        # The direction equation's noise: the pair's, and the lever (R_A − I) on t_X's error.
        w_dir = np.where(ok, 1.0 / (sigma_t ** 2 + (angle * self.prior_t) ** 2), 0.0)
        self.m_dir += w_dir[:, None, None] * t_a[:, :, None] * t_b[:, None, :]
        self.l_dir += w_dir[:, None, None, None] * ra_i[:, :, :, None] * t_b[:, None, None, :]
        w_t = np.where(ok, 1.0 / sigma_t ** 2, 0.0)
        self.g += w_t[:, None, None] * np.einsum("nlk,nlm->nkm", ra_i, ra_i)
        self.k += w_t[:, None, None, None] * ra_i.transpose(0, 2, 1)[:, :, :, None] * t_b[:, None, None, :]
        self.c += w_t[:, None] * np.einsum("nlk,nl->nk", ra_i, t_a)
        self.pairs += ok
        self.estimate = np.where(use[:, None, None], self.solve(), self.estimate)
        return ok

    def solve(self, rounds: int = 2) -> np.ndarray:
        """The estimate from the statistics (and the prior)."""
        lam, mu = self._weights()
        r_p, t_p = self.prior[:, :3, :3], self.prior[:, :3, 3]
        t = self.estimate[:, :3, 3].copy()
        for _ in range(rounds):
            m = self.m_rot + self.m_dir + np.einsum("nklm,nl->nkm", self.l_dir, t) + lam[:, None, None] * r_p
            rot = kabsch(m)
            h = np.einsum("nklm,nlm->nk", self.k, rot) - self.c + mu[:, None] * t_p
            t = np.linalg.solve(self.g + mu[:, None, None] * np.eye(3), h[..., None])[..., 0]
        return se3.make_pose(rot, t)

    def informed(self) -> np.ndarray:
        """Whether the data alone fix R_X to :data:`INFORMED_DEG` in every direction: the two
        largest singular values of the data's ``M`` are both that informative (the third
        direction follows from the other two)."""
        s = np.linalg.svd(self.m_rot + self.m_dir, compute_uv=False)
        return s[:, 1] >= 1.0 / (2.0 * math.radians(INFORMED_DEG) ** 2)


class EkfHandEye:
    """The compared design: an extended Kalman filter on SO(3) x R³ (left perturbation
    ``R = exp(δθ) R̂``) fed the same pairs and gated the same way (docs/adaptive_law.md §4).
    Its measurement ``z = (a − R̂ b, R̂ t_B − t_A − (R_A − I) t̂)`` is linearised at the current
    estimate, which a gross prior error makes a poor approximation."""

    name = "ekf"

    def __init__(self, tcp_T_tool_hat, prior_rotation_sigma_rad, prior_translation_sigma) -> None:
        prior = _as_poses("tcp_T_tool_hat", tcp_T_tool_hat)
        n = prior.shape[0]
        self.n = n
        rot = np.maximum(_as_sigma("prior rotation", prior_rotation_sigma_rad, n), 1e-9)
        trans = np.maximum(_as_sigma("prior translation", prior_translation_sigma, n), 1e-12)
        self.p = np.zeros((n, 6, 6))
        self.p[:, :3, :3] = (rot ** 2)[:, None, None] * np.eye(3)
        self.p[:, 3:, 3:] = (trans ** 2)[:, None, None] * np.eye(3)
        self.info = np.zeros((n, 3, 3))
        self.estimate = prior.copy()

    _STATE = ("p", "info", "estimate")

    def snapshot(self) -> dict:
        return {name: getattr(self, name).copy() for name in self._STATE}

    def restore(self, snapshot: dict, which: np.ndarray) -> None:
        for name in self._STATE:
            getattr(self, name)[which] = snapshot[name][which]

    def add(self, tcp_motion, tool_motion, sigma_rot, sigma_t, use=None) -> np.ndarray:
        n = self.n
        a_pose, b_pose, sigma_rot, sigma_t, use, ok, a, b, ra_i = _pairs(n, tcp_motion, tool_motion, sigma_rot,
                                                                          sigma_t, use)
        r_hat, t_hat = self.estimate[:, :3, :3], self.estimate[:, :3, 3]
        rb = np.einsum("nij,nj->ni", r_hat, b)
        rtb = np.einsum("nij,nj->ni", r_hat, b_pose[:, :3, 3])
        z = np.concatenate([a - rb, rtb - a_pose[:, :3, 3] - np.einsum("nij,nj->ni", ra_i, t_hat)], -1)
        h = np.zeros((n, 6, 6))
        h[:, :3, :3] = -se3.skew(rb)
        h[:, 3:, :3] = se3.skew(rtb)
        h[:, 3:, 3:] = ra_i
        noise = np.zeros((n, 6, 6))
        noise[:, :3, :3] = (sigma_rot ** 2)[:, None, None] * np.eye(3)
        noise[:, 3:, 3:] = (sigma_t ** 2)[:, None, None] * np.eye(3)
        s = h @ self.p @ h.transpose(0, 2, 1) + noise
        gain = np.linalg.solve(s, h @ self.p).transpose(0, 2, 1)
        delta = np.einsum("nij,nj->ni", gain, z)
        delta = np.where(ok[:, None], delta, 0.0)
        p_new = (np.eye(6) - gain @ h) @ self.p
        self.p = np.where(ok[:, None, None], 0.5 * (p_new + p_new.transpose(0, 2, 1)), self.p)
        rot = se3.so3_exp(delta[:, :3]) @ r_hat
        self.estimate = np.where(ok[:, None, None], se3.make_pose(rot, t_hat + delta[:, 3:]), self.estimate)
        w = np.where(ok, 1.0 / sigma_rot ** 2, 0.0)
        self.info += w[:, None, None] * a[:, :, None] * b[:, None, :]
        return ok

    def informed(self) -> np.ndarray:
        return np.sqrt(np.linalg.eigvalsh(self.p[:, :3, :3])[:, -1]) <= math.radians(INFORMED_DEG)


ESTIMATORS = {HandEyeEstimator.name: HandEyeEstimator, EkfHandEye.name: EkfHandEye}
"""The designs by name; ``wls`` is the adaptive law's (docs/adaptive_law.md §4 says why)."""


class AdaptiveCorrection:
    """The adaptive law's state for ``n`` goals at once: the estimate, the last measurement of
    each, and the fallback (module docstring). The loop uses it through :class:`AdaptiveLaw`
    (n = 1), the batch simulator directly."""

    def __init__(self, tcp_T_tool_hat, prior_rotation_sigma_rad, prior_translation_sigma,
                 estimator: str = HandEyeEstimator.name, robot_fraction: float = ROBOT_MOTION_FRACTION,
                 robot_rotation_sigma_rad: float = math.radians(ROBOT_ROTATION_SIGMA_DEG),
                 robot_translation_sigma: float = ROBOT_TRANSLATION_SIGMA_MM * 1e-3) -> None:
        if estimator not in ESTIMATORS:
            raise AdaptiveError(f"estimator must be one of {sorted(ESTIMATORS)}, got {estimator!r}")
        for label, value in (("robot_fraction", robot_fraction), ("robot rotation", robot_rotation_sigma_rad),
                             ("robot translation", robot_translation_sigma)):
            if not (math.isfinite(value) and value >= 0.0):
                raise AdaptiveError(f"{label} must be finite and >= 0, got {value}")
        self.estimator = ESTIMATORS[estimator](tcp_T_tool_hat, prior_rotation_sigma_rad, prior_translation_sigma)
        self.n = self.estimator.n
        self.initial = self.estimator.estimate.copy()
        self.robot = (robot_fraction, robot_rotation_sigma_rad, robot_translation_sigma)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._seen = np.zeros(self.n, bool)
        self._before: dict | None = None          # the statistics before the last update
        self._updated = np.zeros(self.n, bool)     # the last correction used an updated, informed estimate
        self.fallbacks = np.zeros(self.n, int)
        self.rejected = np.zeros(self.n, int)
        self.accepted = np.zeros(self.n, int)

    @property
    def estimate(self) -> np.ndarray:
        return self.estimator.estimate

    def _pair_sigmas(self, tcp_motion, tool_motion, sigma_rot_i, sigma_t_i, sigma_rot_j, sigma_t_j):
        fraction, floor_rot, floor_t = self.robot
        angle = se3.rotation_angle(tcp_motion)
        length = np.linalg.norm(tcp_motion[:, :3, 3], axis=-1)
        lever = np.linalg.norm(tool_motion[:, :3, 3], axis=-1)
        sigma_rot = np.sqrt(sigma_rot_i ** 2 + sigma_rot_j ** 2 + (fraction * angle) ** 2 + floor_rot ** 2)
        sigma_t = np.sqrt(sigma_t_i ** 2 + sigma_t_j ** 2 + (lever * sigma_rot_i) ** 2 + (fraction * length) ** 2
                          + floor_t ** 2)
        return sigma_rot, sigma_t

    def observe(self, loc_T_tool, base_T_tcp, sigma_rot, sigma_t, grew=None, active=None) -> None:
        """Measurement j of each active case: the tool pose, the reported flange pose and the
        1-σ of the measurement's rotation [rad] and translation; ``grew``: the error surely
        grew since measurement j − 1."""
        n = self.n
        loc_T_tool = _as_poses("loc_T_tool", loc_T_tool, n)
        base_T_tcp = _as_poses("base_T_tcp", base_T_tcp, n)
        sigma_rot, sigma_t = _as_sigma("rotation", sigma_rot, n), _as_sigma("translation", sigma_t, n)
        active = np.ones(n, bool) if active is None else np.asarray(active, bool)
        grew = np.zeros(n, bool) if grew is None else np.asarray(grew, bool)
        fall_back = active & self._updated & grew
        if np.any(fall_back) and self._before is not None:
            self.estimator.restore(self._before, fall_back)
            self.fallbacks += fall_back
        pairing = active & self._seen & ~fall_back
        if np.any(pairing):
            last_tool, last_tcp, last_rot, last_t = self._last
            tcp_motion, tool_motion = motion_pair(last_tcp, base_T_tcp, last_tool, loc_T_tool)
            pair_rot, pair_t = self._pair_sigmas(tcp_motion, tool_motion, last_rot, last_t, sigma_rot, sigma_t)
            informed_before = self.estimator.informed()
            before = self.estimator.snapshot()
            ok = self.estimator.add(tcp_motion, tool_motion, pair_rot, pair_t, pairing)
            self.rejected += pairing & ~ok
            self.accepted += pairing & ok
            keep = self._before if self._before is not None else before
            for name in before:
                keep[name][pairing] = before[name][pairing]
            self._before = keep
            self._updated = np.where(pairing, ok & informed_before, self._updated & ~active)
        else:
            self._updated &= ~active
        if self._last is None:
            self._last = (loc_T_tool.copy(), base_T_tcp.copy(), sigma_rot.copy(), sigma_t.copy())
        else:
            for store, value in zip(self._last, (loc_T_tool, base_T_tcp, sigma_rot, sigma_t), strict=True):
                store[active] = value[active]
        self._seen |= active

    def correction(self, tool_T_target, gain=1.0) -> np.ndarray:
        """``(X̂_j R_j X̂_j⁻¹)^k`` with the current estimate."""
        return law.correction(self.estimate, tool_T_target, gain)

    def correction_deg(self) -> np.ndarray:
        """Rotation between the estimate the goals started with and the current one [deg]."""
        return se3.rotation_angle_deg(se3.inverse(self.initial) @ self.estimate)


class AdaptiveLaw:
    """The adaptive law of one goal, as :func:`targeting_core.loop.run_targeting` uses a law:
    ``observe`` each measurement, ``correction`` from it, ``tcp_T_tool_hat`` the X̂ in use.
    Metres; the measurement's covariance (6x6, (v, ω), tool frame) gives its σ.

    ``probe_mm`` / ``probe_deg`` (None: no limit) bound every correction made before a motion
    pair was learnt from (the first, normally): its screw is scaled so the residual it acts on
    is at most that long and that large. Whatever the calibration error, such a move takes the
    tool at most that far from where it was (N rotates the move, it does not lengthen it), so a caller with a safety
    envelope of that size around the path keeps the tool inside it while X̂ is learnt."""

    law = contract.Law.ADAPTIVE

    def __init__(self, tcp_T_tool_hat: np.ndarray, prior_rotation_deg: float = DEFAULT_PRIOR_DEG,
                 prior_translation_mm: float = DEFAULT_PRIOR_MM, estimator: str = HandEyeEstimator.name,
                 probe_mm: float | None = None, probe_deg: float | None = None) -> None:
        for label, value in (("prior rotation", prior_rotation_deg), ("prior translation", prior_translation_mm),
                             ("probe_mm", 1.0 if probe_mm is None else probe_mm),
                             ("probe_deg", 1.0 if probe_deg is None else probe_deg)):
            if not (math.isfinite(value) and value > 0.0):
                raise AdaptiveError(f"{label} must be > 0, got {value}")
        self._probe = (math.inf if probe_mm is None else probe_mm * 1e-3,
                       math.inf if probe_deg is None else math.radians(probe_deg))
        se3.validate_pose(tcp_T_tool_hat, "calibration tcp_T_tool")
        self._state = AdaptiveCorrection(np.asarray(tcp_T_tool_hat, dtype=float)[None],
                                         math.radians(prior_rotation_deg), prior_translation_mm * 1e-3, estimator)

    @property
    def tcp_T_tool_hat(self) -> np.ndarray:
        return self._state.estimate[0].copy()

    @property
    def calibration_correction_deg(self) -> float:
        return float(self._state.correction_deg()[0])

    @property
    def fallbacks(self) -> int:
        return int(self._state.fallbacks[0])

    def observe(self, loc_T_tool: np.ndarray, base_T_tcp: np.ndarray, covariance: np.ndarray, grew: bool) -> None:
        cov = np.asarray(covariance, dtype=float)
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            raise AdaptiveError(f"measurement covariance must be a finite 6x6 matrix, got shape {cov.shape}")
        sigma_t = math.sqrt(max(float(np.linalg.eigvalsh(cov[:3, :3])[-1]), 0.0))
        sigma_rot = math.sqrt(max(float(np.linalg.eigvalsh(cov[3:, 3:])[-1]), 0.0))
        self._state.observe(loc_T_tool, base_T_tcp, sigma_rot, sigma_t, np.array([grew]))

    @property
    def informed(self) -> bool:
        return bool(self._state.estimator.informed()[0])

    def correction(self, tool_T_target: np.ndarray, gain: float) -> np.ndarray:
        if self._state.accepted[0] == 0:
            length = float(np.linalg.norm(tool_T_target[:3, 3]))
            angle = float(se3.rotation_angle(tool_T_target))
            gain = gain * min(1.0, self._probe[0] / max(length, 1e-300), self._probe[1] / max(angle, 1e-300))
        return self._state.correction(tool_T_target[None], gain)[0]


__all__ = ["AdaptiveCorrection", "AdaptiveError", "AdaptiveLaw", "ESTIMATORS", "EkfHandEye", "HandEyeEstimator",
           "kabsch", "motion_pair", "screw_consistent"]
