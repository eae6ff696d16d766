"""The learned front-end: output shapes, causality, a receptive field that grows by the stride,
its place in Eq. 4, and the normalisation per recording."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import one_torch_thread  # noqa: F401

from predictors.datasets import CurrentDataset
from predictors.front_end import ConvFrontEnd, FrontEndConfig
from predictors.models import ModelConfig, build_model
from predictors.scaling import RecordingNorm, Scaling


def _support(front: ConvFrontEnd, length: int, step: int = -1) -> np.ndarray:
    """Input samples whose change moves the front-end's output at cell step ``step``."""
    x = torch.randn(1, length, 3, requires_grad=True)
    front(x)[0, step].sum().backward()
    return np.flatnonzero(x.grad[0].abs().sum(dim=1).numpy() > 0)


@pytest.mark.parametrize("kernel,stride,layers", [(4, 2, 1), (8, 4, 2), (1, 3, 1), (5, 3, 3)])
@pytest.mark.parametrize("length", [1, 2, 7, 64, 250])
def test_output_shape_is_the_window_over_the_hop(
    kernel: int, stride: int, layers: int, length: int
) -> None:
    cfg = FrontEndConfig(channels=6, kernel=kernel, stride=stride, layers=layers)
    torch.manual_seed(0)
    out = ConvFrontEnd(3, cfg)(torch.randn(2, length, 3))
    steps = length
    for _ in range(layers):
        steps = -(-steps // stride)
    assert out.shape == (2, steps, 6) and cfg.steps(length) == steps


@pytest.mark.parametrize("kernel,stride,layers", [(4, 2, 1), (8, 4, 2), (3, 2, 3)])
def test_receptive_field_grows_by_the_stride_and_ends_at_the_last_sample(
    kernel: int, stride: int, layers: int
) -> None:
    torch.manual_seed(0)
    cfg = FrontEndConfig(channels=4, kernel=kernel, stride=stride, layers=layers)
    front = ConvFrontEnd(3, cfg)
    length = 200
    last = _support(front, length)
    assert last.max() == length - 1  # the last cell step has seen the last sample
    assert last.size == cfg.receptive_field  # and exactly its receptive field
    before = _support(front, length, step=-2)
    assert before.max() == length - 1 - cfg.hop  # one cell step back is one hop back
    # one more layer multiplies the hop, and so the span of a window's cell steps, by stride
    deeper = FrontEndConfig(channels=4, kernel=kernel, stride=stride, layers=layers + 1)
    assert deeper.hop == stride * cfg.hop
    assert deeper.receptive_field == cfg.receptive_field + (kernel - 1) * stride**layers
    assert FrontEndConfig().hop == 1 and FrontEndConfig().receptive_field == 1


def test_front_end_is_causal() -> None:
    torch.manual_seed(0)
    front = ConvFrontEnd(3, FrontEndConfig(channels=4, kernel=6, stride=3, layers=2)).eval()
    x = torch.randn(1, 90, 3)
    later = x.clone()
    later[0, 60:] += 5.0
    a, b = front(x), front(later)
    n_unaffected = 60 // 9  # cell steps that end before sample 60
    torch.testing.assert_close(a[0, :n_unaffected], b[0, :n_unaffected])
    assert not torch.allclose(a[0, -1], b[0, -1])


def test_model_with_front_end_reads_the_convolutions() -> None:
    torch.manual_seed(0)
    plain = ModelConfig(n_inputs=4, n_outputs=3, hidden_size=8)
    cfg = ModelConfig(
        n_inputs=4, n_outputs=3, hidden_size=8, front_channels=5, front_stride=4, input_diff=True
    )
    assert plain.causal and not cfg.causal  # a front-end model runs on a sliding window
    model = build_model(cfg).eval()
    assert model.layer.input_size == 5 and model.front.convs[0].in_channels == 8
    assert model.layer_inputs(torch.randn(2, 40, 4)).shape == (2, 10, 5)
    assert model(torch.randn(2, 40, 4)).shape == (2, 3)
    assert model(torch.randn(1, 1, 4)).shape == (1, 3)  # shorter than a kernel
    assert not any(k.startswith("front") for k in build_model(plain).state_dict())


@pytest.mark.parametrize(
    "kwargs",
    [
        {"front_channels": -1},
        {"front_channels": 4, "front_stride": 0},
        {"front_channels": 4, "front_kernel": 0},
        {"front_channels": 4, "front_layers": 9},
        {"front_channels": True},
    ],
)
def test_bad_front_end_sizes_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError, match="front_"):
        ModelConfig(**kwargs)


