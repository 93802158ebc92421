"""`navhd eval`: greedy test episodes of a checkpoint in the simulator; prints one JSON object.

`--policy random|demonstrator|oracle` evaluates a baseline instead, in the same episodes (same
seed); the oracle (navhd_sim.oracle) sees the full state and searches ahead: the ceiling.
`--firmware` plays a NavHD checkpoint's episodes with the quantized firmware in the loop (QEMU,
lockstep: navhd_bringup.experiments.hil), the same episodes as the float policy's by index.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from navhd.checkpoint import CheckpointError
from navhd.learn.evaluate import evaluate
from navhd.policy import Policy
from navhd_bringup.cli.envs import SIM, make_vector_env, sim_layout_from


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--model", type=Path, help="checkpoint (DIR/model.pt)")
    which.add_argument("--policy", choices=["random", "demonstrator", "oracle"],
                       help="a baseline: uniform random actions, the scripted demonstrator, or "
                            "the full-state search oracle (the ceiling)")
    parser.add_argument("--oracle-horizon", type=int, default=20, metavar="STEPS",
                        help="oracle: steps looked ahead")
    parser.add_argument("--oracle-samples", type=int, default=3, metavar="K",
                        help="oracle: sampled chaser continuations per plan")
    parser.add_argument("--oracle-aggregate", choices=["mean", "worst"], default="worst",
                        help="oracle: a plan's value over its samples")
    parser.add_argument("--firmware", action="store_true",
                        help="with --model: every action from the exported model running in "
                             "the app firmware under QEMU (hardware in the loop)")
    parser.add_argument("--early-exit", choices=["none", "exact", "stat"], default="none",
                        help="with --firmware: the blob sent stops early by this rule (blob "
                             "format 3, as `navhd export --early-exit`); default none")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--profile", default="nominal", help="simulator profile")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env", default=SIM,
                        help="'navhd_sim' or 'package.module:function' returning a vector env")


def run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    if args.episodes < 1:
        print("navhd eval: --episodes must be >= 1", file=sys.stderr)
        return 2
    if args.early_exit != "none" and not args.firmware:
        print("navhd eval: --early-exit is for --firmware (the float policy sums every "
              "dimension)", file=sys.stderr)
        return 2
    if args.policy is not None:
        if args.firmware:
            print("navhd eval: --firmware runs a --model, not a baseline", file=sys.stderr)
            return 2
        return run_baseline(args)
    if args.firmware:
        return run_firmware(args)
    try:
        policy = Policy.from_checkpoint(args.model)
    except CheckpointError as exc:
        print(f"navhd eval: {exc}", file=sys.stderr)
        return 2
    try:
        env = make_vector_env(args.episodes, args.seed, env=args.env, profile=args.profile,
                              layout=sim_layout_from(policy, args.env))
    except (KeyError, ValueError) as exc:  # unknown profile or env spec, bad layout
        print(f"navhd eval: {exc}", file=sys.stderr)
        return 2
    width = env.single_observation_space.shape[0]
    if width != policy.num_sensors:
        print(f"navhd eval: the model reads {policy.num_sensors} sensors, the env has {width}",
              file=sys.stderr)
        return 2
    stats = evaluate(lambda obs: policy.act(obs)[0], env, args.episodes, seed=args.seed,
                     history=policy.history)
    env.close()
    print(json.dumps({"model": policy.model_name, "checkpoint": str(args.model),
                      "profile": args.profile, "seed": args.seed, **stats}))
    return 0


def run_baseline(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from navhd_bringup.cli.envs import make_demonstrator

    try:
        env = make_vector_env(args.episodes, args.seed, env=args.env, profile=args.profile)
    except (KeyError, ValueError) as exc:
        print(f"navhd eval: {exc}", file=sys.stderr)
        return 2
    extra = {}
    if args.policy == "oracle":
        from navhd_sim.oracle import Oracle

        try:
            oracle = Oracle(env, horizon=args.oracle_horizon, samples=args.oracle_samples,
                            aggregate=args.oracle_aggregate, seed=args.seed)
        except ValueError as exc:
            print(f"navhd eval: {exc}", file=sys.stderr)
            return 2
        act = oracle.act_batch
        extra = {"oracle": {"horizon": args.oracle_horizon, "samples": args.oracle_samples,
                            "aggregate": args.oracle_aggregate}}
    elif args.policy == "random":
        rng = np.random.default_rng(args.seed)
        k = env.single_action_space.n

        def act(obs):
            return rng.integers(0, k, size=len(obs))
    else:
        act = make_demonstrator(args.env).act_batch
    t0 = time.perf_counter()
    stats = evaluate(act, env, args.episodes, seed=args.seed)
    wall = time.perf_counter() - t0
    env.close()
    if args.policy == "oracle":  # its cost; the other baselines' output stays deterministic
        # per env step, all episodes' worlds stepped (and planned for) together, env included
        per_step_ms = 1000.0 * wall / max(stats["length_mean"] * stats["episodes"], 1.0)
        extra.update(wall_s=round(wall, 3), wall_ms_per_step=round(per_step_ms, 4))
    print(json.dumps({"model": args.policy, "checkpoint": None, "profile": args.profile,
                      "seed": args.seed, **stats, **extra}))
    return 0


def run_firmware(args: argparse.Namespace) -> int:
    """The checkpoint's episodes with the firmware in the loop, the float policy's JSON fields
    plus what the loop measured (agreement with the float policy, integer reference mismatches,
    fail-safe stops, round-trip latency)."""
    from navhd.learn.evaluate import summarize
    from navhd_bringup.experiments.hil import FirmwareLoop, FirmwareLoopError, firmware_checkpoint

    if args.env != SIM:
        print("navhd eval: --firmware runs in the built-in simulator only", file=sys.stderr)
        return 2
    try:
        firmware_checkpoint(args.model)  # refuses a non-NavHD or corrupt checkpoint, no QEMU yet
        with FirmwareLoop(early_exit=args.early_exit) as hil:
            result = hil.run(args.model, args.profile, args.episodes, args.seed)
    except (CheckpointError, ValueError, FirmwareLoopError) as exc:
        print(f"navhd eval: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"model": "navhd", "checkpoint": str(args.model), "policy": "firmware",
                      "early_exit": args.early_exit, "profile": args.profile, "seed": args.seed,
                      **summarize(result.episodes),
                      "agreement_with_float": result.agreement,
                      "reference_mismatches": result.reference_mismatches,
                      "failsafe_stops": result.failsafe_stops,
                      "latency_p50_ms": result.latency_p50_ms}))
    return 0
