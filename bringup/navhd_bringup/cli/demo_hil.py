"""`navhd demo-hil` (`make demo-hil`): the simulated world around the real firmware.

1. Builds the mps2-an386 firmware image (the shipped model, firmware/models, linked in) and boots
   it under QEMU, its UART on a local TCP socket.
2. Runs sim_node, bridge_node (mode host_driven, drive onboard: the sim's frames go to the
   firmware, whose Actions drive the sim) and recorder_node as separate processes over DDS for a
   fixed wall time, secured as `navhd bringup` secures them (the bridge trusts only the
   workspace key's model updates).
3. Writes what `navhd demo` writes (summary JSON, trajectory picture, MCAP bag) under
   out/demo-hil/, plus, from the bag (navhd_bringup.hil_recording): the firmware's agreement
   with the float policy on the same frames, its bit-exact check against the integer reference,
   and the loop latency (frame stamp -> the Action answering it, as the sim receives it), and
   the firmware's fail-safe as its last Telemetry reports it (why it last stopped, how often).
4. The paired comparison, distance before a collision of the firmware against the float policy
   in the same episodes: navhd_bringup.experiments.hil (firmware_episodes' FirmwareLoop, and
   float_episodes), in lockstep without DDS. The DDS run cannot give it: its episodes depend on
   when each Action lands relative to the sim's ticks, so the float policy could not replay
   them; in lockstep every step waits for its answer, and episode i of both sides starts from
   the same seed, so the two distances differ only by the decisions.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import zlib
from pathlib import Path
from typing import Any

from navhd_bringup.cli.demo import RECORDED, SHIPPED_MODEL

# what the tools and the checks need beside the sim's topics: the firmware's reports
RECORDED_HIL = [*RECORDED, "telemetry", "bridge_node/telemetry", "bridge_node/hello"]
# what builds and boots the image; `make setup` installs them (apt, and cmake into the venv)
TOOLS = {
    "qemu-system-arm": "apt-get install qemu-system-arm",
    "arm-none-eabi-gcc": "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi",
    "cmake": "pip install cmake, or apt-get install cmake",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=60.0, help="wall seconds of DDS run")
    # x2, not the x5 of `navhd demo`: a frame every 100 ms of wall time. At x5 (40 ms) on a
    # loaded 2-core machine the frames came faster than a CPU-starved QEMU answered them, and
    # the answers queued up to 1.2 s behind (the latency figure then measures the queue).
    parser.add_argument("--time-scale", type=float, default=2.0, help="sim seconds per wall s")
    parser.add_argument("--profile", default="nominal")
    parser.add_argument("--seed", type=int, default=0, help="sim_node's first episode")
    parser.add_argument("--paired-episodes", type=int, default=10,
                        help="episodes of the firmware-vs-float comparison (0: skip it)")
    parser.add_argument("--paired-seed", type=int, default=123, help="their `navhd eval` seed")
    parser.add_argument("--paired-profile", default=None, help="their profile (--profile's)")
    parser.add_argument("--export-observations", type=int, default=4000,
                        help="frames the paired run's export calibrates on (navhd export's 4000)")
    parser.add_argument("--out", type=Path, default=Path("out/demo-hil"))
    parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    parser.add_argument("--namespace", default="/microbot")


def missing_tools() -> list[str]:
    return [f"{tool} ({how})" for tool, how in TOOLS.items() if shutil.which(tool) is None]


def node_overrides(uart_url: str, sensors: int, bag: Path, args: argparse.Namespace) -> dict:
    return {
        "sim_node": {"time_scale": args.time_scale, "profile": args.profile, "seed": args.seed},
        "bridge_node": {
            "port": uart_url,
            "mode": "host_driven",  # the sim's frames go to the firmware, not its own sonars
            "drive": "onboard",  # the firmware's model decides
            "num_sensors": sensors,
            "zenoh_mode": "off",  # nobody here listens on zenoh; DDS carries the loop
        },
        "recorder_node": {"topics": RECORDED_HIL, "output": str(bag), "storage": args.storage},
    }


def run(args: argparse.Namespace) -> int:
    missing = missing_tools()
    if missing:
        print(f"navhd demo-hil: missing {'; '.join(missing)}. The firmware is built with the "
              "ARM toolchain and runs under QEMU: `make setup` installs both (README.md, "
              "'The firmware in the loop')", file=sys.stderr)
        return 2
    if args.duration <= 0 or args.time_scale <= 0 or args.paired_episodes < 0 \
            or args.export_observations < 1:
        raise SystemExit("navhd demo-hil: --duration and --time-scale must be > 0, "
                         "--paired-episodes >= 0, --export-observations >= 1")
    from navhd.export.fixed_point import from_blob
    from navhd_bringup.cli.demo import ensure_model
    from navhd_bringup.qemu import ICOUNT, Qemu, qemu_image, shipped_blob
    from navhd_bringup.runner import Runner
    from navhd_bringup.scenarios import BRIDGE, RECORDER

    t0 = time.monotonic()
    model = ensure_model(SHIPPED_MODEL)  # the checkpoint firmware/models was exported from
    print("navhd demo-hil: building the mps2-an386 firmware image", flush=True)
    image = qemu_image()
    blob = shipped_blob()
    out: Path = args.out
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    out.mkdir(parents=True, exist_ok=True)
    print(f"navhd demo-hil: {args.duration:.0f} s of sim_node + bridge_node (host_driven) + the "
          f"firmware under QEMU at x{args.time_scale} sim speed, recording {bag}", flush=True)
    with Qemu(image, extra_args=ICOUNT) as qemu:
        overrides = node_overrides(qemu.url, from_blob(blob).d, bag, args)
        # sim_node as the `sim` scenario ships it, plus the bridge and the recorder; no
        # policy_node: the firmware decides
        runner = Runner("sim", args.namespace, overrides, extra=(BRIDGE, RECORDER))
        status = runner.run(args.duration)
        qemu_died = qemu.exit_code()
    if qemu_died is not None:
        print(f"navhd demo-hil: QEMU exited with status {qemu_died} during the run: the "
              "figures would be of a dead firmware", file=sys.stderr)
        return 1
    if status != 0:
        print("navhd demo-hil: a node failed (see its [name] lines above)", file=sys.stderr)
        return status
    result = recorded_figures(bag, model, blob, args)
    if args.paired_episodes:
        print(f"navhd demo-hil: {args.paired_episodes} paired episodes, firmware (QEMU, "
              "lockstep) and float policy", flush=True)
        result["paired"] = paired_episodes(image, model, blob, args)
    result["total_wall_seconds"] = round(time.monotonic() - t0, 1)
    (out / "summary.json").write_text(json.dumps(result, indent=2))
    print_summary(result, out, bag)
    return 0


def recorded_figures(bag: Path, model: Path, blob: bytes, args: argparse.Namespace) -> dict:
    """The summary `navhd demo` writes, the picture, and the firmware's figures from the bag."""
    from navhd_sim.profiles import get_profile

    from navhd_bringup import hil_recording as hr
    from navhd_bringup.cli.demo import draw_run
    from navhd_bringup.run_summary import read_run

    config = get_profile(args.profile)
    summary, _trajectories = read_run(bag, args.namespace, dt=config.dt)
    shown = draw_run(bag, args.namespace, config, args.out / "trajectory.png", summary)
    answers, counts = hr.read_answers(bag, args.namespace)
    latency = hr.loop_latency(answers, config.dt / args.time_scale)
    on_time, told = hr.on_time_share(answers)
    failsafe = hr.read_failsafe(bag, args.namespace)
    return {
        "model": str(model), "profile": args.profile, "seed": args.seed,
        "wall_seconds": args.duration, "time_scale": args.time_scale,
        **summary.to_dict(), "picture_episodes": shown,
        "firmware": {
            **vars(counts),
            "model_versions": sorted({int(v) for v in answers.model_versions}),
            "blob_crc32": zlib.crc32(blob),
            "agreement_with_float": round(hr.agreement(answers, hr.float_actions(answers, model)),
                                          4),
            "reference_mismatches": hr.reference_mismatches(answers, blob),
            "failsafe_stops": int((answers.reasons != hr.REASON_GREEDY).sum()),
            # the firmware's own account, since its boot: its last Telemetry (None: none recorded)
            "failsafe_telemetry": vars(failsafe) if failsafe else None,
        },
        "loop_latency": {**latency.to_dict(), "on_time_share": round(on_time, 4),
                         "on_time_steps_told": told},
    }


