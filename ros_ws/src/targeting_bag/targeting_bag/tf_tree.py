"""A transform tree built from ``/tf`` and ``/tf_static`` messages, for reading bags (ROS-free).

Edges are ``parent → child`` poses ``parent_T_child``; a static edge holds for all time, a
moving one is a series of stamped samples. :meth:`TfTree.pose` chains the edges from a frame
up to a root: ``root_T_frame`` at time ``t`` takes each moving edge's last sample at or before
``t`` (no interpolation: the samples are the measurements, as tracker_sim and lwr_sim stamp
them) and refuses one older than ``max_age_s``, so a DRF that went out of view is not drawn
where it was last seen.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

import numpy as np

from targeting_core import se3


class TfError(LookupError):
    """A frame the tree cannot place: unknown, not connected to the root, or not seen recently."""


@dataclasses.dataclass
class _Edge:
    parent: str
    stamps: list[float] = dataclasses.field(default_factory=list)
    poses: list[np.ndarray] = dataclasses.field(default_factory=list)


class TfTree:
    """Transforms by child frame (a frame has one parent). With ``min_interval_s`` a moving
    sample closer than that after the last one kept is dropped (a long bag stays small)."""

    def __init__(self, min_interval_s: float = 0.0) -> None:
        self.min_interval_s = float(min_interval_s)
        self._static: dict[str, tuple[str, np.ndarray]] = {}
        self._moving: dict[str, _Edge] = {}

    def add(self, parent: str, child: str, stamp_s: float, parent_T_child: np.ndarray, static: bool) -> None:
        """One transform; moving samples may come out of order (they are kept sorted)."""
        pose = np.asarray(parent_T_child, dtype=float)
        if static:
            self._static[child] = (parent, pose)
            return
        edge = self._moving.get(child)
        if edge is None or edge.parent != parent:
            edge = self._moving[child] = _Edge(parent)
        if not edge.stamps or stamp_s >= edge.stamps[-1]:
            if edge.stamps and stamp_s - edge.stamps[-1] < self.min_interval_s:
                return
            edge.stamps.append(stamp_s)
            edge.poses.append(pose)
        else:
            i = bisect.bisect_right(edge.stamps, stamp_s)
            edge.stamps.insert(i, stamp_s)
            edge.poses.insert(i, pose)

    def add_message(self, msg, static: bool) -> int:
        """Every transform of a ``tf2_msgs/TFMessage`` (an rclpy message or one a bag reader
        deserialised: read by field name); returns how many were added. A transform that is
        not a pose (NaN, zero quaternion) raises :class:`se3.PoseError`."""
        for transform in msg.transforms:
            t, r = transform.transform.translation, transform.transform.rotation
            pose = se3.make_pose(se3.matrix_from_quat(np.array([r.x, r.y, r.z, r.w])), np.array([t.x, t.y, t.z]))
            if not np.all(np.isfinite(pose)):
                raise se3.PoseError(f"transform {transform.header.frame_id} -> {transform.child_frame_id}: not finite")
            stamp = transform.header.stamp.sec + transform.header.stamp.nanosec * 1e-9
            self.add(transform.header.frame_id, transform.child_frame_id, stamp, pose, static)
        return len(msg.transforms)

    @property
    def frames(self) -> set[str]:
        parents = {p for p, _ in self._static.values()} | {e.parent for e in self._moving.values()}
        return set(self._static) | set(self._moving) | parents

    def parent(self, child: str) -> str | None:
        if child in self._static:
            return self._static[child][0]
        edge = self._moving.get(child)
        return edge.parent if edge is not None else None

    def samples(self, child: str) -> tuple[np.ndarray, np.ndarray]:
        """Stamps ``(n,)`` and poses ``(n, 4, 4)`` of a moving edge (empty if none)."""
        edge = self._moving.get(child)
        if edge is None or not edge.stamps:
            return np.zeros(0), np.zeros((0, 4, 4))
        return np.array(edge.stamps), np.stack(edge.poses)

    def _edge(self, child: str, t: float | None, max_age_s: float) -> tuple[str, np.ndarray]:
        if child in self._static:
            return self._static[child]
        edge = self._moving.get(child)
        if edge is None:
            raise TfError(f"no transform to frame '{child}'")
        i = len(edge.stamps) if t is None else bisect.bisect_right(edge.stamps, t)
        if i == 0:
            raise TfError(f"no transform to frame '{child}' at or before t = {t}")
        if t is not None and t - edge.stamps[i - 1] > max_age_s:
            raise TfError(f"frame '{child}': last seen {t - edge.stamps[i - 1]:.3f} s before t = {t}")
        return edge.parent, edge.poses[i - 1]

    def pose(self, root: str, frame: str, t: float | None = None, max_age_s: float = math.inf) -> np.ndarray:
        """``root_T_frame`` at time ``t`` (None: the latest of every edge)."""
        pose, current, seen = np.eye(4), frame, set()
        while current != root:
            if current in seen:
                raise TfError(f"the transforms from '{frame}' loop at '{current}'")
            seen.add(current)
            try:
                parent, parent_T_current = self._edge(current, t, max_age_s)
            except TfError as exc:
                raise TfError(f"cannot chain '{root}' -> '{frame}': {exc}") from None
            pose, current = parent_T_current @ pose, parent
        return pose

    def path(self, root: str, frame: str) -> list[str]:
        """The frames from ``root`` down to ``frame`` (``TfError`` if not connected)."""
        chain = [frame]
        while chain[-1] != root:
            parent = self.parent(chain[-1])
            if parent is None or parent in chain:
                raise TfError(f"'{frame}' is not connected to '{root}' (stops at '{chain[-1]}')")
            chain.append(parent)
        return chain[::-1]
