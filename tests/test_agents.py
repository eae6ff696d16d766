"""Maintenance agents: configs, training (for real, on a small budget), safe agent files,
evaluation.json, and the command line."""

from __future__ import annotations

import base64
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents.agent_io import META_MEMBER, load_policy, read_agent_meta
from agents.cli import main as cli_main
from agents.evaluate import (
    EvaluationSettings,
    PolicySpec,
    evaluate_all,
    markdown_table,
    paired_difference,
    run_specs,
    summarise,
)
from agents.evaluation import evaluate
from agents.features import (
    ESTIMATOR_FEATURES,
    FeatureConfig,
    PolicyFeatures,
    observation_wrappers,
)
from agents.pretrain import PretrainConfig
from agents.training import (
    AgentConfig,
    beats,
    currents_alone,
    load_config,
    teacher_runs,
    train_agent,
    validation_workers,
)
from agents.training import make_env as make_config_env
from agents.wear_readout import WearReadout
from scara_gym.envs.maintenance import ACTION_MAINTAIN

REPO_ROOT = Path(__file__).resolve().parents[1]
SHORT = 30  # periods per episode in these tests


def stump_readout(
    column: int = 4, threshold: float = 0.2, low: float = 0.0, high: float = 1.0
) -> WearReadout:
    """A read-out of six columns that reads ``high`` on every joint whose ``column`` exceeds
    ``threshold``, else ``low``: one tree of one split."""
    tree = {
        "baseline": low,
        "roots": [0],
        "feature": [column, 0, 0],
        "threshold": [threshold, None, None],
        "left": [1, 1, 2],
        "right": [2, 1, 2],
        "value": [0.0, 0.0, high - low],
        "depth": 1,
    }
    return WearReadout.from_dict({"n_columns": 6, "joints": [tree] * 4}, 4)


def tiny_config(**changes) -> AgentConfig:
    """A PPO config that trains in seconds: one env, short episodes, small batches."""
    base = load_config(
        "ppo",
        total_timesteps=256,
        n_envs=1,
        vec_env="dummy",
        max_episode_steps=SHORT,
        eval_freq=0,
        checkpoint_freq=0,
        net_arch=(16,),
    )
    hp = {**base.hyperparams, "n_steps": 128, "batch_size": 64, "n_epochs": 2}
    return base.replace(hyperparams=hp, **{"pretrain": PretrainConfig(), **changes})


@pytest.fixture(scope="module")
def classifier_file(tmp_path_factory):
    from test_wrappers import make_estimator

    from predictors.estimator import save_estimator

    return save_estimator(tmp_path_factory.mktemp("est") / "cls.safetensors", make_estimator())


@pytest.fixture(scope="module")
def trained(tmp_path_factory, classifier_file):
    """A PPO agent with the estimator, trained for 256 steps."""
    out = tmp_path_factory.mktemp("agent")
    cfg = tiny_config(eval_freq=128, eval_episodes=1, checkpoint_freq=128)
    return train_agent(
        cfg, out, estimator_files={"classifier": classifier_file}, progress=False, tensorboard=False
    )


