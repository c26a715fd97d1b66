"""Batch simulator of the iterative targeting law: the engine of the robustness study.

:func:`simulate` is the paper's numerical experiment (Comparetti et al. 2014, §3, eq. 8),
vectorised over any number of cases. Each case is a start flange pose B_0, a target T and a
calibration error N; the law moves ``B_{j+1} = B_j @ (X̂ R_j X̂⁻¹)^k`` with ``X̂ = X @ N``
until the residual ``R_j = inv(B_j @ X) @ T`` is within tolerance.

How it is computed (and why that is exact). Substituting the law into the residual gives
``R_{j+1} = X⁻¹ Ĉ_j⁻¹ X R_j = (N R_j N⁻¹)^{-k} R_j``: the true calibration X drops out and
only R_0 and N matter. The engine therefore iterates the residual itself, stored as a unit
quaternion and a translation per case in structure-of-arrays form (seven float64 arrays),
which is both the cheapest exact representation (a 4x4 product chain costs 64 multiplies,
a quaternion product 16) and trivially re-orthonormalised: the quaternion is renormalised
at every step, so hundreds of moves do not drift off SO(3) and iteration counts near the
tolerance boundary do not depend on accumulated rounding. Cases are processed in chunks
(bounded memory for any sweep size), converged cases are dropped from the working arrays,
and chunks run on a small thread pool (numpy releases the GIL inside its loops).

Optional tracker noise: each measurement of the tool pose is ``loc_T_tool @ E`` with E a
small random pose (Gaussian rotation vector and translation, per axis, in the tool frame),
so the measured residual is ``E⁻¹ R_j``; the stop test and the correction use the measured
residual, the robot moves the true one. Seeded: the same seed, chunk size and inputs give
the same result.

``law="adaptive"`` runs the adaptive law (:mod:`targeting_core.adaptive`) in the same model:
X̂ is learnt from each move's flange motion and the tool motion the tracker saw. The residual
recursion no longer closes (X̂ changes), so this engine (:func:`_run_adaptive_chunk`) iterates
the flange pose B_j itself as batched 4x4 poses, the tool seen through the true X; the stop
test, the noise model and the chunking are the same.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import os
from collections.abc import Callable

import numpy as np

from targeting_core import adaptive, contract, se3

__all__ = ["simulate", "SimulationResult", "DEFAULT_CHUNK_SIZE", "LAWS"]

LAWS = contract.LAW_LABELS
"""The correction laws :func:`simulate` runs, by their contract labels ("paper", "adaptive")."""
NOISE_FREE_SIGMA_MM = 1e-4
NOISE_FREE_SIGMA_DEG = 1e-4
"""The 1-σ the adaptive law's estimator is told for a noise-free measurement (its weights
stay finite; far below any tolerance)."""
GROWTH_SIGMAS = 3.0
"""With noise, the adaptive law's fallback counts an error as grown when it rose by more than
this many σ of the normalised error's noise."""

#: Cases per chunk: the working set (~20 arrays of this length) stays in the CPU cache.
DEFAULT_CHUNK_SIZE = 8192


@dataclasses.dataclass
class SimulationResult:
    """Per-case outcome of :func:`simulate` with ``return_details=True``.

    ``iterations`` as :func:`simulate` returns it; ``translation_error_mm`` and
    ``rotation_error_deg`` are the *true* residual when the loop stopped (at convergence, or
    after ``max_iter`` moves); with noise they differ from what the tracker reported.
    """

    iterations: np.ndarray
    translation_error_mm: np.ndarray
    rotation_error_deg: np.ndarray


# --------------------------------------------------------------------------- quaternion SoA

