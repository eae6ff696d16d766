"""What a recording holds and how often its rows are sent (:class:`RecorderConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RecorderConfig:
    """What a recording holds and how often it is sent.

    ``pose_rate_hz``: robot poses logged per simulated second [Hz] (at most the ADC rate);
    ``block_samples``: ADC samples per filtered and RMS value (12 at 240 Hz: the study's 20 Hz);
    ``flush_every_steps``: steps gathered before the batches go out (1 for a live viewer).
    """

    pose_rate_hz: float = 10.0
    block_samples: int = 12
    flush_every_steps: int = 20

    def __post_init__(self) -> None:
        if not (np.isfinite(self.pose_rate_hz) and self.pose_rate_hz > 0):
            raise ValueError(
                f"pose_rate_hz must be a positive number [Hz], got {self.pose_rate_hz}"
            )
        for name in ("block_samples", "flush_every_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