def _norm(mode: str, prior: int = 10) -> RecordingNorm:
    return RecordingNorm(mode, Scaling(mean=(1.0, -2.0), std=(2.0, 0.5)), prior)


def test_recording_norm_is_the_running_statistics_with_the_prior() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal([3.0, -1.0], [0.5, 2.0], size=(50, 2))
    norm = _norm("standardize")
    out = norm.apply(x)
    z = (x - [1.0, -2.0]) / [2.0, 0.5]
    for t in (0, 9, 49):  # sample t by the statistics of samples 0..t and 10 prior samples
        n = 10 + t + 1
        m = z[: t + 1].sum(axis=0) / n
        var = (10 + (z[: t + 1] ** 2).sum(axis=0)) / n - m**2
        want = [1.0, -2.0] + np.array([2.0, 0.5]) * (z[t] - m) / np.sqrt(var)
        np.testing.assert_allclose(out[t], want, rtol=1e-5)
    centred = _norm("center").apply(x)
    m = np.cumsum(z, axis=0) / (10 + np.arange(1, 51))[:, None]
    np.testing.assert_allclose(centred, [1.0, -2.0] + [2.0, 0.5] * (z - m), rtol=1e-5)
    np.testing.assert_array_equal(_norm("none").apply(x), x.astype(np.float32))
    # a long recording's output no longer carries its own offset
    long = rng.normal([30.0, 7.0], 0.1, size=(20_000, 2))
    assert np.abs(_norm("center").apply(long)[-1000:].mean(axis=0) - [1.0, -2.0]).max() < 0.05


def test_recording_norm_streams_in_chunks_and_is_causal() -> None:
    x = np.random.default_rng(1).standard_normal((40, 2))
    norm = _norm("standardize")
    state, parts = norm.init_state(), []
    for a, b in ((0, 3), (3, 4), (4, 40)):
        out, state = norm.step(x[a:b], state)
        parts.append(out)
    np.testing.assert_allclose(np.concatenate(parts), norm.apply(x), rtol=1e-6)
    changed = x.copy()
    changed[20:] += 10.0
    np.testing.assert_array_equal(norm.apply(changed)[:20], norm.apply(x)[:20])


def test_recording_norm_keeps_recordings_apart() -> None:
    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(5.0, 1.0, (30, 2)), rng.normal(-5.0, 1.0, (30, 2))])
    seg = np.repeat([0, 1], 30)
    ds = CurrentDataset(
        x=x.astype(np.float32),
        y=seg.astype(np.int64),
        t=np.arange(60) / 10.0,
        segment=seg,
        split=np.zeros(60, np.uint8),
        channel_names=("a", "b"),
        label_names=("r0", "r1"),
        sample_rate_hz=10.0,
    )
    norm = _norm("center")
    out = norm.apply_dataset(ds)
    np.testing.assert_allclose(out.x[:30], norm.apply(x[:30]), atol=1e-5)
    np.testing.assert_allclose(out.x[30:], norm.apply(x[30:]), atol=1e-5)  # afresh
    assert RecordingNorm.from_dict(norm.to_dict()) == norm


