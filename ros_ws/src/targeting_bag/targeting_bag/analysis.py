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
are None when absent. The *truth check* (:class:`~targeting_bag.truth.TruthCheck`) asks of
every CONVERGED goal whether its true error is within the goal's tolerances — the claim
CONVERGED makes.

This module reads the bag; the records it fills are in :mod:`targeting_bag.records`, the
scene's truth and the truth check in :mod:`targeting_bag.truth`, the tables and the JSON in
:mod:`targeting_bag.summary` (all importable from here). Use :func:`analyse_bag` (returns an
:class:`Analysis`), :func:`summary_table`, :func:`to_json`; plots and the HTML report are in
:mod:`targeting_bag.report`.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import os
from typing import Any

import numpy as np

from targeting_bag.bagfile import open_bag
from targeting_bag.cell_view import CellCollector
from targeting_bag.plan_view import PlanCollector
from targeting_bag.records import NO_RESULT, Analysis, CalibrationRecord, GoalRecord, IterationRecord
from targeting_bag.registration_view import RegistrationCollector
from targeting_bag.summary import (
    SUMMARY_COLUMNS,
    count_text,
    number_text,
    summary_rows,
    summary_table,
    text_table,
    to_dict,
    to_json,
)
from targeting_bag.truth import SceneTruth, TruthCheck, describe_outside, load_scene_truth, truly_within, truth_check
from targeting_core import contract, se3
from targeting_core.line import load_tool_definition
from tracker_sim.scene import SceneError, load_scene

__all__ = [
    "GROUND_TRUTH_MAX_AGE_S", "NO_RESULT", "SUMMARY_COLUMNS", "Analysis", "CalibrationRecord", "GoalRecord",
    "IterationRecord", "SceneTruth", "TruthCheck", "analyse_bag", "count_text", "describe_outside", "goal_status",
    "load_scene_truth", "number_text", "summary_rows", "summary_table", "text_table", "to_dict", "to_json",
    "truly_within", "truth_check"]

GROUND_TRUTH_MAX_AGE_S = 5.0
"""A ground-truth sample older than this (before the iteration) is not used."""

_TF_TOPICS = (contract.TF, contract.TF_STATIC)


# --------------------------------------------------------------------------- message fields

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


def goal_status(result_msg) -> str:
    """The status a goal's TargetingResult names: its ``status_name``, else the contract's name
    of its ``status`` code (the number for a code the contract does not know);
    :data:`NO_RESULT` without a result."""
    if result_msg is None:
        return NO_RESULT
    return result_msg.status_name or contract.status_name(int(result_msg.status))


# --------------------------------------------------------------------------- ground truth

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


# --------------------------------------------------------------------------- reading the bag

