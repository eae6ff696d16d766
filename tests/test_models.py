"""The Eq. 4 networks: shapes per layer type and task, readouts, input changes, validation."""

from __future__ import annotations

import pytest
import torch
from model_fixtures import one_torch_thread  # noqa: F401

from predictors.models import (
    DIFF_GAIN,
    LAYER_TYPES,
    ModelConfig,
    build_model,
    count_parameters,
)


@pytest.mark.parametrize("layer", LAYER_TYPES)
@pytest.mark.parametrize("task,n_out", [("classification", 6), ("regression", 4)])
@pytest.mark.parametrize("num_layers", [1, 2])
def test_output_shapes(layer: str, task: str, n_out: int, num_layers: int) -> None:
    torch.manual_seed(0)
    cfg = ModelConfig(
        layer=layer,
        task=task,
        n_inputs=4,
        n_outputs=n_out,
        hidden_size=8,
        num_layers=num_layers,
        dropout=0.1,
    )
    model = build_model(cfg).eval()
    for batch, steps in ((1, 1), (5, 20), (3, 7)):
        y = model(torch.randn(batch, steps, 4))
        assert y.shape == (batch, n_out)
        assert torch.isfinite(y).all()
    assert count_parameters(model) > 0


def test_layers_are_what_they_say() -> None:
    rnn = build_model(ModelConfig(layer="rnn", hidden_size=8))
    lstm = build_model(ModelConfig(layer="lstm", hidden_size=8))
    bi = build_model(ModelConfig(layer="bilstm", hidden_size=8))
    assert isinstance(rnn.layer, torch.nn.RNN)
    assert isinstance(lstm.layer, torch.nn.LSTM) and not lstm.layer.bidirectional
    assert isinstance(bi.layer, torch.nn.LSTM) and bi.layer.bidirectional
    assert bi.head.in_features == 16 and lstm.head.in_features == 8
    # Eq. 4 order: Layer -> PReLU -> Dropout -> Linear
    assert isinstance(lstm.act, torch.nn.PReLU) and isinstance(lstm.drop, torch.nn.Dropout)


def test_residual_regression_adds_last_sample() -> None:
    torch.manual_seed(2)
    cfg = ModelConfig(
        layer="lstm", task="regression", n_inputs=3, n_outputs=3, hidden_size=4, residual=True
    )
    model = build_model(cfg).eval()
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.zero_()
    x = torch.randn(4, 9, 3)
    torch.testing.assert_close(model(x), x[:, -1])


@pytest.mark.parametrize("layer", LAYER_TYPES)
def test_last_mean_readout_joins_the_window_mean(layer: str) -> None:
    torch.manual_seed(3)
    cfg = ModelConfig(layer=layer, n_inputs=3, n_outputs=2, hidden_size=5, readout="last_mean")
    model = build_model(cfg).eval()
    plain = build_model(ModelConfig(layer=layer, n_inputs=3, n_outputs=2, hidden_size=5))
    assert model.head.in_features == 2 * plain.head.in_features
    assert not cfg.causal
    x = torch.randn(4, 11, 3)
    out, _ = model.layer(x)
    last = model(x)
    # The mean half of the features sees every step: changing the first sample moves the output
    # even when the last half's weights are zeroed.
    with torch.no_grad():
        model.head.weight[:, : plain.head.in_features].zero_()
    x2 = x.clone()
    x2[:, 0] += 3.0
    assert not torch.allclose(model(x), model(x2))
    assert last.shape == (4, 2) and out.shape[1] == 11


def test_input_diff_feeds_the_changes() -> None:
    torch.manual_seed(4)
    cfg = ModelConfig(layer="lstm", n_inputs=3, n_outputs=2, hidden_size=5, input_diff=True)
    model = build_model(cfg).eval()
    assert model.layer.input_size == 6 and cfg.causal
    x = torch.randn(2, 12, 3)
    inputs = model.layer_inputs(x)
    torch.testing.assert_close(inputs[:, 0, 3:], torch.zeros(2, 3))
    torch.testing.assert_close(inputs[:, 5, 3:], DIFF_GAIN * (x[:, 5] - x[:, 4]))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"layer": "gru"}, "layer"),
        ({"task": "ranking"}, "task"),
        ({"dropout": 1.0}, "dropout"),
        ({"dropout": -0.1}, "dropout"),
        ({"hidden_size": 0}, "hidden_size"),
        ({"num_layers": 0}, "num_layers"),
        ({"n_inputs": 0}, "n_inputs"),
        ({"residual": True}, "residual"),
        ({"readout": "max"}, "readout"),
        ({"input_diff": 1}, "input_diff"),
        ({"task": "regression", "n_outputs": 3, "residual": True}, "n_outputs == n_inputs"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kwargs)


def test_wrong_input_shape_is_refused() -> None:
    model = build_model(ModelConfig(layer="lstm", n_inputs=4, hidden_size=4))
    with pytest.raises(ValueError, match="shape"):
        model(torch.randn(2, 5, 3))
    with pytest.raises(ValueError, match="shape"):
        model(torch.randn(5, 4))


def test_config_round_trip() -> None:
    cfg = ModelConfig(layer="BiLSTM", task="regression", n_inputs=6, n_outputs=6)
    assert cfg.layer == "bilstm"
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        ModelConfig.from_dict({**cfg.to_dict(), "extra": 1})


def test_front_end_config_round_trips_and_old_configs_read_as_plain() -> None:
    cfg = ModelConfig(front_channels=8, front_kernel=5, front_stride=3, front_layers=2)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.front_end.hop == 9 and cfg.front_end.receptive_field == 5 + 4 * 3
    old = ModelConfig().to_dict()
    for key in ("front_channels", "front_kernel", "front_stride", "front_layers"):
        old.pop(key)
    plain = ModelConfig.from_dict(old)  # a config written before the front-end existed
    assert plain == ModelConfig() and not plain.front_end.enabled and plain.causal


@pytest.mark.parametrize("layer", LAYER_TYPES)
def test_front_end_shortens_what_the_cell_reads(layer: str) -> None:
    torch.manual_seed(0)
    cfg = ModelConfig(layer=layer, n_inputs=4, n_outputs=6, hidden_size=8, front_channels=6)
    model = build_model(cfg).eval()
    x = torch.randn(3, 30, 4)
    assert model.layer_inputs(x).shape == (3, 15, 6)
    assert model(x).shape == (3, 6) and torch.isfinite(model(x)).all()