def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _qconj(q):
    return (-q[0], -q[1], -q[2], q[3])


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _qrot(q, v):
    """Rotate vector v by unit quaternion q: v + w c + u x c with c = 2 u x v."""
    u = q[:3]
    c = _cross(u, v)
    c = (2.0 * c[0], 2.0 * c[1], 2.0 * c[2])
    d = _cross(u, c)
    w = q[3]
    return (v[0] + w * c[0] + d[0], v[1] + w * c[1] + d[1], v[2] + w * c[2] + d[2])


def _power(sq, st, gain):
    """S^k: the screw motion of S scaled by k (same as se3.power, closed form).

    Rotation: angle φ → kφ about the same axis a. Translation: the part along a scales by k
    (the pitch); the part perpendicular to a is ``(1 − e^{ikφ}) c`` for the screw axis point
    c, i.e. the original one times ``sin(kφ/2)/sin(φ/2)`` rotated by ``(k − 1)φ/2`` about a.
    """
    sign = np.where(sq[3] < 0.0, -1.0, 1.0)  # w >= 0: the short way, φ in [0, π]
    ux, uy, uz, w = sq[0] * sign, sq[1] * sign, sq[2] * sign, sq[3] * sign
    s = np.sqrt(ux * ux + uy * uy + uz * uz)
    half = np.arctan2(s, w)
    tiny = s < 1e-12
    inv_s = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, s))
    ax, ay, az = ux * inv_s, uy * inv_s, uz * inv_s
    half_k = gain * half
    sin_half_k = np.sin(half_k)
    out_q = (ax * sin_half_k, ay * sin_half_k, az * sin_half_k, np.cos(half_k))
    tx, ty, tz = st
    along = ax * tx + ay * ty + az * tz
    px, py, pz = tx - along * ax, ty - along * ay, tz - along * az
    sin_half = np.sin(half)
    ratio = np.where(tiny | (sin_half < 1e-12), gain, sin_half_k / np.where(sin_half < 1e-12, 1.0, sin_half))
    alpha = half_k - half  # (k - 1) φ / 2
    ca, sa = np.cos(alpha), np.sin(alpha)
    cx, cy, cz = _cross((ax, ay, az), (px, py, pz))
    out_t = (gain * along * ax + ratio * (ca * px + sa * cx),
             gain * along * ay + ratio * (ca * py + sa * cy),
             gain * along * az + ratio * (ca * pz + sa * cz))
    return out_q, out_t


def _quat_from_rotvec(rx, ry, rz):
    angle = np.sqrt(rx * rx + ry * ry + rz * rz)
    small = angle < 1e-6
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(0.5 * angle) / np.where(small, 1.0, angle))
    return (rx * scale, ry * scale, rz * scale, np.cos(0.5 * angle))


# --------------------------------------------------------------------------- one chunk

def _soa_from_poses(poses: np.ndarray):
    quat = se3.quat_from_matrix(poses[:, :3, :3])
    return tuple(quat.T.copy()), tuple(poses[:, :3, 3].T.copy())


def _matvec(m, v):
    return (m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
            m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
            m[6] * v[0] + m[7] * v[1] + m[8] * v[2])


