"""Surgical plans: the plan file of DESIGN.md §8, its validation, and the moves between
trajectories (ROS-free).

A plan is a set of named lines (entry on the skull, deep target) on a phantom head — a sphere —
all in one frame (``localizer``, ``base_drf``, ``patient_drf`` or ``image``). :func:`plan_from_dict`
refuses a bad plan before the robot moves, naming the trajectory and the field.

A plan made in planning software is a Slicer markups file (``targeting_core.markups``, DESIGN.md
§10): its lines are in ``image`` and carry neither a head nor a standoff, so
:func:`plan_from_lines` fits the head sphere to the entries (:func:`head_from_entries`) unless the
caller gives one, and uses :data:`MARKUPS_STANDOFF_MM`. :func:`plan_in_frame` re-expresses a plan
in another frame through a rigid pose, e.g. an ``image`` plan in ``patient_drf`` through the
registration ``patient_T_image``.

Between two trajectories the guide must never pass through the head: :func:`retreat_point`
backs the tip out along its own axis until it is ``clearance_m`` outside the head sphere,
:func:`approach_point` is the place on the next line that far outside the head, and
:func:`path_around_head` joins the two by waypoints on that safety sphere whose straight chords
stay outside the head (:func:`segment_clearance_m`). Points are metres in the plan's frame.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import Any

import numpy as np

from targeting_core import contract, se3
from targeting_core.line import Line, tip_pose_on_line
from targeting_core.markups import LineMarkup, MarkupsError, load_lines, valid_name
from targeting_core.share_files import load_yaml_mapping, quote

__all__ = ["PlanError", "Head", "Trajectory", "Plan", "PLAN_FRAMES", "ENTRY_INSIDE_TOLERANCE_MM",
           "MARKUPS_STANDOFF_MM", "HEAD_FIT_TOLERANCE_MM", "HEAD_FIT_MIN_DEPTH_MM", "load_plan", "plan_from_dict",
           "plan_from_lines", "head_from_entries", "plan_in_frame", "plan_to_dict", "retreat_point",
           "approach_point",
           "path_around_head", "segment_clearance_m", "safe_sphere_radius", "transition_poses", "approach_waypoints"]

PLAN_FRAMES = (contract.LOCALIZER, contract.BASE_DRF, contract.PATIENT_DRF, contract.IMAGE)
"""Frames a plan may be expressed in."""

ENTRY_INSIDE_TOLERANCE_MM = 2.0
"""An entry more than this inside the head sphere is refused (the entry is on the skull)."""

MARKUPS_STANDOFF_MM = 10.0
"""Standoff of a plan read from Slicer lines, which have no field for it: the default plan's."""

HEAD_FIT_TOLERANCE_MM = ENTRY_INSIDE_TOLERANCE_MM
"""Farthest an entry may lie from the sphere fitted to the entries: they are on the skull, the
phantom's skull is a sphere, and an entry this far inside still passes the plan's check."""

HEAD_FIT_MIN_DEPTH_MM = 5.0
"""Least RMS distance of the entries from their best plane for a sphere fit: entries flatter
than this (or coplanar) fix the sphere's radius poorly, and the caller must give the head."""

_TOP_KEYS = {"frame", "standoff_mm", "head", "trajectories"}
_HEAD_KEYS = {"center_mm", "radius_mm"}
_TRAJECTORY_KEYS = {"name", "entry_mm", "target_mm", "standoff_mm"}


class PlanError(ValueError):
    """A plan that must not be run; the message names the trajectory and the field."""


@dataclasses.dataclass(frozen=True)
class Head:
    """The phantom head: a sphere ``center_m`` (3,), ``radius_m``, in the plan's frame."""

    center_m: np.ndarray
    radius_m: float

    def distance_outside_m(self, point: np.ndarray) -> float:
        """How far ``point`` is outside the sphere (negative: inside)."""
        return float(np.linalg.norm(np.asarray(point, dtype=float) - self.center_m)) - self.radius_m


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One planned line: its ``name`` and the guide's :class:`~targeting_core.line.Line`."""

    name: str
    line: Line


@dataclasses.dataclass(frozen=True)
class Plan:
    """A validated plan (:func:`plan_from_dict`)."""

    frame: str
    head: Head
    trajectories: tuple[Trajectory, ...]
    path: pathlib.Path | None = None

    def __len__(self) -> int:
        return len(self.trajectories)

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.trajectories]


