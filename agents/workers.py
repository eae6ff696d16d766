"""The bound on worker processes (``--workers``) of the agents' commands: beyond a few per
CPU, processes only add start-up time and memory (each loads the simulator and torch), and
tens of thousands exhaust the machine before the first episode."""

from __future__ import annotations

import os

#: Worker processes allowed per CPU.
WORKERS_PER_CPU = 4


def max_workers() -> int:
    """The most worker processes a command starts: :data:`WORKERS_PER_CPU` per CPU."""
    return WORKERS_PER_CPU * (os.cpu_count() or 1)


def check_workers(value: object, name: str = "workers") -> int:
    """``value`` if it is an integer in 1..:func:`max_workers`, else a ``ValueError`` naming
    ``name`` and the range."""
    bound = max_workers()
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= bound:
        raise ValueError(
            f"{name} must be an integer in 1..{bound} ({WORKERS_PER_CPU} per CPU), got {value!r}"
        )
    return value


__all__ = ["WORKERS_PER_CPU", "check_workers", "max_workers"]
