"""The guide on a planned line: 5-DoF geometry, line errors and their bounds, the roll choice,
the tool DRF's visibility margin and the tool definition file (ROS-free).

A keyhole trajectory is a line from an ``entry`` point on the skull to a ``target`` deep in the
brain. The tool carries a guide whose tip frame ``tip`` has its z axis along the guide
(``tool_T_tip``, the tool's manufacturer data, :func:`load_tool_definition`). Aligning the
guide means putting the tip's z axis on the line with the tip ``standoff_m`` before the entry;
the roll about the axis is free and is chosen to keep the tool in view (:func:`choose_roll`).

Units: metres and radians inside; the names of reported errors carry mm and deg.

Roll convention (:func:`tip_pose_on_line`, :func:`roll_of`): roll 0 puts the tip's x axis along
the component of a reference axis orthogonal to the line — the x axis of ``frame_T_reference``
(default: the line's own frame), or its y axis when the x axis is within
:data:`REFERENCE_PARALLEL_COS` of the line — and roll θ turns it by θ about the line direction
(right hand).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from scipy.special import chndtrix

from targeting_core import se3
from targeting_core.share_files import load_yaml_mapping, quote, share_file

__all__ = ["LineError", "Line", "LineErrors", "LineErrorBounds", "ViewVolume", "ToolDefinition",
           "REFERENCE_PARALLEL_COS", "tip_pose_on_line", "roll_of", "line_errors", "line_error_bounds",
           "choose_roll", "roll_candidates", "visibility_margin_deg", "load_tool_definition",
           "tool_definition_from_dict", "default_tool_path"]

REFERENCE_PARALLEL_COS = 0.9
"""A reference x axis with ``|cos|`` to the line above this is too close to it to define roll 0
well; the reference y axis is used instead (a fixed choice per line, so rolls stay comparable)."""

_MIN_DEPTH_M = 1e-4
_PACKAGE = "targeting_core"
_TOOL_RELATIVE = pathlib.Path("config") / "default_tool.yaml"


class LineError(ValueError):
    """A line, a tip pose, a covariance or a tool definition that cannot be used."""


# ------------------------------------------------------------------------------------ the line


@dataclasses.dataclass(frozen=True)
class Line:
    """A planned trajectory: ``entry`` and ``target`` points (3,) [m] in one frame and the tip's
    ``standoff_m`` before the entry along the line (>= 0)."""

    entry: np.ndarray
    target: np.ndarray
    standoff_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "entry", np.asarray(self.entry, dtype=float).reshape(-1))
        object.__setattr__(self, "target", np.asarray(self.target, dtype=float).reshape(-1))
        object.__setattr__(self, "standoff_m", float(self.standoff_m))

    def validate(self) -> Line:
        """Raise :class:`LineError` on NaN, entry == target (closer than 0.1 mm) or a negative
        standoff; return the line."""
        for name, point in (("entry", self.entry), ("target", self.target)):
            if point.shape != (3,):
                raise LineError(f"{name} must have 3 coordinates, got {point.shape[0]}")
            if not np.all(np.isfinite(point)):
                raise LineError(f"{name} contains NaN or infinite values: {point.tolist()}")
        if not math.isfinite(self.standoff_m) or self.standoff_m < 0.0:
            raise LineError(f"standoff must be finite and >= 0, got {self.standoff_m * 1e3:g} mm")
        if self.depth_m < _MIN_DEPTH_M:
            raise LineError(f"entry and target coincide (depth {self.depth_m * 1e3:.3f} mm): no line")
        return self

    @property
    def depth_m(self) -> float:
        """Distance from entry to target [m]."""
        return float(np.linalg.norm(self.target - self.entry))

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from entry to target."""
        return (self.target - self.entry) / self.depth_m

    @property
    def tip_position(self) -> np.ndarray:
        """Where the tip belongs: ``standoff_m`` before the entry, ``entry - standoff · direction``."""
        return self.entry - self.standoff_m * self.direction

    def transformed(self, a_T_frame: np.ndarray) -> Line:
        """The same line expressed in frame ``a`` (points mapped by ``a_T_frame``)."""
        return Line(_apply(a_T_frame, self.entry), _apply(a_T_frame, self.target),
                    self.standoff_m)


