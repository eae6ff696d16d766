"""Features of ``"dq"`` robots with the commanded motion: the friction current and drag
ratio, the ripple level and rise, and every feature read from the q channel alone."""

from __future__ import annotations

import numpy as np
import pytest

from agents.engineered_features import PolicyFeatures
from agents.feature_config import FeatureConfig


def test_friction_current_is_read_apart_from_the_inertia():
    """On synthetic q currents (Coulomb + viscous friction + inertia + a constant), the fitted
    friction current does not move with the inertia (a heavier payload) and doubles with the
    friction, where the peak of |i| moves with both."""
    from agents.current_trackers import friction_current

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

    frozen = FaultConfig(
        None, WearConfig(rate=(1e-9, 1e-9), demag_probability=0.0), None, winding=None
    )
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
    from agents.current_trackers import RIPPLE_QUANTILE, moving_changes, ripple_level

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
    from agents.feature_config import RIPPLE_RISES
    from agents.observation_stack import ObservationPipeline
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    frozen = FaultConfig(
        None, WearConfig(rate=(1e-9, 1e-9), demag_probability=0.0), None, winding=None
    )
    config = FeatureConfig(ripple=True, reference_skip=1, readout_quantiles=(0.5,))
    assert config.readout_ratios[-2:] == RIPPLE_RISES
    base = make_env(sensor_mode="dq", command_observation=True, randomize=True, faults=frozen)
    env = PolicyFeatures(base, config)
    assert env.observation_space["ripple_rise"].shape == (4,)
    env.reset(seed=4)
    for _ in range(12):
        obs, *_ = env.step(0)
        assert env.observation_space.contains(obs)
    # a sound robot's rise: the 0.75 quantile of the moves' sample-to-sample changes wanders
    # by about 0.01 A from period to period (0.034-0.11 A on J2 over these periods)
    assert np.all(np.abs(obs["ripple_rise"]) < 0.02)
    env.unwrapped.wear.wear[3] = 0.9  # the wrist wears out after its reference
    for _ in range(10):
        obs, *_ = env.step(0)
    assert 0.15 < obs["ripple_rise"][3] < 0.3  # 0.21 ± 0.004 A over robots of the class
    assert obs["ripple_rise_fast"][3] > 0.15
    assert np.all(np.abs(obs["ripple_rise"][:3]) < 0.02)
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
    # within 2.5 % of the worn wrist's 0.21 A rise
    np.testing.assert_allclose(a["ripple_rise"], b["ripple_rise"], atol=5e-3)
    for kwargs in ({"sensor_mode": "dq"}, {"command_observation": True}):
        with pytest.raises(ValueError, match=r"^ripple=True needs .* this one has"):
            PolicyFeatures(make_env(**kwargs), config)


def test_dq_features_read_the_q_channel_alone(make_env):
    """On a ``"dq"`` robot every feature reads each joint's q channel: the d channels, which
    carry no torque, can be anything without moving a feature, and the level is the RMS of
    the filtered q channel."""
    from agents.baselines import joint_samples
    from agents.observation_stack import ObservationPipeline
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
