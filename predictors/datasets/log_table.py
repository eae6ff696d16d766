"""From a log's table to a :class:`CurrentDataset`, the one path every log loader takes: rows
with an empty or non-finite field in a used column are dropped and counted (warning and
``meta["dropped_rows"]``), a pause in time longer than ``gap_factor`` median steps starts a new
segment (time may restart at a change of the segment column), and the split is
chronological. Current columns picked without being named are reported in a warning."""

from __future__ import annotations

import hashlib
import logging
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from predictors.datasets.container import (
    CurrentDataset,
    chronological_split,
    package_version,
    run_ids,
)
from predictors.datasets.log_columns import (
    auto_channels,
    label_indices,
    numeric_column,
    resolve_column,
    row_name,
    time_seconds,
)
from predictors.datasets.windows import segments_from_gaps

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)

#: At most this many dropped row numbers are listed in ``meta["dropped_row_indices"]``.
_MAX_LISTED_ROWS = 1000
#: A picked channel with fewer distinct values than one per this many rows looks like an id.
_ROWS_PER_DISTINCT_ID = 100


class DroppedRowsWarning(UserWarning):
    """Rows of a log were dropped because a used field was empty or not finite."""


class ChannelsPickedWarning(UserWarning):
    """Current channels were taken from a log's numeric columns without being named."""


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex), recorded in a loaded log's ``meta``."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def table_to_dataset(
    df: pd.DataFrame,
    *,
    source: Path,
    meta: dict,
    label_column: str | None,
    time_column: str | None,
    channels: Sequence[str] | None,
    sample_rate_hz: float | None,
    label_names: tuple[str, ...] | None,
    segment_column: str | None,
    group_column: str | None = None,
    gap_factor: float,
    test_fraction: float,
    split_by: str,
) -> CurrentDataset:
    if split_by not in ("log", "segment", "label"):
        raise ValueError(f"split_by must be 'log', 'segment' or 'label', got {split_by!r}")
    if split_by == "label" and label_column is None:
        raise ValueError("split_by='label' needs a label_column")
    chronological_split(np.zeros(1), test_fraction)  # validates test_fraction early
    if sample_rate_hz is not None and not (
        isinstance(sample_rate_hz, (int, float))
        and np.isfinite(sample_rate_hz)
        and sample_rate_hz > 0
    ):
        raise ValueError(f"sample_rate_hz must be a positive number [Hz], got {sample_rate_hz!r}")
    if time_column is None and sample_rate_hz is None:
        raise ValueError("sample_rate_hz is required when time_column is not given")
    if len(df) == 0:
        raise ValueError(f"{source} has no rows")

    used = {}
    for role, name in (
        ("label_column", label_column),
        ("time_column", time_column),
        ("segment_column", segment_column),
        ("group_column", group_column),
    ):
        if name is not None:
            used[role] = resolve_column(df, name, role)
    if channels is None:
        chan_cols = auto_channels(df, used, source)
        if not chan_cols:
            raise ValueError(f"{source} has no numeric current columns; name them with channels=")
        _warn_picked(df, chan_cols, used, source)
    else:
        if isinstance(channels, str):
            channels = [channels]
        chan_cols = [resolve_column(df, c, "channel") for c in channels]
        if not chan_cols:
            raise ValueError("channels must name at least one column")
        if len(set(chan_cols)) != len(chan_cols):
            raise ValueError(f"channels must be distinct, got {list(channels)}")
        overlap = set(chan_cols) & set(used.values())
        if overlap:
            raise ValueError(f"columns {sorted(overlap)} cannot be both a channel and a label/time")

    x = np.column_stack([numeric_column(df[c], str(c), source) for c in chan_cols])
    bad = ~np.isfinite(x).all(axis=1)
    t0_iso = None
    if "time_column" in used:
        t_all, t0_iso = time_seconds(df[used["time_column"]], used["time_column"], source)
        bad |= ~np.isfinite(t_all)
    if "label_column" in used:
        bad |= df[used["label_column"]].isna().to_numpy()
    if "segment_column" in used:
        seg_col = df[used["segment_column"]]
        bad |= seg_col.isna().to_numpy()
    if "group_column" in used:
        bad |= df[used["group_column"]].isna().to_numpy()
    n_bad = int(bad.sum())
    keep = ~bad
    if not keep.any():
        raise ValueError(f"every row of {source} has an empty or non-finite field in a used column")
    rows = np.flatnonzero(keep)
    if n_bad:
        msg = (
            f"{source.name}: dropped {n_bad} of {len(df)} rows with empty or non-finite "
            f"fields in {[*chan_cols, *used.values()]}"
        )
        warnings.warn(msg, DroppedRowsWarning, stacklevel=3)
        log.info(msg)

    x = x[keep]
    y, names = (None, ())
    if "label_column" in used:
        y, names = label_indices(df[used["label_column"]][keep], used["label_column"], label_names)
    elif label_names is not None:
        raise ValueError("label_names given without a label_column")

    keys = [
        df[used[role]].to_numpy()[keep]
        for role in ("segment_column", "group_column")
        if role in used
    ]
    recording = run_ids(*keys) if keys else np.zeros(len(rows), dtype=np.int64)
    if "time_column" in used:
        t = t_all[keep]
        segment = _time_segments(t, recording, gap_factor, used, source, rows)
    else:
        t = rows.astype(np.float64) / float(sample_rate_hz)
        segment = recording
    if sample_rate_hz is None:
        same = segment[1:] == segment[:-1]
        steps = np.diff(t)[same]
        if steps.size == 0:
            raise ValueError("sample_rate_hz cannot be estimated from fewer than two samples")
        sample_rate_hz = 1.0 / float(np.median(steps))

    groups = {"log": np.zeros(len(rows), dtype=np.int64), "segment": segment, "label": y}[split_by]
    split = chronological_split(groups, test_fraction)
    group, group_names = None, ()
    group_role = "group_column" if "group_column" in used else "segment_column"
    if group_role in used:
        group, group_names = _factorize(df[used[group_role]].to_numpy()[keep])
    gaps = [
        {"after_row": int(rows[i]), "dt_s": float(t[i + 1] - t[i])}
        for i in np.flatnonzero(segment[1:] != segment[:-1])
    ]
    meta = {
        **meta,
        "package_version": package_version(),
        "columns": {
            "channels": [str(c) for c in chan_cols],
            **{k: str(v) for k, v in used.items()},
        },
        "rows_in_file": int(len(df)),
        "rows_kept": int(len(rows)),
        "dropped_rows": n_bad,
        "dropped_row_indices": np.flatnonzero(bad)[:_MAX_LISTED_ROWS].tolist(),
        "time_origin_utc": t0_iso,
        "gap_rule": f"dt > {gap_factor:g} x median step starts a new segment",
        "segment_breaks": gaps,
        "test_fraction": test_fraction,
        "split_rule": f"chronological, last {test_fraction:g} of each {split_by} is test",
    }
    if group is not None:
        meta["columns"]["group_column"] = str(used[group_role])
    return CurrentDataset(
        x=x.astype(np.float32),
        y=y,
        t=t,
        segment=segment,
        split=split,
        channel_names=tuple(str(c) for c in chan_cols),
        label_names=names,
        sample_rate_hz=float(sample_rate_hz),
        meta=meta,
        group=group,
        group_names=group_names,
    )


