"""The cell in 3-D as a bag's ``/tf``, ``/tf_static`` and markers show it (ROS-free).

:class:`CellCollector` takes those topics' messages as a bag reader deserialised them (read
by field name) and :meth:`CellCollector.view` reduces them to a :class:`CellView`: plain
positions in ``localizer`` [mm] for the report's static figure (:func:`plot_cell`) and
``analysis.json``:

* the robot's links (``lwr_base → lwr_link_1 … → lwr_tcp``) at the first and the last time
  the whole chain could be placed (it needs Ŷ, ``base_drf → lwr_base``, on ``/tf_static``);
* the DRFs, ``tool_model`` and the last ``target`` as small axes;
* the tool's path (the measured ``tool`` origin over the run) and every distinct ``target``;
* the plan (lines and points of the goals' markers) and the head phantom (a sphere marker).

A bag without ``/tf`` (recorded before the tree was published) gives no view and a note.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from targeting_bag.tf_tree import TfError, TfTree
from targeting_core import contract, se3

TF_SAMPLE_INTERVAL_S = 0.05
"""Moving transforms are kept at most every this often per frame (a long run stays small)."""
PATH_POINTS = 2000
"""Most points of the tool path kept in the view."""
AXES_FRAMES = (contract.BASE_DRF, contract.PATIENT_DRF, contract.TOOL, contract.TOOL_MODEL, contract.TARGET)
ROBOT_ROOT, ROBOT_TIP = contract.LWR_BASE, contract.LWR_TCP
MARKER_SPHERE, MARKER_LINE_LIST, MARKER_SPHERE_LIST = 2, 5, 7
"""visualization_msgs/Marker type constants used here."""


@dataclasses.dataclass
class CellView:
    """What the figure draws; positions [mm] in ``localizer``, poses as nested 4x4 lists [mm]."""

    robot_first_mm: list[list[float]]
    robot_last_mm: list[list[float]]
    frames_mm: dict[str, list[list[float]]]
    tool_path_mm: list[list[float]]
    targets_mm: list[list[float]]
    plan_segments_mm: list[list[list[float]]]
    phantom: tuple[list[float], float] | None
    frame_names: list[str]
    note: str = ""


def _mm(pose: np.ndarray) -> list[list[float]]:
    scaled = np.array(pose, dtype=float)
    scaled[:3, 3] *= 1e3
    return scaled.tolist()


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class CellCollector:
    """Feed it ``/tf``, ``/tf_static`` and marker messages in bag order, then ask for :meth:`view`."""

    def __init__(self, sample_interval_s: float = TF_SAMPLE_INTERVAL_S) -> None:
        self.tree = TfTree(min_interval_s=sample_interval_s)
        self.messages = 0
        self.rejected = 0
        self._markers: dict[tuple[str, int], tuple[float, object]] = {}
        self._target_changes: list[float] = []
        self._last_target: tuple[float, ...] | None = None

    def add_tf(self, msg, static: bool) -> None:
        self.messages += 1
        try:
            self.tree.add_message(msg, static)
        except se3.PoseError:
            self.rejected += 1
            return
        for transform in msg.transforms:
            if transform.child_frame_id == contract.TARGET:
                t = transform.transform.translation
                key = (transform.header.frame_id, round(t.x, 6), round(t.y, 6), round(t.z, 6))
                if key != self._last_target:
                    self._last_target = key
                    self._target_changes.append(_stamp_s(transform.header))

    def add_markers(self, msg) -> None:
        for marker in msg.markers:
            if marker.action == 3:  # DELETEALL of a namespace
                for key in [k for k in self._markers if k[0] == marker.ns]:
                    del self._markers[key]
            elif marker.action == 0:
                self._markers[(marker.ns, marker.id)] = (_stamp_s(marker.header), marker)

    def view(self) -> tuple[CellView | None, str]:
        """The view, or None and why there is none."""
        tree = self.tree
        if not self.messages:
            return None, f"no {contract.TF} / {contract.TF_STATIC} in the bag (recorded before the transform tree)"
        frame_names = sorted(tree.frames)
        stamps, tools = tree.samples(contract.TOOL)
        notes = []
        robot_first = robot_last = []
        robot_times = self._robot_times()
        if robot_times:
            robot_first, robot_last = (self._chain_points(t) for t in (robot_times[0], robot_times[-1]))
        else:
            notes.append(f"the robot is not connected to {contract.LOCALIZER} "
                         f"(no calibration {contract.BASE_DRF} -> {contract.LWR_BASE} on {contract.TF_STATIC})")
        frames = {}
        for frame in AXES_FRAMES:
            try:
                frames[frame] = _mm(tree.pose(contract.LOCALIZER, frame))
            except TfError:
                continue
        targets = []
        for t in self._target_changes:
            try:
                targets.append((tree.pose(contract.LOCALIZER, contract.TARGET, t)[:3, 3] * 1e3).tolist())
            except TfError:
                continue
        step = max(1, math.ceil(len(stamps) / PATH_POINTS))
        path = (tools[::step, :3, 3] * 1e3).tolist() if len(stamps) else []
        segments, phantom = self._plan()
        if self.rejected:
            notes.append(f"{self.rejected} transform message(s) that were not poses skipped")
        return CellView(robot_first, robot_last, frames, path, targets, segments, phantom, frame_names,
                        "; ".join(notes)), ""

    def _robot_times(self) -> list[float]:
        """Times at which the chain to the flange can be placed: the robot's link samples."""
        tree = self.tree
        try:
            path = tree.path(contract.LOCALIZER, ROBOT_TIP)
        except TfError:
            return []
        moving = [tree.samples(frame)[0] for frame in path[1:] if len(tree.samples(frame)[0])]
        if not moving:
            return []
        start = max(s[0] for s in moving)
        times = [t for t in moving[-1] if t >= start]
        return [times[0], times[-1]] if times else []

    def _chain_points(self, t: float) -> list[list[float]]:
        path = self.tree.path(contract.LOCALIZER, ROBOT_TIP)
        chain = path[path.index(ROBOT_ROOT):] if ROBOT_ROOT in path else path
        try:
            return [(self.tree.pose(contract.LOCALIZER, frame, t)[:3, 3] * 1e3).tolist() for frame in chain]
        except TfError:
            return []

    def _plan(self):
        segments: list[list[list[float]]] = []
        phantom = None
        for (ns, _), (stamp, marker) in sorted(self._markers.items()):
            try:
                loc_T_frame = self.tree.pose(contract.LOCALIZER, marker.header.frame_id, stamp) \
                    if marker.header.frame_id != contract.LOCALIZER else np.eye(4)
            except TfError:
                try:
                    loc_T_frame = self.tree.pose(contract.LOCALIZER, marker.header.frame_id)
                except TfError:
                    continue
            p, o = marker.pose.position, marker.pose.orientation
            frame_T_marker = se3.make_pose(se3.matrix_from_quat(np.array([o.x, o.y, o.z, o.w or 1.0])),
                                           np.array([p.x, p.y, p.z]))
            loc_T_marker = loc_T_frame @ frame_T_marker
            if ns == "head_phantom" and marker.type == MARKER_SPHERE:
                phantom = ((loc_T_marker[:3, 3] * 1e3).tolist(), float(marker.scale.x) * 500.0)
            elif ns.startswith("goal") and marker.type in (MARKER_LINE_LIST, MARKER_SPHERE_LIST):
                points = np.array([[q.x, q.y, q.z] for q in marker.points], dtype=float).reshape(-1, 3)
                loc = (se3.transform_points(loc_T_marker, points) * 1e3) if len(points) else points
                if marker.type == MARKER_LINE_LIST:
                    segments += [loc[i:i + 2].tolist() for i in range(0, len(loc) - 1, 2)]
                else:
                    segments += [[q.tolist(), q.tolist()] for q in loc]
        return segments, phantom


