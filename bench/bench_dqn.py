"""Env steps/s and gradient updates/s of navhd's Double DQN against Stable-Baselines3's DQN.

Both train the same network (a NavHD module, n=256, d=8, k=4, wrapped as an SB3 Q-network) on
the same environment (navhd_sim.VectorMicrobotEnv, nominal profile; SB3 sees it through a thin
VecEnv adapter) with the same settings: num_envs, batch size 64, one gradient step per vector
step (train_freq=1, gradient_steps=1), learning_starts 1000, Adam lr 1e-3, buffer 100k,
epsilon 1.0 -> 0.1. One thread each, in this one process, runs interleaved per round (so load
from other processes hits both alike); the median round is reported, by wall clock and by
process CPU time (the latter is less disturbed when other processes share the cores).

Measured:
- training throughput: env steps/s and gradient updates/s of a whole training run segment
  (acting, stepping, replay insert, updates);
- update cost alone: gradient updates/s of `trainer.update()` vs SB3's `model.train()` on a
  filled buffer.
Note: SB3's DQN is not Double DQN (its target takes one fewer forward pass); ours is.

Target (issue 3): at least 3x SB3's env steps/s at equal settings. Writes bench/results/dqn.json.
Where the time goes: `per_vector_step_us` puts the simulator's own step (paid by both sides
alike, measured alone in this run) beside each learner's whole vector step; SB3's time over the
sim's is the ratio a learner with free acting and updates would reach.

    .venv/bin/python bench/bench_dqn.py [--steps 20000] [--rounds 3] [--num-envs 1 8]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from navhd_sim import VectorMicrobotEnv
from stable_baselines3 import DQN
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork

from navhd.learn.dqn import DQNConfig, DQNTrainer, train_loop
from navhd.models import build

RESULTS = Path(__file__).resolve().parent / "results" / "dqn.json"
BATCH, LEARNING_STARTS, BUFFER, LR = 64, 1000, 100_000, 1e-3


class NavHDQNetwork(QNetwork):
    """SB3's Q-network with our NavHD module as the whole network (identity features)."""

    def __init__(self, observation_space, action_space, features_extractor, features_dim,
                 net_arch=None, activation_fn=torch.nn.ReLU, normalize_images=True):
        super().__init__(observation_space, action_space, features_extractor, features_dim,
                         net_arch=[], activation_fn=activation_fn,
                         normalize_images=normalize_images)
        self.q_net = build("navhd", n=256, d=features_dim, k=int(action_space.n))


class NavHDDQNPolicy(DQNPolicy):
    def make_q_net(self) -> QNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return NavHDQNetwork(**net_args).to(self.device)


class SB3VectorAdapter(VecEnv):
    """VectorMicrobotEnv as an SB3 VecEnv: SB3 wants a done env reset within the same step and
    its last observation in info["terminal_observation"]; the sim resets on the next step."""

    def __init__(self, env: VectorMicrobotEnv) -> None:
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions = None

    def reset(self):
        obs, _ = self.env.reset(seed=self._seeds[0] if self._seeds else None)
        self._reset_seeds()
        return obs

    def step_async(self, actions) -> None:
        self._actions = np.asarray(actions, dtype=np.int64)

    def step_wait(self):
        obs, rewards, terminated, truncated, _ = self.env.step(self._actions)
        done = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        if done.any():
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            new_obs, _ = self.env.reset(options={"reset_mask": done})
            obs = obs.copy()
            obs[done] = new_obs[done]
        return obs, rewards.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * self.num_envs

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


