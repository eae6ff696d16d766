"""Bayesian optimisation: a real Optuna study (GP sampler) in SQLite, resumed; pruning; two
workers on one study; a worker killed by SIGKILL."""

from __future__ import annotations

import dataclasses
import importlib.util
import re

import pytest
from model_fixtures import (  # noqa: F401
    check_sigkill_worker,
    check_two_workers,
    one_torch_thread,
    synthetic_dataset,
)
from optuna.trial import TrialState

from agents.cli import main
from predictors.estimator import load_estimator
from predictors.tuning import (
    SearchSpace,
    TuneSettings,
    make_sampler,
    resolve_storage,
    split_trials,
    tune,
)

TINY = SearchSpace(
    learning_rate=(1e-3, 2e-2),
    hidden_size=(4, 12),
    num_layers=(1, 1),
    dropout=(0.0, 0.2),
    batch_size=(32,),
    epochs=(2, 3),
    optimizers=("adam",),
    window=(8, 12),
)


@pytest.fixture(scope="module")
def small_ds():
    return synthetic_dataset(samples_per_state=150)


@pytest.fixture(scope="module")
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "syn.npz"
    synthetic_dataset(samples_per_state=120).save(path)
    return path


def test_gp_study_in_sqlite_resumes(tmp_path, small_ds) -> None:
    settings = TuneSettings(
        layer="lstm", task="classification", sampler="gp", n_trials=3, n_startup_trials=2, seed=0
    )
    first = tune(small_ds, settings, TINY, out_dir=tmp_path, progress=False)
    assert (tmp_path / "optuna.db").is_file()
    assert first.storage.startswith("sqlite:///")
    assert first.n_trials == 3
    assert first.epochs_trained_total >= 3
    est = load_estimator(first.estimator_path, layer="lstm", task="classification")
    assert est.window == first.best_hyperparams.window
    assert (tmp_path / "best-lstm-classification.json").is_file()
    # resumed: one more trial is added to the same study (the GP now models the history)
    second = tune(
        small_ds,
        settings.__class__(**{**settings.__dict__, "n_trials": 1}),
        TINY,
        out_dir=tmp_path,
        progress=False,
    )
    assert second.n_trials == 4
    assert [h["number"] for h in second.history] == [0, 1, 2, 3]
    # a target total only runs what is missing; nothing when reached
    third = tune(small_ds, settings, TINY, out_dir=tmp_path, total_trials=5, progress=False)
    assert third.n_trials == 5
    fourth = tune(
        small_ds,
        settings,
        TINY,
        out_dir=tmp_path,
        total_trials=5,
        progress=False,
        build_estimator=False,
    )
    assert fourth.n_trials == 5 and fourth.estimator is None
    assert fourth.best_value <= first.best_value


#: Six epochs, so that the pruner sees a trial long enough to judge it.
PRUNING_SPACE = SearchSpace(
    learning_rate=(1e-5, 3e-2),
    hidden_size=(4, 16),
    num_layers=(1, 1),
    dropout=(0.0, 0.0),
    batch_size=(32,),
    epochs=(6, 6),
    optimizers=("adam", "sgd"),
    window=(10, 10),
)


@pytest.mark.parametrize("sampler", ["random", "gp"])
def test_poor_trial_is_pruned(tmp_path, small_ds, sampler: str) -> None:
    space = PRUNING_SPACE
    good = {"learning_rate": 2e-2, "hidden_size": 16, "optimizer": "adam"}
    poor = {"learning_rate": 1e-5, "hidden_size": 4, "optimizer": "sgd"}
    settings = TuneSettings(
        layer="lstm",
        task="classification",
        sampler=sampler,
        n_trials=3,
        pruner_startup_trials=2,
        pruner_warmup_epochs=1,
        patience=10,
        enqueue=(good, {**good, "hidden_size": 12}, poor),
    )
    res = tune(small_ds, settings, space, out_dir=tmp_path, save=False, progress=False)
    assert [h["pruned"] for h in res.history] == [False, False, True]
    assert res.n_pruned == 1 and res.n_complete == 2
    assert 1 <= res.history[2]["epochs_trained"] < 6
    states = [h["state"] for h in res.history]
    if sampler == "gp":
        # GPSampler ignores PRUNED trials; the stopped trial is completed with its value so
        # far, so that the GP learns the region is poor
        assert states == ["COMPLETE"] * 3
        assert res.history[2]["value"] > max(h["value"] for h in res.history[:2])
    else:
        assert states == ["COMPLETE", "COMPLETE", "PRUNED"]


