"""A simulated cell for the loop's Monte-Carlo tests and benchmarks (ROS-free).

An inaccurate robot (a fixed flange error, per-motion repeatability scatter) holds the tool;
a tracker sees it through the true hand-eye transform, one frame at a time, with a per-frame
pose noise of covariance ``frame_covariance`` of which ``correlated_fraction`` is an AR(1)
process of ``correlation_time_s`` (drift that averaging a short window does not remove).
It knows the truth, so a test judges the loop's claim against it, never against what the
loop measured. :class:`ReferencedCell` adds a patient DRF, the base DRF and a camera that can be
bumped (targets held in a DRF frame, REFERENCE_MOVED). The marker-level tracker model is
:mod:`tracker_sim.optotrak`; this one works on the pose directly, fast enough for 10,000 goals.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.signal

from targeting_core import se3
from targeting_core.contract import Status
from targeting_core.loop import LoopConfig, TargetingAborted, ToolFrames, run_targeting
from targeting_core.measurement import FrameNoise
from targeting_core.reference import ReferenceWatch

CERTUS_TOOL_FRAME_SIGMA = (0.05e-3, 0.05e-3, 0.075e-3, math.radians(0.13), math.radians(0.134), math.radians(0.0625))
"""Per-frame 1-σ of the default scene's tool pose, (v [m], ω [rad]) in the tool frame, as
:func:`tracker_sim.optotrak.predicted_pose_covariance` gives it at the ready pose."""


class SimulatedCell:
    """Robot, tool and tracker of one cell, seeded; see the module docstring."""

    def __init__(self, seed: int = 0, frame_sigma=CERTUS_TOOL_FRAME_SIGMA, frame_period_s: float = 0.01,
                 correlation_time_s: float = 0.0, correlated_fraction: float = 0.0,
                 robot_error_mm: float = 1.0, robot_error_deg: float = 1.0, repeatability_mm: float = 0.0,
                 report_noise: bool = True) -> None:
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.loc_T_base = se3.make_pose(se3.axis_angle_rotation([0.2, 1.0, 0.1], 2.5), [0.3, -0.1, 2.0])
        self.tcp_T_tool = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.3], 0.7), [0.0, 0.05, 0.1])
        self.tcp_T_tcp_true = se3.make_pose(
            se3.axis_angle_rotation(rng.normal(size=3), math.radians(robot_error_deg)),
            rng.normal(size=3) / math.sqrt(3) * robot_error_mm * 1e-3)
        self.base_T_tcp = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], math.pi), [0.55, 0.0, 0.45])
        self.repeatability_mm = repeatability_mm
        self.scatter = np.eye(4)
        self.noise = FrameNoise(np.diag(np.square(frame_sigma)), frame_period_s, correlation_time_s,
                                correlated_fraction)
        self.report_noise = report_noise
        self._chol = np.linalg.cholesky(self.noise.frame_covariance + 1e-30 * np.eye(6))
        self._rho = math.exp(-frame_period_s / correlation_time_s) if correlation_time_s > 0 else 0.0
        self._drift = self._chol @ rng.normal(size=6) * math.sqrt(correlated_fraction)
        self.moves: list[np.ndarray] = []
        self.frames_taken = 0

    def loc_T_tool_true(self) -> np.ndarray:
        return self.loc_T_base @ self.base_T_tcp @ self.tcp_T_tcp_true @ self.scatter @ self.tcp_T_tool

    def _frame_noise(self, count: int) -> np.ndarray:
        """``count`` consecutive noise twists: white part plus the AR(1) drift."""
        fraction = self.noise.correlated_fraction
        white = (self.rng.normal(size=(count, 6)) @ self._chol.T) * math.sqrt(1.0 - fraction)
        if fraction == 0.0:
            return white
        innovation = (self.rng.normal(size=(count, 6)) @ self._chol.T) * math.sqrt(
            max(1.0 - self._rho ** 2, 0.0) * fraction)
        drift = scipy.signal.lfilter([1.0], [1.0, -self._rho], innovation, axis=0,
                                     zi=self._rho * self._drift[None, :])[0]
        self._drift = drift[-1]
        return white + drift

    def measure(self, count: int, fresh: bool) -> ToolFrames:
        """The loop's ``measure``: ``count`` frames of the tool as the tracker sees it."""
        del fresh  # frames are consecutive either way; the drift runs on between measurements
        self.frames_taken += count
        frames = self.loc_T_tool_true() @ se3.se3_exp(self._frame_noise(count))
        return ToolFrames(frames, self.base_T_tcp.copy(), self.noise if self.report_noise else None)

    def move(self, base_T_tcp_next: np.ndarray) -> None:
        """The loop's ``move``: the robot goes there, off by its error and a fresh scatter."""
        self.moves.append(base_T_tcp_next)
        self.base_T_tcp = base_T_tcp_next
        if self.repeatability_mm > 0:
            self.scatter = se3.make_pose(np.eye(3), self.rng.normal(size=3) * self.repeatability_mm / 3 * 1e-3)

    def target_near_start(self, mm: float = 20.0, deg: float = 5.0, axis=(0.3, -0.5, 1.0)) -> np.ndarray:
        offset = se3.make_pose(se3.axis_angle_rotation(axis, math.radians(deg)), [mm * 1e-3, -mm * 5e-4, 0.0])
        return self.loc_T_tool_true() @ offset

    def true_error(self, loc_T_target: np.ndarray) -> tuple[float, float]:
        """The true (mm, deg) distance of the tool from the target."""
        error_mm, error_deg = se3.distance_mm_deg(self.loc_T_tool_true(), loc_T_target)
        return float(error_mm), float(error_deg)


