"""Seed ensembles from the command line: ``tune --ensemble-seeds K`` writes one ensemble
estimator file (format 2) that the loader and the observation wrapper take and whose outputs
are its members' mean, with the members' seeds and scores in the summary; ``study
--ensemble-seeds K`` scores each member beside its ensemble; K = 1 is the single network."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from model_fixtures import one_torch_thread, synthetic_dataset  # noqa: F401
from test_wrappers import RMS_CHANNELS

from agents.cli import main
from predictors.datasets import CurrentDataset
from predictors.estimator import EnsembleEstimator, Estimator, build_windows, load_estimator
from predictors.metrics import accuracy
from predictors.tuning import TuneSettings
from predictors.wrappers import EstimatorObservation

TUNE = [
    "tune",
    "--model",
    "rnn",
    "--sampler",
    "random",
    "--n-trials",
    "1",
    "--space",
    "quick",
    "--windows",
    "8-12",
    "--max-windows",
    "200",
    "--seed",
    "3",
    "--threads",
    "1",
    "--no-progress",
]
STUDY = [
    "study",
    "--preset",
    "quick",
    "--layers",
    "rnn",
    "--trials",
    "1",
    "--windows",
    "8-12",
    "--max-windows",
    "200",
    "--threads",
    "1",
    "--no-figures",
    "--no-progress",
]
ESTIMATOR = "best-rnn-classification"


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    """A small labelled data set whose channels are ScaraCurrent-v0's rms channels."""
    ds = dataclasses.replace(synthetic_dataset(samples_per_state=120), channel_names=RMS_CHANNELS)
    return ds.save(tmp_path_factory.mktemp("data") / "syn.npz")


@pytest.fixture(scope="module")
def tuned(tmp_path_factory, data_file):
    """The folders of one tune with a single network and one with a 2-seed ensemble."""
    single = tmp_path_factory.mktemp("single")
    ensemble = tmp_path_factory.mktemp("ensemble")
    assert main([*TUNE, "--data", str(data_file), "--out", str(single)]) == 0
    argv = [*TUNE, "--data", str(data_file), "--out", str(ensemble), "--ensemble-seeds", "2"]
    assert main(argv) == 0
    return single, ensemble


def test_tune_with_one_seed_writes_the_single_network_file(tuned) -> None:
    single, _ = tuned
    est = load_estimator(single / f"{ESTIMATOR}.safetensors")
    assert type(est) is Estimator
    assert est.spec.format_version == 1 and est.spec.ensemble_seeds == ()
    assert "ensemble_seeds" not in est.spec.to_json()
    assert "ensemble" not in json.loads((single / f"{ESTIMATOR}.json").read_text())


def test_tune_ensemble_file_loads_and_averages_its_members(tuned, data_file) -> None:
    single, folder = tuned
    est = load_estimator(folder / f"{ESTIMATOR}.safetensors", task="classification")
    assert isinstance(est, EnsembleEstimator)
    assert est.spec.format_version == 2 and est.spec.ensemble_seeds == (3, 4)
    X, y, _ = build_windows(CurrentDataset.load(data_file), est.window, "classification", 1)
    probs = [m.predict_proba(X) for m in est.members]
    np.testing.assert_allclose(est.predict_proba(X), np.mean(probs, axis=0), atol=1e-6)
    assert not np.allclose(probs[0], probs[1], atol=1e-3)  # two seeds, two networks
    # the first member is the best trial's network: the single-network tune's, weight for weight
    alone = load_estimator(single / f"{ESTIMATOR}.safetensors")
    for a, b in zip(
        alone.model.state_dict().values(), est.members[0].model.state_dict().values(), strict=True
    ):
        np.testing.assert_array_equal(a.numpy(), b.numpy())
    summary = json.loads((folder / f"{ESTIMATOR}.json").read_text())
    ens = summary["ensemble"]
    assert ens["seeds"] == [3, 4] and [m["seed"] for m in ens["members"]] == [3, 4]
    assert ens["n_test_windows"] == X.shape[0]
    assert ens["test_accuracy"] == pytest.approx(accuracy(y, np.mean(probs, axis=0).argmax(1)))
    for member, p in zip(ens["members"], probs, strict=True):
        assert member["test_accuracy"] == pytest.approx(accuracy(y, p.argmax(1)))
        assert member["best_val_loss"] > 0 and member["epochs_trained"] >= 1
    scores = [m["test_accuracy"] for m in ens["members"]]
    assert ens["member_test_accuracy_mean"] == pytest.approx(np.mean(scores))
    assert ens["member_test_accuracy_sd"] == pytest.approx(np.std(scores, ddof=1))
    assert summary["estimator_path"].endswith(f"{ESTIMATOR}.safetensors")


