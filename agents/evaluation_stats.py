"""The statistics of an evaluation: a mean with its 95 % Student-t interval
(:func:`mean_ci95`), a policy's episode averages (:func:`summarise`), the share of the gap
between the best baseline and the oracle an agent closes (:func:`gap_closed`) and the paired
difference of two policies on the same seeds (:func:`paired_difference`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.evaluation import EpisodeStats
from agents.policy_specs import BASELINES


def mean_ci95(values: np.ndarray) -> tuple[float, float, float]:
    """Mean, standard deviation and the half-width of a 95 % Student-t interval (inf for one
    value)."""
    from scipy import stats as st

    n = values.size
    mean = float(values.mean())
    sd = float(values.std(ddof=1)) if n > 1 else 0.0
    half = float(st.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else math.inf
    return mean, sd, half


def summarise(stats: Sequence[EpisodeStats]) -> dict[str, Any]:
    """Mean return with a 95 % Student-t confidence interval, and the episode averages;
    ``wear_at_maintenance`` is the mean over every maintenance of every episode (None without
    one), ``slow_share`` the mean share of an episode's working periods at the slow speed."""
    returns = np.array([s.episode_return for s in stats], dtype=np.float64)
    n = returns.size
    if n == 0:
        raise ValueError("summarise needs at least one episode")
    mean, sd, half = mean_ci95(returns)
    wears = [w for s in stats for w in s.maintenance_wear]
    return {
        "episodes": n,
        "mean_return": mean,
        "ci95": [mean - half, mean + half] if math.isfinite(half) else None,
        "ci95_half_width": half if math.isfinite(half) else None,
        "std_return": sd,
        "failures": int(sum(s.failed for s in stats)),
        "failure_rate": float(np.mean([s.failed for s in stats])),
        "false_alarms": float(np.mean([s.false_alarms for s in stats])),
        "maintenances": float(np.mean([s.maintenances for s in stats])),
        "throughput_cycles": float(np.mean([s.throughput_cycles for s in stats])),
        "downtime_s": float(np.mean([s.downtime_s for s in stats])),
        "wear_at_maintenance": float(np.mean(wears)) if wears else None,
        "slow_share": float(np.mean([s.slow_share for s in stats])),
        "steps": float(np.mean([s.steps for s in stats])),
    }


def gap_closed(results: dict[str, dict[str, Any]], agent: str = "ppo_estimator") -> dict[str, Any]:
    """(agent - best baseline) / (oracle - best baseline), on mean returns; the best baseline is
    the best of :data:`agents.policy_specs.BASELINES` present."""
    present = [b for b in BASELINES if b in results]
    if agent not in results or "oracle" not in results or not present:
        return {"gap_closed": None, "best_baseline": None}
    best = max(present, key=lambda b: results[b]["mean_return"])
    base = results[best]["mean_return"]
    span = results["oracle"]["mean_return"] - base
    value = (results[agent]["mean_return"] - base) / span if span > 0 else None
    return {"gap_closed": value, "best_baseline": best, "agent": agent}


def paired_difference(result: dict[str, Any], first: str, second: str) -> dict[str, Any] | None:
    """Mean return of ``first`` minus ``second`` over the seeds both played (every policy plays
    the same held-out seeds, so the robot-to-robot spread cancels), with its 95 % interval and
    differences with their ``seeds`` in seed order; None if either policy or its episodes are
    missing from ``result`` (an evaluation)."""
    policies = result.get("policies", {})
    rows = [policies.get(name, {}).get("episodes_detail") for name in (first, second)]
    if not all(rows):
        return None
    a, b = ({r["seed"]: r["episode_return"] for r in row} for row in rows)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    differences = [a[s] - b[s] for s in seeds]
    mean, _, half = mean_ci95(np.array(differences, dtype=np.float64))
    ci = [mean - half, mean + half] if math.isfinite(half) else None
    return {
        "difference": mean,
        "ci95": ci,
        "episodes": len(seeds),
        "differences": differences,
        "seeds": seeds,
    }


__all__ = ["gap_closed", "mean_ci95", "paired_difference", "summarise"]
