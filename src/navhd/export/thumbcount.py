"""Run a function of a Cortex-M4 ELF under unicorn and count its instructions exactly.

unicorn's code hook does not fire for instructions inside an IT block whose condition fails
(PLATFORM.md), yet the core still issues them; so at every IT instruction the block's instructions
are counted at once and their hooks are then ignored. Counted this way it matched a QEMU TCG
plugin exactly on this machine.

Cycles are an estimate from a Cortex-M4 timing model (TRM, section 3.3): loads 2 cycles or 1 when
pipelined behind another load/store, LDM/STM/PUSH/POP 1 + registers, taken branches 1 + 2 for
the pipeline refill, UDIV/SDIV 7 (the 2-12 range's middle), VDIV/VSQRT 14, all else 1. Measure
on the board (DWT CYCCNT, reported in Telemetry) before trusting them.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FLASH = (0x00000000, 512 * 1024)
RAM = (0x20000000, 128 * 1024)
SCS = (0xE000E000, 0x1000)
RETURN_ADDR = 0x0007FFF0  # inside flash, never holds code: reaching it ends the run


@dataclass
class Elf:
    """The parts of an ELF32 little-endian executable the counter needs."""

    segments: list[tuple[int, int, bytes, int]]  # (vaddr, paddr, data, memsz)
    symbols: dict[str, tuple[int, int]] = field(default_factory=dict)  # name -> (addr, size)

    @classmethod
    def read(cls, path: str | Path) -> Elf:
        data = Path(path).read_bytes()
        if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
            raise ValueError(f"{path}: not a 32-bit little-endian ELF")
        (e_phoff, e_shoff) = struct.unpack_from("<II", data, 28)
        e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack_from("<HHHH", data, 42)
        segments = []
        for i in range(e_phnum):
            p_type, off, vaddr, paddr, filesz, memsz = struct.unpack_from(
                "<IIIIII", data, e_phoff + i * e_phentsize
            )
            if p_type == 1:  # PT_LOAD
                segments.append((vaddr, paddr, data[off : off + filesz], memsz))
        sections = [struct.unpack_from("<IIIIIIIIII", data, e_shoff + i * e_shentsize)
                    for i in range(e_shnum)]
        symbols: dict[str, tuple[int, int]] = {}
        for sec in sections:
            if sec[1] != 2:  # SHT_SYMTAB
                continue
            strtab = sections[sec[6]]
            str_off = strtab[4]
            for j in range(sec[5] // 16):
                name_off, value, size, _info, _other, _shndx = struct.unpack_from(
                    "<IIIBBH", data, sec[4] + j * 16
                )
                end = data.index(b"\0", str_off + name_off)
                name = data[str_off + name_off : end].decode()
                if name:
                    symbols[name] = (value, size)
        return cls(segments, symbols)


@dataclass
class Count:
    instructions: int
    cycles: int
    by_mnemonic: dict[str, int]
    result: int = 0  # r0 on return


@dataclass
class _Run:
    """The counters of one `ThumbRunner.call`, updated by its code hook."""

    n: int = 0
    cycles: int = 0
    skip: set[int] = field(default_factory=set)  # conditional instructions counted at their IT
    prev: tuple[int, str, str, int] | None = None  # (addr, mnemonic, op_str, size), untimed yet
    prev_mem: bool = False  # prev was a single load/store (the next one pipelines)


_LOADS = ("ldr", "str")


def _cycles(mnemonic: str, op_str: str, taken: bool, prev_mem: bool) -> tuple[int, bool]:
    """(cycles, is a single load/store) for one executed instruction."""
    m = mnemonic.split(".")[0]
    if m in ("ldm", "ldmia", "ldmdb", "stm", "stmia", "stmdb", "push", "pop", "vpush", "vpop"):
        regs = op_str.count(",") + 1 if "{" in op_str else 1
        extra = 2 if taken else 0  # pop {..., pc}
        return 1 + regs + extra, False
    if m in ("ldrd", "strd"):
        return 3, False
    if m.startswith(_LOADS):
        return (1 if prev_mem else 2), True
    if m in ("udiv", "sdiv"):
        return 7, False
    if m in ("vdiv", "vsqrt"):
        return 14, False
    if m.startswith("b") or m in ("cbz", "cbnz") or "pc" in op_str.split(",")[0]:
        return (3 if taken else 1), False
    return 1, False


class ThumbRunner:
    """One ELF in a fresh unicorn Cortex-M4 with flash, RAM and the SCS mapped."""

    def __init__(self, elf_path: str | Path) -> None:
        from capstone import CS_ARCH_ARM, CS_MODE_MCLASS, CS_MODE_THUMB, Cs
        from unicorn import UC_ARCH_ARM, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
        from unicorn.arm_const import UC_CPU_ARM_CORTEX_M4

        self.elf = Elf.read(elf_path)
        self.uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
        self.uc.ctl_set_cpu_model(UC_CPU_ARM_CORTEX_M4)
        for base, size in (FLASH, RAM, SCS):
            self.uc.mem_map(base, size)
        for vaddr, paddr, data, _memsz in self.elf.segments:
            self.uc.mem_write(paddr, data)  # flash image (load address)
            if vaddr != paddr:
                self.uc.mem_write(vaddr, data)  # .data as Reset_Handler would copy it
        self.cs = Cs(CS_ARCH_ARM, CS_MODE_THUMB | CS_MODE_MCLASS)
        self._decoded: dict[int, tuple[str, str, int]] = {}

    def symbol(self, name: str) -> int:
        try:
            return self.elf.symbols[name][0]
        except KeyError as exc:
            raise KeyError(f"symbol {name!r} not in the ELF") from exc

    def write(self, name: str, data: bytes) -> None:
        self.uc.mem_write(self.symbol(name), data)

    def read(self, name: str, size: int) -> bytes:
        return bytes(self.uc.mem_read(self.symbol(name), size))

    def _decode(self, addr: int) -> tuple[str, str, int]:
        if addr not in self._decoded:
            code = bytes(self.uc.mem_read(addr, 4))
            insn = next(self.cs.disasm(code, addr, 1), None)
            if insn is None:
                raise RuntimeError(f"cannot decode the instruction at 0x{addr:08x}")
            self._decoded[addr] = (insn.mnemonic, insn.op_str, insn.size)
        return self._decoded[addr]

    def call_args(self, name: str, args: tuple[int, ...] = (),
                  stack_args: tuple[int, ...] = ()) -> int:
        """Call `name` and return r0 (as a signed int)."""
        r0 = self.call(name, args, stack_args=stack_args).result
        return r0 - (1 << 32) if r0 & 0x80000000 else r0

    def call(self, name: str, args: tuple[int, ...] = (), max_instructions: int = 5_000_000,
             stack_args: tuple[int, ...] = ()) -> Count:
        """Call `name(args...)` (AAPCS: 4 integer args in r0-r3, the rest on the stack) and
        count every instruction until it returns."""
        from unicorn import UC_HOOK_CODE
        from unicorn.arm_const import (
            UC_ARM_REG_LR,
            UC_ARM_REG_R0,
            UC_ARM_REG_R1,
            UC_ARM_REG_R2,
            UC_ARM_REG_R3,
            UC_ARM_REG_SP,
        )

        regs = (UC_ARM_REG_R0, UC_ARM_REG_R1, UC_ARM_REG_R2, UC_ARM_REG_R3)
        for reg, value in zip(regs, args, strict=False):
            self.uc.reg_write(reg, value)
        sp = RAM[0] + RAM[1] - 64
        for i, value in enumerate(stack_args):
            self.uc.mem_write(sp + 4 * i, struct.pack("<I", value & 0xFFFFFFFF))
        self.uc.reg_write(UC_ARM_REG_SP, sp)
        self.uc.reg_write(UC_ARM_REG_LR, RETURN_ADDR | 1)
        state = _Run()
        by_mnemonic: dict[str, int] = {}

        def settle_prev(next_addr: int) -> None:
            prev = state.prev
            if prev is None:
                return
            addr, mnem, ops, size = prev
            taken = next_addr != addr + size
            cyc, mem = _cycles(mnem, ops, taken, state.prev_mem)
            state.cycles += cyc
            state.prev_mem = mem
            state.prev = None

        def hook(uc: Any, address: int, size: int, _user: object) -> None:
            settle_prev(address)
            if address == RETURN_ADDR:
                uc.emu_stop()
                return
            if address in state.skip:
                state.skip.discard(address)
                return
            mnem, ops, isize = self._decode(address)
            state.n += 1
            by_mnemonic[mnem] = by_mnemonic.get(mnem, 0) + 1
            if mnem.startswith("it"):
                # the IT instruction is followed by len(mnem) - 1 conditional instructions
                nxt = address + isize
                for _ in range(len(mnem) - 1):
                    m2, o2, s2 = self._decode(nxt)
                    state.skip.add(nxt)
                    state.n += 1
                    by_mnemonic[m2] = by_mnemonic.get(m2, 0) + 1
                    state.cycles += 1
                    nxt += s2
                state.cycles += 1
                return
            state.prev = (address, mnem, ops, isize)
            if state.n > max_instructions:
                uc.emu_stop()

        handle = self.uc.hook_add(UC_HOOK_CODE, hook)
        try:
            self.uc.emu_start(self.symbol(name) | 1, RETURN_ADDR, count=max_instructions * 2)
        finally:
            self.uc.hook_del(handle)
        if state.n > max_instructions:
            raise RuntimeError(f"{name} ran past {max_instructions} instructions")
        return Count(state.n, state.cycles, by_mnemonic, self.uc.reg_read(UC_ARM_REG_R0))
