"""NavHD's early-termination training options (envelope, prefix loss): off by default, and what
they change when on (docs/EARLY_TERMINATION.md)."""
from __future__ import annotations

import pytest
import torch
from torch.nn import functional as F

from navhd.checkpoint import checkpoint_from_bytes, checkpoint_to_bytes
from navhd.layout import default_layout
from navhd.learn.dqn import DQNConfig, DQNTrainer
from navhd.models import build
from navhd.models.navhd import NavHD

torch.set_num_threads(1)


def _pair(**options: float) -> tuple[NavHD, NavHD]:
    torch.manual_seed(3)
    plain = build("navhd", n=64)
    torch.manual_seed(3)
    return plain, build("navhd", n=64, **options)


def test_the_default_model_is_the_plain_one() -> None:
    plain, off = _pair(envelope_tau=0.0, prefix_ce=0.0)
    for model in (plain, off):
        assert type(model) is NavHD and not model.shaped
        assert model.hyper == {"n": 64, "d": 8, "k": 4, "sigma": 1.0}
        assert list(model.state_dict()) == ["B", "b", "C"] and not list(model.buffers())
    for key, value in plain.state_dict().items():  # the same draws from the same seed
        assert torch.equal(value, off.state_dict()[key])
    s = torch.rand(7, 8)
    off.train()
    q = off(s)
    assert torch.equal(q, off.encode(s) @ off.C.T)
    assert q.grad_fn is not None and "AddAuxiliaryLoss" not in type(q.grad_fn).__name__
    assert DQNTrainer(plain, DQNConfig(), seed=0)._fast is not None  # the closed-form update


def test_a_shaped_model_trains_by_autograd_and_round_trips() -> None:
    _, shaped = _pair(envelope_tau=16.0, prefix_ce=0.5, prefix_dims=16)
    assert type(shaped) is NavHD and shaped.shaped
    assert DQNTrainer(shaped, DQNConfig(), seed=0)._fast is None
    assert list(shaped.state_dict()) == ["B", "b", "C"]  # the envelope is fixed, not saved
    data = checkpoint_to_bytes(model_name="navhd", hyper=shaped.hyper, layout=default_layout(),
                               model=shaped)
    back = checkpoint_from_bytes(data, expect_d=8).build_model().eval()
    s = torch.rand(5, 8)
    assert type(back) is NavHD and back.shaped
    assert torch.equal(back(s), shaped.eval()(s))


def _faded(**options: float) -> tuple[NavHD, torch.Tensor, torch.Tensor, torch.Tensor,
                                       torch.Tensor]:
    """(model, w = exp(-j / 16), s, h, q) of a 64-dimension model with these options."""
    _, model = _pair(**options)
    s = torch.rand(9, 8)
    return model, torch.exp(-torch.arange(64) / 16.0), s, model.encode(s), model(s)


def test_the_envelope_fades_the_dimensions() -> None:
    model, w, s, h, q = _faded(envelope_tau=16.0)
    torch.testing.assert_close(q, h @ (model.C * w).T)
    q[:, 2].sum().backward()  # dQ_a / dC_aj = h_j w_j
    torch.testing.assert_close(model.C.grad[2], (h * w).sum(dim=0).detach())
    assert torch.all(model.C.grad[[0, 1, 3]] == 0)
    folded = model.folded()
    assert type(folded) is NavHD and not folded.shaped
    torch.testing.assert_close(folded(s), model(s))


def test_the_advantage_envelope_fades_only_the_differences_between_actions() -> None:
    model, w, s, h, q = _faded(advantage_tau=16.0)
    common = model.C.mean(dim=0)
    torch.testing.assert_close(q.mean(dim=1), h @ common)  # the value: every dimension
    torch.testing.assert_close(q - q.mean(dim=1, keepdim=True),
                               h @ ((model.C - common) * w).T)
    torch.testing.assert_close(model.folded()(s), q)
    with pytest.raises(ValueError, match="not both"):
        build("navhd", n=64, envelope_tau=16.0, advantage_tau=16.0)


