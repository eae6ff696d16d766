"""Disjoint blocks of reset seeds, so that no episode used to fit anything is used to judge it.

Every job draws its episodes from its own block (``base + index``); blocks are a million
apart, far more than any job uses.
"""

from __future__ import annotations

import warnings

#: The estimator's data set (recorded episodes, :mod:`agents.maintenance_data`).
DATASET = 1_000_000
#: Training environments of the RL agents (one sub-block of 1000 per training seed).
TRAINING = 2_000_000
#: Validation episodes during training (choice of the best checkpoint).
VALIDATION = 3_000_000
#: Episodes on which the baselines' parameters (interval, thresholds) are searched.
TUNING = 4_000_000
#: Held-out episodes of the final evaluation: used by nothing else, and looked at once for
#: each reported figure (``scara-pdm evaluate --seed-block`` takes a fresh one).
HELD_OUT = 8_000_000
#: Blocks that are no longer held out. 5,000,000 was the held-out block up to v48: it judged
#: 48 versions of the pipeline and was inspected episode by episode. 11,000,000 judged the
#: first health agent at the 60 s lead time, and the health config changed after it.
#: 12,000,000 judged four training seeds of the sharpened health agent, whose checkpoint
#: choice it called into question. 14,000,000 and 15,000,000 chose the demo's health data
#: (docs/maintenance_agent_runs.md, the demo on the recommended agent). 13,000,000 judged the
#: health agent against its ablation, and its episodes were replayed. 16,000,000 judged the
#: wear-trend input; 17,000,000 scored two health estimators; 18,000,000 judged four training
#: seeds of the wear-trend agent; 19,000,000 scored a health seed ensemble against its members;
#: 20,000,000 judged those agents on robots outside the training ranges.
RETIRED = (
    5_000_000,
    11_000_000,
    12_000_000,
    13_000_000,
    14_000_000,
    15_000_000,
    16_000_000,
    17_000_000,
    18_000_000,
    19_000_000,
    20_000_000,
)

BLOCK_SIZE = 1_000_000
#: Blocks that fit something (data, training, checkpoint choice, the baselines' search).
FITTING = (DATASET, TRAINING, VALIDATION, TUNING)
#: The last block whose seeds stay below 2**31 (what every seeding API takes).
LAST_BLOCK = (2**31 // BLOCK_SIZE - 1) * BLOCK_SIZE


class RetiredBlockWarning(UserWarning):
    """An evaluation on a block that has been looked at: its figures are not held out."""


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


def held_out_block(block: int) -> int:
    """``block`` checked as the first seed of a block to judge policies on: a multiple of
    ``BLOCK_SIZE`` up to ``LAST_BLOCK`` that fits nothing (not one of ``FITTING``). A block
    in ``RETIRED`` is allowed with a :class:`RetiredBlockWarning`."""
    if isinstance(block, bool) or not isinstance(block, int):
        raise ValueError(f"held-out seed block must be an integer, got {block!r}")
    if block % BLOCK_SIZE or not BLOCK_SIZE <= block <= LAST_BLOCK:
        raise ValueError(
            f"held-out seed block must be a multiple of {BLOCK_SIZE:,} in "
            f"{BLOCK_SIZE:,}..{LAST_BLOCK:,}, got {block:,}"
        )
    if block in FITTING:
        raise ValueError(
            f"seed block {block:,} fits the pipeline (data set, training, validation or the "
            f"baselines' tuning: {', '.join(f'{b:,}' for b in FITTING)}); judge on another block"
        )
    if block in RETIRED:
        warnings.warn(
            f"seed block {block:,} is retired: it has been inspected, so its figures are not "
            "held out",
            RetiredBlockWarning,
            stacklevel=2,
        )
    return block
