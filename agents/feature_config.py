"""Settings of a maintenance policy's inputs without an estimator: the engineered current
features of :class:`agents.engineered_features.PolicyFeatures`, or the current summaries of
:class:`agents.current_inputs.CurrentSummaryInputs` (:attr:`FeatureConfig.inputs`).

The config is stored in every agent file (as :meth:`FeatureConfig.to_dict`) and read back with
:meth:`FeatureConfig.from_dict`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from agents.wear_readout import WearReadout
from predictors.filters import validate_filter_n

N_JOINTS = 4
#: The ratio features a joint's wear read-out reads first, in this order
#: (:func:`agents.engineered_features.wear_readout`).
READOUT_RATIOS = ("peak_ratio", "peak_ratio_fast", "level_ratio", "level_ratio_fast")
#: The drag feature (with ``FeatureConfig.drag``), read by the read-out after ``READOUT_RATIOS``.
DRAG_RATIOS = ("drag_ratio",)
#: The ripple features (with ``FeatureConfig.ripple``), read by the read-out after the drag's.
RIPPLE_RISES = ("ripple_rise", "ripple_rise_fast")
#: What a policy without an estimator reads (:attr:`FeatureConfig.inputs`): the engineered
#: features of :class:`agents.engineered_features.PolicyFeatures`, or the generic per-period
#: summaries of the health estimator's input streams
#: (:class:`agents.current_inputs.CurrentSummaryInputs`), which a health config's agent reads
#: without its estimator (the ablation).
POLICY_INPUTS = ("engineered", "current_summaries")


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of :class:`agents.engineered_features.PolicyFeatures` (``ema_steps`` and the counts
    are in periods).

    ``inputs`` (:data:`POLICY_INPUTS`) picks what a policy without an estimator reads:
    ``"engineered"`` (these features) or ``"current_summaries"``
    (:class:`agents.current_inputs.CurrentSummaryInputs`, with ``filter_n``,
    ``reference_steps``, ``ema_steps`` and ``horizon_steps``; the other settings unused).
    ``trend_steps`` is read by the policy on the health estimator alone
    (:class:`agents.health_inputs.HealthPolicyInputs`): the running periods over which it reads
    the estimated wear's growth (0: no ``"wear_trend"`` input)."""

    filter_n: int = 12
    ema_steps: float = 8.0
    fast_ema_steps: float = 2.0
    reference_steps: int = 5
    horizon_steps: int = 600
    peak_quantile: float = 0.95
    rise_quantiles: tuple[float, ...] = ()
    reference_skip: int = 0
    peak_sensitivity: tuple[float, ...] | None = None
    readout_quantiles: tuple[float, ...] | None = None
    readout: WearReadout | None = None
    reference_bound: tuple[float, ...] | None = None
    drag: bool = False
    ripple: bool = False
    inputs: str = "engineered"
    trend_steps: int = 0

    @property
    def readout_ratios(self) -> tuple[str, ...]:
        """The ratio (and ripple) features the read-out reads, in its column order."""
        return (
            READOUT_RATIOS
            + (DRAG_RATIOS if self.drag else ())
            + (RIPPLE_RISES if self.ripple else ())
        )

    @property
    def readout_increasing(self) -> tuple[int, ...]:
        """The read-out columns along which it never falls (:func:`~agents.wear_readout.
        fit_wear_readout` ``increasing``): the ripple's, which only wear raises."""
        return tuple(i for i, k in enumerate(self.readout_ratios) if k in RIPPLE_RISES)

    @property
    def readout_columns(self) -> int:
        """Columns of a joint's read-out (:func:`agents.engineered_features.wear_readout`); 0
        without a read-out."""
        if self.readout_quantiles is None:
            return 0
        return len(self.readout_ratios) + len(self.readout_quantiles) + 1

    def __post_init__(self) -> None:
        validate_filter_n(self.filter_n)
        if self.inputs not in POLICY_INPUTS:
            raise ValueError(f"inputs must be one of {POLICY_INPUTS}, got {self.inputs!r}")
        for name in ("ema_steps", "fast_ema_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 1.0 <= v <= 1000.0):
                raise ValueError(f"{name} must be a number in [1, 1000] periods, got {v!r}")
        for name in ("reference_steps", "horizon_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        v = self.trend_steps
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"trend_steps must be an integer >= 0 (periods; 0: off), got {v!r}")
        for name in ("drag", "ripple"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        v = self.reference_skip
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"reference_skip must be an integer >= 0 (periods), got {v!r}")
        q = self.peak_quantile
        if isinstance(q, bool) or not (isinstance(q, (int, float)) and 0.5 <= q <= 1.0):
            raise ValueError(f"peak_quantile must be a number in [0.5, 1], got {q!r}")
        object.__setattr__(
            self,
            "rise_quantiles",
            _quantiles("rise_quantiles", self.rise_quantiles, "none: no current_rise feature"),
        )
        if self.readout_quantiles is not None:
            object.__setattr__(
                self,
                "readout_quantiles",
                _quantiles("readout_quantiles", self.readout_quantiles, "none: the ratios only"),
            )
        if self.readout is not None:
            n = self.readout_columns
            if not n:
                raise ValueError(
                    "a readout needs readout_quantiles (a list of quantiles whose rise the "
                    "read-out reads, [] for the ratios only)"
                )
            readout = WearReadout.from_dict(self.readout, N_JOINTS)
            if readout.n_columns != n:
                raise ValueError(
                    f"the readout reads {readout.n_columns} columns per joint, but "
                    f"readout_quantiles={list(self.readout_quantiles or ())} give {n} (the "
                    "ratios, the rise of each quantile, a constant)"
                )
            object.__setattr__(self, "readout", readout)
        if self.peak_sensitivity is not None:
            values = tuple(self.peak_sensitivity)
            if len(values) != N_JOINTS or not all(_is_number(v) and v >= 0.0 for v in values):
                raise ValueError(
                    f"peak_sensitivity must be {N_JOINTS} finite numbers >= 0 (log-ratio per "
                    f"unit of wear; 0 leaves a joint out), got {self.peak_sensitivity!r}"
                )
            object.__setattr__(self, "peak_sensitivity", tuple(float(v) for v in values))
        if self.reference_bound is not None:
            values = tuple(self.reference_bound)
            if len(values) != N_JOINTS or not all(_is_number(v) for v in values):
                raise ValueError(
                    f"reference_bound must be {N_JOINTS} finite numbers (the log of a sound "
                    f"joint's largest reference RMS [log A]), got {self.reference_bound!r}"
                )
            object.__setattr__(self, "reference_bound", tuple(float(v) for v in values))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = asdict(replace(self, readout=None))
        d["rise_quantiles"] = list(self.rise_quantiles)
        for key in ("peak_sensitivity", "reference_bound"):
            if getattr(self, key) is not None:
                d[key] = list(getattr(self, key))
        if self.readout_quantiles is not None:
            d["readout_quantiles"] = list(self.readout_quantiles)
        if self.readout is not None:
            d["readout"] = self.readout.to_dict()
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown feature settings {unknown}; known: {sorted(known)}")
        data = dict(data)
        for key in ("peak_sensitivity", "reference_bound", "rise_quantiles", "readout_quantiles"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return cls(**data)


def _is_number(v: Any) -> bool:
    """Whether ``v`` is a finite int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _quantiles(name: str, values: Any, empty: str) -> tuple[float, ...]:
    """``values`` as a tuple of floats, checked distinct, increasing and in [0, 1]."""
    q = tuple(values)
    if not all(_is_number(v) and 0.0 <= v <= 1.0 for v in q) or list(q) != sorted(set(q)):
        raise ValueError(
            f"{name} must be distinct increasing numbers in [0, 1] ({empty}), got {values!r}"
        )
    return tuple(float(v) for v in q)


__all__ = [
    "DRAG_RATIOS",
    "N_JOINTS",
    "POLICY_INPUTS",
    "READOUT_RATIOS",
    "RIPPLE_RISES",
    "FeatureConfig",
]
