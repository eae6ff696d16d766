"""Saved estimators: round trip, refusal of corrupt, tampered and foreign files, streaming."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from model_fixtures import one_torch_thread, synthetic_dataset  # noqa: F401
from safetensors.torch import save

from predictors.estimator import (
    Estimator,
    EstimatorSpec,
    HyperParams,
    Scaling,
    build_windows,
    fit_estimator,
    load_estimator,
    save_estimator,
)
from predictors.models import ModelConfig, build_model


def _estimator(
    layer: str = "lstm",
    task: str = "classification",
    window: int = 12,
    seed: int = 0,
    readout: str = "last",
    input_diff: bool = False,
) -> Estimator:
    torch.manual_seed(seed)
    n_out = 3 if task == "classification" else 4
    cfg = ModelConfig(
        layer=layer,
        task=task,
        n_inputs=4,
        n_outputs=n_out,
        hidden_size=8,
        num_layers=2,
        dropout=0.1,
        readout=readout,
        input_diff=input_diff,
    )
    spec = EstimatorSpec(
        model=cfg,
        hyperparams=HyperParams(
            hidden_size=8,
            num_layers=2,
            dropout=0.1,
            window=window,
            epochs=5,
            readout=readout,
            input_diff=input_diff,
        ),
        scaling=Scaling(mean=(0.1, 0.2, -0.1, 0.0), std=(1.0, 2.0, 0.5, 1.5)),
        channel_names=("J1", "J2", "J3", "J4"),
        label_names=("S1", "S2", "S3"),
        sample_rate_hz=20.0,
        filter_n=12,
        sensor_mode="rms",
    )
    return Estimator(build_model(cfg), spec)


def _stream(est: Estimator, seq: np.ndarray, sizes: list[int]) -> np.ndarray:
    state = est.init_state()
    outs, start = [], 0
    for n in sizes:
        out, state = est.step(seq[start : start + n], state)
        outs.append(out)
        start += n
    assert start == len(seq)
    assert state.n_seen == len(seq)
    return np.concatenate(outs)


@pytest.mark.parametrize("layer", ["rnn", "lstm", "bilstm"])
@pytest.mark.parametrize("task", ["classification", "regression"])
@pytest.mark.parametrize("readout,input_diff", [("last", False), ("last_mean", True)])
def test_round_trip(tmp_path, layer: str, task: str, readout: str, input_diff: bool) -> None:
    est = _estimator(layer, task, readout=readout, input_diff=input_diff)
    path = save_estimator(tmp_path / "e.safetensors", est)
    assert [p.name for p in tmp_path.iterdir()] == ["e.safetensors"]  # no temp file left
    back = load_estimator(path)
    assert back.spec == est.spec
    windows = np.random.default_rng(0).standard_normal((7, 12, 4)).astype(np.float32)
    np.testing.assert_array_equal(back.predict(windows), est.predict(windows))
    if task == "classification":
        p = back.predict_proba(windows)
        assert p.shape == (7, 3)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-6)
    else:
        assert back.predict(windows).shape == (7, 4)
        with pytest.raises(ValueError, match="classification"):
            back.predict_proba(windows)


def test_metadata_is_plain_json(tmp_path) -> None:
    path = save_estimator(tmp_path / "e.safetensors", _estimator())
    from safetensors import safe_open

    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()["scara_pdm"])
    for key in (
        "format_version",
        "task",
        "architecture",
        "hyperparameters",
        "filter_n",
        "window",
        "scaling",
        "channel_names",
        "label_names",
        "sample_rate_hz",
        "sensor_mode",
    ):
        assert key in meta
    assert meta["filter_n"] == 12 and meta["window"] == 12 and meta["sensor_mode"] == "rms"
    assert meta["architecture"]["layer"] == "lstm"


@pytest.mark.parametrize("layer", ["rnn", "lstm"])
@pytest.mark.parametrize("input_diff", [False, True])
def test_streaming_equals_whole_sequence(layer: str, input_diff: bool) -> None:
    for task in ("classification", "regression"):
        est = _estimator(layer, task, input_diff=input_diff)
        seq = np.random.default_rng(1).standard_normal((53, 4)).astype(np.float32)
        whole, _ = est.step(seq, est.init_state())
        streamed = _stream(est, seq, [1, 1, 5, 13, 2, 31])
        np.testing.assert_allclose(streamed, whole, rtol=1e-5, atol=1e-6)
        # and the last output equals the window prediction over the whole sequence
        last = est.predict_proba(seq) if task == "classification" else est.predict(seq)
        np.testing.assert_allclose(whole[-1], last[0], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("layer,readout", [("bilstm", "last"), ("lstm", "last_mean")])
def test_non_causal_models_stream_on_a_sliding_window(layer: str, readout: str) -> None:
    est = _estimator(layer, "classification", window=10, readout=readout)
    seq = np.random.default_rng(2).standard_normal((40, 4)).astype(np.float32)
    streamed = _stream(est, seq, [3, 4, 1, 20, 12])
    wins = np.lib.stride_tricks.sliding_window_view(seq, 10, axis=0).transpose(0, 2, 1)
    np.testing.assert_allclose(streamed[9:], est.predict_proba(wins), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(streamed[4], est.predict_proba(seq[:5])[0], rtol=1e-5, atol=1e-6)


def test_step_validates_input() -> None:
    est = _estimator()
    with pytest.raises(ValueError, match="shape"):
        est.step(np.zeros((3, 5)), est.init_state())
    with pytest.raises(ValueError, match="finite"):
        est.step(np.full((2, 4), np.nan), est.init_state())
    with pytest.raises(ValueError, match="state"):
        est.step(np.zeros((2, 4)), None)
    with pytest.raises(ValueError, match="windows"):
        est.predict(np.zeros((2, 12, 3)))


def test_missing_file(tmp_path) -> None:
    with pytest.raises(FileNotFoundError):
        load_estimator(tmp_path / "none.safetensors")


def test_corrupt_and_truncated_files_are_refused(tmp_path) -> None:
    path = save_estimator(tmp_path / "e.safetensors", _estimator())
    data = path.read_bytes()
    (tmp_path / "trunc.safetensors").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.safetensors").write_bytes(b"\x00\x01not a safetensors file" * 10)
    for name in ("trunc.safetensors", "junk.safetensors"):
        with pytest.raises(ValueError, match="safetensors"):
            load_estimator(tmp_path / name)


def test_tampered_weights_are_refused(tmp_path) -> None:
    path = save_estimator(tmp_path / "e.safetensors", _estimator())
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF  # one byte of the last tensor
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="integrity"):
        load_estimator(path)


def _rewrite(path, tensors: dict, meta_update: dict | None = None, digest: bool = True) -> None:
    """Write a file with edited metadata and a digest that matches it (a well-formed file of
    another kind, not a tampered one)."""
    from safetensors import safe_open

    from predictors import estimator_file

    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()["scara_pdm"])
    meta.update(meta_update or {})
    text = json.dumps(meta, sort_keys=True)
    md = {"scara_pdm": text}
    if digest:
        md["sha256"] = estimator_file.digest(text, tensors)
    path.write_bytes(save(tensors, metadata=md))


def test_other_architecture_is_refused(tmp_path) -> None:
    lstm = save_estimator(tmp_path / "lstm.safetensors", _estimator("lstm"))
    with pytest.raises(ValueError, match="'lstm' estimator, not 'rnn'"):
        load_estimator(lstm, layer="rnn")
    with pytest.raises(ValueError, match="not 'regression'"):
        load_estimator(lstm, task="regression")
    # metadata says LSTM, weights are an RNN's
    rnn_tensors = {k: v.contiguous() for k, v in _estimator("rnn").model.state_dict().items()}
    _rewrite(lstm, rnn_tensors)
    with pytest.raises(ValueError, match="do not fit"):
        load_estimator(lstm)


def test_other_format_or_version_is_refused(tmp_path) -> None:
    path = save_estimator(tmp_path / "e.safetensors", _estimator())
    tensors = {k: v.contiguous() for k, v in _estimator().model.state_dict().items()}
    _rewrite(path, tensors, {"format_version": 99})
    with pytest.raises(ValueError, match="format_version"):
        load_estimator(path)
    _rewrite(path, tensors, {"format": "something-else", "format_version": 1})
    with pytest.raises(ValueError, match="not a scara-pdm-estimator"):
        load_estimator(path)
    plain = tmp_path / "plain.safetensors"
    plain.write_bytes(save(tensors))
    with pytest.raises(ValueError, match="not a scara-pdm-estimator"):
        load_estimator(plain)
    _rewrite(path, tensors, {"format": "scara-pdm-estimator", "architecture": {"layer": "gru"}})
    with pytest.raises(ValueError, match="layer"):
        load_estimator(path)


def test_fit_estimator_on_a_data_set(tmp_path) -> None:
    ds = synthetic_dataset(samples_per_state=150)
    hp = HyperParams(hidden_size=8, epochs=4, window=10, learning_rate=1e-2, batch_size=32)
    fit = fit_estimator(ds, "lstm", "classification", hp, seed=0)
    est = fit.estimator
    assert est.spec.filter_n == 12 and est.spec.sensor_mode == "rms"
    assert est.label_names == ds.label_names and est.channel_names == ds.channel_names
    X, y, _ = build_windows(ds, 10, "classification", 1)
    assert X.shape[1:] == (10, 4) and (est.predict(X) == y).mean() > 0.6
    again = fit_estimator(ds, "lstm", "classification", hp, seed=0).estimator
    np.testing.assert_array_equal(again.predict_proba(X), est.predict_proba(X))
    back = load_estimator(est.save(tmp_path / "fit.safetensors"), layer="lstm")
    np.testing.assert_array_equal(back.predict_proba(X), est.predict_proba(X))


def test_subsampled_windows_keep_a_validation_split() -> None:
    """A subsample of long windows still gives training and validation windows that do not
    overlap in time: no training window ends within a window's length of a validation one."""
    from predictors.estimator import overlap_gap
    from predictors.training import chronological_split

    ds = synthetic_dataset(samples_per_state=150)
    X, _, groups, keys = build_windows(
        ds, 40, "classification", 0, max_windows=60, return_keys=True
    )
    gap = overlap_gap(groups, keys, 40, 0.2)
    train, val = chronological_split(groups, 0.2, gap)
    for g in np.unique(groups):
        t, v = keys[train][groups[train] == g], keys[val][groups[val] == g]
        if t.size and v.size:
            assert v.min() - t.max() >= 40
    assert overlap_gap(groups, np.arange(groups.size), 40, 0.2) > 0


