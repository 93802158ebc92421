"""The closed-form NavHD update (navhd_fast) stays the autograd update through what a run does to
it: forward, loss, gradients, Adam's step, several updates, checkpoint and resume, a hot-swapped
model, a target sync, acting between updates; and it stays on public torch API."""
from __future__ import annotations

import ast
import copy
import io
import re
import tokenize
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from navhd.learn import navhd_fast
from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer, double_dqn_targets
from navhd.learn.navhd_fast import FastNavHDUpdate
from navhd.models import build


def _batch(seed: int = 0, size: int = 256) -> TransitionArrays:
    rng = np.random.default_rng(seed)
    return TransitionArrays(
        rng.random((size, 8), dtype=np.float32), rng.integers(0, 4, size),
        (rng.random(size, dtype=np.float32) - 0.5) * 300,  # errors beyond the Huber delta too
        rng.random((size, 8), dtype=np.float32), rng.random(size) < 0.2, np.zeros(size, bool))


def _trainer(fast: bool, **config) -> DQNTrainer:
    torch.manual_seed(0)
    settings = {"batch_size": 64, "fast_navhd": fast, "target_update_interval": 2, **config}
    trainer = DQNTrainer(build("navhd"), DQNConfig(**settings), seed=0)
    with torch.no_grad():  # target differs from online, so Double DQN's choice matters
        trainer.target.C.mul_(-1.5)
    trainer.observe(_batch())
    return trainer


def _round_trip(obj):
    buf = io.BytesIO()
    torch.save(obj, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


def _assert_same_training_state(a: DQNTrainer, b: DQNTrainer) -> None:
    for name in ("B", "b", "C"):
        pa, pb = getattr(a.model, name), getattr(b.model, name)
        assert torch.allclose(pa, pb, atol=1e-5), name
        sa, sb = a.optimizer.state[pa], b.optimizer.state[pb]
        assert float(sa["step"]) == float(sb["step"]), name
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.allclose(sa[key], sb[key], rtol=1e-4, atol=1e-7), (name, key)


def test_fast_loss_and_gradients_equal_autograd() -> None:
    fast, slow = _trainer(fast=True), _trainer(fast=False)
    obs, actions, rewards, next_obs, terminated, _ = _batch(seed=5, size=64)
    dones = terminated.astype(np.float32)
    loss, q_mean = fast._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones,
                                                gamma=0.99, delta=1.0)

    t = torch.from_numpy
    targets = double_dqn_targets(slow.model, slow.target, t(rewards), t(next_obs), t(dones), 0.99)
    q = slow.model(t(obs)).gather(1, t(actions).unsqueeze(1)).squeeze(1)
    loss_t = F.huber_loss(q, targets, delta=1.0)
    loss_t.backward()
    assert loss == pytest.approx(float(loss_t.detach()), rel=1e-5)
    assert q_mean == pytest.approx(float(q.detach().mean()), rel=1e-5, abs=1e-6)
    for name, grad in zip(("B", "b", "C"), fast._fast.gradients(), strict=True):
        want = getattr(slow.model, name).grad.numpy()
        np.testing.assert_allclose(grad, want, rtol=1e-4, atol=1e-6 * np.abs(want).max(),
                                   err_msg=name)


