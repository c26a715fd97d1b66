"""The noise of AX = YB samples: what a noise model says, and how the residuals estimate it
(numpy only, no ROS).

The tracker measures each DRF pose with noise in the DRF's own (body) frame,
``loc_T_drf @ exp(e)``, and the robot reports its flange pose as ``base_T_tcp @ exp(e_robot)``.
To first order the residual ``r_i = log(inv(Y B_i X) @ A_i)`` of sample i (tool frame, twist
``(v, omega)``) is then ``e_tool - Ad(inv(A_i)) e_drf - Ad(inv(X)) e_robot``, and its
covariance a sum of four blocks, each a known 6x6 matrix times one variance:

=====================  ==================================  =====================================
block                  matrix                              noise
=====================  ==================================  =====================================
``translation``        ``V = diag(I, 0)``                  every translation noise: the tool
                                                           DRF's, the base DRF's and the robot's
                                                           enter alike and cannot be told apart
``tracker_rotation``   ``W = diag(0, I)``                  the tool DRF's: the relative pose's own
``base_drf_rotation``  ``Ad(inv(A_i)) W Ad(inv(A_i))^T``   the base DRF's, carried over its lever
                                                           arm (~0.7 m) into the tool frame
``robot_rotation``     ``Ad(inv(X)) W Ad(inv(X))^T``       the flange's, over X's lever arm
=====================  ==================================  =====================================

The three rotation blocks differ in the translation their lever arms add (and its correlation
with the rotation), so the residuals tell them apart; the translation noises they cannot, and
an estimate keeps their configured shares.

:func:`estimate_block_variances` finds the four variances by REML (restricted maximum
likelihood: the likelihood of the residuals once the 12 parameters of X and Y are fitted, so
that those 12 degrees of freedom are not taken for noise) with Fisher scoring, a line search
and every variance >= 0. :func:`estimate` keeps the configured model where the data cannot
tell: it counts as ``PRIOR_DOF`` degrees of freedom of residuals (inverse-Wishart-like: a few
samples stay near it, many follow the data), and a block it leaves at zero enters only when a
likelihood-ratio test (``ZERO_BLOCK_LR``) says the data demand it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from calibration.errors import CalibrationError
from targeting_core import se3

__all__ = ["NOISE_BLOCKS", "PRIOR_DOF", "NoiseModel", "block_matrices", "estimate", "estimate_block_variances"]

NOISE_BLOCKS = ("translation", "tracker_rotation", "base_drf_rotation", "robot_rotation")
"""The variance components, in the order of :meth:`NoiseModel.block_variances` (mm^2, deg^2 x 3)."""
PRIOR_DOF = 6.0
"""Degrees of freedom of residuals the configured model counts as: one sample's worth."""
MAX_FISHER_STEPS = 30
MIN_GAIN = 1e-4
"""A Fisher step raising the REML log-likelihood by less than this ends the estimate (a
change of the variances far inside their uncertainty)."""

ZERO_BLOCK_LR = 10.83
"""chi^2(1) 99.9 % quantile: the likelihood-ratio statistic a block the configured model
leaves at zero must exceed to enter the estimate."""
DROP_BLOCK_LR = 2.71
"""The likelihood-ratio statistic (the data's own REML, without the prior) a configured
lever-arm block (base DRF or robot rotation) must reach to stay in the estimate: the 95 %
quantile of the chi-bar^2 of a variance at its boundary (half 0, half chi^2(1)). The prior
alone would keep such a block alive where the data say it is absent: with a 1.5 m lever arm
0.01 deg of base DRF rotation weighs like 0.26 mm of translation noise."""
LEVER_BLOCKS = (2, 3)
"""Indices in NOISE_BLOCKS of the rotation blocks carried over a lever arm."""