def test_a_subsample_keeps_the_same_targets_for_every_window() -> None:
    """Trials with different windows train and validate on the same target rows (not an even
    stride over a window-dependent count, which can lock onto a periodic current's phase)."""
    from predictors.training import chronological_split

    ds = synthetic_dataset(samples_per_state=600)
    kept = {}
    for window in (10, 12, 30):
        _, _, groups, keys = build_windows(
            ds, window, "classification", 0, max_windows=300, return_keys=True
        )
        _, val = chronological_split(groups, 0.2, 0)
        kept[window] = (set(keys), set(keys[val]))
        assert np.unique(np.diff(np.sort(keys))).size > 3  # no fixed stride
    for window in (12, 30):
        same = len(kept[10][0] & kept[window][0]) / len(kept[10][0])
        same_val = len(kept[10][1] & kept[window][1]) / len(kept[10][1])
        assert same > 0.9 and same_val > 0.9, (window, same, same_val)

    hp = HyperParams(hidden_size=8, epochs=2, window=40, learning_rate=1e-2, batch_size=16)
    fit = fit_estimator(ds, "lstm", "classification", hp, seed=0, max_windows=60)
    assert fit.estimator.spec.hyperparams.window == 40


def _front_estimator(seed: int, recording_norm: str = "none") -> Estimator:
    """A small LSTM with a front-end (and, when asked, normalisation per recording)."""
    from predictors.scaling import RecordingNorm

    torch.manual_seed(seed)
    front = {"front_channels": 5, "front_kernel": 3, "front_stride": 2, "front_layers": 2}
    cfg = ModelConfig(n_inputs=4, n_outputs=3, hidden_size=8, **front)
    scaling = Scaling(mean=(0.1, 0.2, -0.1, 0.0), std=(1.0, 2.0, 0.5, 1.5))
    spec = EstimatorSpec(
        model=cfg,
        hyperparams=HyperParams(hidden_size=8, window=16, recording_norm=recording_norm, **front),
        scaling=scaling,
        channel_names=("J1", "J2", "J3", "J4"),
        label_names=("S1", "S2", "S3"),
        sample_rate_hz=250.0,
        recording_norm=None if recording_norm == "none" else RecordingNorm(recording_norm, scaling),
    )
    return Estimator(build_model(cfg), spec)


