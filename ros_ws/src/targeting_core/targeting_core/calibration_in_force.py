"""The hand-eye calibration /targeting uses (ROS-free): the ``calibration_file`` parameter's while
one is set and could be loaded, else the latest published on ``/calibration/hand_eye``. Both are
kept, so setting the parameter back to ``''`` restores the published one, and a file that cannot
be used leaves the published one in force, with a log line saying which is."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from targeting_core import contract


@dataclasses.dataclass(frozen=True)
class HandEye:
    """One calibration: X̂ (``tcp_T_tool``), its stated 1-σ and where it came from."""

    tcp_T_tool: np.ndarray
    rotation_std_deg: float
    translation_std_mm: float
    source: str


class CalibrationInForce:
    """Thread-safe: the subscription and the parameter callback write, goals read."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._published: HandEye | None = None
        self._file: HandEye | None = None
        self._file_path = ""

    def published(self, hand_eye: HandEye) -> str:
        """A calibration arrived on the topic; returns the log line (whether it is in force)."""
        with self._cond:
            self._published = hand_eye
            self._cond.notify_all()
            if self._file is not None:
                return (f"calibration received: {hand_eye.source}; not in force: calibration_file "
                        f"{self._file_path!r} is (set it to '' to use {contract.CALIBRATION_HAND_EYE})")
        return f"calibration received: {hand_eye.source}"

    def use_file(self, path: str, hand_eye: HandEye | None) -> str:
        """The ``calibration_file`` parameter became ``path`` ('' none), loaded as ``hand_eye``
        (None: it could not be); returns the log line naming the calibration now in force."""
        with self._cond:
            self._file_path = path
            self._file = hand_eye if path else None
            self._cond.notify_all()
            current = self._file or self._published
        if path and hand_eye is not None:
            return f"calibration loaded from {path}: in force"
        fallback = (f"the latest on {contract.CALIBRATION_HAND_EYE} ({current.source}) is in force" if current
                    else f"waiting for {contract.CALIBRATION_HAND_EYE}")
        return f"calibration_file {path!r} not used: {fallback}" if path else f"calibration_file cleared: {fallback}"

    def current(self, wait_s: float = 0.0) -> HandEye | None:
        """The calibration in force, waiting up to ``wait_s`` for one to arrive."""
        deadline = time.monotonic() + wait_s
        with self._cond:
            while self._file is None and self._published is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(timeout=remaining)
            return self._file or self._published
