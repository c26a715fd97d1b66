"""A bag's surgical plan: its AlignTrajectory goals grouped by plan trajectory, and the plan
drawn in the head's frame with the axes the guide achieved (ROS-free).

From ``/targeting/result`` (``action`` "align_trajectory", ``trajectory`` the plan's name,
``entry``/``target_point`` the planned line in the goal's frame, the line errors) and, for the
achieved axis, the last ``/targeting/iteration`` of each goal: the measured tool pose, in the
goal's frame (as ``/targeting`` publishes it) or in the localizer (then through the reference DRF
as the tracker saw it just before, ``/tracker/patient_drf/pose`` or ``/tracker/base_drf/pose``),
and the guide: ``frame_T_tip = frame_T_tool @ tool_T_tip``. A bag does not record
``/targeting``'s parameters, so ``tool_T_tip`` is the default tool's unless the caller gives it.
"""

from __future__ import annotations

import bisect
import dataclasses
import pathlib

import numpy as np

from targeting_core import contract, se3

ALIGN_ACTION = "align_trajectory"
REFERENCE_TOPICS = {contract.PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE,
                    contract.BASE_DRF: contract.TRACKER_BASE_DRF_POSE}
"""The plan frames that move with a DRF, and the topic their pose comes on."""


@dataclasses.dataclass
class PlanTrajectory:
    """One plan trajectory in the bag: its last AlignTrajectory goal (``attempts`` counts them all)."""

    name: str
    frame: str
    goal_id: str
    status: str
    attempts: int
    entry_m: list[float]
    target_m: list[float]
    entry_error_mm: float
    target_error_mm: float
    angle_error_deg: float
    depth_error_mm: float
    entry_error_bound_mm: float
    target_error_bound_mm: float
    angle_error_bound_deg: float
    roll_deg: float
    tip_m: list[float] | None = None
    """The achieved tip position in the plan's frame (None: no measurement or no reference pose)."""
    axis: list[float] | None = None
    """The achieved guide axis (unit) in the plan's frame."""


@dataclasses.dataclass
class PlanView:
    """The plan's trajectories in the order their goals ended, all in ``frame``."""

    frame: str
    trajectories: list[PlanTrajectory]
    note: str = ""
    head_center_m: list[float] | None = None
    head_radius_m: float | None = None


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _point(msg) -> list[float]:
    return [float(msg.point.x), float(msg.point.y), float(msg.point.z)]


def _pose(msg) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    return se3.pose_from_xyz_quat([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])


class PlanCollector:
    """Fed the bag's messages in order (:func:`targeting_bag.analysis.analyse_bag`); :meth:`view`
    builds the :class:`PlanView`."""

    TOPICS = (contract.TRACKER_PATIENT_DRF_POSE, contract.TRACKER_BASE_DRF_POSE)

    def __init__(self) -> None:
        self._results: list = []
        self._last_iteration: dict[str, tuple[float, np.ndarray]] = {}
        self._references: dict[str, tuple[list[float], list[np.ndarray]]] = {
            frame: ([], []) for frame in REFERENCE_TOPICS}

    def add_iteration(self, msg) -> None:
        if getattr(msg, "action", "") == ALIGN_ACTION:
            self._last_iteration[msg.goal_id] = (_stamp(msg.header), msg.measured_tool_pose.header.frame_id,
                                                 _pose(msg.measured_tool_pose))

    def add_result(self, msg) -> None:
        if getattr(msg, "action", "") == ALIGN_ACTION:
            self._results.append(msg)

    def add_reference(self, topic: str, msg) -> None:
        frame = next(f for f, t in REFERENCE_TOPICS.items() if t == topic)
        stamps, poses = self._references[frame]
        stamp = _stamp(msg.header)
        if stamps and stamp < stamps[-1]:
            stamps.clear()
            poses.clear()
        stamps.append(stamp)
        poses.append(_pose(msg))

    def _loc_T_frame(self, frame: str, stamp: float) -> np.ndarray | None:
        if frame == contract.LOCALIZER:
            return np.eye(4)
        stamps, poses = self._references.get(frame, ([], []))
        index = bisect.bisect_right(stamps, stamp)
        return poses[index - 1] if index else None

    def view(self, tool_T_tip: np.ndarray, head: tuple[np.ndarray, float] | None = None) -> PlanView | None:
        """The plan (None: no AlignTrajectory goal in the bag); ``head`` (centre, radius) in
        ``patient_drf``, when known, is drawn with a plan in that frame."""
        if not self._results:
            return None
        by_name: dict[str, PlanTrajectory] = {}
        order: list[str] = []
        frames = set()
        missing = 0
        for msg in self._results:
            name = msg.trajectory or f"goal {msg.goal_id[:8]}"
            frame = msg.entry.header.frame_id
            frames.add(frame)
            trajectory = PlanTrajectory(
                name, frame, msg.goal_id, msg.status_name, by_name[name].attempts + 1 if name in by_name else 1,
                _point(msg.entry), _point(msg.target_point), float(msg.entry_error_mm), float(msg.target_error_mm),
                float(msg.angle_error_deg), float(msg.depth_error_mm), float(msg.entry_error_bound_mm),
                float(msg.target_error_bound_mm), float(msg.angle_error_bound_deg), float(msg.roll_deg))
            last = self._last_iteration.get(msg.goal_id)
            frame_T_pose = None
            if last is not None and last[1] == frame:  # the node publishes the tool pose in the goal's frame
                frame_T_pose = np.eye(4)
            elif last is not None and last[1] in ("", contract.LOCALIZER):
                loc_T_frame = self._loc_T_frame(frame, last[0])
                frame_T_pose = None if loc_T_frame is None else se3.inverse(loc_T_frame)
            if frame_T_pose is not None:
                frame_T_tip = frame_T_pose @ last[2] @ tool_T_tip
                trajectory.tip_m = frame_T_tip[:3, 3].tolist()
                trajectory.axis = frame_T_tip[:3, 2].tolist()
            else:
                missing += 1
            if name not in by_name:
                order.append(name)
            by_name[name] = trajectory
        notes = []
        if len(frames) > 1:
            notes.append(f"goals in several frames ({', '.join(sorted(frames))}): each drawn in its own")
        if missing:
            notes.append(f"{missing} goal(s) without a measured tip pose in their frame (no achieved axis)")
        frame = sorted(frames)[0]
        if frame != contract.PATIENT_DRF:
            head = None
        return PlanView(frame, [by_name[n] for n in order], "; ".join(notes),
                        None if head is None else [float(v) for v in head[0]], None if head is None else float(head[1]))


