"""Versioned, checksummed, atomically written model checkpoints.

File layout (all integers little-endian):
    magic      8 bytes   b"NAVHDCK\\0"
    version    u32       FORMAT_VERSION
    length     u64       payload length in bytes
    sha256     32 bytes  of the payload
    payload    `torch.save` of a plain dict (tensors, numbers, strings, lists, dicts)

The payload is read back with `torch.load(weights_only=True)`, so a checkpoint can never run
code. The same bytes travel in `navhd_msgs/ModelUpdate.data` (FORMAT_CHECKPOINT).
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import os
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

if TYPE_CHECKING:
    from navhd.models import Model

MAGIC = b"NAVHDCK\0"
FORMAT_VERSION = 1
_HEADER = struct.Struct("<8sIQ32s")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names what is wrong."""


@dataclass
class Checkpoint:
    """A loaded checkpoint. `layout` is a plain dict (see `layout_to_dict`)."""

    format_version: int
    model_name: str
    hyper: dict[str, Any]
    layout: dict[str, Any] | None
    state_dict: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any] | None = None
    trainer_state: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    checksum: str = ""

    def build_model(self) -> Model:
        """Rebuild the model and load its parameters; a shape mismatch is a CheckpointError."""
        from navhd.models import MODELS, build

        if self.model_name not in MODELS:
            raise CheckpointError(
                f"unknown model {self.model_name!r} in checkpoint (known: {', '.join(MODELS)})"
            )
        model = build(self.model_name, **self.hyper)
        load_state_strict(model, self.state_dict)
        return model


def load_state_strict(model: nn.Module, state: dict[str, torch.Tensor]) -> None:
    """`load_state_dict` with errors that say which tensor is missing or has the wrong shape."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise CheckpointError(
            f"shape mismatch: parameters missing {missing}, unexpected {unexpected}"
        )
    for key, value in own.items():
        if tuple(state[key].shape) != tuple(value.shape):
            raise CheckpointError(
                f"shape mismatch for {key!r}: checkpoint {list(state[key].shape)}, "
                f"model {list(value.shape)}"
            )
    model.load_state_dict(state)


def layout_to_dict(layout: Any) -> dict[str, Any] | None:
    """A sensor layout as plain data, so checkpoints load without navhd_sim installed.

    Accepts None, a dict (kept), a dataclass, or an object with `to_dict()`.
    """
    if layout is None or isinstance(layout, dict):
        return layout
    if hasattr(layout, "to_dict"):
        return layout.to_dict()
    if dataclasses.is_dataclass(layout) and not isinstance(layout, type):
        return dataclasses.asdict(layout)
    raise TypeError(f"cannot store a sensor layout of type {type(layout).__name__}")


def checkpoint_to_bytes(
    *,
    model_name: str,
    hyper: dict[str, Any],
    layout: Any,
    model: nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    trainer_state: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> bytes:
    """Serialize a model (and optionally its training state) to checkpoint bytes."""
    payload = {
        "model_name": model_name,
        "hyper": dict(hyper),
        "layout": layout_to_dict(layout),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "optimizer_state": optimizer.state_dict() if optimizer is not None else None,
        "trainer_state": trainer_state,
        "extra": dict(extra or {}),
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    return _HEADER.pack(MAGIC, FORMAT_VERSION, len(body), hashlib.sha256(body).digest()) + body


def save_checkpoint(path: str | os.PathLike, **kwargs: Any) -> str:
    """Write a checkpoint atomically: temp file in the same folder, fsync, rename.

    A reader (or a `kill -9` in the middle) sees either the old file or the new one, never half.
    Takes the keyword arguments of `checkpoint_to_bytes`. Returns the sha256 hex digest.
    """
    data = checkpoint_to_bytes(**kwargs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # make the rename itself durable
    finally:
        os.close(dir_fd)
    return data[20:52].hex()


def checkpoint_from_bytes(data: bytes, *, source: str = "checkpoint") -> Checkpoint:
    """Parse and verify checkpoint bytes. Raises CheckpointError naming what is wrong."""
    data = bytes(data)
    if len(data) < _HEADER.size:
        if not MAGIC.startswith(data[:8]) or len(data) == 0:
            raise CheckpointError(f"{source}: bad magic (not a navhd checkpoint)")
        raise CheckpointError(
            f"{source}: truncated header ({len(data)} of {_HEADER.size} bytes)"
        )
    magic, version, length, digest = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise CheckpointError(f"{source}: bad magic {magic!r} (not a navhd checkpoint)")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{source}: unsupported format version {version} (this navhd reads {FORMAT_VERSION})"
        )
    body = data[_HEADER.size:]
    if len(body) < length:
        raise CheckpointError(f"{source}: truncated payload ({len(body)} of {length} bytes)")
    if len(body) > length:
        raise CheckpointError(f"{source}: {len(body) - length} trailing bytes after the payload")
    if hashlib.sha256(body).digest() != digest:
        raise CheckpointError(f"{source}: checksum mismatch (sha256 of the payload differs)")
    try:
        payload = torch.load(io.BytesIO(body), weights_only=True, map_location="cpu")
    except Exception as exc:  # the checksum matched, so this is a writer bug, not corruption
        raise CheckpointError(f"{source}: payload does not unpickle: {exc}") from None
    required = {"model_name", "hyper", "layout", "state_dict"}
    if not isinstance(payload, dict) or not required <= set(payload):
        raise CheckpointError(f"{source}: payload lacks fields {sorted(required)}")
    from navhd.models import MODELS

    if payload["model_name"] not in MODELS:
        raise CheckpointError(
            f"{source}: unknown model {payload['model_name']!r} (known: {', '.join(MODELS)})"
        )
    return Checkpoint(
        format_version=version,
        model_name=payload["model_name"],
        hyper=payload["hyper"],
        layout=payload["layout"],
        state_dict=payload["state_dict"],
        optimizer_state=payload.get("optimizer_state"),
        trainer_state=payload.get("trainer_state"),
        extra=payload.get("extra") or {},
        checksum=digest.hex(),
    )


def load_checkpoint(
    path_or_bytes: str | os.PathLike | bytes | bytearray | memoryview,
) -> Checkpoint:
    """Load a checkpoint from a path or from bytes (e.g. a ModelUpdate's data)."""
    if isinstance(path_or_bytes, (bytes, bytearray, memoryview)):
        return checkpoint_from_bytes(bytes(path_or_bytes))
    path = Path(path_or_bytes)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror}") from None
    return checkpoint_from_bytes(data, source=str(path))
