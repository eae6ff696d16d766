"""Estimators as observation wrappers, and the maintenance problem's labels and data set."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents.maintenance_data import (
    MAINTENANCE_LABELS,
    BehaviourConfig,
    WearBands,
    jitter_channels,
    maintenance_label,
    record_maintenance_dataset,
)
from agents.maintenance_estimator import maintenance_search_space, tune_maintenance_estimator
from predictors.datasets import CurrentDataset
from predictors.estimator import (
    Estimator,
    EstimatorSpec,
    HyperParams,
    Scaling,
    load_estimator,
    save_estimator,
)
from predictors.filters import anti_pulse_average, estimator_inputs
from predictors.models import ModelConfig, build_model
from predictors.wrappers import EstimatorObservation

RMS_CHANNELS = ("J1_rms", "J2_rms", "J3_rms", "J4_rms")


def make_estimator(
    layer: str = "lstm",
    task: str = "classification",
    *,
    channels: tuple[str, ...] = RMS_CHANNELS,
    sensor_mode: str | None = "rms",
    rate_hz: float = 20.0,
    filter_n: int | None = 12,
    window: int = 8,
    seed: int = 0,
    jitter: tuple[str, ...] = (),
) -> Estimator:
    """An untrained (seeded) estimator whose file facts are as given (``channels`` followed by
    the ``<name>_jitter`` columns of ``jitter``)."""
    channels = tuple(channels) + tuple(f"{j}_jitter" for j in jitter)
    torch.manual_seed(seed)
    c = len(channels)
    k = len(MAINTENANCE_LABELS) if task == "classification" else c
    cfg = ModelConfig(layer=layer, task=task, n_inputs=c, n_outputs=k, hidden_size=8, dropout=0.0)
    spec = EstimatorSpec(
        model=cfg,
        hyperparams=HyperParams(hidden_size=8, dropout=0.0, window=window, epochs=1),
        scaling=Scaling(tuple([0.5] * c), tuple([0.4] * c)),
        channel_names=channels,
        label_names=MAINTENANCE_LABELS if task == "classification" else (),
        sample_rate_hz=rate_hz,
        filter_n=filter_n,
        sensor_mode=sensor_mode,
        jitter=jitter,
    )
    return Estimator(build_model(cfg), spec)


@pytest.fixture(scope="module")
def estimator_files(tmp_path_factory):
    """A saved classifier and regressor that fit ScaraCurrent-v0's rms mode."""
    folder = tmp_path_factory.mktemp("estimators")
    return {
        "classifier": save_estimator(folder / "cls.safetensors", make_estimator()),
        "regressor": save_estimator(
            folder / "reg.safetensors", make_estimator(task="regression", seed=1)
        ),
    }


def test_check_env_passes_on_the_wrapped_env(make_env, estimator_files):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = EstimatorObservation(
        make_env(), estimator_files["classifier"], estimator_files["regressor"]
    )
    assert env.observation_space["state_probs"].shape == (len(MAINTENANCE_LABELS),)
    assert env.observation_space["anomaly_score"].shape == (1,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "wrapped env" and 2-D currents notes
        check_env(env, skip_render_check=True)
        sb3_check_env(env)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert np.isclose(obs["state_probs"].sum(), 1.0, atol=1e-5)


def _episode_currents(env, steps: int, seed: int):
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for _ in range(steps):
        obs, *_ = env.step(0)
        rows.append(obs)
    return rows


@pytest.mark.parametrize("layer", ["lstm", "rnn"])
def test_streaming_equals_the_whole_sequence(make_env, layer):
    est = make_estimator(layer=layer, seed=4)
    reg = make_estimator(layer=layer, task="regression", seed=5)
    env = EstimatorObservation(make_env(randomize=True), est, reg)
    rows = _episode_currents(env, 12, seed=11)
    filtered = [anti_pulse_average(r["currents"], 12) for r in rows]
    whole = np.concatenate(filtered)
    # the torch networks after every sample, each on all the samples so far
    x = torch.as_tensor(est.spec.scaling.apply(whole)[None])
    with torch.no_grad():
        logits = torch.cat([est.model(x[:, : t + 1]) for t in range(x.shape[1])])
        probs = torch.softmax(logits, dim=-1).numpy()
        pred = torch.cat([reg.model(x[:, : t + 1]) for t in range(x.shape[1])])
    pred = reg.spec.scaling.invert(pred.numpy())
    per_step = probs.reshape(len(rows), -1, probs.shape[-1]).mean(axis=1)
    streamed = np.stack([r["state_probs"] for r in rows])
    np.testing.assert_allclose(streamed, per_step, atol=1e-5)
    # anomaly score: the residuals of the one-step-ahead predictions over the whole run
    z = (whole[1:] - pred[:-1]) / np.asarray(reg.spec.scaling.std, np.float32)
    n = filtered[0].shape[0]
    expected = [np.sqrt(np.mean(z[: n - 1] ** 2))]
    expected += [np.sqrt(np.mean(z[k * n - 1 : (k + 1) * n - 1] ** 2)) for k in range(1, len(rows))]
    scores = [float(r["anomaly_score"][0]) for r in rows]
    np.testing.assert_allclose(scores, expected, rtol=1e-4, atol=1e-6)


def test_bilstm_runs_on_a_sliding_window(make_env):
    est = make_estimator(layer="bilstm", window=8, seed=6)
    env = EstimatorObservation(make_env(), est, reduce="last")
    rows = _episode_currents(env, 3, seed=2)
    whole = np.concatenate([anti_pulse_average(r["currents"], 12) for r in rows])
    last = np.stack([r["state_probs"] for r in rows])
    ends = [(k + 1) * 20 for k in range(len(rows))]
    windows = np.stack([whole[e - 8 : e] for e in ends])
    np.testing.assert_allclose(last, est.predict_proba(windows), atol=1e-5)


def test_reset_restarts_the_stream(make_env, estimator_files):
    env = EstimatorObservation(make_env(randomize=True), estimator_files["classifier"])
    first = _episode_currents(env, 3, seed=7)
    _episode_currents(env, 5, seed=8)
    again = _episode_currents(env, 3, seed=7)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a["state_probs"], b["state_probs"])


