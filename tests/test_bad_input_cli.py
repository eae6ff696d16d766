"""Bad files handed to ``scara-pdm``: each command refuses a damaged, foreign or tampered agent
or estimator file before any work starts, and a log with a cell of text where a number belongs,
with one line that names the file (or the column and row) and exit code 2."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agents.agent_io import META_MEMBER, check_agent_file
from agents.cli import main
from predictors.estimator import check_estimator_file, save_estimator


class _Payload:
    """Pickled, it would create ``marker`` when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def classifier_file(tmp_path_factory) -> Path:
    from test_wrappers import make_estimator

    return save_estimator(tmp_path_factory.mktemp("est") / "cls.safetensors", make_estimator())


@pytest.fixture(scope="module")
def regressor_file(tmp_path_factory) -> Path:
    from test_wrappers import make_estimator

    folder = tmp_path_factory.mktemp("reg")
    return save_estimator(folder / "reg.safetensors", make_estimator(task="regression"))


@pytest.fixture(scope="module")
def agent_file(tmp_path_factory, classifier_file) -> Path:
    """An untrained PPO agent (8 hidden units) that reads the classifier: a real agent file."""
    from agents.agent_io import save_agent
    from agents.config import load_config
    from agents.environments import make_vec_env
    from agents.pretrain import PretrainConfig
    from agents.teacher_runs import currents_alone
    from agents.training import agent_meta, build_model

    cfg = load_config("ppo", n_envs=1, vec_env="dummy", max_episode_steps=30, net_arch=(8,))
    cfg = currents_alone(cfg.replace(pretrain=PretrainConfig()))
    files = {"classifier": str(classifier_file)}
    vec = make_vec_env(cfg, files)
    try:
        model = build_model(cfg, vec)
    finally:
        vec.close()
    path = tmp_path_factory.mktemp("agent") / "agent.zip"
    return save_agent(model, path, agent_meta(cfg, "tiny", 0), files)


def _rewrite(src: Path, dst: Path, members: dict[str, bytes | None]) -> Path:
    """A copy of the agent file ``src`` with ``members`` replaced (None: removed) and the
    recorded digests made to match, as a forger would."""
    with zipfile.ZipFile(src) as zin:
        meta = json.loads(zin.read(META_MEMBER))
        blobs = {n: zin.read(n) for n in zin.namelist() if n != META_MEMBER}
    for name, blob in members.items():
        if blob is None:
            blobs.pop(name)
        else:
            blobs[name] = blob
            meta["sha256"][name] = hashlib.sha256(blob).hexdigest()
    with zipfile.ZipFile(dst, "w") as zout:
        for name, blob in blobs.items():
            zout.writestr(name, blob)
        zout.writestr(META_MEMBER, json.dumps(meta))
    return dst


def _one_line_error(capsys, command: str, *names: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"scara-pdm {command}: error: ")
    for name in names:
        assert name in err
    return err


