"""Scores of a health estimate against the recorded truth: wear error by band, and the
prognostics metrics of Saxena et al. ("Metrics for offline evaluation of prognostic
performance", IJPHM 2010) on the lives that end in a failure.

For a life that ends in a failure at ``t_EOL`` (its last period), on the joint that failed
(the largest wear at the end), with the true remaining useful life ``r*(t)``, the prediction
``r(t)`` (the median) and the first prediction time ``t_P`` (the first period whose true RUL is
below the label's cap: a prognosis is due):

* α-λ accuracy: at ``t_λ = t_P + λ (t_EOL - t_P)``, whether ``(1 - α) r* <= r <= (1 + α) r*``;
  the score is the share of lives that pass;
* prognostic horizon: ``t_EOL - t_i``, where ``t_i`` is the first time from which on every
  prediction stays within ``r*(t) ± α · t_EOL`` (``t_EOL`` counted from the life's start); 0
  where the last prediction is outside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predictors.health.dataset import RUL_CAP_S, HealthDataset

#: True-wear bands of the wear error table (lower bounds inclusive, the last one closed).
WEAR_BANDS: tuple[tuple[float, float], ...] = (
    (0.0, 0.2),
    (0.2, 0.4),
    (0.4, 0.6),
    (0.6, 0.8),
    (0.8, 1.0),
)


def wear_by_band(
    true: np.ndarray, pred: np.ndarray, bands: tuple[tuple[float, float], ...] = WEAR_BANDS
) -> list[dict[str, float]]:
    """RMSE and bias (mean of prediction - truth) of joint wear per true-wear band, over
    every (period, joint) pair given."""
    true, pred = np.asarray(true, float).ravel(), np.asarray(pred, float).ravel()
    rows = []
    for k, (lo, hi) in enumerate(bands):
        last = k == len(bands) - 1
        sel = (true >= lo) & ((true <= hi) if last else (true < hi))
        err = pred[sel] - true[sel]
        rows.append(
            {
                "low": lo,
                "high": hi,
                "n": int(sel.sum()),
                "rmse": float(np.sqrt(np.mean(err**2))) if sel.any() else float("nan"),
                "bias": float(np.mean(err)) if sel.any() else float("nan"),
            }
        )
    return rows


def largest_wear_rmse(
    true: np.ndarray, pred: np.ndarray, low: float = 0.8, high: float = 1.0
) -> tuple[float, int]:
    """RMSE of the estimated wear of each period's most worn joint (by truth), over the
    periods whose true largest wear is in [low, high]; and their count."""
    true, pred = np.asarray(true, float), np.asarray(pred, float)
    j = np.argmax(true, axis=1)
    rows = np.arange(true.shape[0])
    top, est = true[rows, j], pred[rows, j]
    sel = (top >= low) & (top <= high)
    if not sel.any():
        return float("nan"), 0
    return float(np.sqrt(np.mean((est[sel] - top[sel]) ** 2))), int(sel.sum())


@dataclass(frozen=True)
class FailedLife:
    """One life that ends in a failure: its periods' times [s] from the life's start, the
    failed joint's true and predicted RUL [s] and predicted 90 % interval [s]."""

    t_s: np.ndarray
    true_rul_s: np.ndarray
    pred_rul_s: np.ndarray
    interval_s: np.ndarray

    @property
    def eol_s(self) -> float:
        return float(self.t_s[-1])


def failed_lives(
    ds: HealthDataset, pred: dict[str, np.ndarray], failure_wear: float = 0.999
) -> list[FailedLife]:
    """The lives of ``ds`` whose last period has a joint at ``failure_wear`` or more."""
    life = ds.life
    out = []
    for lid in np.unique(life[life >= 0]):
        idx = np.flatnonzero(life == lid)
        last = ds.wear[idx[-1]]
        if float(last.max()) < failure_wear:
            continue
        j = int(np.argmax(last))
        out.append(
            FailedLife(
                t_s=np.arange(1, idx.size + 1) * ds.period_s,
                true_rul_s=ds.rul_s[idx, j].astype(float),
                pred_rul_s=pred["rul_s"][idx, j].astype(float),
                interval_s=pred["rul_s_interval"][idx, j].astype(float),
            )
        )
    return out


