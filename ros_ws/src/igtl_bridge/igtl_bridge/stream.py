"""OpenIGTLink TRANSFORMs to tracker poses and states (ROS-free): names, mm to m, PLUS's
transform status, staleness, the measured frame rate and reconnection backoff.

A PlusServer sends one TRANSFORM per tool and frame, named ``<From>To<To>`` (``ToolToTracker``),
the 4x4 in millimetres as float32, stamped with the frame's time; with its usual
``SendValidTransformsOnly="TRUE"`` a tool out of view is simply not sent, otherwise it is sent
with the header-v2 metadata ``TransformStatus`` other than ``"OK"`` (``MISSING``,
``OUT_OF_VIEW``, ``OUT_OF_VOLUME``, ...). Both end as NOT_VISIBLE here: the first once the last
pose is older than ``stale_after_s`` (by arrival), the second at once.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from targeting_core.contract import DrfVisibility

PLUS_STATUS_KEY = "TransformStatus"
"""Header-v2 metadata key PLUS writes on every TRANSFORM (igsioCommon's tool status string)."""
PLUS_OK = "OK"
MM_PER_M = 1000.0
ROTATION_TOLERANCE = 1e-4
"""Largest |RᵀR - I| accepted from a float32 matrix (float32 rounding is about 1e-7)."""


class IgtlError(ValueError):
    """A bad OpenIGTLink setting or message (names, matrix, metadata)."""


def parse_name_map(entries: list[str], bodies: tuple[str, ...]) -> dict[str, str]:
    """``{body: device name}`` from ``"body=DeviceName"`` entries, each of ``bodies`` once."""
    names = {}
    for entry in entries:
        body, sep, device = (part.strip() for part in entry.partition("="))
        if not sep or not body or not device:
            raise IgtlError(f"transform name {entry!r} is not 'body=DeviceName'")
        if body not in bodies:
            raise IgtlError(f"transform name {entry!r}: {body!r} is none of {', '.join(bodies)}")
        if body in names:
            raise IgtlError(f"transform name of {body!r} given twice")
        names[body] = device
    if len(set(names.values())) != len(names):
        raise IgtlError(f"two bodies share one device name in {entries}")
    return names


def matrix_mm(a_T_b: np.ndarray) -> np.ndarray:
    """The 4x4 as OpenIGTLink carries it: translation in mm (``t_mm = 1000 t_m``)."""
    matrix = np.array(a_T_b, dtype=float)
    matrix[:3, 3] *= MM_PER_M
    return matrix


def pose_from_matrix_mm(matrix, name: str) -> np.ndarray:
    """A received 4x4 [mm] as a pose [m]; the float32 rotation is projected onto SO(3)
    (``R = U Vᵀ`` of its SVD). IgtlError for a matrix that is not finite or not rigid."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise IgtlError(f"{name}: matrix is not a finite 4x4")
    rotation = matrix[:3, :3]
    if np.max(np.abs(rotation.T @ rotation - np.eye(3))) > ROTATION_TOLERANCE or np.linalg.det(rotation) <= 0:
        raise IgtlError(f"{name}: matrix is not a rigid transform (rotation not orthonormal)")
    u, _, vt = np.linalg.svd(rotation)
    pose = np.eye(4)
    pose[:3, :3] = u @ vt
    pose[:3, 3] = matrix[:3, 3] / MM_PER_M
    return pose


def pose_covariance(frame_sigma) -> np.ndarray:
    """Row-major 6x6 (36) per-frame covariance ``diag(σ²)`` of (v [m], ω [rad]) in the DRF's frame."""
    sigma = np.asarray(frame_sigma, dtype=float)
    if sigma.shape != (6,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise IgtlError(f"frame_sigma must be 6 non-negative numbers (v [m], omega [rad]), got {list(sigma)}")
    return np.diag(np.square(sigma)).reshape(36)


@dataclasses.dataclass
class BodyState:
    """The last TRANSFORM of one body: arrival time (monotonic [s]) and PLUS's status."""

    arrival_s: float = -math.inf
    plus_status: str = ""


@dataclasses.dataclass(frozen=True)
class Received:
    """One TRANSFORM read: its body, pose [m] (None when PLUS marks it invalid), stamp [s]."""

    body: str
    loc_T_body: np.ndarray | None
    stamp_s: float
    new_frame: bool


class TrackerStream:
    """What the stream says of each body: fed :meth:`receive`, asked :meth:`report`."""

    def __init__(self, names: dict[str, str], stale_after_s: float) -> None:
        self.names = dict(names)
        self._bodies = {device: body for body, device in names.items()}
        self.stale_after_s = stale_after_s
        self.state = {body: BodyState() for body in names}
        self.frame_number = 0
        self._last_stamp = -math.inf
        self.rate = FrameRate()

    def receive(self, device: str, matrix, stamp_s: float, metadata: dict, arrival_s: float) -> Received | None:
        """Take one TRANSFORM; None for a device no body is mapped to. A new stamp starts a frame."""
        body = self._bodies.get(device)
        if body is None:
            return None
        status = str(metadata.get(PLUS_STATUS_KEY, PLUS_OK))
        pose = pose_from_matrix_mm(matrix, device) if status == PLUS_OK else None
        new_frame = stamp_s != self._last_stamp
        if new_frame:
            self._last_stamp = stamp_s
            self.frame_number += 1
            self.rate.add(arrival_s)
        self.state[body] = BodyState(arrival_s, status)
        return Received(body, pose, stamp_s, new_frame)

    def report(self, body: str, now_s: float, connection_problem: str = "") -> tuple[DrfVisibility, str]:
        """A body's visibility and why: not OK while the connection is down, its last
        transform older than ``stale_after_s`` or marked invalid, or none received."""
        device, state = self.names[body], self.state[body]
        if connection_problem:
            return DrfVisibility.NOT_VISIBLE, connection_problem
        if state.arrival_s == -math.inf:
            return DrfVisibility.NOT_VISIBLE, f"no {device} transform received"
        age = now_s - state.arrival_s
        if age > self.stale_after_s:
            return DrfVisibility.NOT_VISIBLE, (f"{device} transform is stale: last received {age:.3f} s ago "
                                               f"(limit {self.stale_after_s:g} s)")
        if state.plus_status != PLUS_OK:
            return DrfVisibility.NOT_VISIBLE, f"{device} transform status {state.plus_status}"
        return DrfVisibility.OK, ""


class FrameRate:
    """Frames per second over the last ``window`` frames' arrivals: ``(n - 1) / (t_n - t_1)``."""

    def __init__(self, window: int = 50) -> None:
        self._arrivals: collections.deque[float] = collections.deque(maxlen=window)

    def add(self, arrival_s: float) -> None:
        self._arrivals.append(arrival_s)

    def hz(self) -> float:
        """The measured rate, 0 before two frames."""
        if len(self._arrivals) < 2 or self._arrivals[-1] <= self._arrivals[0]:
            return 0.0
        return (len(self._arrivals) - 1) / (self._arrivals[-1] - self._arrivals[0])


class Backoff:
    """Delays between reconnection attempts: ``initial_s · 2ᵏ`` after k failures, at most
    ``max_s``; a success starts again from ``initial_s``."""

    def __init__(self, initial_s: float = 0.1, max_s: float = 2.0) -> None:
        if not 0 < initial_s <= max_s:
            raise IgtlError(f"backoff needs 0 < initial ({initial_s}) <= max ({max_s})")
        self.initial_s, self.max_s = initial_s, max_s
        self.failures = 0

    def failed(self) -> float:
        """Count a failed attempt; the delay before the next one [s]."""
        delay = min(self.max_s, self.initial_s * 2.0 ** self.failures)
        self.failures += 1
        return delay

    def succeeded(self) -> None:
        self.failures = 0