def paired_episodes(image: Path, model: Path, blob: bytes, args: argparse.Namespace) -> dict:
    import numpy as np
    import torch

    from navhd.export.fixed_point import from_blob, to_blob
    from navhd_bringup.experiments.hil import FirmwareLoop, float_episodes

    torch.set_num_threads(1)  # as `navhd eval`

    def same_model(a: bytes, b: bytes) -> bool:  # versions aside
        ma, mb = from_blob(a), from_blob(b)
        ma.version = mb.version = 0
        return to_blob(ma) == to_blob(mb)

    profile = args.paired_profile or args.profile
    with FirmwareLoop(image, export_observations=args.export_observations) as hil:
        fw = hil.run(model, profile, args.paired_episodes, args.paired_seed)
        exported = Path(fw.export.blob).read_bytes()
    flt = float_episodes(model, profile, args.paired_episodes, args.paired_seed)

    def side(episodes: list) -> dict[str, Any]:
        return {"distance_mean_m": round(float(np.mean([s.distance for s in episodes])), 3),
                "distances_m": [round(s.distance, 3) for s in episodes],
                "collisions": int(sum(s.collision for s in episodes)),
                "steps": int(sum(s.length for s in episodes))}

    diff = [a.distance - b.distance for a, b in zip(fw.episodes, flt, strict=True)]
    return {
        "profile": profile, "seed": args.paired_seed, "episodes": args.paired_episodes,
        "firmware": side(fw.episodes), "float": side(flt),
        "distance_diff_mean_m": round(float(np.mean(diff)), 3),
        "identical_episodes": int(sum(abs(d) < 1e-9 for d in diff)),
        "agreement": round(fw.agreement, 4), "reference_mismatches": fw.reference_mismatches,
        "uart_round_trip_ms": {"p50": round(fw.latency_p50_ms, 3),
                               "p99": round(fw.latency_p99_ms, 3)},
        "export_observations": args.export_observations,
        # the paired run exports the checkpoint afresh: is that the model linked in the image?
        "linked_model_is_this_export": same_model(exported, blob),
        "run_s": round(fw.run_s, 1),
    }