@dataclasses.dataclass
class _Recording:
    """What the analysis reads of a bag, message by message (times: seconds from its start)."""

    iterations: dict[str, list[tuple[float, Any]]] = dataclasses.field(default_factory=dict)
    results: dict[str, tuple[float, Any]] = dataclasses.field(default_factory=dict)
    calibrations: list[tuple[float, Any]] = dataclasses.field(default_factory=list)
    ground_truth: _GroundTruth = dataclasses.field(default_factory=_GroundTruth)
    plan: PlanCollector = dataclasses.field(default_factory=PlanCollector)
    cell: CellCollector = dataclasses.field(default_factory=CellCollector)
    registration: RegistrationCollector = dataclasses.field(default_factory=RegistrationCollector)

    TOPICS = (contract.TARGETING_ITERATION, contract.TARGETING_RESULT, contract.LWR_GROUND_TRUTH_TCP_POSE,
              contract.CALIBRATION_HAND_EYE, *_TF_TOPICS, contract.MARKERS, *PlanCollector.TOPICS,
              *RegistrationCollector.TOPICS)
    """The topics it reads."""

    def add(self, topic: str, t: float, msg) -> None:
        if topic == contract.TARGETING_ITERATION:
            self.iterations.setdefault(msg.goal_id, []).append((t, msg))
            self.plan.add_iteration(msg)
            self.registration.add_iteration(t, msg)
        elif topic == contract.TARGETING_RESULT:
            self.results[msg.goal_id] = (t, msg)
            self.plan.add_result(msg)
            self.registration.add_result(t, msg)
        elif topic in RegistrationCollector.TOPICS:
            self.registration.add_registration(t, msg)
        elif topic in PlanCollector.TOPICS:
            self.plan.add_reference(topic, msg)
        elif topic == contract.LWR_GROUND_TRUTH_TCP_POSE:
            self.ground_truth.add(t, _stamp_s(msg.header), _pose(msg.pose))
        elif topic == contract.CALIBRATION_HAND_EYE:
            self.calibrations.append((t, msg))
        elif topic in _TF_TOPICS:
            self.cell.add_tf(msg, static=topic == contract.TF_STATIC)
        elif topic == contract.MARKERS:
            self.cell.add_markers(msg)

    def goals(self, scene: SceneTruth | None) -> list[GoalRecord]:
        """Every goal, in the order of its first message (true errors only with ``scene``)."""
        first_time = {gid: its[0][0] for gid, its in self.iterations.items()}
        first_time.update({gid: r[0] for gid, r in self.results.items() if gid not in first_time})
        return [_goal(index, goal_id, self.iterations.get(goal_id, []), self.results.get(goal_id),
                      self.calibrations, self.ground_truth, scene, first_time[goal_id])
                for index, goal_id in enumerate(sorted(first_time, key=first_time.get))]


def analyse_bag(path: str | os.PathLike, scene: SceneTruth | None = None,
                scene_note: str = "") -> Analysis:
    """Read a bag and analyse every targeting goal in it. Without ``scene`` the true errors
    are not computed (``scene_note`` says why). Raises BagError for an unreadable bag."""
    recording = _Recording()
    with open_bag(path) as bag:
        topics = bag.topics()
        counts = {c.topic: c.msgcount for c in bag.connections}
        start_ns = bag.start_ns
        for record in bag.messages([t for t in _Recording.TOPICS if t in topics]):
            recording.add(record.topic, (record.timestamp_ns - start_ns) * 1e-9, record.msg)
        duration = bag.duration_s
        custom = dict(bag.custom_data)
        cut_short, reason = bag.cut_short, bag.cut_short_reason

    view, cell_note = recording.cell.view()
    note = _true_error_note(scene, scene_note, recording.ground_truth)
    goals = recording.goals(scene if not note else None)
    return Analysis(bag=str(path), cut_short=cut_short, cut_short_reason=reason,
                    duration_s=duration, message_counts=counts, metadata=custom,
                    scene=scene.path if scene is not None else None, true_error_note=note,
                    goals=goals, truth_check=truth_check(goals, note), cell=view,
                    cell_note=cell_note or (view.note if view is not None else ""),
                    plan=recording.plan.view(load_tool_definition().tool_T_tip, _phantom(scene)),
                    registration=recording.registration.view(
                        {g.goal_id: g.index for g in goals}, scene, note,
                        lambda t, msg: _true_tip(t, msg, scene, recording.ground_truth)))


def _true_error_note(scene: SceneTruth | None, scene_note: str, ground_truth: _GroundTruth) -> str:
    """Why the true errors cannot be computed; empty when they can."""
    if scene is None:
        return scene_note or "no scene given"
    if not ground_truth.times:
        return f"no {contract.LWR_GROUND_TRUTH_TCP_POSE} messages in the bag"
    return ""


def _phantom(scene: SceneTruth | None) -> tuple[np.ndarray, float] | None:
    """The scene's phantom head (centre in patient_drf, radius), when the scene file has one."""
    if scene is None:
        return None
    try:
        phantom = load_scene(scene.path).phantom
    except SceneError:
        return None
    return None if phantom is None else (phantom.center, phantom.radius_m)


# --------------------------------------------------------------------------- goals

