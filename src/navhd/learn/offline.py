"""Offline fits from recorded data, no simulator: imitation of (observation, action) pairs.

`fit_imitation` is what `learner_node` (algo imitation) runs on its bags: the core of
`navhd train --algo imitation --data ...` without the metrics, TensorBoard and simulator
evaluation the CLI adds around it (which share `new_imitation_model` with it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from navhd.checkpoint import save_checkpoint
from navhd.learn.files import load_imitation
from navhd.learn.imitation import ImitationConfig, ImitationTrainer
from navhd.models import Model, build


def new_imitation_model(
    model_name: str, d: int, seed: int, hyper: dict[str, Any] | None = None, k: int = 4
) -> Model:
    """A fresh registry model for `d` sensors and `k` actions, its initial weights seeded."""
    torch.manual_seed(seed)
    return build(model_name, d=d, k=k, **(hyper or {}))


def fit_imitation(
    paths: Sequence[str | Path],
    model_name: str,
    out_dir: str | Path,
    seed: int = 0,
    *,
    config: ImitationConfig | None = None,
    hyper: dict[str, Any] | None = None,
    layout: Any = None,
    on_epoch: Callable[[dict[str, float]], None] | None = None,
) -> Path:
    """Fit a fresh `model_name` to the pairs in `paths` and write `out_dir/model.pt`.

    Reads `.npz` files and rosbag2 recordings (`files.load_imitation`), trains with early
    stopping on a seeded split (`ImitationTrainer.fit`), and saves the best epoch's weights
    atomically, the fit's accuracies in `trainer_state["imitation"]` and the settings in
    `extra["config"]`. Blocks for the whole fit: a node runs it off its executor.

    Args:
        paths: `.npz` files and/or rosbag2 recordings of range + action topics.
        model_name: a registry model (navhd.models.MODELS).
        out_dir: the run folder; created if missing.
        seed: seeds the initial weights, the split and the minibatch order.
        config: the trainer's settings (defaults: Table III).
        hyper: model hyperparameters beyond d and k.
        layout: the sensor layout to store in the checkpoint (None: unknown).
        on_epoch: called with each epoch's losses and validation accuracy.
    Returns:
        The checkpoint's path.
    Raises:
        DataError: no data, or data that cannot be trained on.
        ValueError: too few pairs to split into train, validation and test.
    """
    config = config or ImitationConfig()
    data = load_imitation(paths)
    model = new_imitation_model(model_name, data.obs.shape[1], seed, hyper)
    result = ImitationTrainer(model, config, seed=seed).fit(data, on_epoch=on_epoch)
    settings = {
        "algo": "imitation",
        "model": model_name,
        "seed": seed,
        "data": [str(p) for p in paths],
        "trainer": config.to_dict(),
        "model_hyper": dict(hyper or {}),
        "pairs": len(data),
    }
    path = Path(out_dir) / "model.pt"
    save_checkpoint(
        path,
        model_name=model_name,
        hyper=model.hyper,
        layout=layout,
        model=model,
        trainer_state={"imitation": result},
        extra={"config": settings},
    )
    return path