def test_mismatched_channels_name_both_sides(make_env):
    env = make_env()  # rms: 4 channels
    est = make_estimator(channels=tuple(f"J{j}_{p}" for j in range(1, 5) for p in "abc"))
    with pytest.raises(
        ValueError, match=r"classifier channels .*J1_a.* environment's channels .*J1_rms"
    ):
        EstimatorObservation(env, est)


def test_mismatched_sensor_mode_names_both_sides(make_env):
    with pytest.raises(ValueError, match=r"sensor mode 'dq'.*sensor mode is 'rms'"):
        EstimatorObservation(make_env(), make_estimator(sensor_mode="dq"))


def test_mismatched_sample_rate_names_both_sides(make_env):
    with pytest.raises(ValueError, match=r"expects samples at 40 Hz.*gives 20 Hz"):
        EstimatorObservation(make_env(), make_estimator(rate_hz=40.0))
    env = make_env(adc_rate=120.0, physics_rate=960.0)
    with pytest.raises(ValueError, match=r"expects samples at 20 Hz.*gives 10 Hz"):
        EstimatorObservation(env, make_estimator())


def test_wrapper_bad_input(make_env, tmp_path):
    env = make_env()
    with pytest.raises(ValueError, match="needs a classifier, a regressor or both"):
        EstimatorObservation(env)
    with pytest.raises(ValueError, match="reduce must be one of"):
        EstimatorObservation(env, make_estimator(), reduce="max")
    with pytest.raises(ValueError, match="task 'classification'"):
        EstimatorObservation(env, make_estimator(task="regression"))
    with pytest.raises(FileNotFoundError):
        EstimatorObservation(env, tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="not a readable safetensors"):
        EstimatorObservation(env, bad)
    wrapped = EstimatorObservation(env, make_estimator())
    with pytest.raises(ValueError, match="wrapped twice"):
        EstimatorObservation(wrapped, make_estimator())


# --------------------------------------------------------------------------------------
# Labels and the data set of the maintenance problem
# --------------------------------------------------------------------------------------
def _info(wear, active=False, joint="J2"):
    return {"health": np.asarray(wear), "obstruction": {"active": active, "joint": joint}}


def test_maintenance_labels():
    names = MAINTENANCE_LABELS
    assert names[maintenance_label(_info([0.1, 0.2, 0, 0]))] == "healthy"
    assert names[maintenance_label(_info([0.1, 0.3, 0, 0]))] == "worn"
    assert names[maintenance_label(_info([0.75, 0.3, 0, 0]))] == "critical"
    assert names[maintenance_label(_info([0.65, 0, 0, 0], active=True))] == "obstructed_J2"
    # critical wear outranks the obstruction that may be wearing the joint out
    assert names[maintenance_label(_info([0, 0, 0, 0.7], active=True, joint="J4"))] == "critical"
    assert names[maintenance_label(_info([0, 0, 0, 0], active=True, joint="J4"))] == (
        "obstructed_J4"
    )
    assert names[maintenance_label(_info([0.75, 0, 0, 0], joint="J4"))] == "critical"
    with pytest.raises(ValueError, match="name its joint"):
        maintenance_label(_info([0, 0, 0, 0], active=True, joint="none"))
    assert names[maintenance_label(_info([0.5, 0, 0, 0]), WearBands(0.6, 0.8))] == "healthy"
    with pytest.raises(ValueError, match="0 < worn < critical < 1"):
        WearBands(0.8, 0.7)
    with pytest.raises(ValueError, match="health"):
        maintenance_label({"obstruction": {"active": False}})
    with pytest.raises(ValueError, match="slow_share"):
        BehaviourConfig(slow_share=(0.5, 0.2))


