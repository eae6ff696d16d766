"""Loaders for measured current logs: a user's own CSV / TSV / NPZ / Parquet, read into a table
and taken through :func:`~predictors.datasets.log_table.table_to_dataset`, the path the UR3
CobotOps loader (:mod:`predictors.datasets.ur3`) shares; the UR3 names are re-exported here.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from predictors.datasets.container import FORMAT_TAG, CurrentDataset
from predictors.datasets.log_columns import TIME_LIKE
from predictors.datasets.log_table import (
    ChannelsPickedWarning,
    DroppedRowsWarning,
    file_sha256,
    table_to_dataset,
)
from predictors.datasets.ur3 import (
    UR3_CHANNELS,
    UR3_CREDIT,
    UR3_ENV_VAR,
    UR3_FILENAME,
    UR3_LABELS,
    UR3_SHA256,
    find_ur3_file,
    load_ur3_cobotops,
)
from predictors.datasets.windows import DEFAULT_GAP_FACTOR

if TYPE_CHECKING:
    import pandas as pd


def load_current_log(
    path: str | os.PathLike,
    label_column: str | None = None,
    time_column: str | None = None,
    channels: Sequence[str] | None = None,
    sample_rate_hz: float | None = None,
    label_names: Sequence[str] | None = None,
    *,
    segment_column: str | None = None,
    group_column: str | None = None,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    test_fraction: float = 0.2,
    split_by: Literal["log", "segment", "label"] = "log",
    sep: str | None = None,
    decimal: str = ".",
) -> CurrentDataset:
    """A user's own current log (``.csv``, ``.tsv``, ``.parquet`` or ``.npz``) as a data set.

    - ``channels``: the current columns (default: every column of numbers that is not the
      label, time or segment column and not entirely empty; columns of text are left out
      with a warning, and without ``time_column`` a column named like a time axis,
      :data:`TIME_LIKE`, is an error rather than a current). A cell of a current or time
      column that is not a number is an error naming the column, the row and the text;
      numbers stored as text (a Parquet string column) are converted.
    - ``label_column``: labels as names (strings, booleans) or integer indices; with
      ``label_names`` given, a name outside it or an index out of range is an error;
      without, the sorted distinct values become the names. None: an unlabelled log.
    - ``time_column``: seconds, or date-times (ISO 8601); without it ``sample_rate_hz`` is
      required and rows are taken as evenly spaced.
    - ``segment_column``: ids of separate recordings; segments also break at time gaps, and
      the time column may restart where the id changes.
    - ``group_column``: the unit a train/test split never cuts (default: the segment
      column), stored as the data set's ``group`` for :mod:`predictors.datasets.splits`.
      Without ``channels`` a warning names the columns taken as currents.
    - ``split_by``: the chronological split is taken over the whole log, within each
      segment, or within each label.

    An ``.npz`` holds one 1-D array per column (a 2-D ``x`` with ``channel_names`` is
    expanded into columns); an ``.npz`` saved by :meth:`CurrentDataset.save` is loaded as it is.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no log file at {path}")
    df = _read_table(path, sep=sep, decimal=decimal)
    if isinstance(df, CurrentDataset):
        return df
    meta = {"source": "user log", "path": str(path), "sha256": file_sha256(path)}
    if label_names is not None:
        label_names = tuple(str(n) for n in label_names)
        if not label_names or len(set(label_names)) != len(label_names):
            raise ValueError(f"label_names must be distinct and non-empty, got {label_names!r}")
    return table_to_dataset(
        df,
        source=path,
        meta=meta,
        label_column=label_column,
        time_column=time_column,
        channels=channels,
        sample_rate_hz=sample_rate_hz,
        label_names=label_names,
        segment_column=segment_column,
        group_column=group_column,
        gap_factor=gap_factor,
        test_fraction=test_fraction,
        split_by=split_by,
    )


def _read_table(path: Path, *, sep: str | None, decimal: str) -> pd.DataFrame | CurrentDataset:
    import pandas as pd

    name = path.name.lower()
    if name.endswith(".npz"):
        return _read_npz(path)
    try:
        if name.endswith((".csv", ".csv.gz", ".csv.zip", ".csv.bz2", ".csv.xz")):
            if sep is None:
                return pd.read_csv(path, sep=None, engine="python", decimal=decimal)
            return pd.read_csv(path, sep=sep, decimal=decimal)
        if name.endswith((".tsv", ".tsv.gz")):
            return pd.read_csv(path, sep="\t" if sep is None else sep, decimal=decimal)
        if name.endswith((".parquet", ".pq")):
            return pd.read_parquet(path)
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as err:
        raise ValueError(f"cannot read {path}: {err}") from err
    except Exception as err:  # pyarrow and zip errors that are not ValueError/OSError
        raise ValueError(f"cannot read {path}: {type(err).__name__}: {err}") from err
    raise ValueError(
        f"unknown log format {path.suffix!r} for {path}: expected .csv, .tsv, .parquet or .npz"
    )


def _read_npz(path: Path) -> pd.DataFrame | CurrentDataset:
    import pandas as pd

    if not zipfile.is_zipfile(path):
        raise ValueError(f"cannot read {path}: not an .npz (zip) archive")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as err:
        raise ValueError(f"{path} holds pickled objects, which are not loaded: {err}") from err
    except Exception as err:  # not a zip, or a damaged one
        raise ValueError(f"cannot read {path} as .npz: {type(err).__name__}: {err}") from err
    tag = arrays.get("format")
    if tag is not None and tag.shape == () and str(tag) == FORMAT_TAG:
        return CurrentDataset.load(path)
    columns: dict[str, np.ndarray] = {}
    x = arrays.pop("x", None)
    names = arrays.pop("channel_names", None)
    if x is not None:
        if x.ndim != 2:
            raise ValueError(f"array 'x' in {path} must have shape (T, C), got {x.shape}")
        if names is not None and names.shape != (x.shape[1],):
            raise ValueError(
                f"'channel_names' in {path} must have one name per column of x ({x.shape[1]}), "
                f"got shape {names.shape}"
            )
        col_names = (
            [str(n) for n in names] if names is not None else [f"x{i}" for i in range(x.shape[1])]
        )
        columns.update({n: x[:, i] for i, n in enumerate(col_names)})
    lengths = {key: arr.shape[0] for key, arr in arrays.items() if arr.ndim == 1}
    n_rows = x.shape[0] if x is not None else (max(lengths.values()) if lengths else 0)
    for key, arr in arrays.items():
        if arr.ndim == 1 and arr.shape[0] == n_rows and key not in columns:
            columns[key] = arr
    if not columns or n_rows == 0:
        raise ValueError(f"{path} holds no column arrays (1-D arrays of equal length, or x (T, C))")
    return pd.DataFrame(columns)


__all__ = [
    "TIME_LIKE",
    "UR3_CHANNELS",
    "UR3_CREDIT",
    "UR3_ENV_VAR",
    "UR3_FILENAME",
    "UR3_LABELS",
    "UR3_SHA256",
    "ChannelsPickedWarning",
    "DroppedRowsWarning",
    "find_ur3_file",
    "load_current_log",
    "load_ur3_cobotops",
]
