"""The health estimator's data set recorded from the simulator, and its commands."""

from __future__ import annotations

import numpy as np
import pytest

from agents.health_data import HealthRecording, record_health_dataset
from agents.seeds import DATASET
from predictors.health.dataset import RUL_CAP_S, HealthDataset


@pytest.fixture(scope="module")
def recorded():
    return record_health_dataset(
        HealthRecording(n_episodes=2, max_steps=6, obstructed_fraction=0.5), progress=False
    )


def test_recording_keeps_periods_inputs_and_info_labels(recorded):
    ds = recorded
    assert ds.episodes.tolist() == [0, 1, 2]  # two ordinary episodes and one obstructed
    # dq currents, the q currents' jitter, the commanded velocity
    assert ds.x.shape[1:] == (20, 16) and ds.channel_names[8] == "J1_q_jitter"
    assert ds.channel_names[12:] == ("J1_cmd", "J2_cmd", "J3_cmd", "J4_cmd")
    assert ds.n_periods == 18
    assert np.all((ds.wear >= 0) & (ds.wear <= 1))
    assert np.all((ds.rul_s >= 1.0) & (ds.rul_s <= RUL_CAP_S))
    seeds = [e["reset_seed"] for e in ds.meta["episodes"]]
    assert seeds == [DATASET, DATASET + 1, DATASET + 2]
    assert ds.meta["episodes"][2]["forced_obstruction"] is not None
    assert ds.meta["env_kwargs"]["randomize"] is True


def test_recording_is_reproducible(recorded):
    again = record_health_dataset(
        HealthRecording(n_episodes=2, max_steps=6, obstructed_fraction=0.5), progress=False
    )
    assert np.array_equal(again.x, recorded.x) and np.array_equal(again.wear, recorded.wear)


def test_bad_recording_parameters_name_themselves():
    with pytest.raises(ValueError, match="n_episodes"):
        HealthRecording(n_episodes=0)
    with pytest.raises(ValueError, match="max_steps"):
        HealthRecording(max_steps=1)
    with pytest.raises(ValueError, match="obstructed_fraction"):
        HealthRecording(obstructed_fraction=2.0)


def test_dataset_and_tune_commands_record_and_tune_the_health_estimator(tmp_path, capsys):
    from agents.cli import main
    from predictors.health.estimator import load_health_estimator

    data = tmp_path / "m.npz"
    args = ["dataset", "--protocol", "maintenance", "--episodes", "2", "--max-steps", "4"]
    assert main([*args, "--obstructed-fraction", "0", "--out", str(data), "--no-progress"]) == 0
    ds = HealthDataset.load(data)
    assert ds.n_periods == 8 and ds.meta["protocol"] == "maintenance"
    out = tmp_path / "tune"
    tune = ["tune", "--task", "health", "--data", str(data), "--n-trials", "1"]
    assert main([*tune, "--space", "quick", "--out", str(out), "--no-progress"]) == 0
    assert load_health_estimator(out / "best-health.safetensors").spec.channel_names == (
        ds.channel_names
    )
    assert main(["tune", "--task", "health", "--data", "study", "--out", str(out)]) == 2
    assert "FILE.npz" in capsys.readouterr().err
    ens = tmp_path / "ensemble"
    assert main([*tune, "--ensemble-seeds", "2", "--out", str(ens), "--no-progress"]) == 0
    spec = load_health_estimator(ens / "best-health.safetensors").spec
    assert spec.ensemble_seeds == (0, 1) and [m["seed"] for m in spec.facts["members"]] == [0, 1]
    capsys.readouterr()
    refused = [*tune, "--ensemble-seeds", "2", "--trial-ensembles", "--out", str(tmp_path / "x")]
    assert main(refused) == 2
    assert "--trial-ensembles" in capsys.readouterr().err and not (tmp_path / "x").exists()
