"""Analysis of a recorded targeting run, from the bag's topics alone (ROS-free).

Every targeting goal is found from ``/targeting/iteration`` (grouped by ``goal_id``) and
``/targeting/result``. Per iteration it reports the error the tracker saw (from the message)
and the *true* error, computed from the ground truth: the last ``/lwr/ground_truth/tcp_pose``
stamped at or before the iteration's stamp (the robot is still then; the next motion starts
after it), composed with the scene's true frames,
``loc_T_tool_true = loc_T_drf @ drf_T_base @ base_T_tcp_true @ tcp_T_tool``, and
``R_true = inv(loc_T_tool_true) @ loc_T_target``. Matching uses the publishers' header
stamps (immune to the recorder's scheduling), or the bag's reception times when a stream is
not stamped; the times reported are the bag's.

Bags recorded before the messages carried confidence bounds and frame counts hold the older
definitions (a bag embeds the schema it was written with): those fields are read by name and
are None when absent. The *truth check* (:class:`TruthCheck`) asks of every CONVERGED goal
whether its true error is within the goal's tolerances — the claim CONVERGED makes.

Use :func:`analyse_bag` (returns an :class:`Analysis`), :func:`summary_table`,
:func:`to_json`; plots and the HTML report are in :mod:`targeting_bag.report`.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import math
import os
import pathlib
from typing import Any

import numpy as np

from targeting_bag.bagfile import BagError, open_bag
from targeting_bag.cell_view import CellCollector, CellView
from targeting_bag.plan_view import PLAN_COLUMNS, PlanCollector, PlanView, plan_rows
from targeting_core import contract, se3
from targeting_core.line import load_tool_definition
from tracker_sim.scene import SceneError, default_scene_path, load_scene

ITERATION_TOPIC = "/targeting/iteration"
RESULT_TOPIC = "/targeting/result"
GROUND_TRUTH_TOPIC = "/lwr/ground_truth/tcp_pose"
CALIBRATION_TOPIC = "/calibration/hand_eye"
GROUND_TRUTH_MAX_AGE_S = 5.0
"""A ground-truth sample older than this (before the iteration) is not used."""

CONVERGED = "CONVERGED"
STATUS_NAMES = {0: CONVERGED, 1: "MAX_ITERATIONS", 2: "DIVERGED", 3: "TOOL_NOT_VISIBLE",
                4: "ROBOT_FAILED", 5: "INVALID_GOAL", 6: "NO_CALIBRATION", 7: "CANCELED"}
NO_RESULT = "NO_RESULT"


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
    ``frames`` keys only. Raises BagError (one line) when neither works."""
    try:
        where = path if path else default_scene_path()
        scene = load_scene(where)
        frames = {contract.BASE_DRF: scene.frame_T_loc(contract.BASE_DRF)}
        if scene.loc_T_patient is not None:
            frames[contract.PATIENT_DRF] = scene.frame_T_loc(contract.PATIENT_DRF)
        return SceneTruth(scene.loc_T_drf, scene.drf_T_base, scene.tcp_T_tool, str(where), frames, scene.tool_T_tip)
    except SceneError as exc:
        problem = str(exc)
    if path is None:
        raise BagError(f"scene: {problem}")
    import yaml

    try:
        frames = yaml.safe_load(pathlib.Path(path).read_text())["frames"]
        return SceneTruth(*(se3.pose_from_dict(frames[k]) for k in ("loc_T_drf", "drf_T_base",
                                                                     "tcp_T_tool")), str(path))
    except (OSError, yaml.YAMLError, KeyError, TypeError, se3.PoseError) as exc:
        raise BagError(f"scene {path}: cannot read its frames ({problem or exc})") from None


# --------------------------------------------------------------------------- results

@dataclasses.dataclass
class IterationRecord:
    """One measurement j of a goal."""

    iteration: int
    time_s: float                      # reception time, seconds from the bag's start
    translation_error_mm: float        # as the tracker saw it
    rotation_error_deg: float
    true_translation_error_mm: float | None
    true_rotation_error_deg: float | None
    clamped: bool
    tool_in_target_mm: list[float]     # measured tool position in the target frame [mm]
    true_tool_in_target_mm: list[float] | None
    tool_samples_spread_mm: float
    samples: int | None                # tracker frames in the measurement
    translation_error_bound_mm: float | None   # upper confidence bounds of the errors
    rotation_error_bound_deg: float | None
    translation_error_lower_mm: float | None   # lower confidence bounds
    rotation_error_lower_deg: float | None
    confidence: float | None           # of the bounds
    measure_time_s: float | None       # wall time of the measurement, if the message has it
    move_time_s: float | None          # wall time of the move before it, if the message has it
    interval_s: float | None           # time since the previous measurement of this goal


