"""How a learner steps its environments: any gymnasium vector env, handed in by its caller.

The learners never build an environment themselves (the `navhd` command line builds the
simulator's, `navhd_bringup.cli.envs`; the tests build small ones of their own), so this package
does not depend on the simulator. `VectorStepper` hides gymnasium's two autoreset modes and turns
each vector step into valid transitions and finished-episode stats.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from navhd.frames import FrameStacker
from navhd.learn.data import TransitionArrays


class EpisodeStats(NamedTuple):
    reward: float
    distance: float
    collision: bool
    length: int


class StepResult(NamedTuple):
    """What one vector step produced.

    valid [E]: rows that are real transitions (under NEXT_STEP autoreset the step after an
    episode's end only resets, and must not be learned from); transitions: the valid rows only;
    finished / finished_envs: stats of the episodes that ended and the envs they ended in;
    progress: with `track_progress`, the metres travelled in each valid row's step (from
    info["distance"]), else None.
    """

    valid: np.ndarray
    transitions: TransitionArrays
    finished: list[EpisodeStats]
    finished_envs: list[int]
    progress: np.ndarray | None = None


def _info_at(info: dict, key: str, i: int, default: float = 0.0) -> float:
    if key not in info:
        return default
    mask = info.get("_" + key)
    if mask is not None and not mask[i]:
        return default
    return float(info[key][i])


class VectorStepper:
    """Steps a gymnasium vector env and keeps per-episode returns.

    Args:
        env: a gymnasium vector env (NEXT_STEP or SAME_STEP autoreset).
        seed: seeds the first reset.
        history: frames per observation (FrameStacker), 1 for every model but navhd-perm.
        track_progress: give each step's distance travelled in `StepResult.progress` (the env
            must report the episode's distance so far in info["distance"] at every step).

    `info["distance"]` is read at an episode's last step as the distance travelled in it.
    """

    def __init__(self, env: Any, seed: int, history: int = 1,
                 track_progress: bool = False) -> None:
        from gymnasium.vector import AutoresetMode

        self.env = env
        self.num_envs = env.num_envs
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.same_step = AutoresetMode(mode) == AutoresetMode.SAME_STEP
        if AutoresetMode(mode) == AutoresetMode.DISABLED:
            raise ValueError("VectorStepper needs an autoresetting vector env")
        self.stacker = FrameStacker(history)
        obs, info = env.reset(seed=seed)
        self.obs = self.stacker.reset(np.asarray(obs, dtype=np.float32))
        self.track_progress = track_progress
        if track_progress:  # the distance so far of each env's episode, before the next step
            self._distance = np.zeros(self.num_envs, dtype=np.float64)
            if "distance" in info:
                self._distance[:] = info["distance"]
        self.fresh = np.ones(self.num_envs, dtype=bool)  # rows of obs that start an episode
        self._resetting = np.zeros(self.num_envs, dtype=bool)
        self._ret = np.zeros(self.num_envs, dtype=np.float64)
        self._len = np.zeros(self.num_envs, dtype=np.int64)

    def step(self, actions: np.ndarray) -> StepResult:
        obs_before = self.obs
        raw_next, rewards, terminated, truncated, info = self.env.step(actions)
        raw_next = np.asarray(raw_next, dtype=np.float32)
        rewards = np.asarray(rewards, dtype=np.float32)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        done = terminated | truncated
        if self.same_step:
            valid = np.ones(self.num_envs, dtype=bool)
            true_next = raw_next.copy()
            final_info = info.get("final_info", {})
            if done.any():
                finals = np.stack(
                    [np.asarray(info["final_obs"][i], np.float32) for i in np.flatnonzero(done)]
                )
                true_next[done] = finals
            next_stacked = self.stacker.peek(true_next)
            self.obs = self.stacker.step(raw_next, reset_mask=done)
            self.fresh = done
            end_info = final_info
        else:
            valid = ~self._resetting
            self.fresh = self._resetting
            done &= valid
            next_stacked = self.stacker.step(raw_next, reset_mask=self._resetting)
            self.obs = next_stacked
            self._resetting = done
            end_info = info
        self._ret += np.where(valid, rewards, 0.0)
        self._len += valid
        finished = []
        ended = np.flatnonzero(done).tolist()
        for i in ended:
            finished.append(
                EpisodeStats(
                    reward=float(self._ret[i]),
                    distance=_info_at(end_info, "distance", i),
                    collision=bool(_info_at(end_info, "collision", i, float(terminated[i]))),
                    length=int(self._len[i]),
                )
            )
            self._ret[i], self._len[i] = 0.0, 0
        progress = self._progress(info, end_info, done, valid) if self.track_progress else None
        actions = np.asarray(actions, np.int64)
        if valid.all():  # the common step: no copies
            transitions = TransitionArrays(
                obs_before, actions, rewards, next_stacked, terminated, truncated
            )
        else:
            transitions = TransitionArrays(
                obs_before[valid],
                actions[valid],
                rewards[valid],
                next_stacked[valid],
                terminated[valid],
                truncated[valid],
            )
        return StepResult(valid, transitions, finished, ended, progress)

    def _progress(self, info: dict, end_info: dict, done: np.ndarray,
                  valid: np.ndarray) -> np.ndarray:
        """Metres travelled in this step by each valid row: the change of info["distance"]
        (at an episode's end under SAME_STEP autoreset, of the final info's)."""
        if "distance" not in info:
            raise ValueError("track_progress needs an env that reports info['distance']")
        now = np.asarray(info["distance"], np.float64)
        after = now.copy()
        for i in np.flatnonzero(done).tolist():
            after[i] = _info_at(end_info, "distance", i, after[i])
        progress = after - self._distance
        self._distance = now.copy()  # a reset row's is its new episode's (0)
        return progress[valid]