def _apply(a_T_b: np.ndarray, point_b: np.ndarray) -> np.ndarray:
    a_T_b = np.asarray(a_T_b, dtype=float)
    return a_T_b[:3, :3] @ point_b + a_T_b[:3, 3]


def _roll_basis(line: Line, frame_T_reference: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x0, y0, z)``: the roll-0 x axis, ``z × x0`` and the line direction (module docstring)."""
    z = line.direction
    rotation = np.eye(3) if frame_T_reference is None else np.asarray(frame_T_reference, dtype=float)[:3, :3]
    reference = rotation[:, 0] if abs(float(rotation[:, 0] @ z)) <= REFERENCE_PARALLEL_COS else rotation[:, 1]
    x0 = reference - (reference @ z) * z
    x0 /= np.linalg.norm(x0)
    return x0, np.cross(z, x0), z


def tip_pose_on_line(line: Line, roll_rad: float, frame_T_reference: np.ndarray | None = None) -> np.ndarray:
    """``frame_T_tip`` (4x4) on the line: origin at :attr:`Line.tip_position`, z along
    :attr:`Line.direction`, x turned by ``roll_rad`` from the roll-0 axis (module docstring)."""
    x0, y0, z = _roll_basis(line.validate(), frame_T_reference)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    x = c * x0 + s * y0
    return se3.make_pose(np.column_stack([x, np.cross(z, x), z]), line.tip_position)


def roll_of(frame_T_tip: np.ndarray, line: Line, frame_T_reference: np.ndarray | None = None) -> float:
    """The roll (rad, in (-π, π]) of a tip pose about the line, the inverse of
    :func:`tip_pose_on_line`: the angle from the roll-0 axis to the tip's x axis projected onto
    the plane orthogonal to the line (a tip off the line by a small angle keeps its roll)."""
    x0, y0, _ = _roll_basis(line.validate(), frame_T_reference)
    x = np.asarray(frame_T_tip, dtype=float)[:3, 0]
    return math.atan2(float(x @ y0), float(x @ x0))


# ---------------------------------------------------------------------------------- the errors


@dataclasses.dataclass(frozen=True)
class LineErrors:
    """Where the surgeon measures the alignment: ``entry_mm`` and ``target_mm`` (distances of the
    planned points from the guide's axis), ``angle_deg`` (guide axis vs. planned direction) and
    ``depth_mm`` (signed: the tip along the line from its planned place, + towards the target)."""

    entry_mm: float
    target_mm: float
    angle_deg: float
    depth_mm: float


def _in_tip(frame_T_tip: np.ndarray, line: Line) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The planned entry, target and direction in the tip frame, and the signed depth [m]."""
    frame_T_tip = np.asarray(frame_T_tip, dtype=float)
    if frame_T_tip.shape != (4, 4) or not np.all(np.isfinite(frame_T_tip)):
        raise LineError("tip pose must be a finite 4x4 matrix")
    line.validate()
    tip_T_frame = se3.inverse(frame_T_tip)
    entry = _apply(tip_T_frame, line.entry)
    target = _apply(tip_T_frame, line.target)
    direction = tip_T_frame[:3, :3] @ line.direction
    depth = float((frame_T_tip[:3, 3] - line.tip_position) @ line.direction)
    return entry, target, direction, depth


def line_errors(frame_T_tip: np.ndarray, line: Line) -> LineErrors:
    """The four line errors of a tip pose (:class:`LineErrors`); tip and line in one frame."""
    entry, target, direction, depth = _in_tip(frame_T_tip, line)
    angle = math.atan2(float(np.linalg.norm(direction[:2])), float(direction[2]))
    return LineErrors(float(np.linalg.norm(entry[:2])) * 1e3, float(np.linalg.norm(target[:2])) * 1e3,
                      math.degrees(angle), depth * 1e3)


@dataclasses.dataclass(frozen=True)
class LineErrorBounds:
    """The four errors, each with a lower and an upper confidence bound at ``1 - alpha``
    (each bound alone; the four upper bounds hold together with probability >= ``1 - 4 alpha``).
    The depth's bounds are those of ``|depth_mm|``; ``*_sigma_*`` the propagated standard
    deviations (the largest over the error's components). As in :mod:`targeting_core.measurement`
    the bounds are quantiles of the true error given the measured one: the upper bounds are
    conservative; a lower bound misses more often than ``alpha`` for a truth within about σ of
    zero, so it serves only to decide "surely out, correct now"."""

    errors: LineErrors
    entry_lower_mm: float
    entry_upper_mm: float
    target_lower_mm: float
    target_upper_mm: float
    angle_lower_deg: float
    angle_upper_deg: float
    depth_lower_mm: float
    depth_upper_mm: float
    entry_sigma_mm: float
    target_sigma_mm: float
    angle_sigma_deg: float
    depth_sigma_mm: float
    alpha: float

    def within(self, distance_tolerance_mm: float, angle_tolerance_deg: float, depth_tolerance_mm: float) -> bool:
        """Every upper bound inside its tolerance (entry and target share the distance one)."""
        return (self.entry_upper_mm < distance_tolerance_mm and self.target_upper_mm < distance_tolerance_mm
                and self.angle_upper_deg < angle_tolerance_deg and self.depth_upper_mm < depth_tolerance_mm)

    def outside(self, distance_tolerance_mm: float, angle_tolerance_deg: float, depth_tolerance_mm: float) -> bool:
        """Some lower bound at or beyond its tolerance: surely out."""
        return (self.entry_lower_mm >= distance_tolerance_mm or self.target_lower_mm >= distance_tolerance_mm
                or self.angle_lower_deg >= angle_tolerance_deg or self.depth_lower_mm >= depth_tolerance_mm)


def _chi_bounds(observed: float, sigma: float, dof: int, alpha: float) -> tuple[float, float]:
    """The ``alpha`` and ``1 - alpha`` quantiles of ‖x‖ for x ~ N(μ, σ² I_dof), ‖μ‖ = ``observed``
    (non-central chi with ``dof`` degrees of freedom; σ = 0 gives the observation)."""
    if sigma <= 0.0:
        return observed, observed
    nc = (observed / sigma) ** 2
    return (math.sqrt(float(chndtrix(alpha, dof, nc))) * sigma,
            math.sqrt(float(chndtrix(1.0 - alpha, dof, nc))) * sigma)


def _sigma(jacobian: np.ndarray, covariance: np.ndarray) -> float:
    return math.sqrt(max(float(np.linalg.eigvalsh(jacobian @ covariance @ jacobian.T)[-1]), 0.0))


def line_error_bounds(frame_T_tip: np.ndarray, tip_covariance: np.ndarray, line: Line,
                      alpha: float) -> LineErrorBounds:
    """Bounds of the four line errors of a measured tip pose whose error is a twist ε = (v, ω)
    in the tip frame with covariance ``tip_covariance`` (6x6, m and rad; the convention of
    :mod:`targeting_core.measurement`, true pose ``frame_T_tip @ exp(±ε)``).

    First order: a planned point p (tip frame) moves by ``-v + [p]× ω``, the planned direction d
    by ``[d]× ω``, the depth by the line direction's component of ``R v``. Entry and target errors
    are norms of the 2-D offsets (x, y) from the axis, the angle the norm of the 2-D tilt
    ``d[:2]`` (its sine, exact to 1e-7 relative below 0.05°); each covariance is replaced by the
    isotropic one of its largest eigenvalue (conservative) and the bounds are non-central chi
    quantiles (2 degrees of freedom; the depth's: 1). Approximate where the errors are not small
    against the distances involved (first order in ε, exact Gaussian tails otherwise).
    """
    if not 0.0 < alpha < 0.5:
        raise LineError(f"alpha must be in (0, 0.5), got {alpha}")
    covariance = np.asarray(tip_covariance, dtype=float)
    if covariance.shape != (6, 6) or not np.all(np.isfinite(covariance)):
        raise LineError(f"tip covariance must be a finite 6x6 matrix, got shape {covariance.shape}")
    entry, target, direction, depth = _in_tip(frame_T_tip, line)
    errors = line_errors(frame_T_tip, line)
    jac_entry = np.hstack([-np.eye(3), se3.skew(entry)])[:2]
    jac_target = np.hstack([-np.eye(3), se3.skew(target)])[:2]
    jac_angle = np.hstack([np.zeros((3, 3)), se3.skew(direction)])[:2]
    jac_depth = np.concatenate([direction, np.zeros(3)])[None, :]
    sigma_entry, sigma_target = _sigma(jac_entry, covariance), _sigma(jac_target, covariance)
    sigma_angle, sigma_depth = _sigma(jac_angle, covariance), _sigma(jac_depth, covariance)
    entry_lo, entry_hi = _chi_bounds(errors.entry_mm * 1e-3, sigma_entry, 2, alpha)
    target_lo, target_hi = _chi_bounds(errors.target_mm * 1e-3, sigma_target, 2, alpha)
    sin_angle = math.sin(math.radians(min(errors.angle_deg, 90.0)))
    angle_lo, angle_hi = _chi_bounds(sin_angle, sigma_angle, 2, alpha)
    depth_lo, depth_hi = _chi_bounds(abs(depth), sigma_depth, 1, alpha)
    return LineErrorBounds(errors, entry_lo * 1e3, entry_hi * 1e3, target_lo * 1e3, target_hi * 1e3,
                           math.degrees(math.asin(min(angle_lo, 1.0))), math.degrees(math.asin(min(angle_hi, 1.0))),
                           depth_lo * 1e3, depth_hi * 1e3, sigma_entry * 1e3, sigma_target * 1e3,
                           math.degrees(sigma_angle), sigma_depth * 1e3, alpha)


# -------------------------------------------------------------------------------- the roll


def roll_candidates(count: int = 36) -> np.ndarray:
    """``count`` rolls evenly spaced over a full turn, starting at 0 [rad]."""
    if count < 1:
        raise LineError(f"need at least one roll candidate, got {count}")
    return np.arange(count) * (2.0 * math.pi / count)


def choose_roll(line: Line, candidates_rad: Iterable[float],
                score: Callable[[np.ndarray], float | None],
                frame_T_reference: np.ndarray | None = None) -> tuple[float, float]:
    """The candidate roll whose tip pose on the line scores highest, and its score.

    ``score(frame_T_tip)`` returns a figure of merit (larger is better, e.g. the visibility margin
    combined with the joint margin) or None for an infeasible pose. Ties keep the earlier
    candidate. Raises :class:`LineError` when no candidate is feasible.
    """
    line.validate()
    best: tuple[float, float] | None = None
    for roll in candidates_rad:
        value = score(tip_pose_on_line(line, float(roll), frame_T_reference))
        if value is None or not math.isfinite(value):
            continue
        if best is None or value > best[1]:
            best = (float(roll), float(value))
    if best is None:
        raise LineError("no roll about the line is feasible (every candidate scored None)")
    return best


# ---------------------------------------------------------------------------------- visibility


@dataclasses.dataclass(frozen=True)
class ViewVolume:
    """The tracker's measurement volume as its specs state it: a frustum along the localizer z
    axis, depth in ``[near_m, far_m]`` and within the horizontal (x) and vertical (y) half-angles."""

    near_m: float = 1.5
    far_m: float = 6.0
    half_angle_horizontal_deg: float = 25.0
    half_angle_vertical_deg: float = 20.0


def visibility_margin_deg(loc_T_tool: np.ndarray, drf_normal_tool: np.ndarray,
                          loc_camera_position: np.ndarray | None = None, cone_deg: float = 42.0,
                          volume: ViewVolume | None = None) -> float:
    """How far [deg] the tool DRF is from losing the tracker (negative: lost).

    The smaller of: the visibility cone minus the angle between the DRF's marker normal and its
    line of sight to the camera; and, with a ``volume``, the angular margins of the DRF's origin
    to the frustum's sides. A DRF origin nearer or farther than the frustum's depth limits scores
    −90 (no roll fixes that). The DRF's origin stands for its markers (markers ~50 mm from it at
    ~2 m see the camera within ~1.5° of it: keep a margin of that order).
    """
    loc_T_tool = np.asarray(loc_T_tool, dtype=float)
    camera = np.zeros(3) if loc_camera_position is None else np.asarray(loc_camera_position, dtype=float)
    origin = loc_T_tool[:3, 3]
    sight = camera - origin
    distance = float(np.linalg.norm(sight))
    normal = loc_T_tool[:3, :3] @ np.asarray(drf_normal_tool, dtype=float)
    normal /= np.linalg.norm(normal)
    if distance <= 0.0:
        return -90.0
    view = math.degrees(math.acos(min(max(float(normal @ sight) / distance, -1.0), 1.0)))
    margin = cone_deg - view
    if volume is not None:
        depth = float(origin[2])
        if not volume.near_m <= depth <= volume.far_m:
            return -90.0
        margin = min(margin,
                     volume.half_angle_horizontal_deg - math.degrees(math.atan2(abs(origin[0]), depth)),
                     volume.half_angle_vertical_deg - math.degrees(math.atan2(abs(origin[1]), depth)))
    return float(margin)


# --------------------------------------------------------------------------- the tool definition


@dataclasses.dataclass(frozen=True)
class ToolDefinition:
    """The tool's manufacturer data: ``tool_T_tip`` (the guide; z along the guide axis) and the
    DRF's marker-plane normal ``drf_normal`` in the tool frame (unit)."""

    tool_T_tip: np.ndarray
    drf_normal: np.ndarray
    path: pathlib.Path | None = None

    @property
    def tool_T_tip_xyz_quat(self) -> list[float]:
        """``tool_T_tip`` as the 7 numbers x y z qx qy qz qw (the node parameter's form)."""
        xyz, quat = se3.xyz_quat_from_pose(self.tool_T_tip)
        return [float(v) for v in (*xyz, *quat)]


def default_tool_path() -> pathlib.Path:
    """The default tool file: the package's ``config/default_tool.yaml`` (source tree, else the
    install's ``share/targeting_core/config``)."""
    return share_file(_PACKAGE, _TOOL_RELATIVE, __file__, LineError, "tool file")


def tool_definition_from_dict(data: Any, source: str = "<dict>") -> ToolDefinition:
    """Parse ``{tool_T_tip: [x, y, z, qx, qy, qz, qw], drf_normal: [nx, ny, nz]}``."""
    if not isinstance(data, dict):
        raise LineError(f"{source}: a tool definition must be a mapping")
    unknown = set(data) - {"tool_T_tip", "drf_normal"}
    if unknown:
        raise LineError(f"{source}: unknown key(s) {quote(sorted(map(str, unknown)))} "
                        "(allowed: drf_normal, tool_T_tip)")
    for key in ("tool_T_tip", "drf_normal"):
        if key not in data:
            raise LineError(f"{source}: missing '{key}'")
    try:
        numbers = np.asarray(data["tool_T_tip"], dtype=float)
        normal = np.asarray(data["drf_normal"], dtype=float)
    except (TypeError, ValueError):
        raise LineError(f"{source}: tool_T_tip and drf_normal must be lists of numbers, got "
                        f"{quote(data['tool_T_tip'], 100)} and {quote(data['drf_normal'], 100)}") from None
    if numbers.shape != (7,) or not np.all(np.isfinite(numbers)):
        raise LineError(f"{source}: tool_T_tip must be 7 finite numbers x y z qx qy qz qw")
    try:
        quat = se3.validate_quaternion(numbers[3:], name=f"{source}: tool_T_tip quaternion")
    except se3.PoseError as exc:
        raise LineError(str(exc)) from exc
    if normal.shape != (3,) or not np.all(np.isfinite(normal)) or abs(np.linalg.norm(normal) - 1.0) > 1e-6:
        raise LineError(f"{source}: drf_normal must be a unit 3-vector, got {quote(data['drf_normal'])}")
    return ToolDefinition(se3.pose_from_xyz_quat(numbers[:3], quat), normal,
                          None if source == "<dict>" else pathlib.Path(source))


def load_tool_definition(path: str | os.PathLike | None = None) -> ToolDefinition:
    """Load a tool definition YAML (default: :func:`default_tool_path`)."""
    path = default_tool_path() if path is None or str(path) == "" else pathlib.Path(path)
    return tool_definition_from_dict(load_yaml_mapping(path, LineError, "tool file"), str(path))

