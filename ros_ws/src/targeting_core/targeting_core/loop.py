"""The iterative targeting loop (Comparetti et al. 2014, eqs. 3-6), ROS-free.

The loop owns the decisions — residual, tolerance test, correction, clamping, divergence,
the terminal status — and talks to the world only through two callables, so the same code
runs in the ``/targeting`` node (measure = average fresh tracker poses, move = MoveToPose)
and in unit tests against a simulated robot and tracker:

* ``measure() -> (loc_T_tool, base_T_tcp)``: the tool as the tracker sees it after the robot
  settled, and the flange pose the robot reports at that moment;
* ``move(base_T_tcp_next)``: command the robot and return once it stopped.

Either may raise :class:`TargetingAborted` with a status (tool not visible, robot failed,
canceled); the loop turns that into the outcome. Lengths are metres inside the loop.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional

import numpy as np

from targeting_core import contract, law, se3
from targeting_core.contract import Status


class TargetingAborted(Exception):
    """Raised by ``measure``/``move`` (or the loop) to end the goal with ``status``."""

    def __init__(self, status: Status, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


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

    def validate(self) -> None:
        """Raise TargetingAborted(INVALID_GOAL) naming the first bad value."""
        checks = [
            (math.isfinite(self.tolerance_mm) and self.tolerance_mm > 0, f"translation tolerance must be > 0 mm, got {self.tolerance_mm}"),
            (math.isfinite(self.tolerance_deg) and self.tolerance_deg > 0, f"rotation tolerance must be > 0 deg, got {self.tolerance_deg}"),
            (math.isfinite(self.gain) and 0.0 < self.gain <= 1.0, f"gain must be in (0, 1], got {self.gain}"),
            (self.max_iterations >= 1, f"max_iterations must be >= 1, got {self.max_iterations}"),
            (self.max_correction_mm > 0 and self.max_correction_deg > 0, "correction limits must be > 0"),
            (self.divergence_window >= 1, f"divergence_window must be >= 1, got {self.divergence_window}"),
        ]
        for ok, message in checks:
            if not ok:
                raise TargetingAborted(Status.INVALID_GOAL, message)


def config_from_goal(translation_tolerance_mm: float, rotation_tolerance_deg: float,
                     max_iterations: int, gain: float, **limits) -> LoopConfig:
    """LoopConfig from the action goal's fields, where 0 means the default (DESIGN.md §4)."""
    config = LoopConfig(
        tolerance_mm=translation_tolerance_mm if translation_tolerance_mm != 0 else contract.TOLERANCE_MM,
        tolerance_deg=rotation_tolerance_deg if rotation_tolerance_deg != 0 else contract.TOLERANCE_DEG,
        max_iterations=int(max_iterations) if max_iterations != 0 else contract.MAX_ITERATIONS,
        gain=gain if gain != 0 else contract.GAIN, **limits)
    config.validate()
    return config


@dataclasses.dataclass
class Iteration:
    """One measurement j and the correction commanded after it (if any)."""

    index: int
    loc_T_tool: np.ndarray
    tool_T_target: np.ndarray
    base_T_tcp: np.ndarray
    translation_error_mm: float
    rotation_error_deg: float
    base_T_tcp_next: Optional[np.ndarray] = None
    clamped: bool = False
    started: float = 0.0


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


def _normalised_error(it: Iteration, config: LoopConfig) -> float:
    return max(it.translation_error_mm / config.tolerance_mm, it.rotation_error_deg / config.tolerance_deg)


def run_targeting(loc_T_target: np.ndarray, tcp_T_tool_hat: np.ndarray, config: LoopConfig,
                  measure: Callable[[], tuple[np.ndarray, np.ndarray]],
                  move: Callable[[np.ndarray], None],
                  on_iteration: Callable[[Iteration], None] | None = None,
                  should_cancel: Callable[[], bool] | None = None,
                  clock: Callable[[], float] = time.monotonic) -> Outcome:
    """Measure, correct, repeat until within tolerance; never raises for a goal's failure.

    ``on_iteration`` sees every measurement once its correction is decided (feedback).
    Divergence: the normalised error ``max(t / tol_mm, r / tol_deg)`` grew for
    ``divergence_window`` consecutive measurements and exceeds its value at the start.
    """
    started = clock()
    history_mm: list[float] = []
    history_deg: list[float] = []
    moves = 0

    def outcome(status: Status, message: str) -> Outcome:
        return Outcome(status, message, moves,
                       history_mm[-1] if history_mm else math.nan,
                       history_deg[-1] if history_deg else math.nan,
                       history_mm, history_deg, clock() - started)

    try:
        config.validate()
        se3.validate_pose(loc_T_target, "target")
        se3.validate_pose(tcp_T_tool_hat, "calibration tcp_T_tool")
        errors: list[float] = []
        growing = 0
        for j in range(config.max_iterations + 1):
            if should_cancel is not None and should_cancel():
                raise TargetingAborted(Status.CANCELED, f"canceled before measurement {j}")
            loc_T_tool, base_T_tcp = measure()
            tool_T_target = se3.inverse(loc_T_tool) @ loc_T_target
            error_mm, error_deg = se3.distance_mm_deg(tool_T_target)
            it = Iteration(j, loc_T_tool, tool_T_target, base_T_tcp,
                           float(error_mm), float(error_deg), started=clock())
            history_mm.append(it.translation_error_mm)
            history_deg.append(it.rotation_error_deg)

            if law.within_tolerance(tool_T_target, config.tolerance_mm, config.tolerance_deg):
                _notify(on_iteration, it)
                return outcome(Status.CONVERGED,
                               f"converged after {moves} corrective move(s): "
                               f"{it.translation_error_mm:.3f} mm, {it.rotation_error_deg:.4f} deg")
            errors.append(_normalised_error(it, config))
            growing = growing + 1 if len(errors) > 1 and errors[-1] > errors[-2] else 0
            if growing >= config.divergence_window and errors[-1] > errors[0]:
                _notify(on_iteration, it)
                return outcome(Status.DIVERGED,
                               f"error grew for {growing} consecutive iterations "
                               f"({history_mm[0]:.2f} -> {it.translation_error_mm:.2f} mm, "
                               f"{history_deg[0]:.3f} -> {it.rotation_error_deg:.3f} deg)")
            if j == config.max_iterations:
                _notify(on_iteration, it)
                return outcome(Status.MAX_ITERATIONS,
                               f"not within tolerance after {moves} corrective moves "
                               f"({it.translation_error_mm:.3f} mm, {it.rotation_error_deg:.4f} deg)")

            tcp_T_tcp_next = law.correction(tcp_T_tool_hat, tool_T_target, config.gain)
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


def _notify(callback, it: Iteration) -> None:
    if callback is not None:
        callback(it)