def test_readout_is_searched_and_saved(tmp_path, small_ds) -> None:
    space = SearchSpace(
        **{**TINY.__dict__, "readouts": ("last", "last_mean"), "input_diffs": (False, True)}
    )
    settings = TuneSettings(
        layer="lstm",
        task="classification",
        sampler="random",
        n_trials=2,
        enqueue=(
            {"readout": "last", "input_diff": False},
            {"readout": "last_mean", "input_diff": True},
        ),
    )
    res = tune(small_ds, settings, space, out_dir=tmp_path, progress=False)
    assert [h["params"]["readout"] for h in res.history] == ["last", "last_mean"]
    assert [h["params"]["input_diff"] for h in res.history] == [False, True]
    est = load_estimator(res.estimator_path)
    assert est.spec.model.readout == res.best_hyperparams.readout == res.best_params["readout"]
    assert est.spec.model.input_diff == res.best_params["input_diff"]
    assert est.spec.model.causal == (est.spec.model.readout == "last")
    with pytest.raises(ValueError, match="readouts"):
        SearchSpace(readouts=("max",))
    with pytest.raises(ValueError, match="input_diffs"):
        SearchSpace(input_diffs=())


def test_storage_forms(tmp_path) -> None:
    assert resolve_storage(None, tmp_path) == f"sqlite:///{tmp_path.resolve()}/optuna.db"
    assert resolve_storage("postgresql://u@h/db", tmp_path).endswith("://u@h/db")
    assert resolve_storage("postgresql://u@h/db", tmp_path).startswith("postgresql")
    assert resolve_storage("postgresql+psycopg2://u@h/db", tmp_path) == (
        "postgresql+psycopg2://u@h/db"
    )
    assert resolve_storage(tmp_path / "s.journal", tmp_path).startswith("journal:")
    assert resolve_storage(f"journal:{tmp_path}/x.log", tmp_path).endswith("x.log")
    assert resolve_storage(tmp_path / "a.db", tmp_path).startswith("sqlite:///")
    with pytest.raises(ValueError, match="storage"):
        resolve_storage("study.txt", tmp_path)


def test_settings_and_samplers_validate() -> None:
    with pytest.raises(ValueError, match="sampler"):
        TuneSettings(sampler="cmaes")
    with pytest.raises(ValueError, match="grace_period"):
        TuneSettings(heartbeat_interval=10, grace_period=5)
    with pytest.raises(ValueError, match="layer"):
        TuneSettings(layer="gru")
    with pytest.raises(ValueError, match="learning_rate"):
        SearchSpace(learning_rate=(1e-2, 1e-3))
    from optuna.samplers import GPSampler, RandomSampler, TPESampler

    assert isinstance(make_sampler("gp", 0, 3), GPSampler)
    assert isinstance(make_sampler("tpe", 0, 3), TPESampler)
    assert isinstance(make_sampler("random", 0, 3), RandomSampler)
    assert TuneSettings().sampler == "gp"
    assert split_trials(5, 2) == [3, 2] and split_trials(1, 3) == [1]


def test_two_local_workers_share_a_sqlite_study(tmp_path, small_ds) -> None:
    settings = TuneSettings(layer="rnn", task="classification", sampler="random", n_trials=4)
    res = tune(small_ds, settings, TINY, out_dir=tmp_path, workers=2, progress=False)
    numbers = [h["number"] for h in res.history]
    assert sorted(numbers) == [0, 1, 2, 3]
    assert len({h["worker"] for h in res.history}) == 2
    assert all(h["state"] in ("COMPLETE", "PRUNED") for h in res.history)
    assert res.estimator_path is not None and res.estimator_path.is_file()


def test_two_worker_processes_share_a_journal_study(tmp_path, data_file) -> None:
    check_two_workers(f"journal:{tmp_path / 'study.journal'}", "journal-two", data_file, tmp_path)


