"""Who may switch the firmware's on-board learning on, off or back, and the read-back of its model.

The firmware takes AdaptCommand frames (wire type 7) from whoever holds the link and does not
authenticate them: it has no room for a key check. The bridge is the only thing that talks
serial, so it decides. It sends an AdaptCommand in two cases only:

- its own start-up parameter `adapt` (the YAML, `--set`, `-p`): whoever starts the bridge;
- an `AdaptRequest` from the ROS graph or zenoh that `AdaptGate` admits: signed by one of the
  `trusted_keys` over the robot's name, the command's fields and a sequence number, the same
  Ed25519 scheme as model updates (`navhd.security.signing`, through `navhd.model_gate.ModelGate`
  with its own `TrustStore` and the format byte SIGNATURE_FORMAT, which no model carries, so a
  model signature never verifies as a command).

Replay: the sequence must be newer than the last one this bridge took (a captured request is
refused), and within SEQUENCE_WINDOW_S of the bridge's clock (the floor starts there, so a request
captured earlier than that is refused after a restart too; one from far in the future, which
would lock every later one out, is refused as well). Operators use the Unix time in seconds, or
one more than their last sequence when that is higher (`next_sequence`).

Checks run cheapest first and before anything is decoded beyond the message itself: the command
and its fields (`check_command`), the sequence window, then the gate (format, signature, newer).
Every refusal is counted by cause (ModelGate's counter) and `first_of_cause` says when to log.

`ReadBack` reassembles the ModelChunks the firmware sends after READ, with the firmware's own
rules (in order, one transfer, bounded), refusing a first chunk whose size is out of bounds before
a buffer is made, and checks the whole blob as an update would be (`chunking.check_blob`).
"""

from __future__ import annotations

import threading
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

from navhd.bridge.chunking import FIRMWARE_BLOB_MAX, CheckedBlob, check_blob
from navhd.bridge.chunking import UpdateRefused as BlobRefused
from navhd.export.adapt import (
    DEFAULT_CLOSE_MM,
    DEFAULT_MAX_STEP,
    DEFAULT_RATE,
    DEFAULT_ROLLBACK_BELOW_Q8,
    MAX_STEP,
)
from navhd.model_gate import ModelGate, Update, UpdateRefused, message_bytes
from navhd.security.signing import Signer, TrustStore
from navhd.wire import AdaptCommand, ModelChunk

SIGNATURE_FORMAT = 128  # navhd_msgs/AdaptRequest.SIGNATURE_FORMAT
SEQUENCE_WINDOW_S = 300  # navhd_msgs/AdaptRequest.SEQUENCE_WINDOW_S
DOMAIN = b"navhd-adapt-command-v1\x00"
MAX_REQUEST_BYTES = 1024  # a CDR AdaptRequest is ~130 bytes; a zenoh payload over this is refused
MAX_KEY_ID_CHARS = 64

# Causes of refusal besides the signature's (signing.CAUSES) and ModelGate's
INVALID_COMMAND = "invalid command"
OUT_OF_WINDOW = "sequence out of window"
TOO_LARGE = "too large"
LINK_DOWN = "link down"
BUSY = "read-back busy"

START_MODES = {"off": AdaptCommand.OFF, "imitation": AdaptCommand.IMITATION,
               "reinforce": AdaptCommand.REINFORCE,
               "imitation+reinforce": AdaptCommand.IMITATION | AdaptCommand.REINFORCE}
ON_MODES = (AdaptCommand.IMITATION, AdaptCommand.REINFORCE,
            AdaptCommand.IMITATION | AdaptCommand.REINFORCE)
COMMANDS = {AdaptCommand.OFF: "off", AdaptCommand.IMITATION: "imitation",
            AdaptCommand.REINFORCE: "reinforce",
            AdaptCommand.IMITATION | AdaptCommand.REINFORCE: "imitation+reinforce",
            AdaptCommand.ROLLBACK: "rollback", AdaptCommand.READ: "read",
            AdaptCommand.STATUS: "status"}
# Commands that take learning away; sent at once, whatever else is going on (a read-back, an
# upload): the link's write lock is held for one frame at a time, and nothing queues them.
STOPPING = (AdaptCommand.OFF, AdaptCommand.ROLLBACK)


