"""The app firmware under QEMU as a learning board for navhd_bringup.experiments.adapt_hil.

Every frame is a wire RangeArray answered by an Action (which must carry its stamp); labels
are Actions of reason COMMANDED; learning is switched with AdaptCommand frames; an automatic
rollback (the firmware's own AdaptCommand after an Action) is counted.
"""
from __future__ import annotations

import math
import zlib

import numpy as np

from navhd import wire
from navhd.wire.link import FrameLink
from navhd_bringup.experiments.adapt_settings import Settings
from navhd_bringup.qemu import ICOUNT, Qemu, qemu_image


class FirmwareBoard:
    def __init__(self) -> None:
        self.qemu = Qemu(qemu_image(), extra_args=ICOUNT)
        self.link: FrameLink | None = None
        self.rollbacks = 0
        self.last: dict[str, int] = {}

    def __enter__(self) -> FirmwareBoard:
        self.qemu.start()
        self.link = self.qemu.link()
        self.link.expect(wire.Hello.TYPE_ID, timeout=20.0)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.link is not None:
            self.link.close()
        self.qemu.stop()

    def _command(self, cmd: int, **fields: int) -> wire.AdaptCommand:
        assert self.link is not None
        self.link.send(wire.AdaptCommand(command=cmd, **fields))
        answer = self.link.expect(wire.AdaptCommand.TYPE_ID, timeout=2.0).fields
        self.last = {"updates": answer.updates, "refused": answer.refused,
                     "frames": answer.frames, "reward_avg_q8": answer.reward_avg}
        return answer

    def start(self, s: Settings) -> None:
        self._command(s.mode, rate=s.rate, max_step=s.max_step, close_mm=s.close_mm,
                      rollback_below=s.rollback_below_q8)

    def stop(self) -> None:
        self._command(wire.AdaptCommand.OFF)

    def rollback(self) -> None:
        self._command(wire.AdaptCommand.ROLLBACK)

    def decide(self, stamp: int, ranges: np.ndarray) -> int:
        assert self.link is not None
        self.link.send(wire.RangeArray(header=wire.Stamp(stamp, 0), layout_version=0,
                                       ranges=[float(r) for r in ranges]))
        while True:
            frame = self.link.recv(2.0)
            if frame is None:
                raise RuntimeError(f"no Action for frame {stamp}")
            if frame.msg_type == wire.AdaptCommand.TYPE_ID and frame.fields.rolled_back:
                self.rollbacks += 1
            if frame.msg_type == wire.Action.TYPE_ID:
                if frame.fields.header.sec != stamp:
                    raise RuntimeError(f"frame {stamp} answered as {frame.fields.header.sec}")
                return int(frame.fields.action)

    def label(self, stamp: int, action: int) -> None:
        assert self.link is not None
        self.link.send(wire.Action(header=wire.Stamp(stamp, 0), action=action,
                                   scores=[math.nan] * 4, model_version=0,
                                   source=wire.Action.SOURCE_DEMONSTRATOR,
                                   reason=wire.Action.REASON_COMMANDED))

    def status(self) -> dict[str, int]:
        self._command(wire.AdaptCommand.STATUS)
        return {**self.last, "rollbacks": self.rollbacks}

    def blob(self) -> bytes:
        """The running model, read back (AdaptCommand READ)."""
        assert self.link is not None
        self._command(wire.AdaptCommand.READ)
        blob, total, crc = b"", -1, 0
        while len(blob) != total:
            c = self.link.expect(wire.ModelChunk.TYPE_ID, timeout=2.0).fields
            total, crc = c.total_size, c.crc32
            blob += bytes(c.data)
        if zlib.crc32(blob) != crc:
            raise RuntimeError("read-back CRC mismatch")
        return blob