def print_summary(result: dict, out: Path, bag: Path) -> None:
    fw, lat = result["firmware"], result["loop_latency"]
    print(json.dumps({k: result[k] for k in ("episodes", "collisions", "steps", "distance_m",
                                             "sim_seconds")}))
    print(f"firmware: {fw['answered']} of {fw['frames']} recorded frames answered, agreement "
          f"with the float policy {fw['agreement_with_float']:.2%}, "
          f"{fw['reference_mismatches']} mismatches against the integer reference")
    fs = fw.get("failsafe_telemetry")
    if fs:
        print(f"firmware fail-safe (its last Telemetry): last stop {fs['stop_reason_text']}, "
              f"{fs['watchdog_trips']} watchdog trips, {fs['malformed_actions']} malformed "
              f"host Actions")
    else:
        print("firmware fail-safe: no Telemetry recorded")
    print(f"loop latency (frame -> firmware Action -> sim): p50 {lat['p50_ms']:.1f} ms, "
          f"p99 {lat['p99_ms']:.1f} ms ({lat['late_share']:.1%} later than a "
          f"{lat['tick_ms']:.0f} ms tick; the sim's steps show {lat['on_time_share']:.1%} "
          f"on time, of {lat['on_time_steps_told']} that tell)")
    paired = result.get("paired")
    if paired:
        print(f"paired, {paired['episodes']} episodes ({paired['profile']}, seed "
              f"{paired['seed']}): distance before a collision firmware "
              f"{paired['firmware']['distance_mean_m']:.2f} m, float "
              f"{paired['float']['distance_mean_m']:.2f} m (mean difference "
              f"{paired['distance_diff_mean_m']:+.2f} m, {paired['identical_episodes']} "
              f"identical episodes)")
    print(f"\nsummary:    {out / 'summary.json'}\npicture:    {out / 'trajectory.png'}\n"
          f"bag:        {bag}")
    print("open the bag in Foxglove Studio (File > Open local file > the .mcap in it), or with "
          "`ros2 bag info` / `ros2 bag play` on a ROS 2 install")
