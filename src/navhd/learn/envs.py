"""How a learner gets and steps its environments.

`make_vector_env` builds the simulator's vector env (`navhd_sim.VectorMicrobotEnv`) or, for a
spec "package.module:function", whatever that function returns (a gymnasium vector env); the
tests use that to train on small envs of their own. `VectorStepper` hides gymnasium's two
autoreset modes and turns each vector step into valid transitions and finished-episode stats.
"""

from __future__ import annotations

import importlib
from typing import Any, NamedTuple, Protocol

import numpy as np

from navhd.learn.data import FrameStacker, TransitionArrays

SIM = "navhd_sim"


def _resolve(spec: str) -> Any:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
        return getattr(module, attr) if attr else module
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"env spec {spec!r}: {exc}") from None


def make_vector_env(
    num_envs: int, seed: int, *, env: str = SIM, profile: str = "nominal", layout: Any = None
) -> Any:
    """A gymnasium vector env of `num_envs` copies.

    Args:
        env: "navhd_sim" (the simulator) or "package.module:function"; the function is called as
            function(num_envs=, seed=, profile=, layout=).
        profile: the simulator's profile name (navhd_sim.profiles).
        layout: a navhd_sim SensorLayout, or None for the default.
    """
    if env == SIM:
        import navhd_sim

        return navhd_sim.VectorMicrobotEnv(num_envs, profile=profile, layout=layout, seed=seed)
    return _resolve(env)(num_envs=num_envs, seed=seed, profile=profile, layout=layout)


class Demonstrator(Protocol):
    """A scripted expert over a vector of envs: `act_batch(obs [E, d]) -> actions [E]`;
    `reset(rows=mask)` forgets per-env state (a turn in progress) when those envs start anew."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray: ...

    def reset(self, rows: np.ndarray | None = None) -> None: ...


class _SimDemonstrator:
    def __init__(self, layout: Any) -> None:
        from navhd_sim.demonstrator import ScriptedDemonstrator
        from navhd_sim.layout import default_layout

        self.demo = ScriptedDemonstrator(layout if layout is not None else default_layout())

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.demo.act_batch(obs, normalized=True)

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.demo.reset(rows)


def make_demonstrator(env: str = SIM, layout: Any = None) -> Demonstrator:
    """The scripted expert that records imitation data: navhd_sim's ScriptedDemonstrator, or
    the `demonstrator(layout)` function of a "package.module:function" env spec's module."""
    if env == SIM:
        return _SimDemonstrator(layout)
    return _resolve(env.partition(":")[0]).demonstrator(layout)


def sim_layout(sensors: int | None) -> Any:
    """The simulator's layout for `--sensors D` (None: the default 8-sensor layout)."""
    from navhd_sim import layout as sim_layout_mod

    if sensors is None:
        return sim_layout_mod.default_layout()
    return sim_layout_mod.ring_layout(sensors)


class EpisodeStats(NamedTuple):
    reward: float
    distance: float
    collision: bool
    length: int


class StepResult(NamedTuple):
    """What one vector step produced.

    valid [E]: rows that are real transitions (under NEXT_STEP autoreset the step after an
    episode's end only resets, and must not be learned from); transitions: the valid rows only;
    finished / finished_envs: stats of the episodes that ended and the envs they ended in.
    """

    valid: np.ndarray
    transitions: TransitionArrays
    finished: list[EpisodeStats]
    finished_envs: list[int]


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

    `info["distance"]` is read at an episode's last step as the distance travelled in it.
    """

    def __init__(self, env: Any, seed: int, history: int = 1) -> None:
        from gymnasium.vector import AutoresetMode

        self.env = env
        self.num_envs = env.num_envs
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.same_step = AutoresetMode(mode) == AutoresetMode.SAME_STEP
        if AutoresetMode(mode) == AutoresetMode.DISABLED:
            raise ValueError("VectorStepper needs an autoresetting vector env")
        self.stacker = FrameStacker(history)
        obs, _ = env.reset(seed=seed)
        self.obs = self.stacker.reset(np.asarray(obs, dtype=np.float32))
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
        return StepResult(valid, transitions, finished, ended)
