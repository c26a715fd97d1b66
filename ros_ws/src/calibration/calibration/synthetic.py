"""Synthetic AX = YB calibration data for tests and benchmarks (numpy only, no ROS).

A robot cell like the design's: the flange around (0.55, 0, 0.45) m pointing down, a
tracker about 2 m in front looking at it, a base DRF on the robot base and a tool DRF on the
flange, both facing the tracker. Tracker noise is applied where a marker-fitting tracker makes
it, in each DRF's own (body) frame: ``loc_T_drf_measured = loc_T_drf @ exp(noise)``.
:func:`make_dataset` draws a whole sample set at once; :class:`SimulatedCell` is a cell that
:func:`calibration.procedure.auto_calibrate` drives pose by pose.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from calibration import planning, procedure, sampling, solvers, storage
from targeting_core import se3

__all__ = ["Problem", "SimulatedCell", "SyntheticDataset", "default_cell", "lever_arm_problem", "look_at",
           "make_dataset", "saved_calibration"]

READY_POSITION_M = np.array([0.55, 0.0, 0.45])
"""Flange position at the robot's ready pose in lwr_base [m]."""


def look_at(position: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0),
            z_towards_target: bool = True) -> np.ndarray:
    """Pose at ``position`` whose z axis points at ``target`` (or away from it)."""
    z_axis = np.asarray(target, float) - np.asarray(position, float)
    z_axis /= np.linalg.norm(z_axis)
    if not z_towards_target:
        z_axis = -z_axis
    x_axis = np.cross(up, z_axis)
    if np.linalg.norm(x_axis) < 1e-6:
        x_axis = np.cross([1.0, 0.0, 0.0], z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return se3.make_pose(np.stack([x_axis, y_axis, z_axis], axis=1), position)


def default_cell(tracker_distance_m: float = 2.0) -> dict[str, np.ndarray]:
    """True poses of the cell: ``base_T_loc``, ``drf_T_base`` (Y), ``tcp_T_tool`` (X) and the
    ready flange pose ``base_T_tcp_ready``."""
    base_T_tcp_ready = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], math.pi), READY_POSITION_M)
    tracker_position = np.array([READY_POSITION_M[0] + tracker_distance_m, 0.0, 1.0])
    base_T_loc = look_at(tracker_position, READY_POSITION_M)          # z = viewing axis
    base_T_drf = look_at(np.array([0.12, 0.18, 0.05]), tracker_position)  # normal faces tracker
    tcp_position_tool = np.array([0.10, 0.0, 0.03])
    base_position_tool = se3.transform_points(base_T_tcp_ready, tcp_position_tool[None])[0]
    base_T_tool = look_at(base_position_tool, tracker_position)
    tcp_T_tool = se3.inverse(base_T_tcp_ready) @ base_T_tool
    return {"base_T_loc": base_T_loc, "drf_T_base": se3.inverse(base_T_drf),
            "tcp_T_tool": tcp_T_tool, "base_T_tcp_ready": base_T_tcp_ready}


@dataclasses.dataclass
class SyntheticDataset:
    """Measured samples and the truth they came from (metres)."""

    drf_T_tool: np.ndarray       # (n, 4, 4) measured A_i
    base_T_tcp: np.ndarray       # (n, 4, 4) reported B_i
    loc_T_drf: np.ndarray        # (n, 4, 4) measured
    loc_T_tool: np.ndarray       # (n, 4, 4) measured
    tcp_T_tool: np.ndarray       # true X
    drf_T_base: np.ndarray       # true Y
    base_T_tcp_true: np.ndarray  # (n, 4, 4)
    outliers: list[int]          # indices given a gross error


def _body_noise(rng: np.random.Generator, n: int, translation_mm: float, rotation_deg: float) -> np.ndarray:
    twist = np.concatenate([rng.normal(0.0, translation_mm * 1e-3, (n, 3)),
                            rng.normal(0.0, math.radians(rotation_deg), (n, 3))], axis=1)
    return se3.se3_exp(twist)


