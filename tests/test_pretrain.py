"""The warm start: the teacher's labels (dropouts, look-ahead, obstructions), the
calibration fitted on its runs, behaviour cloning, and teacher runs shared by agents."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import SHORT, tiny_config

from agents.agent_io import load_policy, read_agent_meta
from agents.config import AgentConfig
from agents.engineered_features import ESTIMATOR_FEATURES, PolicyFeatures
from agents.feature_config import FeatureConfig
from agents.pretrain import PretrainConfig
from agents.teacher_runs import currents_alone, teacher_runs
from agents.training import train_agent
from agents.wear_readout import WearReadout
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL, ACTION_SLOW


def test_the_reference_bound_passes_over_tainted_runs():
    """The bound is the median plus four robust deviations of the log references at the nominal
    speed: a few tainted references, periods without a reference, floored ratios and the slow
    speed's periods leave it where the sound robots put it."""
    from agents.feature_calibration import REFERENCE_BOUND_SPREADS, fit_reference_bound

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
    from agents.engineered_features import tainted_references
    from agents.feature_calibration import fit_reference_bound
    from agents.pretrain import relabel_unseen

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
    under the default features, the stop at the flag (the teacher's rules without a lead
    time)."""
    env = make_env(max_episode_steps=25, maintenance={"lead_time_s": 0.0})
    return PolicyFeatures(_WristObstruction(env, duration_s), FeatureConfig())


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


def test_peak_sensitivity_is_fitted_robustly_per_joint():
    from agents.feature_calibration import fit_peak_sensitivity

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


class _Toy(gym.Env):
    """Two features and the three actions: enough to build an SB3 policy on."""

    observation_space = gym.spaces.Dict({"x": gym.spaces.Box(-3.0, 3.0, (2,), np.float32)})
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        return {"x": np.zeros(2, np.float32)}, {}

    def step(self, action):
        return {"x": np.zeros(2, np.float32)}, 0.0, True, False, {}


def _toy_teacher_data(seed: int) -> dict:
    """600 teacher-labelled samples: "maintain" where the first feature passes 1."""
    x = np.random.default_rng(seed).normal(size=(600, 2)).astype(np.float32)
    return {
        "obs": {"x": x},
        "actions": np.where(x[:, 0] > 1.0, ACTION_MAINTAIN, 0).astype(np.int64),
        "returns": x[:, 1].copy(),
    }


def test_the_clone_reports_its_fit_on_all_the_teacher_data():
    """The warm start's report (``pretrain.json``) gives the final policy's losses and
    agreement on all the teacher's data, not those of its last mini-batch."""
    import torch
    from stable_baselines3 import PPO

    from agents.pretrain import clone

    data = _toy_teacher_data(0)
    x = data["obs"]["x"]
    model = PPO("MultiInputPolicy", _Toy(), seed=0, device="cpu", n_steps=64, batch_size=64)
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


def test_sharpening_keeps_the_clones_actions_and_makes_sampling_follow_them():
    """``sharpen`` multiplies the clone's action logits: the same fit and deterministic
    actions, but a sampled action leaves the deterministic one far less often, so RL's
    rollouts play what the evaluated agent plays; out-of-range factors are refused."""
    import torch
    from stable_baselines3 import PPO

    from agents.pretrain import MAX_SHARPEN, clone

    data = _toy_teacher_data(1)
    obs = {"x": torch.as_tensor(data["obs"]["x"])}
    fitted = {}
    for factor in (1.0, 4.0):
        model = PPO("MultiInputPolicy", _Toy(), seed=0, device="cpu", n_steps=64, batch_size=64)
        config = PretrainConfig(teacher="oracle", epochs=10, batch_size=100, sharpen=factor)
        report = clone(model, data, config)
        with torch.no_grad():
            probs = model.policy.get_distribution(obs).distribution.probs
        fitted[factor] = (report, probs.argmax(dim=1), 1.0 - probs.max(dim=1).values.mean())
    (plain, plain_actions, plain_off), (sharp, sharp_actions, sharp_off) = fitted.values()
    assert plain == sharp  # the report scores the fit, before sharpening
    assert torch.equal(plain_actions, sharp_actions)
    assert sharp_off < 0.5 * plain_off
    for bad in (0.5, MAX_SHARPEN + 1.0, True, "2"):
        with pytest.raises(ValueError, match=r"pretrain sharpen must be a number in \[1, 20\]"):
            PretrainConfig(teacher="oracle", sharpen=bad)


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


def test_with_a_lead_time_the_teacher_calls_ahead_and_labels_slow_while_it_waits(make_env):
    """At a lead time the labels are the lead-aware oracle's: "maintain" only while no call is
    pending (a call while one is pending does nothing), "slow" only while one is, and the
    behaviour calls the technician before the wear reaches its threshold."""
    from agents.pretrain import collect

    env = PolicyFeatures(
        _WristObstruction(
            make_env(max_episode_steps=40, maintenance={"lead_time_s": 20.0, "downtime_s": 3.0}),
            None,
        ),
        FeatureConfig(),
    )
    config = PretrainConfig(teacher="oracle", threshold=0.5, overshoot=(0.1, 0.1))
    data = collect(env, config, seeds=[3], gamma=0.99, reward_scale=0.02)
    labels = np.asarray(data["actions"])
    call = data["obs"]["maintenance_call"][:, 0]
    stopped = data["obs"]["maintenance"][:, 0] > 0
    pending = call > 0
    assert (labels == ACTION_MAINTAIN).any() and (labels == ACTION_SLOW).any()
    assert not (labels[pending] == ACTION_MAINTAIN).any()
    assert not (labels[~pending] == ACTION_SLOW).any()
    assert not (labels[stopped] != ACTION_NOMINAL).any()
    # the behaviour called: a call counted down, then the stop came
    assert pending.any() and stopped.any() and np.argmax(pending) < np.argmax(stopped)
    wrist = data["wear"][:, 3]
    assert wrist[np.argmax(pending)] < 0.6  # called before the threshold plus overshoot
