"""The runner's own child processes (besides `navhd train`): each does one unit and exits.

    python -m navhd_bringup.experiments.worker test ...     one run's final policy, N test episodes
    python -m navhd_bringup.experiments.worker dataset ...  the user-play datasets of a stage

A process per unit, as for training: units run in parallel over the cores, and a kill loses
only the unit in progress (its output file is written whole at the end, or not at all).
"""
from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import write_csv, write_json

DATASET_INDEX = "datasets.json"
"""In a stage's data folder: {"files": {sensors: {"path", "sha256"}}, "seed", "minutes"}."""


def float_episodes(checkpoint: Path, profile: str, episodes: int, seed: int) -> list:
    """Greedy episodes of the checkpoint's torch model: one env per episode, seeded by `seed`,
    so every model tested with the same seed meets the same start states."""
    import torch

    from navhd.learn.evaluate import run_episodes
    from navhd.policy import Policy
    from navhd_bringup.cli.envs import SIM, make_vector_env, sim_layout_from

    torch.set_num_threads(1)
    policy = Policy.from_checkpoint(checkpoint)
    env = make_vector_env(episodes, seed, profile=profile, layout=sim_layout_from(policy, SIM))
    try:
        return run_episodes(lambda obs: policy.act(obs)[0], env, episodes, seed,
                            history=policy.history)
    finally:
        env.close()


def firmware_episodes(checkpoint: Path, profile: str, episodes: int, seed: int) -> list:
    """The same episodes with every action from the quantized model in the firmware (QEMU)."""
    from navhd_bringup.experiments import hil

    return list(hil.firmware_episodes(checkpoint, profile, episodes, seed))


def oracle_episodes(checkpoint: Path, profile: str, episodes: int, seed: int) -> list:
    """The same episodes played by the full-state search oracle (the ceiling; the checkpoint
    is not used: the oracle is the same for every run tested with this seed)."""
    from navhd_sim.oracle import Oracle

    from navhd.learn.evaluate import run_episodes
    from navhd_bringup.cli.envs import make_vector_env

    env = make_vector_env(episodes, seed, profile=profile)
    try:
        return run_episodes(Oracle(env, seed=seed).act_batch, env, episodes, seed)
    finally:
        env.close()


PLAYERS = {"float": float_episodes, "firmware": firmware_episodes, "oracle": oracle_episodes}


def run_test(args: argparse.Namespace) -> int:
    play = PLAYERS[args.policy]
    stats = play(args.checkpoint, args.profile, args.episodes, args.eval_seed)
    if len(stats) != args.episodes:
        print(f"worker test: {len(stats)} episodes came back, {args.episodes} asked for",
              file=sys.stderr)
        return 1
    keys = {"experiment": args.experiment, "run": args.run, "model": args.model,
            "seed": args.seed, "sensors": args.sensors, "train_episodes": args.train_episodes,
            "train_profile": args.train_profile, "eval_profile": args.profile,
            "policy": args.policy, "eval_seed": args.eval_seed}
    rows = [{**keys, "episode": i, "reward": s.reward, "distance": s.distance,
             "collision": bool(s.collision), "length": s.length} for i, s in enumerate(stats)]
    write_csv(args.out, schema.EPISODES_COLUMNS, rows)
    return 0


def run_dataset(args: argparse.Namespace) -> int:
    from navhd_bringup.experiments.userplay import ensure_dataset

    files = ensure_dataset(args.out, list(args.sensors), seed=args.seed, minutes=args.minutes)
    missing = sorted(set(args.sensors) - set(files))
    if missing:
        print(f"worker dataset: no file for sensors {missing}", file=sys.stderr)
        return 1
    index = {str(s): {"path": Path(p).name, "sha256": sha256(Path(p))}
             for s, p in sorted(files.items())}
    write_json(args.out / DATASET_INDEX,
               {"files": index, "seed": args.seed, "minutes": args.minutes})
    return 0


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m navhd_bringup.experiments.worker")
    sub = parser.add_subparsers(dest="what", required=True)
    t = sub.add_parser("test", help="test episodes of one run's final policy into a CSV")
    t.add_argument("--checkpoint", type=Path, required=True)
    t.add_argument("--experiment", required=True)
    t.add_argument("--run", required=True)
    t.add_argument("--model", required=True)
    t.add_argument("--seed", type=int, required=True, help="the run's training seed")
    t.add_argument("--sensors", type=int, required=True)
    t.add_argument("--train-episodes", type=int, required=True)
    t.add_argument("--train-profile", required=True)
    t.add_argument("--profile", required=True, help="the profile tested in")
    t.add_argument("--policy", choices=sorted(PLAYERS), required=True)
    t.add_argument("--episodes", type=int, required=True)
    t.add_argument("--eval-seed", type=int, required=True)
    t.add_argument("--out", type=Path, required=True)
    d = sub.add_parser("dataset", help="the user-play datasets, one per sensor count")
    d.add_argument("--out", type=Path, required=True)
    d.add_argument("--sensors", type=int, nargs="+", required=True)
    d.add_argument("--seed", type=int, required=True)
    d.add_argument("--minutes", type=float, required=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.what == "test":
        return run_test(args)
    return run_dataset(args)


if __name__ == "__main__":
    sys.exit(main())