def test_plain_files_stay_format_1_and_a_format_1_file_loads(tmp_path) -> None:
    """A plain single model is written as version 1, without the keys that version 2 added,
    so that code from before version 2 reads it; such a file loads as the same model."""
    from safetensors import safe_open

    est = _estimator()
    path = save_estimator(tmp_path / "v1.safetensors", est)
    with safe_open(str(path), "pt") as f:
        meta = json.loads(f.metadata()["scara_pdm"])
    assert meta["format_version"] == 1
    assert "front_channels" not in meta["architecture"] and "recording_norm" not in meta
    assert "recording_norm" not in meta["hyperparameters"] and "ensemble_seeds" not in meta
    back = load_estimator(path)
    assert back.spec == est.spec and not back.spec.model.front_end.enabled
    tensors = {k: v.contiguous() for k, v in est.model.state_dict().items()}
    _rewrite(path, tensors, {"ensemble_seeds": [0, 1]})  # a version-1 file with new content
    with pytest.raises(ValueError, match="format_version 1 file cannot hold"):
        load_estimator(path)
    _rewrite(path, tensors, {"format_version": 3})
    with pytest.raises(ValueError, match=r"format_version 3 is not supported.*\[1, 2\]"):
        load_estimator(path)


@pytest.mark.parametrize("recording_norm", ["none", "standardize"])
def test_front_end_model_round_trip_and_stream(tmp_path, recording_norm: str) -> None:
    from safetensors import safe_open

    est = _front_estimator(0, recording_norm)
    path = save_estimator(tmp_path / "f.safetensors", est)
    with safe_open(str(path), "pt") as f:
        assert json.loads(f.metadata()["scara_pdm"])["format_version"] == 2
    back = load_estimator(path)
    assert back.spec == est.spec and back.spec.model.front_end.hop == 4
    seq = np.random.default_rng(3).standard_normal((40, 4)).astype(np.float32)
    normed = back.spec.normalise_recording(seq)  # windows are cut from the normalised recording
    view = np.lib.stride_tricks.sliding_window_view(normed, 16, axis=0).transpose(0, 2, 1)
    windows = np.ascontiguousarray(view)
    np.testing.assert_array_equal(back.predict_proba(windows), est.predict_proba(windows))
    # a front-end model streams on a sliding window, normalising the recording as it goes
    streamed = _stream(back, seq, [5, 11, 24])
    np.testing.assert_allclose(streamed[15:], est.predict_proba(windows), atol=1e-5)
    if recording_norm == "none":
        np.testing.assert_array_equal(normed, seq)
    else:
        assert not np.allclose(normed, seq)


