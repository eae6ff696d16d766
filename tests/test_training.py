"""Training: seeded determinism, early stopping, the chronological validation split."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import one_torch_thread  # noqa: F401

from predictors.models import ModelConfig, build_model
from predictors.training import (
    TrainConfig,
    chronological_split,
    resolve_device,
    train_model,
)


def _toy(n: int = 240, t: int = 8, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(3), n // 3)
    X = rng.standard_normal((n, t, 2)).astype(np.float32) * 0.3 + y[:, None, None]
    return X, y


CFG = ModelConfig(layer="lstm", n_inputs=2, n_outputs=3, hidden_size=8)


def test_same_seed_same_weights() -> None:
    X, y = _toy()
    groups = np.repeat(np.arange(3), 80)
    tc = TrainConfig(epochs=3, batch_size=32, seed=7, device="cpu", patience=0)
    a = train_model(CFG, X, y, tc, groups=groups)
    b = train_model(CFG, X, y, tc, groups=groups)
    for (ka, va), (kb, vb) in zip(
        a.model.state_dict().items(), b.model.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va, vb)
    assert [r.val_loss for r in a.history] == [r.val_loss for r in b.history]
    c = train_model(
        CFG,
        X,
        y,
        TrainConfig(epochs=3, batch_size=32, seed=8, device="cpu", patience=0),
        groups=groups,
    )
    assert not torch.equal(a.model.head.weight, c.model.head.weight)


def test_learns_an_easy_problem() -> None:
    X, y = _toy()
    res = train_model(
        CFG,
        X,
        y,
        TrainConfig(epochs=15, learning_rate=1e-2, device="cpu"),
        groups=np.repeat(np.arange(3), 80),
    )
    assert res.history[res.best_epoch - 1].val_accuracy == 1.0


def test_early_stopping_stops_on_noise() -> None:
    rng = np.random.default_rng(3)
    X = rng.standard_normal((300, 6, 2)).astype(np.float32)
    y = rng.integers(0, 3, 300)
    res = train_model(
        CFG, X, y, TrainConfig(epochs=200, patience=2, learning_rate=5e-2, device="cpu")
    )
    assert res.stopped_early
    assert res.epochs_trained < 200
    assert res.epochs_trained - res.best_epoch == 2
    # the best epoch's weights are restored
    assert res.best_val_loss == min(r.val_loss for r in res.history)


def test_regression_and_callback() -> None:
    rng = np.random.default_rng(4)
    X = rng.standard_normal((120, 5, 2)).astype(np.float32)
    y = X[:, -1, :] * 0.5
    seen = []

    class Stop(Exception):
        pass

    def cb(rec) -> None:
        seen.append(rec.epoch)
        if rec.epoch == 2:
            raise Stop

    cfg = ModelConfig(layer="rnn", task="regression", n_inputs=2, n_outputs=2, hidden_size=4)
    with pytest.raises(Stop):
        train_model(cfg, X, y, TrainConfig(epochs=10, device="cpu"), callback=cb)
    assert seen == [1, 2]


def test_chronological_split_per_group_with_gap() -> None:
    groups = np.array([0] * 10 + [1] * 20 + [2] * 2)
    tr, va = chronological_split(groups, 0.2, gap=3)
    assert list(va) == [8, 9, 26, 27, 28, 29]
    assert list(tr) == list(range(0, 5)) + list(range(10, 23)) + [30, 31]
    assert set(tr).isdisjoint(va)
    with pytest.raises(ValueError, match="no validation"):
        chronological_split(np.zeros(3), 0.2, gap=5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"learning_rate": 0},
        {"batch_size": 0},
        {"epochs": 0},
        {"optimizer": "lbfgs"},
        {"val_fraction": 1.0},
        {"patience": -1},
        {"device": "tpu"},
        {"seed": -1},
    ],
)
def test_train_config_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        TrainConfig(**kwargs)


def test_bad_data_is_refused() -> None:
    X, y = _toy()
    X_nan = X.copy()
    X_nan[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        train_model(CFG, X_nan, y)
    with pytest.raises(ValueError, match="labels"):
        train_model(CFG, X, y + 5)
    with pytest.raises(ValueError, match="shape"):
        train_model(CFG, X[:, :, :1], y)


@pytest.mark.parametrize("optimizer", ["adam", "adamw", "rmsprop", "sgd"])
def test_every_optimizer_runs(optimizer: str) -> None:
    X, y = _toy(90)
    res = train_model(CFG, X, y, TrainConfig(epochs=1, optimizer=optimizer, device="cpu"))
    assert res.epochs_trained == 1 and np.isfinite(res.best_val_loss)


def test_device_resolution() -> None:
    assert resolve_device("cpu").type == "cpu"
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA"):
            resolve_device("cuda")


def test_a_front_end_model_trains_and_learns() -> None:
    """The front-end's weights are trained with the cell's: the loss falls and they change."""
    rng = np.random.default_rng(0)
    n, t = 256, 32
    y = rng.integers(0, 2, n)
    period = np.where(y == 0, 4.0, 9.0)[:, None]
    x = np.sin(2 * np.pi * np.arange(t)[None, :] / period + rng.uniform(0, 6, (n, 1)))
    X = np.stack([x, 0.1 * rng.standard_normal((n, t))], axis=-1).astype(np.float32)
    cfg = ModelConfig(n_inputs=2, n_outputs=2, hidden_size=8, front_channels=6, front_stride=4)
    torch.manual_seed(0)
    before = {k: v.clone() for k, v in build_model(cfg).state_dict().items()}
    result = train_model(
        cfg, X, y, TrainConfig(epochs=15, learning_rate=1e-2, patience=0, batch_size=32)
    )
    assert result.history[-1].train_loss < 0.7 * result.history[0].train_loss
    assert not torch.equal(
        result.model.state_dict()["front.convs.0.weight"], before["front.convs.0.weight"]
    )
