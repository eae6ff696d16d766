"""Disjoint blocks of reset seeds, so that no episode used to fit anything is used to judge it.

Every job draws its episodes from its own block (``base + index``); blocks are a million
apart, far more than any job uses.
"""

from __future__ import annotations

#: The estimator's data set (recorded episodes, :mod:`agents.maintenance_data`).
DATASET = 1_000_000
#: Training environments of the RL agents (one sub-block of 1000 per training seed).
TRAINING = 2_000_000
#: Validation episodes during training (choice of the best checkpoint).
VALIDATION = 3_000_000
#: Episodes on which the baselines' parameters (interval, thresholds) are searched.
TUNING = 4_000_000
#: Held-out episodes of the final evaluation: used by nothing else.
HELD_OUT = 5_000_000

BLOCK_SIZE = 1_000_000


def seeds(block: int, n: int, start: int = 0) -> list[int]:
    """``n`` consecutive seeds of a block, from ``start``."""
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n:
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start:
        raise ValueError(f"start must be an integer >= 0, got {start!r}")
    if start + n > BLOCK_SIZE:
        raise ValueError(f"start + n must be at most {BLOCK_SIZE} (one block), got {start + n}")
    return [block + start + i for i in range(n)]


def training_seed(seed: int) -> int:
    """The first reset seed of the training environments of run ``seed`` (0..999)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 1000:
        raise ValueError(f"seed must be an integer in 0..999, got {seed!r}")
    return TRAINING + 1000 * seed