@dataclasses.dataclass
class CalibrationRecord:
    """The hand-eye calibration last published before the goal started."""

    method: str
    sample_count: int
    translation_rms_mm: float
    rotation_rms_deg: float
    tcp_T_tool: dict                   # X_hat as {"position", "orientation"} (m, xyzw)
    drf_T_base: dict                   # Y_hat
    x_error_mm: float | None           # |translation(inv(X_true) @ X_hat)| against the scene
    x_error_deg: float | None
    y_error_mm: float | None
    y_error_deg: float | None


@dataclasses.dataclass
class GoalRecord:
    """One targeting goal: its outcome and its iterations."""

    index: int
    goal_id: str
    status: str
    message: str
    has_result: bool
    iterations: int                    # corrective moves made
    translation_error_mm: float | None
    rotation_error_deg: float | None
    true_translation_error_mm: float | None
    true_rotation_error_deg: float | None
    translation_tolerance_mm: float | None
    rotation_tolerance_deg: float | None
    translation_error_bound_mm: float | None   # upper confidence bounds of the final errors
    rotation_error_bound_deg: float | None
    confidence: float | None           # of the bounds (None: the bag does not say)
    samples: int | None                # tracker frames in the final measurement
    frames: int | None                 # tracker frames over the whole goal
    truly_within: bool | None          # true errors within the tolerances (None: unknown)
    gain: float | None
    injected_calibration_error_deg: float | None
    injected_calibration_error_axis: list[float] | None
    target_mm: list[float] | None      # target position in the localizer frame [mm]
    target_orientation_xyzw: list[float] | None
    start_s: float
    duration_s: float | None           # as the targeting node reported it, else from the times
    mean_iteration_time_s: float | None
    calibration: CalibrationRecord | None
    history: list[IterationRecord]
    action: str = ""                   # "iterative_targeting" or "align_trajectory" ("" : the bag does not say)
    trajectory: str = ""               # AlignTrajectory: the plan trajectory's name


@dataclasses.dataclass
class Analysis:
    """Everything :func:`analyse_bag` found in a bag."""

    bag: str
    cut_short: bool
    cut_short_reason: str
    duration_s: float
    message_counts: dict[str, int]
    metadata: dict[str, str]
    scene: str | None
    true_error_note: str
    goals: list[GoalRecord]
    truth_check: TruthCheck
    cell: CellView | None = None
    """The cell from the bag's /tf, /tf_static and markers (:mod:`targeting_bag.cell_view`)."""
    cell_note: str = ""
    """Why there is no (complete) view of the cell, e.g. a bag recorded before /tf."""
    plan: PlanView | None = None
    """The AlignTrajectory goals grouped by plan trajectory (:mod:`targeting_bag.plan_view`)."""

    def goal(self, goal_id: str) -> GoalRecord:
        return next(g for g in self.goals if g.goal_id == goal_id)


# --------------------------------------------------------------------------- helpers

def _pose(msg_pose) -> np.ndarray | None:
    """4x4 of a rosbags geometry_msgs/Pose, None if it is not a valid pose."""
    xyz = np.array([msg_pose.position.x, msg_pose.position.y, msg_pose.position.z], dtype=float)
    quat = np.array([msg_pose.orientation.x, msg_pose.orientation.y, msg_pose.orientation.z,
                     msg_pose.orientation.w], dtype=float)
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(quat))):
        return None
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-3:
        return None
    return se3.pose_from_xyz_quat(xyz, quat / norm)


def _finite(value: float) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def _field(msg, name: str) -> float | None:
    """A float field by name: None when the bag's definition lacks it or it is not finite."""
    return _finite(getattr(msg, name, None)) if msg is not None else None


def _count(msg, name: str) -> int | None:
    """A count field by name: None when the bag's definition lacks it."""
    value = getattr(msg, name, None) if msg is not None else None
    return int(value) if value is not None else None


