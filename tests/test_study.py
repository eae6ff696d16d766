"""The study as one function and one command, on a tiny synthetic data set."""

from __future__ import annotations

import dataclasses
import json

import pytest
from model_fixtures import one_torch_thread, synthetic_dataset  # noqa: F401

from agents.cli import main
from predictors.augment import AugmentConfig
from predictors.estimator import HyperParams, load_estimator
from predictors.study import PRESETS, render_report, run_study
from predictors.tuning import SearchSpace

TINY = dataclasses.replace(
    PRESETS["quick"],
    name="tiny",
    hand_tuned=HyperParams(
        learning_rate=1e-2,
        hidden_size=8,
        num_layers=1,
        dropout=0.0,
        batch_size=32,
        epochs=3,
        optimizer="adam",
        window=12,
    ),
    space=SearchSpace(
        learning_rate=(3e-3, 2e-2),
        hidden_size=(4, 12),
        num_layers=(1, 1),
        dropout=(0.0, 0.1),
        batch_size=(32,),
        epochs=(2, 3),
        optimizers=("adam",),
        window=(8, 14),
    ),
    n_trials=2,
    max_train_windows=300,
    minirocket_kernels=84,
    minirocket_max_windows=200,
)
MODELS = ("RNN", "LSTM", "BiLSTM", "BO-RNN", "BO-LSTM", "BO-BiLSTM")


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "tiny.npz"
    synthetic_dataset(samples_per_state=120).save(path)
    return path


def test_run_study_writes_results_report_and_figures(tmp_path, data_file) -> None:
    out = tmp_path / "study"
    results = run_study(TINY, data_file, out, seed=0, progress=False)
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["meta"]["models"] == results["meta"]["models"]
    for name in MODELS:
        entry = on_disk[name]
        cls = entry["classification"]
        for key in ("accuracy", "n_incorrect", "confusion", "ece"):
            assert key in cls
        assert len(cls["confusion"]) == 3
        assert set(entry["regression"]) == {"J1", "J2", "J3", "J4"}
        for joint in entry["regression"].values():
            assert set(joint) == {"rmse", "mae", "r2"}
        assert "epochs" in entry["classification_training"]
    for name in MODELS[3:]:
        bo = on_disk[name]["bo"]
        for key in ("n_trials", "best_params", "epochs_trained_total", "wall_s"):
            assert key in bo
        assert bo["n_trials"] == 4  # two per task
        assert bo["hand_tuned_epochs"] == {"classification": 3, "regression": 3}
    assert on_disk["MiniRocket"]["classification"]["accuracy"] >= 0.0
    assert on_disk["MiniRocket"]["regression"] is None
    assert on_disk["Naive"]["classification"] is None
    assert "r2_over_naive" in on_disk["BO-LSTM"]
    # every model is scored on the same targets
    n = on_disk["meta"]["n_test_targets"]["classification"]
    assert all(
        sum(map(sum, on_disk[m]["classification"]["confusion"])) == n
        for m in (*MODELS, "MiniRocket")
    )
    report = (out / "report.md").read_text()
    assert "BO-LSTM" in report and "MiniRocket" in report and report == render_report(on_disk)
    for fig in (
        "fig5_prediction_vs_actual",
        "fig6_confusion_hand_tuned",
        "fig7_confusion_bo",
        "bo_history",
    ):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 1000
    est = load_estimator(out / "estimators" / "BO-LSTM-classification.safetensors")
    assert est.layer == "lstm"
    # a rerun into the same folder resumes the studies: no new trials
    again = run_study(
        TINY,
        data_file,
        out,
        seed=0,
        progress=False,
        figures=False,
        layers=["lstm"],
        tasks=["classification"],
    )
    assert again["BO-LSTM"]["bo"]["n_trials"] == 2
    # a rerun of some models only may leave the baselines out; the report still renders
    subset = run_study(
        TINY,
        data_file,
        tmp_path / "subset",
        seed=0,
        progress=False,
        layers=["rnn"],
        tasks=["classification"],
        baselines=False,
    )
    assert set(subset["meta"]["models"]) == {"RNN", "BO-RNN"}
    assert "BO-RNN" in (tmp_path / "subset" / "report.md").read_text()


