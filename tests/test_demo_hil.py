"""`navhd demo-hil` (`make demo-hil`): sim_node, bridge_node (host_driven) and the REAL firmware
image under QEMU over DDS, then the summary, picture, bag and the firmware's figures.

The short version runs the whole command as `make demo-hil` does, only shorter (8 s, two paired
episodes in the `field` profile, whose episodes end soon). The bag analysis is also checked on a
bag written here with known stamps and receive times, and the missing-QEMU error without QEMU.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
NS = "/navhd_demo_hil_test"
SHIPPED = REPO / "models" / "navhd_dqn" / "model.pt"


def firmware_answers_in(bag: Path) -> tuple[list[tuple[int, int]], int]:
    """(receive ns, stamp ns) of every firmware Action in the bag, read here independently, and
    the receive time by which every recorded topic had its first message."""
    from rosbags.highlevel import AnyReader

    from navhd.ros_types import typestore

    out, first = [], {}
    with AnyReader([bag], default_typestore=typestore("jazzy")) as reader:
        for conn, t, raw in reader.messages():
            first.setdefault(conn.topic, t)
            if conn.topic == f"{NS}/action":
                a = reader.deserialize(raw, conn.msgtype)
                if a.source == 1 and a.reason != 2:  # FIRMWARE, not the bridge's STALE stop
                    out.append((t, a.header.stamp.sec * 1_000_000_000 + a.header.stamp.nanosec))
    return out, max(first.values())


@pytest.mark.ros
@pytest.mark.firmware
@pytest.mark.slow
def test_the_short_demo_hil_writes_the_demo_outputs_and_the_firmware_figures(tmp_path):
    from qemu_board import need

    need("qemu-system-arm")
    need("arm-none-eabi-gcc")
    out = tmp_path / "demo-hil"
    cmd = [sys.executable, "-m", "navhd_bringup", "demo-hil", "--duration", "8", "--profile",
           "field", "--paired-episodes", "2", "--export-observations", "500", "--out", str(out),
           "--namespace", NS]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=480)
    log = done.stdout[-6000:] + done.stderr[-3000:]
    assert done.returncode == 0, log
    assert "Traceback" not in done.stdout + done.stderr, log
    assert "loop latency (frame -> firmware Action -> sim): p50" in done.stdout, log

    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] > 20 and s["sim_seconds"] > 0, s  # the sim stepped with the firmware
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert s["picture_episodes"]
    fw = s["firmware"]
    assert 20 <= fw["answered"] <= fw["frames"], fw
    assert fw["model_versions"] == [1]  # the model linked in the image
    assert fw["other_actions"] == 0  # nothing but the firmware drove
    assert fw["stale_stops"] == 0  # the link stayed up: no fail-safe STOP of the bridge
    assert fw["reference_mismatches"] == 0  # bit for bit the integer reference's decisions
    assert fw["agreement_with_float"] >= 0.9, fw
    fs = fw["failsafe_telemetry"]  # the firmware's last Telemetry, about one a second
    assert fs is not None and fs["reports"] >= 3, fw
    assert fs["host_action_timeouts"] == 0 and fs["malformed_actions"] == 0  # drive onboard
    assert fs["stop_reason"] in (0, 2, 3, 4), fs  # none, STALE, MALFORMED, UNKNOWN
    if fs["stop_reason"] == 0:
        assert fs["watchdog_trips"] == 0, fs
    assert "firmware fail-safe (its last Telemetry): last stop " in done.stdout, log

    lat = s["loop_latency"]
    assert lat["samples"] + lat["not_timed"] == fw["answered"] and lat["samples"] >= 10, lat
    assert 0 < lat["p50_ms"] <= lat["p99_ms"] <= lat["max_ms"], lat
    assert 0 <= lat["on_time_share"] <= 1 and lat["on_time_steps_told"] > 0, lat
    answers, settled = firmware_answers_in(out / "bag")
    ms = np.array([(t - stamp) / 1e6 for t, stamp in answers if stamp >= settled])
    # every firmware Action answers a frame; the figures are those of the bag's own stamps
    assert len(answers) == fw["firmware_actions"]
    assert np.percentile(ms, 50) == pytest.approx(lat["p50_ms"], abs=1e-3)

    paired = s["paired"]
    assert paired["profile"] == "field" and paired["episodes"] == 2
    for side in ("firmware", "float"):
        assert len(paired[side]["distances_m"]) == 2 and paired[side]["steps"] > 0
    assert paired["reference_mismatches"] == 0 and paired["agreement"] >= 0.9
    # 500 calibration frames, not the 4000 the linked blob was exported with
    assert paired["linked_model_is_this_export"] is False


def test_without_qemu_it_says_what_to_install_and_starts_nothing(tmp_path, monkeypatch, capsys):
    from navhd_bringup.cli import main

    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no qemu-system-arm, no toolchain
    out = tmp_path / "out"
    assert main(["demo-hil", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "qemu-system-arm (apt-get install qemu-system-arm)" in err
    assert "arm-none-eabi-gcc" in err and "README.md" in err
    assert not out.exists()


def write_bag(path: Path, frames, actions, steps=()) -> None:
    """A bag like demo-hil's: frames [(stamp ns, ranges)], actions [(receive ns, stamp ns,
    action, source, reason)], transitions [(stamp ns, action)], the default layout."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message

    from navhd.layout import default_layout
    from navhd.recorder import BagRecorder
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray, Transition

    def stamped(msg, ns: int):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return msg

    with BagRecorder(path) as bag:
        for topic, kind in (("range_array", "RangeArray"), ("action", "Action"),
                            ("sensor_layout", "SensorLayout"), ("transition", "Transition")):
            bag.add_topic(f"{NS}/{topic}", f"navhd_msgs/msg/{kind}")
        layout = ri.layout_to_msg(default_layout(), Time(), "base_link")
        bag.write(f"{NS}/sensor_layout", 1, bytes(serialize_message(layout)))
        for ns, ranges in frames:
            msg = stamped(RangeArray(layout_version=1, ranges=ranges), ns)
            bag.write(f"{NS}/range_array", ns + 1000, bytes(serialize_message(msg)))
        for received, ns, action, source, reason in actions:
            msg = stamped(Action(action=action, source=source, reason=reason, model_version=1,
                                 scores=[0.0] * 4), ns)
            bag.write(f"{NS}/action", received, bytes(serialize_message(msg)))
        for ns, action in steps:
            msg = stamped(Transition(action=action, state=[0.5] * 8, next_state=[0.5] * 8), ns)
            bag.write(f"{NS}/transition", ns + 1000, bytes(serialize_message(msg)))