def plan_rows(view: PlanView) -> list[list[str]]:
    """One row per trajectory for :data:`PLAN_COLUMNS`."""
    return [[t.name, t.status, str(t.attempts), f"{t.entry_error_mm:.3f} ({t.entry_error_bound_mm:.3f})",
             f"{t.target_error_mm:.3f} ({t.target_error_bound_mm:.3f})",
             f"{t.angle_error_deg:.4f} ({t.angle_error_bound_deg:.4f})", f"{t.depth_error_mm:+.2f}",
             f"{t.roll_deg:.1f}"] for t in view.trajectories]


PLAN_COLUMNS = ("trajectory", "status", "goals", "entry mm (bound)", "target mm (bound)", "angle deg (bound)",
                "depth mm", "roll deg")


def plot_plan(view: PlanView, path: pathlib.Path, axis_length_m: float = 0.04) -> pathlib.Path:
    """The plan in its frame, three orthogonal views (mm): planned lines entry → target (target
    a dot), the achieved guide axes from the tip (dashed, to ``axis_length_m`` past the target), the
    head's outline when known."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), constrained_layout=True)
    cmap = plt.get_cmap("tab20")
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        if view.head_center_m is not None:
            c = np.array(view.head_center_m) * 1e3
            theta = np.linspace(0.0, 2.0 * np.pi, 181)
            r = view.head_radius_m * 1e3
            ax.plot(c[i] + r * np.cos(theta), c[j] + r * np.sin(theta), color="0.75", lw=1)
        for k, t in enumerate(view.trajectories):
            color = cmap(k % 20)
            entry, target = np.array(t.entry_m) * 1e3, np.array(t.target_m) * 1e3
            ax.plot([entry[i], target[i]], [entry[j], target[j]], color=color, lw=1.6,
                    label=f"{t.name} ({t.status})" if i == 0 and j == 1 else None)
            ax.plot(target[i], target[j], "o", color=color, ms=4)
            if t.tip_m is not None:
                tip, axis = np.array(t.tip_m) * 1e3, np.array(t.axis)
                end = tip + axis * (np.linalg.norm(target - tip) + axis_length_m * 1e3)
                ax.plot([tip[i], end[i]], [tip[j], end[j]], "--", color="k", lw=0.8)
        names = "xyz"
        ax.set_xlabel(f"{names[i]} [mm]")
        ax.set_ylabel(f"{names[j]} [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"plan in {view.frame}: planned lines (colour), achieved axes (dashed)", loc="left",
                      fontsize=9)
    fig.legend(loc="outside right center", fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
