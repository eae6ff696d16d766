"""The estimator benchmarks' command lines: ``--ensemble-seeds K`` (1..16) and the validation
kind are parsed, refused in one line when bad, and reach the study (``run_study``), whose
seed ensembles and validation groups the benchmarks report."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from model_fixtures import one_torch_thread  # noqa: F401
from script_loader import load_script

from predictors.estimator import HyperParams
from predictors.tuning import SearchSpace
from predictors.tuning.space import AUGMENT_SEARCH


def _load(name: str):
    return load_script(f"benchmarks/{name}.py")


@pytest.fixture(scope="module")
def recurrent():
    return _load("recurrent_vs_minirocket")


@pytest.fixture(scope="module")
def ur3():
    return _load("study_ur3")


def _refused(parse, argv, capsys, *words) -> None:
    with pytest.raises(SystemExit) as exc:
        parse(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    for w in words:
        assert w in err


def test_recurrent_benchmark_validates_on_whole_recordings_by_default(recurrent) -> None:
    args = recurrent.parse_args([])
    assert (args.validation, args.ensemble_seeds, args.folds) == ("groups", 1, args.recordings)
    args = recurrent.parse_args(["--ensemble-seeds", "3", "--folds", "2", "--validation", "tail"])
    assert (args.validation, args.ensemble_seeds, args.folds) == ("tail", 3, 2)
    assert recurrent.bench_preset(4, 3).ensemble_size == 3
    assert recurrent.bench_preset(4, 3).n_trials == 4


def test_recurrent_benchmark_augments_both_lstms_by_default(recurrent, capsys) -> None:
    assert recurrent.parse_args([]).augment == "fixed"
    fixed = recurrent.bench_preset(4, 1)
    gain = recurrent.HAND_AUGMENT.gain
    assert fixed.hand_augment == recurrent.HAND_AUGMENT and gain > 0
    assert fixed.space.augment_gain == (gain, gain)  # every BO trial as the hand-tuned twin
    search = recurrent.bench_preset(4, 1, "search").space
    assert search.augment_gain == AUGMENT_SEARCH["augment_gain"]
    assert search.augment_gain[0] <= gain <= search.augment_gain[1]
    off = recurrent.bench_preset(4, 1, "off")
    assert off.hand_augment is None and not off.space.augments
    with pytest.raises(ValueError, match="augment must be one of"):
        recurrent.bench_preset(4, 1, "on")
    _refused(recurrent.parse_args, ["--samples", "599"], capsys, "--samples", ">= 600")


@pytest.mark.parametrize("size", ["0", "17", "two", "1.5"])
def test_both_benchmarks_refuse_an_ensemble_size_outside_1_to_16(
    recurrent, ur3, capsys, size
) -> None:
    for parse in (recurrent.parse_args, ur3.parse_args):
        _refused(parse, ["--ensemble-seeds", size], capsys, "--ensemble-seeds", "1..16", repr(size))


def test_trial_ensembles_need_an_ensemble_and_reach_the_preset(recurrent, ur3, capsys) -> None:
    for parse in (recurrent.parse_args, ur3.parse_args):
        _refused(parse, ["--trial-ensembles"], capsys, "--trial-ensembles", "--ensemble-seeds >= 2")
        assert parse(["--trial-ensembles", "--ensemble-seeds", "3"]).trial_ensembles
    assert recurrent.bench_preset(4, 3, trial_ensemble=True).trial_ensemble
    with pytest.raises(ValueError, match="ensemble_size >= 2"):
        recurrent.bench_preset(4, 1, trial_ensemble=True)


def test_recurrent_benchmark_refuses_folds_it_cannot_form(recurrent, capsys) -> None:
    _refused(recurrent.parse_args, ["--folds", "6"], capsys, "--folds", "1..5")
    _refused(recurrent.parse_args, ["--folds", "0"], capsys, "--folds")
    _refused(recurrent.parse_args, ["--recordings", "2"], capsys, "--recordings", ">= 3")
    assert recurrent.parse_args(["--recordings", "2", "--validation", "tail"]).folds == 2
    _refused(recurrent.parse_args, ["--validation", "middle"], capsys, "--validation")
    assert recurrent.parse_args(["--val-rotations", "2"]).val_rotations == 2
    _refused(recurrent.parse_args, ["--val-rotations", "5"], capsys, "--val-rotations", "<= 4")
    argv = ["--val-rotations", "2", "--validation", "tail"]
    _refused(recurrent.parse_args, argv, capsys, "--val-rotations", "--validation groups")


def test_ur3_benchmark_passes_its_sizes_to_the_study_preset(ur3, capsys) -> None:
    args = ur3.parse_args(["--ensemble-seeds", "4", "--layers", "lstm", "--trials", "2"])
    preset = ur3.preset_of(args)
    assert (preset.ensemble_size, preset.n_trials, args.layers) == (4, 2, ["lstm"])
    assert ur3.preset_of(ur3.parse_args([])).ensemble_size == 1
    _refused(ur3.parse_args, ["--layers", "rnn"], capsys, "--layers", "lstm")
    _refused(ur3.parse_args, ["--layers", "gru"], capsys, "layer must be one of")


@pytest.fixture(scope="module")
def tiny_log(recurrent):
    """Three simulator recordings of every state, 60 samples each."""
    return recurrent.record_log(first_seed=0, n_recordings=3, samples=60)


def tiny_preset(recurrent, ensemble_size: int):
    """The benchmark's preset made small: short windows, no front-end, one BO trial."""
    hand = HyperParams(
        learning_rate=3e-3, hidden_size=8, dropout=0.0, batch_size=32, epochs=2, window=12
    )
    space = SearchSpace(
        learning_rate=(1e-3, 1e-2),
        hidden_size=(8, 8),
        dropout=(0.0, 0.0),
        batch_size=(32,),
        epochs=(2, 2),
        optimizers=("adam",),
        window=(10, 12),
    )
    return dataclasses.replace(
        recurrent.bench_preset(1, ensemble_size),
        hand_tuned=hand,
        space=space,
        max_train_windows=64,
        minirocket_kernels=84,
        minirocket_max_windows=64,
    )