def test_the_prefix_loss_is_added_to_the_gradient_while_training_only() -> None:
    plain, shaped = _pair(prefix_ce=0.5, prefix_dims=16, prefix_temp=0.2)
    assert shaped.prefixes == [16, 32]
    s, y = torch.rand(11, 8), torch.rand(11)
    shaped.train()
    F.mse_loss(shaped(s)[:, 1], y).backward()
    # by hand: the loss plus 0.5 x the mean of the two prefixes' cross-entropies
    plain.train()
    q = plain(s)
    h = plain.encode(s)
    target = q.detach().argmax(dim=1)
    terms = []
    for m in (16, 32):
        known = h[:, :m] @ plain.C[:, :m].T - 0.5 * torch.sin(plain.b[m:]) @ plain.C[:, m:].T
        terms.append(F.cross_entropy(known / 0.2, target))
    (F.mse_loss(q[:, 1], y) + 0.5 * torch.stack(terms).mean()).backward()
    for name in ("B", "b", "C"):
        torch.testing.assert_close(getattr(shaped, name).grad, getattr(plain, name).grad)
    # the full prefix is the full score; evaluation and no_grad add nothing
    torch.testing.assert_close(shaped.prefix_scores(shaped.encode(s), 64), shaped(s))
    shaped.zero_grad()
    shaped.eval()
    F.mse_loss(shaped(s)[:, 1], y).backward()
    plain.zero_grad()
    plain.eval()
    F.mse_loss(plain(s)[:, 1], y).backward()
    torch.testing.assert_close(shaped.C.grad, plain.C.grad)


def test_prefix_loss_steps_make_the_prefixes_agree_with_the_full_argmax() -> None:
    torch.manual_seed(0)
    model = build("navhd", n=64, prefix_ce=1.0, prefix_dims=16, prefix_temp=0.05).train()
    s = torch.rand(256, 8)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def agree() -> float:
        with torch.no_grad():
            h = model.encode(s)
            full = model(s).argmax(dim=1)
            return float((model.prefix_scores(h, 16).argmax(dim=1) == full).float().mean())

    before = agree()
    for _ in range(100):  # the prefix loss alone (a zero main loss still carries it)
        opt.zero_grad()
        (0.0 * model(s).sum()).backward()
        opt.step()
    assert before < 0.6 and agree() > before + 0.25


def _probe_module():
    """bench/probe_early_exit.py, imported from its file (bench/ is no package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "bench" / "probe_early_exit.py"
    spec = importlib.util.spec_from_file_location("probe_early_exit", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_probe_reports_the_exporters_early_exit_plans(tmp_path) -> None:
    """`probe_early_exit.py --export`: both rules' plans as `navhd export --early-exit` fits them
    for a shaped checkpoint (folded), and the table's last two columns."""
    from navhd.export import early_exit as ee

    probe = _probe_module()
    torch.manual_seed(5)
    model = build("navhd", advantage_tau=16.0)
    path = tmp_path / "model.pt"
    path.write_bytes(checkpoint_to_bytes(model_name="navhd", hyper=model.hyper,
                                         layout=default_layout(), model=model))
    plans = probe.export_plans(path, frames=300, seed=0)
    assert set(plans) == {"stat", "exact"}
    for plan in plans.values():
        assert set(plan["checkpoints"]) <= set(ee.CANDIDATES)
        held = plan["held_out"]
        assert 0 < held["dims_mean"] <= 256
        assert held["instructions_est_mean"] <= ee.FULL_PATH * ee.WORST_FACTOR
        assert 0.5 < plan["fixed_vs_float_agreement"] <= 1.0
    assert plans["exact"]["held_out"]["agreement"] == 1.0  # the exact rule never disagrees
    assert plans["stat"]["z"] is not None and plans["exact"]["z"] is None
    entry = probe.probe(path, 300, 0)
    without = probe.table({"adv16-s0": entry}).splitlines()[-1]
    assert without.endswith("| - | - |")
    entry["export"] = plans
    row = probe.table({"adv16-s0": entry}).splitlines()[-1]
    held = plans["stat"]["held_out"]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == 13 and cells[:2] == ["adv16", "0"]
    assert cells[11] == (f"{held['instructions_est_mean']:,.0f} "
                         f"({'/'.join(map(str, plans['stat']['checkpoints'])) or 'none'}, "
                         f"{100 * held['agreement']:.2f}%)")
    assert cells[12].endswith(", 100.00%)")
