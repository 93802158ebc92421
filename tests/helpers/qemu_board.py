"""The firmware image under QEMU, for the tests and bench/bench_bridge.py (one launcher for all).

`build_image` cross-builds a board image (the ARM toolchain, cmake); `Qemu` boots the mps2-an386
one under `qemu-system-arm` with its UART0 served on a TCP socket of 127.0.0.1; `free_port`
picks that socket's port (and any other a test needs). ROS-free.
"""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TOOLCHAIN = REPO / "firmware" / "cmake" / "arm-none-eabi.cmake"
MODEL_HEADER = REPO / "firmware" / "models" / "navhd_model_blob.h"
QEMU = "qemu-system-arm"


def need(tool: str) -> None:
    """Skip the calling test (pytest) when `tool` is not on PATH."""
    if shutil.which(tool) is None:
        import pytest

        pytest.skip(f"{tool} is not installed (apt: gcc-arm-none-eabi / qemu-system-arm)")


def build_image(board: str, target: str) -> Path:
    """Configure (once) and build one target of a board's cross build; returns the ELF."""
    need("arm-none-eabi-gcc")
    out = REPO / "build" / f"firmware-{board.split('-')[0]}"
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    if not (out / "CMakeCache.txt").exists():
        subprocess.run(["cmake", "-S", str(REPO / "firmware"), "-B", str(out), *gen,
                        f"-DCMAKE_TOOLCHAIN_FILE={TOOLCHAIN}", f"-DNAVHD_BOARD={board}"],
                       check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(out), "--target", target], check=True,
                   capture_output=True)
    return out / f"{target}.elf"


def qemu_image() -> Path:
    """The mps2-an386 image QEMU boots (skips without QEMU or the toolchain)."""
    need(QEMU)
    return build_image("mps2-an386", "navhd_fw")


def shipped_blob() -> bytes:
    """The model linked into the firmware (firmware/models/navhd_model_blob.h)."""
    body = MODEL_HEADER.read_text().split("= {", 1)[1]
    return bytes(int(x, 16) for x in re.findall(r"0x([0-9A-Fa-f]{2})", body))


def free_port() -> int:
    """A TCP port of 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Qemu:
    """The firmware image booted under qemu-system-arm -M mps2-an386, UART0 on 127.0.0.1:port.

    QEMU listens (server=on, wait=on: the firmware starts when a client connects, so nothing it
    sends is lost) with nodelay. `stop()` is the board losing power, `start()` again a reboot on
    the same port. Also a context manager (started on entry, stopped on exit).
    """

    def __init__(self, image: Path, port: int | None = None) -> None:
        self.image = image
        self.port = free_port() if port is None else port
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        """The pyserial URL of the UART (bridge_node's `port`)."""
        return f"socket://127.0.0.1:{self.port}"

    def start(self) -> Qemu:
        self.proc = subprocess.Popen(
            [QEMU, "-M", "mps2-an386", "-display", "none", "-monitor", "none",
             "-kernel", str(self.image),
             "-serial", f"tcp:127.0.0.1:{self.port},server=on,wait=on,nodelay=on"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> str:
        """Kill QEMU; returns what it wrote on stderr (empty on a normal run)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return ""
        if proc.poll() is None:
            proc.kill()
        _out, err = proc.communicate(timeout=10)
        return err.decode(errors="replace")

    def link(self, connect_timeout: float = 15.0):
        """A navhd.wire.link.FrameLink connected to the UART (the firmware starts now)."""
        from navhd.wire.link import FrameLink

        try:
            return FrameLink.tcp("127.0.0.1", self.port, connect_timeout=connect_timeout)
        except OSError:
            raise RuntimeError(f"QEMU did not open its UART socket: {self.stop()}") from None

    def __enter__(self) -> Qemu:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
