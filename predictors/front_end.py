"""A learned front-end before the recurrent cell: a stack of strided, causal 1-D convolutions.

A current log at a high sample rate shows an electrical period over tens of samples, so a
recurrent cell that reads raw samples needs windows of hundreds of steps to compare several
periods and forgets most of them. Strided convolutions learn a per-period summary and hand
the cell one step every ``stride ** layers`` samples: for the same number of cell steps a
window spans ``stride ** layers`` times more signal. It is part of ``f(x)`` in Eq. 4, so the
model stays ``Linear(Dropout(PReLU(Layer(f(x)))))``.

Each convolution is causal and aligned to the window's end: the input is padded on the left
only, so that the last cell step has seen the window's last sample and no step sees a later
one. Windows shorter than one kernel (the first samples of a stream) are padded likewise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

#: ``channels`` of a front-end that is off (the study's plain models).
FRONT_END_OFF = 0
#: Bounds of the front-end's sizes (counts).
MAX_FRONT_CHANNELS = 1024
MAX_FRONT_KERNEL = 64
MAX_FRONT_STRIDE = 32
MAX_FRONT_LAYERS = 4


def _check_int(name: str, value: object, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")


@dataclass(frozen=True)
class FrontEndConfig:
    """Sizes of the convolutional front-end (counts; no physical units).

    ``channels`` is each convolution's output width (:data:`FRONT_END_OFF` = no front-end),
    ``kernel`` its length [samples of its input], ``stride`` its hop [samples of its input],
    ``layers`` the number of convolutions stacked.
    """

    channels: int = FRONT_END_OFF
    kernel: int = 4
    stride: int = 2
    layers: int = 1

    def __post_init__(self) -> None:
        _check_int("front_channels", self.channels, 0, MAX_FRONT_CHANNELS)
        _check_int("front_kernel", self.kernel, 1, MAX_FRONT_KERNEL)
        _check_int("front_stride", self.stride, 1, MAX_FRONT_STRIDE)
        _check_int("front_layers", self.layers, 1, MAX_FRONT_LAYERS)

    @property
    def enabled(self) -> bool:
        """True when the cell reads the convolutions' output instead of the samples."""
        return self.channels != FRONT_END_OFF

    @property
    def hop(self) -> int:
        """Input samples between two consecutive cell steps (1 when off)."""
        return self.stride**self.layers if self.enabled else 1

    @property
    def receptive_field(self) -> int:
        """Input samples that one cell step has seen (1 when off): ``k + (k - 1)(s + ... +
        s^(L-1))`` for kernel k, stride s and L layers."""
        if not self.enabled:
            return 1
        return 1 + sum((self.kernel - 1) * self.stride**i for i in range(self.layers))

    def steps(self, window: int) -> int:
        """Cell steps for a window of ``window`` samples: ``ceil`` of it over the stride, per
        layer (``window`` when off)."""
        _check_int("window", window, 1, 10**9)
        n = window
        if self.enabled:
            for _ in range(self.layers):
                n = -(-n // self.stride)
        return n


class ConvFrontEnd(nn.Module):
    """``layers`` times: left padding, ``Conv1d(kernel, stride)``, PReLU; ``(B, T, C)`` in,
    ``(B, steps(T), channels)`` out (see :meth:`FrontEndConfig.steps`)."""

    def __init__(self, n_inputs: int, config: FrontEndConfig) -> None:
        super().__init__()
        if not config.enabled:
            raise ValueError("ConvFrontEnd needs front_channels >= 1")
        _check_int("n_inputs", n_inputs, 1, 1 << 16)
        self.config = config
        self.convs = nn.ModuleList()
        self.acts = nn.ModuleList()
        width = n_inputs
        for _ in range(config.layers):
            self.convs.append(nn.Conv1d(width, config.channels, config.kernel, config.stride))
            self.acts.append(nn.PReLU(config.channels))
            width = config.channels

    def _left_pad(self, length: int) -> int:
        """Left padding (negative: samples cropped at the start) that gives ``ceil(length /
        stride)`` outputs, the last of them ending at the last input: output ``j`` (counted
        from the end) covers the ``kernel`` inputs that end ``j * stride`` samples before it."""
        k, s = self.config.kernel, self.config.stride
        return (k - s) + (-length) % s

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features per cell step, causal and end-aligned."""
        h = x.transpose(1, 2)  # Conv1d reads (B, C, T)
        for conv, act in zip(self.convs, self.acts, strict=True):
            pad = self._left_pad(h.shape[-1])
            h = nn.functional.pad(h, (pad, 0)) if pad >= 0 else h[..., -pad:]
            h = act(conv(h))
        return h.transpose(1, 2)