def test_recording_norm_must_agree_with_the_hyperparameters() -> None:
    est = _front_estimator(0, "center")
    import dataclasses

    with pytest.raises(ValueError, match="recording_norm"):
        dataclasses.replace(est.spec, recording_norm=None)
    with pytest.raises(ValueError, match="recording_norm"):
        dataclasses.replace(est.spec, hyperparams=HyperParams(recording_norm="standardize"))


def test_ensemble_averages_its_members_and_round_trips(tmp_path) -> None:
    import dataclasses

    from predictors.estimator import EnsembleEstimator

    members = [_front_estimator(seed) for seed in (0, 1, 2)]
    spec = dataclasses.replace(members[0].spec, ensemble_seeds=(0, 1, 2))
    ens = EnsembleEstimator(members, spec)
    windows = np.random.default_rng(4).standard_normal((9, 16, 4)).astype(np.float32)
    each = np.stack([m.predict_proba(windows) for m in members])
    assert not np.allclose(each[0], each[1])  # the members differ
    np.testing.assert_allclose(ens.predict_proba(windows), each.mean(axis=0), rtol=1e-6)
    np.testing.assert_array_equal(ens.predict(windows), each.mean(axis=0).argmax(axis=1))
    path = ens.save(tmp_path / "ens.safetensors")
    assert [p.name for p in tmp_path.iterdir()] == ["ens.safetensors"]
    back = load_estimator(path, layer="lstm")
    assert isinstance(back, EnsembleEstimator) and back.spec == spec and len(back.members) == 3
    np.testing.assert_array_equal(back.predict_proba(windows), ens.predict_proba(windows))
    seq = windows[0]
    out, state = back.step(seq, back.init_state())
    assert len(state) == 3
    np.testing.assert_allclose(out[-1], ens.predict_proba(seq[None])[0], atol=1e-5)
    # a member's weights missing from the file is refused
    from safetensors.torch import load as load_bytes

    tensors = {
        k: v for k, v in load_bytes(path.read_bytes()).items() if not k.startswith("member2.")
    }
    _rewrite(path, tensors)
    with pytest.raises(ValueError, match="do not fit"):
        load_estimator(path)
    with pytest.raises(ValueError, match="one member per seed"):
        EnsembleEstimator(members[:2], spec)
    with pytest.raises(ValueError, match="ensemble_seeds"):
        dataclasses.replace(spec, ensemble_seeds=(0,))


