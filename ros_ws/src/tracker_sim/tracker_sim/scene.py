"""The simulated cell's ground truth, loaded and validated from a scene YAML (no ROS).

The scene holds what calibration must recover and what evaluation compares against: the
true ``loc_T_drf`` (base DRF in the tracker's view), ``drf_T_base`` (Y), ``tcp_T_tool`` (X),
the marker geometry of the DRFs and the tracker's measurement model; with a patient, the
phantom head, its fiducials in ``image`` and ``patient_T_image`` (what registration must
recover), and the hand-held pointer (its true tip, the pivot divot, the simulated hand's
defaults: :mod:`tracker_sim.hand`). Typical use::

    from tracker_sim.scene import load_scene
    scene = load_scene()                     # the default config/scene.yaml
    loc_T_tool = scene.loc_T_tool(base_T_tcp_true)
    drf_T_tool = scene.drf_T_tool(base_T_tcp_true)

Only tracker_sim and evaluation code (tests, analysis) read it; calibration and targeting
never do.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pathlib
from typing import Any

import numpy as np

from targeting_core import se3
from targeting_core.contract import BASE_DRF, IMAGE, LOCALIZER, PATIENT_DRF, POINTER, TOOL
from targeting_core.line import LineError, load_tool_definition
from targeting_core.share_files import load_yaml_mapping, share_file
from tracker_sim.tracker_config import MM, MeasurementVolume, RigidBody, TrackerConfig

__all__ = ["Scene", "SceneError", "Phantom", "PointerSetup", "UNKNOWN_POSE", "load_scene", "scene_from_dict",
           "default_scene_path"]

_PACKAGE = "tracker_sim"
_SCENE_RELATIVE = pathlib.Path("config") / "scene.yaml"


UNKNOWN_POSE = se3.translation_pose([0.0, 0.0, -1.0])
"""Stands for a body's unknown true pose: 1 m behind the camera, never in view."""
UNKNOWN_POSE.setflags(write=False)


class SceneError(ValueError):
    """The scene file is missing, malformed or physically inconsistent."""


@dataclasses.dataclass(frozen=True)
class Phantom:
    """The phantom head: a sphere of ``radius_m`` about ``center`` (3,) [m] in ``patient_drf``,
    and its fiducials: name -> true position (3,) in ``image`` [mm] (empty: none)."""

    center: np.ndarray
    radius_m: float
    fiducials_image_mm: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class PointerSetup:
    """The hand-held pointer's true tip and pivot divot, and the simulated hand's defaults
    (the node's ``hand_*`` parameters and :class:`tracker_sim.hand.Hand` take them from here)."""

    tip_mm: np.ndarray
    """The true tip (3,) in ``pointer`` [mm] (what pivot calibration must recover)."""
    divot_mm: np.ndarray
    """The pivot divot (3,) on the head clamp, in ``patient_drf`` [mm]."""
    tremor_mm: float
    """RMS magnitude of the hand's 3-D tremor at the tip [mm]."""
    tremor_band_hz: tuple[float, float]
    """The tremor's frequency band [Hz]."""
    pivot_cone_deg: float
    """Half-angle of the cone the handle sweeps about the divot [deg]."""
    pivot_period_s: float
    """Time of one turn round that cone [s]."""


