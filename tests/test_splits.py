"""Grouped splits and cross-validation folds, and the log loader's groups, restarting time and
loud channel pick, on a small synthetic log stored class after class."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from predictors.datasets import (
    ChannelsPickedWarning,
    CurrentDataset,
    fold_dataset,
    load_current_log,
    make_folds,
    split_counts,
    split_spec,
    validation_parts,
)
from predictors.datasets.splits import SplitSpec, parse_cv, validation_rows

CLASSES = ("idle", "load", "fault")
N_RECORDINGS = 5
ROWS = 240
RATE_HZ = 1000.0


def write_log(path, rows: int = ROWS, seed: int = 0) -> pd.DataFrame:
    """Three classes, five recordings each, stored class after class; time restarts at 0 in
    each recording; ``recording`` counts 1..5 within a class, ``run`` is unique (A1 ...);
    ``setpoint`` is a numeric setting that is not a current."""
    rng = np.random.default_rng(seed)
    parts = []
    for k, label in enumerate(CLASSES):
        for r in range(1, N_RECORDINGS + 1):
            t = np.arange(rows) / RATE_HZ
            amp = 1.0 + 0.5 * k + 0.05 * rng.standard_normal()
            freq = 50.0 + 20.0 * k
            phase = rng.uniform(0, 2 * np.pi)
            cols = {
                f"i{ph}": amp * np.sin(2 * np.pi * freq * t + phase + 2 * np.pi * j / 3)
                + 0.05 * rng.standard_normal(rows)
                for j, ph in enumerate("abc")
            }
            parts.append(
                pd.DataFrame(
                    {
                        "time": t,
                        "label": label,
                        "recording": r,
                        "run": f"{label[0].upper()}{r}",
                        "setpoint": float(k),
                        **cols,
                    }
                )
            )
    df = pd.concat(parts, ignore_index=True)
    df.to_csv(path, index=False)
    return df


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "currents.csv"
    write_log(path)
    return path


def load(path, **kw) -> CurrentDataset:
    opts = {
        "label_column": "label",
        "time_column": "time",
        "segment_column": "recording",
        "channels": ["ia", "ib", "ic"],
    }
    return load_current_log(path, **{**opts, **kw})


def test_time_may_restart_in_each_recording(log_path) -> None:
    ds = load(log_path)
    assert len(ds) == len(CLASSES) * N_RECORDINGS * ROWS
    assert ds.n_segments == len(CLASSES) * N_RECORDINGS
    assert ds.sample_rate_hz == pytest.approx(RATE_HZ)
    assert ds.group_names == tuple(str(r) for r in range(1, N_RECORDINGS + 1))
    assert ds.meta["columns"]["group_column"] == "recording"
    # without a recording column, the restart is refused with a hint
    with pytest.raises(ValueError, match="strictly increasing within a recording.*--segment"):
        load_current_log(log_path, label_column="label", time_column="time", channels=["ia"])


def test_numeric_columns_taken_as_currents_are_named_loudly(log_path) -> None:
    with pytest.warns(ChannelsPickedWarning, match=r"'setpoint'.*distinct values") as rec:
        ds = load_current_log(
            log_path, label_column="label", time_column="time", segment_column="recording"
        )
    picked = [w for w in rec if w.category is ChannelsPickedWarning]
    assert "['setpoint', 'ia', 'ib', 'ic']" in str(picked[0].message)
    assert ds.channel_names == ("setpoint", "ia", "ib", "ic")


def test_leave_one_group_out_trains_and_tests_every_class(log_path) -> None:
    ds = load(log_path)
    folds = make_folds(ds, split_spec("leave-one-group-out"))
    assert [f.test_groups for f in folds] == [(str(r),) for r in range(1, N_RECORDINGS + 1)]
    for f in folds:
        counts = split_counts(fold_dataset(ds, f))
        for label in CLASSES:
            assert counts[label]["test"] == ROWS
            assert counts[label]["train"] + counts[label]["validation"] == 4 * ROWS
        assert not f.untrained_classes and not f.untested_classes


def test_group_kfold_is_stratified_and_covers_each_group_once(log_path) -> None:
    ds = load(log_path, group_column="run")
    folds = make_folds(ds, split_spec("group-kfold:5"))
    tested = [g for f in folds for g in f.test_groups]
    assert sorted(tested) == sorted(ds.group_names)  # each group tested exactly once
    for f in folds:
        assert not f.untrained_classes and not f.untested_classes  # one run of each class


def test_a_split_that_leaves_a_class_out_of_training_is_refused(log_path) -> None:
    ds = load(log_path, group_column="run")
    spec = split_spec(test_groups="I1,I2,I3,I4,I5")
    with pytest.raises(ValueError, match=r"fold 0 .*\['idle'\] out of training"):
        make_folds(ds, spec)
    allowed = make_folds(ds, split_spec(spec, allow_missing_classes=True))
    assert allowed[0].untrained_classes == ("idle",)
    with pytest.raises(ValueError, match="not groups of the data"):
        make_folds(ds, split_spec(test_groups="Z9"))
    # the chronological default of a class-after-class log tests the last class only
    default = make_folds(ds, SplitSpec())
    assert default[0].untested_classes == ("idle", "load")
    # and with a larger test part the last class never trains: refused
    tail = load(log_path, group_column="run", test_fraction=0.4)
    assert make_folds(tail, SplitSpec(), check=False)[0].untrained_classes == ("fault",)
    with pytest.raises(ValueError, match=r"\['fault'\] out of training"):
        make_folds(tail, SplitSpec())


def test_validation_by_whole_training_groups(log_path) -> None:
    ds = load(log_path, group_column="run")
    spec = split_spec("group-kfold:5", validation="groups")
    for f in make_folds(ds, spec):
        fds = fold_dataset(ds, f, spec)
        val = validation_rows(fds)
        assert val is not None and val.any()
        assert not (val & (fds.split == 1)).any()  # validation never touches the test part
        val_groups = {fds.group_names[g] for g in np.unique(fds.group[val])}
        assert val_groups == set(f.validation_groups)
        assert not val_groups & set(f.test_groups)
        counts = split_counts(fds)
        for label in CLASSES:  # every class fits, validates and is tested
            assert min(counts[label].values()) > 0
        fit, check = validation_parts(fds)
        assert np.array_equal(check.split == 0, val)
        assert np.array_equal(fit.split == 0, (fds.split == 0) & ~val)


def test_saved_groups_round_trip(tmp_path, log_path) -> None:
    ds = load(log_path, group_column="run")
    back = CurrentDataset.load(ds.save(tmp_path / "ds.npz"))
    assert back.group_names == ds.group_names
    assert np.array_equal(back.group, ds.group)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("group-kfold:1", "K >= 2"),
        ("group-kfold:x", "K >= 2"),
        ("kfold", "holdout, leave-one-group-out or group-kfold:K"),
    ],
)
def test_bad_cv_text(text, match) -> None:
    with pytest.raises(ValueError, match=match):
        parse_cv(text)


def test_bad_specs(log_path) -> None:
    with pytest.raises(ValueError, match="cannot be combined"):
        split_spec("leave-one-group-out", test_groups="1")
    with pytest.raises(ValueError, match="validation must be one of"):
        split_spec("holdout", validation="middle")
    ds = load(log_path)
    with pytest.raises(ValueError, match=r"K <= the number of groups \(5\)"):
        make_folds(ds, split_spec("group-kfold:6"))


def test_fit_estimator_validates_on_the_validation_groups(log_path, monkeypatch) -> None:
    """With validation groups, the network fits on the other training groups' windows alone
    and early stopping scores the validation groups' windows."""
    from predictors import training
    from predictors.estimator import HyperParams, fit_estimator
    from predictors.task_windows import build_windows

    seen = []
    split = training.chronological_split

    def spy(*args, **kwargs):
        seen.append(split(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(training, "chronological_split", spy)

    ds = load(log_path, group_column="run")
    spec = split_spec("group-kfold:5", validation="groups")
    fds = fold_dataset(ds, make_folds(ds, spec)[0], spec)
    fit_part, check_part = validation_parts(fds)
    hp = HyperParams(hidden_size=4, window=20, epochs=1, batch_size=64)
    fit = fit_estimator(fds, "lstm", "classification", hp, seed=0, progress=False)
    n_fit = build_windows([fit_part], 20, "classification", 0)[0].shape[0]
    n_check = build_windows([check_part], 20, "classification", 0)[0].shape[0]
    assert n_check > 0
    assert fit.estimator.spec.info["n_train_windows"] == n_fit
    fitted, validated = seen[-1]
    assert (fitted.size, validated.size) == (n_fit, n_check)
    assert validated.min() == n_fit  # the validation groups' windows, after the fitting ones


def test_validation_rotations_are_disjoint_choices_that_keep_every_class(log_path) -> None:
    """Rotation r validates on other whole training groups than rotation 0, each still leaves
    every class training rows, and a data set switched to rotation r validates on exactly
    its groups."""
    from predictors.datasets.splits import validation_rotation_count, with_validation_rotation

    ds = load(log_path, group_column="run")
    spec = split_spec("group-kfold:5", validation="groups", val_rotations=3)
    assert "rotated over 3 disjoint choices" in spec.rule("run")
    for f in make_folds(ds, spec):
        rotations = f.validation_rotations
        assert len(rotations) == 3 and rotations[0] == f.validation_groups
        assert len({g for r in rotations for g in r}) == sum(len(r) for r in rotations)
        fds = fold_dataset(ds, f, spec)
        assert validation_rotation_count(fds) == 3
        assert f.to_dict()["validation_rotations"] == [list(r) for r in rotations]
        for r, groups in enumerate(rotations):
            turned = with_validation_rotation(fds, r + 3)  # cyclic
            val = validation_rows(turned)
            assert {turned.group_names[g] for g in np.unique(turned.group[val])} == set(groups)
            assert not set(groups) & set(f.test_groups)
            for label in CLASSES:
                assert min(split_counts(turned)[label].values()) > 0


def test_bad_rotations_are_refused_with_the_option_named(log_path) -> None:
    with pytest.raises(ValueError, match="needs validation='groups'"):
        split_spec("group-kfold:5", val_rotations=2)
    with pytest.raises(ValueError, match="val_rotations must be an integer >= 1"):
        split_spec("group-kfold:5", validation="groups", val_rotations=0)
    ds = load(log_path, group_column="run")  # 4 training groups of each class per fold
    with pytest.raises(ValueError, match="lower --val-rotations"):
        make_folds(ds, split_spec("group-kfold:5", validation="groups", val_rotations=5))


def _two_rotations_and_a_tiny_space(log_path):
    """Fold 0 of five with two rotations of validation groups, and a one-epoch search space."""
    from predictors.tuning import SearchSpace

    ds = load(log_path, group_column="run")
    spec = split_spec("group-kfold:5", validation="groups", val_rotations=2)
    fds = fold_dataset(ds, make_folds(ds, spec)[0], spec)
    space = SearchSpace(
        learning_rate=(1e-3, 1e-2),
        hidden_size=(4, 4),
        dropout=(0.0, 0.0),
        batch_size=(64,),
        epochs=(1, 1),
        optimizers=("adam",),
        window=(20, 20),
    )
    return fds, space


def test_a_trial_scores_the_mean_over_rotations_and_members_take_them_in_turn(
    log_path, tmp_path
) -> None:
    """With two rotations every trial trains twice and returns the mean of the two best
    validation losses; the two members of the final ensemble validate on different groups."""
    from predictors.tuning import TuneSettings, tune

    fds, space = _two_rotations_and_a_tiny_space(log_path)
    settings = TuneSettings(n_trials=2, sampler="random", ensemble_size=2)
    res = tune(fds, settings, space, out_dir=tmp_path, save=False, progress=False)
    for row in res.history:
        losses = row["rotation_val_losses"]
        assert len(losses) == 2 and losses[0] != losses[1]
        assert row["value"] == pytest.approx(sum(losses) / 2)
    members = res.estimator.members
    windows = [m.spec.info["n_train_windows"] for m in members]
    losses = [m.spec.info["best_val_loss"] for m in members]
    assert len(members) == 2 and losses[0] != losses[1]
    assert windows[0] > 0 and windows[1] > 0


def test_trial_ensembles_score_every_member_and_become_the_final_fit(log_path, tmp_path) -> None:
    """With ``trial_ensemble`` every trial trains the whole seed ensemble (member ``i`` on
    rotation ``i``) and returns the mean of its members' best validation losses; the best
    trial's networks are the final estimator (their validation losses are the trial's)."""
    from predictors.tuning import TuneSettings, tune

    fds, space = _two_rotations_and_a_tiny_space(log_path)
    settings = TuneSettings(n_trials=2, sampler="random", ensemble_size=2, trial_ensemble=True)
    res = tune(fds, settings, space, out_dir=tmp_path, save=False, progress=False)
    for row in res.history:
        losses = row["member_val_losses"]
        assert len(losses) == 2 and losses[0] != losses[1] and row["rotation_val_losses"] is None
        assert row["value"] == pytest.approx(sum(losses) / 2)
    best = next(r for r in res.history if r["number"] == res.best_trial)
    members = res.estimator.members
    assert [m.spec.info["seed"] for m in members] == [0, 1]
    assert [m.spec.info["best_val_loss"] for m in members] == pytest.approx(
        best["member_val_losses"]
    )
    # a trial's cost is its networks' epochs together
    assert best["epochs_trained"] == sum(m.spec.info["epochs_trained"] for m in members)
    with pytest.raises(ValueError, match="ensemble_size >= 2"):
        TuneSettings(trial_ensemble=True)
