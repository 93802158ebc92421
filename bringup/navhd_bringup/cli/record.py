"""`navhd record`: record an imitation dataset of the simulated micro:bot to rosbag2.

`--source demonstrator` drives with the scripted demonstrator (scenario sim_demonstrator);
`--source teleop` lets you drive from this terminal (keys in teleop_node's help) while sim_node
runs. Either way recorder_node writes what the learner reads (`navhd train --algo imitation
--data BAG`): range_array, the per-sensor range/* topics, action, cmd_vel, sensor_layout,
transition and odom.
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

TOPICS = ["range_array", "range/*", "action", "cmd_vel", "sensor_layout", "transition", "odom"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", choices=["demonstrator", "teleop"], default="demonstrator")
    parser.add_argument("--out", type=Path, required=True, help="bag folder to create")
    parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    parser.add_argument(
        "--duration",
        type=float,
        default=60.0,
        help="wall seconds (demonstrator; teleop records until you quit)",
    )
    parser.add_argument(
        "--time-scale", type=float, default=4.0, help="sim seconds per wall second (teleop: 1)"
    )
    parser.add_argument("--profile", default="nominal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--namespace", default="/microbot")
    parser.add_argument("--viz", action=argparse.BooleanOptionalAction, default=None,
                        help="serve the live view for Foxglove (default: on with teleop)")
    parser.add_argument("--viz-port", type=int, default=None, help="its port (default 8765)")


def run(args: argparse.Namespace) -> int:
    from navhd_bringup.runner import Runner, executable_path, viz_extra
    from navhd_bringup.scenarios import RECORDER, TELEOP

    if args.out.exists():
        raise SystemExit(f"navhd record: {args.out} exists; choose a new bag folder")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    teleop = args.source == "teleop"
    overrides = {
        "sim_node": {
            "time_scale": 1.0 if teleop else args.time_scale,
            "profile": args.profile,
            "seed": args.seed,
            "per_sensor_topics": True,
        },
        "recorder_node": {"topics": TOPICS, "output": str(args.out), "storage": args.storage},
    }
    viz = viz_extra(teleop if args.viz is None else args.viz, args.viz_port, overrides)
    if teleop:
        # sim + recorder in the background; teleop_node owns this terminal until you press q.
        runner = Runner("sim", args.namespace, overrides, extra=(RECORDER, *viz))
        runner.start()
        try:
            subprocess.run(
                [str(executable_path(TELEOP)), "--ros-args", "-r", f"__ns:={args.namespace}"],
                check=False,
            )
        finally:
            runner.stop()
        status = 0
    else:
        status = Runner("sim_demonstrator", args.namespace, overrides,
                        extra=(RECORDER, *viz)).run(args.duration)
    print(
        f"navhd record: bag at {args.out} ({args.storage}); train with: navhd train --algo "
        f"imitation --model navhd --data {args.out} --out runs/imitation"
    )
    return status