class StopTrials(NamedTuple):
    """What :func:`stop_trials` counted."""

    stops: int
    """Trials that ended CONVERGED."""
    false: int
    """Stops whose true error was outside a tolerance."""
    frames: list[int]
    """Frames of each stop's measurement."""


def _stop_once(_base_T_tcp) -> None:
    raise TargetingAborted(Status.CANCELED, "one measurement per trial")


def stop_trials(count: int, config: LoopConfig, seed: int, **cell_options) -> StopTrials:
    """The stopping rule's decisions against the truth, one measurement per trial.

    Each trial places the tool of one cell (``cell_options`` for :class:`SimulatedCell`) at a
    random true error from a target — rotation up to 1.2x the tolerance, translation up to
    0.5x, random axes: mostly near the tolerance, where a false claim is likeliest — and lets
    the loop take one measurement. A CONVERGED is a stop; it is false when the true error is
    outside a tolerance. The rule claims at most ``1 - confidence`` of its stops are false.
    """
    rng = np.random.default_rng(seed)
    cell = SimulatedCell(seed=seed, **cell_options)
    start = cell.base_T_tcp.copy()
    stops = false = 0
    frames = []
    for _ in range(count):
        cell.base_T_tcp = start  # the drift of a correlated tracker runs on from trial to trial
        angle = math.radians(config.tolerance_deg) * 1.2 * rng.uniform()
        offset = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), angle),
                               rng.normal(size=3) / math.sqrt(3) * 0.5 * config.tolerance_mm * 1e-3)
        target = cell.loc_T_tool_true() @ offset
        outcome = run_targeting(target, cell.tcp_T_tool, config, cell.measure, _stop_once)
        if outcome.status == Status.CONVERGED:
            stops += 1
            frames.append(outcome.samples)
            error_mm, error_deg = cell.true_error(target)
            false += error_mm >= config.tolerance_mm or error_deg >= config.tolerance_deg
        elif outcome.status != Status.CANCELED:
            raise RuntimeError(f"trial ended {outcome.status.name}: {outcome.message}")
    return StopTrials(stops, false, frames)


BUMP_MM, BUMP_DEG = 3.0, 0.5
"""A knocked camera: small enough to keep everything in view, far beyond the tolerances."""


class ReferencedCell(SimulatedCell):
    """The shared cell plus a patient DRF and the base DRF, measured in the same tracker frames
    as the tool (the same noise model), and a camera that :meth:`bump` moves in the world."""

    def __init__(self, seed: int = 0, reference_sigma=CERTUS_TOOL_FRAME_SIGMA, bump_after_moves: int = 0,
                 **options) -> None:
        super().__init__(seed=seed, **options)
        self.loc_T_patient = se3.make_pose(se3.axis_angle_rotation([0.1, -1.0, 0.3], 2.9), [0.15, 0.05, 1.9])
        self.base_T_drf = se3.make_pose(se3.axis_angle_rotation([0.0, 1.0, 0.0], 0.4), [0.16, -0.12, 0.06])
        self.reference_noise = FrameNoise(np.diag(np.square(reference_sigma)), self.noise.frame_period_s)
        self._reference_chol = np.linalg.cholesky(self.reference_noise.frame_covariance + 1e-30 * np.eye(6))
        self.bump_after_moves = bump_after_moves
        self.watch = ReferenceWatch("base_drf")
        self.base_drf_frames: list[np.ndarray] = []

    def noisy(self, loc_T_body: np.ndarray, count: int) -> np.ndarray:
        return loc_T_body @ se3.se3_exp(self.rng.normal(size=(count, 6)) @ self._reference_chol.T)

    def bump(self, mm: float = BUMP_MM, deg: float = BUMP_DEG) -> None:
        """The camera moves in the world: every pose in the localizer frame changes alike."""
        new_loc_T_loc = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, -0.2], math.radians(deg)),
                                      np.array([1.0, -0.5, 0.4]) / np.linalg.norm([1.0, -0.5, 0.4]) * mm * 1e-3)
        self.loc_T_base = new_loc_T_loc @ self.loc_T_base
        self.loc_T_patient = new_loc_T_loc @ self.loc_T_patient

    def move(self, base_T_tcp_next: np.ndarray) -> None:
        super().move(base_T_tcp_next)
        if len(self.moves) == self.bump_after_moves:
            self.bump()

    def measure_in_patient(self, count: int, fresh: bool) -> ToolFrames:
        """Tool frames paired with the patient DRF's frames of the same tracker frames."""
        taken = self.measure(count, fresh)
        return ToolFrames(taken.loc_T_tool, taken.base_T_tcp, taken.noise,
                          self.noisy(self.loc_T_patient, count), self.reference_noise)

    def measure_watched(self, count: int, fresh: bool) -> ToolFrames:
        """Tool frames in the localizer while the base DRF is watched, as ``/targeting`` does."""
        taken = self.measure(count, fresh)
        frames = self.noisy(self.loc_T_base @ self.base_T_drf, count)
        self.base_drf_frames = [frames] if fresh else [*self.base_drf_frames, frames]
        moved = self.watch.check(np.concatenate(self.base_drf_frames), self.reference_noise) if fresh else None
        if moved:
            raise TargetingAborted(Status.REFERENCE_MOVED, moved)
        return taken

    def true_error_in_patient(self, patient_T_target: np.ndarray) -> tuple[float, float]:
        error_mm, error_deg = se3.distance_mm_deg(se3.inverse(self.loc_T_patient) @ self.loc_T_tool_true(),
                                                  patient_T_target)
        return float(error_mm), float(error_deg)


__all__ = ["BUMP_DEG", "BUMP_MM", "CERTUS_TOOL_FRAME_SIGMA", "ReferencedCell", "SimulatedCell", "StopTrials",
           "stop_trials"]
