"""Fixtures for the firmware tests: the mps2-an386 image booted under QEMU (tests/helpers/
qemu_board.py, the one launcher the bridge tests and bench/bench_bridge.py use too)."""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from qemu_board import Qemu, qemu_image


@pytest.fixture(scope="module")
def mps2_image() -> Path:
    return qemu_image()


@pytest.fixture
def qemu_link(mps2_image: Path) -> Iterator:
    """A FrameLink to the firmware booted under qemu-system-arm -M mps2-an386."""
    with Qemu(mps2_image) as board:
        link = board.link()
        try:
            yield link
        finally:
            link.close()
