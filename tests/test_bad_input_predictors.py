"""Bad input to the predictors fails at once with one line that names what is wrong.

Output paths that cannot take a file, an environment that is not ScaraCurrent-v0, sizes past
their documented bounds, tuning options that every trial would fail on, a foreign journal
file (left byte for byte as it was), an estimator of the wrong kind and a window longer than
every segment: each is refused before any long work, with exit code 2 from ``scara-pdm``.
No test trains a model.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
from model_fixtures import one_torch_thread, synthetic_dataset  # noqa: F401
from test_tuning import TINY

import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
from agents.cli import main
from predictors.datasets import make_windows, record_study_dataset
from predictors.datasets.atomic import atomic_write
from predictors.limits import MAX_SAMPLES_PER_STATE
from predictors.task_windows import build_windows
from predictors.tuning import TuneSettings, resolve_storage, tune
from predictors.wrappers import EstimatorObservation


def run_cli(capsys, *args: str) -> tuple[int, list[str]]:
    """``scara-pdm ARGS``: the exit code and the lines on stderr (argparse's usage included)."""
    try:
        code = main(list(args))
    except SystemExit as exit_:
        code = exit_.code
    return code, capsys.readouterr().err.strip().splitlines()


def assert_one_error_line(code: int, err: list[str], command: str, *parts: str) -> None:
    assert code == 2, err
    assert len(err) == 1, err
    assert err[0].startswith(f"scara-pdm {command}: error: ")
    for part in parts:
        assert part in err[0], err[0]


@pytest.fixture(scope="module")
def log_file(tmp_path_factory) -> Path:
    """A small CSV current log: time, two currents and a label."""
    path = tmp_path_factory.mktemp("log") / "good.csv"
    t = np.arange(40) * 0.05
    rows = [f"{ti:.2f},{np.sin(ti):.4f},{np.cos(ti):.4f},{int(ti > 1)}" for ti in t]
    path.write_text("time,I1,I2,label\n" + "\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def data_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "syn.npz"
    synthetic_dataset(samples_per_state=60).save(path)
    return path


# ---------------------------------------------------------------------------- output paths
def bad_outputs(tmp_path: Path) -> dict[str, tuple[str, str]]:
    """Output paths that cannot take a file, with the words the error must hold."""
    (tmp_path / "adir.npz").mkdir()
    (tmp_path / "plain").write_text("a file, not a folder\n")
    return {
        "folder": (str(tmp_path / "adir.npz"), "is a folder"),
        "empty": ("", "must name a file"),
        "trailing-slash": (f"{tmp_path}/new/", "not a folder"),
        "parent-is-a-file": (str(tmp_path / "plain" / "x.npz"), "is a file, not a folder"),
    }


@pytest.mark.parametrize("case", ["folder", "empty", "trailing-slash", "parent-is-a-file"])
def test_dataset_out_that_cannot_take_a_file_is_refused_in_one_line(
    tmp_path, capsys, log_file, case
) -> None:
    out, words = bad_outputs(tmp_path)[case]
    args = ["dataset", "--from-log", str(log_file), "--label-column", "label"]
    code, err = run_cli(capsys, *args, "--time-column", "time", "--out", out)
    assert_one_error_line(code, err, "dataset", repr(out), words)
    assert (tmp_path / "adir.npz").is_dir() and not list((tmp_path / "adir.npz").iterdir())


def test_dataset_out_is_checked_before_the_recording_starts(tmp_path, capsys) -> None:
    (tmp_path / "adir.npz").mkdir()
    out = str(tmp_path / "adir.npz")
    # the environment id is bad too: the output path must be judged first, before any env
    code, err = run_cli(
        capsys, "dataset", "--protocol", "study", "--env-id", "Nope-v0", "--out", out
    )
    assert_one_error_line(code, err, "dataset", repr(out), "is a folder")


@pytest.mark.parametrize("case", ["folder", "empty", "parent-is-a-file"])
def test_saving_a_data_set_where_no_file_can_go_raises_naming_the_path(tmp_path, case) -> None:
    out, words = bad_outputs(tmp_path)[case]
    with pytest.raises(ValueError, match=words) as info:
        synthetic_dataset(samples_per_state=10).save(out)
    assert repr(out or ".") in str(info.value)  # Path("") is the current folder
    assert not list(tmp_path.rglob(".*.tmp"))


def test_atomic_write_onto_a_folder_leaves_it_untouched(tmp_path) -> None:
    folder = tmp_path / "results.json"
    folder.mkdir()
    (folder / "inside").write_text("kept")
    with pytest.raises(ValueError, match="is a folder"), atomic_write(folder) as handle:
        handle.write(b"never")
    assert (folder / "inside").read_text() == "kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


# ------------------------------------------------------------------- the study protocol
class _NoCurrentsEnv(gym.Env):
    """Takes the protocol's arguments but reports none of what it records."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(3)

    def __init__(self, **kwargs) -> None:
        pass


if "NoCurrents-v0" not in gym.registry:
    gym.register("NoCurrents-v0", entry_point=_NoCurrentsEnv)


def test_dataset_from_an_env_that_is_not_scara_current_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "o.npz"
    args = ["dataset", "--protocol", "study", "--samples-per-state", "10", "--no-progress"]
    code, err = run_cli(capsys, *args, "--env-id", "CartPole-v1", "--out", str(out))
    assert_one_error_line(code, err, "dataset", "env_id 'CartPole-v1'", "sensor_mode")
    assert not out.exists()


def test_recording_from_an_env_without_currents_names_the_env_and_what_it_lacks() -> None:
    with pytest.raises(ValueError, match=r"env_id 'NoCurrents-v0' is not a ScaraCurrent-v0 .*"):
        record_study_dataset(samples_per_state=10, progress=False, env_id="NoCurrents-v0")


@pytest.mark.parametrize("n", [MAX_SAMPLES_PER_STATE + 1, 99_999_999_999])
def test_samples_per_state_beyond_the_bound_is_refused_naming_it(tmp_path, capsys, n) -> None:
    args = ["dataset", "--protocol", "study", "--samples-per-state", str(n), "--no-progress"]
    code, err = run_cli(capsys, *args, "--out", str(tmp_path / "o.npz"))
    assert_one_error_line(code, err, "dataset", "samples_per_state", "1..1,000,000", str(n))
    with pytest.raises(ValueError, match=r"samples_per_state must be an integer in 1\.\.1,000,000"):
        record_study_dataset(samples_per_state=n, progress=False)


def test_the_help_states_the_samples_per_state_bound(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["dataset", "--help"])
    assert "1..1,000,000" in capsys.readouterr().out


# ------------------------------------------------------------------------------- tune
def run_tune(tmp_path, capsys, data: Path | str, *args: str) -> tuple[int, list[str]]:
    return run_cli(
        capsys,
        "tune",
        "--data",
        str(data),
        "--out",
        str(tmp_path / "out"),
        "--no-progress",
        "--threads",
        "1",
        "--n-trials",
        "1",
        *args,
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--task", "classification", "--residual"), "residual=True needs task='regression'"),
        (("--residual",), "residual=True needs task='regression'"),
        (
            ("--task", "regression", "--balanced"),
            "balanced_classes=True needs task='classification'",
        ),
    ],
)
def test_tune_options_that_every_trial_would_fail_on_are_refused_before_the_data(
    tmp_path, capsys, args, words
) -> None:
    code, err = run_tune(tmp_path, capsys, tmp_path / "never-read.npz", *args)
    assert_one_error_line(code, err, "tune", words)


def test_tune_on_cuda_without_a_gpu_is_refused_before_the_data(tmp_path, capsys) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is there")
    code, err = run_tune(tmp_path, capsys, tmp_path / "never-read.npz", "--device", "cuda")
    assert_one_error_line(code, err, "tune", "device='cuda'", "no CUDA device")


def test_tune_on_data_with_no_training_rows_is_refused_before_the_study(tmp_path, capsys) -> None:
    ds = synthetic_dataset(samples_per_state=20)
    data = dataclasses.replace(ds, split=np.ones_like(ds.split)).save(tmp_path / "alltest.npz")
    code, err = run_tune(tmp_path, capsys, data)
    assert_one_error_line(code, err, "tune", "has no training rows")
    storage = resolve_storage(None, tmp_path / "out")
    assert optuna.get_all_study_names(storage=storage) == []  # no trial was started


def test_a_study_whose_every_trial_failed_quotes_the_failure(tmp_path) -> None:
    short = synthetic_dataset(samples_per_state=5)  # segments shorter than any TINY window
    settings = TuneSettings(layer="rnn", sampler="random", n_trials=2)
    with pytest.raises(ValueError) as info:
        tune(short, settings, TINY, out_dir=tmp_path, progress=False)
    message = str(info.value)
    assert "\n" not in message
    assert "has no completed trial (2 trials, 2 failed)" in message
    assert "the last failed trial's error: ValueError: only 0 training windows" in message


@pytest.mark.parametrize("command", ["tune", "study"])
@pytest.mark.parametrize("threads", ["0", "100000"])
def test_threads_beyond_the_cpus_are_refused_by_the_parser(capsys, command, threads) -> None:
    code, err = run_cli(capsys, command, "--threads", threads, "--no-progress")
    assert code == 2
    cpus = os.cpu_count() or 1
    assert err[-1] == (
        f"scara-pdm {command}: error: argument --threads: must be an integer in 1..{cpus}, "
        f"got {threads}"
    )


def test_the_help_states_the_threads_bound(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["tune", "--help"])
    assert f"1..{os.cpu_count() or 1}" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize(
    "content",
    [
        bytes(np.random.default_rng(0).integers(0, 256, 500, dtype=np.uint8)).replace(b"\n", b""),
        b"\xfd\x00\x12garbage\nmore\n",
        b"plain text, no newline",
        b'{"op_code":\xff\xfe',
        b"[1, 2, 3]\n",
    ],
    ids=["random-bytes", "binary-line", "text", "bad-utf8-record", "json-not-a-record"],
)
def test_a_foreign_journal_file_is_refused_naming_it_and_left_unchanged(
    tmp_path, capsys, data_file, content
) -> None:
    journal = tmp_path / "bad.journal"
    journal.write_bytes(content)
    code, err = run_tune(tmp_path, capsys, data_file, "--journal", str(journal))
    assert_one_error_line(code, err, "tune", str(journal), "not an Optuna journal file")
    assert journal.read_bytes() == content


# ------------------------------------------------------------------ wrapper and windows
@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        (
            {"classifier": 42},
            "classifier must be a path to a .safetensors estimator file or an Estimator, got int",
        ),
        (
            {"regressor": [1.0]},
            "regressor must be a path to a .safetensors estimator file or an Estimator, got list",
        ),
    ],
)
def test_an_estimator_of_the_wrong_kind_names_the_parameter(kwargs, words) -> None:
    env = gym.make("ScaraCurrent-v0")
    with pytest.raises(TypeError) as info:
        EstimatorObservation(env, **kwargs)
    assert str(info.value) == words
    env.close()


def test_a_window_longer_than_every_segment_is_refused_naming_both() -> None:
    ds = synthetic_dataset(samples_per_state=50)
    with pytest.raises(
        ValueError, match=r"length must be at most the longest segment .* \(50 rows\), got 10000000"
    ):
        make_windows(ds, 10**7)
    X, _ = make_windows(ds, 50, "label")  # a window as long as a segment still fits
    assert X.shape == (0, 50, 4)  # (each segment's 40 train + 10 test rows are two runs)


def test_a_data_set_too_short_for_the_window_adds_no_windows_beside_a_longer_one() -> None:
    long, short = synthetic_dataset(samples_per_state=50), synthetic_dataset(samples_per_state=5)
    alone, *_ = build_windows(long, 8, "classification", 0)
    both, *_ = build_windows([long, short], 8, "classification", 0)
    np.testing.assert_array_equal(both, alone)