def _evaluate(out: Path, *extra: str) -> int:
    return main(
        [
            "evaluate",
            *extra,
            "--episodes",
            "2",
            "--tuning-episodes",
            "2",
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )


# ---------------------------------------------------------------------------- agent files
def _pickled_weights(agent: Path, tmp: Path) -> Path:
    return _rewrite(agent, tmp / "pickled.zip", {"policy.pth": pickle.dumps(_Payload(tmp / "pwn"))})


def _garbage(agent: Path, tmp: Path) -> Path:
    path = tmp / "garbage.zip"
    path.write_bytes(np.random.default_rng(0).bytes(4000))
    return path


def _truncated(agent: Path, tmp: Path) -> Path:
    path = tmp / "truncated.zip"
    path.write_bytes(agent.read_bytes()[: agent.stat().st_size // 2])
    return path


def _foreign_pickle_zip(agent: Path, tmp: Path) -> Path:
    path = tmp / "foreign.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", pickle.dumps(_Payload(tmp / "pwn")))
    return path


def _missing_weights(agent: Path, tmp: Path) -> Path:
    return _rewrite(agent, tmp / "missing.zip", {"policy.pth": None})


def _missing_estimator(agent: Path, tmp: Path) -> Path:
    return _rewrite(agent, tmp / "no_estimator.zip", {"estimator_classifier.safetensors": None})


def _garbage_estimator(agent: Path, tmp: Path) -> Path:
    blob = b"\x10\x00\x00\x00\x00\x00\x00\x00not a header"
    return _rewrite(agent, tmp / "bad_estimator.zip", {"estimator_classifier.safetensors": blob})


def _garbage_weights(agent: Path, tmp: Path) -> Path:
    return _rewrite(agent, tmp / "bad_weights.zip", {"policy.pth": b"\x80\x02 garbage"})


BAD_AGENTS = {
    "pickled weights": (_pickled_weights, "holds pickled code"),
    "garbage": (_garbage, "not a zip archive"),
    "truncated": (_truncated, "truncated"),
    "a foreign zip holding a pickle": (_foreign_pickle_zip, "not a scara-pdm agent file"),
    "no weights member": (_missing_weights, "['policy.pth'] are missing"),
    "no estimator member": (_missing_estimator, "are missing"),
    "a garbage stored estimator": (_garbage_estimator, "estimator_classifier.safetensors"),
    "garbage weights": (_garbage_weights, "not plain weights"),
}


@pytest.mark.parametrize("case", list(BAD_AGENTS))
def test_evaluate_refuses_a_bad_agent_file_before_any_episode(case, agent_file, tmp_path, capsys):
    make, fragment = BAD_AGENTS[case]
    bad = make(agent_file, tmp_path)
    out = tmp_path / "ev"
    assert _evaluate(out, "--agent", f"x={bad}") == 2
    _one_line_error(capsys, "evaluate", str(bad), fragment)
    assert not out.exists()  # refused before the baselines' search: nothing written
    assert not (tmp_path / "pwn").exists()  # and no pickled code ran


def test_the_pickled_weights_refusal_says_it_will_not_load(agent_file, tmp_path):
    bad = _pickled_weights(agent_file, tmp_path)
    with pytest.raises(ValueError, match="is not a scara-pdm agent file; refusing to load"):
        check_agent_file(bad)
    assert not (tmp_path / "pwn").exists()


def test_record_refuses_a_bad_agent_file_before_recording(agent_file, tmp_path, capsys):
    bad = _pickled_weights(agent_file, tmp_path)
    out = tmp_path / "episode.rrd"
    assert main(["record", "--policy", str(bad), "--out", str(out), "--max-steps", "2"]) == 2
    _one_line_error(capsys, "record", str(bad), "pickled code")
    assert not out.exists() and not (tmp_path / "pwn").exists()


def test_a_good_agent_file_passes_the_check(agent_file):
    check_agent_file(agent_file)
    check_agent_file(agent_file, {"randomize": True, "maintenance": {"lead_time_s": 0.0}})


def test_an_agent_for_other_sensors_is_refused_naming_the_file(agent_file):
    with pytest.raises(ValueError, match=rf"{agent_file}: .*channels"):
        check_agent_file(agent_file, {"sensor_mode": "dq"})


def test_demo_refuses_a_bad_config_before_making_its_folder(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("algorithm = [")
    out = tmp_path / "demo"
    assert main(["demo", "--config", str(bad), "--out", str(out), "--no-progress"]) == 2
    _one_line_error(capsys, "demo", str(bad))
    assert not out.exists()


# ------------------------------------------------------------------------ estimator files
def _altered(src: Path, tmp: Path) -> Path:
    blob = bytearray(src.read_bytes())
    blob[-10] ^= 0xFF  # inside the last tensor's bytes: the digest no longer matches
    path = tmp / "altered.safetensors"
    path.write_bytes(bytes(blob))
    return path


def _garbage_file(src: Path, tmp: Path) -> Path:
    path = tmp / "garbage.safetensors"
    path.write_bytes(np.random.default_rng(1).bytes(3000))
    return path


def _no_metadata(src: Path, tmp: Path) -> Path:
    from safetensors.torch import load, save

    path = tmp / "bare.safetensors"
    path.write_bytes(save(load(src.read_bytes())))
    return path


def _cut(src: Path, tmp: Path) -> Path:
    path = tmp / "cut.safetensors"
    path.write_bytes(src.read_bytes()[:-100])
    return path


def _bad_metadata(src: Path, tmp: Path) -> Path:
    from safetensors.torch import load, save

    path = tmp / "badmeta.safetensors"
    path.write_bytes(save(load(src.read_bytes()), metadata={"scara_pdm": "{not json"}))
    return path


BAD_ESTIMATORS = {
    "altered": (_altered, "integrity check"),
    "garbage": (_garbage_file, "not a readable safetensors file"),
    "no metadata": (_no_metadata, "no 'scara_pdm' metadata"),
    "truncated": (_cut, "not a readable safetensors file"),
    "malformed metadata": (_bad_metadata, "metadata is not valid JSON"),
}


@pytest.mark.parametrize("case", list(BAD_ESTIMATORS))
def test_evaluate_refuses_a_bad_classifier_before_any_episode(
    case, classifier_file, tmp_path, capsys
):
    make, fragment = BAD_ESTIMATORS[case]
    bad = make(classifier_file, tmp_path)
    out = tmp_path / "ev"
    assert _evaluate(out, "--classifier", str(bad)) == 2
    _one_line_error(capsys, "evaluate", str(bad), fragment)
    assert not out.exists()


@pytest.mark.parametrize("case", list(BAD_ESTIMATORS))
def test_train_refuses_a_bad_estimator_before_training(case, classifier_file, tmp_path, capsys):
    make, fragment = BAD_ESTIMATORS[case]
    bad = make(classifier_file, tmp_path)
    out = tmp_path / "train"
    argv = ["train", "--config", "ppo", "--classifier", str(bad), "--timesteps", "64"]
    argv += ["--out", str(out)]
    assert main([*argv, "--no-tensorboard", "--no-progress"]) == 2
    _one_line_error(capsys, "train", str(bad), fragment)
    assert not out.exists()


def test_a_regressor_given_as_the_classifier_is_refused(regressor_file, tmp_path, capsys):
    out = tmp_path / "train"
    argv = ["train", "--config", "ppo", "--classifier", str(regressor_file), "--out", str(out)]
    argv += ["--no-progress"]
    assert main(argv) == 2
    _one_line_error(capsys, "train", str(regressor_file), "'regression' estimator")
    assert not out.exists()
    assert _evaluate(tmp_path / "ev", "--classifier", str(regressor_file)) == 2
    _one_line_error(capsys, "evaluate", str(regressor_file))


def test_a_good_estimator_file_passes_the_check(classifier_file, regressor_file):
    assert check_estimator_file(classifier_file, task="classification").task == "classification"
    assert check_estimator_file(regressor_file).task == "regression"


# ---------------------------------------------------------------------------------- logs
def _log(n: int = 40) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    return pd.DataFrame(
        {
            "time": np.arange(n) * 0.05,
            "I1": rng.normal(size=n),
            "I2": rng.normal(size=n),
            "state": np.where(np.arange(n) < n // 2, "healthy", "worn"),
        }
    )


def _dataset(path: Path, out: Path, *extra: str) -> int:
    return main(["dataset", "--from-log", str(path), "--out", str(out), *extra])


@pytest.mark.parametrize("channels", [(), ("--channels", "I1,I2")], ids=["found", "named"])
def test_a_text_cell_in_a_csv_current_column_names_the_column_and_row(channels, tmp_path, capsys):
    df = _log().astype({"I2": object})
    df.loc[6, "I2"] = "n/a?"  # the 7th row of data: row 8 of the file, under the header
    path = tmp_path / "log.csv"
    df.to_csv(path, index=False)
    out = tmp_path / "d.npz"
    assert _dataset(path, out, "--time-column", "time", "--label-column", "state", *channels) == 2
    _one_line_error(capsys, "dataset", "column 'I2'", "row 8 of log.csv", "'n/a?'")
    assert not out.exists()


def test_a_parquet_column_of_numbers_as_text_is_converted(tmp_path, capsys):
    df = _log()
    df["I2"] = [f"{v:.6f}" for v in df["I2"]]
    path = tmp_path / "log.parquet"
    df.to_parquet(path)
    out = tmp_path / "d.npz"
    assert _dataset(path, out, "--time-column", "time", "--label-column", "state") == 0
    from predictors.datasets import CurrentDataset

    ds = CurrentDataset.load(out)
    assert ds.channel_names == ("I1", "I2")
    np.testing.assert_allclose(ds.x[:, 1], df["I2"].astype(float), atol=1e-6)


def test_a_parquet_text_cell_among_numbers_names_the_column_and_row(tmp_path, capsys):
    df = _log()
    df["I1"] = [f"{v:.6f}" for v in df["I1"]]
    df.loc[3, "I1"] = "1,25"
    path = tmp_path / "log.parquet"
    df.to_parquet(path)
    assert _dataset(path, tmp_path / "d.npz", "--time-column", "time") == 2
    err = _one_line_error(capsys, "dataset", "column 'I1'", "row 4 of log.parquet", "'1,25'")
    assert "decimal" in err


def test_a_text_cell_in_the_time_column_names_the_row(tmp_path, capsys):
    df = _log().astype({"time": object})
    df.loc[10, "time"] = "later"
    path = tmp_path / "log.csv"
    df.to_csv(path, index=False)
    assert _dataset(path, tmp_path / "d.npz", "--time-column", "time") == 2
    _one_line_error(capsys, "dataset", "time column 'time'", "row 12 of log.csv", "'later'")


def test_a_time_column_never_becomes_a_current_channel(tmp_path, capsys):
    path = tmp_path / "log.csv"
    _log().to_csv(path, index=False)
    out = tmp_path / "d.npz"
    assert _dataset(path, out, "--sample-rate-hz", "20", "--label-column", "state") == 2
    _one_line_error(capsys, "dataset", "column 'time'", "--time-column")
    assert not out.exists()
    assert _dataset(path, out, "--time-column", "time", "--label-column", "state") == 0
    from predictors.datasets import CurrentDataset

    assert CurrentDataset.load(out).channel_names == ("I1", "I2")
    named = tmp_path / "named.npz"
    assert _dataset(path, named, "--sample-rate-hz", "20", "--channels", "I1") == 0


def test_a_text_column_is_left_out_with_a_warning(tmp_path, capsys):
    path = tmp_path / "log.csv"
    _log().to_csv(path, index=False)
    assert _dataset(path, tmp_path / "d.npz", "--time-column", "time") == 0
    err = capsys.readouterr().err
    assert "['state'] hold text, not numbers" in err


@pytest.mark.parametrize(
    ("block", "fragment"),
    [("4000000", "fits the pipeline"), ("8000001", "multiple of 1,000,000")],
)
def test_evaluate_refuses_a_seed_block_that_is_not_held_out(block, fragment, tmp_path, capsys):
    out = tmp_path / "ev"
    assert _evaluate(out, "--seed-block", block) == 2
    _one_line_error(capsys, "evaluate", fragment)
    assert not out.exists()


@pytest.mark.parametrize("command", ["tune", "study"])
@pytest.mark.parametrize("size", ["0", "2.5", "17", "two"])
def test_an_ensemble_seed_count_out_of_range_is_refused_before_anything_is_written(
    command, size, tmp_path, capsys
):
    out = tmp_path / "out"
    argv = [command, "--data", str(tmp_path / "never-read.npz"), "--out", str(out)]
    assert main([*argv, "--ensemble-seeds", size, "--no-progress"]) == 2
    _one_line_error(capsys, command, "--ensemble-seeds", "1..16", repr(size))
    assert not out.exists()
