"""The serial link to the firmware: open the port, handshake, decode frames, notice silence,
reconnect with backoff, and send model updates the way the firmware takes them.

ROS-free and zenoh-free: `BridgeLink` hands decoded frames to callbacks (`LinkEvents`) from its
own reader thread; the node turns them into messages. States:

    DOWN ──open ok──▶ HANDSHAKE ──matching Hello──▶ UP
      ▲                  │ no Hello / mismatch          │ silent / port error / mismatch
      └──── backoff ◀────┴──────────────────────────────┘

The host speaks first (Hello, resent every `hello_interval` until answered) because firmware
output sent before the host opens the port is lost (a USB CDC port, QEMU without wait=on); the
firmware answers every Hello with its own.
"""

from __future__ import annotations

import enum
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from navhd.bridge.chunking import chunk_blob
from navhd.wire import (
    Action,
    AdaptCommand,
    DriveMode,
    Frame,
    FrameDecoder,
    FrameErrorReport,
    Hello,
    ModelChunk,
    RangeArray,
    Stamp,
    Status,
    Telemetry,
    WireError,
    encode_frame,
)

STALL_S = 0.25  # s a pass of the link loop may take before the excess counts as a host stall
# Frames the firmware sends (ModelChunks only as the read-back of its model after an
# AdaptCommand READ); anything else from it is counted and dropped.
FIRMWARE_FRAMES = (Hello.TYPE_ID, RangeArray.TYPE_ID, Action.TYPE_ID, Telemetry.TYPE_ID,
                   DriveMode.TYPE_ID, AdaptCommand.TYPE_ID, ModelChunk.TYPE_ID)
# Bits on the wire per byte, 8N1: start + 8 data + stop.
BITS_PER_BYTE = 10


class LinkState(enum.Enum):
    DOWN = "down"
    HANDSHAKE = "handshake"
    UP = "up"
    CLOSED = "closed"


@dataclass(frozen=True)
class LinkDown:
    """Why the link is not up. `kind`: open, handshake, refused, silent, port, closed."""

    kind: str
    detail: str

    def __str__(self) -> str:
        return f"{self.kind}: {self.detail}"


@dataclass
class LinkConfig:
    """How the bridge talks to the firmware.

    `port` is anything serial.serial_for_url opens: /dev/ttyACM0, a pty path, or
    socket://HOST:PORT (the firmware's UART under QEMU).
    """

    port: str
    baud: int = 115200
    expected_sensors: int | None = None
    """Sensors the host side runs with; a firmware Hello with another non-zero count is refused."""
    silence_timeout: float = 2.5
    """s without a valid frame on an up link before it counts as lost (Telemetry comes at 1 Hz)."""
    handshake_timeout: float = 2.0
    """s to wait for the firmware's Hello after opening the port."""
    hello_interval: float = 0.25
    """s between Hellos while waiting for the firmware's."""
    reconnect_min: float = 0.1
    """s before the first reconnect; doubles per failed attempt..."""
    reconnect_max: float = 5.0
    """...up to this."""
    read_timeout: float = 0.02
    """s one read may block; bounds how late silence and stop requests are noticed."""
    write_timeout: float = 1.0
    """s a write may block before the port counts as gone."""
    chunk_gap: float | None = None
    """s between ModelChunk frames; None = the frame's time on the wire at `baud`."""
    answer_timeout: float = 2.0
    """s to wait for the firmware's Hello after the last chunk of a model."""


def _noop(*_args) -> None:
    return None


@dataclass
class LinkEvents:
    """Callbacks, all called from the link's reader thread (keep them short)."""

    on_up: Callable[[Hello], None] = _noop
    on_down: Callable[[LinkDown], None] = _noop  # once per outage (and on a refusal)
    on_hello: Callable[[Hello], None] = _noop  # every firmware Hello, handshake included
    on_range_array: Callable[[RangeArray], None] = _noop
    on_action: Callable[[Action], None] = _noop
    on_telemetry: Callable[[Telemetry], None] = _noop
    on_drive_mode: Callable[[DriveMode], None] = _noop  # the firmware's answer to a DriveMode
    on_adapt_command: Callable[[AdaptCommand], None] = _noop  # its answer, or a rollback's news
    on_model_chunk: Callable[[ModelChunk], None] = _noop  # a read-back chunk
    on_error: Callable[[FrameErrorReport], None] = _noop  # every refused frame