def command(name: str, rate: int = DEFAULT_RATE, max_step: int = DEFAULT_MAX_STEP,
            close_mm: int = DEFAULT_CLOSE_MM,
            rollback_below: int = DEFAULT_ROLLBACK_BELOW_Q8) -> AdaptCommand:
    """The AdaptCommand for a command name (COMMANDS' values); parameters only for an ON one."""
    code = {v: k for k, v in COMMANDS.items()}.get(name)
    if code is None:
        raise ValueError(f"unknown adapt command {name!r} (known: {', '.join(COMMANDS.values())})")
    if code not in ON_MODES:
        return AdaptCommand(command=code)
    cmd = AdaptCommand(command=code, rate=rate, max_step=max_step, close_mm=close_mm,
                       rollback_below=rollback_below)
    check_command(cmd)
    return cmd


def request_fields(cmd: AdaptCommand) -> AdaptCommand:
    """What a request may set: the answer fields (counters) zeroed; an OFF / ROLLBACK / READ /
    STATUS carries no parameters either."""
    if cmd.command in ON_MODES:
        return AdaptCommand(command=cmd.command, rate=cmd.rate, max_step=cmd.max_step,
                            close_mm=cmd.close_mm, rollback_below=cmd.rollback_below)
    return AdaptCommand(command=cmd.command)


def check_command(cmd: AdaptCommand) -> None:
    """Raise UpdateRefused(INVALID_COMMAND) unless the firmware would take these fields."""
    if cmd.command not in COMMANDS:
        raise UpdateRefused(INVALID_COMMAND, f"no such adapt command {cmd.command}")
    if cmd.command in ON_MODES:
        if not (0 <= cmd.rate <= 255 and 1 <= cmd.max_step <= MAX_STEP
                and 0 <= cmd.close_mm <= 0xFFFF and -32768 <= cmd.rollback_below <= 32767):
            raise UpdateRefused(INVALID_COMMAND, f"rate {cmd.rate} / max_step {cmd.max_step} / "
                                f"close_mm {cmd.close_mm} / rollback_below "
                                f"{cmd.rollback_below} out of range (max_step 1..{MAX_STEP})")


def signed_bytes(robot: str, cmd: AdaptCommand) -> bytes:
    """The data a request's signature covers (with its sequence and SIGNATURE_FORMAT, through
    signing.signed_message): the robot's name, so a request for one robot does nothing on
    another, and the command's request fields as the wire encodes them."""
    return DOMAIN + robot.encode("utf-8") + b"\x00" + request_fields(cmd).encode()


@dataclass(frozen=True)
class Request:
    """One AdaptRequest as it arrived (navhd_msgs/AdaptRequest's fields)."""

    sequence: int
    command: AdaptCommand
    key_id: str = ""
    signature: bytes = b""
    origin: str = "adapt_request"

    @classmethod
    def from_msg(cls, msg, origin: str = "adapt_request") -> Request:
        c = msg.command
        return cls(int(msg.sequence),
                   AdaptCommand(command=int(c.command), rate=int(c.rate),
                                max_step=int(c.max_step), close_mm=int(c.close_mm),
                                rollback_below=int(c.rollback_below)),
                   str(msg.key_id), message_bytes(msg.signature),
                   origin)

    @property
    def name(self) -> str:
        return COMMANDS.get(self.command.command, f"command {self.command.command}")


def sign_request(signer: Signer, robot: str, cmd: AdaptCommand, sequence: int) -> Request:
    """A request signed for `robot` (the operator's side: `navhd adapt`, tests)."""
    sig = signer.sign(sequence, SIGNATURE_FORMAT, signed_bytes(robot, cmd))
    return Request(sequence, request_fields(cmd), sig.key_id, sig.signature)


def next_sequence(last: int = 0, clock: Callable[[], float] = time.time) -> int:
    """The sequence for a new request: the Unix time in s, or `last` + 1 when that is higher."""
    return max(int(clock()), last + 1)


