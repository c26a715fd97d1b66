"""OpenIGTLink sockets (ROS-free): a receiving client that notices a lost connection and
reconnects with backoff, and a sending server for TRANSFORMs.

The client reads messages with pyigtl's codec over its own socket: pyigtl's
``OpenIGTLinkClient`` keeps only the newest message per device (a burst loses frames) and
takes a closed connection for silence (it never reconnects). The server is pyigtl's
``OpenIGTLinkServer`` (one client at a time, bound to 127.0.0.1); messages are queued and sent
from its thread, so sending never blocks the caller.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

import numpy as np
import pyigtl
from pyigtl.messages import MessageBase

from igtl_bridge.stream import PLUS_OK, PLUS_STATUS_KEY, Backoff, matrix_mm

MAX_BODY_BYTES = 64 * 1024 * 1024
"""A larger body size in a header means a corrupt stream: the connection is dropped."""
POLL_S = 0.1
"""Longest a blocked read or a backoff wait delays :meth:`IgtlClient.stop`."""


class IgtlClient:
    """Receives OpenIGTLink messages from ``host:port`` on its own thread.

    ``on_message(message, arrival_s)`` gets every message pyigtl can decode (arrival on the
    monotonic clock); ``on_link(connected, text)`` every connection change, with the reason
    for a loss. After a loss or a failed attempt it retries after :class:`Backoff`'s delay.
    """

    def __init__(self, host: str, port: int, on_message: Callable, on_link: Callable[[bool, str], None],
                 backoff: Backoff | None = None) -> None:
        self.host, self.port = host, port
        self._on_message, self._on_link = on_message, on_link
        self.backoff = backoff or Backoff()
        self.connected = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="igtl_client", daemon=True)

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with socket.create_connection((self.host, self.port), timeout=1.0) as sock:
                    sock.settimeout(POLL_S)
                    self.connected = True
                    self.backoff.succeeded()
                    self._on_link(True, f"connected to {self.address}")
                    self._receive(sock)
            except OSError as exc:
                reason = str(exc) or type(exc).__name__
                was_connected, self.connected = self.connected, False
                self._on_link(False, f"{'lost' if was_connected else 'cannot connect'}: {reason}")
                self._stop.wait(self.backoff.failed())

    def _receive(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            header = self._read(sock, MessageBase.IGTL_HEADER_SIZE)
            if header is None:
                return
            fields = MessageBase.parse_header(header)
            if fields["body_size"] > MAX_BODY_BYTES:
                raise ConnectionError(f"corrupt stream: body of {fields['body_size']} bytes")
            body = self._read(sock, fields["body_size"])
            if body is None:
                return
            message = MessageBase.create_message(fields["message_type"])
            if message is not None:  # types pyigtl does not know are skipped
                message.unpack(fields, body)
                self._on_message(message, time.monotonic())

    def _read(self, sock: socket.socket, size: int) -> bytes | None:
        """Exactly ``size`` bytes; None when stopping; ConnectionError when the peer closed."""
        chunks, missing = [], size
        while missing:
            try:
                chunk = sock.recv(missing)
            except TimeoutError:
                if self._stop.is_set():
                    return None
                continue
            if not chunk:
                raise ConnectionError("connection closed by the server")
            chunks.append(chunk)
            missing -= len(chunk)
        return b"".join(chunks)


def transform_message(device: str, a_T_b: np.ndarray, stamp_s: float) -> pyigtl.TransformMessage:
    """A PLUS-like TRANSFORM: ``a_T_b`` [m] sent in mm, header v2 with ``TransformStatus`` OK."""
    message = pyigtl.TransformMessage(matrix_mm(a_T_b), timestamp=stamp_s, device_name=device)
    message.header_version = 2
    message.metadata = {PLUS_STATUS_KEY: PLUS_OK}
    return message


class TransformServer:
    """An OpenIGTLink server on ``port`` (127.0.0.1) that sends TRANSFORMs while a client is connected."""

    def __init__(self, port: int) -> None:
        self.port = port
        self._server = pyigtl.OpenIGTLinkServer(port=port, local_server=True)

    def send(self, transforms: list[tuple[str, np.ndarray]], stamp_s: float) -> bool:
        """Queue ``(device, a_T_b [m])`` pairs stamped ``stamp_s``; False (dropped) without a client."""
        if not self._server.is_connected():
            return False
        for device, a_T_b in transforms:
            self._server.send_message(transform_message(device, a_T_b, stamp_s), wait=False)
        return True

    def close(self) -> None:
        self._server.stop()
