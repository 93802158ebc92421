"""A stand-in for the firmware on the far end of a pty, speaking the real codec (navhd.wire).

Used ONLY where the real firmware under QEMU cannot go: sonar frames (the mps2-an386 board has no
sonars, so the QEMU image is host-driven only), bytes corrupted on purpose, a port that vanishes
and comes back under the same name, a firmware that goes silent or speaks another protocol. The
QEMU tests (tests/test_bridge_qemu.py) cover everything else against the real image. Its rules
for model chunks follow firmware/src/app.c (on_chunk): in order, one transfer at a time, a Hello
naming the running model after the last chunk or at the first chunk that does not fit.

No tests here: the module is a helper for test_bridge*.py (src/test and tests/).
"""

from __future__ import annotations

import os
import select
import threading
import tty
import zlib
from collections.abc import Callable
from pathlib import Path

from navhd.export.fixed_point import from_blob
from navhd.wire import (
    Action,
    Frame,
    FrameDecoder,
    Hello,
    ModelChunk,
    RangeArray,
    Stamp,
    Telemetry,
    encode_frame,
)


class PtyPort:
    """A pty pair whose slave is reachable under a stable symlink, like /dev/serial/by-id.

    `unplug()` closes the master (the bridge's reads fail, the path dangles); `replug()` makes a
    new pair behind the same link. `wait_change` lets the peer's reader sleep until either.
    """

    def __init__(self, folder: Path) -> None:
        self.link = Path(folder) / "ttyNAVHD"
        self.master: int | None = None
        self.slave: int | None = None
        self.changed = threading.Condition()
        self.replug()

    def replug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing, before anyone writes
        tmp = self.link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.link)
        with self.changed:
            self.master, self.slave = master, slave
            self.changed.notify_all()

    def unplug(self) -> None:
        with self.changed:
            for fd in (self.master, self.slave):
                if fd is not None:
                    os.close(fd)
            self.master = self.slave = None
            self.changed.notify_all()
        self.link.unlink(missing_ok=True)

    def wait_change(self, master: int | None, timeout: float) -> None:
        """Return when the master is no longer `master` (a plug or unplug), or after `timeout`."""
        with self.changed:
            self.changed.wait_for(lambda: self.master != master, timeout)

    @property
    def url(self) -> str:
        return str(self.link)


class FakeFirmware:
    """Answers like firmware/src/app.c: Hello for Hello, Action for RangeArray, model chunks.

    Args:
        port: the PtyPort whose master side it drives.
        num_sensors: what its Hello reports (the model's d).
        protocol_version: what its Hello reports (to test refusals).
    """

    def __init__(
        self, port: PtyPort, num_sensors: int = 8, protocol_version: int = Hello.PROTOCOL_VERSION
    ) -> None:
        self.port = port
        self.num_sensors = num_sensors
        self.protocol_version = protocol_version
        self.model_version = 1
        self.silent = False  # True: reads but never answers
        self.received: list[Frame] = []
        self.chunks: list[ModelChunk] = []
        self.refuse_chunk_at: int | None = None  # offset at which to refuse (a lost chunk)
        self.refuse_versions: set[int] = set()  # models it keeps refusing (a bad blob)
        # called with each ModelChunk before it is taken; a test can hold a transfer there
        self.on_chunk: Callable[[ModelChunk], None] | None = None
        # s after which a Hello is answered once more: the real firmware announces itself at
        # boot and then answers the host's Hello, so two arrive close together.
        self.second_hello_after: float | None = None
        self.seq = 0
        self._buf = bytearray()
        self._update: dict | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        with self.port.changed:
            self.port.changed.notify_all()
        self._thread.join(2)

    # --- sending ----------------------------------------------------------------------------
    def send(self, fields) -> None:
        # The peer's own thread (answers) and the test's (frames it injects) both send: the
        # sequence number is taken and written under one lock, or two frames could share a
        # number and the bridge would count 256 "missing" frames (seen once on a loaded run).
        with self._lock:
            self._write(encode_frame(type(fields).TYPE_ID, self.seq, fields))
            self.seq = (self.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        with self._lock:
            self._write(data)

    def _write(self, data: bytes) -> None:
        fd = self.port.master
        if fd is not None:
            try:
                os.write(fd, data)
            except OSError:
                pass

    def hello(self) -> Hello:
        return Hello(
            protocol_version=self.protocol_version,
            firmware_version=0x000100,
            model_version=self.model_version,
            num_sensors=self.num_sensors,
            num_actions=Action.NUM_ACTIONS,
        )

    def send_ranges(self, ranges: list[float], uptime_ms: int) -> None:
        self.send(
            RangeArray(Stamp(uptime_ms // 1000, uptime_ms % 1000 * 1_000_000), 0, list(ranges))
        )

    def send_telemetry(self, uptime_ms: int) -> None:
        self.send(
            Telemetry(
                Stamp(uptime_ms // 1000, 0),
                uptime_ms=uptime_ms,
                loop_period=0.2,
                frames_received=len(self.received),
                model_version=self.model_version,
            )
        )

    # --- receiving --------------------------------------------------------------------------
    def _run(self) -> None:
        decoder = FrameDecoder()
        while not self._stop.is_set():
            fd = self.port.master
            if fd is None:
                self.port.wait_change(None, 0.1)  # until replugged
                decoder = FrameDecoder()
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.02)
                data = os.read(fd, 4096) if ready else b""
            except OSError:  # unplugged under the read: wait for the port to change
                self.port.wait_change(fd, 0.1)
                continue
            for item in decoder.feed(data):
                if isinstance(item, Frame):
                    self.received.append(item)
                    if not self.silent:
                        self._answer(item)

    def _answer(self, frame: Frame) -> None:
        f = frame.fields
        if isinstance(f, Hello):
            self.send(self.hello())
            if self.second_hello_after is not None:
                threading.Timer(self.second_hello_after, lambda: self.send(self.hello())).start()
        elif isinstance(f, RangeArray):
            nearest = min(f.ranges) if f.ranges else 0.0
            act = Action.FORWARD if nearest > 0.5 else Action.FORWARD_LEFT
            self.send(
                Action(
                    header=f.header,
                    action=act,
                    scores=[0.0, 1.0, 0.5, 0.25],
                    model_version=self.model_version,
                    source=Action.SOURCE_FIRMWARE,
                    reason=Action.REASON_GREEDY,
                )
            )
        elif isinstance(f, ModelChunk):
            if self.on_chunk is not None:
                self.on_chunk(f)
            self.chunks.append(f)
            self._on_chunk(f)

    def _on_chunk(self, c: ModelChunk) -> None:
        u = self._update
        if c.offset == 0:
            u = self._update = {
                "version": c.model_version,
                "total": c.total_size,
                "crc": c.crc32,
                "data": bytearray(),
            }
        if (
            u is None
            or c.offset == self.refuse_chunk_at
            or c.model_version != u["version"]
            or c.offset != len(u["data"])
            or c.total_size != u["total"]
        ):
            self._update = None
            self.refuse_chunk_at = None  # a one-off loss
            self.send(self.hello())
            return
        u["data"] += bytes(c.data)
        if len(u["data"]) < u["total"]:
            return
        self._update = None
        blob = bytes(u["data"])
        try:
            ok = zlib.crc32(blob) == u["crc"] and from_blob(blob).version == u["version"]
        except ValueError:
            ok = False
        ok = ok and u["version"] not in self.refuse_versions
        if ok:
            self.model_version = u["version"]
        self.send(self.hello())

    def frames_of(self, cls) -> list:
        return [f.fields for f in list(self.received) if isinstance(f.fields, cls)]
