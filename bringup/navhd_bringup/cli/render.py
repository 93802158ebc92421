"""`navhd render`: one episode of a policy (checkpoint, random or the scripted demonstrator) to a
GIF and a PNG of its trajectory, drawn by navhd_sim.render."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from navhd.checkpoint import CheckpointError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--model", type=Path, help="checkpoint (DIR/model.pt)")
    which.add_argument("--policy", choices=["random", "demonstrator"])
    parser.add_argument("--out", type=Path, required=True, help="folder for episode.gif/.png")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", default="nominal")


def run(args: argparse.Namespace) -> int:
    from navhd_sim.episodes import render_episode

    layout = None
    if args.model is not None:
        from navhd.policy import Policy
        from navhd_bringup.cli.envs import sim_layout_from

        try:
            policy = Policy.from_checkpoint(args.model)
        except CheckpointError as exc:
            print(f"navhd render: {exc}", file=sys.stderr)
            return 2
        layout = sim_layout_from(policy, "navhd_sim")
        policy.reset()
        act = policy
        name = policy.model_name
    else:  # navhd_sim draws its own random / scripted policies by name
        act, name = args.policy, args.policy
    args.out.mkdir(parents=True, exist_ok=True)
    gif, png = args.out / "episode.gif", args.out / "episode.png"
    kwargs = {"seed": args.seed, "profile": args.profile}
    if layout is not None:
        kwargs["layout"] = layout
    try:
        summary = render_episode(act, gif, png, **kwargs)
    except (KeyError, ValueError) as exc:  # unknown profile, a layout the sim refuses
        print(f"navhd render: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"policy": name, **{k: _plain(v) for k, v in summary.items()}}))
    return 0


def _plain(value):
    """JSON-safe: paths as strings, numpy scalars as numbers."""
    if isinstance(value, Path):
        return str(value)
    return value.item() if hasattr(value, "item") else value