def _time_segments(
    t: np.ndarray,
    recording: np.ndarray,
    gap_factor: float,
    used: dict[str, str],
    source: Path,
    rows: np.ndarray,
) -> np.ndarray:
    """Segments: the runs of the segment/group columns, each broken at time gaps. Time must
    increase within a run; it may restart where a run starts."""
    same = recording[1:] == recording[:-1]
    dt = np.diff(t)
    back = same & (dt <= 0)
    if np.any(back):
        row = int(rows[int(np.argmax(back)) + 1])
        hint = (
            ""
            if "segment_column" in used
            else " (if time restarts for each recording, name the recording column with "
            "segment_column= / --segment-column)"
        )
        raise ValueError(
            f"time column {used['time_column']!r} must be strictly increasing within a "
            f"recording; {row_name(source, row)} is not later than the row before it{hint}"
        )
    segment = np.zeros(t.size, dtype=np.int64)
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    ends = np.concatenate([starts[1:], [t.size]])
    offset = 0
    for a, b in zip(starts, ends, strict=True):
        seg = segments_from_gaps(t[a:b], gap_factor)
        segment[a:b] = seg + offset
        offset += int(seg[-1]) + 1
    return segment


def _factorize(values: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Group codes by first appearance and their names (values as text; ``3.0`` as ``3``)."""
    text = [_group_name(v) for v in values.tolist()]
    lookup: dict[str, int] = {}
    codes = np.array([lookup.setdefault(v, len(lookup)) for v in text], dtype=np.int64)
    return codes, tuple(lookup)


def _group_name(value: object) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def _warn_picked(df: pd.DataFrame, chan_cols: list, used: dict[str, str], source: Path) -> None:
    """Say loudly which numeric columns became currents, and why, when none were named."""
    roles = ", ".join(f"{r.removesuffix('_column')} {c!r}" for r, c in used.items()) or "none"
    notes = []
    for c in chan_cols:
        values = df[c].dropna()
        if values.size and len(values.unique()) <= max(1, values.size // _ROWS_PER_DISTINCT_ID):
            notes.append(f"{str(c)!r} holds only {len(values.unique())} distinct values")
    msg = (
        f"{source.name}: no channels named, so every numeric column not used as "
        f"label/time/segment/group ({roles}) was taken as a current channel: "
        f"{[str(c) for c in chan_cols]}. Name them with channels= / --channels A,B,C"
    )
    if notes:
        msg += f"; check these, they look like ids or settings: {'; '.join(notes)}"
    warnings.warn(msg, ChannelsPickedWarning, stacklevel=3)
    log.info(msg)