class _Slots:
    """The working set of one chunk: the case of every slot still iterating, its residual R
    (unit quaternion ``rq`` and translation ``rt``, structure of arrays), and N and the gain
    where they vary per case. Finished slots are dropped lazily (:meth:`drop`)."""

    def __init__(self, tool_T_target0: np.ndarray, n_pose: np.ndarray, gain: np.ndarray) -> None:
        self.index = np.arange(tool_T_target0.shape[0])
        self.alive = np.ones(self.index.shape[0], bool)
        self.rq, self.rt = _soa_from_poses(tool_T_target0)
        # N as its rotation matrix (a 3x3 product is the cheapest way to apply it) and translation.
        self.per_case_n = n_pose.shape[0] > 1
        self.nm = tuple(n_pose[:, i, j].copy() for i in range(3) for j in range(3))
        self.nt = None if not np.any(n_pose[:, :3, 3]) else tuple(n_pose[:, :3, 3].T.copy())
        if not self.per_case_n:
            self.nm = tuple(float(c[0]) for c in self.nm)
            self.nt = None if self.nt is None else tuple(float(c[0]) for c in self.nt)
        self.gain = gain
        self.per_case_gain = gain.shape[0] > 1
        self.unit_gain = bool(np.all(gain == 1.0))

    def renormalise(self):
        """Renormalise the quaternion (keeps the chain on SO(3)); returns |v|² and w² from before."""
        rq = self.rq
        v2 = rq[0] * rq[0] + rq[1] * rq[1] + rq[2] * rq[2]
        w2 = rq[3] * rq[3]
        inv_norm = 1.0 / np.sqrt(v2 + w2)
        self.rq = (rq[0] * inv_norm, rq[1] * inv_norm, rq[2] * inv_norm, rq[3] * inv_norm)
        return v2, w2

    def drop(self, keep: np.ndarray, mq, mt):
        """Keep only the slots ``keep``; returns the measured residual ``(mq, mt)`` kept alike
        (R itself when the measurement is noise-free)."""
        noise_free = mq is self.rq
        self.index = self.index[keep]
        self.rq = _kept(self.rq, keep)
        self.rt = _kept(self.rt, keep)
        if self.per_case_n:
            self.nm = _kept(self.nm, keep)
            self.nt = _kept(self.nt, keep)
        if self.per_case_gain:
            self.gain = self.gain[keep]
        self.alive = np.ones(self.index.shape[0], bool)
        return (self.rq, self.rt) if noise_free else (_kept(mq, keep), _kept(mt, keep))

    def correct(self, mq, mt) -> None:
        """One corrective move: R <- (N R_meas N⁻¹)^{-k} R. S = N R_meas N⁻¹ has the
        quaternion (M_N v, w) and the translation M_N t (+ t_N − rot(S) t_N)."""
        nt = self.nt
        sv = _matvec(self.nm, mq[:3])
        sq = (sv[0], sv[1], sv[2], mq[3])
        st = _matvec(self.nm, mt)
        if nt is not None:
            back = _qrot(sq, nt)
            st = (st[0] + nt[0] - back[0], st[1] + nt[1] - back[1], st[2] + nt[2] - back[2])
        if not self.unit_gain:
            sq, st = _power(sq, st, self.gain)
        sq_inv = _qconj(sq)
        rt = self.rt
        self.rt = _qrot(sq_inv, (rt[0] - st[0], rt[1] - st[1], rt[2] - st[2]))
        self.rq = _qmul(sq_inv, self.rq)


def _kept(arrays, keep: np.ndarray):
    """The per-slot ``arrays`` (a tuple, or None) restricted to the slots ``keep``."""
    return None if arrays is None else tuple(c[keep] for c in arrays)


class _Outcome:
    """Per case of a chunk: the iterations and, with ``details``, the true final errors."""

    def __init__(self, n: int, details: bool) -> None:
        self.iterations = np.full(n, -1, dtype=np.int64)
        self.details = details
        self.final_mm = np.full(n, np.nan) if details else None
        self.final_deg = np.full(n, np.nan) if details else None

    def record(self, slots: _Slots, sel: np.ndarray, j: int) -> None:
        """The slots ``sel`` stopped after ``j`` moves (−1: not converged)."""
        idx = slots.index[sel]
        self.iterations[idx] = j
        if self.details:
            rq, rt = slots.rq, slots.rt
            self.final_mm[idx] = np.sqrt(rt[0][sel] ** 2 + rt[1][sel] ** 2 + rt[2][sel] ** 2)
            vn = np.sqrt(rq[0][sel] ** 2 + rq[1][sel] ** 2 + rq[2][sel] ** 2)
            self.final_deg[idx] = np.degrees(2.0 * np.arctan2(vn, np.abs(rq[3][sel])))

    def finish(self, slots: _Slots, done: np.ndarray, j: int) -> None:
        """The last allowed measurement: ``done`` converged, every other live slot did not."""
        self.record(slots, done, j)
        still = slots.alive & ~done
        if self.details and np.any(still):
            self.record(slots, still, -1)


