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
        # mkstemp makes the file 0600; a checkpoint is not a secret: rw-r--r-- less the umask
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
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


def validate_payload(payload: Any, source: str = "checkpoint", expect_d: int | None = None
                     ) -> None:
    """Everything a model is built from, checked before anything is built or allocated.

    Field types; the model name; its hyperparameters (keys, types, bounds: `models.limits`);
    the sensor layout (valid, as many sensors as `d`, and `expect_d` when the caller runs one);
    every tensor of the state dict present, a tensor, finite, of the shape the model would have
    (computed from the hyperparameters, nothing built). Raises CheckpointError naming the problem.
    """
    from navhd.layout import SensorLayout
    from navhd.models import MODELS
    from navhd.models.limits import HyperError, check_hyper, expected_shapes

    fields: dict[str, type | tuple[type, ...]] = {
        "model_name": str, "hyper": dict, "layout": (dict, type(None)), "state_dict": dict}
    if not isinstance(payload, dict) or not set(fields) <= set(payload):
        raise CheckpointError(f"{source}: payload lacks fields {sorted(fields)}")
    for key, kind in fields.items():
        if not isinstance(payload[key], kind):
            raise CheckpointError(f"{source}: {key} is a {type(payload[key]).__name__}")
    for key in ("optimizer_state", "trainer_state", "extra"):
        if payload.get(key) is not None and not isinstance(payload[key], dict):
            raise CheckpointError(f"{source}: {key} is a {type(payload[key]).__name__}")
    name = payload["model_name"]
    if name not in MODELS:
        raise CheckpointError(f"{source}: unknown model {name!r} (known: {', '.join(MODELS)})")
    cls, defaults = MODELS[name]
    try:
        merged = check_hyper(cls, defaults, payload["hyper"])
    except HyperError as exc:
        raise CheckpointError(f"{source}: model {name!r}: {exc}") from None
    d = merged.get("d")
    if expect_d is not None and d != expect_d:
        raise CheckpointError(f"{source}: the model takes {d} sensors, this robot has {expect_d}")
    if payload["layout"] is not None:
        try:
            layout = SensorLayout.from_dict(payload["layout"])
        except (ValueError, TypeError) as exc:
            raise CheckpointError(f"{source}: invalid sensor layout: {exc}") from None
        if len(layout) != d:
            raise CheckpointError(f"{source}: the layout has {len(layout)} sensors, "
                                  f"the model takes d = {d}")
    state = payload["state_dict"]
    want = expected_shapes(cls, merged)
    if set(state) != set(want):
        raise CheckpointError(f"{source}: shape mismatch: parameters missing "
                              f"{sorted(set(want) - set(state))}, unexpected "
                              f"{sorted(set(state) - set(want))}")
    for key, shape in want.items():
        t = state[key]
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"{source}: {key!r} is a {type(t).__name__}, not a tensor")
        if tuple(t.shape) != shape:
            raise CheckpointError(f"{source}: shape mismatch for {key!r}: checkpoint "
                                  f"{list(t.shape)}, model {list(shape)}")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise CheckpointError(f"{source}: {key!r} holds NaN or infinite values")


def checkpoint_from_bytes(data: bytes, *, source: str = "checkpoint",
                          expect_d: int | None = None) -> Checkpoint:
    """Parse and verify checkpoint bytes (`validate_payload`): CheckpointError names what is
    wrong. `expect_d`: the number of sensors the caller's robot has, if it runs one."""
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
    validate_payload(payload, source, expect_d)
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
    expect_d: int | None = None,
) -> Checkpoint:
    """Load a checkpoint from a path or from bytes (e.g. a ModelUpdate's data)."""
    if isinstance(path_or_bytes, (bytes, bytearray, memoryview)):
        return checkpoint_from_bytes(bytes(path_or_bytes), expect_d=expect_d)
    path = Path(path_or_bytes)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror}") from None
    return checkpoint_from_bytes(data, source=str(path), expect_d=expect_d)
