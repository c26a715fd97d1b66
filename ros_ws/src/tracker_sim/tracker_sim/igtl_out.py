"""tracker_sim as a PLUS-like OpenIGTLink server (ROS-free; the ``igtl_port`` parameter).

Every frame, each body whose pose was fitted becomes one TRANSFORM named as PLUS names it
(:data:`targeting_core.contract.IGTL_TRANSFORM_NAMES`, e.g. ``ToolToTracker``): the 4x4 of
``localizer_T_body`` with its translation in mm, the frame's measurement time as timestamp,
header v2 with PLUS's metadata ``TransformStatus`` = ``OK``. Bodies not seen are not sent, as
a PlusServer with ``SendValidTransformsOnly="TRUE"`` does. Messages go to pyigtl's send queue
and are written by its server thread: the frame loop never waits on the network. One client
at a time (pyigtl's server), on 127.0.0.1; without one, frames are dropped, not queued.
"""

from __future__ import annotations

import numpy as np
import pyigtl

from targeting_core.contract import IGTL_TRANSFORM_NAMES

PLUS_STATUS_KEY = "TransformStatus"
PLUS_OK = "OK"


def transform_message(device: str, a_T_b: np.ndarray, stamp_s: float) -> pyigtl.TransformMessage:
    """A PLUS-like TRANSFORM of ``a_T_b`` [m]: sent in mm (``t_mm = 1000 t_m``), OK status."""
    matrix = np.array(a_T_b, dtype=float)
    matrix[:3, 3] *= 1000.0
    message = pyigtl.TransformMessage(matrix, timestamp=stamp_s, device_name=device)
    message.header_version = 2
    message.metadata = {PLUS_STATUS_KEY: PLUS_OK}
    return message


def frame_messages(poses: dict[str, np.ndarray | None], stamp_s: float) -> list[pyigtl.TransformMessage]:
    """The TRANSFORMs of one frame: ``{body: localizer_T_body or None}``, fitted bodies only."""
    return [transform_message(IGTL_TRANSFORM_NAMES[body], pose, stamp_s)
            for body, pose in poses.items() if pose is not None and body in IGTL_TRANSFORM_NAMES]


class PlusLikeServer:
    """The OpenIGTLink server of one tracker_sim; :meth:`send_frame` never blocks."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.frames_sent = 0
        self._server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)

    def send_frame(self, poses: dict[str, np.ndarray | None], stamp_s: float) -> bool:
        """Queue one frame's TRANSFORMs; False (dropped) while no client is connected."""
        if not self._server.is_connected():
            return False
        for message in frame_messages(poses, stamp_s):
            self._server.send_message(message, wait=False)
        self.frames_sent += 1
        return True

    def close(self) -> None:
        self._server.stop()
