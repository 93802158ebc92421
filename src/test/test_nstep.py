"""n-step returns: the accumulator against hand-computed chains and a plain reference, both
update paths on n-step rows, the trainer's wiring, and a resume with windows pending."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from torch.nn import functional as F
from toy_env import make_vector

from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer, double_dqn_targets, train_loop
from navhd.learn.envs import VectorStepper
from navhd.learn.nstep import NStepAccumulator
from navhd.learn.online import OnlineLearner
from navhd.models import build


def _push_chain(acc: NStepAccumulator, rewards: list[float], end: str | None = None) -> list:
    """Env 0 steps through states 0, 1, 2, ... (obs = [t]) with these rewards; the last step
    ends the episode by `end` ("terminated", "truncated" or None). Returns every output."""
    outs = []
    for t, r in enumerate(rewards):
        last = t == len(rewards) - 1
        out = acc.push(np.array([0]), np.array([[t]], np.float32), np.array([t]),
                       np.array([r], np.float32), np.array([[t + 1]], np.float32),
                       np.array([last and end == "terminated"]),
                       np.array([last and end == "truncated"]))
        outs.extend(zip(out.obs[:, 0].tolist(), out.rewards.tolist(), out.next_obs[:, 0].tolist(),
                        out.terminated.tolist(), out.steps.tolist(), strict=True))
    return outs  # (s_t, R, s_{t+m}, terminated, m)


def test_full_windows_sum_n_discounted_rewards() -> None:
    acc = NStepAccumulator(1, 1, n=3, gamma=0.5)
    # R_t = r_t + r_{t+1} / 2 + r_{t+2} / 4 with r = 1, 2, 3, 4, 5
    assert _push_chain(acc, [1, 2, 3, 4, 5]) == [
        (0, 1 + 1 + 0.75, 3, False, 3), (1, 2 + 1.5 + 1, 4, False, 3),
        (2, 3 + 2 + 1.25, 5, False, 3)]
    assert acc.pending() == 2  # s_3 and s_4 wait for more steps


def test_termination_inside_the_window_cuts_the_returns_and_does_not_bootstrap() -> None:
    acc = NStepAccumulator(1, 1, n=3, gamma=0.5)
    assert _push_chain(acc, [1, 2], end="terminated") == [
        (0, 1 + 1, 2, True, 2), (1, 2, 2, True, 1)]
    assert acc.pending() == 0
    # a later episode of the same env starts an empty window
    assert _push_chain(acc, [4, 8, 16])[0] == (0, 4 + 4 + 4, 3, False, 3)


def test_truncation_inside_the_window_bootstraps_from_the_last_next_obs() -> None:
    acc = NStepAccumulator(1, 1, n=4, gamma=0.5)
    assert _push_chain(acc, [1, 2, 3], end="truncated") == [
        (0, 1 + 1 + 0.75, 3, False, 3), (1, 2 + 1.5, 3, False, 2), (2, 3, 3, False, 1)]


def test_flush_empties_pending_windows_as_truncated() -> None:
    acc = NStepAccumulator(1, 1, n=3, gamma=0.5)
    _push_chain(acc, [1, 2, 3, 4])
    out = acc.flush()
    assert list(zip(out.obs[:, 0].tolist(), out.rewards.tolist(), out.next_obs[:, 0].tolist(),
                    out.terminated.tolist(), out.steps.tolist(), strict=True)) == [
        (2, 3 + 2, 4, False, 2), (3, 4, 4, False, 1)]
    assert acc.pending() == 0 and len(acc.flush().actions) == 0


def _reference(stream: list[tuple], n: int, gamma: float) -> list[tuple]:
    """The definition, one env, one transition at a time: (s, a, R, s_m, terminated, m)."""
    out, window = [], []
    for tr in stream:
        window.append(tr)
        obs, action, reward, next_obs, terminated, truncated = tr
        end = terminated or truncated
        if end or len(window) == n:
            for j in range(len(window) if end else 1):
                rest = window[j:]
                ret = sum(gamma ** i * w[2] for i, w in enumerate(rest))
                out.append((window[j][0], window[j][1], ret, next_obs, terminated, len(rest)))
            window = [] if end else window[1:]
    return out


def test_several_envs_ending_at_different_steps_match_the_reference() -> None:
    rng = np.random.default_rng(0)
    num_envs, n, gamma = 4, 3, 0.9
    acc = NStepAccumulator(num_envs, 2, n, gamma)
    streams: list[list[tuple]] = [[] for _ in range(num_envs)]
    got: list[list[tuple]] = [[] for _ in range(num_envs)]
    for t in range(200):
        # a random subset of envs steps (NEXT_STEP autoreset leaves reset rows out)
        envs = np.flatnonzero(rng.random(num_envs) < 0.8)
        obs = np.stack([envs / 10, np.full(len(envs), t / 1000)], axis=1).astype(np.float32)
        actions = rng.integers(0, 4, len(envs))
        rewards = rng.normal(size=len(envs)).astype(np.float32)
        next_obs = obs + np.float32(0.0005)
        ends = rng.random(len(envs))
        terminated, truncated = ends < 0.08, (ends >= 0.08) & (ends < 0.14)
        for row, e in enumerate(envs):
            streams[e].append((tuple(obs[row]), int(actions[row]), float(rewards[row]),
                               tuple(next_obs[row]), bool(terminated[row]),
                               bool(truncated[row])))
        out = acc.push(envs, obs, actions, rewards, next_obs, terminated, truncated)
        for i in range(len(out.actions)):
            e = int(round(out.obs[i, 0] * 10))
            got[e].append((tuple(out.obs[i]), int(out.actions[i]), float(out.rewards[i]),
                           tuple(out.next_obs[i]), bool(out.terminated[i]), int(out.steps[i])))
    for e in range(num_envs):
        want = _reference(streams[e], n, gamma)
        assert len(got[e]) == len(want) > 20
        assert {m for *_, m in want} == {1, 2, 3}  # every window length occurred
        for g, w in zip(got[e], want, strict=True):
            assert g[:2] == w[:2] and g[3:] == w[3:]
            assert g[2] == pytest.approx(w[2], rel=1e-6)


def test_repeated_envs_in_one_call_are_refused() -> None:
    acc = NStepAccumulator(2, 1, n=2, gamma=0.5)
    one = np.zeros((2, 1), np.float32)
    with pytest.raises(ValueError, match="repeats"):
        acc.push(np.array([1, 1]), one, np.zeros(2), np.zeros(2), one, np.zeros(2, bool),
                 np.zeros(2, bool))


def _random_batch(rng: np.random.Generator, size: int, d: int = 8) -> TransitionArrays:
    return TransitionArrays(
        rng.random((size, d), dtype=np.float32), rng.integers(0, 4, size),
        rng.normal(size=size).astype(np.float32), rng.random((size, d), dtype=np.float32),
        rng.random(size) < 0.1, rng.random(size) < 0.1)


def test_one_step_gives_back_the_transitions_as_they_came() -> None:
    batch = _random_batch(np.random.default_rng(1), 6)
    out = NStepAccumulator(6, 8, n=1, gamma=0.99).push(np.arange(6), *batch)
    for name in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(out, name), getattr(batch, name), err_msg=name)
    assert out.steps.tolist() == [1] * 6
    # and the trainer at n_step = 1 stores them unchanged, as before n-step returns
    trainer = DQNTrainer(build("navhd", n=16), DQNConfig(buffer_size=10), seed=0)
    trainer.observe(batch, envs=np.arange(6))
    replay = trainer.replay
    np.testing.assert_array_equal(replay.obs[:6].numpy(), batch.obs)
    np.testing.assert_array_equal(replay.rewards[:6].numpy(), batch.rewards)
    np.testing.assert_array_equal(replay.dones[:6].numpy(), batch.terminated)
    assert replay.steps[:6].tolist() == [1.0] * 6 and trainer.nstep is None


def _toy_trainer(fast: bool = True, **config) -> DQNTrainer:
    torch.manual_seed(0)
    settings = {"n_step": 3, "num_envs": 4, "batch_size": 64, "fast_navhd": fast,
                "learning_starts": 10**9, **config}
    return DQNTrainer(build("navhd", n=64), DQNConfig(**settings), seed=0)


def _rows(trainer: DQNTrainer) -> list[tuple]:
    """The replay's rows as (s, a, R, s_m, terminated, m), sorted."""
    replay, n = trainer.replay, len(trainer.replay)
    return sorted(zip(map(tuple, replay.obs[:n].numpy()), replay.actions[:n].tolist(),
                      replay.rewards[:n].tolist(), map(tuple, replay.next_obs[:n].numpy()),
                      (replay.dones[:n] > 0).tolist(), replay.steps[:n].int().tolist(),
                      strict=True))


