"""The wear read-out's error (:mod:`agents.wear_readout_error`) on hand-made read-outs."""

from __future__ import annotations

import numpy as np
import pytest
from test_maintenance_rules import records_of

from agents.wear_readout_error import band_errors, readout_errors, worst_episodes


def test_band_errors_split_bias_and_rmse_by_the_true_wear():
    truth = np.array([0.1, 0.2, 0.6, 0.85, 0.87, 0.95])
    fitted = truth + np.array([0.1, -0.1, 0.0, -0.2, 0.0, -0.1])
    rows = band_errors(fitted, truth)
    assert [n for _, _, n in rows] == [2, 1, 0, 2, 1]
    np.testing.assert_allclose(rows[0][:2], (0.0, 0.1), atol=1e-12)
    np.testing.assert_allclose(rows[3][:2], (-0.1, np.sqrt(0.02)), atol=1e-12)
    np.testing.assert_allclose(rows[4][:2], (-0.1, 0.1), atol=1e-12)
    assert np.isnan(rows[2][0]) and np.isnan(rows[2][1])


def test_worst_episodes_rank_the_mean_error_at_high_wear():
    truth = np.array([0.5, 0.85, 0.9, 0.85, 0.95, 0.81, 1.2])
    error = np.array([-0.9, -0.1, -0.3, 0.05, 0.05, -0.15, -0.9])  # low wear, failure: out
    episode = np.array([7, 7, 7, 8, 8, 9, 9])
    got = worst_episodes(truth + error, truth, episode, n=2)
    assert [s for s, _ in got] == [7, 9]
    np.testing.assert_allclose([e for _, e in got], [-0.2, -0.15])


def test_readout_errors_split_robot_to_robot_from_within_a_cycle():
    """An estimate off by a constant per cycle has spread between cycles only; noise within a
    cycle shows within; periods below the wear, or of the other magnet state, are left out."""
    records = records_of([40, 40, 40], [True, True, True])
    records.demag[:, 1] = 1.0  # J2 demagnetises in every cycle
    offsets = np.array([-0.1, 0.0, 0.1])[records.cycle]
    noise = np.tile([0.05, -0.05], 60)
    estimate = records.wear + offsets[:, None] + noise[:, None] * np.array([0, 0, 1, 0])
    rows = readout_errors(records, estimate, min_wear=0.5)
    by = {(r["joint"], r["demag"]): r for r in rows}
    assert set(by) == {("J1", False), ("J2", True), ("J3", False), ("J4", False)}
    j1 = by[("J1", False)]
    assert j1["bias"] == pytest.approx(0.0, abs=1e-6)
    assert j1["between_sd"] == pytest.approx(np.std([-0.1, 0.0, 0.1]), abs=1e-6)
    assert j1["within_sd"] == pytest.approx(0.0, abs=1e-6)
    assert j1["cycles"] == 3 and j1["periods"] == int(np.sum(records.wear[:, 0] >= 0.5))
    j3 = by[("J3", False)]
    assert j3["within_sd"] == pytest.approx(0.05, abs=2e-3)
    assert j3["between_sd"] == pytest.approx(j1["between_sd"], abs=2e-3)


def test_the_errors_refuse_an_estimate_of_another_shape():
    """An estimate whose shape is not the true wear's is refused, with both shapes named."""
    records = records_of([5], [True])
    with pytest.raises(ValueError, match="per_joint, wear must have one shape"):
        readout_errors(records, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="fitted, truth"):
        band_errors(np.zeros(4), np.zeros(5))
