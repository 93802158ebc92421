"""Who may change the firmware's model: every blob passes `navhd.model_gate.ModelGate` first.

The bridge takes FORMAT_FIXED_POINT updates from the ROS `model_update` topic and from zenoh
`navhd/<robot>/cmd/model_update`, where anyone on the DDS graph or the zenoh network can put one.
`FirmwareGate` stands between them and `ModelUploader`: an update reaches the uploader (and so
the firmware) only when the gate admits it (format, CRC, then a signature by one of the
`trusted_keys` and a version newer than the running model; or, with the development switch,
any good CRC and a newer version; with neither, nothing: hot swap disabled).

"Running" is the firmware's model, not a number the bridge keeps: the floor a new version must
beat is the model version the firmware last reported (its Hello at link-up and after each
transfer), or the newest version this bridge handed to the uploader when that is higher. The
second half is what stops a downgrade after a reboot: a firmware that comes back with its flash
model v1 while the bridge still wants v5 (and re-sends it) must not take a replayed v3 meanwhile.

Until the firmware has reported once, the floor is unknown: an update that passes every other
check waits (the newest version only) and is compared, then sent or refused, when the firmware
reports.

Thread safety: `submit` (the ROS executor, zenoh's callback threads) and `firmware_reports`
(the link's reader thread) go through one lock, held over admit + uploader.submit, so of two
updates arriving together the older can never be submitted after the newer one. `on_outcome`
is called after the lock is released.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from navhd.bridge.chunking import CheckedBlob
from navhd.bridge.chunking import UpdateRefused as BlobRefused
from navhd.bridge.uploader import ModelUploader, Submitted
from navhd.model_gate import INVALID_MODEL, ModelGate, Update, UpdateRefused
from navhd.security.signing import NOT_NEWER, TrustStore

# navhd_msgs/ModelUpdate.FORMAT_FIXED_POINT (this package is ROS-free)
FORMAT_FIXED_POINT = 2


@dataclass(frozen=True)
class Outcome:
    """What became of one update; exactly one of `refused`, `submitted`, `waiting` is set."""

    update: Update
    refused: UpdateRefused | None = None
    first_of_cause: bool = False
    """The first refusal for this cause: log it (later ones are only counted)."""
    checked: CheckedBlob | None = None
    submitted: Submitted | None = None
    waiting: bool = False
    """Admitted but held until the firmware reports its model version."""


def _ignore(_outcome: Outcome) -> None:
    return None


class FirmwareGate:
    """ModelGate(FORMAT_FIXED_POINT) in front of a ModelUploader, floor = the firmware's model.

    Args:
        uploader: where admitted blobs go.
        trust: the trusted keys (None for the two keyless modes).
        allow_unsigned: the development switch (ignored when `trust` is given).
        on_outcome: called with every Outcome, from the thread that decided it.
    """

    def __init__(self, uploader: ModelUploader, trust: TrustStore | None, allow_unsigned: bool,
                 on_outcome: Callable[[Outcome], None] = _ignore) -> None:
        self.uploader = uploader
        self.gate = ModelGate(FORMAT_FIXED_POINT, trust, allow_unsigned, running_version=0)
        self.on_outcome = on_outcome
        self._lock = threading.Lock()
        self._reported: int | None = None  # the firmware's model version; None before any
        self._highest = 0  # newest version handed to the uploader
        self._waiting: Update | None = None

    @property
    def mode(self) -> str:
        return self.gate.mode

    @property
    def allow_unsigned(self) -> bool:
        return self.gate.allow_unsigned

    @property
    def floor(self) -> int | None:
        """The version an update must be newer than; None until the firmware has reported."""
        with self._lock:
            return None if self._reported is None else self.gate.running_version

    def refused(self) -> Counter[str]:
        """Refusals so far, by cause (a copy)."""
        with self._lock:
            return Counter(self.gate.refused)

    def submit(self, update: Update) -> Outcome:
        """Admit `update` and hand it to the uploader, or refuse it, or hold it (see module)."""
        with self._lock:
            try:
                self.gate.admit(update)  # format, CRC, signature, version vs the floor
            except UpdateRefused as exc:
                outcome = self._refused(update, exc)
            else:
                if self._reported is None:
                    outcome = self._wait(update)
                else:
                    outcome = self._hand_over(update)
        self.on_outcome(outcome)
        return outcome

    def firmware_reports(self, version: int) -> Outcome | None:
        """The firmware runs model `version` (a Hello on an up link); decides a waiting update."""
        with self._lock:
            self._reported = version
            self._set_floor()
            update, self._waiting = self._waiting, None
            if update is None:
                return None
            if update.version <= self.gate.running_version:
                self.gate.refuse(NOT_NEWER)
                outcome = self._refused(update, UpdateRefused(
                    NOT_NEWER, f"v{update.version} is not newer than the firmware's "
                               f"v{self.gate.running_version}"))
            else:
                outcome = self._hand_over(update)
        self.on_outcome(outcome)
        return outcome

    # --- under the lock ---------------------------------------------------------------------
    def _hand_over(self, update: Update) -> Outcome:
        try:
            checked, submitted = self.uploader.submit(update.version, update.data, update.crc32)
        except BlobRefused as exc:  # what the firmware itself would refuse
            self.gate.refuse(INVALID_MODEL)
            return self._refused(update, UpdateRefused(INVALID_MODEL, str(exc)))
        self.gate.accept(update.version)
        self._highest = max(self._highest, update.version)
        self._set_floor()
        return Outcome(update, checked=checked, submitted=submitted)

    def _wait(self, update: Update) -> Outcome:
        held = self._waiting
        if held is not None and update.version <= held.version:
            self.gate.refuse(NOT_NEWER)
            return self._refused(update, UpdateRefused(
                NOT_NEWER, f"v{update.version} is not newer than v{held.version}, which waits "
                           f"for the firmware"))
        self._waiting = update
        return Outcome(update, waiting=True)

    def _refused(self, update: Update, exc: UpdateRefused) -> Outcome:
        return Outcome(update, refused=exc, first_of_cause=self.gate.first_of_cause(exc.cause))

    def _set_floor(self) -> None:
        floor = max(self._reported or 0, self._highest)
        self.gate.running_version = floor
        if self.gate.trust is not None:
            self.gate.trust.running_version = floor