def _confidence(msg) -> float | None:
    """The confidence of a message's bounds; 0 (a goal refused before any measurement) is none."""
    value = _field(msg, "confidence")
    return value if value is not None and value > 0.0 else None


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class _Samples:
    """Poses sorted by time, for "the last one at or before t" look-ups."""

    def __init__(self, pairs: list[tuple[float, np.ndarray]]) -> None:
        pairs = sorted(pairs, key=lambda p: p[0])
        self.times = [t for t, _ in pairs]
        self.poses = [pose for _, pose in pairs]

    def before(self, time_s: float) -> np.ndarray | None:
        i = bisect.bisect_right(self.times, time_s) - 1
        if i < 0 or time_s - self.times[i] > GROUND_TRUTH_MAX_AGE_S:
            return None
        return self.poses[i]


class _GroundTruth:
    """``/lwr/ground_truth/tcp_pose`` samples, by header stamp and by bag time."""

    def __init__(self) -> None:
        self._stamped: list[tuple[float, np.ndarray]] = []
        self._recorded: list[tuple[float, np.ndarray]] = []
        self._by_stamp = self._by_record = None

    def add(self, record_s: float, stamp_s: float, base_T_tcp: np.ndarray | None) -> None:
        if base_T_tcp is not None:
            self._recorded.append((record_s, base_T_tcp))
            if stamp_s > 0.0:
                self._stamped.append((stamp_s, base_T_tcp))

    @property
    def times(self) -> list[float]:
        return [t for t, _ in self._recorded]

    def before(self, record_s: float, stamp_s: float) -> np.ndarray | None:
        """The sample stamped last at or before ``stamp_s`` (when both streams are stamped),
        else the one recorded last at or before ``record_s``; None if it is too old."""
        if self._by_stamp is None:
            self._by_stamp, self._by_record = _Samples(self._stamped), _Samples(self._recorded)
        if stamp_s > 0.0 and self._stamped:
            return self._by_stamp.before(stamp_s)
        return self._by_record.before(record_s)


# --------------------------------------------------------------------------- analysis

def analyse_bag(path: str | os.PathLike, scene: SceneTruth | None = None,
                scene_note: str = "") -> Analysis:
    """Read a bag and analyse every targeting goal in it. Without ``scene`` the true errors
    are not computed (``scene_note`` says why). Raises BagError for an unreadable bag."""
    with open_bag(path) as bag:
        topics = bag.topics()
        wanted = [t for t in (ITERATION_TOPIC, RESULT_TOPIC, GROUND_TRUTH_TOPIC, CALIBRATION_TOPIC,
                              contract.TF, contract.TF_STATIC, contract.MARKERS, *PlanCollector.TOPICS)
                  if t in topics]
        plan = PlanCollector()
        cell = CellCollector()
        counts = {c.topic: c.msgcount for c in bag.connections}
        start_ns = bag.start_ns
        iterations: dict[str, list[tuple[float, Any]]] = {}
        results: dict[str, tuple[float, Any]] = {}
        calibrations: list[tuple[float, Any]] = []
        ground_truth = _GroundTruth()
        for record in bag.messages(wanted):
            t = (record.timestamp_ns - start_ns) * 1e-9
            msg = record.msg
            if record.topic == ITERATION_TOPIC:
                iterations.setdefault(msg.goal_id, []).append((t, msg))
                plan.add_iteration(msg)
            elif record.topic == RESULT_TOPIC:
                results[msg.goal_id] = (t, msg)
                plan.add_result(msg)
            elif record.topic in PlanCollector.TOPICS:
                plan.add_reference(record.topic, msg)
            elif record.topic == GROUND_TRUTH_TOPIC:
                ground_truth.add(t, _stamp_s(msg.header), _pose(msg.pose))
            elif record.topic == CALIBRATION_TOPIC:
                calibrations.append((t, msg))
            elif record.topic in (contract.TF, contract.TF_STATIC):
                cell.add_tf(msg, static=record.topic == contract.TF_STATIC)
            elif record.topic == contract.MARKERS:
                cell.add_markers(msg)
        duration = bag.duration_s
        custom = dict(bag.custom_data)
        cut_short, reason = bag.cut_short, bag.cut_short_reason

    view, cell_note = cell.view()
    if scene is None:
        note = scene_note or "no scene given"
    elif not ground_truth.times:
        note = f"no {GROUND_TRUTH_TOPIC} messages in the bag"
    else:
        note = ""
    first_time = {gid: its[0][0] for gid, its in iterations.items()}
    first_time.update({gid: r[0] for gid, r in results.items() if gid not in first_time})
    goals = []
    for index, goal_id in enumerate(sorted(first_time, key=first_time.get)):
        goals.append(_goal(index, goal_id, iterations.get(goal_id, []), results.get(goal_id),
                           calibrations, ground_truth, scene if not note else None,
                           first_time[goal_id]))
    return Analysis(bag=str(path), cut_short=cut_short, cut_short_reason=reason,
                    duration_s=duration, message_counts=counts, metadata=custom,
                    scene=scene.path if scene is not None else None, true_error_note=note,
                    goals=goals, truth_check=truth_check(goals, note), cell=view,
                    cell_note=cell_note or (view.note if view is not None else ""),
                    plan=plan.view(load_tool_definition().tool_T_tip, _phantom(scene)))


