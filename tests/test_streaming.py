"""The numpy streaming network: the torch network's outputs at every sample, in chunks too."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import one_torch_thread  # noqa: F401

from predictors.models import ModelConfig, build_model
from predictors.streaming import StreamingNetwork

CAUSAL_CONFIGS = [
    dict(layer="rnn"),
    dict(layer="lstm"),
    dict(layer="lstm", num_layers=2, dropout=0.3),
    dict(layer="rnn", num_layers=3, input_diff=True),
    dict(layer="lstm", input_diff=True),
    dict(layer="lstm", task="regression", n_outputs=3, residual=True, input_diff=True),
]


def _model(seed: int, **kwargs):
    torch.manual_seed(seed)
    base = dict(n_inputs=3, n_outputs=4, hidden_size=7)
    model = build_model(ModelConfig(**{**base, **kwargs})).eval()
    with torch.no_grad():  # a PReLU slope away from its 0.25 default, per model
        model.act.weight.fill_(0.1 + 0.05 * seed)
    return model


@pytest.mark.parametrize("kwargs", CAUSAL_CONFIGS)
def test_every_output_equals_the_torch_network_on_the_window_so_far(kwargs) -> None:
    model = _model(1, **kwargs)
    net = StreamingNetwork(model)
    x = torch.randn(1, 16, 3)
    out, state = net.run(x[0].numpy())
    assert out.shape == (16, model.config.n_outputs) and out.dtype == np.float32
    layers = model.config.num_layers
    assert state.shape == (layers, 2 if kwargs["layer"] == "lstm" else 1, 7)
    with torch.no_grad():
        for t in (0, 4, 15):
            np.testing.assert_allclose(out[t], model(x[:, : t + 1])[0].numpy(), atol=2e-6)


@pytest.mark.parametrize("kwargs", CAUSAL_CONFIGS)
def test_chunks_with_the_carried_state_equal_the_whole_run(kwargs) -> None:
    net = StreamingNetwork(_model(2, **kwargs))
    z = np.random.default_rng(0).standard_normal((30, 3)).astype(np.float32)
    whole, final = net.run(z)
    outs, state, previous = [], None, None
    for start, stop in ((0, 1), (1, 8), (8, 9), (9, 30)):
        out, state = net.run(z[start:stop], state, previous)
        outs.append(out)
        previous = z[stop - 1]
    np.testing.assert_allclose(np.concatenate(outs), whole, atol=1e-6)
    np.testing.assert_allclose(state, final, atol=1e-6)


def test_the_weights_are_copied_when_built() -> None:
    model = _model(3, layer="lstm")
    net = StreamingNetwork(model)
    z = np.ones((4, 3), np.float32)
    before, _ = net.run(z)
    with torch.no_grad():
        model.head.bias.add_(1.0)
    np.testing.assert_array_equal(net.run(z)[0], before)


@pytest.mark.parametrize("kwargs", [dict(layer="bilstm"), dict(layer="lstm", readout="last_mean")])
def test_models_that_are_not_causal_are_refused(kwargs) -> None:
    with pytest.raises(ValueError, match="causal"):
        StreamingNetwork(_model(4, **kwargs))


def test_bad_input_names_the_shape() -> None:
    net = StreamingNetwork(_model(5, layer="rnn"))
    with pytest.raises(ValueError, match=r"z must have shape \(samples >= 1, 3\)"):
        net.run(np.zeros((4, 2), np.float32))
    with pytest.raises(ValueError, match="z must have shape"):
        net.run(np.zeros((0, 3), np.float32))