class AdaptGate:
    """Admits AdaptRequests for one robot (see the module docstring).

    Args:
        robot: the robot's name (the zenoh key chunk), bound into every signature.
        trust: the trusted keys, a TrustStore of its own (its floor is the request sequence,
            not a model version); None: every request is refused ("no trusted keys").
        clock: Unix time in s.
        window: s a sequence may be from the clock.
    """

    def __init__(self, robot: str, trust: TrustStore | None,
                 clock: Callable[[], float] = time.time, window: int = SEQUENCE_WINDOW_S) -> None:
        self.robot = robot
        self.clock = clock
        self.window = window
        self.gate = ModelGate(SIGNATURE_FORMAT, trust, allow_unsigned=False,
                              running_version=max(0, int(clock()) - window))
        self._lock = threading.Lock()

    @property
    def mode(self) -> str:
        if self.gate.trust is None:
            return "refused (no trusted keys)"
        return f"signed by {len(self.gate.trust.keys)} trusted key(s)"

    @property
    def floor(self) -> int:
        return self.gate.running_version

    def refused(self) -> Counter[str]:
        with self._lock:
            return Counter(self.gate.refused)

    def refuse(self, cause: str) -> bool:
        """Count a refusal decided outside `admit` (too large, link down); True: log it."""
        with self._lock:
            self.gate.refuse(cause)
            return self.gate.first_of_cause(cause)

    def admit(self, req: Request, send: Callable[[AdaptCommand], bool] | None = None) -> None:
        """Raise UpdateRefused unless `req` may go to the firmware; then `send` it (under the
        gate's lock, so of two admitted requests the older is never sent after the newer).
        `send` returning False refuses it as LINK_DOWN, and its sequence is not used up."""
        with self._lock:
            try:
                self._admit(req)
            except UpdateRefused as exc:
                if exc.cause in (INVALID_COMMAND, OUT_OF_WINDOW):
                    self.gate.refuse(exc.cause)  # the gate counts only what it decides itself
                raise
            if send is not None and not send(request_fields(req.command)):
                self.gate.refuse(LINK_DOWN)
                raise UpdateRefused(LINK_DOWN, "the serial link is not up: not sent")
            self.gate.accept(req.sequence)

    def first_of_cause(self, cause: str) -> bool:
        with self._lock:
            return self.gate.first_of_cause(cause)

    def _admit(self, req: Request) -> None:
        check_command(req.command)
        if len(req.key_id) > MAX_KEY_ID_CHARS:
            raise UpdateRefused(INVALID_COMMAND, f"a key id of {len(req.key_id)} characters")
        now = int(self.clock())
        if req.sequence > now + self.window:
            raise UpdateRefused(OUT_OF_WINDOW, f"sequence {req.sequence} is more than "
                                               f"{self.window} s ahead of this clock ({now})")
        data = signed_bytes(self.robot, req.command)
        self.gate.admit(Update(req.sequence, SIGNATURE_FORMAT, data, zlib.crc32(data),
                               req.key_id, req.signature, req.origin))


class ReadBackError(ValueError):
    """A read-back that cannot be the firmware's model; the message says why."""


class ReadBack:
    """The ModelChunks of one read-back, assembled with the firmware's rules (chunking's
    docstring): offset 0 first, then each chunk where the last ended, one version, size and CRC.

    Args:
        num_sensors: the sensor count the link runs with (None: any).
        max_size: the largest blob accepted; a first chunk announcing more is refused before
            any buffer is made.
    """

    def __init__(self, num_sensors: int | None = None, max_size: int = FIRMWARE_BLOB_MAX) -> None:
        self.num_sensors = num_sensors
        self.max_size = max_size
        self._first: ModelChunk | None = None
        self._buf = bytearray()

    def feed(self, chunk: ModelChunk) -> CheckedBlob | None:
        """Take one chunk; the checked blob once the last arrived, else None.

        Raises:
            ReadBackError: a chunk out of order, of another transfer, too large, or a whole blob
                that fails check_blob (CRC, parse, version, sensors).
        """
        first = self._first
        if first is None:
            if chunk.offset != 0:
                raise ReadBackError(f"the read-back starts at offset {chunk.offset}, not 0")
            if not 0 < chunk.total_size <= self.max_size:
                raise ReadBackError(f"a read-back of {chunk.total_size} bytes "
                                    f"(1..{self.max_size})")
            self._first = first = replace(chunk, data=[])
            self._buf = bytearray()
        if (chunk.model_version, chunk.total_size, chunk.crc32) != (
                first.model_version, first.total_size, first.crc32):
            raise ReadBackError(f"chunk at {chunk.offset} belongs to another transfer")
        if chunk.offset != len(self._buf):
            raise ReadBackError(f"chunk at {chunk.offset}, expected {len(self._buf)}")
        if not chunk.data or len(chunk.data) > first.total_size - len(self._buf):
            raise ReadBackError(f"chunk at {chunk.offset} of {len(chunk.data)} bytes does not fit "
                                f"{first.total_size}")
        self._buf += bytes(chunk.data)
        if len(self._buf) < first.total_size:
            return None
        try:
            return check_blob(first.model_version, bytes(self._buf), first.crc32,
                              self.num_sensors, self.max_size)
        except BlobRefused as exc:
            raise ReadBackError(str(exc)) from None

    @property
    def received(self) -> int:
        return len(self._buf)