def _measured(rq, rt, rng: np.random.Generator, sigma_rad: float, noise_mm: float, m: int):
    """The measured residual E⁻¹ R with E = (exp(δω), δt), both Gaussian per axis, and its
    quaternion's |v|² and w²."""
    eq_inv = _qconj(_quat_from_rotvec(*(rng.standard_normal((3, m)) * sigma_rad)))
    et = rng.standard_normal((3, m)) * noise_mm
    mq = _qmul(eq_inv, rq)
    mt = _qrot(eq_inv, (rt[0] - et[0], rt[1] - et[1], rt[2] - et[2]))
    return mq, mt, mq[0] * mq[0] + mq[1] * mq[1] + mq[2] * mq[2], mq[3] * mq[3]


def _run_chunk(tool_T_target0: np.ndarray, n_pose: np.ndarray, gain: np.ndarray, tol_mm: float,
               tol_deg: float, max_iter: int, noise_mm: float, noise_deg: float,
               rng: np.random.Generator | None, details: bool):
    """Iterate one chunk; returns iterations (and the true final errors if ``details``)."""
    slots = _Slots(tool_T_target0, n_pose, gain)
    outcome = _Outcome(tool_T_target0.shape[0], details)
    tol2 = tol_mm * tol_mm
    tan2 = math.tan(0.5 * math.radians(tol_deg)) ** 2
    noisy = noise_mm > 0.0 or noise_deg > 0.0
    sigma_rad = math.radians(noise_deg)
    for j in range(max_iter + 1):
        v2, w2 = slots.renormalise()
        if noisy:
            mq, mt, mv2, mw2 = _measured(slots.rq, slots.rt, rng, sigma_rad, noise_mm, slots.index.shape[0])
        else:
            mq, mt, mv2, mw2 = slots.rq, slots.rt, v2, w2  # the |v|^2 < c w^2 test is scale-free
        # Stop test: |t| < tol_mm and 2 atan2(|v|, |w|) < tol_deg  <=>  |v|^2 < tan^2(tol/2) w^2.
        done = ((mt[0] * mt[0] + mt[1] * mt[1] + mt[2] * mt[2]) < tol2) & (mv2 < tan2 * mw2)
        done &= slots.alive
        if j == max_iter:
            outcome.finish(slots, done, j)
            break
        if np.any(done):
            outcome.record(slots, done, j)
            slots.alive &= ~done
            n_alive = int(np.count_nonzero(slots.alive))
            if n_alive == 0:
                break
            if n_alive < 0.85 * slots.alive.size:  # drop finished slots once they are worth copying
                mq, mt = slots.drop(slots.alive, mq, mt)
        slots.correct(mq, mt)
    return outcome.iterations, outcome.final_mm, outcome.final_deg