@pytest.mark.parametrize("hyper", [{}, {"lr": 3e-2, "betas": (0.8, 0.95), "eps": 1e-4}])
def test_fast_adam_step_equals_torch_adam(hyper: dict) -> None:
    """Several steps on the same gradients: parameters, moments and step counts as torch's."""
    torch.manual_seed(0)
    model = build("navhd")
    reference = copy.deepcopy(model)
    ours = FastNavHDUpdate(model, copy.deepcopy(model), torch.optim.Adam(
        model.parameters(), fused=True, **hyper))
    torch_adam = torch.optim.Adam(reference.parameters(), fused=True, **hyper)
    rng = np.random.default_rng(0)
    for _ in range(5):
        for name, grad in zip(("B", "b", "C"), ours.gradients(), strict=True):
            grad[...] = rng.standard_normal(grad.shape).astype(np.float32) * 0.1
            getattr(reference, name).grad = torch.from_numpy(grad.copy())
        ours.adam_step()
        torch_adam.step()
    for name in ("B", "b", "C"):
        p, q = getattr(model, name), getattr(reference, name)
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
        sp, sq = ours.optimizer.state[p], torch_adam.state[q]
        assert float(sp["step"]) == float(sq["step"]) == 5.0
        for key in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(sp[key], sq[key], rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("max_grad_norm", [10.0, 0.05])  # the latter clips every update
def test_fast_updates_equal_autograd_over_several_steps(max_grad_norm: float) -> None:
    fast, slow = (_trainer(fast=f, max_grad_norm=max_grad_norm) for f in (True, False))
    assert fast._fast is not None and slow._fast is None
    # five updates, two target syncs (interval 2) between them
    assert [fast.update()["loss"] for _ in range(5)] == pytest.approx(
        [slow.update()["loss"] for _ in range(5)], rel=1e-5)
    _assert_same_training_state(fast, slow)


def test_fast_update_resumed_from_a_checkpoint_continues_as_autograd() -> None:
    slow = _trainer(fast=False)
    for _ in range(6):
        slow.update()
    first = _trainer(fast=True)
    assert first._fast is not None
    for _ in range(3):
        first.update()
    saved = _round_trip({"model": first.model.state_dict(), "trainer": first.state_dict()})
    resumed = _trainer(fast=True)
    resumed.update()  # binds its buffers to the optimizer's state before the load replaces it
    resumed.model.load_state_dict(saved["model"])
    resumed.load_state_dict(saved["trainer"])
    for _ in range(3):
        resumed.update()
    _assert_same_training_state(resumed, slow)


def test_fast_update_keeps_the_models_own_parameters() -> None:
    trainer = _trainer(fast=True)
    params = list(trainer.model.parameters())
    storage = [p.data_ptr() for p in params]
    trainer.update()
    assert [id(p) for p in trainer.model.parameters()] == [id(p) for p in params]
    assert [p.data_ptr() for p in params] == storage  # updated in place, never re-pointed
    assert all(p is q for p, q in zip(trainer.optimizer.param_groups[0]["params"], params,
                                      strict=True))
    obs = np.random.default_rng(1).random((16, 8), dtype=np.float32)
    with torch.no_grad():
        want = trainer.model(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(trainer._fast.q_values(obs), want, rtol=1e-5, atol=1e-6)


def test_fast_acting_follows_a_hot_swapped_model() -> None:
    trainer = _trainer(fast=True)
    trainer.update()
    torch.manual_seed(7)
    other = build("navhd")
    trainer.model.load_state_dict(other.state_dict())
    obs = np.random.default_rng(2).random((64, 8), dtype=np.float32)
    with torch.no_grad():
        want = other(torch.from_numpy(obs)).argmax(dim=1).numpy()
    np.testing.assert_array_equal(trainer.act(obs, epsilon=0.0), want)


def test_fast_update_follows_parameters_moved_to_new_storage() -> None:
    """A tensor given new storage (what `Module.to` may do) is read and written there."""
    fast, slow = _trainer(fast=True), _trainer(fast=False)
    for trainer in (fast, slow):
        trainer.update()
        with torch.no_grad():
            for p in (*trainer.model.parameters(), *trainer.target.parameters()):
                p.set_(p.clone())
        trainer.update()
    _assert_same_training_state(fast, slow)


def test_fast_update_sees_the_target_sync() -> None:
    """The target weights are read afresh, so a sync and an outside write are both seen."""
    fast, slow = _trainer(fast=True), _trainer(fast=False)
    for trainer in (fast, slow):
        for _ in range(2):  # the second update syncs the target (interval 2)
            trainer.update()
        with torch.no_grad():
            trainer.target.b.add_(0.5)  # and an outside write to it must be seen as well
    assert [fast.update()["loss"] for _ in range(3)] == pytest.approx(
        [slow.update()["loss"] for _ in range(3)], rel=1e-5)
    _assert_same_training_state(fast, slow)


# ---------------------------------------------------------------------- public torch API only
_PRIVATE_TEXT = [
    (re.compile(r"\btorch\s*\.\s*_"), "a private torch name (torch._...)"),
    (re.compile(r"\._version\b"), "a tensor's version counter (._version)"),
    (re.compile(r"\.data\b(?!_)"), "Tensor.data (reading or re-pointing it)"),
    (re.compile(r"\b_C\b"), "torch._C"),
    (re.compile(r"\btorch\s*\.\s*ops\b"), "raw operators (torch.ops)"),
]


def _private_torch_uses(source: str) -> list[str]:
    """Uses of private torch API in Python source, ignoring comments and strings: names
    matching `_PRIVATE_TEXT`, any `.data`, and any `x._name` attribute other than `self._name`
    (the module's own state)."""
    tokens = [tok._replace(string='""') if tok.type == tokenize.STRING else
              tok._replace(string="") if tok.type == tokenize.COMMENT else tok
              for tok in tokenize.generate_tokens(io.StringIO(source).readline)]
    code = tokenize.untokenize(tokens)
    found = [f"{why}: {m.group(0)!r}" for pattern, why in _PRIVATE_TEXT
             for m in pattern.finditer(code)]
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Attribute):
            continue
        if node.attr == "data":
            found.append(f"line {node.lineno}: Tensor.data")
        elif (node.attr.startswith("_") and not node.attr.endswith("__")
              and not (isinstance(node.value, ast.Name) and node.value.id == "self")):
            found.append(f"line {node.lineno}: private attribute .{node.attr}")
    return found


def test_the_private_api_check_catches_what_navhd_fast_once_used() -> None:
    old = ("import torch\n"
           "torch._fused_adam_([p], [g], [m], [v], [], [s], lr=1e-3)\n"
           "key = (B._version, b._version)\n"
           "p.data = view\n")
    found = _private_torch_uses(old)
    assert any("torch._" in f for f in found), found
    assert any("._version" in f for f in found), found
    assert any("Tensor.data" in f for f in found), found
    assert _private_torch_uses("self._grad = p.detach().numpy()  # p.data = torch._x\n") == []


def test_navhd_fast_uses_public_torch_api_only() -> None:
    source = Path(navhd_fast.__file__).read_text()
    found = _private_torch_uses(source)
    assert not found, ("navhd_fast.py uses private torch API, which a torch upgrade may change "
                       "or remove without notice (issue 14): " + "; ".join(found))
