"""The firmware image under QEMU for the tests and bench/bench_bridge.py: the package's launcher
(navhd_bringup.qemu: build_image, qemu_image, Qemu, free_port, shipped_blob), re-exported here
so the tests import it as before, with a missing tool turned into a skip instead of an error.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from navhd_bringup import qemu as _qemu
from navhd_bringup.qemu import (
    MODEL_HEADER,
    QEMU,
    REPO,
    TOOLCHAIN,
    Qemu,
    free_port,
    shipped_blob,
)

__all__ = [
    "MODEL_HEADER", "QEMU", "REPO", "TOOLCHAIN", "Qemu", "build_image", "free_port", "need",
    "qemu_image", "shipped_blob",
]


def need(tool: str) -> None:
    """Skip the calling test (pytest) when `tool` is not on PATH."""
    if shutil.which(tool) is None:
        import pytest

        pytest.skip(f"{tool} is not installed (apt: gcc-arm-none-eabi / qemu-system-arm)")


def build_image(board: str, target: str, model_dir: Path | None = None) -> Path:
    """Configure (once) and build one target of a board's cross build (with another export
    folder's model linked in: `model_dir`); returns the ELF."""
    need(_qemu.CROSS_GCC)
    return _qemu.build_image(board, target, model_dir)


def qemu_image() -> Path:
    """The mps2-an386 image QEMU boots (skips without QEMU or the toolchain)."""
    need(QEMU)
    return build_image(_qemu.QEMU_BOARD, _qemu.APP_TARGET)
