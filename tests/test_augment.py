"""Robot-variation augmentation: what it draws, that it changes the training batches only,
that a fit with it is reproducible and a fit without it is the fit as before, and that BO
searches its spreads when asked."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import one_torch_thread, synthetic_dataset  # noqa: F401

from predictors.augment import AugmentConfig, Augmenter, stretch_windows
from predictors.estimator import HyperParams, fit_estimator, load_estimator
from predictors.models import RecurrentEstimator

HP = HyperParams(hidden_size=8, dropout=0.2, epochs=2, window=12, batch_size=32)
ON = AugmentConfig(gain=0.2, offset=0.3)


def _fit(augment: AugmentConfig | None, seed: int = 0):
    return fit_estimator(
        synthetic_dataset(samples_per_state=200),
        "lstm",
        "classification",
        HP,
        seed=seed,
        max_windows=128,
        augment=augment,
    )


def _weights(fit) -> list[torch.Tensor]:
    return [p.detach().clone() for p in fit.estimator.model.state_dict().values()]


def _inputs_seen(augment: AugmentConfig | None) -> dict[bool, list[torch.Tensor]]:
    """The inputs the network was called on during a fit, by its training flag (True: the
    training batches, False: the validation windows)."""
    seen: dict[bool, list[torch.Tensor]] = {True: [], False: []}

    def spy(module: torch.nn.Module, args: tuple) -> None:
        if isinstance(module, RecurrentEstimator):
            seen[module.training].append(args[0].detach().clone())

    handle = torch.nn.modules.module.register_module_forward_pre_hook(spy)
    try:
        _fit(augment)
    finally:
        handle.remove()
    return seen


def test_gain_acts_about_zero_current_and_offset_in_training_sds() -> None:
    center = [0.5, 1.0, 2.0]
    x = 1.0 + torch.rand(64, 10, 3, generator=torch.Generator().manual_seed(0))
    x[:, :, 0] = -0.5  # channel 0 at zero current (scaled: -mean/std)
    gained = Augmenter(AugmentConfig(gain=0.3), center, seed=1)(x)
    assert torch.allclose(gained[:, :, 0], x[:, :, 0], atol=1e-6)
    ratio = (gained[:, :, 1:] + torch.tensor(center[1:])) / (x[:, :, 1:] + torch.tensor(center[1:]))
    assert torch.allclose(ratio, ratio[:, :1], atol=1e-4)  # one gain per window and channel
    assert 0.15 < float(ratio[:, 0].log().std()) < 0.45
    shifted = Augmenter(AugmentConfig(offset=0.5), center, seed=1)(x) - x
    assert torch.allclose(shifted, shifted[:, :1], atol=1e-6)  # one offset per window, channel
    assert 0.3 < float(shifted[:, 0].std()) < 0.7


def test_augmenter_is_reproducible_for_a_seed_and_leaves_the_batch_alone() -> None:
    x = torch.randn(16, 8, 4, generator=torch.Generator().manual_seed(0))
    before = x.clone()
    cfg = AugmentConfig(gain=0.1, offset=0.2, stretch=0.1)
    a = Augmenter(cfg, [0.0] * 4, seed=3)
    b = Augmenter(cfg, [0.0] * 4, seed=3)
    first = [a(x), a(x)]
    assert torch.equal(first[0], b(x)) and torch.equal(first[1], b(x))
    assert not torch.equal(first[0], first[1])  # new draws for every batch
    assert not torch.equal(first[0], Augmenter(cfg, [0.0] * 4, seed=4)(x))
    assert torch.equal(x, before)


def test_stretch_keeps_the_last_sample_and_a_factor_of_one_is_the_identity() -> None:
    x = torch.randn(3, 20, 2, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(stretch_windows(x, torch.ones(3)), x)
    faster = stretch_windows(x, torch.tensor([2.0, 0.5, 1.5]))
    assert torch.allclose(faster[:, -1], x[:, -1])
    assert torch.allclose(faster[0, -2], x[0, -3])  # factor 2: every second sample
    assert torch.allclose(faster[1, -3], x[1, -2])  # factor 0.5: each sample twice
    assert faster.shape == x.shape


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gain": -0.1}, r"augment gain must be a number in \[0, 1.0\]"),
        ({"offset": 4.0}, r"augment offset must be a number in \[0, 3.0\]"),
        ({"stretch": float("nan")}, r"augment stretch must be a number in \[0, 0.5\]"),
        ({"gain": True}, r"augment gain"),
    ],
)
def test_bad_spreads_are_refused_by_name_and_range(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AugmentConfig(**kwargs)


def test_bad_search_ranges_and_uses_are_refused() -> None:
    from predictors.tuning import SearchSpace, TuneSettings, tune

    with pytest.raises(ValueError, match=r"augment_gain range must satisfy 0 <= lo <= hi <= 1.0"):
        SearchSpace(augment_gain=(0.2, 0.1))
    with pytest.raises(ValueError, match=r"augment_offset range .* <= 3.0"):
        SearchSpace(augment_offset=(0.0, 5.0))
    with pytest.raises(ValueError, match="augment must be 'off' or 'search'"):
        SearchSpace().with_augment("on")
    with pytest.raises(ValueError, match="augment needs task='classification'"):
        fit_estimator(synthetic_dataset(), "lstm", "regression", HP, augment=ON)
    with pytest.raises(ValueError, match="augmentation needs task='classification'"):
        tune(
            synthetic_dataset(),
            TuneSettings(task="regression"),
            SearchSpace().with_augment("search"),
        )
    with pytest.raises(ValueError, match="augment must be None or an AugmentConfig"):
        fit_estimator(synthetic_dataset(), "lstm", "classification", HP, augment={"gain": 0.1})


def test_off_by_default_the_fit_is_bit_identical() -> None:
    assert not AugmentConfig().enabled
    plain = _fit(None)
    for a, b in zip(_weights(plain), _weights(_fit(AugmentConfig())), strict=True):
        assert torch.equal(a, b)
    assert "augment" not in plain.estimator.spec.info


def test_augmented_fit_is_reproducible_and_differs_from_the_plain_one() -> None:
    first, again = _fit(ON), _fit(ON)
    for a, b in zip(_weights(first), _weights(again), strict=True):
        assert torch.equal(a, b)
    plain = _weights(_fit(None))
    assert any(not torch.equal(a, b) for a, b in zip(_weights(first), plain, strict=True))
    assert first.estimator.spec.info["augment"] == ON.to_dict()


def test_only_the_training_batches_are_augmented() -> None:
    plain, augmented = _inputs_seen(None), _inputs_seen(ON)
    # the validation windows the network is scored on are the same with and without
    assert len(plain[False]) == len(augmented[False]) > 0
    assert all(torch.equal(a, b) for a, b in zip(plain[False], augmented[False], strict=True))
    # the training batches (same shuffle: the augmentation draws from its own generator) differ
    assert len(plain[True]) == len(augmented[True]) > 0
    for a, b in zip(plain[True], augmented[True], strict=True):
        assert a.shape == b.shape and not torch.allclose(a, b)


def test_saved_estimator_needs_nothing_new_and_predicts_unaugmented(tmp_path) -> None:
    fit = _fit(ON)
    ds = synthetic_dataset(samples_per_state=200)
    X = np.stack([ds.x[i : i + HP.window] for i in range(0, 200, 20)])
    path = fit.estimator.save(tmp_path / "augmented.safetensors")
    loaded = load_estimator(path)
    assert loaded.spec.info["augment"] == ON.to_dict()
    np.testing.assert_array_equal(loaded.predict_proba(X), fit.estimator.predict_proba(X))
    np.testing.assert_array_equal(fit.estimator.predict_proba(X), fit.estimator.predict_proba(X))


def test_search_space_samples_the_spreads_only_when_asked() -> None:
    import optuna

    from predictors.tuning.space import AUGMENT_SEARCH, SearchSpace

    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    assert SearchSpace().suggest_augment(trial) == AugmentConfig() and not trial.params
    space = SearchSpace().with_augment("search")
    assert space.augments and not SearchSpace().augments
    assert space.with_augment("off") == SearchSpace()
    drawn = space.suggest_augment(trial)
    assert set(trial.params) == {"augment_gain", "augment_offset"}
    lo, hi = AUGMENT_SEARCH["augment_gain"]
    assert lo <= drawn.gain == trial.params["augment_gain"] <= hi and drawn.stretch == 0.0
    assert "augment_gain" not in space.suggest(trial).to_dict()


def test_tune_searches_the_augmentation_from_the_command_line(tmp_path) -> None:
    """``scara-pdm tune --augment search``: every trial draws the spreads, the best trial's
    go into the summary and the best estimator's training facts, and its file loads."""
    import json

    import optuna

    from agents.cli import main

    data = synthetic_dataset(samples_per_state=200).save(tmp_path / "data.npz")
    out = tmp_path / "tune"
    args = ["tune", "--data", str(data), "--out", str(out), "--no-progress", "--threads", "1"]
    args += ["--n-trials", "2", "--max-windows", "64", "--windows", "12-16", "--sampler", "random"]
    assert main([*args, "--augment", "search"]) == 0
    summary = json.loads((out / "best-lstm-classification.json").read_text())
    storage = f"sqlite:///{out / 'optuna.db'}"
    (name,) = optuna.get_all_study_names(storage=storage)
    trials = optuna.load_study(study_name=name, storage=storage).trials
    assert all({"augment_gain", "augment_offset"} <= set(t.params) for t in trials)
    best = summary["best_params"]
    assert summary["best_augment"]["gain"] == best["augment_gain"]
    assert "augment_gain" not in summary["best_hyperparams"]
    est = load_estimator(out / "best-lstm-classification.safetensors")
    assert est.spec.info["augment"]["offset"] == best["augment_offset"]
