"""The tracker streams of the /registration node: pointer, patient DRF and tracker status.

Subscribed only while a pivot calibration or a touch runs (``with streams: ...``,
:class:`targeting_core.ros_node.OnDemandSubscriptions`): idle, they cost the graph no CPU.
:meth:`TrackerStreams.window` collects what arrives over a time window (by receipt time, so
the tracker's clock need not be this node's); the decisions are :mod:`registration.touching`'s.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped

from targeting_core import contract, se3
from targeting_core.measurement import FrameNoise, MeasurementError
from targeting_core.ros_conversions import pose_stamped_to_matrix, stamp_to_seconds
from targeting_core.ros_node import OnDemandSubscriptions, deepened, topic_qos
from targeting_interfaces.msg import TrackerStatus

BUFFER_FRAMES = 20000
"""Frames kept per stream: 50 s at 400 Hz, longer than any window the parameters allow."""
TICK_S = 0.05
"""Longest wait between looks at a goal's cancel state and its progress callback."""


class Canceled(Exception):
    """The goal that collected the window was canceled."""


@dataclasses.dataclass(frozen=True)
class Window:
    """What arrived over one window: poses ``(stamp [s], loc_T_body [m])`` and the statuses."""

    pointer: list[tuple[float, np.ndarray]]
    patient: list[tuple[float, np.ndarray]]
    statuses: list[TrackerStatus]

    def pointer_problem(self) -> str:
        """Why the pointer was not seen, from the last status that missed it ('' if none did)."""
        missed = [s.pointer for s in self.statuses if not s.pointer.visible]
        if not self.statuses:
            return f"no {contract.TRACKER_STATUS} received: is the tracker running?"
        if not missed:
            return ""
        last = missed[-1]
        return f"pointer {last.markers_seen}/{last.markers_total} markers: {last.message or 'no pose'}"

    def patient_problem(self) -> str:
        """Why the patient DRF was not seen, from the last status that missed it ('' if none did)."""
        missed = [s.patient_drf for s in self.statuses if not s.patient_drf.visible]
        if not missed:
            return ""
        last = missed[-1]
        return f"patient DRF {last.markers_seen}/{last.markers_total} markers: {last.message or 'no pose'}"

    def frame_noise(self, body: str) -> FrameNoise | None:
        """The tracker's stated per-frame noise of ``body`` ('pointer', 'patient_drf'), the mean
        of its covariances over the window's statuses that saw it; None when none stated one."""
        seen = [s for s in self.statuses if getattr(s, body).visible and s.frame_rate_hz > 0]
        if not seen:
            return None
        covariance = np.mean([np.asarray(getattr(s, body).pose_covariance, dtype=float) for s in seen], axis=0)
        last = seen[-1]
        try:
            return FrameNoise(covariance.reshape(6, 6), 1.0 / last.frame_rate_hz, last.noise_correlation_time_s,
                              last.noise_correlated_fraction)
        except MeasurementError:
            return None


class TrackerStreams:
    """Buffers of the pointer, patient DRF and tracker-status streams of ``node``."""

    def __init__(self, node, callback_group=None) -> None:
        self._logger = node.get_logger()
        self._data = threading.Lock()
        self._pointer: collections.deque = collections.deque(maxlen=BUFFER_FRAMES)   # (receipt, stamp, pose)
        self._patient: collections.deque = collections.deque(maxlen=BUFFER_FRAMES)
        self._status: collections.deque = collections.deque(maxlen=BUFFER_FRAMES)    # (receipt, msg)
        self._bad_input: dict[str, str] = {}
        # Queues of a second of frames (deepened): an executor the loaded machine delays loses none.
        specs = [(PoseStamped, topic, lambda m, b=buffer, w=what: self._on_pose(m, b, w), deepened(topic_qos(topic)))
                 for topic, buffer, what in ((contract.TRACKER_POINTER_POSE, self._pointer, "pointer"),
                                             (contract.TRACKER_PATIENT_DRF_POSE, self._patient, "patient DRF"))]
        specs.append((TrackerStatus, contract.TRACKER_STATUS, self._on_status,
                      deepened(topic_qos(contract.TRACKER_STATUS))))
        self._subscriptions = OnDemandSubscriptions(node, specs, callback_group=callback_group, on_open=self._clear)

    def __enter__(self) -> TrackerStreams:
        self._subscriptions.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        self._subscriptions.__exit__(*exc_info)

    def _clear(self) -> None:
        with self._data:
            for buffer in (self._pointer, self._patient, self._status):
                buffer.clear()

    def _on_pose(self, msg: PoseStamped, buffer, what: str) -> None:
        try:
            pose = pose_stamped_to_matrix(msg, expected_frame=contract.LOCALIZER, name=what)
        except se3.PoseError as exc:
            if self._bad_input.get(what) != str(exc):
                self._logger.warning(f"ignoring {what} pose: {exc}")
                self._bad_input[what] = str(exc)
            return
        with self._data:
            buffer.append((time.monotonic(), stamp_to_seconds(msg.header.stamp), pose))

    def _on_status(self, msg: TrackerStatus) -> None:
        with self._data:
            self._status.append((time.monotonic(), msg))

    def first_status(self, timeout_s: float) -> float | None:
        """The receipt time of the first tracker status since the streams opened, waiting up to
        ``timeout_s`` for it (new subscriptions take a moment to match); None when none came."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._data:
                if self._status:
                    return self._status[0][0]
            if time.monotonic() >= deadline:
                return None
            time.sleep(TICK_S / 5)

    def window(self, start: float, end: float, should_cancel: Callable[[], bool] = lambda: False,
               on_tick: Callable[[Window], None] | None = None) -> Window:
        """What arrives from ``start`` to ``end`` (monotonic times), returned at ``end``; every
        :data:`TICK_S` ``on_tick`` sees the window so far and ``should_cancel`` may end it (Canceled)."""
        while True:
            now = time.monotonic()
            if should_cancel():
                raise Canceled()
            if on_tick is not None:
                on_tick(self._taken(start, min(now, end)))
            if now >= end:
                return self._taken(start, end)
            time.sleep(min(TICK_S, end - now))

    def _taken(self, start: float, end: float) -> Window:
        with self._data:
            pointer = [(s, p) for r, s, p in self._pointer if start <= r <= end]
            patient = [(s, p) for r, s, p in self._patient if start <= r <= end]
            statuses = [m for r, m in self._status if start <= r <= end]
        return Window(pointer, patient, statuses)