@dataclasses.dataclass(frozen=True)
class Scene:
    """The ground truth. Poses are 4x4 arrays in metres (docs/design.md §3 "Frames")."""

    loc_T_drf: np.ndarray
    drf_T_base: np.ndarray
    tcp_T_tool: np.ndarray
    base_drf: RigidBody
    tool: RigidBody
    tracker: TrackerConfig
    ready_base_T_tcp: np.ndarray | None = None
    """The robot pose the scene was designed around (consistency checks only)."""
    path: pathlib.Path | None = None
    loc_T_patient: np.ndarray | None = None
    """The patient DRF on the head clamp in the tracker frame (None: no patient in the scene)."""
    patient_drf: RigidBody | None = None
    phantom: Phantom | None = None
    """The phantom head, in the patient DRF's frame."""
    tool_T_tip: np.ndarray = dataclasses.field(default_factory=lambda: load_tool_definition().tool_T_tip)
    """The true tool's guide: the default tool's (machined, no error) unless the file gives one."""
    patient_T_image: np.ndarray | None = None
    """The true pose of the planning image space in the patient DRF (None: no images)."""
    pointer: RigidBody | None = None
    """The hand-held pointer's DRF (None: no pointer in the scene)."""
    pointer_setup: PointerSetup | None = None

    @functools.cached_property
    def loc_T_base(self) -> np.ndarray:
        """The robot base in the tracker frame: ``loc_T_drf @ drf_T_base`` (computed once, read-only:
        the tracker's every frame needs it)."""
        loc_T_base = self.loc_T_drf @ self.drf_T_base
        loc_T_base.setflags(write=False)
        return loc_T_base

    @property
    def bodies(self) -> tuple[RigidBody, RigidBody]:
        """``(base_drf, tool)``, the order the tracker model uses (:attr:`tracked_bodies` adds
        the patient DRF)."""
        return self.base_drf, self.tool

    @property
    def tracked_bodies(self) -> tuple[RigidBody, ...]:
        """:attr:`bodies`, then ``patient_drf`` and ``pointer`` where the scene has them: what
        the node tracks."""
        return self.bodies + tuple(body for body in (self.patient_drf, self.pointer) if body is not None)

    @property
    def fiducials_image_mm(self) -> dict[str, np.ndarray]:
        """The phantom's fiducials: name -> true position (3,) in ``image`` [mm]."""
        return dict(self.phantom.fiducials_image_mm) if self.phantom is not None else {}

    @property
    def pointer_t_tip_mm(self) -> np.ndarray:
        """The pointer's true tip (3,) in ``pointer`` [mm]."""
        return self._pointer_setup().tip_mm.copy()

    @property
    def patient_t_divot_mm(self) -> np.ndarray:
        """The pivot divot (3,) in ``patient_drf`` [mm]."""
        return self._pointer_setup().divot_mm.copy()

    def _pointer_setup(self) -> PointerSetup:
        if self.pointer_setup is None:
            raise SceneError("the scene has no pointer")
        return self.pointer_setup

    def true_fiducial_mm(self, name: str, frame: str = PATIENT_DRF) -> np.ndarray:
        """The true place (3,) [mm] of fiducial ``name`` in ``frame`` (image, patient_drf or
        localizer): ``frame_T_patient @ patient_T_image @ image_p``."""
        fiducials = self.fiducials_image_mm
        if name not in fiducials:
            raise SceneError(f"the scene has no fiducial {name!r} (have {', '.join(fiducials) or 'none'})")
        if frame == IMAGE:
            return fiducials[name].copy()
        if frame not in (PATIENT_DRF, LOCALIZER):
            raise SceneError(f"fiducials are given in {IMAGE}, {PATIENT_DRF} or {LOCALIZER}, not {frame!r}")
        frame_T_image = self.patient_T_image if frame == PATIENT_DRF else self.loc_T_patient @ self.patient_T_image
        return (frame_T_image[:3, :3] @ (fiducials[name] * MM) + frame_T_image[:3, 3]) / MM

    def loc_T_tip(self, base_T_tcp: np.ndarray) -> np.ndarray:
        """True guide tip pose(s) for true flange pose(s): ``loc_T_tool @ tool_T_tip``."""
        return self.loc_T_tool(base_T_tcp) @ self.tool_T_tip

    def patient_T_tip(self, base_T_tcp: np.ndarray) -> np.ndarray:
        """True guide tip pose(s) in the patient DRF's frame (where plans are expressed)."""
        if self.loc_T_patient is None:
            raise SceneError("the scene has no patient DRF")
        return se3.inverse(self.loc_T_patient) @ self.loc_T_tip(base_T_tcp)

    def frame_T_loc(self, frame: str) -> np.ndarray:
        """The true pose of the localizer in ``frame`` (localizer, base_drf or patient_drf)."""
        if frame == LOCALIZER:
            return np.eye(4)
        if frame == BASE_DRF:
            return se3.inverse(self.loc_T_drf)
        if frame == PATIENT_DRF and self.loc_T_patient is not None:
            return se3.inverse(self.loc_T_patient)
        raise SceneError(f"the scene has no frame {frame!r}")

    def loc_T_tool(self, base_T_tcp: np.ndarray) -> np.ndarray:
        """True tool pose(s) for true flange pose(s) ``(..., 4, 4)``:
        ``loc_T_drf @ drf_T_base @ base_T_tcp @ tcp_T_tool``."""
        return self.loc_T_base @ np.asarray(base_T_tcp, dtype=float) @ self.tcp_T_tool

    def drf_T_tool(self, base_T_tcp: np.ndarray) -> np.ndarray:
        """True tool pose(s) in the base-DRF frame (the paper's A = Y B X)."""
        return self.drf_T_base @ np.asarray(base_T_tcp, dtype=float) @ self.tcp_T_tool

    def true_body_poses(self, base_T_tcp: np.ndarray) -> np.ndarray:
        """``(2, 4, 4)``: ``loc_T_drf`` and ``loc_T_tool`` for one true flange pose, in the
        order of :attr:`bodies`."""
        return np.stack([self.loc_T_drf, self.loc_T_tool(base_T_tcp)])

    def true_tracked_poses(self, base_T_tcp: np.ndarray | None,
                           patient_T_pointer: np.ndarray | None = None) -> np.ndarray:
        """``loc_T_drf``, ``loc_T_tool``, ``loc_T_patient`` and ``loc_T_patient @
        patient_T_pointer``, in the order of :attr:`tracked_bodies`. An unknown pose (no flange
        pose: the tool; no pointer pose: the pointer) is :data:`UNKNOWN_POSE`, outside the
        measurement volume (the node reports such bodies unmeasured)."""
        poses = [self.loc_T_drf, UNKNOWN_POSE if base_T_tcp is None else self.loc_T_tool(base_T_tcp)]
        if self.patient_drf is not None:
            poses.append(self.loc_T_patient)
        if self.pointer is not None:
            poses.append(UNKNOWN_POSE if patient_T_pointer is None else self.loc_T_patient @ patient_T_pointer)
        return np.stack(poses)

    def tool_tilted(self, base_T_tcp: np.ndarray, angle_deg: float, azimuth_deg: float = 0.0) -> np.ndarray:
        """The flange pose that turns the tool about its own origin by ``angle_deg`` about an
        axis perpendicular to the tracker's line of sight to it (``azimuth_deg`` picks that
        axis around the line of sight). Tilting by the visibility cone hides the markers."""
        base_T_tcp = np.asarray(base_T_tcp, dtype=float)
        loc_T_tool = self.loc_T_tool(base_T_tcp)
        sight = -loc_T_tool[:3, 3] / np.linalg.norm(loc_T_tool[:3, 3])  # tool -> camera
        helper = np.array([1.0, 0.0, 0.0]) if abs(sight[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = np.cross(sight, helper)
        axis = se3.axis_angle_rotation(sight, np.radians(azimuth_deg)) @ (axis / np.linalg.norm(axis))
        turn = se3.make_pose(se3.axis_angle_rotation(axis, np.radians(angle_deg)))
        # Rotate about the tool origin (a point fixed in the localizer frame).
        about_tool = (se3.translation_pose(loc_T_tool[:3, 3]) @ turn
                      @ se3.translation_pose(-loc_T_tool[:3, 3]))
        loc_T_tool_new = about_tool @ loc_T_tool
        return se3.inverse(self.loc_T_base) @ loc_T_tool_new @ se3.inverse(self.tcp_T_tool)

    def with_tracker(self, **changes: Any) -> Scene:
        """A copy with some :class:`TrackerConfig` fields replaced (e.g. the node's parameters)."""
        return dataclasses.replace(self, tracker=dataclasses.replace(self.tracker, **changes))


def default_scene_path() -> pathlib.Path:
    """The default scene file: the package's ``config/scene.yaml`` (source tree when
    installed with symlinks, else ``share/tracker_sim/config/scene.yaml`` of the install)."""
    return share_file(_PACKAGE, _SCENE_RELATIVE, __file__, SceneError, "scene file")


def load_scene(path: str | os.PathLike | None = None) -> Scene:
    """Load and validate a scene YAML (default: :func:`default_scene_path`)."""
    path = default_scene_path() if path is None or str(path) == "" else pathlib.Path(path)
    return scene_from_dict(load_yaml_mapping(path, SceneError, "scene file"), source=pathlib.Path(path))


def scene_from_dict(data: Any, source: str | os.PathLike = "<dict>") -> Scene:
    """Build a :class:`Scene` from the parsed YAML structure, with messages naming the key."""
    where = str(source)
    read = _SceneReader(where)
    read.check_keys(data, {"frames", "reference", "rigid_bodies", "tracker", "phantom", "pointer"}, "")
    frames = read.frames(read.need(data, "frames", ""))
    loc_T_patient = frames["loc_T_patient"]
    phantom = (read.phantom(data["phantom"], loc_T_patient, frames["patient_T_image"])
               if data.get("phantom") is not None else None)
    ready = read.ready(data["reference"]) if data.get("reference") is not None else None
    bodies = read.bodies(read.need(data, "rigid_bodies", ""), loc_T_patient is not None, "pointer" in data)
    setup = read.pointer(data["pointer"], phantom) if "pointer" in data else None
    tracker = read.tracker(data.get("tracker") or {})
    return Scene(**frames, base_drf=bodies[BASE_DRF], tool=bodies[TOOL], tracker=tracker,
                 ready_base_T_tcp=ready, patient_drf=bodies.get(PATIENT_DRF), phantom=phantom,
                 pointer=bodies.get(POINTER), pointer_setup=setup,
                 path=None if where == "<dict>" else pathlib.Path(source))


class _SceneReader:
    """The parts of :func:`scene_from_dict`, each refusing with a message naming the file
    (``where``) and the key."""

    def __init__(self, where: str) -> None:
        self.where = where

    def need(self, mapping: Any, key: str, context: str) -> Any:
        if not isinstance(mapping, dict) or key not in mapping:
            raise SceneError(f"{self.where}: missing '{context}{key}'")
        return mapping[key]

    def check_keys(self, mapping: Any, allowed: set[str], context: str) -> None:
        if not isinstance(mapping, dict):
            raise SceneError(f"{self.where}: '{context or 'top level'}' must be a mapping")
        unknown = set(mapping) - allowed
        if unknown:
            raise SceneError(f"{self.where}: unknown key(s) {sorted(unknown)} in '{context or 'top level'}' "
                             f"(allowed: {sorted(allowed)})")

    def pose(self, mapping: Any, key: str, context: str) -> np.ndarray:
        value = self.need(mapping, key, context)
        try:
            return se3.pose_from_dict(value)
        except (se3.PoseError, AttributeError) as exc:
            raise SceneError(f"{self.where}: '{context}{key}': {exc}") from exc

    def frames(self, frames: Any) -> dict[str, np.ndarray | None]:
        """The :class:`Scene` poses of ``frames`` by field name (``loc_T_patient`` and
        ``patient_T_image`` None if absent)."""
        self.check_keys(frames, {"loc_T_drf", "drf_T_base", "tcp_T_tool", "loc_T_patient", "tool_T_tip",
                                 "patient_T_image"}, "frames")
        poses = {name: self.pose(frames, name, "frames.") for name in ("loc_T_drf", "drf_T_base", "tcp_T_tool")}
        for name in ("loc_T_patient", "patient_T_image"):
            poses[name] = self.pose(frames, name, "frames.") if name in frames else None
        if poses["patient_T_image"] is not None and poses["loc_T_patient"] is None:
            raise SceneError(f"{self.where}: frames.patient_T_image needs frames.loc_T_patient (it is the image "
                             f"in {PATIENT_DRF})")
        try:
            poses["tool_T_tip"] = (self.pose(frames, "tool_T_tip", "frames.") if "tool_T_tip" in frames
                                   else load_tool_definition().tool_T_tip)
        except LineError as exc:
            raise SceneError(f"{self.where}: the true tool's guide: {exc}") from exc
        return poses

    def phantom(self, phantom: Any, loc_T_patient: np.ndarray | None, patient_T_image: np.ndarray | None) -> Phantom:
        self.check_keys(phantom, {"center_mm", "radius_mm", "fiducials"}, "phantom")
        try:
            center = np.asarray(self.need(phantom, "center_mm", "phantom."), dtype=float) * MM
            radius = float(self.need(phantom, "radius_mm", "phantom.")) * MM
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{self.where}: phantom: {exc}") from exc
        if center.shape != (3,) or not np.all(np.isfinite(center)) or not radius > 0.0:
            raise SceneError(f"{self.where}: phantom: need 3 finite center_mm and radius_mm > 0")
        if loc_T_patient is None:
            raise SceneError(f"{self.where}: phantom: needs frames.loc_T_patient (it is given in patient_drf)")
        fiducials = self.fiducials(phantom["fiducials"], patient_T_image) if "fiducials" in phantom else {}
        return Phantom(center, radius, fiducials)

    def fiducials(self, fiducials: Any, patient_T_image: np.ndarray | None) -> dict[str, np.ndarray]:
        """``phantom.fiducials``: name -> 3 finite numbers [mm] in ``image``, names unique and non-empty."""
        if not isinstance(fiducials, dict) or not fiducials:
            raise SceneError(f"{self.where}: phantom.fiducials must be a non-empty mapping of name -> [x, y, z] mm")
        if patient_T_image is None:
            raise SceneError(f"{self.where}: phantom.fiducials: needs frames.patient_T_image (they are given in "
                             f"{IMAGE})")
        points = {}
        for name, value in fiducials.items():
            if not isinstance(name, str) or not name.strip():
                raise SceneError(f"{self.where}: phantom.fiducials: a fiducial's name must be a non-empty string, "
                                 f"got {name!r}")
            points[name] = self.vector_mm(value, f"phantom.fiducials.{name}")
        return points

    def vector_mm(self, value: Any, key: str) -> np.ndarray:
        """Three finite numbers, read-only (3,) array."""
        try:
            vector = np.array(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{self.where}: '{key}': {exc}") from exc
        if vector.shape != (3,) or not np.all(np.isfinite(vector)):
            raise SceneError(f"{self.where}: '{key}' must be 3 finite numbers [mm], got {value!r}")
        vector.setflags(write=False)
        return vector

    def pointer(self, pointer: Any, phantom: Phantom | None) -> PointerSetup:
        """The ``pointer:`` section; the divot must lie outside the head."""
        keys = {"tip_mm", "divot_mm", "tremor_mm", "tremor_band_hz", "pivot_cone_deg", "pivot_period_s"}
        self.check_keys(pointer, keys, "pointer")
        missing = sorted(keys - set(pointer))
        if missing:
            raise SceneError(f"{self.where}: missing 'pointer.{missing[0]}'")
        tip, divot = (self.vector_mm(pointer[key], f"pointer.{key}") for key in ("tip_mm", "divot_mm"))
        try:
            tremor, cone, period = (float(pointer[key]) for key in ("tremor_mm", "pivot_cone_deg", "pivot_period_s"))
            low, high = (float(v) for v in pointer["tremor_band_hz"])
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{self.where}: pointer: {exc} (tremor_mm, pivot_cone_deg, pivot_period_s: numbers; "
                             f"tremor_band_hz: [low, high])") from exc
        problems = [text for bad, text in (
            (not 10.0 <= np.linalg.norm(tip) <= 500.0, "tip_mm must be 10-500 mm from the pointer's origin"),
            (not 0.0 <= tremor <= 5.0, f"tremor_mm must be in [0, 5], got {tremor}"),
            (not 0.0 < low < high <= 50.0, f"tremor_band_hz needs 0 < low < high <= 50, got [{low}, {high}]"),
            (not 5.0 <= cone <= 60.0, f"pivot_cone_deg must be in [5, 60], got {cone}"),
            (not 0.5 <= period <= 60.0, f"pivot_period_s must be in [0.5, 60], got {period}")) if bad]
        if phantom is not None and np.linalg.norm(divot * MM - phantom.center) <= phantom.radius_m:
            problems.append("divot_mm lies inside the phantom head")
        if problems:
            raise SceneError(f"{self.where}: pointer: {problems[0]}")
        return PointerSetup(tip, divot, tremor, (low, high), cone, period)

    def ready(self, reference: Any) -> np.ndarray | None:
        self.check_keys(reference, {"ready_base_T_tcp"}, "reference")
        return self.pose(reference, "ready_base_T_tcp", "reference.") if "ready_base_T_tcp" in reference else None

    def bodies(self, bodies: Any, with_patient: bool, with_pointer: bool) -> dict[str, RigidBody]:
        self.check_keys(bodies, {BASE_DRF, TOOL, PATIENT_DRF, POINTER}, "rigid_bodies")
        if (PATIENT_DRF in bodies) != with_patient:
            raise SceneError(f"{self.where}: rigid_bodies.{PATIENT_DRF} and frames.loc_T_patient go together")
        if (POINTER in bodies) != with_pointer:
            raise SceneError(f"{self.where}: rigid_bodies.{POINTER} and the 'pointer' section go together")
        if with_pointer and not with_patient:
            raise SceneError(f"{self.where}: pointer: needs the patient DRF (the hand works in {PATIENT_DRF})")
        names = (BASE_DRF, TOOL) + ((PATIENT_DRF,) if with_patient else ()) + ((POINTER,) if with_pointer else ())
        return {name: self.rigid_body(name, self.need(bodies, name, "rigid_bodies.")) for name in names}

    def rigid_body(self, name: str, body: Any) -> RigidBody:
        self.check_keys(body, {"markers_mm", "normal", "normals"}, f"rigid_bodies.{name}")
        try:
            markers = np.asarray(self.need(body, "markers_mm", f"rigid_bodies.{name}."), dtype=float) * MM
            if "normals" in body and "normal" in body:
                raise ValueError("give either 'normal' (one for all markers) or 'normals', not both")
            normals = np.asarray(body.get("normals", body.get("normal", [0.0, 0.0, 1.0])), dtype=float)
            return RigidBody(name, markers, normals)
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{self.where}: rigid_bodies.{name}: {exc}") from exc

    def tracker(self, tracker: Any) -> TrackerConfig:
        self.check_keys(tracker, {f.name for f in dataclasses.fields(TrackerConfig)}, "tracker")
        try:
            values = {"volume": self.volume(tracker["volume"])} if "volume" in tracker else {}
            values.update({k: int(v) if k == "min_markers" else float(v) for k, v in tracker.items() if k != "volume"})
            return TrackerConfig(**values)
        except SceneError:
            raise
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{self.where}: tracker: {exc}") from exc

    def volume(self, volume: Any) -> MeasurementVolume:
        self.check_keys(volume, {f.name for f in dataclasses.fields(MeasurementVolume)}, "tracker.volume")
        return MeasurementVolume(**{k: float(v) for k, v in volume.items()})