#: run_study's options for one LSTM on the classification task alone, without baselines
LSTM_CLASSIFICATION_ONLY = dict(
    seed=0,
    progress=False,
    figures=False,
    layers=["lstm"],
    tasks=["classification"],
    baselines=False,
)


def test_bo_starts_from_the_hand_tuned_twin_with_each_readout(tmp_path, data_file) -> None:
    preset = dataclasses.replace(
        TINY,
        enqueue_hand_tuned=True,
        space=dataclasses.replace(TINY.space, readouts=("last_mean", "last")),
    )
    res = run_study(preset, data_file, tmp_path, **LSTM_CLASSIFICATION_ONLY)
    history = res["BO-LSTM"]["bo"]["per_task"]["classification"]["history"]
    hand = TINY.hand_tuned.to_dict()
    assert [h["params"]["readout"] for h in history] == ["last", "last_mean"]
    for h in history:
        assert h["params"]["window"] == hand["window"]
        assert h["params"]["learning_rate"] == pytest.approx(hand["learning_rate"])


def test_the_hand_tuned_twin_trains_with_its_augmentation_and_bo_starts_from_it(
    tmp_path, data_file
) -> None:
    searched = TINY.space.with_augment("search")
    plain = run_study(
        dataclasses.replace(TINY, space=searched),
        data_file,
        tmp_path / "a",
        **LSTM_CLASSIFICATION_ONLY,
    )
    preset = dataclasses.replace(
        TINY,
        space=searched,
        enqueue_hand_tuned=True,
        hand_augment=AugmentConfig(gain=0.25, offset=0.9),  # offset outside the searched range
    )
    res = run_study(preset, data_file, tmp_path / "b", **LSTM_CLASSIFICATION_ONLY)
    hand, before = res["LSTM"]["classification_training"], plain["LSTM"]["classification_training"]
    assert hand["augment"] == {"gain": 0.25, "offset": 0.9, "stretch": 0.0}
    assert "augment" not in before
    assert hand["val_loss"] != before["val_loss"]
    first = res["BO-LSTM"]["bo"]["per_task"]["classification"]["history"][0]["params"]
    assert first["augment_gain"] == pytest.approx(0.25)
    assert first["augment_offset"] != pytest.approx(0.9)  # BO drew it inside its range
    with pytest.raises(ValueError, match="hand_augment must be None or an AugmentConfig"):
        dataclasses.replace(TINY, hand_augment={"gain": 0.25})


def test_study_command_quick_path(tmp_path, data_file, capsys) -> None:
    out = tmp_path / "cli"
    code = main(
        [
            "study",
            "--preset",
            "quick",
            "--data",
            str(data_file),
            "--out",
            str(out),
            "--layers",
            "lstm",
            "--tasks",
            "classification",
            "--no-figures",
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert set(results["meta"]["models"]) == {"LSTM", "BO-LSTM", "MiniRocket"}
    assert results["BO-LSTM"]["bo"]["n_trials"] == 5
    assert "BO-LSTM" in capsys.readouterr().out


def test_tune_command_sets_readout_and_input_diff(tmp_path, data_file, capsys) -> None:
    out = tmp_path / "tune"
    code = main(
        [
            "tune",
            "--data",
            str(data_file),
            "--model",
            "lstm",
            "--n-trials",
            "1",
            "--space",
            "quick",
            "--readouts",
            "last_mean",
            "--input-diff",
            "yes",
            "--max-windows",
            "200",
            "--out",
            str(out),
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert code == 0
    est = load_estimator(out / "best-lstm-classification.safetensors")
    assert est.spec.model.readout == "last_mean" and est.spec.model.input_diff
    capsys.readouterr()
    assert (
        main(
            [
                "tune",
                "--data",
                str(data_file),
                "--readouts",
                "max",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        != 0
    )
    assert "readouts must be" in capsys.readouterr().err


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="preset"):
        run_study("huge", "ur3", "/tmp/never")
    with pytest.raises(ValueError, match="layer"):
        run_study(TINY, "ur3", "/tmp/never", layers=["gru"])
    assert main(["study", "--data", "/no/such/file.npz", "--out", "/tmp/never-written"]) == 2
