"""Imitation: the seeded split, early stopping, accuracy and the confusion matrix, every model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from toy_env import demonstrator, make_vector

from navhd.learn.data import DataError, ImitationData
from navhd.learn.files import load_npz, save_npz
from navhd.learn.imitation import ImitationConfig, ImitationTrainer, confusion_matrix
from navhd.learn.rollouts import collect_demonstrations
from navhd.models import build, trainable_models


@pytest.fixture(scope="module")
def demos() -> ImitationData:
    demo = demonstrator()
    return collect_demonstrations(make_vector(4, 0), demo, episodes=40, seed=0)


def test_split_is_seeded_and_8_to_2(demos: ImitationData) -> None:
    train, test = demos.split(0.2, seed=5)
    assert len(test) == round(len(demos) * 0.2) and len(train) + len(test) == len(demos)
    again, _ = demos.split(0.2, seed=5)
    other, _ = demos.split(0.2, seed=6)
    assert np.array_equal(train.obs, again.obs) and not np.array_equal(train.obs, other.obs)


def test_confusion_matrix_rows_are_true_labels() -> None:
    cm = confusion_matrix(np.array([0, 1, 1, 2]), np.array([0, 1, 2, 2]), 3)
    assert cm.tolist() == [[1, 0, 0], [0, 1, 0], [0, 1, 1]]


@pytest.mark.parametrize("name", trainable_models())
def test_every_model_beats_chance_on_demonstrations(name: str, demos: ImitationData) -> None:
    torch.manual_seed(0)
    hyper = {"n": 1000} if name.startswith(("reacthd", "onlinehd")) else {}
    model = build(name, d=8, k=4, **hyper)
    cfg = ImitationConfig(max_epochs=40, patience=5, lr=3e-3)
    if model.history > 1:
        demo = demonstrator()
        demos = collect_demonstrations(
            make_vector(4, 0), demo, episodes=40, seed=0, history=model.history
        )
    result = ImitationTrainer(model, cfg, seed=0).fit(demos)
    majority = np.bincount(demos.actions).max() / len(demos)  # always-forward baseline
    assert result["test_acc"] > majority + 0.05, (result["test_acc"], majority)
    cm = np.array(result["confusion"])
    assert cm.shape == (4, 4) and cm.sum() == result["n_test"]
    assert result["epochs"] >= result["best_epoch"] >= 1


def test_bad_data_is_refused(tmp_path) -> None:
    with pytest.raises(DataError, match="NaN"):
        ImitationData(np.array([[np.nan, 0.5]]), np.array([0]))
    with pytest.raises(DataError, match="normalized"):
        ImitationData(np.array([[2.0, 0.5]]), np.array([0]))
    with pytest.raises(DataError, match="actions must be"):
        ImitationData(np.zeros((3, 2)), np.array([0, 1]))
    (tmp_path / "x.npz").write_bytes(b"garbage")
    with pytest.raises(DataError, match="not a readable"):
        load_npz(tmp_path / "x.npz")
    with pytest.raises(DataError, match="out of range"):
        ImitationData(np.zeros((2, 2)), np.array([0, 9])).check_actions(4)


def test_npz_round_trip(tmp_path, demos: ImitationData) -> None:
    save_npz(tmp_path / "d.npz", demos)
    back = load_npz(tmp_path / "d.npz")
    assert np.array_equal(back.obs, demos.obs) and np.array_equal(back.actions, demos.actions)


def test_block_split_holds_out_whole_stretches_of_time():
    from navhd.learn.data import ImitationData

    n = 1000
    # obs[i] = i / n: the time index, in the normalized range
    obs = (np.arange(n, dtype=np.float32) / n)[:, None].repeat(8, 1)
    data = ImitationData(obs, np.zeros(n, dtype=np.int64))
    train, test = data.split_blocks(0.2, blocks=10, seed=3)
    assert (len(train), len(test)) == (800, 200)
    t = np.sort(np.round(test.obs[:, 0] * n)).astype(int)
    starts = t[np.r_[True, np.diff(t) != 1]]
    assert set(starts) <= set(range(0, n, 100)) and len(starts) <= 2  # two whole blocks
    assert set(train.obs[:, 0]).isdisjoint(set(test.obs[:, 0]))
    again, _ = data.split_blocks(0.2, blocks=10, seed=3)
    assert np.array_equal(again.obs, train.obs)  # seeded
    other, _ = data.split_blocks(0.2, blocks=10, seed=4)
    assert not np.array_equal(other.obs, train.obs)
    with pytest.raises(ValueError, match="at least 2 blocks"):
        data.split_blocks(0.2, blocks=1, seed=0)
