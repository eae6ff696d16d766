"""Every ``scara-pdm`` sub-command at its defaults, as a new user runs it.

Only the flags that set sizes (samples, trials, windows, steps, episodes) and the output paths
are given; every other option keeps its default. The commands run one after another on what the
previous ones wrote (data set → tune → study; train → evaluate → record → replay), and each test
checks the files its command wrote. ``scara-pdm demo`` at its defaults is the slow test below.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from script_loader import load_script

from agents.cli import main as cli_main

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cli_defaults")


@pytest.fixture(scope="module")
def study_data(work: Path) -> Path:
    out = work / "study.npz"
    args = ["dataset", "--protocol", "study", "--out", str(out), "--samples-per-state", "400"]
    assert cli_main([*args, "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def trained_agent(work: Path) -> Path:
    out = work / "train"
    sizes = ["--timesteps", "8", "--n-envs", "1", "--eval-episodes", "1"]
    sizes += ["--teacher-episodes", "1", "--max-episode-steps", "20"]
    assert cli_main(["train", *sizes, "--out", str(out), "--no-progress"]) == 0
    return out / "best.zip"


def test_dataset_records_the_study_protocol_at_its_defaults(study_data):
    from predictors.datasets import CurrentDataset

    ds = CurrentDataset.load(study_data)
    assert ds.label_names == ("S1", "S2", "S3", "S4", "S5", "S6")
    assert ds.channel_names == ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
    assert ds.x.shape == (6 * 400, 4)
    assert np.isfinite(ds.x).all()


def test_dataset_converts_a_log_at_its_defaults(work, capsys):
    from predictors.datasets import CurrentDataset

    log = work / "log.csv"
    rng = np.random.default_rng(0)
    rows = ["t,I1,I2,state"]
    for i in range(200):
        state = "ok" if i < 100 else "stuck"
        rows.append(f"{i * 0.01:.2f},{rng.normal():.4f},{rng.normal():.4f},{state}")
    log.write_text("\n".join(rows) + "\n")
    out = work / "log.npz"
    args = ["dataset", "--from-log", str(log), "--label-column", "state", "--time-column", "t"]
    assert cli_main([*args, "--out", str(out)]) == 0
    ds = CurrentDataset.load(out)
    assert ds.channel_names == ("I1", "I2")
    assert set(ds.label_names) == {"ok", "stuck"}
    assert ds.x.shape == (200, 2)


def test_tune_saves_the_best_estimator_at_its_defaults(work, study_data):
    from predictors.estimator import check_estimator_file

    out = work / "tune"
    args = ["tune", "--data", str(study_data), "--n-trials", "1", "--max-windows", "200"]
    assert cli_main([*args, "--out", str(out), "--no-progress"]) == 0
    best = out / "best-lstm-classification.safetensors"
    check_estimator_file(best, layer="lstm", task="classification")
    summary = json.loads((out / "best-lstm-classification.json").read_text())
    assert summary["n_complete"] == 1
    assert (out / "optuna.db").is_file()


def test_study_writes_its_results_at_its_defaults(work, study_data):
    out = work / "study"
    args = ["study", "--data", str(study_data), "--n-trials", "1", "--max-windows", "64"]
    assert cli_main([*args, "--out", str(out), "--no-progress"]) == 0
    results = json.loads((out / "results.json").read_text())
    for model in ("RNN", "BO-RNN", "LSTM", "BO-LSTM", "BiLSTM", "BO-BiLSTM", "MiniRocket"):
        assert 0.0 <= results[model]["classification"]["accuracy"] <= 1.0
    assert "Naive" in results
    assert (out / "report.md").read_text().strip()
    assert list((out / "figures").glob("*.png"))
    assert list((out / "estimators").glob("BO-LSTM-*.safetensors"))


def test_train_runs_at_its_defaults(trained_agent):
    from agents.agent_io import check_agent_file

    out = trained_agent.parent
    check_agent_file(trained_agent)
    check_agent_file(out / "agent.zip")
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["algorithm"] == "ppo"  # the config's own, not a missing command-line value
    assert config["pretrain"]["episodes"] == 1
    assert (config["eval_episodes"], config["max_episode_steps"]) == (1, 20)
    validation = json.loads((out / "validation.json").read_text())
    assert validation["history"][0]["timesteps"] == 0  # the warm start, validated


def test_evaluate_runs_at_its_defaults(work, trained_agent):
    out = work / "evaluate"
    sizes = ["--episodes", "2", "--tuning-episodes", "1", "--workers", "1"]
    sizes += ["--max-episode-steps", "20"]
    args = ["evaluate", *sizes, "--agent", f"ppo={trained_agent}", "--out", str(out)]
    assert cli_main([*args, "--no-progress"]) == 0
    result = json.loads((out / "evaluation.json").read_text())
    names = set(result["policies"])
    assert {"run_to_failure", "always_slow", "fixed_interval", "oracle", "ppo"} <= names
    assert result["policies"]["ppo"]["episodes"] == 2
    assert (out / "evaluation.png").stat().st_size > 0


def test_record_and_replay_run_at_their_defaults(work, trained_agent, capsys):
    pytest.importorskip("rerun")
    from scara_gym.recording import read_rrd

    out = work / "episode.rrd"
    args = ["record", "--policy", str(trained_agent), "--out", str(out), "--max-steps", "3"]
    assert cli_main(args) == 0
    assert out.is_file() and not list(work.glob("*.partial.rrd"))
    assert read_rrd(out).texts()
    capsys.readouterr()
    assert cli_main(["replay", str(out), "--no-viewer"]) == 0
    assert str(out) in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_the_demo_runs_at_its_defaults_and_the_walkthrough_on_its_files(tmp_path, monkeypatch):
    """``make demo``'s command with no option but the output folder, then
    ``examples/walkthrough.py`` (the README's Python walk-through) on what it wrote."""
    out = tmp_path / "demo"
    assert cli_main(["demo", "--out", str(out), "--no-progress"]) == 0
    pipeline = json.loads((out / "pipeline.json").read_text())
    evaluation = json.loads(Path(pipeline["paths"]["evaluation"]).read_text())
    assert {"ppo_estimator", "health_threshold"} <= set(evaluation["policies"])
    # the recommended agent's estimator
    assert pipeline["paths"]["health"].endswith("best-health.safetensors")
    assert (out / "recording" / "episode.rrd").is_file()

    walkthrough = load_script("examples/walkthrough.py")
    walkthrough.main(out, episodes=1, out=tmp_path / "walk.rrd")
    from scara_gym.recording import read_rrd

    assert read_rrd(tmp_path / "walk.rrd").texts()
