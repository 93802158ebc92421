"""The CSV files an experiment writes under results/<experiment>/ and the report reads.

Every file has a header row with exactly these columns, in this order. One row per thing named.
Keys shared by all: `experiment` (the spec's name), `run` (the run's id inside it, e.g.
"navhd-s0" or "navhd-d108-s0"), `model` (a navhd.models name), `seed` (the training seed),
`sensors` (the number of sonars the model reads).
"""
from __future__ import annotations

from pathlib import Path

RESULTS_DIR = Path("results")
"""Relative to the repository root."""

# Test episodes are drawn from seeds no training or validation run uses: training envs use the
# run's seed (+7919 per resume), the in-training evaluation `seed + 10_000`; the final test
# episodes of training seed s use TEST_SEED_BASE + s, the same for every model (paired episodes).
TEST_SEED_BASE = 500_000

RUN_KEYS = ["experiment", "run", "model", "seed", "sensors"]

CURVES = "curves.csv"
"""DQN learning curves: one row per in-training evaluation of a run (every `eval_every`
episodes, `eval_episodes` greedy trials on validation seeds)."""
CURVES_COLUMNS = RUN_KEYS + [
    "profile", "episode", "env_steps", "updates", "wall_s", "eval_reward_mean", "eval_reward_std",
    "eval_distance_mean", "eval_distance_std", "eval_collisions", "epsilon",
]

EPISODES = "episodes.csv"
"""Test episodes of a run's final policy (rule: the last checkpoint, fixed before any test
episode is seen): one row per episode. `policy` is "float" (the torch model) or "firmware" (the
quantized model in the firmware image under QEMU, hardware-in-the-loop). `train_profile` is the
profile trained in, `eval_profile` the one tested in (`field` = zero-shot)."""
EPISODES_COLUMNS = RUN_KEYS + [
    "train_episodes", "train_profile", "eval_profile", "policy", "eval_seed", "episode",
    "reward", "distance", "collision", "length",
]

IMITATION = "imitation.csv"
"""Imitation runs (Fig. 5a): one row per run, accuracy on the held-out 20 % of the dataset."""
IMITATION_COLUMNS = RUN_KEYS + [
    "dataset", "pairs", "epochs", "train_acc", "val_acc", "test_acc", "wall_s",
]

FIRMWARE = "firmware.csv"
"""Table IV: one row per model, measured by bench/bench_firmware.py."""
FIRMWARE_COLUMNS = [
    "model", "flash_bytes", "ram_bytes", "stack_bytes", "instructions", "cycles", "energy_uj",
    "paper_memory_kb", "paper_cycles_k", "paper_energy_mj",
]

RUNS = "runs.csv"
"""Bookkeeping: one row per run and stage, rewritten as the grid goes (the wall time of each)."""
RUNS_COLUMNS = ["experiment", "run", "stage", "status", "wall_s", "command"]