def test_answers_pair_with_their_frames_by_stamp_and_are_timed_by_receipt(tmp_path):
    from navhd_bringup import hil_recording as hr

    ms = 1_000_000
    t0 = 1_800_000_000 * 1_000_000_000
    frames = [(t0 + i * 100 * ms, [float(i + 1)] * 8) for i in range(4)]
    actions = [
        # frame 0, stamped before the recorder held every topic (its first action came at
        # t0 + 10 ms): paired, not timed
        (t0 + 10 * ms, t0, 1, 1, 0),
        (t0 + 130 * ms, t0 + 100 * ms, 2, 1, 0),  # frame 1 after 30 ms
        (t0 + 450 * ms, t0 + 300 * ms, 3, 1, 0),  # frame 3 after 150 ms: later than the tick
        (t0 + 460 * ms, t0 + 460 * ms, 0, 1, 2),  # the bridge's fail-safe STOP: not an answer
        (t0 + 470 * ms, t0 + 999 * ms, 1, 1, 0),  # answers no recorded frame
        (t0 + 480 * ms, t0 + 200 * ms, 1, 0, 0),  # policy_node's: not the firmware's
    ]
    write_bag(tmp_path / "bag", frames, actions)
    answers, counts = hr.read_answers(tmp_path / "bag", NS)
    assert vars(counts) == {"frames": 4, "firmware_actions": 4, "answered": 3,
                            "stale_stops": 1, "other_actions": 1}
    assert answers.actions.tolist() == [1, 2, 3]
    np.testing.assert_array_equal(answers.ranges[:, 0], [1.0, 2.0, 4.0])
    lat = hr.loop_latency(answers, tick_s=0.1)
    assert (lat.samples, lat.not_timed) == (2, 1)
    assert lat.p50_ms == pytest.approx(90.0) and lat.max_ms == pytest.approx(150.0)
    assert lat.late_share == pytest.approx(0.5)


