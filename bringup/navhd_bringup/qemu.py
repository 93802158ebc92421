"""The firmware image under QEMU: build it, boot it, talk to its UART. ROS-free.

`build_image` cross-builds a board image (the ARM toolchain, cmake) from this checkout's
firmware/; `Qemu` boots the mps2-an386 one under `qemu-system-arm` with its UART0 served on a
TCP socket of 127.0.0.1; `free_port` picks that socket's port. The hardware-in-the-loop
evaluation (navhd_bringup.experiments.hil) and the tests (tests/helpers/qemu_board.py, which
re-exports this module and turns a missing tool into a skip) use the same launcher.
"""

from __future__ import annotations

import fcntl
import re
import shutil
import socket
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO / "firmware"
TOOLCHAIN = FIRMWARE_DIR / "cmake" / "arm-none-eabi.cmake"
MODEL_HEADER = FIRMWARE_DIR / "models" / "navhd_model_blob.h"
QEMU = "qemu-system-arm"
CROSS_GCC = "arm-none-eabi-gcc"
QEMU_BOARD = "mps2-an386"
APP_TARGET = "navhd_fw"
ICOUNT = ("-icount", "shift=auto,sleep=on")
"""QEMU options for a faster UART round trip: the firmware's loop polls the UART without
sleeping, and with instruction counting QEMU's I/O thread gets to the socket sooner. Measured on
the 2-core CI machine under load, 300 RangeArray -> Action round trips, p50 4.5-5.5 ms against
10-15 ms without. The guest's clock then counts instructions (paced to real time by `auto`);
the firmware's decisions do not depend on it."""


class FirmwareToolMissing(RuntimeError):
    """A tool the firmware build or QEMU needs is not installed; the message says which."""


def require(tool: str) -> None:
    """Raise FirmwareToolMissing unless `tool` is on PATH."""
    if shutil.which(tool) is None:
        raise FirmwareToolMissing(
            f"{tool} is not installed (apt: gcc-arm-none-eabi, qemu-system-arm)")


def build_image(board: str, target: str, model_dir: Path | None = None) -> Path:
    """Configure (once) and build one target of a board's cross build; returns the ELF.
    `model_dir`: another `navhd export` folder to link in instead of firmware/models (its own
    build folder, named after it).

    Raises:
        FirmwareToolMissing: no ARM cross compiler.
        RuntimeError: cmake failed (its output is in the message).
    """
    require(CROSS_GCC)
    if not TOOLCHAIN.is_file():
        raise RuntimeError(f"no firmware sources at {FIRMWARE_DIR} (needs a NavHD checkout)")
    out = REPO / "build" / f"firmware-{board.split('-')[0]}"
    if model_dir is not None:
        out = out.with_name(f"{out.name}-{Path(model_dir).name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    # One build at a time per board folder: the two workers of `make test` (or a test beside
    # `make firmware`) would otherwise configure and write the same folder at once.
    with open(out.parent / f".firmware-{board}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        gen = ["-G", "Ninja"] if shutil.which("ninja") else []
        steps = []
        if not (out / "CMakeCache.txt").exists():
            steps.append(["cmake", "-S", str(FIRMWARE_DIR), "-B", str(out), *gen,
                          f"-DCMAKE_TOOLCHAIN_FILE={TOOLCHAIN}", f"-DNAVHD_BOARD={board}",
                          *([f"-DNAVHD_MODEL_DIR={Path(model_dir).resolve()}"]
                            if model_dir is not None else [])])
        steps.append(["cmake", "--build", str(out), "--target", target])
        for cmd in steps:
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stdout}\n{done.stderr}")
    return out / f"{target}.elf"


def qemu_image() -> Path:
    """The mps2-an386 app image QEMU boots (built when out of date)."""
    require(QEMU)
    return build_image(QEMU_BOARD, APP_TARGET)


def shipped_blob() -> bytes:
    """The model linked into the firmware (firmware/models/navhd_model_blob.h)."""
    body = MODEL_HEADER.read_text().split("= {", 1)[1]
    return bytes(int(x, 16) for x in re.findall(r"0x([0-9A-Fa-f]{2})", body))


def free_port() -> int:
    """A TCP port of 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Qemu:
    """The firmware image booted under qemu-system-arm -M mps2-an386, UART0 on 127.0.0.1:port.

    QEMU listens (server=on, wait=on: the firmware starts when a client connects, so nothing it
    sends is lost) with nodelay. `stop()` is the board losing power, `start()` again a reboot on
    the same port. Also a context manager (started on entry, stopped on exit).
    """

    def __init__(self, image: Path, port: int | None = None,
                 extra_args: tuple[str, ...] = ()) -> None:
        self.image = image
        self.port = free_port() if port is None else port
        self.extra_args = tuple(extra_args)
        """More qemu-system-arm options (e.g. ICOUNT)."""
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """The pyserial URL of the UART (bridge_node's `port`)."""
        return f"socket://127.0.0.1:{self.port}"

    def start(self) -> Qemu:
        require(QEMU)
        self.proc = subprocess.Popen(
            [QEMU, "-M", QEMU_BOARD, "-display", "none", "-monitor", "none",
             "-kernel", str(self.image), *self.extra_args,
             "-serial", f"tcp:127.0.0.1:{self.port},server=on,wait=on,nodelay=on"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def exit_code(self, wait: float = 0.0) -> int | None:
        """QEMU's exit status once it ended (negative: killed by that signal), waiting up to
        `wait` s for it to end; None while it runs (or was never started)."""
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout=wait) if wait > 0 else self.proc.poll()
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> str:
        """Kill QEMU; returns what it wrote on stderr (empty on a normal run)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return ""
        if proc.poll() is None:
            proc.kill()
        _out, err = proc.communicate(timeout=10)
        return err.decode(errors="replace")

    def link(self, connect_timeout: float = 15.0):  # -> navhd.wire.link.FrameLink
        """A navhd.wire.link.FrameLink connected to the UART (the firmware starts now)."""
        from navhd.wire.link import FrameLink

        try:
            return FrameLink.tcp("127.0.0.1", self.port, connect_timeout=connect_timeout)
        except OSError:
            raise RuntimeError(f"QEMU did not open its UART socket: {self.stop()}") from None

    def __enter__(self) -> Qemu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