# ---------------------------------------------------------------------------------- figure

def _axes(ax, pose_mm: np.ndarray, length: float, label: str, lw: float = 1.6) -> None:
    origin = pose_mm[:3, 3]
    for i, c in enumerate(("#d62728", "#2ca02c", "#1f77b4")):
        end = origin + pose_mm[:3, i] * length
        ax.plot(*zip(origin, end, strict=True), color=c, lw=lw)
    ax.text(*origin, f" {label}", fontsize=7)


def plot_cell(view: CellView, path, title: str = "The cell from the bag's /tf") -> None:
    """A static 3-D figure of ``view`` (robot links, DRFs, tool path, targets, plan)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(9, 7.5), constrained_layout=True)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    points = []
    for chain, style, label in ((view.robot_first_mm, dict(color="#bbbbbb", lw=3), "robot at the start"),
                                (view.robot_last_mm, dict(color="#ff7f0e", lw=4), "robot at the end")):
        if chain:
            xyz = np.array(chain)
            ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], "-o", ms=4, label=label, **style)
            points.append(xyz)
    if view.tool_path_mm:
        xyz = np.array(view.tool_path_mm)
        ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color="#9467bd", lw=1.0, label="tool path (measured)")
        points.append(xyz)
    if view.targets_mm:
        xyz = np.array(view.targets_mm)
        ax.scatter(xyz[:, 0], xyz[:, 1], xyz[:, 2], color="black", marker="*", s=60, label="targets")
        points.append(xyz)
    for i, segment in enumerate(view.plan_segments_mm):
        xyz = np.array(segment)
        ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], "-o", color="#e377c2", ms=3, lw=2,
                label="plan" if i == 0 else None)
        points.append(xyz)
    if view.phantom is not None:
        (cx, cy, cz), r = view.phantom
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        ax.plot_wireframe(cx + r * np.cos(u) * np.sin(v), cy + r * np.sin(u) * np.sin(v), cz + r * np.cos(v),
                          color="#c49c94", lw=0.5, alpha=0.7)
        points.append(np.array([[cx - r, cy - r, cz - r], [cx + r, cy + r, cz + r]]))
    for name, pose in view.frames_mm.items():
        pose = np.array(pose)
        _axes(ax, pose, 60.0, name)
        points.append(pose[None, :3, 3])
    if points:
        xyz = np.concatenate(points)
        centre, half = (xyz.max(0) + xyz.min(0)) / 2, max(np.ptp(xyz, axis=0).max() / 2, 50.0)
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half, c + half)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm] (down)")
    ax.set_zlabel("z [mm] (away from the camera)")
    # The localizer is a camera frame (y down, z along the view): seen from above and behind
    # the tracker, y drawn downwards.
    ax.view_init(elev=25, azim=-125, vertical_axis="y")
    ax.invert_yaxis()
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(title + (f"\n({view.note})" if view.note else ""), fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
