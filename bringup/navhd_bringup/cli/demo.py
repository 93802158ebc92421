"""`navhd demo` (`make demo`): the simulated micro:bot driven by a NavHD policy over ROS 2.

1. Takes the policy the project ships (`models/navhd_dqn/model.pt`, made by the `navhd train`
   command in the README), or trains one with that command when it is missing.
2. Starts sim_node, policy_node and recorder_node as separate ROS processes (`navhd bringup
   sim_policy` plus a recorder) for a fixed wall time, recording an MCAP bag of the run.
3. Writes a summary (episodes, collisions, distance) and a picture of the trajectories, and says
   where they are and how to open the bag.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

SHIPPED_MODEL = Path("models/navhd_dqn/model.pt")
# The command that made the shipped model (also in the README); run when it is missing.
TRAIN_COMMAND = [
    "train",
    "--algo",
    "dqn",
    "--model",
    "navhd",
    "--episodes",
    "3000",
    "--seed",
    "0",
    "--eval-every",
    "250",
    "--out",
    "models/navhd_dqn",
]
# what the tools show the robot with: TF, per-sensor Range and the markers, beside our own topics
RECORDED = ["range_array", "range/*", "action", "odom", "transition", "sensor_layout", "cmd_vel",
            "/tf", "/tf_static", "markers/*"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL)
    parser.add_argument("--duration", type=float, default=60.0, help="wall seconds to run")
    parser.add_argument("--time-scale", type=float, default=5.0, help="sim seconds per wall s")
    parser.add_argument("--profile", default="nominal")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    parser.add_argument("--namespace", default="/microbot")
    parser.add_argument("--viz", action="store_true",
                        help="serve the live view for Foxglove while it runs (make demo does)")
    parser.add_argument("--viz-port", type=int, default=None, help="its port (default 8765)")


def ensure_model(model: Path) -> Path:
    if model.exists():
        return model
    if model != SHIPPED_MODEL:
        raise SystemExit(f"navhd demo: no checkpoint at {model}")
    print(f"navhd demo: {model} is missing; training it: navhd {' '.join(TRAIN_COMMAND)}")
    from navhd_bringup.cli import main

    if main(TRAIN_COMMAND) != 0 or not model.exists():
        raise SystemExit("navhd demo: training the policy failed")
    return model


def run(args: argparse.Namespace) -> int:
    from navhd_bringup.runner import Runner, viz_extra
    from navhd_bringup.scenarios import RECORDER

    model = ensure_model(args.model)
    out: Path = args.out
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    out.mkdir(parents=True, exist_ok=True)
    overrides = {
        "sim_node": {"time_scale": args.time_scale, "profile": args.profile, "seed": args.seed},
        "policy_node": {"model": str(model)},
        "recorder_node": {"topics": RECORDED, "output": str(bag), "storage": args.storage},
    }
    print(
        f"navhd demo: {args.duration:.0f} s of sim_node + policy_node ({model}) at "
        f"x{args.time_scale} sim speed, recording {bag}"
    )
    extra = (RECORDER, *viz_extra(args.viz, args.viz_port, overrides))
    runner = Runner("sim_policy", args.namespace, overrides, extra=extra)
    status = runner.run(args.duration)
    if status != 0:
        print("navhd demo: a node failed (see its [name] lines above)", file=sys.stderr)
        return status
    return report(bag, out, args)


def report(bag: Path, out: Path, args: argparse.Namespace) -> int:
    from navhd_sim.profiles import get_profile

    from navhd_bringup.run_summary import read_run

    config = get_profile(args.profile)
    summary, _trajectories = read_run(bag, args.namespace, dt=config.dt)
    result = {
        "model": str(args.model),
        "profile": args.profile,
        "wall_seconds": args.duration,
        "time_scale": args.time_scale,
        **summary.to_dict(),
    }
    png = out / "trajectory.png"
    shown = draw_run(bag, args.namespace, config, png, summary)
    result["picture_episodes"] = shown
    (out / "summary.json").write_text(json.dumps(result, indent=2))
    print(
        json.dumps(
            {
                k: result[k]
                for k in ("episodes", "collisions", "steps", "distance_m", "sim_seconds")
            }
        )
    )
    print(f"\nsummary:    {out / 'summary.json'}\npicture:    {png}\nbag:        {bag}")
    print(
        "open the bag in Foxglove Studio (File > Open local file > the .mcap in it), or with "
        "`ros2 bag info` / `ros2 bag play` on a ROS 2 install"
    )
    return 0


MAX_PANELS = 6


def draw_run(bag: Path, namespace: str, config, png: Path, summary) -> list[int]:
    """trajectory.png: the longest episode and the ones that ended in a collision (at most
    MAX_PANELS, in order), each with its walls, pillars, chaser paths and what was hit.
    Returns the episode indices drawn."""
    from navhd_sim.render import Episode, draw_episodes, what_was_hit

    from navhd.layout import default_layout
    from navhd_bringup.run_scene import read_episodes

    episodes = read_episodes(bag, namespace)
    if not episodes:
        raise SystemExit(f"navhd demo: {bag} holds no odometry; the sim never ran")
    longest = max(range(len(episodes)), key=lambda i: len(episodes[i].poses))
    crashed = [i for i, e in enumerate(episodes) if e.ended == "collision"]
    shown = sorted({longest, *crashed[: MAX_PANELS - 1]})
    panels = []
    for i in shown:
        e = episodes[i]
        last_chasers = e.chasers[-1] if e.chasers is not None else None
        hit = (what_was_hit(e.poses[-1], config, e.obstacles, last_chasers)
               if e.ended == "collision" else None)
        panels.append(Episode(e.poses, e.chasers, e.obstacles, None, hit,
                              f"episode {i}: {len(e.poses)} steps, {e.ended}"
                              + (" (longest)" if i == longest else "")))
    draw_episodes(panels, default_layout(config.robot_length, config.robot_width), config, png,
                  title=f"{summary.episodes} episodes ended, {summary.collisions} collisions")
    return shown