def wall_clock() -> Stamp:
    ns = time.time_ns()
    return Stamp(ns // 1_000_000_000, ns % 1_000_000_000)


class StampMap:
    """Firmware stamps (ms since boot) to host stamps, so an Action still names its frame.

    The firmware stamps its own RangeArray and Telemetry with its uptime; ROS consumers want host
    time. The bridge restamps them on arrival, and an Action that answers a restamped RangeArray
    (the firmware copies the frame's stamp) gets the same host stamp. An Action answering a frame
    the host sent (host-driven mode) already carries host time and is left alone.
    """

    def __init__(self, depth: int = 32) -> None:
        self._map: dict[tuple[int, int], Stamp] = {}
        self._depth = depth

    def restamp(self, fw: Stamp, host: Stamp) -> Stamp:
        self._map[(fw.sec, fw.nanosec)] = host
        while len(self._map) > self._depth:
            self._map.pop(next(iter(self._map)))
        return host

    def answer(self, stamp: Stamp) -> Stamp:
        return self._map.get((stamp.sec, stamp.nanosec), stamp)

    def firmware(self, host: Stamp) -> Stamp:
        """The firmware stamp a host stamp was given for (a label naming a decision), else
        `host` itself (a host-sent frame, or (0, 0): the latest decision)."""
        for fw, h in reversed(list(self._map.items())):  # one C call: no race with restamp
            if (h.sec, h.nanosec) == (host.sec, host.nanosec):
                return Stamp(*fw)
        return host


@dataclass
class LinkStats:
    """Host-side counts since the bridge started (all connections)."""

    frames_ok: int = 0
    errors: Counter[Status] = field(default_factory=Counter)  # refused frames by status
    seq_gaps: int = 0  # frames missing by the firmware's sequence numbers
    unexpected: int = 0  # valid frames the host does not take (wrong type, before handshake)
    sent: int = 0
    not_sent: int = 0  # frames dropped because the link was not up
    link_losses: int = 0  # times an up link went down
    connects: int = 0  # handshakes completed
    connect_attempts: int = 0  # connections tried (opened or not), handshakes included
    upload_attempts: int = 0  # model transfers tried (each retry counts)

    @property
    def dropped(self) -> int:
        return sum(self.errors.values()) + self.seq_gaps + self.unexpected

    def summary(self) -> str:
        errs = ", ".join(f"{s.name.lower()} {n}" for s, n in sorted(self.errors.items()) if n)
        return (
            f"{self.frames_ok} frames ok, {self.dropped} dropped ({errs or 'no bad frames'}; "
            f"seq gaps {self.seq_gaps}, unexpected {self.unexpected}), sent {self.sent}, "
            f"not sent {self.not_sent}, link losses {self.link_losses}"
        )


@dataclass(frozen=True)
class UploadResult:
    ok: bool
    detail: str
    attempts: int
    seconds: float
    refused: bool = False  # the firmware answered and kept its model (retrying will not help)


class BridgeLink:
    """One serial link to the firmware, kept up by a reader thread.

    Args:
        config: port, rates and timeouts.
        events: callbacks for frames and link changes.
        clock: host time for restamped firmware frames (the node passes the ROS clock).
    """

    def __init__(
        self,
        config: LinkConfig,
        events: LinkEvents | None = None,
        clock: Callable[[], Stamp] = wall_clock,
    ) -> None:
        self.config = config
        self.events = events or LinkEvents()
        self.clock = clock
        self.stats = LinkStats()
        self.state = LinkState.DOWN
        self.firmware: Hello | None = None  # the firmware's latest Hello on this connection
        self.last_down: LinkDown | None = None
        self._ser: serial.SerialBase | None = None
        self._tx_seq = 0
        self._write_lock = threading.Lock()
        self._upload_lock = threading.Lock()
        self._cond = threading.Condition()  # state changes and Hellos
        self._hellos = 0
        self._hello_at = -float("inf")  # last Hello sent or received (monotonic)
        self._broken: LinkDown | None = None
        self._stamps = StampMap()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="bridge-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self._set_state(LinkState.CLOSED)

    def wait_up(self, timeout: float) -> bool:
        return self.wait_for(lambda: self.state is LinkState.UP, timeout)

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until `predicate()` holds; it is rechecked at every state change, firmware Hello,
        connection attempt and upload attempt. False when `timeout` s passed first."""
        with self._cond:
            return self._cond.wait_for(predicate, timeout)

    def _count(self, name: str) -> None:
        with self._cond:
            setattr(self.stats, name, getattr(self.stats, name) + 1)
            self._cond.notify_all()

    def _set_state(self, state: LinkState) -> None:
        with self._cond:
            self.state = state
            self._cond.notify_all()

    def _run(self) -> None:
        backoff = self.config.reconnect_min
        reported: set[str] = set()  # kinds of trouble already reported in this outage
        while not self._stop.is_set():
            was_up, down = self._serve_connection()
            if self._stop.is_set():
                break
            if was_up:
                self.stats.link_losses += 1
                backoff, reported = self.config.reconnect_min, set()
            self.last_down = down
            # Once per outage; a refusal once more, since it names what to fix.
            if not reported or (down.kind == "refused" and down.kind not in reported):
                self.events.on_down(down)
            reported.add(down.kind)
            self._stop.wait(backoff)
            backoff = min(backoff * 2, self.config.reconnect_max)

    def _open(self) -> serial.SerialBase:
        ser = serial.serial_for_url(
            self.config.port,
            baudrate=self.config.baud,
            timeout=self.config.read_timeout,
            write_timeout=self.config.write_timeout,
        )
        sock = getattr(ser, "_socket", None)
        if isinstance(sock, socket.socket):
            # pyserial's socket:// leaves Nagle on: each small frame would wait ~40 ms for the
            # previous one's ACK (QEMU's serial socket side sets nodelay too).
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return ser

    def _serve_connection(self) -> tuple[bool, LinkDown]:
        """One connection from open to loss. Returns (it reached UP, why it ended)."""
        self._count("connect_attempts")
        try:
            ser = self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            return False, LinkDown("open", f"cannot open {self.config.port}: {exc}")
        with self._write_lock:
            self._ser, self._broken = ser, None
        self.firmware = None
        self._set_state(LinkState.HANDSHAKE)
        decoder = FrameDecoder()
        was_up = False
        opened = last_rx = previous = time.monotonic()
        last_hello = -float("inf")
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                # The deadlines below count the time this thread listened, not the time the host
                # stalled it (a starved process, a slow callback on this thread): one pass of
                # this loop takes at most read_timeout plus the frames' handling, and what a
                # longer pass took beyond STALL_S is credited back. Without this a stalled host
                # took its own pause for the firmware's silence and dropped a link whose frames
                # sat unread in the port (seen under a CPU hog: 2.5 s of "silence" right after
                # an upload, then handshakes timing out with the firmware's Hello unread).
                stalled = now - previous - self.config.read_timeout
                if stalled > STALL_S:
                    opened += stalled
                    last_rx += stalled
                previous = now
                if self._broken is not None:
                    return was_up, self._broken
                if self.state is LinkState.HANDSHAKE:
                    if now - opened > self.config.handshake_timeout:
                        return was_up, LinkDown(
                            "handshake",
                            f"no Hello from the firmware within {self.config.handshake_timeout} s",
                        )
                    if now - last_hello >= self.config.hello_interval:
                        last_hello = self._hello_at = now
                        self._write(self._hello())
                elif now - last_rx > self.config.silence_timeout:
                    return was_up, LinkDown(
                        "silent", f"no frame from the firmware for {now - last_rx:.1f} s"
                    )
                try:
                    data = ser.read(max(1, ser.in_waiting))
                except (serial.SerialException, OSError) as exc:
                    return was_up, LinkDown("port", f"{self.config.port}: {exc}")
                if not data:
                    continue
                gaps_before = decoder.seq_gaps
                for item in decoder.feed(data):
                    if isinstance(item, FrameErrorReport):
                        self.stats.errors[item.status] += 1
                        self.events.on_error(item)
                        continue
                    self.stats.frames_ok += 1
                    last_rx = time.monotonic()
                    problem = self._on_frame(item)
                    if problem is not None:
                        return was_up, problem
                    was_up = was_up or self.state is LinkState.UP
                self.stats.seq_gaps += decoder.seq_gaps - gaps_before
            return was_up, LinkDown("closed", "the bridge is shutting down")
        finally:
            with self._write_lock:
                self._ser = None
                try:
                    ser.close()
                except (serial.SerialException, OSError):
                    pass
            if not self._stop.is_set():
                self._set_state(LinkState.DOWN)

    # --- frames in --------------------------------------------------------------------------
    def _on_frame(self, frame: Frame) -> LinkDown | None:
        fields = frame.fields
        if isinstance(fields, Hello):
            return self._on_hello(fields)
        if frame.msg_type not in FIRMWARE_FRAMES or self.state is not LinkState.UP:
            self.stats.unexpected += 1
            return None
        if isinstance(fields, RangeArray):
            fields.header = self._stamps.restamp(fields.header, self.clock())
            self.events.on_range_array(fields)
        elif isinstance(fields, Action):
            fields.header = self._stamps.answer(fields.header)
            self.events.on_action(fields)
        elif isinstance(fields, Telemetry):
            fields.header = self.clock()
            self.events.on_telemetry(fields)
        elif isinstance(fields, DriveMode):
            self.events.on_drive_mode(fields)
        elif isinstance(fields, AdaptCommand):
            self.events.on_adapt_command(fields)
        elif isinstance(fields, ModelChunk):
            self.events.on_model_chunk(fields)
        return None

    def _on_hello(self, hello: Hello) -> LinkDown | None:
        problem = self.mismatch(hello)
        if problem is not None:
            return LinkDown("refused", problem)
        with self._cond:
            self.firmware = hello
            self._hellos += 1
            self._hello_at = time.monotonic()
            self._cond.notify_all()
        self.events.on_hello(hello)
        if self.state is LinkState.HANDSHAKE:
            self.stats.connects += 1
            self._set_state(LinkState.UP)
            self.events.on_up(hello)
        return None

    def mismatch(self, hello: Hello) -> str | None:
        """Why the bridge cannot work with a firmware that says `hello`, or None."""
        if hello.protocol_version != Hello.PROTOCOL_VERSION:
            return (
                f"the firmware speaks wire protocol {hello.protocol_version}, the bridge "
                f"{Hello.PROTOCOL_VERSION}: flash a matching firmware"
            )
        if hello.num_actions != Action.NUM_ACTIONS:
            return (
                f"the firmware uses {hello.num_actions} actions, navhd_msgs/Action has "
                f"{Action.NUM_ACTIONS}"
            )
        want = self.config.expected_sensors
        if want and hello.num_sensors and hello.num_sensors != want:
            return (
                f"the firmware's model takes {hello.num_sensors} sensors, the host side "
                f"runs {want}"
            )
        return None

    # --- frames out -------------------------------------------------------------------------
    def _hello(self) -> Hello:
        return Hello(
            protocol_version=Hello.PROTOCOL_VERSION,
            firmware_version=0,
            model_version=0,
            num_sensors=self.config.expected_sensors or 0,
            num_actions=Action.NUM_ACTIONS,
        )

    def _write(self, fields) -> int:
        """Encode and write one frame; 0 when the port is gone (the reader thread then ends)."""
        with self._write_lock:
            if self._ser is None:
                return 0
            wire = encode_frame(type(fields).TYPE_ID, self._tx_seq, fields)
            try:
                self._ser.write(wire)
            except (serial.SerialException, OSError) as exc:
                self._broken = LinkDown("port", f"write failed: {exc}")
                return 0
            self._tx_seq = (self._tx_seq + 1) % 256
            self.stats.sent += 1
            return len(wire)

    def send(self, fields) -> bool:
        """Send one frame if the link is up; False (counted in stats.not_sent) otherwise.

        Raises:
            WireError: when `fields` cannot be encoded (wrong length, value out of range).
        """
        if self.state is not LinkState.UP:
            self.stats.not_sent += 1
            return False
        encode_frame(type(fields).TYPE_ID, 0, fields)  # raises on bad fields, before the lock
        if not self._write(fields):
            self.stats.not_sent += 1
            return False
        return True

    def firmware_stamp(self, host: Stamp) -> Stamp:
        """StampMap.firmware: the firmware's own stamp of a decision the bridge restamped."""
        return self._stamps.firmware(host)

    def exclusive(self) -> threading.Lock:
        """Held over a whole model transfer; a read-back holds it too (the firmware assembles
        both in its one spare RAM slot: a READ would end a transfer)."""
        return self._upload_lock

    def upload_model(
        self,
        version: int,
        blob: bytes,
        attempts: int = 3,
        progress: Callable[[int, int], None] | None = None,
    ) -> UploadResult:
        """Send a model blob as ModelChunks and wait for the firmware's verdict (its Hello).

        Blocks (call it from a worker thread, never the reader's). The firmware has no per-chunk
        acknowledgement; chunks are paced at the line rate so its 256-byte receive ring never
        overflows, a Hello in mid-transfer means it refused and the rest is not sent, and a
        refused or unanswered transfer is retried from offset 0.

        Args:
            version: the model_version the blob carries.
            blob: a blob that passed chunking.check_blob.
            attempts: transfers to try before giving up.
            progress: called with (bytes sent, total) after each chunk.
        """
        chunks = chunk_blob(version, blob)
        t0 = time.monotonic()
        detail, refused = "not tried", False
        with self._upload_lock:
            for attempt in range(1, attempts + 1):
                self._count("upload_attempts")
                if not self.wait_up(self.config.handshake_timeout):
                    detail, refused = f"the link is {self.state.value}", False
                    continue
                self._quiet_hellos()
                with self._cond:
                    mark = self._hellos
                for chunk in chunks:
                    n = self._write(chunk) if self.state is LinkState.UP else 0
                    if not n:
                        break
                    if progress is not None:
                        progress(chunk.offset + len(chunk.data), len(blob))
                    gap = self.config.chunk_gap
                    time.sleep(n * BITS_PER_BYTE / self.config.baud if gap is None else gap)
                    if self._hellos != mark:
                        break  # refused before the end
                with self._cond:
                    self._cond.wait_for(
                        lambda: self._hellos != mark,  # noqa: B023
                        self.config.answer_timeout,
                    )
                    answered, hello = self._hellos != mark, self.firmware
                if answered and hello is not None and hello.model_version == version:
                    return UploadResult(
                        True, f"the firmware runs model v{version}", attempt, time.monotonic() - t0
                    )
                refused = bool(answered and hello)
                detail = (
                    f"the firmware kept model v{hello.model_version}"
                    if refused and hello is not None
                    else f"no answer within {self.config.answer_timeout} s"
                )
                self._settle(mark)
        return UploadResult(False, detail, attempts, time.monotonic() - t0, refused)

    def _quiet_hellos(self, quiet: float = 0.3) -> None:
        """Wait until `quiet` s passed since the last Hello either way.

        Right after the handshake the firmware may still owe an answer to a Hello the bridge
        sent (it announced itself first, then answers ours): that Hello must not read as the
        verdict on a transfer.
        """
        with self._cond:
            while (left := self._hello_at + quiet - time.monotonic()) > 0:
                self._cond.wait(left)

    def _settle(self, mark: int, quiet: float = 0.3) -> None:
        """Wait until the Hellos refusing the rest of a failed transfer stop coming."""
        seen = mark
        with self._cond:
            while self._cond.wait_for(lambda: self._hellos != seen, quiet):  # noqa: B023
                seen = self._hellos


__all__ = [
    "BridgeLink",
    "LinkConfig",
    "LinkDown",
    "LinkEvents",
    "LinkState",
    "LinkStats",
    "StampMap",
    "UploadResult",
    "WireError",
]
