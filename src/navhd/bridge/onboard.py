"""On-board learning over the link: which AdaptCommands go out, their answers, the read-back.

`OnboardLearning` is the bridge's side of the firmware's learning (docs/BRIDGE.md), ROS-free:

- `submit()` gates an AdaptRequest (`AdaptGate`: signed, newer) and sends it as an AdaptCommand.
  A READ goes to its own thread, which holds the link (`BridgeLink.exclusive`: no model transfer
  meanwhile, both use the firmware's one spare RAM slot), sends READ and assembles the
  ModelChunks (`ReadBack`) within `read_timeout`. One read-back at a time; another is BUSY.
- The firmware answers every AdaptCommand, in order: the oldest unanswered command takes the next
  answer (`on_fw_adapt`). An answer nobody asked for is its automatic rollback (the running
  reward fell under rollback_below): learning is then no longer wanted, and the bridge never
  re-arms it; a person decides.
- What learning should run (the start-up ON command, then the last trusted ON; None after an
  OFF, a ROLLBACK or an automatic rollback) is re-sent by `rearm()` at every link-up and
  firmware Hello: a reboot or a new model comes back learning nothing.
- `label()` forwards a host Action of reason COMMANDED while learning from labels is wanted.

Every request gets one `OnboardReply` through `on_reply`: refused with a cause, the firmware's
answer, or the model read back; news nobody asked for has sequence 0.

Threads: the link's reader thread (answers, chunks, link-up, Hellos), the caller's (the node's
executor, zenoh's: submit, label) and the read-back thread. All the state is guarded by one
lock, `_cond` (a Condition over an RLock: rearm reads what is wanted and sends it in one hold).
A command is written to the link while it is held, so `_sent` is in the wire's order and an
answer is never paired before its command is listed. `on_reply` and the log are called with it
released. Lock order: AdaptGate's (it sends from inside `admit`), then `_cond`, then the link's
write lock; the read-back thread takes `link.exclusive()` before `_cond`, never inside it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple, Protocol

from navhd.bridge.adapt import (
    BUSY,
    COMMANDS,
    MAX_REQUEST_BYTES,
    ON_MODES,
    START_MODES,
    STOPPING,
    TOO_LARGE,
    AdaptGate,
    ReadBack,
    ReadBackError,
    Request,
)
from navhd.bridge.chunking import CheckedBlob
from navhd.bridge.link import BridgeLink
from navhd.model_gate import UpdateRefused
from navhd.wire import Action, AdaptCommand, ModelChunk, WireError

READ_TIMEOUT = 5.0  # s for the firmware's read-back (8 KB at 115200 baud is 0.7 s)
ANSWER_TIMEOUT = 2.0  # s an AdaptCommand's answer is waited for before its request is forgotten
LOG_PERIOD = 5.0  # s between log lines about repeated bad input (stray chunks, bad labels)


class Log(Protocol):
    """Where the log lines go: an rclpy logger (bridge_node's) or a logging.Logger."""

    def info(self, message: str, /) -> object: ...

    def warning(self, message: str, /) -> object: ...

    def error(self, message: str, /) -> object: ...


@dataclass(frozen=True)
class OnboardReply:
    """The answer to one AdaptRequest (navhd_msgs/AdaptReply's fields, ROS-free)."""

    sequence: int
    """The request's; 0 for what nobody asked for (an automatic rollback, a re-armed command's
    answer, a payload refused before its sequence was read)."""
    refused: str = ""
    """Why it was not done: a cause (navhd.bridge.adapt, navhd.security.signing) or
    "read-back failed: ..."; "" when it was."""
    state: AdaptCommand | None = None
    """The firmware's answer: the mode it runs and its counters."""
    model: CheckedBlob | None = None
    """READ: the model read back, checked as an update would be."""


class _Sent(NamedTuple):
    sequence: int  # the request's; 0 for a re-armed command
    command: int  # AdaptCommand.command
    when: float  # clock() when written


def _ignore(_reply: OnboardReply) -> None:
    return None


class OnboardLearning:
    """The firmware's on-board learning, driven over `link` (see the module docstring).

    Args:
        link: the serial link (`send`, `exclusive`, `firmware_stamp`; its config's
            expected_sensors is what a read-back must take).
        gate: admits requests (trusted keys, newer sequence); its refusal counts are the node's
            to summarize.
        start: the ON command to run from the start (the node's `adapt` parameters), or None.
        on_reply: called with each reply, from the thread that decided it (the caller's, the
            link's, the read-back's), never under the lock.
        log: gets the log lines; logging.getLogger(__name__) when None.
        read_timeout: s a read-back may take once READ is sent.
        answer_timeout: s an answer is waited for; older unanswered commands are forgotten.
        log_period: s between repeated lines about bad input.
        clock: monotonic s.
    """

    def __init__(
        self,
        link: BridgeLink,
        gate: AdaptGate,
        start: AdaptCommand | None = None,
        on_reply: Callable[[OnboardReply], None] = _ignore,
        log: Log | None = None,
        read_timeout: float = READ_TIMEOUT,
        answer_timeout: float = ANSWER_TIMEOUT,
        log_period: float = LOG_PERIOD,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if start is not None and start.command not in ON_MODES:
            raise ValueError(f"the start-up command must turn learning on, got {start.command}")
        self.link = link
        self.gate = gate
        self.on_reply = on_reply
        self.log: Log = log if log is not None else logging.getLogger(__name__)
        self.read_timeout = read_timeout
        self.answer_timeout = answer_timeout
        self.log_period = log_period
        self.clock = clock
        self._cond = threading.Condition(threading.RLock())
        self._wanted = start  # the ON command re-armed at link-up and Hellos; None: none
        self._sent: list[_Sent] = []  # written and unanswered, oldest first
        self._reading = False  # a READ admitted and not yet replied to (reserved by submit)
        self._read: ReadBack | None = None  # its chunks, from when READ is written
        self._read_outcome: CheckedBlob | str | None = None  # the model, or why not
        self._read_state: AdaptCommand | None = None  # the firmware's answer to READ
        self._read_thread: threading.Thread | None = None
        self._unexpected_chunks = 0
        self._logged: dict[str, float] = {}  # clock() of the last throttled line, per kind
        self._closed = False

    # --- state ------------------------------------------------------------------------------
    @property
    def wanted(self) -> AdaptCommand | None:
        """The ON command learning should run (re-armed at link-up and Hellos); None: off."""
        with self._cond:
            return self._wanted

    @property
    def reading(self) -> bool:
        """A read-back is in progress (another READ is refused BUSY)."""
        with self._cond:
            return self._reading

    @property
    def unanswered(self) -> int:
        """AdaptCommands written and not answered yet (forgotten after answer_timeout)."""
        with self._cond:
            return len(self._sent)

    @property
    def unexpected_chunks(self) -> int:
        """ModelChunks from the firmware with no read-back asked for (or after it ended)."""
        with self._cond:
            return self._unexpected_chunks

    # --- from the network -------------------------------------------------------------------
    def submit(self, req: Request) -> None:
        """Gate `req` and send it; a READ goes to its own thread. OFF and ROLLBACK are written
        at once from the calling thread: nothing queues them."""
        reading = req.command.command == AdaptCommand.READ
        if reading:
            with self._cond:  # one read-back at a time: reserved here, freed by its thread
                busy, self._reading = self._reading, True
            if busy:
                self._refused(req.sequence, req.name, req.origin, UpdateRefused(
                    BUSY, "a read-back is in progress"), self.gate.refuse(BUSY))
                return
        try:
            self.gate.admit(req, None if reading else lambda c: self._send(req.sequence, c))
        except BaseException as exc:
            if reading:
                with self._cond:
                    self._reading = False
            if not isinstance(exc, UpdateRefused):
                raise
            self._refused(req.sequence, req.name, req.origin, exc,
                          self.gate.first_of_cause(exc.cause))
            return
        self.log.info(f"adapt request #{req.sequence} ({req.name}) from {req.origin} "
                      f"(key {req.key_id}): sent to the firmware")
        if reading:
            thread = threading.Thread(target=self._read_back, args=(req,),
                                      name="bridge-read-back", daemon=True)
            with self._cond:
                self._read_thread = thread
            thread.start()

    def too_large(self, origin: str, size: int) -> bool:
        """Whether a payload of `size` bytes is over MAX_REQUEST_BYTES; it is then refused
        before anything is decoded (counted, logged once per cause, replied with sequence 0)."""
        if size <= MAX_REQUEST_BYTES:
            return False
        self._refused(0, "request", origin, UpdateRefused(
            TOO_LARGE, f"{size} bytes, an AdaptRequest has at most {MAX_REQUEST_BYTES}"),
            self.gate.refuse(TOO_LARGE))
        return True

    def label(self, action: Action) -> bool:
        """Onboard drive: while the firmware learns from labels, a host Action of reason
        COMMANDED (teleop_node's, demonstrator_node's; not the firmware's own) is one, for the
        decision it is stamped with; it goes with the firmware's own stamp of that decision.
        Written under the lock, so no label follows the OFF that ended imitation. True: sent."""
        if action.source == Action.SOURCE_FIRMWARE or action.reason != Action.REASON_COMMANDED:
            return False
        with self._cond:
            wanted = self._wanted
            if wanted is None or not wanted.command & AdaptCommand.IMITATION:
                return False
            try:
                return self.link.send(
                    replace(action, header=self.link.firmware_stamp(action.header)))
            except WireError as exc:
                problem, say = exc, self._throttled("label")
        if say:
            self.log.error(f"cannot forward a label: {problem}")
        return False

    # --- from the firmware (the link's reader thread) ---------------------------------------
    def rearm(self) -> bool:
        """Send the wanted ON command again (a new link, a rebooted firmware, a new model: each
        comes back learning nothing); its answer is replied with sequence 0. True: sent."""
        with self._cond:
            wanted = self._wanted
            return wanted is not None and self._send(0, wanted)

    def on_fw_adapt(self, answer: AdaptCommand) -> None:
        """The firmware's answer to the oldest unanswered AdaptCommand; one nobody asked for is
        an automatic rollback."""
        with self._cond:
            sent = self._sent.pop(0) if self._sent else None
            if sent is None and answer.rolled_back:
                self._wanted = None  # never re-armed by the bridge: a person decides
            if sent is not None and sent.command == AdaptCommand.READ:
                self._read_state = answer  # the reply goes with the model
                return
        mode = COMMANDS.get(answer.command, str(answer.command))
        if sent is None:
            if answer.rolled_back:
                self.log.warning(
                    f"the firmware rolled its learning back by itself (running reward "
                    f"{answer.reward_avg / 256:.2f} after {answer.frames} frames, "
                    f"{answer.updates} updates); learning is off")
            self.on_reply(OnboardReply(0, state=answer))
            return
        if sent.command in START_MODES.values() and answer.command != sent.command:
            self.log.error(f"the firmware refused learning {COMMANDS[sent.command]} "
                           f"(it runs {mode})")
        else:
            self.log.info(f"the firmware's learning: {mode} ({answer.updates} updates, "
                          f"{answer.frames} frames)")
        self.on_reply(OnboardReply(sent.sequence, state=answer))

    def on_fw_model_chunk(self, chunk: ModelChunk) -> None:
        """One chunk of the read-back; the read-back thread is woken when it is whole or bad."""
        with self._cond:
            rb = self._read
            if rb is not None and self._read_outcome is None:
                try:
                    checked = rb.feed(chunk)
                except ReadBackError as exc:
                    self._read_outcome = str(exc)
                else:
                    if checked is not None:
                        self._read_outcome = checked
                self._cond.notify_all()
                return
            self._unexpected_chunks += 1
            count, say = self._unexpected_chunks, self._throttled("chunk")
        if say:
            self.log.warning(f"a ModelChunk from the firmware with no read-back asked for "
                             f"({count} so far)")

    # --- lifecycle --------------------------------------------------------------------------
    def close(self, timeout: float = 2.0) -> None:
        """End a read-back in progress, unreplied (nobody is left to take it), and join it."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
            thread = self._read_thread
        if thread is not None:
            thread.join(timeout)

    # --- internals --------------------------------------------------------------------------
    def _send(self, sequence: int, command: AdaptCommand) -> bool:
        """Write one AdaptCommand, its answer expected in order (the firmware answers each).
        What is wanted follows what went out: an ON from now on, nothing after OFF / ROLLBACK."""
        with self._cond:
            now = self.clock()
            self._sent = [e for e in self._sent if now - e.when < self.answer_timeout]
            if command.command == AdaptCommand.READ:  # chunks are taken from here on
                self._read = ReadBack(self.link.config.expected_sensors)
                self._read_outcome = self._read_state = None
            if not self.link.send(command):
                return False
            self._sent.append(_Sent(sequence, command.command, now))
            if command.command in ON_MODES:
                self._wanted = command
            elif command.command in STOPPING:
                self._wanted = None
        return True

    def _refused(self, sequence: int, name: str, origin: str, exc: UpdateRefused,
                 log: bool) -> None:
        if log:
            self.log.error(
                f"refusing adapt request #{sequence} ({name}) from {origin} ({exc.cause}): "
                f"{exc}; further refusals for this cause are counted, not logged")
        self.on_reply(OnboardReply(sequence, refused=exc.cause))

    def _read_back(self, req: Request) -> None:
        """The READ request's thread: no model transfer meanwhile (link.exclusive), READ, the
        chunks assembled by on_fw_model_chunk, the reply with the model or why not."""
        outcome: CheckedBlob | str = "not sent: the serial link is not up"
        state = None
        try:
            with self.link.exclusive():
                if self._send(req.sequence, AdaptCommand(command=AdaptCommand.READ)):
                    with self._cond:
                        self._cond.wait_for(
                            lambda: self._read_outcome is not None or self._closed,
                            self.read_timeout)
                        received = self._read.received if self._read else 0
                        outcome = (self._read_outcome if self._read_outcome is not None else
                                   f"no whole read-back within {self.read_timeout} s "
                                   f"({received} bytes)")
                        state = self._read_state
        finally:
            with self._cond:
                self._reading, self._read = False, None
                closed = self._closed
        if closed:
            return
        if isinstance(outcome, CheckedBlob):
            self.log.info(f"read back model v{outcome.version} from the firmware "
                          f"({len(outcome.blob)} bytes) for request #{req.sequence}")
            self.on_reply(OnboardReply(req.sequence, state=state, model=outcome))
        else:
            refused = f"read-back failed: {outcome}"
            self.log.error(f"adapt request #{req.sequence}: {refused}")
            self.on_reply(OnboardReply(req.sequence, refused=refused, state=state))

    def _throttled(self, kind: str) -> bool:
        """Under _cond: whether a `kind` line is due (at most one per log_period)."""
        now = self.clock()
        if now - self._logged.get(kind, -math.inf) < self.log_period:
            return False
        self._logged[kind] = now
        return True