def test_the_sims_steps_tell_which_answer_had_arrived(tmp_path):
    from navhd_bringup import hil_recording as hr

    ms = 1_000_000
    t0 = 1_800_000_000 * 1_000_000_000
    frames = [(t0 + i * 100 * ms, [1.0] * 8) for i in range(5)]
    said = [1, 2, 2, 3, 1]  # the firmware's answers to frames 0..4
    actions = [(ns + 5 * ms, ns, a, 1, 0) for (ns, _), a in zip(frames, said, strict=True)]
    # step i + 1 ends between frame i and frame i + 1; applied: the answer to frame i (on time)
    # or the one before (late)
    steps = [(t0 + 150 * ms, 2),  # frame 1 said 2, frame 0 said 1: on time
             (t0 + 250 * ms, 2),  # frames 2 and 1 both said 2: tells nothing
             (t0 + 350 * ms, 2),  # frame 3 said 3, it still drove with 2: late
             (t0 + 450 * ms, 1)]  # frame 4 said 1: on time
    write_bag(tmp_path / "bag", frames, actions, steps)
    answers, _ = hr.read_answers(tmp_path / "bag", NS)
    share, told = hr.on_time_share(answers)
    assert told == 3 and share == pytest.approx(2 / 3)


def test_an_answer_received_before_its_frame_is_refused(tmp_path):
    from navhd_bringup import hil_recording as hr

    t0 = 1_800_000_000 * 1_000_000_000
    write_bag(tmp_path / "bag", [(t0, [1.0] * 8)], [(t0 - 5, t0, 1, 1, 0)])
    answers, _ = hr.read_answers(tmp_path / "bag", NS)
    with pytest.raises(ValueError, match="before their frame's stamp"):
        hr.loop_latency(answers, tick_s=0.1)


@pytest.mark.skipif(not SHIPPED.is_file(), reason="no shipped model")
def test_agreement_counts_only_the_firmwares_model_decisions(tmp_path):
    from navhd_bringup import hil_recording as hr

    from navhd.layout import default_layout, normalize
    from navhd.policy import Policy

    t0 = 1_800_000_000 * 1_000_000_000
    ranges = np.random.default_rng(0).uniform(0.2, 4.0, (3, 8))
    want = Policy.from_checkpoint(SHIPPED).act(normalize(ranges, default_layout()))[0]
    # frame 0: the float's choice; frame 1: another; frame 2: another, but a fail-safe STOP
    # (reason UNKNOWN), which is no model decision and does not count
    said = [(int(want[0]), 0), (int(want[1] + 1) % 4, 0), (int(want[2] + 1) % 4, 4)]
    write_bag(tmp_path / "bag", [(t0 + i * 1000, ranges[i].tolist()) for i in range(3)],
              [(t0 + i * 1000 + 50, t0 + i * 1000, a, 1, r) for i, (a, r) in enumerate(said)])
    answers, _ = hr.read_answers(tmp_path / "bag", NS)
    flt = hr.float_actions(answers, SHIPPED)
    np.testing.assert_array_equal(flt, want)
    assert hr.agreement(answers, flt) == 0.5
