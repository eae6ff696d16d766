"""The health estimator: labels, data set file, network, training, BO, file safety, metrics."""

from __future__ import annotations

import numpy as np
import pytest

from predictors.health.dataset import (
    RUL_CAP_S,
    HealthDataset,
    concatenate,
    life_ids,
    rul_labels,
)


def synthetic(n_episodes: int = 6, periods: int = 40, seed: int = 0) -> HealthDataset:
    """Episodes whose current level rises with a joint's wear (a learnable toy), one with a
    maintenance stop in the middle."""
    rng = np.random.default_rng(seed)
    parts = []
    for e in range(n_episodes):
        rate = rng.uniform(0.01, 0.03, 4)
        wear = np.clip(np.arange(periods)[:, None] * rate, 0, 1).astype(np.float32)
        stop = np.zeros(periods, bool)
        if e == 0:
            stop[periods // 2] = True
            wear[periods // 2 :] -= wear[periods // 2]
            wear = np.maximum(wear, 0)
        speed = np.where(np.arange(periods) % 10 < 5, 1.0, 0.5).astype(np.float32)
        x = 1.0 + wear[:, None, :] + 0.01 * rng.standard_normal((periods, 20, 4))
        x = np.concatenate([x, 0.1 * np.abs(rng.standard_normal((periods, 20, 4)))], axis=2)
        ob = np.zeros((periods, 4), bool)
        ob[5:8, 1] = e % 2 == 1
        ep = np.full(periods, e)
        parts.append(
            HealthDataset(
                x,
                speed,
                stop,
                wear,
                rul_labels(wear, speed, life_ids(ep, stop), 1.0),
                ob,
                ep,
                tuple(f"J{i}_rms" for i in range(1, 5))
                + tuple(f"J{i}_rms_jitter" for i in range(1, 5)),
                1.0,
                12,
                {"sensor_mode": "rms", "jitter": ["J1_rms", "J2_rms", "J3_rms", "J4_rms"]},
            )
        )
    return concatenate(parts)


def test_rul_label_is_wear_left_over_the_present_rate_and_slowing_lengthens_it():
    periods = 40
    speed = np.where(np.arange(periods) < 20, 1.0, 0.5)
    growth = np.where(speed == 1.0, 0.01, 0.004)
    wear = np.cumsum(growth)[:, None].repeat(4, axis=1)
    wear[:, 3] = 0.0  # a joint whose wear does not grow
    rul = rul_labels(wear, speed, np.zeros(periods, int), period_s=2.0)
    assert rul[10, 0] == pytest.approx((1 - wear[10, 0]) / (0.01 / 2.0), rel=1e-6)
    assert rul[30, 0] == pytest.approx((1 - wear[30, 0]) / (0.004 / 2.0), rel=1e-6)
    assert rul[30, 0] > rul[19, 0]
    assert np.all(rul[:, 3] == RUL_CAP_S)


def test_a_life_starts_with_an_episode_and_after_every_stop():
    episode = np.array([0, 0, 0, 0, 1, 1])
    stop = np.array([False, True, False, False, False, False])
    assert life_ids(episode, stop).tolist() == [0, -1, 1, 1, 2, 2]


def test_data_set_file_round_trip_and_a_foreign_file_is_refused(tmp_path):
    ds = synthetic(2, 12)
    back = HealthDataset.load(ds.save(tmp_path / "h.npz"))
    assert np.array_equal(back.x, ds.x) and np.array_equal(back.rul_s, ds.rul_s, equal_nan=True)
    assert back.channel_names == ds.channel_names and back.meta == ds.meta
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a health data set"):
        HealthDataset.load(tmp_path / "other.npz")


def test_data_set_refuses_mismatched_shapes():
    ds = synthetic(1, 10)
    with pytest.raises(ValueError, match="wear must have shape"):
        HealthDataset(
            ds.x,
            ds.speed,
            ds.stop,
            ds.wear[:, :3],
            ds.rul_s,
            ds.obstruction,
            ds.episode,
            ds.channel_names,
            1.0,
            12,
        )


@pytest.fixture(scope="module")
def fitted():
    import torch

    from predictors.health.training import HealthHyperParams, fit_health
    from predictors.health.tuning import split_robots

    torch.set_num_threads(1)
    train, val = split_robots(synthetic(), 0.34)
    hp = HealthHyperParams(inner_hidden=8, outer_hidden=16, epochs=80, learning_rate=1e-2)
    return fit_health(train, val, hp, seed=0), val


def test_training_learns_wear_on_unseen_robots(fitted):
    fit, val = fitted
    pred = fit.estimator.predict(val)
    run = ~val.stop
    rmse = float(np.sqrt(np.mean((pred["wear"][run] - val.wear[run]) ** 2)))
    assert rmse < 0.5 * float(np.std(val.wear[run]))
    assert fit.history[fit.best_epoch - 1][1] < fit.history[0][1]


def test_quantiles_are_ordered_and_outputs_in_range(fitted):
    fit, val = fitted
    pred = fit.estimator.predict(val)
    lo, hi = pred["rul_s_interval"][..., 0], pred["rul_s_interval"][..., 1]
    assert np.all(lo <= pred["rul_s"]) and np.all(pred["rul_s"] <= hi)
    assert np.all((pred["wear"] >= 0) & (pred["wear"] <= 1))
    assert np.all((pred["obstruction_probs"] >= 0) & (pred["obstruction_probs"] <= 1))


def test_streaming_equals_running_each_life_at_once_and_a_stop_resets(fitted):
    fit, _ = fitted
    ds = synthetic(1, 30, seed=3)  # episode 0 holds a stop at period 15
    est = fit.estimator
    pred = est.predict(ds)
    state, wear = est.init_state(), []
    for i in range(ds.n_periods):
        out, state = est.step(ds.x[i], float(ds.speed[i]), bool(ds.stop[i]), state)
        wear.append(out.wear)
    assert np.allclose(np.array(wear), pred["wear"], atol=1e-5)
    # after the stop the estimate equals a fresh life's on the same periods
    after = ds.select([0])
    fresh_state, first = None, None
    for i in range(16, 20):
        first, fresh_state = est.step(after.x[i], float(after.speed[i]), False, fresh_state)
    assert np.allclose(first.wear, pred["wear"][19], atol=1e-5)


def test_estimator_file_round_trip_and_tampering_is_refused(fitted, tmp_path):
    from predictors.health.estimator import load_health_estimator, save_health_estimator

    fit, val = fitted
    path = save_health_estimator(tmp_path / "h.safetensors", fit.estimator)
    back = load_health_estimator(path)
    assert np.allclose(back.predict(val)["wear"], fit.estimator.predict(val)["wear"])
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="integrity"):
        load_health_estimator(bad)
    with pytest.raises(FileNotFoundError):
        load_health_estimator(tmp_path / "missing.safetensors")


def test_bo_runs_trials_on_validation_robots_and_saves_the_best(tmp_path):
    import optuna

    from predictors.health.estimator import load_health_estimator
    from predictors.health.tuning import BEST_FILE, QUICK_SPACE, tune_health

    result = tune_health(synthetic(4, 20), tmp_path, n_trials=3, space=QUICK_SPACE, progress=False)
    assert len(result.trials) == 3
    assert (tmp_path / "health-tune.json").is_file()
    est = load_health_estimator(tmp_path / BEST_FILE)
    assert est.spec.facts["best_val_loss"] == pytest.approx(result.best_value, rel=1e-6)
    study = optuna.load_study(study_name="health-gp", storage=f"sqlite:///{tmp_path}/optuna.db")
    assert study.user_attrs["sampler"] == "GPSampler"
    assert len(study.trials) == 3


def test_bad_hyper_parameters_and_spaces_name_the_parameter():
    from predictors.health.model import HealthConfig
    from predictors.health.training import HealthHyperParams
    from predictors.health.tuning import HealthSearchSpace

    with pytest.raises(ValueError, match="layer must be one of"):
        HealthHyperParams(layer="bilstm")
    with pytest.raises(ValueError, match="inner must be one of"):
        HealthConfig(inner="conv")
    with pytest.raises(ValueError, match="dropout range"):
        HealthSearchSpace(dropout=(0.2, 1.5))


def test_prognostics_metrics_pass_a_perfect_prediction_and_fail_a_biased_one():
    from predictors.health.metrics import FailedLife, alpha_lambda, prognostic_horizon

    t = np.arange(1, 101, dtype=float)
    truth = 101.0 - t
    perfect = FailedLife(t, truth, truth.copy(), np.stack([truth, truth], 1))
    assert alpha_lambda(perfect) is True
    assert prognostic_horizon(perfect) == pytest.approx(99.0)  # from the first period
    late = FailedLife(t, truth, 1.5 * truth, np.stack([truth, truth], 1))
    assert alpha_lambda(late) is False
    # within ±0.2 * EOL = ±20 s once 0.5 * r* <= 20: from t = 61 s on, 39 s before EOL
    assert prognostic_horizon(late) == pytest.approx(39.0)


def test_wear_error_by_band_and_on_the_most_worn_joint():
    from predictors.health.metrics import largest_wear_rmse, wear_by_band

    true = np.array([[0.1, 0.9, 0.0, 0.0], [0.5, 0.85, 0.0, 0.0], [0.1, 0.2, 0.3, 0.3]])
    pred = true + np.array([[0.0, -0.1, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0], [0.0] * 4])
    rows = wear_by_band(true, pred)
    high = rows[-1]
    assert (
        high["n"] == 2 and high["rmse"] == pytest.approx(0.1) and high["bias"] == pytest.approx(0)
    )
    assert rows[0]["rmse"] == 0.0
    assert largest_wear_rmse(true, pred) == (pytest.approx(0.1), 2)


@pytest.mark.parametrize("layer", ["rnn", "lstm", "gru"])
def test_the_numpy_step_equals_the_torch_network(layer):
    import torch

    from predictors.health.model import HealthConfig, HealthNet
    from predictors.health.streaming import NumpyHealthStep

    torch.manual_seed(1)
    net = HealthNet(HealthConfig(layer=layer, n_inputs=6, inner_hidden=5, outer_hidden=7)).eval()
    z = np.random.default_rng(0).standard_normal((3, 20, 6)).astype(np.float32)
    speed = np.array([1.0, 0.5, 1.0], np.float32)
    with torch.no_grad():
        out, _ = net(torch.from_numpy(z)[None], torch.from_numpy(speed)[None])
    other = HealthNet(net.config).eval()  # a second member: the step batches over members
    with torch.no_grad():
        out2, _ = other(torch.from_numpy(z)[None], torch.from_numpy(speed)[None])
    step, state = NumpyHealthStep([net, other]), None
    for p in range(3):
        est, state = step.step(z[p], float(speed[p]), state)
        for m, o in enumerate((out, out2)):
            assert np.allclose(est["wear"][m], o.wear[0, p].numpy(), atol=1e-5)
            log_interval = np.log(est["rul_s_interval"][m])
            assert np.allclose(log_interval, o.log_rul[0, p][:, [0, 2]], atol=1e-4)


def _untrained_pair(**kwargs):
    from predictors.health.estimator import untrained_estimator

    joints = tuple(f"J{i}_rms" for i in range(1, 5))  # the channels of synthetic()
    return [untrained_estimator(joints, jitter=joints, seed=s, **kwargs) for s in (0, 1)]


@pytest.mark.parametrize("inner", ["pool", "recurrent"])
def test_an_ensemble_is_its_members_mean_and_streams_as_it_predicts(inner):
    from predictors.health.estimator import health_ensemble, mean_of_members
    from predictors.health.model import HealthConfig

    config = HealthConfig(inner=inner, inner_hidden=6, outer_hidden=8)
    members = _untrained_pair(config=config, reference_steps=None)
    ens = health_ensemble(members, seeds=[3, 7])
    assert ens.spec.ensemble_seeds == (3, 7) and ens.spec.n_members == 2
    ds = synthetic(2, 12, seed=5)
    singles = [m.predict(ds) for m in members]
    pred = ens.predict(ds)
    for k in pred:
        both = np.stack([p[k] for p in singles])
        assert np.allclose(pred[k], mean_of_members({k: both})[k])
    assert np.allclose(pred["wear"], (singles[0]["wear"] + singles[1]["wear"]) / 2, atol=1e-6)
    geometric = np.sqrt(singles[0]["rul_s"] * singles[1]["rul_s"])
    assert np.allclose(pred["rul_s"], geometric, rtol=1e-5)
    wear = []
    for i in range(ds.n_periods):
        if i == 0 or ds.episode[i] != ds.episode[i - 1]:
            state = ens.init_state()
        out, state = ens.step(ds.x[i], float(ds.speed[i]), bool(ds.stop[i]), state)
        wear.append(out.wear)
    assert np.allclose(np.array(wear), pred["wear"], atol=1e-5)


def test_an_ensemble_file_round_trips_and_a_single_network_file_is_unchanged(tmp_path):
    from predictors.health.estimator import (
        health_ensemble,
        load_health_estimator,
        save_health_estimator,
    )

    members = _untrained_pair()
    ds = synthetic(2, 12, seed=6)
    ens = health_ensemble(members, seeds=[0, 1])
    back = load_health_estimator(save_health_estimator(tmp_path / "e.safetensors", ens))
    assert back.spec == ens.spec
    for k, v in ens.predict(ds).items():
        assert np.array_equal(back.predict(ds)[k], v)
    single = load_health_estimator(save_health_estimator(tmp_path / "s.safetensors", members[0]))
    assert single.spec.n_members == 1
    assert np.array_equal(single.predict(ds)["wear"], members[0].predict(ds)["wear"])


def test_a_format_1_file_still_loads(tmp_path):
    """Files written before ensembles (format version 1: no ``ensemble_seeds``) load as one
    network."""
    import json

    from safetensors.torch import save

    from predictors.estimator_file import digest
    from predictors.health.estimator import load_health_estimator

    est = _untrained_pair()[0]
    meta = json.loads(est.spec.to_json())
    meta["format_version"] = 1
    del meta["ensemble_seeds"]
    text = json.dumps(meta, sort_keys=True)
    tensors = {k: v.contiguous() for k, v in est.members[0].state_dict().items()}
    path = tmp_path / "v1.safetensors"
    path.write_bytes(save(tensors, {"scara_pdm_health": text, "sha256": digest(text, tensors)}))
    back = load_health_estimator(path)
    assert back.spec.n_members == 1 and back.spec.ensemble_seeds == ()
    ds = synthetic(1, 8, seed=2)
    assert np.array_equal(back.predict(ds)["wear"], est.predict(ds)["wear"])


def test_bad_ensembles_are_refused_with_the_reason():
    import dataclasses

    from predictors.health.estimator import HealthEstimator, health_ensemble
    from predictors.health.model import HealthConfig

    a, b = _untrained_pair()
    with pytest.raises(ValueError, match="at least 2 estimators"):
        health_ensemble([a], seeds=[0])
    with pytest.raises(ValueError, match="ensemble_seeds"):
        health_ensemble([a, b], seeds=[1, 1])
    with pytest.raises(ValueError, match="one seed per estimator"):
        health_ensemble([a, b], seeds=[0])
    wider = _untrained_pair(config=HealthConfig(outer_hidden=20))[1]
    with pytest.raises(ValueError, match="more than its weights"):
        health_ensemble([a, wider], seeds=[0, 1])
    with pytest.raises(ValueError, match="must be single networks"):
        health_ensemble([health_ensemble([a, b], seeds=[0, 1]), a], seeds=[2, 3])
    with pytest.raises(ValueError, match="at least 2 distinct integers"):
        dataclasses.replace(a.spec, ensemble_seeds=(4,))
    two = dataclasses.replace(a.spec, ensemble_seeds=(0, 1))
    with pytest.raises(ValueError, match="declares 2 member"):
        HealthEstimator(a.members[0], two)


def test_an_estimator_refuses_a_data_set_of_other_channels():
    from predictors.health.estimator import untrained_estimator

    with pytest.raises(ValueError, match="channels .* not the ones the estimator reads"):
        untrained_estimator(("J1_rms",)).predict(synthetic(1, 8))


def test_rul_balance_gives_every_rul_band_the_same_weight_and_trains():
    """``rul_balance`` weights the (period, joint) pairs so that each band of
    ``RUL_BALANCE_EDGES_S`` sums to the same total over the training lives (the few pairs near
    a joint's end count as much as the many far from it), and a fit with it runs."""
    import torch

    from predictors.health.training import (
        RUL_BALANCE_EDGES_S,
        HealthHyperParams,
        fit_health,
        rul_band_weights,
    )
    from predictors.health.tuning import split_robots

    ds = synthetic()
    weights = rul_band_weights(ds)
    run = ~ds.stop
    bands = np.digitize(ds.rul_s[run], RUL_BALANCE_EDGES_S)
    totals = [weights[b] * np.sum(bands == b) for b in np.unique(bands)]
    assert np.allclose(totals, totals[0])
    assert np.isclose(np.mean(weights[bands]), 1.0)
    assert weights[bands].max() > 1.0 > weights[bands].min()
    with pytest.raises(ValueError, match="rul_balance"):
        HealthHyperParams(rul_balance=1)
    torch.set_num_threads(1)
    train, val = split_robots(ds, 0.34)
    hp = HealthHyperParams(inner_hidden=8, outer_hidden=8, epochs=3, rul_balance=True)
    fit = fit_health(train, val, hp, seed=0)
    assert np.isfinite(fit.best_val_loss) and fit.estimator.spec.hyperparams["rul_balance"]


def test_pace_augmentation_adds_every_life_at_a_faster_pace_and_trains():
    """``pace_augment=(2,)``: each training life again as every second period, its RUL labels
    halved (the cap kept), so that the estimator sees wear grow twice as fast; a fit runs."""
    import torch

    from predictors.health.dataset import RUL_CAP_S, RUL_FLOOR_S
    from predictors.health.inputs import recorded_inputs
    from predictors.health.training import HealthHyperParams, _Batches, fit_health
    from predictors.health.tuning import split_robots

    ds = synthetic(3, 20)
    inputs = recorded_inputs(ds.x, ds.speed, ds.stop, ds.episode, None)
    zero, one = np.zeros(inputs.shape[2]), np.ones(inputs.shape[2])
    plain = _Batches(ds, inputs, zero, one)
    paced = _Batches(ds, inputs, zero, one, paces=(2,), rng=np.random.default_rng(0))
    n = len(plain.lives)
    assert len(paced.lives) == 2 * n and paced.paces == [1] * n + [2] * n
    for own, fast in zip(paced.lives[:n], paced.lives[n:], strict=True):
        assert set(fast) <= set(own) and len(fast) in (len(own) // 2, (len(own) + 1) // 2)
        assert np.all(np.diff(fast) == 2)
        rul, half = ds.rul_s[fast], paced._rul_s(fast, 2)
        assert np.allclose(half, np.where(rul >= RUL_CAP_S, rul, rul / 2))
    *_, log_rul, _, mask, _ = paced.batch([n])
    m = int(mask[0].sum())
    expected = np.maximum(paced._rul_s(paced.lives[n], 2), RUL_FLOOR_S)
    assert np.allclose(np.exp(log_rul[0, :m].numpy()), expected, rtol=1e-5)
    with pytest.raises(ValueError, match="pace_augment"):
        HealthHyperParams(pace_augment=(1,))
    torch.set_num_threads(1)
    train, val = split_robots(synthetic(), 0.34)
    hp = HealthHyperParams(inner_hidden=4, outer_hidden=8, epochs=2, pace_augment=(2, 3))
    fit = fit_health(train, val, hp, seed=0)
    assert fit.best_epoch >= 1 and fit.estimator.spec.hyperparams["pace_augment"] == (2, 3)
