"""The search of the baselines' (and the oracle's) parameters on the tuning seeds: every
candidate of a grid, then steps past an end of the grid where the best candidate lies
(:func:`step_beyond`, :func:`search_parameters`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from scipy.special import expit, logit

from agents.evaluation_stats import summarise
from agents.policy_specs import DEFAULT_GRIDS, PolicySpec, run_specs

#: The coordinates in which the search steps past an end of a grid (:func:`step_beyond`): a
#: log for the interval [periods], a log of the excess over 1 for the RMS ratio, a logit for
#: the thresholds on a probability and on a wear, so that no step leaves a parameter's range.
SEARCH_SCALES: dict[str, tuple[Callable[[float], float], Callable[[float], float]]] = {
    "fixed_interval": (math.log, math.exp),
    "rms_threshold": (lambda v: math.log(v - 1.0), lambda t: 1.0 + math.exp(t)),
    "estimator_threshold": (logit, expit),
    "health_threshold": (logit, expit),
    "oracle": (logit, expit),
}
#: The open range of each searched parameter (the search's scale maps it onto the reals):
#: a positive interval [periods], an RMS ratio above 1, thresholds on a probability and a wear.
GRID_RANGES: dict[str, tuple[float, float]] = {
    "fixed_interval": (0.0, math.inf),
    "rms_threshold": (1.0, math.inf),
    "estimator_threshold": (0.0, 1.0),
    "health_threshold": (0.0, 1.0),
    "oracle": (0.0, 1.0),
}
#: Significant digits of a searched threshold past its grid (a table shows 0.9757, not more).
SEARCH_DIGITS = 4


def step_beyond(kind: str, values: Sequence[float], end: float) -> float | None:
    """The next candidate of a ``kind``'s search past ``end``, the lowest or highest of the
    ``values`` searched so far: as far again as from its neighbour, in the coordinates of
    :data:`SEARCH_SCALES`. ``None`` where there is no step (fewer than two values, ``end``
    inside them or on its range's bound, an interval that rounds to ``end``)."""
    forward, inverse = SEARCH_SCALES[kind]
    grid = sorted(set(float(v) for v in values))
    if len(grid) < 2 or float(end) not in (grid[0], grid[-1]):
        return None
    neighbour = grid[1] if float(end) == grid[0] else grid[-2]
    try:  # the step, and where it lands once rounded, must lie inside the parameter's range
        step = 2.0 * float(forward(float(end))) - float(forward(neighbour))
        value = float(inverse(step))
        if kind == "fixed_interval":
            value = float(round(value))
        else:
            value = float(f"{value:.{SEARCH_DIGITS}g}")
        inside = math.isfinite(step) and math.isfinite(float(forward(value)))
    except (ValueError, OverflowError):
        return None
    if not inside or value == float(end):
        return None
    return int(value) if kind == "fixed_interval" else value


def _best_value(rows: list[dict[str, float]]) -> float:
    """The searched value with the highest mean return (the first of equals)."""
    return max(rows, key=lambda r: r["mean_return"])["value"]


def search_parameters(
    specs: Sequence[PolicySpec],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any],
    max_steps: int,
    *,
    grids: dict[str, Sequence[float]] | None = None,
    search_rounds: int = 3,
    workers: int = 2,
    progress: bool = True,
) -> tuple[dict[str, list[dict[str, float]]], dict[str, float]]:
    """Each spec's parameter searched on ``seeds``: every candidate of its kind's grid
    (``grids``, default :data:`agents.policy_specs.DEFAULT_GRIDS`), then up to ``search_rounds``
    steps past an end where the best so far lies (:func:`step_beyond`). Returns per spec name the
    rows searched (``value``, ``mean_return``; sorted by value) and the chosen (best) value."""
    grids = {**DEFAULT_GRIDS, **(grids or {})}
    search: dict[str, list[dict[str, float]]] = {}
    candidates = [spec.with_value(v) for spec in specs for v in grids[spec.kind]]
    for round_ in range(search_rounds + 1):
        if not candidates:
            break
        stats_per_spec = run_specs(
            candidates,
            seeds,
            env_kwargs,
            max_steps,
            workers=workers,
            progress=progress,
            desc="tuning baselines" if round_ == 0 else f"tuning past a grid's end ({round_})",
        )
        for spec, stats in zip(candidates, stats_per_spec, strict=True):
            search.setdefault(spec.name, []).append(
                {"value": spec.value, "mean_return": summarise(stats)["mean_return"]}
            )
        beyond = {
            spec: step_beyond(
                spec.kind, [r["value"] for r in search[spec.name]], _best_value(search[spec.name])
            )
            for spec in specs
        }
        candidates = [spec.with_value(v) for spec, v in beyond.items() if v is not None]
    for rows in search.values():
        rows.sort(key=lambda r: r["value"])
    return search, {name: _best_value(rows) for name, rows in search.items()}


__all__ = ["GRID_RANGES", "SEARCH_DIGITS", "SEARCH_SCALES", "search_parameters", "step_beyond"]
