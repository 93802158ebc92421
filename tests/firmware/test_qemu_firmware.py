"""The real firmware image under QEMU (mps2-an386): it answers RangeArray frames with the Python
integer reference's actions and scores, streams Telemetry, counts bad frames, and swaps in (or
refuses) a model sent in ModelChunk frames."""
from __future__ import annotations

import math
import struct
import time
import zlib

import numpy as np
import pytest
from qemu_board import build_image, shipped_blob

from navhd.export.fixed_point import decide, from_blob, to_blob
from navhd.wire import Action, Hello, ModelChunk, RangeArray, Stamp, Telemetry

pytestmark = pytest.mark.firmware


def _frames(rng: np.random.Generator, count: int, d: int = 8) -> list[list[float]]:
    """Seeded RangeArrays: plain ranges, REP 117 specials, too many NaN, a wrong count."""
    out = []
    for i in range(count):
        r = rng.uniform(0.0, 4.5, size=d).astype(np.float32).tolist()
        if i % 7 == 1:
            r[rng.integers(d)] = math.inf
        if i % 7 == 2:
            r[rng.integers(d)] = -math.inf
        if i % 7 == 3:
            r[0] = r[5] = math.nan  # two unknown: still inferred
        if i % 7 == 4:
            r[0] = r[3] = r[6] = math.nan  # three: fail-safe STOP
        if i % 7 == 5 and i % 2:
            r = r[:-1]  # wrong length
        out.append(r)
    return out


def _check_answers(link, model, ranges_list, stamp0: int = 0) -> list[float]:
    latencies = []
    for i, ranges in enumerate(ranges_list):
        t0 = time.perf_counter()
        link.send(RangeArray(Stamp(stamp0 + i, 1000 * i), 1, ranges))
        frame = link.expect(Action.TYPE_ID, timeout=2.0)
        latencies.append(time.perf_counter() - t0)
        act = frame.fields
        want_action, want_reason, want_scores = decide(model, ranges)
        assert (act.header.sec, act.header.nanosec) == (stamp0 + i, 1000 * i)
        assert act.action == want_action, (i, ranges)
        assert act.reason == want_reason
        assert act.source == Action.SOURCE_FIRMWARE
        assert act.model_version == model.version
        got = np.array(act.scores, dtype=np.float32)
        assert np.array_equal(np.isnan(got), np.isnan(want_scores))
        assert np.array_equal(got[~np.isnan(got)], want_scores[~np.isnan(want_scores)]), i
    return latencies


def test_answers_match_reference_and_telemetry_streams(qemu_link):
    link = qemu_link
    hello = link.expect(Hello.TYPE_ID, timeout=5.0).fields
    model = from_blob(shipped_blob())
    assert hello.protocol_version == Hello.PROTOCOL_VERSION
    assert hello.model_version == model.version and hello.num_sensors == model.d
    latencies = _check_answers(link, model, _frames(np.random.default_rng(42), 60))
    assert np.median(latencies) < 0.1
    # one corrupt frame, then the next Telemetry reports it
    bad = bytearray(RangeArray(ranges=[1.0] * 8).encode())
    link.send_raw(b"\x05\x02\x01\x2d\x00" + bytes(bad[:5]) + b"\x00")
    # About once a second by the firmware's clock; QEMU on a busy host may lag the host's.
    t1 = link.expect(Telemetry.TYPE_ID, timeout=5.0).fields
    t2 = link.expect(Telemetry.TYPE_ID, timeout=5.0).fields
    assert t2.uptime_ms > t1.uptime_ms
    assert 700 <= t2.uptime_ms - t1.uptime_ms <= 1600  # about once a second
    assert t2.frames_received == 60
    assert t2.frames_dropped >= 1
    assert t2.model_version == model.version
    assert link.errors == []  # everything the firmware sent decoded


def _send_model(link, blob: bytes, version: int, crc: int | None = None) -> int:
    crc = zlib.crc32(blob) if crc is None else crc
    for off in range(0, len(blob), ModelChunk.MAX_CHUNK):
        part = blob[off : off + ModelChunk.MAX_CHUNK]
        link.send(ModelChunk(version, len(blob), off, crc, list(part)))
    return link.expect(Hello.TYPE_ID, timeout=5.0).fields.model_version


def test_model_update_swaps_and_rolls_back(qemu_link):
    link = qemu_link
    old = from_blob(shipped_blob())
    link.expect(Hello.TYPE_ID, timeout=5.0)
    new = from_blob(shipped_blob())
    new.version = old.version + 1
    new.c_q = (-new.c_q.astype(np.int16)).clip(-127, 127).astype(np.int8)  # a different policy
    new.k_q = -new.k_q
    blob = to_blob(new)
    # a corrupt whole-blob CRC is refused: the old model keeps running
    assert _send_model(link, blob, new.version, crc=zlib.crc32(blob) ^ 1) == old.version
    _check_answers(link, old, _frames(np.random.default_rng(1), 5))
    assert _send_model(link, blob, new.version) == new.version
    _check_answers(link, new, _frames(np.random.default_rng(2), 20), stamp0=100)