def test_train_loop_stores_each_envs_n_step_transitions() -> None:
    # the same env seed and the same random actions, stepped by hand: the reference's input
    gamma, limit = 0.9, 1200
    streams: list[list[tuple]] = [[] for _ in range(4)]
    stepper = VectorStepper(make_vector(4, 7), seed=7)
    rng = np.random.default_rng(0)
    seen = 0
    while seen < limit:  # train_loop's own stop: env_steps counts the valid rows
        result = stepper.step(rng.integers(0, 4, 4))
        tr = result.transitions
        for row, e in enumerate(np.flatnonzero(result.valid)):
            streams[e].append((tuple(tr.obs[row]), int(tr.actions[row]), float(tr.rewards[row]),
                               tuple(tr.next_obs[row]), bool(tr.terminated[row]),
                               bool(tr.truncated[row])))
        seen += len(tr.actions)
    want = sorted(t for s in streams for t in _reference(s, 3, gamma))

    trainer = _toy_trainer(gamma=gamma)
    actions = np.random.default_rng(0)
    trainer.act = lambda obs, epsilon=None: actions.integers(0, 4, len(obs))  # type: ignore
    train_loop(trainer, make_vector(4, 7), episodes=10**6, seed=7, max_env_steps=limit)
    got = _rows(trainer)
    assert trainer.env_steps == seen and len(got) == len(want)
    assert {g[-1] for g in got} == {1, 2, 3} and any(g[4] for g in got)
    for g, w in zip(got, want, strict=True):
        assert g[:2] == w[:2] and g[3:] == w[3:]
        assert g[2] == pytest.approx(w[2], rel=1e-6, abs=1e-5)
    # a new train_loop resets the envs: the windows still pending go in as truncated
    assert trainer.nstep is not None
    pending, n = trainer.nstep.pending(), len(trainer.replay)
    assert pending > 0
    trainer.new_streams(4)
    assert len(trainer.replay) == n + pending and trainer.nstep.pending() == 0