def _phantom(scene: SceneTruth | None) -> tuple[np.ndarray, float] | None:
    """The scene's phantom head (centre in patient_drf, radius), when the scene file has one."""
    if scene is None:
        return None
    try:
        phantom = load_scene(scene.path).phantom
    except SceneError:
        return None
    return None if phantom is None else (phantom.center, phantom.radius_m)


def _goal(index, goal_id, its, result, calibrations, ground_truth, scene, start_s) -> GoalRecord:
    its = sorted(its, key=lambda item: (item[1].iteration, item[0]))
    history: list[IterationRecord] = []
    loc_T_target = None
    previous_t = None
    for t, msg in its:
        loc_T_target = _pose(msg.target.pose)
        loc_T_tool = _pose(msg.measured_tool_pose.pose)
        in_target = (se3.inverse(loc_T_target) @ loc_T_tool)[:3, 3] * 1000.0 \
            if loc_T_target is not None and loc_T_tool is not None else np.full(3, np.nan)
        true_mm = true_deg = true_in_target = None
        if scene is not None and loc_T_target is not None:
            base_T_tcp_true = ground_truth.before(t, _stamp_s(msg.header))
            loc_T_tool_true = None if base_T_tcp_true is None else scene.frame_T_target_frame(
                msg.target.header.frame_id, base_T_tcp_true, getattr(msg, "action", "") == "align_trajectory")
            if loc_T_tool_true is not None:
                true_mm, true_deg = map(float, se3.distance_mm_deg(loc_T_tool_true, loc_T_target))
                true_in_target = [float(v) for v in
                                  (se3.inverse(loc_T_target) @ loc_T_tool_true)[:3, 3] * 1000.0]
        history.append(IterationRecord(
            iteration=int(msg.iteration), time_s=t,
            translation_error_mm=float(msg.translation_error_mm),
            rotation_error_deg=float(msg.rotation_error_deg),
            true_translation_error_mm=true_mm, true_rotation_error_deg=true_deg,
            clamped=bool(msg.clamped), tool_in_target_mm=[float(v) for v in in_target],
            true_tool_in_target_mm=true_in_target,
            tool_samples_spread_mm=float(msg.tool_samples_spread_mm),
            samples=_count(msg, "samples"),
            translation_error_bound_mm=_field(msg, "translation_error_bound_mm"),
            rotation_error_bound_deg=_field(msg, "rotation_error_bound_deg"),
            translation_error_lower_mm=_field(msg, "translation_error_lower_mm"),
            rotation_error_lower_deg=_field(msg, "rotation_error_lower_deg"),
            confidence=_confidence(msg),
            measure_time_s=_finite(getattr(msg, "measure_time", None)),
            move_time_s=_finite(getattr(msg, "move_time", None)) if msg.iteration else None,
            interval_s=None if previous_t is None else t - previous_t))
        previous_t = t
    last = history[-1] if history else None
    first_msg = its[0][1] if its else None
    result_msg = result[1] if result else None
    if result_msg is not None:
        status = result_msg.status_name or STATUS_NAMES.get(int(result_msg.status), str(result_msg.status))
        target_pose = _pose(result_msg.target.pose)
    else:
        status = NO_RESULT
        target_pose = loc_T_target
    if target_pose is None and loc_T_target is not None:
        target_pose = loc_T_target
    xyz, quat = se3.xyz_quat_from_pose(target_pose) if target_pose is not None else (None, None)
    intervals = [h.interval_s for h in history if h.interval_s is not None]
    duration = _finite(result_msg.duration) if result_msg is not None else None
    if duration is None and history:
        duration = history[-1].time_s - history[0].time_s
    calibration = _calibration_before(calibrations, start_s, scene)
    tol_mm = _field(result_msg, "translation_tolerance_mm")
    tol_deg = _field(result_msg, "rotation_tolerance_deg")
    true_mm = last.true_translation_error_mm if last else None
    true_deg = last.true_rotation_error_deg if last else None
    counts = [h.samples for h in history]
    frames = _count(result_msg, "frames") if result_msg is not None else (
        sum(counts) if counts and None not in counts else None)
    return GoalRecord(
        index=index, goal_id=goal_id, status=status,
        message=result_msg.message if result_msg is not None else "",
        has_result=result_msg is not None,
        iterations=int(result_msg.iterations) if result_msg is not None else (
            last.iteration if last else 0),
        translation_error_mm=_finite(result_msg.translation_error_mm) if result_msg is not None
        else (last.translation_error_mm if last else None),
        rotation_error_deg=_finite(result_msg.rotation_error_deg) if result_msg is not None
        else (last.rotation_error_deg if last else None),
        true_translation_error_mm=true_mm, true_rotation_error_deg=true_deg,
        translation_tolerance_mm=tol_mm, rotation_tolerance_deg=tol_deg,
        translation_error_bound_mm=_field(result_msg, "translation_error_bound_mm") if result_msg is not None
        else (last.translation_error_bound_mm if last else None),
        rotation_error_bound_deg=_field(result_msg, "rotation_error_bound_deg") if result_msg is not None
        else (last.rotation_error_bound_deg if last else None),
        confidence=_confidence(result_msg) if result_msg is not None else (last.confidence if last else None),
        samples=_count(result_msg, "samples") if result_msg is not None else (last.samples if last else None),
        frames=frames,
        truly_within=truly_within(true_mm, true_deg, tol_mm, tol_deg),
        gain=float(result_msg.gain) if result_msg is not None else (
            float(first_msg.gain) if first_msg is not None else None),
        injected_calibration_error_deg=float(result_msg.injected_calibration_error_deg)
        if result_msg is not None else (float(first_msg.injected_calibration_error_deg)
                                        if first_msg is not None else None),
        injected_calibration_error_axis=[float(v) for v in result_msg.injected_calibration_error_axis]
        if result_msg is not None else None,
        target_mm=[float(v) * 1000.0 for v in xyz] if xyz is not None else None,
        target_orientation_xyzw=[float(v) for v in quat] if quat is not None else None,
        start_s=start_s, duration_s=duration,
        mean_iteration_time_s=float(np.mean(intervals)) if intervals else None,
        calibration=calibration, history=history,
        action=getattr(result_msg, "action", "") if result_msg is not None else getattr(first_msg, "action", ""),
        trajectory=getattr(result_msg, "trajectory", "") if result_msg is not None else "")


