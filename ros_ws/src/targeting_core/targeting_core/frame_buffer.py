"""The tracker's frames as /targeting takes them (ROS-free): stamped tool and reference-DRF
poses, their pairing by tracker frame, freshness after a motion, and the noise and visibility
the tracker states.

A measurement takes ``count`` consecutive tool frames: the first ones stamped at or after a
time (the robot settled, :meth:`FrameBuffer.take` with ``since``), or the ones that follow the
frames taken last. With a reference DRF the tool frames are paired with the DRF's frames of
the same tracker frame (equal stamps): the target held in that DRF is measured frame by frame
(:mod:`targeting_core.reference`). Frames are counted by an absolute index, so a measurement
that goes on after the one before it never takes a frame twice.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterable

import numpy as np

from targeting_core import contract
from targeting_core.contract import Status
from targeting_core.loop import TargetingAborted
from targeting_core.measurement import FrameNoise

DEFAULT_FRAME_PERIOD_S = 0.01
"""The frame period assumed while the tracker has stated none (the simulator's 100 Hz)."""
PAIRING_WAIT_PERIODS = 5.0
"""A reference DRF's frame may arrive just after the tool's: wait this many frame periods (plus
0.1 s) for it before calling the frame unpaired."""
NO_STATUS = "no tracker status received"
TRACKER_SILENT_S = 0.5
"""No tracker status for this long means the tracker stopped (it states one every frame)."""
POLL_S = 0.05
"""Longest wait between two checks of the caller's ``check`` (cancel) while frames are awaited."""


@dataclasses.dataclass(frozen=True)
class DrfReport:
    """What the tracker's status says of one DRF (``targeting_interfaces/DrfStatus``)."""

    name: str
    visibility: int
    markers_seen: int = 0
    markers_total: int = 0
    message: str = ""

    def says(self, markers: bool = False) -> str:
        """The report as a clause of an error message."""
        if self.visibility not in {v.value for v in contract.DrfVisibility}:
            return NO_STATUS
        detail = f": {self.message}" if self.message else ""
        if markers:
            detail = f" ({self.markers_seen}/{self.markers_total} markers{detail})"
        return f"tracker reports {self.name} {contract.DrfVisibility(self.visibility).name}{detail}"


@dataclasses.dataclass(frozen=True)
class TakenFrames:
    """One measurement's frames: the tool's (n, 4, 4), its stated noise, the reference DRF's
    frames paired with them (or None) and the reference's stated noise."""

    loc_T_tool: np.ndarray
    noise: FrameNoise | None
    loc_T_reference: np.ndarray | None = None
    reference_noise: FrameNoise | None = None


class FrameBuffer:
    """Tool and reference-DRF frames as they arrive, thread-safe (the subscriptions add, a goal's
    thread takes; the condition's lock is reentrant). ``references``: the DRFs whose frames are
    kept for pairing."""

    def __init__(self, references: Iterable[str], capacity: int = 2 * contract.SAMPLES_LIMIT,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._cond = threading.Condition()
        self._capacity = capacity
        self._tool: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=capacity)
        self._tool_count = 0
        self._next: int | None = None
        self._tool_noise: FrameNoise | None = None
        self._tool_report: DrfReport | None = None
        self._status_at = -math.inf
        self._references: dict[str, collections.OrderedDict[float, np.ndarray]] = {
            name: collections.OrderedDict() for name in references}
        self._reference_noise: dict[str, FrameNoise | None] = dict.fromkeys(self._references)
        self._reference_report: dict[str, DrfReport | None] = dict.fromkeys(self._references)

    # ------------------------------------------------------------------ input

    def add_tool(self, stamp: float, loc_T_tool: np.ndarray) -> None:
        with self._cond:
            self._tool.append((stamp, loc_T_tool))
            self._tool_count += 1
            self._cond.notify_all()

    def add_reference(self, name: str, stamp: float, loc_T_reference: np.ndarray) -> None:
        with self._cond:
            frames = self._references[name]
            frames[stamp] = loc_T_reference
            while len(frames) > self._capacity:
                frames.popitem(last=False)
            self._cond.notify_all()

    def set_status(self, tool: DrfReport, tool_noise: FrameNoise | None,
                   references: dict[str, tuple[DrfReport, FrameNoise | None]]) -> None:
        """The tracker's latest status; a noise figure of None keeps the last one stated."""
        with self._cond:
            self._tool_report = tool
            self._status_at = self._clock()
            if tool_noise is not None:
                self._tool_noise = tool_noise
            for name, (report, noise) in references.items():
                self._reference_report[name] = report
                if noise is not None:
                    self._reference_noise[name] = noise

    # ------------------------------------------------------------------ queries

    @property
    def references(self) -> tuple[str, ...]:
        return tuple(self._references)

    @property
    def tool_noise(self) -> FrameNoise | None:
        with self._cond:
            return self._tool_noise

    def latest_tool(self) -> np.ndarray | None:
        """The newest tool pose, or None before the first."""
        with self._cond:
            return self._tool[-1][1] if self._tool else None

    def tool_says(self) -> str:
        """The tracker's word on the tool, as a clause of an error message."""
        with self._cond:
            return self._stopped() or (self._tool_report.says(markers=True) if self._tool_report else NO_STATUS)

    def reference_says(self, name: str) -> str:
        with self._cond:
            report = self._reference_report[name]
            return self._stopped() or (report.says() if report is not None else NO_STATUS)

    def _stopped(self) -> str:
        """Why the last status no longer speaks for the tracker (it went silent), or ''."""
        silent = self._clock() - self._status_at
        if self._tool_report is None or silent <= TRACKER_SILENT_S:
            return ""
        return (f"the tracker stopped: no {contract.TRACKER_STATUS} for {silent:.1f} s "
                "(is the tracker's node running?)")

    # ------------------------------------------------------------------ measurement

    def take(self, count: int, since: float | None, reference: str | None, required: bool, timeout_s: float,
             check: Callable[[], None], patience_s: float = 0.0) -> TakenFrames:
        """``count`` consecutive tool frames: from the first stamped at or after ``since``, or
        (``since`` None) the ones after the frames taken last; with a ``reference`` DRF its frames
        of the same tracker frames. ``required``: only tool frames the DRF was seen in, else
        whichever of them it was. No new frame within ``timeout_s`` (plus ``patience_s`` for the
        first) ends it TOOL_NOT_VISIBLE; ``check()`` is called meanwhile and may raise (cancel).
        ``timeout_s`` bounds the wait for the *next* frame, not for the batch: a starved tracker
        that delivers slowly but steadily is still seen."""
        with self._cond:
            if since is not None:
                self._next = self._first_after(since)
            period = self._tool_noise.frame_period_s if self._tool_noise is not None else DEFAULT_FRAME_PERIOD_S
            first, chosen = self._choose(count, since, reference if required else None, timeout_s, patience_s,
                                         period, check)
            offset = self._tool_count - len(self._tool)
            if first < offset:
                raise TargetingAborted(Status.TOOL_NOT_VISIBLE, "tool frames arrived faster than they were taken")
            frames = np.stack([self._tool[i - offset][1] for i in chosen])
            stamps = [self._tool[i - offset][0] for i in chosen]
            self._next = chosen[-1] + 1
            paired = self._paired(reference, stamps, required, period, check) if reference else None
            return TakenFrames(frames, self._tool_noise, paired,
                               self._reference_noise[reference] if reference else None)

    def _choose(self, count: int, since: float | None, reference: str | None, timeout_s: float,
                patience_s: float, period: float, check: Callable[[], None]) -> tuple[int, list[int]]:
        """The absolute index the measurement starts at and those of the frames to take, waiting
        for them; ``reference``: pair with that DRF (the caller holds the lock)."""
        deadline = time.monotonic() + timeout_s + patience_s + period
        seen = self._tool_count
        chosen: list[int] = []
        scanned = None
        while True:
            if self._next is None and since is not None:
                self._next = self._first_after(since)
            first = self._next if self._next is not None else self._tool_count
            if scanned is None or scanned < first:
                chosen, scanned = [], first
            scanned = self._scan(scanned, count, reference, chosen)
            if len(chosen) >= count:
                return first, chosen
            check()
            self._cond.wait(timeout=POLL_S)
            if self._tool_count != seen and chosen:
                seen = self._tool_count
                deadline = time.monotonic() + timeout_s + period
            if time.monotonic() > deadline:
                paired = f" paired with {reference} ({self.reference_says(reference)})" if reference else ""
                raise TargetingAborted(
                    Status.TOOL_NOT_VISIBLE,
                    f"only {len(chosen)} of {count} fresh tool frames{paired}: none for {timeout_s:.1f} s; "
                    f"{self.tool_says()}; the robot holds its pose")

    def _scan(self, start: int, count: int, reference: str | None, chosen: list[int]) -> int:
        """Append to ``chosen`` the absolute indices of tool frames from ``start`` on, up to
        ``count`` in all; returns the index to go on from. With a ``reference`` only frames whose
        tracker frame brought that DRF's pose too: one the DRF has a newer frame than is skipped
        (the DRF was not fitted in it, or its message was lost), the scan waits at one it may yet
        bring. The caller holds the lock."""
        offset = self._tool_count - len(self._tool)
        i = max(start, offset)
        if reference is None:
            take = max(min(count - len(chosen), self._tool_count - i), 0)
            chosen.extend(range(i, i + take))
            return i + take
        frames = self._references[reference]
        newest = next(reversed(frames)) if frames else -math.inf
        while i < self._tool_count and len(chosen) < count:
            stamp = self._tool[i - offset][0]
            if stamp in frames:
                chosen.append(i)
            elif stamp >= newest:
                break
            i += 1
        return i

    def _paired(self, name: str, stamps: list[float], required: bool, period: float,
                check: Callable[[], None]) -> np.ndarray | None:
        """The ``name`` DRF's frames stamped like the tool's ``stamps`` (the caller holds the lock),
        waiting :data:`PAIRING_WAIT_PERIODS` for late ones. ``required``: every frame or
        TOOL_NOT_VISIBLE; else the frames found (None if none)."""
        frames = self._references[name]
        deadline = time.monotonic() + PAIRING_WAIT_PERIODS * period + 0.1
        while not all(stamp in frames for stamp in stamps):
            newest = next(reversed(frames), -math.inf) if frames else -math.inf
            if newest > stamps[-1] or time.monotonic() > deadline:
                break
            check()
            self._cond.wait(timeout=0.01)
        found = [frames[stamp] for stamp in stamps if stamp in frames]
        if required and len(found) < len(stamps):
            raise TargetingAborted(Status.TOOL_NOT_VISIBLE,
                                   f"the target's reference {name} was seen in {len(found)} of the tool's "
                                   f"{len(stamps)} frames ({self.reference_says(name)}); the robot holds its pose")
        return np.stack(found) if found else None

    def _first_after(self, start: float) -> int | None:
        """The absolute index of the first tool frame stamped at or after ``start``, or None
        while none has arrived (the caller holds the lock)."""
        offset = self._tool_count - len(self._tool)
        for i in range(len(self._tool) - 1, -1, -1):
            if self._tool[i][0] < start:
                return offset + i + 1 if i + 1 < len(self._tool) else None
        return offset if self._tool else None