def test_the_log_has_one_group_per_recording(recurrent, tiny_log) -> None:
    assert tiny_log.group_names == ("recording 0", "recording 1", "recording 2")
    assert np.bincount(tiny_log.group).tolist() == [360, 360, 360]
    assert tiny_log.meta["recording_seeds"] == [0, 1, 2]
    spec = recurrent.fold_spec(tiny_log, 1, "groups")
    assert spec.test_groups == ("recording 1",) and spec.validation == "groups"


def test_a_tiny_run_fits_seed_ensembles_and_validates_on_a_whole_recording(
    recurrent, tiny_log
) -> None:
    out = recurrent.run(tiny_log, tiny_preset(recurrent, 2), [0, 2], 1, "groups", threads=1)
    assert set(out["acc"]) == {"MiniRocket", "LSTM", "BO-LSTM"}
    for a in out["acc"].values():
        assert a.shape == (2, 1) and np.all((a >= 0) & (a <= 1))
    # K = 2 reached the library: each LSTM is an ensemble of the seeds i*K, i*K + 1
    assert out["ensemble_seeds"] == {0: [0, 1], 2: [2, 3]}
    for m in out["members"].values():
        assert m.shape == (2, 1, 2) and np.all((m >= 0) & (m <= 1))
    # fold 0 tests recording 0; the last training recording validates
    assert out["validation_groups"] == [["recording 2"]]


def test_a_tiny_run_with_two_rotations_validates_on_both_training_recordings(
    recurrent, tiny_log
) -> None:
    out = recurrent.run(
        tiny_log, tiny_preset(recurrent, 2), [0, 2], 1, "groups", threads=1, val_rotations=2
    )
    assert out["validation_groups"] == [["recording 2 | recording 1"]]
    assert np.isfinite(out["acc"]["BO-LSTM"]).all()
    assert np.isfinite(out["members"]["BO-LSTM"]).all()


def test_a_tiny_run_with_tail_validation_fits_single_networks(recurrent, tiny_log) -> None:
    out = recurrent.run(tiny_log, tiny_preset(recurrent, 1), [0, 1], 1, "tail", threads=1)
    assert out["validation_groups"] == [[]] and out["members"] == {}
    assert out["ensemble_seeds"] == {}
    assert np.isfinite(out["acc"]["BO-LSTM"]).all()


def _ur3_available() -> bool:
    from predictors.datasets import ur3 as ur3_log

    try:
        ur3_log.find_ur3_file()
    except FileNotFoundError:
        return False
    return True


@pytest.mark.slow  # about 30 s: the quick preset's MiniRocket, figures and two tasks
@pytest.mark.skipif(not _ur3_available(), reason="UR3 CobotOps file not available")
def test_a_tiny_ur3_run_reports_its_seed_ensembles_and_goal_lines(ur3, tmp_path, capsys) -> None:
    argv = ["--layers", "lstm", "--trials", "1", "--max-windows", "64", "--ensemble-seeds", "2"]
    assert ur3.main([*argv, "--threads", "1", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split(":")[0] for line in lines[-3:]] == [
        "bo_lstm_r2_over_naive",
        "bo_lstm_minus_minirocket_accuracy",
        "bo_lstm_r2",
    ]
    assert any(line.startswith("BO-LSTM     accuracy  ensemble") for line in lines)
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["meta"]["preset"]["ensemble_size"] == 2
    assert results["BO-LSTM"]["classification"]["ensemble_seeds"] == [0, 1]
    assert "BO-RNN" not in results


def test_the_paired_line_gives_each_seed_and_the_t_interval(recurrent) -> None:
    line = recurrent.paired_over_seeds(np.array([0.8, 0.7, 0.6]), np.array([0.7, 0.7, 0.7]))
    # differences +0.1, 0, -0.1: sd 0.1, t(0.975, 2) = 4.303, half-width 4.303 * 0.1 / sqrt(3)
    assert line == "per seed [+0.100, +0.000, -0.100], mean +0.000, 95 % interval [-0.248, +0.248]"
