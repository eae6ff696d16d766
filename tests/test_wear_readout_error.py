"""The bookkeeping of ``benchmarks/wear_readout_error.py`` on hand-made read-outs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "wear_readout_error.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("wear_readout_error", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_band_errors_split_bias_and_rmse_by_the_true_wear(script):
    truth = np.array([0.1, 0.2, 0.6, 0.85, 0.87, 0.95])
    fitted = truth + np.array([0.1, -0.1, 0.0, -0.2, 0.0, -0.1])
    rows = script.band_errors(fitted, truth)
    assert [n for _, _, n in rows] == [2, 1, 0, 2, 1]
    np.testing.assert_allclose(rows[0][:2], (0.0, 0.1), atol=1e-12)
    np.testing.assert_allclose(rows[3][:2], (-0.1, np.sqrt(0.02)), atol=1e-12)
    np.testing.assert_allclose(rows[4][:2], (-0.1, 0.1), atol=1e-12)
    assert np.isnan(rows[2][0]) and np.isnan(rows[2][1])


def test_worst_episodes_rank_the_mean_error_at_high_wear(script):
    truth = np.array([0.5, 0.85, 0.9, 0.85, 0.95, 0.81, 1.2])
    error = np.array([-0.9, -0.1, -0.3, 0.05, 0.05, -0.15, -0.9])  # low wear, failure: out
    episode = np.array([7, 7, 7, 8, 8, 9, 9])
    got = script.worst_episodes(truth + error, truth, episode, n=2)
    assert [s for s, _ in got] == [7, 9]
    np.testing.assert_allclose([e for _, e in got], [-0.2, -0.15])
