"""`navhd record`: record an imitation dataset of the simulated micro:bot to rosbag2.

`--source demonstrator` drives with the scripted demonstrator (scenario sim_demonstrator);
`--source teleop` lets you drive from this terminal (keys in teleop_node's help) while sim_node
runs: the terminal shows teleop's live view (the scene, the action, the counters, the key help),
and the other nodes' log lines go to BAG.log beside the bag folder (its last lines under the
picture) instead of scrolling the help away. Either way recorder_node writes what the learner
reads (`navhd train --algo imitation --data BAG`): range_array, the per-sensor range/* topics,
action, cmd_vel, sensor_layout, transition and odom.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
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
    from navhd_bringup.runner import Runner, viz_extra
    from navhd_bringup.scenarios import RECORDER

    if args.out.exists():
        raise SystemExit(f"navhd record: {args.out} exists; choose a new bag folder")
    teleop = args.source == "teleop"
    if teleop and not sys.stdin.isatty():
        raise SystemExit("navhd record --source teleop: stdin is not a terminal; run it in a "
                         "terminal to drive with the keyboard (or use --source demonstrator)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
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
        status = drive(args, overrides, (RECORDER, *viz))
    else:
        status = Runner("sim_demonstrator", args.namespace, overrides,
                        extra=(RECORDER, *viz)).run(args.duration)
    print(
        f"navhd record: bag at {args.out} ({args.storage}); train with: navhd train --algo "
        f"imitation --model navhd --data {args.out} --out runs/imitation"
    )
    return status


def log_path_of(bag: Path) -> Path:
    """Where teleop's background nodes log: beside the bag (the recorder creates the folder)."""
    return bag.with_name(bag.name + ".log")


def drive(args: argparse.Namespace, overrides: dict[str, dict], extra: tuple) -> int:
    """sim + recorder (+ viz) in the background, logging to a file; teleop_node owns this
    terminal until you press q. 0 when teleop quit cleanly."""
    from navhd_bringup.runner import Runner, executable_path
    from navhd_bringup.scenarios import TELEOP

    log_path = log_path_of(args.out)
    print(f"navhd record: node logs in {log_path}", flush=True)
    with log_path.open("w", encoding="utf-8") as log:
        runner = Runner("sim", args.namespace, overrides, extra=extra, out=log)
        runner.start()
        try:
            teleop = subprocess.run(
                [str(executable_path(TELEOP)), "--ros-args", "-r", f"__ns:={args.namespace}",
                 "-p", f"log_file:={log_path}"],
                check=False,
            )
        finally:
            runner.stop()
    if teleop.returncode != 0:
        print(f"navhd record: teleop_node exited with {teleop.returncode}; see {log_path}",
              file=sys.stderr)
        return 1
    return 0