def _run_adaptive_chunk(base_T_tcp0: np.ndarray, loc_T_target: np.ndarray, tcp_T_tool: np.ndarray,
                        n_pose: np.ndarray, gain: np.ndarray, tol_mm: float, tol_deg: float, max_iter: int,
                        noise_mm: float, noise_deg: float, rng: np.random.Generator | None, details: bool,
                        estimator: str):
    """The adaptive law on one chunk (module docstring); same returns as :func:`_run_chunk`."""
    n = base_T_tcp0.shape[0]
    x_hat = tcp_T_tool @ n_pose
    sigma_t = max(noise_mm, NOISE_FREE_SIGMA_MM)
    sigma_r = math.radians(max(noise_deg, NOISE_FREE_SIGMA_DEG))
    state = adaptive.AdaptiveCorrection(x_hat, math.radians(adaptive.DEFAULT_PRIOR_DEG), adaptive.DEFAULT_PRIOR_MM,
                                        estimator, robot_fraction=0.0, robot_rotation_sigma_rad=0.0,
                                        robot_translation_sigma=0.0)
    noisy = noise_mm > 0.0 or noise_deg > 0.0
    margin = GROWTH_SIGMAS * math.sqrt(3.0) * max(noise_mm / tol_mm, noise_deg / tol_deg) if noisy else 0.0
    base = base_T_tcp0.copy()
    iterations = np.full(n, -1, dtype=np.int64)
    alive = np.ones(n, bool)
    previous = np.full(n, np.inf)
    for j in range(max_iter + 1):
        tool = base @ tcp_T_tool
        if noisy:
            twist = np.concatenate([rng.standard_normal((n, 3)) * noise_mm,
                                    rng.standard_normal((n, 3)) * math.radians(noise_deg)], axis=-1)
            tool = tool @ se3.se3_exp(twist)
        residual = se3.inverse(tool) @ loc_T_target
        error_mm, error_deg = se3.distance_mm_deg(residual, length_unit_m=False)
        done = alive & (error_mm < tol_mm) & (error_deg < tol_deg)
        iterations[done] = j
        alive &= ~done
        if j == max_iter or not np.any(alive):
            break
        normalised = np.maximum(error_mm / tol_mm, error_deg / tol_deg)
        state.observe(tool, base, sigma_r, sigma_t, grew=normalised > previous + margin, active=alive)
        previous = normalised
        step = se3.normalize_pose(base @ state.correction(residual, gain))
        base = np.where(alive[:, None, None], step, base)
    if not details:
        return iterations, None, None
    final_mm, final_deg = se3.distance_mm_deg(se3.inverse(base @ tcp_T_tool) @ loc_T_target, length_unit_m=False)
    return iterations, final_mm, final_deg


# --------------------------------------------------------------------------- public API

def _as_batch(name: str, poses) -> np.ndarray:
    arr = np.asarray(poses, dtype=float)
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise se3.PoseError(f"{name}: expected shape (4, 4) or (..., 4, 4), got {arr.shape}")
    return arr


def _take(arr: np.ndarray, flat: np.ndarray, batch: tuple[int, ...], trailing: int = 2) -> np.ndarray:
    """Rows ``flat`` (indices into the broadcast batch) of ``arr``, whose last ``trailing``
    axes are per-case data, without materialising the broadcast array."""
    lead = arr.shape[:arr.ndim - trailing]
    tail = arr.shape[arr.ndim - trailing:]
    if int(np.prod(lead, dtype=np.int64)) == 1:
        return arr.reshape((1,) + tail)
    if lead == batch:
        return arr.reshape((-1,) + tail)[flat]
    full = (1,) * (len(batch) - len(lead)) + lead
    multi = np.unravel_index(flat, batch)
    idx = tuple(m if size != 1 else np.zeros_like(m) for m, size in zip(multi, full, strict=True))
    return arr.reshape(full + tail)[idx]


def _checked_law(law: str, estimator: str) -> contract.Law:
    """The law ``law`` names (one of :data:`LAWS`); ValueError for an unknown law or estimator."""
    chosen = contract.Law.from_label(law, allow_default=False)
    if estimator not in adaptive.ESTIMATORS:
        raise ValueError(f"estimator must be one of {sorted(adaptive.ESTIMATORS)}, got {estimator!r}")
    return chosen