# --------------------------------------------------------------------------------------
# Configs and features
# --------------------------------------------------------------------------------------
def test_configs_load_and_validate(tmp_path):
    ppo = load_config("ppo")
    assert ppo.algorithm == "ppo" and ppo.hyperparams["gamma"] == 0.995
    drag = load_config("ppo_drag")
    assert drag.env["sensor_mode"] == "dq" and drag.env["command_observation"] is True
    assert drag.features.drag and not ppo.features.drag
    assert drag.hyperparams == ppo.hyperparams
    ripple = load_config("ppo_ripple")
    assert ripple.env == drag.env and ripple.features.drag and ripple.features.ripple
    assert not drag.features.ripple and ripple.hyperparams == ppo.hyperparams
    assert ppo.selection_margin == 0.0 and ripple.selection_margin == 2.0
    assert not ppo.estimator_jitter and ripple.estimator_jitter
    assert ppo.pretrain.lead_periods == 0.0 and ripple.pretrain.lead_periods == 8.0
    assert not ppo.pretrain.obstruction_lead and ripple.pretrain.obstruction_lead
    assert not load_config("ppo_ripple", estimator_jitter=False).estimator_jitter
    assert ppo.estimator_obstructed_fraction == 0.0
    assert ripple.estimator_obstructed_fraction == 1.0
    dqn = load_config("dqn")
    assert dqn.algorithm == "dqn" and "exploration_fraction" in dqn.hyperparams
    assert load_config("ppo", algorithm="dqn").hyperparams == dqn.hyperparams
    assert AgentConfig.from_dict(ppo.to_dict()) == ppo
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1"):
        load_config("ppo", n_envs=0)
    with pytest.raises(ValueError, match="reward_scale"):
        load_config("ppo", reward_scale=-1.0)
    with pytest.raises(ValueError, match="seed must be an integer in 0..999"):
        load_config("ppo", seed=1000)
    with pytest.raises(ValueError, match=r"selection_margin must be a number in \[0, 10\]"):
        load_config("ppo", selection_margin=-1.0)
    with pytest.raises(ValueError, match="estimator_jitter must be true or false"):
        load_config("ppo", estimator_jitter="yes")
    with pytest.raises(
        ValueError, match=r"estimator_obstructed_fraction must be a number in \[0, 1\]"
    ):
        load_config("ppo", estimator_obstructed_fraction=2)
    bad = tmp_path / "bad.toml"
    bad.write_text('algorithm = "ppo"\n[ppo]\nnot_an_argument = 3\n')
    with pytest.raises(ValueError, match=r"unknown or reserved settings \['not_an_argument'\]"):
        load_config(bad)
    bad.write_text('algorithm = "ppo"\n[ppo]\nseed = 3\n')
    with pytest.raises(ValueError, match="reserved"):
        load_config(bad)
    bad.write_text('algorithm = "a2c"\n')
    with pytest.raises(ValueError, match="algorithm must be one of"):
        load_config(bad)
    bad.write_text("total_timesteps = [\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(FileNotFoundError, match="no config 'nope'"):
        load_config("nope")
    with pytest.raises(ValueError, match="unknown feature settings"):
        FeatureConfig.from_dict({"ema": 3})
    with pytest.raises(ValueError, match="ema_steps"):
        FeatureConfig(ema_steps=0.5)
    with pytest.raises(ValueError, match="fast_ema_steps"):
        FeatureConfig(fast_ema_steps=True)
    with pytest.raises(ValueError, match=r"peak_quantile must be a number in \[0.5, 1\]"):
        FeatureConfig(peak_quantile=0.2)
    with pytest.raises(ValueError, match="peak_sensitivity must be 4 finite numbers >= 0"):
        FeatureConfig(peak_sensitivity=(0.1, 0.2, -0.1, 1.0))
    with pytest.raises(ValueError, match="peak_sensitivity must be 4 finite numbers"):
        FeatureConfig(peak_sensitivity=(0.1, 0.2))
    with pytest.raises(ValueError, match="rise_quantiles must be distinct increasing numbers"):
        FeatureConfig(rise_quantiles=(0.5, 0.25))
    with pytest.raises(ValueError, match=r"rise_quantiles .* in \[0, 1\]"):
        FeatureConfig(rise_quantiles=(0.5, 1.5))
    with pytest.raises(ValueError, match="reference_skip must be an integer >= 0"):
        FeatureConfig(reference_skip=-1)
    with pytest.raises(ValueError, match="readout_quantiles must be distinct increasing"):
        FeatureConfig(readout_quantiles=(0.5, 0.5))
    with pytest.raises(ValueError, match="a readout needs readout_quantiles"):
        FeatureConfig(readout=stump_readout())
    with pytest.raises(ValueError, match=r"reads 6 columns per joint, but readout_quantiles=\[\]"):
        FeatureConfig(readout_quantiles=(), readout=stump_readout())
    with pytest.raises(ValueError, match="must be a dict with 'n_columns' and 'joints'"):
        FeatureConfig(readout_quantiles=(0.5,), readout=[[0.1] * 6] * 4)
    broken = stump_readout().to_dict()
    broken["joints"][1]["left"][0] = 7
    with pytest.raises(ValueError, match="link outside their 3 nodes"):
        FeatureConfig(readout_quantiles=(0.5,), readout=broken)
    fitted = FeatureConfig(
        peak_sensitivity=[0.2, 0.1, 0.0, 1.5],
        rise_quantiles=[0.1, 0.5],
        readout_quantiles=[0.5],
        readout=stump_readout().to_dict(),
    )
    assert fitted.rise_quantiles == (0.1, 0.5) and fitted.readout_columns == 6
    again = FeatureConfig.from_dict(json.loads(json.dumps(fitted.to_dict(), allow_nan=False)))
    assert again.to_dict() == fitted.to_dict()
    assert FeatureConfig.from_dict(FeatureConfig().to_dict()) == FeatureConfig()


def test_feature_level_is_the_rms_over_periods(make_env):
    """Periods that alternate loud and quiet (a period is not a whole cycle; by 2x, within the
    reference's outlier ratio, as a real joint's do) average to the RMS over both, and a robot
    as loud as its reference reads a ratio of 0."""
    features = PolicyFeatures(make_env(), FeatureConfig(ema_steps=8.0, reference_steps=4))
    loud = np.full((240, 4), 2.0, dtype=np.float32)
    quiet = np.full((240, 4), 1.0, dtype=np.float32)
    speed, running = np.array([1.0], np.float32), np.array([0.0], np.float32)
    features.reset_state()
    for k in range(200):
        obs = {"currents": loud if k % 2 else quiet, "speed": speed, "maintenance": running}
        out = features.observation(obs)
    np.testing.assert_allclose(np.exp(out["level"]), np.sqrt(2.5), rtol=0.03)  # not 1.5 A
    np.testing.assert_allclose(out["level_ratio"], 0.0, atol=0.03)
    for _ in range(4):  # a joint that turns loud shows in the fast ratio first
        obs = {"currents": 2.0 * loud, "speed": speed, "maintenance": running}
        out = features.observation(obs)
    assert np.all(out["level_ratio_fast"] > np.log(2.0 * 2.0 / np.sqrt(2.5)) - 0.1)
    assert np.all(out["level_ratio"] < out["level_ratio_fast"] - 0.2)


def _move_and_dwell(move_a: float, dwell_a: float, moving_share: float = 0.3) -> np.ndarray:
    """One period (240 samples, 4 joints) that moves for ``moving_share`` of it, else dwells."""
    x = np.full((240, 4), dwell_a, dtype=np.float32)
    x[: int(240 * moving_share)] = move_a
    return x


def test_joint_samples_pool_the_channels_of_a_joint():
    from agents.baselines import joint_rms_levels, joint_samples

    period = _move_and_dwell(2.0, 0.5)
    three_phase = np.repeat(period, 3, axis=1)
    three_phase[:, 1::3] *= -1.0
    joints = joint_samples(three_phase)
    assert joints.shape == (4, 20 * 3)
    np.testing.assert_allclose(np.abs(joints), np.abs(joint_samples(period)).repeat(3, axis=1))
    np.testing.assert_allclose(joint_rms_levels(period), np.sqrt(0.3 * 4 + 0.7 * 0.25))


def test_peak_ratio_follows_the_moves_while_the_rms_ratio_dilutes(make_env):
    """Friction grows with wear and acts while a joint moves: twice the current of the moves
    reads log 2 in the peak ratios, however long the dwells (whose holding current stays)."""
    features = PolicyFeatures(make_env(), FeatureConfig(reference_steps=4))
    speed, running = np.array([1.0], np.float32), np.array([0.0], np.float32)
    features.reset_state()
    for k in range(60):
        worn = k >= 10
        obs = {
            "currents": _move_and_dwell(2.0 if worn else 1.0, 0.8),
            "speed": speed,
            "maintenance": running,
        }
        out = features.observation(obs)
        if k == 10:  # the first worn period: the fast ratio leads
            assert np.all(out["peak_ratio_fast"] > out["peak_ratio"] + 0.2)
    np.testing.assert_allclose(out["peak_ratio"], np.log(2.0), atol=0.01)
    np.testing.assert_allclose(out["peak_ratio_fast"], np.log(2.0), atol=0.01)
    assert np.all(out["level_ratio"] < np.log(2.0) - 0.2)


def _run_features(features: PolicyFeatures, periods) -> dict[str, np.ndarray]:
    speed, running = np.array([1.0], np.float32), np.array([0.0], np.float32)
    features.reset_state()
    for currents in periods:
        out = features.observation({"currents": currents, "speed": speed, "maintenance": running})
    return out


def test_current_rise_reads_the_dwells_in_amps_where_the_peak_ratio_does_not(make_env):
    """A dwell current that grows by 0.3 A (ripple, friction) rises the low quantiles by 0.3 A
    and leaves the moves' peak ratio at 0; a joint whose every current doubles (a weaker
    magnet) reads log 2 in the peak ratio and its dwell and move currents in the rises."""
    config = FeatureConfig(reference_steps=4, rise_quantiles=(0.05, 0.5, 0.75))
    features = PolicyFeatures(make_env(), config)
    assert features.observation_space["current_rise"].shape == (4 * 3,)
    new = [_move_and_dwell(1.0, 0.1)] * 10
    rippled = _run_features(features, new + [_move_and_dwell(1.0, 0.4)] * 20)
    rise = rippled["current_rise"].reshape(4, 3)
    np.testing.assert_allclose(rise[:, :2], 0.3, atol=1e-5)  # the dwells: 70 % of the period
    np.testing.assert_allclose(rise[:, 2], 0.0, atol=1e-5)  # the top 30 %: the moves
    np.testing.assert_allclose(rippled["peak_ratio"], 0.0, atol=1e-5)
    scaled = _run_features(features, new + [_move_and_dwell(2.0, 0.2)] * 20)
    np.testing.assert_allclose(scaled["peak_ratio"], np.log(2.0), atol=0.01)
    np.testing.assert_allclose(
        scaled["current_rise"].reshape(4, 3), [[0.1, 0.1, 1.0]] * 4, atol=1e-5
    )
    unused = PolicyFeatures(make_env(), FeatureConfig(rise_quantiles=()))
    assert "current_rise" not in unused.observation_space.spaces


def test_readout_columns_are_the_joint_features_and_their_rises(make_env):
    """A joint's read-out columns are its four ratio features, the rise of each read-out
    quantile as ``current_rise`` gives it, and a constant; ``fitted_wear`` reads them."""
    from agents.features import RATIO_FLOOR, READOUT_RATIOS, wear_readout

    readout = stump_readout(column=4, threshold=0.2, low=0.1, high=0.7)
    config = FeatureConfig(
        reference_steps=4,
        rise_quantiles=(0.5,),
        readout_quantiles=(0.5,),
        readout=readout,
    )
    features = PolicyFeatures(make_env(), config)
    assert features.observation_space["fitted_wear"].shape == (1,)
    np.testing.assert_array_equal(features.joint_columns, np.zeros((4, 6)))
    out = _run_features(
        features, [_move_and_dwell(1.0, 0.1)] * 10 + [_move_and_dwell(1.5, 0.4)] * 12
    )
    columns = features.joint_columns
    for i, key in enumerate(READOUT_RATIOS):
        np.testing.assert_allclose(columns[:, i], out[key], atol=1e-6)
    np.testing.assert_allclose(columns[:, 4], out["current_rise"], atol=1e-6)
    np.testing.assert_array_equal(columns[:, 5], 1.0)
    np.testing.assert_allclose(out["fitted_wear"], 0.7)  # the median's rise, 0.3 A, is > 0.2
    np.testing.assert_allclose(out["fitted_wear"], wear_readout(columns, readout))
    first = _run_features(features, [_move_and_dwell(1.0, 0.1)])  # references still forming
    np.testing.assert_array_equal(first["fitted_wear"], 0.0)
    # currents at 0.45 of the reference (a log-ratio of -0.8): the policy's ratios stop at the floor
    quiet = _run_features(
        features, [_move_and_dwell(1.0, 0.1)] * 10 + [_move_and_dwell(0.45, 0.045)] * 30
    )
    for key in READOUT_RATIOS:
        np.testing.assert_array_equal(quiet[key], RATIO_FLOOR)
    np.testing.assert_array_equal(features.joint_columns[:, :4], RATIO_FLOOR)
    # a sensor dropout reads far below the reference: the read-out's columns stop at the floor
    _run_features(features, [_move_and_dwell(1.0, 0.1)] * 10 + [_move_and_dwell(0.0, 0.0)] * 12)
    np.testing.assert_array_equal(features.joint_columns[:, :4], RATIO_FLOOR)
    np.testing.assert_allclose(features.joint_columns[:, 4], -0.1, atol=1e-6)  # the dwells'
    # 0.1 A gone: the median falls by 0.1 A, above the rise's floor
    plain = PolicyFeatures(make_env(), FeatureConfig(readout_quantiles=(0.5,)))
    assert "fitted_wear" not in plain.observation_space.spaces  # until a warm start fits it
    assert plain.joint_columns.shape == (4, 6)


def test_a_dead_channel_reads_as_worn_out(make_env):
    """A joint whose channel reads the noise floor in most of its last ``DEAD_CHANNEL_PERIODS``
    periods (their median) counts as worn out in ``fitted_wear`` (its wear cannot be seen, and a
    maintenance clears the fault); one dead period, a channel dead from the start, a
    single one among sound ones, or a joint at 0.6 of its reference do not."""
    from agents.features import DEAD_CHANNEL_PERIODS, HELD_WHEN_DEAD, UNSEEN_WEAR

    config = FeatureConfig(
        reference_steps=4, readout_quantiles=(0.5,), readout=stump_readout(low=0.1, high=0.7)
    )
    features = PolicyFeatures(make_env(), config)
    reference = [_move_and_dwell(1.0, 0.1)] * 6
    sound = _move_and_dwell(1.05, 0.1)  # a little louder: the read-out's columns are set
    dead = sound.copy()
    dead[:, 1] = 0.0  # the elbow's channel drops out
    for periods, fitted, elbow_dead in (
        (reference + [sound], 0.1, False),
        (reference + [dead], 0.1, False),
        (reference + [dead] * (DEAD_CHANNEL_PERIODS // 2 + 1), UNSEEN_WEAR, True),
        (reference + [dead] * DEAD_CHANNEL_PERIODS, UNSEEN_WEAR, True),
        (reference + [dead] + [sound] * (DEAD_CHANNEL_PERIODS - 1), 0.1, False),
        (reference + [0.6 * sound] * 8, 0.1, False),
        ([dead] * 10, 0.0, False),  # dead from the start: the reference is the noise floor
    ):
        out = _run_features(features, periods)
        np.testing.assert_allclose(out["fitted_wear"], fitted)
        np.testing.assert_array_equal(features.dead_channels, [False, elbow_dead, False, False])
    features.reset_state()
    assert not features.dead_channels.any()
    # while the elbow is dead, its level and ratios hold their last live values; the others run on
    live = _run_features(features, reference + [sound] * 2 + [dead] * (DEAD_CHANNEL_PERIODS // 2))
    held = _run_features(features, reference + [sound] * 2 + [dead] * 12)
    louder = _run_features(features, reference + [sound] * 2 + [dead] * 12 + [1.2 * dead] * 4)
    for key in HELD_WHEN_DEAD:
        np.testing.assert_array_equal(held[key][1], live[key][1])
        np.testing.assert_array_equal(louder[key][1], live[key][1])
    assert live["level"][1] > np.log(0.5)  # near the elbow's level of 1 A, not the dropout's
    assert np.all(louder["level"][[0, 2, 3]] > held["level"][[0, 2, 3]])


def test_friction_current_is_read_apart_from_the_inertia():
    """On synthetic q currents (Coulomb + viscous friction + inertia + a constant), the fitted
    friction current does not move with the inertia (a heavier payload) and doubles with the
    friction, where the peak of |i| moves with both."""
    from agents.features import friction_current

    t = np.linspace(0.0, 8.0, 160)
    command = np.stack([np.sin(2 * np.pi * t / 1.7) * (1 + 0.5 * j) for j in range(4)])

    def currents(friction: float, inertia: float) -> np.ndarray:
        return (
            friction * (np.sign(command) + 0.2 * command)
            + inertia * np.gradient(command, axis=1)
            + 0.05
        )

    light, _ = friction_current(currents(0.3, 2.0), command)
    heavy, _ = friction_current(currents(0.3, 6.0), command)
    worn, speed = friction_current(currents(0.6, 2.0), command)
    np.testing.assert_allclose(heavy, light, rtol=1e-6)
    np.testing.assert_allclose(worn, 2 * light, rtol=1e-6)
    np.testing.assert_allclose(light, 0.3 * (1 + 0.2 * speed), rtol=0.05)
    assert np.all(np.abs(currents(0.3, 6.0)).max(1) > 1.5 * np.abs(currents(0.3, 2.0)).max(1))
    still = command.copy()
    still[2] = 0.0  # a joint that does not move: no fit, no friction read
    assert friction_current(currents(0.3, 2.0), still)[0][2] == 0.0


def test_drag_ratio_reads_a_worn_shoulder_on_a_real_robot(make_env):
    """With ``drag=True`` on a ``"dq"`` robot with the commanded motion, a sound robot's drag
    ratios stay near 0 and a shoulder worn after the reference raises its own drag ratio more
    than its peak ratio; without a dq sensor and the command, ``drag=True`` raises."""
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    frozen = FaultConfig(None, WearConfig(rate=(1e-9, 1e-9), demag_probability=0.0), None)
    config = FeatureConfig(drag=True, reference_skip=1)
    env = PolicyFeatures(
        make_env(sensor_mode="dq", command_observation=True, randomize=True, faults=frozen),
        config,
    )
    assert env.observation_space["drag_ratio"].shape == (4,)
    env.reset(seed=4)
    for _ in range(20):
        obs, *_ = env.step(0)
        assert env.observation_space.contains(obs)
    assert np.all(np.abs(obs["drag_ratio"][:3]) < 0.3)
    env.unwrapped.wear.wear[0] = 0.9  # the shoulder wears out after its reference
    for _ in range(10):
        obs, *_ = env.step(0)
    assert obs["drag_ratio"][0] > 0.3
    assert obs["drag_ratio"][0] > 1.5 * obs["peak_ratio"][0]
    for kwargs in ({"sensor_mode": "dq"}, {"command_observation": True}):
        with pytest.raises(ValueError, match=r"drag=True needs .* this one has"):
            PolicyFeatures(make_env(**kwargs), config)


def test_the_ripple_level_reads_the_changes_where_a_joint_moves():
    """``moving_changes`` keeps a joint's absolute sample-to-sample changes where it moves at
    both samples, and ``ripple_level`` pools them over periods into their 0.75 quantile: a
    jitter during the moves counts, whatever the current does at the dwells, and a joint that
    stands reads 0."""
    from agents.features import RIPPLE_QUANTILE, moving_changes, ripple_level

    n = 200
    command = np.zeros((4, n))
    command[:3, 50:150] = np.sin(np.linspace(0.0, np.pi, 100))  # J4 stands
    jitter = np.where(np.arange(n) % 2, 0.1, -0.1)  # changes of 0.2 A
    current = np.stack([jitter * (j + 1) for j in range(4)])
    current[:, :50] += np.linspace(0.0, 5.0, 50)  # a ramp at a dwell does not count
    changes = moving_changes(current, command)
    moving = np.abs(command[0]) > 0.05
    assert len(changes[0]) == np.sum(moving[1:] & moving[:-1])
    np.testing.assert_allclose(changes[1], 0.4)
    assert changes[3].size == 0
    assert RIPPLE_QUANTILE > 0.5
    level = ripple_level(
        [changes, moving_changes(3.0 * current, command)]
    )  # half 0.2 A, half 0.6 A
    np.testing.assert_allclose(level, [0.6, 1.2, 1.8, 0.0])


def test_ripple_rise_reads_a_worn_wrist_on_a_real_robot(make_env):
    """With ``ripple=True`` on a ``"dq"`` robot with the commanded motion, a sound robot's
    ripple rises stay near 0 A and a wrist worn after the reference raises its own by about
    what its bearing's torque ripple adds, the other joints' staying put; an EMI spike does not
    move it; without a dq sensor and the command ``ripple=True`` raises."""
    from agents.features import RIPPLE_RISES, ObservationPipeline
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    frozen = FaultConfig(None, WearConfig(rate=(1e-9, 1e-9), demag_probability=0.0), None)
    config = FeatureConfig(ripple=True, reference_skip=1, readout_quantiles=(0.5,))
    assert config.readout_ratios[-2:] == RIPPLE_RISES
    base = make_env(sensor_mode="dq", command_observation=True, randomize=True, faults=frozen)
    env = PolicyFeatures(base, config)
    assert env.observation_space["ripple_rise"].shape == (4,)
    env.reset(seed=4)
    for _ in range(12):
        obs, *_ = env.step(0)
        assert env.observation_space.contains(obs)
    assert np.all(np.abs(obs["ripple_rise"]) < 0.01)
    env.unwrapped.wear.wear[3] = 0.9  # the wrist wears out after its reference
    for _ in range(10):
        obs, *_ = env.step(0)
    assert 0.15 < obs["ripple_rise"][3] < 0.3  # 0.21 ± 0.004 A over robots of the class
    assert obs["ripple_rise_fast"][3] > 0.15
    assert np.all(np.abs(obs["ripple_rise"][:3]) < 0.01)
    np.testing.assert_allclose(
        env.joint_columns[:, 4:6].T, [obs[k] for k in RIPPLE_RISES], rtol=1e-6
    )

    plain, spiked = (ObservationPipeline([PolicyFeatures(base, config)]) for _ in range(2))
    raw, _ = base.reset(seed=5)
    for _ in range(10):
        raw = base.step(0)[0]
        hit = dict(raw, currents=raw["currents"].copy())
        hit["currents"][100, 1::2] += 5.0  # an EMI spike on every q channel
        a, b = plain(raw), spiked(hit)
    np.testing.assert_allclose(a["ripple_rise"], b["ripple_rise"], atol=2e-3)
    for kwargs in ({"sensor_mode": "dq"}, {"command_observation": True}):
        with pytest.raises(ValueError, match=r"^ripple=True needs .* this one has"):
            PolicyFeatures(make_env(**kwargs), config)


def test_dq_features_read_the_q_channel_alone(make_env):
    """On a ``"dq"`` robot every feature reads each joint's q channel: the d channels, which
    carry no torque, can be anything without moving a feature, and the level is the RMS of
    the filtered q channel."""
    from agents.baselines import joint_samples
    from agents.features import ObservationPipeline
    from predictors.reference import LEVEL_FLOOR_A

    env = make_env(sensor_mode="dq", command_observation=True, randomize=True)
    config = FeatureConfig(reference_steps=3, drag=True, readout_quantiles=(0.5,))
    plain, scrambled, doubled = (
        ObservationPipeline([PolicyFeatures(env, config)]) for _ in range(3)
    )
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    squares = []
    for _ in range(14):
        obs = env.step(0)[0]
        other, twice = dict(obs), dict(obs)
        other["currents"] = obs["currents"].copy()
        other["currents"][:, 0::2] = rng.normal(0.0, 3.0, other["currents"][:, 0::2].shape)
        twice["currents"] = obs["currents"].copy()
        twice["currents"][:, 1::2] *= 2.0
        a, b, c = plain(obs), scrambled(other), doubled(twice)
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        squares.append(np.mean(joint_samples(obs["currents"])[:, 1::2] ** 2, axis=1))
    assert np.all(a["peak_ratio"] != 0.0) and np.all(a["drag_ratio"] != 0.0)
    np.testing.assert_allclose(c["level"] - a["level"], np.log(2.0), atol=0.02)
    mean_square = squares[0]
    for square in squares[1:]:  # the level's exponential average over ema_steps periods
        mean_square = mean_square + (1.0 - np.exp(-1.0 / config.ema_steps)) * (square - mean_square)
    np.testing.assert_allclose(a["level"], np.log(np.sqrt(mean_square) + LEVEL_FLOOR_A), rtol=1e-4)


def test_a_reference_above_the_class_bound_reads_as_unseen(make_env):
    """A joint whose reference at the nominal speed lies above ``reference_bound`` (taken under
    an obstruction) reads ``UNSEEN_WEAR`` in ``fitted_wear``; a reference below it, one not yet
    complete, or one at the slow speed does not."""
    from agents.baselines import joint_rms_levels
    from agents.features import UNSEEN_WEAR, tainted_references
    from predictors.reference import LEVEL_FLOOR_A

    readout = stump_readout(low=0.1, high=0.7)
    plain = FeatureConfig(reference_steps=4, readout_quantiles=(0.5,), readout=readout)
    reference = [_move_and_dwell(1.0, 0.1)] * 6
    sound = _move_and_dwell(1.05, 0.1)
    out = _run_features(PolicyFeatures(make_env(), plain), reference + [sound])
    log_reference = out["level"] - out["level_ratio"]
    expected = np.log(joint_rms_levels(reference[0]) + LEVEL_FLOOR_A)
    np.testing.assert_allclose(log_reference, expected, atol=1e-5)
    wrist_above = dataclasses.replace(
        plain, reference_bound=tuple((log_reference + [1, 1, 1, -0.1]).tolist())
    )
    all_below = dataclasses.replace(plain, reference_bound=tuple((log_reference + 0.1).tolist()))
    for config, periods, fitted, wrist in (
        (wrist_above, reference + [sound], UNSEEN_WEAR, True),
        (wrist_above, reference[:3], 0.0, False),  # no reference yet
        (all_below, reference + [sound], 0.1, False),
        (plain, reference + [sound], 0.1, False),  # no bound: nothing is tainted
    ):
        features = PolicyFeatures(make_env(), config)
        out = _run_features(features, periods)
        np.testing.assert_allclose(out["fitted_wear"], fitted)
        np.testing.assert_array_equal(features.tainted_references, [False] * 3 + [wrist])
        np.testing.assert_array_equal(features.unseen_joints, features.tainted_references)
    slow = dict(out, speed=np.array([0.5], np.float32))
    assert not tainted_references(slow, wrist_above.reference_bound).any()
    with pytest.raises(ValueError, match="reference_bound must be 4 finite numbers"):
        FeatureConfig(reference_bound=(0.0, 0.0, float("nan"), 0.0))
    saved = FeatureConfig.from_dict(json.loads(json.dumps(wrist_above.to_dict())))
    assert saved.reference_bound == wrist_above.reference_bound


def test_the_reference_bound_passes_over_tainted_runs():
    """The bound is the median plus four robust deviations of the log references at the nominal
    speed: a few tainted references, periods without a reference, floored ratios and the slow
    speed's periods leave it where the sound robots put it."""
    from agents.pretrain import REFERENCE_BOUND_SPREADS, fit_reference_bound

    rng = np.random.default_rng(0)
    periods = 2000
    reference = np.array([0.0, -1.0, -1.5, -3.7]) + rng.normal(0.0, 0.2, (periods, 4))
    reference[:60, 3] += 1.7  # 3 % of the wrist's periods were taken under an obstruction
    ratio = rng.uniform(-0.3, 1.0, (periods, 4))
    speed = np.ones((periods, 1), np.float32)
    ratio[100:200] = 0.0  # references not complete yet
    ratio[200:300] = -0.5  # floored
    speed[300:400] = 0.5  # slow: another reference
    level = reference + ratio
    level[100:400] += 5.0  # what those periods would say, were they counted
    bound = fit_reference_bound({"level": level, "level_ratio": ratio, "speed": speed})
    expected = np.array([0.0, -1.0, -1.5, -3.7]) + REFERENCE_BOUND_SPREADS * 0.2
    np.testing.assert_allclose(bound, expected, atol=0.08)
    few = {"level": level[:5], "level_ratio": ratio[:5], "speed": speed[:5]}
    assert fit_reference_bound(few) is None


def test_an_obstruction_through_the_reference_is_caught_on_a_real_robot(make_env):
    """On ScaraCurrent-v0, the weakest obstruction of the class (15 % of the wrist's rated
    torque) acting from the start puts the wrist's reference above the bound fitted on sound
    robots; sound robots of the class stay below it, and the teacher's labels say "maintain"
    from then on."""
    from agents.features import tainted_references
    from agents.pretrain import fit_reference_bound, relabel_unseen

    env = PolicyFeatures(make_env(randomize=True, faults=False), FeatureConfig())
    base = env.unwrapped

    def run(seed: int, options: dict | None = None) -> dict[str, np.ndarray]:
        rows: dict[str, list[np.ndarray]] = {}
        obs, _ = env.reset(seed=seed, options=options)
        for _ in range(10):
            obs, *_ = env.step(0)
            for key in ("level", "level_ratio", "speed", "maintenance"):
                rows.setdefault(key, []).append(obs[key])
        return {k: np.stack(v) for k, v in rows.items()}

    sound = [run(seed) for seed in range(12)]
    bound = fit_reference_bound({k: np.concatenate([r[k] for r in sound]) for k in sound[0]})
    assert bound is not None
    assert not any(tainted_references(r, bound).any() for r in sound[8:])
    wrist = {"joint": "J4", "magnitude": 0.15 * float(base.rated_joint_force[3]), "onset_s": 0.0}
    obstructed = run(100, {"obstruction": wrist})
    tainted = tainted_references(obstructed, bound)
    assert tainted[-1].tolist() == [False, False, False, True]
    labels = relabel_unseen(np.zeros(10, dtype=np.int64), obstructed, tainted)
    np.testing.assert_array_equal(labels[tainted[:, 3]], ACTION_MAINTAIN)


def test_the_teacher_maintains_on_a_sensor_dropout(make_env):
    """The warm start's labels say "maintain" from the period a channel drops out on, whatever
    the wear; a drifting channel (read as wear) does not by itself."""
    from agents.pretrain import collect, sensor_dropout

    assert sensor_dropout({"sensor_fault": {"kind": "dropout", "joint": "J2"}})
    assert not sensor_dropout({"sensor_fault": {"kind": "drift", "joint": "J2"}})
    assert not sensor_dropout({"sensor_fault": None}) and not sensor_dropout({})

    class Dropout(gym.Wrapper):
        def reset(self, *, seed=None, options=None):
            fault = {"kind": "dropout", "joint": "J2", "onset_s": 10.0}
            return self.env.reset(seed=seed, options={"sensor_fault": fault})

    env = PolicyFeatures(Dropout(make_env(max_episode_steps=30)), FeatureConfig())
    config = PretrainConfig(teacher="oracle", threshold=1.0, overshoot=(0.5, 0.5))
    data = collect(env, config, seeds=[3], gamma=0.99, reward_scale=0.02)
    labels = data["actions"]
    assert labels.shape == (30,)
    assert not labels[:10].any() and (labels[11:] == ACTION_MAINTAIN).all()
    assert data["wear"].max() < 1.0


class _WristObstruction(gym.Wrapper):
    """Every episode meets a strong reaction obstruction on the wrist from 3 s on."""

    def __init__(self, env: gym.Env, duration_s: float | None) -> None:
        super().__init__(env)
        self.wrist = {"joint": "J4", "magnitude": 1.3, "onset_s": 3.0}
        if duration_s is not None:
            self.wrist["duration_s"] = duration_s

    def reset(self, *, seed=None, options=None):
        return self.env.reset(seed=seed, options={"obstruction": dict(self.wrist)})


def _wrist_obstruction_features(make_env, duration_s: float | None = None) -> PolicyFeatures:
    """25-period episodes of a strongly obstructed wrist (for ``duration_s``; None: to the end)
    under the default features."""
    return PolicyFeatures(
        _WristObstruction(make_env(max_episode_steps=25), duration_s), FeatureConfig()
    )


def test_the_teacher_maintains_ahead_of_a_fast_wear(make_env):
    """With ``lead_periods`` the labels say "maintain" once a joint's wear, rising as it has over
    the last periods, would reach failure within that many periods: an obstruction on the wrist
    wears it out within a minute, long before a slow wear would be due."""
    from agents.pretrain import MAX_LEAD, collect, failing_soon

    assert failing_soon(np.array([0.1, 0.6]), np.array([0.0, 0.05]), 8.0, 1.0)
    assert not failing_soon(np.array([0.1, 0.5]), np.array([0.0, 0.05]), 8.0, 1.0)
    assert not failing_soon(np.array([0.1, 0.99]), np.array([0.0, 0.05]), 0.0, 1.0)
    with pytest.raises(ValueError, match=r"lead_periods must be a number in \[0, 1000\]"):
        PretrainConfig(lead_periods=MAX_LEAD + 1)

    env = _wrist_obstruction_features(make_env)
    runs = {
        lead: collect(
            env,
            PretrainConfig(
                teacher="oracle", threshold=0.9, overshoot=(0.5, 0.5), lead_periods=lead
            ),
            seeds=[3],
            gamma=0.99,
            reward_scale=0.02,
        )
        for lead in (0.0, 8.0)
    }
    wrist = runs[0.0]["wear"][:, 3]
    np.testing.assert_array_equal(runs[8.0]["wear"][:, 3], wrist)  # the same run
    assert wrist[-1] - wrist[-4] > 0.08  # it wears fast
    assert not runs[0.0]["actions"].any() and wrist.max() < 0.9  # not yet due by its wear
    due = runs[8.0]["actions"] == ACTION_MAINTAIN
    assert due[-1] and not due[:5].any()
    first = int(np.argmax(due))
    rate = (wrist[first] - wrist[first - 3]) / 3
    assert wrist[first] + 8.0 * rate >= 1.0 and wrist[first] < 0.9
    assert due[first:].all()


def test_the_teacher_looks_ahead_to_an_obstructions_end(make_env):
    """With ``obstruction_lead`` an obstructed joint's look-ahead reaches to the obstruction's
    end: the labels say "maintain" as soon as the wrist's wear rate shows that the obstruction
    would wear it out before it ends, earlier than with ``lead_periods`` alone."""
    from agents.pretrain import MAX_LEAD, collect, obstruction_periods

    active = {"active": True, "kind": "reaction", "joint": "J2", "end_s": 30.0}
    np.testing.assert_allclose(
        obstruction_periods({"obstruction": active, "sim_time_s": 11.0}, 1.0, 4), [0, 20, 0, 0]
    )
    endless = {**active, "end_s": np.inf}
    assert obstruction_periods({"obstruction": endless, "sim_time_s": 1.0}, 1.0, 4)[1] == MAX_LEAD
    for other in ({**active, "active": False}, {**active, "kind": "contact"}):
        assert not obstruction_periods({"obstruction": other, "sim_time_s": 11.0}, 1.0, 4).any()
    with pytest.raises(ValueError, match="obstruction_lead must be true or false"):
        PretrainConfig(obstruction_lead=1)

    env = _wrist_obstruction_features(make_env, duration_s=60.0)
    runs = {
        ahead: collect(
            env,
            PretrainConfig(
                teacher="oracle",
                threshold=0.9,
                overshoot=(0.5, 0.5),
                lead_periods=8.0,
                obstruction_lead=ahead,
            ),
            seeds=[3],
            gamma=0.99,
            reward_scale=0.02,
        )
        for ahead in (False, True)
    }
    wrist = runs[False]["wear"][:, 3]
    np.testing.assert_array_equal(runs[True]["wear"][:, 3], wrist)  # the same run
    due = {ahead: run["actions"] == ACTION_MAINTAIN for ahead, run in runs.items()}
    assert due[True].any() and not due[True][:4].any()  # not before the obstruction shows
    first = {ahead: int(np.argmax(d)) if d.any() else len(d) for ahead, d in due.items()}
    assert first[True] < first[False]
    assert due[True][first[True] :].all()
    rate = (wrist[first[True]] - wrist[first[True] - 3]) / 3
    assert wrist[first[True]] + 8.0 * rate < 1.0  # not yet due by the 8-period look-ahead


def test_obstructed_teacher_runs_meet_an_obstruction_for_certain(make_env):
    """``obstructed_fraction`` adds teacher runs that each meet a reaction obstruction drawn
    from the environment's own distributions, however unlikely the environment makes one: the
    run of a seed wears its obstructed joint faster than the same seed's ordinary run."""
    from agents.pretrain import MAX_EPISODES, collect
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.obstruction import ObstructionConfig, forced_obstruction

    assert PretrainConfig(episodes=30, obstructed_fraction=0.5).obstructed_episodes == 15
    assert PretrainConfig(episodes=30).obstructed_episodes == 0
    with pytest.raises(ValueError, match=r"obstructed_fraction must be a number in \[0, 1\]"):
        PretrainConfig(obstructed_fraction=1.5)
    with pytest.raises(ValueError, match=f"at most {MAX_EPISODES}, got 400 \\+ 200"):
        PretrainConfig(episodes=400, obstructed_fraction=0.5)

    rare = ObstructionConfig(
        probability=0.0,
        joints=("J4",),
        onset_s=(2.0, 3.0),
        duration_s=(100.0, 100.0),
        magnitude_fraction=(0.4, 0.4),
        contact_probability=0.0,
    )
    env = PolicyFeatures(
        make_env(faults=FaultConfig(obstruction=rare), max_episode_steps=20), FeatureConfig()
    )
    options = forced_obstruction(env, 7)
    drawn = options["obstruction"]
    assert drawn["kind"] == "reaction" and drawn["joint"] == "J4"
    assert 2.0 <= drawn["onset_s"] <= 3.0 and drawn["duration_s"] == 100.0
    assert drawn["magnitude"] == pytest.approx(0.4 * env.unwrapped.rated_joint_force[3])
    assert forced_obstruction(env, 7) == options and forced_obstruction(env, 8) != options

    config = PretrainConfig(teacher="oracle", threshold=1.0, overshoot=(0.5, 0.5))
    data = collect(env, config, seeds=[7], gamma=0.99, reward_scale=0.02, obstructed_seeds=[7])
    wear = data["wear"].reshape(2, 20, 4)[:, -1, 3]  # the wrist at the end of each run
    assert wear[1] > 2.0 * wear[0]

    with pytest.raises(ValueError, match="obstructed_fraction > 0 needs an environment"):
        forced_obstruction(make_env(faults=False), 7)


@pytest.mark.parametrize("skip", [0, 1])
def test_the_reference_leaves_out_the_first_period_from_rest(make_env, skip):
    """The first period after a reset starts from rest (here: a tenth of the current): with
    ``reference_skip=1`` it stays out of the reference, and an unchanged robot reads 0."""
    config = FeatureConfig(reference_steps=4, reference_skip=skip, rise_quantiles=(0.05,))
    out = _run_features(
        PolicyFeatures(make_env(), config),
        [_move_and_dwell(0.1, 0.01)] + [_move_and_dwell(1.0, 0.1)] * 12,
    )
    low_rise = out["current_rise"].reshape(4, -1)[:, 0]
    if skip:
        np.testing.assert_allclose(low_rise, 0.0, atol=1e-6)
        np.testing.assert_allclose(out["peak_ratio"], 0.0, atol=1e-6)
    else:
        assert np.all(low_rise > 0.05)


def test_wear_index_is_the_largest_ratio_per_unit_of_wear():
    from agents.features import wear_index

    ratios = np.array([[0.09, 0.02, 0.5, 0.8], [0.18, 0.0, 0.0, 0.4]])
    fast = ratios + 0.1
    index = wear_index(ratios, fast, (0.2, 0.1, 0.0, 1.6))  # the third joint is left out
    np.testing.assert_allclose(index[:, 0], [0.5, 0.9])
    np.testing.assert_allclose(index[:, 1], [max(0.19 / 0.2, 0.12 / 0.1, 0.9 / 1.6), 1.4])
    np.testing.assert_allclose(wear_index(ratios, fast, (0.0,) * 4), 0.0)


def test_peak_sensitivity_is_fitted_robustly_per_joint():
    from agents.pretrain import fit_peak_sensitivity

    rng = np.random.default_rng(0)
    wear = rng.uniform(0.0, 1.0, (400, 4))
    wear[:, 2] = 0.1  # never worn in the runs: left out
    slopes = np.array([0.17, 0.13, 0.2, 1.7])
    ratio = slopes * wear + rng.normal(0.0, 0.005, wear.shape)
    ratio[::10, 1] += 1.0  # obstructed periods
    ratio[:30] = 0.0  # references still forming
    fitted = fit_peak_sensitivity(ratio, wear)
    np.testing.assert_allclose(fitted, [0.17, 0.13, 0.0, 1.7], rtol=0.08)
    with pytest.raises(ValueError, match="one shape"):
        fit_peak_sensitivity(ratio[:, :3], wear)


def test_wear_readout_reads_each_joint_from_its_own_columns():
    """A joint whose median rise tracks its wear is read back from it; another joint's columns
    do not leak in, and periods whose references are still forming read 0."""
    from agents.features import wear_readout
    from agents.wear_readout import fit_wear_readout

    rng = np.random.default_rng(0)
    n = 400
    wear = np.zeros((n, 4))
    wear[:, 2] = rng.uniform(0.0, 1.0, n)
    columns = rng.normal(0.0, 0.01, (n, 4, 6))  # 4 ratios, one rise, the constant
    columns[:, 2, 4] += 0.15 * wear[:, 2]
    columns[:, 0, 0] += 0.5 * wear[:, 2]  # another joint's ratio that follows joint 2's wear
    columns[:10] = 0.0
    columns[..., -1] = 1.0
    readout = fit_wear_readout(columns, wear)
    assert len(readout.joints) == 4 and readout.n_columns == 6
    got = wear_readout(columns, readout)
    assert got.shape == (n, 1)
    np.testing.assert_allclose(got[:10], 0.0)
    assert np.abs(got[10:, 0] - wear[10:, 2]).max() < 0.25
    assert np.corrcoef(got[10:, 0], wear[10:, 2])[0, 1] > 0.95
    # joint 0 reads about 0 though its peak ratio follows joint 2's wear: its own wear is 0
    alone = np.zeros_like(columns)
    alone[:, 0] = columns[:, 0]
    assert np.abs(wear_readout(alone, readout)[10:]).max() < 0.1
    with pytest.raises(ValueError, match="periods, joints, n"):
        fit_wear_readout(columns[:, :, 0], wear)


def test_peak_reference_leaves_out_an_obstructed_period(make_env):
    """A period ten times as loud among the reference periods (a brief obstruction) does not
    move the peak reference: a robot as after maintenance reads 0."""
    features = PolicyFeatures(make_env(), FeatureConfig(reference_steps=5))
    speed, running = np.array([1.0], np.float32), np.array([0.0], np.float32)
    features.reset_state()
    for k in range(12):
        currents = _move_and_dwell(10.0 if k == 2 else 1.0, 0.5)
        out = features.observation({"currents": currents, "speed": speed, "maintenance": running})
    np.testing.assert_allclose(out["peak_ratio"], 0.0, atol=1e-6)


def test_policy_features_are_in_their_space(make_env, classifier_file):
    from gymnasium.utils.env_checker import check_env

    features = FeatureConfig(
        peak_sensitivity=(0.2, 0.15, 0.0, 1.7),
        rise_quantiles=(0.25, 0.5),
        readout_quantiles=(0.5,),
        readout=stump_readout(),
    )
    env = observation_wrappers(make_env(randomize=True), {"classifier": classifier_file}, features)[
        -1
    ]
    assert isinstance(env, PolicyFeatures)
    assert {
        "level",
        "level_ratio",
        "level_ratio_fast",
        "peak_ratio",
        "peak_ratio_fast",
        "current_rise",
        "wear_index",
        "fitted_wear",
        "operating",
        "state_probs",
        "state_probs_ema",
    } <= set(env.observation_space.spaces)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    for _ in range(8):
        obs, *_ = env.step(0)
        assert env.observation_space.contains(obs)
    assert np.any(obs["level_ratio"] != 0.0)  # the reference is set after 5 periods
    assert obs["operating"][0] == pytest.approx(8 / 600)


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------
def _sampled_return(model, seeds, env_kwargs, sample_seed=0) -> float:
    """Mean return of the model's stochastic policy on the given episodes."""
    import torch

    env = observation_wrappers(gym.make("ScaraCurrent-v0", max_episode_steps=SHORT, **env_kwargs))[
        -1
    ]
    torch.manual_seed(sample_seed)
    total = 0.0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, r, term, trunc, _ = env.step(int(action))
            total += r
            done = term or trunc
    env.close()
    return total / len(seeds)


def test_ppo_training_improves_the_return(tmp_path):
    """A real PPO run (currents only, 1,024 steps of 30-period episodes, 2 s maintenance
    stops): it learns that flagging maintenance on a healthy robot costs, so its return beats
    the untrained policy's on the same episodes."""
    from stable_baselines3 import PPO

    from scara_gym.envs.maintenance import MaintenanceConfig

    env_kwargs = {"maintenance": MaintenanceConfig(downtime_s=2.0)}
    cfg = tiny_config(total_timesteps=1024, reward_scale=0.05, env=env_kwargs)
    hp = {"learning_rate": 3e-3, "n_steps": 256, "n_epochs": 5, "ent_coef": 0.0, "clip_range": 0.2}
    cfg = cfg.replace(hyperparams={**cfg.hyperparams, **hp})
    env = observation_wrappers(gym.make("ScaraCurrent-v0", max_episode_steps=SHORT))[-1]
    untrained = PPO("MultiInputPolicy", env, seed=0, policy_kwargs={"net_arch": [16]})
    seeds = [2_500_000 + k for k in range(4)]
    before = _sampled_return(untrained, seeds, env_kwargs)
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    trained_env = gym.make("ScaraCurrent-v0", max_episode_steps=SHORT, **env_kwargs)
    after = _sampled_return(load_policy(outcome.final, trained_env).model, seeds, env_kwargs)
    assert after > before + 20.0, (before, after)


def test_training_writes_its_files(trained):
    out = trained.out_dir
    assert trained.final == out / "agent.zip" and trained.final.is_file()
    assert trained.best is not None and trained.agent == trained.best
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "agent_128.zip",
        "agent_256.zip",
    ]
    assert [h["timesteps"] for h in trained.validation] == [128, 256]
    history = json.loads((out / "validation.json").read_text())["history"]
    assert history == trained.validation
    assert [len(h["returns"]) for h in history] == [1, 1] and history[0]["best"]
    assert not [p for p in out.rglob(".*") if p.is_file()]  # no temporary files left
    meta = read_agent_meta(trained.final)
    assert meta["algorithm"] == "ppo" and meta["estimators"] == {
        "classifier": "estimator_classifier.safetensors"
    }
    assert meta["timesteps"] == 256


def test_subprocess_validation_plays_what_the_saved_agent_plays(tmp_path):
    """With environments in subprocesses the validation episodes play in worker processes,
    from the saved agent: their returns are the file's in-process ones, and only complete
    agent files are left behind."""
    cfg = tiny_config(
        n_envs=2, vec_env="subproc", eval_freq=256, eval_episodes=2, total_timesteps=256
    )
    assert validation_workers(cfg) == 2 and validation_workers(tiny_config()) == 1
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    history = outcome.validation
    assert [h["timesteps"] for h in history] == [256] and history[0]["best"]
    assert sorted(p.name for p in tmp_path.glob("*.zip")) == ["agent.zip", "best.zip"]
    env = make_config_env(cfg)
    seeds = json.loads((tmp_path / "validation.json").read_text())["seeds"]
    stats = evaluate(env, load_policy(outcome.best, env), seeds)
    assert [s.episode_return for s in stats] == history[0]["returns"]


def test_a_checkpoint_replaces_the_best_only_by_a_clear_margin():
    incumbent = np.array([280.0, 270.0, 290.0, 260.0, 285.0, 275.0])
    noisy = incumbent + np.array([20.0, -15.0, 10.0, -5.0, 12.0, 2.0])  # +4 on average
    steady = incumbent + np.array([4.0, 5.0, 3.0, 4.0, 5.0, 3.0])
    assert beats(noisy, incumbent, 0.0) and not beats(noisy, incumbent, 2.0)
    assert beats(steady, incumbent, 2.0)
    assert not beats(incumbent, incumbent, 0.0)  # a tie keeps the incumbent
    assert not beats(incumbent - 1.0, incumbent, 0.0)
    assert beats(incumbent[:1] + 1.0, incumbent[:1], 2.0)  # one episode: any gain


def test_behaviour_cloning_warm_start(tmp_path, make_env, classifier_file):
    """The oracle-labelled warm start: data from the training block, a cloned agent saved
    before RL, and a policy that agrees with the teacher on most of its data; an agent with
    an estimator reads the wear read-out fitted on the teacher's runs."""
    from scara_gym.envs.maintenance import MaintenanceConfig
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    pre = PretrainConfig(
        teacher="oracle", threshold=0.5, overshoot=(0.0, 0.3), episodes=2, epochs=300
    )
    fast_wear = FaultConfig(
        wear=WearConfig(life_work_j=(2600.0, 90.0, 240.0, 3.0), onset_fraction=(0.0, 0.0))
    )  # a tenth of the default lives: several wear cycles in 30 periods
    env = {"faults": fast_wear, "maintenance": MaintenanceConfig(downtime_s=2.0)}
    cfg = tiny_config(total_timesteps=128, pretrain=pre, env=env, eval_freq=128, eval_episodes=1)
    cfg = cfg.replace(features=dataclasses.replace(cfg.features, readout_quantiles=(0.5,)))
    files = {"classifier": classifier_file}
    outcome = train_agent(cfg, tmp_path, estimator_files=files, progress=False, tensorboard=False)
    assert outcome.pretrained == tmp_path / "pretrained.zip"
    assert [h["timesteps"] for h in outcome.validation] == [0, 128]  # the warm start competes
    assert outcome.validation[0]["best"]
    assert outcome.kept_warm_start == (not outcome.validation[1]["best"])
    fitted = read_agent_meta(outcome.pretrained)["features"]["peak_sensitivity"]
    assert len(fitted) == 4 and min(fitted) >= 0.0  # calibrated on the teacher's runs (too
    # short here for a joint to be worn for 10 periods: test_peak_sensitivity_is_fitted...)
    assert (
        json.loads((tmp_path / "config.json").read_text())["config"]["features"]["peak_sensitivity"]
        == fitted
    )
    report = json.loads((tmp_path / "pretrain.json").read_text())
    readout = WearReadout.from_dict(
        read_agent_meta(outcome.pretrained)["features"]["readout"], 4
    )  # fitted on the runs
    assert readout.n_columns == 6
    assert report["readout_trees"] == [len(t.roots) for t in readout.joints]
    assert report["seeds"] == [2_000_500, 2_000_501]
    assert 0.0 < report["maintain_share"] < 1.0
    assert set(report["agreement"]) == {"nominal", "maintain"}
    assert min(report["agreement"].values()) > 0.5
    policy = load_policy(outcome.pretrained, make_env(max_episode_steps=SHORT))
    assert "fitted_wear" in policy.pipeline.observation_space.spaces
    with pytest.raises(ValueError, match="PPO only"):
        AgentConfig(algorithm="dqn", pretrain=pre)
    with pytest.raises(ValueError, match="pretrain threshold"):
        PretrainConfig(teacher="oracle", threshold=1.5)
    with pytest.raises(ValueError, match="teacher must be one of"):
        PretrainConfig(teacher="human")


def test_the_clone_reports_its_fit_on_all_the_teacher_data():
    """The warm start's report (``pretrain.json``) gives the final policy's losses and
    agreement on all the teacher's data, not those of its last mini-batch."""
    import torch
    from stable_baselines3 import PPO

    from agents.pretrain import clone

    class Toy(gym.Env):
        observation_space = gym.spaces.Dict({"x": gym.spaces.Box(-3.0, 3.0, (2,), np.float32)})
        action_space = gym.spaces.Discrete(3)

        def reset(self, *, seed=None, options=None):
            return {"x": np.zeros(2, np.float32)}, {}

        def step(self, action):
            return {"x": np.zeros(2, np.float32)}, 0.0, True, False, {}

    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 2)).astype(np.float32)
    data = {
        "obs": {"x": x},
        "actions": np.where(x[:, 0] > 1.0, ACTION_MAINTAIN, 0).astype(np.int64),
        "returns": x[:, 1].copy(),
    }
    model = PPO("MultiInputPolicy", Toy(), seed=0, device="cpu", n_steps=64, batch_size=64)
    report = clone(model, data, PretrainConfig(teacher="oracle", epochs=30, batch_size=100))
    with torch.no_grad():
        obs = {"x": torch.as_tensor(x)}
        logits = model.policy.get_distribution(obs).distribution.logits
        values = model.policy.predict_values(obs).flatten()
    assert report["value_mse"] == pytest.approx(
        float(torch.mean((values - torch.as_tensor(data["returns"])) ** 2)), rel=1e-5
    )
    maintain = data["actions"] == ACTION_MAINTAIN
    agree = logits.argmax(dim=1).numpy() == data["actions"]
    assert report["agreement"]["maintain"] == pytest.approx(float(agree[maintain].mean()))
    assert report["agreement"]["nominal"] == pytest.approx(float(agree[~maintain].mean()))
    assert min(report["agreement"].values()) > 0.8 and report["cross_entropy"] < 0.5
    assert report["samples"] == 600


def test_one_collection_of_teacher_runs_serves_an_agent_and_its_ablation(tmp_path, classifier_file):
    """The teacher acts on ``info`` alone, so its runs with the estimator in the observation
    are those without it plus the estimator's features and the wear read-out (a model fitted
    on labels too, which the ablation does without): the ablation's warm start from the
    shared runs is the one it gets from its own, and runs that cannot serve an agent are
    refused."""
    from scara_gym.envs.maintenance import MaintenanceConfig
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    pre = PretrainConfig(
        teacher="oracle", threshold=0.5, overshoot=(0.0, 0.3), episodes=2, epochs=20
    )
    fast_wear = FaultConfig(
        wear=WearConfig(life_work_j=(2600.0, 90.0, 240.0, 3.0), onset_fraction=(0.0, 0.0))
    )
    env = {"faults": fast_wear, "maintenance": MaintenanceConfig(downtime_s=2.0)}
    cfg = tiny_config(total_timesteps=128, pretrain=pre, env=env)
    cfg = cfg.replace(features=dataclasses.replace(cfg.features, readout_quantiles=(0.5,)))
    files = {"classifier": str(classifier_file)}
    shared = teacher_runs(cfg, files)
    own = teacher_runs(cfg)
    added = set(shared.data["obs"]) - set(own.data["obs"])
    assert added == {"state_probs", "state_probs_ema", "fitted_wear"}
    assert added - {"fitted_wear"} <= set(ESTIMATOR_FEATURES)
    assert shared.config.features.readout is not None
    assert own.config.features.readout is None and own.config.features.reference_bound is None
    config, data = shared.for_agent(cfg, {})
    assert config.to_dict() == own.config.to_dict()  # the same fitted calibration, no read-out
    assert config.to_dict() == currents_alone(shared.config).to_dict()
    assert set(data["obs"]) == set(own.data["obs"])
    for key, value in own.data["obs"].items():
        np.testing.assert_array_equal(data["obs"][key], value, err_msg=key)
    for key in ("actions", "returns", "wear"):
        np.testing.assert_array_equal(data[key], own.data[key], err_msg=key)
    assert (data["actions"] == ACTION_MAINTAIN).any()
    assert shared.for_agent(cfg, files)[1]["obs"] is shared.data["obs"]
    assert shared.for_agent(cfg, files)[0].features.readout is not None

    from_own = train_agent(cfg, tmp_path / "own", progress=False, tensorboard=False)
    from_shared = train_agent(
        cfg, tmp_path / "shared", progress=False, tensorboard=False, teacher=shared
    )
    assert json.loads((from_own.out_dir / "pretrain.json").read_text()) == json.loads(
        (from_shared.out_dir / "pretrain.json").read_text()
    )

    with pytest.raises(ValueError, match="another config than the agent's"):
        shared.for_agent(cfg.replace(seed=1), {})
    with pytest.raises(ValueError, match="collected with estimator_files"):
        own.for_agent(cfg, files)
    with pytest.raises(ValueError, match="the config has no warm start"):
        train_agent(tiny_config(), tmp_path / "none", progress=False, teacher=shared)


def test_dqn_trains_and_loads(tmp_path, make_env):
    cfg = load_config(
        "dqn",
        total_timesteps=200,
        n_envs=1,
        vec_env="dummy",
        eval_freq=0,
        checkpoint_freq=0,
        max_episode_steps=SHORT,
        net_arch=(16,),
    )
    hp = {"learning_starts": 50, "buffer_size": 1000, "batch_size": 32}
    cfg = cfg.replace(hyperparams={**cfg.hyperparams, **hp})
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    env = make_env(max_episode_steps=SHORT)
    policy = load_policy(outcome.final, env)
    obs, info = env.reset(seed=0)
    policy.reset()
    assert policy.act(obs, info) in (0, 1, 2)


# --------------------------------------------------------------------------------------
# Agent files: loading acts like the trained model, and never unpickles
# --------------------------------------------------------------------------------------
def test_loaded_agent_acts_like_the_trained_model(trained, make_env):
    from stable_baselines3 import PPO

    env = make_env(randomize=True, max_episode_steps=SHORT)
    policy = load_policy(trained.final, env)
    assert policy.name == "ppo_estimator"
    wrapped = observation_wrappers(
        make_env(randomize=True, max_episode_steps=SHORT),
        policy.estimators,
        policy.pipeline.wrappers[-1].config,
    )[-1]
    reference = PPO.load(trained.final, device="cpu")  # SB3's own loader (it unpickles)
    obs, info = env.reset(seed=9)
    wobs, _ = wrapped.reset(seed=9)
    policy.reset()
    for _ in range(6):
        action = policy.act(obs, info)
        expected, _ = reference.predict(wobs, deterministic=True)
        assert action == int(expected)
        obs, _, _, _, info = env.step(action)
        wobs, *_ = wrapped.step(action)


def _rewrite_member(src: Path, dst: Path, name: str, data: bytes) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, data if item.filename == name else zin.read(item.filename))


def test_an_unknown_pickled_entry_is_refused_unexecuted(trained, tmp_path, make_env):
    import pickle

    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with zipfile.ZipFile(trained.final) as zf:
        data = json.loads(zf.read("data"))
        meta = json.loads(zf.read(META_MEMBER))
    data["sneaky"] = {":serialized:": base64.b64encode(pickle.dumps(Payload())).decode()}
    blob = json.dumps(data).encode()
    import hashlib

    meta["sha256"]["data"] = hashlib.sha256(blob).hexdigest()  # even with a matching digest
    forged = tmp_path / "forged.zip"
    step = tmp_path / "step.zip"
    _rewrite_member(trained.final, step, "data", blob)
    _rewrite_member(step, forged, META_MEMBER, json.dumps(meta).encode())
    with pytest.raises(ValueError, match="'sneaky' is stored as a pickle"):
        load_policy(forged, make_env())
    assert not marker.exists()


def test_missing_altered_or_corrupt_agent_files(trained, tmp_path, make_env):
    env = make_env()
    with pytest.raises(FileNotFoundError, match="agent file not found"):
        load_policy(tmp_path / "none.zip", env)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(trained.final.read_bytes()[:5000])
    with pytest.raises(ValueError, match="not a trained-agent file|damaged"):
        load_policy(truncated, env)
    altered = tmp_path / "altered.zip"
    with zipfile.ZipFile(trained.final) as zf:
        weights = bytearray(zf.read("policy.pth"))
    weights[-100] ^= 0xFF
    _rewrite_member(trained.final, altered, "policy.pth", bytes(weights))
    with pytest.raises(ValueError, match="'policy.pth' fails its SHA-256 check"):
        load_policy(altered, env)
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as zf:
        zf.writestr("data", "{}")
    with pytest.raises(ValueError, match="not a scara-pdm agent file"):
        load_policy(foreign, env)
    # an env whose observations differ from the agent's (dq sensors: other channels)
    with pytest.raises(ValueError, match="channels"):
        load_policy(trained.final, make_env(sensor_mode="dq"))
    assert (
        cli_main(
            [
                "evaluate",
                "--agent",
                f"x={tmp_path / 'none.zip'}",
                "--episodes",
                "2",
                "--out",
                str(tmp_path / "ev"),
            ]
        )
        == 2
    )


def test_policies_resolve_an_agent_file(trained, make_env):
    from agents.policies import resolve_policy

    policy = resolve_policy(str(trained.final), make_env())
    assert policy.name == "ppo_estimator"


_INTERRUPTED = """
import sys
from agents.pretrain import PretrainConfig
from agents.training import load_config, train_agent
cfg = load_config("ppo", total_timesteps=100000, n_envs=1, vec_env="dummy", max_episode_steps=20,
                  eval_freq=0, checkpoint_freq=64, net_arch=(8,))
cfg = cfg.replace(hyperparams={**cfg.hyperparams, "n_steps": 64, "batch_size": 32, "n_epochs": 1},
                  pretrain=PretrainConfig())
train_agent(cfg, sys.argv[1], progress=False, tensorboard=False)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_training_leaves_only_complete_files(tmp_path, sig):
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED, str(tmp_path)],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        # a shell's background job ignores SIGINT, and so would the training it starts: give
        # it the default disposition, as in a terminal, however the tests were launched
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    checkpoints = tmp_path / "checkpoints"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if checkpoints.is_dir() and len(list(checkpoints.glob("agent_*.zip"))) >= 2:
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (tmp_path / "agent.zip").exists()  # never finished
    files = sorted(checkpoints.glob("agent_*.zip"))
    assert len(files) >= 2
    for f in files:
        assert read_agent_meta(f)["algorithm"] == "ppo"  # complete and unaltered
    if sig == signal.SIGINT:  # a clean interruption removes its temporary file too
        assert not [p for p in tmp_path.rglob(".*") if p.is_file()]


# --------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------
def test_evaluation_json_structure(trained, classifier_file, tmp_path):
    grids = {
        "fixed_interval": (10, 20),
        "rms_threshold": (3.0,),
        "estimator_threshold": (0.5,),
        "oracle": (0.9,),
    }
    settings = EvaluationSettings(
        episodes=2,
        tuning_episodes=1,
        workers=1,
        max_episode_steps=SHORT,
        grids=grids,
        search_rounds=1,
    )
    result = evaluate_all(
        tmp_path,
        classifier=classifier_file,
        agents={"ppo_estimator": trained.final},
        settings=settings,
        progress=False,
    )
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["format"] == "scara-pdm-evaluation"
    assert saved["policies"].keys() == result["policies"].keys()
    assert list(saved["policies"]) == [
        "run_to_failure",
        "always_slow",
        "fixed_interval",
        "rms_threshold",
        "estimator_threshold",
        "oracle",
        "ppo_estimator",
    ]
    held, tuning = saved["seeds"]["held_out"], saved["seeds"]["tuning"]
    assert len(held) == 2 and not set(held) & set(tuning)
    for name, entry in saved["policies"].items():
        for key in (
            "mean_return",
            "ci95",
            "failures",
            "false_alarms",
            "maintenances",
            "throughput_cycles",
            "downtime_s",
            "episodes_detail",
        ):
            assert key in entry, (name, key)
        lo, hi = entry["ci95"]
        assert lo <= entry["mean_return"] <= hi
        assert [e["seed"] for e in entry["episodes_detail"]] == held
    rows = saved["tuning"]["search"]["fixed_interval"]
    assert [r["value"] for r in rows] in ([5, 10, 20], [10, 20, 40])  # one step past an end
    assert (
        saved["tuning"]["chosen"]["fixed_interval"]
        == max(rows, key=lambda r: r["mean_return"])["value"]
    )
    assert [r["value"] for r in saved["tuning"]["search"]["oracle"]] == [0.9]  # no step known
    assert saved["best_baseline"] in (
        "run_to_failure",
        "always_slow",
        "fixed_interval",
        "rms_threshold",
        "estimator_threshold",
    )
    assert "gap_closed" in saved
    assert (tmp_path / "evaluation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_search_parameters_searches_only_the_given_specs_with_default_grids_where_unset():
    """The evaluation's search as a function (the maintenance-problem benchmark uses it): a
    grid given for one kind, the default for another, rows sorted, the best chosen."""
    from agents.evaluate import DEFAULT_GRIDS, search_parameters

    specs = [PolicySpec("interval", "fixed_interval", 1), PolicySpec("oracle", "oracle", 0.9)]
    search, chosen = search_parameters(
        specs,
        [3],
        {"randomize": True},
        SHORT,
        grids={"fixed_interval": (10, 20)},
        search_rounds=0,
        workers=1,
        progress=False,
    )
    assert set(search) == {"interval", "oracle"}
    assert [r["value"] for r in search["interval"]] == [10, 20]
    assert [r["value"] for r in search["oracle"]] == sorted(DEFAULT_GRIDS["oracle"])
    for name, rows in search.items():
        assert chosen[name] == max(rows, key=lambda r: r["mean_return"])["value"]


def test_the_search_steps_past_a_grid_end_within_the_parameters_range():
    """Past an end, as far again as from its neighbour: on a log scale for the interval, of the
    excess over 1 for the RMS ratio, on a logit scale for thresholds in (0, 1)."""
    from agents.evaluate import step_beyond

    assert step_beyond("fixed_interval", [40, 60, 80], 40) == 27
    assert step_beyond("fixed_interval", [160, 200], 200) == 250
    assert step_beyond("rms_threshold", [2.0, 3.0, 4.0, 6.0], 6.0) == pytest.approx(9.333)
    assert step_beyond("rms_threshold", [1.5, 2.0], 1.5) == pytest.approx(1.25)
    assert step_beyond("oracle", [0.6, 0.9, 0.95], 0.95) == pytest.approx(0.9757)
    assert step_beyond("oracle", [0.95, 0.9757], 0.9757) == pytest.approx(0.9884)
    assert step_beyond("estimator_threshold", [0.2, 0.35, 0.5], 0.2) == pytest.approx(0.104)
    assert step_beyond("oracle", [0.9, 0.95, 0.99], 0.95) is None  # inside: no step
    assert step_beyond("oracle", [0.9, 1.0], 1.0) is None  # on the range's bound
    assert step_beyond("oracle", [0.9], 0.9) is None  # no neighbour
    assert step_beyond("fixed_interval", [1, 2], 1) is None  # no interval below 1
    with pytest.raises(ValueError, match="search_rounds must be an integer >= 0"):
        EvaluationSettings(search_rounds=-1)


def test_the_wear_at_maintenance_is_the_wear_the_policy_saw():
    """Each maintenance an oracle calls is logged with the largest wear of the period it read,
    which lies at its threshold or above it, short of failure (1); summarise pools them."""
    from agents.baselines import Oracle
    from scara_gym.envs.maintenance import MaintenanceConfig
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    fast_wear = FaultConfig(
        wear=WearConfig(life_work_j=(2600.0, 90.0, 240.0, 3.0), onset_fraction=(0.0, 0.0))
    )  # a tenth of the default lives: several wear cycles in 60 periods
    env = gym.make(
        "ScaraCurrent-v0",
        faults=fast_wear,
        maintenance=MaintenanceConfig(downtime_s=2.0),
        max_episode_steps=60,
    )
    stats = evaluate(env, Oracle(0.5), [0, 1])
    env.close()
    for s in stats:
        assert s.maintenances >= 2 and len(s.maintenance_wear) == s.maintenances
        assert all(0.5 <= w < 1.0 for w in s.maintenance_wear), s.maintenance_wear
    pooled = [w for s in stats for w in s.maintenance_wear]
    summary = summarise(stats)
    assert summary["wear_at_maintenance"] == pytest.approx(float(np.mean(pooled)))
    never = dataclasses.replace(stats[0], maintenances=0, maintenance_wear=())
    assert summarise([never])["wear_at_maintenance"] is None
    row = {"policies": {"oracle": {**summary, "kind": "oracle", "parameter": 0.5}}}
    assert (
        markdown_table(row).splitlines()[-1].endswith(f"| {summary['wear_at_maintenance']:.2f} |")
    )


def test_reports_in_a_log_file_keep_the_table_whole(capsys):
    """Where stdout is not a terminal (here pytest's capture, as a log file under nohup), the
    pipeline's console and the evaluation's report are wide enough that no cell wraps."""
    from agents.evaluate import LOG_WIDTH, print_evaluation, report_console
    from agents.evaluation import EpisodeStats
    from agents.pipeline import Stages

    assert report_console().width == LOG_WIDTH and Stages(1).console.width == LOG_WIDTH
    stats = [  # the widest cells a real table has: a long name, a searched threshold, a wide CI
        EpisodeStats(5_000_000 + k, r, 600, False, None, 3, 0, 297.4, 86.0, (0.7,) * 3)
        for k, r in enumerate((-104.7, -31.9, -68.3))
    ]
    policies = {
        name: {**summarise(stats), "kind": kind, "parameter": value}
        for name, kind, value in (
            ("warm_start_estimator", "agent", None),
            ("estimator_threshold", "estimator_threshold", 0.8069),
            ("fixed_interval", "fixed_interval", 100),
        )
    }
    print_evaluation({"policies": policies})
    out = capsys.readouterr().out
    lo, hi = summarise(stats)["ci95"]
    cells = (*policies, "threshold 0.8069", "every 100 steps", f"[{lo:.1f}, {hi:.1f}]")
    for cell in (*cells, "downtime [s]"):
        assert cell in out, cell


def test_paired_difference_pairs_episodes_by_seed():
    def policy(returns):
        return {"episodes_detail": [{"seed": s, "episode_return": r} for s, r in returns]}

    # a robot-to-robot spread of 100 that both policies share, and a steady lead of 3
    result = {
        "policies": {
            "a": policy([(1, 103.0), (2, 3.0), (3, 204.0)]),
            "b": policy([(3, 200.0), (1, 100.0), (2, 0.0), (9, 50.0)]),
        }
    }
    got = paired_difference(result, "a", "b")
    assert got["episodes"] == 3 and got["differences"] == [3.0, 3.0, 4.0]
    assert got["seeds"] == [1, 2, 3]
    assert got["difference"] == pytest.approx(10.0 / 3.0)
    lo, hi = got["ci95"]
    assert lo < got["difference"] < hi and hi - lo < 5.0  # unpaired, the spread would swamp it
    assert paired_difference(result, "a", "missing") is None


def test_same_seeds_give_the_same_episodes_in_workers():
    spec = PolicySpec("fixed_interval", "fixed_interval", 7)
    seeds = [5_000_000, 5_000_001]
    one = run_specs([spec], seeds, {"randomize": True}, 12, workers=1, progress=False)
    two = run_specs([spec], seeds, {"randomize": True}, 12, workers=2, chunk=1, progress=False)
    assert one == two


def test_a_policy_named_twice_plays_once(monkeypatch):
    """Specs that build the same policy under two names share one set of episodes."""
    import agents.evaluate as evaluate_module

    played = []
    run_task = evaluate_module._run_task

    def counting(spec, *args):
        played.append(spec.name)
        return run_task(spec, *args)

    monkeypatch.setattr(evaluate_module, "_run_task", counting)
    specs = [
        PolicySpec("fixed_interval", "fixed_interval", 7),
        PolicySpec("also_every_7", "fixed_interval", 7),
        PolicySpec("every_5", "fixed_interval", 5),
    ]
    seeds = [5_000_000, 5_000_001]
    got = run_specs(specs, seeds, {"randomize": True}, 12, workers=1, progress=False)
    assert played == ["fixed_interval", "every_5"]
    assert got[1] == got[0] and got[2] != got[0]


def test_the_warm_start_spread_reclones_a_run(tmp_path, capsys, classifier_file):
    """studies/warm_start_spread.py on a run folder: its clone 0 is the run's own warm
    start, which plays the held-out episodes as the run's file does; clone 1, from the next
    seed, is another draw; each row's gap_closed is against the run's baselines and oracle on
    the same episodes."""
    import importlib.util

    from agents.evaluate import PolicySpec, run_specs

    spec = importlib.util.spec_from_file_location(
        "warm_start_spread", REPO_ROOT / "studies" / "warm_start_spread.py"
    )
    spread_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(spread_script)

    pre = PretrainConfig(teacher="oracle", threshold=0.5, overshoot=(0.0, 0.3), episodes=2)
    cfg = tiny_config(total_timesteps=128, pretrain=pre)
    cfg = cfg.replace(features=dataclasses.replace(cfg.features, readout_quantiles=(0.5,)))
    run = tmp_path / "run"
    outcome = train_agent(
        cfg,
        run / "agents" / "ppo_estimator",
        estimator_files={"classifier": classifier_file},
        progress=False,
        tensorboard=False,
    )
    seeds = [5_000_000, 5_000_001]
    env = {"randomize": True, **cfg.env}
    [own] = run_specs(
        [PolicySpec("own", "agent", path=str(outcome.pretrained))],
        seeds,
        env,
        SHORT,
        workers=1,
        progress=False,
    )

    def played(returns):
        detail = [
            {**own[0].as_dict(), "seed": s, "episode_return": r}
            for s, r in zip(seeds, returns, strict=True)
        ]
        return {"mean_return": float(np.mean(returns)), "episodes_detail": detail}

    evaluation = {
        "format": "scara-pdm-evaluation",
        "settings": {"env": cfg.env, "max_episode_steps": SHORT},
        "seeds": {"held_out": seeds},
        "policies": {"fixed_interval": played([-10.0, -10.0]), "oracle": played([40.0, 40.0])},
    }
    (run / "evaluation").mkdir()
    (run / "evaluation" / "evaluation.json").write_text(json.dumps(evaluation))
    out = tmp_path / "spread"
    argv = [str(run), "--clones", "2", "--workers", "1", "--no-progress", "--out", str(out)]
    assert spread_script.main(argv) == 0
    text = capsys.readouterr().out
    assert "warning" not in text and "clone 0 is the run's warm start, bit for bit" in text
    result = json.loads((out / "spread.json").read_text())
    rows = {row["clone"]: row for row in result["clones"]}
    mean = float(np.mean([s.episode_return for s in own]))
    assert rows["clone_0"]["mean_return"] == pytest.approx(mean)
    assert rows["clone_0"]["gap_closed"] == pytest.approx((mean + 10.0) / 50.0)
    assert rows["clone_0"]["best_baseline"] == "fixed_interval"
    assert [e["seed"] for e in rows["clone_1"]["episodes_detail"]] == seeds
    with zipfile.ZipFile(out / "clone_0.zip") as a, zipfile.ZipFile(out / "clone_1.zip") as b:
        weights = [z.read("policy.pth") for z in (a, b)]
    with zipfile.ZipFile(outcome.pretrained) as original:
        assert weights[0] == original.read("policy.pth")  # bit for bit
    assert weights[1] != weights[0]
    assert text.strip().splitlines()[-1].startswith("gap_closed over 2 clones: ")
    with pytest.raises(SystemExit, match="--episodes must be at most the run's 2"):
        spread_script.main([str(run), "--episodes", "3"])
    more = tmp_path / "more"
    argv = [str(run), "--clones", "1", "--teacher-episodes", "3", "--workers", "1"]
    assert spread_script.main([*argv, "--no-progress", "--out", str(more)]) == 0
    assert "bit for bit" not in capsys.readouterr().out  # not the run's teacher runs
    assert read_agent_meta(more / "clone_0.zip")["config"]["pretrain"]["episodes"] == 3


def test_the_seed_summary_pools_the_runs(tmp_path, capsys):
    """benchmarks/maintenance_agent_seeds.py on two runs' evaluation files."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "maintenance_agent_seeds", REPO_ROOT / "benchmarks" / "maintenance_agent_seeds.py"
    )
    seeds_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(seeds_script)

    def policy(returns):
        detail = [{"seed": 7 + k, "episode_return": r} for k, r in enumerate(returns)]
        return {"mean_return": float(np.mean(returns)), "episodes_detail": detail}

    def run(name, gap, estimator, currents):
        policies = {"ppo_estimator": policy(estimator), "ppo_currents": policy(currents)}
        (tmp_path / name / "evaluation").mkdir(parents=True)
        body = {"format": "scara-pdm-evaluation", "policies": policies, "gap_closed": gap}
        (tmp_path / name / "evaluation" / "evaluation.json").write_text(json.dumps(body))
        return str(tmp_path / name)

    runs = [run("a", 0.9, [10.0, 12.0], [9.0, 11.0]), run("b", 0.7, [8.0, 8.0], [5.0, 8.0])]
    assert seeds_script.main(runs) == 0
    out = capsys.readouterr().out
    assert "gap_closed >= 0.8: 1 of 2" in out
    assert "over runs: +1.2 [-1.9, +4.4]" in out  # differences +1 and +1.5
    # both runs played seeds 7 and 8: each counts once, with its mean difference (+2, +0.5)
    assert "pooled over 2 held-out episodes (4 plays," in out
    assert out.count("+1.2 [-8.3, +10.8]") == 1
    assert out.strip().splitlines()[-1] == "mean gap_closed: 0.800 ± 0.141"
    with pytest.raises(FileNotFoundError, match="runs: .* holds no evaluation"):
        seeds_script.main([str(tmp_path / "missing")])


def test_evaluation_bad_input(tmp_path):
    with pytest.raises(ValueError, match="episodes must be an integer >= 2"):
        EvaluationSettings(episodes=1)
    with pytest.raises(ValueError, match="grids keys"):
        EvaluationSettings(grids={"nope": (1,)})
    with pytest.raises(ValueError, match="needs a value"):
        PolicySpec("o", "oracle")
    with pytest.raises(ValueError, match="kind must be one of"):
        PolicySpec("o", "magic")
    with pytest.raises(FileNotFoundError, match="classifier file not found"):
        evaluate_all(
            tmp_path,
            classifier=tmp_path / "none.safetensors",
            settings=EvaluationSettings(episodes=2),
        )


def test_cli_lists_the_agent_commands(capsys):
    from agents.cli import build_parser

    parser = build_parser()
    for command in ("train", "evaluate", "demo"):
        with pytest.raises(SystemExit) as info:
            parser.parse_args([command, "--help"])
        assert info.value.code == 0
    assert "--preset" in capsys.readouterr().out
    assert cli_main(["train", "--config", "nope"]) == 2