def test_sigkilled_worker_trial_is_failed_and_retried(tmp_path) -> None:
    data = tmp_path / "big.npz"
    synthetic_dataset(samples_per_state=800).save(data)
    check_sigkill_worker(f"sqlite:///{tmp_path / 'kill.db'}", "killed", data, tmp_path)
    from model_fixtures import load_trials

    trials = load_trials(f"sqlite:///{tmp_path / 'kill.db'}", "killed")
    assert sum(t.state == TrialState.COMPLETE for t in trials) >= 2


# --------------------------------------------------------------------------------------
# Bad input to ``scara-pdm tune``: one line on stderr, exit code 2, before any data or trial
# --------------------------------------------------------------------------------------
def run_tune_cli(tmp_path, capsys, *args: str) -> tuple[int, list[str]]:
    """``scara-pdm tune`` on a data file that does not exist (so an error must come before the
    data are read); returns the exit code and the lines on stderr."""
    code = main(
        [
            "tune",
            "--data",
            str(tmp_path / "never-read.npz"),
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
            *args,
        ]
    )
    return code, capsys.readouterr().err.strip().splitlines()


def test_unreachable_postgres_storage_fails_at_once_in_one_line(
    tmp_path, capsys, monkeypatch
) -> None:
    if importlib.util.find_spec("psycopg2") is None and importlib.util.find_spec("psycopg") is None:
        pytest.skip("no PostgreSQL driver installed (the postgres extra)")
    import predictors.tuning.storage as storage

    pauses: list[float] = []
    monkeypatch.setattr(storage.time, "sleep", pauses.append)
    code, err = run_tune_cli(tmp_path, capsys, "--storage", "postgresql://x:secret@127.0.0.1:1/db")
    assert pauses == []  # no retry, as for a schema race: a refused connection is final
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("scara-pdm tune: error: storage postgresql")
    assert "x:***@127.0.0.1:1/db" in err[0] and "cannot connect" in err[0]
    assert "secret" not in err[0]


@pytest.mark.parametrize(
    "name, option",
    [("optuna.db", None), ("study.sqlite", "--storage"), ("study.journal", "--journal")],
)
def test_a_storage_file_of_another_kind_is_named(tmp_path, capsys, name, option) -> None:
    folder = tmp_path / "out" if option is None else tmp_path
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text("not a study\n")
    args = () if option is None else (option, str(folder / name))
    code, err = run_tune_cli(tmp_path, capsys, *args)
    assert code == 2 and len(err) == 1, err
    assert str(folder / name) in err[0]
    kind = "Optuna journal file" if name.endswith(".journal") else "SQLite database / Optuna"
    assert f"not an {kind}" in err[0]


def test_an_unknown_storage_kind_lists_the_accepted_ones(tmp_path, capsys) -> None:
    code, err = run_tune_cli(tmp_path, capsys, "--storage", "foo://bar")
    assert code == 2 and len(err) == 1, err
    assert "'foo://bar'" in err[0]
    for kind in (".db", "journal:PATH", "sqlite:///PATH", "postgresql://USER@HOST/DB"):
        assert kind in err[0]


def test_zero_trials_on_a_new_study_says_there_is_nothing_to_save(tmp_path, capsys) -> None:
    code, err = run_tune_cli(tmp_path, capsys, "--n-trials", "0", "--study-name", "fresh")
    assert code == 2 and len(err) == 1, err
    assert "'fresh'" in err[0] and "no finished trial" in err[0]
    assert "no best estimator to save" in err[0] and "--n-trials" in err[0]
    import optuna

    storage = resolve_storage(None, tmp_path / "out")
    assert optuna.get_all_study_names(storage=storage) == []  # no empty study left behind
    with pytest.raises(ValueError, match="no finished trial"):
        tune([], TuneSettings(n_trials=0), TINY, out_dir=tmp_path / "out", progress=False)