def _true_error(t: float, msg, loc_T_target: np.ndarray, scene: SceneTruth, ground_truth: _GroundTruth):
    """``(true mm, true deg, true tool position in the target frame [mm])`` of an iteration,
    Nones where the ground truth or the scene cannot say."""
    base_T_tcp_true = ground_truth.before(t, _stamp_s(msg.header))
    if base_T_tcp_true is None:
        return None, None, None
    loc_T_tool_true = scene.frame_T_target_frame(msg.target.header.frame_id, base_T_tcp_true,
                                                 getattr(msg, "action", "") == "align_trajectory")
    if loc_T_tool_true is None:
        return None, None, None
    true_mm, true_deg = map(float, se3.distance_mm_deg(loc_T_tool_true, loc_T_target))
    true_in_target = [float(v) for v in (se3.inverse(loc_T_target) @ loc_T_tool_true)[:3, 3] * 1000.0]
    return true_mm, true_deg, true_in_target


def _true_tip(t: float, msg, scene: SceneTruth, ground_truth: _GroundTruth) -> np.ndarray | None:
    """The true ``patient_T_tip`` at an iteration (None where the ground truth or the scene cannot say)."""
    base_T_tcp_true = ground_truth.before(t, _stamp_s(msg.header))
    return None if base_T_tcp_true is None else scene.frame_T_target_frame(contract.PATIENT_DRF, base_T_tcp_true, True)


def _iteration(t: float, msg, previous_t: float | None, loc_T_target: np.ndarray | None,
               scene: SceneTruth | None, ground_truth: _GroundTruth) -> IterationRecord:
    """The record of one TargetingIteration received at ``t``."""
    loc_T_tool = _pose(msg.measured_tool_pose.pose)
    in_target = (se3.inverse(loc_T_target) @ loc_T_tool)[:3, 3] * 1000.0 \
        if loc_T_target is not None and loc_T_tool is not None else np.full(3, np.nan)
    true_mm = true_deg = true_in_target = None
    if scene is not None and loc_T_target is not None:
        true_mm, true_deg, true_in_target = _true_error(t, msg, loc_T_target, scene, ground_truth)
    return IterationRecord(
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
        interval_s=None if previous_t is None else t - previous_t)


def _history(its, scene: SceneTruth | None, ground_truth: _GroundTruth):
    """The records of a goal's iterations ``(time, msg)`` (in order) and the last target pose they name."""
    history: list[IterationRecord] = []
    loc_T_target = None
    previous_t = None
    for t, msg in its:
        loc_T_target = _pose(msg.target.pose)
        history.append(_iteration(t, msg, previous_t, loc_T_target, scene, ground_truth))
        previous_t = t
    return history, loc_T_target


def _goal(index, goal_id, its, result, calibrations, ground_truth, scene, start_s) -> GoalRecord:
    its = sorted(its, key=lambda item: (item[1].iteration, item[0]))
    history, loc_T_target = _history(its, scene, ground_truth)
    last = history[-1] if history else None
    first_msg = its[0][1] if its else None
    result_msg = result[1] if result else None
    target_pose = _pose(result_msg.target.pose) if result_msg is not None else None
    if target_pose is None:
        target_pose = loc_T_target
    xyz, quat = se3.xyz_quat_from_pose(target_pose) if target_pose is not None else (None, None)
    intervals = [h.interval_s for h in history if h.interval_s is not None]
    duration = _finite(result_msg.duration) if result_msg is not None else None
    if duration is None and history:
        duration = history[-1].time_s - history[0].time_s
    tol_mm = _field(result_msg, "translation_tolerance_mm")
    tol_deg = _field(result_msg, "rotation_tolerance_deg")
    true_mm = last.true_translation_error_mm if last else None
    true_deg = last.true_rotation_error_deg if last else None
    counts = [h.samples for h in history]
    frames = _count(result_msg, "frames") if result_msg is not None else (
        sum(counts) if counts and None not in counts else None)
    return GoalRecord(
        index=index, goal_id=goal_id, status=goal_status(result_msg),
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
        calibration=_calibration_before(calibrations, start_s, scene), history=history,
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