def _due(life: FailedLife) -> np.ndarray:
    return np.flatnonzero(life.true_rul_s < RUL_CAP_S)


def alpha_lambda(life: FailedLife, alpha: float = 0.2, lam: float = 0.5) -> bool | None:
    """Whether the prediction at ``t_λ`` is within ``±α`` of the truth (None: no prognosis
    was due in this life)."""
    due = _due(life)
    if due.size == 0:
        return None
    t_p = life.t_s[due[0]]
    t_lam = t_p + lam * (life.eol_s - t_p)
    k = int(np.searchsorted(life.t_s, t_lam - 1e-9))
    k = min(k, life.t_s.size - 1)
    r_true, r = life.true_rul_s[k], life.pred_rul_s[k]
    return bool((1 - alpha) * r_true <= r <= (1 + alpha) * r_true)


def prognostic_horizon(life: FailedLife, alpha: float = 0.2) -> float | None:
    """The prognostic horizon [s] (module docstring); None where no prognosis was due."""
    due = _due(life)
    if due.size == 0:
        return None
    t, r_true, r = life.t_s[due], life.true_rul_s[due], life.pred_rul_s[due]
    inside = np.abs(r - r_true) <= alpha * life.eol_s
    if not inside[-1]:
        return 0.0
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return float(life.eol_s - t[first])


def realised(life: FailedLife) -> FailedLife:
    """The same life scored against the realised time to failure ``t_EOL - t`` instead of the
    label (which assumes the present wear rate)."""
    truth = np.maximum(life.eol_s - life.t_s, 1.0)
    truth = np.where(life.true_rul_s < RUL_CAP_S, truth, RUL_CAP_S)
    return FailedLife(life.t_s, truth, life.pred_rul_s, life.interval_s)


def rul_scores(ds: HealthDataset, pred: dict[str, np.ndarray]) -> dict[str, float]:
    """RUL RMSE [s] (every joint and running period whose true RUL is below the cap), 90 %
    interval coverage (same pairs), α-λ accuracy (α = 0.2, λ = 0.5) and mean prognostic
    horizon [s] on the failed lives, against the label and against the realised time."""
    run = ~ds.stop
    true, med = ds.rul_s[run], pred["rul_s"][run]
    lo, hi = pred["rul_s_interval"][run][..., 0], pred["rul_s_interval"][run][..., 1]
    due = true < RUL_CAP_S
    lives = failed_lives(ds, pred)
    scores: dict[str, float] = {
        "rul_rmse_s": float(np.sqrt(np.mean((med[due] - true[due]) ** 2))) if due.any() else np.nan,
        "interval_coverage_90": float(np.mean((true[due] >= lo[due]) & (true[due] <= hi[due])))
        if due.any()
        else np.nan,
        "n_rul_pairs": int(due.sum()),
        "n_failed_lives": len(lives),
    }
    for suffix, group in (("", lives), ("_realised", [realised(x) for x in lives])):
        al = [a for a in (alpha_lambda(x) for x in group) if a is not None]
        ph = [p for p in (prognostic_horizon(x) for x in group) if p is not None]
        scores[f"rul_alpha_lambda{suffix}"] = float(np.mean(al)) if al else np.nan
        scores[f"prognostic_horizon_s{suffix}"] = float(np.mean(ph)) if ph else np.nan
    return scores


def obstruction_scores(ds: HealthDataset, pred: dict[str, np.ndarray]) -> dict[str, float]:
    """Accuracy, recall and false-alarm rate of ``obstruction_probs > 0.5`` per (period,
    joint) of the running periods."""
    run = ~ds.stop
    truth, hit = ds.obstruction[run], pred["obstruction_probs"][run] > 0.5
    pos = truth.sum()
    return {
        "obstruction_accuracy": float(np.mean(hit == truth)),
        "obstruction_recall": float((hit & truth).sum() / pos) if pos else np.nan,
        "obstruction_false_alarm": float((hit & ~truth).sum() / max((~truth).sum(), 1)),
    }


__all__ = [
    "WEAR_BANDS",
    "FailedLife",
    "alpha_lambda",
    "failed_lives",
    "largest_wear_rmse",
    "obstruction_scores",
    "prognostic_horizon",
    "realised",
    "rul_scores",
    "wear_by_band",
]
