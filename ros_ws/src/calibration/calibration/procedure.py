"""The automatic calibration procedure, ROS-free: visit planned flange poses, sample at
each, solve AX = YB.

Like :func:`targeting_core.loop.run_targeting`, :func:`auto_calibrate` owns the decisions —
the poses to visit (:func:`calibration.planning.plan_poses`), which poses are skipped and
why, the solver call, the outcome — and reaches the world only through callables, so the
same code runs in the ``/calibration`` node (motions through MoveToPose, samples averaged
from the tracker streams once the robot is still) and in unit tests against
:class:`calibration.synthetic.SimulatedCell`:

* ``move(base_T_tcp)``: command the flange there and return once it stopped; raise
  :class:`MotionFailed` saying why when the pose was not reached (refused, timed out);
* ``sample() -> storage.Sample``: one sample at the current pose, ``A_i = drf_T_tool``
  averaged over tracker frames and ``B_i = base_T_tcp`` as the robot reports it; raise
  :class:`calibration.sampling.SamplingError` saying why when there is none (a DRF not
  visible, the robot moving, too few frames);
* ``should_cancel() -> bool``, checked before each pose; ``move`` and ``sample`` may also
  raise :class:`Canceled` while they wait;
* ``on_progress(Progress)``: one call per step, the action's feedback.

Each sample i gives ``drf_T_tool_i = drf_T_base @ base_T_tcp_i @ tcp_T_tool`` (the paper's
AX = YB with X = ``tcp_T_tool``, Y = ``drf_T_base``); :func:`solve` finds X and Y from all
samples (:func:`calibration.solvers.calibrate`). Lengths are metres unless named ``_mm``.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable

import numpy as np

from calibration import planning, sampling, solvers, storage
from targeting_core import contract

__all__ = ["Canceled", "MotionFailed", "Outcome", "ProcedureConfig", "Progress", "Skip",
           "SolverOptions", "Status", "auto_calibrate", "solve"]

REPORTED_SKIPS = 5
"""Skipped poses named in an outcome's message (all are in :attr:`Outcome.skipped`)."""


class MotionFailed(Exception):
    """``move`` did not reach the pose; the message says why."""


class Canceled(Exception):
    """Raised by ``move`` or ``sample`` when the procedure was canceled while they waited."""


class Status(enum.Enum):
    """How a procedure ended."""

    SUCCEEDED = "succeeded"
    INVALID_GOAL = "invalid goal"
    FAILED = "failed"             # the samples did not determine X and Y
    CANCELED = "canceled"


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """How samples are solved (the ``/calibration`` node's solver parameters)."""

    noise: solvers.NoiseModel = solvers.NoiseModel()
    robust_loss: str | None = None          # None, "huber" or "cauchy" ("refined" only)
    reject_outliers: bool = True
    outlier_threshold: float = 5.0
    estimate_noise: bool = True             # "refined" estimates the noise model from the residuals


def solve(samples: list[storage.Sample], method: str,
          options: SolverOptions = SolverOptions()) -> solvers.CalibrationResult:
    """X and Y from ``samples`` by ``method``; CalibrationError when they do not determine them."""
    return solvers.calibrate(
        np.array([s.drf_T_tool for s in samples]).reshape(-1, 4, 4),
        np.array([s.base_T_tcp for s in samples]).reshape(-1, 4, 4),
        method=method, noise=options.noise, robust_loss=options.robust_loss or None,
        reject_outliers=options.reject_outliers, outlier_threshold=options.outlier_threshold,
        estimate_noise=options.estimate_noise)


@dataclasses.dataclass(frozen=True)
class ProcedureConfig:
    """The pose plan, the solver and whether to return to the start pose."""

    pose_count: int = 20
    rotation_range_deg: float = 25.0
    translation_range_mm: float = 100.0
    seed: int = 1
    method: str = "refined"
    workspace: planning.Workspace = planning.Workspace()
    return_to_start: bool = True
    solver: SolverOptions = SolverOptions()

    def for_goal(self, pose_count: int = 0, rotation_range_deg: float = 0.0,
                 translation_range_mm: float = 0.0, seed: int = 0, method: str = "") -> ProcedureConfig:
        """This config with an AutoCalibrate goal's fields, where 0 or empty keeps the value here."""
        return dataclasses.replace(
            self, pose_count=int(pose_count) or self.pose_count,
            rotation_range_deg=float(rotation_range_deg) or self.rotation_range_deg,
            translation_range_mm=float(translation_range_mm) or self.translation_range_mm,
            seed=int(seed) or self.seed, method=method.strip() or self.method)


@dataclasses.dataclass(frozen=True)
class Progress:
    """One step; the fields of the AutoCalibrate feedback. ``state`` is one of "moving",
    "sampling", "sampled", "skipped" or "computing"."""

    pose_index: int
    poses_planned: int
    poses_sampled: int
    poses_skipped: int
    state: str
    message: str = ""


@dataclasses.dataclass(frozen=True)
class Skip:
    """A planned pose that gave no sample, and why."""

    index: int
    reason: str

    def __str__(self) -> str:
        return f"pose {self.index}: {self.reason}"


