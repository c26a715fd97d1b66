"""The scene's true frames and the truth check of a run's goals (ROS-free).

:func:`load_scene_truth` reads the frames the true error needs from a scene file;
:func:`truth_check` asks of every CONVERGED goal whether its true error is within the goal's
tolerances — the claim CONVERGED makes.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import TYPE_CHECKING

import numpy as np

from targeting_bag.bagfile import BagError
from targeting_core import contract, se3
from tracker_sim.scene import SceneError, default_scene_path, load_scene

if TYPE_CHECKING:
    from targeting_bag.records import GoalRecord


@dataclasses.dataclass(frozen=True)
class SceneTruth:
    """The scene's true frames the true error needs (4x4, metres)."""

    loc_T_drf: np.ndarray
    drf_T_base: np.ndarray
    tcp_T_tool: np.ndarray
    path: str
    frame_T_loc: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    """The localizer in each goal frame the scene knows (a goal's target may be held in a DRF)."""
    tool_T_tip: np.ndarray | None = None
    """The true guide (AlignTrajectory's targets are tip poses)."""
    patient_T_image: np.ndarray | None = None
    """The true pose of the planning image space in the patient DRF (None: the scene has none)."""
    head_center_m: np.ndarray | None = None
    """The phantom head's centre (3,) in ``patient_drf`` (None: the scene has no phantom)."""

    def loc_T_tool(self, base_T_tcp_true: np.ndarray) -> np.ndarray:
        return self.loc_T_drf @ self.drf_T_base @ base_T_tcp_true @ self.tcp_T_tool

    def frame_T_target_frame(self, frame: str, base_T_tcp_true: np.ndarray, align: bool) -> np.ndarray | None:
        """The true pose a goal's target in ``frame`` is compared with: the tool's, or for
        AlignTrajectory the guide tip's; None for a frame the scene does not know."""
        frame_T_loc = np.eye(4) if frame in ("", contract.LOCALIZER) else self.frame_T_loc.get(frame)
        if frame_T_loc is None or (align and self.tool_T_tip is None):
            return None
        return frame_T_loc @ self.loc_T_tool(base_T_tcp_true) @ (self.tool_T_tip if align else np.eye(4))


def load_scene_truth(path: str | os.PathLike | None = None) -> SceneTruth:
    """The true frames of a scene YAML (default: tracker_sim's default scene).

    Uses ``tracker_sim.scene.load_scene`` (full validation); a file it rejects is read for its
    ``frames`` keys (``loc_T_drf``, ``drf_T_base``, ``tcp_T_tool``; ``loc_T_patient``,
    ``tool_T_tip`` and ``patient_T_image`` when present) and ``phantom.center_mm`` only.
    Raises BagError (one line) when neither works."""
    try:
        where = path if path else default_scene_path()
        scene = load_scene(where)
        frames = {contract.BASE_DRF: scene.frame_T_loc(contract.BASE_DRF)}
        if scene.loc_T_patient is not None:
            frames[contract.PATIENT_DRF] = scene.frame_T_loc(contract.PATIENT_DRF)
        return SceneTruth(scene.loc_T_drf, scene.drf_T_base, scene.tcp_T_tool, str(where), frames, scene.tool_T_tip,
                          scene.patient_T_image, None if scene.phantom is None else scene.phantom.center)
    except SceneError as exc:
        problem = str(exc)
    if path is None:
        raise BagError(f"scene: {problem}")
    return _frames_only(pathlib.Path(path), problem)


def _frames_only(path: pathlib.Path, problem: str) -> SceneTruth:
    """The truth of a scene file that holds only (some of) the frames."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
        frames = data["frames"]
        required = (se3.pose_from_dict(frames[k]) for k in ("loc_T_drf", "drf_T_base", "tcp_T_tool"))
        optional = {k: se3.pose_from_dict(frames[k]) if k in frames else None
                    for k in ("loc_T_patient", "tool_T_tip", "patient_T_image")}
        center = (data.get("phantom") or {}).get("center_mm")
        frame_T_loc = {} if optional["loc_T_patient"] is None else {
            contract.PATIENT_DRF: se3.inverse(optional["loc_T_patient"])}
        return SceneTruth(*required, str(path), frame_T_loc, optional["tool_T_tip"], optional["patient_T_image"],
                          None if center is None else np.asarray(center, dtype=float).reshape(3) * 1e-3)
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError, se3.PoseError) as exc:
        raise BagError(f"scene {path}: cannot read its frames ({problem or exc})") from None


def truly_within(true_mm: float | None, true_deg: float | None, tol_mm: float | None,
                 tol_deg: float | None) -> bool | None:
    """Both true errors strictly within their tolerances (the loop's own test); None when
    any of the four is unknown."""
    if None in (true_mm, true_deg, tol_mm, tol_deg):
        return None
    return bool(true_mm < tol_mm and true_deg < tol_deg)


@dataclasses.dataclass
class TruthCheck:
    """CONVERGED goals against the ground truth: CONVERGED claims the true error is within
    tolerance, and this counts how often that held."""

    converged: int                     # CONVERGED goals
    checked: int                       # of them with a known true error
    outside: list[str]                 # the ones truly outside, one description each
    note: str = ""                     # why some were not checked

    @property
    def within(self) -> int:
        return self.checked - len(self.outside)

    @property
    def ok(self) -> bool:
        """No checked CONVERGED goal is truly outside its tolerance."""
        return not self.outside

    def summary(self) -> str:
        """``truth check: 9/10 CONVERGED goals truly within tolerance`` and what was left out."""
        if not self.converged:
            return "truth check: no CONVERGED goals"
        line = f"truth check: {self.within}/{self.checked} CONVERGED goals truly within tolerance"
        if self.checked < self.converged:
            line += f" ({self.converged - self.checked} without a true error"
            line += f": {self.note})" if self.note else ")"
        return line

    def lines(self) -> list[str]:
        return [self.summary()] + [f"  truly outside: {o}" for o in self.outside]


def describe_outside(label: str, true_mm: float, true_deg: float, tol_mm: float, tol_deg: float) -> str:
    """One goal truly outside its tolerance, for :attr:`TruthCheck.outside`."""
    return f"{label}: true {true_mm:.3f} mm, {true_deg:.4f} deg (tolerance {tol_mm:g} mm, {tol_deg:g} deg)"


def truth_check(goals: list[GoalRecord], note: str = "") -> TruthCheck:
    """The truth check of a bag's goals (``note``: why true errors may be missing)."""
    converged = [g for g in goals if g.status == contract.Status.CONVERGED.name]
    checked = [g for g in converged if g.truly_within is not None]
    outside = [describe_outside(f"G{g.index + 1} ({g.goal_id[:8]})", g.true_translation_error_mm,
                                g.true_rotation_error_deg, g.translation_tolerance_mm, g.rotation_tolerance_deg)
               for g in checked if not g.truly_within]
    missing = len(converged) - len(checked)
    return TruthCheck(len(converged), len(checked), outside,
                      (note or "no ground truth at the final measurement") if missing else "")
