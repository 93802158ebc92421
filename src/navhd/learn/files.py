"""Learning data from files: `.npz` arrays and rosbag2 recordings, as the types of `data.py`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from navhd import bags as bag_io
from navhd.learn.data import DataError, ImitationData, TransitionArrays


def is_bag(path: str | Path) -> bool:
    """A rosbag2 recording: a folder with metadata.yaml, or a single .mcap/.db3 file."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").exists()) or p.suffix in (".mcap", ".db3")


def load_npz(path: str | Path) -> ImitationData | TransitionArrays:
    """An `.npz` with `obs`, `actions` (imitation) or the six TransitionArrays fields."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a readable .npz file: {exc}") from None
    if set(TransitionArrays._fields) <= set(arrays):
        return TransitionArrays(*(arrays[f] for f in TransitionArrays._fields)).validated()
    if {"obs", "actions"} <= set(arrays):
        return ImitationData(arrays["obs"], arrays["actions"])
    raise DataError(
        f"{path}: needs arrays obs+actions or {list(TransitionArrays._fields)}, "
        f"has {sorted(arrays)}"
    )


def save_npz(path: str | Path, data: ImitationData | TransitionArrays) -> None:
    if isinstance(data, ImitationData):
        np.savez(path, obs=data.obs, actions=data.actions)
    else:
        np.savez(path, **data._asdict())


def load_imitation(paths: Sequence[str | Path], width: int | None = None) -> ImitationData:
    """Read (obs, action) pairs from .npz files and/or rosbag2 recordings.

    Args:
        width: the sensor count the caller trains for (e.g. `navhd train --sensors`); a file
            with another is a DataError naming it (else the mismatch surfaces late, in a matmul).
    """
    parts: list[ImitationData] = []
    bags = [p for p in paths if is_bag(p)]
    for p in paths:
        if not is_bag(p):
            data = load_npz(p)
            if not isinstance(data, ImitationData):  # a transition file also holds pairs
                data = ImitationData(data.obs, data.actions)
            _check_width(data, width, str(p))
            parts.append(data)
    if bags:
        obs, actions, _stats = bag_io.read_imitation([str(b) for b in bags])
        parts.append(ImitationData(obs, actions))
        _check_width(parts[-1], width, ", ".join(str(b) for b in bags))
    if not parts:
        raise DataError("no data files given")
    return ImitationData.concat(parts)


def _check_width(data: ImitationData, width: int | None, source: str) -> None:
    if width is not None and data.obs.shape[1] != width:
        raise DataError(f"{source}: observations have {data.obs.shape[1]} sensors, "
                        f"expected {width}")


def load_transitions(paths: Sequence[str | Path]) -> TransitionArrays:
    """Read transitions from .npz files and/or rosbag2 recordings (for replay pre-filling)."""
    parts: list[TransitionArrays] = []
    bags = [p for p in paths if is_bag(p)]
    for p in paths:
        if not is_bag(p):
            data = load_npz(p)
            if not isinstance(data, TransitionArrays):
                raise DataError(f"{p}: holds (obs, action) pairs, not transitions")
            parts.append(data)
    if bags:
        parts.append(TransitionArrays(*bag_io.read_transitions([str(b) for b in bags])))
    if not parts:
        raise DataError("no data files given")
    return TransitionArrays.concat(parts).validated()