@dataclasses.dataclass
class Outcome:
    """The end of a procedure: the samples taken (in visiting order), the poses skipped, and
    the solution when there is one."""

    status: Status
    message: str
    poses_planned: int = 0
    samples: list[storage.Sample] = dataclasses.field(default_factory=list)
    skipped: list[Skip] = dataclasses.field(default_factory=list)
    result: solvers.CalibrationResult | None = None
    return_problem: str = ""
    """Why the final move back to the start pose failed ('' when it did not)."""

    @property
    def succeeded(self) -> bool:
        return self.status == Status.SUCCEEDED


def _skipped_text(skipped: list[Skip], prefix: str) -> str:
    return f"{prefix}{'; '.join(str(s) for s in skipped[:REPORTED_SKIPS])}" if skipped else ""


def _plan(base_T_tcp_start: np.ndarray | None, config: ProcedureConfig) -> tuple[np.ndarray, list[str]]:
    """The poses to visit, or (nothing and) why the goal allows no plan."""
    problems = []
    if config.method.lower() not in solvers.METHODS:
        problems.append(f"unknown method '{config.method}' (choose {', '.join(solvers.METHODS)})")
    if config.pose_count > solvers.MAX_SAMPLES:
        problems.append(f"pose_count {config.pose_count}: a calibration takes at most {solvers.MAX_SAMPLES} samples")
    if base_T_tcp_start is None:
        problems.append(f"no recent {contract.LWR_TCP_POSE}: is lwr_sim running?")
    if problems:
        return np.empty((0, 4, 4)), problems
    try:
        return planning.plan_poses(base_T_tcp_start, config.pose_count, config.rotation_range_deg,
                                   config.translation_range_mm, config.seed, config.workspace), []
    except ValueError as exc:           # se3.PoseError included: a malformed start pose
        return np.empty((0, 4, 4)), [str(exc)]


@dataclasses.dataclass
class _Visits:
    """The visits of one procedure: the outcome they fill and the progress they report."""

    outcome: Outcome
    on_progress: Callable[[Progress], None] | None

    def progress(self, index: int, state: str, message: str = "") -> None:
        if self.on_progress is not None:
            o = self.outcome
            self.on_progress(Progress(index, o.poses_planned, len(o.samples), len(o.skipped), state, message))

    def skip(self, index: int, reason: str) -> None:
        self.outcome.skipped.append(Skip(index, reason))
        self.progress(index, "skipped", reason)

    def visit(self, index: int, base_T_tcp: np.ndarray, move: Callable[[np.ndarray], None],
              sample: Callable[[], storage.Sample]) -> None:
        """Move to pose ``index`` (the first one without a motion) and sample there, or skip it."""
        if index > 0:
            self.progress(index, "moving")
            try:
                move(base_T_tcp)
            except MotionFailed as exc:
                self.skip(index, str(exc))
                return
        self.progress(index, "sampling")
        try:
            taken = sample()
        except sampling.SamplingError as exc:
            self.skip(index, str(exc))
            return
        self.outcome.samples.append(taken)
        self.progress(index, "sampled", f"tool spread {taken.tool_spread_mm:.3f} mm")


def _solved(outcome: Outcome, config: ProcedureConfig) -> Outcome:
    """``outcome`` with the solution of its samples, or why there is none."""
    samples, skipped = outcome.samples, outcome.skipped
    try:
        outcome.result = solve(samples, config.method, config.solver)
    except solvers.CalibrationError as exc:
        outcome.message = (f"calibration failed with {len(samples)} samples ({len(skipped)} poses skipped): "
                           f"{exc}" + _skipped_text(skipped, "; skipped: "))
        return outcome
    outcome.status = Status.SUCCEEDED
    outcome.message = outcome.result.summary() + _skipped_text(skipped, f"; {len(skipped)} skipped: ")
    return outcome


def auto_calibrate(base_T_tcp_start: np.ndarray | None, config: ProcedureConfig,
                   move: Callable[[np.ndarray], None],
                   sample: Callable[[], storage.Sample],
                   should_cancel: Callable[[], bool] | None = None,
                   on_progress: Callable[[Progress], None] | None = None) -> Outcome:
    """Plan ``config.pose_count`` poses around ``base_T_tcp_start`` (the flange now; None when
    unknown), sample each, solve; never raises for a goal's failure.

    The first pose is the start pose itself, sampled without a motion. A pose the robot does
    not reach, or where no sample can be taken, is skipped with its reason and the procedure
    goes on; the solver decides whether the remaining samples determine X and Y. With
    ``config.return_to_start`` the robot goes back to the start pose before solving.
    """
    plan, problems = _plan(base_T_tcp_start, config)
    if problems:
        return Outcome(Status.INVALID_GOAL, "invalid goal: " + "; ".join(problems))
    visits = _Visits(Outcome(Status.FAILED, "", poses_planned=len(plan)), on_progress)
    try:
        for index, base_T_tcp in enumerate(plan):
            if should_cancel is not None and should_cancel():
                raise Canceled()
            visits.visit(index, base_T_tcp, move, sample)
        if config.return_to_start and len(plan) > 1:
            try:
                move(plan[0])
            except MotionFailed as exc:
                visits.outcome.return_problem = str(exc)
    except Canceled:
        visits.outcome.status, visits.outcome.message = Status.CANCELED, "canceled"
        return visits.outcome
    visits.progress(len(plan) - 1, "computing")
    return _solved(visits.outcome, config)