def _state_probs(make_env, classifier, steps: int = 2) -> np.ndarray:
    env = EstimatorObservation(make_env(), classifier)
    obs, _ = env.reset(seed=5)
    rows = [obs["state_probs"]]
    for _ in range(steps):
        obs, *_ = env.step(0)
        rows.append(obs["state_probs"])
    return np.array(rows)


def test_the_observation_wrapper_streams_the_ensemble_as_its_members_mean(tuned, make_env) -> None:
    path = tuned[1] / f"{ESTIMATOR}.safetensors"
    together = _state_probs(make_env, path)
    members = [_state_probs(make_env, m) for m in load_estimator(path).members]
    np.testing.assert_allclose(together.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(together, np.mean(members, axis=0), atol=1e-5)


def test_study_with_two_seeds_scores_every_member(tmp_path, data_file, capsys) -> None:
    out = tmp_path / "study"
    argv = [*STUDY, "--data", str(data_file), "--out", str(out), "--ensemble-seeds", "2"]
    assert main(argv) == 0
    assert "over 2 seeds" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["meta"]["preset"]["ensemble_size"] == 2
    for name in ("RNN", "BO-RNN"):
        cls = results[name]["classification"]
        reg = results[name]["regression_mean"]
        for entry, key in ((cls, "accuracy"), (reg, "r2")):
            scores = entry[f"member_{key}"]
            assert entry["ensemble_seeds"] == [0, 1] and len(scores) == 2
            assert entry[f"member_{key}_mean"] == pytest.approx(np.mean(scores))
            assert entry[f"member_{key}_sd"] == pytest.approx(np.std(scores, ddof=1))
    for name in ("MiniRocket", "Naive"):
        entry = results[name].get("classification") or results[name]["regression_mean"]
        assert not any(k.startswith("member_") for k in entry)
    # the members' accuracies are those of the saved ensemble's networks on the common targets
    est = load_estimator(out / "estimators" / "BO-RNN-classification.safetensors")
    assert isinstance(est, EnsembleEstimator)
    ds = CurrentDataset.load(data_file)
    longest = results["MiniRocket"]["classification_training"]["window"]
    *_, common = build_windows(ds, longest, "classification", 1, return_keys=True)
    X, y, _, keys = build_windows(ds, est.window, "classification", 1, return_keys=True)
    keep = np.isin(keys, common)
    member_acc = [accuracy(y[keep], m.predict(X[keep])) for m in est.members]
    assert results["BO-RNN"]["classification"]["member_accuracy"] == pytest.approx(member_acc)
    assert keep.sum() == results["meta"]["n_test_targets"]["classification"]
    report = (out / "report.md").read_text()
    assert "## Seed ensembles" in report and "| BO-RNN | accuracy |" in report


def test_study_without_the_flag_fits_single_networks(tmp_path, data_file) -> None:
    out = tmp_path / "study"
    argv = [*STUDY, "--tasks", "classification", "--data", str(data_file), "--out", str(out)]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert "member_accuracy" not in results["BO-RNN"]["classification"]
    assert "Seed ensembles" not in (out / "report.md").read_text()
    est = load_estimator(out / "estimators" / "BO-RNN-classification.safetensors")
    assert type(est) is Estimator and est.spec.format_version == 1


@pytest.mark.parametrize("size", [0, 17, 2.0, "2"])
def test_the_settings_refuse_an_ensemble_size_out_of_range(size) -> None:
    with pytest.raises(ValueError, match=r"ensemble_size must be an integer in 1\.\.16"):
        TuneSettings(ensemble_size=size)


def test_cross_validated_members_are_each_seeds_mean_over_folds(tmp_path) -> None:
    from test_splits import write_log
    from test_study import TINY

    from predictors.study import run_study

    log = tmp_path / "log.csv"
    write_log(log, rows=120)
    options = {
        "label_column": "label",
        "time_column": "time",
        "segment_column": "recording",
        "channels": ["ia", "ib", "ic"],
    }
    preset = dataclasses.replace(TINY, n_trials=1, ensemble_size=2)
    results = run_study(
        preset,
        log,
        tmp_path / "study",
        seed=1,
        layers=["rnn"],
        cv="group-kfold:2",
        figures=False,
        progress=False,
        log_options=options,
    )
    for name in ("RNN", "BO-RNN"):
        for entry, key in (
            (results[name]["classification"], "accuracy"),
            (results[name]["regression_mean"], "r2"),
        ):
            per_fold = np.array(entry[f"fold_member_{key}"])
            assert per_fold.shape == (2, 2)  # folds x seeds
            assert entry["ensemble_seeds"] == [1, 2]
            assert entry[f"member_{key}"] == pytest.approx(per_fold.mean(axis=0).tolist())
            assert entry[f"member_{key}_sd"] == pytest.approx(
                np.std(entry[f"member_{key}"], ddof=1)
            )
