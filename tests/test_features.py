"""The agent's observation features from the stator currents: levels, peak ratios, current
rises, the wear read-out, dead channels, the reference and its bound, and their spaces."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from agent_helpers import stump_readout

from agents.engineered_features import PolicyFeatures
from agents.feature_config import FeatureConfig
from agents.observation_stack import observation_wrappers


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
    from agents.engineered_features import RATIO_FLOOR, wear_readout
    from agents.feature_config import READOUT_RATIOS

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
    from agents.engineered_features import DEAD_CHANNEL_PERIODS, HELD_WHEN_DEAD, UNSEEN_WEAR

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


def test_a_reference_above_the_class_bound_reads_as_unseen(make_env):
    """A joint whose reference at the nominal speed lies above ``reference_bound`` (taken under
    an obstruction) reads ``UNSEEN_WEAR`` in ``fitted_wear``; a reference below it, one not yet
    complete, or one at the slow speed does not."""
    from agents.baselines import joint_rms_levels
    from agents.engineered_features import UNSEEN_WEAR, tainted_references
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
    from agents.engineered_features import wear_index

    ratios = np.array([[0.09, 0.02, 0.5, 0.8], [0.18, 0.0, 0.0, 0.4]])
    fast = ratios + 0.1
    index = wear_index(ratios, fast, (0.2, 0.1, 0.0, 1.6))  # the third joint is left out
    np.testing.assert_allclose(index[:, 0], [0.5, 0.9])
    np.testing.assert_allclose(index[:, 1], [max(0.19 / 0.2, 0.12 / 0.1, 0.9 / 1.6), 1.4])
    np.testing.assert_allclose(wear_index(ratios, fast, (0.0,) * 4), 0.0)


def test_wear_readout_reads_each_joint_from_its_own_columns():
    """A joint whose median rise tracks its wear is read back from it; another joint's columns
    do not leak in, and periods whose references are still forming read 0."""
    from agents.engineered_features import wear_readout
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