_MM2 = 1e-6                          # m^2 per mm^2
_DEG2 = math.radians(1.0) ** 2       # rad^2 per deg^2


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """Per-axis 1-sigma noise of one averaged sample, in body frames.

    ``tracker_*``: a DRF pose as the tracker measures it: the tool DRF's, and the base DRF's
    unless ``base_drf_*`` say otherwise (None: as the tool DRF). ``robot_*``: the reported
    flange pose. Defaults: the Certus-like tracker of the design (0.15 mm, 0.05 deg per DRF
    pose) and a robot whose reported pose is taken as exact. :meth:`relative_pose_only` puts
    the noise on the relative pose ``A_i`` alone. Negative, NaN or infinite entries raise
    CalibrationError naming the entry, and so does a model without any translation or any
    rotation noise (its weights would be infinite).
    """

    tracker_translation_mm: float = 0.15
    tracker_rotation_deg: float = 0.05
    robot_translation_mm: float = 0.0
    robot_rotation_deg: float = 0.0
    base_drf_translation_mm: float | None = None
    base_drf_rotation_deg: float | None = None

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is None and field.name.startswith("base_drf_"):
                continue
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise CalibrationError(f"noise model: {field.name} must be a number, got {value!r}") from None
            if not (math.isfinite(number) and number >= 0.0):
                raise CalibrationError(f"noise model: {field.name} is {value!r}; it must be a finite "
                                       "per-axis 1-sigma >= 0")
        variances = self.block_variances()
        if variances[0] == 0.0:
            raise CalibrationError("noise model: no translation noise at all (tracker, base DRF and robot "
                                   "translation are all 0), so translation residuals would weigh infinitely")
        if variances[1:].sum() == 0.0:
            raise CalibrationError("noise model: no rotation noise at all (tracker, base DRF and robot rotation "
                                   "are all 0), so rotation residuals would weigh infinitely")

    @classmethod
    def relative_pose_only(cls, translation_mm: float, rotation_deg: float, robot_translation_mm: float = 0.0,
                           robot_rotation_deg: float = 0.0) -> NoiseModel:
        """Noise on the relative pose ``A_i`` only, in its (tool) frame: a camera that sees one
        target, or a tracker whose base DRF is averaged far longer than the tool."""
        return cls(translation_mm, rotation_deg, robot_translation_mm, robot_rotation_deg, 0.0, 0.0)

    def base_drf_mm_deg(self) -> tuple[float, float]:
        """The base DRF's ``(translation mm, rotation deg)``, the tool DRF's where not given."""
        return (self.tracker_translation_mm if self.base_drf_translation_mm is None else self.base_drf_translation_mm,
                self.tracker_rotation_deg if self.base_drf_rotation_deg is None else self.base_drf_rotation_deg)

    def tracker_covariance(self) -> np.ndarray:
        """6x6 covariance of the tool DRF pose's body-frame twist (v [m], omega [rad])."""
        return _covariance(self.tracker_translation_mm, self.tracker_rotation_deg)

    def base_drf_covariance(self) -> np.ndarray:
        """6x6 covariance of the base DRF pose's body-frame twist."""
        return _covariance(*self.base_drf_mm_deg())

    def robot_covariance(self) -> np.ndarray:
        """6x6 covariance of the reported flange pose's body-frame twist."""
        return _covariance(self.robot_translation_mm, self.robot_rotation_deg)

    def block_variances(self) -> np.ndarray:
        """The variances of :data:`NOISE_BLOCKS`: ``[mm^2, deg^2, deg^2, deg^2]``."""
        drf_mm, drf_deg = self.base_drf_mm_deg()
        return np.array([self.tracker_translation_mm ** 2 + drf_mm ** 2 + self.robot_translation_mm ** 2,
                         self.tracker_rotation_deg ** 2, drf_deg ** 2, self.robot_rotation_deg ** 2])

    def with_block_variances(self, variances) -> NoiseModel:
        """This model with the variances of :data:`NOISE_BLOCKS` set; the translation block
        scales the tool DRF's, base DRF's and robot's translation noise alike."""
        variances = np.asarray(variances, dtype=float)
        scale = math.sqrt(variances[0] / self.block_variances()[0])
        drf_mm, _ = self.base_drf_mm_deg()
        return NoiseModel(self.tracker_translation_mm * scale, math.sqrt(variances[1]),
                          self.robot_translation_mm * scale, math.sqrt(variances[3]),
                          drf_mm * scale, math.sqrt(variances[2]))

    def block_scales(self, configured: NoiseModel) -> dict[str, float]:
        """Per block of :data:`NOISE_BLOCKS`: this model's 1-sigma over ``configured``'s (inf
        where only this one has that noise, NaN where neither has)."""
        scales = {}
        for name, mine, theirs in zip(NOISE_BLOCKS, self.block_variances(), configured.block_variances(),
                                      strict=True):
            scales[name] = (math.sqrt(mine / theirs) if theirs > 0 else math.inf if mine > 0 else math.nan)
        return scales

    def residual_covariance(self, drf_T_tool: np.ndarray, tcp_T_tool: np.ndarray) -> np.ndarray:
        """Per-sample covariance ``(n, 6, 6)`` of the tool-frame residual twist."""
        return np.einsum("k,knij->nij", self.block_variances(), block_matrices(drf_T_tool, tcp_T_tool))

    def perturb(self, drf_T_tool: np.ndarray, base_T_tcp: np.ndarray,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Exact samples ``(A_i, B_i)`` with this model's noise drawn from ``rng``: the tool and
        base DRF poses perturbed in their body frames, as a tracker does, and the flange's."""
        drf_T_tool = np.asarray(drf_T_tool, dtype=float).reshape(-1, 4, 4)
        base_T_tcp = np.asarray(base_T_tcp, dtype=float).reshape(-1, 4, 4)
        n = len(drf_T_tool)

        def body(translation_mm: float, rotation_deg: float) -> np.ndarray:
            return se3.se3_exp(np.concatenate([rng.normal(0.0, translation_mm * 1e-3, (n, 3)),
                                               rng.normal(0.0, math.radians(rotation_deg), (n, 3))], axis=1))

        loc_T_tool_noise = body(self.tracker_translation_mm, self.tracker_rotation_deg)
        loc_T_drf_noise = body(*self.base_drf_mm_deg())
        flange_noise = body(self.robot_translation_mm, self.robot_rotation_deg)
        return se3.inverse(loc_T_drf_noise) @ drf_T_tool @ loc_T_tool_noise, base_T_tcp @ flange_noise


def _covariance(translation_mm: float, rotation_deg: float) -> np.ndarray:
    return np.diag([translation_mm ** 2 * _MM2] * 3 + [rotation_deg ** 2 * _DEG2] * 3)


def block_matrices(drf_T_tool: np.ndarray, tcp_T_tool: np.ndarray) -> np.ndarray:
    """``(4, n, 6, 6)``: each sample's residual covariance per unit variance (1 mm^2, 1 deg^2)
    of each block of :data:`NOISE_BLOCKS`."""
    drf_T_tool = np.asarray(drf_T_tool, dtype=float).reshape(-1, 4, 4)
    n = len(drf_T_tool)
    translation = np.diag([_MM2] * 3 + [0.0] * 3)
    rotation = np.diag([0.0] * 3 + [_DEG2] * 3)
    lever_drf = se3.adjoint(se3.inverse(drf_T_tool))
    lever_robot = se3.adjoint(se3.inverse(tcp_T_tool))
    out = np.empty((4, n, 6, 6))
    out[0] = translation
    out[1] = rotation
    out[2] = lever_drf @ rotation @ np.swapaxes(lever_drf, -1, -2)
    out[3] = lever_robot @ rotation @ lever_robot.T
    return out


# --------------------------------------------------------------------------- REML

def _reml(variances, residuals, jacobian, blocks, prior, prior_dof, with_scoring: bool):
    """REML log-likelihood, prior included, at ``variances``; with ``with_scoring`` also the
    Fisher information ``F`` and the ``q`` of the scoring update ``F theta_new = q``.

    For Sigma = sum theta_k C_k and P = Sigma^-1 - Sigma^-1 J (J^T Sigma^-1 J)^-1 J^T Sigma^-1:
    ``F_kl = tr(P C_k P C_l) / 2``, ``q_k = r^T P C_k P r / 2``; block-diagonal Sigma keeps
    every product per sample. The prior is ``prior_dof`` degrees of freedom of residuals with
    the ``prior`` covariance (inverse-Wishart-like, spread over the samples' geometries): it
    pulls towards the configured model with a finite force, so a block can reach zero."""
    n = len(residuals)
    sigma = np.tensordot(variances, blocks, axes=1)
    sign, logdet = np.linalg.slogdet(sigma)
    if np.any(sign <= 0):
        return -math.inf, None, None
    weight = np.linalg.inv(sigma)
    weight_jac = weight @ jacobian                                     # W J     (n, 6, p)
    stacked_jac = jacobian.reshape(6 * n, -1)
    hessian = stacked_jac.T @ weight_jac.reshape(6 * n, -1)            # J^T W J
    sign_h, logdet_h = np.linalg.slogdet(hessian)
    if sign_h <= 0:
        return -math.inf, None, None
    step = np.linalg.solve(hessian, weight_jac.reshape(6 * n, -1).T @ residuals.reshape(-1))
    projected = (weight @ (residuals - jacobian @ step)[..., None])[..., 0]   # P r
    share = prior_dof / (6.0 * n)
    prior_weighted = weight @ np.tensordot(prior, blocks, axes=1)
    objective = -0.5 * (logdet.sum() + logdet_h + float(np.sum(residuals * projected))
                        + share * (logdet.sum() + float(np.trace(prior_weighted, axis1=-2, axis2=-1).sum())))
    if not with_scoring:
        return objective, None, None
    k = len(blocks)
    q = 0.5 * np.sum(projected * (blocks @ projected[..., None])[..., 0], axis=(1, 2))
    weighted = weight @ blocks                                         # W C_k  (k, n, 6, 6)
    w_c_w_j = (weighted @ weight_jac).reshape(k, 6 * n, -1)            # W C_k W J
    c_w_j = (blocks @ weight_jac).reshape(k, 6 * n, -1)                # C_k W J
    h_inv = np.linalg.inv(hessian)
    h_gram = h_inv @ (stacked_jac.T @ w_c_w_j)                         # H^-1 J^T W C_k W J
    cross_blocks = np.swapaxes(w_c_w_j, 1, 2)[:, None] @ c_w_j[None]    # [l, k] = J^T W C_l W C_k W J
    cross = np.sum(cross_blocks * h_inv.T, axis=(-2, -1)).T             # tr(H^-1 J^T W C_l W C_k W J)
    unprojected = 0.5 * weighted.reshape(k, -1) @ np.swapaxes(weighted, -1, -2).reshape(k, -1).T
    fisher = (unprojected - 0.5 * (cross + cross.T)
              + 0.5 * h_gram.reshape(k, -1) @ np.swapaxes(h_gram, -1, -2).reshape(k, -1).T)
    return objective, fisher + share * unprojected, q + share * unprojected @ prior


def _nonnegative_quadratic_min(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``argmin 0.5 x^T M x - x^T b`` over ``x >= 0``, M symmetric positive semi-definite:
    Lawson-Hanson active set (a handful of small solves for the four blocks)."""
    k = len(vector)
    try:
        x = np.linalg.solve(matrix, vector)
        if np.all(x >= 0):
            return x               # the usual case: every block inside
    except np.linalg.LinAlgError:
        pass
    x = np.zeros(k)
    free = np.zeros(k, dtype=bool)
    for _ in range(3 * k):
        gradient = vector - matrix @ x                  # descent direction of the objective
        candidates = ~free & (gradient > 1e-12 * (np.abs(vector).max() + 1e-300))
        if not candidates.any():
            break
        free[int(np.argmax(np.where(candidates, gradient, -np.inf)))] = True
        while True:
            idx = np.flatnonzero(free)
            trial = np.zeros(k)
            try:
                trial[idx] = np.linalg.solve(matrix[np.ix_(idx, idx)], vector[idx])
            except np.linalg.LinAlgError:
                trial[idx] = np.linalg.lstsq(matrix[np.ix_(idx, idx)], vector[idx], rcond=1e-12)[0]
            if np.all(trial[idx] > 0):
                x = trial
                break
            # step from x towards trial until the first free unknown reaches zero, drop it
            negative = idx[trial[idx] <= 0]
            alpha = np.min(x[negative] / np.maximum(x[negative] - trial[negative], 1e-300))
            x = x + alpha * (trial - x)
            free &= x > 1e-15 * (np.abs(x).max() + 1e-300)
            x[~free] = 0.0
            if not free.any():
                break
    return x


def estimate_block_variances(residuals: np.ndarray, jacobian: np.ndarray, blocks: np.ndarray, start: np.ndarray,
                             prior: np.ndarray, prior_dof: float = PRIOR_DOF, floor: np.ndarray | None = None,
                             free: np.ndarray | None = None,
                             max_steps: int = MAX_FISHER_STEPS) -> tuple[np.ndarray, np.ndarray, float]:
    """REML variances of the ``blocks`` ``(k, n, 6, 6)`` from ``residuals`` ``(n, 6)`` whose
    fitted parameters enter through ``jacobian`` ``(n, 6, p)``, from ``start``: the ``free``
    ones (default all) estimated, each at least ``floor`` (default 0), the others kept at
    ``start``; ``prior`` (the configured variances) weighs ``prior_dof`` degrees of freedom.
    Returns ``(variances, fisher_information, log_likelihood)``; the information, prior
    included, is the inverse of the variances' covariance."""
    k = len(start)
    prior = np.asarray(prior, dtype=float)
    floor = np.zeros(k) if floor is None else np.asarray(floor, dtype=float)
    free = np.ones(k, dtype=bool) if free is None else np.asarray(free, dtype=bool)
    variances = np.array(start, dtype=float)
    variances[free] = np.maximum(variances[free], floor[free])
    objective, fisher, q = _reml(variances, residuals, jacobian, blocks, prior, prior_dof, True)
    for _ in range(max_steps):
        if not np.isfinite(objective):
            break
        # Scoring target: argmax of the quadratic model over the free variances >= floor.
        fixed = np.where(free, floor, variances)
        target = fixed.copy()
        target[free] += _nonnegative_quadratic_min(fisher[np.ix_(free, free)], (q - fisher @ fixed)[free])
        accepted = None
        for halving in range(12):
            candidate = variances + 0.5 ** halving * (target - variances)
            value = _reml(candidate, residuals, jacobian, blocks, prior, prior_dof, False)[0]
            if value >= objective:
                accepted = candidate, value
                break
        if accepted is None:
            break
        gain = accepted[1] - objective
        variances = accepted[0]
        objective, fisher, q = _reml(variances, residuals, jacobian, blocks, prior, prior_dof, True)
        if gain < MIN_GAIN:
            break
    return variances, fisher, objective


def estimate(configured: NoiseModel, start: NoiseModel, residuals: np.ndarray, jacobian: np.ndarray,
             drf_T_tool: np.ndarray, tcp_T_tool: np.ndarray, weights: np.ndarray | None = None,
             test_zero_blocks: bool = True) -> NoiseModel:
    """The noise model the ``residuals`` ``(n, 6)`` of samples ``drf_T_tool`` at X =
    ``tcp_T_tool`` say: REML from ``start`` with ``configured`` as the prior; ``weights``
    (robust, per sample) divide each sample's covariance.

    A block the configured model leaves at zero enters only when the data demand it: its
    likelihood-ratio statistic against the fit without it exceeds ``ZERO_BLOCK_LR``; without
    ``test_zero_blocks`` such blocks keep the decision ``start`` carries (free where it has
    them, zero where not), for the later rounds of an alternation. Without
    that rule a block the data can barely tell from another (the robot's rotation from the
    tool DRF's: only X's ~0.1 m lever arm separates them) would trade variance with it from
    one data set to the next. The translation and tracker rotation blocks keep at least 1e-6
    of the configured translation and rotation variance, so the model stays a valid one."""
    blocks = block_matrices(drf_T_tool, tcp_T_tool)
    if weights is not None:
        blocks = blocks / np.maximum(np.asarray(weights, dtype=float), 1e-12)[None, :, None, None]
    prior = configured.block_variances()
    floor = 1e-6 * np.array([prior[0], prior[1:].sum(), 0.0, 0.0])

    def fit(begin, free):
        return estimate_block_variances(residuals, jacobian, blocks, begin, prior, floor=floor, free=free)

    begin = start.block_variances()
    if not test_zero_blocks:       # later rounds: a block dropped or never entered stays out
        return configured.with_block_variances(estimate_block_variances(
            residuals, jacobian, blocks, begin, np.where(begin > 0, prior, 0.0), floor=floor, free=begin > 0)[0])
    variances, _, objective = fit(begin, np.ones(len(prior), dtype=bool))
    free = (prior > 0) | (variances > 0)
    while True:
        entered = np.flatnonzero(free & (prior == 0))
        trials = []
        for block in entered:
            begin = variances.copy()
            begin[block] = 0.0
            without = free.copy()
            without[block] = False
            trials.append((block, *fit(begin, without)))
        weakest = max(trials, key=lambda trial: trial[3], default=None)
        if weakest is None or 2.0 * (objective - weakest[3]) > ZERO_BLOCK_LR:
            break
        block, variances, _, objective = weakest
        free[block] = False
    return configured.with_block_variances(_drop_unsupported(residuals, jacobian, blocks, variances, prior, floor,
                                                             free))


def _drop_unsupported(residuals, jacobian, blocks, variances, prior, floor, free) -> np.ndarray:
    """``variances`` without the configured lever-arm blocks the data do not support
    (DROP_BLOCK_LR on the REML likelihood without the prior), re-fitted with the prior
    of the blocks kept."""
    prior, free, dropped = prior.copy(), free.copy(), False
    for block in LEVER_BLOCKS:
        if not free[block] or prior[block] == 0:
            continue
        best = estimate_block_variances(residuals, jacobian, blocks, variances, prior, prior_dof=0.0, floor=floor,
                                        free=free)
        begin, without = best[0].copy(), free.copy()
        begin[block], without[block] = 0.0, False
        zero = estimate_block_variances(residuals, jacobian, blocks, begin, prior, prior_dof=0.0, floor=floor,
                                        free=without)
        if 2.0 * (best[2] - zero[2]) < DROP_BLOCK_LR:
            free[block], prior[block], variances, dropped = False, 0.0, zero[0], True
    if not dropped:
        return variances
    return estimate_block_variances(residuals, jacobian, blocks, variances, prior, floor=floor, free=free)[0]
