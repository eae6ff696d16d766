"""The boosted-tree wear read-out: numpy evaluation, plain-JSON storage, checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.wear_readout import (
    TreeSettings,
    WearReadout,
    _joint_trees,
    band_weights,
    fit_wear_readout,
    readout_ready,
)


def _columns(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Read-out columns (n, 4 joints, 6) and the wear: a joint's first column rises with its
    wear three times as fast when its magnet weakens, which its fifth column tells (as the
    median's rise tells a shoulder's magnet state): no linear read-out serves both."""
    rng = np.random.default_rng(seed)
    wear = rng.uniform(0.0, 1.0, (n, 4))
    demag = rng.random((n, 4)) < 0.3
    columns = rng.normal(0.0, 0.01, (n, 4, 6))
    columns[..., 0] += np.where(demag, 0.45, 0.15) * wear
    columns[..., 4] += np.where(demag, 0.1, 0.0)
    columns[..., -1] = 1.0
    return columns, wear


def test_numpy_trees_predict_what_scikit_learn_predicts():
    """The flat arrays give the fitted model's own predictions, to float precision."""
    from sklearn.ensemble import HistGradientBoostingRegressor

    columns, wear = _columns()
    model = HistGradientBoostingRegressor(max_iter=30, max_leaf_nodes=7, random_state=0)
    model.fit(columns[:, 0], wear[:, 0])
    readout = WearReadout(joints=(_joint_trees(model),), n_columns=6)
    probe = np.random.default_rng(1).normal(0.1, 0.2, (5000, 6))  # beyond the data too
    got = readout.predict(probe[:, None, :])[:, 0]
    np.testing.assert_allclose(got, model.predict(probe), atol=1e-12)


def test_readout_reads_the_wear_and_survives_json():
    columns, wear = _columns()
    readout = fit_wear_readout(columns, wear, TreeSettings(trees=60))
    held_out, truth = _columns(seed=2)
    got = readout.predict(held_out)
    assert got.shape == (600, 4)
    rmse = np.sqrt(np.mean((got - truth) ** 2))
    linear = [np.linalg.lstsq(columns[:, j], wear[:, j], rcond=None)[0] for j in range(4)]
    linear_rmse = np.sqrt(
        np.mean((np.stack([held_out[:, j] @ linear[j] for j in range(4)], 1) - truth) ** 2)
    )
    assert rmse < 0.1 < linear_rmse
    text = json.dumps(readout.to_dict(), allow_nan=False)
    again = WearReadout.from_dict(json.loads(text), 4)
    np.testing.assert_array_equal(again.predict(held_out), got)
    # periods whose references are not complete read 0, in any leading shape
    held_out[:5, 2, :-1] = 0.0
    stacked = again.predict(held_out.reshape(2, 300, 4, 6)).reshape(600, 4)
    np.testing.assert_array_equal(stacked[:5, 2], 0.0)
    assert not readout_ready(held_out[:5, 2]).any()


def test_a_joint_without_enough_periods_reads_a_constant():
    columns, wear = _columns(n=300)
    columns[:, 3, :-1] = 0.0  # the wrist's references never completed
    columns[:80, 1, :-1] = 0.0
    settings = TreeSettings(trees=10, min_leaf_periods=120)  # joint 1: 220 < 2 x 120 periods
    readout = fit_wear_readout(columns, wear, settings)
    assert len(readout.joints[0].roots) == 10 and len(readout.joints[1].roots) == 1
    got = readout.predict(columns)
    np.testing.assert_allclose(got[80:, 1], wear[80:, 1].mean())
    np.testing.assert_array_equal(got[:, 3], 0.0)


def test_band_weights_make_every_wear_band_count_alike():
    wear = np.array([0.05, 0.02, 0.08, 0.15, 0.31, 0.39])
    np.testing.assert_allclose(band_weights(wear, 0.1, 1.0), [1, 1, 1, 3, 1.5, 1.5])
    np.testing.assert_allclose(band_weights(wear, 0.1, 0.5), np.sqrt([1, 1, 1, 3, 1.5, 1.5]))
    np.testing.assert_allclose(band_weights(wear, 0.5, 1.0), np.ones(6))


