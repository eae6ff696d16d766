"""Non-deep baselines that hold the recurrent estimators to an honest bar.

- :class:`MiniRocketRidge`: MiniRocket random convolution features (aeon) and a ridge
  classifier, a strong time-series state classifier.
- :class:`NaiveForecaster`: next sample = last sample, which any regressor must beat.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: MiniRocket's shortest series; shorter windows are edge-padded to it.
MINIROCKET_MIN_LENGTH = 9


def _windows(X: np.ndarray) -> np.ndarray:
    w = np.asarray(X, dtype=np.float32)
    if w.ndim != 3 or w.shape[0] < 1 or w.shape[1] < 1 or w.shape[2] < 1:
        raise ValueError(f"X must have shape (N, T, C) with N, T, C >= 1, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("X must be finite (no NaN or inf)")
    return w


@dataclass
class MiniRocketRidge:
    """MiniRocket features -> standardisation -> ridge classifier with cross-validated alpha.

    ``n_kernels`` is MiniRocket's feature budget (about ``n_kernels`` features). Probabilities
    are the softmax of the ridge scores, which ridge does not calibrate; their ECE is reported
    as measured. ``balanced`` weights classes by inverse frequency (for rare fault labels).
    """

    n_kernels: int = 10_000
    seed: int = 0
    n_jobs: int = 1
    balanced: bool = False

    def __post_init__(self) -> None:
        if (
            isinstance(self.n_kernels, bool)
            or not isinstance(self.n_kernels, int)
            or not (84 <= self.n_kernels <= 100_000)
        ):
            raise ValueError(f"n_kernels must be an integer in 84..100000, got {self.n_kernels!r}")
        self._pipe = None
        self._n_classes = 0

    @staticmethod
    def _to_aeon(X: np.ndarray) -> np.ndarray:
        w = _windows(X).transpose(0, 2, 1)  # aeon's collections are (N, C, T)
        if w.shape[2] < MINIROCKET_MIN_LENGTH:
            w = np.pad(w, ((0, 0), (0, 0), (MINIROCKET_MIN_LENGTH - w.shape[2], 0)), mode="edge")
        return np.ascontiguousarray(w)

    def fit(self, X: np.ndarray, y: np.ndarray, n_classes: int | None = None) -> MiniRocketRidge:
        """Fit on windows ``X`` (N, T, C) and integer labels ``y`` (N,)."""
        from aeon.transformations.collection.convolution_based import MiniRocket
        from sklearn.linear_model import RidgeClassifierCV
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        y = np.asarray(y)
        if y.shape != (np.shape(X)[0],) or not np.issubdtype(y.dtype, np.integer) or y.min() < 0:
            raise ValueError(f"y must be non-negative integer labels of shape ({np.shape(X)[0]},)")
        self._n_classes = int(n_classes if n_classes is not None else y.max() + 1)
        if y.max() >= self._n_classes:
            raise ValueError(f"labels must be in 0..{self._n_classes - 1}")
        self._pipe = make_pipeline(
            MiniRocket(n_kernels=self.n_kernels, random_state=self.seed, n_jobs=self.n_jobs),
            StandardScaler(),
            RidgeClassifierCV(
                alphas=np.logspace(-3, 3, 10), class_weight="balanced" if self.balanced else None
            ),
        )
        self._pipe.fit(self._to_aeon(X), y)
        return self

    def _check_fitted(self) -> None:
        if self._pipe is None:
            raise ValueError("MiniRocketRidge is not fitted; call fit() first")

    def predict(self, X: np.ndarray) -> np.ndarray:
        """State indices (N,)."""
        self._check_fitted()
        return np.asarray(self._pipe.predict(self._to_aeon(X)), dtype=np.int64)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Softmax of the ridge scores (N, n_classes); classes never seen in training get 0."""
        self._check_fitted()
        scores = np.asarray(self._pipe.decision_function(self._to_aeon(X)), dtype=np.float64)
        classes = self._pipe.classes_
        if scores.ndim == 1:  # binary: one score for classes_[1]
            scores = np.stack([-scores, scores], axis=1)
        scores = scores - scores.max(axis=1, keepdims=True)
        p = np.exp(scores)
        p /= p.sum(axis=1, keepdims=True)
        out = np.zeros((p.shape[0], self._n_classes))
        out[:, classes] = p
        return out


class NaiveForecaster:
    """Next-step forecast = the window's last sample (the persistence forecast)."""

    def fit(self, X: np.ndarray | None = None, y: np.ndarray | None = None) -> NaiveForecaster:
        """Nothing to learn; present for a uniform interface."""
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Last sample of each window (N, C)."""
        return _windows(X)[:, -1, :].copy()