def _calibration_before(calibrations, start_s: float, scene: SceneTruth | None) -> CalibrationRecord | None:
    before = [msg for t, msg in calibrations if t <= start_s]
    if not before:
        return None
    msg = before[-1]
    tcp_T_tool_hat = _pose(msg.tcp_t_tool)
    drf_T_base_hat = _pose(msg.drf_t_base)
    x_mm = x_deg = y_mm = y_deg = None
    if scene is not None and tcp_T_tool_hat is not None and drf_T_base_hat is not None:
        x_mm, x_deg = map(float, se3.distance_mm_deg(scene.tcp_T_tool, tcp_T_tool_hat))
        y_mm, y_deg = map(float, se3.distance_mm_deg(scene.drf_T_base, drf_T_base_hat))
    return CalibrationRecord(
        method=msg.method, sample_count=int(msg.sample_count),
        translation_rms_mm=float(msg.translation_rms_mm), rotation_rms_deg=float(msg.rotation_rms_deg),
        tcp_T_tool=se3.pose_to_dict(tcp_T_tool_hat) if tcp_T_tool_hat is not None else {},
        drf_T_base=se3.pose_to_dict(drf_T_base_hat) if drf_T_base_hat is not None else {},
        x_error_mm=x_mm, x_error_deg=x_deg, y_error_mm=y_mm, y_error_deg=y_deg)


