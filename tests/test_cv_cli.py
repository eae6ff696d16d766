"""From a CSV stored class after class to a cross-validated study through the command line:
``dataset --from-log`` and ``study --cv leave-one-group-out`` on a tiny budget, and the
refusals of bad split and log options."""

from __future__ import annotations

import dataclasses
import json

import pytest
from model_fixtures import one_torch_thread  # noqa: F401
from test_splits import CLASSES, N_RECORDINGS, write_log
from test_study import TINY

from agents.cli import main
from predictors.study import run_study

LOG_ARGS = [
    "--label-column",
    "label",
    "--time-column",
    "time",
    "--segment-column",
    "recording",
    "--channels",
    "ia,ib,ic",
]
TINY_STUDY = [
    "--preset",
    "quick",
    "--layers",
    "rnn",
    "--tasks",
    "classification,regression",
    "--trials",
    "1",
    "--windows",
    "10-16",
    "--max-windows",
    "200",
    "--threads",
    "1",
    "--no-figures",
    "--no-progress",
]


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cvlog") / "currents.csv"
    write_log(path, rows=160)
    return path


def check_cv_results(out, tasks=("classification", "regression")) -> dict:
    """results.json and report.md of a leave-one-recording-out study on the fixture log."""
    results = json.loads((out / "results.json").read_text())
    cv = results["cv"]
    assert cv["kind"] == "leave-one-group-out" and cv["n_folds"] == N_RECORDINGS
    assert cv["group_column"] == "recording"
    assert [f["test_groups"] for f in cv["folds"]] == [[str(r)] for r in range(1, 6)]
    for f in cv["folds"]:  # every class trained on and tested in every fold
        assert set(f["counts"]) == set(CLASSES)
        for c in f["counts"].values():
            assert c["train"] > 0 and c["validation"] > 0 and c["test"] == 160
        assert f["untrained_classes"] == [] and f["untested_classes"] == []
    if "classification" in tasks:
        for name in ("RNN", "BO-RNN", "MiniRocket"):
            cls = results[name]["classification"]
            assert len(cls["fold_accuracy"]) == N_RECORDINGS
            assert cls["accuracy"] == pytest.approx(sum(cls["fold_accuracy"]) / N_RECORDINGS)
            assert cls["accuracy_sd"] >= 0.0
            n = results["meta"]["n_test_targets"]["classification"]
            assert sum(map(sum, cls["confusion"])) == n
    if "regression" in tasks:
        for name in ("RNN", "BO-RNN", "Naive"):
            reg = results[name]["regression_mean"]
            assert len(reg["fold_r2"]) == N_RECORDINGS and "r2_sd" in reg
    assert len(results["folds"]) == N_RECORDINGS
    assert (out / "folds" / "fold-4" / "optuna.db").is_file()
    report = (out / "report.md").read_text()
    assert "## Split" in report and "leave-one-group-out" in report
    row = next(line for line in report.splitlines() if line.startswith("| idle |"))
    assert row.count("/ 160 |") == N_RECORDINGS  # test samples of idle in each fold
    assert "± " in report
    return results


def test_run_study_leave_one_group_out(tmp_path, log_path) -> None:
    """The library on a tiny budget: every class in every fold, the cv section, per-fold
    accuracies and the report's counts (the command line's whole path is the slow test)."""
    tiny = dataclasses.replace(TINY, n_trials=1)
    options = {
        "label_column": "label",
        "time_column": "time",
        "segment_column": "recording",
        "channels": ["ia", "ib", "ic"],
    }
    run_study(
        tiny,
        log_path,
        tmp_path / "study",
        layers=["rnn"],
        tasks=["classification"],
        cv="leave-one-group-out",
        figures=False,
        progress=False,
        log_options=options,
    )
    check_cv_results(tmp_path / "study", tasks=("classification",))


