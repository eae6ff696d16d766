"""Batched rows: each entity's values gathered over several steps and sent in one ``send_columns`` call.

Sending columns rather than logging row by row keeps a recorded step cheap; the rows carry
both timelines, ``sim_time`` (a duration) and ``step`` (a sequence).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from scara_gym.recording.entities import SIM_TIME, STEP


def ns(seconds: Any) -> np.ndarray:
    """Seconds as integer nanoseconds (rounded, so 2.0 s is exactly 2e9 ns)."""
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


class Rows:
    """One entity's rows gathered over several steps: ``kind`` ``"scalars"`` or ``"poses"``."""

    def __init__(self, entity: str, kind: str) -> None:
        self.entity, self.kind = entity, kind
        # One list of (times, step, values): a single append per add, so an interrupt
        # between two adds never leaves the columns of different lengths.
        self._items: list[tuple[np.ndarray, int, tuple[np.ndarray, ...]]] = []

    def add(self, times_ns: np.ndarray, step: int, *values: np.ndarray) -> None:
        """Rows at ``times_ns`` of ``step``; ``values`` must not change afterwards (no copy is made)."""
        self._items.append((times_ns, step, tuple(np.asarray(v, dtype=np.float64) for v in values)))

    def send(self, rec: Any, rr: Any) -> None:
        """Send the gathered rows as columns and forget them."""
        items, self._items = self._items, []
        if not items:
            return
        counts = [t.size for t, _, _ in items]
        times = np.concatenate([t for t, _, _ in items]).astype("timedelta64[ns]")
        steps = np.repeat(np.array([s for _, s, _ in items], dtype=np.int64), counts)
        values = [np.concatenate(v) for v in zip(*(v for _, _, v in items), strict=True)]
        if self.kind == "scalars":
            columns = rr.Scalars.columns(scalars=values[0].reshape(times.size, -1))
        else:
            columns = rr.Transform3D.columns(translation=values[0], quaternion=values[1])
        rec.send_columns(
            self.entity,
            indexes=[rr.TimeColumn(SIM_TIME, duration=times), rr.TimeColumn(STEP, sequence=steps)],
            columns=columns,
        )


class SeriesRows:
    """The row buffers of every entity of one recording, and the line style of each series."""

    def __init__(self, rec: Any, rr: Any) -> None:
        self._rec, self._rr = rec, rr
        self._rows: dict[str, Rows] = {}

    def style(
        self,
        entity: str,
        names: Sequence[str],
        colors: Sequence[tuple[int, int, int]] | None,
        width: float = 1.5,
    ) -> None:
        """Log an entity's line names, colours and width (static) and open its scalar rows."""
        self._rec.log(
            entity,
            self._rr.SeriesLines(names=list(names), colors=colors, widths=[width] * len(names)),
            static=True,
        )
        self._rows[entity] = Rows(entity, "scalars")

    def open_poses(self, entity: str) -> None:
        """Open the pose rows (translation, quaternion) of a moving body."""
        self._rows[entity] = Rows(entity, "poses")

    def __contains__(self, entity: str) -> bool:
        return entity in self._rows

    def __getitem__(self, entity: str) -> Rows:
        return self._rows[entity]

    def send(self) -> None:
        """Send every entity's gathered rows."""
        for rows in self._rows.values():
            rows.send(self._rec, self._rr)