def _skewed(n: int, seed: int, worn: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """One joint whose first column reads its wear with noise; the wear mostly low (as in
    teacher runs), or, with ``worn``, between 0.8 and 1."""
    rng = np.random.default_rng(seed)
    wear = rng.uniform(0.8, 1.0, (n, 1)) if worn else np.minimum(rng.exponential(0.2, (n, 1)), 1.05)
    columns = np.ones((n, 1, 3))
    columns[..., 0] = wear + rng.normal(0.0, 0.1, (n, 1))
    columns[..., 1] = rng.normal(0.0, 1.0, (n, 1))
    return columns, wear


def test_balanced_readout_reads_high_wear_with_less_bias():
    """Fitted on mostly low wears, the unweighted trees read a worn joint low; weighting the
    wear bands alike halves that bias."""
    columns, wear = _skewed(3000, 0)
    worn, truth = _skewed(500, 1, worn=True)
    bias = {
        b: float(
            np.mean(fit_wear_readout(columns, wear, TreeSettings(balance=b)).predict(worn) - truth)
        )
        for b in (0.0, 1.0)
    }
    assert bias[0.0] < -0.03 and bias[0.0] + 0.015 < bias[1.0] < 0.0


def _confounded(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One joint whose first column only wear raises (as a bearing's ripple) and whose second
    rises with the wear on some robots and falls on others (as a level that payload moves)."""
    rng = np.random.default_rng(seed)
    wear = rng.uniform(0.0, 1.0, (n, 1))
    robot = rng.choice([-1.0, 1.0], (n, 1))
    columns = np.ones((n, 1, 3))
    columns[..., 0] = 0.2 * wear + rng.normal(0.0, 0.03, (n, 1))
    columns[..., 1] = robot * wear + rng.normal(0.0, 0.3, (n, 1))
    return columns, wear


def test_increasing_columns_never_lower_the_readout():
    """Along a column named ``increasing`` the read-out never falls, wherever the others lie;
    unconstrained, the same trees fall along it somewhere."""
    columns, wear = _confounded(3000, 0)
    grid = np.ones((200, 50, 1, 3))  # 200 rows of the others x 50 steps along column 0
    grid[..., 0] = np.linspace(-0.1, 0.3, 50)[None, :, None]
    grid[..., 1] = np.random.default_rng(1).normal(0.0, 0.7, (200, 1, 1))
    steps = {
        name: np.diff(fit_wear_readout(columns, wear, increasing=inc).predict(grid)[..., 0], axis=1)
        for name, inc in (("free", ()), ("increasing", (0,)))
    }
    assert steps["free"].min() < -0.005
    assert steps["increasing"].min() >= -1e-12
    held, truth = _confounded(1000, 2)
    rmse = {
        inc: np.sqrt(
            np.mean((fit_wear_readout(columns, wear, increasing=inc).predict(held) - truth) ** 2)
        )
        for inc in ((), (0,))
    }
    assert rmse[(0,)] < min(0.13, rmse[()] + 0.01)  # it reads the wear as well
    with pytest.raises(ValueError, match=r"increasing must hold column indices in 0\.\.1"):
        fit_wear_readout(columns, wear, increasing=(2,))


def test_the_ripple_columns_are_the_increasing_ones():
    from agents.feature_config import FeatureConfig

    config = FeatureConfig(readout_quantiles=(0.5,), drag=True, ripple=True)
    names = config.readout_ratios
    assert [names[i] for i in config.readout_increasing] == ["ripple_rise", "ripple_rise_fast"]
    assert FeatureConfig(readout_quantiles=(0.5,)).readout_increasing == ()
    assert FeatureConfig(readout_quantiles=(), ripple=True).readout_increasing == (4, 5)


def test_bad_input_is_named():
    columns, wear = _columns(n=200)
    with pytest.raises(ValueError, match="periods, joints, n >= 2"):
        fit_wear_readout(columns[:, :, 0], wear)
    bad = columns.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        fit_wear_readout(bad, wear)
    with pytest.raises(ValueError, match=r"trees must be an integer in 1\.\.10000"):
        TreeSettings(trees=0)
    with pytest.raises(ValueError, match=r"learning_rate must lie in \(0, 1\]"):
        TreeSettings(learning_rate=2.0)
    with pytest.raises(ValueError, match=r"band_width must lie in \(0, 1\]"):
        TreeSettings(band_width=0.0)
    with pytest.raises(ValueError, match=r"balance must lie in \[0, 2\]"):
        TreeSettings(balance=-1.0)
    readout = fit_wear_readout(columns, wear, TreeSettings(trees=5))
    with pytest.raises(ValueError, match=r"must end in \(4, 6\)"):
        readout.predict(columns[:, :, :5])
    data = readout.to_dict()
    data["joints"][0]["feature"][0] = 9
    with pytest.raises(ValueError, match=r"read columns outside 0\.\.5"):
        WearReadout.from_dict(data, 4)
    data = readout.to_dict()
    del data["joints"][2]["value"]
    with pytest.raises(ValueError, match="malformed"):
        WearReadout.from_dict(data, 4)
    with pytest.raises(ValueError, match="must hold 3 joints' trees"):
        WearReadout.from_dict(readout.to_dict(), 3)
