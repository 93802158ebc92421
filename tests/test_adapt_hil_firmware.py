"""adapt_hil's two boards agree: the REAL firmware under QEMU (FirmwareBoard, over its UART)
learns, decides and reports exactly as the Python reference of its rules (ReferenceBoard) on
the same frames, labels and rewards, so the reference's quick figures stand for the firmware's."""
from __future__ import annotations

import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

MINUTES = 0.2  # 60 frames of robot time per seed


@pytest.mark.parametrize("teacher", ["oracle", None])
def test_the_firmware_board_learns_as_the_reference_board(teacher):
    from qemu_board import qemu_image

    qemu_image()  # built (or the test skipped) before the board boots it
    from navhd_bringup.experiments import adapt_hil
    from navhd_bringup.experiments.adapt_board import FirmwareBoard
    from navhd_bringup.experiments.adapt_settings import Settings
    from navhd_bringup.qemu import shipped_blob

    from navhd.export import adapt

    # both sources on: the teacher's labels and the on-board reward
    settings = Settings(mode=adapt.IMITATION | adapt.REINFORCE)
    ref_board = adapt_hil.ReferenceBoard(shipped_blob())
    reference = adapt_hil.run(ref_board, settings, MINUTES, seeds=[0, 1], trials=2,
                              eval_seed=123, teacher=teacher)
    with FirmwareBoard() as board:
        firmware = adapt_hil.run(board, settings, MINUTES, seeds=[0, 1], trials=2,
                                 eval_seed=123, teacher=teacher)
        adapted = board.blob()  # the last seed's adapted model, read back over the link
    keys = ("zero_shot", "adapted", "frames", "episodes", "labels", "updates", "refused",
            "rollbacks", "reward_avg_q8")
    for ref, fw in zip(reference["rows"], firmware["rows"], strict=True):
        assert {k: fw[k] for k in keys} == {k: ref[k] for k in keys}
    assert sum(r["updates"] for r in reference["rows"]) > 0
    assert reference["rows"][-1]["c_changed"] > 0
    assert adapted == ref_board.blob()  # the same C and K, byte for byte
    assert (sum(r["labels"] for r in reference["rows"]) > 0) == (teacher is not None)