@pytest.mark.slow
def test_dataset_then_study_leave_one_group_out(tmp_path, log_path, capsys) -> None:
    data = tmp_path / "ds.npz"
    assert main(["dataset", "--from-log", str(log_path), "--out", str(data), *LOG_ARGS]) == 0
    captured = capsys.readouterr()
    assert "written:" in captured.out
    out = tmp_path / "study"
    code = main(
        ["study", "--data", str(data), "--out", str(out), "--cv", "leave-one-group-out"]
        + TINY_STUDY
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "leave-one-group-out" in printed and "over 5 folds" in printed
    check_cv_results(out)


def test_study_takes_the_log_options_and_refuses_a_class_missing_split(
    tmp_path, log_path, capsys
) -> None:
    # straight from the CSV; run ids name one class's recordings: test on them all is refused
    args = ["study", "--data", str(log_path), "--out", str(tmp_path / "s"), *LOG_ARGS]
    code = main([*args, "--group-column", "run", "--test-groups", "I1,I2,I3,I4,I5", *TINY_STUDY])
    assert code == 2
    assert "['idle'] out of training" in capsys.readouterr().err
    assert not (tmp_path / "s" / "results.json").exists()
    # the dataset command refuses it too, before writing anything
    out = tmp_path / "refused.npz"
    code = main(
        ["dataset", "--from-log", str(log_path), "--out", str(out), *LOG_ARGS]
        + ["--group-column", "run", "--test-groups", "I1,I2,I3,I4,I5"]
    )
    assert code == 2 and "out of training" in capsys.readouterr().err
    assert not out.exists()


def test_dataset_with_cv_saves_the_spec_and_prints_the_folds(tmp_path, log_path, capsys) -> None:
    data = tmp_path / "ds.npz"
    code = main(
        ["dataset", "--from-log", str(log_path), "--out", str(data), *LOG_ARGS]
        + ["--group-column", "run", "--cv", "group-kfold:5"]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert printed.count("fold ") >= N_RECORDINGS and "StratifiedGroupKFold" in printed
    from predictors.datasets import CurrentDataset

    ds = CurrentDataset.load(data)
    assert ds.meta["cv"]["cv"] == "group-kfold:5"
    assert len(ds.group_names) == len(CLASSES) * N_RECORDINGS


def test_loud_channel_pick_in_the_dataset_command(tmp_path, log_path, capsys) -> None:
    data = tmp_path / "ds.npz"
    code = main(
        ["dataset", "--from-log", str(log_path), "--out", str(data)]
        + ["--label-column", "label", "--time-column", "time", "--segment-column", "recording"]
    )
    assert code == 0
    err = capsys.readouterr().err
    assert "taken as a current channel" in err and "'setpoint'" in err


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--cv", "group-kfold:1"], "--cv"),
        (["--cv", "kfold"], "--cv"),
        (["--windows", "30-10"], "--windows"),
        (["--windows", "0-10"], "--windows"),
        (["--sample-rate-hz", "-5"], "--sample-rate-hz"),
        (["--trials", "0"], "--trials"),
    ],
)
def test_bad_options_name_the_option(extra, match, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["study", "--data", "x.csv", *extra])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


def test_log_options_refused_for_the_simulator(tmp_path, capsys) -> None:
    assert main(["study", "--data", "study", "--label-column", "x", "--out", str(tmp_path)]) == 2
    assert "--label-column apply to a log file" in capsys.readouterr().err


def test_dataset_keeps_rotated_validation_and_refuses_it_without_groups(
    tmp_path, log_path, capsys
) -> None:
    data = tmp_path / "ds.npz"
    split = ["--group-column", "run", "--cv", "group-kfold:5", "--val-rotations", "2"]
    args = ["dataset", "--from-log", str(log_path), "--out", str(data), *LOG_ARGS, *split]
    assert main(args) == 2
    assert "needs validation='groups'" in capsys.readouterr().err and not data.exists()
    assert main([*args, "--validation", "groups"]) == 0
    from predictors.datasets import CurrentDataset

    assert CurrentDataset.load(data).meta["cv"]["val_rotations"] == 2
