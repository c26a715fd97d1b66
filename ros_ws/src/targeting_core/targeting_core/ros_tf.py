"""The cell on the graph as standard ROS data: transforms on ``/tf`` / ``/tf_static``
(``tf2_msgs/TFMessage``) and markers on :data:`~targeting_core.contract.MARKERS`
(``visualization_msgs/MarkerArray``), the tree of ``docs/design.md`` §"Transforms".

* :func:`transform_stamped` / :func:`tf_message` build messages from 4x4 poses (``a_T_b`` is
  the transform ``a → b``: header frame ``a``, child frame ``b``).
* :class:`StaticTransforms` is a static broadcaster: it keeps every transform its node owns
  and re-sends all of them in one transient-local message whenever one changes, as tf2's
  static broadcaster does, so a late subscriber gets the whole set in the one message kept.
* :class:`TransformBroadcaster` publishes moving transforms on ``/tf``.
* :class:`LatchedMarkers` does for markers what :class:`StaticTransforms` does for
  transforms: every namespace the node owns, re-sent together on change.
* :func:`line_list`, :func:`points`, :func:`sphere`, :func:`axes`: the few marker shapes the nodes draw.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_msg
from targeting_core.ros_node import topic_qos


def fill_transform(msg: TransformStamped, a_T_b: np.ndarray, stamp: Time,
                   quat_xyzw: Sequence[float] | None = None) -> TransformStamped:
    """Write a 4x4 pose and a stamp into a TransformStamped whose frames are set; a caller
    that has the quaternion already (x, y, z, w) passes it."""
    msg.header.stamp = stamp
    translation, rotation = msg.transform.translation, msg.transform.rotation
    translation.x, translation.y, translation.z = np.asarray(a_T_b, dtype=float)[:3, 3].tolist()
    if quat_xyzw is None:
        quat_xyzw = se3.quat_from_matrix(np.asarray(a_T_b, dtype=float)[:3, :3]).tolist()
    rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in quat_xyzw)
    return msg


def transform_stamped(parent: str, child: str, a_T_b: np.ndarray, stamp: Time | None = None) -> TransformStamped:
    """``parent → child`` as a TransformStamped (``a_T_b``: the pose of ``child`` in ``parent``)."""
    a_T_b = np.asarray(a_T_b, dtype=float)
    if a_T_b.shape != (4, 4) or not np.all(np.isfinite(a_T_b)):
        raise se3.PoseError(f"transform {parent} -> {child}: not a finite 4x4 pose")
    msg = TransformStamped()
    msg.header.frame_id = parent
    msg.child_frame_id = child
    return fill_transform(msg, a_T_b, stamp if stamp is not None else Time())


def tf_message(transforms: Iterable[TransformStamped]) -> TFMessage:
    return TFMessage(transforms=list(transforms))


class TransformBroadcaster:
    """Moving transforms on ``/tf`` (reliable, volatile)."""

    def __init__(self, node) -> None:
        self._pub = node.create_publisher(TFMessage, contract.TF, topic_qos(contract.TF))

    def send(self, transforms: Sequence[TransformStamped]) -> None:
        if transforms:
            self._pub.publish(tf_message(transforms))


class StaticTransforms:
    """The node's fixed transforms on ``/tf_static``, all of them in every message.

    :meth:`set` replaces the transform to one child frame (a frame has one parent) and
    re-sends the set when it changed; :meth:`remove` drops one. Stamps are those given (the
    time the transform became true, e.g. when a calibration was computed).
    """

    def __init__(self, node) -> None:
        self._node = node
        self._pub = node.create_publisher(TFMessage, contract.TF_STATIC, topic_qos(contract.TF_STATIC))
        self._by_child: dict[str, TransformStamped] = {}

    def set(self, parent: str, child: str, a_T_b: np.ndarray, stamp: Time | None = None) -> None:
        msg = transform_stamped(parent, child, a_T_b,
                                stamp if stamp is not None else self._node.get_clock().now().to_msg())
        old = self._by_child.get(child)
        if old is not None and old.header.frame_id == parent and old.transform == msg.transform:
            return
        self._by_child[child] = msg
        self._send()

    def set_many(self, transforms: Iterable[TransformStamped]) -> None:
        """Add or replace several transforms and send the set once."""
        for msg in transforms:
            self._by_child[msg.child_frame_id] = msg
        self._send()

    def remove(self, child: str) -> None:
        if self._by_child.pop(child, None) is not None:
            self._send()

    @property
    def transforms(self) -> list[TransformStamped]:
        return list(self._by_child.values())

    def _send(self) -> None:
        self._pub.publish(tf_message(self._by_child.values()))


# ---------------------------------------------------------------------------------- markers

def color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _marker(ns: str, marker_id: int, frame_id: str, kind: int, rgba: ColorRGBA, frame_T_marker=None) -> Marker:
    marker = Marker(ns=ns, id=int(marker_id), type=kind, action=Marker.ADD, color=rgba,
                    frame_locked=True, lifetime=Duration())
    marker.header.frame_id = frame_id
    marker.pose = matrix_to_pose_msg(np.eye(4) if frame_T_marker is None else frame_T_marker)
    return marker


def _point(xyz) -> Point:
    x, y, z = (float(v) for v in xyz)
    return Point(x=x, y=y, z=z)


def line_list(ns: str, marker_id: int, frame_id: str, segments: np.ndarray, rgba: ColorRGBA,
              width_m: float = 0.002) -> Marker:
    """Line segments ``(n, 2, 3)`` [m] in ``frame_id``."""
    segments = np.asarray(segments, dtype=float).reshape(-1, 2, 3)
    marker = _marker(ns, marker_id, frame_id, Marker.LINE_LIST, rgba)
    marker.scale.x = float(width_m)
    marker.points = [_point(p) for p in segments.reshape(-1, 3)]
    return marker


def points(ns: str, marker_id: int, frame_id: str, xyz: np.ndarray, rgba: ColorRGBA,
           diameter_m: float = 0.006) -> Marker:
    """Spheres at the points ``(n, 3)`` [m] in ``frame_id``."""
    marker = _marker(ns, marker_id, frame_id, Marker.SPHERE_LIST, rgba)
    marker.scale.x = marker.scale.y = marker.scale.z = float(diameter_m)
    marker.points = [_point(p) for p in np.asarray(xyz, dtype=float).reshape(-1, 3)]
    return marker


def sphere(ns: str, marker_id: int, frame_id: str, center: np.ndarray, diameter_m: float, rgba: ColorRGBA) -> Marker:
    """One sphere at ``center`` (3,) [m] in ``frame_id``."""
    marker = _marker(ns, marker_id, frame_id, Marker.SPHERE, rgba, se3.make_pose(np.eye(3), center))
    marker.scale.x = marker.scale.y = marker.scale.z = float(diameter_m)
    return marker


def axes(ns: str, first_id: int, frame_id: str, frame_T_axes: np.ndarray, length_m: float = 0.05,
         width_m: float = 0.003) -> list[Marker]:
    """Three arrows (x red, y green, z blue) of a pose in ``frame_id``."""
    arrows = []
    for i, rgba in enumerate((color(0.9, 0.1, 0.1), color(0.1, 0.8, 0.1), color(0.1, 0.3, 0.95))):
        arrow = _marker(ns, first_id + i, frame_id, Marker.ARROW, rgba)
        end = np.zeros(3)
        end[i] = length_m
        arrow.points = [_point(frame_T_axes[:3, 3]), _point(frame_T_axes[:3, :3] @ end + frame_T_axes[:3, 3])]
        arrow.scale.x, arrow.scale.y, arrow.scale.z = width_m, 2.0 * width_m, 3.0 * width_m
        arrows.append(arrow)
    return arrows


class LatchedMarkers:
    """The node's markers on :data:`~targeting_core.contract.MARKERS` (transient local), by
    namespace; every message first deletes each namespace the node ever drew (a ``DELETEALL``
    per namespace, so another node's markers on the topic stay) and then carries all its
    namespaces, so the one message kept for a late subscriber is the whole picture."""

    def __init__(self, node) -> None:
        self._pub = node.create_publisher(MarkerArray, contract.MARKERS, topic_qos(contract.MARKERS))
        self._by_ns: dict[str, list[Marker]] = {}
        self._drawn: set[str] = set()

    def set(self, ns: str, markers: Sequence[Marker], stamp: Time) -> None:
        """Replace namespace ``ns`` (every marker's ``ns`` should be ``ns``) and re-send."""
        for marker in markers:
            marker.header.stamp = stamp
        self._by_ns[ns] = list(markers)
        self._drawn.add(ns)
        self._send(stamp)

    @property
    def namespaces(self) -> list[str]:
        return list(self._by_ns)

    def clear(self, ns: str, stamp: Time) -> None:
        if self._by_ns.pop(ns, None) is not None:
            self._send(stamp)

    def _send(self, stamp: Time) -> None:
        resets = [Marker(ns=ns, action=Marker.DELETEALL) for ns in sorted(self._drawn)]
        for reset in resets:
            reset.header.stamp = stamp
        self._pub.publish(MarkerArray(markers=[*resets, *(m for ms in self._by_ns.values() for m in ms)]))
