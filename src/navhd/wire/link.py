"""A frame link over any byte transport (TCP socket to QEMU, pyserial port to a micro:bit).

    link = FrameLink.tcp("127.0.0.1", port)
    link.send(RangeArray(...))
    frame = link.expect(Action.TYPE_ID, timeout=1.0)
"""
from __future__ import annotations

import socket
import time
from collections import deque
from collections.abc import Callable

from navhd.wire.framing import Frame, FrameDecoder, FrameErrorReport, encode_frame
from navhd.wire.messages import WireMessage


class FrameLink:
    """Sequenced sending and buffered, typed receiving of wire frames.

    Args:
        write: sends bytes (blocking).
        read: returns the bytes available within `timeout` seconds (b"" when none).
    """

    def __init__(self, write: Callable[[bytes], object],
                 read: Callable[[float], bytes]) -> None:
        self._write = write
        self._read = read
        self.decoder = FrameDecoder()
        self.seq = 0
        self.errors: list[FrameErrorReport] = []
        self._frames: deque[Frame] = deque()

    @classmethod
    def tcp(cls, host: str, port: int, connect_timeout: float = 10.0) -> FrameLink:
        """Connect (retrying until `connect_timeout`) with TCP_NODELAY set."""
        deadline = time.monotonic() + connect_timeout
        while True:
            try:
                sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

        def read(timeout: float) -> bytes:
            sock.settimeout(max(timeout, 1e-3))
            try:
                return sock.recv(4096)
            except TimeoutError:
                return b""

        link = cls(sock.sendall, read)
        link.close = sock.close  # type: ignore[method-assign]
        return link

    def close(self) -> None:
        pass

    def send(self, msg: WireMessage) -> int:
        """Send one message; returns the sequence number used."""
        seq = self.seq
        self._write(encode_frame(msg.TYPE_ID, seq, msg))
        self.seq = (seq + 1) % 256
        return seq

    def send_raw(self, data: bytes) -> None:
        self._write(data)

    def _pump(self, timeout: float) -> None:
        for item in self.decoder.feed(self._read(timeout)):
            if isinstance(item, FrameErrorReport):
                self.errors.append(item)
            else:
                self._frames.append(item)

    def recv(self, timeout: float = 1.0) -> Frame | None:
        """The next frame, or None after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while not self._frames:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self._pump(left)
        return self._frames.popleft()

    def expect(self, msg_type: int, timeout: float = 1.0) -> Frame:
        """The next frame of `msg_type` (frames of other types before it are dropped)."""
        deadline = time.monotonic() + timeout
        while True:
            frame = self.recv(max(0.0, deadline - time.monotonic()))
            if frame is None:
                raise TimeoutError(f"no frame of type {msg_type} within {timeout} s")
            if frame.msg_type == msg_type:
                return frame