def _filled(fast: bool) -> DQNTrainer:
    # exploration only (eps stays 1), so both paths collect the very same replay
    trainer = _toy_trainer(fast=fast, target_update_interval=2, eps_min=1.0)
    with torch.no_grad():  # target differs from online, so Double DQN's choice matters, and
        trainer.target.C.mul_(-30.0)  # its values are large enough for the discount to matter
    train_loop(trainer, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=800)
    return trainer


def test_fast_and_autograd_paths_agree_on_n_step_targets() -> None:
    fast, slow = _filled(fast=True), _filled(fast=False)
    obs, actions, rewards, next_obs, dones, steps = fast.replay.sample_numpy(256)
    np.testing.assert_array_equal(slow.replay.sample_numpy(256)[0], obs)  # samplers in step
    assert set(steps.tolist()) == {1.0, 2.0, 3.0} and dones.any()
    discount = 0.99 ** steps
    t = torch.from_numpy
    targets = double_dqn_targets(slow.model, slow.target, t(rewards), t(next_obs), t(dones),
                                 t(discount))
    # equation (5) with gamma^m, written out with the models' own Q-values
    with torch.no_grad():
        best = slow.model(t(next_obs)).argmax(dim=1, keepdim=True)
        boot = slow.target(t(next_obs)).gather(1, best).squeeze(1).numpy()
    np.testing.assert_allclose(targets.numpy(), rewards + discount * (1 - dones) * boot,
                               rtol=1e-6, atol=1e-5)
    q = slow.model(t(obs)).gather(1, t(actions).unsqueeze(1)).squeeze(1)
    loss_t = F.huber_loss(q, targets, delta=1.0)
    loss, _ = fast._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, discount, 1.0)
    assert loss == pytest.approx(float(loss_t.detach()), rel=1e-5)
    one_step, _ = fast._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99, 1.0)
    # the per-row discount is what is used: gamma alone is far off
    assert abs(one_step - loss) > 1e3 * abs(loss - float(loss_t.detach()))
    # and through update(): same batches (same sampler seed), same steps
    for _ in range(3):
        assert fast.update()["loss"] == pytest.approx(slow.update()["loss"], rel=1e-4)
    for name in ("B", "b", "C"):
        assert torch.allclose(getattr(fast.model, name), getattr(slow.model, name), atol=1e-5)


