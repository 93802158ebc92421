"""Rollouts that make data: a demonstrator driving a vector env, recorded as imitation pairs."""

from __future__ import annotations

import numpy as np

from navhd.learn.data import ImitationData
from navhd.learn.envs import VectorStepper


def collect_demonstrations(
    vec_env, demonstrator, episodes: int, seed: int, history: int = 1
) -> ImitationData:
    """Run a demonstrator in a vector env and record (obs, action) pairs of `episodes` episodes.

    Args:
        vec_env: a gymnasium vector env.
        demonstrator: has `act_batch(obs [E, d]) -> actions [E]` (it sees the newest frame
            only) and, if it keeps per-episode state, `reset(rows=mask)`.
        history: frames per recorded observation (FrameStacker), for navhd-perm.
    """
    stepper = VectorStepper(vec_env, seed=seed, history=history)
    width = vec_env.single_observation_space.shape[0]
    reset = getattr(demonstrator, "reset", None)
    obs_parts, act_parts = [], []
    done = 0
    while done < episodes:
        obs = stepper.obs
        if reset is not None and stepper.fresh.any():
            reset(rows=stepper.fresh)
        actions = np.asarray(demonstrator.act_batch(obs[:, :width]), dtype=np.int64)
        step = stepper.step(actions)
        obs_parts.append(obs[step.valid])
        act_parts.append(actions[step.valid])
        done += len(step.finished)
    return ImitationData(np.concatenate(obs_parts), np.concatenate(act_parts))