def test_arm_kernel_bit_exact_under_unicorn():
    """The SMLAD assembly in the real image gives the reference's scores for random inputs."""
    from navhd.export.fixed_point import infer
    from navhd.export.thumbcount import ThumbRunner

    elf = build_image("nrf52833", "navhd_fw")
    runner = ThumbRunner(elf)
    model = from_blob(shipped_blob())
    blob_addr = runner.symbol("navhd_model_blob")
    # a navhd_model_t in RAM, parsed by the firmware's own navhd_model_parse
    model_addr, scores_addr, input_addr, action_addr = 0x20010000, 0x20010100, 0x20010200, \
        0x20010300
    assert runner.call_args("navhd_model_parse", (model_addr, blob_addr, len(shipped_blob()))) \
        == 0
    rng = np.random.default_rng(9)
    inputs = rng.integers(0, 32768, size=(40, 8)).astype(np.int16)
    inputs[0], inputs[1] = 0, 32767
    for s in inputs:
        runner.uc.mem_write(input_addr, s.tobytes())
        status = runner.call_args("navhd_infer", (model_addr, input_addr, 8, scores_addr),
                                  stack_args=(4, action_addr))
        assert status == 0
        got = np.frombuffer(bytes(runner.uc.mem_read(scores_addr, 16)), dtype="<i4")
        want, action = infer(model, s)
        assert np.array_equal(got, want[0])
        assert struct.unpack("B", bytes(runner.uc.mem_read(action_addr, 1)))[0] == action[0]


def test_arm_kernel_fine_part_edges_under_unicorn():
    """No fine part (fine_start = n) and an all-fine C (fine_start = 0): the assembly's two
    sweeps and the shift between them still match the reference."""
    from navhd.export.fixed_point import check_score_range, fold_k, infer
    from navhd.export.thumbcount import ThumbRunner

    runner = ThumbRunner(build_image("nrf52833", "navhd_fw"))
    model_addr, scores_addr, input_addr, action_addr, blob_addr = \
        0x20010000, 0x20010100, 0x20010200, 0x20010300, 0x20012000
    inputs = np.random.default_rng(10).integers(0, 32768, size=(12, 8)).astype(np.int16)
    for fine_start, fine_shift in ((256, 2), (0, 2), (128, 0), (64, 3)):
        model = from_blob(shipped_blob())
        model.fine_start, model.fine_shift = fine_start, fine_shift
        model.k_q = fold_k(model.c_q, model.b_phase, model.c_weights())
        check_score_range(model)
        blob = to_blob(model)
        runner.uc.mem_write(blob_addr, blob)
        assert runner.call_args("navhd_model_parse", (model_addr, blob_addr, len(blob))) == 0
        for s in inputs:
            runner.uc.mem_write(input_addr, s.tobytes())
            assert runner.call_args("navhd_infer", (model_addr, input_addr, 8, scores_addr),
                                    stack_args=(4, action_addr)) == 0
            got = np.frombuffer(bytes(runner.uc.mem_read(scores_addr, 16)), dtype="<i4")
            assert np.array_equal(got, infer(model, s)[0][0]), (fine_start, fine_shift)


def test_baseline_kernels_bit_exact_under_unicorn():
    """The DNN and ReactHD bench images compute their Python references' scores."""
    import re as _re
    import subprocess
    import sys

    from qemu_board import REPO

    from navhd.export.baselines import dnn_infer, reacthd_infer, seeded_baselines
    from navhd.export.thumbcount import ThumbRunner

    build_image("nrf52833", "navhd_fw")  # configures the build folder
    cache = (REPO / "build" / "firmware-nrf52833" / "CMakeCache.txt").read_text()
    models_dir = _re.search(r"NAVHD_BENCH_MODEL_DIR:PATH=(.*)", cache).group(1)
    subprocess.run([sys.executable, "-m", "navhd.export.bench_models", models_dir], check=True)
    layers, react = seeded_baselines()
    rng = np.random.default_rng(4)
    for target, reference in (("bench_dnn", lambda s: dnn_infer(layers, s)),
                              ("bench_reacthd", lambda s: reacthd_infer(react, s))):
        runner = ThumbRunner(build_image("nrf52833", target))
        for s in rng.integers(0, 32768, size=(3, 8)).astype(np.int16):
            runner.write("bench_input", s.tobytes())
            runner.call("bench_infer_once")
            got = np.frombuffer(runner.read("bench_scores", 16), dtype="<i4")
            want, _ = reference(s)
            assert np.array_equal(got, want[0]), target
