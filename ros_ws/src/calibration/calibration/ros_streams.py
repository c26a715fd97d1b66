"""The tracker and robot streams of the /calibration node, and the samples taken from them.

The node subscribes to them only while a job holds them (``with streams: ...``,
:class:`targeting_core.ros_node.OnDemandSubscriptions`): idle, they cost no CPU. Every message
notifies one condition, so waits for data need no sleep polling; the decisions (stillness,
pairing, averaging, visibility) are :mod:`calibration.sampling`'s.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from calibration import sampling, storage
from calibration.procedure import Canceled
from targeting_core import contract, se3
from targeting_core.ros_conversions import pose_stamped_to_matrix, stamp_to_seconds
from targeting_core.ros_node import OnDemandSubscriptions, topic_qos
from targeting_interfaces.msg import TrackerStatus

BUFFER_FRAMES = 1000
CANCEL_CHECK_S = 0.05
"""Longest wait between looks at a goal's cancel state: rclpy marks a goal canceling only
after the cancel callback returned, so no callback can notify that moment."""
FRESH_TCP_S = 2.0
"""auto_calibrate starts from a flange pose received at most this long ago."""


def never() -> bool:
    """A ``should_cancel`` for waits that nobody cancels."""
    return False


class SampleStreams:
    """Buffers of the base DRF, tool, flange, joint and tracker-status streams of ``node``, and
    samples averaged from them once the robot is still.

    ``still_velocity`` [rad/s] and ``still_duration`` [s] say when the robot is still;
    ``invisible_frames`` consecutive tracker frames without a DRF refuse a sample.
    """

    def __init__(self, node, still_velocity: float, still_duration: float, invisible_frames: int,
                 callback_group=None) -> None:
        self._logger = node.get_logger()
        self.still_velocity, self.still_duration = still_velocity, still_duration
        self.invisible_frames = invisible_frames
        self._data = threading.Condition()     # the buffers; notified by every message
        self._drf = collections.deque(maxlen=BUFFER_FRAMES)    # (stamp, pose, receipt)
        self._tool = collections.deque(maxlen=BUFFER_FRAMES)
        self._tcp = collections.deque(maxlen=BUFFER_FRAMES)
        self._joints = collections.deque(maxlen=BUFFER_FRAMES)  # (receipt, positions, velocities)
        self._status = collections.deque(maxlen=BUFFER_FRAMES)  # (receipt, TrackerStatus)
        self._bad_input: dict[str, str] = {}
        specs = [(PoseStamped, topic, lambda m, b=buffer, f=frame, w=what: self._on_pose(m, b, f, w),
                  topic_qos(topic))
                 for topic, buffer, frame, what in (
                     (contract.TRACKER_BASE_DRF_POSE, self._drf, contract.LOCALIZER, "base DRF"),
                     (contract.TRACKER_TOOL_POSE, self._tool, contract.LOCALIZER, "tool"),
                     (contract.LWR_TCP_POSE, self._tcp, contract.LWR_BASE, "robot tcp"))]
        specs += [(TrackerStatus, contract.TRACKER_STATUS, self._on_status, topic_qos(contract.TRACKER_STATUS)),
                  (JointState, contract.JOINT_STATES, self._on_joints, topic_qos(contract.JOINT_STATES))]
        self._subscriptions = OnDemandSubscriptions(node, specs, callback_group=callback_group,
                                                    on_open=self._clear)

    def __enter__(self) -> SampleStreams:
        self._subscriptions.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        self._subscriptions.__exit__(*exc_info)

    # ------------------------------------------------------------------ subscriptions

    def _clear(self) -> None:
        with self._data:
            for buffer in (self._drf, self._tool, self._tcp, self._joints, self._status):
                buffer.clear()

    def _on_pose(self, msg: PoseStamped, buffer, frame: str, what: str) -> None:
        try:
            pose = pose_stamped_to_matrix(msg, expected_frame=frame, name=what)
        except se3.PoseError as exc:
            if self._bad_input.get(what) != str(exc):
                self._logger.warning(f"ignoring {what} pose: {exc}")
                self._bad_input[what] = str(exc)
            return
        with self._data:
            buffer.append((stamp_to_seconds(msg.header.stamp), pose, time.monotonic()))
            self._data.notify_all()

    def _on_status(self, msg: TrackerStatus) -> None:
        with self._data:
            self._status.append((time.monotonic(), msg))
            self._data.notify_all()

    def _on_joints(self, msg: JointState) -> None:
        positions = np.asarray(msg.position, dtype=float)
        velocities = np.asarray(msg.velocity, dtype=float)
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
            return
        with self._data:
            self._joints.append((time.monotonic(), positions, velocities))
            self._data.notify_all()

    def _wait_for(self, predicate: Callable[[], object], deadline: float,
                  should_cancel: Callable[[], bool] = never):
        """Wait on the data condition until ``predicate()`` (called with it held) is truthy or
        ``deadline`` (monotonic) passed; returns its last value, raises Canceled."""
        with self._data:
            while True:
                value = predicate()
                if value:
                    return value
                if should_cancel():
                    raise Canceled()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return value
                self._data.wait(min(remaining, CANCEL_CHECK_S))

    # ------------------------------------------------------------------ sampling

    def _still(self, duration: float) -> bool:
        now = time.monotonic()
        joints = sampling.since(self._joints, now - duration, receipt=0, older=1)
        return sampling.is_still(joints, now, duration, self.still_velocity)

    def _window(self, t_start: float) -> tuple[list, list, list, int, str]:
        """(drf, tool, statuses, frames seeing both DRFs, visibility problem) since ``t_start``."""
        drf = [(s, pose) for s, pose, _ in sampling.since(self._drf, t_start, receipt=2)]
        tool = [(s, pose) for s, pose, _ in sampling.since(self._tool, t_start, receipt=2)]
        statuses = [m for _, m in sampling.since(self._status, t_start, receipt=0)]
        return (drf, tool, statuses, len(sampling.pair_by_stamp(drf, tool)[0]),
                sampling.visibility_problem(statuses, self.invisible_frames))

    def _wait_still(self, deadline: float, should_cancel: Callable[[], bool]) -> None:
        if not self._wait_for(lambda: self._still(self.still_duration), deadline, should_cancel):
            if not self._joints:
                raise sampling.SamplingError(f"no {contract.JOINT_STATES} received: "
                                             "cannot tell whether the robot is still")
            raise sampling.SamplingError(f"the robot is moving (joint speed above {self.still_velocity:g} rad/s "
                                         f"within the last {self.still_duration:g} s)")

    def _timed_out(self, t_start: float, frames: int, timeout: float) -> sampling.SamplingError:
        """Why no sample came within ``timeout``: the frames seen, and whether the tracker talks."""
        with self._data:
            _, _, statuses, paired, _ = self._window(t_start)
            last_status = self._status[-1][0] if self._status else None
        if statuses:
            hint = ""
        elif last_status is not None:
            hint = f"; the last {contract.TRACKER_STATUS} came {time.monotonic() - last_status:.2f} s ago"
        else:
            hint = f"; no {contract.TRACKER_STATUS} received either: is the tracker running?"
        return sampling.SamplingError(f"timed out after {timeout:g} s with {paired} of {frames} tracker "
                                      f"frames seeing both DRFs{hint}")

    def take_sample(self, frames: int, timeout: float, should_cancel: Callable[[], bool] = never) -> storage.Sample:
        """Wait for stillness, collect ``frames`` tracker frames, average; SamplingError says why not."""
        deadline = time.monotonic() + timeout
        self._wait_still(deadline, should_cancel)
        t_start = time.monotonic()

        def ready():
            taken = self._window(t_start)
            return taken if taken[3] >= frames or taken[4] else None

        taken = self._wait_for(ready, deadline, should_cancel)
        if taken is None:
            raise self._timed_out(t_start, frames, timeout)
        drf, tool, _, _, problem = taken
        if problem:
            raise sampling.SamplingError(problem)
        with self._data:
            still = self._still(time.monotonic() - t_start)
            tcp = [(s, pose) for s, pose, _ in self._tcp]
        if not still:
            raise sampling.SamplingError("the robot moved while the sample was taken")
        return sampling.average_sample(drf, tool, tcp, frames)

    def frames_take_s(self, frames: int, wait_s: float) -> tuple[float, float] | None:
        """(shortest time ``frames`` tracker frames take [s], the tracker's rate [Hz]) from the
        latest tracker status (waiting up to ``wait_s`` for one), None when none came."""
        self._wait_for(lambda: self._status, time.monotonic() + wait_s)
        with self._data:
            rate = self._status[-1][1].frame_rate_hz if self._status else 0.0
        return (frames / rate, rate) if rate > 0 and math.isfinite(rate) else None

    def start_pose(self, timeout: float) -> np.ndarray | None:
        """The flange pose now (received within FRESH_TCP_S), waiting up to ``timeout`` for one:
        right after bringup the first one may still be on its way."""
        def fresh():  # (stamp, pose, receipt) or None
            latest = self._tcp[-1] if self._tcp else None
            return latest if latest is not None and time.monotonic() - latest[2] <= FRESH_TCP_S else None

        latest = self._wait_for(fresh, time.monotonic() + timeout)
        return latest[1] if latest else None