def ours_training(num_envs: int, steps: int, seed: int) -> dict[str, float]:
    torch.manual_seed(seed)
    cfg = DQNConfig(num_envs=num_envs, batch_size=BATCH, learning_starts=LEARNING_STARTS,
                    buffer_size=BUFFER, lr=LR, train_freq=1, gradient_steps=1)
    trainer = DQNTrainer(build("navhd", n=256, d=8, k=4), cfg, seed=seed)
    env = VectorMicrobotEnv(num_envs, seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    train_loop(trainer, env, episodes=10**9, seed=seed, max_env_steps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return _rates(trainer.env_steps, trainer.updates, wall, cpu)


def _rates(env_steps: int, updates: int, wall: float, cpu: float) -> dict[str, float]:
    return {"env_steps_per_s": env_steps / wall, "updates_per_s": updates / wall,
            "env_steps_per_cpu_s": env_steps / cpu, "updates_per_cpu_s": updates / cpu,
            "env_steps": env_steps, "updates": updates, "wall_s": wall, "cpu_s": cpu}


def sim_step_us(num_envs: int, steps: int, seed: int) -> float:
    """The simulator's own cost per vector step (random actions, autoreset), which both
    learners pay: with it, SB3's time per vector step bounds the ratio any learner can reach."""
    env = VectorMicrobotEnv(num_envs, seed=seed)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 4, size=(steps, num_envs))
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return (time.perf_counter() - t0) / steps * 1e6


def sb3_model(num_envs: int, seed: int) -> DQN:
    torch.manual_seed(seed)
    env = SB3VectorAdapter(VectorMicrobotEnv(num_envs, seed=seed))
    return DQN(NavHDDQNPolicy, env, learning_rate=LR, buffer_size=BUFFER,
               learning_starts=LEARNING_STARTS, batch_size=BATCH, gamma=0.99, train_freq=1,
               gradient_steps=1, target_update_interval=50 * num_envs,
               exploration_fraction=0.5, exploration_initial_eps=1.0,
               exploration_final_eps=0.1, max_grad_norm=10.0, seed=seed, device="cpu",
               verbose=0)


def sb3_training(num_envs: int, steps: int, seed: int) -> dict[str, float]:
    model = sb3_model(num_envs, seed)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return _rates(model.num_timesteps, model._n_updates, wall, cpu)


def ours_update_rate(n_updates: int, seed: int) -> float:
    torch.manual_seed(seed)
    trainer = DQNTrainer(build("navhd", n=256, d=8, k=4),
                         DQNConfig(batch_size=BATCH, buffer_size=BUFFER, lr=LR), seed=seed)
    env = VectorMicrobotEnv(8, seed=seed)
    train_loop(trainer, env, episodes=10**9, seed=seed, max_env_steps=5000)  # fill, no updates
    trainer.update()
    t0 = time.perf_counter()
    for _ in range(n_updates):
        trainer.update()
    return n_updates / (time.perf_counter() - t0)


def sb3_update_rate(n_updates: int, seed: int) -> float:
    model = sb3_model(8, seed)
    model.learning_starts = 10**9  # collect only
    model.learn(total_timesteps=5000)
    model.train(gradient_steps=1, batch_size=BATCH)
    t0 = time.perf_counter()
    model.train(gradient_steps=n_updates, batch_size=BATCH)
    return n_updates / (time.perf_counter() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per training run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 8])
    parser.add_argument("--updates", type=int, default=2000, help="updates in the update bench")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results: dict = {"settings": {
        "network": "navhd n=256 d=8 k=4", "batch_size": BATCH, "train_freq": 1,
        "gradient_steps": 1, "learning_starts": LEARNING_STARTS, "buffer_size": BUFFER,
        "lr": LR, "steps_per_run": args.steps, "rounds": args.rounds, "torch_threads": 1,
    }, "training": {}, "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                   "torch": torch.__version__}}
    for num_envs in args.num_envs:
        ours, sb3 = [], []
        for r in range(args.rounds):
            ours.append(ours_training(num_envs, args.steps, seed=r))
            sb3.append(sb3_training(num_envs, args.steps, seed=r))
        med: dict = {name: {k: statistics.median(run[k] for run in runs) for k in runs[0]}
               for name, runs in (("navhd", ours), ("sb3", sb3))}
        med["env_steps_ratio"] = med["navhd"]["env_steps_per_s"] / med["sb3"]["env_steps_per_s"]
        med["updates_ratio"] = med["navhd"]["updates_per_s"] / med["sb3"]["updates_per_s"]
        med["env_steps_ratio_cpu"] = (med["navhd"]["env_steps_per_cpu_s"]
                                      / med["sb3"]["env_steps_per_cpu_s"])
        med["round_ratios"] = [o["env_steps_per_s"] / b["env_steps_per_s"]
                               for o, b in zip(ours, sb3, strict=True)]
        sim_us = statistics.median(sim_step_us(num_envs, 2000, seed=r) for r in range(args.rounds))
        sb3_us = num_envs / med["sb3"]["env_steps_per_s"] * 1e6
        med["per_vector_step_us"] = {
            "sim": sim_us, "navhd": num_envs / med["navhd"]["env_steps_per_s"] * 1e6,
            "sb3": sb3_us, "ratio_bound_if_learner_free": sb3_us / sim_us}
        results["training"][f"num_envs={num_envs}"] = med
        print(f"num_envs={num_envs}: navhd {med['navhd']['env_steps_per_s']:.0f} env steps/s, "
              f"{med['navhd']['updates_per_s']:.0f} updates/s; SB3 "
              f"{med['sb3']['env_steps_per_s']:.0f} env steps/s, "
              f"{med['sb3']['updates_per_s']:.0f} updates/s; ratio "
              f"{med['env_steps_ratio']:.2f}x env steps, {med['updates_ratio']:.2f}x updates "
              f"(CPU-time ratio {med['env_steps_ratio_cpu']:.2f}x); per vector step: sim "
              f"{sim_us:.0f} us, navhd {med['per_vector_step_us']['navhd']:.0f} us, SB3 "
              f"{sb3_us:.0f} us")
    ours_u = statistics.median(ours_update_rate(args.updates, r) for r in range(args.rounds))
    sb3_u = statistics.median(sb3_update_rate(args.updates, r) for r in range(args.rounds))
    results["update_only"] = {"navhd_updates_per_s": ours_u, "sb3_updates_per_s": sb3_u,
                              "ratio": ours_u / sb3_u}
    print(f"update only: navhd {ours_u:.0f}/s, SB3 {sb3_u:.0f}/s, ratio {ours_u / sb3_u:.2f}x")
    target = min(v["env_steps_ratio"] for v in results["training"].values())
    results["target"] = {"env_steps_ratio_min": target, "wanted": 3.0, "met": target >= 3.0}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2))
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
