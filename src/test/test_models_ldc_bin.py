"""The binarized LDC ("ldc-bin"): binary forward, straight-through gradients, learning, the
checkpoint round trip and seeding."""
from __future__ import annotations

import math

import numpy as np
import torch
from toy_env import make_vector

from navhd.checkpoint import (
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    load_checkpoint,
    save_checkpoint,
)
from navhd.layout import default_layout
from navhd.learn.dqn import DQNConfig, DQNTrainer, train_loop
from navhd.models import build
from navhd.models.ldc_bin import sign_ste


def _binary(x: torch.Tensor) -> bool:
    return bool(((x == 1.0) | (x == -1.0)).all())


def test_every_binarized_vector_is_plus_or_minus_one() -> None:
    torch.manual_seed(0)
    model = build("ldc-bin", n=64, d=8, k=4)
    s = torch.rand(32, 8)
    s[0] = 0.0  # edge values of the normalized sensors
    s[1] = 1.0
    assert _binary(model.values(s)) and model.values(s).shape == (32, 8, 64)
    assert _binary(model.features()) and model.features().shape == (8, 64)
    assert _binary(model.classes()) and model.classes().shape == (4, 64)
    assert _binary(model.encode(s)) and model.encode(s).shape == (32, 64)
    # Q is the scale times an integer similarity of two binary 64-vectors: even, in [-64, 64]
    sim = model(s) / model.scale
    assert torch.allclose(sim, sim.round(), atol=1e-4)
    assert (sim.round().abs() <= 64).all() and (sim.round() % 2 == 0).all()


def test_ties_in_the_bundle_go_to_plus_one() -> None:
    x = torch.tensor([-2.0, -0.0, 0.0, 0.5])
    assert sign_ste(x).tolist() == [-1.0, 1.0, 1.0, 1.0]


def test_sign_ste_passes_the_gradient_inside_the_clip_only() -> None:
    x = torch.tensor([-3.0, -1.0, -0.2, 0.0, 0.7, 1.0, 1.5], requires_grad=True)
    (sign_ste(x) * torch.arange(1.0, 8.0)).sum().backward()
    assert x.grad is not None
    assert x.grad.tolist() == [0.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0]


def test_gradients_reach_every_latent_weight_through_the_signs() -> None:
    torch.manual_seed(0)
    model = build("ldc-bin")
    loss = (model(torch.rand(64, 8)) - torch.randn(64, 4)).pow(2).mean()
    loss.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_same_latents_as_the_float_ldc_and_the_same_signs() -> None:
    # the two models differ only in the binarization: same parameters, same initialization
    torch.manual_seed(3)
    ldc = build("ldc")
    torch.manual_seed(3)
    binary = build("ldc-bin")
    float_state, bin_state = ldc.state_dict(), binary.state_dict()
    assert set(bin_state) == set(float_state) | {"scale"}
    for key, value in float_state.items():
        assert torch.equal(bin_state[key], value), key
    assert binary.scale.item() == 1.0 / math.sqrt(256)
    s = torch.rand(16, 8)
    with torch.no_grad():
        assert torch.equal(binary.values(s), torch.where(ldc.value_net(s.unsqueeze(-1)) >= 0,
                                                         1.0, -1.0))
        assert torch.equal(binary.features(), torch.where(ldc.F >= 0, 1.0, -1.0))


def test_learns_a_toy_classification_task() -> None:
    # the label is the closest of four sensors (the other four are noise): an additive rule
    # over sensors, the function class LDC represents
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    model = build("ldc-bin", n=256, d=8, k=4)
    s = torch.rand(2048, 8, generator=gen)
    y = s[:, :4].argmin(dim=1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(300):
        batch = torch.randint(0, 1536, (128,), generator=gen)
        loss = torch.nn.functional.cross_entropy(model(s[batch]), y[batch])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        accuracy = float((model(s[1536:]).argmax(dim=1) == y[1536:]).float().mean())
    assert accuracy > 0.8, accuracy  # chance is 0.25


def test_the_learned_scale_reaches_dqn_sized_q_values() -> None:
    # returns near +-100 (a collision's -100): a fixed 1/sqrt(n) scale would cap |Q| at 16
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(2)
    model = build("ldc-bin")
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)  # Table III's rate
    s = torch.rand(256, 8, generator=gen)
    target = torch.where(s[:, :1] < 0.5, -100.0, 80.0).expand(256, 4)
    for _ in range(1500):
        loss = torch.nn.functional.huber_loss(model(s), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        q = model(s)
    assert float(q.abs().max()) > 50.0
    assert float((q - target).abs().mean()) < 30.0


def test_checkpoint_round_trip_gives_the_same_q_values(tmp_path) -> None:
    torch.manual_seed(0)
    model = build("ldc-bin", value_hidden=16)
    with torch.no_grad():
        model.scale.fill_(0.37)  # a trained scale, not the initial one, must come back
    data = checkpoint_to_bytes(model_name="ldc-bin", hyper=model.hyper,
                               layout=default_layout(), model=model)
    rebuilt = checkpoint_from_bytes(data, expect_d=8).build_model()
    save_checkpoint(tmp_path / "m.pt", model_name="ldc-bin", hyper=model.hyper,
                    layout=default_layout(), model=model)
    loaded = load_checkpoint(tmp_path / "m.pt").build_model()
    s = torch.rand(10, 8)
    for other in (rebuilt, loaded):
        assert other.name == "ldc-bin" and other.hyper == model.hyper
        assert torch.equal(other(s), model(s))


def _short_dqn(seed: int) -> list[float]:
    torch.manual_seed(seed)
    model = build("ldc-bin", n=64)
    trainer = DQNTrainer(model, DQNConfig(learning_starts=32, batch_size=16, num_envs=2),
                         seed=seed)
    train_loop(trainer, make_vector(2, seed), episodes=30, seed=seed)
    assert trainer.updates > 20  # the run must have trained, not only explored
    return [float(v) for v in torch.cat([p.detach().flatten() for p in model.parameters()])]


def test_a_seed_reproduces_init_and_training_exactly() -> None:
    torch.manual_seed(5)
    a = build("ldc-bin").state_dict()
    torch.manual_seed(5)
    b = build("ldc-bin").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    run = _short_dqn(1)
    assert np.array_equal(run, _short_dqn(1))
    assert not np.array_equal(run, _short_dqn(2))
