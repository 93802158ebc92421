"""Range frames from the simulator under a policy: what `navhd export` calibrates the fixed-point
model on and measures its agreement with the float one on (`navhd.export.exporter.FrameSource`).
"""

from __future__ import annotations

import numpy as np
import torch

from navhd.layout import SensorLayout, normalize

from .env import MicrobotEnv


def simulated_ranges(model: torch.nn.Module, layout: dict | None, count: int, seed: int,
                     explore: float = 0.3) -> np.ndarray:
    """`count` REP 117 range frames [count, d] from seeded sim rollouts of the float policy."""
    env = MicrobotEnv(layout=SensorLayout.from_dict(layout) if layout else None)
    rng = np.random.default_rng(seed)
    max_range = env.layout.as_arrays()["max_range"]
    frames = []
    _, info = env.reset(seed=seed)
    episode = 0
    with torch.no_grad():
        while len(frames) < count:
            ranges = np.asarray(info["ranges_m"], dtype=np.float32)
            frames.append(ranges)
            if rng.random() < explore:
                action = int(rng.integers(0, 4))
            else:
                obs = torch.from_numpy(np.nan_to_num(normalize(ranges, max_range), nan=0.0))
                action = int(model(obs[None]).argmax(dim=1)[0])
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                episode += 1
                _, info = env.reset(seed=seed + episode)
    env.close()
    return np.stack(frames)
