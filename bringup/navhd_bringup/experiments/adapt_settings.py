"""What a board is told when on-board learning starts (AdaptCommand's fields), shared by the
reference board (adapt_hil) and the firmware board under QEMU (adapt_board)."""
from __future__ import annotations

from dataclasses import dataclass

from navhd.export import adapt


@dataclass(frozen=True)
class Settings:
    """What the board is told when learning starts (AdaptCommand)."""

    mode: int = adapt.REINFORCE
    rate: int = adapt.DEFAULT_RATE
    max_step: int = adapt.DEFAULT_MAX_STEP
    close_mm: int = adapt.DEFAULT_CLOSE_MM
    rollback_below_q8: int = adapt.DEFAULT_ROLLBACK_BELOW_Q8
