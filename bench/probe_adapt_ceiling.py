"""How far can adapting C alone (B and b as shipped) take the shipped policy toward the oracle in
the field profile? An offline ceiling for on-board imitation learning (issue 16 part 2).

The shipped float policy drives 8 field worlds (seed 2000: disjoint from adapt_hil's learning
worlds, 1000 + s, and its test episodes, 123 + s) for `--steps` vector steps; at every frame the
full-state oracle's action on the same state (navhd_sim.oracle, the teacher adapt_hil's
`--teacher oracle` sends) is recorded beside the policy's h. C is then fitted by batch
cross-entropy to the oracle's labels on the first 80% of the frames (Adam, from the shipped C),
its agreement with the oracle measured on the last 20%, and the refitted policy driven, in
float, on adapt_hil's 30 test episodes (10 per seed 123, 124, 125) beside the shipped one.

It answers what the on-board rule cannot be blamed for: if no C fits the oracle from these
features, or a fitted C drives no better, no on-board update of C can either.

    python bench/probe_adapt_ceiling.py [--steps 3000] [--out results/adapt/c_ceiling_oracle.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "models" / "navhd_dqn" / "model.pt"
WORLDS, WORLD_SEED = 8, 2000
TEST_SEEDS, TEST_EPISODES = (123, 124, 125), 10  # adapt_hil's (eval seed 123 + s, 10 trials)
TRAIN_SHARE = 0.8


def frames(model, steps: int) -> tuple[torch.Tensor, np.ndarray, np.ndarray]:
    """h, the oracle's action and the policy's action at every frame of the policy's driving."""
    from navhd_sim.oracle import Oracle
    from navhd_sim.vector_env import VectorMicrobotEnv

    env = VectorMicrobotEnv(WORLDS, profile="field", seed=WORLD_SEED)
    oracle = Oracle(env, seed=WORLD_SEED)
    obs, _ = env.reset(seed=WORLD_SEED)
    hs, teacher, policy = [], [], []
    t0 = time.perf_counter()
    try:
        for t in range(steps):
            with torch.no_grad():
                h = model.encode(torch.as_tensor(obs, dtype=torch.float32))
            action = (h @ model.C.T).argmax(1).numpy()
            hs.append(h)
            teacher.append(oracle.act_batch(obs))
            policy.append(action)
            obs, *_ = env.step(action)
            if (t + 1) % 500 == 0:
                print(f"probe_adapt_ceiling: {t + 1}/{steps} steps, "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
    finally:
        env.close()
    return torch.cat(hs), np.concatenate(teacher), np.concatenate(policy)


def fit_c(model, h: torch.Tensor, labels: np.ndarray, iters: int) -> torch.Tensor:
    """C fitted by cross-entropy to `labels`, from the shipped C (B and b untouched)."""
    c = model.C.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([c], lr=1e-2)
    y = torch.as_tensor(labels)
    for _ in range(iters):
        loss = torch.nn.functional.cross_entropy(h @ c.T, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return c.detach()


def drive(model, c: torch.Tensor, episodes: int = TEST_EPISODES) -> list[float]:
    """adapt_hil's test episodes (one env each), acted in float with the readout `c`."""
    from navhd_sim.vector_env import VectorMicrobotEnv

    from navhd.learn.evaluate import run_episodes

    out: list[float] = []
    for seed in TEST_SEEDS:
        env = VectorMicrobotEnv(episodes, profile="field", seed=seed)

        def act(obs: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                h = model.encode(torch.as_tensor(obs, dtype=torch.float32))
            return (h @ c.T).argmax(1).numpy()

        try:
            out += [s.distance for s in run_episodes(act, env, episodes, seed)]
        finally:
            env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from navhd_bringup.experiments.stats import bootstrap_ci

    from navhd.checkpoint import load_checkpoint

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=3000, help="vector steps of 8 worlds")
    p.add_argument("--fit-iters", type=int, default=2000)
    p.add_argument("--test-episodes", type=int, default=TEST_EPISODES, help="per test seed")
    p.add_argument("--model", type=Path, default=MODEL)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    torch.manual_seed(0)
    model = load_checkpoint(a.model).build_model()
    model.eval()
    h, teacher, policy = frames(model, a.steps)
    cut = int(TRAIN_SHARE * len(teacher))
    c = fit_c(model, h[:cut], teacher[:cut], a.fit_iters)
    with torch.no_grad():
        fitted = (h @ c.T).argmax(1).numpy()
    shipped = drive(model, model.C.detach(), a.test_episodes)
    refitted = drive(model, c, a.test_episodes)
    gain = np.asarray(refitted) - np.asarray(shipped)
    result = {
        "model": str(a.model.resolve().relative_to(REPO)) if a.model.resolve().is_relative_to(REPO)
        else str(a.model), "steps": a.steps, "worlds": WORLDS, "frames": len(teacher),
        "fit_iters": a.fit_iters,
        "oracle_action_shares": (np.bincount(teacher, minlength=4) / len(teacher)).tolist(),
        "shipped_agreement_train": float((policy[:cut] == teacher[:cut]).mean()),
        "shipped_agreement_heldout": float((policy[cut:] == teacher[cut:]).mean()),
        "refitted_agreement_train": float((fitted[:cut] == teacher[:cut]).mean()),
        "refitted_agreement_heldout": float((fitted[cut:] == teacher[cut:]).mean()),
        "test_seeds": list(TEST_SEEDS), "test_episodes_per_seed": a.test_episodes,
        "shipped_distance_mean": float(np.mean(shipped)),
        "refitted_distance_mean": float(np.mean(refitted)),
        "paired_gain_mean": float(gain.mean()), "paired_gain_ci": list(bootstrap_ci(gain)),
        "shipped": shipped, "refitted": refitted,
    }
    print(json.dumps({k: v for k, v in result.items() if k not in ("shipped", "refitted")}))
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