def _vector(value: Any, where: str) -> np.ndarray:
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlanError(f"{where} must be 3 numbers [mm], got {quote(value)}") from None
    if vector.shape != (3,):
        raise PlanError(f"{where} must be 3 numbers [mm], got {quote(value)}")
    if not np.all(np.isfinite(vector)):
        raise PlanError(f"{where} contains NaN or infinite values: {quote(value)}")
    return vector * 1e-3


def _number(value: Any, where: str, minimum: float = 0.0, strict: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanError(f"{where} must be a number, got {quote(value)}")
    number = float(value)
    if not math.isfinite(number) or number < minimum or (strict and number == minimum):
        relation = ">" if strict else ">="
        raise PlanError(f"{where} must be finite and {relation} {minimum:g}, got {quote(value)}")
    return number


def _mapping(value: Any, where: str, allowed: set[str], required: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        raise PlanError(f"{where} must be a mapping, got {type(value).__name__}")
    unknown = set(value) - allowed
    if unknown:
        raise PlanError(f"{where}: unknown field(s) {quote(sorted(map(str, unknown)))} (allowed: {sorted(allowed)})")
    for key in required:
        if key not in value:
            raise PlanError(f"{where}: missing field '{key}'")
    return value


def plan_from_dict(data: Any, source: str = "<plan>") -> Plan:
    """Validate and build a :class:`Plan` from the parsed YAML; :class:`PlanError` names the
    first problem as ``<source>: trajectory 'NAME': field: what``.

    Refused: missing or unknown fields, an unknown frame, a head radius <= 0, no trajectories,
    a bad or duplicate name (:func:`targeting_core.markups.valid_name`), NaN, a negative standoff, entry = target,
    an entry more than :data:`ENTRY_INSIDE_TOLERANCE_MM` inside the head, a target outside the
    head. A trajectory whose name is refused is named by its index (``trajectory 3``).
    """
    top = _mapping(data, source, _TOP_KEYS, ("frame", "head", "trajectories"))
    frame = top["frame"]
    if frame not in PLAN_FRAMES:
        raise PlanError(f"{source}: frame: unknown frame {quote(frame)} (allowed: {', '.join(PLAN_FRAMES)})")
    default_standoff_mm = _number(top.get("standoff_mm", 0.0), f"{source}: standoff_mm")
    head_data = _mapping(top["head"], f"{source}: head", _HEAD_KEYS, ("center_mm", "radius_mm"))
    head = Head(_vector(head_data["center_mm"], f"{source}: head: center_mm"),
                _number(head_data["radius_mm"], f"{source}: head: radius_mm", strict=True) * 1e-3)
    entries = top["trajectories"]
    if not isinstance(entries, list) or not entries:
        raise PlanError(f"{source}: trajectories must be a non-empty list")
    trajectories: list[Trajectory] = []
    for index, entry in enumerate(entries):
        trajectories.append(_trajectory(entry, source, index + 1, head, default_standoff_mm,
                                        {t.name for t in trajectories}))
    return Plan(frame, head, tuple(trajectories), None if source == "<plan>" else pathlib.Path(source))


def _trajectory(entry: Any, source: str, number: int, head: Head, default_standoff_mm: float,
                taken: set[str]) -> Trajectory:
    """The ``number``-th trajectory of the plan, named in messages by its index until its name
    is known good, by its name after."""
    label, name = f"{source}: trajectory {number}", None
    if isinstance(entry, dict) and "name" in entry:
        try:
            name = valid_name(entry["name"])
        except ValueError as exc:
            raise PlanError(f"{label}: name {exc}") from None
        if name in taken:
            raise PlanError(f"{label}: name: duplicate trajectory name {quote(name)} (names are compared "
                            f"without surrounding blanks)")
        label = f"{source}: trajectory '{name}'"
    item = _mapping(entry, label, _TRAJECTORY_KEYS, ("name", "entry_mm", "target_mm"))
    entry_m = _vector(item["entry_mm"], f"{label}: entry_mm")
    target_m = _vector(item["target_mm"], f"{label}: target_mm")
    standoff_m = _number(item.get("standoff_mm", default_standoff_mm), f"{label}: standoff_mm") * 1e-3
    if np.linalg.norm(target_m - entry_m) < 1e-4:
        raise PlanError(f"{label}: target_mm: entry = target, no line")
    inside_mm = -head.distance_outside_m(entry_m) * 1e3
    if inside_mm > ENTRY_INSIDE_TOLERANCE_MM:
        raise PlanError(f"{label}: entry_mm: entry {inside_mm:.1f} mm inside the head (the entry is on the "
                        f"skull, within {ENTRY_INSIDE_TOLERANCE_MM:g} mm of the head sphere)")
    outside_mm = head.distance_outside_m(target_m) * 1e3
    if outside_mm > 0.0:
        raise PlanError(f"{label}: target_mm: target {outside_mm:.1f} mm outside the head")
    return Trajectory(name, Line(entry_m, target_m, standoff_m).validate())


def load_plan(path: str | os.PathLike, *, head: Head | None = None, standoff_mm: float | None = None) -> Plan:
    """Read and validate a plan: a YAML file (:func:`plan_from_dict`), or a Slicer markups file
    (``.mrk.json`` / ``.json``: :func:`plan_from_lines`, in ``image``, with ``head`` — fitted to
    the entries when None — and ``standoff_mm``, :data:`MARKUPS_STANDOFF_MM` when None). A YAML
    plan states its own head and standoff: passing either is refused."""
    source = str(path)
    if not source.lower().endswith(".json"):
        if head is not None or standoff_mm is not None:
            raise PlanError(f"{source}: head and standoff_mm are given only with a markups plan (.mrk.json); "
                            f"a YAML plan states its own")
        return plan_from_dict(load_yaml_mapping(path, PlanError, "plan"), source)
    try:
        lines = load_lines(path)
    except MarkupsError as exc:
        raise PlanError(str(exc)) from None
    return plan_from_lines(lines, head, MARKUPS_STANDOFF_MM if standoff_mm is None else standoff_mm, source)


def plan_from_lines(lines: tuple[LineMarkup, ...], head: Head | None = None,
                    standoff_mm: float = MARKUPS_STANDOFF_MM, source: str = "<plan>") -> Plan:
    """The plan in ``image`` of Slicer ``lines`` (LPS mm), validated as :func:`plan_from_dict`;
    its head is ``head`` (metres, in ``image``) or the sphere fitted to the entries
    (:func:`head_from_entries`)."""
    if head is None:
        head = head_from_entries(np.array([line.entry_mm for line in lines]) * 1e-3, source)
    data = {"frame": contract.IMAGE, "standoff_mm": standoff_mm,
            "head": {"center_mm": [float(v) * 1e3 for v in head.center_m], "radius_mm": float(head.radius_m) * 1e3},
            "trajectories": [{"name": line.name, "entry_mm": line.entry_mm.tolist(),
                              "target_mm": line.target_mm.tolist()} for line in lines]}
    return plan_from_dict(data, source)


def head_from_entries(entries_m: np.ndarray, source: str = "<plan>") -> Head:
    """The head sphere through the entries (n, 3) [m], by algebraic least squares: with
    k = r² − |c|², every entry p gives the linear equation 2 c·p + k = |p|², solved for (c, k).

    Refused (:class:`PlanError`): fewer than 4 entries, entries within
    :data:`HEAD_FIT_MIN_DEPTH_MM` (RMS) of one plane, an entry farther than
    :data:`HEAD_FIT_TOLERANCE_MM` from the fitted sphere (the entries are not on one sphere).
    """
    entries_mm = np.asarray(entries_m, dtype=float).reshape(-1, 3) * 1e3
    give = "give the head sphere (center_mm, radius_mm) instead"
    if len(entries_mm) < 4:
        raise PlanError(f"{source}: head: a sphere fitted to the entries needs at least 4, got {len(entries_mm)}; "
                        f"{give}")
    depth_mm = np.linalg.svd(entries_mm - entries_mm.mean(axis=0), compute_uv=False)[-1] / math.sqrt(len(entries_mm))
    if depth_mm < HEAD_FIT_MIN_DEPTH_MM:
        raise PlanError(f"{source}: head: the entries lie within {depth_mm:.1f} mm RMS of one plane (at least "
                        f"{HEAD_FIT_MIN_DEPTH_MM:g} mm needed to fit a sphere); {give}")
    solution = np.linalg.lstsq(np.c_[2.0 * entries_mm, np.ones(len(entries_mm))], np.sum(entries_mm ** 2, axis=1),
                               rcond=None)[0]
    center_mm = solution[:3]
    radius_mm = math.sqrt(max(solution[3] + float(center_mm @ center_mm), 0.0))
    worst_mm = float(np.max(np.abs(np.linalg.norm(entries_mm - center_mm, axis=1) - radius_mm)))
    if worst_mm > HEAD_FIT_TOLERANCE_MM:
        raise PlanError(f"{source}: head: the entries are not on one sphere: one is {worst_mm:.1f} mm off the fitted "
                        f"sphere (tolerance {HEAD_FIT_TOLERANCE_MM:g} mm); {give}")
    return Head(center_mm * 1e-3, radius_mm * 1e-3)


def plan_in_frame(plan: Plan, frame: str, frame_T_plan: np.ndarray) -> Plan:
    """``plan`` re-expressed in ``frame``, given the pose of the plan's frame in it
    (``frame_T_plan``, 4x4, metres, rigid): every entry, target and the head's centre become
    ``p_frame = R p_plan + t``; radius, standoffs, names and path are kept."""
    if frame not in PLAN_FRAMES:
        raise PlanError(f"frame: unknown frame {quote(frame)} (allowed: {', '.join(PLAN_FRAMES)})")
    try:
        pose = se3.validate_pose(frame_T_plan, f"{frame}_T_{plan.frame}")
    except se3.PoseError as exc:
        raise PlanError(str(exc)) from None
    if pose.shape != (4, 4):
        raise PlanError(f"{frame}_T_{plan.frame}: expected one pose (4, 4), got {pose.shape}")

    def moved(point: np.ndarray) -> np.ndarray:
        return pose[:3, :3] @ point + pose[:3, 3]

    trajectories = tuple(Trajectory(t.name, Line(moved(t.line.entry), moved(t.line.target), t.line.standoff_m))
                         for t in plan.trajectories)
    return Plan(frame, Head(moved(plan.head.center_m), plan.head.radius_m), trajectories, plan.path)


def plan_to_dict(plan: Plan) -> dict:
    """The plan in its file form (mm), each trajectory with its own standoff."""
    def mm(vector: np.ndarray) -> list[float]:
        return [round(float(v) * 1e3, 4) for v in vector]

    return {"frame": plan.frame,
            "head": {"center_mm": mm(plan.head.center_m), "radius_mm": round(plan.head.radius_m * 1e3, 4)},
            "trajectories": [{"name": t.name, "entry_mm": mm(t.line.entry), "target_mm": mm(t.line.target),
                              "standoff_mm": round(t.line.standoff_m * 1e3, 4)} for t in plan.trajectories]}


# ----------------------------------------------------------------------- moves between lines


def safe_sphere_radius(head: Head, clearance_m: float) -> float:
    """Radius of the sphere the guide's tip keeps to between trajectories."""
    if not (math.isfinite(clearance_m) and clearance_m > 0.0):
        raise PlanError(f"clearance must be > 0 m, got {clearance_m}")
    return head.radius_m + clearance_m


def _exit_distance(start: np.ndarray, direction: np.ndarray, center: np.ndarray, radius: float) -> float:
    """The smallest s >= 0 with |start + s·direction - center| >= radius (direction unit)."""
    offset = start - center
    if float(offset @ offset) >= radius * radius:
        return 0.0
    b = float(offset @ direction)
    c = float(offset @ offset) - radius * radius
    return -b + math.sqrt(b * b - c)


def retreat_point(frame_T_tip: np.ndarray, head: Head, clearance_m: float) -> np.ndarray:
    """Where the tip gets to by backing out along its own axis (−z of the tip) until it is at
    least ``clearance_m`` outside the head; the tip itself if it already is."""
    frame_T_tip = se3.validate_pose(frame_T_tip, "tip pose")
    radius = safe_sphere_radius(head, clearance_m)
    return frame_T_tip[:3, 3] - _exit_distance(frame_T_tip[:3, 3], -frame_T_tip[:3, 2], head.center_m,
                                               radius) * frame_T_tip[:3, 2]


def approach_point(line: Line, head: Head, clearance_m: float) -> np.ndarray:
    """The point on the line, before its tip position, ``clearance_m`` outside the head (the
    tip position itself if that is farther out): where the guide arrives from outside."""
    line.validate()
    radius = safe_sphere_radius(head, clearance_m)
    return line.tip_position - _exit_distance(line.tip_position, -line.direction, head.center_m,
                                              radius) * line.direction


def segment_clearance_m(a: np.ndarray, b: np.ndarray, head: Head) -> float:
    """The smallest distance of the straight segment a–b from the head's surface (negative:
    it passes through the head by that much)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ab = b - a
    length2 = float(ab @ ab)
    s = 0.0 if length2 == 0.0 else min(max(float((head.center_m - a) @ ab) / length2, 0.0), 1.0)
    return head.distance_outside_m(a + s * ab)


def path_around_head(start: np.ndarray, end: np.ndarray, head: Head, clearance_m: float) -> list[np.ndarray]:
    """Waypoints from ``start`` to ``end`` (both outside the head), ending with ``end``, whose
    straight segments keep at least half of ``clearance_m`` from the head's surface.

    The direct segment when it is clear; otherwise points along the great circle between the
    two directions from the centre, at a radius interpolated between the ends' (at least the
    safety sphere's), as few as keep every chord clear.
    """
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    radius = safe_sphere_radius(head, clearance_m)
    for name, point in (("start", start), ("end", end)):
        if head.distance_outside_m(point) < 0.5 * clearance_m - 1e-9:
            raise PlanError(f"{name} point is {-head.distance_outside_m(point) * 1e3:.1f} mm inside the head's "
                            f"clearance: retreat first")
    needed = head.radius_m + 0.5 * clearance_m
    if segment_clearance_m(start, end, head) >= 0.5 * clearance_m:
        return [end]
    u, v = start - head.center_m, end - head.center_m
    r0, r1 = max(np.linalg.norm(u), radius), max(np.linalg.norm(v), radius)
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    angle = math.acos(min(max(float(u @ v), -1.0), 1.0))
    if angle > math.pi - 1e-6:
        helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        w = np.cross(u, helper)
    else:
        w = v - (u @ v) * u
    w /= np.linalg.norm(w)
    # A chord of angle Δ between points at radius ≥ radius dips to radius·cos(Δ/2).
    max_step = 2.0 * math.acos(min(needed / radius, 1.0))
    steps = max(2, math.ceil(angle / max_step))
    points = []
    for k in range(1, steps):
        theta = angle * k / steps
        r = r0 + (r1 - r0) * k / steps
        points.append(head.center_m + r * (math.cos(theta) * u + math.sin(theta) * w))
    first = head.center_m + r0 * u
    if np.linalg.norm(first - start) > 1e-9:
        points.insert(0, first)
    last = head.center_m + r1 * v
    if np.linalg.norm(last - end) > 1e-9:
        points.append(last)
    points.append(end)
    return points


def transition_poses(frame_T_tip: np.ndarray, frame_T_tip_approach: np.ndarray, head: Head,
                     clearance_m: float) -> list[np.ndarray]:
    """The tip poses from where the guide is to the approach pose of the next trajectory:
    the retreat along the guide's axis (orientation kept; left out when the tip is already
    clear), the waypoints of :func:`path_around_head` and ``frame_T_tip_approach`` itself
    (which must lie ``clearance_m`` outside the head, e.g. at :func:`approach_point`). The
    orientation turns along the path in proportion to the distance travelled."""
    frame_T_tip = se3.validate_pose(frame_T_tip, "tip pose")
    frame_T_tip_approach = se3.validate_pose(frame_T_tip_approach, "approach pose")
    start = retreat_point(frame_T_tip, head, clearance_m)
    poses = [] if np.linalg.norm(start - frame_T_tip[:3, 3]) < 1e-9 else [se3.make_pose(frame_T_tip[:3, :3], start)]
    points = path_around_head(start, frame_T_tip_approach[:3, 3], head, clearance_m)
    lengths = np.cumsum([np.linalg.norm(b - a) for a, b in zip([start, *points[:-1]], points, strict=True)])
    turn = se3.so3_log(frame_T_tip[:3, :3].T @ frame_T_tip_approach[:3, :3])
    for point, travelled in zip(points[:-1], lengths[:-1], strict=True):
        share = travelled / lengths[-1] if lengths[-1] > 0 else 1.0
        poses.append(se3.make_pose(frame_T_tip[:3, :3] @ se3.so3_exp(share * turn), point))
    poses.append(frame_T_tip_approach)
    return poses


def approach_waypoints(frame_T_tip: np.ndarray, line: Line, roll: float, head: Head, clearance_m: float,
                       final_approach_m: float) -> list[np.ndarray]:
    """The tip poses of a whole transit from ``frame_T_tip`` onto ``line`` at ``roll``:
    :func:`transition_poses` to the line's :func:`approach_point`, then along the line to
    ``final_approach_m`` before its tip position (left out when the approach point is nearer)."""
    approach = tip_pose_on_line(line, roll)
    approach[:3, 3] = approach_point(line, head, clearance_m)
    waypoints = transition_poses(frame_T_tip, approach, head, clearance_m)
    if (line.tip_position - approach[:3, 3]) @ line.direction > final_approach_m:
        closer = approach.copy()
        closer[:3, 3] = line.tip_position - final_approach_m * line.direction
        waypoints.append(closer)  # along the line, from outside: the closed loop makes the last stretch
    return waypoints