def test_regression_ensemble_averages_outputs_in_amperes() -> None:
    import dataclasses

    from predictors.estimator import EnsembleEstimator

    members = [_estimator(task="regression", seed=s) for s in (0, 1)]
    spec = dataclasses.replace(members[0].spec, ensemble_seeds=(3, 7))
    ens = EnsembleEstimator(members, spec)
    windows = np.random.default_rng(5).standard_normal((6, 12, 4)).astype(np.float32)
    want = (members[0].predict(windows) + members[1].predict(windows)) / 2
    np.testing.assert_allclose(ens.predict(windows), want, rtol=1e-5)
    with pytest.raises(ValueError, match="classification"):
        ens.predict_proba(windows)


def test_fit_ensemble_with_front_end_and_recording_norm(tmp_path) -> None:
    from predictors.estimator import fit_ensemble

    ds = synthetic_dataset(samples_per_state=150)
    hp = HyperParams(
        hidden_size=8,
        epochs=3,
        window=12,
        learning_rate=1e-2,
        batch_size=32,
        front_channels=4,
        front_stride=2,
        recording_norm="center",
    )
    ens, fits = fit_ensemble(ds, "lstm", "classification", hp, seeds=(0, 1))
    assert ens.spec.ensemble_seeds == (0, 1) and len(fits) == 2
    assert ens.spec.recording_norm is not None and ens.spec.recording_norm.mode == "center"
    assert [m["seed"] for m in ens.spec.info["members"]] == [0, 1]
    X, _, _ = build_windows(ds, 12, "classification", 1)
    p = ens.predict_proba(X)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-5)
    back = load_estimator(ens.save(tmp_path / "e.safetensors"))
    np.testing.assert_array_equal(back.predict_proba(X), p)
    with pytest.raises(ValueError, match="seeds"):
        fit_ensemble(ds, "lstm", "classification", hp, seeds=(0,))