def make_dataset(seed: int | np.random.Generator = 0, n_poses: int = 20,
                 rotation_range_deg: float = 45.0, translation_range_mm: float = 200.0,
                 tracker_translation_noise_mm: float = 0.15, tracker_rotation_noise_deg: float = 0.05,
                 robot_translation_noise_mm: float = 0.0, robot_rotation_noise_deg: float = 0.0,
                 tracker_distance_m: float = 2.0, outlier_count: int = 0,
                 outlier_error_mm: float = 5.0, cell: dict | None = None) -> SyntheticDataset:
    """Flange poses around the ready pose: rotations about random axes by angles uniform in
    ``+-rotation_range_deg``, translations uniform in ``+-translation_range_mm`` per axis.
    Noise is per-axis 1-sigma in body frames; ``outlier_count`` tool measurements get an
    extra ``outlier_error_mm`` displacement in a random direction."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cell = cell or default_cell(tracker_distance_m)
    axes = rng.normal(size=(n_poses, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(rng.uniform(-rotation_range_deg, rotation_range_deg, n_poses))
    offsets = rng.uniform(-translation_range_mm, translation_range_mm, (n_poses, 3)) * 1e-3
    ready = cell["base_T_tcp_ready"]
    base_T_tcp_true = se3.make_pose(ready[:3, :3] @ se3.so3_exp(axes * angles[:, None]),
                                    ready[:3, 3] + offsets)
    loc_T_base = se3.inverse(cell["base_T_loc"])
    loc_T_drf_true = loc_T_base @ se3.inverse(cell["drf_T_base"])
    loc_T_tool_true = loc_T_base @ base_T_tcp_true @ cell["tcp_T_tool"]
    loc_T_drf = np.broadcast_to(loc_T_drf_true, (n_poses, 4, 4)) @ _body_noise(
        rng, n_poses, tracker_translation_noise_mm, tracker_rotation_noise_deg)
    loc_T_tool = loc_T_tool_true @ _body_noise(rng, n_poses, tracker_translation_noise_mm,
                                               tracker_rotation_noise_deg)
    outliers = sorted(rng.choice(n_poses, size=outlier_count, replace=False).tolist()) if outlier_count else []
    for index in outliers:
        direction = rng.normal(size=3)
        loc_T_tool[index] = loc_T_tool[index] @ se3.translation_pose(
            direction / np.linalg.norm(direction) * outlier_error_mm * 1e-3)
    base_T_tcp = base_T_tcp_true @ _body_noise(rng, n_poses, robot_translation_noise_mm,
                                               robot_rotation_noise_deg)
    return SyntheticDataset(
        drf_T_tool=se3.inverse(loc_T_drf) @ loc_T_tool, base_T_tcp=base_T_tcp,
        loc_T_drf=loc_T_drf, loc_T_tool=loc_T_tool, tcp_T_tool=cell["tcp_T_tool"],
        drf_T_base=cell["drf_T_base"], base_T_tcp_true=base_T_tcp_true, outliers=outliers)


@dataclasses.dataclass
class Problem:
    """Measured samples and the true X, Y (the fields of synthetic.SyntheticDataset used here)."""

    drf_T_tool: np.ndarray
    base_T_tcp: np.ndarray
    tcp_T_tool: np.ndarray
    drf_T_base: np.ndarray


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def lever_arm_problem(seed: int, n_poses: int = 20, noise_mm: float = 0.15, noise_deg: float = 0.05) -> Problem:
    """The issue-24 problem: flange rotations up to 45 deg about random axes and +-0.2 m per
    axis about the ready pose; the base DRF up to 1.5 m from the robot base at a uniformly
    random orientation; X as the default cell's; noise on A_i = drf_T_tool only, ``noise_mm``
    per axis added to its translation in the DRF frame and ``noise_deg`` per axis rotated in
    the tool frame; B_i exact."""
    rng = np.random.default_rng(seed)
    cell = default_cell()
    axes = rng.normal(size=(n_poses, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(rng.uniform(-45.0, 45.0, n_poses))
    ready = cell["base_T_tcp_ready"]
    base_T_tcp = se3.make_pose(ready[:3, :3] @ se3.so3_exp(axes * angles[:, None]),
                               ready[:3, 3] + rng.uniform(-0.2, 0.2, (n_poses, 3)))
    direction = rng.normal(size=3)
    base_T_drf = se3.make_pose(_random_rotation(rng), direction / np.linalg.norm(direction) * rng.uniform(0.0, 1.5))
    drf_T_base, tcp_T_tool = se3.inverse(base_T_drf), cell["tcp_T_tool"]
    exact = drf_T_base @ base_T_tcp @ tcp_T_tool
    rotation = exact[:, :3, :3] @ se3.so3_exp(rng.normal(0.0, math.radians(noise_deg), (n_poses, 3)))
    translation = exact[:, :3, 3] + rng.normal(0.0, noise_mm * 1e-3, (n_poses, 3))
    return Problem(se3.make_pose(rotation, translation), base_T_tcp, tcp_T_tool, drf_T_base)


class SimulatedCell:
    """A cell whose robot reaches every commanded pose exactly and reports it, watched by a
    noisy tracker: the ``move`` and ``sample`` of :func:`calibration.procedure.auto_calibrate`.

    ``reach_m``: poses whose flange is farther from the base origin are refused
    (MotionFailed). ``max_view_angle_deg``: the tool DRF is invisible (SamplingError) when its
    normal (z axis) turns more than this from the direction to the tracker. A sample averages
    ``frames`` tracker frames of per-frame body noise through
    :func:`calibration.sampling.average_sample`.
    """

    def __init__(self, seed: int | np.random.Generator = 0, cell: dict | None = None, frames: int = 20,
                 frame_noise_mm: float = 0.5, frame_noise_deg: float = 0.2,
                 reach_m: float = math.inf, max_view_angle_deg: float = 180.0) -> None:
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.cell = cell or default_cell()
        self.frames, self.frame_noise_mm, self.frame_noise_deg = frames, frame_noise_mm, frame_noise_deg
        self.reach_m, self.max_view_angle_deg = reach_m, max_view_angle_deg
        self.base_T_tcp = self.cell["base_T_tcp_ready"].copy()
        self.moves: list[np.ndarray] = []
        """Every pose reached, in order."""
        self.sampled: list[np.ndarray] = []
        """The flange pose of every sample taken, in order."""
        self._clock = 0.0

    @property
    def tcp_T_tool(self) -> np.ndarray:
        """True X."""
        return self.cell["tcp_T_tool"]

    @property
    def drf_T_base(self) -> np.ndarray:
        """True Y."""
        return self.cell["drf_T_base"]

    def move(self, base_T_tcp: np.ndarray) -> None:
        distance_m = float(np.linalg.norm(base_T_tcp[:3, 3]))
        if distance_m > self.reach_m:
            raise procedure.MotionFailed(f"out of reach ({distance_m:.3f} m from the base)")
        self.base_T_tcp = np.array(base_T_tcp, dtype=float)
        self.moves.append(self.base_T_tcp)

    def view_angle_deg(self) -> float:
        """Angle between the tool DRF's normal and the direction to the tracker [deg]."""
        base_T_tool = self.base_T_tcp @ self.tcp_T_tool
        to_tracker = self.cell["base_T_loc"][:3, 3] - base_T_tool[:3, 3]
        cosine = base_T_tool[:3, 2] @ to_tracker / np.linalg.norm(to_tracker)
        return math.degrees(math.acos(float(np.clip(cosine, -1.0, 1.0))))

    def sample(self) -> storage.Sample:
        angle_deg = self.view_angle_deg()
        if angle_deg > self.max_view_angle_deg:
            raise sampling.SamplingError(f"tool DRF not visible (facing {angle_deg:.1f} deg away from the tracker)")
        loc_T_base = se3.inverse(self.cell["base_T_loc"])
        loc_T_drf = loc_T_base @ se3.inverse(self.drf_T_base)
        loc_T_tool = loc_T_base @ self.base_T_tcp @ self.tcp_T_tool
        stamps = self._clock + 0.01 * np.arange(self.frames)
        self._clock += 1.0
        drf = list(zip(stamps, self._frames_of(loc_T_drf), strict=True))
        tool = list(zip(stamps, self._frames_of(loc_T_tool), strict=True))
        taken = sampling.average_sample(drf, tool, [(stamps[0] - 0.005, self.base_T_tcp)], self.frames)
        self.sampled.append(self.base_T_tcp)
        return taken

    def _frames_of(self, loc_T_x: np.ndarray) -> np.ndarray:
        return loc_T_x @ _body_noise(self.rng, self.frames, self.frame_noise_mm, self.frame_noise_deg)


def saved_calibration(path: str | pathlib.Path, sample_count: int, seed: int,
                      method: str = "shah") -> tuple[pathlib.Path, solvers.CalibrationResult]:
    """A calibration file as the node saves it, and the result in it: ``sample_count`` samples
    of a :class:`SimulatedCell` (``seed``) at the planned poses, solved by ``method``."""
    cell = SimulatedCell(seed)
    samples = []
    for base_T_tcp in planning.plan_poses(cell.base_T_tcp, sample_count, seed=seed):
        cell.move(base_T_tcp)
        samples.append(cell.sample())
    result = procedure.solve(samples, method)
    return storage.save(path, storage.StoredCalibration.from_result(result, 1.0e9), samples), result