def test_record_maintenance_dataset(tmp_path):
    ds = record_maintenance_dataset(
        3, first_seed=1_000_000, max_steps=15, segment_steps=5, progress=False
    )
    assert ds.label_names == MAINTENANCE_LABELS
    assert ds.channel_names == RMS_CHANNELS
    assert ds.sample_rate_hz == 20.0
    assert ds.meta["filter"] == {"name": "anti_pulse_average", "n": 12, "jitter": []}
    assert ds.meta["env_config"]["sensor_mode"] == "rms"
    assert len(ds) == 3 * 15 * 20
    assert set(np.unique(ds.split)) == {0, 1}
    assert np.all(ds.split[-15 * 20 :] == 1)  # the last episode is the test part
    assert ds.n_segments == 9
    again = CurrentDataset.load(ds.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(again.x, ds.x)
    for kwargs, match in (
        ({"n_episodes": 1}, "n_episodes"),
        ({"filter_n": 7}, "divide"),
        ({"test_fraction": 0.0}, "test_fraction"),
        ({"segment_steps": 0}, "segment_steps"),
    ):
        with pytest.raises(ValueError, match=match):
            record_maintenance_dataset(
                **{"n_episodes": 3, "max_steps": 2, "progress": False, **kwargs}
            )


def test_recorded_obstructed_episodes_meet_their_obstruction():
    """``obstructed_fraction`` adds episodes that each meet a forced obstruction, labelled as
    the obstruction (or as critical wear once it has worn the joint that far), split as the
    ordinary ones with each part's ordinary episodes first; a bad fraction is refused."""
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.obstruction import ObstructionConfig, forced_obstruction

    early = ObstructionConfig(
        probability=0.0,
        joints=("J4",),
        onset_s=(2.0, 3.0),
        duration_s=(100.0, 100.0),
        magnitude_fraction=(0.4, 0.4),
        contact_probability=0.0,
    )
    kwargs = {"faults": FaultConfig(obstruction=early)}
    ds = record_maintenance_dataset(
        4,
        max_steps=8,
        segment_steps=8,
        test_fraction=0.5,
        obstructed_fraction=0.5,
        env_kwargs=kwargs,
        progress=False,
    )
    episodes = ds.meta["episodes"]
    assert [e["reset_seed"] - 1_000_000 for e in episodes] == [0, 1, 4, 2, 3, 5]
    assert [e["split"] for e in episodes] == ["train"] * 3 + ["test"] * 3
    forced = [e["forced_obstruction"] for e in episodes]
    assert [f is None for f in forced] == [True, True, False, True, True, False]
    env = gym.make("ScaraCurrent-v0", randomize=True, **kwargs)
    assert forced[2] == forced_obstruction(env, 1_000_004)["obstruction"]
    env.close()
    per_episode = ds.y.reshape(6, -1)
    names = np.asarray(MAINTENANCE_LABELS)
    assert not np.isin(names[per_episode[[0, 1, 3, 4]]], ["obstructed_J4"]).any()
    for row in per_episode[[2, 5]]:  # from the onset (2-3 s) on: the obstruction
        assert set(names[row[4 * 20 :]]) <= {"obstructed_J4", "critical"}
        assert "obstructed_J4" in set(names[row])
    assert np.all(ds.split.reshape(6, -1)[3:] == 1) and ds.meta["obstructed_fraction"] == 0.5
    with pytest.raises(ValueError, match=r"obstructed_fraction must be a number in \[0, 1\]"):
        record_maintenance_dataset(3, max_steps=2, obstructed_fraction=1.5, progress=False)
    with pytest.raises(ValueError, match="obstructed_fraction > 0 needs an environment"):
        record_maintenance_dataset(
            3, max_steps=2, obstructed_fraction=0.5, env_kwargs={"faults": False}, progress=False
        )


def test_the_overhead_benchmark_runs_a_dq_jitter_classifier(tmp_path):
    """benchmarks/estimator_overhead.py with a classifier file of the dq mode with jitter
    inputs: the environment takes its sensor mode, the regressor its inputs."""
    dq_channels = tuple(f"J{j}_{p}" for j in range(1, 5) for p in "dq")
    q = tuple(c for c in dq_channels if c.endswith("_q"))
    est = make_estimator(channels=dq_channels, sensor_mode="dq", jitter=q)
    path = save_estimator(tmp_path / "dq_jitter.safetensors", est)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "estimator_overhead.py"
    run = subprocess.run(
        [sys.executable, str(script), "--classifier", str(path), "--steps", "20"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "12 inputs (4 jitter), sensor mode 'dq'" in run.stdout
    assert "wrapped / bare:" in run.stdout and "streaming, carried hidden state" in run.stdout


def test_a_jitter_estimator_reads_the_jitter_channels_end_to_end(tmp_path):
    """Recorded with jitter (of the q currents in the dq mode), the estimator's file names
    those channels, the wrapper feeds it the same columns, and streaming still equals the
    whole episode at once."""
    assert jitter_channels(("J1_d", "J1_q", "J2_d", "J2_q"), "dq") == (1, 3)
    assert jitter_channels(RMS_CHANNELS, "rms") == (0, 1, 2, 3)
    dq = {"sensor_mode": "dq"}
    ds = record_maintenance_dataset(
        3, max_steps=12, segment_steps=12, jitter=True, env_kwargs=dq, progress=False
    )
    q = tuple(f"J{j}_q" for j in range(1, 5))
    assert ds.channel_names[8:] == tuple(f"{c}_jitter" for c in q) and ds.x.shape[1] == 12
    assert ds.meta["filter"]["jitter"] == list(q)
    assert np.all(ds.x[:, 8:] >= 0.0) and np.any(ds.x[:, 8:] > 0.0)
    space = maintenance_search_space(hidden_size=(8, 8), epochs=(1, 1), window=(10, 12))
    result = tune_maintenance_estimator(
        ds, tmp_path, n_trials=1, max_windows=200, space=space, progress=False
    )
    est = load_estimator(result.estimator_path)
    assert est.spec.jitter == q and est.spec.channel_names == ds.channel_names
    with pytest.raises(ValueError, match="jitter channels need a filter"):
        dataclasses.replace(est.spec, filter_n=None)
    env = gym.make("ScaraCurrent-v0", **dq)
    try:
        wrapped = EstimatorObservation(env, result.estimator_path)
        obs, _ = wrapped.reset(seed=1_000_000)
        raw = [obs["currents"]]
        streamed = []
        for _ in range(3):
            obs, *_ = wrapped.step(0)
            raw.append(obs["currents"])
            streamed.append(obs["state_probs"])
        x = np.concatenate([estimator_inputs(c, 12, (1, 3, 5, 7)) for c in raw])  # reset's too
        whole, _ = est.step(x, est.init_state())
        np.testing.assert_allclose(
            np.stack(streamed), whole.reshape(4, -1, whole.shape[1]).mean(axis=1)[1:], atol=1e-5
        )
    finally:
        env.close()
    rms_env = gym.make("ScaraCurrent-v0")
    try:
        with pytest.raises(ValueError, match=r"jitter of channels \['J1_q'"):
            EstimatorObservation(rms_env, result.estimator_path)
    finally:
        rms_env.close()


def test_tune_maintenance_estimator_runs_the_bo_pipeline(tmp_path):
    ds = record_maintenance_dataset(3, max_steps=12, segment_steps=12, progress=False)
    space = maintenance_search_space(hidden_size=(8, 8), epochs=(1, 1), window=(10, 12))
    result = tune_maintenance_estimator(
        ds, tmp_path, n_trials=2, max_windows=200, space=space, progress=False
    )
    assert result.n_trials == 2
    est = load_estimator(result.estimator_path)
    assert est.label_names == MAINTENANCE_LABELS
    assert est.spec.filter_n == 12 and est.spec.sensor_mode == "rms"
    assert est.spec.model.input_diff and est.spec.model.causal  # streams with the changes
    env = gym.make("ScaraCurrent-v0")
    try:
        EstimatorObservation(env, result.estimator_path).reset(seed=0)
    finally:
        env.close()
    with pytest.raises(ValueError, match="dataset labels"):
        bad = CurrentDataset(
            ds.x,
            ds.y % 2,
            ds.t,
            ds.segment,
            ds.split,
            ds.channel_names,
            ("a", "b"),
            ds.sample_rate_hz,
            ds.meta,
        )
        tune_maintenance_estimator(bad, tmp_path, n_trials=1)


def test_a_seed_ensemble_plugs_in_as_an_estimator(make_env, estimator_files):
    """An ensemble file's estimator streams in the wrapper like a single model: two copies of
    one model give that model's state probabilities."""
    from predictors.estimator import EnsembleEstimator

    single = load_estimator(estimator_files["classifier"])
    spec = dataclasses.replace(single.spec, ensemble_seeds=(0, 1))
    ensemble = EnsembleEstimator([single, single], spec)
    one = _episode_currents(EstimatorObservation(make_env(), single), 3, seed=2)
    two = _episode_currents(EstimatorObservation(make_env(), ensemble), 3, seed=2)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_allclose(a["state_probs"], b["state_probs"], rtol=1e-6, atol=1e-7)
