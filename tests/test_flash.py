"""`make flash` (scripts/flash.sh): the Intel HEX it builds, and how it hands it to the board.

The .hex must be valid Intel HEX (record checksums, known record types, one EOF record last,
extended linear address records where an address passes 64 KiB: none for today's 10 kB image,
but parsed when there are, and the entry point record) and hold exactly the image's flash
bytes, i.e. what `objcopy -O binary` makes of the ELF less the alignment padding between
sections, at its load address: 0x00000000, where the nRF52833 boots from its vector table
(initial SP in RAM, reset vector odd and in flash).

No micro:bit is attached here, so the two ways onto a board are exercised against stand-ins: a
folder laid out like the DAPLink drive (its DETAILS.TXT), and a `pyocd` script that lists one
probe and records what it was asked to flash.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "flash.sh"
OUT = REPO / "build" / "firmware-flash"
FLASH_END = 0x80000  # 512 KiB
RAM = (0x20000000, 0x20020000)  # 128 KiB


def run_flash(env: dict | None = None, *args: str) -> subprocess.CompletedProcess:
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc is not installed (apt: gcc-arm-none-eabi)")
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=REPO, capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=300)


def parse_ihex(text: str) -> dict[int, int]:
    """address -> byte, checking every record; raises AssertionError naming the bad line."""
    memory: dict[int, int] = {}
    upper = 0
    lines = text.splitlines()
    assert lines, "empty .hex"
    for n, line in enumerate(lines, 1):
        assert line.startswith(":"), f"line {n}: no start code"
        raw = bytes.fromhex(line[1:])
        count, offset, kind = raw[0], int.from_bytes(raw[1:3], "big"), raw[3]
        data = raw[4:-1]
        assert len(data) == count, f"line {n}: byte count {count}, {len(data)} bytes"
        assert sum(raw) % 256 == 0, f"line {n}: bad checksum"
        if kind == 0x00:
            for i, b in enumerate(data):
                address = (upper << 16) + offset + i
                assert address not in memory, f"line {n}: 0x{address:08x} written twice"
                memory[address] = b
        elif kind == 0x04:
            assert count == 2 and offset == 0, f"line {n}: bad extended linear address"
            upper = int.from_bytes(data, "big")
        elif kind in (0x03, 0x05):  # the entry point (objcopy writes 03 below 1 MiB)
            assert count == 4, f"line {n}: bad start address record"
        elif kind == 0x01:
            assert count == 0 and n == len(lines), f"line {n}: EOF not last or not empty"
        else:
            raise AssertionError(f"line {n}: record type {kind:02x} (not 00, 01, 03, 04, 05)")
    assert lines[-1] == ":00000001FF", "no EOF record"
    return memory


def load_address(elf: Path) -> int:
    """The lowest physical address of a PT_LOAD segment with bytes in the file (flash)."""
    out = subprocess.run(["arm-none-eabi-readelf", "-lW", str(elf)], check=True,
                         capture_output=True, text=True).stdout
    loads = [line.split() for line in out.splitlines() if line.strip().startswith("LOAD")]
    return min(int(f[3], 16) for f in loads if int(f[4], 16) > 0)


@pytest.fixture(scope="module")
def built() -> Path:
    done = run_flash(None, "--build-only")
    assert done.returncode == 0, done.stdout + done.stderr
    return OUT / "navhd_fw.hex"


def test_hex_is_the_image_at_the_boot_address(built, tmp_path):
    elf = OUT / "navhd_fw.elf"
    memory = parse_ihex(built.read_text())
    binary = tmp_path / "navhd_fw.bin"
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", str(elf), str(binary)], check=True)
    image = binary.read_bytes()
    base = load_address(elf)
    assert base == 0x00000000  # the nRF52833 boots from the vector table at 0
    assert min(memory) == base and max(memory) == base + len(image) - 1  # nothing outside
    assert all(memory[a] == image[a - base] for a in memory)  # the same bytes where it writes
    # Where it does not, objcopy -O binary has zeros of alignment between two sections.
    holes = [a for a in range(base, base + len(image)) if a not in memory]
    assert all(image[a - base] == 0 for a in holes)
    assert len(holes) < 4 * 4, holes  # a few bytes of padding between .text/.rodata/...
    size = subprocess.run(["arm-none-eabi-size", "-B", str(elf)], check=True,
                          capture_output=True, text=True).stdout.splitlines()[1].split()
    assert len(memory) == int(size[0]) + int(size[1])  # text + data: the flash the bench counts
    sp = int.from_bytes(image[0:4], "little")
    reset = int.from_bytes(image[4:8], "little")
    assert RAM[0] < sp <= RAM[1] and sp % 8 == 0, hex(sp)
    assert reset & 1, "the reset vector must be a Thumb address (odd)"
    assert base <= (reset & ~1) < base + len(image) <= FLASH_END, hex(reset)
    symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], check=True, capture_output=True,
                             text=True).stdout
    handler = next(int(s.split()[0], 16) for s in symbols.splitlines()
                   if s.endswith(" Reset_Handler"))
    assert reset == handler | 1


def test_copies_to_a_microbit_drive(built, tmp_path):
    not_the_board = tmp_path / "media" / "MICROBIT"  # a folder with the name, no DAPLink
    not_the_board.mkdir(parents=True)
    drive = tmp_path / "run" / "MICROBIT"
    drive.mkdir(parents=True)
    (drive / "DETAILS.TXT").write_text("DAPLink Firmware - see https://daplink.io\n")
    done = run_flash({"MICROBIT_MOUNTS": f"{not_the_board} {drive}", "PYOCD": "false"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert (drive / "navhd_fw.hex").read_bytes() == built.read_bytes()
    assert not any(not_the_board.iterdir())
    assert "flashed by copy" in done.stdout


def test_flashes_with_pyocd_when_a_probe_is_listed(built, tmp_path):
    calls = tmp_path / "calls"
    pyocd = tmp_path / "pyocd"
    pyocd.write_text(
        "#!/bin/sh\n"
        f'echo "$@" >> {calls}\n'
        'if [ "$1" = list ]; then\n'
        '  echo "  #   Probe/Board          Unique ID     Target"\n'
        '  echo "  0   BBC micro:bit v2     9904360251974e45  nrf52833"\n'
        "fi\n")
    pyocd.chmod(0o755)
    done = run_flash({"MICROBIT_MOUNTS": str(tmp_path / "none"), "PYOCD": str(pyocd)})
    assert done.returncode == 0, done.stdout + done.stderr
    assert calls.read_text().splitlines() == [
        "list", f"flash -t nrf52833 {OUT.relative_to(REPO)}/navhd_fw.hex"]


def test_says_what_to_do_without_a_board(built, tmp_path):
    done = run_flash({"MICROBIT_MOUNTS": str(tmp_path / "none"),
                      "PYOCD": str(tmp_path / "no-pyocd")})
    assert done.returncode == 3
    assert "not flashed" in done.stderr and "pip install pyocd" in done.stderr
    assert "MICROBIT" in done.stderr


def test_model_variable_links_another_model(untrained_checkpoint):
    shipped = (REPO / "firmware" / "models" / "navhd_model.bin").read_bytes()
    done = run_flash({"MODEL": str(untrained_checkpoint)}, "--build-only")
    try:
        assert done.returncode == 0, done.stdout + done.stderr
        exported = (OUT / "model" / "navhd_model.bin").read_bytes()
        assert exported != shipped
        image = bytes(parse_ihex((OUT / "navhd_fw.hex").read_text()).values())
        assert exported in image and shipped not in image
    finally:
        run_flash(None, "--build-only")  # leave the shipped image for the other tests
