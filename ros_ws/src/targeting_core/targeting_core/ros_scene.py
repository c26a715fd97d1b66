"""The running goal's scene (``docs/design.md`` §9): ``<goal frame> → target`` on /tf while a
goal runs, ``tool → tip`` on /tf_static, and on :data:`contract.MARKERS` the guide's axis, the
goal's target (and line) and the tool's measured path."""

from __future__ import annotations

import threading

import numpy as np

from targeting_core import contract
from targeting_core.contract import LOCALIZER
from targeting_core.ros_tf import (
    LatchedMarkers,
    StaticTransforms,
    TransformBroadcaster,
    axes,
    color,
    line_list,
    points,
    transform_stamped,
)

TARGET_TF_RATE_HZ = 10.0
"""Rate at which the running goal's ``target`` is re-sent on /tf (a tf listener needs it fresh)."""
GUIDE_AXIS_M = (0.08, 0.12)
"""The guide's axis as drawn: this far behind and ahead of the tip along its z [m]."""
LINE_COLOR = (0.95, 0.2, 0.6)
PATH_COLOR = (0.58, 0.4, 0.74)


class GoalScene:
    """What ``node`` shows of its goals; :meth:`start` and :meth:`end` bracket each."""

    def __init__(self, node) -> None:
        self._node = node
        self._lock = threading.Lock()
        self._tf = TransformBroadcaster(node)
        self._tf_static = StaticTransforms(node)
        self._markers = LatchedMarkers(node)
        self._target: tuple[str, np.ndarray] | None = None
        self._tool_path: list[np.ndarray] = []
        node.create_timer(1.0 / TARGET_TF_RATE_HZ, self._send_target)

    def _stamp(self):
        return self._node.get_clock().now().to_msg()

    def show_tool_tip(self, tool_T_tip: np.ndarray) -> None:
        """``tool → tip`` on /tf_static (re-sent when it changes) and the guide's axis, drawn in
        ``tip`` along its z."""
        self._tf_static.set(contract.TOOL, contract.TIP, tool_T_tip)
        segment = np.array([[[0.0, 0.0, -GUIDE_AXIS_M[0]], [0.0, 0.0, GUIDE_AXIS_M[1]]]])
        self._markers.set("guide_axis", [line_list("guide_axis", 0, contract.TIP, segment, color(1.0, 0.85, 0.0))],
                          self._stamp())

    def start(self, frame_id: str, frame_T_target: np.ndarray, entry: np.ndarray | None = None,
              target_point: np.ndarray | None = None, name: str = "") -> None:
        """Show the goal that is starting: ``frame_id → target`` on /tf until :meth:`end`
        (re-sent at :data:`TARGET_TF_RATE_HZ`) and its markers until the next goal: the target's
        axes and, for a line goal, the ``entry`` and ``target_point`` (3,) and the line through
        them, all in ``frame_id`` [m]. ``frame_T_target`` is the planned tool pose
        (IterativeTargeting) or the planned tip pose on the line (AlignTrajectory); ``name`` (a
        plan's trajectory) labels the markers."""
        with self._lock:
            self._target = (frame_id, np.asarray(frame_T_target, dtype=float))
            self._tool_path = []
        self._send_target()
        ns = "goal" if not name else f"goal/{name}"
        markers = axes(ns, 0, frame_id, np.asarray(frame_T_target, dtype=float))
        if entry is not None and target_point is not None:
            segment = np.array([entry, target_point], dtype=float)
            markers.append(points(ns, 3, frame_id, segment, color(*LINE_COLOR)))
            markers.append(line_list(ns, 4, frame_id, segment[None], color(*LINE_COLOR, 0.8)))
        for ns_old in [n for n in self._markers.namespaces if n.startswith("goal") and n != ns]:
            self._markers.clear(ns_old, self._stamp())
        self._markers.set(ns, markers, self._stamp())

    def end(self) -> None:
        """The goal ended: its target leaves /tf (its markers stay until the next goal)."""
        with self._lock:
            self._target = None

    def add_tool_position(self, loc_T_tool: np.ndarray) -> None:
        """The running goal's measured tool positions, one per iteration, as a line in
        ``localizer`` (cleared when the next goal starts)."""
        with self._lock:
            self._tool_path.append(np.asarray(loc_T_tool, dtype=float)[:3, 3])
            path = np.array(self._tool_path)
        markers = [points("tool_path", 0, LOCALIZER, path, color(*PATH_COLOR), 0.003)]
        if len(path) > 1:
            markers.append(line_list("tool_path", 1, LOCALIZER, np.stack([path[:-1], path[1:]], axis=1),
                                     color(*PATH_COLOR), 0.0015))
        self._markers.set("tool_path", markers, self._stamp())

    def _send_target(self) -> None:
        with self._lock:
            target = self._target
        if target is not None:
            self._tf.send([transform_stamped(target[0], contract.TARGET, target[1], self._stamp())])