def _drive(trainer: DQNTrainer, stepper: VectorStepper, steps: int) -> list[float]:
    """train_loop's body without its envs' restart: act, observe with env ids, update."""
    losses = []
    for _ in range(steps):
        result = stepper.step(trainer.act(stepper.obs))
        trainer.observe(result.transitions, validate=False, envs=np.flatnonzero(result.valid))
        trainer.episodes += len(result.finished)
        if len(trainer.replay) >= trainer.config.batch_size:
            losses.append(trainer.update()["loss"])
    return losses


def test_a_resumed_trainer_continues_its_pending_windows_exactly() -> None:
    def fresh() -> tuple[DQNTrainer, VectorStepper]:
        trainer = _toy_trainer(eps_decay=0.99)
        trainer.new_streams(4)
        return trainer, VectorStepper(make_vector(4, 5), seed=5)

    straight, stepper_a = fresh()
    want = _drive(straight, stepper_a, 400)

    first, stepper_b = fresh()
    losses = _drive(first, stepper_b, 200)
    assert first.nstep.pending() > 0, "the cut must fall with windows pending"
    buf = io.BytesIO()  # as a checkpoint stores it
    torch.save({"model": first.model.state_dict(), "trainer": first.state_dict()}, buf)
    buf.seek(0)
    saved = torch.load(buf, weights_only=True)
    resumed = _toy_trainer(eps_decay=0.99)
    resumed.model.load_state_dict(saved["model"])
    resumed.load_state_dict(saved["trainer"])
    losses += _drive(resumed, stepper_b, 200)  # the same envs go on

    assert losses == want
    n = len(straight.replay)
    assert len(resumed.replay) == n
    for name in ("obs", "next_obs", "actions", "rewards", "dones", "steps"):
        assert torch.equal(getattr(resumed.replay, name)[:n], getattr(straight.replay, name)[:n])
    np.testing.assert_array_equal(resumed.nstep.count, straight.nstep.count)
    for name in ("B", "b", "C"):
        assert torch.equal(getattr(resumed.model, name), getattr(straight.model, name))


def test_a_state_from_before_n_step_loads_as_one_step_with_nothing_pending() -> None:
    trainer = DQNTrainer(build("navhd", n=16), DQNConfig(buffer_size=10), seed=0)
    trainer.observe(_random_batch(np.random.default_rng(2), 4))
    state = trainer.state_dict()
    del state["nstep"], state["replay"]["steps"]
    old = DQNTrainer(build("navhd", n=16), DQNConfig(buffer_size=10), seed=0)
    old.replay.steps.fill_(7.0)
    old.load_state_dict(state)
    assert old.nstep is None and old.replay.steps[:4].tolist() == [1.0] * 4


def test_recorded_transitions_are_refused_under_n_step() -> None:
    trainer = _toy_trainer()
    with pytest.raises(ValueError, match="n_step=1"):
        trainer.observe(_random_batch(np.random.default_rng(3), 4))
    with pytest.raises(ValueError, match="1-step targets only"):
        OnlineLearner("/nonexistent-never-written", dqn=DQNConfig(n_step=3))
    with pytest.raises(ValueError, match="n_step must be >= 1"):
        DQNTrainer(build("navhd", n=16), DQNConfig(n_step=0))
