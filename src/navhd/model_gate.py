"""The gate every model update passes before it may change what the robot does.

`policy_node` (checkpoints) and `bridge_node` (firmware blobs) take model updates from the
network, where anyone can publish. The gate decides, cheapest check first and before any of the
model is parsed: the format, the CRC (transport damage), then who made it and whether it is newer
(`navhd.security.signing`). Three modes, chosen at start-up:

- trusted keys: only an update signed by one of them, newer than the running model, passes;
- no keys, no switch (the default): no update passes ("hot swap disabled"): a node started
  without keys keeps the model it was started with;
- `allow_unsigned` (the development switch, which the nodes warn about loudly): any update with
  a good CRC and a higher version passes, as before signatures existed.

Each refusal is counted by cause; `first_of_cause` tells the caller when to log (once per cause).
"""

from __future__ import annotations

import zlib
from collections import Counter
from dataclasses import dataclass

from navhd.security.signing import NOT_NEWER, SignatureError, TrustStore

WRONG_FORMAT = "wrong format"
CRC_MISMATCH = "crc mismatch"
NO_TRUSTED_KEYS = "no trusted keys"
INVALID_MODEL = "invalid model"


class UpdateRefused(ValueError):
    """An update the gate refused; `cause` says why (signing.CAUSES or this module's)."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause


def message_bytes(field) -> bytes:
    """A uint8[] field as bytes: rclpy gives array.array or numpy, rosbags / zenoh decoders
    a bytes-like."""
    return field.tobytes() if hasattr(field, "tobytes") else bytes(field)


@dataclass(frozen=True)
class Update:
    """One model update as it arrived (navhd_msgs/ModelUpdate's fields)."""

    version: int
    fmt: int
    data: bytes
    crc32: int
    key_id: str = ""
    signature: bytes = b""
    origin: str = "model_update"

    @classmethod
    def from_msg(cls, msg, origin: str = "model_update") -> Update:
        return cls(int(msg.model_version), int(msg.format), message_bytes(msg.data),
                   int(msg.crc32), str(msg.key_id), message_bytes(msg.signature), origin)


class ModelGate:
    """Admits or refuses updates of one format for one running model.

    Args:
        fmt: the only ModelUpdate.FORMAT_* this consumer takes.
        trust: the trusted keys; None for the two keyless modes.
        allow_unsigned: the development switch (ignored when `trust` is given).
        running_version: the version of the model running now.
    """

    def __init__(self, fmt: int, trust: TrustStore | None, allow_unsigned: bool,
                 running_version: int) -> None:
        self.fmt = fmt
        self.trust = trust
        self.allow_unsigned = allow_unsigned and trust is None
        self.running_version = running_version
        if trust is not None:
            trust.running_version = running_version
        self.refused: Counter[str] = Counter()
        self.accepted = 0

    @property
    def mode(self) -> str:
        if self.trust is not None:
            return f"signed by {len(self.trust.keys)} trusted key(s)"
        return "UNSIGNED (development switch)" if self.allow_unsigned else "hot swap disabled"

    def admit(self, update: Update) -> None:
        """Raise UpdateRefused unless `update` may be loaded; nothing of it is parsed here."""
        try:
            self._admit(update)
        except UpdateRefused as exc:
            self.refused[exc.cause] += 1
            raise

    def _admit(self, u: Update) -> None:
        if u.fmt != self.fmt:
            raise UpdateRefused(WRONG_FORMAT, f"format {u.fmt}, this node takes {self.fmt}")
        if zlib.crc32(u.data) != u.crc32:
            raise UpdateRefused(CRC_MISMATCH, f"CRC mismatch (message says {u.crc32:#010x}, "
                                              f"data has {zlib.crc32(u.data):#010x})")
        if self.trust is not None:
            try:
                self.trust.check(u.version, u.fmt, u.data, u.key_id, u.signature)
            except SignatureError as exc:
                raise UpdateRefused(exc.cause, str(exc)) from None
            return
        if not self.allow_unsigned:
            raise UpdateRefused(NO_TRUSTED_KEYS, "no trusted_keys are configured, so no model "
                                                 "update is accepted (hot swap disabled)")
        if u.version <= self.running_version:
            raise UpdateRefused(NOT_NEWER, f"v{u.version} is not newer than the running "
                                           f"v{self.running_version}")

    def refuse(self, cause: str) -> None:
        """Count a refusal found after `admit` (the model itself did not load)."""
        self.refused[cause] += 1

    def first_of_cause(self, cause: str) -> bool:
        return self.refused[cause] == 1

    def accept(self, version: int) -> None:
        """The admitted update loaded and now runs."""
        self.running_version = version
        self.accepted += 1
        if self.trust is not None:
            self.trust.accept(version)
