"""Metrics against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from model_fixtures import one_torch_thread  # noqa: F401

from predictors import metrics


def test_regression_metrics_by_hand() -> None:
    y = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    p = np.array([[1.5, 0.0], [2.0, 0.0], [2.0, 0.0], [4.0, 1.0]])
    # errors col 0: 0.5, 0, -1, 0 -> MSE 1.25/4, MAE 1.5/4; SS_tot = 5
    np.testing.assert_allclose(metrics.rmse(y, p), [np.sqrt(1.25 / 4), 0.5])
    np.testing.assert_allclose(metrics.mae(y, p), [0.375, 0.25])
    np.testing.assert_allclose(metrics.r2(y, p)[0], 1 - 1.25 / 5)
    assert metrics.r2(y, p)[1] == 0.0  # constant target, imperfect prediction
    assert metrics.r2(y[:, 1], y[:, 1]) == 1.0  # constant target, exact prediction
    assert metrics.rmse(y[:, 0], y[:, 0]) == 0.0


def test_classification_metrics_by_hand() -> None:
    t = np.array([0, 0, 1, 1, 2, 2, 2])
    p = np.array([0, 1, 1, 1, 2, 0, 2])
    assert metrics.accuracy(t, p) == pytest.approx(5 / 7)
    assert metrics.n_incorrect(t, p) == 2
    cm = metrics.confusion_matrix(t, p, 3)
    np.testing.assert_array_equal(cm, [[1, 1, 0], [0, 2, 0], [1, 0, 2]])
    assert metrics.balanced_accuracy(t, p, 3) == pytest.approx((0.5 + 1 + 2 / 3) / 3)
    # F1 per class: 2*1/(2+2)=0.5, 2*2/(3+2)=0.8, 2*2/(2+3)=0.8
    assert metrics.macro_f1(t, p, 3) == pytest.approx((0.5 + 0.8 + 0.8) / 3)


def test_expected_calibration_error_by_hand() -> None:
    probs = np.array([[0.9, 0.1], [0.9, 0.1], [0.6, 0.4], [0.4, 0.6]])
    y = np.array([0, 1, 0, 1])
    # 2 bins: (0, .5] empty; (.5, 1]: all four, confidence mean .75, accuracy 3/4 -> 0
    assert metrics.expected_calibration_error(probs, y, n_bins=2) == pytest.approx(0.0)
    # 10 bins: bin (.8,.9]: conf .9 acc .5 (w .5); bin (.5,.6]: conf .6 acc 1 (w .5)
    assert metrics.expected_calibration_error(probs, y, n_bins=10) == pytest.approx(
        0.5 * 0.4 + 0.5 * 0.4
    )
    perfect = np.eye(3)[[0, 1, 2, 1]]
    assert metrics.expected_calibration_error(perfect, np.array([0, 1, 2, 1])) == 0.0


def test_reports() -> None:
    probs = np.array([[0.8, 0.2], [0.3, 0.7], [0.6, 0.4]])
    rep = metrics.classification_report(np.array([0, 1, 1]), probs, ["a", "b"])
    assert rep["accuracy"] == pytest.approx(2 / 3) and rep["n_incorrect"] == 1
    assert rep["confusion"] == [[1, 0], [1, 1]]
    reg = metrics.regression_report(np.ones((3, 2)), np.ones((3, 2)), ["J1", "J2"])
    assert reg["J1"] == {"rmse": 0.0, "mae": 0.0, "r2": 1.0}


@pytest.mark.parametrize(
    "call",
    [
        lambda: metrics.rmse(np.zeros(3), np.zeros(4)),
        lambda: metrics.rmse(np.array([np.nan]), np.array([1.0])),
        lambda: metrics.accuracy(np.array([0, 1]), np.array([0.5, 1.0])),
        lambda: metrics.confusion_matrix(np.array([0, 3]), np.array([0, 1]), 3),
        lambda: metrics.expected_calibration_error(np.array([[0.5, 0.6]]), np.array([0])),
        lambda: metrics.expected_calibration_error(np.array([[0.5, 0.5]]), np.array([0]), 0),
        lambda: metrics.regression_report(np.ones((3, 2)), np.ones((3, 2)), ["J1"]),
    ],
)
def test_bad_input_raises(call) -> None:
    with pytest.raises(ValueError):
        call()