@pytest.mark.parametrize(
    "args",
    [
        ("tune", "--n-trials", "-1"),
        ("tune", "--total-trials", "0"),
        ("tune", "--workers", "0"),
        ("tune", "--timeout", "-5"),
        ("tune", "--timeout", "nan"),
        ("tune", "--max-retry", "-1"),
        ("tune", "--heartbeat-interval", "0"),
        ("tune", "--seed", "-1"),
        ("study", "--threads", "0"),
        ("study", "--seed", "x"),
    ],
)
def test_negative_counts_are_refused_by_the_parser(capsys, args) -> None:
    with pytest.raises(SystemExit) as info:
        main(list(args))
    assert info.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    # an option with an alias is named with it (``--n-trials/--trials``)
    assert re.match(rf"scara-pdm {args[0]}: error: argument {args[1]}(/--[\w-]+)?: must be", last)


def test_the_sampler_settings_follow_the_budget() -> None:
    """GP and TPE start with ``startup_trials`` random trials: a third of the budget, 2..10
    (the GP's first trials are then random search's of the same seed)."""
    assert TuneSettings(n_trials=30).startup_trials == 10
    assert TuneSettings(n_trials=12).startup_trials == 4
    assert TuneSettings(n_trials=5).startup_trials == 2
    assert TuneSettings(n_trials=30, n_startup_trials=3).startup_trials == 3
    gp = make_sampler("gp", 7, TuneSettings(n_trials=30).startup_trials)
    assert gp._n_startup_trials == 10
    assert make_sampler("tpe", 7, 4)._n_startup_trials == 4


def test_a_gp_tune_gives_no_greenlet_warning(tmp_path) -> None:
    """Optuna's GP sampler logs, once per process, that without ``greenlet`` it falls back to
    sequential L-BFGS-B; a fresh process running a GP tune must not."""
    import subprocess
    import sys
    from pathlib import Path

    tests_dir = Path(__file__).resolve().parent
    script = f"""
import sys
sys.path[:0] = [{str(tests_dir)!r}, {str(tests_dir.parent)!r}]
from model_fixtures import synthetic_dataset
from predictors.tuning import SearchSpace, TuneSettings, tune
space = SearchSpace(learning_rate=(1e-3, 2e-2), hidden_size=(4, 8), num_layers=(1, 1),
                    dropout=(0.0, 0.2), batch_size=(32,), epochs=(1, 2), optimizers=("adam",),
                    window=(8, 10))
settings = TuneSettings(layer="lstm", task="classification", sampler="gp", n_trials=3,
                        n_startup_trials=1, pruner="none")
res = tune(synthetic_dataset(samples_per_state=100), settings, space, out_dir={str(tmp_path)!r},
           save=False, build_estimator=False, progress=False)
print("trials", res.n_trials)
"""
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "trials 3" in proc.stdout
    assert "greenlet" not in proc.stderr.lower(), proc.stderr


def test_a_diverged_trial_the_pruner_stops_is_not_a_point_for_the_gp(
    tmp_path, small_ds, monkeypatch
) -> None:
    """A trial whose every validation loss is non-finite and which the pruner stops fails
    (NaN, with the reason), instead of completing with the pruner's placeholder 1e30, which
    would swamp GPSampler's standardisation of the values."""
    from predictors.training import EpochRecord
    from predictors.tuning import objective

    real = objective.fit_with_settings

    def diverging(datasets, settings, hp, callback=None):
        if hp.learning_rate < 1e-4:  # the third, enqueued trial diverges from its first epoch
            for epoch in range(1, hp.epochs + 1):
                callback(EpochRecord(epoch, float("nan"), float("nan"), None, 0.0))
        return real(datasets, settings, hp, callback=callback)

    monkeypatch.setattr(objective, "fit_with_settings", diverging)
    space = dataclasses.replace(PRUNING_SPACE, optimizers=("adam",))
    good = {"learning_rate": 2e-2, "hidden_size": 16}
    settings = TuneSettings(
        layer="lstm",
        task="classification",
        sampler="gp",
        n_trials=3,
        pruner_startup_trials=2,
        pruner_warmup_epochs=1,
        patience=10,
        enqueue=(good, {**good, "hidden_size": 12}, {**good, "learning_rate": 1e-5}),
    )
    res = tune(small_ds, settings, space, out_dir=tmp_path, save=False, progress=False)
    assert [h["state"] for h in res.history] == ["COMPLETE", "COMPLETE", "FAIL"]
    assert all(h["value"] is None or h["value"] < 1e3 for h in res.history)
