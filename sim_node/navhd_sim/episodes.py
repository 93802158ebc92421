"""One simulator episode of a policy, drawn: the GIF of its frames and the PNG of its path.

`navhd render` is its command line. A policy is a callable obs -> action, or the name of one
the simulator can build by itself ('random', 'demonstrator').
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from navhd.demonstrator import ScriptedDemonstrator
from navhd.layout import SensorLayout

from .env import MicrobotEnv
from .profiles import SimConfig
from .render import draw_trajectory, what_was_hit


def make_policy(name: str, env) -> Callable[[np.ndarray], int]:
    """'random' (seeded from the env) or 'demonstrator'."""
    if name == "random":
        rng = np.random.default_rng(0)
        return lambda obs: int(rng.integers(0, 4))
    if name == "demonstrator":
        demo = ScriptedDemonstrator(env.layout)
        return lambda obs: demo.act(obs, normalized=True)
    raise ValueError(f"unknown policy {name!r}; choose 'random' or 'demonstrator'")


def render_episode(
    policy: Callable[[np.ndarray], int] | str,
    out_gif: str | Path | None,
    out_png: str | Path | None,
    seed: int = 0,
    profile: str | SimConfig = "nominal",
    max_steps: int = 500,
    layout: SensorLayout | None = None,
    frame_every: int = 1,
    **overrides: Any,
) -> dict:
    """Run one episode of `policy` (obs -> action, or 'random' / 'demonstrator') and draw it.

    Returns a summary: steps, return, distance, collision, out_of_bounds, truncated, the files.
    """
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    env = MicrobotEnv(profile, layout=layout, render_mode="rgb_array", **overrides)
    if isinstance(policy, str):
        policy = make_policy(policy, env)
    obs, info = env.reset(seed=seed)
    poses, chasers, frames = [info["pose"]], [env.chaser_positions], []
    if out_gif is not None:
        frames.append(env.render())
    total, terminated, truncated = 0.0, False, False
    for t in range(max_steps):
        obs, reward, terminated, truncated, info = env.step(int(policy(obs)))
        total += reward
        poses.append(info["pose"])
        chasers.append(env.chaser_positions)
        if out_gif is not None and (t % frame_every == 0 or terminated or truncated):
            frames.append(env.render())
        if terminated or truncated:
            break
    summary = {
        "seed": seed,
        "profile": env.config.name,
        "steps": info["steps"],
        "return": total,
        "distance_m": info["distance"],
        "collision": info["collision"],
        "out_of_bounds": info["out_of_bounds"],
        "truncated": bool(truncated),
    }
    if out_gif is not None:
        from PIL import Image

        out_gif = Path(out_gif)
        out_gif.parent.mkdir(parents=True, exist_ok=True)
        images = [Image.fromarray(f) for f in frames]
        duration_ms = int(1000 * env.dt * frame_every)
        images[0].save(out_gif, save_all=True, append_images=images[1:], duration=duration_ms,
                       loop=0)  # fmt: skip
        summary["gif"] = str(out_gif)
        summary["frames"] = len(images)
    if out_png is not None:
        title = (f"{env.config.name}, seed {seed}: {summary['steps']} steps, "
                 f"{summary['distance_m']:.2f} m, return {total:.0f}")  # fmt: skip
        chaser_path = np.stack(chasers) if env.config.num_chasers else None
        hit = (what_was_hit(info["pose"], env.config, env.obstacles, env.chaser_positions)
               if info["collision"] else None)
        summary["hit"] = hit
        summary["png"] = str(
            draw_trajectory(np.array(poses), env.layout, env.config, out_png, chaser_path,
                            env.obstacles, info["ranges_m"], title, hit=hit)
        )  # fmt: skip
    env.close()
    return summary
