"""Model updates for the firmware: which model it should run, and one thread that sends it.

`ModelUploader` is the upload policy of the bridge, ROS-free:

- `submit()` checks a blob the way the firmware will (`check_blob`) and makes it the *desired*
  model, the one the firmware should run. The upload thread sends it unless the firmware runs it
  already.
- Only the newest desired model is sent: one submitted while a transfer runs is sent right
  after that transfer ends, whatever its outcome.
- A firmware that comes back without the desired model (a reboot loses a model sent over the
  link) gets it again (`on_link_up`).
- A model the firmware refused (it answered and kept its own) stops being desired, so it is not
  re-sent at every reconnect; a transfer that got no answer keeps it desired.

All of its state (the desired model, whether it is due, the transfer in flight, the counts, the
firmware's reported model) is guarded by one lock, `_cond`; the link's reader thread, the caller
(the node's executor) and the upload thread all go through it. The refusal rule is the reason:
"clear the desired model if it is still the one that was refused" is checked and cleared under
the lock, so a newer model submitted during the transfer cannot be dropped by it.
"""

from __future__ import annotations

import enum
import threading
from collections.abc import Callable
from dataclasses import dataclass

from navhd.bridge.chunking import CheckedBlob, check_blob
from navhd.bridge.link import BridgeLink, UploadResult
from navhd.wire import Hello


class Submitted(enum.Enum):
    """What `ModelUploader.submit` did with a checked model."""

    SENDING = "sending"  # handed to the upload thread
    RUNNING = "running"  # the firmware runs it already: desired, nothing to send


@dataclass(frozen=True)
class UploaderState:
    """A consistent snapshot of a ModelUploader (taken under its lock)."""

    desired: CheckedBlob | None
    """The model the firmware should run; None before any, or after the firmware refused it."""
    due: bool
    """The desired model waits for the upload thread."""
    in_flight: CheckedBlob | None
    """The model being transferred now."""
    firmware_model: int
    """The model version the firmware last reported (Hello or Action); 0 before any."""
    transfers: int
    """Transfers finished (each of up to `attempts` attempts), whatever their outcome."""
    attempts: int
    """Attempts those transfers took, summed."""
    last: tuple[CheckedBlob, UploadResult] | None
    """The latest finished transfer and how it ended."""


def _ignore(_checked: CheckedBlob, _result: UploadResult) -> None:
    return None


class ModelUploader:
    """Keeps the firmware on the desired model over `link`, from its own thread.

    Args:
        link: the serial link (`BridgeLink.upload_model` does one transfer with retries).
        attempts: attempts per transfer before it counts as failed.
        on_result: called from the upload thread after each transfer (after the state is
            updated), e.g. to log it.
    """

    def __init__(
        self,
        link: BridgeLink,
        attempts: int = 3,
        on_result: Callable[[CheckedBlob, UploadResult], None] = _ignore,
    ) -> None:
        if attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {attempts}")
        self.link = link
        self.attempts = attempts
        self.on_result = on_result
        self._cond = threading.Condition()
        self._desired: CheckedBlob | None = None
        self._due = False
        self._in_flight: CheckedBlob | None = None
        self._firmware_model = 0
        self._transfers = 0
        self._attempts = 0
        self._last: tuple[CheckedBlob, UploadResult] | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="bridge-upload", daemon=True)
        self._thread.start()

    def close(self, timeout: float = 2.0) -> None:
        """Stop the upload thread; a transfer in flight ends at its next attempt's timeout."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)

    # --- inputs -----------------------------------------------------------------------------
    def submit(self, version: int, blob: bytes, crc32: int) -> tuple[CheckedBlob, Submitted]:
        """Check a FORMAT_FIXED_POINT blob and make it the desired model.

        Raises:
            UpdateRefused: the firmware would refuse it (CRC, size, version, sensor count).
        """
        fw = self.link.firmware
        sensors = (
            fw.num_sensors if fw and fw.num_sensors else None
        ) or self.link.config.expected_sensors
        checked = check_blob(version, blob, crc32, sensors)
        with self._cond:
            self._desired = checked
            if self._in_flight is None and self._runs(checked):
                return checked, Submitted.RUNNING
            self._due = True
            self._cond.notify_all()
        return checked, Submitted.SENDING

    def note_firmware_model(self, version: int) -> None:
        """The firmware reported running `version` (in a Hello or an Action)."""
        with self._cond:
            self._firmware_model = version

    def on_link_up(self, hello: Hello) -> CheckedBlob | None:
        """A (re)connected firmware said `hello`: the desired model it lacks, queued again."""
        with self._cond:
            self._firmware_model = hello.model_version
            want = self._desired
            if want is None or hello.model_version == want.version:
                return None
            self._due = True
            self._cond.notify_all()
            return want

    # --- state ------------------------------------------------------------------------------
    @property
    def firmware_model(self) -> int:
        with self._cond:
            return self._firmware_model

    def state(self) -> UploaderState:
        with self._cond:
            return self._snapshot()

    def wait_for(self, predicate: Callable[[UploaderState], bool], timeout: float) -> bool:
        """Wait until `predicate(state)` holds (rechecked at every change); False on timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self._snapshot()), timeout)

    def _snapshot(self) -> UploaderState:
        return UploaderState(
            self._desired,
            self._due,
            self._in_flight,
            self._firmware_model,
            self._transfers,
            self._attempts,
            self._last,
        )

    def _runs(self, checked: CheckedBlob) -> bool:
        fw = self.link.firmware  # the Hello of the current connection; None while down
        return fw is not None and fw.model_version == checked.version

    # --- the upload thread ------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closed or self._due)
                if self._closed:
                    return
                checked, self._due = self._desired, False
                skip = checked is None or self._runs(checked)
                if not skip:
                    self._in_flight = checked
                self._cond.notify_all()
            if checked is None or skip:
                continue  # queued twice (an update and a relink): it is already running
            try:
                result = self.link.upload_model(checked.version, checked.blob, self.attempts)
            except Exception as exc:  # noqa: BLE001 (a dead upload thread would go unnoticed)
                result = UploadResult(False, f"upload failed: {exc!r}", 0, 0.0)
            with self._cond:
                self._in_flight = None
                self._transfers += 1
                self._attempts += result.attempts
                self._last = (checked, result)
                if result.refused and self._desired is checked:
                    self._desired = None  # a newer model submitted meanwhile stays desired
                self._cond.notify_all()
            self.on_result(checked, result)
