"""The algorithm tables of an agent config (``[ppo]``, ``[dqn]``): each known setting's kind and
range, so that a bad value is refused with its name when the config is read, not as an
assertion deep inside Stable-Baselines3 (or, worse, accepted: a discount of 1.5).

Only plain values are settable (the trainer builds the policy, buffers and schedules itself).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Units a DQN ``train_freq`` pair may count in.
TRAIN_FREQ_UNITS = ("step", "episode")


@dataclass(frozen=True)
class Setting:
    """One setting: ``kind`` ``"int"``, ``"float"`` or ``"bool"``; bounds ``low``/``high``
    (None: unbounded), each open or closed; ``optional``: None is allowed too."""

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    optional: bool = False

    def describe(self) -> str:
        """The valid values in words, e.g. ``"a number in (0, 1]"``."""
        if self.kind == "bool":
            text = "true or false"
        else:
            noun = "an integer" if self.kind == "int" else "a number"
            if self.low is not None and self.high is not None:
                left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
                text = f"{noun} in {left}{self.low:g}, {self.high:g}{right}"
            elif self.low is not None:
                text = f"{noun} {'>' if self.low_open else '>='} {self.low:g}"
            else:
                text = noun
        return f"{text} or none" if self.optional else text

    def accepts(self, value: object) -> bool:
        """Whether ``value`` is of this setting's kind and within its range."""
        if value is None:
            return self.optional
        if self.kind == "bool":
            return isinstance(value, bool)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if self.kind == "int" and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)


_RATE = Setting("float", 0.0, low_open=True)
_COUNT = Setting("int", 1)
_DISCOUNT = Setting("float", 0.0, 1.0, low_open=True)
_FRACTION = Setting("float", 0.0, 1.0)
_NON_NEGATIVE = Setting("float", 0.0)

#: Per algorithm, the settings a config may give and what each admits.
SETTINGS: dict[str, dict[str, Setting]] = {
    "ppo": {
        "learning_rate": _RATE,
        "n_steps": _COUNT,
        "batch_size": Setting("int", 2),  # advantage normalisation needs 2 samples
        "n_epochs": _COUNT,
        "gamma": _DISCOUNT,
        "gae_lambda": _FRACTION,
        "clip_range": _RATE,
        "clip_range_vf": Setting("float", 0.0, low_open=True, optional=True),
        "normalize_advantage": Setting("bool"),
        "ent_coef": _NON_NEGATIVE,
        "vf_coef": _NON_NEGATIVE,
        "max_grad_norm": _RATE,
        "target_kl": Setting("float", 0.0, low_open=True, optional=True),
        "stats_window_size": _COUNT,
    },
    "dqn": {
        "learning_rate": _RATE,
        "buffer_size": _COUNT,
        "learning_starts": Setting("int", 0),
        "batch_size": _COUNT,
        "tau": Setting("float", 0.0, 1.0, low_open=True),
        "gamma": _DISCOUNT,
        "train_freq": _COUNT,  # or [count, unit]: see check_hyperparams
        "gradient_steps": Setting("int", -1),  # -1: as many as environment steps
        "n_steps": _COUNT,
        "target_update_interval": _COUNT,
        "exploration_fraction": _FRACTION,
        "exploration_initial_eps": _FRACTION,
        "exploration_final_eps": _FRACTION,
        "max_grad_norm": _RATE,
        "stats_window_size": _COUNT,
    },
}


def _train_freq_pair(value: object) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) == 2
        and _COUNT.accepts(value[0])
        and value[1] in TRAIN_FREQ_UNITS
    )


def check_hyperparams(algorithm: str, hyperparams: dict[str, Any]) -> None:
    """Refuse an unknown setting of ``algorithm``'s table (listing the known ones) or a value
    out of its kind or range (naming it); ``ValueError``."""
    known = SETTINGS[algorithm]
    unknown = sorted(set(hyperparams) - set(known))
    if unknown:
        raise ValueError(
            f"[{algorithm}] has unknown or reserved settings {unknown}; allowed: {sorted(known)}"
        )
    for key, value in hyperparams.items():
        setting = known[key]
        if key == "train_freq" and _train_freq_pair(value):
            continue
        if key == "gradient_steps" and value == 0:
            raise ValueError(f"[{algorithm}] gradient_steps must be an integer >= 1 or -1, got 0")
        if not setting.accepts(value):
            also = (
                f" or [count, unit] with unit in {TRAIN_FREQ_UNITS}" if key == "train_freq" else ""
            )
            raise ValueError(
                f"[{algorithm}] {key} must be {setting.describe()}{also}, got {value!r}"
            )


__all__ = ["SETTINGS", "Setting", "check_hyperparams"]