# --------------------------------------------------------------------------- truth check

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
    converged = [g for g in goals if g.status == CONVERGED]
    checked = [g for g in converged if g.truly_within is not None]
    outside = [describe_outside(f"G{g.index + 1} ({g.goal_id[:8]})", g.true_translation_error_mm,
                                g.true_rotation_error_deg, g.translation_tolerance_mm, g.rotation_tolerance_deg)
               for g in checked if not g.truly_within]
    missing = len(converged) - len(checked)
    return TruthCheck(len(converged), len(checked), outside,
                      (note or "no ground truth at the final measurement") if missing else "")


# --------------------------------------------------------------------------- output

def _fmt(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


SUMMARY_COLUMNS = ("#", "goal", "N [deg]", "status", "iter", "tracker mm", "bound mm", "tracker deg",
                   "bound deg", "true mm", "true deg", "frames", "time s", "s/iter")


def _count_text(value: int | None) -> str:
    return "-" if value is None else str(value)


def summary_rows(analysis: Analysis) -> list[list[str]]:
    """The summary table's rows (strings), one per goal; ``-`` where the bag does not say."""
    return [[str(g.index + 1), g.goal_id[:8], _fmt(g.injected_calibration_error_deg, 1), g.status,
             str(g.iterations), _fmt(g.translation_error_mm, 3), _fmt(g.translation_error_bound_mm, 3),
             _fmt(g.rotation_error_deg, 4), _fmt(g.rotation_error_bound_deg, 4),
             _fmt(g.true_translation_error_mm, 3), _fmt(g.true_rotation_error_deg, 4),
             _count_text(g.frames), _fmt(g.duration_s, 2), _fmt(g.mean_iteration_time_s, 3)]
            for g in analysis.goals]


def text_table(columns, rows) -> str:
    widths = [max(len(str(c)), *(len(r[i]) for r in rows)) if rows else len(str(c))
              for i, c in enumerate(columns)]
    lines = ["  ".join(str(c).rjust(w) for c, w in zip(columns, widths, strict=True)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def summary_table(analysis: Analysis) -> str:
    """The text printed by ``scripts/analyse``: a header and one row per goal."""
    lines = [f"bag: {analysis.bag}  ({analysis.duration_s:.1f} s, "
             f"{sum(analysis.message_counts.values())} messages, {len(analysis.goals)} goal(s))"]
    if analysis.cut_short:
        lines.append(f"CUT SHORT: {analysis.cut_short_reason}; read up to where it ends")
    for key in ("git_describe", "seed"):
        if analysis.metadata.get(key):
            lines.append(f"{key}: {analysis.metadata[key]}")
    if analysis.true_error_note:
        lines.append(f"true errors not computed: {analysis.true_error_note}")
    if analysis.cell_note:
        lines.append(f"3-D view of the cell: {analysis.cell_note}")
    if analysis.goals:
        lines.append(text_table(SUMMARY_COLUMNS, summary_rows(analysis)))
        confidences = sorted({g.confidence for g in analysis.goals if g.confidence is not None})
        if confidences:
            lines.append("bounds: upper confidence bounds at " + ", ".join(f"{c:.2%}" for c in confidences)
                         + "; frames: tracker frames over the goal")
        lines += analysis.truth_check.lines()
    else:
        lines.append(f"no targeting goals in the bag (no {ITERATION_TOPIC} or {RESULT_TOPIC} messages)")
    if analysis.plan is not None:
        lines.append(f"plan: {len(analysis.plan.trajectories)} trajectories in {analysis.plan.frame} "
                     "(AlignTrajectory goals by trajectory, the last goal of each)"
                     + (f"; {analysis.plan.note}" if analysis.plan.note else ""))
        lines.append(text_table(PLAN_COLUMNS, plan_rows(analysis.plan)))
    return "\n".join(lines)


def _clean(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


def to_dict(analysis: Analysis) -> dict:
    """Plain data (JSON-safe: NaN and infinities become null)."""
    return _clean(dataclasses.asdict(analysis))


def to_json(analysis: Analysis) -> str:
    return json.dumps(to_dict(analysis), indent=2, allow_nan=False)
