"""The calibrations of the engineered current features that the warm start fits on its
teacher's runs (:func:`agents.teacher_runs.teacher_runs`), with the runs' true wear: the wear
index's per-joint sensitivity (:func:`fit_peak_sensitivity`) and the bound of a sound joint's
reference (:func:`fit_reference_bound`).
"""

from __future__ import annotations

import numpy as np

from agents.engineered_features import RATIO_FLOOR, nominal_references

#: Periods whose joint wear is below this tell little about the joint's sensitivity.
SENSITIVITY_MIN_WEAR = 0.3
#: Fewer periods than this above :data:`SENSITIVITY_MIN_WEAR`: the joint is left out (0).
SENSITIVITY_MIN_PERIODS = 10


def fit_peak_sensitivity(peak_ratio: np.ndarray, wear: np.ndarray) -> tuple[float, ...]:
    """Per joint, the median of ``peak_ratio / wear`` over the periods (rows) whose wear is at
    least :data:`SENSITIVITY_MIN_WEAR` and whose ratio is set: the log-ratio of the joint's
    peak current per unit of wear [1/wear], robust to obstructed periods. A joint with fewer
    than :data:`SENSITIVITY_MIN_PERIODS` such periods, or no rise, gets 0 (left out)."""
    ratio = np.asarray(peak_ratio, dtype=np.float64)
    w = np.asarray(wear, dtype=np.float64)
    if ratio.shape != w.shape or ratio.ndim != 2:
        raise ValueError(
            f"peak_ratio and wear must be (periods, joints) arrays of one shape, got "
            f"{ratio.shape} and {w.shape}"
        )
    out = []
    for j in range(ratio.shape[1]):
        use = (w[:, j] >= SENSITIVITY_MIN_WEAR) & (ratio[:, j] != 0.0)
        slope = float(np.median(ratio[use, j] / w[use, j])) if use.sum() else 0.0
        out.append(slope if use.sum() >= SENSITIVITY_MIN_PERIODS and slope > 0.0 else 0.0)
    return tuple(out)


#: A sound joint's reference lies at most this many robust standard deviations above the
#: median of the teacher's runs, in log A. Over 40 robots of the class the wrist's log
#: reference spans -4.1 to -3.3 (the warm starts of seeds 0 and 1 fitted bounds of -2.4 and
#: -2.8), while under the weakest obstruction (15 % of its rated torque) it reads -2.0 or more;
#: on J1-J3 an obstruction that weak stays within the spread of robots.
REFERENCE_BOUND_SPREADS = 4.0
#: The standard deviation of a normal distribution over its median absolute deviation.
MAD_TO_SD = 1.4826


def fit_reference_bound(features: dict[str, np.ndarray]) -> tuple[float, ...] | None:
    """Per joint, the largest log reference RMS [log A] of a sound joint of the class: the
    median plus :data:`REFERENCE_BOUND_SPREADS` robust standard deviations of the log
    references in the policy ``features`` of the teacher's runs (``level`` less
    ``level_ratio``, over the periods at the nominal speed whose ratio is set and above the
    floor). The median and the deviation pass over the few runs whose reference an obstruction
    tainted; :func:`agents.engineered_features.tainted_references` reads the bound. None (no bound)
    where a joint has fewer than :data:`SENSITIVITY_MIN_PERIODS` such periods."""
    level, ratio = np.shape(features["level"]), np.shape(features["level_ratio"])
    if level != ratio or len(level) != 2:
        raise ValueError(
            f"level and level_ratio must be (periods, joints) arrays of one shape, got "
            f"{level} and {ratio}"
        )
    references, read = nominal_references(features)
    use = read & (np.asarray(features["level_ratio"]) > RATIO_FLOOR)
    out = []
    for j in range(references.shape[1]):
        reference = references[use[:, j], j]
        if reference.size < SENSITIVITY_MIN_PERIODS:
            return None
        median = float(np.median(reference))
        spread = MAD_TO_SD * float(np.median(np.abs(reference - median)))
        out.append(median + REFERENCE_BOUND_SPREADS * spread)
    return tuple(out)


__all__ = [
    "MAD_TO_SD",
    "REFERENCE_BOUND_SPREADS",
    "SENSITIVITY_MIN_PERIODS",
    "SENSITIVITY_MIN_WEAR",
    "fit_peak_sensitivity",
    "fit_reference_bound",
]
