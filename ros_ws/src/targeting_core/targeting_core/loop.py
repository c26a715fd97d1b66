"""The iterative targeting loop (Comparetti et al. 2014, eqs. 3-6), ROS-free.

The loop owns the decisions — residual, the stopping rule, correction, clamping, divergence,
the terminal status — and talks to the world only through two callables, so the same code
runs in the ``/targeting`` node (measure = fresh tracker frames, move = MoveToPose) and in
unit tests against a simulated robot and tracker:

* ``measure(count, fresh) -> ToolFrames``: ``count`` consecutive tracker frames of the tool;
  ``fresh`` starts a new measurement (after the robot settled), otherwise the frames continue
  the current one; with them the flange pose the robot reports and the tracker's noise figure;
* ``move(base_T_tcp_next)``: command the robot and return once it stopped.

Either may raise :class:`TargetingAborted` with a status (tool not visible, robot failed,
canceled); the loop turns that into the outcome. Lengths are metres inside the loop.

The stopping rule (``docs/design.md`` §"Stopping rule"): each measurement takes frames in
looks of growing size (``min_samples``, doubling, up to ``max_samples``) until the decision is
clear — CONVERGED when the upper confidence bounds of both errors are within tolerance
(:mod:`targeting_core.measurement`), correct now when a lower bound is beyond it, and correct
with what there is when the cap is reached. The claim "both errors within tolerance" holds
with probability at least ``confidence``: ``1 - confidence`` is split over the two errors and
over the looks at which CONVERGED could be declared at all given the tracker's stated noise
(Bonferroni).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from targeting_core import contract, law, se3
from targeting_core.contract import Status
from targeting_core.measurement import (
    ErrorBounds,
    FrameNoise,
    Measurement,
    MeasurementError,
    average_frames,
    error_bounds,
    norm_bound,
)
from targeting_core.reference import relative_frames, relative_noise


class TargetingAborted(Exception):
    """Raised by ``measure``/``move`` (or the loop) to end the goal with ``status``."""

    def __init__(self, status: Status, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


LOOK_GROWTH = 2
"""Each look of a measurement has this many times the frames of the one before."""


@dataclasses.dataclass
class LoopConfig:
    """Tolerances, gain and safety limits of one goal."""

    tolerance_mm: float = contract.TOLERANCE_MM
    tolerance_deg: float = contract.TOLERANCE_DEG
    max_iterations: int = contract.MAX_ITERATIONS
    gain: float = contract.GAIN
    max_correction_mm: float = 50.0
    max_correction_deg: float = 20.0
    divergence_window: int = 5
    confidence: float = contract.CONFIDENCE
    min_samples: int = contract.SETTLE_SAMPLES
    max_samples: int = contract.MAX_SAMPLES
    point_estimate: bool = False
    """The paper's rule, kept for comparison: one measurement of ``min_samples`` frames,
    CONVERGED when its point estimates are within tolerance (no confidence)."""

    def looks(self) -> list[int]:
        """Frame counts at which a measurement is judged: min_samples, times LOOK_GROWTH each
        look, up to max_samples."""
        sizes = [self.min_samples]
        while sizes[-1] < self.max_samples:
            sizes.append(min(LOOK_GROWTH * sizes[-1], self.max_samples))
        return sizes

    def alphas(self, noise: FrameNoise | None) -> tuple[float, float]:
        """How ``1 - confidence`` is split between the translation and the rotation error.

        Fixed before any frame is seen, from the tracker's stated noise against each
        tolerance: the error the noise makes harder to confirm gets the larger share (at
        least 5 % each); equal shares without a noise figure."""
        alpha = 1.0 - self.confidence
        if noise is None:
            return alpha / 2, alpha / 2
        cov = noise.frame_covariance
        weight_t = float(np.linalg.eigvalsh(cov[:3, :3])[-1]) / (self.tolerance_mm * 1e-3) ** 2
        weight_r = float(np.linalg.eigvalsh(cov[3:, 3:])[-1]) / math.radians(self.tolerance_deg) ** 2
        share_t = min(max(weight_t / (weight_t + weight_r) if weight_t + weight_r > 0 else 0.5, 0.05), 0.95)
        return alpha * share_t, alpha * (1.0 - share_t)

    def validate(self) -> None:
        """Raise TargetingAborted(INVALID_GOAL) naming the first bad value."""
        checks = [
            (math.isfinite(self.tolerance_mm) and self.tolerance_mm > 0,
             f"translation tolerance must be > 0 mm, got {self.tolerance_mm}"),
            (math.isfinite(self.tolerance_deg) and 0 < self.tolerance_deg <= 180.0,
             f"rotation tolerance must be in (0, 180] deg, got {self.tolerance_deg}"),
            (math.isfinite(self.gain) and 0.0 < self.gain <= 1.0, f"gain must be in (0, 1], got {self.gain}"),
            (self.max_iterations >= 1, f"max_iterations must be >= 1, got {self.max_iterations}"),
            (self.max_correction_mm > 0 and self.max_correction_deg > 0, "correction limits must be > 0"),
            (self.divergence_window >= 1, f"divergence_window must be >= 1, got {self.divergence_window}"),
            (not contract.confidence_problem(self.confidence), contract.confidence_problem(self.confidence)),
            (1 <= self.min_samples <= contract.SAMPLES_LIMIT,
             f"settle_samples must be in 1..{contract.SAMPLES_LIMIT}, got {self.min_samples}"),
            (self.min_samples <= self.max_samples <= contract.SAMPLES_LIMIT,
             f"max_samples must be in settle_samples ({self.min_samples})..{contract.SAMPLES_LIMIT}, "
             f"got {self.max_samples}"),
        ]
        for ok, message in checks:
            if not ok:
                raise TargetingAborted(Status.INVALID_GOAL, message)


def config_from_goal(translation_tolerance_mm: float, rotation_tolerance_deg: float,
                     max_iterations: int, gain: float, confidence: float = 0.0,
                     default_confidence: float = contract.CONFIDENCE, **limits) -> LoopConfig:
    """LoopConfig from the action goal's fields, where 0 means the default
    (``docs/design.md`` §"Graph contract"; a 0 confidence is ``default_confidence``,
    :func:`contract.resolve_confidence`)."""
    try:
        confidence = contract.resolve_confidence(confidence, default_confidence)
    except ValueError as exc:
        raise TargetingAborted(Status.INVALID_GOAL, str(exc)) from None
    config = LoopConfig(
        tolerance_mm=translation_tolerance_mm if translation_tolerance_mm != 0 else contract.TOLERANCE_MM,
        tolerance_deg=rotation_tolerance_deg if rotation_tolerance_deg != 0 else contract.TOLERANCE_DEG,
        max_iterations=int(max_iterations) if max_iterations != 0 else contract.MAX_ITERATIONS,
        gain=gain if gain != 0 else contract.GAIN,
        confidence=confidence, **limits)
    config.validate()
    return config


@dataclasses.dataclass
class ToolFrames:
    """What ``measure`` returns: consecutive frames of the tool, the flange pose the robot
    reports meanwhile, and the tracker's noise figure for the tool's frames (None: unknown,
    the frames' own scatter is all there is).

    With ``loc_T_reference`` (the reference DRF in the same tracker frames, paired one to one)
    the target is held in the reference's frame: the loop measures ``ref_T_tool`` frame by
    frame and the reference's noise joins the tool's (:mod:`targeting_core.reference`)."""

    loc_T_tool: np.ndarray
    base_T_tcp: np.ndarray
    noise: FrameNoise | None = None
    loc_T_reference: np.ndarray | None = None
    reference_noise: FrameNoise | None = None

    def in_target_frame(self) -> tuple[np.ndarray, FrameNoise | None]:
        """The tool frames in the target's frame (localizer, or the reference DRF) and their
        noise figure."""
        if self.loc_T_reference is None:
            return np.asarray(self.loc_T_tool), self.noise
        frames = relative_frames(self.loc_T_reference, self.loc_T_tool)
        tool_T_reference = se3.inverse(frames[0])
        return frames, relative_noise(self.noise, self.reference_noise, tool_T_reference)


TargetHook = Callable[[np.ndarray, bool], np.ndarray]
"""A target chosen per measurement: ``(frame_T_tool, first_look) -> frame_T_target``, given the
mean tool pose of the look in the target's frame; ``first_look`` starts a measurement (e.g. a
line target chooses the guide's roll there). It may raise :class:`TargetingAborted`."""


@dataclasses.dataclass
class Iteration:
    """One measurement j and the correction commanded after it (if any)."""

    index: int
    loc_T_tool: np.ndarray
    tool_T_target: np.ndarray
    base_T_tcp: np.ndarray
    translation_error_mm: float
    rotation_error_deg: float
    bounds: ErrorBounds
    samples: int
    covariance: np.ndarray
    base_T_tcp_next: np.ndarray | None = None
    clamped: bool = False
    started: float = 0.0
    spread_mm: float = 0.0
    tcp_T_tool_hat: np.ndarray | None = None
    """The hand-eye estimate X̂ the correction was computed with (the law's, at this measurement)."""


@dataclasses.dataclass
class Outcome:
    """The terminal state of a goal and its per-iteration history."""

    status: Status
    message: str
    iterations: int = 0
    translation_error_mm: float = math.nan
    rotation_error_deg: float = math.nan
    translation_error_history_mm: list = dataclasses.field(default_factory=list)
    rotation_error_history_deg: list = dataclasses.field(default_factory=list)
    duration: float = 0.0
    translation_error_bound_mm: float = math.nan
    rotation_error_bound_deg: float = math.nan
    confidence: float = 0.0
    samples: int = 0
    """Tracker frames in the final measurement."""
    frames: int = 0
    """Tracker frames over the whole goal."""
    law: contract.Law = contract.Law.PAPER
    """The correction law the goal ran (:class:`PaperLaw`, ``targeting_core.adaptive.AdaptiveLaw``)."""
    calibration_correction_deg: float = 0.0
    """Rotation between the X̂ the goal started with and the one it ended with [deg]."""
    tcp_T_tool_hat: np.ndarray | None = None
    """The X̂ the goal ended with."""


class PaperLaw:
    """The paper's law (eq. 5): every correction ``(X̂ R_j X̂⁻¹)^k`` with the calibration in
    force, which the goal never changes. The interface a law offers :func:`run_targeting`:
    ``observe`` each measurement (the tool pose, the reported flange pose, the covariance of
    the measurement, whether the error surely grew since the last one), then ``correction``."""

    law = contract.Law.PAPER

    def __init__(self, tcp_T_tool_hat: np.ndarray) -> None:
        self.tcp_T_tool_hat = np.asarray(tcp_T_tool_hat, dtype=float)

    calibration_correction_deg = 0.0

    def observe(self, loc_T_tool: np.ndarray, base_T_tcp: np.ndarray, covariance: np.ndarray, grew: bool) -> None:
        del loc_T_tool, base_T_tcp, covariance, grew

    def correction(self, tool_T_target: np.ndarray, gain: float) -> np.ndarray:
        return law.correction(self.tcp_T_tool_hat, tool_T_target, gain)


def _normalised(translation_mm: float, rotation_deg: float, config: LoopConfig) -> float:
    return max(translation_mm / config.tolerance_mm, rotation_deg / config.tolerance_deg)


def _target_of(target: np.ndarray | TargetHook, frame_T_tool: np.ndarray, first_look: bool) -> np.ndarray:
    if not callable(target):
        return target
    frame_T_target = np.asarray(target(frame_T_tool, first_look), dtype=float)
    se3.validate_pose(frame_T_target, "target")
    return frame_T_target


class _Decision(NamedTuple):
    """What one measurement decided (:func:`_decide`)."""

    measurement: Measurement
    tool_T_target: np.ndarray
    bounds: ErrorBounds
    base_T_tcp: np.ndarray
    converged: bool
    samples: int
    floor: tuple[float, float] | None
    """The bounds [mm, deg] of a zero error at the last look under the tracker's stated noise,
    where they exceed a tolerance: CONVERGED can never be confirmed (None: it can)."""


def _decide(target, config: LoopConfig, measure) -> _Decision:
    """Take frames look by look until the decision is clear; returns the measurement, the
    residual, its bounds, the reported flange pose, whether CONVERGED may be claimed, the
    frames taken and whether the tolerance is confirmable at all. ``target`` is a pose in the
    frames' frame or a :data:`TargetHook`, asked at every look.

    After an undecided look the next one is the first of the ladder at which the errors, if
    they were as small as their lower bounds say they may be, could be confirmed. When none
    could, or an error is surely out, the loop corrects — once the measurement is precise
    enough that its noise will not dominate the error the correction leaves
    (:func:`_precise_look`).
    """
    looks = config.looks()
    taken = measure(looks[0], True)
    (frames, noise), base_T_tcp = taken.in_target_frame(), taken.base_T_tcp
    alpha_t, alpha_r = config.alphas(noise)
    # Bonferroni over the looks that may declare CONVERGED; "surely out" only costs a move.
    eligible = _eligible_looks(looks, noise, config, alpha_t, alpha_r)
    converge_t, converge_r = alpha_t / len(eligible), alpha_r / len(eligible)
    floor = None if config.point_estimate else _unconfirmable_floor(looks[-1], noise, config, converge_t, converge_r)
    while True:
        try:
            measurement = average_frames(frames, noise)
        except MeasurementError as exc:
            raise TargetingAborted(Status.TOOL_NOT_VISIBLE, f"no usable measurement: {exc}") from None
        loc_T_target = _target_of(target, measurement.loc_T_tool, len(frames) == looks[0])
        tool_T_target = se3.inverse(measurement.loc_T_tool) @ loc_T_target
        converge = error_bounds(tool_T_target, measurement.covariance, converge_t, converge_r)
        if config.point_estimate:
            converged = law.within_tolerance(tool_T_target, config.tolerance_mm, config.tolerance_deg)
            return _Decision(measurement, tool_T_target, converge, base_T_tcp, bool(converged), len(frames), None)
        if len(frames) in eligible and converge.within(config.tolerance_mm, config.tolerance_deg):
            return _Decision(measurement, tool_T_target, converge, base_T_tcp, True, len(frames), floor)
        outside = error_bounds(tool_T_target, measurement.covariance, alpha_t, alpha_r)
        next_look = None
        if not outside.outside(config.tolerance_mm, config.tolerance_deg):
            next_look = _confirmable_look(converge, len(frames), looks, noise, config, converge_t, converge_r)
        if next_look is None:  # correcting is the way: with a measurement precise enough for it
            next_look = _precise_look(converge, len(frames), looks, noise, config)
            if next_look is None:
                return _Decision(measurement, tool_T_target, converge, base_T_tcp, False, len(frames), floor)
        more = measure(next_look - len(frames), False)
        more_frames, more_noise = more.in_target_frame()
        frames = np.concatenate([frames, more_frames])
        base_T_tcp, noise = more.base_T_tcp, more_noise if more_noise is not None else noise


STALL_PATIENCE = 2
STALL_IMPROVEMENT = 0.2
"""A goal whose tolerance cannot be confirmed ends UNCONFIRMED once its measured error (normalised
by the tolerances) did not shrink by this share of its best over the last STALL_PATIENCE moves."""
PRECISION_OF_TOLERANCE = 0.5
PRECISION_OF_ERROR = 0.5
"""A correction is made from a measurement whose noise (the norm's typical size √3 σ) is at
most ``max(PRECISION_OF_TOLERANCE × tolerance, PRECISION_OF_ERROR × error)`` for each error:
far from the target a few frames steer as well as many; near it, a noisy correction would
leave an error of the noise's size that the next measurement cannot confirm."""


def _shrink(samples: int, n: int, noise: FrameNoise | None) -> float:
    """How the σ of a mean of ``samples`` frames shrinks at ``n`` frames."""
    if noise is not None:
        return math.sqrt(noise.variance_factor(n) / noise.variance_factor(samples))
    return math.sqrt(samples / n)


def _precise_look(bounds: ErrorBounds, samples: int, looks: list[int], noise: FrameNoise | None,
                  config: LoopConfig) -> int | None:
    """None when a correction may be made from ``samples`` frames, else the look to sample up
    to first (the first precise enough, or the last)."""
    def precise(n: int) -> bool:
        shrink = math.sqrt(3.0) * _shrink(samples, n, noise)
        return (bounds.translation_sigma_mm * shrink
                <= max(PRECISION_OF_TOLERANCE * config.tolerance_mm, PRECISION_OF_ERROR * bounds.translation_mm)
                and bounds.rotation_sigma_deg * shrink
                <= max(PRECISION_OF_TOLERANCE * config.tolerance_deg, PRECISION_OF_ERROR * bounds.rotation_deg))

    if precise(samples):
        return None
    later = [n for n in looks if n > samples]
    return next((n for n in later if precise(n)), later[-1] if later else None)


def _eligible_looks(looks: list[int], noise: FrameNoise | None, config: LoopConfig, alpha_t: float,
                    alpha_r: float) -> set[int]:
    """The looks at which CONVERGED may be declared: those where a measured error of 0 would
    be confirmed, at the share a split over every look would give, under the tracker's stated
    noise for that many frames. Fixed before any frame is seen, so splitting the confidence
    over these alone is a valid Bonferroni split; a look too small to ever confirm spends none
    of it. Every look without a noise figure."""
    if noise is None:
        return set(looks)
    cov = noise.frame_covariance
    sigma_t = math.sqrt(float(np.linalg.eigvalsh(cov[:3, :3])[-1])) * 1e3
    sigma_r = math.degrees(math.sqrt(float(np.linalg.eigvalsh(cov[3:, 3:])[-1])))
    share = len(looks)
    eligible = {n for n in looks
                if norm_bound(0.0, sigma_t * math.sqrt(noise.variance_factor(n)), alpha_t / share) < config.tolerance_mm
                and norm_bound(0.0, sigma_r * math.sqrt(noise.variance_factor(n)), alpha_r / share)
                < config.tolerance_deg}
    return eligible or {looks[-1]}


def _unconfirmable_floor(samples: int, noise: FrameNoise | None, config: LoopConfig, alpha_t: float,
                         alpha_r: float) -> tuple[float, float] | None:
    """The bounds [mm, deg] of a measured error of 0 from ``samples`` frames at the converge
    shares, under the tracker's stated noise, where one is not below its tolerance: no
    measurement of this goal can then confirm CONVERGED (the correlated share of the noise does
    not average out). None where the tolerances are confirmable, or no noise is stated."""
    if noise is None:
        return None
    cov, factor = noise.frame_covariance, math.sqrt(noise.variance_factor(samples))
    sigma_t = math.sqrt(float(np.linalg.eigvalsh(cov[:3, :3])[-1])) * 1e3 * factor
    sigma_r = math.degrees(math.sqrt(float(np.linalg.eigvalsh(cov[3:, 3:])[-1]))) * factor
    floor = (norm_bound(0.0, sigma_t, alpha_t), norm_bound(0.0, sigma_r, alpha_r))
    return floor if floor[0] >= config.tolerance_mm or floor[1] >= config.tolerance_deg else None


def _confirmable_look(bounds: ErrorBounds, samples: int, looks: list[int], noise: FrameNoise | None,
                      config: LoopConfig, alpha_t: float, alpha_r: float) -> int | None:
    """The first look after ``samples`` at which errors at their lower bounds (at the
    converge level: optimistic) would be confirmed within tolerance (expected observation
    ``sqrt(e² + 3σ²)``), or None."""
    for n in looks:
        if n <= samples:
            continue
        shrink = _shrink(samples, n, noise)
        sigma_t, sigma_r = bounds.translation_sigma_mm * shrink, bounds.rotation_sigma_deg * shrink
        observed_t = math.hypot(bounds.translation_lower_mm, math.sqrt(3.0) * sigma_t)
        observed_r = math.hypot(bounds.rotation_lower_deg, math.sqrt(3.0) * sigma_r)
        if (norm_bound(observed_r, sigma_r, alpha_r) < config.tolerance_deg
                and norm_bound(observed_t, sigma_t, alpha_t) < config.tolerance_mm):
            return n
    return None


def run_targeting(loc_T_target: np.ndarray | TargetHook, tcp_T_tool_hat: np.ndarray, config: LoopConfig,
                  measure: Callable[[int, bool], ToolFrames],
                  move: Callable[[np.ndarray], None],
                  on_iteration: Callable[[Iteration], None] | None = None,
                  should_cancel: Callable[[], bool] | None = None,
                  clock: Callable[[], float] = time.monotonic, correction_law=None) -> Outcome:
    """Measure, correct, repeat until the errors are within tolerance at the configured
    confidence; never raises for a goal's failure.

    ``loc_T_target`` is the target in the frame of the frames ``measure`` returns (the
    localizer, or their reference DRF's frame), or a :data:`TargetHook`; ``Iteration.loc_T_tool``
    is then in that frame too. ``on_iteration`` sees every measurement once its correction is decided (feedback).
    Divergence is judged on the bounds, not on noisy point estimates: the normalised error
    ``max(t / tol_mm, r / tol_deg)`` grew *surely* (this lower bound above the previous upper
    bound) for ``divergence_window`` consecutive measurements, and surely exceeds its value at
    the start.

    ``correction_law`` supplies each correction and observes each measurement (default
    :class:`PaperLaw` of ``tcp_T_tool_hat``, the paper's; ``targeting_core.adaptive.AdaptiveLaw``
    learns X̂ from the goal's moves). The stopping rule is the same for every law.
    """
    started = clock()
    history_mm: list[float] = []
    history_deg: list[float] = []
    moves = 0
    frames_total = 0
    last: list[Iteration] = []
    if correction_law is None:
        correction_law = PaperLaw(tcp_T_tool_hat)

    def outcome(status: Status, message: str) -> Outcome:
        final = last[-1] if last else None
        estimate = getattr(correction_law, "tcp_T_tool_hat", None)
        return Outcome(status, message, moves,
                       history_mm[-1] if history_mm else math.nan,
                       history_deg[-1] if history_deg else math.nan,
                       history_mm, history_deg, clock() - started,
                       final.bounds.translation_upper_mm if final else math.nan,
                       final.bounds.rotation_upper_deg if final else math.nan,
                       config.confidence, final.samples if final else 0, frames_total, correction_law.law,
                       float(correction_law.calibration_correction_deg),
                       None if estimate is None else np.array(estimate))

    try:
        config.validate()
        if not callable(loc_T_target):
            se3.validate_pose(loc_T_target, "target")
        se3.validate_pose(tcp_T_tool_hat, "calibration tcp_T_tool")
        divergence = _Divergence(config)
        for j in range(config.max_iterations + 1):
            if should_cancel is not None and should_cancel():
                raise TargetingAborted(Status.CANCELED, f"canceled before measurement {j}")
            decision = _decide(loc_T_target, config, measure)
            measurement, tool_T_target, bounds, base_T_tcp, _, samples, _ = decision
            frames_total += samples
            it = Iteration(j, measurement.loc_T_tool, tool_T_target, base_T_tcp, bounds.translation_mm,
                           bounds.rotation_deg, bounds, samples, measurement.covariance, started=clock(),
                           spread_mm=measurement.spread_mm)
            last[:] = [it]
            history_mm.append(it.translation_error_mm)
            history_deg.append(it.rotation_error_deg)
            correction_law.observe(it.loc_T_tool, base_T_tcp, it.covariance, divergence.grew(bounds))
            it.tcp_T_tool_hat = np.array(correction_law.tcp_T_tool_hat)
            stop = _stop(it, decision, moves, divergence, config, history_mm, history_deg)
            if stop is not None:
                _notify(on_iteration, it)
                return outcome(*stop)

            tcp_T_tcp_next = correction_law.correction(tool_T_target, config.gain)
            tcp_T_tcp_next, clamped = law.clamp_correction(
                tcp_T_tcp_next, config.max_correction_mm, config.max_correction_deg)
            it.clamped = bool(clamped)
            it.base_T_tcp_next = se3.normalize_pose(base_T_tcp @ tcp_T_tcp_next)
            _notify(on_iteration, it)
            if should_cancel is not None and should_cancel():
                raise TargetingAborted(Status.CANCELED, f"canceled after measurement {j}")
            move(it.base_T_tcp_next)
            moves += 1
        raise AssertionError("unreachable: the loop returns at j == max_iterations")
    except TargetingAborted as exc:
        return outcome(exc.status, exc.message)
    except se3.PoseError as exc:
        return outcome(Status.INVALID_GOAL, str(exc))


class _Divergence:
    """The normalised error ``max(t / tol_mm, r / tol_deg)``'s bounds per measurement, and for how
    many consecutive measurements it surely grew (its lower bound above the previous upper)."""

    def __init__(self, config: LoopConfig) -> None:
        self._config = config
        self.lower: list[float] = []
        self.upper: list[float] = []
        self.point: list[float] = []
        self.growing = 0

    def stalled(self) -> bool:
        """Whether the point error stopped shrinking: none of the last :data:`STALL_PATIENCE`
        measurements (each after a move) improved on the best before them by
        :data:`STALL_IMPROVEMENT`."""
        if len(self.point) <= STALL_PATIENCE:
            return False
        best_before = min(self.point[:-STALL_PATIENCE])
        return min(self.point[-STALL_PATIENCE:]) > (1.0 - STALL_IMPROVEMENT) * best_before

    def grew(self, bounds: ErrorBounds) -> bool:
        """Whether ``bounds`` surely exceed the last measurement's (before :meth:`add`)."""
        return bool(self.upper) and _normalised(bounds.translation_lower_mm, bounds.rotation_lower_deg,
                                                self._config) > self.upper[-1]

    def add(self, bounds: ErrorBounds) -> bool:
        """Record a measurement that did not converge; True when the goal diverged."""
        self.lower.append(_normalised(bounds.translation_lower_mm, bounds.rotation_lower_deg, self._config))
        self.upper.append(_normalised(bounds.translation_upper_mm, bounds.rotation_upper_deg, self._config))
        self.point.append(_normalised(bounds.translation_mm, bounds.rotation_deg, self._config))
        self.growing = self.growing + 1 if len(self.lower) > 1 and self.lower[-1] > self.upper[-2] else 0
        return self.growing >= self._config.divergence_window and self.lower[-1] > self.upper[0]


def _stop(it: Iteration, decision: _Decision, moves: int, divergence: _Divergence, config: LoopConfig,
          history_mm: list[float], history_deg: list[float]) -> tuple[Status, str] | None:
    """The status and message that end the goal at this measurement, or None to correct."""
    if decision.converged:
        return Status.CONVERGED, f"converged after {moves} corrective move(s): {_describe(it, config)}"
    stalled = divergence.stalled()
    if divergence.add(it.bounds):
        return (Status.DIVERGED,
                f"error grew beyond its confidence bounds for {divergence.growing} consecutive iterations "
                f"({history_mm[0]:.2f} -> {it.translation_error_mm:.2f} mm, "
                f"{history_deg[0]:.3f} -> {it.rotation_error_deg:.3f} deg)")
    if decision.floor is not None and stalled:
        return Status.UNCONFIRMED, _unconfirmed(it, decision.floor, moves, config)
    if it.index == config.max_iterations:
        return (Status.MAX_ITERATIONS,
                f"not within tolerance after {moves} corrective moves ({_describe(it, config)})")
    return None


def _unconfirmed(it: Iteration, floor: tuple[float, float], moves: int, config: LoopConfig) -> str:
    floor_mm, floor_deg = floor
    cannot = [f"{floor_mm:.3f} mm against {config.tolerance_mm:g} mm"] if floor_mm >= config.tolerance_mm else []
    cannot += [f"{floor_deg:.4f} deg against {config.tolerance_deg:g} deg"] if floor_deg >= config.tolerance_deg else []
    return (f"cannot confirm the tolerance at {config.confidence * 100:g} % confidence with this tracker: its stated "
            f"noise bounds even a zero error at {' and '.join(cannot)} with {config.max_samples} frames, and the "
            f"error stopped shrinking after {moves} corrective move(s) ({_describe(it, config)}); a tolerance "
            f"above those bounds, a lower confidence or a tracker with less drift would confirm it")


def _describe(it: Iteration, config: LoopConfig) -> str:
    b = it.bounds
    return (f"{b.translation_mm:.3f} mm (bound {b.translation_upper_mm:.3f}), {b.rotation_deg:.4f} deg "
            f"(bound {b.rotation_upper_deg:.4f}) at {config.confidence * 100:g} % confidence, {it.samples} frames")


def _notify(callback, it: Iteration) -> None:
    if callback is not None:
        callback(it)