@pytest.mark.parametrize(
    "mode,prior,match", [("rms", 10, "recording_norm"), ("center", 0, "prior_samples")]
)
def test_bad_recording_norm_is_refused(mode: str, prior: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _norm(mode, prior)


class _Trial:
    """Records what a search space asks of an Optuna trial; answers each with its first
    choice or upper bound."""

    def __init__(self) -> None:
        self.asked: list[str] = []

    def suggest_categorical(self, name: str, values: list):
        self.asked.append(name)
        return values[-1]

    def suggest_int(self, name: str, lo: int, hi: int, log: bool = False) -> int:
        self.asked.append(name)
        return hi

    def suggest_float(self, name: str, lo: float, hi: float, log: bool = False) -> float:
        self.asked.append(name)
        return hi


def test_search_space_defaults_sample_what_they_did() -> None:
    from predictors.tuning.space import SearchSpace

    trial = _Trial()
    hp = SearchSpace().suggest(trial)
    assert trial.asked == [
        "learning_rate",
        "hidden_size",
        "num_layers",
        "dropout",
        "batch_size",
        "epochs",
        "optimizer",
        "window",
    ]
    assert hp.front_channels == 0 and hp.recording_norm == "none"
    dims = SearchSpace().dimensions()
    assert dims["front_channels"] == (0,) and dims["recording_norm"] == ("none",)


def test_search_space_samples_the_front_end_only_when_it_is_on() -> None:
    from predictors.tuning.space import SearchSpace

    space = SearchSpace(
        front_channels=(0, 16),
        front_stride=(2, 8),
        front_kernel=(3, 9),
        front_layers=(1, 2),
        recording_norms=("none", "center"),
        window=(50, 400),
    )
    trial = _Trial()  # answers front_channels=16: the front-end is on
    hp = space.suggest(trial)
    assert {"front_channels", "front_stride", "front_kernel", "front_layers"} <= set(trial.asked)
    assert (hp.front_channels, hp.front_stride, hp.front_kernel, hp.front_layers) == (16, 8, 9, 2)
    assert hp.recording_norm == "center" and hp.window == 400

    class Off(_Trial):
        def suggest_categorical(self, name: str, values: list):
            self.asked.append(name)
            return values[0]

    off = Off()
    hp = space.suggest(off)
    assert hp.front_channels == 0 and "front_stride" not in off.asked
    with pytest.raises(ValueError, match="front_stride"):
        SearchSpace(front_stride=(0, 2))
    with pytest.raises(ValueError, match="recording_norms"):
        SearchSpace(recording_norms=("global",))


def test_tune_searches_the_front_end_and_the_recording_norm_from_the_command_line(tmp_path):
    """``scara-pdm tune --front-end search --recording-norm search``: BO's trials draw the
    front-end and the normalisation, and the best estimator file carries what was chosen."""
    import json

    import optuna
    from model_fixtures import synthetic_dataset

    from agents.cli import main
    from predictors.estimator import load_estimator
    from predictors.tuning.space import FRONT_END_SEARCH

    data = synthetic_dataset(samples_per_state=300).save(tmp_path / "data.npz")
    out = tmp_path / "tune"
    args = ["tune", "--data", str(data), "--out", str(out), "--no-progress", "--threads", "1"]
    args += ["--n-trials", "3", "--max-windows", "64", "--windows", "20-40"]
    assert main([*args, "--front-end", "search", "--recording-norm", "search"]) == 0
    summary = json.loads((out / "best-lstm-classification.json").read_text())
    storage = f"sqlite:///{out / 'optuna.db'}"
    (name,) = optuna.get_all_study_names(storage=storage)
    trials = optuna.load_study(study_name=name, storage=storage).trials
    assert all({"front_channels", "recording_norm"} <= set(t.params) for t in trials)
    assert {t.params["front_channels"] for t in trials} <= set(FRONT_END_SEARCH["front_channels"])
    best = load_estimator(out / "best-lstm-classification.safetensors")
    assert best.spec.hyperparams.front_channels == summary["best_params"]["front_channels"]
    assert best.spec.hyperparams.recording_norm == summary["best_params"]["recording_norm"]
