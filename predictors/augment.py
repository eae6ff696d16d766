"""Robot-to-robot variation as a training-time augmentation: every training window, each time
a batch holds it, is seen as if another robot of the class had recorded it.

Robots of one class differ in their sensors' gains and offsets, their motor constants and
friction (current levels), payload and speed: a network trained on a few robots learns their
particular amplitudes and offsets and fails on the next. Per window and channel the
augmentation draws a gain ``exp(N(0, gain))`` (about zero current, as a sensor's gain error
or a motor constant acts) and an offset ``N(0, offset)`` in units of the channel's training
standard deviation, and per window an optional time stretch ``exp(N(0, stretch))`` about the
window's last sample (a slightly faster or slower robot; linear interpolation, the window's
length kept). It acts on the training batches only (validation and test windows are never
changed) and needs nothing at inference. All three default to 0: off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import torch

#: Upper bounds of the spreads [log-gain, training sd, log-stretch]: beyond them a window no
#: longer looks like a robot of the class.
MAX_GAIN = 1.0
MAX_OFFSET = 3.0
MAX_STRETCH = 0.5


@dataclass(frozen=True)
class AugmentConfig:
    """Spreads of the robot-to-robot variation drawn per training window.

    :param gain: sd of the per-channel log-gain (0.1: gains of about ±10 %)
    :param offset: sd of the per-channel offset, in units of the channel's training sd
    :param stretch: sd of the per-window log time-stretch (0: none)
    """

    gain: float = 0.0
    offset: float = 0.0
    stretch: float = 0.0

    def __post_init__(self) -> None:
        for name, hi in (("gain", MAX_GAIN), ("offset", MAX_OFFSET), ("stretch", MAX_STRETCH)):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
                or not 0.0 <= value <= hi
            ):
                raise ValueError(f"augment {name} must be a number in [0, {hi}], got {value!r}")

    @property
    def enabled(self) -> bool:
        """Whether any spread is above zero."""
        return self.gain > 0 or self.offset > 0 or self.stretch > 0

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


class Augmenter:
    """Draws and applies :class:`AugmentConfig`'s variation to scaled training batches.

    ``center`` is each channel's training mean over its sd (``mean / std`` of the scaling), so
    that a gain acts about zero current although the batches are scaled: a scaled sample
    ``z`` becomes ``g * z + (g - 1) * center + o``. Its own generator (seeded with ``seed``)
    keeps a fit reproducible and leaves the draws of the shuffling, the weights and dropout as
    they are without augmentation.
    """

    def __init__(self, config: AugmentConfig, center: Sequence[float], seed: int = 0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        self.config = config
        self.center = torch.as_tensor(list(center), dtype=torch.float32)
        if self.center.ndim != 1 or self.center.numel() < 1:
            raise ValueError("center must hold one value per channel")
        self.generator = torch.Generator().manual_seed(seed)

    def _normal(self, shape: tuple[int, ...], sd: float) -> torch.Tensor:
        return torch.randn(shape, generator=self.generator) * sd

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """An augmented copy of the batch ``x`` (N, T, C); the batch itself is not changed."""
        if x.ndim != 3 or x.shape[2] != self.center.numel():
            raise ValueError(
                f"batch must have shape (N, T, {self.center.numel()}), got {tuple(x.shape)}"
            )
        cfg = self.config
        n, t, c = x.shape
        out = x
        if cfg.stretch > 0:
            out = stretch_windows(out, torch.exp(self._normal((n,), cfg.stretch)).to(x.device))
        if cfg.gain > 0 or cfg.offset > 0:
            gain = torch.exp(self._normal((n, 1, c), cfg.gain)).to(x.device)
            offset = self._normal((n, 1, c), cfg.offset).to(x.device)
            out = gain * out + (gain - 1.0) * self.center.to(x.device) + offset
        return out if out is not x else x.clone()


def stretch_windows(x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Windows ``x`` (N, T, C) resampled in time by ``factor`` (N,) about their last sample:
    sample ``t`` of the result is the input at ``(T - 1) - (T - 1 - t) * factor`` (linear
    interpolation; positions before the window's start take its first sample)."""
    n, t, _ = x.shape
    steps = torch.arange(t, dtype=x.dtype, device=x.device)
    pos = (t - 1) - (t - 1 - steps)[None, :] * factor.to(x.dtype)[:, None]
    pos = pos.clamp(0.0, t - 1)
    lo = pos.floor().long().clamp(max=t - 1)
    hi = (lo + 1).clamp(max=t - 1)
    w = (pos - lo.to(x.dtype))[..., None]
    index = torch.arange(n, device=x.device)[:, None]
    return x[index, lo] * (1.0 - w) + x[index, hi] * w