def _check_settings(gain: np.ndarray, tol_mm: float, tol_deg: float, max_iter: int, noise_mm: float,
                    noise_deg: float, chunk_size: int) -> None:
    """ValueError naming the first of :func:`simulate`'s numeric settings out of its range."""
    if not np.all(np.isfinite(gain)) or np.any(gain <= 0.0) or np.any(gain > 1.0):
        raise ValueError(f"gain must be in (0, 1], got {np.unique(gain)[:5].tolist()}")
    for label, value in (("tol_mm", tol_mm), ("tol_deg", tol_deg)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{label} must be a positive number, got {value}")
    if not 0.0 < tol_deg < 180.0:
        raise ValueError(f"tol_deg must be below 180, got {tol_deg}")
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter must be a non-negative integer, got {max_iter}")
    for label, value in (("noise_mm", noise_mm), ("noise_deg", noise_deg)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{label} must be >= 0, got {value}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")


@dataclasses.dataclass(frozen=True)
class _Settings:
    """What every chunk of one :func:`simulate` call shares besides its cases."""

    law: contract.Law
    tol_mm: float
    tol_deg: float
    max_iter: int
    noise_mm: float
    noise_deg: float
    details: bool
    estimator: str

    @property
    def noisy(self) -> bool:
        return self.noise_mm > 0.0 or self.noise_deg > 0.0


def _run_cases(settings: _Settings, size: int, b0, tg, xx, nn, gg, rng: np.random.Generator | None):
    """One chunk's ``size`` cases (start flange poses, targets, hand-eye X, N, gains; each one per case
    or one for all) under ``settings.law``."""
    s = settings
    if s.law == contract.Law.ADAPTIVE:
        def full(pose):
            return np.broadcast_to(pose, (size, 4, 4)).copy()
        return _run_adaptive_chunk(full(b0), full(tg), full(xx), full(nn), gg, s.tol_mm, s.tol_deg, s.max_iter,
                                   s.noise_mm, s.noise_deg, rng, s.details, s.estimator)
    tool_T_target0 = np.broadcast_to(se3.inverse(b0 @ xx) @ tg, (size, 4, 4))
    return _run_chunk(tool_T_target0, nn, gg, s.tol_mm, s.tol_deg, s.max_iter, s.noise_mm, s.noise_deg, rng,
                      s.details)


class _Results:
    """The outputs of every chunk, gathered by flat case index as the chunks finish."""

    def __init__(self, total: int, details: bool, progress: Callable[[int], None] | None) -> None:
        self.iterations = np.empty(total, dtype=np.int64)
        self.final_mm = np.empty(total) if details else None
        self.final_deg = np.empty(total) if details else None
        self.progress = progress

    def store(self, flat: np.ndarray, out) -> None:
        self.iterations[flat] = out[0]
        if self.final_mm is not None:
            self.final_mm[flat] = out[1]
            self.final_deg[flat] = out[2]
        if self.progress is not None:
            self.progress(flat.size)

    def shaped(self, batch: tuple[int, ...]):
        """The iterations in the batch's shape, or a :class:`SimulationResult` with details."""
        iterations = self.iterations.reshape(batch)
        if self.final_mm is None:
            return iterations
        return SimulationResult(iterations, self.final_mm.reshape(batch), self.final_deg.reshape(batch))


def _map_chunks(run: Callable[[int], tuple], n_chunks: int, workers: int | None, store) -> None:
    """``store(*run(i))`` for every chunk, on a thread pool of ``workers`` (default: one per core)."""
    n_workers = workers if workers is not None else min(n_chunks, os.cpu_count() or 1)
    if n_workers <= 1 or n_chunks <= 1:
        for chunk_no in range(n_chunks):
            store(*run(chunk_no))
        return
    with concurrent.futures.ThreadPoolExecutor(max_workers=n_workers) as pool:
        for flat, out in pool.map(run, range(n_chunks)):
            store(flat, out)


def simulate(base_T_tcp0, loc_T_target, N, tol_mm: float = contract.TOLERANCE_MM,
             tol_deg: float = contract.TOLERANCE_DEG, max_iter: int = contract.MAX_ITERATIONS,
             gain=contract.GAIN, *, tcp_T_tool=None, noise_mm: float = 0.0,
             noise_deg: float = 0.0, seed: int | None = None,
             chunk_size: int = DEFAULT_CHUNK_SIZE, workers: int | None = None,
             return_details: bool = False,
             progress: Callable[[int], None] | None = None, law: str = contract.Law.PAPER.label,
             estimator: str = adaptive.HandEyeEstimator.name):
    """Run the iterative targeting law on a batch of cases (docs/design.md §4, paper eq. 8).

    ``base_T_tcp0`` (start flange pose B_0), ``loc_T_target`` (T) and ``N`` (calibration
    error) are ``(4, 4)`` or ``(..., 4, 4)`` arrays with translations in mm; their batch shapes
    broadcast. With the defaults X = I and the robot base is the localizer (eq. 8):
    ``B_{j+1} = B_j @ N @ R_j @ inv(N)`` with ``R_j = inv(B_j) @ T``.

    Returns, per case, the number of corrective moves made until R_j was within tolerance
    (‖translation‖ < tol_mm and angle < tol_deg; 0 if it already was at the start), or −1
    where that did not happen within ``max_iter`` moves.

    Extensions (keyword-only): ``gain`` k in (0, 1] (scalar or per case) scales each
    correction's screw, ``(X̂ R_j X̂⁻¹)^k``; ``tcp_T_tool`` is the true hand-eye X (then
    X̂ = X @ N and R_j = inv(B_j @ X) @ T; X does not change the iteration counts, see the
    module docstring); ``noise_mm``/``noise_deg`` add seeded Gaussian tracker noise (per-axis
    standard deviations in the tool frame) to every measurement; ``return_details`` returns
    a :class:`SimulationResult` with the true final errors. ``progress(n_cases_done)`` is
    called as chunks finish. ``law`` is one of :data:`LAWS`: ``"adaptive"`` learns X̂ from the
    moves (module docstring) with the ``estimator`` of :data:`targeting_core.adaptive.ESTIMATORS`.
    """
    chosen = _checked_law(law, estimator)
    base_T_tcp0 = _as_batch("base_T_tcp0", base_T_tcp0)
    loc_T_target = _as_batch("loc_T_target", loc_T_target)
    N = _as_batch("N", N)
    tcp_T_tool = np.eye(4) if tcp_T_tool is None else _as_batch("tcp_T_tool", tcp_T_tool)
    gain = np.asarray(gain, dtype=float)
    _check_settings(gain, tol_mm, tol_deg, max_iter, noise_mm, noise_deg, chunk_size)
    settings = _Settings(chosen, float(tol_mm), float(tol_deg), int(max_iter), float(noise_mm), float(noise_deg),
                         return_details, estimator)
    # Validate each input once, before broadcasting (cheap even for a huge broadcast sweep).
    for label, arr in (("base_T_tcp0", base_T_tcp0), ("loc_T_target", loc_T_target), ("N", N),
                       ("tcp_T_tool", tcp_T_tool)):
        se3.validate_pose(arr, label, atol=1e-6)

    batch = np.broadcast_shapes(base_T_tcp0.shape[:-2], loc_T_target.shape[:-2], N.shape[:-2],
                                tcp_T_tool.shape[:-2], gain.shape)
    total = int(np.prod(batch, dtype=np.int64))
    starts = list(range(0, total, chunk_size))
    seeds = np.random.SeedSequence(seed).spawn(len(starts)) if settings.noisy else [None] * len(starts)

    def run(chunk_no: int):
        lo = starts[chunk_no]
        flat = np.arange(lo, min(lo + chunk_size, total))
        poses = (_take(arr, flat, batch) for arr in (base_T_tcp0, loc_T_target, tcp_T_tool, N))
        gg = _take(gain, flat, batch, trailing=0).reshape(-1)
        rng = np.random.default_rng(seeds[chunk_no]) if settings.noisy else None
        return flat, _run_cases(settings, flat.size, *poses, gg, rng)

    results = _Results(total, return_details, progress)
    _map_chunks(run, len(starts), workers, results.store)
    return results.shaped(batch)
